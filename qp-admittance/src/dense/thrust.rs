//! The thrust part, solved exactly: vertical priority on
//! `{Λ_z >= λ_min, ‖Λ_xy‖ <= tan α Λ_z, ‖Λ‖ <= λ_max}` (module doc of
//! [`crate::dense`], "Thrust part"; the rule of
//! `apm_core::laws::decomposition`), in closed form.

use super::{DenseFailure, Tolerances};
use apm_core::interface::ActiveSet;
use apm_core::laws::decomposition::ThrustLimits;
use apm_core::scalar::{max_num, min_num};
use nalgebra::{RealField, Vector3};

/// Bits of [`ThrustSolution::active`].
pub struct ThrustActive;

impl ThrustActive {
    /// `Λ_z >= λ_min` binds.
    pub const MIN: u8 = 1;
    /// The tilt cone binds.
    pub const TILT: u8 = 2;
    /// The magnitude ball binds.
    pub const MAGNITUDE: u8 = 4;
}

/// The thrust part's fixed data, in any one thrust unit (the program uses
/// `Λ / λ_h`) with the weights in the matching inverse square.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustProblem<T> {
    /// `w_h`, the weight of `Λ_x` and of `Λ_y` (> 0).
    pub weight_horizontal: T,
    /// `w_z`, the weight of `Λ_z` (> 0).
    pub weight_vertical: T,
    /// `λ_min`, the lower bound of `Λ_z` (> 0).
    pub min_vertical: T,
    /// `λ_max`, the radius of the magnitude ball (> `λ_min`).
    pub max_magnitude: T,
    /// `tan α_max` (> 0).
    pub tan_max_tilt: T,
}

/// A verified solution of the thrust part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustSolution<T> {
    /// The minimiser Λ*.
    pub thrust: [T; 3],
    /// Which constraints bind ([`ThrustActive`] bits).
    pub active: u8,
    /// Multipliers of (the vertical row, level 1, sign free; the tilt disc
    /// and the magnitude disc of level 2, `>= 0`), in the objective's units
    /// per constraint unit (the discs' in their radial form).
    pub multipliers: [T; 3],
    /// Iterations taken: 0 (the closed form needs none; kept so that the
    /// back end reports the thrust and arm parts alike).
    pub iterations: u32,
    /// The KKT residual of the point (module doc, "Verification").
    pub kkt_residual: T,
}

/// Why the data is not a thrust part this solver takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ThrustDataError<T> {
    /// A datum is not finite and positive, or `λ_max <= λ_min`.
    Invalid {
        /// Which one.
        field: &'static str,
        /// Its value.
        value: T,
    },
}

impl<T: core::fmt::Display> core::fmt::Display for ThrustDataError<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ThrustDataError::Invalid { field, value } => {
                write!(f, "thrust part {field} is invalid ({value})")
            }
        }
    }
}

impl<T: RealField + Copy> ThrustProblem<T> {
    /// Checks the data: every field finite and positive, `λ_max > λ_min`.
    pub fn validate(&self) -> Result<(), ThrustDataError<T>> {
        let zero = T::zero();
        for (field, value) in [
            ("weight_horizontal", self.weight_horizontal),
            ("weight_vertical", self.weight_vertical),
            ("min_vertical", self.min_vertical),
            ("max_magnitude", self.max_magnitude),
            ("tan_max_tilt", self.tan_max_tilt),
        ] {
            if !(value > zero && value.is_finite()) {
                return Err(ThrustDataError::Invalid { field, value });
            }
        }
        if !(self.max_magnitude > self.min_vertical) {
            return Err(ThrustDataError::Invalid {
                field: "max_magnitude",
                value: self.max_magnitude,
            });
        }
        Ok(())
    }

    /// Solves the thrust part for the nominal `a` (module doc, "Thrust
    /// part"): `apm_core`'s `ThrustLimits::saturate` on these limits (level
    /// 1 clamps `a_z` into `[λ_min, λ_max]`; level 2 clamps `a_xy` radially
    /// into the slice's disc, radius `min(tan α z, √(λ_max² − z²))`), then
    /// verified here ([`ThrustSolution::kkt_residual`]).
    pub fn solve(
        &self,
        nominal: [T; 3],
        tol: &Tolerances<T>,
    ) -> Result<ThrustSolution<T>, DenseFailure<T>> {
        if let Some(&value) = nominal.iter().find(|v| !v.is_finite()) {
            return Err(DenseFailure::NonFinite { value });
        }
        self.validate().map_err(|e| match e {
            ThrustDataError::Invalid { value, .. } => DenseFailure::NonFinite { value },
        })?;
        let zero = T::zero();
        let one = T::one();
        let (l, r, t) = (self.min_vertical, self.max_magnitude, self.tan_max_tilt);
        // Both levels are the workspace's one saturation rule.
        let k = (one + t * t).sqrt();
        let limits = ThrustLimits {
            min_thrust_n: l,
            max_thrust_n: r,
            max_tilt_rad: t.atan(),
        };
        let (v, bits) = limits.saturate_with_tilt(
            &Vector3::new(nominal[0], nominal[1], nominal[2]),
            (t / k, one / k),
        );
        let (x, y, z) = (v.x, v.y, v.z);
        let mut active = 0u8;
        for (from, to) in [
            (ActiveSet::THRUST_MIN, ThrustActive::MIN),
            (ActiveSet::THRUST_TILT, ThrustActive::TILT),
            (ActiveSet::THRUST_MAGNITUDE, ThrustActive::MAGNITUDE),
        ] {
            if bits.contains(from) {
                active |= to;
            }
        }
        // ρ_a (the nominal's horizontal norm, scaled first: it may overflow)
        // and ρ, for the multipliers and the verification.
        let radius = min_num(t * z, max_num(r * r - z * z, zero).sqrt());
        let a = max_num(nominal[0].abs(), nominal[1].abs());
        let rho_a = if a > zero {
            let (ux, uy) = (nominal[0] / a, nominal[1] / a);
            a * (ux * ux + uy * uy).sqrt()
        } else {
            zero
        };
        let rho = (x * x + y * y).sqrt();
        // Multipliers: the vertical row's (sign free), and the binding
        // disc's on level 2, `w_h (ρ_a − ρ) >= 0` (the other zero).
        let mut multipliers = [zero; 3];
        multipliers[0] = self.weight_vertical * (nominal[2] - z);
        if (x, y) != (nominal[0], nominal[1]) {
            // Clamped by the tilt disc, or else by the ball's.
            let k = if bits.contains(ActiveSet::THRUST_TILT) {
                1
            } else {
                2
            };
            multipliers[k] = self.weight_horizontal * (rho_a - rho);
        }
        // Verification: feasibility of the point, and that level 2 is the
        // nearest point of its disc (ρ = min(ρ_a, radius)), to round-off.
        let norm = (rho * rho + z * z).sqrt();
        let primal = max_num(
            max_num(max_num(max_num(l - z, z - r), rho - t * z), norm - r),
            zero,
        ) / (one + r);
        let stationarity = if rho_a.is_finite() {
            (rho - min_num(rho_a, radius)).abs() / (one + r)
        } else {
            (rho - radius).abs() / (one + r)
        };
        let kkt_residual = max_num(primal, stationarity);
        if !(kkt_residual <= tol.kkt) {
            return Err(DenseFailure::Kkt {
                residual: kkt_residual,
            });
        }
        Ok(ThrustSolution {
            thrust: [x, y, z],
            active,
            multipliers,
            iterations: 0,
            kkt_residual,
        })
    }
}
