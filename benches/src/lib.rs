//! placeholder
pub mod registry;
pub mod cli_control;
pub mod scenarios;
pub mod sim;
