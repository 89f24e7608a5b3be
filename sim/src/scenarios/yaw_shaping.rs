//! `yaw-shaping` (paper section V-A, fig. 8): the reference yaw ψ_r is
//! shaped by the measured yaw ψ (eq. 12), so the base gives way when
//! something turns it.
//!
//! Timeline (assumed): hover at (0, 0, 1.5) m; a pure yaw torque of
//! 0.25 N·m ramps in over 5-7 s, holds until 20 s, released; the run ends
//! at 30 s. Steady means over 14-20 s. With shaping, at steady state
//! `ψ_r − ψ_d = (ψ − ψ_d) / K_ψ` (eq. 12), so `reference_to_yaw_ratio`
//! reads `1/K_ψ`; without it, ψ_r stays at ψ_d (ratio 0).

use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{mean_over, simulate, yaw_error, SimError};
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_core::rotation::wrap_pi;
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::Plant;
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "yaw-shaping";
/// One line.
pub const SUMMARY: &str = "0.25 N·m yaw torque; ψ_r shaped by ψ (eq. 12, fig. 8)";
/// Torque, N·m.
pub const TORQUE_NM: f64 = 0.25;
/// Hover point, m.
pub const HOVER: [f64; 3] = [0.0, 0.0, 1.5];
/// Steady window, s.
pub const STEADY: (f64, f64) = (14.0, 20.0);
/// Run length, s.
pub const DURATION_S: f64 = 30.0;

/// The paper's figures: fig. 8 shows ψ_r following ψ; no absolute values.
pub const PAPER: &[(&str, &str)] = &[("reference_to_yaw_ratio", "ψ_r follows ψ (fig. 8)")];

/// Report columns.
pub const REPORT: &[&str] = &[
    "steady_yaw_rad",
    "steady_reference_yaw_rad",
    "reference_to_yaw_ratio",
    "residual_yaw_rad",
];

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, options)?;
    let p0 = Vector3::from(HOVER);
    let mut plant = Plant::new(options.plant_config(options.seed)?).map_err(SimError::Plant)?;
    plant
        .reset_hover(p0, 0.0, &ArmPose::workspace_centre())
        .map_err(SimError::Plant)?;
    plant.set_disturbance(Disturbance::yaw_torque(
        TORQUE_NM,
        Profile::ramp_hold_release(5.0, 2.0, 13.0, 0.0),
    ));
    let plant = super::armed(NAME, plant, options)?;
    let run = simulate(
        controller.as_mut(),
        plant,
        100.0,
        options.duration_s(DURATION_S),
        |_| Setpoint::hover(p0, 0.0),
        |_, _| {},
    )?;
    let r = &run.records;
    let (a, b) = STEADY;
    let yaw = mean_over(r, a, b, yaw_error);
    let yaw_r = mean_over(r, a, b, |r| {
        wrap_pi(r.command.reference_yaw - r.setpoint.yaw)
    });
    let metrics = vec![
        ("applied_torque_z_nm", TORQUE_NM),
        ("steady_yaw_rad", yaw),
        ("steady_reference_yaw_rad", yaw_r),
        ("reference_to_yaw_ratio", yaw_r / yaw),
        (
            "residual_yaw_rad",
            mean_over(r, DURATION_S - 3.0, DURATION_S, yaw_error),
        ),
    ];
    Ok(outcome(
        NAME,
        entry,
        options,
        metrics,
        vec![(String::from("yaw-shaping"), run)],
    ))
}
