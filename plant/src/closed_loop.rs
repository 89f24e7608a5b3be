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
//! # When the controller fails, and when the vehicle does
//!
//! A controller that refuses its input (a [`StepError`]) or returns a
//! command with a non-finite field does not stop the run. The loop does what
//! a flight stack does when its offboard computer misses a setpoint: the
//! autopilot keeps the previous command for that outer step (before any
//! command, a level hover at the present yaw with thrust `m g`, the servos
//! held where they are under the plant's present caps). Each such step is
//! counted ([`ClosedLoop::rejected_steps`],
//! [`ClosedLoop::nonfinite_commands`]) and named in its record
//! ([`StepOutcome`]); the record's `command` is the one that was sent.
//!
//! A crash ([`super::crash`]) ends the run at the inner step where it
//! happened: that step's record carries it, the records before it are a
//! result like any other, and further steps return [`RunError::Crashed`].
//!
//! Nothing allocates: records are handed to a callback, so the caller
//! decides what to keep.

use super::crash::Crash;
use super::rigid_body::RigidBodyState;
use super::system::{InnerCommand, Plant, PlantError};
use apm_core::controller::Controller;
use apm_core::interface::{ActiveSet, Command, Measurements, Setpoint, Status, StepError};
use apm_core::kinematics::ArmPose;
use apm_core::rotation::to_rpy;
use apm_core::scalar::{lit, Real};
use nalgebra::Vector3;

/// Why [`ClosedLoop::step`] could not step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RunError<T> {
    /// The run already ended in this crash.
    Crashed(Crash<T>),
}

impl<T: core::fmt::Display + core::fmt::Debug> core::fmt::Display for RunError<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RunError::Crashed(c) => {
                write!(
                    f,
                    "the run ended in a crash ({}) at t = {} s",
                    c.cause, c.time_s
                )
            }
        }
    }
}

/// What became of the controller's output at one outer step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepOutcome<T> {
    /// Its command was sent.
    Applied,
    /// It refused its input; the previous command was held.
    Rejected {
        /// Its error.
        error: StepError<T>,
    },
    /// Its command had a non-finite field; the previous command was held.
    NonFiniteCommand {
        /// The first such field.
        field: &'static str,
    },
}

impl<T> StepOutcome<T> {
    /// Whether the controller's own command was sent.
    pub fn is_applied(&self) -> bool {
        matches!(self, StepOutcome::Applied)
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
    /// What was sent: the controller's command, or the held one (see
    /// `outcome`).
    pub command: Command<T>,
    /// Whether the controller's command was sent.
    pub outcome: StepOutcome<T>,
    /// Whether the plant's armed fault acted at the step's last inner step.
    pub fault_active: bool,
    /// The crash that ended the run during this step (the last record of a
    /// crashed run).
    pub crash: Option<Crash<T>>,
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
    /// The crash that ended the run early, if one did.
    pub crash: Option<Crash<T>>,
    /// Outer steps at which the controller refused its input (all steps of
    /// the loop so far).
    pub rejected_steps: u64,
    /// Outer steps at which its command had a non-finite field.
    pub nonfinite_commands: u64,
}

/// The closed loop of one controller and one plant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosedLoop<T: Real> {
    plant: Plant<T>,
    inner_per_outer: u64,
    outer_dt: T,
    last_command: Option<Command<T>>,
    rejected_steps: u64,
    nonfinite_commands: u64,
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
            last_command: None,
            rejected_steps: 0,
            nonfinite_commands: 0,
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

    /// Outer steps so far at which the controller refused its input.
    pub fn rejected_steps(&self) -> u64 {
        self.rejected_steps
    }

    /// Outer steps so far at which its command had a non-finite field.
    pub fn nonfinite_commands(&self) -> u64 {
        self.nonfinite_commands
    }

    /// The crash that ended the run, if one did.
    pub fn crash(&self) -> Option<Crash<T>> {
        self.plant.crash()
    }

    /// The command held when the controller fails: its last command sent,
    /// or before any, a level hover at the present yaw (thrust `m g`, the
    /// servos held where they are under the plant's present caps).
    fn held_command(&mut self) -> Command<T> {
        if let Some(c) = self.last_command {
            return c;
        }
        let s = *self.plant.state();
        let body = self.plant.config().body;
        let mg = body.mass() * body.gravity();
        let yaw = to_rpy(&s.attitude.to_rotation_matrix().into_inner())[2];
        Command {
            status: Status::Nominal,
            active: ActiveSet::default(),
            thrust_n: mg,
            attitude_rpy: [T::zero(), T::zero(), yaw],
            thrust_vector_world: Vector3::new(T::zero(), T::zero(), mg),
            reference_position_world: s.position_world,
            reference_velocity_world: Vector3::zeros(),
            reference_yaw: yaw,
            force_estimate_world: Vector3::zeros(),
            torque_estimate_world: Vector3::zeros(),
            arm_pose: self.plant.arm_pose(),
            servo_angles_rad: self.plant.servo_angles_rad(),
            torque_caps_nm: self.plant.torque_caps_nm(),
            faults: apm_core::interface::Faults::default(),
        }
    }

    /// One outer step with `setpoint` (see the module docs): a refused
    /// input or a non-finite command holds the previous command, a crash
    /// ends the inner steps where it happens and is in the record.
    pub fn step<C: Controller<T> + ?Sized>(
        &mut self,
        controller: &mut C,
        setpoint: &Setpoint<T>,
    ) -> Result<StepRecord<T>, RunError<T>> {
        if let Some(crash) = self.plant.crash() {
            return Err(RunError::Crashed(crash));
        }
        let time_s = self.plant.time_s();
        let truth = *self.plant.state();
        let measurements = self.plant.measurements();
        let (command, outcome) = match controller.step(&measurements, setpoint, self.outer_dt) {
            Ok(c) => match check_command(&c) {
                Ok(()) => (c, StepOutcome::Applied),
                Err(field) => {
                    self.nonfinite_commands += 1;
                    (self.held_command(), StepOutcome::NonFiniteCommand { field })
                }
            },
            Err(error) => {
                self.rejected_steps += 1;
                (self.held_command(), StepOutcome::Rejected { error })
            }
        };
        self.last_command = Some(command);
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
            if self.plant.crash().is_some() {
                break;
            }
        }
        Ok(StepRecord {
            time_s,
            truth,
            measurements,
            setpoint: *setpoint,
            command,
            outcome,
            fault_active: self.plant.fault_active(),
            crash: self.plant.crash(),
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
    /// setpoint `setpoint(t)`, handing every record to `on_step`; stops
    /// early at a crash (the summary says which). Fails only when the loop
    /// had already crashed before the call.
    pub fn run<C, S, F>(
        &mut self,
        controller: &mut C,
        duration_s: T,
        setpoint: S,
        on_step: F,
    ) -> Result<RunSummary<T>, RunError<T>>
    where
        C: Controller<T> + ?Sized,
        S: FnMut(T) -> Setpoint<T>,
        F: FnMut(&StepRecord<T>),
    {
        self.run_with_events(controller, duration_s, setpoint, |_, _| {}, on_step)
    }

    /// [`ClosedLoop::run`] with `event(t, plant)` called before every outer
    /// step, ahead of the setpoint (a scenario adds planes, switches
    /// magnets, injects faults there). The workspace's one simulation loop.
    pub fn run_with_events<C, S, E, F>(
        &mut self,
        controller: &mut C,
        duration_s: T,
        mut setpoint: S,
        mut event: E,
        mut on_step: F,
    ) -> Result<RunSummary<T>, RunError<T>>
    where
        C: Controller<T> + ?Sized,
        S: FnMut(T) -> Setpoint<T>,
        E: FnMut(T, &mut Plant<T>),
        F: FnMut(&StepRecord<T>),
    {
        let f = |v: T| nalgebra::try_convert::<T, f64>(v).unwrap_or(0.0);
        let d = f(duration_s);
        let steps = if d.is_finite() && d > 0.0 {
            libm::ceil(d / f(self.outer_dt) - 1e-9) as u64
        } else {
            0
        };
        let mut taken = 0;
        for _ in 0..steps {
            let t = self.plant.time_s();
            event(t, &mut self.plant);
            let sp = setpoint(t);
            let rec = self.step(controller, &sp)?;
            taken += 1;
            on_step(&rec);
            if rec.crash.is_some() {
                break;
            }
        }
        Ok(RunSummary {
            outer_steps: taken,
            end_time_s: self.plant.time_s(),
            crash: self.plant.crash(),
            rejected_steps: self.rejected_steps,
            nonfinite_commands: self.nonfinite_commands,
        })
    }
}

/// The first non-finite field of `c` (named as `apm step` prints it), the
/// one check of [`apm_core::safety::first_non_finite_field`].
fn check_command<T: Real>(c: &Command<T>) -> Result<(), &'static str> {
    match apm_core::safety::first_non_finite_field(c) {
        None => Ok(()),
        Some(field) => Err(field),
    }
}
