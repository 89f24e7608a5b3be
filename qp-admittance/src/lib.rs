//! # apm-qp-admittance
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
//! | [`solver`] | Clarabel (exact cones) and OSQP (polyhedral cones, warm-started) |
//! | [`config`] | the validated configuration (weights, every limit, solver settings) |
//! | [`controller`] | [`QpController`]: plan → program → verify → finish, with the fallback |
//!
//! Registered in `apm` as `qp-clarabel` and `qp-osqp`.

pub mod config;
pub mod controller;
pub mod linearise;
pub mod program;
pub mod solver;

pub use config::{ProgramConfig, QpConfig, QpConfigError, SolverConfig};
pub use controller::{QpController, QpStats, StepTrace};
pub use program::{ArmGroups, Blocks, ConeModel, Part, Program, ProgramSpec, StepData};
pub use solver::{ClarabelSettings, OsqpSettings, SolveFailure};

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn controller_is_send() {
        assert_send::<QpController>();
    }
}
