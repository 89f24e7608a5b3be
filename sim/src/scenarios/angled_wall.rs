//! `angled-wall` (paper section V-C, fig. 10): the `wall` turned 15° about z
//! through the point the tip first touches, with a magnetic tip, approached
//! along x; yaw state shaping (eq. 12) lets the base turn towards it.
//!
//! Timeline (assumed, after fig. 10): the `wall` approach (x_d ends 0.2 m
//! behind the touching point, slow final approach, hold to 25 s, back over
//! 25-30 s); the magnet ([`MAGNET_DEFAULT_N`], 6 N pull-off) holds until the
//! retreat pulls harder; the run ends at 36 s. Steady yaw is the mean over
//! 20-25 s. The tool is a flat magnetic plate ([`Plate::assumed`]).
//!
//! # What turns the base (yaw torques about the CoM in steady contact)
//!
//! - The plate sits flush on the wall, turned 15° from the base; the arm's
//!   servos, pulling `ψ_e` back to its setpoint, pass a moment *towards* the
//!   wall's orientation to the base, as large as their torque caps let them
//!   hold (`steady_plate_moment_z_nm`).
//! - The tip force acts 0.45 m ahead of the CoM (eq. 8,
//!   `steady_lever_torque_z_nm`). The tip sticks, so its sideways part is
//!   what the base's y loop pushes with, and that is set by where seating the
//!   plate left the base: turning the 3 cm tool 15° about the platform with
//!   the tip held shifts the base ≈ 8 mm sideways, and the position loop's
//!   pull back (≈ 0.2 N) turns the base *away* by ≈ 0.06-0.09 N·m.
//! - The inner loop's yaw stiffness is `k_att (1 − 1/K_ψ)` under shaping
//!   (eq. 12), and its rate integral (PX4's, up to 0.17 N·m here) removes a
//!   steady yaw error entirely in the long run: the "steady" yaw of fig. 10
//!   and of this window is the slow decay after contact (ψ_r following ψ),
//!   slower and larger for a K_ψ nearer 1.
//!
//! With the compliant caps (0.06 N·m) the servos hold only ≈ 0.02 N·m of
//! plate moment, less than the lever, and the base turns slightly away. The
//! paper does not say which caps flew in section V-C; it ascribes the ≈6°
//! to `M_ψ, B_ψ, K_ψ` alone, i.e. to an arm that passed the plate's moment
//! on. So this scenario runs the stiff caps (0.28 N·m: ≈ 0.12 N·m held)
//! unless `--arm` or `--config` says otherwise; `--arm compliant` shows the
//! other case.
//!
//! # Why this plant cannot hold ≈6°
//!
//! Quasi-statically, `ψ = (τ − τ_I) / (I_zz K_P,rate k_ψ (1 − 1/K_ψ))`:
//! `τ` the net contact yaw torque (plate moment + lever), `τ_I` what the
//! yaw-rate integral carries, all of `τ` up to PX4's MC_YR_INT_LIM (0.3 of
//! the yaw authority, 2 rad/s² × I_zz = 0.17 N·m here). The net torque in
//! steady contact stays below that limit for every cap (≤ 0.06 N·m stiff,
//! ≈ 0.15 N·m where the plate tips), so at PX4's defaults the yaw decays
//! to zero; without the integral it settles near 1.5°, where the plate's
//! moment, shrinking as the base aligns, meets the 0.63 N·m/rad stiffness.
//! `apm reproduce`'s fidelity section ([`crate::fidelity`]) sweeps the
//! integral limit and tabulates both torques.

use super::wall::{
    approach_setpoint, contact_metrics, label_suffix, wall_plant_with, BEHIND_M, MAGNET_DEFAULT_N,
};
use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::{Compliance, Entry};
use crate::run::{max_over, mean_over, simulate, true_rpy};
use apm_core::rotation::wrap_pi;
use apm_plant::contact::Plate;

/// Scenario name.
pub const NAME: &str = "angled-wall";
/// One line.
pub const SUMMARY: &str =
    "the wall turned 15° about z, magnetic tip, yaw shaping (fig. 10: steady yaw ≈6°)";
/// The wall's turn about z, rad.
pub const WALL_YAW_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;
/// Steady window, s.
pub const STEADY: (f64, f64) = (20.0, 25.0);
/// Run length, s.
pub const DURATION_S: f64 = 36.0;

/// The paper's figure: ≈6° of the wall's ≈15° (fig. 10).
pub const PAPER: &[(&str, &str)] = &[("steady_yaw_rad", "≈0.105 (6° of 15°, fig. 10)")];

/// Report columns.
pub const REPORT: &[&str] = &[
    "steady_yaw_rad",
    "steady_reference_yaw_rad",
    "yaw_fraction_of_wall",
    "steady_plate_moment_z_nm",
    "steady_lever_torque_z_nm",
    "contact_x_minus_xd_m",
    "mean_contact_force_n",
    "magnet_release_s",
    "max_abs_yaw_after_release_rad",
];

/// Every controller as registered; controllers with yaw shaping also with
/// K_ψ 1.2 and 3 (a lower K_ψ should turn further).
pub fn variants(entry: &'static Entry) -> Vec<ScenarioOptions> {
    let mut v = vec![ScenarioOptions::default()];
    if has_yaw_shaping(entry) {
        for k in [1.2, 3.0] {
            v.push(ScenarioOptions {
                yaw_shaping_stiffness: Some(k),
                ..ScenarioOptions::default()
            });
        }
    }
    v
}

/// Whether the entry's default configuration has yaw shaping switched on.
pub fn has_yaw_shaping(entry: &'static Entry) -> bool {
    let Ok(text) = entry.default_config_toml() else {
        return false;
    };
    let Ok(v) = text.parse::<toml::Table>() else {
        return false;
    };
    v.get("yaw_shaping")
        .and_then(|s| s.get("enabled"))
        .and_then(|e| e.as_bool())
        .unwrap_or(false)
}

/// The options the controller is built with: the stiff arm unless the
/// options choose the arm or give a configuration, whole or partial
/// (module docs).
pub fn build_options(options: &ScenarioOptions) -> ScenarioOptions {
    let mut o = options.clone();
    if o.arm.is_none()
        && o.config_toml.is_none()
        && o.config_set.is_empty()
        && o.config_table.is_none()
    {
        o.arm = Some(Compliance::Stiff);
    }
    o
}

/// Yaw torque about the CoM of the tip force (eq. 8), N·m.
fn lever_torque_z(r: &apm_plant::StepRecord<f64>) -> f64 {
    (r.tip_world - r.truth.position_world)
        .cross(&r.tip_force_world)
        .z
}

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, &build_options(options))?;
    let (plant, setup) = wall_plant_with(
        options.plant_config(options.seed)?,
        WALL_YAW_RAD,
        Some(MAGNET_DEFAULT_N),
        Some(Plate::assumed()),
    )?;
    let x_final = setup.x_touch + BEHIND_M;
    let plant = super::armed(NAME, plant, options)?;
    let run = simulate(
        controller.as_mut(),
        plant,
        100.0,
        options.duration_s(DURATION_S),
        |t| approach_setpoint(setup.x_touch, x_final, t),
        |_, _| {},
    )?;
    let r = &run.records;
    let (a, b) = STEADY;
    let yaw = mean_over(r, a, b, |r| true_rpy(r)[2]);
    let release = r
        .windows(2)
        .find(|w| w[0].magnet_attached && !w[1].magnet_attached && w[1].time_s > b)
        .map_or(f64::NAN, |w| w[1].time_s);
    let after = if release.is_finite() {
        max_over(r, release, release + 3.0, |r| wrap_pi(true_rpy(r)[2]).abs())
    } else {
        f64::NAN
    };
    let mut metrics = vec![
        ("wall_yaw_rad", WALL_YAW_RAD),
        ("steady_yaw_rad", yaw),
        (
            "steady_reference_yaw_rad",
            mean_over(r, a, b, |r| r.command.reference_yaw),
        ),
        ("yaw_fraction_of_wall", yaw / WALL_YAW_RAD),
        (
            "steady_lever_torque_z_nm",
            mean_over(r, a, b, lever_torque_z),
        ),
        (
            // No disturbance here: the rest of τ_e is the plate's moment.
            "steady_plate_moment_z_nm",
            mean_over(r, a, b, |r| r.external_torque_world.z - lever_torque_z(r)),
        ),
        ("magnet_release_s", release),
        ("max_abs_yaw_after_release_rad", after),
    ];
    metrics.extend(contact_metrics(&run));
    let label = format!("angled-wall{}", label_suffix(options));
    Ok(outcome(NAME, entry, options, metrics, vec![(label, run)]))
}
