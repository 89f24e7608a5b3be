//! `wall` (paper section V-B, fig. 9): a vertical wall normal to x, the
//! desired position behind it, base stiff/compliant × arm stiff/compliant.
//!
//! Geometry and timeline (assumed; the paper gives none): hover at
//! (0, 0, 1.5) m with the arm at the workspace centre, the tool tip
//! ≈0.455 m ahead of the CoM; the wall 0.35 m beyond the tip, so the base
//! touches at x ≈ 0.35 m; x_d moves by minimum jerk from 0 to 0.30 m (5 cm
//! before the touching point) over 3-9 s, then at a slow 0.03 m/s (the
//! paper's "slow approach velocities", section IV-A) to 0.55 m, 0.2 m behind
//! the touching point, reached at ≈17.3 s; holds until 25 s, returns to 0
//! over 25-30 s; the run ends at 33 s. Contact metrics are means over
//! 20-25 s. The wall is the plant's default contact ([`Plane::new`]).
//!
//! Why the combinations order as in fig. 9: with a stiff arm the tip, hence
//! the base, is pinned at the wall whatever the base does (only the wall's
//! and the servos' own stiffness let a harder push get closer); with the
//! compliant arm the servos yield above ≈0.06 N·m (≈1.7 N at the tip), so the
//! stiff base, which pushes harder (`K_p (x_d − x)` against the compliant
//! base's series `K_p K_v / (K_p + K_v)`), retracts the arm further and gets
//! closer to x_d.

use super::{build, outcome, Outcome, ScenarioError, ScenarioOptions};
use crate::registry::{Compliance, Entry};
use crate::run::{max_over, mean_over, min_jerk, paper_plant, simulate, Run, SimError};
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_plant::contact::{Plane, Plate};
use apm_plant::Plant;
use nalgebra::Vector3;

/// Scenario name.
pub const NAME: &str = "wall";
/// One line.
pub const SUMMARY: &str = "vertical wall normal to x, x_d 0.2 m behind the touching point (fig. 9: base × arm compliance)";
/// Hover point, m.
pub const HOVER: [f64; 3] = [0.0, 0.0, 1.5];
/// Free distance from the tool tip to the wall at the start, m.
pub const GAP_M: f64 = 0.35;
/// How far behind the touching point x_d ends, m.
pub const BEHIND_M: f64 = 0.2;
/// Pull-off force of the magnetic tip where a scenario uses one, N
/// (assumed: a small permanent magnet).
pub const MAGNET_DEFAULT_N: f64 = 6.0;
/// Approach (min-jerk) to the pre-contact point, s.
pub const APPROACH: (f64, f64) = (3.0, 9.0);
/// Distance before the touching point where the slow approach starts, m.
pub const PRE_CONTACT_M: f64 = 0.05;
/// Speed of the slow approach, m/s.
pub const SLOW_SPEED_MPS: f64 = 0.03;
/// Retreat (min-jerk), s.
pub const RETREAT: (f64, f64) = (25.0, 30.0);
/// Contact window, s.
pub const CONTACT: (f64, f64) = (20.0, 25.0);
/// Run length, s.
pub const DURATION_S: f64 = 33.0;

/// The paper's figures (fig. 9): orderings only, no absolute values.
pub const PAPER: &[(&str, &str)] = &[(
    "contact_x_minus_xd_m",
    "|x − x_d|: b_s < b_c; m_c < m_s; base dominates (fig. 9)",
)];

/// Report columns.
pub const REPORT: &[&str] = &[
    "contact_x_minus_xd_m",
    "mean_contact_force_n",
    "arm_retraction_m",
    "max_servo_torque_nm",
    "max_servo_load_torque_nm",
    "max_servo_torque_over_cap_nm",
    "contact_fraction",
];

/// `apm reproduce` runs every controller with both arms.
pub fn variants(_: &'static Entry) -> Vec<ScenarioOptions> {
    [Compliance::Stiff, Compliance::Compliant]
        .into_iter()
        .map(|a| ScenarioOptions {
            arm: Some(a),
            ..ScenarioOptions::default()
        })
        .collect()
}

/// The wall set-up shared with `angled-wall` and `tracking`.
#[derive(Clone, Copy, Debug)]
pub struct WallSetup {
    /// Base x at which the tip touches the (unturned) wall, m.
    pub x_touch: f64,
    /// The wall's point on the approach line (tip's y, z), world, m.
    pub wall_point: Vector3<f64>,
}

/// A hovering plant with the wall `GAP_M` ahead of the tip, turned by
/// `yaw_rad` about z through the point the tip would touch, magnetic if
/// `magnet_n` is given, with the tool as a flat plate if `plate` is.
pub fn wall_plant(
    seed: u64,
    yaw_rad: f64,
    magnet_n: Option<f64>,
    plate: Option<Plate<f64>>,
) -> Result<(Plant<f64>, WallSetup), SimError> {
    wall_plant_with(paper_plant(seed), yaw_rad, magnet_n, plate)
}

/// [`wall_plant`] from the plant configuration `config`.
pub fn wall_plant_with(
    config: apm_plant::PlantConfig<f64>,
    yaw_rad: f64,
    magnet_n: Option<f64>,
    plate: Option<Plate<f64>>,
) -> Result<(Plant<f64>, WallSetup), SimError> {
    let p0 = Vector3::from(HOVER);
    let mut plant = Plant::new(config).map_err(SimError::Plant)?;
    plant
        .reset_hover(p0, 0.0, &ArmPose::workspace_centre())
        .map_err(SimError::Plant)?;
    let tip = plant.tip_world();
    let wall_point = Vector3::new(tip.x + GAP_M, tip.y, tip.z);
    let mut plane = Plane::vertical_wall(wall_point.x, wall_point.y, yaw_rad)
        .ok_or_else(|| SimError::Build(String::from("wall geometry is not finite")))?;
    if let Some(f) = magnet_n {
        plane = plane.with_magnet(f);
    }
    if let Some(p) = plate {
        plane = plane.with_plate(p);
    }
    plant.add_plane(plane).map_err(SimError::Plant)?;
    Ok((
        plant,
        WallSetup {
            x_touch: p0.x + GAP_M,
            wall_point,
        },
    ))
}

/// The timing of an approach-hold-retreat along x: min-jerk from hover to
/// `PRE_CONTACT_M` before the touching point over `approach` (s), on at
/// `SLOW_SPEED_MPS` to the push point, hold, min-jerk back over `retreat`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ApproachSchedule {
    /// Hover position, m.
    pub hover: [f64; 3],
    /// Start and end of the min-jerk approach, s.
    pub approach: (f64, f64),
    /// Start and end of the min-jerk retreat, s.
    pub retreat: (f64, f64),
}

impl ApproachSchedule {
    /// The wall scenario's: hover at [`HOVER`], approach [`APPROACH`],
    /// retreat [`RETREAT`].
    pub const WALL: Self = Self {
        hover: HOVER,
        approach: APPROACH,
        retreat: RETREAT,
    };

    /// The setpoint at `t` for the touching point at base x `x_touch` and
    /// the push point `x_final` (m); yaw 0, no arm task.
    pub fn setpoint(&self, x_touch: f64, x_final: f64, t: f64) -> Setpoint<f64> {
        let p0 = Vector3::from(self.hover);
        let (approach, retreat) = (self.approach, self.retreat);
        let x_pre = x_touch - PRE_CONTACT_M;
        let slow_end = approach.1 + (x_final - x_pre) / SLOW_SPEED_MPS;
        let (x, v, a) = if t >= retreat.0 {
            min_jerk(x_final, p0.x, retreat.0, retreat.1, t)
        } else if t < approach.1 {
            min_jerk(p0.x, x_pre, approach.0, approach.1, t)
        } else if t < slow_end {
            (
                x_pre + SLOW_SPEED_MPS * (t - approach.1),
                SLOW_SPEED_MPS,
                0.0,
            )
        } else {
            (x_final, 0.0, 0.0)
        };
        Setpoint {
            position_world: Vector3::new(x, p0.y, p0.z),
            velocity_world: Vector3::new(v, 0.0, 0.0),
            acceleration_world: Vector3::new(a, 0.0, 0.0),
            yaw: 0.0,
            ee_desired: None,
        }
    }
}

/// The approach-hold-retreat setpoint of the wall scenarios
/// ([`ApproachSchedule::WALL`]).
pub fn approach_setpoint(x_touch: f64, x_final: f64, t: f64) -> Setpoint<f64> {
    ApproachSchedule::WALL.setpoint(x_touch, x_final, t)
}

/// Contact metrics common to `wall` and `angled-wall`.
pub fn contact_metrics(run: &Run) -> Vec<(&'static str, f64)> {
    let r = &run.records;
    let (a, b) = CONTACT;
    let z0 = r.first().map_or(f64::NAN, |r| r.arm_pose.z_e);
    let abs_max = |v: &[f64; 3]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    vec![
        (
            "contact_x_minus_xd_m",
            mean_over(r, a, b, |r| {
                r.truth.position_world.x - r.setpoint.position_world.x
            }),
        ),
        (
            "mean_contact_force_n",
            mean_over(r, a, b, |r| r.tip_force_world.norm()),
        ),
        (
            "peak_contact_force_n",
            max_over(r, 0.0, f64::INFINITY, |r| r.tip_force_peak_n),
        ),
        (
            "arm_retraction_m",
            z0 - mean_over(r, a, b, |r| r.arm_pose.z_e),
        ),
        (
            "max_servo_torque_nm",
            max_over(r, 0.0, f64::INFINITY, |r| {
                abs_max(&r.servo_motor_torques_nm)
            }),
        ),
        (
            "max_servo_load_torque_nm",
            max_over(r, 0.0, f64::INFINITY, |r| abs_max(&r.servo_load_torques_nm)),
        ),
        (
            "max_servo_torque_over_cap_nm",
            max_over(r, 0.0, f64::INFINITY, |r| r.servo_torque_over_cap_nm),
        ),
        (
            "torque_cap_nm",
            r.first().map_or(f64::NAN, |r| r.command.torque_caps_nm[0]),
        ),
        (
            "contact_fraction",
            mean_over(r, a, b, |r| if r.in_contact { 1.0 } else { 0.0 }),
        ),
        (
            "max_abs_y_m",
            max_over(r, 0.0, f64::INFINITY, |r| {
                (r.truth.position_world.y - r.setpoint.position_world.y).abs()
            }),
        ),
    ]
}

/// Runs the scenario.
pub fn run(entry: &'static Entry, options: &ScenarioOptions) -> Result<Outcome, ScenarioError> {
    let mut controller = build(entry, options)?;
    let (plant, setup) = wall_plant_with(options.plant_config(options.seed)?, 0.0, None, None)?;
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
    let mut metrics = contact_metrics(&run);
    metrics.insert(0, ("x_touch_m", setup.x_touch));
    metrics.insert(1, ("x_d_m", x_final));
    let label = format!("wall{}", label_suffix(options));
    Ok(outcome(NAME, entry, options, metrics, vec![(label, run)]))
}

/// `-base-stiff-arm-compliant`-style suffix for file names.
pub fn label_suffix(o: &ScenarioOptions) -> String {
    let mut s = String::new();
    if let Some(b) = o.base {
        s.push_str("-base-");
        s.push_str(b.as_str());
    }
    if let Some(a) = o.arm {
        s.push_str("-arm-");
        s.push_str(a.as_str());
    }
    if let Some(k) = o.yaw_shaping_stiffness {
        s.push_str(&format!("-kpsi-{k}").replace('.', "p"));
    }
    s
}
