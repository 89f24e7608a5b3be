//! The controllers the firmware example replays, as the `apm` registry
//! names and configures them: the paper's law with translational
//! admittance (`paper-compliant`: `PaperConfig::compliant`, fig. 6's
//! `K_v = 25`, compliant arm), PX4's cascade (`px4-cascade`, its
//! defaults) and the constrained controller with the dense solver
//! (`qp-dense`: `QpConfig::dense(PaperConfig::compliant())`, run as
//! `apm_qp_admittance::embedded::EmbeddedQp`, which takes that
//! configuration's values in any float type).

use crate::frames::{frames, Frame};
use apm_baselines::{ConfigError, Px4Cascade, Px4CascadeConfig};
use apm_core::paper::{PaperConfig, PaperConfigError, PaperController};
use apm_core::{Command, Controller, Real, StepError};
use apm_qp_admittance::embedded::{EmbeddedConfig, EmbeddedConfigError, EmbeddedQp, EmbeddedTrace};
use core::fmt;

/// Registry name of [`paper`].
pub const PAPER: &str = "paper-compliant";
/// Registry name of [`px4`].
pub const PX4: &str = "px4-cascade";
/// Registry name of [`qp_dense`].
pub const QP_DENSE: &str = "qp-dense";
/// The names, in the order the firmware runs them.
pub const NAMES: [&str; 3] = [PAPER, PX4, QP_DENSE];

/// The paper's controller, `PaperConfig::compliant()`.
pub fn paper<T: Real>() -> Result<PaperController<T>, PaperConfigError<T>> {
    PaperController::new(PaperConfig::compliant())
}

/// PX4's cascade, `Px4CascadeConfig::default()`.
pub fn px4<T: Real>() -> Result<Px4Cascade<T>, ConfigError<T>> {
    Px4Cascade::new(Px4CascadeConfig::default())
}

/// `qp-dense`: `EmbeddedConfig::for_paper(PaperConfig::compliant())`,
/// the values of `QpConfig::dense(PaperConfig::compliant())` (held equal
/// by the host's tests).
pub fn qp_dense<T: Real>() -> Result<EmbeddedQp<T>, EmbeddedConfigError<T>> {
    EmbeddedQp::new(EmbeddedConfig::for_paper(PaperConfig::compliant()))
}

/// A controller's configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BuildError<T> {
    /// [`paper`]'s.
    Paper(PaperConfigError<T>),
    /// [`px4`]'s.
    Px4(ConfigError<T>),
    /// [`qp_dense`]'s.
    QpDense(EmbeddedConfigError<T>),
}

impl<T: fmt::Display + fmt::Debug> fmt::Display for BuildError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BuildError::Paper(e) => write!(f, "{PAPER}: {e}"),
            BuildError::Px4(e) => write!(f, "{PX4}: {e}"),
            BuildError::QpDense(e) => write!(f, "{QP_DENSE}: {e}"),
        }
    }
}

impl<T: fmt::Display + fmt::Debug> core::error::Error for BuildError<T> {}

/// Every controller through the whole sequence, in the firmware's order
/// ([`NAMES`], then frame by frame), each frame converted to `T` by
/// `convert`; `sink` gets the controller's name, the frame index and the
/// step's result. The host's reference run; the firmware runs the same loop
/// with its counters around each step.
pub fn replay_all<T: Real>(
    convert: impl Fn(&Frame<f32>) -> Frame<T>,
    mut sink: impl FnMut(&'static str, usize, &Result<Command<T>, StepError<T>>),
) -> Result<(), BuildError<T>> {
    let mut paper = paper::<T>().map_err(BuildError::Paper)?;
    replay(&mut paper, &convert, |i, r| sink(PAPER, i, r));
    let mut px4 = px4::<T>().map_err(BuildError::Px4)?;
    replay(&mut px4, &convert, |i, r| sink(PX4, i, r));
    let mut qp = qp_dense::<T>().map_err(BuildError::QpDense)?;
    replay(&mut qp, &convert, |i, r| sink(QP_DENSE, i, r));
    Ok(())
}

/// `controller` through the whole sequence.
pub fn replay<T: Real, C: Controller<T>>(
    controller: &mut C,
    convert: impl Fn(&Frame<f32>) -> Frame<T>,
    mut sink: impl FnMut(usize, &Result<Command<T>, StepError<T>>),
) {
    for (index, frame) in frames().enumerate() {
        let f = convert(&frame);
        sink(
            index,
            &controller.step(&f.measurements, &f.setpoint, f.dt_s),
        );
    }
}

/// [`qp_dense`] through the whole sequence; `sink` also gets the step's
/// trace (iterations, active sets), meaningful after an accepted step.
pub fn replay_qp_dense<T: Real>(
    convert: impl Fn(&Frame<f32>) -> Frame<T>,
    mut sink: impl FnMut(usize, &Result<Command<T>, StepError<T>>, &EmbeddedTrace<T>),
) -> Result<(), EmbeddedConfigError<T>> {
    let mut qp = qp_dense::<T>()?;
    for (index, frame) in frames().enumerate() {
        let f = convert(&frame);
        let outcome = qp.step(&f.measurements, &f.setpoint, f.dt_s);
        sink(index, &outcome, qp.last_trace());
    }
    Ok(())
}
