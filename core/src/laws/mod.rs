//! The control laws of the paper's section IV, one module each.
//!
//! | module | law | paper |
//! | --- | --- | --- |
//! | [`position_pd`] | translational PD with feed-forward | eq. 9 |
//! | [`decomposition`] | thrust vector to (λ, φ_d, θ_d, ψ_d) | IV-A, after eq. 9 |
//! | [`admittance`] | translational and attitude admittance | eq. 10 |
//! | [`shaping`] | state shaping of the reference yaw | eqs. 11, 12 |
//! | [`second_order`] | the exact-ZOH virtual mass-spring-damper under eqs. 10-12 | |
//! | [`force_estimator`] | accelerometer force estimate, contact torque | IV-A-2, eq. 8 |
//! | [`manipulator`] | IK servo angles and torque caps | IV-B |

pub mod admittance;
pub mod decomposition;
pub mod force_estimator;
pub mod manipulator;
pub mod position_pd;
pub mod second_order;
pub mod shaping;
