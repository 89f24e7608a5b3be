//! The QP controller's configuration (TOML through serde, validated once by
//! [`QpConfig::validate`]): the paper's configuration it wraps, the
//! program's weights and limits, and the solver's settings.

use crate::backend::SetupError;
use crate::dense_backend::DenseSettings;
use crate::linearise::LinearisationBounds;
use crate::program::{ConeModel, ProgramSpec};
use crate::solver::{ClarabelSettings, OsqpSettings};
use apm_core::kinematics::workspace::{analyse, Grid};
use apm_core::kinematics::{Geometry, WorkspaceBox};
use apm_core::laws::decomposition::{ThrustLimits, ThrustLimitsError};
use apm_core::paper::{PaperConfig, PaperConfigError};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// The program's weights and limits.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgramConfig {
    /// `W_Λ` (row-major), 1/N², symmetric positive definite.
    pub thrust_weight: [[f64; 3]; 3],
    /// `W_q` on (z_e \[m\], θ_e \[rad\], ψ_e \[rad\]) (row-major), symmetric
    /// positive definite.
    pub pose_weight: [[f64; 3]; 3],
    /// The program's thrust limits: `Λ_z >= min_thrust_n`, `‖Λ‖ <=
    /// max_thrust_n`, tilt `<= max_tilt_rad`. Must lie inside the paper's
    /// decomposition limits (`paper.thrust`) so the decomposition never
    /// saturates what the program produced (validated).
    pub thrust: ThrustLimits<f64>,
    /// The workspace box (paper section III-B: 0.13..0.22 m, ±π/4).
    pub workspace: WorkspaceBox<f64>,
    /// `q̇_max` per coordinate: m/s, rad/s, rad/s. A step moves the arm at
    /// most `q̇_max min(dt, paper.nominal_dt_s)`: a late tick does not move
    /// it further than a nominal one, which keeps the linearisation error
    /// within the bound checked at the nominal step.
    pub max_rate: [f64; 3],
    /// `m_Θ`: the linearised servo angles keep this far from the servo
    /// range's ends, rad. Must exceed the linearisation error bound.
    pub servo_margin_rad: f64,
    /// `κ_min` in (0, 1): the linearised leg-closure margin `sin² β`. Must
    /// exceed the closure linearisation error bound.
    pub closure_margin: f64,
    /// `ρ₁`: linear cost of torque slack, per N·m.
    pub torque_slack_linear: f64,
    /// `ρ₂`: quadratic cost of torque slack, per (N·m)².
    pub torque_slack_quadratic: f64,
    /// Below this magnitude f̃_e is taken as no contact (noise and
    /// free-flight disturbances are not tip loads), N.
    pub contact_force_threshold_n: f64,
    /// `N`, facets of the polyhedral cones (3..=256).
    pub facets: usize,
    /// Scaled margin at or below which a constraint counts as active.
    pub active_tolerance: f64,
    /// Largest scaled violation a solution may have and still be passed on.
    pub verify_tolerance: f64,
    /// Grid points per axis of the workspace analysis run at validation.
    pub workspace_grid: usize,
    /// Call the solver every step. When false (the default), a step whose
    /// nominal point `(Λ_nom, q_des, s = 0)` satisfies every row with a
    /// margin above `active_tolerance` takes that point without a solve: it
    /// is then the program's exact minimiser (the unconstrained minimiser of
    /// the strictly convex objective is feasible; KKT holds with only the
    /// `s >= 0` rows active), so the command is the paper's bit for bit.
    /// The same holds per block (thrust, arm: they share no row): a block
    /// whose nominal point clears every row of its own takes it, and the
    /// solver is called on the other block only.
    pub always_solve: bool,
    /// `ρ_d`: a thrust demand `Λ_nom` longer than `ρ_d · max_thrust_n` is
    /// shortened to that length along its own direction before it enters
    /// the program (`ProgramConfig::limit_demand`). `>= 1`; default 4.
    ///
    /// Why: a finite but extreme setpoint (the fuzzing on hostile frames,
    /// `apm_tests::frames`, feeds 1e4 m position errors and 50 m/s²
    /// feed-forwards) makes eq. 9 ask for 1e3–1e5 times the vehicle's
    /// thrust. The thrust block is then a
    /// projection from a point that far away, an almost linear program on
    /// the polyhedral cones, and OSQP's ADMM ran into its 4,000-iteration
    /// cap on most such steps: beyond about 30 λ_max it fell back
    /// more often the further out the demand (measured on the fuzzing's
    /// frames; `tests/tests/qp_hostile.rs` holds the rate now).
    ///
    /// What it changes (the paper is silent: its law has no QP): nothing.
    /// Under vertical priority (the program's thrust objective) every
    /// vertical demand below `λ_min` or above `λ_max` has the same
    /// solution, and so has every horizontal demand beyond the slice's disc
    /// (radius below `λ_max`); [`ProgramConfig::limit_demand`] clamps the
    /// vertical into `[−ρ_d λ_max, ρ_d λ_max]` and shortens the horizontal
    /// to `ρ_d λ_max`, so the program's minimiser is the same for the
    /// limited demand as for the demand (exact cones and `W_Λ = w I`;
    /// tested), and a demand inside both bounds is passed bit for bit.
    #[serde(default = "default_demand_limit_ratio")]
    pub demand_limit_ratio: f64,
}

/// [`ProgramConfig::demand_limit_ratio`]'s default (configs written before
/// it existed load with it).
fn default_demand_limit_ratio() -> f64 {
    4.0
}

impl ProgramConfig {
    /// Defaults for `paper`: `W_Λ = I`, `W_q = diag(1e4, 1e2, 1e2)` (1 cm
    /// costs as much as 0.1 rad), the paper's box, rates (0.1 m/s, 1 rad/s,
    /// 1 rad/s), thrust limits 2 % inside the decomposition's (λ_min × 1.05,
    /// λ_max × 0.98, α_max − 0.02 rad), N = 16.
    pub fn for_paper(paper: &PaperConfig<f64>) -> Self {
        let t = &paper.thrust;
        let z = 0.0;
        Self {
            thrust_weight: [[1.0, z, z], [z, 1.0, z], [z, z, 1.0]],
            pose_weight: [[1e4, z, z], [z, 1e2, z], [z, z, 1e2]],
            thrust: ThrustLimits {
                min_thrust_n: t.min_thrust_n * 1.05,
                max_thrust_n: t.max_thrust_n * 0.98,
                max_tilt_rad: t.max_tilt_rad - 0.02,
            },
            workspace: WorkspaceBox::paper(),
            max_rate: [0.1, 1.0, 1.0],
            servo_margin_rad: 0.05,
            closure_margin: 0.05,
            torque_slack_linear: 100.0,
            torque_slack_quadratic: 1e4,
            contact_force_threshold_n: 1.0,
            facets: 16,
            active_tolerance: 1e-6,
            verify_tolerance: 1e-4,
            workspace_grid: 13,
            always_solve: false,
            demand_limit_ratio: default_demand_limit_ratio(),
        }
    }

    /// `Λ_nom` brought within `L = demand_limit_ratio · thrust.max_thrust_n`
    /// ([`ProgramConfig::demand_limit_ratio`]) without changing the
    /// program's minimiser: the vertical clamped into `[−L, L]` (every
    /// vertical below `λ_min` or above `λ_max` has the same vertical-priority
    /// solution, and `L >= λ_max`), the horizontal part shortened to at most
    /// `L` along its direction (any horizontal demand beyond the slice's
    /// disc, whose radius is below `λ_max`, clamps to the same point). The
    /// demand itself, bit for bit, when it is within both. Overflowing norms
    /// are handled: the horizontal part is scaled by its largest entry first.
    pub fn limit_demand(&self, demand_n: &Vector3<f64>) -> Vector3<f64> {
        let limit = self.demand_limit_ratio * self.thrust.max_thrust_n;
        let mut out = *demand_n;
        out.z = out.z.clamp(-limit, limit);
        let a = out.x.abs().max(out.y.abs());
        if a > 0.0 {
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

/// Which solver, with its settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum SolverConfig {
    /// Clarabel.
    Clarabel(ClarabelSettings),
    /// OSQP (polyhedral cones).
    Osqp(OsqpSettings),
    /// The dense solver (exact cones, `crate::dense`).
    Dense(DenseSettings),
}

impl SolverConfig {
    /// "clarabel", "osqp" or "dense".
    pub fn name(&self) -> &'static str {
        match self {
            SolverConfig::Clarabel(_) => "clarabel",
            SolverConfig::Osqp(_) => "osqp",
            SolverConfig::Dense(_) => "dense",
        }
    }

    /// The cone model the solver runs.
    pub fn cone_model(&self) -> ConeModel {
        match self {
            SolverConfig::Clarabel(s) => s.cones,
            SolverConfig::Osqp(_) => ConeModel::Polyhedral,
            SolverConfig::Dense(_) => ConeModel::Exact,
        }
    }
}

/// Configuration of [`crate::QpController`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QpConfig {
    /// The paper's controller it wraps (its plan and output stage).
    pub paper: PaperConfig<f64>,
    /// The program.
    pub program: ProgramConfig,
    /// The solver.
    pub solver: SolverConfig,
}

impl QpConfig {
    /// Clarabel with exact cones over `paper`.
    pub fn clarabel(paper: PaperConfig<f64>) -> Self {
        Self {
            program: ProgramConfig::for_paper(&paper),
            paper,
            solver: SolverConfig::Clarabel(Default::default()),
        }
    }

    /// The dense solver (exact cones) over `paper`.
    pub fn dense(paper: PaperConfig<f64>) -> Self {
        Self {
            program: ProgramConfig::for_paper(&paper),
            paper,
            solver: SolverConfig::Dense(Default::default()),
        }
    }

    /// OSQP with polyhedral cones over `paper`.
    pub fn osqp(paper: PaperConfig<f64>) -> Self {
        Self {
            program: ProgramConfig::for_paper(&paper),
            paper,
            solver: SolverConfig::Osqp(Default::default()),
        }
    }

    /// Checks everything that can be checked at set-up (see
    /// [`QpConfigError`]) and returns the program's data and the
    /// linearisation bounds it was checked against.
    pub fn validate(&self) -> Result<(ProgramSpec, LinearisationBounds), QpConfigError> {
        let p = &self.program;
        let c = &self.paper;
        let geometry = Geometry::new(c.manipulator.geometry)
            .map_err(|e| QpConfigError::Geometry(e.to_string()))?;
        apm_core::paper::PaperController::new(*c).map_err(QpConfigError::Paper)?;
        check_weight("thrust_weight", &p.thrust_weight)?;
        check_weight("pose_weight", &p.pose_weight)?;
        p.thrust.validate().map_err(QpConfigError::ThrustLimits)?;
        let t = &c.thrust;
        for (field, qp, paper, ok) in [
            (
                "min_thrust_n",
                p.thrust.min_thrust_n,
                t.min_thrust_n,
                p.thrust.min_thrust_n >= t.min_thrust_n,
            ),
            (
                "max_thrust_n",
                p.thrust.max_thrust_n,
                t.max_thrust_n,
                p.thrust.max_thrust_n <= t.max_thrust_n,
            ),
            (
                "max_tilt_rad",
                p.thrust.max_tilt_rad,
                t.max_tilt_rad,
                p.thrust.max_tilt_rad <= t.max_tilt_rad,
            ),
        ] {
            if !ok {
                return Err(QpConfigError::ThrustOutsideDecomposition { field, qp, paper });
            }
        }
        let w = &p.workspace;
        if !(w.z_min.is_finite() && w.z_max.is_finite() && w.z_min < w.z_max) {
            return Err(QpConfigError::Workspace {
                field: "z_max",
                value: w.z_max,
            });
        }
        if !(w.tilt_max > 0.0 && w.tilt_max < core::f64::consts::FRAC_PI_2) {
            return Err(QpConfigError::Workspace {
                field: "tilt_max",
                value: w.tilt_max,
            });
        }
        if !(p.workspace_grid >= 2 && p.workspace_grid <= 101) {
            return Err(QpConfigError::Count {
                field: "workspace_grid",
                value: p.workspace_grid,
            });
        }
        let summary = analyse(&geometry, &Grid::cube(p.workspace_grid, *w));
        if summary.crosses_singularity || summary.reachable == 0 {
            return Err(QpConfigError::SingularWorkspace {
                det_positive: summary.det_sign_positive,
                det_negative: summary.det_sign_negative,
                det_zero: summary.det_sign_zero,
            });
        }
        let cond = summary.max_condition.unwrap_or(f64::INFINITY);
        if !(cond <= geometry.max_condition()) {
            return Err(QpConfigError::IllConditionedWorkspace {
                condition: cond,
                limit: geometry.max_condition(),
            });
        }
        if !w.contains(&c.manipulator.default_pose) {
            let d = c.manipulator.default_pose;
            return Err(QpConfigError::DefaultPoseOutsideBox {
                pose: [d.z_e, d.theta_e, d.psi_e],
            });
        }
        for (axis, &v) in p.max_rate.iter().enumerate() {
            if !(v.is_finite() && v > 0.0) {
                return Err(QpConfigError::Rate { axis, value: v });
            }
        }
        let (smin, smax) = geometry.servo_range_rad();
        for (field, value) in [
            ("torque_slack_linear", p.torque_slack_linear),
            ("torque_slack_quadratic", p.torque_slack_quadratic),
            ("contact_force_threshold_n", p.contact_force_threshold_n),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(QpConfigError::NonNegative { field, value });
            }
        }
        if !(p.torque_slack_quadratic > 0.0) {
            return Err(QpConfigError::NonNegative {
                field: "torque_slack_quadratic",
                value: p.torque_slack_quadratic,
            });
        }
        if !(p.demand_limit_ratio.is_finite() && p.demand_limit_ratio >= 1.0) {
            return Err(QpConfigError::NonNegative {
                field: "demand_limit_ratio",
                value: p.demand_limit_ratio,
            });
        }
        if !(3..=256).contains(&p.facets) {
            return Err(QpConfigError::Count {
                field: "facets",
                value: p.facets,
            });
        }
        for (field, value) in [
            ("active_tolerance", p.active_tolerance),
            ("verify_tolerance", p.verify_tolerance),
        ] {
            if !(value > 0.0 && value < 1e-2) {
                return Err(QpConfigError::Tolerance { field, value });
            }
        }
        if matches!(self.solver, SolverConfig::Osqp(_))
            && self.solver.cone_model() != ConeModel::Polyhedral
        {
            return Err(QpConfigError::Setup(SetupError::OsqpNeedsPolyhedral));
        }
        match &self.solver {
            SolverConfig::Dense(s) => {
                if !(s.kkt_tolerance > 0.0 && s.kkt_tolerance < 1e-2) {
                    return Err(QpConfigError::Tolerance {
                        field: "kkt_tolerance",
                        value: s.kkt_tolerance,
                    });
                }
            }
            SolverConfig::Clarabel(s) => {
                for (field, value) in [
                    ("tol_gap_abs", s.tol_gap_abs),
                    ("tol_gap_rel", s.tol_gap_rel),
                    ("tol_feas", s.tol_feas),
                ] {
                    if !(value > 0.0 && value < 1e-2) {
                        return Err(QpConfigError::Tolerance { field, value });
                    }
                }
                if s.max_iter == 0 {
                    return Err(QpConfigError::Count {
                        field: "max_iter",
                        value: 0,
                    });
                }
            }
            SolverConfig::Osqp(s) => {
                for (field, value) in [("eps_abs", s.eps_abs), ("eps_rel", s.eps_rel)] {
                    if !(value > 0.0 && value < 1e-2) {
                        return Err(QpConfigError::Tolerance { field, value });
                    }
                }
                if !(s.rho > 0.0 && s.rho.is_finite()) {
                    return Err(QpConfigError::NonNegative {
                        field: "rho",
                        value: s.rho,
                    });
                }
                if !(s.alpha > 0.0 && s.alpha < 2.0) {
                    return Err(QpConfigError::NonNegative {
                        field: "alpha",
                        value: s.alpha,
                    });
                }
                for (field, value) in [
                    ("check_termination", s.check_termination),
                    ("adaptive_rho_interval", s.adaptive_rho_interval),
                ] {
                    if value == 0 {
                        return Err(QpConfigError::Count { field, value: 0 });
                    }
                }
                if s.max_iter == 0 {
                    return Err(QpConfigError::Count {
                        field: "max_iter",
                        value: 0,
                    });
                }
            }
        }
        // The linearisation error over the largest step (the rate limit over
        // nominal_dt_s, see `ProgramConfig::max_rate`) must fit inside the margins.
        let max_step = Vector3::from(p.max_rate) * c.nominal_dt_s;
        let bounds = LinearisationBounds::estimate(&geometry, w, &max_step, 5, p.closure_margin);
        if !(p.servo_margin_rad > bounds.servo_angle_rad && 2.0 * p.servo_margin_rad < smax - smin)
        {
            return Err(QpConfigError::ServoMargin {
                value: p.servo_margin_rad,
                bound: bounds.servo_angle_rad,
            });
        }
        if !(p.closure_margin > bounds.closure && p.closure_margin < 1.0) {
            return Err(QpConfigError::ClosureMargin {
                value: p.closure_margin,
                bound: bounds.closure,
            });
        }
        let spec = ProgramSpec {
            thrust_weight: p.thrust_weight,
            pose_weight: p.pose_weight,
            thrust_scale_n: c.mass_kg * c.gravity_mps2,
            thrust: p.thrust,
            workspace: *w,
            servo_range_rad: [smin, smax],
            servo_margin_rad: p.servo_margin_rad,
            closure_margin: p.closure_margin,
            torque_cap_nm: c.manipulator.torque_cap_nm,
            slack_linear: p.torque_slack_linear,
            slack_quadratic: p.torque_slack_quadratic,
            facets: p.facets,
            model: self.solver.cone_model(),
            inactive_margin: 100.0 * p.active_tolerance,
        };
        Ok((spec, bounds))
    }
}

fn check_weight(which: &'static str, w: &[[f64; 3]; 3]) -> Result<(), QpConfigError> {
    let m = Matrix3::from_fn(|i, j| w[i][j]);
    if !m.iter().all(|v| v.is_finite()) {
        return Err(QpConfigError::WeightNotPositiveDefinite {
            which,
            min_eigenvalue: f64::NAN,
        });
    }
    let asym = (m - m.transpose()).amax();
    if asym > 1e-12 * m.amax() {
        return Err(QpConfigError::WeightNotSymmetric {
            which,
            asymmetry: asym,
        });
    }
    let min = SymmetricEigen::new(m).eigenvalues.min();
    if !(min > 0.0) {
        return Err(QpConfigError::WeightNotPositiveDefinite {
            which,
            min_eigenvalue: min,
        });
    }
    Ok(())
}

/// Why a [`QpConfig`] was refused; each variant carries the offending value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum QpConfigError {
    /// The wrapped paper configuration is invalid.
    #[error("paper: {0}")]
    Paper(PaperConfigError<f64>),
    /// The arm geometry is invalid.
    #[error("geometry: {0}")]
    Geometry(String),
    /// A weight matrix is not symmetric.
    #[error("{which} is not symmetric (asymmetry {asymmetry})")]
    WeightNotSymmetric {
        /// `thrust_weight` or `pose_weight`.
        which: &'static str,
        /// Largest `|W_ij − W_ji|`.
        asymmetry: f64,
    },
    /// A weight matrix is not positive definite.
    #[error("{which} is not positive definite (smallest eigenvalue {min_eigenvalue})")]
    WeightNotPositiveDefinite {
        /// `thrust_weight` or `pose_weight`.
        which: &'static str,
        /// Its smallest eigenvalue.
        min_eigenvalue: f64,
    },
    /// The program's thrust limits are invalid.
    #[error("program.thrust: {0}")]
    ThrustLimits(ThrustLimitsError<f64>),
    /// A program thrust limit is looser than the decomposition's.
    #[error(
        "program.thrust.{field} = {qp} is outside the decomposition's limit {paper} (paper.thrust)"
    )]
    ThrustOutsideDecomposition {
        /// Which limit.
        field: &'static str,
        /// The program's value.
        qp: f64,
        /// The decomposition's value.
        paper: f64,
    },
    /// The workspace box is malformed.
    #[error("workspace.{field} = {value} is invalid (need z_min < z_max, 0 < tilt_max < pi/2)")]
    Workspace {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The box meets a parallel singularity (both signs of det G_x) or no
    /// reachable pose.
    #[error("the workspace box contains a singular pose: det G_x > 0 at {det_positive}, < 0 at {det_negative}, = 0 at {det_zero} reachable grid points")]
    SingularWorkspace {
        /// Reachable grid points with det G_x > 0.
        det_positive: usize,
        /// With det G_x < 0.
        det_negative: usize,
        /// With det G_x = 0.
        det_zero: usize,
    },
    /// The box holds a pose whose scaled condition number exceeds the
    /// geometry's torque-map limit.
    #[error("the workspace box holds a pose of condition number {condition} > {limit}")]
    IllConditionedWorkspace {
        /// Largest condition number on the grid.
        condition: f64,
        /// The geometry's limit.
        limit: f64,
    },
    /// The paper's default arm pose is outside the box.
    #[error("default arm pose {pose:?} is outside the workspace box")]
    DefaultPoseOutsideBox {
        /// (z_e, θ_e, ψ_e).
        pose: [f64; 3],
    },
    /// A rate limit is not positive.
    #[error("max_rate[{axis}] = {value} must be positive")]
    Rate {
        /// 0 = z_e, 1 = θ_e, 2 = ψ_e.
        axis: usize,
        /// Its value.
        value: f64,
    },
    /// The servo margin does not exceed the linearisation error bound (or
    /// leaves no range).
    #[error("servo_margin_rad = {value} must exceed the linearisation error bound {bound} rad and leave a range")]
    ServoMargin {
        /// The margin.
        value: f64,
        /// The bound.
        bound: f64,
    },
    /// The closure margin does not exceed its linearisation error bound.
    #[error("closure_margin = {value} must be in ({bound}, 1) (its linearisation error bound)")]
    ClosureMargin {
        /// The margin.
        value: f64,
        /// The bound.
        bound: f64,
    },
    /// A field is outside its range (non-negative, positive, or
    /// `demand_limit_ratio >= 1`).
    #[error("{field} = {value} is out of range")]
    NonNegative {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A count is out of range.
    #[error("{field} = {value} is out of range")]
    Count {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: usize,
    },
    /// A tolerance is not in (0, 1e-2).
    #[error("{field} = {value} is not in (0, 1e-2)")]
    Tolerance {
        /// Which field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The solver could not be built.
    #[error("solver: {0}")]
    Setup(SetupError),
}
