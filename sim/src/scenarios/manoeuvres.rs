//! `manoeuvres`: the three flights a porting engineer tries first on a new
//! vehicle (`--vehicle`), free of contact: a hover, a 1 m step and a
//! circle. Not one of the paper's experiments (it is not in `apm
//! reproduce`'s report); the porting guide's vehicle table runs it for every
//! controller on every preset vehicle.
//!
//! Timeline (each a run of its own, from a hover at (0, 0, 1.5) m, arm at
//! the workspace centre):
//! - `hover`: 10 s at the start point; error and tilt over 2-10 s.
//! - `step`: at 2 s the setpoint jumps 1 m in +x (no feed-forward), held
//!   to 12 s; error RMS over 2-12 s, the overshoot beyond the goal, the
//!   final error (mean over 11-12 s) and the time from the jump until the
//!   error stays within 0.1 m.
//! - `circle`: from 2 s a circle of 1 m diameter at 0.5 Hz in the x-y
//!   plane (1.57 m/s, 4.9 m/s² centripetal, about 27° of tilt) with its
//!   velocity and acceleration fed forward; error RMS over 4-12 s (after
//!   the first second of the circle). "1 m circle" read as the diameter:
//!   a 1 m radius at 0.5 Hz asks 9.9 m/s², a 45° tilt, beyond every
//!   preset's 0.6 rad limit.

use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{max_over, mean_over, rms_over, simulate, tilt_rad, Run};
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_plant::{Plant, StepRecord};
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "manoeuvres";
/// One line.
pub const SUMMARY: &str =
    "hover, a 1 m step and a 1 m-diameter circle at 0.5 Hz, free flight (for --vehicle; not in the report)";
/// Start and hover point, m.
pub const HOVER: [f64; 3] = [0.0, 0.0, 1.5];
/// When the step and the circle start, s.
pub const START_S: f64 = 2.0;
/// Step size in +x, m.
pub const STEP_M: f64 = 1.0;
/// Circle radius, m (1 m diameter).
pub const CIRCLE_RADIUS_M: f64 = 0.5;
/// Circle frequency, Hz.
pub const CIRCLE_HZ: f64 = 0.5;
/// The step counts as settled within this distance of the goal, m.
pub const SETTLED_M: f64 = 0.1;

/// Report columns.
pub const REPORT: &[&str] = &[
    "hover_rms_m",
    "hover_max_m",
    "hover_peak_tilt_rad",
    "step_overshoot_m",
    "step_settling_s",
    "step_final_error_m",
    "circle_rms_m",
    "circle_peak_tilt_rad",
];

fn error_m(r: &StepRecord<f64>) -> f64 {
    (r.truth.position_world - r.setpoint.position_world).norm()
}

/// The circle's setpoint at `t` (position, velocity, acceleration fed
/// forward), centred so that it starts at the hover point.
pub fn circle_setpoint(t: f64) -> Setpoint<f64> {
    let p0 = Vector3::from(HOVER);
    if t < START_S {
        return Setpoint::hover(p0, 0.0);
    }
    let w = 2.0 * std::f64::consts::PI * CIRCLE_HZ;
    let (s, c) = (w * (t - START_S)).sin_cos();
    let r = CIRCLE_RADIUS_M;
    Setpoint {
        position_world: p0 + Vector3::new(r * (c - 1.0), r * s, 0.0),
        velocity_world: Vector3::new(-r * w * s, r * w * c, 0.0),
        acceleration_world: Vector3::new(-r * w * w * c, -r * w * w * s, 0.0),
        ..Setpoint::hover(p0, 0.0)
    }
}

fn fly(
    entry: &'static Entry,
    options: &ScenarioOptions,
    duration_s: f64,
    setpoint: impl FnMut(f64) -> Setpoint<f64>,
) -> Result<Run, ScenarioError> {
    let mut controller = build(entry, options)?;
    let mut plant =
        Plant::new(options.plant_config(options.seed)?).map_err(crate::run::SimError::Plant)?;
    plant
        .reset_hover(Vector3::from(HOVER), 0.0, &ArmPose::workspace_centre())
        .map_err(crate::run::SimError::Plant)?;
    let plant = super::armed(NAME, plant, options)?;
    Ok(simulate(
        controller.as_mut(),
        plant,
        100.0,
        options.duration_s(duration_s),
        setpoint,
        |_, _| {},
    )?)
}

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let p0 = Vector3::from(HOVER);
    let hover = fly(entry, options, 10.0, |_| Setpoint::hover(p0, 0.0))?;
    let goal = p0 + Vector3::new(STEP_M, 0.0, 0.0);
    let step = fly(entry, options, 12.0, |t| {
        Setpoint::hover(if t < START_S { p0 } else { goal }, 0.0)
    })?;
    let circle = fly(entry, options, 12.0, circle_setpoint)?;

    let h = &hover.records;
    let s = &step.records;
    let c = &circle.records;
    let overshoot = max_over(s, START_S, 12.0, |r| r.truth.position_world.x - goal.x).max(0.0);
    let settled_at = s
        .iter()
        .rev()
        .take_while(|r| r.time_s >= START_S && error_m(r) <= SETTLED_M)
        .last()
        .map_or(f64::NAN, |r| r.time_s - START_S);
    let metrics = vec![
        ("hover_rms_m", rms_over(h, 2.0, 10.0, error_m)),
        ("hover_max_m", max_over(h, 2.0, 10.0, error_m)),
        ("hover_peak_tilt_rad", max_over(h, 2.0, 10.0, tilt_rad)),
        ("step_rms_m", rms_over(s, START_S, 12.0, error_m)),
        ("step_overshoot_m", overshoot),
        ("step_settling_s", settled_at),
        ("step_final_error_m", mean_over(s, 11.0, 12.0, error_m)),
        ("step_peak_tilt_rad", max_over(s, START_S, 12.0, tilt_rad)),
        ("circle_rms_m", rms_over(c, 4.0, 12.0, error_m)),
        ("circle_peak_tilt_rad", max_over(c, 4.0, 12.0, tilt_rad)),
    ];
    Ok(outcome(
        NAME,
        entry,
        options,
        metrics,
        vec![
            ("hover".into(), hover),
            ("step".into(), step),
            ("circle".into(), circle),
        ],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_circle_starts_at_the_hover_point_and_feeds_forward_its_own_derivatives() {
        let a = circle_setpoint(START_S);
        assert!((a.position_world - Vector3::from(HOVER)).norm() < 1e-15);
        let w = 2.0 * std::f64::consts::PI * CIRCLE_HZ;
        assert!((a.velocity_world.y - CIRCLE_RADIUS_M * w).abs() < 1e-12);
        // Finite differences of the position give the fed-forward velocity.
        let t = START_S + 0.37;
        let h = 1e-6;
        let v = (circle_setpoint(t + h).position_world - circle_setpoint(t - h).position_world)
            / (2.0 * h);
        assert!((v - circle_setpoint(t).velocity_world).norm() < 1e-6);
        let acc = (circle_setpoint(t + h).velocity_world - circle_setpoint(t - h).velocity_world)
            / (2.0 * h);
        assert!((acc - circle_setpoint(t).acceleration_world).norm() < 1e-6);
        // 4.93 m/s² centripetal: a level-flight tilt of atan(a/g) ≈ 26.7°.
        let a_c = CIRCLE_RADIUS_M * w * w;
        assert!((a_c.atan2(9.81).to_degrees() - 26.7).abs() < 0.1);
    }
}

/// One controller on one vehicle: the figures of the porting guide's vehicle
/// table.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleRow {
    /// The registry name.
    pub controller: &'static str,
    /// The preset vehicle's name.
    pub vehicle: &'static str,
    /// The outcome's metrics by name ([`REPORT`] and the rest).
    pub metrics: Vec<(&'static str, f64)>,
    /// Whether any of the three runs crashed.
    pub crashed: bool,
}

impl VehicleRow {
    /// Metric `name` (NaN where missing).
    pub fn metric(&self, name: &str) -> f64 {
        self.metrics
            .iter()
            .find(|(n, _)| *n == name)
            .map_or(f64::NAN, |(_, v)| *v)
    }
}

/// Every registered controller on every preset vehicle (seed `seed`, the
/// default lab realism), each with its config derived for the vehicle, on
/// `threads` workers; rows vehicle-major in preset order, then registry
/// order.
pub fn every_vehicle(seed: u64, threads: usize) -> Result<Vec<VehicleRow>, ScenarioError> {
    use apm_core::vehicle::Vehicle;
    let jobs: Vec<(Vehicle, &'static Entry)> = Vehicle::ALL
        .into_iter()
        .flat_map(|v| crate::registry::all().iter().map(move |e| (v, e)))
        .collect();
    crate::pool::map(&jobs, threads, |(v, entry)| {
        let options = ScenarioOptions {
            seed,
            vehicle: Some(v.description()),
            ..ScenarioOptions::default()
        };
        run(entry, &options).map(|o| VehicleRow {
            controller: entry.name,
            vehicle: v.name(),
            metrics: o.metrics.clone(),
            crashed: o.traces.iter().any(|t| t.crash.is_some()),
        })
    })
    .into_iter()
    .collect()
}

/// The porting guide's table of [`every_vehicle`]: position error RMS (m) and
/// peak tilt (°) of each flight, one row per controller and vehicle.
pub fn vehicle_table_markdown(rows: &[VehicleRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(
        "| vehicle | controller | hover RMS (m) | hover tilt (°) | step RMS (m) | step overshoot (m) | step settled (s) | step tilt (°) | circle RMS (m) | circle tilt (°) |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        let m = |n: &str| r.metric(n);
        let deg = |n: &str| m(n).to_degrees();
        let _ = writeln!(
            s,
            "| {} | {}{} | {:.3} | {:.1} | {:.3} | {:.3} | {:.2} | {:.1} | {:.3} | {:.1} |",
            r.vehicle,
            r.controller,
            if r.crashed { " (crashed)" } else { "" },
            m("hover_rms_m"),
            deg("hover_peak_tilt_rad"),
            m("step_rms_m"),
            m("step_overshoot_m"),
            m("step_settling_s"),
            deg("step_peak_tilt_rad"),
            m("circle_rms_m"),
            deg("circle_peak_tilt_rad"),
        );
    }
    s
}
