//! The safety contract, checked frame by frame over
//! every registered controller at once: the harness of the bounded property
//! test and of the cargo-fuzz targets.
//!
//! For each frame, [`Lockstep::feed`] holds every controller to:
//!
//! 1. **The output invariant.** An accepted command (any status) passes the
//!    controller's own `command_limits().check`, and an output error
//!    (`NonFiniteOutput`, `UnsafeOutput`) never occurs: it would mean a
//!    defect on input the controller accepted as valid.
//! 2. **A rejection changes nothing.** Each controller runs as two
//!    instances built alike: A gets every frame, B only those A accepted.
//!    Every command of A must be bit-identical to B's for the same frame,
//!    which is a black-box proof that no rejected frame touched A's state
//!    (a boxed controller has no `Clone` or `PartialEq`).
//! 3. **Invalid input is rejected alike.** The controllers that reject a
//!    frame as invalid input (`NonFinite`, `NonUnitQuaternion`, `TimeStep`,
//!    `OutOfRange`) are all or none, and they name the same kind and field.
//!    The one documented exception, narrowly: `px4-cascade` honours PX4's
//!    "NaN setpoint = not controlled", so when every other controller
//!    refuses a NaN in the setpoint's position, velocity, acceleration or
//!    yaw (the first invalid field they find), px4-cascade may accept the
//!    frame or refuse it for another reason (its own pairing rules).

use crate::frames::Frame;
use apm_core::safety::CommandLimits;
use apm_core::{Command, Status, StepError};
use apm_sim::registry::{self, BoxedController, BuildError, BuildOptions};
use std::fmt;

/// The controller that gives a NaN setpoint field a meaning (PX4's "not
/// controlled"), the one exception to "rejected alike".
pub const NAN_SETPOINT_CONTROLLER: &str = "px4-cascade";

/// The setpoint fields whose NaN `px4-cascade` reads as "not controlled"
/// (as the other controllers name them when they refuse it).
pub const NAN_SETPOINT_FIELDS: [&str; 4] = [
    "setpoint.position_world",
    "setpoint.velocity_world",
    "setpoint.acceleration_world",
    "setpoint.yaw",
];

/// The kinds of rejected input, in the order of [`InputCounts`].
pub const INPUT_ERROR_KINDS: [&str; 4] = ["non-finite", "non-unit-q", "time-step", "out-of-range"];

/// The statuses of an accepted command, in the order of [`InputCounts`].
pub const STATUSES: [Status; 5] = [
    Status::Nominal,
    Status::Saturated,
    Status::ArmHeld,
    Status::Constrained,
    Status::Fallback,
];

/// A broken contract: the controller, what broke, and the values involved.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Violation {
    /// An accepted command fails `command_limits().check`.
    #[error("{controller}: accepted command breaks the invariant ({error}): {command:?}")]
    Invariant {
        /// The controller.
        controller: &'static str,
        /// What the check found.
        error: StepError<f64>,
        /// The command.
        command: Box<Command<f64>>,
    },
    /// An output error: a defect on input the controller accepted as valid.
    #[error("{controller}: output error on accepted input: {error}")]
    OutputError {
        /// The controller.
        controller: &'static str,
        /// The error.
        error: StepError<f64>,
    },
    /// The twin that never saw the rejected frames answers differently.
    #[error("{controller}: a rejected frame changed the state: A gave {a:?}, its twin B {b:?}")]
    StateChanged {
        /// The controller.
        controller: &'static str,
        /// A's command.
        a: Box<Command<f64>>,
        /// B's result for the same frame.
        b: Box<Result<Command<f64>, StepError<f64>>>,
    },
    /// Some controllers reject the frame as invalid input, others accept it.
    #[error("rejected by {rejected:?}, accepted by {accepted:?}")]
    NotRejectedAlike {
        /// The controllers that rejected it, with their errors.
        rejected: Vec<(&'static str, StepError<f64>)>,
        /// Those that accepted it.
        accepted: Vec<&'static str>,
    },
    /// Two controllers reject the frame for different reasons.
    #[error("{controller} rejects with {error}, {first} with {first_error}")]
    RejectedDifferently {
        /// The controller that disagrees.
        controller: &'static str,
        /// Its error.
        error: StepError<f64>,
        /// The first controller that rejected the frame.
        first: &'static str,
        /// Its error.
        first_error: StepError<f64>,
    },
}

/// Accepted commands per status and rejections per kind, for one
/// controller.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InputCounts {
    /// Frames stepped.
    pub frames: u64,
    /// Accepted, per status in the order of [`STATUSES`].
    pub accepted: [u64; 5],
    /// Rejected, per kind in the order of [`INPUT_ERROR_KINDS`].
    pub rejected: [u64; 4],
    /// Frames `px4-cascade` accepted under its NaN-setpoint exception.
    pub nan_setpoint_accepted: u64,
}

impl InputCounts {
    /// Accepted frames, any status.
    pub fn accepted_total(&self) -> u64 {
        self.accepted.iter().sum()
    }

    /// Rejected frames, any kind.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// Adds `other` to `self`.
    pub fn add(&mut self, other: &InputCounts) {
        self.frames += other.frames;
        for i in 0..5 {
            self.accepted[i] += other.accepted[i];
        }
        for i in 0..4 {
            self.rejected[i] += other.rejected[i];
        }
        self.nan_setpoint_accepted += other.nan_setpoint_accepted;
    }
}

/// The kind index of an input error ([`INPUT_ERROR_KINDS`]), or `None` for
/// an output error.
pub fn input_error_kind(e: &StepError<f64>) -> Option<usize> {
    match e {
        StepError::NonFinite { .. } => Some(0),
        StepError::NonUnitQuaternion { .. } => Some(1),
        StepError::TimeStep { .. } => Some(2),
        StepError::OutOfRange { .. } => Some(3),
        _ => None,
    }
}

/// The field an input error names, if any.
fn error_field(e: &StepError<f64>) -> Option<&'static str> {
    match e {
        StepError::NonFinite { field, .. } | StepError::OutOfRange { field, .. } => Some(field),
        _ => None,
    }
}

/// Whether `e` is a NaN in one of [`NAN_SETPOINT_FIELDS`]: what every other
/// controller reports where px4-cascade may read "not controlled".
pub fn is_nan_setpoint_error(e: &StepError<f64>) -> bool {
    matches!(e, StepError::NonFinite { field, value }
        if value.is_nan() && NAN_SETPOINT_FIELDS.contains(field))
}

fn status_index(s: Status) -> usize {
    STATUSES.iter().position(|&x| x == s).unwrap_or(0)
}

/// Every float of a command, as bits, with its status and active set: two
/// commands are the same command when these are equal (`PartialEq` on
/// floats would call `-0 == 0` and `NaN != NaN`).
pub fn command_bits(c: &Command<f64>) -> (Status, u16, [u64; 29]) {
    let mut out = [0u64; 29];
    let values = [c.thrust_n, c.reference_yaw]
        .into_iter()
        .chain(c.attitude_rpy)
        .chain(c.thrust_vector_world.iter().copied())
        .chain(c.reference_position_world.iter().copied())
        .chain(c.reference_velocity_world.iter().copied())
        .chain(c.force_estimate_world.iter().copied())
        .chain(c.torque_estimate_world.iter().copied())
        .chain([c.arm_pose.z_e, c.arm_pose.theta_e, c.arm_pose.psi_e])
        .chain(c.servo_angles_rad)
        .chain(c.torque_caps_nm);
    for (slot, v) in out.iter_mut().zip(values) {
        *slot = v.to_bits();
    }
    (c.status, c.active.0, out)
}

/// One registered controller as two twins and its counts.
struct Lane {
    name: &'static str,
    a: BoxedController,
    b: BoxedController,
    limits: CommandLimits<f64>,
    counts: InputCounts,
}

/// Every registered controller, each as an A/B pair (module doc).
pub struct Lockstep {
    lanes: Vec<Lane>,
    results: Vec<Result<Command<f64>, StepError<f64>>>,
}

impl fmt::Debug for Lockstep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Lockstep")
            .field("controllers", &self.names())
            .finish()
    }
}

impl Lockstep {
    /// Every entry of the registry, built with its defaults.
    pub fn all() -> Result<Self, BuildError> {
        Self::new(registry::all())
    }

    /// The entries named in `names` (comma-separated; every entry when it
    /// is empty), built with their defaults; an unknown name is a
    /// [`BuildError::Config`] naming it.
    pub fn named(names: &str) -> Result<Self, BuildError> {
        let wanted: Vec<&str> = names
            .split(',')
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .collect();
        if let Some(unknown) = wanted.iter().find(|n| registry::find(n).is_none()) {
            return Err(BuildError::Config(Box::new(
                apm_sim::config_text::ConfigError::other(format!(
                    "unknown controller '{unknown}' (known: {})",
                    registry::names().join(", ")
                )),
            )));
        }
        let entries: Vec<&registry::Entry> = registry::all()
            .iter()
            .filter(|e| wanted.is_empty() || wanted.contains(&e.name))
            .collect();
        Self::from_entries(&entries)
    }

    /// The given entries, built with their defaults.
    pub fn new(entries: &[registry::Entry]) -> Result<Self, BuildError> {
        Self::from_entries(&entries.iter().collect::<Vec<_>>())
    }

    fn from_entries(entries: &[&registry::Entry]) -> Result<Self, BuildError> {
        let options = BuildOptions::default();
        let lanes = entries
            .iter()
            .map(|e| {
                let a = e.build(&options)?.controller;
                let b = e.build(&options)?.controller;
                Ok(Lane {
                    name: e.name,
                    limits: a.command_limits(),
                    a,
                    b,
                    counts: InputCounts::default(),
                })
            })
            .collect::<Result<Vec<_>, BuildError>>()?;
        Ok(Self {
            results: Vec::with_capacity(lanes.len()),
            lanes,
        })
    }

    /// The controllers' names, in registry order.
    pub fn names(&self) -> Vec<&'static str> {
        self.lanes.iter().map(|l| l.name).collect()
    }

    /// The counts so far, per controller in registry order.
    pub fn counts(&self) -> Vec<(&'static str, InputCounts)> {
        self.lanes.iter().map(|l| (l.name, l.counts)).collect()
    }

    /// Resets every controller (both twins; the counts are kept).
    pub fn reset(&mut self) {
        for l in &mut self.lanes {
            l.a.reset();
            l.b.reset();
        }
    }

    /// Steps every controller on `frame` and checks the module doc's three
    /// contracts; the first violation found is returned.
    pub fn feed(&mut self, frame: &Frame) -> Result<(), Violation> {
        let (m, sp, dt) = (&frame.measurements, &frame.setpoint, frame.dt_s);
        self.results.clear();
        for l in &mut self.lanes {
            let ra = l.a.step(m, sp, dt);
            l.counts.frames += 1;
            match &ra {
                Ok(cmd) => {
                    l.counts.accepted[status_index(cmd.status)] += 1;
                    if let Err(error) = l.limits.check(cmd) {
                        return Err(Violation::Invariant {
                            controller: l.name,
                            error,
                            command: Box::new(*cmd),
                        });
                    }
                    let rb = l.b.step(m, sp, dt);
                    if rb.as_ref().map(command_bits) != Ok(command_bits(cmd)) {
                        return Err(Violation::StateChanged {
                            controller: l.name,
                            a: Box::new(*cmd),
                            b: Box::new(rb),
                        });
                    }
                }
                Err(error) => match input_error_kind(error) {
                    Some(k) => l.counts.rejected[k] += 1,
                    None => {
                        return Err(Violation::OutputError {
                            controller: l.name,
                            error: *error,
                        })
                    }
                },
            }
            self.results.push(ra);
        }
        self.check_alike()
    }

    /// Contract 3 over the results of the last frame.
    fn check_alike(&mut self) -> Result<(), Violation> {
        let px4 = self
            .lanes
            .iter()
            .position(|l| l.name == NAN_SETPOINT_CONTROLLER);
        let is_px4 = |i: usize| px4 == Some(i);
        // The reference error: the first rejection of a controller that
        // gives NaN no meaning.
        let first = (0..self.lanes.len())
            .find_map(|i| match &self.results[i] {
                Err(e) if !is_px4(i) => Some((i, *e)),
                _ => None,
            })
            .or_else(|| {
                (0..self.lanes.len()).find_map(|i| self.results[i].as_ref().err().map(|e| (i, *e)))
            });
        let Some((first_i, first_error)) = first else {
            return Ok(());
        };
        let nan_exception = !is_px4(first_i) && is_nan_setpoint_error(&first_error);
        let key = |e: &StepError<f64>| (input_error_kind(e), error_field(e));
        let mut accepted = Vec::new();
        for (i, r) in self.results.iter().enumerate() {
            let exempt = nan_exception && is_px4(i);
            match r {
                Ok(_) if exempt => self.lanes[i].counts.nan_setpoint_accepted += 1,
                Ok(_) => accepted.push(self.lanes[i].name),
                Err(_) if exempt => {}
                Err(e) if key(e) != key(&first_error) => {
                    return Err(Violation::RejectedDifferently {
                        controller: self.lanes[i].name,
                        error: *e,
                        first: self.lanes[first_i].name,
                        first_error,
                    })
                }
                Err(_) => {}
            }
        }
        if accepted.is_empty() {
            Ok(())
        } else {
            Err(Violation::NotRejectedAlike {
                rejected: self
                    .results
                    .iter()
                    .zip(&self.lanes)
                    .filter_map(|(r, l)| r.as_ref().err().map(|e| (l.name, *e)))
                    .collect(),
                accepted,
            })
        }
    }
}

/// The counts as a table, one row per controller (the property test
/// prints it with `--nocapture`).
pub fn counts_table(counts: &[(&'static str, InputCounts)]) -> String {
    let mut out = format!(
        "{:<18} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10} {:>10} {:>10} {:>9}\n",
        "controller",
        "frames",
        "nominal",
        "saturated",
        "arm-held",
        "constr.",
        "fallback",
        "rej.total",
        INPUT_ERROR_KINDS[0],
        INPUT_ERROR_KINDS[1],
        INPUT_ERROR_KINDS[2],
        INPUT_ERROR_KINDS[3],
        "nan-sp-ok",
    );
    for (name, c) in counts {
        out += &format!(
            "{:<18} {:>10} {:>10} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10} {:>10} {:>10} {:>9}\n",
            name,
            c.frames,
            c.accepted[0],
            c.accepted[1],
            c.accepted[2],
            c.accepted[3],
            c.accepted[4],
            c.rejected_total(),
            c.rejected[0],
            c.rejected[1],
            c.rejected[2],
            c.rejected[3],
            c.nan_setpoint_accepted,
        );
    }
    out
}
