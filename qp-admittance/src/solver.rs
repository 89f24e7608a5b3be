//! The two back ends of [`crate::program::Program`]: Clarabel (interior
//! point; exact or polyhedral cones) and OSQP (ADMM; polyhedral cones,
//! warm-started). Each is built once from the program's pattern and then
//! only has its values rewritten: `q`, the arm rows of `A`, and the bounds.
//!
//! How a solve ended is a [`SolveReport`] or a [`SolveFailure`]; a failure is
//! never an error of the step, it sends the controller to its fallback.
//!
//! Allocation: OSQP's C solve does not use the Rust allocator, and the
//! Rust-side updates borrow preallocated buffers: an OSQP step counts zero
//! allocations. Clarabel's data updates are in place, but its `solve` still
//! makes one allocation per call (about 400 bytes, measured by the test
//! `qp_alloc`; from inside the solver, not from this crate).

use crate::program::{ConeModel, Program, N_VARS};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT,
    SolverStatus, SupportedConeT,
};
use std::borrow::Cow;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Clarabel's settings as the config carries them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClarabelSettings {
    /// Interior-point iteration limit.
    pub max_iter: u32,
    /// Absolute duality-gap tolerance (scaled objective).
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance.
    pub tol_gap_rel: f64,
    /// Primal and dual feasibility tolerance.
    pub tol_feas: f64,
    /// Exact cones (the default) or the polyhedral program.
    pub cones: ConeModel,
}

impl Default for ClarabelSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            tol_gap_abs: 1e-9,
            tol_gap_rel: 1e-9,
            tol_feas: 1e-9,
            cones: ConeModel::Exact,
        }
    }
}

/// OSQP's settings as the config carries them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OsqpSettings {
    /// ADMM iteration limit.
    pub max_iter: u32,
    /// Absolute tolerance.
    pub eps_abs: f64,
    /// Relative tolerance.
    pub eps_rel: f64,
    /// OSQP's own polish of the ADMM solution on its active set (exact to
    /// round-off when the active set is right). On by default: without it
    /// about one adversarial solve in ten misses the controller's verify
    /// tolerance at eps = 1e-5 (the crate's own polish then has no active
    /// set to work from).
    pub polish: bool,
    /// Initial ADMM step ρ.
    pub rho: f64,
    /// Let OSQP adapt ρ (refactorises when it changes).
    pub adaptive_rho: bool,
    /// Check termination every this many iterations (>= 1). OSQP's own
    /// default, 25, makes a warm-started solve take 25 iterations however
    /// close it starts; 1 lets it stop as soon as it has converged.
    pub check_termination: u32,
}

impl Default for OsqpSettings {
    fn default() -> Self {
        Self {
            max_iter: 4000,
            eps_abs: 1e-5,
            eps_rel: 1e-5,
            polish: true,
            rho: 0.1,
            adaptive_rho: true,
            check_termination: 1,
        }
    }
}

/// How a solve that produced a point ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveQuality {
    /// Converged to the requested tolerance.
    Solved,
    /// Converged to a reduced tolerance (Clarabel `AlmostSolved`, OSQP
    /// `SolvedInaccurate`); the controller still verifies the point.
    Inaccurate,
}

/// A solve that produced a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    /// Solved or inaccurate.
    pub quality: SolveQuality,
    /// Iterations taken.
    pub iterations: u32,
}

/// Why a solve produced no usable point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, thiserror::Error)]
pub enum SolveFailure {
    /// The solver reports the program infeasible (primal or dual).
    #[error("infeasible")]
    Infeasible,
    /// The iteration or time limit was reached.
    #[error("iteration limit")]
    IterationLimit,
    /// The solver stopped on a numerical error or lack of progress.
    #[error("numerical failure")]
    Numerical,
    /// The solver refused the data update.
    #[error("data update refused")]
    DataUpdate,
    /// The solution has a NaN or infinite entry.
    #[error("non-finite solution")]
    NonFinite,
    /// The solver panicked (caught; the step falls back).
    #[error("solver panicked")]
    Panicked,
    /// The data could not be written into the program.
    #[error("invalid program data")]
    Data,
    /// The point failed the controller's verification.
    #[error("verification failed")]
    Verification,
    /// The verified pose has no inverse kinematics.
    #[error("pose unreachable")]
    Unreachable,
    /// The arm could not be linearised at the previous pose.
    #[error("linearisation failed")]
    Linearisation,
}

impl SolveFailure {
    /// Every failure, in a fixed order (for counters).
    pub const ALL: [SolveFailure; 10] = [
        SolveFailure::Infeasible,
        SolveFailure::IterationLimit,
        SolveFailure::Numerical,
        SolveFailure::DataUpdate,
        SolveFailure::NonFinite,
        SolveFailure::Panicked,
        SolveFailure::Data,
        SolveFailure::Verification,
        SolveFailure::Unreachable,
        SolveFailure::Linearisation,
    ];

    /// Index into [`SolveFailure::ALL`].
    pub fn index(self) -> usize {
        SolveFailure::ALL
            .iter()
            .position(|f| *f == self)
            .unwrap_or(0)
    }
}

/// Why a back end could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SetupError {
    /// OSQP takes polyhedral cones only.
    #[error("OSQP needs the polyhedral cone model")]
    OsqpNeedsPolyhedral,
    /// The solver refused the problem or its settings.
    #[error("{solver} set-up failed: {reason}")]
    Solver {
        /// "clarabel" or "osqp".
        solver: &'static str,
        /// Its message.
        reason: String,
    },
}

/// Where a Clarabel row takes its bound from.
#[derive(Clone, Copy, Debug, PartialEq)]
enum BoundSource {
    Upper(usize),
    Lower(usize),
    Constant(f64),
}

/// Clarabel on the program: `A x + s = b`, `s ∈ K`. Each finite side of a
/// linear row becomes one nonnegative row (`u − a x >= 0`, `a x − l >= 0`),
/// then the second-order cones of the exact model follow.
pub struct ClarabelBackend {
    solver: DefaultSolver<f64>,
    /// For each nonzero of Clarabel's A: (program nonzero or usize::MAX, factor).
    a_map: Vec<(usize, f64)>,
    a_values: Vec<f64>,
    b_map: Vec<BoundSource>,
    b: Vec<f64>,
    q: Vec<f64>,
}

impl ClarabelBackend {
    /// Builds the solver on the program's present data (presolve off, so
    /// that data updates are allowed).
    pub fn new(program: &Program, settings: &ClarabelSettings) -> Result<Self, SetupError> {
        let err = |reason: String| SetupError::Solver {
            solver: "clarabel",
            reason,
        };
        let a = program.a();
        let rows = program.rows();
        // Clarabel row of each (program row, side).
        let mut b_map = Vec::new();
        let mut upper_row = vec![usize::MAX; rows.len()];
        let mut lower_row = vec![usize::MAX; rows.len()];
        for (r, row) in rows.iter().enumerate() {
            if row.upper.is_finite() {
                upper_row[r] = b_map.len();
                b_map.push(BoundSource::Upper(r));
            }
            if row.lower.is_finite() {
                lower_row[r] = b_map.len();
                b_map.push(BoundSource::Lower(r));
            }
        }
        let n_lin = b_map.len();
        let mut entries: Vec<(usize, usize, usize, f64)> = Vec::new(); // (col, row, src, factor)
        for c in 0..N_VARS {
            for k in a.colptr[c]..a.colptr[c + 1] {
                let r = a.rowval[k];
                if upper_row[r] != usize::MAX {
                    entries.push((c, upper_row[r], k, 1.0));
                }
                if lower_row[r] != usize::MAX {
                    entries.push((c, lower_row[r], k, -1.0));
                }
            }
        }
        let mut cones = vec![NonnegativeConeT(n_lin)];
        let e = program.column_scale();
        for soc in program.socs() {
            // s = (t0 + g·u, u_tail) = b − A x with u = e ⊙ x: head row b = t0,
            // A = −g e; tail rows b = 0, A = −e_i.
            let head = b_map.len();
            b_map.push(BoundSource::Constant(soc.head_constant));
            for (i, &g) in soc.head_thrust.iter().enumerate() {
                if g != 0.0 {
                    entries.push((i, head, usize::MAX, -g * e[i]));
                }
            }
            for &i in soc.tail {
                let r = b_map.len();
                b_map.push(BoundSource::Constant(0.0));
                entries.push((i, r, usize::MAX, -e[i]));
            }
            cones.push(SecondOrderConeT(1 + soc.tail.len()));
        }
        entries.sort_by_key(|e| (e.0, e.1));
        let m = b_map.len();
        let mut colptr = vec![0usize; N_VARS + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        let mut a_map = Vec::with_capacity(entries.len());
        for e in &entries {
            colptr[e.0 + 1] += 1;
            rowval.push(e.1);
            a_map.push((e.2, e.3));
        }
        for c in 0..N_VARS {
            colptr[c + 1] += colptr[c];
        }
        let mut backend = Self {
            solver: build_clarabel(
                program, settings, &colptr, &rowval, &a_map, &b_map, m, &cones,
            )
            .map_err(err)?,
            a_map,
            a_values: vec![0.0; entries.len()],
            b_map,
            b: vec![0.0; m],
            q: vec![0.0; N_VARS],
        };
        backend.fill(program);
        Ok(backend)
    }

    fn fill(&mut self, program: &Program) {
        fill_values(
            program,
            &self.a_map,
            &self.b_map,
            &mut self.a_values,
            &mut self.b,
        );
        self.q.copy_from_slice(program.q());
    }

    /// Writes the program's present data into the solver and solves; the
    /// point goes to `x` (scaled variables).
    pub fn solve(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
    ) -> Result<SolveReport, SolveFailure> {
        self.fill(program);
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            self.solver
                .update_q(&self.q)
                .map_err(|_| SolveFailure::DataUpdate)?;
            self.solver
                .update_A(&self.a_values)
                .map_err(|_| SolveFailure::DataUpdate)?;
            self.solver
                .update_b(&self.b)
                .map_err(|_| SolveFailure::DataUpdate)?;
            self.solver.solve();
            Ok::<(), SolveFailure>(())
        }));
        match outcome {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(SolveFailure::Panicked),
        }
        let sol = &self.solver.solution;
        let quality = match sol.status {
            SolverStatus::Solved => SolveQuality::Solved,
            SolverStatus::AlmostSolved => SolveQuality::Inaccurate,
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => return Err(SolveFailure::Infeasible),
            SolverStatus::MaxIterations | SolverStatus::MaxTime => {
                return Err(SolveFailure::IterationLimit)
            }
            _ => return Err(SolveFailure::Numerical),
        };
        if !sol.x.iter().all(|v| v.is_finite()) {
            return Err(SolveFailure::NonFinite);
        }
        x.copy_from_slice(&sol.x);
        Ok(SolveReport {
            quality,
            iterations: sol.iterations,
        })
    }
}

fn fill_values(
    program: &Program,
    a_map: &[(usize, f64)],
    b_map: &[BoundSource],
    a_values: &mut [f64],
    b: &mut [f64],
) {
    let nz = &program.a().nzval;
    for (v, &(src, factor)) in a_values.iter_mut().zip(a_map) {
        *v = if src == usize::MAX {
            factor
        } else {
            factor * nz[src]
        };
    }
    let rows = program.rows();
    for (v, src) in b.iter_mut().zip(b_map) {
        *v = match *src {
            BoundSource::Upper(r) => rows[r].upper,
            BoundSource::Lower(r) => -rows[r].lower,
            BoundSource::Constant(c) => c,
        };
    }
}

#[allow(clippy::too_many_arguments)]
fn build_clarabel(
    program: &Program,
    settings: &ClarabelSettings,
    colptr: &[usize],
    rowval: &[usize],
    a_map: &[(usize, f64)],
    b_map: &[BoundSource],
    m: usize,
    cones: &[SupportedConeT<f64>],
) -> Result<DefaultSolver<f64>, String> {
    let mut a_values = vec![0.0; a_map.len()];
    let mut b = vec![0.0; m];
    fill_values(program, a_map, b_map, &mut a_values, &mut b);
    let a = CscMatrix::new(m, N_VARS, colptr.to_vec(), rowval.to_vec(), a_values);
    let p = program.p();
    let p = CscMatrix::new(
        N_VARS,
        N_VARS,
        p.colptr.clone(),
        p.rowval.clone(),
        p.nzval.clone(),
    );
    let s = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(settings.max_iter)
        .tol_gap_abs(settings.tol_gap_abs)
        .tol_gap_rel(settings.tol_gap_rel)
        .tol_feas(settings.tol_feas)
        .build()
        .map_err(|e| e.to_string())?;
    let solver =
        DefaultSolver::new(&p, program.q(), &a, &b, cones, s).map_err(|e| e.to_string())?;
    if !solver.is_data_update_allowed() {
        return Err("Clarabel does not allow data updates for this problem".into());
    }
    Ok(solver)
}

/// `+∞` as OSQP spells it.
const OSQP_INFINITY: f64 = 1e30;

/// OSQP on the polyhedral program: `l <= A x <= u`, the program's rows as
/// they are, warm-started from the previous step's primal and dual point
/// (OSQP's `warm_start` setting keeps them in its workspace).
pub struct OsqpBackend {
    problem: osqp::Problem,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nrows: usize,
    l: Vec<f64>,
    u: Vec<f64>,
    y_zero: Vec<f64>,
    /// A's values as last sent: OSQP refactorises its KKT matrix on every
    /// `update_A`, so an unchanged A (the arm at rest) is not sent again.
    a_sent: Vec<f64>,
}

impl OsqpBackend {
    /// Builds the solver on the program's present data.
    pub fn new(program: &Program, settings: &OsqpSettings) -> Result<Self, SetupError> {
        if !program.socs().is_empty() {
            return Err(SetupError::OsqpNeedsPolyhedral);
        }
        let a = program.a();
        let mut backend = Self {
            problem: {
                let (l, u) = osqp_bounds(program);
                let p = program.p();
                let pm = osqp::CscMatrix {
                    nrows: N_VARS,
                    ncols: N_VARS,
                    indptr: Cow::Borrowed(&p.colptr),
                    indices: Cow::Borrowed(&p.rowval),
                    data: Cow::Borrowed(&p.nzval),
                };
                let am = osqp::CscMatrix {
                    nrows: a.nrows,
                    ncols: N_VARS,
                    indptr: Cow::Borrowed(&a.colptr),
                    indices: Cow::Borrowed(&a.rowval),
                    data: Cow::Borrowed(&a.nzval),
                };
                let s = osqp::Settings::default()
                    .verbose(false)
                    .max_iter(settings.max_iter)
                    .eps_abs(settings.eps_abs)
                    .eps_rel(settings.eps_rel)
                    .polish(settings.polish)
                    .rho(settings.rho)
                    .adaptive_rho(settings.adaptive_rho)
                    // A fixed interval: OSQP's default (0) adapts on a share of the
                    // measured set-up time, which makes solves depend on the clock.
                    .adaptive_rho_interval(Some(25))
                    .check_termination(Some(settings.check_termination.max(1)))
                    .warm_start(true);
                osqp::Problem::new(pm, program.q(), am, &l, &u, &s).map_err(|e| {
                    SetupError::Solver {
                        solver: "osqp",
                        reason: format!("{e:?}"),
                    }
                })?
            },
            colptr: a.colptr.clone(),
            rowval: a.rowval.clone(),
            nrows: a.nrows,
            l: vec![0.0; a.nrows],
            u: vec![0.0; a.nrows],
            y_zero: vec![0.0; a.nrows],
            a_sent: a.nzval.clone(),
        };
        backend.fill_bounds(program);
        Ok(backend)
    }

    fn fill_bounds(&mut self, program: &Program) {
        for ((l, u), row) in self.l.iter_mut().zip(self.u.iter_mut()).zip(program.rows()) {
            *l = row.lower.max(-OSQP_INFINITY);
            *u = row.upper.min(OSQP_INFINITY);
        }
    }

    /// Writes the program's present data into the solver and solves from
    /// the previous point; the result goes to `x` (scaled variables).
    pub fn solve(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
    ) -> Result<SolveReport, SolveFailure> {
        self.fill_bounds(program);
        if !self.l.iter().zip(&self.u).all(|(l, u)| l <= u) {
            return Err(SolveFailure::Data);
        }
        let a = osqp::CscMatrix {
            nrows: self.nrows,
            ncols: N_VARS,
            indptr: Cow::Borrowed(&self.colptr),
            indices: Cow::Borrowed(&self.rowval),
            data: Cow::Borrowed(&program.a().nzval),
        };
        let send_a = self.a_sent != program.a().nzval;
        if send_a {
            self.a_sent.copy_from_slice(&program.a().nzval);
        }
        let problem = &mut self.problem;
        let (l, u) = (&self.l, &self.u);
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            problem.update_lin_cost(program.q());
            if send_a {
                problem.update_A(a);
            }
            problem.update_bounds(l, u);
            let status = problem.solve();
            let iterations = status.iter();
            let (quality, sol) = match status {
                osqp::Status::Solved(s) => (SolveQuality::Solved, s),
                osqp::Status::SolvedInaccurate(s) => (SolveQuality::Inaccurate, s),
                osqp::Status::MaxIterationsReached(_) | osqp::Status::TimeLimitReached(_) => {
                    return Err(SolveFailure::IterationLimit)
                }
                osqp::Status::PrimalInfeasible(_)
                | osqp::Status::PrimalInfeasibleInaccurate(_)
                | osqp::Status::DualInfeasible(_)
                | osqp::Status::DualInfeasibleInaccurate(_) => {
                    return Err(SolveFailure::Infeasible)
                }
                _ => return Err(SolveFailure::Numerical),
            };
            let xs = sol.x();
            if xs.len() != N_VARS || !xs.iter().all(|v| v.is_finite()) {
                return Err(SolveFailure::NonFinite);
            }
            x.copy_from_slice(xs);
            Ok(SolveReport {
                quality,
                iterations,
            })
        }));
        outcome.unwrap_or(Err(SolveFailure::Panicked))
    }

    /// Warm-starts the next solve at `x` (scaled) with zero duals (after a
    /// reset or a fallback, when the stored point is stale).
    pub fn warm_start(&mut self, x: &[f64; N_VARS]) {
        let (problem, y) = (&mut self.problem, &self.y_zero);
        let _ = catch_unwind(AssertUnwindSafe(|| problem.warm_start(x, y)));
    }

    /// Number of linear rows.
    pub fn rows(&self) -> usize {
        self.nrows
    }
}

fn osqp_bounds(program: &Program) -> (Vec<f64>, Vec<f64>) {
    let l = program
        .rows()
        .iter()
        .map(|r| r.lower.max(-OSQP_INFINITY))
        .collect();
    let u = program
        .rows()
        .iter()
        .map(|r| r.upper.min(OSQP_INFINITY))
        .collect();
    (l, u)
}

/// The back end a controller runs (a config enum; `match` per step).
pub enum Backend {
    /// Clarabel.
    Clarabel(Box<ClarabelBackend>),
    /// OSQP.
    Osqp(Box<OsqpBackend>),
}

impl Backend {
    /// Solves the program's present data into `x`.
    #[inline]
    pub fn solve(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
    ) -> Result<SolveReport, SolveFailure> {
        match self {
            Backend::Clarabel(b) => b.solve(program, x),
            Backend::Osqp(b) => b.solve(program, x),
        }
    }

    /// Restarts the next solve from `x` (OSQP; Clarabel's interior point
    /// starts afresh every solve anyway).
    pub fn warm_start(&mut self, x: &[f64; N_VARS]) {
        if let Backend::Osqp(b) = self {
            b.warm_start(x);
        }
    }

    /// "clarabel" or "osqp".
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Clarabel(_) => "clarabel",
            Backend::Osqp(_) => "osqp",
        }
    }
}
