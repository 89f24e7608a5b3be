//! What the back ends of [`crate::program::Program`] share: how a solve
//! ended ([`SolveReport`], or a [`SolveFailure`], which is never an error
//! of the step but sends the controller to its fallback), and why a back
//! end could not be built ([`SetupError`]).

use crate::program::Blocks;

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
    /// crate's polish ([`crate::program::Program::polish`]) and nowhere
    /// else: the step keeps it only if the polish turns every such block
    /// into an exact KKT point (stationary on its active set, every row
    /// satisfied to `tol`, every multiplier `>= −tol`), which is then the
    /// program's minimiser however far the ADMM was from converging;
    /// otherwise the solve is a [`SolveFailure::IterationLimit`]. (The arm
    /// block with torque rows and large slack is where ADMM stalls: issue
    /// #11's fuzzing, `tests/tests/qp_hostile.rs`.)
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
