//! `apm faults`: every fault of the plant's catalogue × every registered controller, each
//! in the scenario that fits the fault best, injected in the plant's models
//! ([`apm_plant::fault`]), never in a controller.
//!
//! | fault | scenario, start | why there |
//! | --- | --- | --- |
//! | `accel-spike` | `string-pull`, 12 s | under a steady 3 N pull, the force estimate is live |
//! | `accel-stuck` | `string-pull`, 5 s | stuck while the pull ramps in (5-7 s) |
//! | `mocap-dropout` | `wall`, 6 s | mid-approach, the base moving at ≈ 6 cm/s |
//! | `mocap-frozen` | `wall`, 6 s | the approach goes on for 3 s behind a frozen position |
//! | `servo-stall` | `wall`, 19 s | pushing on the wall, the arm loaded |
//! | `contact-loss` | `wall`, 20 s | mid-push: the wall disappears |
//! | `magnet-release` | `angled-wall`, under load | when the retreat first pulls the magnet with half its pull-off (3 N) |
//!
//! The magnet's moment depends on the controller (how hard and how soon its
//! base pulls away), so `magnet-release` starts, per controller, when its
//! fault-free run first pulls the magnet with [`MAGNET_LOAD_FRACTION`] of
//! its pull-off after the contact window's start; if it never does, at its
//! largest pull, and if it never pulls at all (the load stays a push), at
//! its largest push: "under load" either way, and the table shows when.
//!
//! Each row compares the faulty run with the same run without the fault
//! (same seed, so the same noise); both end [`SETTLE_S`] after the fault
//! does, or with the scenario:
//!
//! - `peak_position_error_m`: largest `|p − p_d|` (true position) from the
//!   fault's start to the end of the run;
//! - `peak_tilt_rad`: largest tilt over the same window;
//! - `recovery_s`: from the fault's start until the base is back within
//!   [`RECOVERY_TOLERANCE_M`] of the fault-free run's position and stays
//!   there to the end (0: never further; `None`: not back by the end, or a
//!   crash);
//! - `max_servo_torque_over_cap_nm`: largest `|τ_motor| − cap` over the run;
//! - `nonfinite_commands`, `rejected_steps`: the closed loop's counters
//!   ([`apm_plant::ClosedLoop`]: such a step holds the previous
//!   command);
//! - `survived`: no crash, `peak_position_error_m` < 1 m and no non-finite
//!   command.
//!
//! - `detected`: the sensor faults the controller itself flagged
//!   ([`apm_core::monitor`], `Command::faults`) from the fault's start on:
//!   empty where it saw nothing wrong.
//!
//! The table's columns are one list, [`COLUMNS`].

use crate::format::fmt_num;
use crate::registry::{self, Entry};
use crate::run::tilt_rad;
use crate::scenarios::{self, Outcome, ScenarioError, ScenarioOptions};
use apm_plant::{Fault, Realism, StepRecord};
use std::fmt::Write as _;

/// Within this distance of the fault-free run the base counts as
/// recovered, m.
pub const RECOVERY_TOLERANCE_M: f64 = 0.05;

/// `magnet-release` starts when the magnet first carries this share of its
/// pull-off force in tension.
pub const MAGNET_LOAD_FRACTION: f64 = 0.5;

/// A fault run ends this long after its fault does (or with its scenario,
/// whichever is first), s: long enough for every recovery seen here.
pub const SETTLE_S: f64 = 8.0;

/// Above this peak position error a run does not count as survived, m
///.
pub const SURVIVAL_POSITION_ERROR_M: f64 = 1.0;

/// The faults, by their command-line names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FaultName {
    /// 50 m/s² on the accelerometer (body x) for 0.05 s.
    AccelSpike,
    /// The accelerometer frozen at its last value for 2 s.
    AccelStuck,
    /// No new motion-capture fix for 0.5 s; the estimator dead-reckons.
    MocapDropout,
    /// The position estimate stuck for 5 s.
    MocapFrozen,
    /// Servo 1 stops at its present angle for 3 s.
    ServoStall,
    /// The wall disappears mid-push.
    ContactLoss,
    /// The magnetic tip lets go under load.
    MagnetRelease,
}

impl FaultName {
    /// Every fault, in table order.
    pub const ALL: [FaultName; 7] = [
        FaultName::AccelSpike,
        FaultName::AccelStuck,
        FaultName::MocapDropout,
        FaultName::MocapFrozen,
        FaultName::ServoStall,
        FaultName::ContactLoss,
        FaultName::MagnetRelease,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            FaultName::AccelSpike => "accel-spike",
            FaultName::AccelStuck => "accel-stuck",
            FaultName::MocapDropout => "mocap-dropout",
            FaultName::MocapFrozen => "mocap-frozen",
            FaultName::ServoStall => "servo-stall",
            FaultName::ContactLoss => "contact-loss",
            FaultName::MagnetRelease => "magnet-release",
        }
    }

    /// One line: what happens.
    pub fn summary(self) -> &'static str {
        match self {
            FaultName::AccelSpike => "50 m/s² on the accelerometer (body x) for 0.05 s",
            FaultName::AccelStuck => "accelerometer frozen at its last value for 2 s",
            FaultName::MocapDropout => {
                "no new motion-capture fix for 0.5 s (the estimator dead-reckons: velocity held, position advanced, attitude by the gyro)"
            }
            FaultName::MocapFrozen => "the position estimate stuck for 5 s",
            FaultName::ServoStall => "servo 1 stops at its present angle for 3 s",
            FaultName::ContactLoss => "the wall disappears mid-push",
            FaultName::MagnetRelease => "the magnetic tip lets go under load",
        }
    }

    /// The name's fault, or a message listing the known names.
    pub fn parse(s: &str) -> Result<Self, crate::names::UnknownName> {
        Self::ALL
            .into_iter()
            .find(|f| f.as_str() == s)
            .ok_or_else(|| crate::names::UnknownName::new("fault", s, Self::ALL.map(Self::as_str)))
    }

    /// The scenario that fits the fault best and when the fault starts
    /// there, s (module docs).
    pub fn placement(self) -> (&'static str, f64) {
        match self {
            FaultName::AccelSpike => (scenarios::string_pull::NAME, 12.0),
            FaultName::AccelStuck => (scenarios::string_pull::NAME, 5.0),
            FaultName::MocapDropout | FaultName::MocapFrozen => (scenarios::wall::NAME, 6.0),
            FaultName::ServoStall => (scenarios::wall::NAME, 19.0),
            FaultName::ContactLoss => (scenarios::wall::NAME, 20.0),
            // The default for `apm scenario --fault`; `apm faults` picks
            // the moment of load per controller (module docs).
            FaultName::MagnetRelease => (scenarios::angled_wall::NAME, 28.0),
        }
    }

    /// The plant fault starting at `start_s` (servo index 0, the paper's
    /// Θ_1; plane slot 0, the scenarios' only plane).
    pub fn fault(self, start_s: f64) -> Fault<f64> {
        match self {
            FaultName::AccelSpike => Fault::accel_spike(start_s),
            FaultName::AccelStuck => Fault::accel_stuck(start_s),
            FaultName::MocapDropout => Fault::mocap_dropout(start_s),
            FaultName::MocapFrozen => Fault::mocap_frozen(start_s),
            FaultName::ServoStall => Fault::servo_stall(start_s, 0),
            FaultName::ContactLoss => Fault::contact_loss(start_s, 0),
            FaultName::MagnetRelease => Fault::magnet_release(start_s, 0),
        }
    }
}

/// One controller under one fault.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultRow {
    /// Controller name.
    pub controller: &'static str,
    /// The fault.
    pub fault: FaultName,
    /// The scenario it ran in.
    pub scenario: &'static str,
    /// When the fault started, s.
    pub fault_start_s: f64,
    /// No crash, peak position error below 1 m, no non-finite command.
    pub survived: bool,
    /// The crash's cause, if the run crashed.
    pub crash_cause: Option<&'static str>,
    /// When it crashed, s.
    pub crash_time_s: Option<f64>,
    /// Largest `|p − p_d|` from the fault's start on, m.
    pub peak_position_error_m: f64,
    /// The same figure of the fault-free run (over the faulty run's
    /// window), m: what the task itself asks (in `wall` the setpoint lies
    /// 0.2 m behind the wall).
    pub nominal_peak_position_error_m: f64,
    /// Largest tilt from the fault's start on, rad.
    pub peak_tilt_rad: f64,
    /// Time from the fault's start until back on the fault-free path, s.
    pub recovery_s: Option<f64>,
    /// Largest `|τ_motor| − cap` over the run, N·m.
    pub max_servo_torque_over_cap_nm: f64,
    /// Outer steps with a non-finite command.
    pub nonfinite_commands: u64,
    /// Outer steps at which the controller refused its input.
    pub rejected_steps: u64,
    /// The monitor's flags ([`apm_core::interface::Faults::NAMES`]) the
    /// controller raised from the fault's start on.
    pub detected: Vec<&'static str>,
}

impl FaultRow {
    /// The row from the faulty run and the same run without the fault.
    pub fn from_runs(fault: FaultName, start_s: f64, faulty: &Outcome, nominal: &Outcome) -> Self {
        let empty: &[StepRecord<f64>] = &[];
        let recs = faulty
            .traces
            .first()
            .map_or(empty, |t| t.records.as_slice());
        let base = nominal
            .traces
            .first()
            .map_or(empty, |t| t.records.as_slice());
        let end_s = recs.last().map_or(f64::NEG_INFINITY, |r| r.time_s);
        let window = |rs: &'_ [StepRecord<f64>]| {
            rs.iter()
                .filter(|r| r.time_s >= start_s - 1e-9 && r.time_s <= end_s + 1e-9)
                .map(|r| (r.truth.position_world - r.setpoint.position_world).norm())
                .fold(f64::NAN, f64::max)
        };
        let after = || recs.iter().filter(|r| r.time_s >= start_s - 1e-9);
        let peak_position_error_m = window(recs);
        let nominal_peak_position_error_m = window(base);
        let peak_tilt_rad = after().map(tilt_rad).fold(f64::NAN, f64::max);
        let max_servo_torque_over_cap_nm = recs
            .iter()
            .map(|r| r.servo_torque_over_cap_nm)
            .fold(f64::NAN, f64::max);
        let crash = faulty.crash.as_ref().map(|c| c.crash);
        let recovery_s = if crash.is_some() || nominal.crashed() {
            None
        } else {
            recovery(recs, base, start_s)
        };
        let flags = after().fold(0u8, |acc, r| acc | r.command.faults.0);
        let detected = apm_core::interface::Faults::NAMES
            .iter()
            .enumerate()
            .filter(|(i, _)| flags & (1 << i) != 0)
            .map(|(_, n)| *n)
            .collect();
        let survived = crash.is_none()
            && peak_position_error_m < SURVIVAL_POSITION_ERROR_M
            && faulty.nonfinite_commands == 0;
        Self {
            controller: faulty.controller,
            fault,
            scenario: faulty.scenario,
            fault_start_s: start_s,
            survived,
            crash_cause: crash.map(|c| c.cause.as_str()),
            crash_time_s: crash.map(|c| c.time_s),
            peak_position_error_m,
            nominal_peak_position_error_m,
            peak_tilt_rad,
            recovery_s,
            max_servo_torque_over_cap_nm,
            nonfinite_commands: faulty.nonfinite_commands,
            rejected_steps: faulty.rejected_steps,
            detected,
        }
    }

    /// The `apm faults --json` object (the table's fields; non-finite and
    /// missing values are null).
    pub fn to_json(&self) -> serde_json::Value {
        let num =
            |v: f64| serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, Into::into);
        serde_json::json!({
            "controller": self.controller,
            "fault": self.fault.as_str(),
            "scenario": self.scenario,
            "survived": self.survived,
            "crash_cause": self.crash_cause,
            "peak_position_error_m": num(self.peak_position_error_m),
            "peak_tilt_rad": num(self.peak_tilt_rad),
            "recovery_s": self.recovery_s.map_or(serde_json::Value::Null, num),
            "max_servo_torque_over_cap_nm": num(self.max_servo_torque_over_cap_nm),
            "nonfinite_commands": self.nonfinite_commands,
            "rejected_steps": self.rejected_steps,
            "detected": self.detected,
        })
    }
}

/// From `start_s` until `faulty` is back within [`RECOVERY_TOLERANCE_M`] of
/// `nominal` for good, s (`None` if it is not at the last record).
fn recovery(faulty: &[StepRecord<f64>], nominal: &[StepRecord<f64>], start_s: f64) -> Option<f64> {
    let mut back_at = Some(start_s);
    for (f, n) in faulty.iter().zip(nominal) {
        if f.time_s < start_s - 1e-9 {
            continue;
        }
        let d = (f.truth.position_world - n.truth.position_world).norm();
        if !(d <= RECOVERY_TOLERANCE_M) {
            back_at = None;
        } else if back_at.is_none() {
            back_at = Some(f.time_s);
        }
    }
    // Record times are whole outer steps: round off the subtraction's
    // last bits (to the microsecond).
    back_at.map(|t| ((t - start_s) * 1e6).round() / 1e6)
}

/// One column of the fault table: header and cell.
pub struct Column {
    /// Header.
    pub header: &'static str,
    /// Cell text of a row.
    pub cell: fn(&FaultRow) -> String,
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| String::from("—"), fmt_num)
}

/// The fault table's columns, in order.
pub const COLUMNS: &[Column] = &[
    Column {
        header: "controller",
        cell: |r| r.controller.to_string(),
    },
    Column {
        header: "fault",
        cell: |r| format!("`{}`", r.fault.as_str()),
    },
    Column {
        header: "scenario (start)",
        cell: |r| format!("{} ({} s)", r.scenario, fmt_num(r.fault_start_s)),
    },
    Column {
        header: "survived",
        cell: |r| {
            if r.survived {
                String::from("yes")
            } else {
                String::from("**no**")
            }
        },
    },
    Column {
        header: "crash",
        cell: |r| match (r.crash_cause, r.crash_time_s) {
            (Some(c), Some(t)) => format!("{c} at {} s", fmt_num(t)),
            _ => String::from("—"),
        },
    },
    Column {
        header: "peak_position_error_m",
        cell: |r| fmt_num(r.peak_position_error_m),
    },
    Column {
        header: "fault-free peak error (m)",
        cell: |r| fmt_num(r.nominal_peak_position_error_m),
    },
    Column {
        header: "peak_tilt_rad",
        cell: |r| fmt_num(r.peak_tilt_rad),
    },
    Column {
        header: "recovery_s",
        cell: |r| opt(r.recovery_s),
    },
    Column {
        header: "max_servo_torque_over_cap_nm",
        cell: |r| fmt_num(r.max_servo_torque_over_cap_nm),
    },
    Column {
        header: "nonfinite_commands",
        cell: |r| r.nonfinite_commands.to_string(),
    },
    Column {
        header: "rejected_steps",
        cell: |r| r.rejected_steps.to_string(),
    },
    Column {
        header: "detected",
        cell: |r| {
            if r.detected.is_empty() {
                String::from("—")
            } else {
                r.detected.join(", ")
            }
        },
    },
];

/// The rows as a markdown table (failed rows as a list below it).
pub fn markdown(rows: &[Result<FaultRow, FaultRunError>]) -> String {
    let mut s = String::new();
    s.push('|');
    for c in COLUMNS {
        let _ = write!(s, " {} |", c.header);
    }
    s.push_str("\n|");
    for c in COLUMNS {
        s.push_str(if c.header == "controller" {
            "---|"
        } else {
            "---:|"
        });
    }
    s.push('\n');
    let mut failed = Vec::new();
    for row in rows {
        match row {
            Ok(r) => {
                s.push('|');
                for c in COLUMNS {
                    let _ = write!(s, " {} |", (c.cell)(r));
                }
                s.push('\n');
            }
            Err(e) => failed.push(e),
        }
    }
    for e in failed {
        let _ = writeln!(s, "\n- failed: {e}");
    }
    s
}

/// Why a row of the fault table has no figures: a run it needs failed.
#[derive(Debug, thiserror::Error)]
pub enum FaultRunError {
    /// The fault's placement names a scenario that is not registered.
    #[error("no scenario {scenario}")]
    NoScenario {
        /// The placement's scenario.
        scenario: &'static str,
    },
    /// The fault-free run every row of the scenario compares with failed.
    #[error("{controller} / {} / {scenario} (fault-free run): {source}", fault.as_str())]
    FaultFree {
        /// The controller.
        controller: &'static str,
        /// The row's fault.
        fault: FaultName,
        /// The scenario.
        scenario: &'static str,
        /// Why the run failed (shared by the scenario's rows).
        source: std::sync::Arc<ScenarioError>,
    },
    /// The run with the fault failed.
    #[error("{controller} / {} / {scenario}: {source}", fault.as_str())]
    Faulted {
        /// The controller.
        controller: &'static str,
        /// The fault.
        fault: FaultName,
        /// The scenario.
        scenario: &'static str,
        /// Why the run failed.
        source: ScenarioError,
    },
}

/// The faults of `scenario`, in table order.
fn faults_in(scenario: &str) -> Vec<FaultName> {
    FaultName::ALL
        .into_iter()
        .filter(|f| f.placement().0 == scenario)
        .collect()
}

/// The rows of `entry` in `scenario`: the fault-free run once, then one run
/// per fault placed there.
fn rows_for(
    entry: &'static Entry,
    scenario: &'static str,
    seed: u64,
    realism: Realism,
    vehicle: Option<apm_core::vehicle::VehicleDescription<f64>>,
) -> Vec<Result<FaultRow, FaultRunError>> {
    let Some(sc) = scenarios::find(scenario) else {
        return vec![Err(FaultRunError::NoScenario { scenario })];
    };
    let base = ScenarioOptions {
        seed,
        realism,
        vehicle,
        ..ScenarioOptions::default()
    };
    let faults = faults_in(scenario);
    let stop = |f: FaultName| f.fault(f.placement().1).end_s() + SETTLE_S;
    let nominal_options = ScenarioOptions {
        stop_s: Some(faults.iter().map(|f| stop(*f)).fold(0.0, f64::max)),
        ..base.clone()
    };
    let nominal = match sc.run(entry, &nominal_options) {
        Ok(o) => o,
        Err(e) => {
            let source = std::sync::Arc::new(e);
            return faults
                .into_iter()
                .map(|fault| {
                    Err(FaultRunError::FaultFree {
                        controller: entry.name,
                        fault,
                        scenario,
                        source: source.clone(),
                    })
                })
                .collect();
        }
    };
    faults
        .into_iter()
        .map(|f| {
            let start = match f {
                FaultName::MagnetRelease => magnet_load_time(&nominal).unwrap_or(f.placement().1),
                _ => f.placement().1,
            };
            let options = ScenarioOptions {
                fault: Some(f.fault(start)),
                stop_s: Some(stop(f)),
                ..base.clone()
            };
            sc.run(entry, &options)
                .map(|o| FaultRow::from_runs(f, start, &o, &nominal))
                .map_err(|source| FaultRunError::Faulted {
                    controller: entry.name,
                    fault: f,
                    scenario,
                    source,
                })
        })
        .collect()
}

/// When the magnet of `angled-wall`'s fault-free run is first under load
/// after the contact window's start (module docs), s.
fn magnet_load_time(nominal: &Outcome) -> Option<f64> {
    let recs = &nominal.traces.first()?.records;
    let yaw = scenarios::angled_wall::WALL_YAW_RAD;
    // The wall's normal into free space (the approach is from −x).
    let (s, c) = yaw.sin_cos();
    let pull = |r: &StepRecord<f64>| -(r.tip_force_world.x * -c + r.tip_force_world.y * -s);
    let held = || {
        recs.iter()
            .filter(|r| r.time_s >= scenarios::angled_wall::STEADY.0 && r.magnet_attached)
    };
    let threshold = MAGNET_LOAD_FRACTION * scenarios::wall::MAGNET_DEFAULT_N;
    if let Some(r) = held().find(|r| pull(r) >= threshold) {
        return Some(r.time_s);
    }
    let extreme = |sign: f64| {
        held()
            .filter(|r| sign * pull(r) > 0.0)
            .max_by(|a, b| (sign * pull(a)).total_cmp(&(sign * pull(b))))
            .map(|r| r.time_s)
    };
    extreme(1.0).or_else(|| extreme(-1.0))
}

/// Every fault × every registered controller on `jobs` threads, rows in
/// fault order then registry order, on the default plant model
/// ([`Realism::Lab`]).
pub fn run_all(seed: u64, jobs: usize) -> Vec<Result<FaultRow, FaultRunError>> {
    run_all_with(seed, jobs, Realism::default())
}

/// [`run_all`] on the plant model `realism`.
pub fn run_all_with(
    seed: u64,
    jobs: usize,
    realism: Realism,
) -> Vec<Result<FaultRow, FaultRunError>> {
    run_all_on(seed, jobs, realism, None)
}

/// [`run_all_with`] on `vehicle` (controllers derived for it, the plant
/// built from it; `None`: the paper's).
pub fn run_all_on(
    seed: u64,
    jobs: usize,
    realism: Realism,
    vehicle: Option<apm_core::vehicle::VehicleDescription<f64>>,
) -> Vec<Result<FaultRow, FaultRunError>> {
    let mut places: Vec<&'static str> = Vec::new();
    for f in FaultName::ALL {
        let s = f.placement().0;
        if !places.contains(&s) {
            places.push(s);
        }
    }
    let work: Vec<(&'static Entry, &'static str)> = registry::all()
        .iter()
        .flat_map(|e| places.iter().map(move |s| (e, *s)))
        .collect();
    let mut rows: Vec<Result<FaultRow, FaultRunError>> =
        crate::pool::map(&work, jobs, |(entry, scenario)| {
            rows_for(entry, scenario, seed, realism, vehicle)
        })
        .into_iter()
        .flatten()
        .collect();
    let order = |r: &Result<FaultRow, FaultRunError>| match r {
        Ok(r) => (
            FaultName::ALL
                .iter()
                .position(|f| *f == r.fault)
                .unwrap_or(usize::MAX),
            registry::all()
                .iter()
                .position(|e| e.name == r.controller)
                .unwrap_or(usize::MAX),
        ),
        Err(_) => (usize::MAX, usize::MAX),
    };
    rows.sort_by_key(order);
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_placement_without_its_scenario_is_a_typed_row_error() {
        let entry = registry::find("paper-compliant").unwrap();
        let rows = rows_for(entry, "no-such-scenario", 1, Realism::Ideal, None);
        assert_eq!(rows.len(), 1);
        match &rows[0] {
            Err(e @ FaultRunError::NoScenario { scenario }) => {
                assert_eq!(*scenario, "no-such-scenario");
                assert_eq!(e.to_string(), "no scenario no-such-scenario");
            }
            other => panic!("{other:?}"),
        }
        // The table lists it below the rows, by its message.
        let table = markdown(&rows);
        assert!(
            table.ends_with("\n- failed: no scenario no-such-scenario\n"),
            "{table}"
        );
    }

    #[test]
    fn fault_names_parse_and_refuse_with_the_known_ones() {
        assert_eq!(FaultName::parse("servo-stall"), Ok(FaultName::ServoStall));
        let e = FaultName::parse("servo-stal").unwrap_err();
        assert_eq!(e.kind, "fault");
        assert_eq!(e.known.len(), FaultName::ALL.len());
        assert!(
            e.to_string()
                .starts_with("unknown fault 'servo-stal' (known: accel-spike, "),
            "{e}"
        );
    }
}
