//! The autopilot's side, for an emulated vehicle (`apm vehicle`): the
//! PX4-like telemetry of a plant's measurements, its heartbeat, and the
//! answers to the companion's commands. The inverse of
//! [`super::telemetry`], through the same frame conversions.

use crate::frames::{attitude_ned_frd_from_enu_flu, frd_from_flu, ned_from_enu};
use ::mavlink::dialects::common::{
    HighresImuUpdatedFlags, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState,
    MavType, ATTITUDE_QUATERNION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
    LOCAL_POSITION_NED_DATA,
};
use apm_core::interface::Measurements;
use nalgebra::{Unit, Vector3};

/// The message ids of [`telemetry`]'s messages, in its order (those the
/// companion's tracker reads).
pub use super::telemetry::TELEMETRY_IDS;

/// ATTITUDE_QUATERNION, LOCAL_POSITION_NED and HIGHRES_IMU of `m` at
/// autopilot time `time_boot_us` (µs since its boot).
pub fn telemetry(time_boot_us: u64, m: &Measurements<f64>) -> [MavMessage; 3] {
    let ms = (time_boot_us / 1000) as u32;
    let q = attitude_ned_frd_from_enu_flu(&Unit::new_normalize(m.state.attitude));
    let w = frd_from_flu(&m.state.angular_velocity_body);
    let p = ned_from_enu(&m.state.position_world);
    let v = ned_from_enu(&m.state.velocity_world);
    let a = frd_from_flu(&m.specific_force_body);
    let f = |x: f64| x as f32;
    let flags = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO
        | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO;
    [
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: ms,
            q1: f(q.w),
            q2: f(q.i),
            q3: f(q.j),
            q4: f(q.k),
            rollspeed: f(w.x),
            pitchspeed: f(w.y),
            yawspeed: f(w.z),
        }),
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x: f(p.x),
            y: f(p.y),
            z: f(p.z),
            vx: f(v.x),
            vy: f(v.y),
            vz: f(v.z),
        }),
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: time_boot_us,
            xacc: f(a.x),
            yacc: f(a.y),
            zacc: f(a.z),
            xgyro: f(w.x),
            ygyro: f(w.y),
            zgyro: f(w.z),
            fields_updated: flags,
            ..Default::default()
        }),
    ]
}

/// The autopilot's HEARTBEAT: a PX4 quadrotor, armed or not, in OFFBOARD
/// (PX4 custom main mode 6) or not.
pub fn heartbeat(armed: bool, offboard: bool) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let main = if offboard {
        super::offboard::PX4_MAIN_MODE_OFFBOARD as u32
    } else {
        0
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: main << 16,
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: base,
        system_status: if armed {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// PX4's custom main mode AUTO (`px4_custom_mode.h`).
pub const PX4_MAIN_MODE_AUTO: u8 = 4;
/// PX4's AUTO sub mode LAND.
pub const PX4_AUTO_SUB_MODE_LAND: u8 = 6;

/// The autopilot's HEARTBEAT in AUTO.LAND (PX4's land mode), armed or not.
pub fn heartbeat_landing(armed: bool) -> MavMessage {
    let mut m = heartbeat(armed, false);
    if let MavMessage::HEARTBEAT(hb) = &mut m {
        hb.custom_mode =
            ((PX4_MAIN_MODE_AUTO as u32) << 16) | ((PX4_AUTO_SUB_MODE_LAND as u32) << 24);
    }
    m
}

/// EXTENDED_SYS_STATE with `landed_state` (a multicopter: no VTOL state).
pub fn extended_sys_state(landed_state: ::mavlink::dialects::common::MavLandedState) -> MavMessage {
    MavMessage::EXTENDED_SYS_STATE(::mavlink::dialects::common::EXTENDED_SYS_STATE_DATA {
        vtol_state: ::mavlink::dialects::common::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state,
    })
}

/// COMMAND_ACK of `command` with `result`.
pub fn command_ack(command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command, result })
}

/// Body rates of `m` in FRD (for tests and logs).
pub fn rates_frd(m: &Measurements<f64>) -> Vector3<f64> {
    frd_from_flu(&m.state.angular_velocity_body)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mavlink::telemetry::{Freshness, Tracker};
    use ::mavlink::MavHeader;
    use apm_core::interface::BaseState;
    use nalgebra::{Quaternion, UnitQuaternion};
    use std::time::Instant;

    #[test]
    fn tracker_reads_back_what_the_vehicle_sends() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let m = Measurements {
            state: BaseState {
                position_world: Vector3::new(0.3, -0.4, 1.5),
                velocity_world: Vector3::new(0.01, 0.02, -0.03),
                attitude: q.into_inner(),
                angular_velocity_body: Vector3::new(0.1, 0.2, -0.3),
            },
            specific_force_body: Vector3::new(0.2, -0.1, 9.8),
            servo_torques_nm: None,
        };
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let now = Instant::now();
        let mut tr = Tracker::new(Freshness::default());
        tr.ingest(&h, &heartbeat(true, true), now);
        for msg in telemetry(2_500_000, &m) {
            tr.ingest(&h, &msg, now);
        }
        let back = tr.measurements(now).unwrap();
        assert!((back.state.position_world - m.state.position_world).norm() < 1e-6);
        assert!((back.state.velocity_world - m.state.velocity_world).norm() < 1e-7);
        assert!((back.specific_force_body - m.specific_force_body).norm() < 1e-5);
        let w = back.state.angular_velocity_body - m.state.angular_velocity_body;
        assert!(w.norm() < 1e-7);
        let qb = Unit::new_normalize(back.state.attitude);
        assert!(qb.angle_to(&q) < 1e-6);
        assert!((tr.autopilot_time_s() - 2.5).abs() < 1e-12);
        assert_eq!(rates_frd(&m), Vector3::new(0.1, -0.2, 0.3));
        let _ = Quaternion::<f64>::identity();
    }
}
