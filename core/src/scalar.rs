//! The scalar bound every law and model in the crate is generic over.

use nalgebra::RealField;

/// The float type of the crate: a nalgebra real field that is `Copy`
/// (f32 and f64). Blanket-implemented, so users never name it.
pub trait Real: RealField + Copy {}

impl<T: RealField + Copy> Real for T {}

/// A literal in the working float type: `lit::<T>(9.81)`.
#[inline(always)]
pub fn lit<T: Real>(x: f64) -> T {
    nalgebra::convert(x)
}

/// `Σ x·0` over `values`: ±0 when every entry is finite, NaN otherwise
/// (`x·0` is NaN for ±∞ and NaN). Probes of several groups add up, so one
/// branch on their total clears them all; only a bad input then needs to
/// walk its fields to name the culprit.
#[inline(always)]
pub fn finite_probe<T: Real>(values: &[T]) -> T {
    let zero = T::zero();
    let mut probe = zero;
    for &v in values {
        probe += v * zero;
    }
    probe
}

/// Whether every entry of a slice is finite, in one branch
/// ([`finite_probe`] is zero).
#[inline(always)]
pub fn all_finite<T: Real>(values: &[T]) -> bool {
    finite_probe(values) == T::zero()
}

/// Whether `x` is NaN (RealField has no `is_nan`).
#[inline(always)]
pub fn is_nan<T: Real>(x: T) -> bool {
    x.partial_cmp(&x).is_none()
}

/// The larger of `x` and `y`, as IEEE 754-2008 `maxNum` (and `f32::max`,
/// C's `fmax`): the other one if one is NaN, NaN if both are. The same
/// formula as the `libm` crate's `fmax`, written out so that it inlines:
/// on a target without a float maximum instruction (a Cortex-M4F's FPU has
/// none, ARMv7E-M), `RealField::max` is a call to `fmaxf`, some 10 to 20
/// instructions with its NaN handling, where this is a compare and a
/// select. The QP's step takes dozens of them (its ratio tests and KKT
/// residuals).
#[inline(always)]
pub fn max_num<T: Real>(x: T, y: T) -> T {
    if is_nan(x) || x < y {
        y
    } else {
        x
    }
}

/// The smaller of `x` and `y`, as IEEE 754-2008 `minNum` (and `f32::min`,
/// C's `fmin`), written out to inline as [`max_num`] is.
#[inline(always)]
pub fn min_num<T: Real>(x: T, y: T) -> T {
    if is_nan(y) || x < y {
        x
    } else {
        y
    }
}

/// `+∞` in the working float type.
#[inline]
pub fn infinity<T: Real>() -> T {
    T::one() / T::zero()
}

/// The rounding a physical limit may be exceeded by: relative, a few
/// thousand ulps of the float type (1e-12 in f64, 5e-4 in f32), far below
/// any physical meaning and far above the few ulps a rescaling leaves
/// (`safety::CommandLimits::tolerance`).
#[inline]
pub fn limit_tolerance<T: Real>() -> T {
    T::default_epsilon() * lit(4096.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_num_and_min_num_are_the_float_type_s_own() {
        let values = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            2.5e-300,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for x in values {
            for y in values {
                for (ours, std) in [(max_num(x, y), x.max(y)), (min_num(x, y), x.min(y))] {
                    // Equal as values, NaN where std gives NaN (the sign of
                    // a zero between ±0 is either, as maxNum allows).
                    assert!(
                        ours == std || (ours.is_nan() && std.is_nan()),
                        "{x} {y}: {ours} against {std}"
                    );
                }
            }
        }
        assert_eq!(max_num(3.0f32, f32::NAN), 3.0);
        assert_eq!(min_num(f32::NAN, -3.0f32), -3.0);
        assert_eq!((max_num(-1.0f32, 2.0), min_num(-1.0f32, 2.0)), (2.0, -1.0));
    }

    #[test]
    fn the_probe_is_zero_exactly_when_every_entry_is_finite() {
        assert!(all_finite::<f64>(&[]));
        assert!(all_finite(&[0.0, -0.0, 1e-300, -f64::MAX, f64::MAX, 3.5]));
        assert!(all_finite(&[f32::MAX, -1.0f32]));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(!all_finite(&[1.0, bad, 2.0]), "{bad}");
            assert!(finite_probe(&[bad]).is_nan());
            // Groups add up: one bad entry anywhere spoils the total.
            assert!(finite_probe(&[1.0, 2.0]) + finite_probe(&[bad]) != 0.0);
        }
    }
}
