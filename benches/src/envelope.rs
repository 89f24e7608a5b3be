//! The flight-envelope table of `apm reproduce`: every controller on every
//! move of the `moves` family ([`crate::scenarios::moves`]), on the lab and
//! the ideal plant, one compact matrix per plant.

use crate::registry::{self, Entry};
use crate::scenarios::moves::{self, Move};
use crate::scenarios::{Outcome, ScenarioOptions};
use apm_plant::Realism;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// One controller on one move.
#[derive(Clone, Debug, PartialEq)]
pub struct MoveRow {
    /// Controller name.
    pub controller: &'static str,
    /// The move.
    pub motion: Move,
    /// The crash that ended the run (cause and time), if any.
    pub crash: Option<(&'static str, f64)>,
    /// Mean position error over the last 2 s, m.
    pub final_error_m: f64,
    /// Highest z above the higher of start and goal, m.
    pub overshoot_m: f64,
    /// Settling time (0.1 m band), s; NaN if never.
    pub settling_time_s: f64,
    /// Largest tilt, rad.
    pub peak_tilt_rad: f64,
}

impl MoveRow {
    /// The row of an outcome of the `moves` scenario with one move.
    pub fn from_outcome(motion: Move, o: &Outcome) -> Self {
        let m = |k: &str| o.metric(k).unwrap_or(f64::NAN);
        Self {
            controller: o.controller,
            motion,
            crash: o
                .crash
                .as_ref()
                .map(|c| (c.crash.cause.as_str(), c.crash.time_s)),
            final_error_m: m("final_error_m"),
            overshoot_m: m("overshoot_m"),
            settling_time_s: m("settling_time_s"),
            peak_tilt_rad: m("peak_tilt_rad"),
        }
    }
}

/// Every controller × move on `realism` (seed `seed`), over `threads`
/// workers; in registry and move order. A run that fails to build is left
/// out (and said on stderr).
pub fn run_all(seed: u64, threads: usize, realism: Realism) -> Vec<MoveRow> {
    let work: Vec<(&'static Entry, Move)> = registry::all()
        .iter()
        .flat_map(|e| Move::ALL.into_iter().map(move |m| (e, m)))
        .collect();
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<(usize, MoveRow)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads.max(1).min(work.len()) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(entry, motion)) = work.get(i) else {
                    break;
                };
                let options = ScenarioOptions {
                    seed,
                    realism,
                    motion: Some(motion),
                    ..ScenarioOptions::default()
                };
                match moves::run(entry, &options) {
                    Ok(o) => {
                        if let Ok(mut d) = done.lock() {
                            d.push((i, MoveRow::from_outcome(motion, &o)));
                        }
                    }
                    Err(e) => eprintln!("apm: moves / {} / {}: {e}", entry.name, motion.as_str()),
                }
            });
        }
    });
    let mut rows = done.into_inner().unwrap_or_default();
    rows.sort_by_key(|(i, _)| *i);
    rows.into_iter().map(|(_, r)| r).collect()
}

/// One cell: the settling time (or the error left when it never settles),
/// the overshoot above start and goal when above 5 cm, or the crash.
fn cell(r: &MoveRow) -> String {
    if let Some((cause, t)) = r.crash {
        return format!("**crashed** ({cause}, {t:.2} s)");
    }
    let mut s = if r.settling_time_s.is_finite() {
        format!("{:.1} s", r.settling_time_s)
    } else {
        format!("unsettled, {:.2} m off", r.final_error_m)
    };
    if r.overshoot_m > 0.05 {
        let _ = write!(s, ", +{:.2} m", r.overshoot_m);
    }
    s
}

/// The markdown matrix of `rows` (one plant): a row per controller, a
/// column per move, the worst tilt at the end.
pub fn render_matrix(rows: &[MoveRow]) -> String {
    let mut t = String::from("| controller |");
    for m in Move::ALL {
        let _ = write!(t, " {} |", m.as_str());
    }
    t.push_str(" peak tilt |\n|---|");
    for _ in Move::ALL {
        t.push_str("---|");
    }
    t.push_str("---:|\n");
    for entry in registry::all() {
        let mine: Vec<&MoveRow> = rows.iter().filter(|r| r.controller == entry.name).collect();
        if mine.is_empty() {
            continue;
        }
        let _ = write!(t, "| {} |", entry.name);
        for m in Move::ALL {
            match mine.iter().find(|r| r.motion == m) {
                Some(r) => {
                    let _ = write!(t, " {} |", cell(r));
                }
                None => t.push_str(" — |"),
            }
        }
        let tilt = mine
            .iter()
            .map(|r| r.peak_tilt_rad)
            .fold(f64::NEG_INFINITY, f64::max);
        let _ = writeln!(t, " {:.0}° |", tilt.to_degrees());
    }
    t
}

/// The report's section: both plants, and what the cells mean.
pub fn render_section(lab: &[MoveRow], ideal: &[MoveRow]) -> String {
    let count = |rows: &[MoveRow]| {
        (
            rows.len(),
            rows.iter().filter(|r| r.crash.is_some()).count(),
            rows.iter()
                .filter(|r| r.crash.is_none() && !r.settling_time_s.is_finite())
                .count(),
            rows.iter().map(|r| r.overshoot_m).fold(0.0f64, f64::max),
        )
    };
    let mut s = String::from("\n## Flight envelope: the `moves` family\n\n");
    s.push_str(
        "Every controller, from rest 1 cm off the start, its setpoint stepped to the goal at \
         t = 0, 30 s, in a 60 m × 60 m × 40 m arena (leaving it is a crash): descend 3, 5 and \
         10 m to 1 m, climb 3 m, 3 and 5 m sideways, a diagonal (3 m down, 2 m along x and y), \
         a 180° yaw in place and a stop from 5 m/s. A cell gives the settling time into 0.1 m \
         (and 0.05 rad for the yaw), or the error left after 30 s when it never settles, the \
         overshoot above the higher of start and goal when it passes 5 cm, or the crash. \
         Thrust saturation: vertical priority (`apm_core::laws::decomposition`); far setpoints: \
         the 2 m/s approach-speed limit (`apm_core::laws::position_pd`).\n",
    );
    for (name, rows) in [("lab", lab), ("ideal", ideal)] {
        let (n, crashed, unsettled, top) = count(rows);
        let _ = write!(
            s,
            "\n### {name} plant\n\n{n} runs: {crashed} crashed, {unsettled} never within 0.1 m, \
             largest climb above start and goal {top:.3} m.\n\n"
        );
        s.push_str(&render_matrix(rows));
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_say_what_happened() {
        let r = MoveRow {
            controller: "paper-stiff",
            motion: Move::Descend3,
            crash: None,
            final_error_m: 0.01,
            overshoot_m: 0.0,
            settling_time_s: 1.53,
            peak_tilt_rad: 0.1,
        };
        assert_eq!(cell(&r), "1.5 s");
        let slow = MoveRow {
            settling_time_s: f64::NAN,
            final_error_m: 0.147,
            overshoot_m: 0.2,
            ..r.clone()
        };
        assert_eq!(cell(&slow), "unsettled, 0.15 m off, +0.20 m");
        let crash = MoveRow {
            crash: Some(("ground", 4.2)),
            ..r.clone()
        };
        assert_eq!(cell(&crash), "**crashed** (ground, 4.20 s)");
        let table = render_matrix(&[r]);
        assert!(table.contains("| paper-stiff | 1.5 s | — |"), "{table}");
        assert!(table.trim_end().ends_with("| 6° |"), "{table}");
    }
}
