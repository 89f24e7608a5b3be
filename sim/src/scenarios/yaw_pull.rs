//! `yaw-pull` (paper section V-A, fig. 7): while hovering, a string tied at
//! the tool tip pulls sideways (+y), so the base feels a torque about z of
//! `d_x F` (eq. 8), the torque the paper's estimator recovers from the force
//! estimate and its yaw attitude admittance (eq. 10 on ψ) yields to.
//!
//! Why the tip and not a pure couple: the paper estimates the external
//! torque only through eq. 8, `τ̃_e = R d × f̃_e`; a pure couple has no net
//! force, so no accelerometer-based estimator can see it. (The plant also
//! offers a pure yaw torque, used by `yaw-shaping`.)
//!
//! Timeline (assumed): hover at (0, 0, 1.5) m; 0.6 N ramps in over 5-7 s
//! (≈0.27 N·m about z with the tip ≈0.455 m ahead of the CoM), holds until
//! 22 s, released; the run ends at 30 s. Steady means over 15-22 s.

use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{max_over, mean_over, simulate, yaw_error, SimError};
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_core::rotation::wrap_pi;
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::Plant;
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "yaw-pull";
/// One line.
pub const SUMMARY: &str =
    "0.6 N string at the tool tip in +y: a torque about z (fig. 7: K 50 vs 25)";
/// String force, N.
pub const FORCE_Y_N: f64 = 0.6;
/// Hover point, m.
pub const HOVER: [f64; 3] = [0.0, 0.0, 1.5];
/// Steady window, s.
pub const STEADY: (f64, f64) = (15.0, 22.0);
/// Run length, s.
pub const DURATION_S: f64 = 30.0;

/// The paper's figures: fig. 7 shows K = 25 turning further than K = 50
/// under the same (normalised) torque; no absolute values.
pub const PAPER: &[(&str, &str)] = &[(
    "steady_yaw_deflection_rad",
    "K 25 turns further than K 50 (fig. 7, normalised)",
)];

/// Report columns.
pub const REPORT: &[&str] = &[
    "applied_torque_z_nm",
    "steady_yaw_deflection_rad",
    "steady_reference_yaw_shift_rad",
    "steady_torque_estimate_z_nm",
    "max_abs_yaw_deflection_rad",
    "steady_displacement_y_m",
];

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, options)?;
    let p0 = Vector3::from(HOVER);
    let mut plant = Plant::new(options.plant_config(options.seed)?).map_err(SimError::Plant)?;
    plant
        .reset_hover(p0, 0.0, &ArmPose::workspace_centre())
        .map_err(SimError::Plant)?;
    plant.set_disturbance(Disturbance::string_at_tip(
        Vector3::new(0.0, FORCE_Y_N, 0.0),
        Profile::ramp_hold_release(5.0, 2.0, 15.0, 0.0),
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
    let metrics = vec![
        ("applied_force_y_n", FORCE_Y_N),
        (
            "applied_torque_z_nm",
            mean_over(r, a, b, |r| r.external_torque_world.z),
        ),
        ("steady_yaw_deflection_rad", mean_over(r, a, b, yaw_error)),
        (
            "steady_reference_yaw_shift_rad",
            mean_over(r, a, b, |r| {
                wrap_pi(r.command.reference_yaw - r.setpoint.yaw)
            }),
        ),
        (
            "steady_torque_estimate_z_nm",
            mean_over(r, a, b, |r| r.command.torque_estimate_world.z),
        ),
        (
            "max_abs_yaw_deflection_rad",
            max_over(r, 0.0, DURATION_S, |r| yaw_error(r).abs()),
        ),
        (
            "steady_displacement_y_m",
            mean_over(r, a, b, |r| {
                r.truth.position_world.y - r.setpoint.position_world.y
            }),
        ),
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
        vec![(String::from("yaw-pull"), run)],
    ))
}
