//! # apm-replay
//!
//! What the firmware example (`firmware/`, Cortex-M4F under QEMU) and the
//! host share, so that the host can check the firmware's `f32` commands
//! against its own `f64` run:
//!
//! - [`frames`]: the fixed frame sequence (hover, step disturbance, push,
//!   setpoint change, arm sweep, extreme and invalid frames), generated
//!   bit-identically on both;
//! - [`controllers`]: the two controllers it replays, built the same way on
//!   both;
//! - [`record`]: the text line each step is printed as, and its parser;
//! - [`compare`]: the `f32` tolerance, stated and justified, and the check.
//!
//! `no_std`, no allocation.
#![no_std]

pub mod compare;
pub mod controllers;
pub mod frames;
pub mod record;
