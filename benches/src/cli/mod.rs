//! The `apm` commands, one file per command group; each parses its
//! arguments (clap) into [`apm_sim`]'s typed options and prints.

pub mod bench_table;
pub mod compliance;
pub mod control;
pub mod fly;
pub mod kinematics;
pub mod scenario;
pub mod sitl;
pub mod soak;
pub mod sweep;
