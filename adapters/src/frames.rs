//! The one place where the library's frames meet MAVLink's.
//!
//! | | library (`apm-core`) | MAVLink / PX4 |
//! | --- | --- | --- |
//! | world | ENU: x east, y north, z up (z-up as the paper's `W`, ROS REP 103) | local NED: x north, y east, z down |
//! | body | FLU: x forward, y left, z up | FRD: x forward, y right, z down |
//! | yaw | ψ from east, counter-clockwise about up | heading from north, clockwise about down |
//!
//! Both changes of frame are half turns: NED from ENU is the half turn about
//! the horizontal bisector of north and east, `(x, y, z) ↦ (y, x, −z)`; FRD
//! from FLU is the half turn about forward, `(x, y, z) ↦ (x, −y, −z)`. Each
//! is its own inverse. An attitude `W R_B` changes as
//! `N R_F = M · W R_B · D` with `M` and `D` those two half turns, which in
//! Z-Y-X angles is `(φ, θ, ψ) ↦ (φ, −θ, π/2 − ψ)` (as MAVROS does).
//!
//! Everything that crosses [`crate::mavlink`] goes through these functions,
//! once; nothing else in the workspace knows about NED.

use apm_core::rotation::wrap_pi;
use nalgebra::{Quaternion, Unit, UnitQuaternion, Vector3};

/// `N p = M · W p`: a vector of the ENU world in local NED.
#[inline]
pub fn ned_from_enu(v_enu: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_enu.y, v_enu.x, -v_enu.z)
}

/// `W p = M · N p`: a local-NED vector in the ENU world (`M` is its own
/// inverse).
#[inline]
pub fn enu_from_ned(v_ned: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_ned.y, v_ned.x, -v_ned.z)
}

/// A FLU body vector in FRD.
#[inline]
pub fn frd_from_flu(v_flu: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_flu.x, -v_flu.y, -v_flu.z)
}

/// A FRD body vector in FLU.
#[inline]
pub fn flu_from_frd(v_frd: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_frd.x, -v_frd.y, -v_frd.z)
}

/// The half turn `M` (NED from ENU) as a quaternion.
fn ned_enu() -> UnitQuaternion<f64> {
    let h = core::f64::consts::FRAC_1_SQRT_2;
    Unit::new_unchecked(Quaternion::new(0.0, h, h, 0.0))
}

/// The half turn `D` (FLU from FRD, equal to FRD from FLU) as a quaternion.
fn flu_frd() -> UnitQuaternion<f64> {
    Unit::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0))
}

/// `N q_F` from `W q_B`: the attitude as MAVLink's quaternion from NED to
/// FRD (ATTITUDE_QUATERNION, SET_ATTITUDE_TARGET), with `w ≥ 0`.
pub fn attitude_ned_frd_from_enu_flu(q_enu_flu: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    canonical(ned_enu() * q_enu_flu * flu_frd())
}

/// `W q_B` from MAVLink's `N q_F`, with `w ≥ 0`.
pub fn attitude_enu_flu_from_ned_frd(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    canonical(ned_enu().inverse() * q_ned_frd * flu_frd().inverse())
}

/// MAVLink's heading (from north, clockwise) of a library yaw (from east,
/// counter-clockwise), wrapped to `(−π, π]`.
#[inline]
pub fn heading_ned_from_yaw_enu(yaw_enu_rad: f64) -> f64 {
    wrap_pi(core::f64::consts::FRAC_PI_2 - yaw_enu_rad)
}

/// The library yaw of a MAVLink heading, wrapped to `(−π, π]` (the map is
/// its own inverse).
#[inline]
pub fn yaw_enu_from_heading_ned(heading_ned_rad: f64) -> f64 {
    heading_ned_from_yaw_enu(heading_ned_rad)
}

/// The same rotation with a non-negative scalar part.
fn canonical(q: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    if q.w < 0.0 {
        Unit::new_unchecked(-q.into_inner())
    } else {
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apm_core::rotation::{from_rpy, to_rpy};
    use core::f64::consts::{FRAC_PI_2, PI};

    fn q_rpy(r: f64, p: f64, y: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(from_rpy(
            r, p, y,
        )))
    }

    fn rpy(q: &UnitQuaternion<f64>) -> [f64; 3] {
        to_rpy(&q.to_rotation_matrix().into_inner())
    }

    #[test]
    fn level_facing_east_is_heading_ninety_degrees() {
        let q = attitude_ned_frd_from_enu_flu(&UnitQuaternion::identity());
        let a = rpy(&q);
        assert!(a[0].abs() < 1e-12 && a[1].abs() < 1e-12, "{a:?}");
        assert!((a[2] - FRAC_PI_2).abs() < 1e-12, "{a:?}");
        // Facing north in ENU (yaw +90°) is heading 0 in NED.
        let a = rpy(&attitude_ned_frd_from_enu_flu(&q_rpy(0.0, 0.0, FRAC_PI_2)));
        assert!(a.iter().all(|v| v.abs() < 1e-12), "{a:?}");
        // Facing west is heading −90° (270°).
        let a = rpy(&attitude_ned_frd_from_enu_flu(&q_rpy(0.0, 0.0, PI)));
        assert!((a[2] + FRAC_PI_2).abs() < 1e-12, "{a:?}");
    }

    #[test]
    fn roll_keeps_its_sign_pitch_flips_and_yaw_reflects() {
        for &(r, p, y) in &[
            (0.3, 0.0, 0.0),
            (0.0, 0.2, 0.0),
            (0.1, -0.25, 0.7),
            (-0.4, 0.3, -2.5),
            (0.05, 0.6, 3.0),
        ] {
            let ned = rpy(&attitude_ned_frd_from_enu_flu(&q_rpy(r, p, y)));
            let want = [r, -p, heading_ned_from_yaw_enu(y)];
            for k in 0..3 {
                assert!(
                    wrap_pi(ned[k] - want[k]).abs() < 1e-12,
                    "({r}, {p}, {y}) -> {ned:?}, want {want:?}"
                );
            }
            // And back.
            let back = rpy(&attitude_enu_flu_from_ned_frd(&q_rpy(
                want[0], want[1], want[2],
            )));
            for (k, v) in [r, p, y].iter().enumerate() {
                assert!(wrap_pi(back[k] - v).abs() < 1e-12, "{back:?}");
            }
        }
    }

    #[test]
    fn attitude_maps_body_vectors_consistently() {
        // N R_F v_FRD must equal M (W R_B v_FLU) for the same physical vector.
        let q = q_rpy(0.2, -0.1, 1.1);
        let q_ned = attitude_ned_frd_from_enu_flu(&q);
        let v_flu = Vector3::new(0.3, -1.2, 2.0);
        let a = ned_from_enu(&(q * v_flu));
        let b = q_ned * frd_from_flu(&v_flu);
        assert!((a - b).norm() < 1e-12, "{a} vs {b}");
    }

    #[test]
    fn vectors_both_ways() {
        // Up is minus down; east is NED's y; north is ENU's y.
        assert_eq!(
            ned_from_enu(&Vector3::new(1.0, 2.0, 3.0)),
            Vector3::new(2.0, 1.0, -3.0)
        );
        assert_eq!(
            enu_from_ned(&Vector3::new(2.0, 1.0, -3.0)),
            Vector3::new(1.0, 2.0, 3.0)
        );
        // Hover: the accelerometer's specific force is up in FLU, −z in FRD.
        assert_eq!(
            flu_from_frd(&Vector3::new(0.0, 0.0, -9.81)),
            Vector3::new(0.0, 0.0, 9.81)
        );
        assert_eq!(
            frd_from_flu(&Vector3::new(0.5, 1.0, 9.81)),
            Vector3::new(0.5, -1.0, -9.81)
        );
    }

    #[test]
    fn heading_and_yaw_round_trip() {
        for y in [-3.0, -1.0, 0.0, 0.4, FRAC_PI_2, 2.9] {
            let back = yaw_enu_from_heading_ned(heading_ned_from_yaw_enu(y));
            assert!(wrap_pi(back - y).abs() < 1e-12);
        }
        assert!((heading_ned_from_yaw_enu(0.0) - FRAC_PI_2).abs() < 1e-15);
    }
}
