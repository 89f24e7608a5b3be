//! `apm soak`: hours of alternating contact and free flight, with noise,
//! for each selected controller, checked as it runs.
//!
//! The plant runs without a break for the whole soak, one 60 s cycle after
//! another (times relative to the cycle's start, SI units):
//!
//! | s | phase |
//! | --- | --- |
//! | 0 | the previous cycle's wall is replaced by this cycle's (the tip is ≥ 0.25 m away) |
//! | 0-6 | min-jerk approach to 5 cm before the touching point |
//! | 6-≤14.3 | slow approach at 0.03 m/s to `push` behind the touching point (contact) |
//! | ≤14.3-20 | hold: pushing against the wall |
//! | 20-25 | min-jerk retreat to the hover point (detach; pull-off where the tip is magnetic) |
//! | 25-60 | free hover; a string gust at the CoM at 28 s, released by 31.5 s |
//! | 35-45 | (free) the arm is asked for the cycle's task pose, θ_e up to 1 rad, past the box's π/4 (the QP's workspace and rate rows bind), then for the default pose again |
//!
//! Each cycle draws its wall (yaw, gap, magnet), its push depth, arm task
//! and gust from its own random stream of the seed and the cycle index, so the cycles
//! differ, and cycle `k` is the same whatever the soak's length. The sensor
//! noise of the plant (IMU, 100 Hz motion capture with latency) runs on
//! throughout.
//!
//! Checked over the run, streaming (no record is kept):
//!
//! - every value of every record (truth, measurements, setpoint, command,
//!   arm, contact, rotors) is finite;
//! - at the end of each free phase the admittance reference
//!   `reference_position_world`, averaged over the phase's last
//!   [`RESIDUAL_WINDOW_S`], is within [`RESIDUAL_LIMIT_M`] of the setpoint,
//!   the tip is off the wall and any magnet let go. A mean, because the
//!   reference carries the force estimate's noise through eq. 10 (white
//!   accelerometer noise and motion-capture noise, low-passed by the
//!   estimator and the admittance): single samples scatter by ≈ 0.4 mm per
//!   axis for `paper-compliant` (K_v = 25 N/m), the 5 s mean by ≈ 0.15 mm.
//!   The last sample alone is reported beside it, not checked;
//! - every cycle touched its wall;
//! - resident memory (`VmRSS`), sampled at the end of every cycle, grows by
//!   less than [`RSS_GROWTH_LIMIT_KIB`] after the warm-up cycles.
//!
//! The plant is the paper's ([`PlantConfig::paper`](apm_plant::PlantConfig::paper)) with the accelerometer's
//! constant bias removed, as an IMU calibration removes it: with it, the force
//! estimate carries `m b` ≈ (0.05, −0.04, 0.07) N for ever, and eq. 10 turns
//! that into a standing reference offset `m b / K_v` ≈ 2-3 mm, a calibration
//! matter rather than the return of the admittance this checks. The white
//! noise stays.

use crate::registry::{self, Entry};
use crate::run::{paper_plant, thread_cpu_s};
use crate::scenarios::wall::ApproachSchedule;
use apm_core::interface::{Command, Measurements, Setpoint, Status};
use apm_core::kinematics::ArmPose;
use apm_core::rng::Rng;
use apm_plant::contact::Plane;
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::{ClosedLoop, Plant, PlantError, RunError, StepRecord};
use nalgebra::Vector3;
use std::io::Write;
use std::time::Instant;

/// Length of one cycle, s.
pub const CYCLE_S: f64 = 60.0;
/// Hover point, world, m.
pub const HOVER_M: [f64; 3] = [0.0, 0.0, 1.5];
/// Outer (controller) rate, Hz: the paper's motion-capture rate.
pub const OUTER_RATE_HZ: f64 = 100.0;
/// Min-jerk approach to the pre-contact point, s into the cycle.
pub const APPROACH_S: (f64, f64) = (0.0, 6.0);
/// The slow approach's start before the touching point and its speed: the
/// `wall` scenario's (the paper's "slow approach velocities", section IV-A).
pub use crate::scenarios::wall::{PRE_CONTACT_M, SLOW_SPEED_MPS};
/// Min-jerk retreat to the hover point, s into the cycle.
pub const RETREAT_S: (f64, f64) = (20.0, 25.0);
/// Start of the gust in the free phase, s into the cycle.
pub const GUST_START_S: f64 = 28.0;
/// Ramp of the gust, s.
pub const GUST_RAMP_S: f64 = 0.5;
/// Largest |p_r − p_d| allowed at the end of a free phase, m.
pub const RESIDUAL_LIMIT_M: f64 = 1e-3;
/// The end of the free phase over which p_r − p_d is averaged, s.
pub const RESIDUAL_WINDOW_S: f64 = 5.0;
/// When the arm's task pose is asked for, s into the cycle. In free flight
/// only: pushed against the wall with the tool tilted, the compliant arm
/// folds past its stops and the plant's contact then gives tip forces of
/// hundreds of newtons, outside what its spring-damper contact models.
pub const ARM_TASK_S: (f64, f64) = (35.0, 45.0);
/// Largest growth of the resident set after warm-up, KiB. A leak of one
/// 32-byte block per outer step would add ≈ 11 MiB per simulated hour.
pub const RSS_GROWTH_LIMIT_KIB: u64 = 1024;
/// The controllers soaked by default.
pub const DEFAULT_CONTROLLERS: &[&str] = &["paper-compliant", "qp-clarabel"];
/// Ranges the cycles draw from (uniform), SI units.
pub mod ranges {
    use core::f64::consts::PI;

    /// Wall yaw about z, rad (±10°).
    pub const WALL_YAW_RAD: (f64, f64) = (-PI / 18.0, PI / 18.0);
    /// Free distance from the hovering tip to the wall, m.
    pub const GAP_M: (f64, f64) = (0.25, 0.40);
    /// How far behind the touching point the setpoint ends, m.
    pub const PUSH_M: (f64, f64) = (0.05, 0.20);
    /// Share of the cycles with a magnetic tip.
    pub const MAGNET_SHARE: f64 = 0.5;
    /// Pull-off force of a magnetic tip, N.
    pub const MAGNET_PULL_OFF_N: (f64, f64) = (1.0, 4.0);
    /// Gust magnitude (horizontal, any direction), N.
    pub const GUST_N: (f64, f64) = (0.5, 3.0);
    /// Gust hold, s.
    pub const GUST_HOLD_S: (f64, f64) = (1.0, 3.0);
    /// Task extension z_e, m (the box is 0.13-0.22 m).
    pub const TASK_Z_E_M: (f64, f64) = (0.15, 0.21);
    /// Task θ_e, rad (the box is ±π/4).
    pub const TASK_THETA_E_RAD: (f64, f64) = (-1.0, 1.0);
    /// Task ψ_e, rad.
    pub const TASK_PSI_E_RAD: (f64, f64) = (-0.3, 0.3);
}

/// Index of the soak's random streams (the plant's use 1-3).
const STREAM_BASE: u64 = 0x50A4_0000;

/// What to soak: `apm soak`'s options, typed.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakPlan {
    /// Simulated hours per controller (whole 60 s cycles, at least one).
    pub hours: f64,
    /// Seed of the plant's noise and of the cycles' draws.
    pub seed: u64,
    /// The controllers.
    pub controllers: Vec<String>,
    /// Print one JSON object instead of the table.
    pub json: bool,
}

impl Default for SoakPlan {
    fn default() -> Self {
        Self {
            hours: 1.0,
            seed: 1,
            controllers: DEFAULT_CONTROLLERS.iter().map(|s| s.to_string()).collect(),
            json: false,
        }
    }
}

/// Why a soak could not run or did not pass.
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// `--hours` not finite, not positive or above [`SoakOptions::MAX_HOURS`].
    #[error("--hours {0}: must be finite, > 0 and <= {max}", max = SoakOptions::MAX_HOURS)]
    Hours(f64),
    /// No such controller.
    #[error("unknown controller '{0}' (known: {known})", known = registry::names().join(", "))]
    UnknownController(String),
    /// The controller could not be built.
    #[error("{controller}: {source}")]
    Build {
        /// Its name.
        controller: &'static str,
        /// Why.
        source: registry::BuildError,
    },
    /// The plant or the wall could not be set up.
    #[error("{controller}: plant: {error}")]
    Plant {
        /// The controller soaked.
        controller: &'static str,
        /// Why.
        error: PlantError,
    },
    /// The closed loop stopped (controller error, non-finite command,
    /// divergence).
    #[error("{controller}: cycle {cycle}: {error}")]
    Run {
        /// The controller soaked.
        controller: &'static str,
        /// The cycle it stopped in.
        cycle: u64,
        /// Why.
        error: RunError<f64>,
    },
    /// A check failed (exit status 1, as every check that falls short); the
    /// summary is printed first.
    #[error("soak check failed: {0}")]
    Failed(String),
    /// Writing the summary.
    #[error("stdout: {0}")]
    Io(#[from] std::io::Error),
}

impl SoakError {
    /// The process exit status.
    pub fn exit_code(&self) -> u8 {
        match self {
            SoakError::Hours(_) | SoakError::UnknownController(_) | SoakError::Build { .. } => 2,
            SoakError::Failed(_) => 1,
            SoakError::Io(_) | SoakError::Plant { .. } | SoakError::Run { .. } => 1,
        }
    }
}

/// Options of [`soak`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoakOptions {
    /// Whole cycles to run.
    pub cycles: u64,
    /// Seed.
    pub seed: u64,
}

impl SoakOptions {
    /// Longest soak accepted, simulated hours (a week).
    pub const MAX_HOURS: f64 = 168.0;

    /// The cycles that cover `hours` (rounded up, at least one).
    pub fn from_hours(hours: f64, seed: u64) -> Result<Self, SoakError> {
        if !(hours.is_finite() && hours > 0.0 && hours <= Self::MAX_HOURS) {
            return Err(SoakError::Hours(hours));
        }
        let cycles = ((hours * 3600.0 / CYCLE_S) - 1e-9).ceil().max(1.0) as u64;
        Ok(Self { cycles, seed })
    }

    /// Cycles counted as warm-up for the memory check: the first tenth, at
    /// least one (none of a one-cycle soak's samples would remain otherwise,
    /// so a one-cycle soak has no memory check).
    pub fn warm_up_cycles(&self) -> u64 {
        (self.cycles / 10).max(1)
    }

    /// Simulated seconds.
    pub fn sim_s(&self) -> f64 {
        self.cycles as f64 * CYCLE_S
    }
}

/// What one cycle does, drawn from its own stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CyclePlan {
    /// Wall yaw about z, rad.
    pub wall_yaw_rad: f64,
    /// Free distance from the hovering tip to the wall, m.
    pub gap_m: f64,
    /// How far behind the touching point the setpoint goes, m.
    pub push_m: f64,
    /// Pull-off force of the magnetic tip, N (`None`: not magnetic).
    pub magnet_pull_off_n: Option<f64>,
    /// The gust's force, world (horizontal), N.
    pub gust_world_n: Vector3<f64>,
    /// The gust's hold, s.
    pub gust_hold_s: f64,
    /// The arm's task pose during the contact phase.
    pub arm_task: ArmPose<f64>,
}

impl CyclePlan {
    /// The plan of cycle `cycle` of seed `seed`.
    pub fn draw(seed: u64, cycle: u64) -> Self {
        let mut rng = Rng::stream(seed, STREAM_BASE.wrapping_add(cycle));
        let mut u = |(a, b): (f64, f64)| a + (b - a) * rng.uniform();
        let wall_yaw_rad = u(ranges::WALL_YAW_RAD);
        let gap_m = u(ranges::GAP_M);
        let push_m = u(ranges::PUSH_M);
        let magnetic = u((0.0, 1.0)) < ranges::MAGNET_SHARE;
        let pull_off = u(ranges::MAGNET_PULL_OFF_N);
        let gust_n = u(ranges::GUST_N);
        let gust_dir = u((-std::f64::consts::PI, std::f64::consts::PI));
        let gust_hold_s = u(ranges::GUST_HOLD_S);
        let arm_task = ArmPose::new(
            u(ranges::TASK_Z_E_M),
            u(ranges::TASK_THETA_E_RAD),
            u(ranges::TASK_PSI_E_RAD),
        );
        Self {
            wall_yaw_rad,
            gap_m,
            push_m,
            magnet_pull_off_n: magnetic.then_some(pull_off),
            gust_world_n: Vector3::new(gust_n * gust_dir.cos(), gust_n * gust_dir.sin(), 0.0),
            gust_hold_s,
            arm_task,
        }
    }

    /// The setpoint at `tau` s into the cycle, for the hovering tip's
    /// touching point at base x `x_touch` (m).
    pub fn setpoint(&self, x_touch: f64, tau: f64) -> Setpoint<f64> {
        let schedule = ApproachSchedule {
            hover: HOVER_M,
            approach: APPROACH_S,
            retreat: RETREAT_S,
        };
        let mut sp = schedule.setpoint(x_touch, x_touch + self.push_m, tau);
        sp.ee_desired = (ARM_TASK_S.0..ARM_TASK_S.1)
            .contains(&tau)
            .then_some(self.arm_task);
        sp
    }

    /// The gust of the cycle starting at `t0` (absolute plant time, s).
    pub fn gust(&self, t0: f64) -> Disturbance<f64> {
        Disturbance::string(
            self.gust_world_n,
            Profile::ramp_hold_release(t0 + GUST_START_S, GUST_RAMP_S, self.gust_hold_s, 0.0),
        )
    }
}

/// The first non-finite value of a record, by field name.
pub fn first_non_finite(r: &StepRecord<f64>) -> Option<&'static str> {
    let v3 = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
    let a = |v: &[f64]| v.iter().all(|x| x.is_finite());
    let pose = |p: &ArmPose<f64>| a(&[p.z_e, p.theta_e, p.psi_e]);
    let m: &Measurements<f64> = &r.measurements;
    let c: &Command<f64> = &r.command;
    let sp = &r.setpoint;
    let checks: [(&'static str, bool); 30] = [
        ("time_s", r.time_s.is_finite()),
        ("truth", r.truth.is_finite()),
        (
            "measurements.state.position_world",
            v3(&m.state.position_world),
        ),
        (
            "measurements.state.velocity_world",
            v3(&m.state.velocity_world),
        ),
        (
            "measurements.state.attitude",
            a(m.state.attitude.coords.as_slice()),
        ),
        (
            "measurements.state.angular_velocity_body",
            v3(&m.state.angular_velocity_body),
        ),
        (
            "measurements.specific_force_body",
            v3(&m.specific_force_body),
        ),
        (
            "measurements.servo_torques_nm",
            m.servo_torques_nm.is_none_or(|t| a(&t)),
        ),
        ("setpoint.position_world", v3(&sp.position_world)),
        (
            "setpoint.velocity/acceleration/yaw",
            v3(&sp.velocity_world) && v3(&sp.acceleration_world) && sp.yaw.is_finite(),
        ),
        (
            "setpoint.ee_desired",
            sp.ee_desired.is_none_or(|p| pose(&p)),
        ),
        (
            "command.thrust_n/attitude_rpy",
            c.thrust_n.is_finite() && a(&c.attitude_rpy),
        ),
        ("command.thrust_vector_world", v3(&c.thrust_vector_world)),
        (
            "command.reference_position_world",
            v3(&c.reference_position_world),
        ),
        (
            "command.reference_velocity_world",
            v3(&c.reference_velocity_world),
        ),
        ("command.reference_yaw", c.reference_yaw.is_finite()),
        ("command.force_estimate_world", v3(&c.force_estimate_world)),
        (
            "command.torque_estimate_world",
            v3(&c.torque_estimate_world),
        ),
        ("command.arm_pose", pose(&c.arm_pose)),
        (
            "command.servo_angles_rad/torque_caps_nm",
            a(&c.servo_angles_rad) && a(&c.torque_caps_nm),
        ),
        ("arm_pose", pose(&r.arm_pose)),
        ("tip_world", v3(&r.tip_world)),
        ("servo_angles_rad", a(&r.servo_angles_rad)),
        (
            "servo_motor/load_torques_nm",
            a(&r.servo_motor_torques_nm) && a(&r.servo_load_torques_nm),
        ),
        (
            "servo_torque_over_cap_nm",
            r.servo_torque_over_cap_nm.is_finite(),
        ),
        ("tip_force_world", v3(&r.tip_force_world)),
        ("tip_force_peak_n", r.tip_force_peak_n.is_finite()),
        ("external_force_world", v3(&r.external_force_world)),
        ("external_torque_world", v3(&r.external_torque_world)),
        ("rotor_thrusts_n", a(&r.rotor_thrusts_n)),
    ];
    checks.iter().find(|(_, ok)| !ok).map(|(name, _)| *name)
}

/// Resident set size of this process, KiB (`VmRSS` of
/// `/proc/self/status`), read without allocating; `None` off Linux.
pub fn resident_kib() -> Option<u64> {
    use std::io::Read;
    let mut buf = [0u8; 4096];
    let mut file = std::fs::File::open("/proc/self/status").ok()?;
    let mut len = 0;
    while len < buf.len() {
        match file.read(&mut buf[len..]) {
            Ok(0) => break,
            Ok(n) => len += n,
            Err(_) => return None,
        }
    }
    let text = std::str::from_utf8(&buf[..len]).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The first non-finite value met.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NonFinite {
    /// Simulated time, s.
    pub time_s: f64,
    /// The record's field.
    pub field: &'static str,
}

/// What a soak of one controller measured.
#[derive(Clone, Debug, PartialEq)]
pub struct SoakReport {
    /// The controller.
    pub controller: &'static str,
    /// Cycles run.
    pub cycles: u64,
    /// Simulated seconds.
    pub sim_s: f64,
    /// Outer-step records checked.
    pub records: u64,
    /// Records with a non-finite value.
    pub non_finite_records: u64,
    /// The first of them.
    pub first_non_finite: Option<NonFinite>,
    /// Largest |mean of p_r − p_d| over the end of a free phase
    /// ([`RESIDUAL_WINDOW_S`]), m: the checked residual.
    pub worst_residual_m: f64,
    /// The cycle where it was (0-based).
    pub worst_residual_cycle: u64,
    /// Median over the cycles of that residual, m.
    pub median_residual_m: f64,
    /// Largest |p_r − p_d| of a free phase's last record, m (noise included;
    /// reported, not checked).
    pub worst_last_sample_residual_m: f64,
    /// Free phases that ended more than [`RESIDUAL_LIMIT_M`] off.
    pub residuals_over_limit: u64,
    /// Cycles whose tip touched the wall.
    pub contact_cycles: u64,
    /// Cycles that ended with the tip on the wall or the magnet holding.
    pub stuck_cycles: u64,
    /// Largest tip-force magnitude over the run, N.
    pub peak_tip_force_n: f64,
    /// Steps whose command reports an active constraint (QP rows, or the
    /// paper's saturations).
    pub constrained_steps: u64,
    /// Steps whose command fell back (solver failure, infeasibility).
    pub fallback_steps: u64,
    /// Resident set at the end of the warm-up, KiB (`None` where unknown).
    pub rss_after_warm_up_kib: Option<u64>,
    /// Largest resident set after the warm-up, KiB.
    pub rss_max_kib: Option<u64>,
    /// Resident set at the end, KiB.
    pub rss_end_kib: Option<u64>,
    /// Heap allocations after the warm-up (from the caller's counter).
    pub allocations_after_warm_up: u64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// CPU seconds of the simulating thread (wall where unknown).
    pub cpu_s: f64,
}

impl SoakReport {
    /// Growth of the resident set after the warm-up, KiB (0 where unknown
    /// or with no sample after the warm-up).
    pub fn rss_growth_kib(&self) -> u64 {
        match (self.rss_after_warm_up_kib, self.rss_max_kib) {
            (Some(a), Some(m)) => m.saturating_sub(a),
            _ => 0,
        }
    }

    /// Simulated seconds per CPU second.
    pub fn real_time_factor(&self) -> f64 {
        self.sim_s / self.cpu_s
    }

    /// The checks that failed, one line each (empty: passed).
    pub fn failures(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(nf) = self.first_non_finite {
            v.push(format!(
                "{}: {} records with a non-finite value, the first at t = {} s ({})",
                self.controller, self.non_finite_records, nf.time_s, nf.field
            ));
        }
        if self.residuals_over_limit > 0 {
            v.push(format!(
                "{}: {} free phases ended with |p_r - p_d| over {} mm (worst {:.3} mm, cycle {})",
                self.controller,
                self.residuals_over_limit,
                RESIDUAL_LIMIT_M * 1e3,
                self.worst_residual_m * 1e3,
                self.worst_residual_cycle
            ));
        }
        if self.contact_cycles < self.cycles {
            v.push(format!(
                "{}: only {} of {} cycles touched the wall",
                self.controller, self.contact_cycles, self.cycles
            ));
        }
        if self.stuck_cycles > 0 {
            v.push(format!(
                "{}: {} cycles ended with the tip still on the wall",
                self.controller, self.stuck_cycles
            ));
        }
        if self.rss_growth_kib() >= RSS_GROWTH_LIMIT_KIB {
            v.push(format!(
                "{}: resident memory grew by {} KiB after warm-up (limit {} KiB)",
                self.controller,
                self.rss_growth_kib(),
                RSS_GROWTH_LIMIT_KIB
            ));
        }
        v
    }

    /// The `--json` object of this controller.
    pub fn to_json(&self) -> serde_json::Value {
        let num =
            |v: f64| serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, Into::into);
        serde_json::json!({
            "controller": self.controller,
            "cycles": self.cycles,
            "sim_s": num(self.sim_s),
            "records": self.records,
            "non_finite_records": self.non_finite_records,
            "first_non_finite": self.first_non_finite.map(|n| serde_json::json!({
                "time_s": num(n.time_s),
                "field": n.field,
            })),
            "worst_residual_m": num(self.worst_residual_m),
            "worst_residual_cycle": self.worst_residual_cycle,
            "median_residual_m": num(self.median_residual_m),
            "worst_last_sample_residual_m": num(self.worst_last_sample_residual_m),
            "residuals_over_limit": self.residuals_over_limit,
            "contact_cycles": self.contact_cycles,
            "stuck_cycles": self.stuck_cycles,
            "peak_tip_force_n": num(self.peak_tip_force_n),
            "constrained_steps": self.constrained_steps,
            "fallback_steps": self.fallback_steps,
            "rss_after_warm_up_kib": self.rss_after_warm_up_kib,
            "rss_max_kib": self.rss_max_kib,
            "rss_end_kib": self.rss_end_kib,
            "rss_growth_kib": self.rss_growth_kib(),
            "allocations_after_warm_up": self.allocations_after_warm_up,
            "wall_s": num(self.wall_s),
            "cpu_s": num(self.cpu_s),
            "real_time_factor": num(self.real_time_factor()),
            "passed": self.failures().is_empty(),
        })
    }
}

/// The soak's plant: the paper's with seed `seed`, the accelerometer's
/// constant bias calibrated out (see the module docs), hovering at
/// [`HOVER_M`] with the arm at the workspace centre; and its tool tip
/// there, world, m (each cycle's wall is placed from it).
fn soak_plant(seed: u64) -> Result<(Plant<f64>, Vector3<f64>), PlantError> {
    let mut config = paper_plant(seed);
    config.accelerometer.bias_body = Vector3::zeros();
    let mut plant = Plant::new(config)?;
    plant.reset_hover(Vector3::from(HOVER_M), 0.0, &ArmPose::workspace_centre())?;
    let tip = plant.tip_world();
    Ok((plant, tip))
}

/// Soaks `entry` for `options.cycles` cycles; `allocations` reads the
/// process's heap-allocation counter (a constant where there is none).
pub fn soak_one(
    entry: &'static Entry,
    options: &SoakOptions,
    allocations: &dyn Fn() -> u64,
) -> Result<SoakReport, SoakError> {
    let name = entry.name;
    let mut controller = entry
        .build(&registry::BuildOptions::default())
        .map_err(|source| SoakError::Build {
            controller: name,
            source,
        })?
        .controller;
    let plant_err = |error| SoakError::Plant {
        controller: name,
        error,
    };
    let (plant, tip0) = soak_plant(options.seed).map_err(plant_err)?;
    let mut cl = ClosedLoop::new(plant, OUTER_RATE_HZ).map_err(plant_err)?;
    let steps_per_cycle = (CYCLE_S / cl.outer_dt()).round() as u64;
    let window_steps = (RESIDUAL_WINDOW_S / cl.outer_dt()).round() as u64;
    let warm_up = options.warm_up_cycles();
    let mut residuals = Vec::with_capacity(options.cycles as usize);
    let mut report = SoakReport {
        controller: name,
        cycles: options.cycles,
        sim_s: 0.0,
        records: 0,
        non_finite_records: 0,
        first_non_finite: None,
        worst_residual_m: 0.0,
        worst_residual_cycle: 0,
        median_residual_m: f64::NAN,
        worst_last_sample_residual_m: 0.0,
        residuals_over_limit: 0,
        contact_cycles: 0,
        stuck_cycles: 0,
        peak_tip_force_n: 0.0,
        constrained_steps: 0,
        fallback_steps: 0,
        rss_after_warm_up_kib: None,
        rss_max_kib: None,
        rss_end_kib: None,
        allocations_after_warm_up: 0,
        wall_s: 0.0,
        cpu_s: 0.0,
    };
    let mut allocations_at_warm_up = 0;
    controller.reset();
    let cpu0 = thread_cpu_s();
    let start = Instant::now();
    for cycle in 0..options.cycles {
        let plan = CyclePlan::draw(options.seed, cycle);
        let t0 = cl.time_s();
        let plant = cl.plant_mut();
        plant.clear_planes();
        let x_wall = tip0.x + plan.gap_m;
        let mut wall = Plane::vertical_wall(x_wall, tip0.y, plan.wall_yaw_rad)
            .ok_or_else(|| plant_err(PlantError::Parameter("wall")))?;
        if let Some(f) = plan.magnet_pull_off_n {
            wall = wall.with_magnet(f);
        }
        plant.add_plane(wall).map_err(plant_err)?;
        plant.set_disturbance(plan.gust(t0));
        let x_touch = HOVER_M[0] + plan.gap_m;
        let mut touched = false;
        let mut last = None;
        let mut residual_sum = Vector3::zeros();
        for k in 0..steps_per_cycle {
            let tau = k as f64 * cl.outer_dt();
            let sp = plan.setpoint(x_touch, tau);
            let r = cl
                .step(controller.as_mut(), &sp)
                .map_err(|error| SoakError::Run {
                    controller: name,
                    cycle,
                    error,
                })?;
            report.records += 1;
            if let Some(field) = first_non_finite(&r) {
                report.non_finite_records += 1;
                report.first_non_finite.get_or_insert(NonFinite {
                    time_s: r.time_s,
                    field,
                });
            }
            touched |= r.in_contact;
            report.peak_tip_force_n = report.peak_tip_force_n.max(r.tip_force_peak_n);
            report.constrained_steps += u64::from(!r.command.active.is_empty());
            report.fallback_steps += u64::from(r.command.status == Status::Fallback);
            if k + window_steps >= steps_per_cycle {
                residual_sum += r.command.reference_position_world - r.setpoint.position_world;
            }
            last = Some(r);
        }
        if let Some(r) = last {
            let last_sample =
                (r.command.reference_position_world - r.setpoint.position_world).norm();
            report.worst_last_sample_residual_m =
                report.worst_last_sample_residual_m.max(last_sample);
            let residual = (residual_sum / window_steps.max(1) as f64).norm();

            residuals.push(residual);
            if !(residual <= report.worst_residual_m) {
                report.worst_residual_m = residual;
                report.worst_residual_cycle = cycle;
            }
            if !(residual <= RESIDUAL_LIMIT_M) {
                report.residuals_over_limit += 1;
            }
            if r.in_contact || r.magnet_attached {
                report.stuck_cycles += 1;
            }
        }
        report.contact_cycles += u64::from(touched);
        let rss = resident_kib();
        if cycle + 1 == warm_up {
            report.rss_after_warm_up_kib = rss;
            allocations_at_warm_up = allocations();
        } else if cycle + 1 > warm_up {
            report.rss_max_kib = report.rss_max_kib.max(rss);
        }
        report.rss_end_kib = rss;
    }
    // Read before the clocks: reading the CPU time allocates.
    report.allocations_after_warm_up = allocations().saturating_sub(allocations_at_warm_up);
    report.wall_s = start.elapsed().as_secs_f64();
    report.cpu_s = match (cpu0, thread_cpu_s()) {
        (Some(a), Some(b)) if b > a => b - a,
        _ => report.wall_s,
    };
    report.sim_s = cl.time_s();
    residuals.sort_by(f64::total_cmp);
    if !residuals.is_empty() {
        report.median_residual_m = residuals[residuals.len() / 2];
    }
    Ok(report)
}

/// Soaks every controller of `args` in turn (progress on stderr).
pub fn soak(args: &SoakPlan, allocations: &dyn Fn() -> u64) -> Result<Vec<SoakReport>, SoakError> {
    let options = SoakOptions::from_hours(args.hours, args.seed)?;
    let entries = args
        .controllers
        .iter()
        .map(|n| registry::find(n).ok_or_else(|| SoakError::UnknownController(n.clone())))
        .collect::<Result<Vec<_>, _>>()?;
    let mut reports = Vec::with_capacity(entries.len());
    for entry in entries {
        eprintln!(
            "apm: soaking {} for {} cycles ({} simulated s)",
            entry.name,
            options.cycles,
            options.sim_s()
        );
        reports.push(soak_one(entry, &options, allocations)?);
    }
    Ok(reports)
}

/// The summary: a table, or with `json` one object (`seed`, `cycle_s`, the
/// limits and one entry per controller).
pub fn print(
    reports: &[SoakReport],
    seed: u64,
    json: bool,
    out: &mut impl Write,
) -> std::io::Result<()> {
    if json {
        let v = serde_json::json!({
            "seed": seed,
            "cycle_s": CYCLE_S,
            "residual_limit_m": RESIDUAL_LIMIT_M,
            "residual_window_s": RESIDUAL_WINDOW_S,
            "rss_growth_limit_kib": RSS_GROWTH_LIMIT_KIB,
            "controllers": reports.iter().map(SoakReport::to_json).collect::<Vec<_>>(),
        });
        return writeln!(out, "{v}");
    }
    for r in reports {
        let kib = |v: Option<u64>| v.map_or(String::from("—"), |v| v.to_string());
        writeln!(
            out,
            "{} (seed {seed}): {} cycles, {} simulated s, {} records",
            r.controller, r.cycles, r.sim_s, r.records
        )?;
        writeln!(
            out,
            "  non-finite records            {}",
            r.non_finite_records
        )?;
        writeln!(
            out,
            "  |p_r - p_d| after free phase  worst {:.3} mm (cycle {}), median {:.3} mm, {} over {} mm ({} s mean; last sample alone: worst {:.3} mm)",
            r.worst_residual_m * 1e3,
            r.worst_residual_cycle,
            r.median_residual_m * 1e3,
            r.residuals_over_limit,
            RESIDUAL_LIMIT_M * 1e3,
            RESIDUAL_WINDOW_S,
            r.worst_last_sample_residual_m * 1e3
        )?;
        writeln!(
            out,
            "  cycles in contact / stuck     {} / {} (peak tip force {:.2} N)",
            r.contact_cycles, r.stuck_cycles, r.peak_tip_force_n
        )?;
        writeln!(
            out,
            "  constrained / fallback steps  {} / {}",
            r.constrained_steps, r.fallback_steps
        )?;
        writeln!(
            out,
            "  resident KiB                  {} after warm-up, max {}, end {} (growth {}, limit {})",
            kib(r.rss_after_warm_up_kib),
            kib(r.rss_max_kib),
            kib(r.rss_end_kib),
            r.rss_growth_kib(),
            RSS_GROWTH_LIMIT_KIB
        )?;
        writeln!(
            out,
            "  allocations after warm-up     {}",
            r.allocations_after_warm_up
        )?;
        writeln!(
            out,
            "  time                          {:.1} s wall, {:.1} s CPU, real-time factor {:.0}",
            r.wall_s,
            r.cpu_s,
            r.real_time_factor()
        )?;
        let failures = r.failures();
        writeln!(
            out,
            "  {}",
            if failures.is_empty() {
                "passed"
            } else {
                "FAILED"
            }
        )?;
    }
    Ok(())
}

/// `apm soak`: runs, prints the summary, then fails with
/// [`SoakError::Failed`] if any check did not hold.
pub fn run(
    args: &SoakPlan,
    allocations: &dyn Fn() -> u64,
    out: &mut impl Write,
) -> Result<Vec<SoakReport>, SoakError> {
    let reports = soak(args, allocations)?;
    print(&reports, args.seed, args.json, out)?;
    let failures: Vec<String> = reports.iter().flat_map(SoakReport::failures).collect();
    if failures.is_empty() {
        Ok(reports)
    } else {
        Err(SoakError::Failed(failures.join("; ")))
    }
}
