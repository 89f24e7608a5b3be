//! The controllers the firmware example replays, as the `apm` registry
//! names and configures them: the paper's law with translational
//! admittance (`paper-compliant`: `PaperConfig::compliant`, fig. 6's
//! `K_v = 25`, compliant arm) and PX4's cascade (`px4-cascade`, its
//! defaults).

use apm_baselines::{ConfigError, Px4Cascade, Px4CascadeConfig};
use apm_core::paper::{PaperConfig, PaperConfigError, PaperController};
use apm_core::Real;

/// Registry name of [`paper`].
pub const PAPER: &str = "paper-compliant";
/// Registry name of [`px4`].
pub const PX4: &str = "px4-cascade";
/// The names, in the order the firmware runs them.
pub const NAMES: [&str; 2] = [PAPER, PX4];

/// The paper's controller, `PaperConfig::compliant()`.
pub fn paper<T: Real>() -> Result<PaperController<T>, PaperConfigError<T>> {
    PaperController::new(PaperConfig::compliant())
}

/// PX4's cascade, `Px4CascadeConfig::default()`.
pub fn px4<T: Real>() -> Result<Px4Cascade<T>, ConfigError<T>> {
    Px4Cascade::new(Px4CascadeConfig::default())
}
