//! `string-pull` (paper section V-A, fig. 6): while hovering, a string tied
//! at the CoM pulls in +y.
//!
//! Timeline (assumed; the paper gives none): hover at (0, 0, 1.5) m; the
//! force ramps from 0 to 3 N over 5-7 s, holds until 22 s, is released at
//! once; the run ends at 30 s. Steady metrics are means over 15-22 s.
//!
//! With translational admittance (eq. 10) the reference moves by
//! `p_r − p_d = f̃ / K_v`, and the base sits further out by the PD's own
//! compliance: `p − p_d = F / K_p + F / K_v` (eq. 9 has no integrator and no
//! force feed-forward).

use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{max_over, mean_over, simulate};
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::Plant;
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "string-pull";
/// One line.
pub const SUMMARY: &str = "3 N string force in +y at the CoM while hovering (fig. 6: K_v 25 vs 5)";
/// Applied force, N.
pub const FORCE_Y_N: f64 = 3.0;
/// Hover point, m.
pub const HOVER: [f64; 3] = [0.0, 0.0, 1.5];
/// Start of the pull, s.
pub const PULL_START_S: f64 = 5.0;
/// Ramp, s.
pub const RAMP_S: f64 = 2.0;
/// Release time, s.
pub const RELEASE_S: f64 = 22.0;
/// Steady window, s.
pub const STEADY: (f64, f64) = (15.0, 22.0);
/// Run length, s.
pub const DURATION_S: f64 = 30.0;

/// The paper's figures: fig. 6 shows the K_v = 25 base moving less than the
/// K_v = 5 one under the same (normalised) force; no absolute values.
pub const PAPER: &[(&str, &str)] = &[(
    "steady_reference_shift_y_m",
    "K_v 5 shifts ≈5× K_v 25 (fig. 6, normalised)",
)];

/// Report columns.
pub const REPORT: &[&str] = &[
    "steady_displacement_y_m",
    "steady_reference_shift_y_m",
    "steady_force_estimate_y_n",
    "reference_compliance_m_per_n",
    "max_abs_displacement_x_m",
    "max_abs_displacement_z_m",
    "residual_displacement_y_m",
];

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, options)?;
    let p0 = Vector3::from(HOVER);
    let mut plant =
        Plant::new(options.plant_config(options.seed)?).map_err(crate::run::SimError::Plant)?;
    plant
        .reset_hover(p0, 0.0, &ArmPose::workspace_centre())
        .map_err(crate::run::SimError::Plant)?;
    plant.set_disturbance(Disturbance::string(
        Vector3::new(0.0, FORCE_Y_N, 0.0),
        Profile::ramp_hold_release(PULL_START_S, RAMP_S, RELEASE_S - PULL_START_S - RAMP_S, 0.0),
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
    let disp_y = mean_over(r, a, b, |r| {
        r.truth.position_world.y - r.setpoint.position_world.y
    });
    let shift_y = mean_over(r, a, b, |r| {
        r.command.reference_position_world.y - r.setpoint.position_world.y
    });
    let f_est = mean_over(r, a, b, |r| r.command.force_estimate_world.y);
    let max_x = max_over(r, 0.0, DURATION_S, |r| {
        (r.truth.position_world.x - r.setpoint.position_world.x).abs()
    });
    let max_z = max_over(r, 0.0, DURATION_S, |r| {
        (r.truth.position_world.z - r.setpoint.position_world.z).abs()
    });
    // The same against the hover before the pull (the lab's thrust
    // mismatch and misalignment set a static offset from p_d that the pull
    // does not cause).
    let hover = |k: usize| {
        mean_over(r, PULL_START_S - 2.0, PULL_START_S, |r| {
            r.truth.position_world[k] - r.setpoint.position_world[k]
        })
    };
    let (hx, hz) = (hover(0), hover(2));
    let max_x_hover = max_over(r, 0.0, DURATION_S, |r| {
        (r.truth.position_world.x - r.setpoint.position_world.x - hx).abs()
    });
    let max_z_hover = max_over(r, 0.0, DURATION_S, |r| {
        (r.truth.position_world.z - r.setpoint.position_world.z - hz).abs()
    });
    let residual = mean_over(r, DURATION_S - 3.0, DURATION_S, |r| {
        r.truth.position_world.y - r.setpoint.position_world.y
    });
    let metrics = vec![
        ("applied_force_y_n", FORCE_Y_N),
        ("steady_displacement_y_m", disp_y),
        ("steady_reference_shift_y_m", shift_y),
        ("steady_force_estimate_y_n", f_est),
        ("reference_compliance_m_per_n", shift_y / FORCE_Y_N),
        ("base_compliance_m_per_n", disp_y / FORCE_Y_N),
        ("max_abs_displacement_x_m", max_x),
        ("max_abs_displacement_z_m", max_z),
        ("residual_displacement_y_m", residual),
        ("max_abs_displacement_x_from_hover_m", max_x_hover),
        ("max_abs_displacement_z_from_hover_m", max_z_hover),
    ];
    Ok(outcome(
        NAME,
        entry,
        options,
        metrics,
        vec![(String::from("string-pull"), run)],
    ))
}
