//! Elementary rotations and the paper's Z-Y-X Euler convention
//! `R = R_z(ψ) R_y(θ) R_x(φ)` (section IV-A).

use crate::scalar::Real;
use nalgebra::{Matrix3, Unit, UnitQuaternion, Vector3};

/// Rotation about x by `a` radians.
#[inline]
pub fn rot_x<T: Real>(a: T) -> Matrix3<T> {
    let (s, c) = a.sin_cos();
    let (o, z) = (T::one(), T::zero());
    Matrix3::new(o, z, z, z, c, -s, z, s, c)
}

/// Rotation about y by `a` radians.
#[inline]
pub fn rot_y<T: Real>(a: T) -> Matrix3<T> {
    let (s, c) = a.sin_cos();
    let (o, z) = (T::one(), T::zero());
    Matrix3::new(c, z, s, z, o, z, -s, z, c)
}

/// Rotation about z by `a` radians.
#[inline]
pub fn rot_z<T: Real>(a: T) -> Matrix3<T> {
    let (s, c) = a.sin_cos();
    let (o, z) = (T::one(), T::zero());
    Matrix3::new(c, -s, z, s, c, z, z, z, o)
}

/// `R_z(ψ) R_y(θ) R_x(φ)` from roll φ, pitch θ, yaw ψ.
#[inline]
pub fn from_rpy<T: Real>(roll: T, pitch: T, yaw: T) -> Matrix3<T> {
    rot_z(yaw) * rot_y(pitch) * rot_x(roll)
}

/// Unit quaternion `R_z(ψ) R_y(θ) R_x(φ)` of roll, pitch, yaw `[φ, θ, ψ]`
/// (an attitude setpoint; [`from_rpy`] as a quaternion).
pub fn quaternion_from_rpy<T: Real>(rpy: &[T; 3]) -> UnitQuaternion<T> {
    let qz = UnitQuaternion::from_axis_angle(&Unit::new_unchecked(Vector3::z()), rpy[2]);
    let qy = UnitQuaternion::from_axis_angle(&Unit::new_unchecked(Vector3::y()), rpy[1]);
    let qx = UnitQuaternion::from_axis_angle(&Unit::new_unchecked(Vector3::x()), rpy[0]);
    qz * qy * qx
}

/// Roll, pitch, yaw `[φ, θ, ψ]` of a rotation matrix in the Z-Y-X convention.
/// Pitch is clamped to `[-π/2, π/2]`; at the gimbal lock roll absorbs yaw.
#[inline]
pub fn to_rpy<T: Real>(r: &Matrix3<T>) -> [T; 3] {
    let s = (-r[(2, 0)]).max(-T::one()).min(T::one());
    let pitch = s.asin();
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    [roll, pitch, yaw]
}

/// Yaw ψ of a unit quaternion in the Z-Y-X convention.
#[inline]
pub fn yaw_of<T: Real>(q: &UnitQuaternion<T>) -> T {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let two = T::one() + T::one();
    crate::fast_math::atan2(two * (w * z + x * y), T::one() - two * (y * y + z * z))
}

/// Wraps an angle to `(-π, π]`.
#[inline]
pub fn wrap_pi<T: Real>(a: T) -> T {
    // Already wrapped (the common case in a loop): returned as is, skipping
    // `floor`, a soft-float call on baseline x86-64.
    if a > -T::pi() && a <= T::pi() {
        return a;
    }
    let two_pi = T::two_pi();
    let mut w = a - two_pi * ((a + T::pi()) / two_pi).floor();
    if w <= -T::pi() {
        w += two_pi;
    }
    w
}

/// The body z axis `R e3` of a rotation.
#[inline]
pub fn body_z<T: Real>(r: &Matrix3<T>) -> Vector3<T> {
    r.column(2).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_round_trip() {
        let (r, p, y) = (0.3f64, -0.4, 2.5);
        let m = from_rpy(r, p, y);
        let e = to_rpy(&m);
        assert!((e[0] - r).abs() < 1e-12 && (e[1] - p).abs() < 1e-12 && (e[2] - y).abs() < 1e-12);
        let q = UnitQuaternion::from_matrix(&m);
        assert!((yaw_of(&q) - y).abs() < 1e-12);
    }

    #[test]
    fn wrap_is_in_range() {
        for k in -20..20 {
            let a = 0.37 + f64::from(k) * 1.1;
            let w = wrap_pi(a);
            assert!(w > -core::f64::consts::PI && w <= core::f64::consts::PI);
            assert!(
                ((a - w) / core::f64::consts::TAU - ((a - w) / core::f64::consts::TAU).round())
                    .abs()
                    < 1e-9
            );
        }
        // Both ends of (-π, π], and angles inside returned bit for bit.
        let pi = core::f64::consts::PI;
        assert_eq!(wrap_pi(pi), pi);
        assert_eq!(wrap_pi(-pi), pi);
        assert_eq!(wrap_pi(3.0 * pi), pi);
        for a in [0.0f64, -0.0, 1e-300, -3.1, 3.0, 2.0] {
            assert_eq!(wrap_pi(a).to_bits(), a.to_bits());
        }
        assert!((wrap_pi(-3.5) - (2.0 * pi - 3.5)).abs() < 1e-15);
    }
}
