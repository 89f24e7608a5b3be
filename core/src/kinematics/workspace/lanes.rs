//! The branch-free part of a workspace sample for `N` poses of one
//! (θ_e, ψ_e) column at once, in lanes.
//!
//! A pose costs about a thousand instructions in a few long dependency
//! chains (per leg a square root, a division and the `atan2` polynomial;
//! then `det G̃_x` and the condition number's eigenvalue, three square roots
//! and three divisions in a row), so one pose at a time leaves the CPU
//! waiting on them. Here every operation is applied to all lanes before the
//! next one ([`L`]), so the lanes' chains interleave in program order and
//! the compiler can pair them in vector registers.
//!
//! Every formula repeats, operation for operation, the one the scalar path
//! uses (`Geometry::coefficients` and `legs_roots`, `constraint_derivatives`,
//! `scaled_g_x`, nalgebra's 3×3 determinant and `mᵀ m`,
//! `condition_number_with_det`, `max_eigenvalue_sym`, `cos_third_acos`), so
//! each lane is bit-identical to it: the unit tests in `workspace` compare
//! them point by point. What branches there (a singular matrix, a leg that
//! does not close) is a select here, taken after everything is computed;
//! the values of the other side are then unused.

use super::super::geometry::Geometry;
use super::super::inverse::PoseTrig;
use super::super::jacobian::COS_TWO_THIRDS_ACOS;
use crate::fast_math::atan2_lanes;
use crate::scalar::{infinity, is_nan};
use crate::scalar::{lit, Real};
use core::ops::{Add, Div, Mul, Neg, Sub};

/// `N` values of the working float type, one per lane; arithmetic is
/// lane-wise with the scalar operations of `T`.
#[derive(Clone, Copy, Debug)]
pub(super) struct L<T, const N: usize>(pub [T; N]);

impl<T: Real, const N: usize> L<T, N> {
    /// `x` in every lane.
    #[inline(always)]
    fn splat(x: T) -> Self {
        Self([x; N])
    }

    #[inline(always)]
    fn map(self, f: impl Fn(T) -> T) -> Self {
        let mut out = self.0;
        for l in 0..N {
            out[l] = f(self.0[l]);
        }
        Self(out)
    }

    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(T, T) -> T) -> Self {
        let mut out = self.0;
        for l in 0..N {
            out[l] = f(self.0[l], o.0[l]);
        }
        Self(out)
    }

    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(|x| x.sqrt())
    }

    #[inline(always)]
    fn abs(self) -> Self {
        self.map(|x| x.abs())
    }

    /// `T::max` lane-wise (a NaN lane takes the other value).
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.zip(o, |a, b| a.max(b))
    }

    /// `T::min` lane-wise.
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        self.zip(o, |a, b| a.min(b))
    }

    /// nalgebra's `simd_max` on scalars: `if a >= b { a } else { b }`.
    #[inline(always)]
    fn ge_max(self, o: Self) -> Self {
        self.zip(o, |a, b| if a >= b { a } else { b })
    }

    /// Lane-wise `if mask { a } else { b }`.
    #[inline(always)]
    fn select(mask: [bool; N], a: Self, b: Self) -> Self {
        let mut out = b.0;
        for l in 0..N {
            if mask[l] {
                out[l] = a.0[l];
            }
        }
        Self(out)
    }

    /// Lane-wise predicate.
    #[inline(always)]
    fn test(self, f: impl Fn(T) -> bool) -> [bool; N] {
        let mut out = [false; N];
        for l in 0..N {
            out[l] = f(self.0[l]);
        }
        out
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<T: Real, const N: usize> $tr for L<T, N> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                self.zip(o, |a, b| a $op b)
            }
        }
        impl<T: Real, const N: usize> $tr<T> for L<T, N> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: T) -> Self {
                self.map(|a| a $op o)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<T: Real, const N: usize> Neg for L<T, N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

/// The branch-free results for `N` poses of one column; lane `l` of every
/// field belongs to pose `l`. Where a leg does not close, the figures after
/// its roots are garbage and [`super::finish`] does not read them.
#[derive(Clone, Copy, Debug)]
pub(super) struct Raw<T, const N: usize> {
    /// `ρ_i² = a_i² + b_i²` per leg.
    pub rho2: [L<T, N>; 3],
    /// `c_i` per leg.
    pub c: [L<T, N>; 3],
    /// `ρ_i² - c_i²` per leg (negative or NaN: the leg does not close).
    pub disc: [L<T, N>; 3],
    /// Θ₊ per leg.
    pub plus: [L<T, N>; 3],
    /// `sin Θ₊` per leg.
    pub sin: [L<T, N>; 3],
    /// `cos Θ₊` per leg.
    pub cos: [L<T, N>; 3],
    /// `ρ² sin Θ₋` per leg.
    pub sin_minus: [L<T, N>; 3],
    /// `ρ² cos Θ₋` per leg.
    pub cos_minus: [L<T, N>; 3],
    /// Smallest servo margin of the three Θ₊.
    pub margin: L<T, N>,
    /// `det G̃_x`.
    pub det: L<T, N>,
    /// `cond(G̃_x)` (`+∞` where singular).
    pub condition: L<T, N>,
    /// Largest |τ_i| for a unit force along z_e.
    pub torque: L<T, N>,
}

/// `cos(acos(h) / 3)` lane-wise (jacobian.rs's `cos_third_acos`).
#[inline(always)]
fn cos_third_acos<T: Real, const N: usize>(h: L<T, N>) -> L<T, N> {
    let c = |k: usize| L::<T, N>::splat(lit(COS_TWO_THIRDS_ACOS[k]));
    let one = T::one();
    let s = ((h + one) * lit::<T>(0.5)).max(L::splat(T::zero())).sqrt();
    let u = s + s - one;
    let u2 = u * u;
    let u4 = u2 * u2;
    let u8 = u4 * u4;
    let pair = |k: usize| c(2 * k) + c(2 * k + 1) * u;
    let quad = |j: usize| pair(2 * j) + pair(2 * j + 1) * u2;
    let low = quad(0) + quad(1) * u4;
    let high = quad(2) + quad(3) * u4;
    low + (high + c(16) * u8) * u8
}

/// A 3×3 matrix of lanes, `m[row][column]`.
type M3<T, const N: usize> = [[L<T, N>; 3]; 3];

/// Largest eigenvalue of the symmetric `m`, lane-wise (jacobian.rs's
/// `max_eigenvalue_sym`; its early return for `p = 0` is a select).
#[inline(always)]
fn max_eigenvalue_sym<T: Real, const N: usize>(m: &M3<T, N>, trace: L<T, N>) -> L<T, N> {
    let p1 = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    let q = trace / lit::<T>(3.0);
    let (d0, d1, d2) = (m[0][0] - q, m[1][1] - q, m[2][2] - q);
    let p2 = d0 * d0 + d1 * d1 + d2 * d2 + (p1 + p1);
    let p2_6 = p2 / lit::<T>(6.0);
    let p = p2_6.sqrt();
    let det = d0 * (d1 * d2 - m[1][2] * m[1][2]) - m[0][1] * (m[0][1] * d2 - m[1][2] * m[0][2])
        + m[0][2] * (m[0][1] * m[1][2] - d1 * m[0][2]);
    let half_det = (det / (L::splat(lit::<T>(2.0)) * p * p2_6))
        .max(L::splat(-T::one()))
        .min(L::splat(T::one()));
    let lambda = q + (p + p) * cos_third_acos(half_det);
    L::select(p2.test(|x| is_nan(x) || x <= T::zero()), q, lambda)
}

/// `cond(m)` lane-wise with `det(m)` known (jacobian.rs's
/// `condition_number_with_det`, its early returns as selects).
#[inline(always)]
fn condition_number_with_det<T: Real, const N: usize>(m: &M3<T, N>, det: L<T, N>) -> L<T, N> {
    let zero = L::splat(T::zero());
    // mᵀ m as nalgebra's gemm sums it: over the rows of m, in order.
    let mut gram = [[zero; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            gram[i][j] = m[0][i] * m[0][j] + m[1][i] * m[1][j] + m[2][i] * m[2][j];
        }
    }
    // nalgebra's trace starts from zero.
    let trace = zero + gram[0][0] + gram[1][1] + gram[2][2];
    let l1 = max_eigenvalue_sym(&gram, trace);
    let sum23 = (trace - l1).max(zero);
    let det2 = det * det;
    let disc = (sum23 * sum23 * l1 - det2 * lit::<T>(4.0)).max(zero);
    let l2 = (sum23 + (disc / l1).sqrt()) * lit::<T>(0.5);
    let k = l1 * l2.sqrt() / det.abs();
    let singular = {
        let (d, k) = (det.0, k.0);
        let mut out = [false; N];
        for l in 0..N {
            out[l] = d[l] == T::zero() || !d[l].is_finite() || !k[l].is_finite();
        }
        out
    };
    L::select(singular, L::splat(infinity()), k.max(L::splat(T::one())))
}

impl<T: Real, const N: usize> Raw<T, N> {
    /// The branch-free figures at the extensions `z` of the column with
    /// sines and cosines `t`.
    #[inline(always)]
    pub(super) fn new(g: &Geometry<T>, t: &PoseTrig<T>, z: [T; N]) -> Self {
        let zero = L::splat(T::zero());
        let (r, l) = (g.r(), g.l());
        let (st, ct, sp, cp) = (t.st, t.ct, t.sp, t.cp);

        // Geometry::coefficients: a_i = -z_e + (the column's constant), b_i
        // the column's (its value at any z_e).
        let nz = -L(z);
        let a = [nz + r * st, nz - r * ct * sp, nz - r * st];
        let b = g.coefficients(T::zero(), t).1;
        let b = [L::splat(b[0]), L::splat(b[1]), L::splat(b[2])];

        // Geometry::legs_roots, before its classification.
        let (k, inv_2l) = g.closure_constants();
        let (mut rho2, mut c, mut disc) = ([zero; 3], [zero; 3], [zero; 3]);
        let (mut sp_, mut cp_, mut sm, mut cm) = ([zero; 3], [zero; 3], [zero; 3], [zero; 3]);
        for i in 0..3 {
            rho2[i] = a[i] * a[i] + b[i] * b[i];
            c[i] = (L::splat(k) - rho2[i]) * inv_2l;
            disc[i] = rho2[i] - c[i] * c[i];
            let s = disc[i].max(zero).sqrt();
            sp_[i] = a[i] * c[i] + b[i] * s;
            cp_[i] = b[i] * c[i] - a[i] * s;
            sm[i] = a[i] * c[i] - b[i] * s;
            cm[i] = b[i] * c[i] + a[i] * s;
        }
        let mut plus = [zero; 3];
        let (mut sin, mut cos) = ([zero; 3], [zero; 3]);
        for i in 0..3 {
            plus[i] = L(atan2_lanes(sp_[i].0, cp_[i].0));
            let inv = L::splat(T::one()) / rho2[i];
            sin[i] = sp_[i] * inv;
            cos[i] = cp_[i] * inv;
        }
        let margin_of = |x: L<T, N>| x.map(|a| g.servo_margin(a));
        let margin = margin_of(plus[0])
            .min(margin_of(plus[1]))
            .min(margin_of(plus[2]));

        // constraint_derivatives, then scaled_g_x: ∇a_i, ∇b_i are the
        // column's.
        let (zs, o) = (T::zero(), T::one());
        let grad_a = [
            [-o, r * ct, zs],
            [-o, r * st * sp, -r * ct * cp],
            [-o, -r * ct, zs],
        ];
        let grad_b = [
            [zs, r * (st + sp * ct), r * cp * st],
            [zs, zs, r * sp],
            [zs, r * (st - sp * ct), -r * cp * st],
        ];
        let two = o + o;
        let inv_r = T::one() / r;
        let mut m: M3<T, N> = [[zero; 3]; 3];
        let mut gt = [zero; 3];
        for i in 0..3 {
            let pa = (a[i] + sin[i] * l) * two;
            let pb = (b[i] + cos[i] * l) * two;
            for k in 0..3 {
                let gx = pa * grad_a[i][k] + pb * grad_b[i][k];
                m[i][k] = if k == 0 { gx } else { gx * inv_r };
            }
            gt[i] = (a[i] * cos[i] - b[i] * sin[i]) * (two * l);
        }

        // nalgebra's 3×3 determinant.
        let minor_12_23 = m[1][1] * m[2][2] - m[2][1] * m[1][2];
        let minor_11_23 = m[1][0] * m[2][2] - m[2][0] * m[1][2];
        let minor_11_22 = m[1][0] * m[2][1] - m[2][0] * m[1][1];
        let det = m[0][0] * minor_12_23 - m[0][1] * minor_11_23 + m[0][2] * minor_11_22;
        let condition = condition_number_with_det(&m, det);

        // τ for F = e_1: row 0 of the adjugate of G̃_x over its determinant
        // (see `Raw::finish`), and its largest |τ_i| as nalgebra's `amax`
        // folds it.
        let inv_det = L::splat(T::one()) / det;
        let row = [
            m[1][1] * m[2][2] - m[1][2] * m[2][1],
            m[0][2] * m[2][1] - m[0][1] * m[2][2],
            m[0][1] * m[1][2] - m[0][2] * m[1][1],
        ];
        let tau = |i: usize| (gt[i] * row[i] * inv_det).abs();
        let torque = tau(0).ge_max(tau(1)).ge_max(tau(2));

        Self {
            rho2,
            c,
            disc,
            plus,
            sin,
            cos,
            sin_minus: sm,
            cos_minus: cm,
            margin,
            det,
            condition,
            torque,
        }
    }
}
