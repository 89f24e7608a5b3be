#![doc = include_str!("../README.md")]
//!
//! ## In detail
//!
//! The plant model of the closed-loop simulation (paper sections III-C, IV, V):
//! the flying base as a rigid body (eqs. 5-7), its rotors and mixer, a
//! PX4-style inner attitude loop, the IMU and motion-capture sensors, the
//! arm's torque-limited servos, tool-tip contact with planes (eq. 8) and the
//! string-pull disturbances; [`closed_loop`] runs any
//! [`Controller`](apm_core::controller::Controller) against it.
//!
//! | paper | here |
//! | --- | --- |
//! | eqs. 5, 6 (rigid body), mass 3.53 kg | [`rigid_body`] (RK4, quaternion) |
//! | eq. 7 (allocation `F = B u`) | [`quadrotor`] |
//! | PX4 inner loop (section IV-A) | [`attitude`] |
//! | accelerometer, Vicon 100 Hz (sections II, IV-A-2) | [`sensors`] |
//! | Dynamixel XH430, current limit (section IV-B) | [`servo`] |
//! | single-point contact, eq. 8; magnet (sections III-C, V-C) | [`contact`], [`system`] |
//! | string pulls (section V-A) | [`disturbance`] |
//! | crashes: rotor discs, tilt, ground, box | [`crash`] |
//! | faults in the sensors, servos and contact | [`fault`] |
//! | the lab's imperfections, each with its source | [`realism`] |
//! | any described vehicle (`apm_core::vehicle`) | [`vehicle`] |
//!
//! Every figure the paper does not give is an assumption, documented on the
//! constructor that sets it; in short (SI units):
//!
//! | what | assumed |
//! | --- | --- |
//! | inertia | diag(0.030, 0.060, 0.085) kg·m² ([`rigid_body::ASSUMED_INERTIA_DIAG`]) |
//! | rotors | arm 0.25 m, k_f 1.5e-5 N/(rad/s)², k_m 2.4e-7 N·m/(rad/s)², lag 30 ms, 0.29-20 N each |
//! | inner loop | PX4 defaults in SI: att. P (6.5, 6.5, 2.8), rate P (20, 20, 8), I (20, 20, 4), I limit (60, 60, 2) rad/s², 1 kHz |
//! | accelerometer | 0.1 m/s² white per 1 kHz sample, bias (0.015, −0.010, 0.020) m/s² |
//! | motion capture | 100 Hz, 1 mm, 0.002 rad, velocity 5 mm/s, 10 ms latency |
//! | servos | J 0.01 kg·m², P 15 N·m/rad, stall 4.1 N·m, no-load 4.82 rad/s, gear friction 0.02 N·m |
//! | arm stops | z_e 0.12-0.23 m, tilt ≤ π/4 + 0.05 rad (5000 N/m, 5 N·m/rad) |
//! | contact | k 1000 N/m, c 60 N·s/m, μ 0.3 (stick spring 1000 N/m); magnet and plate optional |
//! | crash | 12" rotor discs (0.1524 m) 0.04 m above the CoM, hull 0.15 m, tilt 90° |
//!
//! The runs are repeatable bit for bit: every noise source draws from its
//! own [`apm_core::rng::Rng`] stream of the configured seed.
//!
//! No flight stack links this crate: it depends on `apm-core` only, and
//! `apm-core` knows nothing of it. `no_std` without its default `std`
//! feature, like `apm-core`.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod attitude;
pub mod closed_loop;
pub mod contact;
pub mod crash;
pub mod disturbance;
pub mod fault;
pub mod quadrotor;
pub mod realism;
pub mod rigid_body;
pub mod sensors;
pub mod servo;
pub mod system;
pub mod vehicle;

pub use closed_loop::{ClosedLoop, RunError, RunSummary, StepOutcome, StepRecord};
pub use crash::{Crash, CrashCause, CrashCheck, CrashLimits};
pub use fault::{Fault, FaultError, FaultKind};
pub use realism::{LabEffects, LabParams, Realism};
pub use system::{
    ArmStops, InnerCommand, Plant, PlantConfig, PlantDiagnostics, PlantError, MAX_PLANES,
};
pub use vehicle::PlantVehicleError;
