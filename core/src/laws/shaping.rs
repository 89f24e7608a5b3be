//! State shaping (paper eqs. 11 and 12): the reference of one state component
//! is the output of a virtual mass-spring-damper driven by the *measured*
//! component,
//!
//! ```text
//! M_ψ ψ̈_r + B_ψ ψ̇_r + K_ψ ψ_r = ψ            (eq. 12)
//! ```
//!
//! so the reference follows the state (the base "gives way" in yaw when a
//! contact turns it).
//!
//! # What the paper leaves open
//!
//! - The desired yaw does not appear in eq. 12. We write the law in deviation
//!   form around it, `e_r = ψ_r - ψ_d`, `M ë_r + B ė_r + K e_r = wrap(ψ - ψ_d)`,
//!   which is eq. 12 exactly when `ψ_d = 0` (the paper's experiments), and lets
//!   the reference return to `ψ_d` when the shaping is disengaged (fig. 10).
//! - Stability: with a tight inner attitude loop `ψ ≈ ψ_r`, so the closed loop
//!   behaves as `M ë + B ė + (K - 1) e = 0`: it needs `K_ψ > 1`. `K_ψ = 1`
//!   makes the yaw neutrally stable (any contact torque turns the base until
//!   it vanishes), `K_ψ < 1` diverges. [`StateShaping::new`] refuses
//!   `K_ψ <= 1` with the value. At steady state the inner loop's yaw
//!   stiffness `k_att` sees an effective stiffness `k_att (1 - 1/K_ψ)`: a lower
//!   `K_ψ` turns the base further towards an angled wall (fig. 10's ≈6° of 15°).

use super::second_order::{SecondOrder, SecondOrderError, SecondOrderOutput, SecondOrderParams};
use crate::rotation::wrap_pi;
use crate::scalar::Real;
use core::fmt;

/// Why a shaping law was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ShapingError<T> {
    /// A parameter is not positive definite.
    Params(SecondOrderError<T>),
    /// `K_ψ <= 1` makes the shaped loop unstable (module doc).
    UnstableStiffness(T),
}

impl<T: fmt::Display> fmt::Display for ShapingError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ShapingError::Params(e) => write!(f, "{e}"),
            ShapingError::UnstableStiffness(k) => write!(
                f,
                "shaping stiffness {k} <= 1 makes the shaped loop unstable (needs K > 1)"
            ),
        }
    }
}

/// Eq. 11 on one angle (eq. 12 for yaw), in deviation form (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateShaping<T> {
    filter: SecondOrder<T>,
}

impl<T: Real> StateShaping<T> {
    /// At rest; refuses non-positive parameters and `K <= 1`.
    pub fn new(params: SecondOrderParams<T>, nominal_dt: T) -> Result<Self, ShapingError<T>> {
        params.validate().map_err(ShapingError::Params)?;
        if params.stiffness <= T::one() {
            return Err(ShapingError::UnstableStiffness(params.stiffness));
        }
        Ok(Self {
            filter: SecondOrder::new(params, nominal_dt).map_err(ShapingError::Params)?,
        })
    }

    /// The present `ψ_r - ψ_d`.
    pub fn deviation(&self) -> T {
        self.filter.value()
    }

    /// Back to rest (`ψ_r = ψ_d`).
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// The filter output of one step, without advancing; the reference is
    /// `desired + value`.
    #[inline]
    pub fn advance(&self, measured: T, desired: T, dt: T) -> SecondOrderOutput<T> {
        self.filter.advance(wrap_pi(measured - desired), dt)
    }

    /// Takes an [`advance`](StateShaping::advance)'s output.
    #[inline]
    pub fn commit(&mut self, out: &SecondOrderOutput<T>, dt: T) {
        self.filter.commit(out, dt);
    }

    /// Advances by `dt` with the measured angle and returns `(ψ_r, ψ̇_r)`.
    #[inline]
    pub fn step(&mut self, measured: T, desired: T, dt: T) -> (T, T) {
        let o = self.filter.step(wrap_pi(measured - desired), dt);
        (desired + o.value, o.rate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_follows_a_held_yaw_scaled_by_stiffness() {
        let mut s = StateShaping::new(SecondOrderParams::new(1.0f64, 6.0, 2.0), 0.01).unwrap();
        let mut r = (0.0, 0.0);
        for _ in 0..10_000 {
            r = s.step(0.3, 0.0, 0.01);
        }
        assert!((r.0 - 0.3 / 2.0).abs() < 1e-9);
    }

    #[test]
    fn closed_with_a_perfect_attitude_loop_it_settles_back() {
        // ψ = ψ_r + disturbance offset d: K > 1 converges to d/(K-1).
        let mut s = StateShaping::new(SecondOrderParams::new(1.0f64, 6.0, 1.5), 0.01).unwrap();
        let d = 0.05;
        let mut psi_r = 0.0;
        for _ in 0..20_000 {
            psi_r = s.step(psi_r + d, 0.0, 0.01).0;
        }
        assert!((psi_r - d / 0.5).abs() < 1e-6, "{psi_r}");
    }

    #[test]
    fn refuses_stiffness_at_or_below_one() {
        assert_eq!(
            StateShaping::new(SecondOrderParams::new(1.0f64, 6.0, 1.0), 0.01).err(),
            Some(ShapingError::UnstableStiffness(1.0))
        );
    }

    #[test]
    fn wraps_the_error() {
        let mut s = StateShaping::new(SecondOrderParams::new(1.0f64, 6.0, 2.0), 0.01).unwrap();
        // Measured yaw just across the ±π seam from the desired one: small deviation.
        let (r, _) = s.step(-3.1, 3.1, 0.5);
        let dev = r - 3.1;
        assert!(dev > 0.0 && dev < 0.1, "{dev}");
    }
}
