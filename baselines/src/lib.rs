#![doc = include_str!("../README.md")]
//!
//! ## In detail
//!
//! The controllers an aerial-robotics engineer would otherwise pick for the
//! aerial parallel manipulator, each behind [`apm_core::Controller`] so that
//! the benches, scenarios and property tests run them exactly as they run the
//! paper's controller (`apm_core::paper`):
//!
//! | module | controller | source |
//! | --- | --- | --- |
//! | [`px4_cascade`] | PX4's multicopter position controller: P position → PID velocity → thrust with tilt limit and vertical priority | PX4-Autopilot `mc_pos_control/PositionControl` |
//! | [`lee_se3`] | geometric tracking on SE(3): thrust along the current body z, attitude error on SO(3) | Lee, Leok, McClamroch, CDC 2010 |
//! | [`force_pi`] | explicit force control along a contact normal: PD outside contact, PI on the force error in contact | the classic explicit force loop (Siciliano and Villani, *Robot Force Control*, 1999, ch. 3) |
//!
//! The paper's own baseline, its controller with admittance off
//! (`PaperConfig::stiff`, the stiff base `b_s` of fig. 9), lives in core.
//!
//! Every baseline produces the same [`apm_core::Command`]: a thrust and an
//! attitude setpoint for the same PX4-style inner loop (through
//! [`apm_core::laws::decomposition`] where the law has a thrust vector), and
//! the same arm command ([`apm_core::laws::manipulator`]: IK servo angles and
//! torque caps). Their default vehicle (mass, gravity, outer-loop step,
//! thrust and tilt limits, arm) is the paper controller's
//! (`PaperConfig::stiff()`: 3.53 kg, 100 Hz), and their translational gains
//! match the bandwidth of its eq. 9 PD, so a comparison isolates the
//! structure of each law rather than its tuning.
//!
//! On another airframe, [`design`] derives each config from an
//! `apm_core::vehicle::VehicleDescription` and the law's design choices
//! (`Px4CascadeConfig::for_vehicle(&vehicle, &Px4CascadeDesign::paper())`,
//! and likewise for [`LeeSe3Config`] and [`ForcePiConfig`]): gains from
//! natural frequencies and damping ratios, thrust and forces as fractions
//! of the vehicle's. On the paper's vehicle the derivation gives the
//! defaults above bit for bit.
//!
//! Like core, the crate is `no_std` without its default `std` feature, generic
//! over `T: RealField + Copy`, and no `step` allocates or panics: bad input is
//! a typed [`apm_core::StepError`] and leaves the controller untouched (each
//! step works on a copy of the state and commits it last).
#![cfg_attr(not(feature = "std"), no_std)]

pub mod common;
pub mod design;
pub mod force_pi;
pub mod lee_se3;
pub mod px4_cascade;

#[cfg(test)]
mod test_plant;

pub use common::ConfigError;
pub use design::{ForcePiDesign, LeeSe3Design, Px4CascadeDesign};
pub use force_pi::{ForcePi, ForcePiConfig};
pub use lee_se3::{LeeSe3, LeeSe3Config};
pub use px4_cascade::{Px4Cascade, Px4CascadeConfig};
