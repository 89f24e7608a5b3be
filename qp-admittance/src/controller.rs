//! The constrained controller: the paper's plan, the program, the paper's
//! output stage.
//!
//! ```text
//! plan  = PaperController::plan(m, sp, dt)        f̃_e, admittance, eq. 9 → Λ_nom; q_des; q_p
//! load  = f̃_e at the tip (single-point contact), or the measured servo torques
//! Λ_d   = Λ_nom within ρ_d λ_max, minimiser unchanged (ProgramConfig::limit_demand)
//! lin   = linearise(q_p, load)                    Θ, J, κ, ∇κ, τ, ∂τ/∂q at q_p
//! x*    = argmin program(Λ_d, q_des, lin, q̇_max min(dt, dt_nominal))
//!       (a block, thrust or arm, whose nominal point is feasible takes it as
//!       its x*, the solver sees the other; both: no solve; see ProgramConfig::always_solve)
//! polish x* on its active set (exact equality-constrained solve per solved block)
//! check x* (finite, every row within verify_tolerance, IK(q*) exists), snap it
//!       exactly inside the pose bounds and the thrust limits
//! cmd   = PaperController::finish(plan, Λ*, q*)   decomposition for ψ_r, IK, commit
//! ```
//!
//! The seam: `finish(plan, Λ_nom, q_des)` is the paper's step exactly, so when
//! no constraint binds the program's minimiser is `(Λ_nom, q_des)` and the
//! command equals the paper's to solver tolerance (the property tests).
//!
//! **Tip load.** f̃_e is the force on the base from its surroundings; under
//! the paper's single-point-contact assumption it acts at the tool tip, so
//! the tip carries `f_M = R_Mᵀ Rᵀ f̃_e` (frame M) and must deliver
//! `−f_M` to hold it; that is the force handed to the torque map
//! (`servo_torques_for_tip_force`, which takes the force the tip delivers).
//! Below `contact_force_threshold_n` the estimate is taken as no contact.
//! When a frame carries `servo_torques_nm` those present torques are used
//! instead (their generalised force `Jᵀ τ`, held over the step).
//!
//! **Fallback.** Any [`SolveFailure`] sends the saturated analytic command:
//! Λ_nom saturated into the program's thrust limits by the rule the
//! program itself realises (`ThrustLimits::saturate`: vertical priority,
//! `apm_core::laws::decomposition`) and q_des
//! clamped into the box ∩ rate bounds; the status is `Fallback` and the
//! failure is counted in [`QpStats`].
//!
//! **Thrust limits.** The program's limits lie inside the decomposition's
//! (`PaperConfig.thrust`, checked by the config), and a verified solution is
//! snapped exactly into them, so `finish`'s decomposition never saturates a
//! program solution (and its bits, should they ever appear, are kept).

use crate::backend::{Backend, Polished, SetupError, SolveFailure, SolveQuality, SolveReport};
use crate::config::{QpConfig, QpConfigError, SolverConfig};
use crate::dense_backend::DenseBackend;
use crate::linearise::{generalised_force_from_torques, linearise, LinearisationBounds, TipLoad};
use crate::program::{Blocks, Program, StepData, N_VARS, POSE};
use crate::solver::{ClarabelBackend, OsqpBackend};
use apm_core::controller::Controller;
use apm_core::interface::{ActiveSet, Command, Measurements, Setpoint, Status, StepError};
use apm_core::kinematics::ArmPose;
use apm_core::laws::decomposition::ThrustLimits;
use apm_core::paper::{PaperController, Plan};
use nalgebra::Vector3;

/// Counters of the steps a controller has run since it was built or reset.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct QpStats {
    /// Steps that produced a command.
    pub steps: u64,
    /// Steps whose program was solved and passed verification, or whose
    /// nominal point was the minimiser.
    pub solved: u64,
    /// Of those, steps that took the nominal point without calling the
    /// solver (`always_solve = false`).
    pub skipped: u64,
    /// Steps that sent the fallback command.
    pub fallbacks: u64,
    /// Fallbacks by cause, indexed like [`SolveFailure::ALL`].
    pub failures: [u64; 10],
    /// Steps at which each [`ActiveSet`] bit was set, in bit order.
    pub active_steps: [u64; ActiveSet::COUNT],
    /// Steps with any constraint active (status `Constrained`).
    pub constrained_steps: u64,
    /// Solves the solver reported as inaccurate (still verified).
    pub inaccurate: u64,
    /// Solves that stopped at OSQP's iteration limit and whose last iterate
    /// the polish made an exact KKT point, so the step kept it
    /// ([`SolveQuality::Unconverged`]).
    pub unconverged_polished: u64,
    /// Steps whose first solution failed verification and that were solved
    /// again with the back end's second chance (OSQP's polish,
    /// `OsqpSettings::polish_retry`).
    pub resolved: u64,
    /// Solver iterations, summed.
    pub iterations: u64,
    /// Steps whose torque map refused the linearisation point (torque rows
    /// relaxed for the step).
    pub torque_unavailable: u64,
    /// Largest torque slack seen, N·m (how far the caps had to give).
    pub max_torque_excess_nm: f64,
}

/// What the last step did, for tests and logging.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepTrace {
    /// Λ_nom, N.
    pub thrust_nominal_n: Vector3<f64>,
    /// q_des.
    pub pose_desired: Vector3<f64>,
    /// The solver's point (unscaled Λ \[N\], q, s \[N·m\]) before snapping;
    /// `None` when the step fell back before a point existed.
    pub raw_solution: Option<(Vector3<f64>, Vector3<f64>, Vector3<f64>)>,
    /// The thrust vector and pose handed to `finish`.
    pub sent: (Vector3<f64>, Vector3<f64>),
    /// Why the step fell back, if it did.
    pub failure: Option<SolveFailure>,
    /// Active constraints.
    pub active: ActiveSet,
    /// Largest scaled violation of the solver's point.
    pub max_violation: f64,
    /// Solver iterations.
    pub iterations: u32,
}

/// The paper's law with the program between its plan and its output
/// stage, the program solved by the back end `B` (by default the one the
/// config's [`SolverConfig`] names, [`AnyBackend`]).
pub struct QpController<B: Backend = AnyBackend> {
    config: QpConfig,
    paper: PaperController<f64>,
    program: Program,
    backend: B,
    limits: ThrustLimits<f64>,
    bounds: LinearisationBounds,
    x: [f64; N_VARS],
    x_initial: [f64; N_VARS],
    stats: QpStats,
    trace: Option<StepTrace>,
}

impl<B: Backend> core::fmt::Debug for QpController<B> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("QpController")
            .field("solver", &self.backend.name())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl QpController {
    /// Validates `config` ([`QpConfig::validate`]) and builds the solver it
    /// names once.
    pub fn new(config: QpConfig) -> Result<Self, QpConfigError> {
        let solver = config.solver;
        Self::with_backend(config, &solver)
    }
}

impl<B: Backend> QpController<B> {
    /// Validates `config` ([`QpConfig::validate`]) and builds the back end
    /// `B` once with `settings`: those of `config.solver`, which also sets
    /// the program's cone model ([`QpController::new`] passes it itself to
    /// [`AnyBackend`]).
    pub fn with_backend(config: QpConfig, settings: &B::Settings) -> Result<Self, QpConfigError> {
        let (spec, bounds) = config.validate()?;
        let paper = PaperController::new(config.paper).map_err(QpConfigError::Paper)?;
        let mut program = Program::new(spec);
        // Set the solver up on representative data (default pose, hover
        // thrust, a 1 N tip load) so its equilibration sees typical values.
        let geometry = *paper.manipulator().geometry();
        let pose = config.paper.manipulator.default_pose;
        let load = TipLoad::TipForceManipulator(Vector3::new(0.0, 0.0, 1.0));
        let arm = linearise(&geometry, &pose, &load).map_err(|e| {
            QpConfigError::Geometry(format!("the default pose cannot be linearised: {e}"))
        })?;
        let hover = Vector3::new(0.0, 0.0, spec.thrust_scale_n);
        let data = StepData {
            thrust_nominal_n: hover,
            pose_desired: pose.to_vector(),
            max_step: Vector3::from(config.program.max_rate) * config.paper.nominal_dt_s,
            arm,
        };
        program
            .update(&data)
            .map_err(|e| QpConfigError::Geometry(e.to_string()))?;
        let backend = B::new(&program, settings).map_err(QpConfigError::Setup)?;
        let x_initial = program.scale(&hover, &pose.to_vector(), &Vector3::zeros());
        let mut me = Self {
            limits: config.program.thrust,
            config,
            paper,
            program,
            backend,
            bounds,
            x: x_initial,
            x_initial,
            stats: QpStats::default(),
            trace: None,
        };
        me.backend.restart(&x_initial);
        Ok(me)
    }

    /// The validated configuration.
    pub fn config(&self) -> &QpConfig {
        &self.config
    }

    /// The wrapped paper controller (its state is this controller's).
    pub fn paper(&self) -> &PaperController<f64> {
        &self.paper
    }

    /// The program as last written (for tests and logging).
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// The linearisation error bounds the config was checked against.
    pub fn linearisation_bounds(&self) -> &LinearisationBounds {
        &self.bounds
    }

    /// Counters since construction or the last reset.
    pub fn stats(&self) -> &QpStats {
        &self.stats
    }

    /// What the last successful step did.
    pub fn last_trace(&self) -> Option<&StepTrace> {
        self.trace.as_ref()
    }

    /// "clarabel", "osqp" or "dense".
    pub fn solver_name(&self) -> &'static str {
        self.backend.name()
    }

    /// The tip load of this step (module doc).
    fn tip_load(&self, plan: &Plan<f64>, m: &Measurements<f64>) -> Result<TipLoad, SolveFailure> {
        let geometry = self.paper.manipulator().geometry();
        if let Some(t) = &m.servo_torques_nm {
            let f = generalised_force_from_torques(geometry, &plan.arm_pose_previous, t)
                .map_err(|_| SolveFailure::Linearisation)?;
            return Ok(TipLoad::Generalised(f));
        }
        let f = plan.force_estimate_world;
        if f.norm() < self.config.program.contact_force_threshold_n {
            return Ok(TipLoad::None);
        }
        // Load on the tip, frame M: R_Mᵀ Rᵀ f̃_e; the tip delivers its negative.
        let on_tip = geometry.mount_rotation_body().transpose() * (plan.rotation.transpose() * f);
        Ok(TipLoad::TipForceManipulator(-on_tip))
    }

    /// Writes, solves, verifies and snaps one program; returns what to send.
    fn solve(
        &mut self,
        plan: &Plan<f64>,
        m: &Measurements<f64>,
        dt: f64,
        trace: &mut StepTrace,
    ) -> Result<(Vector3<f64>, Vector3<f64>, ActiveSet, bool), SolveFailure> {
        let load = self.tip_load(plan, m)?;
        let geometry = *self.paper.manipulator().geometry();
        let arm = linearise(&geometry, &plan.arm_pose_previous, &load)
            .map_err(|_| SolveFailure::Linearisation)?;
        let torque_missing = !matches!(load, TipLoad::None) && !arm.torque_valid;
        let data = StepData {
            thrust_nominal_n: self
                .config
                .program
                .limit_demand(&plan.thrust_vector_nominal),
            pose_desired: plan.arm_pose_desired.to_vector(),
            max_step: Vector3::from(self.config.program.max_rate)
                * dt.min(self.config.paper.nominal_dt_s),
            arm,
        };
        self.program.update(&data).map_err(|_| SolveFailure::Data)?;
        let p = &self.config.program;
        let nominal = self.program.scale(
            &data.thrust_nominal_n,
            &data.pose_desired,
            &Vector3::zeros(),
        );
        let at_nominal = self.program.evaluate(&nominal, p.active_tolerance);
        let blocks = if p.always_solve {
            Blocks::BOTH
        } else {
            Blocks {
                thrust: !at_nominal.clear.thrust,
                arm: !at_nominal.clear.arm,
            }
        };
        if !blocks.thrust && !blocks.arm {
            // The nominal point is the exact minimiser (ProgramConfig::always_solve).
            trace.raw_solution = Some(self.program.unscale(&nominal));
            self.stats.skipped += 1;
            return Ok((
                data.thrust_nominal_n,
                data.pose_desired,
                ActiveSet::default(),
                torque_missing,
            ));
        }
        // A block whose nominal point is clear takes it as it is (its exact
        // minimiser, as above); the solver sees the other.
        if !blocks.thrust {
            self.x[..POSE].copy_from_slice(&nominal[..POSE]);
        }
        if !blocks.arm {
            self.x[POSE..].copy_from_slice(&nominal[POSE..]);
        }
        let polished = self.backend.solve_polished_blocks(
            &mut self.program,
            &mut self.x,
            blocks,
            p.active_tolerance,
        )?;
        let report = polished.report;
        trace.iterations = report.iterations;
        match report.quality {
            SolveQuality::Solved => {}
            SolveQuality::Inaccurate => self.stats.inaccurate += 1,
            SolveQuality::Unconverged => self.stats.unconverged_polished += 1,
        }
        if polished.resolved {
            self.stats.resolved += 1;
        }
        self.stats.iterations += u64::from(report.iterations);
        let ev = self.program.evaluate(&self.x, p.active_tolerance);
        trace.raw_solution = Some(self.program.unscale(&self.x));
        trace.max_violation = ev.max_violation;
        if !(ev.max_violation <= p.verify_tolerance) {
            return Err(SolveFailure::Verification);
        }
        // Snap exactly inside the pose bounds and the thrust limits.
        let bounds = self.program.pose_bounds();
        let (raw, raw_q, _) = self.program.unscale(&self.x);
        let mut q = Vector3::zeros();
        for i in 0..3 {
            q[i] = raw_q[i].clamp(bounds[i].0, bounds[i].1);
        }
        // The workspace's one saturation (vertical priority): the identity
        // inside the limits, else a change within the verify tolerance.
        let lam = self.limits.saturate(&raw).0;
        if geometry.inverse(&ArmPose::from_vector(&q)).is_err() {
            return Err(SolveFailure::Unreachable);
        }
        self.stats.max_torque_excess_nm = self.stats.max_torque_excess_nm.max(ev.torque_excess_nm);
        Ok((lam, q, ev.active, torque_missing))
    }

    /// The saturated analytic command (module doc, "Fallback").
    fn fallback(&self, plan: &Plan<f64>, dt: f64) -> (Vector3<f64>, Vector3<f64>, ActiveSet) {
        let (lam, mut active) = self.limits.saturate(&plan.thrust_vector_nominal);
        let p = &self.config.program;
        let step_dt = dt.min(self.config.paper.nominal_dt_s);
        let q =
            crate::embedded::fallback_pose(plan, &p.workspace, &p.max_rate, step_dt, &mut active);
        (lam, q, active)
    }
}

impl<B: Backend> Controller<f64> for QpController<B> {
    fn step(
        &mut self,
        m: &Measurements<f64>,
        sp: &Setpoint<f64>,
        dt: f64,
    ) -> Result<Command<f64>, StepError<f64>> {
        let plan = self.paper.plan(m, sp, dt)?;
        let mut trace = StepTrace {
            thrust_nominal_n: plan.thrust_vector_nominal,
            pose_desired: plan.arm_pose_desired.to_vector(),
            raw_solution: None,
            sent: (Vector3::zeros(), Vector3::zeros()),
            failure: None,
            active: ActiveSet::default(),
            max_violation: 0.0,
            iterations: 0,
        };
        let outcome = self.solve(&plan, m, dt, &mut trace);
        let (lam, q, active, status, torque_missing) = match outcome {
            Ok((lam, q, active, missing)) => {
                let status = if active.is_empty() {
                    None
                } else {
                    Some(Status::Constrained)
                };
                (lam, q, active, status, missing)
            }
            Err(f) => {
                trace.failure = Some(f);
                let (lam, q, active) = self.fallback(&plan, dt);
                (lam, q, active, Some(Status::Fallback), false)
            }
        };
        let mut cmd = self.paper.finish(&plan, &lam, &ArmPose::from_vector(&q))?;
        if let Some(s) = status {
            cmd.status = s;
        }
        cmd.active.0 |= active.0;
        // Commit the counters only now that the step succeeded.
        let s = &mut self.stats;
        s.steps += 1;
        match trace.failure {
            Some(f) => {
                s.fallbacks += 1;
                s.failures[f.index()] += 1;
                self.backend
                    .restart(&self.program.scale(&lam, &q, &Vector3::zeros()));
            }
            None => s.solved += 1,
        }
        if torque_missing {
            s.torque_unavailable += 1;
        }
        if !cmd.active.is_empty() {
            s.constrained_steps += 1;
        }
        for (bit, count) in s.active_steps.iter_mut().enumerate() {
            if cmd.active.contains(1 << bit) {
                *count += 1;
            }
        }
        trace.sent = (lam, q);
        trace.active = cmd.active;
        self.trace = Some(trace);
        Ok(cmd)
    }

    fn command_limits(&self) -> apm_core::safety::CommandLimits<f64> {
        self.paper.command_limits()
    }

    fn hover_thrust_n(&self) -> f64 {
        self.paper.hover_thrust_n()
    }

    fn reset(&mut self) {
        self.paper.reset();
        self.x = self.x_initial;
        self.backend.restart(&self.x_initial);
        self.stats = QpStats::default();
        self.trace = None;
    }
}

/// The back end a [`SolverConfig`] names, boxed (the dense solver's arrays
/// are large): each call goes to the one inside.
pub enum AnyBackend {
    /// The dense solver (f64).
    Dense(Box<DenseBackend<f64>>),
    /// Clarabel.
    Clarabel(Box<ClarabelBackend>),
    /// OSQP.
    Osqp(Box<OsqpBackend>),
}

/// `$call` on the back end inside `$any`, bound to `$b`.
macro_rules! inside {
    ($any:expr, $b:ident => $call:expr) => {
        match $any {
            AnyBackend::Dense($b) => $call,
            AnyBackend::Clarabel($b) => $call,
            AnyBackend::Osqp($b) => $call,
        }
    };
}

impl Backend for AnyBackend {
    type Settings = SolverConfig;

    fn new(program: &Program, settings: &SolverConfig) -> Result<Self, SetupError> {
        Ok(match settings {
            SolverConfig::Clarabel(s) => {
                AnyBackend::Clarabel(Box::new(ClarabelBackend::new(program, s)?))
            }
            SolverConfig::Osqp(s) => AnyBackend::Osqp(Box::new(OsqpBackend::new(program, s)?)),
            SolverConfig::Dense(s) => AnyBackend::Dense(Box::new(DenseBackend::new(program, s)?)),
        })
    }

    fn name(&self) -> &'static str {
        inside!(self, b => b.name())
    }

    fn solve_blocks(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Result<SolveReport, SolveFailure> {
        inside!(self, b => b.solve_blocks(program, x, blocks))
    }

    fn retry(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Option<Result<SolveReport, SolveFailure>> {
        inside!(self, b => b.retry(program, x, blocks))
    }

    fn solve_polished_blocks(
        &mut self,
        program: &mut Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
        tol: f64,
    ) -> Result<Polished, SolveFailure> {
        inside!(self, b => b.solve_polished_blocks(program, x, blocks, tol))
    }

    fn restart(&mut self, x: &[f64; N_VARS]) {
        inside!(self, b => b.restart(x))
    }
}
