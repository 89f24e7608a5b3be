//! The thrust curve: a controller's collective thrust λ (N) to PX4's
//! normalised collective thrust `u ∈ [0, 1]` of SET_ATTITUDE_TARGET, and
//! back (the emulated vehicle inverts the same curve).
//!
//! The model has the form of PX4's THR_MDL_FAC: the force is a linear plus
//! quadratic fit in the normalised command,
//!
//! ```text
//! s(u) = a u + b u²,      F(u) = F_h · s(u) / s(u_h)
//! ```
//!
//! with `u_h` the normalised thrust that holds the vehicle (MPC_THR_HOVER)
//! and `F_h` the weight it holds, `m g`; only the ratio `a : b` matters.
//! When PX4's own THR_MDL_FAC is calibrated, PX4 already linearises its
//! collective (force ∝ command), and the curve here is linear (`b = 0`);
//! when it is 0, the fit here carries the rotors' `a u + b u²`. A curve whose force
//! does not rise over all of `[0, 1]` cannot be inverted and is a
//! configuration error.

use serde::{Deserialize, Serialize};

/// What to do with a thrust outside the curve's range `[F(0), F(1)]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThrustLimit {
    /// Refuse it with [`ThrustError::OutOfRange`].
    Reject,
    /// Clamp it to the range and report that it was clamped.
    #[default]
    Clamp,
}

/// A configured thrust curve (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrustCurve {
    /// Normalised thrust at hover, `u_h` in (0, 1) (PX4: MPC_THR_HOVER).
    pub hover_thrust: f64,
    /// Force at `u_h`, N: the vehicle's weight `m g`.
    pub hover_force_n: f64,
    /// Linear coefficient `a` of the fit (PX4: 1 − THR_MDL_FAC).
    pub linear: f64,
    /// Quadratic coefficient `b` of the fit (PX4: THR_MDL_FAC).
    pub quadratic: f64,
    /// What a thrust outside the range gets.
    #[serde(default)]
    pub limit: ThrustLimit,
}

/// A curve that cannot be used, or a thrust it refuses; each carries the
/// offending value.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ThrustError {
    /// `hover_thrust` is not in (0, 1).
    #[error("hover_thrust {0} is not in (0, 1)")]
    HoverThrust(f64),
    /// `hover_force_n` is not finite and positive.
    #[error("hover_force_n {0} N is not finite and positive")]
    HoverForce(f64),
    /// A fit coefficient is not finite.
    #[error("thrust-curve coefficient {name} = {value} is not finite")]
    NonFinite {
        /// `linear` or `quadratic`.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The force does not rise over all of `[0, 1]`: `s'(u) = a + 2 b u`
    /// is not positive at `u`.
    #[error("thrust curve is not monotonic over [0, 1]: slope {slope} at u = {at}")]
    NotMonotonic {
        /// Where the slope fails.
        at: f64,
        /// `s'(at)`.
        slope: f64,
    },
    /// A thrust outside `[0, max_n]` with [`ThrustLimit::Reject`].
    #[error("thrust {thrust_n} N is outside the curve's range [0, {max_n}] N")]
    OutOfRange {
        /// The thrust asked for, N.
        thrust_n: f64,
        /// `F(1)`, N.
        max_n: f64,
    },
    /// A normalised thrust outside `[0, 1]` or not finite.
    #[error("normalised thrust {0} is not in [0, 1]")]
    Normalised(f64),
    /// A thrust that is not finite.
    #[error("thrust {0} N is not finite")]
    NonFiniteThrust(f64),
}

/// A thrust mapped to the normalised command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalised {
    /// `u ∈ [0, 1]`.
    pub value: f64,
    /// Whether the thrust was outside the range and clamped
    /// ([`ThrustLimit::Clamp`]).
    pub clamped: bool,
}

impl Default for ThrustCurve {
    /// The paper's vehicle (3.53 kg, so `F_h` = 34.63 N at g = 9.81 m/s²)
    /// with PX4's defaults MPC_THR_HOVER = 0.5 and THR_MDL_FAC = 0 (a
    /// linear curve): an assumption until the vehicle is calibrated (README,
    /// "Thrust-curve calibration").
    fn default() -> Self {
        Self {
            hover_thrust: 0.5,
            hover_force_n: 3.53 * 9.81,
            linear: 1.0,
            quadratic: 0.0,
            limit: ThrustLimit::Clamp,
        }
    }
}

impl ThrustCurve {
    /// Checks the curve: finite figures, `u_h ∈ (0, 1)`, `F_h > 0`, and a
    /// force that rises over all of `[0, 1]` (`s' > 0` on `(0, 1]`,
    /// `s'(0) ≥ 0`; `s'` is affine, so its ends decide).
    pub fn validate(&self) -> Result<(), ThrustError> {
        if !(self.hover_thrust > 0.0 && self.hover_thrust < 1.0) {
            return Err(ThrustError::HoverThrust(self.hover_thrust));
        }
        if !(self.hover_force_n.is_finite() && self.hover_force_n > 0.0) {
            return Err(ThrustError::HoverForce(self.hover_force_n));
        }
        for (name, value) in [("linear", self.linear), ("quadratic", self.quadratic)] {
            if !value.is_finite() {
                return Err(ThrustError::NonFinite { name, value });
            }
        }
        let slope = |u: f64| self.linear + 2.0 * self.quadratic * u;
        if !(slope(0.0) >= 0.0) {
            return Err(ThrustError::NotMonotonic {
                at: 0.0,
                slope: slope(0.0),
            });
        }
        if !(slope(1.0) > 0.0) {
            return Err(ThrustError::NotMonotonic {
                at: 1.0,
                slope: slope(1.0),
            });
        }
        Ok(())
    }

    /// `s(u) = a u + b u²`.
    fn shape(&self, u: f64) -> f64 {
        self.linear * u + self.quadratic * u * u
    }

    /// N per unit of `s`: `F_h / s(u_h)`.
    fn scale(&self) -> f64 {
        self.hover_force_n / self.shape(self.hover_thrust)
    }

    /// `F(1)`, the largest thrust the curve reaches, N.
    pub fn max_thrust_n(&self) -> f64 {
        self.scale() * self.shape(1.0)
    }

    /// `F(u)`, N, for `u ∈ [0, 1]` (the vehicle side).
    pub fn force_n(&self, u: f64) -> Result<f64, ThrustError> {
        if !(0.0..=1.0).contains(&u) {
            return Err(ThrustError::Normalised(u));
        }
        Ok(self.scale() * self.shape(u))
    }

    /// `u = F⁻¹(thrust_n)`: the root of `b u² + a u − s = 0` in `[0, 1]`,
    /// as `2 s / (a + √(a² + 4 b s))`, which is exact for `b = 0` and has
    /// no cancellation for `b < 0`. A thrust outside `[0, F(1)]` is refused
    /// or clamped as [`ThrustCurve::limit`] says.
    pub fn normalise(&self, thrust_n: f64) -> Result<Normalised, ThrustError> {
        if !thrust_n.is_finite() {
            return Err(ThrustError::NonFiniteThrust(thrust_n));
        }
        let max_n = self.max_thrust_n();
        let (target, clamped) = if thrust_n < 0.0 || thrust_n > max_n {
            match self.limit {
                ThrustLimit::Reject => return Err(ThrustError::OutOfRange { thrust_n, max_n }),
                ThrustLimit::Clamp => (thrust_n.clamp(0.0, max_n), true),
            }
        } else {
            (thrust_n, false)
        };
        if target >= max_n {
            return Ok(Normalised {
                value: 1.0,
                clamped,
            });
        }
        let s = target / self.scale();
        let disc = (self.linear * self.linear + 4.0 * self.quadratic * s).max(0.0);
        let den = self.linear + disc.sqrt();
        let u = if den > 0.0 { 2.0 * s / den } else { 0.0 };
        Ok(Normalised {
            value: u.clamp(0.0, 1.0),
            clamped,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn curve(a: f64, b: f64) -> ThrustCurve {
        ThrustCurve {
            linear: a,
            quadratic: b,
            ..ThrustCurve::default()
        }
    }

    #[test]
    fn hover_maps_to_hover_thrust() {
        let c = ThrustCurve::default();
        let u = c.normalise(3.53 * 9.81).unwrap();
        assert!((u.value - 0.5).abs() < 1e-12 && !u.clamped);
        // Linear, hover at 0.5: full command is twice the weight.
        assert!((c.max_thrust_n() - 2.0 * 34.6293).abs() < 1e-9);
        // PX4's THR_MDL_FAC 0.3 at hover 0.45.
        let c = ThrustCurve {
            hover_thrust: 0.45,
            ..curve(0.7, 0.3)
        };
        let u = c.normalise(c.hover_force_n).unwrap().value;
        assert!((u - 0.45).abs() < 1e-12, "{u}");
        // F(1) = F_h / (0.7·0.45 + 0.3·0.2025) = F_h / 0.37575.
        assert!((c.max_thrust_n() - c.hover_force_n / 0.37575).abs() < 1e-9);
    }

    #[test]
    fn non_monotonic_curves_are_refused_with_the_slope() {
        // s'(1) = 1 − 2·0.8 = −0.6: falls before full thrust.
        assert_eq!(
            curve(1.0, -0.8).validate(),
            Err(ThrustError::NotMonotonic {
                at: 1.0,
                slope: 1.0 - 1.6
            })
        );
        // Negative slope at zero.
        assert!(matches!(
            curve(-0.1, 1.0).validate(),
            Err(ThrustError::NotMonotonic { at, .. }) if at == 0.0
        ));
        // Pure quadratic is fine (s'(0) = 0, rising after).
        assert_eq!(curve(0.0, 1.0).validate(), Ok(()));
        assert_eq!(
            ThrustCurve {
                hover_thrust: 1.0,
                ..ThrustCurve::default()
            }
            .validate(),
            Err(ThrustError::HoverThrust(1.0))
        );
        assert!(matches!(
            curve(f64::NAN, 0.0).validate(),
            Err(ThrustError::NonFinite { name: "linear", .. })
        ));
    }

    #[test]
    fn out_of_range_is_refused_or_clamped_and_reported() {
        let mut c = ThrustCurve::default();
        let max = c.max_thrust_n();
        let over = c.normalise(max + 1.0).unwrap();
        assert_eq!((over.value, over.clamped), (1.0, true));
        let under = c.normalise(-2.0).unwrap();
        assert_eq!((under.value, under.clamped), (0.0, true));
        c.limit = ThrustLimit::Reject;
        assert_eq!(
            c.normalise(max + 1.0),
            Err(ThrustError::OutOfRange {
                thrust_n: max + 1.0,
                max_n: max
            })
        );
        assert_eq!(
            c.normalise(f64::NAN).map_err(|e| e.to_string()),
            Err("thrust NaN N is not finite".into())
        );
        assert_eq!(c.force_n(1.5), Err(ThrustError::Normalised(1.5)));
    }

    proptest! {
        #[test]
        fn normalise_inverts_force(
            a in 0.0f64..2.0, b in -0.45f64..2.0, uh in 0.1f64..0.9, u in 0.0f64..1.0,
        ) {
            let c = ThrustCurve { hover_thrust: uh, ..curve(a, b) };
            prop_assume!(c.validate().is_ok());
            // A nearly flat start makes u ill-conditioned in F; keep slopes sane.
            prop_assume!(a + 2.0 * b * u > 1e-3);
            let f = c.force_n(u).unwrap();
            let back = c.normalise(f).unwrap();
            prop_assert!(!back.clamped);
            prop_assert!((back.value - u).abs() < 1e-9, "u {} -> F {} -> {}", u, f, back.value);
        }
    }
}
