//! # apm-benches
//!
//! The closed-loop scenarios of the paper's experiments, their metrics and
//! report, the `apm` command-line tool (`src/bin/apm.rs`, one clap
//! subcommand per library function) and the criterion benches.
//!
//! - [`registry`]: every controller, in one list (`apm list`).
//! - [`compliance`], [`cli_compliance`]: the stability certificate and the
//!   compliance allocation (`apm certify`, `apm allocate`).
//! - [`cli_control`]: `apm config`, `apm step`, `apm bench-step`.
//! - [`cli_fly`], [`vehicle`]: `apm fly` (a controller against an autopilot
//!   over MAVLink) and `apm vehicle` (the plant served as a MAVLink vehicle).
//! - [`cli_kinematics`]: `apm ik`, `apm fk`, `apm workspace`, `apm list`.
//! - [`cli_scenario`]: `apm scenario`, `apm reproduce`, `apm faults`.
//! - [`faults`]: every fault × controller of issue #11, the fault table.
//! - [`scenarios`], [`sim`], [`report`]: the experiments, the closed loop
//!   around `apm_plant`, and `report.md`.
//! - [`soak`]: `apm soak`, hours of alternating contact and free flight,
//!   checked as they run.
//! - [`seeded`]: the seeded generator of every bench's and test's varied inputs.
//! - [`plot`]: line charts and heat maps on plotters with an embedded font.

pub mod cli_compliance;
pub mod cli_control;
pub mod cli_fly;
pub mod cli_kinematics;
pub mod cli_scenario;
pub mod compliance;
pub mod envelope;
pub mod faults;
pub mod fidelity;
pub mod lateness;
pub mod plot;
pub mod registry;
pub mod report;
pub mod scenarios;
pub mod seeded;
pub mod servo_port;
pub mod sim;
pub mod soak;
pub mod stats;
pub mod vehicle;
