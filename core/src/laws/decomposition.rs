//! Thrust-vector decomposition (paper section IV-A, after eq. 9, following
//! its ref. [29]):
//!
//! ```text
//! λ = ‖Λ‖,   Λ̂ = R_z(ψ_d)ᵀ Λ / λ,   φ_d = -asin(Λ̂₂),   θ_d = atan2(Λ̂₁, Λ̂₃)
//! ```
//!
//! so that `R_z(ψ_d) R_y(θ_d) R_x(φ_d) e3 λ = Λ` (the paper writes
//! `tan⁻¹(Λ̂₁/Λ̂₃)`; atan2 is the same on `Λ̂₃ > 0` and defined everywhere).
//!
//! # Where the paper is silent: λ → 0 and Λ_z <= 0
//!
//! A quadrotor cannot push down, and the attitude of a zero vector is
//! undefined. The documented safe output, never NaN:
//!
//! - `λ < λ_min` (including `Λ = 0`): thrust `λ_min` along a level attitude
//!   (`φ_d = θ_d = 0`) with the commanded yaw;
//! - a tilt of Λ above `α_max` (which includes every `Λ_z <= 0`): the vector is
//!   turned, in its own vertical plane, to the tilt `α_max`, keeping its
//!   magnitude and horizontal direction; a vector pointing straight down has
//!   no such plane and gives the level `λ_min` as above;
//! - `λ > λ_max`: scaled down to `λ_max`, direction kept. A finite vector
//!   so large that its norm overflows (only a constraint layer or a future
//!   law could hand one over: eq. 9 cannot inside the input envelope of
//!   [`crate::safety`]) is scaled before its norm is taken, so it gets the
//!   same finite output instead of NaN.
//!
//! Each case sets its bit in the returned [`ActiveSet`] (and the step's
//! status to `Saturated`). Inside the limits the output is the paper's exactly.

use crate::controller::ActiveSet;
use crate::fast_math::{atan2_lanes, sin_cos};
use crate::scalar::Real;
use core::fmt;
use nalgebra::Vector3;

/// Limits of the safe output.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThrustLimits<T> {
    /// λ_min, N (> 0).
    pub min_thrust_n: T,
    /// λ_max, N (> λ_min).
    pub max_thrust_n: T,
    /// α_max, rad, in (0, π/2).
    pub max_tilt_rad: T,
}

/// Which limit is invalid, with its value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ThrustLimitsError<T> {
    /// λ_min not positive.
    MinThrust(T),
    /// λ_max not above λ_min.
    MaxThrust(T),
    /// α_max not in (0, π/2).
    MaxTilt(T),
}

impl<T: fmt::Display> fmt::Display for ThrustLimitsError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ThrustLimitsError::MinThrust(v) => write!(f, "min thrust {v} N must be positive"),
            ThrustLimitsError::MaxThrust(v) => write!(f, "max thrust {v} N must exceed min thrust"),
            ThrustLimitsError::MaxTilt(v) => write!(f, "max tilt {v} rad must be in (0, pi/2)"),
        }
    }
}

impl<T: Real> ThrustLimits<T> {
    /// Checks `0 < λ_min < λ_max` and `0 < α_max < π/2`.
    pub fn validate(&self) -> Result<(), ThrustLimitsError<T>> {
        if !(self.min_thrust_n.is_finite() && self.min_thrust_n > T::zero()) {
            return Err(ThrustLimitsError::MinThrust(self.min_thrust_n));
        }
        if !(self.max_thrust_n.is_finite() && self.max_thrust_n > self.min_thrust_n) {
            return Err(ThrustLimitsError::MaxThrust(self.max_thrust_n));
        }
        if !(self.max_tilt_rad > T::zero() && self.max_tilt_rad < T::frac_pi_2()) {
            return Err(ThrustLimitsError::MaxTilt(self.max_tilt_rad));
        }
        Ok(())
    }

    /// Whether Λ lies strictly inside every limit (the region where the
    /// decomposition is the paper's, untouched).
    pub fn strictly_inside(&self, lam: &Vector3<T>) -> bool {
        let n = lam.norm();
        n > self.min_thrust_n && n < self.max_thrust_n && lam.z > T::zero() && {
            let (st, ct) = sin_cos(self.max_tilt_rad);
            lam.xy().norm() * ct < st * lam.z
        }
    }

    /// `(sin α_max, cos α_max)`, for [`Self::limit_with_tilt`] (a controller
    /// computes it once).
    pub fn tilt_sin_cos(&self) -> (T, T) {
        sin_cos(self.max_tilt_rad)
    }

    /// The limited vector the safe output flies (module doc) and the limits hit.
    pub fn limit(&self, lam: &Vector3<T>) -> (Vector3<T>, ActiveSet) {
        self.limit_with_tilt(lam, self.tilt_sin_cos())
    }

    /// [`Self::limit`] with `(sin α_max, cos α_max)` precomputed
    /// ([`Self::tilt_sin_cos`]).
    pub fn limit_with_tilt(&self, lam: &Vector3<T>, tilt: (T, T)) -> (Vector3<T>, ActiveSet) {
        let (v, _, active) = self.limit_with_norm(lam, tilt);
        (v, active)
    }

    /// [`Self::limit_with_tilt`], and the limited vector's magnitude.
    #[inline]
    fn limit_with_norm(&self, lam: &Vector3<T>, tilt: (T, T)) -> (Vector3<T>, T, ActiveSet) {
        let mut active = ActiveSet::default();
        let mut n = lam.norm();
        let mut lam = *lam;
        if n > self.max_thrust_n && !n.is_finite() {
            // A finite vector whose norm overflowed: its direction is all
            // the limits need, since the magnitude is clamped to λ_max
            // below. Scaled so its largest entry is λ_max, the norm is
            // finite and still above λ_max.
            lam *= self.max_thrust_n / lam.amax();
            n = lam.norm();
            active.insert(ActiveSet::THRUST_MAGNITUDE);
        }
        let lam = &lam;
        let level_min = Vector3::new(T::zero(), T::zero(), self.min_thrust_n);
        if !(n >= self.min_thrust_n) {
            active.insert(ActiveSet::THRUST_MIN);
            return (level_min, self.min_thrust_n, active);
        }
        let mut v = *lam;
        let h2 = v.x * v.x + v.y * v.y;
        let (st, ct) = tilt;
        // h / v_z <= tan α_max as h cos α_max <= v_z sin α_max (cos α_max > 0),
        // squared to keep the square root h off the common path.
        if !(v.z >= T::zero() && h2 * ct * ct <= st * st * v.z * v.z) {
            active.insert(ActiveSet::THRUST_TILT);
            let h = h2.sqrt();
            if !(h > T::zero()) {
                // Straight down: no horizontal direction to tilt towards.
                // The only safe output is the level minimum thrust.
                active.insert(ActiveSet::THRUST_MIN);
                return (level_min, self.min_thrust_n, active);
            }
            let k = st * n / h;
            v = Vector3::new(v.x * k, v.y * k, ct * n);
        }
        if n > self.max_thrust_n {
            active.insert(ActiveSet::THRUST_MAGNITUDE);
            v *= self.max_thrust_n / n;
            return (v, self.max_thrust_n, active);
        }
        (v, n, active)
    }
}

/// The attitude setpoint and thrust the inner loop receives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decomposed<T: Real> {
    /// λ, N.
    pub thrust_n: T,
    /// (φ_d, θ_d, ψ_d), rad.
    pub attitude_rpy: [T; 3],
    /// The thrust vector actually decomposed (limited), world, N.
    pub thrust_vector_world: Vector3<T>,
    /// Limits hit (empty inside them).
    pub active: ActiveSet,
}

/// Decomposes `Λ` for yaw `ψ_d`; `None` only for non-finite input.
#[inline]
pub fn decompose<T: Real>(
    lam: &Vector3<T>,
    yaw: T,
    limits: &ThrustLimits<T>,
) -> Option<Decomposed<T>> {
    decompose_with_tilt(lam, yaw, limits, limits.tilt_sin_cos())
}

/// [`decompose`] with the tilt limit's `(sin, cos)` precomputed
/// ([`ThrustLimits::tilt_sin_cos`]).
#[inline(always)]
pub fn decompose_with_tilt<T: Real>(
    lam: &Vector3<T>,
    yaw: T,
    limits: &ThrustLimits<T>,
    tilt: (T, T),
) -> Option<Decomposed<T>> {
    if !(lam.iter().all(|v| v.is_finite()) && yaw.is_finite()) {
        return None;
    }
    let (v, thrust, active) = limits.limit_with_norm(lam, tilt);
    let (s, c) = sin_cos(yaw);
    // λ Λ̂ = R_z(ψ)ᵀ Λ: atan2 is scale-free, so the angles need no division
    // by λ; φ_d = -asin(Λ̂₂) as -atan2(Λ̂₂, √(Λ̂₁² + Λ̂₃²)) (the same on a unit
    // vector, better conditioned near ±π/2), in one pair of atan2 lanes with
    // θ_d.
    let hx = c * v.x + s * v.y;
    let hy = -s * v.x + c * v.y;
    let hz = v.z;
    let [roll, pitch] = atan2_lanes([hy, hx], [(hx * hx + hz * hz).sqrt(), hz]);
    let roll = -roll;
    Some(Decomposed {
        thrust_n: thrust,
        attitude_rpy: [roll, pitch, yaw],
        thrust_vector_world: v,
        active,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::from_rpy;

    fn limits() -> ThrustLimits<f64> {
        ThrustLimits {
            min_thrust_n: 2.0,
            max_thrust_n: 80.0,
            max_tilt_rad: 0.7,
        }
    }

    #[test]
    fn inverts_inside_the_limits() {
        let lam = Vector3::new(3.0, -4.0, 33.0);
        let d = decompose(&lam, 0.8, &limits()).unwrap();
        assert!(d.active.is_empty());
        let [r, p, y] = d.attitude_rpy;
        let back = from_rpy(r, p, y) * Vector3::z() * d.thrust_n;
        assert!((back - lam).norm() < 1e-12);
    }

    #[test]
    fn zero_vector_gives_min_thrust_level() {
        let d = decompose(&Vector3::zeros(), 0.3, &limits()).unwrap();
        assert_eq!(d.thrust_n, 2.0);
        assert_eq!(d.attitude_rpy, [0.0, 0.0, 0.3]);
        assert!(d.active.contains(ActiveSet::THRUST_MIN));
    }

    #[test]
    fn downward_vector_is_tilt_limited_not_nan() {
        let d = decompose(&Vector3::new(10.0, 0.0, -5.0), 0.0, &limits()).unwrap();
        assert!(d.active.contains(ActiveSet::THRUST_TILT));
        assert!(
            (d.attitude_rpy[1] - 0.7).abs() < 1e-12,
            "{:?}",
            d.attitude_rpy
        );
        assert!((d.thrust_n - 125f64.sqrt()).abs() < 1e-12);
        assert!(d.attitude_rpy.iter().all(|a| a.is_finite()));
    }

    #[test]
    fn straight_down_gives_level_min_thrust() {
        for z in [-5.0, -300.0] {
            let d = decompose(&Vector3::new(0.0, 0.0, z), 0.2, &limits()).unwrap();
            assert_eq!(d.thrust_n, 2.0);
            assert_eq!(d.attitude_rpy, [0.0, 0.0, 0.2]);
            assert!(d.active.contains(ActiveSet::THRUST_TILT));
        }
    }

    #[test]
    fn a_vector_whose_norm_overflows_gets_the_finite_safe_output() {
        // The issue's frame: eq. 9 on a setpoint velocity of -1e300 gives a
        // finite Λ whose squared norm overflows.
        for lam in [
            Vector3::new(0.0, 2.5e301, 0.28),
            Vector3::new(-1.0e300, 1.0e300, 1.0e300),
            Vector3::new(f64::MAX, 0.0, f64::MAX),
        ] {
            assert!(lam.norm().is_infinite());
            let d = decompose(&lam, 0.3, &limits()).unwrap();
            assert_eq!(d.thrust_n, 80.0, "{lam:?}");
            assert!(d.attitude_rpy.iter().all(|a| a.is_finite()), "{d:?}");
            assert!((d.thrust_vector_world.norm() - 80.0).abs() < 1e-9);
            let v = d.thrust_vector_world;
            let tilt = v.xy().norm().atan2(v.z);
            assert!(tilt <= 0.7 + 1e-12, "{tilt}");
            assert!(d.active.contains(ActiveSet::THRUST_MAGNITUDE));
        }
        // The direction is kept: a huge vector inside the tilt cone keeps
        // its tilt, the same as a moderate one along it.
        let big = decompose(&Vector3::new(1e300, 0.0, 4e300), 0.0, &limits()).unwrap();
        let small = decompose(&Vector3::new(100.0, 0.0, 400.0), 0.0, &limits()).unwrap();
        assert!((big.thrust_vector_world - small.thrust_vector_world).norm() < 1e-9);
    }

    #[test]
    fn magnitude_is_capped() {
        let d = decompose(&Vector3::new(0.0, 0.0, 200.0), 0.0, &limits()).unwrap();
        assert_eq!(d.thrust_n, 80.0);
        assert!(d.active.contains(ActiveSet::THRUST_MAGNITUDE));
    }

    #[test]
    fn non_finite_is_none() {
        assert!(decompose(&Vector3::new(f64::NAN, 0.0, 1.0), 0.0, &limits()).is_none());
    }

    #[test]
    fn limits_validate_with_values() {
        let mut l = limits();
        l.max_tilt_rad = 2.0;
        assert_eq!(l.validate(), Err(ThrustLimitsError::MaxTilt(2.0)));
    }
}
