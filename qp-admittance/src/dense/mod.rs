//! The dense solver of the program's two parts, the constraint layer
//! without Clarabel or OSQP (`qp-dense`): `no_std`, allocation-free,
//! generic over the float type (`T: RealField + Copy`, f64 and f32), with
//! a bounded number of iterations and a verified result.
//! [`crate::solver::DenseBackend`] maps the program onto it.
//!
//! # Thrust part
//!
//! ```text
//! level 1:  min |Λ_z − a_z|                         s.t.  Λ ∈ C
//! level 2:  min ½ (Λ − a)ᵀ W (Λ − a)  at that Λ_z   s.t.  Λ ∈ C
//! C = { Λ_z >= λ_min,  ‖Λ_xy‖ <= tan α Λ_z,  ‖Λ‖ <= λ_max }
//! ```
//!
//! with `W = diag(w_h, w_h, w_z)` (the default `W_Λ = I` is of this form;
//! the set-up of [`crate::solver::DenseBackend`], `Backend::new`, refuses
//! any other weight with a typed error): vertical priority, the program's
//! thrust objective ([`crate::program`], "Vertical priority"). Level 1's
//! minimiser is `z = clamp(a_z, λ_min, λ_max)` (every such height holds
//! `Λ_xy = 0`, no other height is in C); at that height C's slice is the
//! disc of radius `min(tan α z, √(λ_max² − z²))` (the tilt cone's and the
//! ball's, the smaller), and level 2's minimiser, in any weight `w_h I` on
//! `Λ_xy`, is `a_xy` clamped radially into it.
//! [`thrust::ThrustProblem::solve`] is these two closed forms; the cones
//! are handled exactly, not as facets, and `w_z` does not enter.
//!
//! # Arm part
//!
//! ```text
//! min ½ xᵀ P x + cᵀ x   s.t.  n_iᵀ x <= b_i,  i = 1..m     (n <= 6 variables, m <= 24 rows)
//! ```
//!
//! solved by the dual active-set method of Goldfarb and Idnani (1983) in
//! the variables `w = Lᵀ x` (`P = L Lᵀ`, Cholesky once per Hessian), where
//! the objective is `½ ‖w − w₀‖²`: start from the unconstrained minimiser,
//! or from the previous step's active set (warm start, below), add the most
//! violated row, and step along the primal-dual direction of that row's
//! multiplier; a multiplier of the active set that reaches zero first is
//! dropped and the step resumes ("partial step"), otherwise the row joins
//! the active set ("full step"). Every iterate keeps the active rows
//! equalities with non-negative multipliers (dual feasibility), so the
//! method ends at the first primal-feasible iterate, which is then optimal.
//! The systems solved are the `k × k` Gram matrices `D_A D_Aᵀ` of the
//! active rows (`k <= n`), factored afresh each iteration.
//!
//! **Warm start.** The caller passes the previous step's active rows (by
//! stable ids); those present are taken as equalities and the most negative
//! multiplier dropped until all are non-negative (at most `n` drops). The
//! result is the minimiser of the objective over the rows kept as
//! inequalities, which is the start Goldfarb-Idnani requires.
//!
//! **Box first.** Where `P` is diagonal (the program's scaling makes it so
//! for a diagonal pose weight: the identity), the minimiser subject to the
//! rows that bound one variable each (the pose box, `σ >= 0`) is `w₀`
//! clamped into their box, with closed-form multipliers. If that point
//! satisfies every other row it is the answer, verified like any other,
//! with no iteration and an exactly zero stationarity residual (a
//! relaxation's minimiser that is feasible is optimal); if not, the solve
//! starts from the warm start above, as it would without the box. On
//! `apm bench-step`'s inputs the box point is the answer in two steps of
//! three. Starting the method from the box's active rows instead (with the
//! last step's rows that are not bounds) took 3 % fewer iterations there,
//! but on the firmware's closed-loop frames, where contact keeps torque
//! rows active from step to step, it raised the p99 from 42,946 to 58,465
//! instructions: the last step's whole active set is the better start.
//!
//! # Why the iteration cap is enough
//!
//! (Exact arithmetic; round-off is caught by the verification below.)
//!
//! 1. *Each full step strictly increases the objective and the active set
//!    after it is optimal for its own rows.* At a full step the added row
//!    was violated by `v > 0`; along the step the objective grows by
//!    `t ‖z‖² (t_p + t / 2) > 0` (`z != 0` is the primal direction, `t_p >=
//!    0` the row's multiplier so far), partial steps never decrease it, and
//!    after the full step every row of the new set `A` binds with a
//!    non-negative multiplier, so the point minimises the objective subject
//!    to `A`'s rows as inequalities: its value is a function `f*(A)` of the
//!    set alone.
//! 2. Hence the sets after successive full steps have strictly increasing
//!    `f*(A)` and are *pairwise distinct*: there are at most as many full
//!    steps as there are admissible active sets, and an admissible set has
//!    at most `n` linearly independent rows (a row dependent on the active
//!    ones is never added) and never holds both sides of one two-sided row
//!    (they are parallel).
//! 3. Between two full steps there are at most `n` partial steps: each
//!    drops one row from a set of at most `n`.
//!
//! So a solve takes at most `n + (n + 1) N(n, p, s)` iterations, with
//! `N(n, p, s) = Σ_{k<=n} Σ_j C(p, j) 2^j C(s, k − j)` the number of sets of
//! at most `n` rows drawn from `p` two-sided rows (one side each) and `s`
//! one-sided rows ([`iteration_bound`]; the warm start's drops are the
//! leading `n`). [`crate::solver::DenseBackend`] sets the cap of each arm
//! part to that bound: 111 iterations for the part with the pose rows
//! alone (`n = 3, p = 3, s = 0`: `N = 27`), 969 800 for the full part
//! (`n = 6, p = 6, s = 12`). The cap is therefore never reached on a
//! consistent program in exact arithmetic; reaching it means round-off has
//! made the method cycle, and the solve ends in [`DenseFailure::IterationCap`]
//! and the controller's fallback. The bound is a worst case over all data
//! (active-set methods have no polynomial bound); what the closed loop
//! takes is measured by `apm bench-step` (`median_iterations`,
//! `max_iterations`).
//!
//! # Verification
//!
//! No point is returned unverified: both parts compute the KKT residual of
//! their point, the largest of the stationarity residual (∞-norm, in the
//! scaled variables), the primal violation (per row, in its 2-norm), the
//! most negative multiplier and the largest complementarity product, and
//! return [`DenseFailure::Kkt`] above [`Tolerances::kkt`]. A row set whose
//! violated row depends on the active rows with no multiplier to drop (an
//! inconsistent set) is [`DenseFailure::Inconsistent`].
//!
//! Nothing here allocates or panics: all storage is fixed-size arrays,
//! every index is bounded by the sizes checked on entry.

pub mod arm;
pub mod thrust;

pub use arm::{ActiveSetQp, ArmSolution, MAX_ROWS, MAX_VARS};
pub use thrust::{ThrustActive, ThrustProblem, ThrustSolution};

use nalgebra::RealField;

/// `value` in `T`.
#[inline]
pub(crate) fn convert<T: RealField + Copy>(value: f64) -> T {
    nalgebra::convert::<f64, T>(value)
}

/// The tolerances of a dense solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerances<T> {
    /// Largest KKT residual a returned point may have (module doc,
    /// "Verification").
    pub kkt: T,
    /// A row counts as violated above this (scaled units per unit row
    /// norm).
    pub feasibility: T,
    /// A row whose primal direction has `‖z‖² <= dependence ‖d‖²` depends
    /// on the active rows.
    pub dependence: T,
}

impl<T: RealField + Copy> Tolerances<T> {
    /// Tolerances for `T`: KKT residual `1e-10` in f64 (the bound the
    /// dense solver is held to) and `1e-4` in f32 (about 800 ulp of a unit
    /// datum); the others a few hundred ulp, but for f32's row feasibility
    /// (4 ulp, see below).
    pub fn for_type() -> Self {
        let eps = T::default_epsilon();
        let f64_like = eps < convert(1e-10);
        Self {
            kkt: if f64_like {
                convert(1e-10)
            } else {
                convert(1e-4)
            },
            // f32: 4 ulp. A row violated by less is not added, and where a
            // torque row is nearly parallel to the pose rows such a
            // violation moves the point by its inverse coefficient (64 ulp
            // left the f32 point 5.1e-4 from f64 on a reproduce step with
            // the slack row σ_3 >= 0 and leg 3's torque row both binding;
            // 4 ulp keeps every step within 5.2e-7, tests/qp_dense.rs).
            feasibility: eps * convert(if f64_like { 64.0 } else { 4.0 }),
            dependence: eps * convert(1e3),
        }
    }
}

impl<T: RealField + Copy> Default for Tolerances<T> {
    fn default() -> Self {
        Self::for_type()
    }
}

/// Why a dense solve returned no point (the controller then falls back).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DenseFailure<T> {
    /// The iteration cap was reached (module doc: only round-off can).
    IterationCap {
        /// The cap.
        iterations: u32,
    },
    /// A violated row depends on the active rows and no multiplier can be
    /// dropped: the row set is inconsistent.
    Inconsistent {
        /// The row's id.
        row: u16,
    },
    /// The point's KKT residual is above the tolerance.
    Kkt {
        /// The residual.
        residual: T,
    },
    /// A datum is NaN or infinite, or a weight is not positive.
    NonFinite {
        /// The value.
        value: T,
    },
    /// The Hessian is not positive definite (a Cholesky pivot).
    NotPositiveDefinite {
        /// The pivot.
        pivot: T,
    },
    /// More rows or variables than the fixed capacity.
    Capacity {
        /// The size asked for.
        requested: usize,
        /// The capacity.
        capacity: usize,
    },
}

impl<T: core::fmt::Display> core::fmt::Display for DenseFailure<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DenseFailure::IterationCap { iterations } => {
                write!(f, "iteration cap {iterations} reached")
            }
            DenseFailure::Inconsistent { row } => write!(f, "row {row} is inconsistent"),
            DenseFailure::Kkt { residual } => write!(f, "KKT residual {residual} too large"),
            DenseFailure::NonFinite { value } => write!(f, "datum {value} is invalid"),
            DenseFailure::NotPositiveDefinite { pivot } => {
                write!(f, "Hessian not positive definite (pivot {pivot})")
            }
            DenseFailure::Capacity {
                requested,
                capacity,
            } => write!(f, "{requested} exceeds the capacity {capacity}"),
        }
    }
}

/// `N(n, p, s)` of the module doc ("Why the iteration cap is enough"):
/// the number of sets of at most `n` rows from `p` two-sided rows (at most
/// one side each) and `s` one-sided rows, times `n + 1`, plus `n`: the
/// iterations a Goldfarb-Idnani solve can take. Saturates at `u32::MAX`.
pub const fn iteration_bound(n: u32, pairs: u32, singles: u32) -> u32 {
    let mut sets: u64 = 0;
    let mut k = 0;
    while k <= n {
        let mut j = 0;
        while j <= k {
            sets += binomial(pairs, j) * (1u64 << j) * binomial(singles, k - j);
            j += 1;
        }
        k += 1;
    }
    let total = sets * (n as u64 + 1) + n as u64;
    if total > u32::MAX as u64 {
        u32::MAX
    } else {
        total as u32
    }
}

/// `C(n, k)` (0 when `k > n`).
const fn binomial(n: u32, k: u32) -> u64 {
    if k > n {
        return 0;
    }
    let mut r: u64 = 1;
    let mut i = 0;
    while i < k {
        r = r * (n - i) as u64 / (i + 1) as u64;
        i += 1;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::iteration_bound;

    #[test]
    fn bound_counts_the_admissible_sets() {
        // Pose rows alone: 3^3 sets (each coordinate free, at its lower or
        // at its upper bound).
        assert_eq!(iteration_bound(3, 3, 0), 27 * 4 + 3);
        // Every arm group: 138 542 sets.
        assert_eq!(iteration_bound(6, 6, 12), 138_542 * 7 + 6);
        assert_eq!(iteration_bound(0, 5, 5), 1);
    }
}
