//! Flight-envelope sanity of a configuration, checked once at start.
//!
//! The paper flies one vehicle with gains tuned for it and says nothing of
//! what makes a configuration unflyable. A controller that cannot hold its
//! own hover, or that tilts less than its mission needs, or whose outer
//! loop runs faster than the attitude loop it commands, is refused when it
//! is built, with the rule and the numbers, never accepted silently.
//!
//! | rule | why | source |
//! | --- | --- | --- |
//! | `λ_min <= 0.9 m g` and `λ_max >= 1.1 m g` | hover sits inside the thrust range with 10 % of it each side, so the vehicle can always both climb and descend from hover | the flight-envelope issue; PX4 needs `MPC_THR_MIN < MPC_THR_HOVER < MPC_THR_MAX` likewise |
//! | `atan(a_lat / g) < α_max` | the tilt limit leaves the lateral acceleration the mission asks at constant altitude | hover under lateral acceleration tilts by `atan(a/g)` |
//! | `m √(g² + a_lat²) <= λ_max` | and the thrust to hold altitude at that tilt | the same triangle |
//! | `1 / dt <= f_att` | an outer loop faster than the attitude loop it feeds changes its setpoint before the attitude loop has used it | PX4's position loop runs at the estimator rate, below `mc_att_control` |
//!
//! The lateral acceleration `a_lat` is the largest the configuration is
//! meant to fly ([`FlightEnvelope::max_lateral_acceleration_mps2`]); the
//! default, 0.5 g, tilts by 26.6° and needs 1.12 m g.

use crate::laws::decomposition::ThrustLimits;
use crate::scalar::{lit, Real};
use core::fmt;

/// What a configuration claims of the vehicle beyond its thrust limits.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightEnvelope<T> {
    /// The largest horizontal acceleration the vehicle must hold at
    /// constant altitude, m/s² (positive).
    pub max_lateral_acceleration_mps2: T,
    /// The rate of the attitude loop the commands go to, Hz (positive):
    /// PX4's `mc_att_control` runs on every attitude estimate, 250 Hz on a
    /// Pixhawk 4.
    pub attitude_rate_hz: T,
}

impl<T: Real> Default for FlightEnvelope<T> {
    /// 0.5 g lateral, a 250 Hz attitude loop.
    fn default() -> Self {
        Self {
            max_lateral_acceleration_mps2: lit(0.5 * 9.81),
            attitude_rate_hz: lit(250.0),
        }
    }
}

/// The rule a configuration breaks, with its numbers.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EnvelopeError<T> {
    /// A field of the envelope is not positive and finite.
    Invalid {
        /// `max_lateral_acceleration_mps2` or `attitude_rate_hz`.
        field: &'static str,
        /// Its value.
        value: T,
    },
    /// Hover `m g` is not inside the thrust range with 10 % each side.
    HoverMargin {
        /// `m g`, N.
        hover_n: T,
        /// λ_min, N.
        min_thrust_n: T,
        /// λ_max, N.
        max_thrust_n: T,
        /// The largest λ_min allowed, `0.9 m g`, N.
        min_allowed_n: T,
        /// The smallest λ_max allowed, `1.1 m g`, N.
        max_required_n: T,
    },
    /// The tilt limit is below the tilt the lateral acceleration needs.
    Tilt {
        /// α_max, rad.
        max_tilt_rad: T,
        /// `atan(a_lat / g)`, rad.
        needed_rad: T,
        /// `a_lat`, m/s².
        lateral_mps2: T,
    },
    /// λ_max is below the thrust that holds altitude at that tilt.
    LateralThrust {
        /// λ_max, N.
        max_thrust_n: T,
        /// `m √(g² + a_lat²)`, N.
        needed_n: T,
        /// `a_lat`, m/s².
        lateral_mps2: T,
    },
    /// The outer loop runs faster than the attitude loop.
    Rate {
        /// `1 / nominal_dt_s`, Hz.
        outer_hz: T,
        /// `attitude_rate_hz`, Hz.
        attitude_hz: T,
    },
}

impl<T: fmt::Display> fmt::Display for EnvelopeError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EnvelopeError::Invalid { field, value } => {
                write!(f, "envelope.{field} = {value} must be positive and finite")
            }
            EnvelopeError::HoverMargin {
                hover_n,
                min_thrust_n,
                max_thrust_n,
                min_allowed_n,
                max_required_n,
            } => write!(
                f,
                "hover thrust m g = {hover_n} N must lie inside thrust.[min_thrust_n, max_thrust_n] = \
                 [{min_thrust_n}, {max_thrust_n}] N with 10 % each side \
                 (min_thrust_n <= {min_allowed_n} N, max_thrust_n >= {max_required_n} N)"
            ),
            EnvelopeError::Tilt {
                max_tilt_rad,
                needed_rad,
                lateral_mps2,
            } => write!(
                f,
                "thrust.max_tilt_rad = {max_tilt_rad} rad is below the {needed_rad} rad that \
                 envelope.max_lateral_acceleration_mps2 = {lateral_mps2} needs at constant altitude"
            ),
            EnvelopeError::LateralThrust {
                max_thrust_n,
                needed_n,
                lateral_mps2,
            } => write!(
                f,
                "thrust.max_thrust_n = {max_thrust_n} N is below the {needed_n} N that \
                 envelope.max_lateral_acceleration_mps2 = {lateral_mps2} needs at constant altitude"
            ),
            EnvelopeError::Rate {
                outer_hz,
                attitude_hz,
            } => write!(
                f,
                "the outer loop (1 / nominal_dt_s = {outer_hz} Hz) must not run faster than \
                 envelope.attitude_rate_hz = {attitude_hz} Hz"
            ),
        }
    }
}

impl<T: fmt::Debug + fmt::Display> core::error::Error for EnvelopeError<T> {}

impl<T: Real> FlightEnvelope<T> {
    /// Checks the rules of the module doc for a vehicle of `mass_kg` under
    /// `gravity_mps2` with these thrust limits, stepped every
    /// `nominal_dt_s` (all already validated positive).
    pub fn check(
        &self,
        mass_kg: T,
        gravity_mps2: T,
        thrust: &ThrustLimits<T>,
        nominal_dt_s: T,
    ) -> Result<(), EnvelopeError<T>> {
        for (field, value) in [
            (
                "max_lateral_acceleration_mps2",
                self.max_lateral_acceleration_mps2,
            ),
            ("attitude_rate_hz", self.attitude_rate_hz),
        ] {
            if !(value.is_finite() && value > T::zero()) {
                return Err(EnvelopeError::Invalid { field, value });
            }
        }
        let hover = mass_kg * gravity_mps2;
        if !(thrust.min_thrust_n <= hover * lit(0.9) && thrust.max_thrust_n >= hover * lit(1.1)) {
            return Err(EnvelopeError::HoverMargin {
                hover_n: hover,
                min_thrust_n: thrust.min_thrust_n,
                max_thrust_n: thrust.max_thrust_n,
                min_allowed_n: hover * lit(0.9),
                max_required_n: hover * lit(1.1),
            });
        }
        let a = self.max_lateral_acceleration_mps2;
        let needed = a.atan2(gravity_mps2);
        if !(needed < thrust.max_tilt_rad) {
            return Err(EnvelopeError::Tilt {
                max_tilt_rad: thrust.max_tilt_rad,
                needed_rad: needed,
                lateral_mps2: a,
            });
        }
        let needed_n = mass_kg * (gravity_mps2 * gravity_mps2 + a * a).sqrt();
        if !(needed_n <= thrust.max_thrust_n) {
            return Err(EnvelopeError::LateralThrust {
                max_thrust_n: thrust.max_thrust_n,
                needed_n,
                lateral_mps2: a,
            });
        }
        let outer = T::one() / nominal_dt_s;
        if !(outer <= self.attitude_rate_hz) {
            return Err(EnvelopeError::Rate {
                outer_hz: outer,
                attitude_hz: self.attitude_rate_hz,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_thrust() -> ThrustLimits<f64> {
        ThrustLimits {
            min_thrust_n: 0.1 * 3.53 * 9.81,
            max_thrust_n: 2.2 * 3.53 * 9.81,
            max_tilt_rad: 0.6,
        }
    }

    #[test]
    fn the_papers_vehicle_passes() {
        let e = FlightEnvelope::<f64>::default();
        assert_eq!(e.check(3.53, 9.81, &paper_thrust(), 0.01), Ok(()));
    }

    #[test]
    fn each_rule_is_refused_with_its_numbers() {
        let e = FlightEnvelope::<f64>::default();
        // A 0.2 kg vehicle with the paper's absolute limits: hover 1.96 N
        // is below λ_min = 3.46 N.
        match e.check(0.2, 9.81, &paper_thrust(), 0.01) {
            Err(EnvelopeError::HoverMargin {
                hover_n,
                min_thrust_n,
                ..
            }) => {
                assert!((hover_n - 1.962).abs() < 1e-12);
                assert!((min_thrust_n - 3.46293).abs() < 1e-9);
            }
            other => panic!("{other:?}"),
        }
        let msg = e
            .check(0.2, 9.81, &paper_thrust(), 0.01)
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("min_thrust_n <= 1.7658") && msg.contains("m g = 1.962"),
            "{msg}"
        );
        // The maximum within 10 % of hover.
        let mut t = paper_thrust();
        t.max_thrust_n = 1.05 * 3.53 * 9.81;
        assert!(matches!(
            e.check(3.53, 9.81, &t, 0.01),
            Err(EnvelopeError::HoverMargin { .. })
        ));
        // A tilt limit below atan(0.5) = 0.4636 rad.
        let mut t = paper_thrust();
        t.max_tilt_rad = 0.4;
        match e.check(3.53, 9.81, &t, 0.01) {
            Err(EnvelopeError::Tilt { needed_rad, .. }) => {
                assert!((needed_rad - 0.5f64.atan()).abs() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
        // λ_max = 1.115 m g: hover has its 10 %, but not √1.25 = 1.118.
        let mut t = paper_thrust();
        t.max_thrust_n = 1.115 * 3.53 * 9.81;
        match e.check(3.53, 9.81, &t, 0.01) {
            Err(EnvelopeError::LateralThrust { needed_n, .. }) => {
                assert!((needed_n - 3.53 * 9.81 * 1.25f64.sqrt()).abs() < 1e-9)
            }
            other => panic!("{other:?}"),
        }
        // A 500 Hz outer loop above a 250 Hz attitude loop.
        assert_eq!(
            e.check(3.53, 9.81, &paper_thrust(), 0.002),
            Err(EnvelopeError::Rate {
                outer_hz: 500.0,
                attitude_hz: 250.0
            })
        );
        assert!(e.check(3.53, 9.81, &paper_thrust(), 0.004).is_ok());
        for (field, bad) in [
            ("attitude_rate_hz", 0.0),
            ("max_lateral_acceleration_mps2", f64::NAN),
        ] {
            let mut b = e;
            if field == "attitude_rate_hz" {
                b.attitude_rate_hz = bad;
            } else {
                b.max_lateral_acceleration_mps2 = bad;
            }
            match b.check(3.53, 9.81, &paper_thrust(), 0.01) {
                Err(EnvelopeError::Invalid { field: f, value }) => {
                    assert_eq!(f, field);
                    assert!(value.to_bits() == bad.to_bits());
                }
                other => panic!("{other:?}"),
            }
        }
    }
}
