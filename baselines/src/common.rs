//! What the baselines share: the configuration error, the vehicle checks, and
//! the output stage (thrust decomposition, arm command, status, finiteness
//! check) that makes every baseline's [`Command`] the same kind of data as the
//! paper controller's.

use apm_core::envelope::{EnvelopeError, FlightEnvelope};
use apm_core::interface::{ActiveSet, Faults};
use apm_core::laws::decomposition::{decompose, Decomposed, ThrustLimits, ThrustLimitsError};
use apm_core::laws::manipulator::{
    ManipulatorCommand, ManipulatorConfig, ManipulatorError, COMPLIANT_TORQUE_CAP_NM,
    STIFF_TORQUE_CAP_NM,
};
use apm_core::laws::position_pd::PdError;
use apm_core::monitor::{FaultMonitor, MonitorConfig, MonitorConfigError};
use apm_core::safety::{CommandLimits, InputLimits, InputLimitsError};
use apm_core::scalar::{lit, Real};
use apm_core::{Command, Setpoint, Status, StepError};
use core::fmt;
use nalgebra::Vector3;

/// Why a baseline's configuration was refused; every variant carries the
/// offending value.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfigError<T> {
    /// A quantity that must be positive and finite is not.
    NotPositive {
        /// The config field.
        field: &'static str,
        /// Its value.
        value: T,
    },
    /// A quantity outside its documented range `[min, max]` (or `[min, max)`
    /// where the field's doc says so).
    OutOfRange {
        /// The config field.
        field: &'static str,
        /// Its value.
        value: T,
        /// Lower bound.
        min: T,
        /// Upper bound.
        max: T,
    },
    /// `0 < nominal_dt_s <= max_dt_s` violated.
    TimeStep {
        /// Nominal step, s.
        nominal: T,
        /// Largest step, s.
        max: T,
    },
    /// Thrust limits.
    Thrust(ThrustLimitsError<T>),
    /// Translational PD gains (eq. 9 form).
    PositionPd(PdError<T>),
    /// The arm.
    Manipulator(ManipulatorError<T>),
    /// The input envelope.
    InputLimits(InputLimitsError<T>),
    /// The fault monitor.
    Monitor(MonitorConfigError<T>),
    /// The flight envelope (`apm_core::envelope`).
    Envelope(EnvelopeError<T>),
    /// Contact-detection thresholds: need `0 <= off < on < set force`.
    Hysteresis {
        /// Leave-contact threshold, N.
        off: T,
        /// Enter-contact threshold, N.
        on: T,
        /// Set force, N.
        set_force: T,
    },
    /// The contact normal is zero or not finite: its norm.
    ContactNormal {
        /// ‖n‖.
        norm: T,
    },
    /// A sampled loop is unstable at the nominal step: its spectral radius.
    UnstableLoop {
        /// Which loop.
        field: &'static str,
        /// Spectral radius (>= 1).
        spectral_radius: T,
    },
}

impl<T: fmt::Display + fmt::Debug> fmt::Display for ConfigError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::NotPositive { field, value } => write!(f, "{field} {value} must be positive and finite"),
            ConfigError::OutOfRange { field, value, min, max } => {
                write!(f, "{field} {value} is not in [{min}, {max}]")
            }
            ConfigError::TimeStep { nominal, max } => {
                write!(f, "need 0 < nominal_dt_s ({nominal}) <= max_dt_s ({max})")
            }
            ConfigError::Thrust(e) => write!(f, "thrust: {e}"),
            ConfigError::PositionPd(e) => write!(f, "position_pd: {e}"),
            ConfigError::Manipulator(e) => write!(f, "manipulator: {e}"),
            ConfigError::InputLimits(e) => write!(f, "{e}"),
            ConfigError::Monitor(e) => write!(f, "{e}"),
            ConfigError::Envelope(e) => write!(f, "{e}"),
            ConfigError::Hysteresis { off, on, set_force } => write!(
                f,
                "need 0 <= contact_off_n ({off}) < contact_on_n ({on}) < set_force_n ({set_force})"
            ),
            ConfigError::ContactNormal { norm } => {
                write!(f, "contact_normal_world has norm {norm}; it must be finite and non-zero")
            }
            ConfigError::UnstableLoop { field, spectral_radius } => write!(
                f,
                "{field}: the sampled loop is unstable at nominal_dt_s (spectral radius {spectral_radius})"
            ),
        }
    }
}

impl<T: fmt::Display + fmt::Debug> core::error::Error for ConfigError<T> {}

/// Positive and finite, else [`ConfigError::NotPositive`].
pub(crate) fn positive<T: Real>(field: &'static str, value: T) -> Result<T, ConfigError<T>> {
    if value.is_finite() && value > T::zero() {
        Ok(value)
    } else {
        Err(ConfigError::NotPositive { field, value })
    }
}

/// In `[min, max]`, else [`ConfigError::OutOfRange`] (NaN is out of range).
pub(crate) fn in_range<T: Real>(
    field: &'static str,
    value: T,
    min: T,
    max: T,
) -> Result<T, ConfigError<T>> {
    if value >= min && value <= max {
        Ok(value)
    } else {
        Err(ConfigError::OutOfRange {
            field,
            value,
            min,
            max,
        })
    }
}

/// The vehicle figures every baseline carries.
pub(crate) fn validate_vehicle<T: Real>(
    mass_kg: T,
    gravity_mps2: T,
    nominal_dt_s: T,
    max_dt_s: T,
    thrust: &ThrustLimits<T>,
    input_limits: &InputLimits<T>,
    envelope: &FlightEnvelope<T>,
) -> Result<(), ConfigError<T>> {
    positive("mass_kg", mass_kg)?;
    positive("gravity_mps2", gravity_mps2)?;
    if !(nominal_dt_s > T::zero() && nominal_dt_s <= max_dt_s && max_dt_s.is_finite()) {
        return Err(ConfigError::TimeStep {
            nominal: nominal_dt_s,
            max: max_dt_s,
        });
    }
    input_limits
        .validate(nominal_dt_s)
        .map_err(ConfigError::InputLimits)?;
    thrust.validate().map_err(ConfigError::Thrust)?;
    envelope
        .check(mass_kg, gravity_mps2, thrust, nominal_dt_s)
        .map_err(ConfigError::Envelope)
}

/// The arm command for a config, validated.
pub(crate) fn arm<T: Real>(
    config: &ManipulatorConfig<T>,
) -> Result<ManipulatorCommand<T>, ConfigError<T>> {
    ManipulatorCommand::new(config).map_err(ConfigError::Manipulator)
}

/// The paper's torque caps: stiff 0.28 N·m or compliant 0.06 N·m on all
/// three servos.
pub fn arm_caps<T: Real>(stiff: bool) -> [T; 3] {
    [lit(if stiff {
        STIFF_TORQUE_CAP_NM
    } else {
        COMPLIANT_TORQUE_CAP_NM
    }); 3]
}

/// Rejects a non-finite desired arm pose (the only part of the setpoint a
/// NaN-tolerant law still checks).
pub(crate) fn check_arm_setpoint<T: Real>(sp: &Setpoint<T>) -> Result<(), StepError<T>> {
    if let Some(ee) = &sp.ee_desired {
        for (field, value) in [
            ("setpoint.ee_desired.z_e", ee.z_e),
            ("setpoint.ee_desired.theta_e", ee.theta_e),
            ("setpoint.ee_desired.psi_e", ee.psi_e),
        ] {
            if !value.is_finite() {
                return Err(StepError::NonFinite { field, value });
            }
        }
    }
    Ok(())
}

/// The status of a step, with the paper controller's precedence: arm held,
/// then saturated, else nominal.
pub(crate) fn status(arm_held: bool, active: ActiveSet) -> Status {
    if arm_held {
        Status::ArmHeld
    } else if !active.is_empty() {
        Status::Saturated
    } else {
        Status::Nominal
    }
}

/// The decomposition of `Λ` for `yaw` (the same inner-loop interface as the
/// paper's, with its one saturation rule, `ThrustLimits::saturate`: vertical
/// priority, so a downward demand gives the minimum thrust), or the typed
/// output error.
pub(crate) fn decompose_or_err<T: Real>(
    lam: &Vector3<T>,
    yaw: T,
    limits: &ThrustLimits<T>,
) -> Result<Decomposed<T>, StepError<T>> {
    decompose(lam, yaw, limits).ok_or(StepError::NonFiniteOutput {
        field: "thrust_vector",
    })
}

/// What a command reports the law tracked.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Reference<T: Real> {
    /// Reference position, world frame, m.
    pub position_world: Vector3<T>,
    /// Reference velocity, world frame, m/s.
    pub velocity_world: Vector3<T>,
    /// Reference yaw, rad.
    pub yaw: T,
}

impl<T: Real> Reference<T> {
    /// The setpoint itself, for a law that tracks all of it.
    pub(crate) fn setpoint(sp: &Setpoint<T>) -> Self {
        Self {
            position_world: sp.position_world,
            velocity_world: sp.velocity_world,
            yaw: sp.yaw,
        }
    }
}

/// The output stage every baseline ends its step with. The arm command for
/// the setpoint's desired pose (or the default one), committed to `arm` (the
/// step's copy of the state, so a refused command leaves the controller as
/// it was); then the command: `thrust`'s thrust, attitude setpoint and
/// thrust vector (the decomposition's, or a law's own setpoint in the same
/// form), the constraints of `thrust.active` and `active` (what the law hit
/// before the thrust stage: clamped setpoints, approach limit), the status
/// ([`status`]), `reference`, the external wrench estimate `[force,
/// torque]` (world frame; zero for a law that reads no force), the servo
/// angles and torque caps, and `faults`; held to `limits`
/// ([`CommandLimits::check`]).
pub(crate) fn command<T: Real>(
    limits: &CommandLimits<T>,
    arm: &mut ManipulatorCommand<T>,
    sp: &Setpoint<T>,
    thrust: &Decomposed<T>,
    active: ActiveSet,
    reference: Reference<T>,
    wrench_estimate: [Vector3<T>; 2],
    faults: Faults,
) -> Result<Command<T>, StepError<T>> {
    let arm_out = arm.command(sp.ee_desired.as_ref());
    arm.commit(&arm_out);
    let active = thrust.active.union(active);
    let [force, torque] = wrench_estimate;
    let cmd = Command {
        status: status(arm_out.held, active),
        active,
        thrust_n: thrust.thrust_n,
        attitude_rpy: thrust.attitude_rpy,
        thrust_vector_world: thrust.thrust_vector_world,
        reference_position_world: reference.position_world,
        reference_velocity_world: reference.velocity_world,
        reference_yaw: reference.yaw,
        force_estimate_world: force,
        torque_estimate_world: torque,
        arm_pose: arm_out.pose,
        servo_angles_rad: arm_out.servo_angles_rad,
        torque_caps_nm: arm.torque_caps_nm(),
        faults,
    };
    limits.check(&cmd)?;
    Ok(cmd)
}

/// The fault monitor of a baseline, validated.
pub(crate) fn monitor<T: Real>(
    config: &MonitorConfig<T>,
    thrust: &ThrustLimits<T>,
) -> Result<FaultMonitor<T>, ConfigError<T>> {
    config.validate().map_err(ConfigError::Monitor)?;
    Ok(FaultMonitor::new(*config, thrust.max_thrust_n))
}

/// The range every command of a baseline lies in: its thrust limits and its
/// arm's servo range ([`CommandLimits::check`] holds each command to it).
pub(crate) fn command_limits<T: Real>(
    thrust: &ThrustLimits<T>,
    arm: &ManipulatorCommand<T>,
) -> CommandLimits<T> {
    CommandLimits::new(*thrust, arm.geometry().servo_range_rad())
}

/// Spectral radius of a real 2×2 matrix `[[a, b], [c, d]]`.
pub(crate) fn spectral_radius_2x2<T: Real>(a: T, b: T, c: T, d: T) -> T {
    let two = lit::<T>(2.0);
    let tr = a + d;
    let det = a * d - b * c;
    let disc = tr * tr / lit(4.0) - det;
    if disc >= T::zero() {
        let s = disc.sqrt();
        ((tr / two) + s).abs().max(((tr / two) - s).abs())
    } else {
        det.abs().sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checks_carry_the_value() {
        assert_eq!(
            positive("x", -1.0),
            Err(ConfigError::NotPositive {
                field: "x",
                value: -1.0
            })
        );
        assert!(positive("x", f64::INFINITY).is_err());
        assert!(in_range("y", f64::NAN, 0.0, 1.0).is_err());
        assert_eq!(in_range("y", 0.5, 0.0, 1.0), Ok(0.5));
    }

    #[test]
    fn spectral_radius_of_known_matrices() {
        assert!((spectral_radius_2x2(0.5f64, 0.0, 0.0, -0.9) - 0.9).abs() < 1e-12);
        // Rotation by any angle scaled by 0.7: complex pair of modulus 0.7.
        let (s, c) = 0.3f64.sin_cos();
        assert!((spectral_radius_2x2(0.7 * c, -0.7 * s, 0.7 * s, 0.7 * c) - 0.7).abs() < 1e-12);
    }

    #[test]
    fn straight_down_thrust_is_the_level_minimum_not_nan() {
        let limits = ThrustLimits {
            min_thrust_n: 3.0,
            max_thrust_n: 80.0,
            max_tilt_rad: 0.6,
        };
        let d = decompose_or_err(&Vector3::new(0.0, 0.0, -50.0), 0.4, &limits).unwrap();
        assert_eq!(d.thrust_n, 3.0);
        assert_eq!(d.attitude_rpy, [0.0, 0.0, 0.4]);
        assert_eq!(d.active.0, ActiveSet::THRUST_MIN);
        assert!(decompose_or_err(&Vector3::new(f64::NAN, 0.0, 1.0), 0.0, &limits).is_err());
    }

    #[test]
    fn status_precedence() {
        let mut a = ActiveSet::default();
        assert_eq!(status(false, a), Status::Nominal);
        a.insert(ActiveSet::THRUST_TILT);
        assert_eq!(status(false, a), Status::Saturated);
        assert_eq!(status(true, a), Status::ArmHeld);
    }
}
