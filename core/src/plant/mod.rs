//! Plant model of the closed-loop simulation (paper sections III-C, IV, V):
//! the flying base as a rigid body (eqs. 5-7), its rotors and mixer, a
//! PX4-style inner attitude loop, the IMU and motion-capture sensors, the
//! arm's torque-limited servos, tool-tip contact with planes (eq. 8) and the
//! string-pull disturbances; [`closed_loop`] runs any
//! [`Controller`](crate::controller::Controller) against it.
//!
//! Every figure the paper does not give (inertia, rotor constants, gains,
//! noise, contact stiffness) is an assumption, documented on the
//! constructor that sets it (`assumed()`, `xh430()`, `paper()`).

pub mod attitude;
pub mod contact;
pub mod disturbance;
pub mod quadrotor;
pub mod rigid_body;
pub mod rng;
pub mod sensors;
pub mod servo;
pub mod system;

pub use system::{
    ArmStops, InnerCommand, Plant, PlantConfig, PlantDiagnostics, PlantError, MAX_PLANES,
};
pub mod closed_loop;

pub use closed_loop::{ClosedLoop, RunError, RunSummary, StepRecord};
