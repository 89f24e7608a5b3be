//! `qp-dense` in any float type, `no_std` and allocation-free: the step of
//! [`crate::QpController`] with [`crate::DenseBackend`] (plan → program →
//! dense solve → verify → snap → finish, with the same fallback), written
//! for the exact cone model directly on fixed arrays in `T` instead of on
//! the solver-neutral, `f64`, heap-built [`crate::program::Program`]. It is
//! what the firmware example runs in `f32` on a Cortex-M4F (a controller
//! whose program were formed in `f64` would run it in software floating
//! point there).
//!
//! The formulas are those of [`crate::program`] (rows, scaling, reduction,
//! evaluation) and of [`crate::solver::DenseBackend`] (the thrust part's
//! closed form, the arm part posed around the centre of the present pose
//! bounds, warm-started from the last active set); the tests hold its `f64`
//! commands to the registry's `qp-dense` on the firmware's frame sequence.
//! What it leaves out:
//!
//! - the polyhedral cone model (Clarabel and OSQP only);
//! - a thrust weight other than `W_Λ = diag(w_h, w_h, w_z)` (the dense
//!   set-up refuses one too; the default is `I`): the thrust part's
//!   minimiser does not depend on `w_h` or `w_z`;
//! - [`crate::QpConfig::validate`]'s geometric checks (workspace
//!   singularity and conditioning, linearisation error bounds against the
//!   margins), which sweep the workspace: they hold for a configuration
//!   that [`EmbeddedConfig::from_program`] converts from a validated
//!   [`crate::QpConfig`] (host side), and for [`EmbeddedConfig::for_paper`],
//!   whose values a test holds to [`crate::ProgramConfig::for_paper`].
//!   [`EmbeddedQp::new`] checks what a step relies on (finite, positive,
//!   ordered values; weights positive definite).

use crate::dense::{iteration_bound, ActiveSetQp, DenseFailure, ThrustProblem, Tolerances};
use apm_core::controller::Controller;
use apm_core::interface::{ActiveSet, Command, Measurements, Setpoint, Status, StepError};
use apm_core::kinematics::{ArmPose, Geometry, KinematicsError, Leg, WorkspaceBox};
use apm_core::laws::decomposition::ThrustLimits;
use apm_core::paper::{PaperConfig, PaperConfigError, PaperController, Plan};
use apm_core::scalar::{infinity, is_nan, lit, max_num, min_num, Real};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// Row unit of the z_e bounds, m ([`crate::program`]'s).
const Z_SCALE_M: f64 = 0.1;
/// Offsets of the arm row groups (the program's order).
const POSE_ROWS: usize = 0;
const SERVO_ROWS: usize = 3;
const CLOSURE_ROWS: usize = 6;
const TORQUE_PLUS_ROWS: usize = 9;
const TORQUE_MINUS_ROWS: usize = 12;
const SLACK_ROWS: usize = 15;
const ARM_ROWS: usize = 18;
/// Program index of the first arm row in the exact model (after the
/// vertical row): row ids are `2 × (ARM_ROW + offset)` (+1 for an upper
/// side), as [`crate::solver::DenseBackend`] numbers them.
const ARM_ROW: usize = 1;

/// The arm row groups (bits, [`crate::program::ArmGroups`]'s).
const SERVO: u8 = 1;
const CLOSURE: u8 = 2;
const TORQUE: u8 = 4;

/// The program's settings in `T`: [`crate::ProgramConfig`]'s fields that
/// the exact-cone dense step uses, with the embedded [`PaperConfig`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmbeddedConfig<T: Real> {
    /// The paper's controller.
    pub paper: PaperConfig<T>,
    /// `W_q` on (z_e \[m\], θ_e \[rad\], ψ_e \[rad\]), symmetric positive definite.
    pub pose_weight: [[T; 3]; 3],
    /// The program's thrust limits (inside the decomposition's).
    pub thrust: ThrustLimits<T>,
    /// The workspace box.
    pub workspace: WorkspaceBox<T>,
    /// `q̇_max` per pose coordinate.
    pub max_rate: [T; 3],
    /// `m_Θ`, rad.
    pub servo_margin_rad: T,
    /// `κ_min` in (0, 1).
    pub closure_margin: T,
    /// `ρ₁`, per N·m of slack.
    pub torque_slack_linear: T,
    /// `ρ₂`, per (N·m)² of slack.
    pub torque_slack_quadratic: T,
    /// Force estimate below which there is no contact load, N.
    pub contact_force_threshold_n: T,
    /// Scaled margin at which a constraint counts as active.
    pub active_tolerance: T,
    /// Largest scaled violation a solved point may have.
    pub verify_tolerance: T,
    /// Solve even when the nominal point is clear.
    pub always_solve: bool,
    /// The demand is limited to this many `λ_max` before the program.
    pub demand_limit_ratio: T,
    /// The dense solver's KKT tolerance (`f32` uses at least its own 1e-4,
    /// [`Tolerances::for_type`]).
    pub kkt_tolerance: T,
}

impl<T: Real> EmbeddedConfig<T> {
    /// The defaults of [`crate::ProgramConfig::for_paper`] and
    /// [`crate::DenseSettings`] (a test holds them equal).
    pub fn for_paper(paper: PaperConfig<T>) -> Self {
        let t = &paper.thrust;
        let z = T::zero();
        Self {
            pose_weight: [[lit(1e4), z, z], [z, lit(1e2), z], [z, z, lit(1e2)]],
            thrust: ThrustLimits {
                min_thrust_n: t.min_thrust_n * lit(1.05),
                max_thrust_n: t.max_thrust_n * lit(0.98),
                max_tilt_rad: t.max_tilt_rad - lit(0.02),
            },
            workspace: WorkspaceBox::paper(),
            max_rate: [lit(0.1), T::one(), T::one()],
            servo_margin_rad: lit(0.05),
            closure_margin: lit(0.05),
            torque_slack_linear: lit(100.0),
            torque_slack_quadratic: lit(1e4),
            contact_force_threshold_n: T::one(),
            active_tolerance: lit(1e-6),
            verify_tolerance: lit(1e-4),
            always_solve: false,
            demand_limit_ratio: lit(4.0),
            kkt_tolerance: lit(1e-10),
            paper,
        }
    }

    /// `demand_n` limited as [`crate::ProgramConfig::limit_demand`] does.
    pub fn limit_demand(&self, demand_n: &Vector3<T>) -> Vector3<T> {
        let limit = self.demand_limit_ratio * self.thrust.max_thrust_n;
        let mut out = *demand_n;
        out.z = out.z.clamp(-limit, limit);
        let a = max_num(out.x.abs(), out.y.abs());
        if a > T::zero() {
            let (ux, uy) = (out.x / a, out.y / a);
            let un = (ux * ux + uy * uy).sqrt();
            if a * un > limit {
                out.x = ux / un * limit;
                out.y = uy / un * limit;
            }
        }
        out
    }
}

#[cfg(feature = "std")]
impl EmbeddedConfig<f64> {
    /// A [`crate::QpConfig`] with the dense solver, as the embedded step
    /// takes it (validate it first: module doc); refused for another
    /// solver (`field` "solver") or a thrust weight other than
    /// `diag(w_h, w_h, w_z)` (`field` "thrust_weight").
    pub fn from_program(config: &crate::QpConfig) -> Result<Self, EmbeddedConfigError<f64>> {
        let crate::SolverConfig::Dense(dense) = config.solver else {
            return Err(EmbeddedConfigError::Value {
                field: "solver",
                value: f64::NAN,
            });
        };
        let p = &config.program;
        let w = &p.thrust_weight;
        // diag(w_h, w_h, w_z), the dense back end's rule.
        let axisymmetric =
            (0..3).all(|i| (0..3).all(|j| i == j || w[i][j] == 0.0)) && w[0][0] == w[1][1];
        if !axisymmetric {
            return Err(EmbeddedConfigError::Value {
                field: "thrust_weight",
                value: w[2][2],
            });
        }
        Ok(Self {
            paper: config.paper,
            pose_weight: p.pose_weight,
            thrust: p.thrust,
            workspace: p.workspace,
            max_rate: p.max_rate,
            servo_margin_rad: p.servo_margin_rad,
            closure_margin: p.closure_margin,
            torque_slack_linear: p.torque_slack_linear,
            torque_slack_quadratic: p.torque_slack_quadratic,
            contact_force_threshold_n: p.contact_force_threshold_n,
            active_tolerance: p.active_tolerance,
            verify_tolerance: p.verify_tolerance,
            always_solve: p.always_solve,
            demand_limit_ratio: p.demand_limit_ratio,
            kkt_tolerance: dense.kkt_tolerance,
        })
    }
}

/// Why [`EmbeddedQp::new`] refused a configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EmbeddedConfigError<T> {
    /// The paper's controller refused its part.
    Paper(PaperConfigError<T>),
    /// A value is not finite, or out of its range.
    Value {
        /// The field.
        field: &'static str,
        /// The value.
        value: T,
    },
    /// A weight is not symmetric positive definite, or the dense solver
    /// refused its data.
    Dense(DenseFailure<T>),
}

impl<T: fmt::Display + fmt::Debug> fmt::Display for EmbeddedConfigError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EmbeddedConfigError::Paper(e) => write!(f, "paper configuration: {e}"),
            EmbeddedConfigError::Value { field, value } => {
                write!(f, "{field} = {value} is out of range")
            }
            EmbeddedConfigError::Dense(e) => write!(f, "dense solver set-up: {e}"),
        }
    }
}

impl<T: fmt::Display + fmt::Debug> core::error::Error for EmbeddedConfigError<T> {}

/// Why a step fell back (the saturated analytic command was sent).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EmbeddedFailure<T> {
    /// The arm could not be linearised at the previous pose.
    Linearisation,
    /// The step's data are not finite, or the pose bounds are empty.
    Data,
    /// The dense solver returned no point.
    Solver(DenseFailure<T>),
    /// The solved point violates a row by more than the verify tolerance.
    Verification,
    /// The solved pose has no inverse kinematics.
    Unreachable,
}

/// What the last step did (for the firmware's report and the tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmbeddedTrace<T> {
    /// Dense-solver iterations (the arm part's active-set iterations).
    pub iterations: u32,
    /// Whether each block (thrust, arm) went to the solver.
    pub solved: (bool, bool),
    /// The arm part's active rows (ids `2 × row (+1 upper)`), the first
    /// `n_arm_active`.
    pub arm_active: [u16; 6],
    /// How many.
    pub n_arm_active: usize,
    /// The arm row groups kept ([`crate::program::ArmGroups`] bits).
    pub arm_groups: u8,
    /// Why the step fell back, if it did.
    pub failure: Option<EmbeddedFailure<T>>,
    /// The constraints active in the command ([`ActiveSet`] bits).
    pub active: u16,
}

impl<T> Default for EmbeddedTrace<T> {
    fn default() -> Self {
        Self {
            iterations: 0,
            solved: (false, false),
            arm_active: [0; 6],
            n_arm_active: 0,
            arm_groups: 0,
            failure: None,
            active: 0,
        }
    }
}

impl<T> EmbeddedTrace<T> {
    /// The arm part's active rows as a bit mask over their ids (ids are
    /// below 64).
    pub fn arm_active_mask(&self) -> u64 {
        self.arm_active[..self.n_arm_active]
            .iter()
            .fold(0, |m, &id| m | (1u64 << (id & 63)))
    }
}

/// One arm row `lower <= a x <= upper` in the solver's variables
/// (`a = (pose coefficients, slack coefficient)`).
#[derive(Clone, Copy, Debug)]
struct ArmRow<T> {
    pose: [T; 3],
    slack: T,
    lower: T,
    upper: T,
    scale: T,
    tag_lower: u16,
    tag_upper: u16,
}

/// How well a point satisfies the program ([`crate::program::Evaluation`]).
#[derive(Clone, Copy, Debug)]
struct Evaluation<T> {
    max_violation: T,
    active: ActiveSet,
}

/// The arm linearised at `q_p` ([`crate::linearise::ArmLinearisation`]).
#[derive(Clone, Copy, Debug)]
struct Linearisation<T: Real> {
    servo_angles_rad: Vector3<T>,
    servo_jacobian: Matrix3<T>,
    closure: Vector3<T>,
    closure_gradient: Matrix3<T>,
    torque_nm: Vector3<T>,
    torque_jacobian: Matrix3<T>,
    torque_valid: bool,
}

/// The load on the tip ([`crate::linearise::TipLoad`]).
#[derive(Clone, Copy, Debug)]
enum TipLoad<T: Real> {
    None,
    TipForceManipulator(Vector3<T>),
    Generalised(Vector3<T>),
}

/// `qp-dense` in `T` (module doc).
#[derive(Clone, Debug)]
pub struct EmbeddedQp<T: Real> {
    config: EmbeddedConfig<T>,
    paper: PaperController<T>,
    /// `λ_h = m g`, N.
    thrust_scale_n: T,
    /// `e` of q and σ (x = u / e).
    pose_scale: [T; 3],
    slack_scale: [T; 3],
    /// The arm Hessian in x (q then σ).
    hessian: [[T; 6]; 6],
    /// The linear cost of σ in x (constant).
    slack_cost: [T; 3],
    /// `c_q W_q` (the pose block's scaled weight, in u).
    pose_weight: Matrix3<T>,
    thrust: ThrustProblem<T>,
    qps: [ActiveSetQp<T>; 2],
    caps: [u32; 8],
    tol: Tolerances<T>,
    servo_range_rad: (T, T),
    warm: [u16; 6],
    n_warm: usize,
    trace: EmbeddedTrace<T>,
}

fn finite<T: Real>(field: &'static str, value: T) -> Result<(), EmbeddedConfigError<T>> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(EmbeddedConfigError::Value { field, value })
    }
}

fn positive<T: Real>(field: &'static str, value: T) -> Result<(), EmbeddedConfigError<T>> {
    if value.is_finite() && value > T::zero() {
        Ok(())
    } else {
        Err(EmbeddedConfigError::Value { field, value })
    }
}

impl<T: Real> EmbeddedQp<T> {
    /// Checks `config` (module doc: what a step relies on) and sets the
    /// solver up.
    pub fn new(config: EmbeddedConfig<T>) -> Result<Self, EmbeddedConfigError<T>> {
        let paper = PaperController::new(config.paper).map_err(EmbeddedConfigError::Paper)?;
        let c = &config;
        for (field, v) in [
            ("max_rate[0]", c.max_rate[0]),
            ("max_rate[1]", c.max_rate[1]),
            ("max_rate[2]", c.max_rate[2]),
            ("torque_slack_quadratic", c.torque_slack_quadratic),
            ("active_tolerance", c.active_tolerance),
            ("verify_tolerance", c.verify_tolerance),
            ("kkt_tolerance", c.kkt_tolerance),
            ("workspace.tilt_max", c.workspace.tilt_max),
            ("thrust.min_thrust_n", c.thrust.min_thrust_n),
        ] {
            positive(field, v)?;
        }
        for (field, v) in [
            ("servo_margin_rad", c.servo_margin_rad),
            ("closure_margin", c.closure_margin),
            ("torque_slack_linear", c.torque_slack_linear),
            ("contact_force_threshold_n", c.contact_force_threshold_n),
            ("workspace.z_min", c.workspace.z_min),
        ] {
            finite(field, v)?;
            if v < T::zero() {
                return Err(EmbeddedConfigError::Value { field, value: v });
            }
        }
        if !(c.workspace.z_max > c.workspace.z_min) || !c.workspace.z_max.is_finite() {
            return Err(EmbeddedConfigError::Value {
                field: "workspace.z_max",
                value: c.workspace.z_max,
            });
        }
        if !(c.demand_limit_ratio >= T::one()) || !c.demand_limit_ratio.is_finite() {
            return Err(EmbeddedConfigError::Value {
                field: "demand_limit_ratio",
                value: c.demand_limit_ratio,
            });
        }
        let t = &c.paper.thrust;
        if !(c.thrust.min_thrust_n >= t.min_thrust_n) {
            return Err(EmbeddedConfigError::Value {
                field: "thrust.min_thrust_n",
                value: c.thrust.min_thrust_n,
            });
        }
        if !(c.thrust.max_thrust_n <= t.max_thrust_n
            && c.thrust.max_thrust_n > c.thrust.min_thrust_n)
        {
            return Err(EmbeddedConfigError::Value {
                field: "thrust.max_thrust_n",
                value: c.thrust.max_thrust_n,
            });
        }
        if !(c.thrust.max_tilt_rad <= t.max_tilt_rad && c.thrust.max_tilt_rad > T::zero()) {
            return Err(EmbeddedConfigError::Value {
                field: "thrust.max_tilt_rad",
                value: c.thrust.max_tilt_rad,
            });
        }
        let lh = c.paper.mass_kg * c.paper.gravity_mps2;
        positive("mass_kg × gravity_mps2", lh)?;
        // The pose block, divided by its largest diagonal weight; x = u / e
        // with e = 1 / sqrt(P_ii) (crate::program, "Scaling").
        let w = &c.pose_weight;
        let max_diag = w[0][0].max(w[1][1]).max(w[2][2]);
        positive("pose_weight (largest diagonal)", max_diag)?;
        let c_q = T::one() / max_diag;
        let pose_weight = Matrix3::from_fn(|i, j| w[i][j] * c_q);
        let mut pose_scale = [T::one(); 3];
        for k in 0..3 {
            positive("pose_weight (diagonal)", pose_weight[(k, k)])?;
            pose_scale[k] = T::one() / pose_weight[(k, k)].sqrt();
        }
        let caps_nm = c.paper.manipulator.torque_cap_nm;
        let mut slack_scale = [T::one(); 3];
        let mut slack_cost = [T::zero(); 3];
        let mut hessian = [[T::zero(); 6]; 6];
        for i in 0..3 {
            positive("torque_cap_nm", caps_nm[i])?;
            let p = c_q * c.torque_slack_quadratic * caps_nm[i] * caps_nm[i];
            slack_scale[i] = T::one() / p.sqrt();
            hessian[3 + i][3 + i] = p * slack_scale[i] * slack_scale[i];
            slack_cost[i] = c_q * c.torque_slack_linear * caps_nm[i] * slack_scale[i];
            for k in 0..3 {
                hessian[i][k] = pose_weight[(i, k)] * pose_scale[i] * pose_scale[k];
            }
        }
        let mut qps = [ActiveSetQp::new(), ActiveSetQp::new()];
        for (qp, n) in qps.iter_mut().zip([3, 6]) {
            qp.set_hessian(&hessian, n)
                .map_err(EmbeddedConfigError::Dense)?;
        }
        // The iteration cap of each arm part: the proven bound
        // (crate::dense, "Why the iteration cap is enough").
        let mut caps = [0u32; 8];
        for (g, cap) in caps.iter_mut().enumerate() {
            let g = g as u8;
            let n = if g & TORQUE != 0 { 6 } else { 3 };
            let pairs = 3 + if g & SERVO != 0 { 3 } else { 0 };
            let singles =
                if g & CLOSURE != 0 { 3 } else { 0 } + if g & TORQUE != 0 { 9 } else { 0 };
            *cap = iteration_bound(n, pairs, singles);
        }
        // The thrust part in Λ̃ = Λ / λ_h, unit weight (module doc).
        let thrust = ThrustProblem {
            weight_horizontal: T::one(),
            weight_vertical: T::one(),
            min_vertical: c.thrust.min_thrust_n / lh,
            max_magnitude: c.thrust.max_thrust_n / lh,
            tan_max_tilt: c.thrust.max_tilt_rad.tan(),
        };
        if thrust.validate().is_err() {
            return Err(EmbeddedConfigError::Value {
                field: "thrust",
                value: c.thrust.max_tilt_rad,
            });
        }
        let mut tol = Tolerances::<T>::for_type();
        let single = T::default_epsilon() > lit(1e-10);
        tol.kkt = if single {
            c.kkt_tolerance.max(tol.kkt)
        } else {
            c.kkt_tolerance
        };
        let servo_range_rad = paper.manipulator().geometry().servo_range_rad();
        Ok(Self {
            config,
            paper,
            thrust_scale_n: lh,
            pose_scale,
            slack_scale,
            hessian,
            slack_cost,
            pose_weight,
            thrust,
            qps,
            caps,
            tol,
            servo_range_rad,
            warm: [0; 6],
            n_warm: 0,
            trace: EmbeddedTrace::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EmbeddedConfig<T> {
        &self.config
    }

    /// What the last successful step did.
    pub fn last_trace(&self) -> &EmbeddedTrace<T> {
        &self.trace
    }

    /// The tip load of this step ([`crate::controller`], "Tip load").
    fn tip_load(
        &self,
        plan: &Plan<T>,
        m: &Measurements<T>,
    ) -> Result<TipLoad<T>, EmbeddedFailure<T>> {
        let geometry = self.paper.manipulator().geometry();
        if let Some(t) = &m.servo_torques_nm {
            let j = geometry
                .jacobian(&plan.arm_pose_previous)
                .map_err(|_| EmbeddedFailure::Linearisation)?;
            return Ok(TipLoad::Generalised(j.j.transpose() * Vector3::from(*t)));
        }
        let f = plan.force_estimate_world;
        if f.norm() < self.config.contact_force_threshold_n {
            return Ok(TipLoad::None);
        }
        let on_tip = geometry.mount_rotation_body().transpose() * (plan.rotation.transpose() * f);
        Ok(TipLoad::TipForceManipulator(-on_tip))
    }

    /// Writes, solves, verifies and snaps the step's program
    /// ([`crate::controller`]'s `solve`): the thrust vector and pose to
    /// send and the active constraints.
    fn solve(
        &mut self,
        plan: &Plan<T>,
        m: &Measurements<T>,
        dt: T,
        trace: &mut EmbeddedTrace<T>,
    ) -> Result<(Vector3<T>, Vector3<T>, ActiveSet), EmbeddedFailure<T>> {
        let load = self.tip_load(plan, m)?;
        let geometry = *self.paper.manipulator().geometry();
        let qp_pose = plan.arm_pose_previous;
        let lin =
            linearise(&geometry, &qp_pose, &load).map_err(|_| EmbeddedFailure::Linearisation)?;
        let c = self.config;
        let demand = c.limit_demand(&plan.thrust_vector_nominal);
        let q_des = plan.arm_pose_desired.to_vector();
        let step_dt = min_num(dt, c.paper.nominal_dt_s);
        let max_step = Vector3::from(c.max_rate) * step_dt;
        let q_p = qp_pose.to_vector();
        let all_finite = demand.iter().all(|v| v.is_finite())
            && q_des.iter().all(|v| v.is_finite())
            && max_step.iter().all(|v| v.is_finite())
            && q_p.iter().all(|v| v.is_finite())
            && lin.servo_angles_rad.iter().all(|v| v.is_finite())
            && lin.servo_jacobian.iter().all(|v| v.is_finite())
            && lin.closure.iter().all(|v| v.is_finite())
            && lin.closure_gradient.iter().all(|v| v.is_finite())
            && lin.torque_nm.iter().all(|v| v.is_finite())
            && lin.torque_jacobian.iter().all(|v| v.is_finite());
        if !all_finite {
            return Err(EmbeddedFailure::Data);
        }
        let lh = self.thrust_scale_n;
        // Vertical priority, level 1: the vertical row's bound and bit.
        let (lo, top) = (c.thrust.min_thrust_n, c.thrust.max_thrust_n);
        let (vertical, vertical_tag) = if demand.z < lo {
            (lo, ActiveSet::THRUST_MIN)
        } else if demand.z > top {
            (top, ActiveSet::THRUST_MAGNITUDE)
        } else {
            (demand.z, 0)
        };
        let vertical = vertical / lh;

        // The arm rows (crate::program, "Constraints"), in x.
        let e = self.pose_scale;
        let es = self.slack_scale;
        let inf = infinity::<T>();
        let blank = ArmRow {
            pose: [T::zero(); 3],
            slack: T::zero(),
            lower: T::zero(),
            upper: T::zero(),
            scale: T::one(),
            tag_lower: 0,
            tag_upper: 0,
        };
        let mut rows = [blank; ARM_ROWS];
        let w = &c.workspace;
        let box_lo = [w.z_min, -w.tilt_max, -w.tilt_max];
        let box_hi = [w.z_max, w.tilt_max, w.tilt_max];
        let mut bounds = [(T::zero(), T::zero()); 3];
        for i in 0..3 {
            let row = &mut rows[POSE_ROWS + i];
            row.pose[i] = e[i];
            row.scale = if i == 0 { lit(Z_SCALE_M) } else { T::one() };
            let (rate_lo, rate_hi) = (q_p[i] - max_step[i], q_p[i] + max_step[i]);
            (row.lower, row.tag_lower) = if rate_lo > box_lo[i] {
                (rate_lo, ActiveSet::ARM_RATE)
            } else {
                (box_lo[i], ActiveSet::WORKSPACE)
            };
            (row.upper, row.tag_upper) = if rate_hi < box_hi[i] {
                (rate_hi, ActiveSet::ARM_RATE)
            } else {
                (box_hi[i], ActiveSet::WORKSPACE)
            };
            if !(row.lower <= row.upper) {
                return Err(EmbeddedFailure::Data);
            }
            bounds[i] = (row.lower, row.upper);
        }
        let (t_min, t_max) = self.servo_range_rad;
        let jq = lin.servo_jacobian * q_p;
        let kq = lin.closure_gradient * q_p;
        let (tj, tq, tp) = if lin.torque_valid {
            (
                lin.torque_jacobian,
                lin.torque_jacobian * q_p,
                lin.torque_nm,
            )
        } else {
            (Matrix3::zeros(), Vector3::zeros(), Vector3::zeros())
        };
        let caps = c.paper.manipulator.torque_cap_nm;
        for i in 0..3 {
            let cap = caps[i];
            let th = lin.servo_angles_rad[i];
            let servo = &mut rows[SERVO_ROWS + i];
            servo.tag_lower = ActiveSet::SERVO_RANGE;
            servo.tag_upper = ActiveSet::SERVO_RANGE;
            servo.lower = min_num(t_min + c.servo_margin_rad, th) - th + jq[i];
            servo.upper = max_num(t_max - c.servo_margin_rad, th) - th + jq[i];
            let kp = lin.closure[i];
            let closure = &mut rows[CLOSURE_ROWS + i];
            closure.tag_lower = ActiveSet::SERVO_RANGE;
            closure.lower = min_num(c.closure_margin, kp) - kp + kq[i];
            closure.upper = inf;
            let off = (tp[i] - tq[i]) / cap;
            let plus = &mut rows[TORQUE_PLUS_ROWS + i];
            plus.lower = -inf;
            plus.upper = T::one() - off;
            plus.tag_upper = ActiveSet::SERVO_TORQUE;
            plus.slack = -es[i];
            let minus = &mut rows[TORQUE_MINUS_ROWS + i];
            minus.lower = -T::one() - off;
            minus.upper = inf;
            minus.tag_lower = ActiveSet::SERVO_TORQUE;
            minus.slack = es[i];
            let slack = &mut rows[SLACK_ROWS + i];
            slack.slack = es[i];
            slack.upper = inf;
            for k in 0..3 {
                rows[SERVO_ROWS + i].pose[k] = lin.servo_jacobian[(i, k)] * e[k];
                rows[CLOSURE_ROWS + i].pose[k] = lin.closure_gradient[(i, k)] * e[k];
                rows[TORQUE_PLUS_ROWS + i].pose[k] = tj[(i, k)] / cap * e[k];
                rows[TORQUE_MINUS_ROWS + i].pose[k] = tj[(i, k)] / cap * e[k];
            }
        }
        // Each linearised row divided by its 2-norm (Program::normalise_arm_rows).
        let tiny: T = lit(1e-300);
        for row in rows[SERVO_ROWS..SLACK_ROWS].iter_mut() {
            let mut norm2 = T::zero();
            for v in row.pose {
                norm2 += v * v;
            }
            norm2 += row.slack * row.slack;
            let norm = norm2.sqrt();
            if !(norm > tiny && norm.is_finite()) {
                continue;
            }
            let f = T::one() / norm;
            row.pose.iter_mut().for_each(|v| *v *= f);
            row.slack *= f;
            row.lower *= f;
            row.upper *= f;
            row.scale = f;
        }
        let groups = self.reduce(&rows, &bounds);
        trace.arm_groups = groups;

        // The nominal point, and whether each block is clear there.
        let mut x_thrust = [demand.x / lh, demand.y / lh, demand.z / lh];
        let mut x_arm = [T::zero(); 6];
        for k in 0..3 {
            x_arm[k] = q_des[k] / e[k];
        }
        let (solve_thrust, solve_arm) = if c.always_solve {
            (true, true)
        } else {
            let clear = self.clear_at(&x_thrust, &x_arm, vertical, vertical_tag, &rows);
            (!clear.0, !clear.1)
        };
        trace.solved = (solve_thrust, solve_arm);
        if !solve_thrust && !solve_arm {
            return Ok((demand, q_des, ActiveSet::default()));
        }
        let mut iterations = 0;
        if solve_thrust {
            let s = self
                .thrust
                .solve(x_thrust, &self.tol)
                .map_err(EmbeddedFailure::Solver)?;
            x_thrust = s.thrust;
            iterations += s.iterations;
        }
        if solve_arm {
            let (it, x) = self.solve_arm(&rows, &bounds, groups, &q_des)?;
            iterations += it;
            x_arm = x;
            trace.arm_active = self.warm;
            trace.n_arm_active = self.n_warm;
        }
        trace.iterations = iterations;
        let ev = self.evaluate(&x_thrust, &x_arm, vertical, vertical_tag, &rows);
        if !(ev.max_violation <= c.verify_tolerance) {
            return Err(EmbeddedFailure::Verification);
        }
        // Snap exactly inside the pose bounds and the thrust limits.
        let mut q = Vector3::zeros();
        for i in 0..3 {
            q[i] = (x_arm[i] * e[i]).clamp(bounds[i].0, bounds[i].1);
        }
        let raw = Vector3::new(x_thrust[0], x_thrust[1], x_thrust[2]) * lh;
        let lam = c.thrust.saturate(&raw).0;
        // The pose's reachability is checked by the finish (one IK, not
        // two: `PaperController::finish_reachable`).
        Ok((lam, q, ev.active))
    }

    /// The arm groups that may bind somewhere in the present pose box
    /// (crate::program, "Reduction").
    fn reduce(&self, rows: &[ArmRow<T>; ARM_ROWS], bounds: &[(T, T); 3]) -> u8 {
        let m = lit::<T>(100.0) * self.config.active_tolerance;
        let mut lo = [T::zero(); 3];
        let mut hi = [T::zero(); 3];
        for k in 0..3 {
            lo[k] = bounds[k].0 / self.pose_scale[k];
            hi[k] = bounds[k].1 / self.pose_scale[k];
        }
        let holds = |first: usize| {
            rows[first..first + 3].iter().all(|row| {
                let (mut min, mut max) = (T::zero(), T::zero());
                for k in 0..3 {
                    let (a, b) = (row.pose[k] * lo[k], row.pose[k] * hi[k]);
                    min += min_num(a, b);
                    max += max_num(a, b);
                }
                !((row.lower.is_finite() && !((min - row.lower) / row.scale > m))
                    || (row.upper.is_finite() && !((row.upper - max) / row.scale > m)))
            })
        };
        let mut groups = 0;
        if !holds(SERVO_ROWS) {
            groups |= SERVO;
        }
        if !holds(CLOSURE_ROWS) {
            groups |= CLOSURE;
        }
        if !(holds(TORQUE_PLUS_ROWS) && holds(TORQUE_MINUS_ROWS)) {
            groups |= TORQUE;
        }
        groups
    }

    /// The arm part of `groups` by the active-set QP, warm-started, posed
    /// around the centre of the pose bounds
    /// ([`crate::solver::DenseBackend`]'s `solve_arm`): its iterations and
    /// point (σ = 0 without the torque group).
    fn solve_arm(
        &mut self,
        rows: &[ArmRow<T>; ARM_ROWS],
        bounds: &[(T, T); 3],
        groups: u8,
        q_des: &Vector3<T>,
    ) -> Result<(u32, [T; 6]), EmbeddedFailure<T>> {
        let torque = groups & TORQUE != 0;
        let n = if torque { 6 } else { 3 };
        let half: T = lit(0.5);
        let mut centre = [T::zero(); 6];
        for k in 0..3 {
            centre[k] = half * (bounds[k].0 + bounds[k].1) / self.pose_scale[k];
        }
        // The linear cost in x: −c_q W_q q_des ⊙ e for q, c_q ρ₁ τ_max e_σ for σ.
        let qq = -(self.pose_weight * q_des);
        let mut cost = [T::zero(); 6];
        for i in 0..3 {
            cost[i] = qq[i] * self.pose_scale[i];
            cost[3 + i] = self.slack_cost[i];
        }
        let mut lin = [T::zero(); 6];
        for i in 0..n {
            let mut v = cost[i];
            for k in 0..n {
                v += self.hessian[i][k] * centre[k];
            }
            lin[i] = v;
        }
        let qp = &mut self.qps[usize::from(torque)];
        qp.set_linear(&lin).map_err(EmbeddedFailure::Solver)?;
        qp.set_iteration_cap(self.caps[usize::from(groups & 7)]);
        qp.clear_rows();
        let mut push = |offset: usize| -> Result<(), DenseFailure<T>> {
            for (i, row) in rows[offset..offset + 3].iter().enumerate() {
                let mut normal = [T::zero(); 6];
                normal[..3].copy_from_slice(&row.pose);
                if n == 6 {
                    let r = offset + i;
                    if r >= TORQUE_PLUS_ROWS {
                        normal[3 + i] = row.slack;
                    }
                }
                let mut at_centre = T::zero();
                for k in 0..n {
                    at_centre += normal[k] * centre[k];
                }
                let id = (2 * (ARM_ROW + offset + i)) as u16;
                if row.upper.is_finite() {
                    qp.push_row(&normal, row.upper - at_centre, id + 1)?;
                }
                if row.lower.is_finite() {
                    normal.iter_mut().for_each(|v| *v = -*v);
                    qp.push_row(&normal, at_centre - row.lower, id)?;
                }
            }
            Ok(())
        };
        push(POSE_ROWS).map_err(EmbeddedFailure::Solver)?;
        if groups & SERVO != 0 {
            push(SERVO_ROWS).map_err(EmbeddedFailure::Solver)?;
        }
        if groups & CLOSURE != 0 {
            push(CLOSURE_ROWS).map_err(EmbeddedFailure::Solver)?;
        }
        if torque {
            for offset in [TORQUE_PLUS_ROWS, TORQUE_MINUS_ROWS, SLACK_ROWS] {
                push(offset).map_err(EmbeddedFailure::Solver)?;
            }
        }
        let s = qp
            .solve(&self.warm[..self.n_warm], &self.tol)
            .map_err(EmbeddedFailure::Solver)?;
        let mut x = [T::zero(); 6];
        for i in 0..n {
            x[i] = centre[i] + s.x[i];
        }
        self.warm = s.active;
        self.n_warm = s.n_active;
        Ok((s.iterations, x))
    }

    /// Margins of every row and cone at (Λ̃, x_arm)
    /// ([`crate::program::Program::evaluate`], exact model).
    fn evaluate(
        &self,
        thrust: &[T; 3],
        arm: &[T; 6],
        vertical: T,
        vertical_tag: u16,
        rows: &[ArmRow<T>; ARM_ROWS],
    ) -> Evaluation<T> {
        let tol = self.config.active_tolerance;
        let mut out = Evaluation {
            max_violation: T::zero(),
            active: ActiveSet::default(),
        };
        let margin = |m: T, tag: u16, out: &mut Evaluation<T>| {
            let v = if is_nan(m) { infinity::<T>() } else { -m };
            if !(m >= -out.max_violation) {
                out.max_violation = v;
            }
            if m <= tol && tag != 0 {
                out.active.insert(tag);
            }
        };
        // The vertical row, an equality.
        let dev = (thrust[2] - vertical).abs();
        let dv = if is_nan(dev) { infinity::<T>() } else { dev };
        if !(dev <= out.max_violation) {
            out.max_violation = dv;
        }
        if vertical_tag != 0 {
            out.active.insert(vertical_tag);
        }
        for (r, row) in rows.iter().enumerate() {
            let v = row_value(row, r, arm);
            if row.lower.is_finite() {
                margin((v - row.lower) / row.scale, row.tag_lower, &mut out);
            }
            if row.upper.is_finite() {
                margin((row.upper - v) / row.scale, row.tag_upper, &mut out);
            }
        }
        // The cones: ‖Λ̃‖ <= λ_max / λ_h and ‖Λ̃_xy‖ <= tan α Λ̃_z.
        let (ball, tilt) = self.cone_margins(thrust);
        margin(ball, ActiveSet::THRUST_MAGNITUDE, &mut out);
        margin(tilt, ActiveSet::THRUST_TILT, &mut out);
        out
    }

    /// The cones' margins at Λ̃: `λ_max / λ_h − ‖Λ̃‖` and `tan α Λ̃_z −
    /// ‖Λ̃_xy‖` ([`Self::evaluate`] and [`Self::clear_at`]).
    #[inline]
    fn cone_margins(&self, thrust: &[T; 3]) -> (T, T) {
        let [x, y, z] = *thrust;
        let ball = self.thrust.max_magnitude - (x * x + y * y + z * z).sqrt();
        let tilt = self.thrust.tan_max_tilt * z - (x * x + y * y).sqrt();
        (ball, tilt)
    }

    /// Whether each block (thrust, arm) is clear at (Λ̃, x_arm):
    /// [`Self::evaluate`]'s `clear`, which is all the nominal point's
    /// evaluation is used for, so the arm rows end at the first one that is
    /// not clear (each margin is the same number, tested the same way).
    fn clear_at(
        &self,
        thrust: &[T; 3],
        arm: &[T; 6],
        vertical: T,
        vertical_tag: u16,
        rows: &[ArmRow<T>; ARM_ROWS],
    ) -> (bool, bool) {
        let tol = self.config.active_tolerance;
        let not_clear = |m: T, tag: u16| !(m >= T::zero()) || (m <= tol && tag != 0);
        // The vertical row, an equality, and the cones.
        let dev = (thrust[2] - vertical).abs();
        let (ball, tilt) = self.cone_margins(thrust);
        let thrust_clear = dev <= tol
            && vertical_tag == 0
            && !not_clear(ball, ActiveSet::THRUST_MAGNITUDE)
            && !not_clear(tilt, ActiveSet::THRUST_TILT);
        for (r, row) in rows.iter().enumerate() {
            let v = row_value(row, r, arm);
            if (row.lower.is_finite() && not_clear((v - row.lower) / row.scale, row.tag_lower))
                || (row.upper.is_finite() && not_clear((row.upper - v) / row.scale, row.tag_upper))
            {
                return (thrust_clear, false);
            }
        }
        (thrust_clear, true)
    }

    /// The saturated analytic command ([`crate::controller`], "Fallback").
    fn fallback(&self, plan: &Plan<T>, dt: T) -> (Vector3<T>, Vector3<T>, ActiveSet) {
        let c = &self.config;
        let (lam, mut active) = c.thrust.saturate(&plan.thrust_vector_nominal);
        let step_dt = min_num(dt, c.paper.nominal_dt_s);
        let q = fallback_pose(plan, &c.workspace, &c.max_rate, step_dt, &mut active);
        (lam, q, active)
    }
}

/// Row `r`'s value at x_arm: its pose part plus its slack, which, if any,
/// is that of servo `r mod 3` (rows come in groups of three, one per servo).
#[inline]
fn row_value<T: Real>(row: &ArmRow<T>, r: usize, arm: &[T; 6]) -> T {
    let mut v = row.slack * arm[3 + r % 3];
    for k in 0..3 {
        v += row.pose[k] * arm[k];
    }
    v
}

/// The fallback's arm pose, shared with [`crate::QpController`]: the
/// desired pose clamped into the workspace box and to `max_rate · step_dt`
/// of the previous pose (the box alone where the two are disjoint), each
/// clamped coordinate marking `active` as WORKSPACE (the desired pose lies
/// outside the box) or ARM_RATE.
pub fn fallback_pose<T: Real>(
    plan: &Plan<T>,
    workspace: &WorkspaceBox<T>,
    max_rate: &[T; 3],
    step_dt: T,
    active: &mut ActiveSet,
) -> Vector3<T> {
    let w = workspace;
    let lo = [w.z_min, -w.tilt_max, -w.tilt_max];
    let hi = [w.z_max, w.tilt_max, w.tilt_max];
    let qp = plan.arm_pose_previous.to_vector();
    let qd = plan.arm_pose_desired.to_vector();
    let mut q = Vector3::zeros();
    for i in 0..3 {
        let step = max_rate[i] * step_dt;
        let (mut l, mut h) = (max_num(qp[i] - step, lo[i]), min_num(qp[i] + step, hi[i]));
        if l > h {
            (l, h) = (lo[i], hi[i]);
        }
        q[i] = qd[i].clamp(l, h);
        if q[i] != qd[i] {
            active.insert(if qd[i] < lo[i] || qd[i] > hi[i] {
                ActiveSet::WORKSPACE
            } else {
                ActiveSet::ARM_RATE
            });
        }
    }
    q
}

impl<T: Real> Controller<T> for EmbeddedQp<T> {
    fn step(
        &mut self,
        m: &Measurements<T>,
        sp: &Setpoint<T>,
        dt: T,
    ) -> Result<Command<T>, StepError<T>> {
        let plan = self.paper.plan(m, sp, dt)?;
        let mut trace = EmbeddedTrace::default();
        let solved = match self.solve(&plan, m, dt, &mut trace) {
            Ok((lam, q, active)) => {
                // An unreachable solved pose falls back, committing nothing.
                match self
                    .paper
                    .finish_reachable(&plan, &lam, &ArmPose::from_vector(&q))?
                {
                    Some(cmd) => {
                        let status = (!active.is_empty()).then_some(Status::Constrained);
                        Ok((cmd, active, status))
                    }
                    None => Err(EmbeddedFailure::Unreachable),
                }
            }
            Err(f) => Err(f),
        };
        let (mut cmd, active, status) = match solved {
            Ok(done) => done,
            Err(f) => {
                trace.failure = Some(f);
                let (lam, q, active) = self.fallback(&plan, dt);
                let cmd = self.paper.finish(&plan, &lam, &ArmPose::from_vector(&q))?;
                (cmd, active, Some(Status::Fallback))
            }
        };
        if let Some(s) = status {
            cmd.status = s;
        }
        cmd.active.0 |= active.0;
        if trace.failure.is_some() {
            self.n_warm = 0;
        }
        trace.active = cmd.active.0;
        self.trace = trace;
        Ok(cmd)
    }

    fn command_limits(&self) -> apm_core::safety::CommandLimits<T> {
        self.paper.command_limits()
    }

    fn hover_thrust_n(&self) -> T {
        self.paper.hover_thrust_n()
    }

    fn reset(&mut self) {
        self.paper.reset();
        self.n_warm = 0;
        self.trace = EmbeddedTrace::default();
    }
}

/// `κ` and `∇κ` of the three legs at `pose` ([`crate::linearise::closure`]).
fn closure<T: Real>(geometry: &Geometry<T>, pose: &ArmPose<T>) -> Option<(Vector3<T>, Matrix3<T>)> {
    let (grad_a, grad_b) = geometry.coefficient_gradients(pose);
    let l = geometry.l();
    let mut k = Vector3::zeros();
    let mut g = Matrix3::zeros();
    let coefficients = geometry.legs_coefficients(pose);
    let two: T = lit(2.0);
    for leg in Leg::ALL {
        let i = leg.index();
        let (a, b, c) = coefficients[i];
        let rho2 = a * a + b * b;
        if !(rho2 > T::zero()) {
            return None;
        }
        k[i] = T::one() - c * c / rho2;
        let gi = (grad_a[i] * a + grad_b[i] * b) * two;
        let row = gi * (c * (rho2 / l + c) / (rho2 * rho2));
        g.set_row(i, &row.transpose());
    }
    Some((k, g))
}

/// The arm's maps at `pose` under `load` ([`crate::linearise::linearise`]).
fn linearise<T: Real>(
    geometry: &Geometry<T>,
    pose: &ArmPose<T>,
    load: &TipLoad<T>,
) -> Result<Linearisation<T>, KinematicsError<T>> {
    let (closure, closure_gradient) =
        closure(geometry, pose).ok_or(KinematicsError::NearSingular {
            condition: infinity::<T>(),
        })?;
    let derivative = match load {
        TipLoad::None => None,
        TipLoad::TipForceManipulator(f) => geometry
            .servo_torques_for_tip_force_with_derivative(pose, f)
            .ok(),
        TipLoad::Generalised(f) => geometry.servo_torques_with_derivative(pose, f).ok(),
    };
    let (angles, j) = match &derivative {
        Some(d) => (d.servo_angles_rad, d.jacobian),
        None => geometry.servo_jacobian(pose)?,
    };
    Ok(Linearisation {
        servo_angles_rad: Vector3::from(angles),
        servo_jacobian: j,
        closure,
        closure_gradient,
        torque_nm: derivative.map_or_else(Vector3::zeros, |d| d.torques_nm),
        torque_jacobian: derivative.map_or_else(Matrix3::zeros, |d| d.derivative),
        torque_valid: derivative.is_some(),
    })
}
