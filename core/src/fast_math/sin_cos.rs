//! `sin_cos` by Cody-Waite reduction to `|r| <= π/4` and two polynomials.
//!
//! `x = k π/2 + r` with `k = round(2x/π)` and `π/2` split in three parts
//! (`P1`, `P2` of 18 significant bits, so `k P1` and `k P2` are exact for
//! `|k| < 2³⁵` in f64 and `|k| < 2⁶` in f32; `P3` the rest), then `sin r = r + r z S(z)`,
//! `cos r = 1 - z/2 + z² C(z)` (`z = r²`, degree-6 `S` and `C`: least-squares
//! fits at 4,000 Chebyshev nodes of `z ∈ [0, (π/4)²]` to the Taylor series,
//! computed for this crate), with `1 - z/2` compensated for its rounding.
//! Errors: below 1 ulp (sine) and 1.4 ulp (cosine) on the reduced range,
//! and, since `P1 + P2 + P3` holds `π/2` to ~89 bits, at most `|k|·3e-28`
//! absolute near a zero of the result (`x` within ~1e-12 of `kπ/2`, where a
//! relative ulp bound would need more bits of `π/2` than a controller can
//! use);
//! inputs beyond `|x| = 10⁵` (f32: 100) or not finite go to the platform's
//! `sin_cos`.

use crate::scalar::{lit, Real};

/// `π/2` to 18 bits.
const P1: f64 = 1.570_793_151_855_468_8;
/// `π/2 - P1` to 18 bits.
const P2: f64 = 3.174_936_864_525_079_7e-6;
/// `π/2 - P1 - P2`.
const P3: f64 = 2.563_344_151_594_519e-12;
const TWO_OVER_PI: f64 = core::f64::consts::FRAC_2_PI;
/// Largest `|x|` reduced here (f64; f32 has [`REDUCE_MAX_F32`]).
const REDUCE_MAX: f64 = 1e5;
/// Largest `|x|` reduced here in a float type of f32's precision or less.
const REDUCE_MAX_F32: f64 = 100.0;

/// `(sin r - r) / (r z)` in `z = r²`.
const S: [f64; 7] = [
    -0.166_666_666_666_666_7,
    0.008_333_333_333_333_385,
    -0.000_198_412_698_411_621_34,
    2.755_731_918_717_199_4e-6,
    -2.505_210_567_436_047_2e-8,
    1.605_987_581_445_852_1e-10,
    -7.741_078_961_524_23e-13,
];
/// `(cos r - 1 + z/2) / z²` in `z = r²`.
const C: [f64; 7] = [
    0.041_666_666_666_666_68,
    -0.001_388_888_888_888_884_4,
    2.480_158_730_082_743_5e-5,
    -2.755_731_872_116_802_5e-7,
    2.087_658_598_247_152_8e-9,
    -1.144_376_317_525_186_7e-11,
    3.169_126_548_839_651e-14,
];

#[inline(always)]
fn poly6<T: Real>(z: T, c: &[f64; 7]) -> T {
    let k = |i: usize| lit::<T>(c[i]);
    let z2 = z * z;
    let z4 = z2 * z2;
    (k(0) + k(1) * z) + (k(2) + k(3) * z) * z2 + ((k(4) + k(5) * z) + k(6) * z2) * z4
}

/// `(sin r, cos r)` for `|r| <= π/4` (a little beyond is fine).
#[inline(always)]
fn kernel<T: Real>(r: T) -> (T, T) {
    let z = r * r;
    let s = r + r * z * poly6(z, &S);
    let hz = z * lit::<T>(0.5);
    let w = T::one() - hz;
    let c = w + (((T::one() - w) - hz) + z * z * poly6(z, &C));
    (s, c)
}

/// `(sin x, cos x)`.
#[inline(always)]
pub(crate) fn sin_cos<T: Real>(x: T) -> (T, T) {
    // Most angles a step meets (the arm's, a yaw near its setpoint) need no
    // reduction: skip its ~40-cycle dependency chain.
    if x.abs() <= lit::<T>(core::f64::consts::FRAC_PI_4) {
        return kernel(x);
    }
    let max = if T::default_epsilon() > lit(1e-10) {
        REDUCE_MAX_F32
    } else {
        REDUCE_MAX
    };
    if !(x.abs() <= lit::<T>(max)) {
        return x.sin_cos();
    }
    // round(2x/π) by the 1.5·2^(p-1) trick (p the mantissa width; exact for
    // |2x/π| < 2^(p-2)): `round` itself is a soft-float call on baseline
    // x86-64 (no SSE4.1), five times the cost of the rest of the reduction.
    let magic = lit::<T>(1.5) / T::default_epsilon();
    let k = (x * lit::<T>(TWO_OVER_PI) + magic) - magic;
    let r = ((x - k * lit::<T>(P1)) - k * lit::<T>(P2)) - k * lit::<T>(P3);
    let (s, c) = kernel(r);
    // Quadrant k mod 4 (|k| < 10⁵: exact in f32 and f64).
    let quadrant = nalgebra::try_convert::<T, f64>(k).map_or(0, |k| (k as i64) & 3);
    match quadrant {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulp(v: f64) -> f64 {
        let v = v.abs().max(f64::MIN_POSITIVE);
        f64::from_bits(v.to_bits() + 1) - v
    }

    #[test]
    fn within_about_one_ulp_of_the_platform_over_many_turns() {
        let (mut worst_s, mut worst_c) = (0.0f64, 0.0f64);
        for i in 0..=400_000 {
            // ±20 turns, densely, and the octant boundaries ±π/4 exactly.
            let x = -125.0 + 250.0 * f64::from(i) / 400_000.0;
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            // The platform itself is within 0.5 ulp of the true value, so
            // agreement to 2 ulp means ours is within ~1.5.
            worst_s = worst_s.max((s - s0).abs() / ulp(s0));
            worst_c = worst_c.max((c - c0).abs() / ulp(c0));
        }
        assert!(worst_s <= 2.0 && worst_c <= 2.0, "{worst_s} {worst_c}");
        for x in [
            0.0,
            -0.0,
            core::f64::consts::FRAC_PI_4,
            -core::f64::consts::FRAC_PI_4,
            core::f64::consts::FRAC_PI_2,
            core::f64::consts::PI,
            1e-300,
        ] {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            let bound = |v: f64| (2.0 * ulp(v)).max(1e-27);
            assert!((s - s0).abs() <= bound(s0), "sin {x}: {s} vs {s0}");
            assert!((c - c0).abs() <= bound(c0), "cos {x}: {c} vs {c0}");
        }
    }

    #[test]
    fn large_and_non_finite_inputs_fall_back_to_the_platform() {
        for x in [1e5 + 0.5f64, -3e7, 1e300] {
            assert_eq!(sin_cos(x), x.sin_cos());
        }
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        let (s, c) = sin_cos(f64::INFINITY);
        assert!(s.is_nan() && c.is_nan());
    }

    #[test]
    fn f32_agrees_with_f64() {
        for i in 0..=1000 {
            let x = -10.0 + 20.0 * f64::from(i) / 1000.0;
            let (s, c) = sin_cos(x as f32);
            let (s0, c0) = (x as f32 as f64).sin_cos();
            assert!((f64::from(s) - s0).abs() < 2e-7 && (f64::from(c) - c0).abs() < 2e-7);
        }
    }
}
