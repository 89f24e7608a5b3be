//! The back ends of [`crate::program::Program`] on Clarabel (interior
//! point; exact or polyhedral cones) and OSQP (ADMM; polyhedral cones,
//! warm-started), each a [`Backend`]; the dense solver's ([`DenseBackend`],
//! exact cones, `crate::dense`) is re-exported here, with the types of
//! `crate::backend`. Each builds one solver per [`Part`] of the program
//! (the thrust block, and the arm block with each combination of its row
//! groups: `crate::program`, "Reduction") once, and then only has its
//! values rewritten: `q`, the arm rows of `A`, and the bounds. A solve runs
//! the thrust part and the arm part the program's present
//! [`Program::arm_groups`] select (or only the blocks asked for).
//!
//! Allocation: OSQP's C solve does not use the Rust allocator, and the
//! Rust-side updates borrow preallocated buffers: an OSQP step counts zero
//! allocations. Clarabel's data updates are in place, but its `solve` still
//! makes one allocation per call (about 400 bytes, measured by the test
//! `qp_alloc`; from inside the solver, not from this crate).

use crate::backend::for_each_part;
pub use crate::backend::{Backend, Polished, SetupError, SolveFailure, SolveQuality, SolveReport};
pub use crate::dense_backend::{DenseBackend, DenseSettings};
use crate::program::{Blocks, ConeModel, Part, Program, N_VARS, THRUST};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT,
    SolverStatus, SupportedConeT, ZeroConeT,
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
    /// Clarabel's iterative refinement of each KKT solve. Off by default:
    /// the parts are a few variables and rows, their KKT systems well
    /// conditioned after equilibration, and the static regularisation
    /// (1e-8) it corrects for is far below what the crate's polish then
    /// makes exact; measured, the iterations, the active sets and every
    /// test are unchanged without it, at a fifth fewer instructions.
    /// Optional in a config file (configs written before it existed load),
    /// like every field added since.
    #[serde(default = "defaults::clarabel_iterative_refinement")]
    pub iterative_refinement: bool,
}

impl Default for ClarabelSettings {
    fn default() -> Self {
        Self {
            max_iter: 50,
            tol_gap_abs: 1e-9,
            tol_gap_rel: 1e-9,
            tol_feas: 1e-9,
            cones: ConeModel::Exact,
            iterative_refinement: false,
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
    /// round-off when the active set is right), on every solve. Off by
    /// default: it sets up and factors a reduced KKT system each time
    /// (about a third of a warm solve), and the crate's own polish
    /// (`Program::polish`) makes the solution exact whenever its active set
    /// is identified; see `polish_retry` for the others.
    pub polish: bool,
    /// When the crate's polish cannot make a solution exact (no consistent
    /// active set found) or it fails the controller's verification, solve
    /// the step's program again from where OSQP stopped, with OSQP's polish
    /// on (`OsqpBackend::resolve_polished`), before falling back or passing
    /// the ADMM point on. On by default: without it a few adversarial
    /// solves in a thousand miss the verify tolerance at eps = 1e-5.
    #[serde(default = "defaults::osqp_polish_retry")]
    pub polish_retry: bool,
    /// Initial ADMM step ρ.
    pub rho: f64,
    /// Let OSQP adapt ρ (refactorises when it changes).
    pub adaptive_rho: bool,
    /// Check termination every this many iterations (>= 1). OSQP's own
    /// default, 25, makes a warm-started solve take 25 iterations however
    /// close it starts; 1 lets it stop as soon as it has converged.
    pub check_termination: u32,
    /// Iterations between adaptations of ρ (>= 1; a fixed interval: OSQP's
    /// own default adapts on a share of the measured set-up time, which
    /// makes solves depend on the clock).
    #[serde(default = "defaults::osqp_adaptive_rho_interval")]
    pub adaptive_rho_interval: u32,
    /// Ruiz equilibration iterations (0: off).
    #[serde(default = "defaults::osqp_scaling")]
    pub scaling: u32,
    /// ADMM relaxation α in (0, 2).
    #[serde(default = "defaults::osqp_alpha")]
    pub alpha: f64,
    /// Start an arm solve that has only the pose rows (every other arm
    /// group dropped, `crate::program` "Reduction") from
    /// [`Program::arm_start`] (the desired pose clamped into the step's pose
    /// bounds, with the matching duals) instead of the previous solution:
    /// that point is the exact solution with a diagonal `W_q`, and close
    /// otherwise, however far the data moved since the last step. Arm parts
    /// with servo, closure or torque rows start from the previous solution
    /// (in the closed loop it is the better start when a load binds: the
    /// clamped start there took several times the iterations).
    #[serde(default = "defaults::osqp_clamped_start")]
    pub clamped_start: bool,
}

/// Defaults of the settings fields added after configs were first written
/// (a missing field takes its [`Default`] value).
mod defaults {
    use super::{ClarabelSettings, OsqpSettings};

    pub fn clarabel_iterative_refinement() -> bool {
        ClarabelSettings::default().iterative_refinement
    }
    pub fn osqp_polish_retry() -> bool {
        OsqpSettings::default().polish_retry
    }
    pub fn osqp_adaptive_rho_interval() -> u32 {
        OsqpSettings::default().adaptive_rho_interval
    }
    pub fn osqp_scaling() -> u32 {
        OsqpSettings::default().scaling
    }
    pub fn osqp_alpha() -> f64 {
        OsqpSettings::default().alpha
    }
    pub fn osqp_clamped_start() -> bool {
        OsqpSettings::default().clamped_start
    }
}

impl Default for OsqpSettings {
    fn default() -> Self {
        Self {
            max_iter: 4000,
            eps_abs: 1e-5,
            eps_rel: 1e-5,
            polish: false,
            polish_retry: true,
            rho: 0.1,
            adaptive_rho: true,
            check_termination: 1,
            adaptive_rho_interval: 25,
            scaling: 10,
            alpha: 1.6,
            clamped_start: true,
        }
    }
}

/// One part's matrices in the part's own indices (module doc).
struct PartPattern {
    /// Program columns of the part's variables.
    cols: Vec<usize>,
    /// Program rows of the part's linear rows.
    rows: Vec<usize>,
    /// Whether the program's cones belong to the part.
    socs: bool,
    /// Local index of each program column (`usize::MAX` if not in the part).
    col_local: [usize; N_VARS],
    /// A restricted to the part: column pointers, local rows, and the
    /// position of each entry in the program's `a.nzval`.
    a_colptr: Vec<usize>,
    a_rowval: Vec<usize>,
    a_src: Vec<usize>,
    /// P restricted to the part (constant).
    p_colptr: Vec<usize>,
    p_rowval: Vec<usize>,
    p_nzval: Vec<f64>,
}

impl PartPattern {
    fn new(program: &Program, part: Part) -> Self {
        let layout = program.part(part);
        let mut col_local = [usize::MAX; N_VARS];
        for (j, &c) in layout.cols.iter().enumerate() {
            col_local[c] = j;
        }
        let mut row_local = vec![usize::MAX; program.rows().len()];
        for (i, &r) in layout.rows.iter().enumerate() {
            row_local[r] = i;
        }
        let a = program.a();
        let p = program.p();
        let (mut a_colptr, mut a_rowval, mut a_src) = (vec![0], Vec::new(), Vec::new());
        let (mut p_colptr, mut p_rowval, mut p_nzval) = (vec![0], Vec::new(), Vec::new());
        for &c in &layout.cols {
            for k in a.colptr[c]..a.colptr[c + 1] {
                let r = row_local[a.rowval[k]];
                if r != usize::MAX {
                    a_rowval.push(r);
                    a_src.push(k);
                }
            }
            a_colptr.push(a_rowval.len());
            for k in p.colptr[c]..p.colptr[c + 1] {
                let r = col_local[p.rowval[k]];
                if r != usize::MAX {
                    p_rowval.push(r);
                    p_nzval.push(p.nzval[k]);
                }
            }
            p_colptr.push(p_rowval.len());
        }
        Self {
            cols: layout.cols,
            rows: layout.rows,
            socs: layout.socs,
            col_local,
            a_colptr,
            a_rowval,
            a_src,
            p_colptr,
            p_rowval,
            p_nzval,
        }
    }

    fn gather_q(&self, program: &Program, q: &mut [f64]) {
        for (v, &c) in q.iter_mut().zip(&self.cols) {
            *v = program.q()[c];
        }
    }

    /// Writes the part's solution `xs` into its columns of `x`; refuses
    /// one with a non-finite entry or of another length (`x` untouched).
    fn scatter_x(&self, xs: &[f64], x: &mut [f64; N_VARS]) -> Result<(), SolveFailure> {
        if xs.len() != self.cols.len() || !xs.iter().all(|v| v.is_finite()) {
            return Err(SolveFailure::NonFinite);
        }
        for (&c, &v) in self.cols.iter().zip(xs) {
            x[c] = v;
        }
        Ok(())
    }
}

/// Runs `call`, a call into a solver, with a panic caught as
/// [`SolveFailure::Panicked`].
fn guarded<R>(call: impl FnOnce() -> R) -> Result<R, SolveFailure> {
    catch_unwind(AssertUnwindSafe(call)).map_err(|_| SolveFailure::Panicked)
}

/// Where a Clarabel row takes its bound from.
#[derive(Clone, Copy, Debug, PartialEq)]
enum BoundSource {
    Upper(usize),
    Lower(usize),
    Constant(f64),
}

/// Clarabel on one part: `A x + s = b`, `s ∈ K`. Each finite side of a
/// linear row becomes one nonnegative row (`u − a x >= 0`, `a x − l >= 0`),
/// then the second-order cones of the exact model follow (thrust part).
struct ClarabelPart {
    solver: DefaultSolver<f64>,
    pattern: PartPattern,
    /// For each nonzero of Clarabel's A: (program nonzero or usize::MAX, factor).
    a_map: Vec<(usize, f64)>,
    a_values: Vec<f64>,
    b_map: Vec<BoundSource>,
    b: Vec<f64>,
    q: Vec<f64>,
}

impl ClarabelPart {
    fn new(program: &Program, part: Part, settings: &ClarabelSettings) -> Result<Self, String> {
        let pattern = PartPattern::new(program, part);
        let rows = program.rows();
        // Clarabel row of each (local row, side).
        let mut b_map = Vec::new();
        let mut upper_row = vec![usize::MAX; pattern.rows.len()];
        let mut lower_row = vec![usize::MAX; pattern.rows.len()];
        // Equalities first (the zero cone, `upper − a x = 0`), then each
        // finite side of the other rows.
        for (i, &r) in pattern.rows.iter().enumerate() {
            if rows[r].equality {
                upper_row[i] = b_map.len();
                b_map.push(BoundSource::Upper(r));
            }
        }
        let n_eq = b_map.len();
        for (i, &r) in pattern.rows.iter().enumerate() {
            if rows[r].equality {
                continue;
            }
            if rows[r].upper.is_finite() {
                upper_row[i] = b_map.len();
                b_map.push(BoundSource::Upper(r));
            }
            if rows[r].lower.is_finite() {
                lower_row[i] = b_map.len();
                b_map.push(BoundSource::Lower(r));
            }
        }
        let n_lin = b_map.len() - n_eq;
        let n = pattern.cols.len();
        let mut entries: Vec<(usize, usize, usize, f64)> = Vec::new(); // (col, row, src, factor)
        for j in 0..n {
            for k in pattern.a_colptr[j]..pattern.a_colptr[j + 1] {
                let i = pattern.a_rowval[k];
                let src = pattern.a_src[k];
                if upper_row[i] != usize::MAX {
                    entries.push((j, upper_row[i], src, 1.0));
                }
                if lower_row[i] != usize::MAX {
                    entries.push((j, lower_row[i], src, -1.0));
                }
            }
        }
        let mut cones = Vec::new();
        if n_eq > 0 {
            cones.push(ZeroConeT(n_eq));
        }
        if n_lin > 0 {
            cones.push(NonnegativeConeT(n_lin));
        }
        if pattern.socs {
            let e = program.column_scale();
            for soc in program.socs() {
                // s = (t0 + g·u, u_tail) = b − A x with u = e ⊙ x: head row b = t0,
                // A = −g e; tail rows b = 0, A = −e_i.
                let head = b_map.len();
                b_map.push(BoundSource::Constant(soc.head_constant));
                for (i, &g) in soc.head_thrust.iter().enumerate() {
                    if g != 0.0 {
                        entries.push((pattern.col_local[THRUST + i], head, usize::MAX, -g * e[i]));
                    }
                }
                for &i in soc.tail {
                    let r = b_map.len();
                    b_map.push(BoundSource::Constant(0.0));
                    entries.push((pattern.col_local[THRUST + i], r, usize::MAX, -e[i]));
                }
                cones.push(SecondOrderConeT(1 + soc.tail.len()));
            }
        }
        entries.sort_by_key(|e| (e.0, e.1));
        let m = b_map.len();
        let mut colptr = vec![0usize; n + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        let mut a_map = Vec::with_capacity(entries.len());
        for e in &entries {
            colptr[e.0 + 1] += 1;
            rowval.push(e.1);
            a_map.push((e.2, e.3));
        }
        for c in 0..n {
            colptr[c + 1] += colptr[c];
        }
        let mut me = Self {
            solver: {
                let mut a_values = vec![0.0; a_map.len()];
                let mut b = vec![0.0; m];
                fill_values(program, &a_map, &b_map, &mut a_values, &mut b);
                let a = CscMatrix::new(m, n, colptr, rowval, a_values);
                let p = CscMatrix::new(
                    n,
                    n,
                    pattern.p_colptr.clone(),
                    pattern.p_rowval.clone(),
                    pattern.p_nzval.clone(),
                );
                let mut q = vec![0.0; n];
                pattern.gather_q(program, &mut q);
                build_clarabel(settings, &p, &q, &a, &b, &cones)?
            },
            a_values: vec![0.0; a_map.len()],
            a_map,
            b: vec![0.0; m],
            b_map,
            q: vec![0.0; n],
            pattern,
        };
        me.fill(program);
        Ok(me)
    }

    fn fill(&mut self, program: &Program) {
        fill_values(
            program,
            &self.a_map,
            &self.b_map,
            &mut self.a_values,
            &mut self.b,
        );
        self.pattern.gather_q(program, &mut self.q);
    }

    fn solve(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
    ) -> Result<SolveReport, SolveFailure> {
        self.fill(program);
        // A panic, then a refused update.
        guarded(|| {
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
            Ok(())
        })??;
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
        self.pattern.scatter_x(&sol.x, x)?;
        Ok(SolveReport {
            quality,
            iterations: sol.iterations,
            unconverged: Blocks::NONE,
        })
    }
}

/// Clarabel on the program, one solver per [`Part`] (module doc), each
/// built once with presolve off so that data updates are allowed.
pub struct ClarabelBackend {
    parts: Vec<ClarabelPart>,
}

impl Backend for ClarabelBackend {
    type Settings = ClarabelSettings;

    /// Builds a solver per part on the program's present data.
    fn new(program: &Program, settings: &ClarabelSettings) -> Result<Self, SetupError> {
        let parts = Part::all()
            .map(|part| ClarabelPart::new(program, part, settings))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|reason| SetupError::Solver {
                solver: "clarabel",
                reason,
            })?;
        Ok(Self { parts })
    }

    fn name(&self) -> &'static str {
        "clarabel"
    }

    fn solve_blocks(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Result<SolveReport, SolveFailure> {
        let parts = &mut self.parts;
        for_each_part(program, blocks, x, |part, x| {
            parts[part.index()].solve(program, x)
        })
    }

    /// Nothing to restart: the interior point starts afresh every solve.
    fn restart(&mut self, _x: &[f64; N_VARS]) {}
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

fn build_clarabel(
    settings: &ClarabelSettings,
    p: &CscMatrix<f64>,
    q: &[f64],
    a: &CscMatrix<f64>,
    b: &[f64],
    cones: &[SupportedConeT<f64>],
) -> Result<DefaultSolver<f64>, String> {
    let s = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(settings.max_iter)
        .tol_gap_abs(settings.tol_gap_abs)
        .tol_gap_rel(settings.tol_gap_rel)
        .tol_feas(settings.tol_feas)
        .iterative_refinement_enable(settings.iterative_refinement)
        .build()
        .map_err(|e| e.to_string())?;
    let solver = DefaultSolver::new(p, q, a, b, cones, s).map_err(|e| e.to_string())?;
    if !solver.is_data_update_allowed() {
        return Err("Clarabel does not allow data updates for this problem".into());
    }
    Ok(solver)
}

/// `+∞` as OSQP spells it.
const OSQP_INFINITY: f64 = 1e30;

/// OSQP on one part: `l <= A x <= u`, the part's rows as they are.
struct OsqpPart {
    problem: osqp::Problem,
    pattern: PartPattern,
    l: Vec<f64>,
    u: Vec<f64>,
    q: Vec<f64>,
    /// A's values of this step.
    a_values: Vec<f64>,
    /// A's values as last sent: OSQP refactorises its KKT matrix on every
    /// `update_A`, so an unchanged A (the arm at rest) is not sent again.
    a_sent: Vec<f64>,
    /// Warm-start buffers.
    x_start: Vec<f64>,
    y_start: Vec<f64>,
}

impl OsqpPart {
    fn new(program: &Program, part: Part, settings: &OsqpSettings) -> Result<Self, SetupError> {
        let pattern = PartPattern::new(program, part);
        let (n, m) = (pattern.cols.len(), pattern.rows.len());
        let mut me = Self {
            problem: {
                let mut l = vec![0.0; m];
                let mut u = vec![0.0; m];
                let mut q = vec![0.0; n];
                let mut a_values = vec![0.0; pattern.a_src.len()];
                gather_osqp(program, &pattern, &mut l, &mut u, &mut a_values);
                pattern.gather_q(program, &mut q);
                let pm = osqp::CscMatrix {
                    nrows: n,
                    ncols: n,
                    indptr: Cow::Borrowed(&pattern.p_colptr),
                    indices: Cow::Borrowed(&pattern.p_rowval),
                    data: Cow::Borrowed(&pattern.p_nzval),
                };
                let am = osqp::CscMatrix {
                    nrows: m,
                    ncols: n,
                    indptr: Cow::Borrowed(&pattern.a_colptr),
                    indices: Cow::Borrowed(&pattern.a_rowval),
                    data: Cow::Borrowed(&a_values),
                };
                let s = osqp::Settings::default()
                    .verbose(false)
                    .max_iter(settings.max_iter)
                    .eps_abs(settings.eps_abs)
                    .eps_rel(settings.eps_rel)
                    .polish(settings.polish)
                    .rho(settings.rho)
                    .adaptive_rho(settings.adaptive_rho)
                    .adaptive_rho_interval(Some(settings.adaptive_rho_interval.max(1)))
                    .scaling((settings.scaling > 0).then_some(settings.scaling))
                    .alpha(settings.alpha)
                    .check_termination(Some(settings.check_termination.max(1)))
                    .warm_start(true);
                osqp::Problem::new(pm, &q, am, &l, &u, &s).map_err(|e| SetupError::Solver {
                    solver: "osqp",
                    reason: format!("{e:?}"),
                })?
            },
            l: vec![0.0; m],
            u: vec![0.0; m],
            q: vec![0.0; n],
            a_values: vec![0.0; pattern.a_src.len()],
            a_sent: vec![0.0; pattern.a_src.len()],
            x_start: vec![0.0; n],
            y_start: vec![0.0; m],
            pattern,
        };
        gather_osqp(program, &me.pattern, &mut me.l, &mut me.u, &mut me.a_sent);
        Ok(me)
    }

    /// Restarts the part from `x` (scaled, the program's columns) and the
    /// duals `y` (the program's rows).
    fn warm_start(&mut self, x: &[f64; N_VARS], y: &[f64]) {
        for (v, &c) in self.x_start.iter_mut().zip(&self.pattern.cols) {
            *v = x[c];
        }
        for (v, &r) in self.y_start.iter_mut().zip(&self.pattern.rows) {
            *v = y[r];
        }
        let (problem, xs, ys) = (&mut self.problem, &self.x_start, &self.y_start);
        let _ = guarded(|| problem.warm_start(xs, ys));
    }

    /// Solves from the part's previous point; writes x (the part's columns)
    /// and the duals of the part's rows into `y`.
    fn solve(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        y: &mut [f64],
    ) -> Result<SolveReport, SolveFailure> {
        gather_osqp(
            program,
            &self.pattern,
            &mut self.l,
            &mut self.u,
            &mut self.a_values,
        );
        self.pattern.gather_q(program, &mut self.q);
        if !self.l.iter().zip(&self.u).all(|(l, u)| l <= u) {
            return Err(SolveFailure::Data);
        }
        let send_a = self.a_sent != self.a_values;
        if send_a {
            self.a_sent.copy_from_slice(&self.a_values);
        }
        let (n, m) = (self.pattern.cols.len(), self.pattern.rows.len());
        let a = osqp::CscMatrix {
            nrows: m,
            ncols: n,
            indptr: Cow::Borrowed(&self.pattern.a_colptr),
            indices: Cow::Borrowed(&self.pattern.a_rowval),
            data: Cow::Borrowed(&self.a_values),
        };
        let (problem, pattern) = (&mut self.problem, &self.pattern);
        let (l, u, q) = (&self.l, &self.u, &self.q);
        guarded(|| {
            problem.update_lin_cost(q);
            if send_a {
                problem.update_A(a);
            }
            problem.update_bounds(l, u);
            let status = problem.solve();
            let iterations = status.iter();
            let (quality, sol) = match status {
                osqp::Status::Solved(s) => (SolveQuality::Solved, s),
                osqp::Status::SolvedInaccurate(s) => (SolveQuality::Inaccurate, s),
                osqp::Status::MaxIterationsReached(s) => (SolveQuality::Unconverged, s),
                osqp::Status::TimeLimitReached(_) => return Err(SolveFailure::IterationLimit),
                osqp::Status::PrimalInfeasible(_)
                | osqp::Status::PrimalInfeasibleInaccurate(_)
                | osqp::Status::DualInfeasible(_)
                | osqp::Status::DualInfeasibleInaccurate(_) => {
                    return Err(SolveFailure::Infeasible)
                }
                _ => return Err(SolveFailure::Numerical),
            };
            pattern.scatter_x(sol.x(), x)?;
            for (&r, &v) in pattern.rows.iter().zip(sol.y()) {
                y[r] = v;
            }
            Ok(SolveReport {
                quality,
                iterations,
                unconverged: Blocks::NONE,
            })
        })?
    }
}

/// The part's bounds (OSQP's infinity) and A values from the program.
fn gather_osqp(
    program: &Program,
    pattern: &PartPattern,
    l: &mut [f64],
    u: &mut [f64],
    a_values: &mut [f64],
) {
    let rows = program.rows();
    for ((l, u), &r) in l.iter_mut().zip(u.iter_mut()).zip(&pattern.rows) {
        *l = rows[r].lower.max(-OSQP_INFINITY);
        *u = rows[r].upper.min(OSQP_INFINITY);
    }
    let nz = &program.a().nzval;
    for (v, &k) in a_values.iter_mut().zip(&pattern.a_src) {
        *v = nz[k];
    }
}

/// OSQP on the polyhedral program, one problem per [`Part`] (module doc),
/// each warm-started from its own previous primal and dual point (OSQP's
/// `warm_start` setting keeps them in its workspace); an arm part taking
/// over from another starts from the last point and the duals of the rows
/// they share.
pub struct OsqpBackend {
    parts: Vec<OsqpPart>,
    /// The last point (scaled) and the last duals of every program row.
    x_last: [f64; N_VARS],
    y_last: Vec<f64>,
    /// Index of the arm part solved last.
    arm_last: usize,
    clamped_start: bool,
    x_start: [f64; N_VARS],
    polish: bool,
    polish_retry: bool,
}

impl Backend for OsqpBackend {
    type Settings = OsqpSettings;

    /// Builds a problem per part on the program's present data.
    fn new(program: &Program, settings: &OsqpSettings) -> Result<Self, SetupError> {
        if !program.socs().is_empty() {
            return Err(SetupError::OsqpNeedsPolyhedral);
        }
        let parts = Part::all()
            .map(|part| OsqpPart::new(program, part, settings))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            parts,
            x_last: [0.0; N_VARS],
            y_last: vec![0.0; program.rows().len()],
            arm_last: usize::MAX,
            clamped_start: settings.clamped_start,
            x_start: [0.0; N_VARS],
            polish: settings.polish,
            polish_retry: settings.polish_retry,
        })
    }

    fn name(&self) -> &'static str {
        "osqp"
    }

    /// Each part from its previous point (type doc).
    fn solve_blocks(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Result<SolveReport, SolveFailure> {
        let Self {
            parts,
            x_last,
            y_last,
            arm_last,
            clamped_start,
            x_start,
            ..
        } = self;
        let report = for_each_part(program, blocks, x, |part, x| {
            let i = part.index();
            if let Part::Arm(groups) = part {
                if *clamped_start && groups == 0 {
                    *x_start = *x_last;
                    program.arm_start(x_start, y_last);
                    parts[i].warm_start(x_start, y_last);
                } else if *arm_last != i {
                    parts[i].warm_start(x_last, y_last);
                    // The rows this part leaves out have no dual.
                    for r in program.arm_rows() {
                        y_last[r] = 0.0;
                    }
                }
                *arm_last = i;
            }
            parts[i].solve(program, x, y_last)
        })?;
        *x_last = *x;
        Ok(report)
    }

    /// With [`OsqpSettings::polish_retry`] (and OSQP's polish not already
    /// on): [`OsqpBackend::resolve_polished`].
    fn retry(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Option<Result<SolveReport, SolveFailure>> {
        (self.polish_retry && !self.polish).then(|| self.resolve_polished(program, x, blocks))
    }

    /// Warm-starts the next solve at `x` with zero duals.
    fn restart(&mut self, x: &[f64; N_VARS]) {
        self.x_last = *x;
        self.y_last.iter_mut().for_each(|v| *v = 0.0);
        for part in &mut self.parts {
            part.warm_start(&self.x_last, &self.y_last);
        }
    }
}

impl OsqpBackend {
    /// Solves the last solve's parts again from where they stopped (same
    /// data, OSQP's warm start) with OSQP's polish on for this solve: the
    /// second chance of a solution that failed verification
    /// ([`OsqpSettings::polish_retry`]).
    pub fn resolve_polished(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Result<SolveReport, SolveFailure> {
        let Self {
            parts,
            y_last,
            polish,
            ..
        } = self;
        let report = for_each_part(program, blocks, x, |part, x| {
            let p = &mut parts[part.index()];
            let problem = &mut p.problem;
            guarded(|| problem.update_polish(true))?;
            let out = p.solve(program, x, y_last);
            let problem = &mut p.problem;
            guarded(|| problem.update_polish(*polish))?;
            out
        })?;
        self.x_last = *x;
        Ok(report)
    }
}
