//! Kinematics of the 2PRU+1PRS parallel arm with rotary servos (paper
//! section III-A-2, corrected in `shared/design/KINEMATICS.md`).

use crate::scalar::Real;

/// End-effector pose in the manipulator frame M: extension `z_e` (m) and the
/// two rotations θ_e, ψ_e (rad), `R_ME = R_y(θ_e) R_x(ψ_e)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArmPose<T: Real> {
    /// Extension along z_M, m.
    pub z_e: T,
    /// Rotation about y, rad.
    pub theta_e: T,
    /// Rotation about x, rad (the paper's printed φ_e inside b_1, b_3).
    pub psi_e: T,
}
