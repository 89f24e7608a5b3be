//! The text the firmware prints and the host reads: one line per fact,
//! space-separated, numbers in Rust's shortest round-trip decimal form
//! (`Display`), so an `f32` printed by the firmware parses back to the same
//! `f32`.
//!
//! ```text
//! frames <count> <fingerprint, 8 hex digits>
//! counter <nops measured> <nops executed>
//! controller <name> <size in bytes>
//! step <controller> <frame> <instructions|-> <stack bytes|-> <status> <20 numbers, FIELDS>
//! step <controller> <frame> <instructions|-> <stack bytes|-> rejected <kind> <value|-> <field>
//! solve <controller> <frame> <iterations> <active set, hex> <arm rows, hex>
//! stack <peak bytes>
//! done
//! ```
//!
//! `status` is [`Status::as_str`](apm_core::Status::as_str); a rejected step names the
//! [`StepError`] variant (`kind`), the offending value and the field, which
//! is the rest of the line (PX4's field names contain spaces). The host's
//! reference prints the same `step` lines with `-` for the two metrics,
//! and none of the `counter`, `controller` and `stack` lines (the
//! firmware's own measurements: its counter check, the RAM each controller
//! object takes on the target, and the deepest its whole stack went).
//!
//! A `solve` line follows each accepted `qp-dense` step: the dense solver's
//! iterations, the command's [`ActiveSet`](apm_core::interface::ActiveSet) bits and
//! the arm part's active rows as a mask over their ids (0 when the arm
//! part was not solved); see [`SolveRecord`].

use apm_core::{Command, Real, StepError};
use core::fmt;

/// Number of values in a command record.
pub const FIELD_COUNT: usize = 20;

/// Names of the values of a command record, in order, with their units.
pub const FIELDS: [&str; FIELD_COUNT] = [
    "thrust_n",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "thrust_x_world_n",
    "thrust_y_world_n",
    "thrust_z_world_n",
    "reference_x_world_m",
    "reference_y_world_m",
    "reference_z_world_m",
    "reference_yaw_rad",
    "force_estimate_x_world_n",
    "force_estimate_y_world_n",
    "force_estimate_z_world_n",
    "servo_1_rad",
    "servo_2_rad",
    "servo_3_rad",
    "torque_cap_1_nm",
    "torque_cap_2_nm",
    "torque_cap_3_nm",
];

/// The values of a command, in [`FIELDS`] order: what goes to the flight
/// stack (thrust, attitude), to the servos (angles, caps), and the
/// references and force estimate that produced them.
pub fn command_values<T: Real>(c: &Command<T>) -> [T; FIELD_COUNT] {
    let [roll, pitch, yaw] = c.attitude_rpy;
    let l = &c.thrust_vector_world;
    let r = &c.reference_position_world;
    let f = &c.force_estimate_world;
    let [s1, s2, s3] = c.servo_angles_rad;
    let [c1, c2, c3] = c.torque_caps_nm;
    [
        c.thrust_n,
        roll,
        pitch,
        yaw,
        l.x,
        l.y,
        l.z,
        r.x,
        r.y,
        r.z,
        c.reference_yaw,
        f.x,
        f.y,
        f.z,
        s1,
        s2,
        s3,
        c1,
        c2,
        c3,
    ]
}

/// How a rejected step is recorded: the variant's name, the offending value
/// where the variant carries one, and the field.
pub fn rejection<T: Copy>(e: &StepError<T>) -> (&'static str, Option<T>, &'static str) {
    match *e {
        StepError::NonFinite { field, value } => ("non-finite", Some(value), field),
        StepError::TimeStep { dt, .. } => ("time-step", Some(dt), "dt"),
        StepError::NonUnitQuaternion { norm } => {
            ("non-unit-quaternion", Some(norm), "state.attitude")
        }
        StepError::NonFiniteOutput { field } => ("non-finite-output", None, field),
        _ => ("other", None, "-"),
    }
}

/// Nearest-rank percentile `p` (0, 100] of `sorted` (0 if empty): how the
/// firmware's per-step counts are summarised, by `firmware-replay` and by
/// `apm bench-step --firmware` alike.
pub fn nearest_rank(sorted: &[u32], p: usize) -> u32 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = (p * sorted.len()).div_ceil(100).max(1);
    sorted[rank.min(sorted.len()) - 1]
}

/// What the firmware measured around one step; `None` on the host.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Metrics {
    /// Instructions executed by the step.
    pub instructions: Option<u32>,
    /// Stack the step used, bytes.
    pub stack_bytes: Option<u32>,
}

/// Writes the `step` line (with its newline) of one controller step.
pub fn write_step<W: fmt::Write, T: Real + fmt::Display>(
    w: &mut W,
    controller: &str,
    frame: usize,
    metrics: Metrics,
    outcome: &Result<Command<T>, StepError<T>>,
) -> fmt::Result {
    write!(w, "step {controller} {frame} ")?;
    write_metric(w, metrics.instructions)?;
    w.write_char(' ')?;
    write_metric(w, metrics.stack_bytes)?;
    match outcome {
        Ok(c) => {
            write!(w, " {}", c.status.as_str())?;
            for v in command_values(c) {
                write!(w, " {v}")?;
            }
        }
        Err(e) => {
            let (kind, value, field) = rejection(e);
            write!(w, " rejected {kind} ")?;
            match value {
                Some(v) => write!(w, "{v}")?,
                None => w.write_char('-')?,
            }
            write!(w, " {field}")?;
        }
    }
    w.write_char('\n')
}

fn write_metric<W: fmt::Write>(w: &mut W, m: Option<u32>) -> fmt::Result {
    match m {
        Some(v) => write!(w, "{v}"),
        None => w.write_char('-'),
    }
}

/// What the dense solver did in one step (`qp-dense`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SolveRecord<'a> {
    /// The controller's registry name.
    pub controller: &'a str,
    /// Frame index.
    pub frame: usize,
    /// Active-set iterations.
    pub iterations: u32,
    /// The command's active constraints ([`apm_core::interface::ActiveSet`] bits).
    pub active: u16,
    /// The arm part's active rows, as a mask over their ids.
    pub arm_rows: u64,
}

/// Writes the `solve` line (with its newline) of one step.
pub fn write_solve<W: fmt::Write>(w: &mut W, s: &SolveRecord<'_>) -> fmt::Result {
    writeln!(
        w,
        "solve {} {} {} {:x} {:x}",
        s.controller, s.frame, s.iterations, s.active, s.arm_rows
    )
}

/// One parsed line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Line<'a> {
    /// The frame sequence the run replayed.
    Frames {
        /// Number of frames.
        count: usize,
        /// Their [`fingerprint`](crate::frames::fingerprint).
        fingerprint: u32,
    },
    /// The instruction counter's check: a block of `executed` `nop`s
    /// counted as `measured` instructions.
    Counter {
        /// Instructions the counter reported.
        measured: u32,
        /// `nop`s in the block.
        executed: u32,
    },
    /// A controller about to be replayed, and the size of its object
    /// (configuration and state) on the target.
    Controller {
        /// Registry name.
        name: &'a str,
        /// `size_of` the controller, bytes.
        size_bytes: usize,
    },
    /// One controller step.
    Step(StepRecord<'a>),
    /// What the dense solver did in the step before.
    Solve(SolveRecord<'a>),
    /// The deepest the firmware's stack went, from its top, bytes.
    Stack {
        /// Bytes.
        peak_bytes: u32,
    },
    /// The run completed.
    Done,
}

/// One controller step, as recorded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRecord<'a> {
    /// The controller's registry name.
    pub controller: &'a str,
    /// Frame index.
    pub frame: usize,
    /// What the firmware measured.
    pub metrics: Metrics,
    /// What the step returned.
    pub outcome: Outcome<'a>,
}

/// A step's result, as recorded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome<'a> {
    /// A command.
    Command {
        /// [`Status::as_str`](apm_core::Status::as_str).
        status: &'a str,
        /// The [`FIELDS`].
        values: [f64; FIELD_COUNT],
    },
    /// A [`StepError`], as [`rejection`] names it.
    Rejected {
        /// The variant.
        kind: &'a str,
        /// The offending value, where the variant has one.
        value: Option<f64>,
        /// The field.
        field: &'a str,
    },
}

impl<'a> StepRecord<'a> {
    /// The record of a step's result, in `f64` (exact for `f32` and `f64`).
    pub fn from_outcome<T: Real + Into<f64>>(
        controller: &'a str,
        frame: usize,
        metrics: Metrics,
        outcome: &Result<Command<T>, StepError<T>>,
    ) -> Self {
        let outcome = match outcome {
            Ok(c) => Outcome::Command {
                status: c.status.as_str(),
                values: command_values(c).map(Into::into),
            },
            Err(e) => {
                let (kind, value, field) = rejection(e);
                Outcome::Rejected {
                    kind,
                    value: value.map(Into::into),
                    field,
                }
            }
        };
        Self {
            controller,
            frame,
            metrics,
            outcome,
        }
    }
}

/// Why a line did not parse; carries the offending text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParseError<'a> {
    /// The first word is none of `frames`, `counter`, `controller`,
    /// `step`, `solve`, `stack`, `done`.
    UnknownLine(&'a str),
    /// The line ended before `what`.
    Missing {
        /// What was expected.
        what: &'static str,
    },
    /// `token` is not a valid `what`.
    Bad {
        /// What was expected.
        what: &'static str,
        /// The token.
        token: &'a str,
    },
    /// Tokens after the end of the record.
    Trailing(&'a str),
}

impl fmt::Display for ParseError<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseError::UnknownLine(w) => write!(f, "unknown line kind '{w}'"),
            ParseError::Missing { what } => write!(f, "line ends before {what}"),
            ParseError::Bad { what, token } => write!(f, "'{token}' is not a valid {what}"),
            ParseError::Trailing(t) => write!(f, "unexpected '{t}' after the record"),
        }
    }
}

impl core::error::Error for ParseError<'_> {}

/// Parses one line (without its newline).
pub fn parse_line(line: &str) -> Result<Line<'_>, ParseError<'_>> {
    let mut t = Tokens(line.trim_end_matches('\r'));
    let parsed = match t.next("the line kind")? {
        "frames" => Line::Frames {
            count: t.parse("frame count")?,
            fingerprint: {
                let tok = t.next("fingerprint")?;
                u32::from_str_radix(tok, 16).map_err(|_| ParseError::Bad {
                    what: "fingerprint (hex)",
                    token: tok,
                })?
            },
        },
        "counter" => Line::Counter {
            measured: t.parse("measured instructions")?,
            executed: t.parse("executed nops")?,
        },
        "step" => {
            let controller = t.next("controller")?;
            let frame = t.parse("frame index")?;
            let metrics = Metrics {
                instructions: t.metric("instructions")?,
                stack_bytes: t.metric("stack bytes")?,
            };
            let status = t.next("status")?;
            let outcome = if status == "rejected" {
                let kind = t.next("rejection kind")?;
                let value = match t.next("rejected value")? {
                    "-" => None,
                    tok => Some(number(tok, "rejected value")?),
                };
                let field = t.rest();
                if field.is_empty() {
                    return Err(ParseError::Missing {
                        what: "rejected field",
                    });
                }
                Outcome::Rejected { kind, value, field }
            } else {
                let mut values = [0.0; FIELD_COUNT];
                for (v, name) in values.iter_mut().zip(FIELDS) {
                    *v = t.parse(name)?;
                }
                Outcome::Command { status, values }
            };
            Line::Step(StepRecord {
                controller,
                frame,
                metrics,
                outcome,
            })
        }
        "solve" => Line::Solve(SolveRecord {
            controller: t.next("controller")?,
            frame: t.parse("frame index")?,
            iterations: t.parse("iterations")?,
            active: {
                let tok = t.next("active set")?;
                u16::from_str_radix(tok, 16).map_err(|_| ParseError::Bad {
                    what: "active set (hex)",
                    token: tok,
                })?
            },
            arm_rows: {
                let tok = t.next("arm rows")?;
                u64::from_str_radix(tok, 16).map_err(|_| ParseError::Bad {
                    what: "arm rows (hex)",
                    token: tok,
                })?
            },
        }),
        "controller" => Line::Controller {
            name: t.next("controller name")?,
            size_bytes: t.parse("controller size")?,
        },
        "stack" => Line::Stack {
            peak_bytes: t.parse("stack peak")?,
        },
        "done" => Line::Done,
        other => return Err(ParseError::UnknownLine(other)),
    };
    match t.rest() {
        "" => Ok(parsed),
        extra => Err(ParseError::Trailing(extra)),
    }
}

fn number<'a>(tok: &'a str, what: &'static str) -> Result<f64, ParseError<'a>> {
    tok.parse()
        .map_err(|_| ParseError::Bad { what, token: tok })
}

/// Space-separated tokens of a line, consumed from the front.
struct Tokens<'a>(&'a str);

impl<'a> Tokens<'a> {
    fn next(&mut self, what: &'static str) -> Result<&'a str, ParseError<'a>> {
        let s = self.0.trim_start_matches(' ');
        if s.is_empty() {
            return Err(ParseError::Missing { what });
        }
        let end = s.find(' ').unwrap_or(s.len());
        let (tok, rest) = s.split_at(end);
        self.0 = rest;
        Ok(tok)
    }

    fn parse<N: core::str::FromStr>(&mut self, what: &'static str) -> Result<N, ParseError<'a>> {
        let tok = self.next(what)?;
        tok.parse()
            .map_err(|_| ParseError::Bad { what, token: tok })
    }

    fn metric(&mut self, what: &'static str) -> Result<Option<u32>, ParseError<'a>> {
        match self.next(what)? {
            "-" => Ok(None),
            tok => tok
                .parse()
                .map(Some)
                .map_err(|_| ParseError::Bad { what, token: tok }),
        }
    }

    /// Everything left, without the separating spaces.
    fn rest(&mut self) -> &'a str {
        let s = self.0.trim_matches(' ');
        self.0 = "";
        s
    }
}
