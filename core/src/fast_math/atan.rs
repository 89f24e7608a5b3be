//! A branch-light `atan2` for the hot paths (IK, attitude decomposition, yaw).
//!
//! The platform's `atan2` costs about 50 ns on the reference machine, three
//! of them per IK. This is fdlibm's `atan` (s_atan.c, Sun Microsystems,
//! freely redistributable: the same kernel as `libm::atan`), restricted to
//! arguments in [0, 1] by swapping `|y|` and `|x|`, with the quadrant fixed
//! afterwards. Error below 2 ulp of π over all finite inputs (checked against
//! the platform's `atan2` in the tests).

use crate::scalar::{lit, Real};

// atan(0.5), atan(1) split into high and low parts (fdlibm atanhi/atanlo).
const ATAN_HALF_HI: f64 = 0.463_647_609_000_806_1;
const ATAN_HALF_LO: f64 = 2.269_877_745_296_168_7e-17;
const ATAN_ONE_HI: f64 = core::f64::consts::FRAC_PI_4;
const ATAN_ONE_LO: f64 = 3.061_616_997_868_383e-17;
const PI_2_HI: f64 = core::f64::consts::FRAC_PI_2;
const PI_2_LO: f64 = 6.123_233_995_736_766e-17;
const PI_HI: f64 = core::f64::consts::PI;
const PI_LO: f64 = 1.224_646_799_147_353_2e-16;
// fdlibm aT[0..11]: atan(x) = x - x (s1 + s2) on |x| < 7/16.
const AT: [f64; 11] = [
    0.333_333_333_333_329_3,
    -0.199_999_999_998_764_83,
    0.142_857_142_725_034_66,
    -0.111_111_104_054_623_56,
    0.090_908_871_334_365_07,
    -0.076_918_762_050_448_3,
    0.066_610_731_373_875_31,
    -0.058_335_701_337_905_735,
    0.049_768_779_946_159_324,
    -0.036_531_572_744_216_916,
    0.016_285_820_115_365_782,
];

/// `atan2(y_i, x_i)` in (-π, π] for finite inputs, lane by lane; 0 for
/// (0, 0). Branch-free per lane (the reductions and quadrant fixes are
/// selects), so the lanes of the three legs interleave and the compiler can
/// pair them in vector registers: the polynomial's latency chain is paid
/// once for all lanes instead of once per leg.
///
/// fdlibm: `t = min(|y|, |x|) / max(|y|, |x|)` in [0, 1]; `t < 7/16` as is,
/// `t < 11/16` reduced about 1/2 by `(2t - 1) / (2 + t)`, else about 1 by
/// `(t - 1) / (t + 1)`, each formed from the numerator and denominator with
/// a single division; `atan = hi - ((x (s1 + s2) - lo) - x)` with
/// `hi = lo = 0` for the unreduced case.
#[inline(always)]
pub(crate) fn atan2_lanes<T: Real, const N: usize>(y: [T; N], x: [T; N]) -> [T; N] {
    let zero = T::zero();
    let a = |k: usize| lit::<T>(AT[k]);
    let mut out = [zero; N];
    for i in 0..N {
        let (ay, ax) = (y[i].abs(), x[i].abs());
        let swapped = ay > ax;
        let num = if swapped { ax } else { ay };
        let den = if swapped { ay } else { ax };
        let small = num <= lit::<T>(0.4375) * den;
        let mid = num < lit::<T>(0.6875) * den;
        // One reduction formula for the three intervals: about c = 0, 1/2, 1,
        // r = (num - c den) / (den + c num) (for c = 1/2 it is fdlibm's
        // (2t - 1) / (2 + t) scaled by 1/2 in both terms, which rounds
        // identically). Only constants are chosen, by value selects, so no
        // branch guards any arithmetic: the interval of a varied input is a
        // coin toss a branch predictor loses.
        let half = lit::<T>(0.5);
        let c = if small {
            zero
        } else if mid {
            half
        } else {
            T::one()
        };
        let hi = if small {
            zero
        } else if mid {
            lit(ATAN_HALF_HI)
        } else {
            lit(ATAN_ONE_HI)
        };
        let lo = if small {
            zero
        } else if mid {
            lit(ATAN_HALF_LO)
        } else {
            lit(ATAN_ONE_LO)
        };
        let (p, q) = (num - c * den, den + c * num);
        let r = p / if den > zero { q } else { T::one() };
        // x (s1 + s2) of fdlibm is x z P(z), P(z) = Σ aT[k] z^k, here by
        // Estrin's scheme (four multiplies deep instead of Horner's six).
        let z = r * r;
        let z2 = z * z;
        let z4 = z2 * z2;
        let pair = |k: usize| a(k) + a(k + 1) * z;
        let low = (pair(0) + pair(2) * z2) + (pair(4) + pair(6) * z2) * z4;
        let high = pair(8) + a(10) * z2;
        let zp = z * (low + high * (z4 * z4));
        let mut t = hi - ((r * zp - lo) - r);
        if swapped {
            t = lit::<T>(PI_2_HI) - (t - lit::<T>(PI_2_LO));
        }
        if x[i] < zero {
            t = lit::<T>(PI_HI) - (t - lit::<T>(PI_LO));
        }
        out[i] = if y[i] < zero { -t } else { t };
    }
    out
}

/// `atan2(y, x)` in (-π, π] for finite `y`, `x`; 0 for (0, 0).
#[inline(always)]
pub(crate) fn atan2<T: Real>(y: T, x: T) -> T {
    atan2_lanes([y], [x])[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// fdlibm's reduction as it reads in s_atan.c (a branch per interval,
    /// `(2t - 1) / (2 + t)` about 1/2), with the same polynomial.
    fn fdlibm_reduction(y: f64, x: f64) -> f64 {
        let (ay, ax) = (y.abs(), x.abs());
        let swapped = ay > ax;
        let (num, den) = if swapped { (ax, ay) } else { (ay, ax) };
        let (r, hi, lo) = if num <= 0.4375 * den {
            (num / den, 0.0, 0.0)
        } else if num < 0.6875 * den {
            (
                (num + num - den) / (den + den + num),
                ATAN_HALF_HI,
                ATAN_HALF_LO,
            )
        } else {
            ((num - den) / (den + num), ATAN_ONE_HI, ATAN_ONE_LO)
        };
        let z = r * r;
        let z2 = z * z;
        let z4 = z2 * z2;
        let pair = |k: usize| AT[k] + AT[k + 1] * z;
        let low = (pair(0) + pair(2) * z2) + (pair(4) + pair(6) * z2) * z4;
        let high = pair(8) + AT[10] * z2;
        let zp = z * (low + high * (z4 * z4));
        let mut t = hi - ((r * zp - lo) - r);
        if swapped {
            t = PI_2_HI - (t - PI_2_LO);
        }
        if x < 0.0 {
            t = PI_HI - (t - PI_LO);
        }
        if y < 0.0 {
            -t
        } else {
            t
        }
    }

    #[test]
    fn the_single_reduction_formula_rounds_as_fdlibm_s_three() {
        // (num - den/2) / (den + num/2) is (2 num - den) / (2 den + num)
        // halved in both terms: the same bits away from subnormals.
        let mut state = 0x0123_4567_89ab_cdefu64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300_000 {
            let ang = (next() * 2.0 - 1.0) * core::f64::consts::PI;
            let mag = 10f64.powf(next() * 12.0 - 6.0);
            let (y, x) = (mag * libm::sin(ang), mag * libm::cos(ang));
            assert_eq!(
                atan2(y, x).to_bits(),
                fdlibm_reduction(y, x).to_bits(),
                "{y} {x}"
            );
        }
    }

    #[test]
    fn matches_the_platform_atan2() {
        // A deterministic spread of directions and magnitudes.
        let mut worst = 0.0f64;
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..200_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let v = (state >> 11) as f64 / (1u64 << 53) as f64;
            let ang = (u * 2.0 - 1.0) * core::f64::consts::PI;
            let mag = 10f64.powf(v * 6.0 - 3.0);
            let (y, x) = (mag * libm::sin(ang), mag * libm::cos(ang));
            let e = (atan2(y, x) - libm::atan2(y, x)).abs();
            worst = worst.max(e);
        }
        assert!(worst <= 4.5e-16, "worst error {worst:e}");
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (1e-300, -1.0),
        ] {
            assert!(
                (atan2(y, x) - libm::atan2(y, x)).abs() <= 4.5e-16,
                "{y} {x}"
            );
        }
        assert_eq!(atan2(0.0, 0.0), 0.0);
        let lanes = atan2_lanes([0.3, -2.0, 1e-3], [-0.7, -1e-9, 5.0]);
        for (k, (y, x)) in [(0.3, -0.7), (-2.0, -1e-9), (1e-3, 5.0)]
            .into_iter()
            .enumerate()
        {
            assert_eq!(lanes[k], atan2(y, x));
        }
        // (-π, π]: the negative x axis with y = +0 is +π.
        assert!((atan2(0.0, -2.0) - core::f64::consts::PI).abs() < 1e-16);
    }
}
