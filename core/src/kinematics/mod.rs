//! Kinematics of the 2PRU+1PRS parallel arm with rotary servos (paper
//! section III-A-2, corrected in `shared/design/KINEMATICS.md`).
//!
//! | paper | here |
//! | --- | --- |
//! | eq. 1, 2 (end-effector in the world) | [`end_effector_in_world`] |
//! | eq. 3 (parasitic x_e) | [`Geometry::parasitic_x`], [`IkSolution::x_e`] |
//! | IK coefficients a_i, b_i, c_i and Θ_i | [`Geometry::inverse`] (module [`inverse`]) |
//! | FK (not in the paper) | [`Geometry::forward`] (module [`forward`]) |
//! | Jacobian, static torques (not in the paper) | [`Geometry::jacobian`], [`Geometry::servo_torques`] |
//! | section III-B, fig. 4 (workspace) | [`workspace::sweep`], [`workspace::analyse`] |
//!
//! Frames (KINEMATICS.md): z_M is the extension axis; the platform centre E
//! is at `(x_e, 0, z_e)` in M with `R_ME = R_y(θ_e) R_x(ψ_e)`; leg i's servo
//! C_i sits at radius b on the +x, +y, -x axis, its platform joint A_i at
//! radius r on the same axis of E, and `B_i = C_i + l (cos Θ_i ê_i + sin Θ_i ẑ)`.
//!
//! Nothing here allocates or panics; every failure is a typed error carrying
//! the offending value.

pub mod forward;
pub mod geometry;
pub mod inverse;
pub mod jacobian;
pub mod workspace;

pub use forward::{FkError, FkSolution, FK_MAX_ITERATIONS};
pub use geometry::{Geometry, GeometryConfig, GeometryError, Leg, Preset, DEFAULT_MAX_CONDITION};
pub use inverse::{IkError, IkSolution};
pub use jacobian::{ArmJacobian, TorqueDerivative};
pub use workspace::{WorkspaceBox, WorkspaceSummary};

use crate::scalar::{lit, Real};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// End-effector pose in the manipulator frame M: extension `z_e` (m) and the
/// two rotations θ_e, ψ_e (rad), `R_ME = R_y(θ_e) R_x(ψ_e)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmPose<T: Real> {
    /// Extension along z_M, m.
    pub z_e: T,
    /// Rotation about y, rad.
    pub theta_e: T,
    /// Rotation about x, rad (the paper's printed φ_e inside b_1, b_3).
    pub psi_e: T,
}

impl<T: Real> ArmPose<T> {
    /// A pose from its coordinates.
    #[inline]
    pub fn new(z_e: T, theta_e: T, psi_e: T) -> Self {
        Self {
            z_e,
            theta_e,
            psi_e,
        }
    }

    /// The centre of the paper's box (section III-B): z_e = 0.175 m, no tilt.
    #[inline]
    pub fn workspace_centre() -> Self {
        Self {
            z_e: lit(0.175),
            theta_e: T::zero(),
            psi_e: T::zero(),
        }
    }

    /// `(z_e, θ_e, ψ_e)` as a vector.
    #[inline]
    pub fn to_vector(&self) -> Vector3<T> {
        Vector3::new(self.z_e, self.theta_e, self.psi_e)
    }

    /// The pose with coordinates `v = (z_e, θ_e, ψ_e)`.
    #[inline]
    pub fn from_vector(v: &Vector3<T>) -> Self {
        Self {
            z_e: v[0],
            theta_e: v[1],
            psi_e: v[2],
        }
    }
}

/// An error of the differential kinematics and torque maps.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KinematicsError<T> {
    /// The pose is unreachable or not finite.
    Ik(IkError<T>),
    /// The scaled condition number of `G_x` ([`ArmJacobian::condition`])
    /// exceeds the geometry's [`Geometry::max_condition`], or J or `G_x⁻¹`
    /// does not exist (a leg exactly stretched or folded, or `det G_x = 0`).
    NearSingular {
        /// The condition number (`+∞` if J or `G_x⁻¹` does not exist).
        condition: T,
    },
    /// A force input is NaN or infinite.
    NonFinite {
        /// Which input.
        field: &'static str,
        /// The offending value.
        value: T,
    },
}

impl<T> From<IkError<T>> for KinematicsError<T> {
    fn from(e: IkError<T>) -> Self {
        KinematicsError::Ik(e)
    }
}

impl<T: fmt::Display> fmt::Display for KinematicsError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KinematicsError::Ik(e) => write!(f, "unreachable pose: {e}"),
            KinematicsError::NearSingular { condition } => {
                write!(
                    f,
                    "pose is near a singularity (scaled condition number {condition})"
                )
            }
            KinematicsError::NonFinite { field, value } => {
                write!(f, "{field} is not finite ({value})")
            }
        }
    }
}

impl<T: fmt::Debug + fmt::Display> core::error::Error for KinematicsError<T> {}

/// The end effector in the world frame (paper eqs. 1 and 2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EndEffectorWorld<T: Real> {
    /// Platform centre E: `W p_E = W p_B + W R_B B p_M + W R_B B R_M M p_E`
    /// with `M p_E = (x_e, 0, z_e)` (eq. 1 as printed), m.
    pub centre_world: Vector3<T>,
    /// Tool tip: eq. 1 with `M p_E` replaced by
    /// [`Geometry::tip_position_manipulator`], m. This is the contact point.
    pub tip_world: Vector3<T>,
    /// `W R_E = W R_B B R_M M R_E` (eq. 2).
    pub rotation_world: Matrix3<T>,
}

/// Paper eqs. 1 and 2: the platform centre, the tool tip and the platform
/// orientation in the world, from the base pose `(W p_B, W R_B)`, the
/// mounting of `geometry` and the arm pose. Pure arithmetic: non-finite
/// input gives non-finite output, never a panic.
pub fn end_effector_in_world<T: Real>(
    base_position_world: &Vector3<T>,
    base_rotation_world: &Matrix3<T>,
    geometry: &Geometry<T>,
    pose: &ArmPose<T>,
) -> EndEffectorWorld<T> {
    let r_wm = base_rotation_world * geometry.mount_rotation_body();
    let origin_m = base_position_world + base_rotation_world * geometry.mount_position_body();
    EndEffectorWorld {
        centre_world: origin_m + r_wm * geometry.centre_position_manipulator(pose),
        tip_world: origin_m + r_wm * geometry.tip_position_manipulator(pose),
        rotation_world: r_wm * geometry.end_effector_rotation_manipulator(pose),
    }
}

#[cfg(test)]
mod tests;
