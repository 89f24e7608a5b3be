//! The data that crosses a controller's step, and its checks: the state
//! estimate and accelerometer in ([`Measurements`]), the task setpoint
//! ([`Setpoint`]), the command out ([`Command`]: thrust and attitude
//! setpoint for the flight-stack adapter, paper section IV-A; servo angles
//! and torque caps for the servo adapter, section IV-B), how the step ended
//! ([`Status`], [`ActiveSet`], [`Faults`]) and why input was refused
//! ([`StepError`]).
//!
//! This module imports nothing of the crate's laws, safety or controllers:
//! every one of them imports it.

use crate::kinematics::ArmPose;
use crate::scalar::{all_finite, finite_probe, lit, Real};
use core::fmt;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// State estimate of the flying base (motion capture plus estimator).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseState<T: Real> {
    /// Position of the CoM, world frame `W p_B`, m.
    pub position_world: Vector3<T>,
    /// Velocity of the CoM, world frame `W v_B`, m/s.
    pub velocity_world: Vector3<T>,
    /// Attitude `W R_B` as a quaternion (w, x, y, z); must be unit to within
    /// [`QUATERNION_NORM_TOLERANCE`].
    pub attitude: Quaternion<T>,
    /// Angular velocity in the body frame, rad/s.
    pub angular_velocity_body: Vector3<T>,
}

/// Everything a controller reads at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurements<T: Real> {
    /// The base's state estimate.
    pub state: BaseState<T>,
    /// Accelerometer output `B a_B`: specific force in the body frame, m/s²
    /// (reads `+g e3` in hover).
    pub specific_force_body: Vector3<T>,
    /// Present servo load torques, N·m, when the servo adapter reports them
    /// (Dynamixel present current mapped through the authors' fit).
    pub servo_torques_nm: Option<[T; 3]>,
}

/// The task: the base's desired flat outputs and the arm's desired pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint<T: Real> {
    /// Desired position `W p_B^d`, m.
    pub position_world: Vector3<T>,
    /// Desired velocity, m/s.
    pub velocity_world: Vector3<T>,
    /// Desired acceleration (feed-forward of eq. 9), m/s².
    pub acceleration_world: Vector3<T>,
    /// Desired yaw ψ^d, rad.
    pub yaw: T,
    /// Desired end-effector pose in the manipulator frame; `None` keeps the
    /// controller's configured default pose.
    pub ee_desired: Option<ArmPose<T>>,
}

impl<T: Real> Setpoint<T> {
    /// Hover at `position_world` with yaw `yaw`.
    pub fn hover(position_world: Vector3<T>, yaw: T) -> Self {
        Self {
            position_world,
            velocity_world: Vector3::zeros(),
            acceleration_world: Vector3::zeros(),
            yaw,
            ee_desired: None,
        }
    }

    /// Rejects any non-finite entry (for controllers that, unlike PX4's,
    /// give NaN no meaning).
    pub fn check_finite(&self) -> Result<(), StepError<T>> {
        // One branch for the common case; only a bad setpoint walks the
        // fields to name the culprit.
        let mut probe = finite_probe(self.position_world.as_slice())
            + finite_probe(self.velocity_world.as_slice())
            + finite_probe(self.acceleration_world.as_slice())
            + finite_probe(&[self.yaw]);
        if let Some(ee) = &self.ee_desired {
            probe += finite_probe(&[ee.z_e, ee.theta_e, ee.psi_e]);
        }
        if probe == T::zero() {
            return Ok(());
        }
        self.first_non_finite()
    }

    #[cold]
    #[inline(never)]
    fn first_non_finite(&self) -> Result<(), StepError<T>> {
        check_vec("setpoint.position_world", &self.position_world)?;
        check_vec("setpoint.velocity_world", &self.velocity_world)?;
        check_vec("setpoint.acceleration_world", &self.acceleration_world)?;
        check("setpoint.yaw", self.yaw)?;
        if let Some(ee) = &self.ee_desired {
            check("setpoint.ee_desired.z_e", ee.z_e)?;
            check("setpoint.ee_desired.theta_e", ee.theta_e)?;
            check("setpoint.ee_desired.psi_e", ee.psi_e)?;
        }
        Ok(())
    }
}

/// How a step ended. Not an error: the command is valid in every case.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Status {
    /// The law's own output, nothing limited.
    Nominal,
    /// The thrust vector was limited (magnitude, tilt or minimum) by the
    /// decomposition's saturation, a finite setpoint outside the input
    /// envelope was clamped into it, or the position error was limited to
    /// the approach speed; the active bits name which.
    Saturated,
    /// The desired arm pose is unreachable: the last valid servo angles are
    /// held.
    ArmHeld,
    /// A constraint layer changed the command (one or more constraints active).
    Constrained,
    /// The constraint layer's solver failed; the saturated analytic command
    /// was sent instead.
    Fallback,
}

impl Status {
    /// Stable lower-case name used in JSON output.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Nominal => "nominal",
            Status::Saturated => "saturated",
            Status::ArmHeld => "arm-held",
            Status::Constrained => "constrained",
            Status::Fallback => "fallback",
        }
    }
}

/// Bit set of the constraints that were active at a step (QP variants; the
/// paper's law reports saturation through the same bits).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct ActiveSet(pub u16);

impl ActiveSet {
    /// ‖Λ‖ <= λ_max.
    pub const THRUST_MAGNITUDE: u16 = 1 << 0;
    /// Tilt of Λ <= α_max.
    pub const THRUST_TILT: u16 = 1 << 1;
    /// Workspace box on (z_e, θ_e, ψ_e).
    pub const WORKSPACE: u16 = 1 << 2;
    /// Arm rate limit.
    pub const ARM_RATE: u16 = 1 << 3;
    /// Servo torque caps.
    pub const SERVO_TORQUE: u16 = 1 << 4;
    /// Servo angle range.
    pub const SERVO_RANGE: u16 = 1 << 5;
    /// Minimum thrust.
    pub const THRUST_MIN: u16 = 1 << 6;
    /// The setpoint's position lay outside the input envelope and was
    /// clamped into it ([`crate::safety::InputLimits::clamp_setpoint`]).
    pub const SETPOINT_POSITION: u16 = 1 << 7;
    /// The setpoint's velocity was clamped into the envelope.
    pub const SETPOINT_VELOCITY: u16 = 1 << 8;
    /// The setpoint's feed-forward acceleration was clamped into the envelope.
    pub const SETPOINT_ACCELERATION: u16 = 1 << 9;
    /// The setpoint's yaw lay beyond the envelope and was wrapped into
    /// (−π, π] (the same heading).
    pub const SETPOINT_YAW: u16 = 1 << 10;
    /// The setpoint's desired arm pose was clamped into the envelope.
    pub const SETPOINT_ARM: u16 = 1 << 11;
    /// The position error was limited before eq. 9 so that the approach
    /// speed stays within its configured maximum
    /// ([`crate::laws::position_pd::PositionPdConfig::max_approach_speed_mps`]).
    pub const APPROACH_SPEED: u16 = 1 << 12;
    /// Number of bits in use.
    pub const COUNT: usize = 13;
    /// Names of the bits, in bit order.
    pub const NAMES: [&'static str; Self::COUNT] = [
        "thrust_magnitude",
        "thrust_tilt",
        "workspace",
        "arm_rate",
        "servo_torque",
        "servo_range",
        "thrust_min",
        "setpoint_position",
        "setpoint_velocity",
        "setpoint_acceleration",
        "setpoint_yaw",
        "setpoint_arm",
        "approach_speed",
    ];

    /// Whether `bit` is set.
    pub fn contains(self, bit: u16) -> bool {
        self.0 & bit != 0
    }
    /// Sets `bit`.
    pub fn insert(&mut self, bit: u16) {
        self.0 |= bit;
    }
    /// Whether no constraint is active.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// The union of two sets.
    pub fn union(self, other: ActiveSet) -> ActiveSet {
        ActiveSet(self.0 | other.0)
    }
}

/// What a controller sends to the flight stack and to the servos.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command<T: Real> {
    /// How the step ended.
    pub status: Status,
    /// Constraints active at this step.
    pub active: ActiveSet,
    /// Thrust scalar λ = ‖Λ‖, N.
    pub thrust_n: T,
    /// Attitude setpoint (φ_d, θ_d, ψ_d), rad, Z-Y-X.
    pub attitude_rpy: [T; 3],
    /// Thrust vector Λ, world frame, N.
    pub thrust_vector_world: Vector3<T>,
    /// Reference position `p_r` the PD tracked, world frame, m.
    pub reference_position_world: Vector3<T>,
    /// Reference velocity, world frame, m/s.
    pub reference_velocity_world: Vector3<T>,
    /// Reference yaw ψ_r, rad.
    pub reference_yaw: T,
    /// Filtered external force estimate f̃_e, world frame, N.
    pub force_estimate_world: Vector3<T>,
    /// External torque estimate τ̃_e = R d × f̃_e (eq. 8), world frame, N·m.
    pub torque_estimate_world: Vector3<T>,
    /// Commanded arm pose (manipulator frame).
    pub arm_pose: ArmPose<T>,
    /// Servo angle setpoints Θ_1..3, rad.
    pub servo_angles_rad: [T; 3],
    /// Servo torque caps, N·m.
    pub torque_caps_nm: [T; 3],
    /// Sensor faults detected at this step ([`crate::monitor`]).
    pub faults: Faults,
}

/// The tolerance on `|‖q‖ - 1|` above which an attitude is rejected.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Bad live input. The controller's state is untouched when a step returns it.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepError<T> {
    /// A measured or commanded quantity is NaN or infinite.
    NonFinite {
        /// Which field.
        field: &'static str,
        /// The offending value.
        value: T,
    },
    /// The time step is not in `[min, max]` (so a subnormal, zero,
    /// negative or non-finite one is refused).
    TimeStep {
        /// The offending time step, s.
        dt: T,
        /// The configured lower bound, s.
        min: T,
        /// The configured upper bound, s.
        max: T,
    },
    /// A finite input outside the physical envelope
    /// ([`crate::safety::InputLimits`]).
    OutOfRange {
        /// Which field.
        field: &'static str,
        /// The offending value.
        value: T,
        /// The bound on its magnitude.
        limit: T,
    },
    /// The attitude quaternion is not unit.
    NonUnitQuaternion {
        /// Its norm.
        norm: T,
    },
    /// The computed command is not finite (a numerical failure that the
    /// checks above did not anticipate); nothing was committed.
    NonFiniteOutput {
        /// Which output.
        field: &'static str,
    },
    /// The computed command is finite but outside its physical range
    /// ([`crate::safety::CommandLimits::check`]): a defect the output stage
    /// caught; nothing was committed.
    UnsafeOutput {
        /// Which output.
        field: &'static str,
        /// Its value (for a tilt, the tilt in rad; for a norm, the norm).
        value: T,
    },
}

/// Values print in Rust's shortest round-trip form (`{:?}`: `-1e300`, not
/// three hundred digits).
impl<T: fmt::Debug + fmt::Display> fmt::Display for StepError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StepError::NonFinite { field, value } => write!(f, "{field} is not finite ({value:?})"),
            StepError::TimeStep { dt, min, max } => {
                write!(f, "time step {dt:?} s is not in [{min:?}, {max:?}] s")
            }
            StepError::OutOfRange {
                field,
                value,
                limit,
            } => write!(
                f,
                "{field} = {value:?} is outside its range (|x| <= {limit:?})"
            ),
            StepError::NonUnitQuaternion { norm } => {
                write!(f, "attitude quaternion has norm {norm}, not 1")
            }
            StepError::NonFiniteOutput { field } => write!(f, "computed {field} is not finite"),
            StepError::UnsafeOutput { field, value } => {
                write!(f, "computed {field} = {value:?} is outside its safe range")
            }
        }
    }
}

impl<T: fmt::Debug + fmt::Display> core::error::Error for StepError<T> {}

#[inline]
fn check<T: Real>(field: &'static str, value: T) -> Result<(), StepError<T>> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(StepError::NonFinite { field, value })
    }
}

#[inline]
fn check_vec<T: Real>(field: &'static str, v: &Vector3<T>) -> Result<(), StepError<T>> {
    for &x in v.iter() {
        check(field, x)?;
    }
    Ok(())
}

impl<T: Real> Measurements<T> {
    /// Checks every field and returns the attitude as a unit quaternion
    /// (renormalised: the tolerance admits estimator round-off only).
    #[inline(always)]
    pub fn validate(&self) -> Result<UnitQuaternion<T>, StepError<T>> {
        let st = &self.state;
        // One branch clears all sixteen fields (and the servo torques); only
        // a bad frame walks the fields to name the culprit.
        let mut probe = finite_probe(st.position_world.as_slice())
            + finite_probe(st.velocity_world.as_slice())
            + finite_probe(st.angular_velocity_body.as_slice())
            + finite_probe(self.specific_force_body.as_slice())
            + finite_probe(st.attitude.coords.as_slice());
        if let Some(t) = &self.servo_torques_nm {
            probe += finite_probe(t);
        }
        if probe != T::zero() {
            return Err(self.first_non_finite());
        }
        let norm = st.attitude.norm();
        if (norm - T::one()).abs() > lit(QUATERNION_NORM_TOLERANCE) {
            return Err(StepError::NonUnitQuaternion { norm });
        }
        Ok(UnitQuaternion::new_unchecked(
            st.attitude * (T::one() / norm),
        ))
    }

    /// The first non-finite field, for [`Self::validate`]'s error.
    #[cold]
    fn first_non_finite(&self) -> StepError<T> {
        match self.check_fields() {
            Err(e) => e,
            // Unreachable when the probe is non-zero (a NaN sum needs a
            // non-finite term); reported as the attitude rather than a panic.
            Ok(()) => StepError::NonFinite {
                field: "state.attitude",
                value: self.state.attitude.w,
            },
        }
    }

    fn check_fields(&self) -> Result<(), StepError<T>> {
        check_vec("state.position_world", &self.state.position_world)?;
        check_vec("state.velocity_world", &self.state.velocity_world)?;
        check_vec(
            "state.angular_velocity_body",
            &self.state.angular_velocity_body,
        )?;
        for &x in self.state.attitude.coords.iter() {
            check("state.attitude", x)?;
        }
        check_vec("specific_force_body", &self.specific_force_body)?;
        if let Some(t) = &self.servo_torques_nm {
            for &x in t {
                check("servo_torques_nm", x)?;
            }
        }
        Ok(())
    }

    /// Hovering, level, at rest at `position_world`: the accelerometer reads
    /// `g e3`.
    pub fn at_rest(position_world: Vector3<T>, gravity: T) -> Self {
        Self {
            state: BaseState {
                position_world,
                velocity_world: Vector3::zeros(),
                attitude: Quaternion::identity(),
                angular_velocity_body: Vector3::zeros(),
            },
            specific_force_body: Vector3::new(T::zero(), T::zero(), gravity),
            servo_torques_nm: None,
        }
    }
}

/// Checks `min <= dt <= max` (and finiteness; `min` must be positive, as
/// [`crate::safety::InputLimits::validate`] makes it).
#[inline]
pub fn check_dt<T: Real>(dt: T, min: T, max: T) -> Result<(), StepError<T>> {
    // `all_finite` rather than `is_finite`, whose classification costs
    // more on this path.
    if dt >= min && dt > T::zero() && dt <= max && all_finite(&[dt]) {
        Ok(())
    } else {
        Err(StepError::TimeStep { dt, min, max })
    }
}

/// Bit set of the faults a controller detected at a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Faults(pub u8);

impl Faults {
    /// The raw force estimate is beyond what the vehicle can produce.
    pub const FORCE_IMPLAUSIBLE: u8 = 1 << 0;
    /// The accelerometer is stuck.
    pub const ACCEL_STALE: u8 = 1 << 1;
    /// The position estimate is frozen while the base moves.
    pub const POSITION_STALE: u8 = 1 << 2;
    /// Names of the bits, in bit order (as `apm step` prints them).
    pub const NAMES: [&'static str; 3] = ["force_implausible", "accel_stale", "position_stale"];

    /// Whether `bit` is set.
    pub fn contains(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
    /// Sets `bit`.
    pub fn insert(&mut self, bit: u8) {
        self.0 |= bit;
    }
    /// Whether no fault was detected.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// Whether the force estimate must not take this step's sample.
    pub fn holds_force(self) -> bool {
        self.0 & (Self::FORCE_IMPLAUSIBLE | Self::ACCEL_STALE) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_non_unit_quaternion_with_its_norm() {
        let mut m = Measurements::at_rest(Vector3::zeros(), 9.81f64);
        m.state.attitude = Quaternion::new(1.1, 0.0, 0.0, 0.0);
        match m.validate() {
            Err(StepError::NonUnitQuaternion { norm }) => assert!((norm - 1.1).abs() < 1e-12),
            other => panic!("expected NonUnitQuaternion, got {other:?}"),
        }
    }

    #[test]
    fn rejects_nan_naming_the_field() {
        let mut m = Measurements::at_rest(Vector3::zeros(), 9.81f64);
        m.specific_force_body.y = f64::NAN;
        assert!(matches!(
            m.validate(),
            Err(StepError::NonFinite {
                field: "specific_force_body",
                ..
            })
        ));
    }

    #[test]
    fn every_field_is_checked_and_huge_finite_values_pass() {
        let base = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81f64);
        type Poke = fn(&mut Measurements<f64>, f64);
        let fields: [(&str, Poke); 6] = [
            ("state.position_world", |m, v| m.state.position_world.z = v),
            ("state.velocity_world", |m, v| m.state.velocity_world.x = v),
            ("state.angular_velocity_body", |m, v| {
                m.state.angular_velocity_body.y = v
            }),
            ("state.attitude", |m, v| m.state.attitude.k = v),
            ("specific_force_body", |m, v| m.specific_force_body.x = v),
            ("servo_torques_nm", |m, v| {
                m.servo_torques_nm = Some([0.0, v, 0.0])
            }),
        ];
        for (name, poke) in fields {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut m = base;
                poke(&mut m, bad);
                match m.validate() {
                    Err(StepError::NonFinite { field, value }) => {
                        assert_eq!(field, name);
                        assert!(value.is_nan() == bad.is_nan());
                    }
                    other => panic!("{name} = {bad}: {other:?}"),
                }
            }
        }
        // Finite extremes are finite (no overflow in the check itself).
        let mut m = base;
        m.state.position_world = Vector3::new(f64::MAX, f64::MAX, -f64::MAX);
        m.specific_force_body = Vector3::new(f64::MAX, f64::MAX, f64::MAX);
        m.servo_torques_nm = Some([f64::MAX; 3]);
        assert!(m.validate().is_ok());
    }

    #[test]
    fn dt_bounds() {
        assert!(check_dt(0.01, 0.002, 0.04).is_ok());
        assert!(check_dt(0.04, 0.002, 0.04).is_ok());
        assert!(check_dt(0.002, 0.002, 0.04).is_ok());
        assert_eq!(
            check_dt(0.0, 0.002, 0.04),
            Err(StepError::TimeStep {
                dt: 0.0,
                min: 0.002,
                max: 0.04
            })
        );
        // Subnormal, tiny and just-below-min steps are refused.
        for dt in [f64::MIN_POSITIVE / 4.0, 1e-300, 1e-6, 0.0019999] {
            assert!(check_dt(dt, 0.002, 0.04).is_err(), "{dt}");
        }
        assert!(check_dt(-0.0, 0.002, 0.04).is_err());
        assert!(check_dt(-1e-3, 0.002, 0.04).is_err());
        assert!(check_dt(0.041, 0.002, 0.04).is_err());
        assert!(check_dt(f64::NAN, 0.002, 0.04).is_err());
        // An unbounded max still refuses a non-finite dt.
        assert!(check_dt(f64::INFINITY, 0.002, f64::INFINITY).is_err());
        assert!(check_dt(f64::NAN, 0.002, f64::INFINITY).is_err());
        assert!(check_dt(1e300, 0.002, f64::INFINITY).is_ok());
    }
}
