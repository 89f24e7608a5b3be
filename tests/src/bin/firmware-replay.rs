//! The host's side of the firmware example (`firmware/`).
//!
//! ```text
//! firmware-replay reference [--f32]   the host's run, printed as the firmware prints its own
//! firmware-replay compare FILE        FILE (the firmware's output, `-` for stdin) against the
//!                                     host's f64 run; exit 1 on any disagreement
//! ```
//!
//! `compare` checks that the firmware replayed the same frames (count and
//! fingerprint), that its instruction counter counted its block of `nop`s
//! exactly, that it completed (`done`), and that every step agrees with the
//! host's `f64` step: same status or rejection, every value within
//! `apm_replay::compare::TOLERANCE`. For `qp-dense` it also requires every
//! step, and every `solve` line (iterations, active set, active arm rows),
//! to equal the host's own `f32` run bit for bit. It then prints the
//! instructions and stack per step the firmware measured, `qp-dense`'s
//! iterations per step, the frames where `f32` conditioning changed
//! `qp-dense`'s active set against `f64` (and how far apart the commands
//! are on the others), and the largest deviation per field.
//! `scripts/firmware-check` runs it on the output of QEMU.

use apm_core::Real;
use apm_qp_admittance::embedded::EmbeddedTrace;
use apm_replay::compare::{Comparison, TOLERANCE};
use apm_replay::controllers::{index_of, replay_all, replay_qp_dense, NAMES, QP_DENSE};
use apm_replay::frames::{fingerprint, Frame, FRAME_COUNT};
use apm_replay::record::{
    nearest_rank, parse_line, write_step, Line, Metrics, Outcome, SolveRecord, StepRecord, FIELDS,
};
use std::fmt::{Display, Write as _};
use std::io::Read as _;
use std::process::ExitCode;

/// Prints a line to stdout, ignoring a closed stdout (`| head`): the exit
/// status still tells the outcome.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

/// Why a check failed.
#[derive(Debug, thiserror::Error)]
enum CheckError {
    #[error("usage: firmware-replay reference [--f32] | firmware-replay compare FILE")]
    Usage,
    #[error("reading {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("line {line} of the firmware's output: {reason}: '{text}'")]
    Parse {
        line: usize,
        reason: String,
        text: String,
    },
    #[error("the firmware's output has no '{0}' line")]
    MissingLine(&'static str),
    #[error(
        "the firmware replayed {firmware_count} frames with fingerprint {firmware_fingerprint:08x}, \
         the host {host_count} with {host_fingerprint:08x}"
    )]
    Frames {
        firmware_count: usize,
        firmware_fingerprint: u32,
        host_count: usize,
        host_fingerprint: u32,
    },
    #[error("the instruction counter counted {measured} instructions for {executed} nops")]
    Counter { measured: u32, executed: u32 },
    #[error("the firmware recorded {firmware} steps, the host made {host}")]
    StepCount { firmware: usize, host: usize },
    #[error("a step has no instruction count or stack depth: {0}")]
    NoMetrics(String),
    #[error("building the host's controllers: {0}")]
    Build(String),
    #[error("{count} of {total} steps disagree with the host's f64 run")]
    Disagree { count: usize, total: usize },
    #[error(
        "{QP_DENSE}: {count} of {total} firmware steps or solve lines differ from the host's \
         f32 run (first at frame {first})"
    )]
    NotBitIdentical {
        count: usize,
        total: usize,
        first: usize,
    },
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let result = match args.as_slice() {
        ["reference"] => reference(Frame::to_f64),
        ["reference", "--f32"] => reference(|f: &Frame<f32>| *f),
        ["compare", path] => compare(path),
        _ => Err(CheckError::Usage),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("firmware-replay: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The host's run in the firmware's format (no counter line, `-` metrics).
fn reference<T: Real + Display>(
    convert: impl Fn(&Frame<f32>) -> Frame<T>,
) -> Result<(), CheckError> {
    let mut text = format!("frames {FRAME_COUNT} {:08x}\n", fingerprint());
    replay_all(convert, |name, frame, outcome| {
        // Writing to a String cannot fail.
        let _ = write_step(&mut text, name, frame, Metrics::default(), outcome);
    })
    .map_err(|e| CheckError::Build(e.to_string()))?;
    text.push_str("done\n");
    say!("{}", text.trim_end());
    Ok(())
}

/// The host's f64 records, in the firmware's order.
fn host_records() -> Result<Vec<StepRecord<'static>>, CheckError> {
    let mut records = Vec::with_capacity(NAMES.len() * FRAME_COUNT);
    replay_all(Frame::to_f64, |name, frame, outcome| {
        records.push(StepRecord::from_outcome(
            name,
            frame,
            Metrics::default(),
            outcome,
        ))
    })
    .map_err(|e| CheckError::Build(e.to_string()))?;
    Ok(records)
}

fn compare(path: &str) -> Result<(), CheckError> {
    let text = read(path)?;
    let mut frames = None;
    let mut counter = None;
    let mut stack_peak = None;
    let mut sizes = Vec::new();
    let mut done = false;
    let mut steps = Vec::new();
    let mut solves = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let parsed = parse_line(line).map_err(|e| CheckError::Parse {
            line: i + 1,
            reason: e.to_string(),
            text: line.to_string(),
        })?;
        match parsed {
            Line::Frames { count, fingerprint } => frames = Some((count, fingerprint)),
            Line::Counter { measured, executed } => counter = Some((measured, executed)),
            Line::Controller { name, size_bytes } => sizes.push((name, size_bytes)),
            Line::Step(s) => steps.push(s),
            Line::Solve(s) => solves.push(s),
            Line::Stack { peak_bytes } => stack_peak = Some(peak_bytes),
            Line::Done => done = true,
        }
    }
    let (count, firmware_fingerprint) = frames.ok_or(CheckError::MissingLine("frames"))?;
    if count != FRAME_COUNT || firmware_fingerprint != fingerprint() {
        return Err(CheckError::Frames {
            firmware_count: count,
            firmware_fingerprint,
            host_count: FRAME_COUNT,
            host_fingerprint: fingerprint(),
        });
    }
    let (measured, executed) = counter.ok_or(CheckError::MissingLine("counter"))?;
    if measured != executed {
        return Err(CheckError::Counter { measured, executed });
    }
    let stack_peak = stack_peak.ok_or(CheckError::MissingLine("stack"))?;
    if !done {
        return Err(CheckError::MissingLine("done"));
    }
    let host = host_records()?;
    if host.len() != steps.len() {
        return Err(CheckError::StepCount {
            firmware: steps.len(),
            host: host.len(),
        });
    }
    say!(
        "frames: {count}, fingerprint {firmware_fingerprint:08x} on both; \
         instruction counter: {executed} nops counted as {measured}"
    );

    // qp-dense's frames where f32 changed the active set against f64 are
    // shown, not failed; nor, after one, are its steps until one agrees
    // with f64 again (the arm command is state: the next steps start from
    // another previous pose).
    let qp = qp_dense_checks(&steps, &solves)?;
    let mut comparison = Comparison::new(TOLERANCE);
    let mut disagree = 0;
    let mut downstream = Vec::new();
    let mut diverged = false;
    for (h, f) in host.iter().zip(&steps) {
        let controller = NAMES.iter().position(|n| *n == h.controller).unwrap_or(0);
        let changed = h.controller == QP_DENSE && qp.changed.contains(&h.frame);
        match comparison.check(controller, h, f) {
            // A rejection (both rejected) says nothing about the state.
            Ok(()) if h.controller == QP_DENSE && !changed => {
                if matches!(h.outcome, Outcome::Command { .. }) {
                    diverged = false;
                }
            }
            Ok(()) => {}
            Err(_) if changed => diverged = true,
            Err(_) if h.controller == QP_DENSE && diverged => downstream.push(h.frame),
            Err(m) => {
                disagree += 1;
                if disagree <= 20 {
                    say!("MISMATCH {m}");
                }
            }
        }
        if changed {
            diverged = true;
        }
    }
    for name in NAMES {
        say!("{}", metrics_summary(name, &steps)?);
    }
    for (name, bytes) in &sizes {
        say!("{name}: the controller object takes {bytes} bytes on the target");
    }
    say!("stack: the firmware's peak, from the top of RAM, {stack_peak} bytes");
    let (identical, total) = identical_to_host_f32(&steps)?;
    say!("bit for bit: {identical} of {total} firmware steps equal the host's f32 run");
    say!("{}", qp.report);
    say!(
        "{QP_DENSE}: {} steps after an active-set change outside the f64 tolerance (not failed; \
         the arm state had diverged){}{}",
        downstream.len(),
        if downstream.is_empty() {
            ""
        } else {
            ": frames "
        },
        frame_ranges(&downstream)
    );
    let mut qp_comparison = Comparison::new(TOLERANCE);
    for (h, f) in host.iter().zip(&steps) {
        if h.controller == QP_DENSE {
            // Disagreements were counted above; this is qp-dense's own worst.
            let _ = qp_comparison.check(index_of(QP_DENSE).unwrap_or(0), h, f);
        }
    }
    say!(
        "{QP_DENSE}: largest deviation from the host's f64 run {:.1} % of its allowance ({})",
        100.0 * qp_comparison.worst_share(),
        worst_field(&qp_comparison)
    );
    say!("{}", deviation_table(&comparison));
    if let Some(e) = qp.failure {
        return Err(e);
    }
    if disagree > 0 {
        return Err(CheckError::Disagree {
            count: disagree,
            total: host.len(),
        });
    }
    say!(
        "firmware-replay: {} of {} steps agree with the host's f64 run ({} rejected by both), \
         the other {} are {QP_DENSE}'s shown above; largest deviation {:.1} % of its allowance",
        comparison.steps,
        host.len(),
        comparison.rejected,
        host.len() - comparison.steps,
        100.0 * comparison.worst_share()
    );
    Ok(())
}

/// The field where `c`'s share of the allowance peaked, with its deviation.
fn worst_field(c: &Comparison) -> String {
    let (i, w) = c
        .worst
        .iter()
        .enumerate()
        .fold((0, c.worst[0]), |best, (i, w)| {
            if w.share > best.1.share {
                (i, *w)
            } else {
                best
            }
        });
    let frame = w.at.map_or(String::from("-"), |(_, f)| f.to_string());
    format!("{} at frame {frame}, |dev| {:.3e}", FIELDS[i], w.deviation)
}

/// What [`qp_dense_checks`] found.
struct QpChecks {
    report: String,
    failure: Option<CheckError>,
    /// Frames where f32 changed the active set against f64.
    changed: Vec<usize>,
}

/// `3, 4, 5, 9` as `3-5, 9`.
fn frame_ranges(frames: &[usize]) -> String {
    let mut out = Vec::new();
    let mut i = 0;
    while i < frames.len() {
        let mut j = i;
        while j + 1 < frames.len() && frames[j + 1] == frames[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            frames[i].to_string()
        } else {
            format!("{}-{}", frames[i], frames[j])
        });
        i = j + 1;
    }
    out.join(", ")
}

/// One qp-dense step of a host run: its record and its solver trace.
type HostQpStep<T> = (StepRecord<'static>, EmbeddedTrace<T>);

fn host_qp_run<T: Real + Into<f64>>(
    convert: impl Fn(&Frame<f32>) -> Frame<T>,
) -> Result<Vec<HostQpStep<T>>, CheckError> {
    let mut out = Vec::with_capacity(FRAME_COUNT);
    replay_qp_dense(convert, |frame, outcome, trace| {
        out.push((
            StepRecord::from_outcome(QP_DENSE, frame, Metrics::default(), outcome),
            *trace,
        ))
    })
    .map_err(|e| CheckError::Build(e.to_string()))?;
    Ok(out)
}

/// The solver's view of a trace, as the firmware prints it.
fn solve_of<T>(frame: usize, t: &EmbeddedTrace<T>) -> SolveRecord<'static> {
    SolveRecord {
        controller: QP_DENSE,
        frame,
        iterations: t.iterations,
        active: t.active,
        arm_rows: t.arm_active_mask(),
    }
}

/// qp-dense: the firmware's steps and solve lines against the host's f32
/// run (required bit for bit), its iterations per step, and the frames
/// where f32 changed the active set against f64.
fn qp_dense_checks(
    steps: &[StepRecord<'_>],
    solves: &[SolveRecord<'_>],
) -> Result<QpChecks, CheckError> {
    let narrow = host_qp_run(|f: &Frame<f32>| *f)?;
    let wide = host_qp_run(Frame::to_f64)?;
    let firmware: Vec<&StepRecord<'_>> =
        steps.iter().filter(|s| s.controller == QP_DENSE).collect();
    let bits = |v: f64| (v as f32).to_bits();
    let same_step = |h: &StepRecord<'_>, f: &StepRecord<'_>| {
        h.frame == f.frame
            && match (&h.outcome, &f.outcome) {
                (
                    Outcome::Command {
                        status: hs,
                        values: hv,
                    },
                    Outcome::Command {
                        status: fs,
                        values: fv,
                    },
                ) => hs == fs && hv.iter().zip(fv).all(|(a, b)| bits(*a) == bits(*b)),
                (
                    Outcome::Rejected {
                        kind: hk,
                        value: hv,
                        field: hf,
                    },
                    Outcome::Rejected {
                        kind: fk,
                        value: fv,
                        field: ff,
                    },
                ) => hk == fk && hf == ff && hv.map(bits) == fv.map(bits),
                _ => false,
            }
    };
    // Host solve lines of the accepted steps, in order.
    let host_solves: Vec<SolveRecord<'static>> = narrow
        .iter()
        .filter(|(r, _)| matches!(r.outcome, Outcome::Command { .. }))
        .map(|(r, t)| solve_of(r.frame, t))
        .collect();
    let mut differ = 0;
    let mut first = None;
    let total = narrow.len() + host_solves.len();
    if firmware.len() != narrow.len() || solves.len() != host_solves.len() {
        differ = total;
        first = Some(0);
    } else {
        for ((h, _), f) in narrow.iter().zip(&firmware) {
            if !same_step(h, f) {
                differ += 1;
                first.get_or_insert(h.frame);
            }
        }
        for (h, f) in host_solves.iter().zip(solves) {
            if h != f {
                differ += 1;
                first.get_or_insert(h.frame);
            }
        }
    }
    let mut iterations: Vec<u32> = solves.iter().map(|s| s.iterations).collect();
    iterations.sort_unstable();
    let mut report =
        format!(
        "{QP_DENSE}: {} of {total} steps and solve lines equal the host's f32 run bit for bit; \
         iterations per step median {}, max {} ({} accepted steps, {} with a solve)",
        total - differ,
        nearest_rank(&iterations, 50),
        iterations.last().copied().unwrap_or(0),
        solves.len(),
        narrow.iter().filter(|(_, t)| t.solved.0 || t.solved.1).count(),
    );
    // f32 against f64: same active set (command bits, arm rows, blocks
    // solved, fallback), and the largest relative command difference where
    // it is the same.
    let mut changed = Vec::new();
    let mut shown = Vec::new();
    let mut worst_rel = 0.0f64;
    let mut after_change = false;
    for ((n, tn), (w, tw)) in narrow.iter().zip(&wide) {
        let (Outcome::Command { values: vn, .. }, Outcome::Command { values: vw, .. }) =
            (&n.outcome, &w.outcome)
        else {
            continue;
        };
        let same = tn.active == tw.active
            && tn.arm_active_mask() == tw.arm_active_mask()
            && tn.solved == tw.solved
            && tn.failure.is_some() == tw.failure.is_some();
        if same && !after_change {
            worst_rel = worst_rel.max(relative_difference(vn, vw));
        } else if !same {
            after_change = true;
            changed.push(n.frame);
            shown.push(format!(
                "frame {} (f32: active {:x} arm rows {:x}{}; f64: active {:x} arm rows {:x}{})",
                n.frame,
                tn.active,
                tn.arm_active_mask(),
                if tn.failure.is_some() {
                    ", fallback"
                } else {
                    ""
                },
                tw.active,
                tw.arm_active_mask(),
                if tw.failure.is_some() {
                    ", fallback"
                } else {
                    ""
                }
            ));
        }
    }
    let _ = write!(
        report,
        "\n{QP_DENSE}: f32 against f64: the active set changed on {} frames{}{}; \
         before the first, the commands agree to {worst_rel:.2e} (relative above one unit, \
         absolute below)",
        changed.len(),
        if shown.is_empty() { "" } else { ": " },
        shown.join(", ")
    );
    let failure = (differ > 0).then(|| CheckError::NotBitIdentical {
        count: differ,
        total,
        first: first.unwrap_or(0),
    });
    Ok(QpChecks {
        report,
        failure,
        changed,
    })
}

/// The largest `|a − b| / max(|b|, 1)` over the command fields: relative
/// for values of at least one unit (thrusts, forces), absolute for the
/// small ones (angles near zero, references near the origin), where a
/// relative difference means nothing.
fn relative_difference(a: &[f64; 20], b: &[f64; 20]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}

/// How many firmware steps equal the host's `f32` run bit for bit (same
/// outcome, every value the same `f32`): not required, but it tells a
/// precision effect (the `f64` comparison) from a target effect.
fn identical_to_host_f32(steps: &[StepRecord<'_>]) -> Result<(usize, usize), CheckError> {
    let mut host = Vec::with_capacity(steps.len());
    replay_all(
        |f: &Frame<f32>| *f,
        |name, frame, outcome| {
            host.push(StepRecord::from_outcome(
                name,
                frame,
                Metrics::default(),
                outcome,
            ))
        },
    )
    .map_err(|e| CheckError::Build(e.to_string()))?;
    // The firmware's decimals parse to the nearest f64; rounding that to
    // f32 gives back the f32 it printed.
    let bits = |v: f64| (v as f32).to_bits();
    let same = |h: &StepRecord<'_>, f: &StepRecord<'_>| match (&h.outcome, &f.outcome) {
        (
            Outcome::Command {
                status: hs,
                values: hv,
            },
            Outcome::Command {
                status: fs,
                values: fv,
            },
        ) => hs == fs && hv.iter().zip(fv).all(|(a, b)| bits(*a) == bits(*b)),
        (
            Outcome::Rejected {
                kind: hk,
                value: hv,
                field: hf,
            },
            Outcome::Rejected {
                kind: fk,
                value: fv,
                field: ff,
            },
        ) => hk == fk && hf == ff && hv.map(bits) == fv.map(bits),
        _ => false,
    };
    let identical = host
        .iter()
        .zip(steps)
        .filter(|(h, f)| h.controller == f.controller && h.frame == f.frame && same(h, f))
        .count();
    Ok((identical, steps.len()))
}

fn read(path: &str) -> Result<String, CheckError> {
    let mut text = String::new();
    let result = if path == "-" {
        std::io::stdin().read_to_string(&mut text).map(|_| ())
    } else {
        std::fs::read_to_string(path).map(|t| text = t)
    };
    result.map_err(|source| CheckError::Read {
        path: path.to_string(),
        source,
    })?;
    Ok(text)
}

/// Instructions per step (accepted steps; rejected ones apart) and stack
/// per step, of one controller.
fn metrics_summary(name: &str, steps: &[StepRecord<'_>]) -> Result<String, CheckError> {
    let mut accepted = Vec::new();
    let mut rejected = Vec::new();
    let mut stack = 0;
    for s in steps.iter().filter(|s| s.controller == name) {
        let (Some(insns), Some(bytes)) = (s.metrics.instructions, s.metrics.stack_bytes) else {
            return Err(CheckError::NoMetrics(format!(
                "{} {}",
                s.controller, s.frame
            )));
        };
        stack = stack.max(bytes);
        match s.outcome {
            Outcome::Command { .. } => accepted.push(insns),
            Outcome::Rejected { .. } => rejected.push(insns),
        }
    }
    accepted.sort_unstable();
    rejected.sort_unstable();
    Ok(format!(
        "{name}: {} commands, instructions per step median {}, p99 {}, max {}; \
         {} rejected steps, max {}; stack per step max {stack} bytes",
        accepted.len(),
        nearest_rank(&accepted, 50),
        nearest_rank(&accepted, 99),
        accepted.last().copied().unwrap_or(0),
        rejected.len(),
        rejected.last().copied().unwrap_or(0),
    ))
}

fn deviation_table(c: &Comparison) -> String {
    let t = c.tolerance();
    let mut s = format!(
        "{:<26} {:>11} {:>11} {:>10}  where\n",
        "field", "max |dev|", "abs. tol.", "max share"
    );
    for (i, w) in c.worst.iter().enumerate() {
        let at =
            w.at.map(|(ctrl, frame)| format!("{} frame {frame}", NAMES[ctrl]))
                .unwrap_or_default();
        let _ = writeln!(
            s,
            "{:<26} {:>11.3e} {:>11.1e} {:>9.2}%  {at}",
            FIELDS[i],
            w.deviation,
            t.absolute[i],
            100.0 * w.share
        );
    }
    let _ = write!(s, "relative tolerance {:e}", t.relative);
    s
}
