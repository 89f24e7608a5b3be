//! The dense back end: [`crate::program::Program`] mapped onto the
//! `no_std` solver of [`crate::dense`] (exact cones; the thrust part in
//! closed form, the arm part by Goldfarb-Idnani warm-started from the
//! previous step's active set). Its points are verified by the solver
//! (KKT residual) and need no polish.

use crate::backend::{
    for_each_part, Backend, Polished, SetupError, SolveFailure, SolveQuality, SolveReport,
};
use crate::dense::{
    iteration_bound, ActiveSetQp, DenseFailure, ThrustProblem, Tolerances, MAX_ROWS, MAX_VARS,
};
use crate::program::{ArmGroups, Blocks, Part, PolishReport, Program, N_VARS, POSE, SLACK, THRUST};
use nalgebra::RealField;

/// The dense solver's settings as the config carries them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DenseSettings {
    /// Largest KKT residual a point may have (scaled program units; the
    /// f64 default, 1e-10, is the bound the dense solver is held to:
    /// [`Tolerances::for_type`]). An f32 back end uses
    /// `max(kkt_tolerance, 1e-4)`.
    pub kkt_tolerance: f64,
}

impl Default for DenseSettings {
    fn default() -> Self {
        Self {
            kkt_tolerance: 1e-10,
        }
    }
}

/// One program arm row as the dense solver sees it.
#[derive(Clone, Copy, Debug, Default)]
struct ArmRow {
    /// Program row.
    row: usize,
    /// (program column, position in `a.nzval`) of its entries.
    entries: [(usize, usize); 4],
    len: usize,
}

/// The rows and the iteration cap of one arm part ([`Part::Arm`]).
#[derive(Clone, Copy, Debug)]
struct ArmPart {
    rows: [ArmRow; 18],
    n_rows: usize,
    /// Variables: 3 (q) or 6 (q, σ).
    n: usize,
    cap: u32,
}

/// The dense solver on the program, in the float type `T` (the
/// controller runs f64; the f32 back end is the one a microcontroller
/// would run, checked against f64 by the tests).
pub struct DenseBackend<T: RealField + Copy> {
    thrust: ThrustProblem<T>,
    /// `e_i` of the thrust columns (x = Λ̃ / e).
    thrust_col_scale: [f64; 3],
    parts: [ArmPart; ArmGroups::COMBINATIONS],
    /// The arm QPs without (0) and with (1) the torque slacks.
    qps: [ActiveSetQp<T>; 2],
    /// The program columns of the arm variables, in the QP's order.
    arm_cols: [usize; MAX_VARS],
    /// The program's Hessian on those columns (f64).
    arm_hessian: [[f64; MAX_VARS]; MAX_VARS],
    tol: Tolerances<T>,
    warm: [u16; MAX_VARS],
    n_warm: usize,
    /// KKT residuals of the last solve's thrust and arm parts (0 for a
    /// part not solved).
    residuals: (T, T),
}

fn to_t<T: RealField + Copy>(v: f64) -> T {
    nalgebra::convert::<f64, T>(v)
}

fn to_f64<T: RealField + Copy>(v: T) -> f64 {
    v.to_subset().unwrap_or(f64::NAN)
}

impl<T: RealField + Copy> Backend for DenseBackend<T> {
    type Settings = DenseSettings;

    /// Builds the solver for the program's fixed data: the exact cone
    /// model, and a thrust weight `diag(w_h, w_h, w_z)` (module doc of
    /// [`crate::dense`]).
    fn new(program: &Program, settings: &DenseSettings) -> Result<Self, SetupError> {
        let spec = program.spec();
        if program.socs().is_empty() {
            return Err(SetupError::DenseNeedsExactCones);
        }
        let w = &spec.thrust_weight;
        let asymmetry = w[0][1]
            .abs()
            .max(w[0][2].abs())
            .max(w[1][2].abs())
            .max(w[1][0].abs())
            .max(w[2][0].abs())
            .max(w[2][1].abs())
            .max((w[0][0] - w[1][1]).abs());
        if asymmetry != 0.0 {
            return Err(SetupError::DenseThrustWeight { asymmetry });
        }
        if !(settings.kkt_tolerance > 0.0 && settings.kkt_tolerance < 1e-2) {
            return Err(SetupError::DenseTolerance {
                value: settings.kkt_tolerance,
            });
        }
        let e = program.column_scale();
        let lh = spec.thrust_scale_n;
        // In Λ̃ = Λ / λ_h the program's weight is 1 / e_i² (unit Hessian in x).
        let thrust = ThrustProblem {
            weight_horizontal: to_t(1.0 / (e[THRUST] * e[THRUST])),
            weight_vertical: to_t(1.0 / (e[THRUST + 2] * e[THRUST + 2])),
            min_vertical: to_t(spec.thrust.min_thrust_n / lh),
            max_magnitude: to_t(spec.thrust.max_thrust_n / lh),
            tan_max_tilt: to_t(spec.thrust.max_tilt_rad.tan()),
        };
        thrust.validate().map_err(|e| SetupError::DenseData {
            reason: e.to_string(),
        })?;
        // Dense P of the program (upper triangle stored).
        let p = program.p();
        let mut full = [[0.0f64; N_VARS]; N_VARS];
        for c in 0..N_VARS {
            for k in p.colptr[c]..p.colptr[c + 1] {
                let r = p.rowval[k];
                full[r][c] = p.nzval[k];
                full[c][r] = p.nzval[k];
            }
        }
        let arm_cols = [POSE, POSE + 1, POSE + 2, SLACK, SLACK + 1, SLACK + 2];
        let mut arm_hessian = [[0.0; MAX_VARS]; MAX_VARS];
        for a in 0..MAX_VARS {
            for b in 0..MAX_VARS {
                arm_hessian[a][b] = full[arm_cols[a]][arm_cols[b]];
            }
        }
        let mut qps = [ActiveSetQp::new(), ActiveSetQp::new()];
        for (i, n) in [(0, 3), (1, 6)] {
            let mut h = [[T::zero(); MAX_VARS]; MAX_VARS];
            for a in 0..n {
                for b in 0..n {
                    h[a][b] = to_t(full[arm_cols[a]][arm_cols[b]]);
                }
            }
            qps[i]
                .set_hessian(&h, n)
                .map_err(|e| SetupError::DenseData {
                    reason: e.to_string(),
                })?;
        }
        // Row-wise entries of A.
        let a = program.a();
        let mut entries = [[(0usize, 0usize); 4]; 64];
        let mut lens = [0usize; 64];
        let arm_rows = program.arm_rows();
        for c in 0..N_VARS {
            for k in a.colptr[c]..a.colptr[c + 1] {
                let r = a.rowval[k];
                if arm_rows.contains(&r) {
                    let i = r - arm_rows.start;
                    if lens[i] < 4 {
                        entries[i][lens[i]] = (c, k);
                        lens[i] += 1;
                    }
                }
            }
        }
        let blank = ArmPart {
            rows: [ArmRow::default(); 18],
            n_rows: 0,
            n: 3,
            cap: 0,
        };
        let mut parts = [blank; ArmGroups::COMBINATIONS];
        let rows = program.rows();
        for g in 0..ArmGroups::COMBINATIONS as u8 {
            let layout = program.part(Part::Arm(g));
            let part = &mut parts[g as usize];
            part.n = layout.cols.len();
            let (mut pairs, mut singles) = (0u32, 0u32);
            for &r in &layout.rows {
                let i = r - arm_rows.start;
                part.rows[part.n_rows] = ArmRow {
                    row: r,
                    entries: entries[i],
                    len: lens[i],
                };
                part.n_rows += 1;
                if rows[r].lower.is_finite() && rows[r].upper.is_finite() {
                    pairs += 1;
                } else {
                    singles += 1;
                }
            }
            part.cap = iteration_bound(part.n as u32, pairs, singles);
        }
        let mut tol = Tolerances::<T>::for_type();
        // f64 takes the setting as it is; a shorter type no less than its
        // own default (1e-4 in f32).
        let single = T::default_epsilon() > to_t(1e-10);
        let wanted: T = to_t(settings.kkt_tolerance);
        tol.kkt = if single { wanted.max(tol.kkt) } else { wanted };
        Ok(Self {
            thrust,
            thrust_col_scale: [e[THRUST], e[THRUST + 1], e[THRUST + 2]],
            parts,
            qps,
            arm_cols,
            arm_hessian,
            tol,
            warm: [0; MAX_VARS],
            n_warm: 0,
            residuals: (T::zero(), T::zero()),
        })
    }

    fn name(&self) -> &'static str {
        "dense"
    }

    /// The returned iterations are the arm part's active-set iterations
    /// (the thrust part is a closed form).
    fn solve_blocks(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Result<SolveReport, SolveFailure> {
        let mut residuals = (T::zero(), T::zero());
        let report = for_each_part(program, blocks, x, |part, x| {
            let iterations = match part {
                Part::Thrust => {
                    let (iterations, residual) = self.solve_thrust(program, x)?;
                    residuals.0 = residual;
                    iterations
                }
                Part::Arm(groups) => {
                    let (iterations, residual) = self.solve_arm(program, groups, x)?;
                    residuals.1 = residual;
                    iterations
                }
            };
            Ok(SolveReport {
                quality: SolveQuality::Solved,
                iterations,
                unconverged: Blocks::NONE,
            })
        })?;
        self.residuals = residuals;
        Ok(report)
    }

    /// The solve alone: its points are exact and verified by the solver
    /// (KKT residual), so no polish.
    fn solve_polished_blocks(
        &mut self,
        program: &mut Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
        _tol: f64,
    ) -> Result<Polished, SolveFailure> {
        let report = self.solve_blocks(program, x, blocks)?;
        Ok(Polished {
            report,
            polish: PolishReport {
                thrust: blocks.thrust,
                arm: blocks.arm,
            },
            resolved: false,
        })
    }

    /// Forgets the warm-start active set ([`DenseBackend::warm_start`]).
    fn restart(&mut self, _x: &[f64; N_VARS]) {
        self.warm_start();
    }
}

impl<T: RealField + Copy> DenseBackend<T> {
    /// The iteration cap of the arm part with `groups` ([`ArmGroups`]
    /// bits): the bound of [`crate::dense`]'s module doc.
    pub fn iteration_cap(&self, groups: u8) -> u32 {
        self.parts[(groups & ArmGroups::ALL) as usize].cap
    }

    /// The tolerances the solves run with.
    pub fn tolerances(&self) -> &Tolerances<T> {
        &self.tol
    }

    /// The KKT residuals (thrust part, arm part) of the last successful
    /// solve, each at most the KKT tolerance; 0 for a part it did not solve.
    pub fn last_kkt_residuals(&self) -> (T, T) {
        self.residuals
    }

    /// Forgets the warm-start active set (after a reset or a fallback).
    pub fn warm_start(&mut self) {
        self.n_warm = 0;
    }

    /// The thrust part in closed form into `x`: its iterations and KKT
    /// residual.
    fn solve_thrust(
        &self,
        program: &Program,
        x: &mut [f64; N_VARS],
    ) -> Result<(u32, T), SolveFailure> {
        let q = program.q();
        let e = &self.thrust_col_scale;
        // q_i = −w̃_i a_i e_i with w̃_i = 1 / e_i²: a_i = −q_i e_i.
        let a = [
            to_t(-q[THRUST] * e[0]),
            to_t(-q[THRUST + 1] * e[1]),
            to_t(-q[THRUST + 2] * e[2]),
        ];
        let s = self.thrust.solve(a, &self.tol).map_err(failure)?;
        for i in 0..3 {
            x[THRUST + i] = to_f64(s.thrust[i]) / e[i];
        }
        Ok((s.iterations, s.kkt_residual))
    }

    /// The arm part of the row groups `groups` by the active-set QP,
    /// warm-started from the last active set, into `x` (σ left to the
    /// caller when the part has no torque rows): its iterations and KKT
    /// residual.
    fn solve_arm(
        &mut self,
        program: &Program,
        groups: u8,
        x: &mut [f64; N_VARS],
    ) -> Result<(u32, T), SolveFailure> {
        let part = &self.parts[(groups & ArmGroups::ALL) as usize];
        let torque = groups & ArmGroups::TORQUE != 0;
        let qp = &mut self.qps[usize::from(torque)];
        let n = part.n;
        // The QP is posed in δ = x − x_c around the centre x_c of the
        // present pose bounds (σ_c = 0), its data formed in f64: the
        // rows' bounds are then the margins at the centre, not absolute
        // values that cancel in T (what keeps f32 accurate).
        let e = program.column_scale();
        let bounds = program.pose_bounds();
        let mut centre = [0.0f64; MAX_VARS];
        for k in 0..3 {
            centre[k] = 0.5 * (bounds[k].0 + bounds[k].1) / e[POSE + k];
        }
        let mut c = [T::zero(); MAX_VARS];
        for i in 0..n {
            let mut v = program.q()[self.arm_cols[i]];
            for k in 0..n {
                v += self.arm_hessian[i][k] * centre[k];
            }
            c[i] = to_t(v);
        }
        qp.set_linear(&c).map_err(failure)?;
        qp.set_iteration_cap(part.cap);
        qp.clear_rows();
        let rows = program.rows();
        let nz = &program.a().nzval;
        for ar in &part.rows[..part.n_rows] {
            let mut normal = [0.0f64; MAX_VARS];
            for &(col, k) in &ar.entries[..ar.len] {
                if let Some(i) = self.arm_cols[..n].iter().position(|&c| c == col) {
                    normal[i] = nz[k];
                }
            }
            let at_centre: f64 = (0..n).map(|i| normal[i] * centre[i]).sum();
            let mut nt = [T::zero(); MAX_VARS];
            for i in 0..n {
                nt[i] = to_t(normal[i]);
            }
            let row = &rows[ar.row];
            let id = (2 * ar.row) as u16;
            if row.upper.is_finite() {
                qp.push_row(&nt, to_t(row.upper - at_centre), id + 1)
                    .map_err(failure)?;
            }
            if row.lower.is_finite() {
                nt.iter_mut().for_each(|v| *v = -*v);
                qp.push_row(&nt, to_t(at_centre - row.lower), id)
                    .map_err(failure)?;
            }
        }
        debug_assert!(qp.rows() <= MAX_ROWS);
        let s = qp
            .solve(&self.warm[..self.n_warm], &self.tol)
            .map_err(failure)?;
        for i in 0..n {
            x[self.arm_cols[i]] = centre[i] + to_f64(s.x[i]);
        }
        self.warm = s.active;
        self.n_warm = s.n_active;
        Ok((s.iterations, s.kkt_residual))
    }
}

/// The controller's failure for a dense one.
fn failure<T>(f: DenseFailure<T>) -> SolveFailure {
    match f {
        DenseFailure::IterationCap { .. } => SolveFailure::IterationLimit,
        DenseFailure::Inconsistent { .. } => SolveFailure::Infeasible,
        DenseFailure::Kkt { .. } => SolveFailure::Verification,
        DenseFailure::NonFinite { .. } => SolveFailure::NonFinite,
        DenseFailure::NotPositiveDefinite { .. } | DenseFailure::Capacity { .. } => {
            SolveFailure::Numerical
        }
    }
}
