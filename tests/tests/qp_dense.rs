//! `qp-dense` against `qp-clarabel`, and its own guarantees:
//!
//! - on every step of `apm bench-step`'s inputs (its 2,000 warm-up steps and
//!   its default 100,000 timed steps) and of every `apm reproduce` scenario
//!   run, `qp-dense` does not fall back, and qp-clarabel's back end
//!   (Clarabel, then the crate's polish, as `qp-clarabel` runs it) solving
//!   the same step's program agrees to 1e-8 in the program's scaled
//!   variables (Λ/λ_h, q in m and rad, s/τ_max) -- except on the steps
//!   where Clarabel's point is not the minimiser: there the dense point must
//!   be feasible and have a strictly lower objective (the minimiser is
//!   unique, so the other point is not it) or Clarabel's point must violate
//!   a constraint (beyond 1e-12), and the test counts them. They
//!   are the steps where the crate's polish cannot certify Clarabel's
//!   interior point, which is then accurate to its gap tolerance only
//!   (1e-9 in objective, about 1e-5 in the variables). On each of them
//!   the same Clarabel held to gaps of 1e-12 (a fresh back end, cold
//!   start) must agree with the dense point to 1e-8: so on these runs the
//!   dense point equals Clarabel's minimiser to 1e-8 on every program;
//! - every dense point has a KKT residual <= 1e-10 (an f64
//!   [`DenseBackend`] solving each step's program beside the controller's,
//!   which must also give the controller's own point);
//! - the f32 [`DenseBackend`] on the same programs agrees with f64 to 1e-4
//!   relative (∞-norm of the difference over that of the f64 point);
//! - on random programs with 1, 2 and 3 active rows per part (counted on
//!   the dense solution), dense and Clarabel agree to 1e-8, with the same
//!   reference check; the one exception is a thrust part with one cone
//!   active, where even the reference stays up to 9e-6 off (the test
//!   says why).

#[path = "qp_support.rs"]
#[allow(unused)]
mod support;

use apm_benches::cli::control::varied_inputs;
use apm_core::interface::{Command, Measurements, Setpoint, StepError};
use apm_core::kinematics::{ArmPose, Geometry};
use apm_core::paper::PaperConfig;
use apm_core::{Controller, Status};
use apm_qp_admittance::dense::iteration_bound;
use apm_qp_admittance::linearise::{linearise, TipLoad};
use apm_qp_admittance::program::{N_VARS, POSE, THRUST};
use apm_qp_admittance::solver::{Backend, ClarabelBackend};
use apm_qp_admittance::{
    ArmGroups, Blocks, ClarabelSettings, DenseBackend, DenseSettings, Program, QpConfig,
    QpController, StepData,
};
use apm_sim::registry::{self, BuildError, BuildOptions, Built, Entry};
use apm_sim::scenarios::{self, ScenarioOptions};
use nalgebra::Vector3;
use std::ops::Range;
use std::sync::Mutex;
use support::*;

/// The program's objective over the variables `part` at `x` (scaled
/// variables; P is block diagonal, so the parts' objectives add up).
fn objective(p: &Program, x: &[f64; N_VARS], part: Range<usize>) -> f64 {
    let pm = p.p();
    let mut v = 0.0;
    for c in part.clone() {
        for k in pm.colptr[c]..pm.colptr[c + 1] {
            let r = pm.rowval[k];
            let f = if r == c { 0.5 } else { 1.0 };
            v += f * pm.nzval[k] * x[r] * x[c];
        }
    }
    v + part.map(|i| p.q()[i] * x[i]).sum::<f64>()
}

/// Dense against Clarabel on one program.
#[derive(Default, Debug)]
struct Agreement {
    programs: u64,
    /// Largest gap where Clarabel's point is the minimiser (scaled).
    max_gap: f64,
    /// Programs where Clarabel's point is not the minimiser: a higher
    /// objective, or (counted again below) a violated constraint.
    clarabel_suboptimal: u64,
    /// Largest gap among those.
    max_suboptimal_gap: f64,
    /// Largest objective excess of Clarabel's point among those.
    max_objective_excess: f64,
    /// Of those, the points whose objective is not higher but which
    /// violate a row or cone (beyond 1e-12, scaled).
    clarabel_infeasible: u64,
    /// Their largest violation.
    max_clarabel_violation: f64,
    /// Largest gap, over those programs, between the dense point and the
    /// reference: Clarabel held to gaps of 1e-12 ([`reference_solve`]).
    max_reference_gap: f64,
}

/// The program solved by Clarabel held to duality gaps and feasibility of
/// 1e-12 (a fresh back end, a cold start, then the crate's polish): the
/// reference for a program where Clarabel at `qp-clarabel`'s own 1e-9
/// stops short of the minimiser.
fn reference_solve(p: &Program, tol: f64) -> [f64; N_VARS] {
    let tight = ClarabelSettings {
        max_iter: 200,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        ..ClarabelSettings::default()
    };
    let mut backend = ClarabelBackend::new(p, &tight).expect("reference set-up");
    let mut q = p.clone();
    let mut x = [0.0; N_VARS];
    backend
        .solve_polished(&mut q, &mut x, tol)
        .expect("the reference Clarabel solves every program dense solved");
    x
}

impl Agreement {
    /// Solves `program` with Clarabel as `qp-clarabel` does (then the
    /// polish) and compares with the dense point `xd`.
    fn check(&mut self, program: &Program, cl: &mut ClarabelBackend, xd: &[f64; N_VARS], tol: f64) {
        let mut p = program.clone();
        let mut xc = *xd;
        cl.solve_polished(&mut p, &mut xc, tol)
            .expect("clarabel solves every program dense solved");
        self.compare(&p, xd, &xc, tol, 0..N_VARS);
    }

    /// Compares the variables `part` of the dense point `xd` and
    /// Clarabel's `xc` on `p`.
    fn compare(
        &mut self,
        p: &Program,
        xd: &[f64; N_VARS],
        xc: &[f64; N_VARS],
        tol: f64,
        part: Range<usize>,
    ) {
        let mut p = p.clone();
        let e = *p.column_scale();
        let gap = part
            .clone()
            .map(|i| ((xd[i] - xc[i]) * e[i]).abs())
            .fold(0.0, f64::max);
        let dense_violation = p.evaluate(xd, tol).max_violation;
        assert!(
            dense_violation <= 1e-12,
            "dense violation {dense_violation:e}"
        );
        self.programs += 1;
        if gap <= 1e-8 {
            self.max_gap = self.max_gap.max(gap);
            return;
        }
        let (fd, fc) = (
            objective(&p, xd, part.clone()),
            objective(&p, xc, part.clone()),
        );
        let clarabel_violation = p.evaluate(xc, tol).max_violation;
        assert!(
            fd < fc || clarabel_violation > 1e-12,
            "dense and clarabel differ by {gap:e} on {part:?}, but clarabel's point is feasible \
             ({clarabel_violation:e}) with an objective {fc:e} not above dense's {fd:e}"
        );
        if !(fd < fc) {
            self.clarabel_infeasible += 1;
            self.max_clarabel_violation = self.max_clarabel_violation.max(clarabel_violation);
        }
        let xr = reference_solve(&p, tol);
        let reference_gap = part
            .clone()
            .map(|i| ((xd[i] - xr[i]) * e[i]).abs())
            .fold(0.0, f64::max);
        self.max_reference_gap = self.max_reference_gap.max(reference_gap);
        self.clarabel_suboptimal += 1;
        self.max_suboptimal_gap = self.max_suboptimal_gap.max(gap);
        self.max_objective_excess = self.max_objective_excess.max(fc - fd);
    }
}

/// What the side checks of one step found.
#[derive(Default, Debug)]
struct Side {
    steps: u64,
    max_kkt: f64,
    max_own_gap: f64,
    max_f32_rel: f64,
    /// Steps whose f32 point is more than 1e-4 (relative) off.
    f32_over_1e_4: u64,
    f32_failures: u64,
}

/// Solves the controller's present program with a fresh-state f64 and an
/// f32 dense back end (both blocks) and compares with the controller's point.
fn side_checks(
    c: &QpController,
    f64s: &mut DenseBackend<f64>,
    f32s: &mut DenseBackend<f32>,
    side: &mut Side,
) -> Option<[f64; N_VARS]> {
    let trace = c.last_trace()?;
    let raw = trace.raw_solution?;
    let program = c.program();
    let mut x = [0.0; N_VARS];
    f64s.solve_blocks(program, &mut x, Blocks::BOTH)
        .expect("the f64 dense back end solves every program the controller solved");
    let (rt, ra) = f64s.last_kkt_residuals();
    side.max_kkt = side.max_kkt.max(rt).max(ra);
    let own = program.scale(&raw.0, &raw.1, &raw.2);
    let e = program.column_scale();
    for i in 0..N_VARS {
        side.max_own_gap = side.max_own_gap.max(((own[i] - x[i]) * e[i]).abs());
    }
    let mut y = [0.0; N_VARS];
    match f32s.solve_blocks(program, &mut y, Blocks::BOTH) {
        Ok(_) => {
            // Relative to the point's ∞-norm (scaled variables, O(1) by
            // design: the hover thrust is 1).
            let norm = (0..N_VARS).map(|i| (x[i] * e[i]).abs()).fold(0.0, f64::max);
            let diff = (0..N_VARS)
                .map(|i| ((x[i] - y[i]) * e[i]).abs())
                .fold(0.0, f64::max);
            side.max_f32_rel = side.max_f32_rel.max(diff / norm.max(f64::MIN_POSITIVE));
            side.f32_over_1e_4 += u64::from(diff > 1e-4 * norm);
        }
        Err(_) => side.f32_failures += 1,
    }
    side.steps += 1;
    Some(x)
}

fn backends(c: &QpController) -> (DenseBackend<f64>, DenseBackend<f32>) {
    let s = DenseSettings::default();
    (
        DenseBackend::new(c.program(), &s).unwrap(),
        DenseBackend::new(c.program(), &s).unwrap(),
    )
}

#[test]
fn agrees_with_clarabel_on_every_bench_step_step() {
    let paper = PaperConfig::compliant();
    let mut dense = QpController::new(QpConfig::dense(paper)).unwrap();
    let tol = dense.config().program.active_tolerance;
    let (mut f64s, mut f32s) = backends(&dense);
    let mut cl = ClarabelBackend::new(dense.program(), &ClarabelSettings::default()).unwrap();
    let inputs = varied_inputs();
    let mut side = Side::default();
    let mut agreement = Agreement::default();
    // bench-step: 2,000 warm-up steps, then 100,000 timed ones, dt = 10 ms.
    for i in 0..102_000 {
        let (m, sp) = &inputs[i % inputs.len()];
        let a = dense.step(m, sp, 0.01).unwrap();
        assert_ne!(a.status, Status::Fallback, "dense fell back at step {i}");
        if let Some(x) = side_checks(&dense, &mut f64s, &mut f32s, &mut side) {
            agreement.check(dense.program(), &mut cl, &x, tol);
        }
    }
    eprintln!("bench-step inputs: {agreement:?}; {side:?}");
    assert_eq!(dense.stats().fallbacks, 0);
    assert!(agreement.max_gap <= 1e-8);
    // Where Clarabel at qp-clarabel's 1e-9 is off, Clarabel at 1e-12 is not.
    assert!(agreement.max_reference_gap <= 1e-8, "{agreement:?}");
    assert!(side.max_kkt <= 1e-10, "KKT residual {:e}", side.max_kkt);
    assert!(
        side.max_own_gap <= 1e-12,
        "fresh f64 solve differs by {:e}",
        side.max_own_gap
    );
    assert_eq!(side.f32_failures, 0);
    assert!(
        side.max_f32_rel <= 1e-4,
        "f32 vs f64: {:e}",
        side.max_f32_rel
    );
    assert_eq!(side.steps, 102_000);
    assert_eq!(agreement.programs, 102_000);
}

/// What the lockstep controller found, over every scenario run.
static LOCKSTEP: Mutex<Option<(Agreement, Side, u64)>> = Mutex::new(None);

/// `qp-dense` flying, with its every program also solved by Clarabel (as
/// `qp-clarabel` solves it) and by the f64 and f32 dense back ends.
struct Lockstep {
    dense: QpController,
    clarabel: ClarabelBackend,
    f64s: DenseBackend<f64>,
    f32s: DenseBackend<f32>,
}

impl Controller<f64> for Lockstep {
    fn step(
        &mut self,
        m: &Measurements<f64>,
        sp: &Setpoint<f64>,
        dt: f64,
    ) -> Result<Command<f64>, StepError<f64>> {
        let out = self.dense.step(m, sp, dt);
        if let Ok(cmd) = &out {
            let mut guard = LOCKSTEP.lock().unwrap();
            let (agreement, side, fallbacks) = guard.get_or_insert_with(Default::default);
            *fallbacks += u64::from(cmd.status == Status::Fallback);
            if let Some(x) = side_checks(&self.dense, &mut self.f64s, &mut self.f32s, side) {
                let tol = self.dense.config().program.active_tolerance;
                agreement.check(self.dense.program(), &mut self.clarabel, &x, tol);
            }
        }
        out
    }

    fn command_limits(&self) -> apm_core::safety::CommandLimits<f64> {
        self.dense.command_limits()
    }

    fn hover_thrust_n(&self) -> f64 {
        self.dense.hover_thrust_n()
    }

    fn reset(&mut self) {
        self.dense.reset();
        self.f64s.warm_start();
        self.f32s.warm_start();
    }
}

fn lockstep_build(_: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    let config =
        registry::qp_config_applied("qp-dense", o, QpConfig::dense(PaperConfig::compliant()))?;
    let dense = QpController::new(config).map_err(|e| BuildError::Invalid(e.to_string()))?;
    let clarabel = ClarabelBackend::new(dense.program(), &ClarabelSettings::default()).unwrap();
    let (f64s, f32s) = backends(&dense);
    Ok(Built {
        controller: Box::new(Lockstep {
            dense,
            clarabel,
            f64s,
            f32s,
        }),
        config_toml: String::new(),
        config: toml::Table::new(),
        warnings: Vec::new(),
    })
}

static LOCKSTEP_ENTRY: Entry = Entry::new(
    "qp-dense",
    "qp-dense with its programs also solved by Clarabel and the f32 back end",
    "qp",
    lockstep_build,
);

#[test]
fn agrees_with_clarabel_on_every_reproduce_step() {
    let mut runs = 0;
    for sc in scenarios::all() {
        for mut o in (sc.reproduce_variants)(&LOCKSTEP_ENTRY) {
            o.seed = ScenarioOptions::DEFAULT_SEED;
            sc.run(&LOCKSTEP_ENTRY, &o)
                .unwrap_or_else(|e| panic!("{} {o:?}: {e}", sc.name));
            runs += 1;
        }
    }
    let guard = LOCKSTEP.lock().unwrap();
    let (agreement, side, fallbacks) = guard.as_ref().expect("the scenarios ran");
    eprintln!("reproduce: {runs} runs; {agreement:?}; {side:?}; dense fallbacks {fallbacks}");
    assert!(agreement.programs > 10_000, "{agreement:?}");
    assert_eq!(*fallbacks, 0);
    assert!(agreement.max_gap <= 1e-8);
    assert!(agreement.max_reference_gap <= 1e-8, "{agreement:?}");
    assert!(side.max_kkt <= 1e-10, "KKT residual {:e}", side.max_kkt);
    assert_eq!(side.f32_failures, 0);
    // Issue #13's 1e-4, on every step (measured 1.7e-7; 5.1e-4 on two
    // torque-slack steps with the f32 feasibility tolerance at 64 ulp,
    // `Tolerances::for_type`).
    assert!(
        side.max_f32_rel <= 1e-4,
        "f32 vs f64: {:e}",
        side.max_f32_rel
    );
    assert_eq!(side.f32_over_1e_4, 0, "{side:?}");
}

/// Random programs, classified by the number of constraints the dense
/// solution has active in each part.
#[test]
fn agrees_with_clarabel_with_one_two_and_three_active_rows_per_part() {
    let cfg = QpConfig::clarabel(PaperConfig::compliant());
    let (spec, _) = cfg.validate().unwrap();
    let g = Geometry::new(cfg.paper.manipulator.geometry).unwrap();
    let mut program = Program::new(spec);
    let mut rng = Rng(0xD0_5E);
    let lh = spec.thrust_scale_n;
    let mut clarabel: Option<ClarabelBackend> = None;
    let mut dense: Option<DenseBackend<f64>> = None;
    // [part][active count] cases seen, and the agreement per class.
    let mut seen = [[0u32; 4]; 2];
    let mut agreement: [[Agreement; 4]; 2] = Default::default();
    let mut clarabel_failed = 0;
    let mut cases = 0;
    while cases < 4000 {
        let qp = interior_pose(&mut rng, &g);
        let load = match rng.next_u64() % 3 {
            0 => TipLoad::None,
            _ => TipLoad::TipForceManipulator(rng.vec(15.0)),
        };
        let Ok(arm) = linearise(&g, &ArmPose::from_vector(&qp), &load) else {
            continue;
        };
        let spread = [0.3, 1.0, 2.5][(rng.next_u64() % 3) as usize];
        let lam = Vector3::new(
            rng.range(-spread, spread),
            rng.range(-spread, spread),
            rng.range(0.0, 1.0 + spread),
        ) * lh;
        let max_step =
            Vector3::from(cfg.program.max_rate) * cfg.paper.nominal_dt_s * rng.range(0.2, 1.0);
        // Each coordinate asked inside (factor 0.5) or past (factor 2) its
        // rate step, so 0 to 3 pose rows bind.
        let qd = qp
            + Vector3::from_fn(|k, _| {
                let factor = if rng.next_u64().is_multiple_of(2) {
                    0.5
                } else {
                    2.0
                };
                rng.range(-1.0, 1.0) * factor * max_step[k]
            });
        let d = StepData {
            thrust_nominal_n: lam,
            pose_desired: qd,
            max_step,
            arm,
        };
        program.update(&d).unwrap();
        let cl = clarabel.get_or_insert_with(|| {
            ClarabelBackend::new(&program, &ClarabelSettings::default()).unwrap()
        });
        let de = dense
            .get_or_insert_with(|| DenseBackend::new(&program, &DenseSettings::default()).unwrap());
        let mut xd = [0.0; N_VARS];
        de.solve_blocks(&program, &mut xd, Blocks::BOTH).unwrap();
        let (rt, ra) = de.last_kkt_residuals();
        assert!(rt <= 1e-10 && ra <= 1e-10, "KKT residuals {rt:e} {ra:e}");
        let ev = program.evaluate(&xd, 1e-9);
        assert!(
            ev.max_violation <= 1e-9,
            "dense violation {:e}",
            ev.max_violation
        );
        // Active counts: thrust rows and cones, arm rows (sides), at 1e-9.
        let counts = active_counts(&mut program, &xd);
        for part in 0..2 {
            seen[part][counts[part].min(3)] += 1;
        }
        let tol = cfg.program.active_tolerance;
        let mut xc = xd;
        if cl.solve_polished(&mut program, &mut xc, tol).is_err() {
            clarabel_failed += 1;
            continue;
        }
        // The parts share no row: compare each on its own variables.
        for (part, range) in [(0, THRUST..POSE), (1, POSE..N_VARS)] {
            agreement[part][counts[part].min(3)].compare(&program, &xd, &xc, tol, range);
        }
        cases += 1;
    }
    eprintln!("cases by active count [thrust, arm][0, 1, 2, 3+]: {seen:?}; Clarabel failed on {clarabel_failed}");
    assert!(
        clarabel_failed <= cases / 100,
        "Clarabel failed on {clarabel_failed}"
    );
    for part in 0..2 {
        for k in 0..4 {
            eprintln!("part {part}, {k} active: {:?}", agreement[part][k]);
        }
    }
    for k in 1..=2 {
        assert!(
            seen[0][k] >= 50,
            "thrust part with {k} active: {} cases",
            seen[0][k]
        );
    }
    for k in 1..=3 {
        assert!(
            seen[1][k] >= 50,
            "arm part with {k} active: {} cases",
            seen[1][k]
        );
    }
    for row in &agreement {
        for a in row {
            assert!(a.max_gap <= 1e-8);
        }
    }
    // The arm part agrees with the reference everywhere. The thrust part
    // does where nothing or two constraints bind; with one cone active,
    // Clarabel's interior point stays up to 9e-6 off even at gaps of 1e-12
    // (or 1e-14), and the closed form, whose KKT residual is at most
    // 3e-16, has the lower objective there (checked above).
    for a in &agreement[1] {
        assert!(a.max_reference_gap <= 1e-8, "arm: {a:?}");
    }
    for k in [0, 2] {
        assert!(
            agreement[0][k].max_reference_gap <= 1e-8,
            "thrust, {k} active: {:?}",
            agreement[0][k]
        );
    }
    assert!(
        agreement[0][1].max_reference_gap <= 1e-5,
        "{:?}",
        agreement[0][1]
    );
}

/// Active constraints of each part at `x` (thrust: min row and the two
/// cones; arm: tagged row sides), within 1e-9 (scaled).
fn active_counts(program: &mut Program, x: &[f64; N_VARS]) -> [usize; 2] {
    let arm = program.arm_rows();
    let u = |i: usize| x[i] * program.column_scale()[i];
    let mut thrust = 0;
    let mut arm_count = 0;
    let a = program.a().clone();
    let mut ax = vec![0.0; program.rows().len()];
    for c in 0..N_VARS {
        for k in a.colptr[c]..a.colptr[c + 1] {
            ax[a.rowval[k]] += a.nzval[k] * x[c];
        }
    }
    for (r, row) in program.rows().iter().enumerate() {
        // Tagged sides only: the untagged `σ >= 0` rows bind whenever no
        // torque cap is exceeded.
        for (bound, sign, tag) in [
            (row.lower, -1.0, row.tag_lower),
            (row.upper, 1.0, row.tag_upper),
        ] {
            if tag != 0 && bound.is_finite() && sign * (bound - ax[r]) / row.scale <= 1e-9 {
                if arm.contains(&r) {
                    arm_count += 1;
                } else {
                    thrust += 1;
                }
            }
        }
    }
    for soc in program.socs() {
        let head = soc.head_constant + (0..3).map(|i| soc.head_thrust[i] * u(i)).sum::<f64>();
        let tail = soc.tail.iter().map(|&i| u(i) * u(i)).sum::<f64>().sqrt();
        if head - tail <= 1e-9 {
            thrust += 1;
        }
    }
    [thrust, arm_count]
}

/// The caps are the module doc's bound for each arm part.
#[test]
fn iteration_caps_are_the_proven_bound() {
    let c = QpController::new(QpConfig::dense(PaperConfig::compliant())).unwrap();
    let b = DenseBackend::<f64>::new(c.program(), &DenseSettings::default()).unwrap();
    // Pose rows only: n = 3, 3 two-sided rows.
    assert_eq!(b.iteration_cap(0), 111);
    assert_eq!(b.iteration_cap(0), iteration_bound(3, 3, 0));
    // Servo rows: 6 two-sided rows in 3 variables.
    assert_eq!(b.iteration_cap(ArmGroups::SERVO), iteration_bound(3, 6, 0));
    // Every group: n = 6, 6 two-sided rows, 12 one-sided.
    assert_eq!(b.iteration_cap(ArmGroups::ALL), 969_800);
}

/// A point the solver cannot verify is never sent: with a KKT tolerance
/// that only an exact point meets, every step whose point is not exact
/// falls back to the documented saturated command (status `fallback`,
/// counted as a verification failure), and the next verifiable step is
/// solved again. The exact points are the box-first ones (an arm part
/// whose minimiser over its one-variable bounds satisfies every row, no
/// iteration: its stationarity residual is exactly zero in w); every point
/// that took an iteration falls back.
#[test]
fn an_unverifiable_point_ends_in_the_fallback() {
    let paper = PaperConfig::compliant();
    let mut strict = QpConfig::dense(paper);
    strict.solver = apm_qp_admittance::SolverConfig::Dense(DenseSettings {
        kkt_tolerance: 1e-300,
    });
    let mut c = QpController::new(strict).unwrap();
    let inputs = varied_inputs();
    let (mut fell_back, mut exact) = (0, 0);
    for (m, sp) in inputs.iter().take(200) {
        let cmd = c.step(m, sp, 0.01).unwrap();
        let trace = c.last_trace().unwrap();
        if cmd.status != Status::Fallback {
            assert_eq!(trace.iterations, 0, "an iterated point passed 1e-300");
            exact += 1;
        }
        if cmd.status == Status::Fallback {
            fell_back += 1;
            assert_eq!(
                trace.failure,
                Some(apm_qp_admittance::SolveFailure::Verification)
            );
            // The fallback: q_des clamped into the box ∩ rate bounds.
            let bounds = c.program().pose_bounds();
            for k in 0..3 {
                let want = trace.pose_desired[k].clamp(bounds[k].0, bounds[k].1);
                assert!(
                    (trace.sent.1[k] - want).abs() <= 1e-15,
                    "{k}: {} vs {want}",
                    trace.sent.1[k]
                );
            }
        }
    }
    eprintln!("{fell_back} fallbacks, {exact} exact points of 200");
    assert!(
        fell_back >= 50 && exact >= 50,
        "{fell_back} fallbacks, {exact} exact"
    );
    assert_eq!(c.stats().fallbacks, fell_back);
    assert_eq!(
        c.stats().failures[apm_qp_admittance::SolveFailure::Verification.index()],
        fell_back
    );
}

/// A thrust weight the closed form does not cover is refused at set-up.
#[test]
fn a_non_axisymmetric_thrust_weight_is_refused() {
    let mut cfg = QpConfig::dense(PaperConfig::compliant());
    cfg.program.thrust_weight = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    match QpController::new(cfg) {
        Err(apm_qp_admittance::QpConfigError::Setup(
            apm_qp_admittance::solver::SetupError::DenseThrustWeight { asymmetry },
        )) => assert_eq!(asymmetry, 1.0),
        other => panic!("expected DenseThrustWeight, got {other:?}"),
    }
}
