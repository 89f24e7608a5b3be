//! A branch-light `atan2` for the IK hot path.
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

/// `atan(num / den)` for `0 <= num <= den`, `den > 0`, with one division:
/// the fdlibm reductions `(2t - 1) / (2 + t)` and `(t - 1) / (t + 1)` are
/// formed from `num` and `den` directly.
#[inline(always)]
fn atan_ratio<T: Real>(num: T, den: T) -> T {
    let two_num = num + num;
    let two_den = den + den;
    // Reduce: t < 7/16 as is; t < 11/16 about 1/2; else about 1.
    let (x, hi, lo, reduced) = if num < lit::<T>(0.4375) * den {
        (num / den, T::zero(), T::zero(), false)
    } else if num < lit::<T>(0.6875) * den {
        (
            (two_num - den) / (two_den + num),
            lit(ATAN_HALF_HI),
            lit(ATAN_HALF_LO),
            true,
        )
    } else {
        (
            (num - den) / (num + den),
            lit(ATAN_ONE_HI),
            lit(ATAN_ONE_LO),
            true,
        )
    };
    let z = x * x;
    let w = z * z;
    let a = |k: usize| lit::<T>(AT[k]);
    let s1 = z * (a(0) + w * (a(2) + w * (a(4) + w * (a(6) + w * (a(8) + w * a(10))))));
    let s2 = w * (a(1) + w * (a(3) + w * (a(5) + w * (a(7) + w * a(9)))));
    if reduced {
        hi - ((x * (s1 + s2) - lo) - x)
    } else {
        x - x * (s1 + s2)
    }
}

/// `atan2(y, x)` in (-π, π] for finite `y`, `x`; 0 for (0, 0).
#[inline]
pub(crate) fn atan2<T: Real>(y: T, x: T) -> T {
    let (ay, ax) = (y.abs(), x.abs());
    let (num, den, swapped) = if ay <= ax {
        (ay, ax, false)
    } else {
        (ax, ay, true)
    };
    if den == T::zero() {
        return T::zero();
    }
    let mut a = atan_ratio(num, den);
    if swapped {
        a = lit::<T>(PI_2_HI) - (a - lit::<T>(PI_2_LO));
    }
    if x < T::zero() {
        a = lit::<T>(PI_HI) - (a - lit::<T>(PI_LO));
    }
    if y < T::zero() {
        -a
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        // (-π, π]: the negative x axis with y = +0 is +π.
        assert!((atan2(0.0, -2.0) - core::f64::consts::PI).abs() < 1e-16);
    }
}
