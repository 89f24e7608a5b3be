//! The controllers the firmware example replays: every controller of the
//! `apm` registry that is `no_std`, configured as the registry configures
//! it for the paper's vehicle (`sim/src/registry.rs`; the host test
//! `tests/tests/firmware_replay.rs` holds each configuration equal to the
//! registry's, value for value). Only `qp-clarabel` and `qp-osqp` are left
//! out: their solvers need `std` and a heap.
//!
//! - the seven modes of the paper's law ([`PaperMode`]: one
//!   [`PaperController`] type configured seven ways);
//! - the constrained controller with the dense solver (`qp-dense`:
//!   `QpConfig::dense(PaperConfig::compliant())`, run as
//!   `apm_qp_admittance::embedded::EmbeddedQp`, which takes that
//!   configuration's values in any float type; the registry runs the same
//!   type);
//! - the three baselines: PX4's cascade, Lee's SE(3) tracking and the
//!   explicit force PI, each from its `for_vehicle` design.

use crate::frames::{frames, Frame};
use apm_baselines::design::{ForcePiDesign, LeeSe3Design, Px4CascadeDesign};
use apm_baselines::{
    ConfigError, ForcePi, ForcePiConfig, LeeSe3, LeeSe3Config, Px4Cascade, Px4CascadeConfig,
};
use apm_core::design::PaperDesign;
use apm_core::paper::{PaperConfig, PaperConfigError, PaperController};
use apm_core::scalar::lit;
use apm_core::vehicle::{Vehicle, VehicleDescription};
use apm_core::{Command, Controller, Real, StepError};
use apm_qp_admittance::embedded::{EmbeddedConfig, EmbeddedConfigError, EmbeddedQp, EmbeddedTrace};
use core::fmt;

/// Registry name of the paper's law with the translational admittance
/// (fig. 6's `K_v = 25`): the firmware's first controller since it began.
pub const PAPER: &str = "paper-compliant";
/// Registry name of [`px4`].
pub const PX4: &str = "px4-cascade";
/// Registry name of [`lee_se3`].
pub const LEE_SE3: &str = "lee-se3";
/// Registry name of [`force_pi`].
pub const FORCE_PI: &str = "force-pi";
/// Registry name of [`qp_dense`].
pub const QP_DENSE: &str = "qp-dense";

/// One of the paper's modes: the paper's law configured as one of the
/// registry's `paper-*` entries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PaperMode {
    /// `paper-stiff`: admittance off.
    Stiff,
    /// `paper-compliant`: translational admittance, `K_v = 25` (fig. 6).
    Compliant,
    /// `paper-soft`: translational admittance, `K_v = 5` (fig. 6).
    Soft,
    /// `paper-yaw-k50`: yaw attitude admittance, `K = 50` (fig. 7).
    YawK50,
    /// `paper-yaw-k25`: yaw attitude admittance, `K = 25` (fig. 7).
    YawK25,
    /// `paper-compliant-yaw`: the translational and the yaw admittance.
    CompliantYaw,
    /// `paper-yaw-shaping`: yaw state shaping, eq. 12, `K_ψ = 1.5`.
    YawShaping,
}

impl PaperMode {
    /// Every mode, in the registry's order.
    pub const ALL: [PaperMode; 7] = [
        PaperMode::Stiff,
        PaperMode::Compliant,
        PaperMode::Soft,
        PaperMode::YawK50,
        PaperMode::YawK25,
        PaperMode::CompliantYaw,
        PaperMode::YawShaping,
    ];

    /// The registry's name.
    pub const fn name(self) -> &'static str {
        match self {
            PaperMode::Stiff => "paper-stiff",
            PaperMode::Compliant => PAPER,
            PaperMode::Soft => "paper-soft",
            PaperMode::YawK50 => "paper-yaw-k50",
            PaperMode::YawK25 => "paper-yaw-k25",
            PaperMode::CompliantYaw => "paper-compliant-yaw",
            PaperMode::YawShaping => "paper-yaw-shaping",
        }
    }

    /// The mode called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The configuration, as the registry derives it:
    /// `PaperConfig::for_vehicle` of the paper's vehicle with the stiff or
    /// compliant design, then the mode's one change (`K_v = 5`, the yaw
    /// admittance's `K`, yaw shaping's `K_ψ`).
    pub fn config<T: Real>(self) -> PaperConfig<T> {
        let stiff = || PaperConfig::for_vehicle(&vehicle(), &PaperDesign::stiff());
        let compliant = || PaperConfig::for_vehicle(&vehicle(), &PaperDesign::compliant());
        match self {
            PaperMode::Stiff => stiff(),
            PaperMode::Compliant => compliant(),
            PaperMode::Soft => {
                let mut c = compliant();
                c.translational_admittance.params.stiffness = [lit(5.0); 3];
                c
            }
            PaperMode::YawK50 => stiff().with_yaw_admittance(lit(50.0)),
            PaperMode::YawK25 => stiff().with_yaw_admittance(lit(25.0)),
            PaperMode::CompliantYaw => compliant().with_yaw_admittance(lit(50.0)),
            PaperMode::YawShaping => stiff().with_yaw_shaping(lit(1.5)),
        }
    }

    /// The mode's controller.
    pub fn controller<T: Real>(self) -> Result<PaperController<T>, PaperConfigError<T>> {
        PaperController::new(self.config())
    }
}

/// The names, in the order the firmware runs them: the registry's order,
/// without `qp-clarabel` and `qp-osqp`.
pub const NAMES: [&str; 11] = [
    PaperMode::ALL[0].name(),
    PaperMode::ALL[1].name(),
    PaperMode::ALL[2].name(),
    PaperMode::ALL[3].name(),
    PaperMode::ALL[4].name(),
    PaperMode::ALL[5].name(),
    PaperMode::ALL[6].name(),
    QP_DENSE,
    PX4,
    LEE_SE3,
    FORCE_PI,
];

/// The position of `name` in [`NAMES`].
pub fn index_of(name: &str) -> Option<usize> {
    NAMES.iter().position(|n| *n == name)
}

/// The vehicle every controller here is designed for: the paper's.
fn vehicle<T: Real>() -> VehicleDescription<T> {
    Vehicle::Paper.description()
}

/// `paper-compliant` ([`PaperMode::Compliant`]).
pub fn paper<T: Real>() -> Result<PaperController<T>, PaperConfigError<T>> {
    PaperMode::Compliant.controller()
}

/// PX4's cascade: `Px4CascadeConfig::for_vehicle` with
/// `Px4CascadeDesign::paper()`.
pub fn px4_config<T: Real>() -> Px4CascadeConfig<T> {
    Px4CascadeConfig::for_vehicle(&vehicle(), &Px4CascadeDesign::paper())
}

/// [`px4_config`]'s controller.
pub fn px4<T: Real>() -> Result<Px4Cascade<T>, ConfigError<T>> {
    Px4Cascade::new(px4_config())
}

/// Lee's SE(3) tracking: `LeeSe3Config::for_vehicle` with
/// `LeeSe3Design::paper()`.
pub fn lee_se3_config<T: Real>() -> LeeSe3Config<T> {
    LeeSe3Config::for_vehicle(&vehicle(), &LeeSe3Design::paper())
}

/// [`lee_se3_config`]'s controller.
pub fn lee_se3<T: Real>() -> Result<LeeSe3<T>, ConfigError<T>> {
    LeeSe3::new(lee_se3_config())
}

/// The explicit force PI: `ForcePiConfig::for_vehicle` with
/// `ForcePiDesign::paper()`.
pub fn force_pi_config<T: Real>() -> ForcePiConfig<T> {
    ForcePiConfig::for_vehicle(&vehicle(), &ForcePiDesign::paper())
}

/// [`force_pi_config`]'s controller.
pub fn force_pi<T: Real>() -> Result<ForcePi<T>, ConfigError<T>> {
    ForcePi::new(force_pi_config())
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
    /// A paper mode's ([`PaperMode::controller`]), with its name.
    Paper(&'static str, PaperConfigError<T>),
    /// A baseline's ([`px4`], [`lee_se3`], [`force_pi`]), with its name.
    Baseline(&'static str, ConfigError<T>),
    /// [`qp_dense`]'s.
    QpDense(EmbeddedConfigError<T>),
}

impl<T: fmt::Display + fmt::Debug> fmt::Display for BuildError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BuildError::Paper(name, e) => write!(f, "{name}: {e}"),
            BuildError::Baseline(name, e) => write!(f, "{name}: {e}"),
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
    for mode in PaperMode::ALL {
        let name = mode.name();
        let mut paper = mode
            .controller::<T>()
            .map_err(|e| BuildError::Paper(name, e))?;
        replay(&mut paper, &convert, |i, r| sink(name, i, r));
    }
    let mut qp = qp_dense::<T>().map_err(BuildError::QpDense)?;
    replay(&mut qp, &convert, |i, r| sink(QP_DENSE, i, r));
    let mut px4 = px4::<T>().map_err(|e| BuildError::Baseline(PX4, e))?;
    replay(&mut px4, &convert, |i, r| sink(PX4, i, r));
    let mut lee = lee_se3::<T>().map_err(|e| BuildError::Baseline(LEE_SE3, e))?;
    replay(&mut lee, &convert, |i, r| sink(LEE_SE3, i, r));
    let mut force = force_pi::<T>().map_err(|e| BuildError::Baseline(FORCE_PI, e))?;
    replay(&mut force, &convert, |i, r| sink(FORCE_PI, i, r));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_paper_modes_then_the_others_each_once() {
        for (i, m) in PaperMode::ALL.into_iter().enumerate() {
            assert_eq!(NAMES[i], m.name());
            assert_eq!(PaperMode::from_name(m.name()), Some(m));
        }
        for (i, n) in NAMES.iter().enumerate() {
            assert_eq!(index_of(n), Some(i));
        }
        assert_eq!(index_of("qp-clarabel"), None);
        assert_eq!(PaperMode::from_name(QP_DENSE), None);
    }
}
