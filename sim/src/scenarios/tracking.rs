//! `tracking` (paper section V-D, Table I): 16 approaches to a vertical
//! target, each from a different start with its own noise seed; trajectory
//! tracking in free flight and the placement of the tool tip on the target.
//!
//! Per trial `i` (seed `s + i`, assumed set-up): the base starts hovering at
//! `(−0.6, y_0, 1.5 + z_0)` m with `y_0, z_0` uniform in ±0.3 m (drawn from
//! the trial's seed); a minimum-jerk trajectory over 2-9 s brings it to a
//! 0.1 m stand-off in front of the target point (0.455 m ahead of the CoM at
//! the arm's workspace centre, target centre at y, z = 0, 1.5 m), then a
//! second one over 9-13 s moves x_d 0.03 m beyond contact; the run ends at
//! 16 s. The target is a magnetic (5 N) vertical plane.
//!
//! Metrics: tracking RMSE per axis of `p − p_d` over free flight (start of
//! the trajectory to first contact), pooled over the trials; placement error
//! `|tip − target|` in y and z, mean of the tip over 1.5-2.5 s after first
//! contact, averaged over the trials. Table I calls its tracking figure
//! "MSE \[cm\]": a length, so it is compared with our RMSE.

use super::wall::{HOVER, MAGNET_DEFAULT_N};
use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::Entry;
use crate::run::{mean_over, min_jerk, simulate, Run, SimError};
use crate::stats::MeanCi;
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_core::rng::Rng;
use apm_plant::contact::Plane;
use apm_plant::Plant;
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "tracking";
/// One line.
pub const SUMMARY: &str = "16 approaches to a vertical magnetic target, seed varied (Table I)";
/// Trials.
pub const TRIALS: u64 = 16;
/// Run length per trial, s.
pub const DURATION_S: f64 = 16.0;
/// Free-flight trajectory, s.
pub const TRAJECTORY: (f64, f64) = (2.0, 9.0);
/// Final approach, s.
pub const FINAL: (f64, f64) = (9.0, 13.0);
/// Stand-off before the final approach, m.
pub const STANDOFF_M: f64 = 0.1;
/// How far x_d ends beyond contact, m.
pub const PUSH_M: f64 = 0.03;
/// Start x, m.
pub const START_X_M: f64 = -0.6;

/// Table I (cm in the paper, m here).
pub const PAPER: &[(&str, &str)] = &[
    ("rmse_x_m", "0.01803 (\"MSE\" 1.803 cm)"),
    ("rmse_y_m", "0.00102 (\"MSE\" 0.102 cm)"),
    ("rmse_z_m", "0.03390 (\"MSE\" 3.390 cm)"),
    ("placement_error_y_m", "0.02157"),
    ("placement_error_z_m", "0.11166"),
];

/// Report columns.
pub const REPORT: &[&str] = &[
    "rmse_x_m",
    "rmse_y_m",
    "rmse_z_m",
    "placement_error_y_m",
    "placement_error_z_m",
    "trials_in_contact",
];

/// The per-trial metrics: (mean over the trials, half-width of its 95 %
/// confidence interval), in the order rmse x, y, z, placement y, z. Table I
/// averages over its 16 trials, so these are the figures to set beside it.
pub const TRIAL_METRICS: [(&str, &str); 5] = [
    ("rmse_x_m_trial_mean", "rmse_x_m_trial_ci95"),
    ("rmse_y_m_trial_mean", "rmse_y_m_trial_ci95"),
    ("rmse_z_m_trial_mean", "rmse_z_m_trial_ci95"),
    (
        "placement_error_y_m_trial_mean",
        "placement_error_y_m_trial_ci95",
    ),
    (
        "placement_error_z_m_trial_mean",
        "placement_error_z_m_trial_ci95",
    ),
];

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, options)?;
    let mut sq = [0.0f64; 3];
    let mut samples = 0usize;
    let (mut place_y, mut place_z, mut placed) = (0.0, 0.0, 0usize);
    let mut runs: Vec<(String, Run)> = Vec::new();
    // Per trial: rmse x, y, z and placement error y, z (NaN if not placed).
    let mut per_trial: Vec<[f64; 5]> = Vec::new();
    for i in 0..TRIALS {
        let seed = options.seed.wrapping_add(i);
        let mut draw = Rng::stream(seed, 99);
        let y0 = 0.6 * draw.uniform() - 0.3;
        let z0 = 0.6 * draw.uniform() - 0.3;
        let start = Vector3::new(START_X_M, y0, HOVER[2] + z0);
        let mut plant = Plant::new(options.plant_config(seed)?).map_err(SimError::Plant)?;
        plant
            .reset_hover(start, 0.0, &ArmPose::workspace_centre())
            .map_err(SimError::Plant)?;
        let lever = plant.tip_world() - start;
        let target = Vector3::new(0.0, 0.0, HOVER[2]);
        let plane = Plane::vertical_wall(target.x, target.y, 0.0)
            .ok_or_else(|| SimError::Build(String::from("target not finite")))?
            .with_magnet(MAGNET_DEFAULT_N);
        plant.add_plane(plane).map_err(SimError::Plant)?;
        let touch = target - lever;
        let standoff = touch - Vector3::new(STANDOFF_M, 0.0, 0.0);
        let push_x = touch.x + PUSH_M;
        let setpoint = move |t: f64| {
            let axis = |k: usize| min_jerk(start[k], standoff[k], TRAJECTORY.0, TRAJECTORY.1, t);
            let (mut x, mut vx, mut ax) = axis(0);
            let (y, vy, ay) = axis(1);
            let (z, vz, az) = axis(2);
            if t >= FINAL.0 {
                (x, vx, ax) = min_jerk(standoff.x, push_x, FINAL.0, FINAL.1, t);
            }
            Setpoint {
                position_world: Vector3::new(x, y, z),
                velocity_world: Vector3::new(vx, vy, vz),
                acceleration_world: Vector3::new(ax, ay, az),
                yaw: 0.0,
                ee_desired: None,
            }
        };
        let plant = super::armed(NAME, plant, options)?;
        let run = simulate(
            controller.as_mut(),
            plant,
            100.0,
            options.duration_s(DURATION_S),
            setpoint,
            |_, _| {},
        )?;
        let r = &run.records;
        let contact_t = r
            .iter()
            .find(|r| r.in_contact)
            .map_or(DURATION_S, |r| r.time_s);
        let (mut trial_sq, mut trial_n) = ([0.0f64; 3], 0usize);
        for rec in r
            .iter()
            .filter(|r| r.time_s >= TRAJECTORY.0 && r.time_s < contact_t)
        {
            let e = rec.truth.position_world - rec.setpoint.position_world;
            for k in 0..3 {
                sq[k] += e[k] * e[k];
                trial_sq[k] += e[k] * e[k];
            }
            samples += 1;
            trial_n += 1;
        }
        let tn = trial_n.max(1) as f64;
        let mut trial = [
            (trial_sq[0] / tn).sqrt(),
            (trial_sq[1] / tn).sqrt(),
            (trial_sq[2] / tn).sqrt(),
            f64::NAN,
            f64::NAN,
        ];
        if contact_t < DURATION_S - 2.5 {
            let ty = mean_over(r, contact_t + 1.5, contact_t + 2.5, |r| {
                r.tip_world.y - target.y
            });
            let tz = mean_over(r, contact_t + 1.5, contact_t + 2.5, |r| {
                r.tip_world.z - target.z
            });
            place_y += ty.abs();
            place_z += tz.abs();
            placed += 1;
            trial[3] = ty.abs();
            trial[4] = tz.abs();
        }
        per_trial.push(trial);
        runs.push((format!("tracking-trial-{i:02}"), run));
    }
    let n = samples.max(1) as f64;
    let p = placed.max(1) as f64;
    let nan_if_none = |v: f64| if placed == 0 { f64::NAN } else { v };
    let mut metrics = vec![
        ("trials", TRIALS as f64),
        ("rmse_x_m", (sq[0] / n).sqrt()),
        ("rmse_y_m", (sq[1] / n).sqrt()),
        ("rmse_z_m", (sq[2] / n).sqrt()),
        ("placement_error_y_m", nan_if_none(place_y / p)),
        ("placement_error_z_m", nan_if_none(place_z / p)),
        ("trials_in_contact", placed as f64),
    ];
    for (k, names) in TRIAL_METRICS.iter().enumerate() {
        let values: Vec<f64> = per_trial.iter().map(|t| t[k]).collect();
        let ci = MeanCi::of(&values);
        metrics.push((names.0, ci.mean));
        metrics.push((names.1, ci.half_width));
    }
    Ok(outcome(NAME, entry, options, metrics, runs))
}
