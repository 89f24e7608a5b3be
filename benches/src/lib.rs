//! # apm-benches
//!
//! The closed-loop scenarios of the paper's experiments, their metrics and
//! report, the `apm` command-line tool (`src/bin/apm.rs`, one clap
//! subcommand per library function) and the criterion benches.
//!
//! - [`cli_kinematics`]: `apm ik`, `apm fk`, `apm workspace`, `apm list`.
//! - [`plot`]: line charts and heat maps on plotters with an embedded font.
pub mod registry;
pub mod cli_control;
pub mod scenarios;
pub mod sim;
pub mod cli_kinematics;
pub mod plot;
pub mod report;
pub mod cli_scenario;
