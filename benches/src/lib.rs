#![doc = include_str!("../README.md")]
//!
//! ## In detail
//!
//! The `apm` binary (`src/bin/apm.rs`) over [`apm_sim`], and the criterion
//! benches (`benches/`).
//!
//! - [`cli`]: one file per command group, each turning its arguments into
//!   `apm_sim`'s typed options (`apm config`, `step`, `bench-step`, `ik`,
//!   `fk`, `workspace`, `list`, `scenario`, `reproduce`, `faults`, `soak`,
//!   `certify`, `allocate`, `fly`).
//! - [`report`]: `report.md`, its CSV series and its plots (plotters with
//!   an embedded font).
//! - [`hil`]: `apm vehicle` and the serial ports of `apm fly`.
//! - [`progress`]: the progress bar of the long commands.
//! - [`parser_checks`]: what the parser fuzz targets (`fuzz/`) and their
//!   proptest twin check: MAVLink receive, Dynamixel status packets, the
//!   vehicle TOML loader, the `.tlog` reader.

pub mod cli;
pub mod hil;
pub mod parser_checks;
pub mod progress;
pub mod report;

/// The Rust examples of the README and of the book (`docs/src/`),
/// compiled and run as doctests by `cargo test`.
#[cfg(doctest)]
mod book {
    #[doc = include_str!("../../README.md")]
    struct Readme;
    #[doc = include_str!("../../docs/src/SUMMARY.md")]
    struct Summary;
    #[doc = include_str!("../../docs/src/cli.md")]
    struct Cli;
    #[doc = include_str!("../../docs/src/compliance.md")]
    struct Compliance;
    #[doc = include_str!("../../docs/src/controllers.md")]
    struct Controllers;
    #[doc = include_str!("../../docs/src/faults.md")]
    struct Faults;
    #[doc = include_str!("../../docs/src/fidelity.md")]
    struct Fidelity;
    #[doc = include_str!("../../docs/src/flying.md")]
    struct Flying;
    #[doc = include_str!("../../docs/src/frames-and-units.md")]
    struct FramesAndUnits;
    #[doc = include_str!("../../docs/src/introduction.md")]
    struct Introduction;
    #[doc = include_str!("../../docs/src/paper-mapping.md")]
    struct PaperMapping;
    #[doc = include_str!("../../docs/src/performance.md")]
    struct Performance;
    #[doc = include_str!("../../docs/src/porting.md")]
    struct Porting;
    #[doc = include_str!("../../docs/src/python.md")]
    struct Python;
    #[doc = include_str!("../../docs/src/qp-variants.md")]
    struct QpVariants;
    #[doc = include_str!("../../docs/src/reliability.md")]
    struct Reliability;
    #[doc = include_str!("../../docs/src/safety.md")]
    struct Safety;
}
