//! Running a registered controller in closed loop against
//! [`apm_plant`], keeping the records, and the helpers the scenarios
//! use to turn them into metrics and CSV time series.

use apm_core::controller::Controller;
use apm_core::interface::Setpoint;
use apm_core::rotation::{to_rpy, wrap_pi};
use apm_core::vehicle::VehicleDescription;
use apm_plant::{
    ClosedLoop, Crash, CrashLimits, Plant, PlantConfig, PlantVehicleError, RunError, StepRecord,
};
use nalgebra::Vector3;
use std::time::Instant;

/// A finished simulation: every outer-step record and the time it took.
#[derive(Clone, Debug)]
pub struct Run {
    /// One record per outer step.
    pub records: Vec<StepRecord<f64>>,
    /// Simulated time, s.
    pub sim_s: f64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// CPU time of the simulating thread, s (Linux `/proc/thread-self`;
    /// the wall time elsewhere).
    pub cpu_s: f64,
    /// Quiet plant failures (FK, torque map, mixer saturation).
    pub diagnostics: apm_plant::PlantDiagnostics,
    /// The crash that ended the run early (its last record carries it).
    pub crash: Option<Crash<f64>>,
    /// Outer steps at which the controller refused its input (the previous
    /// command was held).
    pub rejected_steps: u64,
    /// Outer steps at which it returned a non-finite command (not sent; the
    /// previous command was held).
    pub nonfinite_commands: u64,
}

impl Run {
    /// Simulated seconds per wall-clock second.
    pub fn real_time_factor(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.sim_s / self.wall_s
        } else {
            f64::INFINITY
        }
    }
}

/// CPU time consumed by the calling thread, s, where the OS tells
/// (`/proc/thread-self/schedstat` on Linux), else `None`.
pub fn thread_cpu_s() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Why a simulation failed.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The plant could not be built.
    #[error("plant: {0}")]
    Plant(apm_plant::PlantError),
    /// The closed loop refused to step (only after a crash, which
    /// [`simulate`] stops at).
    #[error("{0}")]
    Run(RunError<f64>),
    /// The controller could not be built.
    #[error("{0}")]
    Build(String),
    /// The vehicle's description does not make a plant.
    #[error("vehicle: {0}")]
    Vehicle(PlantVehicleError<f64>),
}

/// Runs `controller` against `plant` for `duration_s` at `outer_rate_hz`,
/// with the setpoint `setpoint(t)` and `event(t, plant)` called before every
/// outer step (to add planes, switch magnets, ...). A crash ends the run
/// early: the records up to it, the last one carrying the crash, are the
/// result ([`Run::crash`]).
pub fn simulate<S, E>(
    controller: &mut dyn Controller<f64>,
    plant: Plant<f64>,
    outer_rate_hz: f64,
    duration_s: f64,
    setpoint: S,
    event: E,
) -> Result<Run, SimError>
where
    S: FnMut(f64) -> Setpoint<f64>,
    E: FnMut(f64, &mut Plant<f64>),
{
    let mut cl = ClosedLoop::new(plant, outer_rate_hz).map_err(SimError::Plant)?;
    let steps = (duration_s / cl.outer_dt() - 1e-9).ceil().max(0.0) as usize;
    let mut records = Vec::with_capacity(steps);
    controller.reset();
    let cpu0 = thread_cpu_s();
    let start = Instant::now();
    cl.run_with_events(controller, duration_s, setpoint, event, |rec| {
        records.push(*rec)
    })
    .map_err(SimError::Run)?;
    let wall_s = start.elapsed().as_secs_f64();
    let cpu_s = match (cpu0, thread_cpu_s()) {
        (Some(a), Some(b)) if b > a => b - a,
        _ => wall_s,
    };
    Ok(Run {
        records,
        sim_s: cl.time_s(),
        wall_s,
        cpu_s,
        diagnostics: cl.plant().diagnostics(),
        crash: cl.crash(),
        rejected_steps: cl.rejected_steps(),
        nonfinite_commands: cl.nonfinite_commands(),
    })
}

/// Lower corner of the flight arena every scenario flies in, world, m.
pub const ARENA_MIN_M: [f64; 3] = [-3.0, -3.0, 0.0];
/// Upper corner of the arena, world, m.
pub const ARENA_MAX_M: [f64; 3] = [3.0, 3.0, 4.0];

/// The plant of every scenario: the paper's vehicle with seed `seed`, in
/// a 6 m × 6 m × 4 m arena (ground at z = 0, [`ARENA_MIN_M`] ..
/// [`ARENA_MAX_M`]; assumed: a motion-capture room of the usual size, the
/// paper gives none) with the assumed crash geometry
/// ([`CrashLimits::assumed`]). Every scenario flies within ±1 m of the
/// origin at 1.2-1.8 m height.
pub fn paper_plant(seed: u64) -> PlantConfig<f64> {
    let mut c = PlantConfig::paper(seed);
    c.crash =
        CrashLimits::assumed().in_arena(Vector3::from(ARENA_MIN_M), Vector3::from(ARENA_MAX_M));
    c
}

/// The plant of every scenario on the vehicle `vehicle`
/// ([`PlantConfig::for_vehicle`]) in the same arena as [`paper_plant`],
/// with that vehicle's crash geometry; on the paper's description it is
/// [`paper_plant`].
pub fn vehicle_plant(
    vehicle: &VehicleDescription<f64>,
    seed: u64,
) -> Result<PlantConfig<f64>, PlantVehicleError<f64>> {
    let mut c = PlantConfig::for_vehicle(vehicle, seed)?;
    c.crash = c
        .crash
        .in_arena(Vector3::from(ARENA_MIN_M), Vector3::from(ARENA_MAX_M));
    Ok(c)
}

/// Tilt of a record's true attitude: the angle between body and world z,
/// rad.
pub fn tilt_rad(r: &StepRecord<f64>) -> f64 {
    let r33 = r.truth.attitude.to_rotation_matrix().into_inner()[(2, 2)];
    r33.clamp(-1.0, 1.0).acos()
}

/// Roll, pitch, yaw of a record's true attitude.
pub fn true_rpy(r: &StepRecord<f64>) -> [f64; 3] {
    to_rpy(&r.truth.attitude.to_rotation_matrix().into_inner())
}

/// Records with `t0 <= time < t1`.
pub fn window(
    records: &[StepRecord<f64>],
    t0: f64,
    t1: f64,
) -> impl Iterator<Item = &StepRecord<f64>> {
    records
        .iter()
        .filter(move |r| r.time_s >= t0 - 1e-9 && r.time_s < t1 - 1e-9)
}

/// Mean of `f` over the records with `t0 <= time < t1` (NaN if none).
pub fn mean_over(
    records: &[StepRecord<f64>],
    t0: f64,
    t1: f64,
    f: impl Fn(&StepRecord<f64>) -> f64,
) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for r in window(records, t0, t1) {
        s += f(r);
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Largest `f` over the records with `t0 <= time < t1` (NaN if none).
pub fn max_over(
    records: &[StepRecord<f64>],
    t0: f64,
    t1: f64,
    f: impl Fn(&StepRecord<f64>) -> f64,
) -> f64 {
    window(records, t0, t1).map(f).fold(f64::NAN, f64::max)
}

/// Root mean square of `f` over the window (NaN if none).
pub fn rms_over(
    records: &[StepRecord<f64>],
    t0: f64,
    t1: f64,
    f: impl Fn(&StepRecord<f64>) -> f64,
) -> f64 {
    mean_over(records, t0, t1, |r| f(r).powi(2)).sqrt()
}

/// The standard CSV columns of a record, in order.
pub const CSV_COLUMNS: &[&str] = &[
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "vz_mps",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "x_d_m",
    "y_d_m",
    "z_d_m",
    "yaw_d_rad",
    "x_r_m",
    "y_r_m",
    "z_r_m",
    "yaw_r_rad",
    "x_meas_m",
    "y_meas_m",
    "z_meas_m",
    "f_est_x_n",
    "f_est_y_n",
    "f_est_z_n",
    "tau_est_z_nm",
    "thrust_n",
    "roll_d_rad",
    "pitch_d_rad",
    "f_ext_x_n",
    "f_ext_y_n",
    "f_ext_z_n",
    "tau_ext_z_nm",
    "tip_force_x_n",
    "tip_force_y_n",
    "tip_force_z_n",
    "tip_force_peak_n",
    "in_contact",
    "magnet",
    "tip_x_m",
    "tip_y_m",
    "tip_z_m",
    "z_e_m",
    "theta_e_rad",
    "psi_e_rad",
    "servo1_rad",
    "servo2_rad",
    "servo3_rad",
    "servo1_goal_rad",
    "servo2_goal_rad",
    "servo3_goal_rad",
    "servo1_torque_nm",
    "servo2_torque_nm",
    "servo3_torque_nm",
    "servo1_load_nm",
    "servo2_load_nm",
    "servo3_load_nm",
    "torque_cap_nm",
    "torque_over_cap_nm",
];

/// The values of [`CSV_COLUMNS`] for one record.
pub fn csv_row(r: &StepRecord<f64>) -> Vec<f64> {
    let p = r.truth.position_world;
    let v = r.truth.velocity_world;
    let rpy = true_rpy(r);
    let sp = &r.setpoint;
    let c = &r.command;
    let m = &r.measurements.state.position_world;
    let b = |x: bool| if x { 1.0 } else { 0.0 };
    vec![
        r.time_s,
        p.x,
        p.y,
        p.z,
        v.x,
        v.y,
        v.z,
        rpy[0],
        rpy[1],
        rpy[2],
        sp.position_world.x,
        sp.position_world.y,
        sp.position_world.z,
        sp.yaw,
        c.reference_position_world.x,
        c.reference_position_world.y,
        c.reference_position_world.z,
        c.reference_yaw,
        m.x,
        m.y,
        m.z,
        c.force_estimate_world.x,
        c.force_estimate_world.y,
        c.force_estimate_world.z,
        c.torque_estimate_world.z,
        c.thrust_n,
        c.attitude_rpy[0],
        c.attitude_rpy[1],
        r.external_force_world.x,
        r.external_force_world.y,
        r.external_force_world.z,
        r.external_torque_world.z,
        r.tip_force_world.x,
        r.tip_force_world.y,
        r.tip_force_world.z,
        r.tip_force_peak_n,
        b(r.in_contact),
        b(r.magnet_attached),
        r.tip_world.x,
        r.tip_world.y,
        r.tip_world.z,
        r.arm_pose.z_e,
        r.arm_pose.theta_e,
        r.arm_pose.psi_e,
        r.servo_angles_rad[0],
        r.servo_angles_rad[1],
        r.servo_angles_rad[2],
        c.servo_angles_rad[0],
        c.servo_angles_rad[1],
        c.servo_angles_rad[2],
        r.servo_motor_torques_nm[0],
        r.servo_motor_torques_nm[1],
        r.servo_motor_torques_nm[2],
        r.servo_load_torques_nm[0],
        r.servo_load_torques_nm[1],
        r.servo_load_torques_nm[2],
        c.torque_caps_nm.iter().cloned().fold(f64::NAN, f64::max),
        r.servo_torque_over_cap_nm,
    ]
}

/// Yaw error `wrap(ψ − ψ_d)` of a record (truth), rad.
pub fn yaw_error(r: &StepRecord<f64>) -> f64 {
    wrap_pi(true_rpy(r)[2] - r.setpoint.yaw)
}

/// Minimum-jerk interpolation from `a` to `b` over `[t0, t1]`: value,
/// velocity, acceleration at `t`.
pub fn min_jerk(a: f64, b: f64, t0: f64, t1: f64, t: f64) -> (f64, f64, f64) {
    if t <= t0 {
        return (a, 0.0, 0.0);
    }
    if t >= t1 {
        return (b, 0.0, 0.0);
    }
    let d = t1 - t0;
    let s = (t - t0) / d;
    let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    let dp = (30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4)) / d;
    let ddp = (60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3)) / (d * d);
    (a + (b - a) * p, (b - a) * dp, (b - a) * ddp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_ends_at_rest() {
        let (p, v, a) = min_jerk(0.0, 2.0, 1.0, 3.0, 2.0);
        assert!((p - 1.0).abs() < 1e-12 && (v - 1.875).abs() < 1e-12 && a.abs() < 1e-12);
        assert_eq!(min_jerk(0.0, 2.0, 1.0, 3.0, 5.0), (2.0, 0.0, 0.0));
    }
}
