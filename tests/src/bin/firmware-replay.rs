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
//! `apm_replay::compare::TOLERANCE`. It then prints the instructions and
//! stack per step the firmware measured, and the largest deviation per
//! field. `scripts/firmware-check` runs it on the output of QEMU.

use apm_core::Real;
use apm_replay::compare::{Comparison, TOLERANCE};
use apm_replay::controllers::{replay_all, NAMES};
use apm_replay::frames::{fingerprint, Frame, FRAME_COUNT};
use apm_replay::record::{parse_line, write_step, Line, Metrics, Outcome, StepRecord, FIELDS};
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

    let mut comparison = Comparison::new(TOLERANCE);
    let mut disagree = 0;
    for (h, f) in host.iter().zip(&steps) {
        let controller = NAMES.iter().position(|n| *n == h.controller).unwrap_or(0);
        if let Err(m) = comparison.check(controller, h, f) {
            disagree += 1;
            if disagree <= 20 {
                say!("MISMATCH {m}");
            }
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
    say!("{}", deviation_table(&comparison));
    if disagree > 0 {
        return Err(CheckError::Disagree {
            count: disagree,
            total: host.len(),
        });
    }
    say!(
        "firmware-replay: all {} steps agree with the host's f64 run \
         ({} rejected by both); largest deviation {:.1} % of its allowance",
        comparison.steps,
        comparison.rejected,
        100.0 * comparison.worst_share()
    );
    Ok(())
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

/// Nearest-rank percentile `p` (0-100] of sorted `xs`.
fn percentile(sorted: &[u32], p: usize) -> u32 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = (p * sorted.len()).div_ceil(100).max(1);
    sorted[rank - 1]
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
        percentile(&accepted, 50),
        percentile(&accepted, 99),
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
