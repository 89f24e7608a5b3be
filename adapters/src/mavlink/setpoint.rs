//! SET_ATTITUDE_TARGET both ways: a controller's [`Command`] to the message
//! (the companion side), and the message back to a thrust in newtons and an
//! attitude in the library's frames (the emulated vehicle's side).
//!
//! The message carries the attitude as the quaternion from NED to FRD
//! (`q`, w first), the collective thrust normalised to `[0, 1]` (PX4 maps it
//! to its body −z thrust), and a type mask; the one sent here ignores the
//! three body rates (bits 0-2), so PX4 runs its own attitude controller on
//! the quaternion.

use super::thrust::{Normalised, ThrustCurve, ThrustError};
use crate::frames::{attitude_enu_flu_from_ned_frd, attitude_ned_frd_from_enu_flu};
use ::mavlink::dialects::common::{AttitudeTargetTypemask, SET_ATTITUDE_TARGET_DATA};
use apm_core::interface::Command;
use apm_core::rotation::quaternion_from_rpy;
use nalgebra::{Quaternion, Unit, UnitQuaternion};

/// The type mask sent: body roll, pitch and yaw rates ignored.
pub fn rates_ignored() -> AttitudeTargetTypemask {
    AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
}

/// A SET_ATTITUDE_TARGET and how its thrust was mapped.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedSetpoint {
    /// The message.
    pub message: SET_ATTITUDE_TARGET_DATA,
    /// The normalised thrust and whether it was clamped.
    pub thrust: Normalised,
}

/// The message for `command`: attitude `(φ, θ, ψ)` of `W R_B` (Z-Y-X) to
/// the NED→FRD quaternion, thrust through `curve`.
pub fn encode_attitude_target(
    command: &Command<f64>,
    curve: &ThrustCurve,
    target: (u8, u8),
    time_boot_ms: u32,
) -> Result<EncodedSetpoint, ThrustError> {
    let thrust = curve.normalise(command.thrust_n)?;
    let q = attitude_ned_frd_from_enu_flu(&quaternion_from_rpy(&command.attitude_rpy));
    Ok(EncodedSetpoint {
        message: SET_ATTITUDE_TARGET_DATA {
            time_boot_ms,
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: thrust.value as f32,
            target_system: target.0,
            target_component: target.1,
            type_mask: rates_ignored(),
        },
        thrust,
    })
}

/// A SET_ATTITUDE_TARGET read back in the library's terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeTarget {
    /// Collective thrust, N (through the curve).
    pub thrust_n: f64,
    /// Desired attitude `W q_B`.
    pub attitude_enu_flu: UnitQuaternion<f64>,
}

/// Why a received SET_ATTITUDE_TARGET was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// A value is not finite.
    #[error("SET_ATTITUDE_TARGET field {field} is not finite ({value})")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f32,
    },
    /// The quaternion's norm is off by more than 1e-3.
    #[error("SET_ATTITUDE_TARGET quaternion has norm {0}")]
    NonUnit(f64),
    /// The mask says to ignore the attitude or the thrust.
    #[error("SET_ATTITUDE_TARGET type mask {0:#04x} ignores attitude or thrust")]
    Mask(u8),
    /// The thrust is outside `[0, 1]`.
    #[error("{0}")]
    Thrust(#[from] ThrustError),
}

/// The vehicle's reading of a SET_ATTITUDE_TARGET through `curve`.
pub fn decode_attitude_target(
    m: &SET_ATTITUDE_TARGET_DATA,
    curve: &ThrustCurve,
) -> Result<AttitudeTarget, TargetError> {
    let ignored = AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE;
    if m.type_mask.intersects(ignored) {
        return Err(TargetError::Mask(m.type_mask.bits()));
    }
    for (field, value) in [
        ("q[0]", m.q[0]),
        ("q[1]", m.q[1]),
        ("q[2]", m.q[2]),
        ("q[3]", m.q[3]),
        ("thrust", m.thrust),
    ] {
        if !value.is_finite() {
            return Err(TargetError::NonFinite { field, value });
        }
    }
    let q = Quaternion::new(m.q[0] as f64, m.q[1] as f64, m.q[2] as f64, m.q[3] as f64);
    let norm = q.norm();
    if (norm - 1.0).abs() > apm_core::interface::QUATERNION_NORM_TOLERANCE {
        return Err(TargetError::NonUnit(norm));
    }
    Ok(AttitudeTarget {
        thrust_n: curve.force_n(m.thrust as f64)?,
        attitude_enu_flu: attitude_enu_flu_from_ned_frd(&Unit::new_normalize(q)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mavlink::codec::{encode, FrameScanner};
    use ::mavlink::dialects::common::MavMessage;
    use ::mavlink::MavHeader;
    use apm_core::interface::{ActiveSet, Status};
    use apm_core::kinematics::ArmPose;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn command(thrust_n: f64, rpy: [f64; 3]) -> Command<f64> {
        Command {
            status: Status::Nominal,
            active: ActiveSet::default(),
            thrust_n,
            attitude_rpy: rpy,
            thrust_vector_world: Vector3::zeros(),
            reference_position_world: Vector3::zeros(),
            reference_velocity_world: Vector3::zeros(),
            reference_yaw: 0.0,
            force_estimate_world: Vector3::zeros(),
            torque_estimate_world: Vector3::zeros(),
            arm_pose: ArmPose::workspace_centre(),
            servo_angles_rad: [0.0; 3],
            torque_caps_nm: [0.28; 3],
            faults: apm_core::interface::Faults::default(),
        }
    }

    /// Encodes, frames, scans and decodes, as the two processes do.
    fn through_the_wire(
        c: &Command<f64>,
        curve: &ThrustCurve,
    ) -> (EncodedSetpoint, AttitudeTarget) {
        let e = encode_attitude_target(c, curve, (1, 1), 42).unwrap();
        let bytes = encode(
            MavHeader::default(),
            &MavMessage::SET_ATTITUDE_TARGET(e.message.clone()),
        );
        let mut s = FrameScanner::new();
        let mut out = Vec::new();
        assert!(s.push_datagram(&bytes, &mut out).is_empty());
        let MavMessage::SET_ATTITUDE_TARGET(m) = &out[0].message else {
            panic!("{:?}", out[0].message)
        };
        assert_eq!(m.type_mask.bits(), 0b111);
        assert_eq!((m.target_system, m.target_component), (1, 1));
        (e, decode_attitude_target(m, curve).unwrap())
    }

    #[test]
    fn hover_level_facing_east_is_half_thrust_heading_ninety() {
        let curve = ThrustCurve::default();
        let (e, back) = through_the_wire(&command(curve.hover_force_n, [0.0; 3]), &curve);
        assert_eq!(e.message.thrust, 0.5);
        // Rz(90°) in NED: (cos 45°, 0, 0, sin 45°).
        let h = core::f32::consts::FRAC_1_SQRT_2;
        for (a, b) in e.message.q.iter().zip([h, 0.0, 0.0, h]) {
            assert!((a - b).abs() < 1e-7, "{:?}", e.message.q);
        }
        assert!((back.thrust_n - curve.hover_force_n).abs() < 1e-5);
        assert!(back.attitude_enu_flu.angle() < 1e-6);
    }

    #[test]
    fn refuses_masks_non_unit_and_non_finite() {
        let curve = ThrustCurve::default();
        let mut m = encode_attitude_target(&command(30.0, [0.1, 0.0, 0.0]), &curve, (1, 1), 0)
            .unwrap()
            .message;
        m.q[0] = 2.0;
        assert!(matches!(
            decode_attitude_target(&m, &curve),
            Err(TargetError::NonUnit(n)) if n > 1.5
        ));
        m.q[0] = f32::NAN;
        assert!(matches!(
            decode_attitude_target(&m, &curve),
            Err(TargetError::NonFinite { field: "q[0]", .. })
        ));
        m.q = [1.0, 0.0, 0.0, 0.0];
        m.thrust = 1.25;
        assert_eq!(
            decode_attitude_target(&m, &curve),
            Err(TargetError::Thrust(ThrustError::Normalised(1.25)))
        );
        m.thrust = 0.5;
        m.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
        assert_eq!(
            decode_attitude_target(&m, &curve),
            Err(TargetError::Mask(0x87))
        );
    }

    proptest! {
        /// Random commands survive encode → bytes → decode to the message's
        /// quantisation: f32 quaternion components (≈ 6e-8 each, so the
        /// rotation to ≈ 2.4e-7 rad) and the f32 normalised thrust (half an
        /// ulp, ≤ 3e-8 of u, times dF/du).
        #[test]
        fn setpoint_round_trip(
            thrust_n in 0.0f64..69.0,
            roll in -1.2f64..1.2, pitch in -1.2f64..1.2, yaw in -3.1f64..3.1,
            quadratic in 0.0f64..0.6,
        ) {
            let curve = ThrustCurve { linear: 1.0 - quadratic, quadratic, ..ThrustCurve::default() };
            prop_assume!(thrust_n <= curve.max_thrust_n());
            let c = command(thrust_n, [roll, pitch, yaw]);
            let (e, back) = through_the_wire(&c, &curve);
            prop_assert!(!e.thrust.clamped);
            let u = e.thrust.value;
            let slope = curve.hover_force_n / (curve.linear * curve.hover_thrust
                + curve.quadratic * curve.hover_thrust.powi(2))
                * (curve.linear + 2.0 * curve.quadratic * u);
            let tol_n = slope * (u * 6e-8 + 1e-12) + 1e-9;
            prop_assert!((back.thrust_n - thrust_n).abs() <= tol_n,
                "thrust {} -> {} (tol {})", thrust_n, back.thrust_n, tol_n);
            let want = quaternion_from_rpy(&[roll, pitch, yaw]);
            let err = want.angle_to(&back.attitude_enu_flu);
            prop_assert!(err < 5e-7, "attitude error {} rad", err);
        }
    }
}
