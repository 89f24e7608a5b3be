//! # apm-benches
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

pub mod cli;
pub mod hil;
pub mod report;
