//! Manipulator command (paper section IV-B): the desired end-effector pose
//! `(z_e, θ_e, ψ_e)` through the inverse kinematics to servo angles, with a
//! torque cap per servo that makes the arm a spring of adjustable stiffness.
//!
//! The paper's two modes (section V-B): compliant 0.06 N·m and stiff
//! 0.28 N·m; any other cap is allowed. An unreachable desired pose holds the
//! last reachable servo angles (status `ArmHeld`) rather than failing the
//! whole step: the base must keep flying.
//!
//! The servo adapter maps a cap to a Dynamixel XH430 current limit with the
//! authors' fit `I [A] = 0.66733 |τ| + 0.05492` and 2.69 mA per register unit
//! ([`goal_current_units`]).

use crate::kinematics::{ArmPose, Geometry, GeometryConfig, GeometryError};
use crate::scalar::Real;
use core::fmt;
use nalgebra::Vector3;

/// The paper's compliant torque cap, N·m.
pub const COMPLIANT_TORQUE_CAP_NM: f64 = 0.06;
/// The paper's stiff torque cap, N·m.
pub const STIFF_TORQUE_CAP_NM: f64 = 0.28;
/// XH430 stall torque at 12 V (datasheet), the largest cap accepted, N·m.
pub const MAX_TORQUE_CAP_NM: f64 = 4.1;

/// Arm geometry, torque caps and the pose held when the task names none.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulatorConfig<T: Real> {
    /// Geometry and mounting.
    pub geometry: GeometryConfig<T>,
    /// Torque cap per servo, N·m, in (0, 4.1].
    pub torque_cap_nm: [T; 3],
    /// The pose commanded when the setpoint carries none.
    pub default_pose: ArmPose<T>,
}

/// Why a manipulator configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ManipulatorError<T> {
    /// Invalid geometry.
    Geometry(GeometryError<T>),
    /// A torque cap outside (0, 4.1] N·m: servo index and value.
    TorqueCap(usize, T),
    /// The default pose is unreachable.
    DefaultPoseUnreachable,
}

impl<T: fmt::Display + fmt::Debug> fmt::Display for ManipulatorError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ManipulatorError::Geometry(e) => write!(f, "{e}"),
            ManipulatorError::TorqueCap(i, v) => {
                write!(
                    f,
                    "torque cap of servo {} is {v} N·m, not in (0, {MAX_TORQUE_CAP_NM}]",
                    i + 1
                )
            }
            ManipulatorError::DefaultPoseUnreachable => {
                write!(f, "the default arm pose is unreachable")
            }
        }
    }
}

/// IK-based arm command with held angles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ManipulatorCommand<T: Real> {
    geometry: Geometry<T>,
    caps: [T; 3],
    default_pose: ArmPose<T>,
    default_angles: [T; 3],
    default_tip: Vector3<T>,
    last_pose: ArmPose<T>,
    last_angles: [T; 3],
    last_tip: Vector3<T>,
}

/// One arm command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmOutput<T: Real> {
    /// The pose the angles realise.
    pub pose: ArmPose<T>,
    /// Servo angle setpoints, rad.
    pub servo_angles_rad: [T; 3],
    /// Whether the desired pose was unreachable and the last angles held.
    pub held: bool,
    /// The tool tip in the manipulator frame at `pose`, m (from the IK).
    pub tip_manipulator: Vector3<T>,
}

impl<T: Real> ManipulatorCommand<T> {
    /// Validated; starts at the default pose.
    pub fn new(config: &ManipulatorConfig<T>) -> Result<Self, ManipulatorError<T>> {
        let geometry = Geometry::new(config.geometry).map_err(ManipulatorError::Geometry)?;
        for (i, &c) in config.torque_cap_nm.iter().enumerate() {
            if !(c > T::zero() && c <= crate::scalar::lit(MAX_TORQUE_CAP_NM)) {
                return Err(ManipulatorError::TorqueCap(i, c));
            }
        }
        let sol = geometry
            .inverse(&config.default_pose)
            .map_err(|_| ManipulatorError::DefaultPoseUnreachable)?;
        Ok(Self {
            geometry,
            caps: config.torque_cap_nm,
            default_pose: config.default_pose,
            default_angles: sol.servo_angles_rad,
            default_tip: sol.tip_manipulator,
            last_pose: config.default_pose,
            last_angles: sol.servo_angles_rad,
            last_tip: sol.tip_manipulator,
        })
    }

    /// The geometry.
    pub fn geometry(&self) -> &Geometry<T> {
        &self.geometry
    }

    /// The torque caps, N·m.
    pub fn torque_caps_nm(&self) -> [T; 3] {
        self.caps
    }

    /// The last commanded pose.
    pub fn last_pose(&self) -> ArmPose<T> {
        self.last_pose
    }

    /// The angles for `desired` (or the default pose), without committing.
    /// A pose equal to the last commanded one reuses its angles (they are its
    /// IK: a held output keeps the last *reachable* pose), so a steady arm
    /// costs no IK.
    #[inline(always)]
    pub fn command(&self, desired: Option<&ArmPose<T>>) -> ArmOutput<T> {
        let pose = desired.copied().unwrap_or(self.default_pose);
        if pose == self.last_pose {
            return ArmOutput {
                pose,
                servo_angles_rad: self.last_angles,
                held: false,
                tip_manipulator: self.last_tip,
            };
        }
        match self.geometry.inverse_inline(&pose) {
            Ok(sol) => ArmOutput {
                pose,
                servo_angles_rad: sol.servo_angles_rad,
                held: false,
                tip_manipulator: sol.tip_manipulator,
            },
            Err(_) => ArmOutput {
                pose: self.last_pose,
                servo_angles_rad: self.last_angles,
                held: true,
                tip_manipulator: self.last_tip,
            },
        }
    }

    /// Records the output that was sent.
    pub fn commit(&mut self, out: &ArmOutput<T>) {
        self.last_pose = out.pose;
        self.last_angles = out.servo_angles_rad;
        self.last_tip = out.tip_manipulator;
    }

    /// Back to the default pose.
    pub fn reset(&mut self) {
        self.last_pose = self.default_pose;
        self.last_angles = self.default_angles;
        self.last_tip = self.default_tip;
    }
}

/// Dynamixel XH430 Goal Current register value (address 102, Protocol 2.0,
/// 2.69 mA per unit) for a torque cap, through the authors' fit
/// `I [A] = 0.66733 |τ| + 0.05492` (KINEMATICS.md, "Servo current limits").
pub fn goal_current_units(torque_cap_nm: f64) -> u16 {
    let amps = 0.66733 * torque_cap_nm.abs() + 0.05492;
    let units = libm::round(amps / 2.69e-3);
    if units.is_finite() {
        units.clamp(0.0, 1193.0) as u16
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unchanged_pose_reuses_exactly_its_ik() {
        let config = ManipulatorConfig {
            geometry: GeometryConfig::preset(crate::kinematics::Preset::Default),
            torque_cap_nm: [COMPLIANT_TORQUE_CAP_NM; 3],
            default_pose: ArmPose::workspace_centre(),
        };
        let mut arm = ManipulatorCommand::<f64>::new(&config).unwrap();
        let pose = ArmPose {
            z_e: 0.16,
            theta_e: 0.3,
            psi_e: -0.2,
        };
        let first = arm.command(Some(&pose));
        arm.commit(&first);
        let again = arm.command(Some(&pose));
        assert_eq!(again, first);
        let ik = arm.geometry().inverse(&pose).unwrap().servo_angles_rad;
        assert_eq!(again.servo_angles_rad, ik);
        // An unreachable pose after it holds the last reachable one.
        let held = arm.command(Some(&ArmPose {
            z_e: 0.5,
            theta_e: 0.0,
            psi_e: 0.0,
        }));
        assert!(held.held);
        assert_eq!(held.pose, pose);
        assert_eq!(held.servo_angles_rad, ik);
    }

    #[test]
    fn paper_caps_map_to_the_documented_current_units() {
        // KINEMATICS.md: 0.06 N·m is about 35 units and 0.28 N·m about 89.
        assert_eq!(goal_current_units(COMPLIANT_TORQUE_CAP_NM), 35);
        assert_eq!(goal_current_units(STIFF_TORQUE_CAP_NM), 90);
    }
}
