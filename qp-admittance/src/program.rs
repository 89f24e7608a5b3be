//! The convex program of one step, in a solver-neutral form: a fixed
//! sparsity pattern whose values, bounds and linear cost are rewritten in
//! place every step (nothing here allocates after [`Program::new`]).
//!
//! # Variables (scaled)
//!
//! ```text
//! x = [ Λ̃ (3) = Λ / λ_h ,  q (3) = (z_e, θ_e, ψ_e) ,  σ (3) = s / τ_max ]
//! ```
//!
//! with `λ_h = m g` (hover thrust) and `s_i >= 0` the torque slack of servo
//! i in N·m.
//!
//! # Scaling
//!
//! The solvers see `x = u ⊘ e` with `e_i = 1 / sqrt(P_ii)`, so that their
//! Hessian has a unit diagonal (the columns of A and the linear cost are
//! scaled to match; rows and their margins are unchanged). Without it the
//! angles (weight 1e2 against z_e's 1e4) would converge two orders of
//! magnitude less accurately than z_e under the same duality-gap tolerance.
//!
//! # Objective
//!
//! ```text
//! ½ (Λ − Λ_nom)ᵀ W_Λ (Λ − Λ_nom) + ½ (q − q_des)ᵀ W_q (q − q_des) + Σ_i (ρ₁ s_i + ½ ρ₂ s_i²)
//! ```
//!
//! The thrust block shares no constraint with the arm block, so the program
//! is two independent programs posed as one; each block's objective is
//! divided by its largest diagonal weight (`c_Λ`, `c_q`), which changes no
//! minimiser and keeps the solvers' absolute tolerances meaningful.
//!
//! # Vertical priority
//!
//! The thrust block's objective is lexicographic, the rule every controller
//! of the workspace saturates by (`apm_core::laws::decomposition`, module
//! doc): first `|Λ_z − Λ_z,nom|` least over the thrust set, then the
//! `W_Λ`-distance above among those minimisers. The first level has a
//! closed form: every height in `[λ_min, top]` is feasible with
//! `Λ_xy = 0` and no other is (`top = λ_max` for the exact cones,
//! `λ_max cos ω` for the polyhedral ones, their top facet), so its
//! minimiser is `clamp(Λ_z,nom, λ_min, top)`. The program states it as the
//! bounds of its *vertical row*, an equality ([`Row::equality`]: a zero cone
//! in Clarabel, `l = u` in OSQP) written every step, and the solvers solve
//! the second level. Its bit names the limit the clamp hit (`THRUST_MIN`
//! below, `THRUST_MAGNITUDE` above) and is empty when the clamp changed
//! nothing, so an unclamped vertical leaves the block clear. With
//! `W_Λ = w I` (the default) the second level is the radial clamp of
//! `Λ_xy` into the slice's disc, so the program's command equals
//! `ThrustLimits::saturate` on its limits wherever only thrust constraints
//! bind (exact cones; the polyhedral slice is the inscribed polygon).
//!
//! # Constraints
//!
//! | rows | constraint | hard/soft | tag |
//! | --- | --- | --- | --- |
//! | 1 | `Λ_z = clamp(Λ_z,nom, λ_min, top)` (vertical priority; `Λ_z >= λ_min` is the convex inner bound of `‖Λ‖ >= λ_min`) | hard (equality) | `THRUST_MIN` / `THRUST_MAGNITUDE` when the clamp moved it |
//! | SOC 4 / facets | `‖Λ‖ <= λ_max` | hard | `THRUST_MAGNITUDE` |
//! | SOC 3 / facets | `‖(Λ_x, Λ_y)‖ <= tan α_max Λ_z` | hard | `THRUST_TILT` |
//! | 3 | `max(box_lo, q_p − q̇_max dt) <= q <= min(box_hi, q_p + q̇_max dt)` | hard | `WORKSPACE` or `ARM_RATE`, whichever bound binds |
//! | 3 | `Θ_min + m_Θ <= Θ_p + J Δ <= Θ_max − m_Θ` (each side relaxed to `Θ_p` if `Θ_p` is already inside the margin) | hard | `SERVO_RANGE` |
//! | 3 | `κ_p + ∇κ Δ >= κ_min` (leg closure, relaxed to `κ_p` likewise) | hard | `SERVO_RANGE` |
//! | 6 | `−τ_max − s <= τ_p + T Δ <= τ_max + s` | soft (slack s) | `SERVO_TORQUE` |
//! | 3 | `s >= 0` | hard | — |
//!
//! (`Δ = q − q_p`; [`crate::linearise`] gives `Θ_p, J, κ_p, ∇κ, τ_p, T`.)
//! With `q_p` inside the box, `q = q_p, s = |τ_p| − τ_max` is feasible for
//! every row and any thrust inside the cones is feasible, so the program is
//! feasible by construction; only numerical failure ends in the fallback.
//!
//! # Cones
//!
//! [`ConeModel::Exact`] (Clarabel): the two second-order cones as they are.
//! [`ConeModel::Polyhedral`] (OSQP; Clarabel accepts it too): inner
//! approximations, so that a polyhedral solution is always inside the exact
//! cones and the decomposition never has to saturate it. With `N` facets:
//!
//! ```text
//! tilt:  cos φ_k Λ_x + sin φ_k Λ_y <= tan α cos(π/N) Λ_z,     φ_k = 2πk/N
//! ball:  n_jkᵀ Λ <= λ_max cos ω,   n_jk = (sin β_j cos φ_k, sin β_j sin φ_k, cos β_j)
//!        φ_k = 2πk/M, M = max(N/2, 4);  β_j = j α / R (j = 0..R, one facet at j = 0),
//!        R = ceil(M α / π);  ω = sin α · π/M + α/(2R)
//! ```
//!
//! The inscribed polygon of the tilt cone loses at most `1 − cos(π/N)` of the
//! tilt radius (1.9 % at N = 16). Every direction of the tilt cone lies
//! within ω of some `n_jk` (along its parallel at most `sin β · π/M`, along
//! its meridian at most `α/(2R)`), so `‖Λ‖ cos ω <= max n_jkᵀ Λ <= λ_max cos ω`
//! gives `‖Λ‖ <= λ_max`; the magnitude loses at most `1 − cos ω` (6.4 % at
//! N = 16, α = 0.58: the magnitude limit, twice the hover thrust, binds
//! rarely, and fewer rows keep OSQP fast). Thrust rows: `1 + N + 1 + R M` (34 at
//! N = 16).
//!
//! # Reduction
//!
//! The back ends do not solve the program as one: they solve its two
//! blocks apart ([`Part::Thrust`]: Λ̃ with its rows and cones; an arm
//! [`Part::Arm`]: q, σ with their rows), and of the arm rows only the groups
//! that can bind. [`Program::update`] checks each linearised arm row over
//! the whole present pose box `[max(box_lo, q_p − q̇_max dt), min(box_hi,
//! q_p + q̇_max dt)]` (exactly: a linear function over a box attains its
//! extremes at `Σ_k min/max(a_k lo_k, a_k hi_k)`); a group
//! ([`ArmGroups`]: servo angles, leg closures, torques) every row of which
//! holds there with a scaled margin above [`ProgramSpec::inactive_margin`]
//! (the torque rows with σ = 0) is dropped for the step:
//!
//! - servo or closure group: every point of the box satisfies its rows, so
//!   the feasible set, hence the minimiser, is the same without them;
//! - torque group: σ = 0 satisfies its rows at every point of the box, and
//!   the slack cost `ρ₁ s + ½ ρ₂ s²` is increasing on `s >= 0`, so the
//!   minimiser has σ = 0 and is the same without the rows and σ.
//!
//! The reduction is therefore exact (not a heuristic), and everything
//! after the solve (the polish, the verification, the active set) still
//! runs on the full program; the margin is the polish's identification
//! threshold, so a dropped row is never a polish candidate either. The
//! back ends build one solver per part once (the thrust part and the
//! eight arm combinations) and use the one the step needs; the common
//! constrained step (the rate limit binding, no load near a cap) solves
//! three variables and three two-sided rows instead of nine variables and
//! 52 rows (polyhedral) or 25 rows and two cones (exact).

use crate::linearise::ArmLinearisation;
use apm_core::interface::ActiveSet;
use apm_core::kinematics::WorkspaceBox;
use apm_core::laws::decomposition::ThrustLimits;
use nalgebra::{Matrix3, Vector3};

/// Number of decision variables.
pub const N_VARS: usize = 9;
/// Offset of Λ̃ in x.
pub const THRUST: usize = 0;
/// Offset of q in x.
pub const POSE: usize = 3;
/// Offset of σ in x.
pub const SLACK: usize = 6;

/// The arm row groups [`Program::arm_groups`] may drop (bits).
pub struct ArmGroups;

impl ArmGroups {
    /// The linearised servo-angle rows.
    pub const SERVO: u8 = 1;
    /// The linearised leg-closure rows.
    pub const CLOSURE: u8 = 2;
    /// The torque rows, their slacks σ and the rows `σ >= 0`.
    pub const TORQUE: u8 = 4;
    /// Every group.
    pub const ALL: u8 = 7;
    /// Number of group combinations (arm parts).
    pub const COMBINATIONS: usize = 8;
}

/// A part of the program a back end solves on its own (module doc,
/// "Reduction").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Λ̃ and its rows and cones.
    Thrust,
    /// q with the pose rows and the [`ArmGroups`] given.
    Arm(u8),
}

impl Part {
    /// Every part, thrust first, then the arm parts by group bits.
    pub fn all() -> impl Iterator<Item = Part> {
        core::iter::once(Part::Thrust).chain((0..ArmGroups::COMBINATIONS as u8).map(Part::Arm))
    }

    /// Position in [`Part::all`].
    pub fn index(self) -> usize {
        match self {
            Part::Thrust => 0,
            Part::Arm(g) => 1 + g as usize,
        }
    }
}

/// The program's columns and rows one [`Part`] holds (in program
/// indices, ascending).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PartLayout {
    /// Columns (variables).
    pub cols: Vec<usize>,
    /// Linear rows.
    pub rows: Vec<usize>,
    /// Whether the program's second-order cones belong to it.
    pub socs: bool,
}

/// Which blocks a solve covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blocks {
    /// The thrust block.
    pub thrust: bool,
    /// The arm block.
    pub arm: bool,
}

impl Blocks {
    /// Neither block.
    pub const NONE: Blocks = Blocks {
        thrust: false,
        arm: false,
    };
    /// Both blocks.
    pub const BOTH: Blocks = Blocks {
        thrust: true,
        arm: true,
    };
}

/// How the thrust cones enter the program (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConeModel {
    /// Second-order cones, exactly (Clarabel only).
    Exact,
    /// Inner polyhedral approximations with the spec's facet count.
    Polyhedral,
}

/// The program's fixed data: weights and limits.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgramSpec {
    /// `W_Λ`, 1/N², symmetric positive definite.
    pub thrust_weight: [[f64; 3]; 3],
    /// `W_q` on (z_e \[m\], θ_e \[rad\], ψ_e \[rad\]), symmetric positive definite.
    pub pose_weight: [[f64; 3]; 3],
    /// `λ_h`, the thrust scale, N (the hover thrust m g).
    pub thrust_scale_n: f64,
    /// The program's thrust limits (equal to or inside the decomposition's).
    pub thrust: ThrustLimits<f64>,
    /// The workspace box.
    pub workspace: WorkspaceBox<f64>,
    /// Servo range `[Θ_min, Θ_max]`, rad.
    pub servo_range_rad: [f64; 2],
    /// `m_Θ`, rad.
    pub servo_margin_rad: f64,
    /// `κ_min` in (0, 1).
    pub closure_margin: f64,
    /// `τ_max` per servo, N·m.
    pub torque_cap_nm: [f64; 3],
    /// `ρ₁`, per N·m of slack.
    pub slack_linear: f64,
    /// `ρ₂`, per (N·m)² of slack.
    pub slack_quadratic: f64,
    /// `N` of the polyhedral model (>= 3).
    pub facets: usize,
    /// The cone model.
    pub model: ConeModel,
    /// Scaled margin by which a linearised arm row must hold over the whole
    /// present pose box for [`Program::arm_groups`] to drop its group
    /// (module doc, "Reduction"); the config sets it to the polish's
    /// identification threshold, `100 × active_tolerance`.
    pub inactive_margin: f64,
}

/// The data of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepData {
    /// Λ_nom (eq. 9 on the admittance reference), world, N.
    pub thrust_nominal_n: Vector3<f64>,
    /// q_e,des.
    pub pose_desired: Vector3<f64>,
    /// `q̇_max dt` per coordinate.
    pub max_step: Vector3<f64>,
    /// The arm linearised at q_p = q_e,prev.
    pub arm: ArmLinearisation,
}

/// Why a step's data could not be written into the program.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ProgramError {
    /// A value is NaN or infinite.
    #[error("program data {field} is not finite ({value})")]
    NonFinite {
        /// Which datum.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The box and the rate limit do not intersect (q_p outside the box).
    #[error("pose bounds are empty on coordinate {coordinate}: [{lower}, {upper}]")]
    EmptyPoseBounds {
        /// 0 = z_e, 1 = θ_e, 2 = ψ_e.
        coordinate: usize,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
}

/// One linear row `lower <= a x <= upper` (either side may be infinite; which
/// sides are finite is fixed at construction).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    /// Lower bound (`-∞` if none).
    pub lower: f64,
    /// Upper bound (`+∞` if none).
    pub upper: f64,
    /// [`ActiveSet`] bit reported when the lower side binds.
    pub tag_lower: u16,
    /// [`ActiveSet`] bit reported when the upper side binds.
    pub tag_upper: u16,
    /// Unit the row's margin is measured in (margins are divided by it).
    pub scale: f64,
    /// Held as the equality `a x = lower` (`lower == upper`), with a
    /// multiplier of either sign: the thrust block's vertical row (module
    /// doc, "Vertical priority"). Which rows are equalities is fixed at
    /// construction.
    pub equality: bool,
}

/// A compressed-sparse-column matrix with a fixed pattern.
#[derive(Clone, Debug, PartialEq)]
pub struct Csc {
    /// Rows.
    pub nrows: usize,
    /// Columns.
    pub ncols: usize,
    /// Column pointers (ncols + 1).
    pub colptr: Vec<usize>,
    /// Row index of each entry.
    pub rowval: Vec<usize>,
    /// Value of each entry.
    pub nzval: Vec<f64>,
}

/// Builds a [`Csc`] from entries given in any order; each entry gets a
/// handle that maps to its position in `nzval`.
#[derive(Clone, Debug, Default)]
pub(crate) struct PatternBuilder {
    entries: Vec<(usize, usize, f64)>,
}

impl PatternBuilder {
    pub(crate) fn push(&mut self, row: usize, col: usize, value: f64) -> usize {
        self.entries.push((row, col, value));
        self.entries.len() - 1
    }

    /// The matrix and `position[handle]`.
    pub(crate) fn build(&self, nrows: usize, ncols: usize) -> (Csc, Vec<usize>) {
        let mut order: Vec<usize> = (0..self.entries.len()).collect();
        order.sort_by_key(|&h| (self.entries[h].1, self.entries[h].0));
        let mut position = vec![0; self.entries.len()];
        let mut colptr = vec![0; ncols + 1];
        let mut rowval = Vec::with_capacity(order.len());
        let mut nzval = Vec::with_capacity(order.len());
        for (k, &h) in order.iter().enumerate() {
            let (r, c, v) = self.entries[h];
            position[h] = k;
            rowval.push(r);
            nzval.push(v);
            colptr[c + 1] += 1;
        }
        for c in 0..ncols {
            colptr[c + 1] += colptr[c];
        }
        (
            Csc {
                nrows,
                ncols,
                colptr,
                rowval,
                nzval,
            },
            position,
        )
    }
}

/// A second-order cone block of the exact model: `(t, u) ∈ SOC`, with
/// `t = t0 + g·Λ̃` and `u = Λ̃` restricted to `components`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SocBlock {
    /// Constant part of the cone's head, scaled units.
    pub head_constant: f64,
    /// Coefficients of Λ̃ in the head.
    pub head_thrust: [f64; 3],
    /// Which components of Λ̃ form the tail (2 or 3 of them).
    pub tail: &'static [usize],
    /// The tag when the cone binds.
    pub tag: u16,
}

/// Where the dynamic entries of A live, by handle.
#[derive(Clone, Debug)]
struct Handles {
    servo: [[usize; 3]; 3],
    closure: [[usize; 3]; 3],
    torque_plus: [[usize; 3]; 3],
    torque_minus: [[usize; 3]; 3],
    slack_plus: [usize; 3],
    slack_minus: [usize; 3],
}

/// How well a point satisfies the program.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evaluation {
    /// Largest scaled violation over every row and cone (0 if none).
    pub max_violation: f64,
    /// Constraints whose scaled margin is at most the active tolerance.
    pub active: ActiveSet,
    /// Largest torque slack, N·m.
    pub torque_excess_nm: f64,
    /// Per block (thrust, arm): no row or cone of it is violated or within
    /// the active tolerance of binding.
    pub clear: Blocks,
    /// Largest scaled violation per block (thrust, arm): what the polish of
    /// one block is judged by, whatever the other's point.
    pub block_violation: [f64; 2],
}

/// The program, its pattern and its per-step data.
#[derive(Clone, Debug)]
pub struct Program {
    spec: ProgramSpec,
    /// Upper triangle of the objective's Hessian (constant).
    p: Csc,
    q: [f64; N_VARS],
    a: Csc,
    rows: Vec<Row>,
    socs: Vec<SocBlock>,
    handles: Handles,
    a_position: Vec<usize>,
    /// Index of the first pose-bound row (then servo, closure, torque+, torque−, slack).
    arm_row: usize,
    /// Scaled objective factors (c_Λ, c_q).
    block_scale: (f64, f64),
    /// `e`: solver variable x_i = u_i / e_i (module doc, "Scaling").
    col_scale: [f64; N_VARS],
    ax: Vec<f64>,
    pose_bounds: [(f64, f64); 3],
    /// Arm row groups kept at the present data ([`Program::arm_groups`]).
    arm_groups: u8,
    /// q_des in the solver's variables.
    pose_desired_scaled: [f64; 3],
    /// The last evaluation (point, active tolerance, result), until the
    /// next update.
    eval_cache: Option<([f64; N_VARS], f64, Evaluation)>,
    /// The highest thrust vertical the model's thrust set holds with no
    /// horizontal part, N: `λ_max` (exact), `λ_max cos ω` (polyhedral: its
    /// top facet).
    vertical_top_n: f64,
    /// A by rows: `row_entries[row_ptr[r]..row_ptr[r + 1]]` are row r's
    /// (column, position in `a.nzval`), by column.
    row_ptr: Vec<usize>,
    row_entries: Vec<(usize, usize)>,
}

const POSE_ROWS: usize = 0;
const SERVO_ROWS: usize = 3;
const CLOSURE_ROWS: usize = 6;
const TORQUE_PLUS_ROWS: usize = 9;
const TORQUE_MINUS_ROWS: usize = 12;
const SLACK_ROWS: usize = 15;
const ARM_ROWS: usize = 18;

/// Row unit of the z_e bounds, m (margins of 0.1 µm at tolerance 1e-6).
const Z_SCALE_M: f64 = 0.1;

fn mat(m: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

impl Program {
    /// Builds the pattern for `spec` (validated by the caller's config).
    pub fn new(spec: ProgramSpec) -> Self {
        let lh = spec.thrust_scale_n;
        let w_l = mat(&spec.thrust_weight) * (lh * lh);
        let w_q = mat(&spec.pose_weight);
        let c_l = 1.0 / w_l.diagonal().max();
        let c_q = 1.0 / w_q.diagonal().max();

        // P: upper triangles of c_Λ λ_h² W_Λ, c_q W_q, c_q ρ₂ τ_max².
        let mut pb = PatternBuilder::default();
        for j in 0..3 {
            for i in 0..=j {
                pb.push(THRUST + i, THRUST + j, c_l * w_l[(i, j)]);
                pb.push(POSE + i, POSE + j, c_q * w_q[(i, j)]);
            }
            let cap = spec.torque_cap_nm[j];
            pb.push(SLACK + j, SLACK + j, c_q * spec.slack_quadratic * cap * cap);
        }
        let (p, _) = pb.build(N_VARS, N_VARS);

        let inf = f64::INFINITY;
        let mut rows = Vec::new();
        let mut ab = PatternBuilder::default();
        let lmax = spec.thrust.max_thrust_n / lh;
        let tan_a = spec.thrust.max_tilt_rad.tan();
        // Λ_z = clamp(Λ_z,nom, λ_min, top): the first level of vertical
        // priority, its bounds written per step (hover until then).
        ab.push(rows.len(), THRUST + 2, 1.0);
        rows.push(Row {
            lower: 1.0,
            upper: 1.0,
            tag_lower: 0,
            tag_upper: 0,
            scale: 1.0,
            equality: true,
        });
        let mut vertical_top_n = spec.thrust.max_thrust_n;
        let mut socs = Vec::new();
        match spec.model {
            ConeModel::Exact => {
                socs.push(SocBlock {
                    head_constant: lmax,
                    head_thrust: [0.0; 3],
                    tail: &[0, 1, 2],
                    tag: ActiveSet::THRUST_MAGNITUDE,
                });
                socs.push(SocBlock {
                    head_constant: 0.0,
                    head_thrust: [0.0, 0.0, tan_a],
                    tail: &[0, 1],
                    tag: ActiveSet::THRUST_TILT,
                });
            }
            ConeModel::Polyhedral => {
                let n = spec.facets;
                let nf = n as f64;
                let pi = core::f64::consts::PI;
                for k in 0..n {
                    let (s, c) = (2.0 * pi * k as f64 / nf).sin_cos();
                    let r = rows.len();
                    ab.push(r, THRUST, c);
                    ab.push(r, THRUST + 1, s);
                    ab.push(r, THRUST + 2, -tan_a * (pi / nf).cos());
                    rows.push(Row {
                        lower: -inf,
                        upper: 0.0,
                        tag_lower: 0,
                        tag_upper: ActiveSet::THRUST_TILT,
                        scale: 1.0,
                        equality: false,
                    });
                }
                let alpha = spec.thrust.max_tilt_rad;
                let nm = (n / 2).max(4);
                let nmf = nm as f64;
                let rings = ((nmf * alpha / pi).ceil() as usize).max(1);
                let omega = alpha.sin() * pi / nmf + alpha / (2.0 * rings as f64);
                let h = lmax * omega.cos();
                vertical_top_n = spec.thrust.max_thrust_n * omega.cos();
                let mut facet = |n: Vector3<f64>, rows: &mut Vec<Row>| {
                    let r = rows.len();
                    for i in 0..3 {
                        if n[i] != 0.0 {
                            ab.push(r, THRUST + i, n[i]);
                        }
                    }
                    rows.push(Row {
                        lower: -inf,
                        upper: h,
                        tag_lower: 0,
                        tag_upper: ActiveSet::THRUST_MAGNITUDE,
                        scale: 1.0,
                        equality: false,
                    });
                };
                facet(Vector3::z(), &mut rows);
                for j in 1..=rings {
                    let (sb, cb) = (alpha * j as f64 / rings as f64).sin_cos();
                    for k in 0..nm {
                        let (s, c) = (2.0 * pi * k as f64 / nmf).sin_cos();
                        facet(Vector3::new(sb * c, sb * s, cb), &mut rows);
                    }
                }
            }
        }

        // Arm rows; dynamic entries start at zero, bounds are written per step.
        let arm_row = rows.len();
        let mut handles = Handles {
            servo: [[0; 3]; 3],
            closure: [[0; 3]; 3],
            torque_plus: [[0; 3]; 3],
            torque_minus: [[0; 3]; 3],
            slack_plus: [0; 3],
            slack_minus: [0; 3],
        };
        for i in 0..3 {
            ab.push(arm_row + POSE_ROWS + i, POSE + i, 1.0);
        }
        for i in 0..3 {
            for k in 0..3 {
                handles.servo[i][k] = ab.push(arm_row + SERVO_ROWS + i, POSE + k, 0.0);
                handles.closure[i][k] = ab.push(arm_row + CLOSURE_ROWS + i, POSE + k, 0.0);
                handles.torque_plus[i][k] = ab.push(arm_row + TORQUE_PLUS_ROWS + i, POSE + k, 0.0);
                handles.torque_minus[i][k] =
                    ab.push(arm_row + TORQUE_MINUS_ROWS + i, POSE + k, 0.0);
            }
            handles.slack_plus[i] = ab.push(arm_row + TORQUE_PLUS_ROWS + i, SLACK + i, -1.0);
            handles.slack_minus[i] = ab.push(arm_row + TORQUE_MINUS_ROWS + i, SLACK + i, 1.0);
            ab.push(arm_row + SLACK_ROWS + i, SLACK + i, 1.0);
        }
        let blank = Row {
            lower: 0.0,
            upper: 0.0,
            tag_lower: 0,
            tag_upper: 0,
            scale: 1.0,
            equality: false,
        };
        for i in 0..3 {
            let scale = if i == 0 { Z_SCALE_M } else { 1.0 };
            rows.push(Row { scale, ..blank });
        }
        for _ in 0..3 {
            rows.push(Row {
                tag_lower: ActiveSet::SERVO_RANGE,
                tag_upper: ActiveSet::SERVO_RANGE,
                ..blank
            });
        }
        for _ in 0..3 {
            rows.push(Row {
                upper: inf,
                tag_lower: ActiveSet::SERVO_RANGE,
                ..blank
            });
        }
        for _ in 0..3 {
            rows.push(Row {
                lower: -inf,
                upper: 1.0,
                tag_upper: ActiveSet::SERVO_TORQUE,
                ..blank
            });
        }
        for _ in 0..3 {
            rows.push(Row {
                lower: -1.0,
                upper: inf,
                tag_lower: ActiveSet::SERVO_TORQUE,
                ..blank
            });
        }
        for _ in 0..3 {
            rows.push(Row {
                lower: 0.0,
                upper: inf,
                ..blank
            });
        }
        debug_assert_eq!(rows.len(), arm_row + ARM_ROWS);
        let (mut a, a_position) = ab.build(rows.len(), N_VARS);
        // Column scaling: unit diagonal of the solver's Hessian.
        let mut col_scale = [1.0; N_VARS];
        let mut p = p;
        for c in 0..N_VARS {
            for k in p.colptr[c]..p.colptr[c + 1] {
                if p.rowval[k] == c {
                    col_scale[c] = 1.0 / p.nzval[k].sqrt();
                }
            }
        }
        for c in 0..N_VARS {
            for k in p.colptr[c]..p.colptr[c + 1] {
                p.nzval[k] *= col_scale[p.rowval[k]] * col_scale[c];
            }
            for k in a.colptr[c]..a.colptr[c + 1] {
                a.nzval[k] *= col_scale[c];
            }
        }
        let ax = vec![0.0; rows.len()];
        let mut row_ptr = vec![0usize; rows.len() + 1];
        for &r in &a.rowval {
            row_ptr[r + 1] += 1;
        }
        for r in 0..rows.len() {
            row_ptr[r + 1] += row_ptr[r];
        }
        let mut fill = row_ptr.clone();
        let mut row_entries = vec![(0usize, 0usize); a.rowval.len()];
        for c in 0..N_VARS {
            for k in a.colptr[c]..a.colptr[c + 1] {
                let r = a.rowval[k];
                row_entries[fill[r]] = (c, k);
                fill[r] += 1;
            }
        }
        Self {
            spec,
            p,
            q: [0.0; N_VARS],
            a,
            rows,
            socs,
            handles,
            a_position,
            arm_row,
            block_scale: (c_l, c_q),
            col_scale,
            ax,
            pose_bounds: [(0.0, 0.0); 3],
            arm_groups: ArmGroups::ALL,
            pose_desired_scaled: [0.0; 3],
            eval_cache: None,
            vertical_top_n,
            row_ptr,
            row_entries,
        }
    }

    /// The fixed data.
    pub fn spec(&self) -> &ProgramSpec {
        &self.spec
    }
    /// Upper triangle of the objective's Hessian.
    pub fn p(&self) -> &Csc {
        &self.p
    }
    /// The linear cost of the present step.
    pub fn q(&self) -> &[f64; N_VARS] {
        &self.q
    }
    /// The linear rows' matrix.
    pub fn a(&self) -> &Csc {
        &self.a
    }
    /// The linear rows' bounds and tags.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }
    /// The second-order cones (exact model; empty for the polyhedral one).
    pub fn socs(&self) -> &[SocBlock] {
        &self.socs
    }
    /// The arm block's rows (the thrust block's are the ones before).
    pub fn arm_rows(&self) -> core::ops::Range<usize> {
        self.arm_row..self.rows.len()
    }
    /// The present step's pose bounds (box ∩ rate), (lower, upper) per coordinate.
    pub fn pose_bounds(&self) -> [(f64, f64); 3] {
        self.pose_bounds
    }

    /// A starting point for the arm block (OSQP's warm start): q̃ = the
    /// desired pose clamped into the present pose bounds, σ = 0, the pose
    /// rows' duals from stationarity at that point (`P x + q + Aᵀ y = 0`
    /// on the coordinates at a bound, zero elsewhere) and zero duals on the
    /// other arm rows. With a diagonal `W_q` and no other arm row binding
    /// this is the arm block's exact primal-dual solution. Writes the arm
    /// entries of `x` (scaled) and of `y` (indexed by program row).
    pub fn arm_start(&self, x: &mut [f64; N_VARS], y: &mut [f64]) {
        let base = self.arm_row;
        let mut u = [0.0; N_VARS];
        for k in 0..3 {
            let e = self.col_scale[POSE + k];
            let (lo, hi) = self.pose_bounds[k];
            // The unconstrained minimiser of the pose block is -P⁻¹q = q_des / e.
            let d = self.pose_desired_scaled[k];
            u[POSE + k] = d.clamp(lo / e, hi / e);
        }
        // g = P x + q on the pose columns (P is block diagonal).
        let mut g = [0.0; 3];
        g.copy_from_slice(&self.q[POSE..POSE + 3]);
        for c in POSE..POSE + 3 {
            for i in self.p.colptr[c]..self.p.colptr[c + 1] {
                let r = self.p.rowval[i];
                let v = self.p.nzval[i];
                if (POSE..POSE + 3).contains(&r) {
                    g[r - POSE] += v * u[c];
                    if r != c {
                        g[c - POSE] += v * u[r];
                    }
                }
            }
        }
        for r in self.arm_rows() {
            y[r] = 0.0;
        }
        for k in 0..3 {
            let e = self.col_scale[POSE + k];
            let (lo, hi) = self.pose_bounds[k];
            let at_bound = u[POSE + k] <= lo / e || u[POSE + k] >= hi / e;
            // Pose row k is e_k x_k: its dual solves g_k + e_k y_k = 0.
            y[base + POSE_ROWS + k] = if at_bound { -g[k] / e } else { 0.0 };
            x[POSE + k] = u[POSE + k];
            x[SLACK + k] = 0.0;
        }
    }

    /// Writes one step's data: the linear cost, the arm rows' values and
    /// every bound. Allocation-free.
    pub fn update(&mut self, d: &StepData) -> Result<(), ProgramError> {
        self.eval_cache = None;
        check("thrust_nominal_n", d.thrust_nominal_n.as_slice())?;
        check("pose_desired", d.pose_desired.as_slice())?;
        check("max_step", d.max_step.as_slice())?;
        let arm = &d.arm;
        check("arm.pose", arm.pose.as_slice())?;
        check("arm.servo_angles_rad", arm.servo_angles_rad.as_slice())?;
        check("arm.servo_jacobian", arm.servo_jacobian.as_slice())?;
        check("arm.closure", arm.closure.as_slice())?;
        check("arm.closure_gradient", arm.closure_gradient.as_slice())?;
        check("arm.torque_nm", arm.torque_nm.as_slice())?;
        check("arm.torque_jacobian", arm.torque_jacobian.as_slice())?;

        let s = &self.spec;
        let lh = s.thrust_scale_n;
        let (c_l, c_q) = self.block_scale;
        // q = −c P_block x_nom for Λ̃ and q; c_q ρ₁ τ_max for σ.
        let w_l = mat(&s.thrust_weight) * (lh * lh * c_l);
        let w_q = mat(&s.pose_weight) * c_q;
        let ql = -(w_l * (d.thrust_nominal_n / lh));
        let qq = -(w_q * d.pose_desired);
        for i in 0..3 {
            self.q[THRUST + i] = ql[i] * self.col_scale[THRUST + i];
            self.q[POSE + i] = qq[i] * self.col_scale[POSE + i];
            self.pose_desired_scaled[i] = d.pose_desired[i] / self.col_scale[POSE + i];
            self.q[SLACK + i] =
                c_q * s.slack_linear * s.torque_cap_nm[i] * self.col_scale[SLACK + i];
        }
        // Vertical priority, level 1 (module doc): the vertical row holds
        // Λ_z at the demand clamped into the heights the thrust set holds
        // with no horizontal part; its bit names the limit the clamp hit.
        let z = d.thrust_nominal_n.z;
        let (lo, top) = (s.thrust.min_thrust_n, self.vertical_top_n);
        let (bound, tag_lower, tag_upper) = if z < lo {
            (lo, ActiveSet::THRUST_MIN, 0)
        } else if z > top {
            (top, 0, ActiveSet::THRUST_MAGNITUDE)
        } else {
            (z, 0, 0)
        };
        let vertical = &mut self.rows[0];
        vertical.lower = bound / lh;
        vertical.upper = vertical.lower;
        vertical.tag_lower = tag_lower;
        vertical.tag_upper = tag_upper;

        let base = self.arm_row;
        let qp = arm.pose;
        let box_lo = [
            s.workspace.z_min,
            -s.workspace.tilt_max,
            -s.workspace.tilt_max,
        ];
        let box_hi = [
            s.workspace.z_max,
            s.workspace.tilt_max,
            s.workspace.tilt_max,
        ];
        for i in 0..3 {
            let rate_lo = qp[i] - d.max_step[i];
            let rate_hi = qp[i] + d.max_step[i];
            let row = &mut self.rows[base + POSE_ROWS + i];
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
                return Err(ProgramError::EmptyPoseBounds {
                    coordinate: i,
                    lower: row.lower,
                    upper: row.upper,
                });
            }
            self.pose_bounds[i] = (row.lower, row.upper);
        }

        let [t_min, t_max] = s.servo_range_rad;
        let jq = arm.servo_jacobian * qp;
        let kq = arm.closure_gradient * qp;
        let (tj, tq, tp) = if arm.torque_valid {
            (arm.torque_jacobian, arm.torque_jacobian * qp, arm.torque_nm)
        } else {
            (Matrix3::zeros(), Vector3::zeros(), Vector3::zeros())
        };
        for i in 0..3 {
            let cap = s.torque_cap_nm[i];
            for k in 0..3 {
                let h = &self.handles;
                let e = self.col_scale[POSE + k];
                self.a.nzval[self.a_position[h.servo[i][k]]] = arm.servo_jacobian[(i, k)] * e;
                self.a.nzval[self.a_position[h.closure[i][k]]] = arm.closure_gradient[(i, k)] * e;
                self.a.nzval[self.a_position[h.torque_plus[i][k]]] = tj[(i, k)] / cap * e;
                self.a.nzval[self.a_position[h.torque_minus[i][k]]] = tj[(i, k)] / cap * e;
            }
            // Θ_p + J (q − q_p) ∈ [lo, hi]  ⇔  J q ∈ [lo − Θ_p + J q_p, hi − Θ_p + J q_p].
            let th = arm.servo_angles_rad[i];
            let lo = (t_min + s.servo_margin_rad).min(th);
            let hi = (t_max - s.servo_margin_rad).max(th);
            let row = &mut self.rows[base + SERVO_ROWS + i];
            row.lower = lo - th + jq[i];
            row.upper = hi - th + jq[i];
            // κ_p + ∇κ (q − q_p) >= min(κ_min, κ_p).
            let kp = arm.closure[i];
            self.rows[base + CLOSURE_ROWS + i].lower = s.closure_margin.min(kp) - kp + kq[i];
            // (T q)/τ_max − σ <= 1 − (τ_p − T q_p)/τ_max ;  (T q)/τ_max + σ >= −1 − (τ_p − T q_p)/τ_max.
            let es = self.col_scale[SLACK + i];
            self.a.nzval[self.a_position[self.handles.slack_plus[i]]] = -es;
            self.a.nzval[self.a_position[self.handles.slack_minus[i]]] = es;
            let off = (tp[i] - tq[i]) / cap;
            self.rows[base + TORQUE_PLUS_ROWS + i].upper = 1.0 - off;
            self.rows[base + TORQUE_MINUS_ROWS + i].lower = -1.0 - off;
        }
        self.normalise_arm_rows();
        self.arm_groups = self.reduce_arm();
        Ok(())
    }

    /// The arm row groups that may bind somewhere in the present pose box
    /// (module doc, "Reduction").
    fn reduce_arm(&self) -> u8 {
        let base = self.arm_row;
        let m = self.spec.inactive_margin;
        // Bounds of x's pose coordinates (solver variables).
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for k in 0..3 {
            let e = self.col_scale[POSE + k];
            lo[k] = self.pose_bounds[k].0 / e;
            hi[k] = self.pose_bounds[k].1 / e;
        }
        // Whether every side of rows `first..first + 3` holds with margin m
        // over the box, the slack (if any) at zero.
        let holds = |first: usize| {
            (first..first + 3).all(|r| {
                let (mut min, mut max) = (0.0, 0.0);
                for &(c, i) in &self.row_entries[self.row_ptr[r]..self.row_ptr[r + 1]] {
                    if (POSE..POSE + 3).contains(&c) {
                        let k = c - POSE;
                        let (a, b) = (self.a.nzval[i] * lo[k], self.a.nzval[i] * hi[k]);
                        min += a.min(b);
                        max += a.max(b);
                    }
                }
                let row = &self.rows[r];
                !((row.lower.is_finite() && !((min - row.lower) / row.scale > m))
                    || (row.upper.is_finite() && !((row.upper - max) / row.scale > m)))
            })
        };
        let mut groups = 0;
        if !holds(base + SERVO_ROWS) {
            groups |= ArmGroups::SERVO;
        }
        if !holds(base + CLOSURE_ROWS) {
            groups |= ArmGroups::CLOSURE;
        }
        if !(holds(base + TORQUE_PLUS_ROWS) && holds(base + TORQUE_MINUS_ROWS)) {
            groups |= ArmGroups::TORQUE;
        }
        groups
    }

    /// The arm row groups ([`ArmGroups`] bits) the present data keeps: a
    /// group is dropped when each of its rows holds with
    /// [`ProgramSpec::inactive_margin`] over the whole present pose box
    /// (module doc, "Reduction").
    pub fn arm_groups(&self) -> u8 {
        self.arm_groups
    }

    /// The columns and rows of `part` (module doc, "Reduction").
    pub fn part(&self, part: Part) -> PartLayout {
        let base = self.arm_row;
        match part {
            Part::Thrust => PartLayout {
                cols: (THRUST..THRUST + 3).collect(),
                rows: (0..base).collect(),
                socs: true,
            },
            Part::Arm(groups) => {
                let mut cols: Vec<usize> = (POSE..POSE + 3).collect();
                let mut rows: Vec<usize> = (base + POSE_ROWS..base + POSE_ROWS + 3).collect();
                if groups & ArmGroups::SERVO != 0 {
                    rows.extend(base + SERVO_ROWS..base + SERVO_ROWS + 3);
                }
                if groups & ArmGroups::CLOSURE != 0 {
                    rows.extend(base + CLOSURE_ROWS..base + CLOSURE_ROWS + 3);
                }
                if groups & ArmGroups::TORQUE != 0 {
                    cols.extend(SLACK..SLACK + 3);
                    rows.extend(base + TORQUE_PLUS_ROWS..base + ARM_ROWS);
                }
                PartLayout {
                    cols,
                    rows,
                    socs: false,
                }
            }
        }
    }

    /// Divides each linearised arm row (servo, closure, torque) by its
    /// 2-norm in the solvers' variables, so that their rows stay O(1)
    /// whatever the Jacobians and the load (the solvers' own scaling was
    /// fixed at set-up); the row's margin unit is divided likewise, so
    /// margins keep their meaning.
    fn normalise_arm_rows(&mut self) {
        let base = self.arm_row;
        for i in 0..3 {
            let h = &self.handles;
            let groups: [(usize, [usize; 3], Option<usize>); 4] = [
                (SERVO_ROWS, h.servo[i], None),
                (CLOSURE_ROWS, h.closure[i], None),
                (TORQUE_PLUS_ROWS, h.torque_plus[i], Some(h.slack_plus[i])),
                (TORQUE_MINUS_ROWS, h.torque_minus[i], Some(h.slack_minus[i])),
            ];
            for (offset, pose, slack) in groups {
                let mut norm2 = 0.0;
                for &hd in pose.iter().chain(slack.iter()) {
                    let v = self.a.nzval[self.a_position[hd]];
                    norm2 += v * v;
                }
                let norm = norm2.sqrt();
                if !(norm > 1e-300 && norm.is_finite()) {
                    continue;
                }
                let f = 1.0 / norm;
                for &hd in pose.iter().chain(slack.iter()) {
                    self.a.nzval[self.a_position[hd]] *= f;
                }
                let row = &mut self.rows[base + offset + i];
                row.lower *= f;
                row.upper *= f;
                row.scale = f;
            }
        }
    }

    /// `x` (the solver's variables) as (Λ \[N\], q, s \[N·m\]).
    pub fn unscale(&self, x: &[f64]) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let lh = self.spec.thrust_scale_n;
        let c = &self.spec.torque_cap_nm;
        let u = |i: usize| x[i] * self.col_scale[i];
        (
            Vector3::new(u(0), u(1), u(2)) * lh,
            Vector3::new(u(3), u(4), u(5)),
            Vector3::new(u(6) * c[0], u(7) * c[1], u(8) * c[2]),
        )
    }

    /// The solver's variables of (Λ \[N\], q, s \[N·m\]).
    pub fn scale(
        &self,
        thrust_n: &Vector3<f64>,
        pose: &Vector3<f64>,
        slack_nm: &Vector3<f64>,
    ) -> [f64; N_VARS] {
        let lh = self.spec.thrust_scale_n;
        let c = &self.spec.torque_cap_nm;
        let u = [
            thrust_n[0] / lh,
            thrust_n[1] / lh,
            thrust_n[2] / lh,
            pose[0],
            pose[1],
            pose[2],
            slack_nm[0] / c[0],
            slack_nm[1] / c[1],
            slack_nm[2] / c[2],
        ];
        let mut x = [0.0; N_VARS];
        for i in 0..N_VARS {
            x[i] = u[i] / self.col_scale[i];
        }
        x
    }

    /// `e`, the column scaling (`u = e ⊙ x`).
    pub fn column_scale(&self) -> &[f64; N_VARS] {
        &self.col_scale
    }

    /// Margins of every row and cone at `x`: the largest violation and the
    /// constraints within `active_tolerance` of binding (scaled units).
    /// Allocation-free (uses a buffer sized at construction).
    pub fn evaluate(&mut self, x: &[f64; N_VARS], active_tolerance: f64) -> Evaluation {
        if let Some((cx, ct, ev)) = &self.eval_cache {
            if cx == x && *ct == active_tolerance {
                return *ev;
            }
        }
        self.evaluate_now(x, active_tolerance)
    }

    /// [`Program::evaluate`] computed (leaves `ax = A x` in the row buffer)
    /// and remembered until the next [`Program::update`].
    fn evaluate_now(&mut self, x: &[f64; N_VARS], active_tolerance: f64) -> Evaluation {
        let ev = self.evaluate_rows(x, active_tolerance);
        self.eval_cache = Some((*x, active_tolerance, ev));
        ev
    }

    fn evaluate_rows(&mut self, x: &[f64; N_VARS], active_tolerance: f64) -> Evaluation {
        self.ax.iter_mut().for_each(|v| *v = 0.0);
        for c in 0..N_VARS {
            for k in self.a.colptr[c]..self.a.colptr[c + 1] {
                self.ax[self.a.rowval[k]] += self.a.nzval[k] * x[c];
            }
        }
        let mut out = Evaluation {
            max_violation: 0.0,
            active: ActiveSet::default(),
            torque_excess_nm: 0.0,
            clear: Blocks::BOTH,
            block_violation: [0.0; 2],
        };
        let margin = |m: f64, tag: u16, arm: bool, out: &mut Evaluation| {
            let v = if m.is_nan() { f64::INFINITY } else { -m };
            if !(m >= -out.max_violation) {
                out.max_violation = v;
            }
            let b = usize::from(arm);
            if !(m >= -out.block_violation[b]) {
                out.block_violation[b] = v;
            }
            if !(m >= 0.0) || (m <= active_tolerance && tag != 0) {
                if arm {
                    out.clear.arm = false;
                } else {
                    out.clear.thrust = false;
                }
            }
            if m <= active_tolerance && tag != 0 {
                out.active.insert(tag);
            }
        };
        for (r, row) in self.rows.iter().enumerate() {
            let v = self.ax[r];
            let arm = r >= self.arm_row;
            if row.equality {
                // Always binding; it leaves its block clear (the nominal
                // point its minimiser) unless the clamp moved the bound
                // (a tag is set) or the point is off it.
                let dev = (v - row.lower).abs() / row.scale;
                let dv = if dev.is_nan() { f64::INFINITY } else { dev };
                if !(dev <= out.max_violation) {
                    out.max_violation = dv;
                }
                let b = usize::from(arm);
                if !(dev <= out.block_violation[b]) {
                    out.block_violation[b] = dv;
                }
                let tag = row.tag_lower | row.tag_upper;
                if !(dev <= active_tolerance) || tag != 0 {
                    if arm {
                        out.clear.arm = false;
                    } else {
                        out.clear.thrust = false;
                    }
                }
                if tag != 0 {
                    out.active.insert(tag);
                }
                continue;
            }
            if row.lower.is_finite() {
                margin((v - row.lower) / row.scale, row.tag_lower, arm, &mut out);
            }
            if row.upper.is_finite() {
                margin((row.upper - v) / row.scale, row.tag_upper, arm, &mut out);
            }
        }
        for soc in &self.socs {
            let u = |i: usize| x[THRUST + i] * self.col_scale[THRUST + i];
            let head = soc.head_constant + (0..3).map(|i| soc.head_thrust[i] * u(i)).sum::<f64>();
            let tail = soc.tail.iter().map(|&i| u(i) * u(i)).sum::<f64>().sqrt();
            margin(head - tail, soc.tag, false, &mut out);
        }
        for i in 0..3 {
            out.torque_excess_nm = out
                .torque_excess_nm
                .max(x[SLACK + i] * self.col_scale[SLACK + i] * self.spec.torque_cap_nm[i]);
        }
        out
    }
}

/// What [`Program::polish`] did to each block.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PolishReport {
    /// The thrust block was replaced by its active-set solution.
    pub thrust: bool,
    /// The arm block (q, s) was replaced by its active-set solution.
    pub arm: bool,
}

/// Largest block (variables) the polish handles; it considers up to twice
/// as many candidate rows and keeps at most as many as the block has
/// variables.
const POLISH_MAX: usize = 6;

impl Program {
    /// Active-set polish (as OSQP's, done here for both back ends): for each
    /// block, take the rows within `100 tol` of binding at `x` (the
    /// solvers' own accuracy is coarser than `tol`) as equalities and solve
    /// that equality-constrained QP exactly,
    ///
    /// ```text
    /// [ P_b  G_aᵀ ] [x_b]   [−q_b]
    /// [ G_a  0    ] [ μ ] = [ h_a]      (G_a x <= h_a: the active sides)
    /// ```
    ///
    /// dropping the most negative multiplier (or, with more candidates than
    /// variables, the loosest candidate) and solving again, up to four
    /// times; the result is kept only if every multiplier is non-negative
    /// (an equality's may have either sign, and is never dropped) and the
    /// point satisfies every row and cone of its block to `tol` (the other
    /// block may not be polished yet), otherwise the solver's
    /// point stays. A block with an active second-order cone or a singular
    /// system is left as it is. With no
    /// active row the polished block is the unconstrained minimiser itself,
    /// which is how an inactive step returns the nominal command exactly.
    /// Allocation-free (fixed-size dense algebra).
    pub fn polish(&mut self, x: &mut [f64; N_VARS], tol: f64) -> PolishReport {
        self.polish_blocks(x, tol, Blocks::BOTH)
    }

    /// [`Program::polish`] of the selected blocks only (the others keep
    /// their values, e.g. a nominal block the solver did not see).
    pub fn polish_blocks(
        &mut self,
        x: &mut [f64; N_VARS],
        tol: f64,
        blocks: Blocks,
    ) -> PolishReport {
        let mut report = PolishReport::default();
        let identify = 100.0 * tol;
        self.row_values(x);
        let soc_active = self.socs.iter().any(|soc| {
            let u = |i: usize| x[THRUST + i] * self.col_scale[THRUST + i];
            let head = soc.head_constant + (0..3).map(|i| soc.head_thrust[i] * u(i)).sum::<f64>();
            let tail = soc.tail.iter().map(|&i| u(i) * u(i)).sum::<f64>().sqrt();
            head - tail <= identify
        });
        // Without its torque group the arm block is q alone (σ = 0 is its
        // minimiser, module doc "Reduction"): polish q with σ held.
        let arm_len = if self.arm_groups & ArmGroups::TORQUE == 0
            && x[SLACK..SLACK + 3].iter().all(|&v| v == 0.0)
        {
            3
        } else {
            6
        };
        for (start, len) in [(THRUST, 3usize), (POSE, arm_len)] {
            let selected = if start == THRUST {
                blocks.thrust
            } else {
                blocks.arm
            };
            if !selected {
                continue;
            }
            if start == THRUST && soc_active {
                if self.polish_thrust_disc(x, tol) {
                    report.thrust = true;
                }
                continue;
            }
            // Candidate active sides touching this block: (row, sign), sign·a x <= sign·bound.
            let mut active = [(0usize, 0.0f64); 2 * POLISH_MAX];
            let mut n_active = 0;
            let mut too_many = false;
            // The thrust rows come first and touch only Λ̃; the arm rows only (q, σ).
            let block_rows = if start == THRUST {
                0..self.arm_row
            } else {
                self.arm_row..self.rows.len()
            };
            // Columns an equality of this block fixes alone (the vertical
            // row): a row on those columns only is then redundant with it
            // (the ball's top facet at the top of the clamp), and would make
            // the active-set system singular.
            let mut fixed = [false; N_VARS];
            for r in block_rows.clone() {
                let entries = &self.row_entries[self.row_ptr[r]..self.row_ptr[r + 1]];
                if self.rows[r].equality && entries.len() == 1 {
                    fixed[entries[0].0] = true;
                }
            }
            for r in block_rows {
                let entries = &self.row_entries[self.row_ptr[r]..self.row_ptr[r + 1]];
                if !entries.iter().any(|&(c, _)| c >= start && c < start + len) {
                    continue;
                }
                let row = &self.rows[r];
                if !row.equality && entries.iter().all(|&(c, _)| fixed[c]) {
                    continue;
                }
                let v = self.ax[r];
                if row.equality {
                    // An equality is always a candidate (sign 0: held, its
                    // multiplier free, never dropped).
                    if n_active == active.len() {
                        too_many = true;
                    } else {
                        active[n_active] = (r, 0.0);
                        n_active += 1;
                    }
                    continue;
                }
                for (bound, sign) in [(row.upper, 1.0), (row.lower, -1.0)] {
                    if bound.is_finite() && sign * (bound - v) / row.scale <= identify {
                        if n_active == active.len() {
                            too_many = true;
                        } else {
                            active[n_active] = (r, sign);
                            n_active += 1;
                        }
                    }
                }
            }
            if too_many {
                continue;
            }
            // Drop the loosest candidates down to the block's size, then the
            // most negative multiplier until all are non-negative: each drop
            // shrinks the set, so this ends within n_active + 1 solves.
            let mut solves = 0;
            loop {
                if n_active > len {
                    // More candidates than variables: drop the loosest one.
                    let mut worst = 0;
                    let mut worst_margin = f64::NEG_INFINITY;
                    for (i, &(r, sign)) in active[..n_active].iter().enumerate() {
                        if sign == 0.0 {
                            continue;
                        }
                        let bound = if sign > 0.0 {
                            self.rows[r].upper
                        } else {
                            self.rows[r].lower
                        };
                        let m = sign * (bound - self.ax[r]) / self.rows[r].scale;
                        if m > worst_margin {
                            worst_margin = m;
                            worst = i;
                        }
                    }
                    active.copy_within(worst + 1..n_active, worst);
                    n_active -= 1;
                    continue;
                }
                if solves > len {
                    break;
                }
                solves += 1;
                let Some(sol) = self.solve_block(x, start, len, &active[..n_active]) else {
                    break;
                };
                let mut most_negative = None;
                let mut value = -tol;
                for i in 0..n_active {
                    if active[i].1 != 0.0 && sol[len + i] < value {
                        value = sol[len + i];
                        most_negative = Some(i);
                    }
                }
                if let Some(i) = most_negative {
                    active.copy_within(i + 1..n_active, i);
                    n_active -= 1;
                    continue;
                }
                let mut candidate = *x;
                candidate[start..start + len].copy_from_slice(&sol.as_slice()[..len]);
                // (At `tol`: the controller's verification of the final point
                // is then this evaluation, remembered.)
                let ev = self.evaluate_now(&candidate, tol);
                let block = usize::from(start != THRUST);
                if ev.block_violation[block] <= tol {
                    // The row buffer holds A x for the new x.
                    *x = candidate;
                    if start == THRUST {
                        report.thrust = true;
                    } else {
                        report.arm = true;
                    }
                } else {
                    // evaluate() reuses the row buffer: refresh it for the next block.
                    self.row_values(x);
                }
                break;
            }
        }
        report
    }

    /// The thrust block's polish with a second-order cone binding (exact
    /// cones): at the vertical row's height `z*` every cone is a disc about
    /// the z axis (the tilt cone's radius `tan α z*`, the ball's
    /// `√(λ_max² − z*²)`), so the block's minimiser is the nominal `Λ_xy`
    /// clamped radially into the smaller disc: the active-set solution of
    /// the binding cone, in closed form (module doc, "Vertical priority").
    /// Taken when the block's weight is `diag(w, w, w_z)` (an isotropic
    /// horizontal) and the point then meets every row and cone to `tol`;
    /// otherwise the solver's point stays.
    fn polish_thrust_disc(&mut self, x: &mut [f64; N_VARS], tol: f64) -> bool {
        let e = self.col_scale;
        // Diagonal thrust Hessian with equal horizontal weights: the scaled
        // block is then the identity and the nominal is u = −e ⊙ q.
        let mut diagonal = true;
        for c in THRUST..THRUST + 3 {
            for k in self.p.colptr[c]..self.p.colptr[c + 1] {
                let r = self.p.rowval[k];
                if r != c && r < THRUST + 3 && self.p.nzval[k] != 0.0 {
                    diagonal = false;
                }
            }
        }
        if !diagonal || e[THRUST] != e[THRUST + 1] || !self.rows[0].equality {
            return false;
        }
        let z = self.rows[0].lower;
        let mut radius = f64::INFINITY;
        for soc in &self.socs {
            if soc.head_thrust[0] != 0.0 || soc.head_thrust[1] != 0.0 {
                return false;
            }
            let head = soc.head_constant + soc.head_thrust[2] * z;
            let r = if soc.tail.contains(&2) {
                (head * head - z * z).max(0.0).sqrt()
            } else {
                head
            };
            radius = radius.min(r);
        }
        let a = [
            -e[THRUST] * self.q[THRUST],
            -e[THRUST + 1] * self.q[THRUST + 1],
        ];
        let rho = (a[0] * a[0] + a[1] * a[1]).sqrt();
        let k = if rho > radius { radius / rho } else { 1.0 };
        let mut candidate = *x;
        candidate[THRUST] = a[0] * k / e[THRUST];
        candidate[THRUST + 1] = a[1] * k / e[THRUST + 1];
        candidate[THRUST + 2] = z / e[THRUST + 2];
        let ev = self.evaluate_now(&candidate, tol);
        if ev.block_violation[0] <= tol {
            *x = candidate;
            true
        } else {
            self.row_values(x);
            false
        }
    }

    /// `ax = A x` into the row buffer.
    fn row_values(&mut self, x: &[f64; N_VARS]) {
        self.ax.iter_mut().for_each(|v| *v = 0.0);
        for c in 0..N_VARS {
            for k in self.a.colptr[c]..self.a.colptr[c + 1] {
                self.ax[self.a.rowval[k]] += self.a.nzval[k] * x[c];
            }
        }
    }

    /// The equality-constrained block solve of [`Program::polish`]:
    /// `(x_b, μ)` stacked, or `None` if the system is singular.
    fn solve_block(
        &self,
        x: &[f64; N_VARS],
        start: usize,
        len: usize,
        active: &[(usize, f64)],
    ) -> Option<nalgebra::SVector<f64, 12>> {
        let mut kkt = nalgebra::SMatrix::<f64, 12, 12>::identity();
        let mut rhs = nalgebra::SVector::<f64, 12>::zeros();
        for i in 0..len {
            kkt[(i, i)] = 0.0;
            rhs[i] = -self.q[start + i];
        }
        // P (upper triangle stored) restricted to the block.
        for c in start..start + len {
            for k in self.p.colptr[c]..self.p.colptr[c + 1] {
                let r = self.p.rowval[k];
                if r >= start && r < start + len {
                    kkt[(r - start, c - start)] = self.p.nzval[k];
                    kkt[(c - start, r - start)] = self.p.nzval[k];
                }
            }
        }
        for (a_i, &(r, sign)) in active.iter().enumerate() {
            let i = len + a_i;
            // An equality (sign 0) enters as `a x = upper`.
            let sign = if sign == 0.0 { 1.0 } else { sign };
            kkt[(i, i)] = 0.0;
            // The other block's contribution to this row is a constant.
            let mut other = 0.0;
            for &(c, k) in &self.row_entries[self.row_ptr[r]..self.row_ptr[r + 1]] {
                if c >= start && c < start + len {
                    kkt[(i, c - start)] = sign * self.a.nzval[k];
                    kkt[(c - start, i)] = sign * self.a.nzval[k];
                } else {
                    other += self.a.nzval[k] * x[c];
                }
            }
            let bound = if sign > 0.0 {
                self.rows[r].upper
            } else {
                self.rows[r].lower
            };
            rhs[i] = sign * (bound - other);
        }
        // Only the leading n×n system is coupled (the rest is the identity):
        // Gaussian elimination with partial pivoting on it alone.
        let n = len + active.len();
        let mut sol = rhs;
        for col in 0..n {
            let mut piv = col;
            for r in col + 1..n {
                if kkt[(r, col)].abs() > kkt[(piv, col)].abs() {
                    piv = r;
                }
            }
            if kkt[(piv, col)] == 0.0 {
                return None;
            }
            if piv != col {
                kkt.swap_rows(piv, col);
                sol.swap_rows(piv, col);
            }
            let d = kkt[(col, col)];
            for r in col + 1..n {
                let f = kkt[(r, col)] / d;
                if f != 0.0 {
                    for c in col + 1..n {
                        kkt[(r, c)] -= f * kkt[(col, c)];
                    }
                    sol[r] -= f * sol[col];
                }
            }
        }
        for col in (0..n).rev() {
            let mut v = sol[col];
            for c in col + 1..n {
                v -= kkt[(col, c)] * sol[c];
            }
            sol[col] = v / kkt[(col, col)];
        }
        sol.iter().all(|v| v.is_finite()).then_some(sol)
    }
}

fn check(field: &'static str, values: &[f64]) -> Result<(), ProgramError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(ProgramError::NonFinite { field, value }),
        None => Ok(()),
    }
}
