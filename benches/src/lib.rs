//! placeholder
pub mod registry;
pub mod cli_control;
