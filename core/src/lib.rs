#![doc = include_str!("../README.md")]
//!
//! ## In detail
//!
//! Control laws, kinematics and estimation of the aerial parallel
//! manipulator with *shared compliance* (Stephens, Orr, Kocer, Nguyen, Kovac,
//! "An Aerial Parallel Manipulator with Shared Compliance"): an underactuated
//! quadrotor whose translational and attitude layers run admittance control
//! (paper eqs. 9-12), carrying a 2PRU+1PRS parallel arm whose servos are
//! torque-limited.
//!
//! The crate is `no_std` when built without its default `std` feature (float
//! maths then come from `libm`), generic over the float type
//! `T: RealField + Copy` (f64 by default, f32 for microcontrollers), and none
//! of its step functions allocate.
//!
//! Conventions: SI units; world frame z-up, body frame z-up (paper eq. 5:
//! `m v̇ = -m g e3 + λ R e3 + f_e`); `R = R_z(ψ) R_y(θ) R_x(φ)`. Field names
//! carry their frame (`_world`, `_body`, `_manipulator`).
#![cfg_attr(not(feature = "std"), no_std)]

pub mod controller;
pub mod design;
pub mod envelope;
mod fast_math;
pub mod interface;
pub mod kinematics;
pub mod laws;
pub mod monitor;
pub mod paper;
pub mod rng;
pub mod rotation;
pub mod safety;
pub mod scalar;
pub mod vehicle;

pub use controller::Controller;
pub use interface::{Command, Measurements, Setpoint, Status, StepError};
pub use scalar::Real;
