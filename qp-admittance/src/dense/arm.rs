//! The arm part: a strictly convex QP of at most [`MAX_VARS`] variables and
//! [`MAX_ROWS`] one-sided rows, solved by Goldfarb and Idnani's dual
//! active-set method (module doc of [`crate::dense`], "Arm part").

use super::{DenseFailure, Tolerances};
use apm_core::scalar::max_num;
use nalgebra::RealField;

/// Variables the arm part holds at most (q and the torque slacks σ).
pub const MAX_VARS: usize = 6;
/// One-sided rows the arm part holds at most (the program's 18 arm rows
/// give 24 sides).
pub const MAX_ROWS: usize = 24;
// The solve keeps row sets as bit masks of a `u32`.
const _: () = assert!(MAX_ROWS <= 32);

type Vector<T> = [T; MAX_VARS];

/// [`ActiveSetQp`]'s mark of a row with more than one nonzero entry.
const NOT_A_BOUND: u8 = u8::MAX;

/// The QP `min ½ xᵀ P x + cᵀ x  s.t.  n_iᵀ x <= b_i` and its workspace.
/// Build once, then per step [`ActiveSetQp::set_linear`],
/// [`ActiveSetQp::clear_rows`] and [`ActiveSetQp::push_row`] and
/// [`ActiveSetQp::solve`]; nothing allocates.
#[derive(Clone, Debug)]
pub struct ActiveSetQp<T> {
    n: usize,
    m: usize,
    /// P (full, symmetric).
    hessian: [Vector<T>; MAX_VARS],
    /// `L⁻¹`, lower triangular, with `P = L Lᵀ`: formed once with the
    /// factor, so that each step's `L⁻¹ v` and `L⁻ᵀ v` are products (no
    /// divisions, no dependent substitution chain).
    chol_inv: [Vector<T>; MAX_VARS],
    /// Whether P is diagonal (then so is `L⁻¹`, and its products are
    /// entry by entry: the same numbers as the full products, whose other
    /// terms are exact zeros).
    diagonal: bool,
    linear: Vector<T>,
    normals: [Vector<T>; MAX_ROWS],
    bounds: [T; MAX_ROWS],
    ids: [u16; MAX_ROWS],
    /// The variable a row bounds, if its normal has one nonzero entry
    /// ([`NOT_A_BOUND`] otherwise).
    bound_of: [u8; MAX_ROWS],
    /// `d_i = L⁻¹ n_i` and `‖d_i‖²`.
    d: [Vector<T>; MAX_ROWS],
    d_norm2: [T; MAX_ROWS],
    cap: u32,
    /// The Cholesky factor of the last Gram matrix `D_A D_Aᵀ` formed in
    /// this solve, for the rows `gram_rows[..gram_k]`
    /// ([`ActiveSetQp::gram_solve`]).
    gram: [Vector<T>; MAX_VARS],
    gram_rows: [usize; MAX_VARS],
    gram_k: usize,
    /// `1 / L_ii` of that factor, one division per factor row: both
    /// substitutions multiply by it, so no division sits on their chains
    /// of dependent operations (each unknown waits for the ones before
    /// it). The factor's own entries keep the division: with the
    /// reciprocal there too, a point of the Clarabel agreement test
    /// violated a row by 1.04e-12, past its 1e-12.
    gram_inv_diag: Vector<T>,
}

/// A verified solution of the arm part.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmSolution<T> {
    /// The minimiser (the first `n` entries).
    pub x: Vector<T>,
    /// Ids of the active rows (the first `n_active`).
    pub active: [u16; MAX_VARS],
    /// Their multipliers.
    pub multipliers: Vector<T>,
    /// Number of active rows.
    pub n_active: usize,
    /// Goldfarb-Idnani iterations (full and partial steps).
    pub iterations: u32,
    /// The KKT residual of the point (module doc, "Verification").
    pub kkt_residual: T,
}

/// The active set during a solve: rows (indices into the QP's rows) and
/// their multipliers.
#[derive(Clone, Copy)]
struct Active<T> {
    rows: [usize; MAX_VARS],
    u: Vector<T>,
    k: usize,
}

impl<T: RealField + Copy> Active<T> {
    fn empty() -> Self {
        Self {
            rows: [0; MAX_VARS],
            u: [T::zero(); MAX_VARS],
            k: 0,
        }
    }

    fn contains(&self, row: usize) -> bool {
        self.rows[..self.k].contains(&row)
    }

    fn remove(&mut self, j: usize) {
        for i in j..self.k - 1 {
            self.rows[i] = self.rows[i + 1];
            self.u[i] = self.u[i + 1];
        }
        self.k -= 1;
    }
}

/// `Σ_{i<n} a_i b_i`, summed in index order. The two sizes the program
/// poses (3: q alone, 6: q and σ) take a loop of fixed length, which the
/// compiler unrolls (no counter, no bounds checks); the same products are
/// added in the same order, so every size gives the same bits as the
/// general loop. Most of a solve's flops are these dots (the violation
/// scan alone is one per row per full step).
#[inline(always)]
fn dot<T: RealField + Copy>(a: &Vector<T>, b: &Vector<T>, n: usize) -> T {
    // The sum from zero, term by term: the operations of a plain loop.
    plus_dot(T::zero(), a, b, n)
}

/// `s − Σ_{q<len} a_q b_q`, the products subtracted one by one in index
/// order: the triangular loops of the Gram factor and of its forward
/// substitution, whose length (0 to [`MAX_VARS`]) is the row's index.
/// Each length has a loop of its own, which the compiler unrolls: a
/// loop counter and its test per term cost as much as the term on these
/// short rows. The same operations in the same order as the plain loop,
/// so the same bits.
#[inline(always)]
fn minus_dot<T: RealField + Copy>(s: T, a: &Vector<T>, b: &Vector<T>, len: usize) -> T {
    match len {
        0 => s,
        1 => minus_dot_fixed::<T, 1>(s, a, b),
        2 => minus_dot_fixed::<T, 2>(s, a, b),
        3 => minus_dot_fixed::<T, 3>(s, a, b),
        4 => minus_dot_fixed::<T, 4>(s, a, b),
        5 => minus_dot_fixed::<T, 5>(s, a, b),
        _ => minus_dot_fixed::<T, MAX_VARS>(s, a, b),
    }
}

/// [`minus_dot`] of the first `N <= MAX_VARS` entries.
#[inline(always)]
fn minus_dot_fixed<T: RealField + Copy, const N: usize>(
    mut s: T,
    a: &Vector<T>,
    b: &Vector<T>,
) -> T {
    for q in 0..N.min(MAX_VARS) {
        s -= a[q] * b[q];
    }
    s
}

/// `s + Σ_{i<n} a_i b_i`, the products added one by one to `s` in index
/// order ([`dot`]'s two fixed sizes).
#[inline(always)]
fn plus_dot<T: RealField + Copy>(s: T, a: &Vector<T>, b: &Vector<T>, n: usize) -> T {
    match n {
        MAX_VARS => plus_dot_fixed::<T, MAX_VARS>(s, a, b),
        3 => plus_dot_fixed::<T, 3>(s, a, b),
        _ => {
            let mut s = s;
            for i in 0..n.min(MAX_VARS) {
                s += a[i] * b[i];
            }
            s
        }
    }
}

/// [`plus_dot`] of the first `N <= MAX_VARS` entries.
#[inline(always)]
fn plus_dot_fixed<T: RealField + Copy, const N: usize>(
    mut s: T,
    a: &Vector<T>,
    b: &Vector<T>,
) -> T {
    for i in 0..N.min(MAX_VARS) {
        s += a[i] * b[i];
    }
    s
}

/// `x_i += a y_i` for `i < n` ([`dot`]'s two fixed sizes). Each entry
/// takes one product and one sum, so accumulating a combination of rows
/// row by row (this, once per row) adds every entry's terms in the same
/// order as a sum over the rows per entry.
#[inline(always)]
fn add_scaled<T: RealField + Copy>(x: &mut Vector<T>, a: T, y: &Vector<T>, n: usize) {
    match n {
        MAX_VARS => add_scaled_fixed::<T, MAX_VARS>(x, a, y),
        3 => add_scaled_fixed::<T, 3>(x, a, y),
        _ => {
            for i in 0..n.min(MAX_VARS) {
                x[i] += a * y[i];
            }
        }
    }
}

/// [`add_scaled`] of the first `N <= MAX_VARS` entries.
#[inline(always)]
fn add_scaled_fixed<T: RealField + Copy, const N: usize>(x: &mut Vector<T>, a: T, y: &Vector<T>) {
    for i in 0..N.min(MAX_VARS) {
        x[i] += a * y[i];
    }
}

impl<T: RealField + Copy> Default for ActiveSetQp<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: RealField + Copy> ActiveSetQp<T> {
    /// An empty QP (no variables; set the Hessian first).
    pub fn new() -> Self {
        let z = T::zero();
        Self {
            n: 0,
            m: 0,
            hessian: [[z; MAX_VARS]; MAX_VARS],
            chol_inv: [[z; MAX_VARS]; MAX_VARS],
            diagonal: true,
            linear: [z; MAX_VARS],
            normals: [[z; MAX_VARS]; MAX_ROWS],
            bounds: [z; MAX_ROWS],
            ids: [0; MAX_ROWS],
            bound_of: [NOT_A_BOUND; MAX_ROWS],
            d: [[z; MAX_VARS]; MAX_ROWS],
            d_norm2: [z; MAX_ROWS],
            cap: u32::MAX,
            gram: [[z; MAX_VARS]; MAX_VARS],
            gram_rows: [0; MAX_VARS],
            gram_k: 0,
            gram_inv_diag: [z; MAX_VARS],
        }
    }

    /// Sets the Hessian: the leading `n × n` block of `p` (symmetric
    /// positive definite), factored once. Clears the rows.
    pub fn set_hessian(
        &mut self,
        p: &[Vector<T>; MAX_VARS],
        n: usize,
    ) -> Result<(), DenseFailure<T>> {
        if n > MAX_VARS {
            return Err(DenseFailure::Capacity {
                requested: n,
                capacity: MAX_VARS,
            });
        }
        let z = T::zero();
        let mut l = [[z; MAX_VARS]; MAX_VARS];
        for i in 0..n {
            for j in 0..n {
                if !p[i][j].is_finite() {
                    return Err(DenseFailure::NonFinite { value: p[i][j] });
                }
            }
        }
        for j in 0..n {
            let mut diag = p[j][j];
            for k in 0..j {
                diag -= l[j][k] * l[j][k];
            }
            if !(diag > z) {
                return Err(DenseFailure::NotPositiveDefinite { pivot: diag });
            }
            let ljj = diag.sqrt();
            l[j][j] = ljj;
            for i in j + 1..n {
                let mut v = p[i][j];
                for k in 0..j {
                    v -= l[i][k] * l[j][k];
                }
                l[i][j] = v / ljj;
            }
        }
        // L⁻¹ column by column: L (L⁻¹ e_c) = e_c by forward substitution.
        let mut inv = [[z; MAX_VARS]; MAX_VARS];
        for c in 0..n {
            for i in c..n {
                let mut v = if i == c { T::one() } else { z };
                for k in c..i {
                    v -= l[i][k] * inv[k][c];
                }
                inv[i][c] = v / l[i][i];
            }
        }
        self.n = n;
        self.m = 0;
        self.hessian = *p;
        self.chol_inv = inv;
        self.diagonal = (0..n).all(|i| (0..n).all(|j| i == j || p[i][j] == z));
        Ok(())
    }

    /// Sets `c` (its first `n` entries are used).
    pub fn set_linear(&mut self, c: &[T]) -> Result<(), DenseFailure<T>> {
        if c.len() < self.n {
            return Err(DenseFailure::Capacity {
                requested: self.n,
                capacity: c.len(),
            });
        }
        for i in 0..self.n {
            if !c[i].is_finite() {
                return Err(DenseFailure::NonFinite { value: c[i] });
            }
            self.linear[i] = c[i];
        }
        Ok(())
    }

    /// Removes every row.
    pub fn clear_rows(&mut self) {
        self.m = 0;
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.m
    }

    /// Number of variables.
    pub fn vars(&self) -> usize {
        self.n
    }

    /// Caps the iterations of a solve (module doc, "Why the iteration cap
    /// is enough"; [`super::iteration_bound`]).
    pub fn set_iteration_cap(&mut self, cap: u32) {
        self.cap = cap;
    }

    /// Adds the row `normalᵀ x <= bound` (the first `n` entries of
    /// `normal`), named `id` for warm starts.
    pub fn push_row(&mut self, normal: &[T], bound: T, id: u16) -> Result<(), DenseFailure<T>> {
        if self.m == MAX_ROWS {
            return Err(DenseFailure::Capacity {
                requested: MAX_ROWS + 1,
                capacity: MAX_ROWS,
            });
        }
        if normal.len() < self.n {
            return Err(DenseFailure::Capacity {
                requested: self.n,
                capacity: normal.len(),
            });
        }
        if !bound.is_finite() {
            return Err(DenseFailure::NonFinite { value: bound });
        }
        let r = self.m.min(MAX_ROWS - 1);
        let n = self.n.min(MAX_VARS);
        let mut bound_of = NOT_A_BOUND;
        let mut nonzero = 0;
        let mut row = [T::zero(); MAX_VARS];
        for (i, (entry, &v)) in row.iter_mut().zip(&normal[..n]).enumerate() {
            if !v.is_finite() {
                return Err(DenseFailure::NonFinite { value: v });
            }
            if v != T::zero() {
                nonzero += 1;
                bound_of = i as u8;
            }
            *entry = v;
        }
        self.normals[r] = row;
        self.bounds[r] = bound;
        self.ids[r] = id;
        self.bound_of[r] = if nonzero == 1 { bound_of } else { NOT_A_BOUND };
        self.m += 1;
        Ok(())
    }

    /// `L⁻¹ v`.
    fn forward(&self, v: &Vector<T>) -> Vector<T> {
        let n = self.n.min(MAX_VARS);
        let mut y = [T::zero(); MAX_VARS];
        if self.diagonal {
            for i in 0..n {
                y[i] = self.chol_inv[i][i] * v[i];
            }
            return y;
        }
        for i in 0..n {
            let mut s = T::zero();
            for k in 0..=i {
                s += self.chol_inv[i][k] * v[k];
            }
            y[i] = s;
        }
        y
    }

    /// `L⁻ᵀ v`.
    fn backward(&self, v: &Vector<T>) -> Vector<T> {
        let n = self.n.min(MAX_VARS);
        let mut y = [T::zero(); MAX_VARS];
        if self.diagonal {
            for i in 0..n {
                y[i] = self.chol_inv[i][i] * v[i];
            }
            return y;
        }
        for i in 0..n {
            let mut s = T::zero();
            for k in i..n {
                s += self.chol_inv[k][i] * v[k];
            }
            y[i] = s;
        }
        y
    }

    /// Solves `(D_A D_Aᵀ) y = rhs` by Cholesky; `None` if a pivot is at or
    /// below the dependence threshold (the rows are dependent).
    ///
    /// Row `i` of the factor depends only on the active rows `0..=i`, so
    /// the factor of the last call is kept and only the rows after the
    /// longest common prefix of the two active sets are formed again (an
    /// added row costs one new row, a partial step none); every entry is
    /// computed by the same formula in the same order as a full
    /// factorisation, so the result is bit for bit the same. The
    /// substitutions multiply by the pivots' reciprocals
    /// (`gram_inv_diag`) instead of dividing: on `apm bench-step`, 10
    /// interleaved pairs of binaries, p99 4,059 → 3,905 ns (lower in 8 of
    /// 10); the point moves by round-off only, and the verification
    /// bounds it as before.
    fn gram_solve(
        &mut self,
        a: &Active<T>,
        rhs: &Vector<T>,
        tol: &Tolerances<T>,
    ) -> Option<Vector<T>> {
        let (k, n) = (a.k.min(MAX_VARS), self.n.min(MAX_VARS));
        let z = T::zero();
        let mut first = 0;
        while first < k.min(self.gram_k) && self.gram_rows[first] == a.rows[first] {
            first += 1;
        }
        let l = &mut self.gram;
        for i in first..k {
            let di = &self.d[a.rows[i]];
            for j in 0..i {
                let v = minus_dot(dot(di, &self.d[a.rows[j]], n), &l[i], &l[j], j);
                l[i][j] = v / l[j][j];
            }
            // `‖d_i‖²`, formed by the same dot at the start of the solve.
            let scale = self.d_norm2[a.rows[i]];
            let diag = minus_dot(scale, &l[i], &l[i], i);
            if !(diag > tol.dependence * scale) {
                self.gram_k = i;
                return None;
            }
            l[i][i] = diag.sqrt();
            self.gram_inv_diag[i] = T::one() / l[i][i];
            self.gram_rows[i] = a.rows[i];
        }
        self.gram_k = k;
        let mut y = [z; MAX_VARS];
        for i in 0..k {
            y[i] = minus_dot(rhs[i], &l[i], &y, i) * self.gram_inv_diag[i];
        }
        for i in (0..k).rev() {
            let mut s = y[i];
            for q in i + 1..k {
                s -= l[q][i] * y[q];
            }
            y[i] = s * self.gram_inv_diag[i];
        }
        Some(y)
    }

    /// The equality-constrained minimiser on `a`'s rows: writes `a.u` and
    /// returns `w`; `None` if the rows are dependent.
    fn equality(
        &mut self,
        a: &mut Active<T>,
        w0: &Vector<T>,
        tol: &Tolerances<T>,
    ) -> Option<Vector<T>> {
        let n = self.n.min(MAX_VARS);
        let mut rhs = [T::zero(); MAX_VARS];
        for j in 0..a.k.min(MAX_VARS) {
            let r = a.rows[j];
            rhs[j] = dot(&self.d[r], w0, n) - self.bounds[r];
        }
        let u = self.gram_solve(a, &rhs, tol)?;
        let mut w = *w0;
        for j in 0..a.k.min(MAX_VARS) {
            a.u[j] = u[j];
            // `x − p` is `x + (−p)` exactly.
            add_scaled(&mut w, -u[j], &self.d[a.rows[j]], n);
        }
        Some(w)
    }

    /// Solves the QP from the rows named in `warm` (module doc, "Warm
    /// start"), to a point whose KKT residual is at most `tol.kkt`.
    pub fn solve(
        &mut self,
        warm: &[u16],
        tol: &Tolerances<T>,
    ) -> Result<ArmSolution<T>, DenseFailure<T>> {
        let (n, m) = (self.n.min(MAX_VARS), self.m.min(MAX_ROWS));
        let z = T::zero();
        self.gram_k = 0;
        for r in 0..m {
            self.d[r] = self.forward(&self.normals[r]);
            self.d_norm2[r] = dot(&self.d[r], &self.d[r], n);
        }
        let mut w0 = self.forward(&self.linear);
        for v in w0.iter_mut() {
            *v = -*v;
        }
        // Box first: with P diagonal the minimiser subject to the rows that
        // bound one variable each is w₀ clamped into their box. Where that
        // point satisfies every other row too, it is the QP's minimiser (a
        // relaxation's minimiser that is feasible) and the solve takes no
        // iteration; otherwise the method starts from the warm start.
        if self.diagonal {
            if let Some((w, a)) = self.box_point(&w0, tol) {
                if let Ok(solution) = self.finish(&w, &a, 0, tol) {
                    return Ok(solution);
                }
            }
        }
        let (mut w, mut a) = self.warm_start(warm, &w0, tol);
        let mut iterations = 0u32;
        loop {
            // The most violated row (per unit norm in w).
            let mut p = None;
            let mut worst = tol.feasibility;
            // The active rows as a mask (rows < MAX_ROWS <= 32).
            let mut active = 0u32;
            for &r in &a.rows[..a.k] {
                active |= 1 << r;
            }
            for r in 0..m {
                if active & (1 << r) != 0 {
                    continue;
                }
                let v = dot(&self.d[r], &w, n) - self.bounds[r];
                // Per unit norm; the square root only for a violated row.
                if !(v > worst) {
                    continue;
                }
                let v = if self.d_norm2[r] > z {
                    v / self.d_norm2[r].sqrt()
                } else {
                    v
                };
                if v > worst {
                    worst = v;
                    p = Some(r);
                }
            }
            let Some(p) = p else { break };
            let dp = self.d[p];
            let mut tp = z;
            loop {
                iterations += 1;
                if iterations > self.cap {
                    return Err(DenseFailure::IterationCap {
                        iterations: self.cap,
                    });
                }
                // r = −S⁻¹ D_A d_p, z = −(d_p + D_Aᵀ r).
                let mut rhs = [z; MAX_VARS];
                for j in 0..a.k.min(MAX_VARS) {
                    rhs[j] = dot(&self.d[a.rows[j]], &dp, n);
                }
                let y = if a.k == 0 {
                    [z; MAX_VARS]
                } else {
                    self.gram_solve(&a, &rhs, tol)
                        .ok_or(DenseFailure::Inconsistent { row: self.ids[p] })?
                };
                // Row by row: each entry's terms in the order of the sum
                // over j (add_scaled).
                let mut step = [z; MAX_VARS];
                for i in 0..n {
                    step[i] = -dp[i];
                }
                for j in 0..a.k.min(MAX_VARS) {
                    add_scaled(&mut step, y[j], &self.d[a.rows[j]], n);
                }
                let zz = dot(&step, &step, n);
                let vp = dot(&dp, &w, n) - self.bounds[p];
                let dpp = self.d_norm2[p];
                let t_full = if zz > tol.dependence * dpp {
                    Some(max_num(vp, z) / zz)
                } else {
                    None
                };
                // Partial step: the first multiplier to reach zero (r = −y).
                let mut t_part = None;
                let mut drop = 0;
                for j in 0..a.k.min(MAX_VARS) {
                    let rj = -y[j];
                    if rj < z {
                        let t = -a.u[j] / rj;
                        if t_part.is_none_or(|b| t < b) {
                            t_part = Some(t);
                            drop = j;
                        }
                    }
                }
                let (t, full) = match (t_full, t_part) {
                    (None, None) => return Err(DenseFailure::Inconsistent { row: self.ids[p] }),
                    (Some(f), None) => (f, true),
                    (None, Some(d)) => (d, false),
                    (Some(f), Some(d)) => {
                        if f <= d {
                            (f, true)
                        } else {
                            (d, false)
                        }
                    }
                };
                let t = max_num(t, z);
                add_scaled(&mut w, t, &step, n);
                for j in 0..a.k.min(MAX_VARS) {
                    a.u[j] -= t * y[j];
                }
                tp += t;
                if full {
                    a.rows[a.k] = p;
                    a.u[a.k] = tp;
                    a.k += 1;
                    break;
                }
                a.remove(drop);
            }
        }
        if iterations > 0 {
            // Refresh the point from its final active set (the steps'
            // round-off), keeping it if the multipliers stay non-negative.
            let mut fresh = a;
            if let Some(wf) = self.equality(&mut fresh, &w0, tol) {
                if fresh.u[..fresh.k].iter().all(|&u| u >= z) {
                    a = fresh;
                    w = wf;
                }
            }
        }
        self.finish(&w, &a, iterations, tol)
    }

    /// The start from the rows named in `warm` (module doc, "Warm
    /// start"): those present and independent, then the most negative
    /// multiplier dropped until none is negative.
    fn warm_start(
        &mut self,
        warm: &[u16],
        w0: &Vector<T>,
        tol: &Tolerances<T>,
    ) -> (Vector<T>, Active<T>) {
        let (n, m) = (self.n.min(MAX_VARS), self.m.min(MAX_ROWS));
        let z = T::zero();
        let mut a = Active::empty();
        for &id in warm {
            if a.k == n {
                break;
            }
            if let Some(r) = (0..m).find(|&r| self.ids[r] == id) {
                if !a.contains(r) && self.d_norm2[r] > z {
                    a.rows[a.k] = r;
                    a.k += 1;
                }
            }
        }
        let w = loop {
            let Some(w) = self.equality(&mut a, w0, tol) else {
                // Dependent rows (the data moved): keep an independent
                // subset, in the order given, and solve again.
                let all = a;
                a.k = 0;
                for j in 0..all.k {
                    a.rows[a.k] = all.rows[j];
                    a.k += 1;
                    if self.gram_solve(&a, &[z; MAX_VARS], tol).is_none() {
                        a.k -= 1;
                    }
                }
                continue;
            };
            let mut worst = None;
            let mut value = z;
            for j in 0..a.k.min(MAX_VARS) {
                if a.u[j] < value {
                    value = a.u[j];
                    worst = Some(j);
                }
            }
            match worst {
                Some(j) => a.remove(j),
                None => break w,
            }
        };
        (w, a)
    }

    /// The minimiser in w subject to the rows that bound one variable
    /// each (w₀ clamped into the tightest bounds), with its active rows and
    /// their multipliers, if it satisfies every row (to the feasibility
    /// tolerance of the method's own test); `None` otherwise, or if a
    /// variable's bounds cross.
    ///
    /// In w the objective is `½ ‖w − w₀‖²`, so stationarity along a
    /// clamped variable `j` is `w_j − w₀_j + u d_rj = 0`: the multiplier
    /// `u = (w₀_j − w_j) / d_rj` of its binding row `r`, positive by the
    /// side it clamps.
    fn box_point(&self, w0: &Vector<T>, tol: &Tolerances<T>) -> Option<(Vector<T>, Active<T>)> {
        let (n, m) = (self.n.min(MAX_VARS), self.m.min(MAX_ROWS));
        let z = T::zero();
        let mut lower: [Option<(T, usize)>; MAX_VARS] = [None; MAX_VARS];
        let mut upper: [Option<(T, usize)>; MAX_VARS] = [None; MAX_VARS];
        for r in 0..m {
            let j = usize::from(self.bound_of[r]);
            if j >= n {
                continue;
            }
            let dj = self.d[r][j];
            let b = self.bounds[r] / dj;
            if dj > z {
                if upper[j].is_none_or(|(v, _)| b < v) {
                    upper[j] = Some((b, r));
                }
            } else if dj < z && lower[j].is_none_or(|(v, _)| b > v) {
                lower[j] = Some((b, r));
            }
        }
        let mut w = *w0;
        let mut a = Active {
            rows: [0; MAX_VARS],
            u: [z; MAX_VARS],
            k: 0,
        };
        for j in 0..n {
            if let (Some((l, _)), Some((h, _))) = (lower[j], upper[j]) {
                if !(l <= h) {
                    return None;
                }
            }
            let clamp = match (lower[j], upper[j]) {
                (Some((l, r)), _) if w0[j] < l => Some((l, r)),
                (_, Some((h, r))) if w0[j] > h => Some((h, r)),
                _ => None,
            };
            if let Some((bound, r)) = clamp {
                w[j] = bound;
                a.rows[a.k] = r;
                a.u[a.k] = (w0[j] - bound) / self.d[r][j];
                a.k += 1;
            }
        }
        // Last rows first: callers push the box rows first, so a row that
        // the box point violates tends to come late, and the first one
        // found ends the check.
        for r in (0..m).rev() {
            // Every bound row holds at the clamped point (the finish
            // verifies it with the rest).
            if self.bound_of[r] != NOT_A_BOUND {
                continue;
            }
            let v = dot(&self.d[r], &w, n) - self.bounds[r];
            if v > z && v > tol.feasibility * self.d_norm2[r].sqrt() {
                return None;
            }
        }
        Some((w, a))
    }

    /// x from w, and the verification (module doc, "Verification").
    fn finish(
        &self,
        w: &Vector<T>,
        a: &Active<T>,
        iterations: u32,
        tol: &Tolerances<T>,
    ) -> Result<ArmSolution<T>, DenseFailure<T>> {
        let (n, m) = (self.n.min(MAX_VARS), self.m.min(MAX_ROWS));
        let z = T::zero();
        let x = self.backward(w);
        // Stationarity P x + c + Σ u_j n_j.
        // Entry by entry c_i, then P's terms, then the rows' (row by row,
        // add_scaled: the same order).
        let mut g = [z; MAX_VARS];
        for i in 0..n {
            g[i] = plus_dot(self.linear[i], &self.hessian[i], &x, n);
        }
        for j in 0..a.k.min(MAX_VARS) {
            add_scaled(&mut g, a.u[j], &self.normals[a.rows[j]], n);
        }
        let mut stat = z;
        for gi in &g[..n] {
            stat = max_num(stat, gi.abs());
        }
        let mut primal = z;
        for r in 0..m {
            let v = dot(&self.normals[r], &x, n) - self.bounds[r];
            if v > primal {
                let norm = dot(&self.normals[r], &self.normals[r], n).sqrt();
                primal = max_num(primal, if norm > z { v / norm } else { v });
            }
        }
        let mut dual = z;
        let mut comp = z;
        let mut out = ArmSolution {
            x,
            active: [0; MAX_VARS],
            multipliers: [z; MAX_VARS],
            n_active: a.k,
            iterations,
            kkt_residual: z,
        };
        for j in 0..a.k.min(MAX_VARS) {
            let r = a.rows[j];
            dual = max_num(dual, -a.u[j]);
            let slack = dot(&self.normals[r], &x, n) - self.bounds[r];
            comp = max_num(comp, (a.u[j] * slack).abs());
            out.active[j] = self.ids[r];
            out.multipliers[j] = a.u[j];
        }
        let residual = max_num(max_num(max_num(stat, primal), dual), comp);
        out.kkt_residual = residual;
        if !(residual <= tol.kkt) {
            return Err(DenseFailure::Kkt { residual });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn qp(p: [[f64; 2]; 2], c: [f64; 2]) -> ActiveSetQp<f64> {
        let mut h = [[0.0; MAX_VARS]; MAX_VARS];
        for i in 0..2 {
            for j in 0..2 {
                h[i][j] = p[i][j];
            }
        }
        let mut q = ActiveSetQp::new();
        q.set_hessian(&h, 2).unwrap();
        q.set_linear(&c).unwrap();
        q
    }

    #[test]
    fn box_projection_is_exact() {
        // min ½‖x − (2, −3)‖² over [−1, 1]²: x = (1, −1), multipliers (1, 2).
        let mut q = qp([[1.0, 0.0], [0.0, 1.0]], [-2.0, 3.0]);
        q.push_row(&[1.0, 0.0], 1.0, 0).unwrap();
        q.push_row(&[-1.0, 0.0], 1.0, 1).unwrap();
        q.push_row(&[0.0, 1.0], 1.0, 2).unwrap();
        q.push_row(&[0.0, -1.0], 1.0, 3).unwrap();
        let tol = Tolerances::default();
        let s = q.solve(&[], &tol).unwrap();
        assert_eq!((s.x[0], s.x[1]), (1.0, -1.0));
        // The box point, in closed form: no iteration, an exact residual.
        assert_eq!((s.iterations, s.kkt_residual), (0, 0.0));
        assert_eq!(s.n_active, 2);
        let mut got = [
            (s.active[0], s.multipliers[0]),
            (s.active[1], s.multipliers[1]),
        ];
        got.sort_by_key(|g| g.0);
        assert_eq!(got, [(0, 1.0), (3, 2.0)]);
        // Warm from the answer: no iteration.
        let again = q.solve(&[0, 3], &tol).unwrap();
        assert_eq!(again.iterations, 0);
        assert_eq!(again.x, s.x);
    }

    /// The box-first start against the method alone (the diagonal mark
    /// cleared, so the same QP goes through the warm start and the
    /// iterations): on random diagonal QPs with bounds on some variables
    /// and coupled rows, the same minimiser (to 1e-12) and active rows, and
    /// no iteration wherever the box point is feasible.
    #[test]
    fn box_first_is_the_method_s_answer() {
        let mut rng = apm_core::rng::Rng::new(0x9e37_79b9_7f4a_7c15);
        let mut next = || 2.0 * rng.uniform() - 1.0;
        let tol = Tolerances::default();
        let (mut box_solved, mut iterated) = (0, 0);
        for case in 0..2000 {
            let n = 2 + case % 5;
            let mut h = [[0.0; MAX_VARS]; MAX_VARS];
            for (i, row) in h.iter_mut().enumerate().take(n) {
                row[i] = 1.0 + 4.0 * (0.5 + 0.5 * next());
            }
            let c: Vec<f64> = (0..n).map(|_| 3.0 * next()).collect();
            let mut q = ActiveSetQp::new();
            q.set_hessian(&h, n).unwrap();
            q.set_linear(&c).unwrap();
            let mut id = 0;
            for j in 0..n {
                // A box side on most variables, both sides on some.
                let mut e = [0.0; MAX_VARS];
                if next() > -0.6 {
                    e[j] = 1.0 + next().abs();
                    q.push_row(&e, 0.5 + next().abs(), id).unwrap();
                    id += 1;
                }
                if next() > 0.0 {
                    e[j] = -(1.0 + next().abs());
                    q.push_row(&e, 0.5 + next().abs(), id).unwrap();
                    id += 1;
                }
            }
            for _ in 0..case % 3 {
                let normal: Vec<f64> = (0..n).map(|_| next()).collect();
                q.push_row(&normal, 0.3 + next().abs(), id).unwrap();
                id += 1;
            }
            let fast = q.solve(&[], &tol).unwrap();
            let mut slow_qp = q.clone();
            slow_qp.diagonal = false;
            let slow = slow_qp.solve(&[], &tol).unwrap();
            for i in 0..n {
                assert!(
                    (fast.x[i] - slow.x[i]).abs() <= 1e-12,
                    "case {case}: x[{i}] {} vs {}",
                    fast.x[i],
                    slow.x[i]
                );
            }
            let sorted = |s: &ArmSolution<f64>| {
                let mut ids = s.active[..s.n_active].to_vec();
                ids.sort_unstable();
                ids
            };
            assert_eq!(sorted(&fast), sorted(&slow), "case {case}");
            if fast.iterations == 0 {
                box_solved += 1;
            } else {
                iterated += 1;
                assert!(fast.iterations <= slow.iterations + n as u32, "case {case}");
            }
        }
        assert!(
            box_solved > 500 && iterated > 200,
            "{box_solved} {iterated}"
        );
    }

    #[test]
    fn coupled_hessian_drops_a_row() {
        // min ½ xᵀ P x + cᵀx, P = [[2, 1], [1, 2]], c = (−1, 3), x1 <= 0,
        // x2 <= 0, warm-started from both rows: x2's multiplier is
        // negative there and is dropped.
        let mut q = qp([[2.0, 1.0], [1.0, 2.0]], [-1.0, 3.0]);
        q.push_row(&[1.0, 0.0], 0.0, 7).unwrap();
        q.push_row(&[0.0, 1.0], 0.0, 8).unwrap();
        let s = q.solve(&[7, 8], &Tolerances::default()).unwrap();
        // Unconstrained minimiser: P⁻¹ (1, −3) = (5/3, −7/3); x1 <= 0 binds:
        // x1 = 0, 2 x2 = −3 → x2 = −1.5 (free, < 0), u1 = −(2·0 + 1·(−1.5) − 1) = 2.5.
        assert!((s.x[0] - 0.0).abs() < 1e-15 && (s.x[1] + 1.5).abs() < 1e-15);
        assert_eq!(&s.active[..s.n_active], &[7]);
        assert!((s.multipliers[0] - 2.5).abs() < 1e-14);
        assert!(s.kkt_residual <= 1e-14);
    }

    #[test]
    fn kept_gram_factor_is_bit_identical_to_a_fresh_one() {
        // Six random rows in five variables; pairs of active sets sharing a
        // prefix (an added row, a dropped row, a reordered tail).
        let mut rng = apm_core::rng::Rng::new(0x2545_f491_4f6c_dd1d);
        let mut next = || 2.0 * rng.uniform() - 1.0;
        let n = 5;
        let mut h = [[0.0; MAX_VARS]; MAX_VARS];
        for i in 0..n {
            h[i][i] = 2.0 + next();
            if i > 0 {
                h[i][i - 1] = 0.3 * next();
                h[i - 1][i] = h[i][i - 1];
            }
        }
        let mut q = ActiveSetQp::new();
        q.set_hessian(&h, n).unwrap();
        for r in 0..6 {
            let normal: Vec<f64> = (0..n).map(|_| next()).collect();
            q.push_row(&normal, 1.0, r).unwrap();
        }
        for r in 0..q.m {
            q.d[r] = q.forward(&q.normals[r]);
            q.d_norm2[r] = dot(&q.d[r], &q.d[r], n);
        }
        let tol = Tolerances::default();
        let set = |rows: &[usize]| {
            let mut a = Active {
                rows: [0; MAX_VARS],
                u: [0.0; MAX_VARS],
                k: rows.len(),
            };
            a.rows[..rows.len()].copy_from_slice(rows);
            a
        };
        let rhs = [0.7, -1.1, 0.4, 2.0, -0.3, 0.0];
        let pairs: [(&[usize], &[usize]); 4] = [
            (&[0, 2], &[0, 2, 4]),
            (&[0, 2, 4], &[0, 4]),
            (&[1, 3, 5], &[1, 5, 3]),
            (&[0, 1, 2, 3, 4], &[0, 1]),
        ];
        for (before, after) in pairs {
            q.gram_k = 0;
            q.gram_solve(&set(before), &rhs, &tol).unwrap();
            let kept = q.gram_solve(&set(after), &rhs, &tol).unwrap();
            q.gram_k = 0;
            let fresh = q.gram_solve(&set(after), &rhs, &tol).unwrap();
            assert_eq!(kept, fresh, "{before:?} then {after:?}");
            assert!(kept[..after.len()]
                .iter()
                .all(|v| v.is_finite() && *v != 0.0));
        }
    }

    #[test]
    fn inconsistent_rows_are_reported() {
        let mut q = qp([[1.0, 0.0], [0.0, 1.0]], [0.0, 0.0]);
        q.push_row(&[1.0, 0.0], -1.0, 0).unwrap();
        q.push_row(&[-1.0, 0.0], -1.0, 1).unwrap();
        assert!(matches!(
            q.solve(&[], &Tolerances::default()),
            Err(DenseFailure::Inconsistent { .. })
        ));
    }

    #[test]
    fn cap_ends_the_solve() {
        // Two coupled rows (no box point), both violated at (2, −3).
        let mut q = qp([[1.0, 0.0], [0.0, 1.0]], [-2.0, 3.0]);
        q.push_row(&[1.0, 0.5], 0.0, 0).unwrap();
        q.push_row(&[0.5, -1.0], 0.0, 1).unwrap();
        assert!(q.solve(&[], &Tolerances::default()).unwrap().iterations >= 2);
        q.set_iteration_cap(1);
        assert_eq!(
            q.solve(&[], &Tolerances::default()),
            Err(DenseFailure::IterationCap { iterations: 1 })
        );
    }

    #[test]
    fn bad_input_is_refused() {
        let mut q = ActiveSetQp::<f64>::new();
        let mut h = [[0.0; MAX_VARS]; MAX_VARS];
        h[0][0] = -1.0;
        assert_eq!(
            q.set_hessian(&h, 1),
            Err(DenseFailure::NotPositiveDefinite { pivot: -1.0 })
        );
        assert!(matches!(
            q.set_hessian(&h, 7),
            Err(DenseFailure::Capacity { requested: 7, .. })
        ));
        h[0][0] = 1.0;
        q.set_hessian(&h, 1).unwrap();
        assert!(matches!(
            q.push_row(&[f64::NAN], 0.0, 0),
            Err(DenseFailure::NonFinite { .. })
        ));
    }
}
