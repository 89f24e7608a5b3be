//! # apm-sim
//!
//! The experiment library: everything `apm` runs, as typed functions, with
//! no command line and no plotting (the `apm` binary in `apm-benches`
//! parses arguments and draws; the Python package calls this crate
//! directly).
//!
//! - [`registry`]: every controller by name, built from its configuration.
//! - [`config_text`]: configuration TOML as users write it, each refusal
//!   naming the file, the table and the key (and the nearest known key).
//! - [`protocol`]: the `apm step` protocol, one JSON frame in and one JSON
//!   reply out per control step.
//! - [`scenarios`], [`run`]: the paper's experiments in closed loop around
//!   [`apm_plant`], and their metrics.
//! - [`envelope`]: every controller on every move of the flight envelope.
//! - [`faults`]: every fault × controller, the fault table.
//! - [`fidelity`]: the lab plant's magnitudes swept against the paper.
//! - [`soak`]: hours of alternating contact and free flight, checked.
//! - [`compliance`]: the stability certificate and the compliance
//!   allocation.
//! - [`experiment`]: one named scenario for one named controller from a
//!   typed request (`apm scenario`, `apm.scenario`), and `apm list`'s
//!   sections.
//! - [`sweep`]: one scenario over controllers × a grid of configuration
//!   values × seeds, planned and checked before it runs (`apm sweep`,
//!   `apm.sweep`).
//! - [`kinematics`]: the arm's inverse and forward kinematics queries
//!   (`apm ik`, `apm fk`, `apm.ik`, `apm.fk`) and their JSON.
//! - [`format`](mod@format), [`stats`], [`lateness`], [`seeded`], [`pool`]: number
//!   formatting, means with confidence intervals, loop lateness, seeded
//!   inputs and the one thread pool.

#[cfg(feature = "compliance")]
pub mod compliance;
pub mod config_text;
pub mod derivation;
pub mod envelope;
pub mod experiment;
pub mod faults;
pub mod fidelity;
pub mod format;
pub mod kinematics;
pub mod lateness;
pub mod names;
pub mod pool;
pub mod protocol;
pub mod registry;
pub mod run;
pub mod scenarios;
pub mod seeded;
pub mod soak;
pub mod stats;
pub mod sweep;
pub mod vehicle;
