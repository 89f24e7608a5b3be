//! The closed loop: any [`Controller`] at the outer rate (100 Hz by default,
//! the paper's motion-capture rate) against the [`Plant`] at its inner rate
//! (1 kHz by default).
//!
//! One outer step at time `t`:
//!
//! 1. the controller reads [`Plant::measurements`] (delayed noisy mocap,
//!    gyro, mean accelerometer) and the setpoint, and returns a [`Command`];
//! 2. its thrust λ and attitude setpoint (φ_d, θ_d, ψ_d) go to the inner
//!    loop, its servo angles and torque caps to the servos, held for
//!    `outer_period / inner_dt` inner steps;
//! 3. a [`StepRecord`] of time `t` (truth, measurements, command and the
//!    contact/servo state over the period) goes to the caller.
//!
//! Nothing allocates: records are handed to a callback, so the caller
//! decides what to keep.

use super::rigid_body::RigidBodyState;
use super::system::{InnerCommand, Plant, PlantError};
use crate::controller::{Command, Controller, Measurements, Setpoint, StepError};
use crate::kinematics::ArmPose;
use crate::scalar::{lit, Real};
use nalgebra::Vector3;

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RunError<T> {
    /// The controller refused its input.
    Controller {
        /// Simulated time, s.
        time_s: T,
        /// Its error.
        error: StepError<T>,
    },
    /// The controller returned a non-finite command.
    NonFiniteCommand {
        /// Simulated time, s.
        time_s: T,
        /// The field.
        field: &'static str,
    },
    /// The base left the simulated volume (|p| > 1 km) or its state is not
    /// finite.
    Diverged {
        /// Simulated time, s.
        time_s: T,
    },
}

impl<T: core::fmt::Display + core::fmt::Debug> core::fmt::Display for RunError<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RunError::Controller { time_s, error } => {
                write!(f, "controller error at t = {time_s} s: {error}")
            }
            RunError::NonFiniteCommand { time_s, field } => {
                write!(
                    f,
                    "controller returned a non-finite {field} at t = {time_s} s"
                )
            }
            RunError::Diverged { time_s } => write!(f, "simulation diverged at t = {time_s} s"),
        }
    }
}

/// Everything worth logging about one outer step. `Copy`, fixed size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRecord<T: Real> {
    /// Simulated time at the start of the step, s.
    pub time_s: T,
    /// The true base state at `time_s`.
    pub truth: RigidBodyState<T>,
    /// What the controller read.
    pub measurements: Measurements<T>,
    /// The setpoint it was given.
    pub setpoint: Setpoint<T>,
    /// What it returned.
    pub command: Command<T>,
    /// Arm pose from FK of the servo angles at `time_s`.
    pub arm_pose: ArmPose<T>,
    /// Tool tip in the world at `time_s` (eq. 1), m.
    pub tip_world: Vector3<T>,
    /// Servo angles at `time_s`, rad.
    pub servo_angles_rad: [T; 3],
    /// Servo motor torques at the end of the step, N·m.
    pub servo_motor_torques_nm: [T; 3],
    /// Servo load torques (tip force through `J⁻ᵀ`) at the end of the step, N·m.
    pub servo_load_torques_nm: [T; 3],
    /// Largest `|τ_motor| − cap` over the step's inner steps, N·m.
    pub servo_torque_over_cap_nm: T,
    /// Force on the tip at the end of the step, world, N.
    pub tip_force_world: Vector3<T>,
    /// Largest tip-force magnitude over the step's inner steps, N.
    pub tip_force_peak_n: T,
    /// Whether the tip touched a plane at any inner step of the step.
    pub in_contact: bool,
    /// Whether a magnetic tip held at the end of the step.
    pub magnet_attached: bool,
    /// Total external force on the base at the end of the step, world, N.
    pub external_force_world: Vector3<T>,
    /// Total external torque about the CoM at the end of the step, world, N·m.
    pub external_torque_world: Vector3<T>,
    /// Per-rotor thrusts at the end of the step, N.
    pub rotor_thrusts_n: [T; 4],
}

/// Counters of a finished [`ClosedLoop::run`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunSummary<T: Real> {
    /// Outer steps taken.
    pub outer_steps: u64,
    /// Simulated time at the end, s.
    pub end_time_s: T,
}

/// The closed loop of one controller and one plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedLoop<T: Real> {
    plant: Plant<T>,
    inner_per_outer: u64,
    outer_dt: T,
}

impl<T: Real> ClosedLoop<T> {
    /// The paper's rate: 100 Hz.
    pub const DEFAULT_OUTER_RATE_HZ: f64 = 100.0;

    /// Runs `plant` under a controller stepped at `outer_rate_hz`, which must
    /// divide the plant's inner rate (to within 1e-6).
    pub fn new(plant: Plant<T>, outer_rate_hz: T) -> Result<Self, PlantError> {
        let f = |v: T| nalgebra::try_convert::<T, f64>(v).unwrap_or(f64::NAN);
        let inner = 1.0 / f(plant.dt());
        let outer = f(outer_rate_hz);
        if !(outer.is_finite() && outer > 0.0 && outer <= inner) {
            return Err(PlantError::Parameter("outer_rate_hz"));
        }
        let ratio = inner / outer;
        let n = libm::round(ratio);
        if libm::fabs(ratio - n) > 1e-6 * n {
            return Err(PlantError::Parameter("outer_rate_hz"));
        }
        Ok(Self {
            plant,
            inner_per_outer: n as u64,
            outer_dt: plant.dt() * lit(n),
        })
    }

    /// At the default 100 Hz outer rate.
    pub fn with_default_rate(plant: Plant<T>) -> Result<Self, PlantError> {
        Self::new(plant, lit(Self::DEFAULT_OUTER_RATE_HZ))
    }

    /// The plant.
    pub fn plant(&self) -> &Plant<T> {
        &self.plant
    }

    /// The plant, to change planes, disturbances or state between steps.
    pub fn plant_mut(&mut self) -> &mut Plant<T> {
        &mut self.plant
    }

    /// Outer step, s (the `dt` the controller receives).
    pub fn outer_dt(&self) -> T {
        self.outer_dt
    }

    /// Inner steps per outer step.
    pub fn inner_per_outer(&self) -> u64 {
        self.inner_per_outer
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> T {
        self.plant.time_s()
    }

    /// One outer step with `setpoint` (see the module docs).
    pub fn step<C: Controller<T> + ?Sized>(
        &mut self,
        controller: &mut C,
        setpoint: &Setpoint<T>,
    ) -> Result<StepRecord<T>, RunError<T>> {
        let time_s = self.plant.time_s();
        let truth = *self.plant.state();
        if !truth.is_finite() || truth.position_world.amax() > lit(1e3) {
            return Err(RunError::Diverged { time_s });
        }
        let measurements = self.plant.measurements();
        let command = controller
            .step(&measurements, setpoint, self.outer_dt)
            .map_err(|error| RunError::Controller { time_s, error })?;
        check_command(&command).map_err(|field| RunError::NonFiniteCommand { time_s, field })?;
        let arm_pose = self.plant.arm_pose();
        let tip_world = self.plant.tip_world();
        let servo_angles_rad = self.plant.servo_angles_rad();
        let inner = InnerCommand::new(
            command.thrust_n,
            command.attitude_rpy,
            command.servo_angles_rad,
            command.torque_caps_nm,
        );
        let _ = self.plant.take_torque_over_cap_max();
        let mut in_contact = false;
        let mut peak = T::zero();
        for _ in 0..self.inner_per_outer {
            self.plant.step(&inner);
            in_contact |= self.plant.in_contact();
            peak = peak.max(self.plant.tip_force_world().norm());
        }
        Ok(StepRecord {
            time_s,
            truth,
            measurements,
            setpoint: *setpoint,
            command,
            arm_pose,
            tip_world,
            servo_angles_rad,
            servo_motor_torques_nm: self.plant.servo_motor_torques_nm(),
            servo_load_torques_nm: self.plant.servo_load_torques_nm(),
            servo_torque_over_cap_nm: self.plant.take_torque_over_cap_max(),
            tip_force_world: self.plant.tip_force_world(),
            tip_force_peak_n: peak,
            in_contact,
            magnet_attached: self.plant.magnet_attached(),
            external_force_world: self.plant.external_force_world(),
            external_torque_world: self.plant.external_torque_world(),
            rotor_thrusts_n: self.plant.rotor_thrusts_n(),
        })
    }

    /// Runs for `duration_s` (rounded up to whole outer steps) with the
    /// setpoint `setpoint(t)`, handing every record to `on_step`.
    pub fn run<C, S, F>(
        &mut self,
        controller: &mut C,
        duration_s: T,
        mut setpoint: S,
        mut on_step: F,
    ) -> Result<RunSummary<T>, RunError<T>>
    where
        C: Controller<T> + ?Sized,
        S: FnMut(T) -> Setpoint<T>,
        F: FnMut(&StepRecord<T>),
    {
        let f = |v: T| nalgebra::try_convert::<T, f64>(v).unwrap_or(0.0);
        let d = f(duration_s);
        let steps = if d.is_finite() && d > 0.0 {
            libm::ceil(d / f(self.outer_dt) - 1e-9) as u64
        } else {
            0
        };
        for _ in 0..steps {
            let sp = setpoint(self.plant.time_s());
            let rec = self.step(controller, &sp)?;
            on_step(&rec);
        }
        Ok(RunSummary {
            outer_steps: steps,
            end_time_s: self.plant.time_s(),
        })
    }
}

fn check_command<T: Real>(c: &Command<T>) -> Result<(), &'static str> {
    if !c.thrust_n.is_finite() {
        return Err("thrust_n");
    }
    if !c.attitude_rpy.iter().all(|v| v.is_finite()) {
        return Err("attitude_rpy");
    }
    if !c.servo_angles_rad.iter().all(|v| v.is_finite()) {
        return Err("servo_angles_rad");
    }
    if !c.torque_caps_nm.iter().all(|v| v.is_finite()) {
        return Err("torque_caps_nm");
    }
    Ok(())
}
