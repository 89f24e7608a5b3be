//! What the back ends of [`crate::program::Program`] share: the
//! [`Backend`] trait the controller runs one through (set-up on the
//! program, a solve of its present data into the decision vector, the
//! crate's polish with the back end's second chance, a restart), how a
//! solve ended ([`SolveReport`], or a [`SolveFailure`], which is never an
//! error of the step but sends the controller to its fallback), and why a
//! back end could not be built ([`SetupError`]).
//!
//! Implemented by Clarabel and OSQP ([`crate::solver`]), by the dense
//! solver ([`crate::DenseBackend`]), and by
//! [`crate::controller::AnyBackend`], whichever of the three a
//! [`crate::SolverConfig`] names.

use crate::program::{ArmGroups, Blocks, Part, PolishReport, Program, N_VARS, SLACK};

/// A back end of the program: built once on it ([`Backend::new`]), then
/// handed the program at every solve, whose present data (`q`, the arm
/// rows of `A`, the bounds: what [`Program::update`] wrote) it writes into
/// its solver before solving. Points are in the program's scaled
/// variables ([`Program::scale`]).
pub trait Backend: Sized {
    /// The settings it is built with.
    type Settings;

    /// Builds the back end for the program's fixed data (its sparsity,
    /// cones and Hessian) on its present values.
    fn new(program: &Program, settings: &Self::Settings) -> Result<Self, SetupError>;

    /// "clarabel", "osqp" or "dense".
    fn name(&self) -> &'static str;

    /// Solves the selected blocks of the program's present data into `x`
    /// (the other entries are left as they are), each block by the
    /// [`Part`] the program's present [`Program::arm_groups`] select.
    fn solve_blocks(
        &mut self,
        program: &Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
    ) -> Result<SolveReport, SolveFailure>;

    /// The back end's second chance at a solve of `blocks` whose point the
    /// polish could not make exact, from where that solve stopped; `None`
    /// (the default) when it has none. (OSQP with
    /// [`crate::OsqpSettings::polish_retry`]: solved again with OSQP's own
    /// polish.)
    fn retry(
        &mut self,
        _program: &Program,
        _x: &mut [f64; N_VARS],
        _blocks: Blocks,
    ) -> Option<Result<SolveReport, SolveFailure>> {
        None
    }

    /// Solves the selected blocks, then polishes them on their active sets
    /// at `tol` ([`Program::polish_blocks`]); a solved block the polish
    /// cannot make exact gets the [`Backend::retry`] and is polished again.
    /// A block that ended [`SolveQuality::Unconverged`] is kept only as an
    /// exact KKT point. What the controller does every step, and what the
    /// tests that drive a back end directly call.
    fn solve_polished_blocks(
        &mut self,
        program: &mut Program,
        x: &mut [f64; N_VARS],
        blocks: Blocks,
        tol: f64,
    ) -> Result<Polished, SolveFailure> {
        let report = self.solve_blocks(program, x, blocks)?;
        polish_with_retry(program, x, blocks, tol, report, |program, x| {
            self.retry(program, x, blocks)
        })
    }

    /// [`Backend::solve_polished_blocks`] of both blocks.
    fn solve_polished(
        &mut self,
        program: &mut Program,
        x: &mut [f64; N_VARS],
        tol: f64,
    ) -> Result<Polished, SolveFailure> {
        self.solve_polished_blocks(program, x, Blocks::BOTH, tol)
    }

    /// Restarts the next solve from `x` (after a reset or a fallback, when
    /// what the back end kept of its last solve is stale).
    fn restart(&mut self, x: &[f64; N_VARS]);
}

/// How a solve that produced a point ended, from best to worst (a solve of
/// several parts reports its worst).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SolveQuality {
    /// Converged to the requested tolerance.
    Solved,
    /// Converged to a reduced tolerance (Clarabel `AlmostSolved`, OSQP
    /// `SolvedInaccurate`); the controller still verifies the point.
    Inaccurate,
    /// OSQP stopped at its iteration limit. Its last iterate goes to the
    /// crate's polish ([`Program::polish`]) and nowhere else: the step keeps
    /// it only if the polish turns every such block into an exact KKT
    /// point (stationary on its active set, every row satisfied to `tol`,
    /// every multiplier `>= −tol`), which is then the program's minimiser
    /// however far the ADMM was from converging; otherwise the solve is a
    /// [`SolveFailure::IterationLimit`]. (The arm block with torque rows and
    /// large slack is where ADMM stalls, as the fuzzing on hostile frames
    /// found: `tests/tests/qp_hostile.rs`.)
    Unconverged,
}

/// A solve that produced a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveReport {
    /// The worst of its parts.
    pub quality: SolveQuality,
    /// Iterations taken.
    pub iterations: u32,
    /// The blocks whose part ended [`SolveQuality::Unconverged`].
    pub unconverged: Blocks,
}

/// Why a solve produced no usable point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, thiserror::Error)]
pub enum SolveFailure {
    /// The solver reports the program infeasible (primal or dual).
    #[error("infeasible")]
    Infeasible,
    /// The iteration or time limit was reached (OSQP's iteration limit: and
    /// the polish could not make the last iterate exact,
    /// [`SolveQuality::Unconverged`]).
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
    /// The dense solver takes the exact cone model only.
    #[error("the dense solver needs the exact cone model")]
    DenseNeedsExactCones,
    /// The dense solver's thrust part takes `W_Λ = diag(w_h, w_h, w_z)`.
    #[error(
        "the dense solver needs thrust_weight = diag(w_h, w_h, w_z) (off-form part {asymmetry})"
    )]
    DenseThrustWeight {
        /// Largest off-diagonal entry or `|W_xx − W_yy|`.
        asymmetry: f64,
    },
    /// The dense solver's KKT tolerance is not in (0, 1e-2).
    #[error("dense kkt_tolerance = {value} is not in (0, 1e-2)")]
    DenseTolerance {
        /// Its value.
        value: f64,
    },
    /// The dense solver refused the program's fixed data.
    #[error("dense set-up failed: {reason}")]
    DenseData {
        /// Its message.
        reason: String,
    },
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

/// A solve followed by the crate's polish
/// ([`Backend::solve_polished_blocks`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Polished {
    /// The solver's report (iterations of both solves if there were two).
    pub report: SolveReport,
    /// What the final polish did.
    pub polish: PolishReport,
    /// The first point could not be polished and the back end solved again
    /// ([`Backend::retry`]).
    pub resolved: bool,
}

/// Solves the part of each selected block with `solve` (the thrust part,
/// then the arm part the program's present row groups select:
/// [`crate::solver`]'s module doc) and adds up their reports; σ is zero
/// when the arm part holds no torque rows.
pub(crate) fn for_each_part(
    program: &Program,
    blocks: Blocks,
    x: &mut [f64; N_VARS],
    mut solve: impl FnMut(Part, &mut [f64; N_VARS]) -> Result<SolveReport, SolveFailure>,
) -> Result<SolveReport, SolveFailure> {
    let mut report = SolveReport {
        quality: SolveQuality::Solved,
        iterations: 0,
        unconverged: Blocks::NONE,
    };
    if blocks.thrust {
        let part = solve(Part::Thrust, x)?;
        report.unconverged.thrust = part.quality == SolveQuality::Unconverged;
        merge(&mut report, part);
    }
    if blocks.arm {
        let groups = program.arm_groups();
        let part = solve(Part::Arm(groups), x)?;
        report.unconverged.arm = part.quality == SolveQuality::Unconverged;
        merge(&mut report, part);
        if groups & ArmGroups::TORQUE == 0 {
            x[SLACK..SLACK + 3].iter_mut().for_each(|v| *v = 0.0);
        }
    }
    Ok(report)
}

/// Adds one part's report to a solve's.
fn merge(total: &mut SolveReport, part: SolveReport) {
    total.iterations += part.iterations;
    total.quality = total.quality.max(part.quality);
}

/// Polishes the solved blocks of `x`; if a solved block stays unpolished
/// (no consistent active set: the solver's point is passed on only to its
/// own accuracy, or fails verification), runs `retry` (the back end's
/// second chance, if any) and polishes its point.
fn polish_with_retry(
    program: &mut Program,
    x: &mut [f64; N_VARS],
    blocks: Blocks,
    tol: f64,
    report: SolveReport,
    retry: impl FnOnce(&Program, &mut [f64; N_VARS]) -> Option<Result<SolveReport, SolveFailure>>,
) -> Result<Polished, SolveFailure> {
    // An unconverged block is kept only as an exact KKT point (SolveQuality::Unconverged).
    let kept = |unconverged: Blocks, polish: PolishReport| {
        if (unconverged.thrust && !polish.thrust) || (unconverged.arm && !polish.arm) {
            Err(SolveFailure::IterationLimit)
        } else {
            Ok(())
        }
    };
    let polish = program.polish_blocks(x, tol, blocks);
    let unpolished = (blocks.thrust && !polish.thrust) || (blocks.arm && !polish.arm);
    if unpolished {
        if let Some(again) = retry(program, x) {
            let second = again?;
            let polish = program.polish_blocks(x, tol, blocks);
            kept(second.unconverged, polish)?;
            return Ok(Polished {
                report: SolveReport {
                    quality: second.quality,
                    iterations: report.iterations + second.iterations,
                    unconverged: second.unconverged,
                },
                polish,
                resolved: true,
            });
        }
    }
    kept(report.unconverged, polish)?;
    Ok(Polished {
        report,
        polish,
        resolved: false,
    })
}
