//! `apm bench-step --markdown [--firmware FILE]`: the step-cost table the
//! README keeps (`scripts/bench-table` writes it there), one row per
//! controller: the host's median, p99 and max (the per-step minimum over
//! `--passes`, else the single pass), the median's ratio to
//! `paper-compliant`'s, heap allocations per step, and, from the firmware's
//! own output (`scripts/firmware-check FILE` keeps it), the instructions the
//! Cortex-M4F took per step (median, p99, max) and the deepest stack of a
//! step, for the controllers the firmware runs.

use super::control::{BenchRow, CliError};
use apm_replay::record::{nearest_rank, parse_line, Line, Outcome};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// What the firmware measured for one controller over its frame sequence
/// (the accepted steps; a rejected step returns early and is not a step's
/// cost).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FirmwareCounts {
    /// Steps that returned a command.
    pub steps: usize,
    /// Instructions per step, median (nearest rank).
    pub median: u32,
    /// 99th percentile (nearest rank).
    pub p99: u32,
    /// Most instructions of a step.
    pub max: u32,
    /// Deepest stack of a step, bytes.
    pub stack_bytes: u32,
}

/// The per-controller counts of the firmware's output `text` (its record
/// lines, [`apm_replay::record`]); refuses a line that does not parse, a
/// step without counts, or an output with no step.
pub fn firmware_counts(text: &str) -> Result<BTreeMap<String, FirmwareCounts>, CliError> {
    let mut per: BTreeMap<String, (Vec<u32>, u32)> = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let parsed = parse_line(line)
            .map_err(|e| CliError::Other(format!("firmware output line {}: {e:?}", n + 1)))?;
        let Line::Step(step) = parsed else { continue };
        let (Some(instructions), Some(stack)) =
            (step.metrics.instructions, step.metrics.stack_bytes)
        else {
            return Err(CliError::Other(format!(
                "firmware output line {}: a step without instruction or stack counts \
                 (the host's record, not the firmware's?)",
                n + 1
            )));
        };
        let entry = per.entry(step.controller.to_string()).or_default();
        entry.1 = entry.1.max(stack);
        if matches!(step.outcome, Outcome::Command { .. }) {
            entry.0.push(instructions);
        }
    }
    if per.is_empty() {
        return Err(CliError::Other(
            "the firmware output holds no step (run scripts/firmware-check FILE to keep it)".into(),
        ));
    }
    Ok(per
        .into_iter()
        .map(|(name, (mut v, stack_bytes))| {
            v.sort_unstable();
            let counts = FirmwareCounts {
                steps: v.len(),
                median: nearest_rank(&v, 50),
                p99: nearest_rank(&v, 99),
                max: v.last().copied().unwrap_or(0),
                stack_bytes,
            };
            (name, counts)
        })
        .collect())
}

/// [`firmware_counts`] of the file at `path`.
pub fn read_firmware(path: &Path) -> Result<BTreeMap<String, FirmwareCounts>, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::Other(format!("firmware output {}: {e}", path.display())))?;
    firmware_counts(&text)
}

/// Why a controller has no firmware figures.
fn not_on_the_firmware(controller: &str) -> &'static str {
    match controller {
        "qp-clarabel" | "qp-osqp" => "needs std",
        _ => "not in the firmware",
    }
}

/// The Markdown table of `rows`, with the firmware's counts where given.
pub fn markdown(rows: &[BenchRow], firmware: Option<&BTreeMap<String, FirmwareCounts>>) -> String {
    let passes = rows
        .iter()
        .find_map(|r| r.repeat.as_ref().map(|p| p.passes))
        .unwrap_or(1);
    let timing = |r: &BenchRow| match &r.repeat {
        Some(p) => (p.median_ns, p.p99_ns, p.max_ns),
        None => (r.median_ns, r.p99_ns, r.max_ns),
    };
    let base = rows
        .iter()
        .find(|r| r.controller == "paper-compliant")
        .map(|r| timing(r).0);
    let mut s = String::new();
    let host = if passes > 1 {
        format!("host, per-step minimum over {passes} passes, ns")
    } else {
        "host, one pass, ns".to_string()
    };
    let _ = writeln!(
        s,
        "| controller | median ({host}) | p99 | max | × paper-compliant | allocations per step \
         | Cortex-M4F instructions, median | p99 | max | stack per step, bytes |"
    );
    let _ = writeln!(s, "| --- |{}", " ---: |".repeat(9));
    for r in rows {
        let (median, p99, max) = timing(r);
        let ratio = base.map_or("–".to_string(), |b| format!("{:.2}", median / b));
        let m4 = match firmware.map(|f| f.get(&r.controller)) {
            Some(Some(c)) => format!("{} | {} | {} | {}", c.median, c.p99, c.max, c.stack_bytes),
            Some(None) => {
                let why = not_on_the_firmware(&r.controller);
                format!("{why} | | |")
            }
            None => "not measured | | |".to_string(),
        };
        let _ = writeln!(
            s,
            "| {} | {median:.0} | {p99:.0} | {max:.0} | {ratio} | {:.3} | {m4} |",
            r.controller, r.allocations_per_step
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::control::RepeatTiming;

    fn row(name: &str, median: f64, repeat: Option<f64>) -> BenchRow {
        BenchRow {
            controller: name.to_string(),
            median_ns: median,
            p99_ns: 2.0 * median,
            max_ns: 10.0 * median,
            median_iterations: None,
            max_iterations: None,
            allocations_per_step: 0.0,
            constrained_share: 0.0,
            median_constrained_ns: f64::NAN,
            fallback_steps: 0,
            repeat: repeat.map(|m| RepeatTiming {
                passes: 3,
                median_ns: m,
                p99_ns: 1.5 * m,
                max_ns: 3.0 * m,
                identical: true,
            }),
        }
    }

    #[test]
    fn the_firmware_counts_are_nearest_rank_over_the_accepted_steps() {
        use apm_core::{Controller, Measurements, Setpoint, StepError};
        use apm_replay::record::{write_step, Metrics};
        // 100 accepted steps of 1..=100 instructions and one rejected step
        // of 5,000 (not a step's cost), written as the firmware writes them.
        let mut c =
            apm_core::paper::PaperController::new(apm_core::paper::PaperConfig::<f64>::compliant())
                .unwrap();
        let m = Measurements::at_rest(nalgebra::Vector3::new(0.0, 0.0, 1.0), 9.81);
        let cmd = c.step(&m, &Setpoint::hover(m.state.position_world, 0.0), 0.01);
        let mut text = String::from("frames 101 0000abcd\n");
        for i in 1..=100u32 {
            let metrics = Metrics {
                instructions: Some(i),
                stack_bytes: Some(100 + i),
            };
            write_step(&mut text, "qp-dense", i as usize, metrics, &cmd).unwrap();
        }
        let rejected: Result<apm_core::Command<f64>, _> = Err(StepError::NonFinite {
            field: "dt_s",
            value: f64::NAN,
        });
        let metrics = Metrics {
            instructions: Some(5000),
            stack_bytes: Some(4000),
        };
        write_step(&mut text, "qp-dense", 0, metrics, &rejected).unwrap();
        text.push_str("done\n");
        let c = firmware_counts(&text).unwrap()["qp-dense"];
        assert_eq!((c.steps, c.median, c.p99, c.max), (100, 50, 99, 100));
        assert_eq!(c.stack_bytes, 4000);
        // The host's own record (no counts) is refused.
        let host = Metrics::default();
        let mut text = String::new();
        write_step(&mut text, "qp-dense", 0, host, &cmd).unwrap();
        assert!(firmware_counts(&text).is_err());
    }

    #[test]
    fn a_host_record_or_an_empty_output_is_refused() {
        assert!(firmware_counts("").is_err());
        assert!(firmware_counts("frames 1 0000abcd\ndone\n").is_err());
        assert!(firmware_counts("no such line kind\n").is_err());
    }

    #[test]
    fn the_table_takes_the_repeat_minimum_and_says_what_the_firmware_lacks() {
        let rows = [
            row("paper-compliant", 400.0, Some(200.0)),
            row("qp-dense", 4000.0, Some(1000.0)),
            row("qp-clarabel", 30000.0, Some(20000.0)),
        ];
        let mut fw = BTreeMap::new();
        fw.insert(
            "qp-dense".to_string(),
            FirmwareCounts {
                steps: 10,
                median: 20_000,
                p99: 40_000,
                max: 50_000,
                stack_bytes: 3_000,
            },
        );
        let t = markdown(&rows, Some(&fw));
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 5, "{t}");
        assert!(lines[0].contains("per-step minimum over 3 passes"), "{t}");
        assert_eq!(
            lines[3],
            "| qp-dense | 1000 | 1500 | 3000 | 5.00 | 0.000 | 20000 | 40000 | 50000 | 3000 |"
        );
        assert!(lines[2].contains("| 1.00 |") && lines[2].contains("not in the firmware"));
        assert!(lines[4].contains("needs std"), "{t}");
        assert!(markdown(&rows, None).contains("not measured"));
    }
}
