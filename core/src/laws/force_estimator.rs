//! External force estimate from the accelerometer (paper section IV-A-2) and
//! the contact torque of eq. 8.
//!
//! Eq. 5 rearranged with the accelerometer's specific force `B a_B`:
//!
//! ```text
//! f_e = m R a_B - Λ,          Λ = λ R e3
//! f̃_i = α f_i + (1 - α) f̃_{i-1}          (low-pass, 0 <= α <= 1)
//! τ̃_e = R d × f̃_e                        (eq. 8)
//! ```
//!
//! The paper says `Λ` is "calculated using eq. (9)". The thrust acting while
//! the accelerometer sample was taken is the one commanded at the *previous*
//! step, along the *present* body axis, so this estimator uses
//! `Λ = λ_{i-1} R_i e3` (the current step's eq. 9 depends on the estimate
//! itself and would form an algebraic loop). `α` is per step: the estimate's
//! response to a force step is `1 - (1 - α)^n` after `n` steps.

use crate::scalar::Real;
use nalgebra::{Matrix3, Vector3};

/// Eq. 5 inverted and low-pass filtered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForceEstimator<T: Real> {
    alpha: T,
    mass: T,
    filtered_world: Vector3<T>,
}

impl<T: Real> ForceEstimator<T> {
    /// With smoothing factor `α` (checked by the caller's config to lie in
    /// [0, 1]) for a base of `mass` kg. Starts at zero.
    pub fn new(alpha: T, mass: T) -> Self {
        Self {
            alpha,
            mass,
            filtered_world: Vector3::zeros(),
        }
    }

    /// The filtered estimate f̃_e, world, N.
    pub fn estimate_world(&self) -> Vector3<T> {
        self.filtered_world
    }

    /// Back to zero.
    pub fn reset(&mut self) {
        self.filtered_world = Vector3::zeros();
    }

    /// The raw `f_e = m R a_B - λ R e3`, world, N.
    #[inline]
    pub fn raw(
        &self,
        rotation: &Matrix3<T>,
        specific_force_body: &Vector3<T>,
        thrust_n: T,
    ) -> Vector3<T> {
        rotation * (specific_force_body * self.mass - Vector3::z() * thrust_n)
    }

    /// The filtered estimate one update would give, without updating.
    #[inline]
    pub fn advance(
        &self,
        rotation: &Matrix3<T>,
        specific_force_body: &Vector3<T>,
        thrust_n: T,
    ) -> Vector3<T> {
        self.filter(&self.raw(rotation, specific_force_body, thrust_n))
    }

    /// The filtered estimate one update with the raw sample `raw_world`
    /// ([`raw`](ForceEstimator::raw)) would give, without updating.
    #[inline]
    pub fn filter(&self, raw_world: &Vector3<T>) -> Vector3<T> {
        raw_world * self.alpha + self.filtered_world * (T::one() - self.alpha)
    }

    /// Takes an [`advance`](ForceEstimator::advance)'s estimate.
    #[inline]
    pub fn commit(&mut self, filtered_world: &Vector3<T>) {
        self.filtered_world = *filtered_world;
    }

    /// One filter update; returns f̃_e.
    #[inline]
    pub fn update(
        &mut self,
        rotation: &Matrix3<T>,
        specific_force_body: &Vector3<T>,
        thrust_n: T,
    ) -> Vector3<T> {
        let f = self.raw(rotation, specific_force_body, thrust_n);
        self.filtered_world = f * self.alpha + self.filtered_world * (T::one() - self.alpha);
        self.filtered_world
    }
}

/// Eq. 8: `τ_e = R d × f_e`, with `d` the contact point relative to the CoM
/// in the body frame; world frame, N·m.
#[inline]
pub fn contact_torque<T: Real>(
    rotation: &Matrix3<T>,
    lever_body: &Vector3<T>,
    force_world: &Vector3<T>,
) -> Vector3<T> {
    (rotation * lever_body).cross(force_world)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::from_rpy;

    /// Synthetic accelerometer from eq. 5: a_B = Rᵀ (λ R e3 + f_e)/m.
    fn accel(r: &Matrix3<f64>, thrust: f64, f_ext: &Vector3<f64>, m: f64) -> Vector3<f64> {
        r.transpose() * (r * Vector3::z() * thrust + f_ext) / m
    }

    #[test]
    fn recovers_the_true_force_from_eq5() {
        let m = 3.53;
        let r = from_rpy(0.1, -0.05, 1.2);
        let f = Vector3::new(1.5, -4.0, 0.7);
        let mut est = ForceEstimator::new(1.0, m);
        let out = est.update(&r, &accel(&r, 36.0, &f, m), 36.0);
        assert!((out - f).norm() < 1e-12);
    }

    #[test]
    fn lags_as_alpha_says() {
        let m = 3.53;
        let r = Matrix3::identity();
        let f = Vector3::new(0.0, 5.0, 0.0);
        let alpha = 0.1;
        let mut est = ForceEstimator::new(alpha, m);
        let a = accel(&r, m * 9.81, &f, m);
        for n in 1..=30 {
            let out = est.update(&r, &a, m * 9.81);
            let expect = 5.0 * (1.0 - (1.0f64 - alpha).powi(n));
            assert!(
                (out.y - expect).abs() < 1e-12,
                "step {n}: {} vs {expect}",
                out.y
            );
        }
    }

    #[test]
    fn contact_torque_is_lever_cross_force() {
        let t = contact_torque(
            &Matrix3::identity(),
            &Vector3::new(0.3, 0.0, 0.0),
            &Vector3::new(0.0, 2.0, 0.0),
        );
        assert!((t - Vector3::new(0.0, 0.0, 0.6)).norm() < 1e-15);
    }
}
