#![doc = include_str!("../README.md")]
//!
//! ## In detail
//!
//! The way off the bench: what connects an [`apm_core::Controller`]'s
//! [`apm_core::Command`] to an autopilot and to the arm's servos. `apm-core`
//! keeps no I/O; everything here is `std`.
//!
//! | module | talks to |
//! | --- | --- |
//! | [`arm`] | the seam between a controller's arm command and a servo bus |
//! | [`dynamixel`] | the arm's XH430 servos over Protocol 2.0, and an emulated bus |
//! | [`frames`] | the library's ENU/FLU frames to MAVLink's NED/FRD, once |
//! | [`mavlink`] | a PX4 autopilot over MAVLink: telemetry in, attitude setpoints out |

pub mod arm;
pub mod dynamixel;
pub mod frames;
pub mod mavlink;
