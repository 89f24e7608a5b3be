//! The virtual mass-spring-damper shared by every admittance and shaping law
//! of the paper (eqs. 10, 11, 12):
//!
//! ```text
//! m ë + b ė + k e = u
//! ```
//!
//! # Discretisation
//!
//! Exact zero-order hold: with the state `s = (e, ė)`, `A = [[0, 1], [-k/m, -b/m]]`
//! and the input held constant over the step,
//!
//! ```text
//! s_{k+1} = Φ s_k + Γ u_k,   Φ = exp(A dt),   Γ = ∫₀^dt exp(A σ) dσ · (0, 1/m)
//! ```
//!
//! `Φ` has the closed form of a 2×2 exponential,
//! `exp(M) = e^μ [C(s) I + S(s) (M - μ I)]` with `μ = tr(M)/2`,
//! `s² = μ² - det M`, `C = cosh s`, `S = sinh(s)/s` (or `cos`, `sin(w)/w` with
//! `w² = -s²` when underdamped, and their series near `s = 0`); the products
//! `e^μ cosh s` are formed as `(e^{μ+s} + e^{μ-s})/2` so that large steps do
//! not overflow. Because `A` is invertible (`k > 0`),
//! `Γ = A⁻¹ (Φ - I) (0, 1/m)`, i.e. `Γ₀ = (1 - Φ₁₁ - (b/m) Φ₀₁)/k`,
//! `Γ₁ = Φ₀₁/m`.
//!
//! The scheme is exact for piecewise-constant input, so it is stable for every
//! positive `dt` and its energy `½ m ė² + ½ k e²` never increases when `u = 0`
//! (it samples the continuous trajectory). `Φ`, `Γ` are cached for the last
//! `dt`: a loop at a fixed rate computes them once.

use crate::scalar::{lit, Real};
use core::fmt;

/// Parameters `(m, b, k)` of one second-order virtual system.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SecondOrderParams<T> {
    /// Virtual mass `m` (> 0).
    pub mass: T,
    /// Virtual damping `b` (> 0).
    pub damping: T,
    /// Virtual stiffness `k` (> 0).
    pub stiffness: T,
}

/// Which parameter of a second-order system is invalid, and its value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SecondOrderError<T> {
    /// Mass not positive and finite.
    Mass(T),
    /// Damping not positive and finite.
    Damping(T),
    /// Stiffness not positive and finite.
    Stiffness(T),
}

impl<T: fmt::Display> fmt::Display for SecondOrderError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SecondOrderError::Mass(v) => write!(f, "virtual mass {v} must be positive and finite"),
            SecondOrderError::Damping(v) => {
                write!(f, "virtual damping {v} must be positive and finite")
            }
            SecondOrderError::Stiffness(v) => {
                write!(f, "virtual stiffness {v} must be positive and finite")
            }
        }
    }
}

impl<T: Real> SecondOrderParams<T> {
    /// `(m, b, k)`.
    pub fn new(mass: T, damping: T, stiffness: T) -> Self {
        Self {
            mass,
            damping,
            stiffness,
        }
    }

    /// Positive-definite (and finite) mass, damping and stiffness.
    pub fn validate(&self) -> Result<(), SecondOrderError<T>> {
        let ok = |v: T| v.is_finite() && v > T::zero();
        if !ok(self.mass) {
            return Err(SecondOrderError::Mass(self.mass));
        }
        if !ok(self.damping) {
            return Err(SecondOrderError::Damping(self.damping));
        }
        if !ok(self.stiffness) {
            return Err(SecondOrderError::Stiffness(self.stiffness));
        }
        Ok(())
    }

    /// Natural frequency `sqrt(k/m)`, rad/s.
    pub fn natural_frequency(&self) -> T {
        (self.stiffness / self.mass).sqrt()
    }

    /// Damping ratio `b / (2 sqrt(k m))`.
    pub fn damping_ratio(&self) -> T {
        self.damping / (lit::<T>(2.0) * (self.stiffness * self.mass).sqrt())
    }

    /// Exact ZOH transition `(Φ, Γ)` for a step of `dt` seconds.
    pub fn discretise(&self, dt: T) -> Discretisation<T> {
        let (m, b, k) = (self.mass, self.damping, self.stiffness);
        let half = lit::<T>(0.5);
        let mu = -b * dt / (m + m);
        let det = k / m * dt * dt;
        let s2 = mu * mu - det;
        let small = lit::<T>(1e-6);
        // e^μ·C and e^μ·S, formed without overflow.
        let (ec, es) = if s2.abs() < small {
            let e = mu.exp();
            (
                e * (T::one() + s2 * half + s2 * s2 / lit(24.0)),
                e * (T::one() + s2 / lit(6.0) + s2 * s2 / lit(120.0)),
            )
        } else if s2 > T::zero() {
            let s = s2.sqrt();
            let (ep, em) = ((mu + s).exp(), (mu - s).exp());
            ((ep + em) * half, (ep - em) * half / s)
        } else {
            let w = (-s2).sqrt();
            let e = mu.exp();
            let (sw, cw) = w.sin_cos();
            (e * cw, e * sw / w)
        };
        let phi = [[ec - mu * es, es * dt], [-es * k / m * dt, ec + mu * es]];
        let gamma = [
            (T::one() - phi[1][1] - b / m * phi[0][1]) / k,
            phi[0][1] / m,
        ];
        Discretisation { dt, phi, gamma }
    }
}

/// Cached exact transition of a [`SecondOrder`] for one `dt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discretisation<T> {
    /// The step it was computed for, s.
    pub dt: T,
    /// State transition Φ = exp(A dt), row-major.
    pub phi: [[T; 2]; 2],
    /// Input map Γ.
    pub gamma: [T; 2],
}

/// Output of one step: the deviation, its rate and its acceleration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondOrderOutput<T> {
    /// `e`.
    pub value: T,
    /// `ė`.
    pub rate: T,
    /// `ë = (u - b ė - k e)/m` at the end of the step.
    pub acceleration: T,
}

/// One virtual mass-spring-damper, discretised exactly (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondOrder<T> {
    params: SecondOrderParams<T>,
    /// `1 / m`, so a step multiplies instead of dividing.
    inv_mass: T,
    value: T,
    rate: T,
    cache: Discretisation<T>,
}

impl<T: Real> SecondOrder<T> {
    /// A filter at rest with validated parameters, cached for `nominal_dt`.
    pub fn new(params: SecondOrderParams<T>, nominal_dt: T) -> Result<Self, SecondOrderError<T>> {
        params.validate()?;
        Ok(Self {
            params,
            inv_mass: T::one() / params.mass,
            value: T::zero(),
            rate: T::zero(),
            cache: params.discretise(nominal_dt),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SecondOrderParams<T> {
        &self.params
    }

    /// The present deviation `e`.
    pub fn value(&self) -> T {
        self.value
    }

    /// The present rate `ė`.
    pub fn rate(&self) -> T {
        self.rate
    }

    /// Virtual energy `½ m ė² + ½ k e²`.
    pub fn energy(&self) -> T {
        let half = lit::<T>(0.5);
        half * self.params.mass * self.rate * self.rate
            + half * self.params.stiffness * self.value * self.value
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.value = T::zero();
        self.rate = T::zero();
    }

    /// The output one step of `dt > 0` (the caller checks it) with the input
    /// `u` held would give, without advancing: a controller evaluates its
    /// step on this and [`SecondOrder::commit`]s it once nothing failed.
    #[inline]
    pub fn advance(&self, u: T, dt: T) -> SecondOrderOutput<T> {
        let fresh;
        let d = if self.cache.dt == dt {
            &self.cache
        } else {
            fresh = self.params.discretise(dt);
            &fresh
        };
        let (phi, gamma) = (&d.phi, &d.gamma);
        let value = phi[0][0] * self.value + phi[0][1] * self.rate + gamma[0] * u;
        let rate = phi[1][0] * self.value + phi[1][1] * self.rate + gamma[1] * u;
        let p = &self.params;
        SecondOrderOutput {
            value,
            rate,
            acceleration: (u - p.damping * rate - p.stiffness * value) * self.inv_mass,
        }
    }

    /// Takes the state an [`advance`](SecondOrder::advance) over `dt` gave,
    /// caching the transition for `dt`.
    #[inline]
    pub fn commit(&mut self, out: &SecondOrderOutput<T>, dt: T) {
        if self.cache.dt != dt {
            self.cache = self.params.discretise(dt);
        }
        self.value = out.value;
        self.rate = out.rate;
    }

    /// Advances by `dt > 0` (the caller checks it) with the input `u` held.
    #[inline]
    pub fn step(&mut self, u: T, dt: T) -> SecondOrderOutput<T> {
        let out = self.advance(u, dt);
        self.commit(&out, dt);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed-form unit-step response of m ë + b ė + k e = u from rest.
    fn step_response(p: &SecondOrderParams<f64>, u: f64, t: f64) -> f64 {
        let (m, b, k) = (p.mass, p.damping, p.stiffness);
        let wn = (k / m).sqrt();
        let zeta = b / (2.0 * (k * m).sqrt());
        let e_inf = u / k;
        if zeta < 1.0 {
            let wd = wn * (1.0 - zeta * zeta).sqrt();
            e_inf
                * (1.0
                    - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin()))
        } else if zeta == 1.0 {
            e_inf * (1.0 - (-wn * t).exp() * (1.0 + wn * t))
        } else {
            let r = wn * (zeta * zeta - 1.0).sqrt();
            let (r1, r2) = (-zeta * wn + r, -zeta * wn - r);
            e_inf * (1.0 + (r2 * (r1 * t).exp() - r1 * (r2 * t).exp()) / (r1 - r2))
        }
    }

    fn check_against_closed_form(p: SecondOrderParams<f64>, dt: f64, tol: f64) {
        let mut f = SecondOrder::new(p, dt).unwrap();
        let u = 3.0;
        let mut worst: f64 = 0.0;
        for i in 1..=5000 {
            let out = f.step(u, dt);
            let t = f64::from(i) * dt;
            worst = worst.max((out.value - step_response(&p, u, t)).abs());
        }
        assert!(worst < tol, "worst deviation {worst} for {p:?} at dt {dt}");
    }

    #[test]
    fn matches_closed_form_underdamped_paper_gains() {
        // Paper fig. 6: M_v = 1, B_v = 10, K_v = 25 is critically damped; K_v = 5 overdamped.
        check_against_closed_form(SecondOrderParams::new(1.0, 2.0, 25.0), 1e-3, 1e-9);
    }

    #[test]
    fn matches_closed_form_critical_and_overdamped() {
        check_against_closed_form(SecondOrderParams::new(1.0, 10.0, 25.0), 1e-3, 1e-9);
        check_against_closed_form(SecondOrderParams::new(1.0, 10.0, 5.0), 1e-3, 1e-9);
        check_against_closed_form(SecondOrderParams::new(0.2, 30.0, 50.0), 1e-3, 1e-9);
    }

    #[test]
    fn exact_for_large_steps_too() {
        // Not forward Euler: a 0.5 s step of a stiff system stays on the trajectory.
        check_against_closed_form(SecondOrderParams::new(1.0, 10.0, 25.0), 0.5, 1e-9);
        check_against_closed_form(SecondOrderParams::new(1.0, 1.0, 400.0), 0.25, 1e-9);
        // Overdamped, slow pole at -k/b ≈ -1/s: one 50 s step lands at rest.
        let mut f = SecondOrder::new(SecondOrderParams::new(1e-3f64, 1e3, 1e3), 50.0).unwrap();
        let out = f.step(1.0, 50.0);
        assert!((out.value - 1e-3).abs() < 1e-9 && out.rate.abs() < 1e-6);
    }

    #[test]
    fn steady_state_is_input_over_stiffness() {
        let mut f = SecondOrder::new(SecondOrderParams::new(1.0f64, 10.0, 5.0), 0.01).unwrap();
        let mut out = f.step(7.0, 0.01);
        for _ in 0..5000 {
            out = f.step(7.0, 0.01);
        }
        assert!((out.value - 7.0 / 5.0).abs() < 1e-9);
        assert!(out.acceleration.abs() < 1e-9);
    }

    #[test]
    fn unforced_energy_never_increases() {
        for &(m, b, k) in &[(1.0, 10.0, 25.0), (1.0, 0.1, 25.0), (2.0, 50.0, 1.0)] {
            let mut f = SecondOrder::new(SecondOrderParams::<f64>::new(m, b, k), 1e-3).unwrap();
            f.step(100.0, 0.3);
            let mut e = f.energy();
            assert!(e > 0.0);
            for i in 0..3000 {
                let dt = [1e-3, 0.02, 0.7][i % 3];
                f.step(0.0, dt);
                let e2 = f.energy();
                assert!(e2 <= e * (1.0 + 1e-12), "energy rose from {e} to {e2}");
                e = e2;
            }
        }
    }

    #[test]
    fn refuses_non_positive_parameters_with_value() {
        assert_eq!(
            SecondOrderParams::new(0.0f64, 1.0, 1.0).validate(),
            Err(SecondOrderError::Mass(0.0))
        );
        assert_eq!(
            SecondOrderParams::new(1.0f64, -2.0, 1.0).validate(),
            Err(SecondOrderError::Damping(-2.0))
        );
        assert!(matches!(
            SecondOrderParams::new(1.0, 1.0, f64::NAN).validate(),
            Err(SecondOrderError::Stiffness(v)) if v.is_nan()
        ));
    }

    #[test]
    fn works_in_f32() {
        let mut f = SecondOrder::new(SecondOrderParams::new(1.0f32, 10.0, 25.0), 0.01).unwrap();
        let mut out = f.step(5.0, 0.01);
        for _ in 0..2000 {
            out = f.step(5.0, 0.01);
        }
        assert!((out.value - 0.2).abs() < 1e-5);
    }
}
