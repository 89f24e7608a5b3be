//! The flight-envelope table of `apm reproduce`: every controller on every
//! move of the `moves` family ([`crate::scenarios::moves`]), on the lab and
//! the ideal plant, one compact matrix per plant.

use crate::registry::{self, Entry};
use crate::scenarios::moves::{self, Move};
use crate::scenarios::{Outcome, ScenarioOptions};
use apm_plant::Realism;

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
    run_all_on(seed, threads, realism, None)
}

/// [`run_all`] on `vehicle` (`None`: the paper's).
pub fn run_all_on(
    seed: u64,
    threads: usize,
    realism: Realism,
    vehicle: Option<apm_core::vehicle::VehicleDescription<f64>>,
) -> Vec<MoveRow> {
    let work: Vec<(&'static Entry, Move)> = registry::all()
        .iter()
        .flat_map(|e| Move::ALL.into_iter().map(move |m| (e, m)))
        .collect();
    crate::pool::map(&work, threads, |&(entry, motion)| {
        let options = ScenarioOptions {
            seed,
            realism,
            motion: Some(motion),
            vehicle,
            ..ScenarioOptions::default()
        };
        match moves::run(entry, &options) {
            Ok(o) => Some(MoveRow::from_outcome(motion, &o)),
            Err(e) => {
                eprintln!("apm: moves / {} / {}: {e}", entry.name, motion.as_str());
                None
            }
        }
    })
    .into_iter()
    .flatten()
    .collect()
}
