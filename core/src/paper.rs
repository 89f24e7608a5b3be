//! The paper's full controller (section IV, fig. 5): force estimate →
//! admittance shaping of the references → translational PD (eq. 9) →
//! thrust decomposition, and the arm's IK with torque caps.
//!
//! Modes, as flown in section V:
//!
//! | name | base | paper |
//! | --- | --- | --- |
//! | [`PaperConfig::stiff`] | admittance off | the "stiff" base `b_s` of fig. 9 |
//! | [`PaperConfig::compliant`] | `M_v = I`, `B_v = 10 I`, `K_v = 25 I` | fig. 6 "stiff", fig. 9 `b_c` |
//! | [`PaperConfig::soft`] | `K_v = 5 I` | fig. 6 "soft" |
//!
//! plus yaw attitude admittance (`K` 50 or 25, fig. 7), yaw state shaping
//! (eq. 12, figs. 8 and 10) and the arm's compliant (0.06 N·m) or stiff
//! (0.28 N·m) torque caps.
//!
//! The step is split in two so that a constraint layer can sit between the
//! nominal law and its output ([`PaperController::plan`], then
//! [`PaperController::finish`]); [`Controller::step`] is the two with nothing
//! in between, the paper's law.

use crate::controller::Controller;
use crate::envelope::{EnvelopeError, FlightEnvelope};
use crate::interface::Faults;
use crate::interface::{ActiveSet, Command, Measurements, Setpoint, Status, StepError};
use crate::kinematics::{ArmPose, GeometryConfig, Preset};
use crate::laws::admittance::{Attitude, Reference, Translational, TranslationalConfig};
use crate::laws::decomposition::{decompose_with_tilt, ThrustLimits, ThrustLimitsError};
use crate::laws::force_estimator::{contact_torque, ForceEstimator};
use crate::laws::manipulator::{
    ArmOutput, ManipulatorCommand, ManipulatorConfig, ManipulatorError, COMPLIANT_TORQUE_CAP_NM,
    STIFF_TORQUE_CAP_NM,
};
use crate::laws::position_pd::{PdError, PositionPd, PositionPdConfig};
use crate::laws::second_order::{SecondOrderError, SecondOrderOutput, SecondOrderParams};
use crate::laws::shaping::{ShapingError, StateShaping};
use crate::monitor::{FaultMonitor, MonitorConfig, MonitorConfigError};
use crate::rotation::yaw_of;
use crate::safety::{CommandLimits, InputLimits, InputLimitsError};
use crate::scalar::{lit, Real};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// A second-order law that can be switched off.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Switched<C> {
    /// Whether the law runs.
    pub enabled: bool,
    /// Its parameters (kept when disabled, so a config round-trips).
    pub params: C,
}

/// Configuration of [`PaperController`]; TOML through serde, validated by
/// [`PaperController::new`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperConfig<T: Real> {
    /// Take-off mass `m`, kg (paper: 3.53).
    pub mass_kg: T,
    /// Gravity `g`, m/s².
    pub gravity_mps2: T,
    /// The outer-loop step the gains are checked at, s.
    pub nominal_dt_s: T,
    /// The largest step accepted, s (the smallest is
    /// `input_limits.min_dt_s`).
    pub max_dt_s: T,
    /// The envelope of accepted input ([`crate::safety`]); defaults when
    /// missing from a config written before it existed.
    #[serde(default)]
    pub input_limits: InputLimits<T>,
    /// Sensor-fault thresholds ([`crate::monitor`]); defaults when missing.
    #[serde(default)]
    pub monitor: MonitorConfig<T>,
    /// What the vehicle must fly beyond its thrust limits, checked at
    /// start ([`crate::envelope`]); defaults when missing.
    #[serde(default)]
    pub envelope: FlightEnvelope<T>,
    /// Eq. 9 gains.
    pub position_pd: PositionPdConfig<T>,
    /// Limits of the decomposition's safe output.
    pub thrust: ThrustLimits<T>,
    /// Low-pass smoothing factor α of the force estimate, per step, in [0, 1].
    pub force_estimator_alpha: T,
    /// Translational admittance, eq. 10 (`M_v`, `B_v`, `K_v` diagonals).
    pub translational_admittance: Switched<TranslationalConfig<T>>,
    /// Yaw attitude admittance, eq. 10 on ψ driven by τ̃_e,z.
    pub yaw_admittance: Switched<SecondOrderParams<T>>,
    /// Yaw state shaping, eq. 12.
    pub yaw_shaping: Switched<SecondOrderParams<T>>,
    /// The arm.
    pub manipulator: ManipulatorConfig<T>,
}

/// The approach-speed limit of every preset, m/s
/// ([`PositionPdConfig::max_approach_speed_mps`]): 2 m/s, an assumption
/// (the paper's experiments approach at well under 0.5 m/s and never reach
/// it, so no paper figure moves; PX4's own defaults for comparison:
/// `MPC_Z_VEL_MAX_UP` 3 m/s, `MPC_Z_VEL_MAX_DN` 1.5 m/s).
pub const DEFAULT_APPROACH_SPEED_MPS: f64 = 2.0;

impl<T: Real> PaperConfig<T> {
    /// Admittance off (the paper's "stiff" base, `b_s`), compliant arm.
    ///
    /// Gains not given by the paper (assumptions): `K_p = diag(25, 25, 35)`
    /// N/m, `K_d = diag(16, 16, 20)` N·s/m (damping ratio ≈ 0.85 on x, y for
    /// 3.53 kg), the approach speed limited to
    /// [`DEFAULT_APPROACH_SPEED_MPS`], α = 0.1 per 10 ms step, tilt ≤ 0.6 rad, thrust in
    /// [0.1, 2.2] m g, 100 Hz outer loop (the motion capture's rate), steps
    /// accepted in [2 ms, 40 ms] (PX4's position loop's clamp) inside the
    /// envelope of [`InputLimits::px4_class`].
    pub fn stiff() -> Self {
        let l = lit::<T>;
        let m = l(3.53);
        let g = l(9.81);
        Self {
            mass_kg: m,
            gravity_mps2: g,
            nominal_dt_s: l(0.01),
            max_dt_s: l(0.04),
            input_limits: InputLimits::px4_class(),
            monitor: MonitorConfig::default(),
            envelope: FlightEnvelope::default(),
            position_pd: PositionPdConfig::diagonal(
                [l(25.0), l(25.0), l(35.0)],
                [l(16.0), l(16.0), l(20.0)],
            )
            .with_approach_limit(l(DEFAULT_APPROACH_SPEED_MPS)),
            thrust: ThrustLimits {
                min_thrust_n: l(0.1) * m * g,
                max_thrust_n: l(2.2) * m * g,
                max_tilt_rad: l(0.6),
            },
            force_estimator_alpha: l(0.1),
            translational_admittance: Switched {
                enabled: false,
                params: TranslationalConfig::isotropic(l(1.0), l(10.0), l(25.0)),
            },
            yaw_admittance: Switched {
                enabled: false,
                params: SecondOrderParams::new(l(1.0), l(10.0), l(50.0)),
            },
            yaw_shaping: Switched {
                enabled: false,
                params: SecondOrderParams::new(l(1.0), l(4.0), l(1.5)),
            },
            manipulator: ManipulatorConfig {
                geometry: GeometryConfig::preset(Preset::Default),
                torque_cap_nm: [l(COMPLIANT_TORQUE_CAP_NM); 3],
                default_pose: ArmPose::workspace_centre(),
            },
        }
    }

    /// Translational admittance `M_v = I, B_v = 10 I, K_v = 25 I` (fig. 6's
    /// "stiff" and fig. 9's compliant base `b_c`).
    pub fn compliant() -> Self {
        let mut c = Self::stiff();
        c.translational_admittance.enabled = true;
        c
    }

    /// `K_v = 5 I` (fig. 6's "soft").
    pub fn soft() -> Self {
        let mut c = Self::compliant();
        c.translational_admittance.params.stiffness = [lit(5.0); 3];
        c
    }

    /// Yaw attitude admittance on with stiffness `k` (fig. 7: 50 or 25).
    pub fn with_yaw_admittance(mut self, k: T) -> Self {
        self.yaw_admittance.enabled = true;
        self.yaw_admittance.params.stiffness = k;
        self.yaw_shaping.enabled = false;
        self
    }

    /// Yaw state shaping (eq. 12) on with stiffness `k` (> 1).
    pub fn with_yaw_shaping(mut self, k: T) -> Self {
        self.yaw_shaping.enabled = true;
        self.yaw_shaping.params.stiffness = k;
        self.yaw_admittance.enabled = false;
        self
    }

    /// The arm's torque caps: stiff 0.28 N·m or compliant 0.06 N·m.
    pub fn with_stiff_arm(mut self, stiff: bool) -> Self {
        let cap = if stiff {
            STIFF_TORQUE_CAP_NM
        } else {
            COMPLIANT_TORQUE_CAP_NM
        };
        self.manipulator.torque_cap_nm = [lit(cap); 3];
        self
    }
}

/// Why a [`PaperConfig`] was refused; each variant carries the value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PaperConfigError<T> {
    /// Mass not positive.
    Mass(T),
    /// Gravity not positive.
    Gravity(T),
    /// `0 < nominal_dt <= max_dt` violated.
    TimeStep {
        /// Nominal step, s.
        nominal: T,
        /// Largest step, s.
        max: T,
    },
    /// α outside [0, 1].
    Alpha(T),
    /// Position gains.
    PositionPd(PdError<T>),
    /// Thrust limits.
    Thrust(ThrustLimitsError<T>),
    /// Translational admittance, with the axis.
    TranslationalAdmittance(usize, SecondOrderError<T>),
    /// Yaw admittance.
    YawAdmittance(SecondOrderError<T>),
    /// Yaw shaping.
    YawShaping(ShapingError<T>),
    /// Yaw admittance and yaw shaping both define ψ_r: enable one.
    YawConflict,
    /// The arm.
    Manipulator(ManipulatorError<T>),
    /// The input envelope.
    InputLimits(InputLimitsError<T>),
    /// The fault monitor.
    Monitor(MonitorConfigError<T>),
    /// The flight envelope ([`crate::envelope`]).
    Envelope(EnvelopeError<T>),
}

impl<T: fmt::Display + fmt::Debug> fmt::Display for PaperConfigError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PaperConfigError::Mass(v) => write!(f, "mass_kg {v} must be positive"),
            PaperConfigError::Gravity(v) => write!(f, "gravity_mps2 {v} must be positive"),
            PaperConfigError::TimeStep { nominal, max } => {
                write!(f, "need 0 < nominal_dt_s ({nominal}) <= max_dt_s ({max})")
            }
            PaperConfigError::Alpha(v) => write!(f, "force_estimator_alpha {v} is not in [0, 1]"),
            PaperConfigError::PositionPd(e) => write!(f, "position_pd: {e}"),
            PaperConfigError::Thrust(e) => write!(f, "thrust: {e}"),
            PaperConfigError::TranslationalAdmittance(i, e) => {
                write!(
                    f,
                    "translational_admittance axis {}: {e}",
                    ["x", "y", "z"][*i % 3]
                )
            }
            PaperConfigError::YawAdmittance(e) => write!(f, "yaw_admittance: {e}"),
            PaperConfigError::YawShaping(e) => write!(f, "yaw_shaping: {e}"),
            PaperConfigError::YawConflict => {
                write!(
                    f,
                    "yaw_admittance and yaw_shaping both enabled: they both set the reference yaw"
                )
            }
            PaperConfigError::Manipulator(e) => write!(f, "manipulator: {e}"),
            PaperConfigError::InputLimits(e) => write!(f, "{e}"),
            PaperConfigError::Monitor(e) => write!(f, "{e}"),
            PaperConfigError::Envelope(e) => write!(f, "{e}"),
        }
    }
}

impl<T: fmt::Display + fmt::Debug> core::error::Error for PaperConfigError<T> {}

/// The laws a step advances (their constants and their state). A step
/// evaluates them without mutation ([`PaperController::plan`]) and commits
/// the few numbers that change only once nothing failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperState<T: Real> {
    estimator: ForceEstimator<T>,
    translational: Option<Translational<T>>,
    yaw_admittance: Option<Attitude<T>>,
    yaw_shaping: Option<StateShaping<T>>,
    monitor: FaultMonitor<T>,
    last_thrust_n: T,
}

/// The nominal law of one step, before the output stage; see
/// [`PaperController::plan`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan<T: Real> {
    /// `W R_B` from the measured attitude.
    pub rotation: Matrix3<T>,
    /// The admittance reference `p_r, ṗ_r, p̈_r`.
    pub reference: Reference<T>,
    /// ψ_r, rad.
    pub reference_yaw: T,
    /// f̃_e, world, N.
    pub force_estimate_world: Vector3<T>,
    /// τ̃_e (eq. 8), world, N·m.
    pub torque_estimate_world: Vector3<T>,
    /// Eq. 9 on the reference: Λ_nom, world, N.
    pub thrust_vector_nominal: Vector3<T>,
    /// The arm pose the task asks for (setpoint, or the configured default).
    pub arm_pose_desired: ArmPose<T>,
    /// The arm pose commanded at the previous step.
    pub arm_pose_previous: ArmPose<T>,
    /// Sensor faults detected in this step's input.
    pub faults: Faults,
    /// The setpoint fields clamped into the input envelope
    /// (`setpoint_*` bits) and the approach-speed limit
    /// (`approach_speed`), if any: the step is `saturated`.
    pub active: ActiveSet,
    update: Update<T>,
}

/// What a committed step writes into the laws: the filters' new outputs.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Update<T: Real> {
    dt: T,
    force_world: Vector3<T>,
    translational: [SecondOrderOutput<T>; 3],
    yaw: SecondOrderOutput<T>,
    monitor: FaultMonitor<T>,
}

/// The paper's controller.
///
/// The filters live in a small `Copy` state that a step advances on a copy
/// and commits at the end; the arm command (geometry, caps, the last
/// angles) lives beside it and is committed in place, because the arm stage
/// cannot fail once the input has been checked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperController<T: Real> {
    config: PaperConfig<T>,
    pd: PositionPd<T>,
    initial: PaperState<T>,
    state: PaperState<T>,
    arm: ManipulatorCommand<T>,
    /// Tool tip relative to the CoM, body frame (`d` of eq. 8), for the last
    /// commanded arm pose; recomputed only when that pose changes.
    lever_body: Vector3<T>,
    /// The range every command is held to (with `(sin, cos)` of the thrust
    /// limits' tilt, fixed at construction).
    limits: CommandLimits<T>,
}

impl<T: Real> PaperController<T> {
    /// Validates `config` (module doc of each law) and builds the controller.
    pub fn new(config: PaperConfig<T>) -> Result<Self, PaperConfigError<T>> {
        let c = &config;
        if !(c.mass_kg.is_finite() && c.mass_kg > T::zero()) {
            return Err(PaperConfigError::Mass(c.mass_kg));
        }
        if !(c.gravity_mps2.is_finite() && c.gravity_mps2 > T::zero()) {
            return Err(PaperConfigError::Gravity(c.gravity_mps2));
        }
        if !(c.nominal_dt_s > T::zero() && c.nominal_dt_s <= c.max_dt_s && c.max_dt_s.is_finite()) {
            return Err(PaperConfigError::TimeStep {
                nominal: c.nominal_dt_s,
                max: c.max_dt_s,
            });
        }
        c.input_limits
            .validate(c.nominal_dt_s)
            .map_err(PaperConfigError::InputLimits)?;
        c.monitor.validate().map_err(PaperConfigError::Monitor)?;
        if !(c.force_estimator_alpha >= T::zero() && c.force_estimator_alpha <= T::one()) {
            return Err(PaperConfigError::Alpha(c.force_estimator_alpha));
        }
        let pd = PositionPd::new(&c.position_pd, c.mass_kg, c.gravity_mps2)
            .map_err(PaperConfigError::PositionPd)?;
        pd.check_rate(c.nominal_dt_s)
            .map_err(PaperConfigError::PositionPd)?;
        c.thrust.validate().map_err(PaperConfigError::Thrust)?;
        c.envelope
            .check(c.mass_kg, c.gravity_mps2, &c.thrust, c.nominal_dt_s)
            .map_err(PaperConfigError::Envelope)?;
        let dt = c.nominal_dt_s;
        // Parameters are validated even when the law is disabled, so a
        // config that switches it on later is known to be good.
        let translational = Translational::new(&c.translational_admittance.params, dt)
            .map_err(|(i, e)| PaperConfigError::TranslationalAdmittance(i, e))?;
        let yaw_admittance =
            Attitude::new(c.yaw_admittance.params, dt).map_err(PaperConfigError::YawAdmittance)?;
        let yaw_shaping =
            StateShaping::new(c.yaw_shaping.params, dt).map_err(PaperConfigError::YawShaping)?;
        if c.yaw_admittance.enabled && c.yaw_shaping.enabled {
            return Err(PaperConfigError::YawConflict);
        }
        let arm = ManipulatorCommand::new(&c.manipulator).map_err(PaperConfigError::Manipulator)?;
        let state = PaperState {
            estimator: ForceEstimator::new(c.force_estimator_alpha, c.mass_kg),
            translational: c.translational_admittance.enabled.then_some(translational),
            yaw_admittance: c.yaw_admittance.enabled.then_some(yaw_admittance),
            yaw_shaping: c.yaw_shaping.enabled.then_some(yaw_shaping),
            monitor: FaultMonitor::new(c.monitor, c.thrust.max_thrust_n),
            last_thrust_n: c.mass_kg * c.gravity_mps2,
        };
        let lever_body = lever_of(&arm, &arm.last_pose());
        let limits = CommandLimits::new(c.thrust, arm.geometry().servo_range_rad());
        Ok(Self {
            config,
            pd,
            initial: state,
            state,
            arm,
            lever_body,
            limits,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &PaperConfig<T> {
        &self.config
    }

    /// The position PD of eq. 9.
    pub fn position_pd(&self) -> &PositionPd<T> {
        &self.pd
    }

    /// The arm command (geometry, caps, last pose).
    pub fn manipulator(&self) -> &ManipulatorCommand<T> {
        &self.arm
    }

    /// The present internal state (for tests and logging).
    pub fn state(&self) -> &PaperState<T> {
        &self.state
    }

    /// The nominal law of one step, with nothing committed: checks the
    /// input, updates the force estimate, runs the admittance and shaping
    /// filters on a copy of the state, and evaluates eq. 9 on the reference.
    ///
    /// Inlined into each step that calls it: the plan is a large value, and
    /// where the compiler kept it a call (its choice moves with the crate
    /// that instantiates the controller) the copies cost 13 % of the step.
    #[inline(always)]
    pub fn plan(
        &self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
    ) -> Result<Plan<T>, StepError<T>> {
        let (q, clamped, setpoint_active) =
            self.config
                .input_limits
                .check_input(m, sp, dt, self.config.max_dt_s)?;
        // From here on the setpoint is the one inside the envelope.
        let sp = &clamped;
        let st = &self.state;
        let rotation = q.to_rotation_matrix().into_inner();

        let raw_force = st
            .estimator
            .raw(&rotation, &m.specific_force_body, st.last_thrust_n);
        let (faults, monitor) =
            st.monitor
                .assess(m, &rotation, &raw_force, self.config.gravity_mps2);
        // A sample the monitor distrusts is not fed to the filter.
        let force = if faults.holds_force() {
            st.estimator.estimate_world()
        } else {
            st.estimator.filter(&raw_force)
        };
        let arm_prev = self.arm.last_pose();
        let torque = contact_torque(&rotation, &self.lever_body, &force);

        let rest = SecondOrderOutput {
            value: T::zero(),
            rate: T::zero(),
            acceleration: T::zero(),
        };
        let (reference, translational) = match st.translational.as_ref() {
            Some(a) => a.advance(
                &force,
                &sp.position_world,
                &sp.velocity_world,
                &sp.acceleration_world,
                dt,
            ),
            None => (
                Reference {
                    position_world: sp.position_world,
                    velocity_world: sp.velocity_world,
                    acceleration_world: sp.acceleration_world,
                },
                [rest; 3],
            ),
        };
        let yaw_out = if let Some(a) = st.yaw_admittance.as_ref() {
            a.advance(torque.z, dt)
        } else if let Some(s) = st.yaw_shaping.as_ref() {
            // The measured yaw is needed by shaping only.
            s.advance(yaw_of(&q), sp.yaw, dt)
        } else {
            rest
        };
        let reference_yaw = sp.yaw + yaw_out.value;
        let (thrust_vector_nominal, approach_limited) = self.pd.thrust_vector_limited(
            &m.state.position_world,
            &m.state.velocity_world,
            &reference.position_world,
            &reference.velocity_world,
            &reference.acceleration_world,
        );
        let mut active = setpoint_active;
        if approach_limited {
            active.insert(ActiveSet::APPROACH_SPEED);
        }
        Ok(Plan {
            rotation,
            reference,
            reference_yaw,
            force_estimate_world: force,
            torque_estimate_world: torque,
            thrust_vector_nominal,
            arm_pose_desired: sp
                .ee_desired
                .unwrap_or(self.config.manipulator.default_pose),
            arm_pose_previous: arm_prev,
            faults,
            active,
            update: Update {
                dt,
                force_world: force,
                translational,
                yaw: yaw_out,
                monitor,
            },
        })
    }

    /// The output stage: decomposes `thrust_vector` (the plan's nominal one,
    /// or a constraint layer's) for ψ_r, turns `arm_pose` into servo angles,
    /// and commits the step. Fails only on a non-finite output, committing
    /// nothing.
    pub fn finish(
        &mut self,
        plan: &Plan<T>,
        thrust_vector: &Vector3<T>,
        arm_pose: &ArmPose<T>,
    ) -> Result<Command<T>, StepError<T>> {
        let arm = self.arm.command(Some(arm_pose));
        self.finish_with_arm(plan, thrust_vector, &arm)
    }

    /// [`Self::finish`] for a pose that must be reachable: where `arm_pose`
    /// has no inverse kinematics (where [`Self::finish`] would hold the last
    /// angles, [`Status::ArmHeld`]) it returns `Ok(None)` and commits
    /// nothing, so that the caller can fall back. For a constraint layer
    /// that would otherwise solve the pose's IK twice, once to check it and
    /// once here.
    pub fn finish_reachable(
        &mut self,
        plan: &Plan<T>,
        thrust_vector: &Vector3<T>,
        arm_pose: &ArmPose<T>,
    ) -> Result<Option<Command<T>>, StepError<T>> {
        let arm = self.arm.command(Some(arm_pose));
        if arm.held {
            return Ok(None);
        }
        self.finish_with_arm(plan, thrust_vector, &arm).map(Some)
    }

    /// [`Self::finish`] with the arm stage already evaluated (it is pure:
    /// [`ManipulatorCommand::command`] commits nothing). Inlined like
    /// [`Self::plan`].
    #[inline(always)]
    fn finish_with_arm(
        &mut self,
        plan: &Plan<T>,
        thrust_vector: &Vector3<T>,
        arm: &ArmOutput<T>,
    ) -> Result<Command<T>, StepError<T>> {
        let d = decompose_with_tilt(
            thrust_vector,
            plan.reference_yaw,
            &self.config.thrust,
            self.limits.tilt_sin_cos(),
        )
        .ok_or(StepError::NonFiniteOutput {
            field: "thrust_vector",
        })?;
        let active = d.active.union(plan.active);
        let status = if arm.held {
            Status::ArmHeld
        } else if !active.is_empty() {
            Status::Saturated
        } else {
            Status::Nominal
        };
        let cmd = Command {
            status,
            active,
            thrust_n: d.thrust_n,
            attitude_rpy: d.attitude_rpy,
            thrust_vector_world: d.thrust_vector_world,
            reference_position_world: plan.reference.position_world,
            reference_velocity_world: plan.reference.velocity_world,
            reference_yaw: plan.reference_yaw,
            force_estimate_world: plan.force_estimate_world,
            torque_estimate_world: plan.torque_estimate_world,
            arm_pose: arm.pose,
            servo_angles_rad: arm.servo_angles_rad,
            torque_caps_nm: self.arm.torque_caps_nm(),
            faults: plan.faults,
        };
        // The output invariant (crate::safety) before anything is committed.
        self.limits.check(&cmd)?;
        if arm.pose != self.arm.last_pose() {
            self.lever_body = lever_from_tip(&self.arm, &arm.tip_manipulator);
        }
        self.arm.commit(arm);
        let u = &plan.update;
        let st = &mut self.state;
        st.estimator.commit(&u.force_world);
        st.monitor = u.monitor;
        if let Some(a) = st.translational.as_mut() {
            a.commit(&u.translational, u.dt);
        }
        if let Some(a) = st.yaw_admittance.as_mut() {
            a.commit(&u.yaw, u.dt);
        }
        if let Some(s) = st.yaw_shaping.as_mut() {
            s.commit(&u.yaw, u.dt);
        }
        st.last_thrust_n = d.thrust_n;
        Ok(cmd)
    }
}

/// `d` of eq. 8: the tool tip relative to the CoM in the body frame,
/// `p_M + R_M p_tip^M(pose)` (eq. 1 without the base's pose).
fn lever_of<T: Real>(arm: &ManipulatorCommand<T>, pose: &ArmPose<T>) -> Vector3<T> {
    lever_from_tip(arm, &arm.geometry().tip_position_manipulator(pose))
}

/// [`lever_of`] from the tip in M (an IK's
/// [`ArmOutput::tip_manipulator`](crate::laws::manipulator::ArmOutput::tip_manipulator)).
#[inline]
fn lever_from_tip<T: Real>(
    arm: &ManipulatorCommand<T>,
    tip_manipulator: &Vector3<T>,
) -> Vector3<T> {
    let g = arm.geometry();
    g.mount_position_body() + g.mount_rotation_body() * tip_manipulator
}

impl<T: Real> Controller<T> for PaperController<T> {
    fn step(
        &mut self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
    ) -> Result<Command<T>, StepError<T>> {
        // The arm stage depends on the setpoint alone: evaluated first, its
        // IK (the step's longest dependency chain) overlaps the base's laws
        // in the out-of-order window instead of following them. It commits
        // nothing, so a rejected input still leaves the state untouched; a
        // non-finite pose here is refused by `plan` before it is used.
        let pose = sp
            .ee_desired
            .unwrap_or(self.config.manipulator.default_pose);
        let mut arm = self.arm.command(Some(&pose));
        let plan = self.plan(m, sp, dt)?;
        if plan.active.contains(ActiveSet::SETPOINT_ARM) {
            // The pose was clamped into the envelope: the arm stage again,
            // on the pose the plan flies.
            arm = self.arm.command(Some(&plan.arm_pose_desired));
        }
        let lam = plan.thrust_vector_nominal;
        self.finish_with_arm(&plan, &lam, &arm)
    }

    fn reset(&mut self) {
        self.state = self.initial;
        self.arm.reset();
        self.lever_body = lever_of(&self.arm, &self.arm.last_pose());
    }

    fn command_limits(&self) -> CommandLimits<T> {
        self.limits
    }

    fn hover_thrust_n(&self) -> T {
        self.config.mass_kg * self.config.gravity_mps2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::decomposition::decompose;
    use crate::laws::position_pd::PositionPd;
    use nalgebra::{Quaternion, UnitQuaternion};

    fn hover_meas(c: &PaperConfig<f64>) -> Measurements<f64> {
        Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), c.gravity_mps2)
    }

    /// Steps `ctrl` with an accelerometer consistent with eq. 5 for a base
    /// held at the setpoint under an external force `f` and the previous
    /// command's thrust.
    fn settle(ctrl: &mut PaperController<f64>, f: Vector3<f64>, steps: usize) -> Command<f64> {
        let c = *ctrl.config();
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let mut m = hover_meas(&c);
        let mut cmd = ctrl.step(&m, &sp, 0.01).unwrap();
        for _ in 0..steps {
            m.specific_force_body = (Vector3::z() * cmd.thrust_n + f) / c.mass_kg;
            cmd = ctrl.step(&m, &sp, 0.01).unwrap();
        }
        cmd
    }

    #[test]
    fn constant_force_shifts_the_reference_by_force_over_stiffness() {
        for (cfg, k) in [(PaperConfig::compliant(), 25.0), (PaperConfig::soft(), 5.0)] {
            let mut ctrl = PaperController::new(cfg).unwrap();
            let f = Vector3::new(0.0, 4.0, 0.0);
            let cmd = settle(&mut ctrl, f, 3000);
            let shift = cmd.reference_position_world - Vector3::new(0.0, 0.0, 1.0);
            assert!(
                (shift.y - 4.0 / k).abs() < 1e-6,
                "K_v {k}: shift {}",
                shift.y
            );
            assert!(shift.x.abs() < 1e-9 && shift.z.abs() < 1e-9);
            assert!((cmd.force_estimate_world - f).norm() < 1e-6);
        }
    }

    #[test]
    fn admittance_off_is_the_bare_pd_and_decomposition() {
        let cfg = PaperConfig::<f64>::stiff();
        let mut ctrl = PaperController::new(cfg).unwrap();
        let pd = PositionPd::new(&cfg.position_pd, cfg.mass_kg, cfg.gravity_mps2).unwrap();
        let mut m = hover_meas(&cfg);
        m.state.position_world = Vector3::new(0.2, -0.1, 0.9);
        m.state.velocity_world = Vector3::new(0.1, 0.3, -0.2);
        m.specific_force_body = Vector3::new(0.5, -2.0, 10.0);
        let sp = Setpoint {
            position_world: Vector3::new(0.0, 0.0, 1.0),
            velocity_world: Vector3::new(0.05, 0.0, 0.0),
            acceleration_world: Vector3::new(0.0, 0.2, 0.0),
            yaw: 0.4,
            ee_desired: None,
        };
        let cmd = ctrl.step(&m, &sp, 0.01).unwrap();
        let lam = pd.thrust_vector(
            &m.state.position_world,
            &m.state.velocity_world,
            &sp.position_world,
            &sp.velocity_world,
            &sp.acceleration_world,
        );
        let d = decompose(&lam, 0.4, &cfg.thrust).unwrap();
        assert_eq!(cmd.thrust_vector_world, lam);
        assert_eq!(cmd.thrust_n, d.thrust_n);
        assert_eq!(cmd.attitude_rpy, d.attitude_rpy);
        assert_eq!(cmd.reference_position_world, sp.position_world);
        assert_eq!(cmd.status, Status::Nominal);
    }

    #[test]
    fn large_admittance_stiffness_approaches_the_stiff_law() {
        let f = Vector3::new(3.0, 0.0, 0.0);
        let mut stiff = PaperController::new(PaperConfig::stiff()).unwrap();
        let a = settle(&mut stiff, f, 500);
        let mut prev = f64::INFINITY;
        for k in [25.0f64, 250.0, 2500.0, 25000.0] {
            let mut cfg = PaperConfig::compliant();
            cfg.translational_admittance.params.stiffness = [k; 3];
            cfg.translational_admittance.params.damping = [2.0 * k.sqrt(); 3];
            let mut ctrl = PaperController::new(cfg).unwrap();
            let b = settle(&mut ctrl, f, 3000);
            let gap = (a.thrust_vector_world - b.thrust_vector_world).norm();
            assert!(gap < prev, "gap {gap} did not shrink at K_v = {k}");
            prev = gap;
        }
        assert!(prev < 1e-2, "{prev}");
    }

    #[test]
    fn bad_input_leaves_the_state_exactly_as_it_was() {
        let mut ctrl =
            PaperController::new(PaperConfig::compliant().with_yaw_admittance(50.0)).unwrap();
        settle(&mut ctrl, Vector3::new(0.0, 2.0, 0.0), 50);
        let before = ctrl;
        let good = hover_meas(ctrl.config());
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let mut nan = good;
        nan.state.velocity_world.x = f64::NAN;
        assert!(matches!(
            ctrl.step(&nan, &sp, 0.01),
            Err(StepError::NonFinite { .. })
        ));
        assert_eq!(ctrl, before);
        let mut q = good;
        q.state.attitude = Quaternion::new(0.9, 0.0, 0.0, 0.0);
        assert!(matches!(
            ctrl.step(&q, &sp, 0.01),
            Err(StepError::NonUnitQuaternion { .. })
        ));
        assert_eq!(ctrl, before);
        for dt in [0.0, -0.01, 0.2, f64::INFINITY] {
            assert!(matches!(
                ctrl.step(&good, &sp, dt),
                Err(StepError::TimeStep { .. })
            ));
            assert_eq!(ctrl, before);
        }
        let mut bad_sp = sp;
        bad_sp.yaw = f64::NAN;
        assert!(ctrl.step(&good, &bad_sp, 0.01).is_err());
        assert_eq!(ctrl, before);
        // And a good step does change it.
        ctrl.step(&good, &sp, 0.01).unwrap();
        assert_ne!(ctrl, before);
    }

    #[test]
    fn yaw_admittance_yields_to_the_contact_torque() {
        let mut ctrl =
            PaperController::new(PaperConfig::stiff().with_yaw_admittance(25.0)).unwrap();
        // A force in +y at the tool tip (forward of the CoM) turns the base +z.
        let cmd = settle(&mut ctrl, Vector3::new(0.0, 1.0, 0.0), 3000);
        assert!(cmd.torque_estimate_world.z > 0.0);
        let expect = cmd.torque_estimate_world.z / 25.0;
        assert!(
            (cmd.reference_yaw - expect).abs() < 1e-6,
            "{} vs {expect}",
            cmd.reference_yaw
        );
        assert_eq!(cmd.attitude_rpy[2], cmd.reference_yaw);
    }

    #[test]
    fn yaw_shaping_follows_the_measured_yaw() {
        let mut ctrl = PaperController::new(PaperConfig::stiff().with_yaw_shaping(2.0)).unwrap();
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let mut m = hover_meas(ctrl.config());
        m.state.attitude = *UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2).quaternion();
        let mut cmd = ctrl.step(&m, &sp, 0.01).unwrap();
        for _ in 0..3000 {
            cmd = ctrl.step(&m, &sp, 0.01).unwrap();
        }
        assert!(
            (cmd.reference_yaw - 0.1).abs() < 1e-6,
            "{}",
            cmd.reference_yaw
        );
    }

    #[test]
    fn config_errors_carry_the_value() {
        let mut c = PaperConfig::<f64>::compliant();
        c.force_estimator_alpha = 1.5;
        assert_eq!(
            PaperController::new(c).err(),
            Some(PaperConfigError::Alpha(1.5))
        );
        let mut c = PaperConfig::<f64>::compliant();
        c.mass_kg = -3.0;
        assert_eq!(
            PaperController::new(c).err(),
            Some(PaperConfigError::Mass(-3.0))
        );
        let mut c = PaperConfig::<f64>::compliant();
        c.translational_admittance.params.mass[1] = 0.0;
        assert_eq!(
            PaperController::new(c).err(),
            Some(PaperConfigError::TranslationalAdmittance(
                1,
                SecondOrderError::Mass(0.0)
            ))
        );
        let mut c = PaperConfig::<f64>::compliant().with_yaw_admittance(50.0);
        c.yaw_shaping.enabled = true;
        assert_eq!(
            PaperController::new(c).err(),
            Some(PaperConfigError::YawConflict)
        );
        let mut c = PaperConfig::<f64>::compliant();
        c.nominal_dt_s = 0.5;
        c.max_dt_s = 0.5;
        assert!(matches!(
            PaperController::new(c).err(),
            Some(PaperConfigError::PositionPd(PdError::UnstableAtRate { .. }))
        ));
        let mut c = PaperConfig::<f64>::compliant();
        c.yaw_shaping.params.stiffness = 0.8;
        assert_eq!(
            PaperController::new(c).err(),
            Some(PaperConfigError::YawShaping(
                ShapingError::UnstableStiffness(0.8)
            ))
        );
    }

    #[test]
    fn unreachable_arm_pose_holds_the_last_angles() {
        let mut ctrl = PaperController::new(PaperConfig::<f64>::compliant()).unwrap();
        let m = hover_meas(ctrl.config());
        let mut sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let first = ctrl.step(&m, &sp, 0.01).unwrap();
        sp.ee_desired = Some(ArmPose {
            z_e: 0.5,
            theta_e: 0.0,
            psi_e: 0.0,
        });
        let held = ctrl.step(&m, &sp, 0.01).unwrap();
        assert_eq!(held.status, Status::ArmHeld);
        assert_eq!(held.servo_angles_rad, first.servo_angles_rad);
        assert!(held.thrust_n.is_finite());
    }

    #[test]
    fn runs_in_f32() {
        let mut ctrl = PaperController::<f32>::new(PaperConfig::compliant()).unwrap();
        let m = Measurements::at_rest(Vector3::new(0.0f32, 0.0, 1.0), 9.81);
        let sp = Setpoint::hover(Vector3::new(0.0f32, 0.0, 1.0), 0.0);
        let cmd = ctrl.step(&m, &sp, 0.01).unwrap();
        assert!((cmd.thrust_n - 3.53 * 9.81).abs() < 1e-3);
    }
}
