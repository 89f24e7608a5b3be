#![doc = include_str!("../README.md")]
//!
//! ## In detail
//!
//! The constrained shared-compliance controller: the paper's cascaded PD and
//! admittance (section IV, eqs. 9-12) with a small convex program between
//! its plan and its output stage, solved every step, that keeps the arm
//! inside its workspace box (paper section III-B: `|θ_e|, |ψ_e| <= π/4`,
//! `0.13 <= z_e <= 0.22` m) and its servo range, its pose rate under
//! `q̇_max`, its servos under their torque caps (0.06 / 0.28 N·m) for the
//! sensed contact load, and the thrust vector inside the base's magnitude and
//! tilt limits. When no constraint binds it returns the paper's command.
//!
//! | module | holds |
//! | --- | --- |
//! | [`program`] | the program: variables, objective, constraints, cones (formulas there) |
//! | [`linearise`] | the arm's maps linearised at the previous pose, and the error bounds |
//! | [`backend`] | the [`Backend`] trait the three back ends implement, how a solve ended, why a set-up failed |
//! | [`solver`] | Clarabel (exact cones) and OSQP (polyhedral cones, warm-started) |
//! | [`config`] | the validated configuration (weights, every limit, solver settings) |
//! | [`controller`] | [`QpController`]: plan → program → verify → finish, with the fallback; [`AnyBackend`], the back end the config names |
//! | [`dense`] | the `no_std` dense solver of the two parts (exact thrust projection, Goldfarb-Idnani), f32 and f64 |
//! | [`embedded`] | [`embedded::EmbeddedQp`]: `qp-dense`'s step in any float type, `no_std` (what the firmware runs in f32) |
//! | `dense_backend` | [`solver::DenseBackend`]: the program mapped onto [`dense`] |
//!
//! Registered in `apm` as `qp-clarabel`, `qp-osqp` and `qp-dense`.
//!
//! # Features
//!
//! `std` (default) holds everything above. Without it
//! (`--no-default-features`) the crate is `#![no_std]`, has no Clarabel or
//! OSQP, and holds [`dense`] alone (`scripts/check-no-std` builds it for
//! `thumbv7em-none-eabihf`).
#![cfg_attr(not(feature = "std"), no_std)]

#[cfg(feature = "std")]
pub mod backend;
#[cfg(feature = "std")]
pub mod config;
#[cfg(feature = "std")]
pub mod controller;
pub mod dense;
#[cfg(feature = "std")]
mod dense_backend;
pub mod embedded;
#[cfg(feature = "std")]
pub mod linearise;
#[cfg(feature = "std")]
pub mod program;
#[cfg(feature = "std")]
pub mod solver;

#[cfg(feature = "std")]
pub use backend::{Backend, SolveFailure};
#[cfg(feature = "std")]
pub use config::{ProgramConfig, QpConfig, QpConfigError, SolverConfig};
#[cfg(feature = "std")]
pub use controller::{AnyBackend, QpController, QpStats, StepTrace};
#[cfg(feature = "std")]
pub use program::{ArmGroups, Blocks, ConeModel, Part, Program, ProgramSpec, StepData};
#[cfg(feature = "std")]
pub use solver::{ClarabelSettings, DenseBackend, DenseSettings, OsqpSettings};

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn controller_is_send() {
        assert_send::<QpController>();
    }
}
