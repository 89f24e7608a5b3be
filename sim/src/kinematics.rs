//! The arm's kinematics queries of `apm ik` and `apm fk` (paper section
//! III-A-2/B, `shared/design/KINEMATICS.md`) as typed functions: a named
//! geometry preset, then [`ik`] for a pose or [`fk`] for three servo
//! angles, each giving a report whose [`IkReport::to_json`] /
//! [`FkReport::to_json`] is the object `apm ik --json` / `apm fk --json`
//! prints (and `apm.ik` / `apm.fk` return as a dict).

use apm_core::kinematics::{ArmPose, FkError, FkSolution, Geometry, IkError, IkSolution, Preset};
use serde_json::{json, Value};

/// Why a kinematics query has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsQueryError {
    /// No preset has this name.
    #[error("unknown preset '{name}' (known: {known})")]
    UnknownPreset {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// An input is NaN or infinite; `name` is its `apm` flag (`z-e`,
    /// `theta1`, ...).
    #[error("--{name} must be a finite number, got {value}")]
    NonFinite {
        /// The flag of the input.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The pose has no servo angles.
    #[error("unreachable pose: {0}")]
    Unreachable(IkError<f64>),
    /// Forward kinematics found no pose for the angles.
    #[error("{0}")]
    Forward(FkError<f64>),
}

/// The preset called `name` (`default`, `authors`; see `apm list`).
pub fn parse_preset(name: &str) -> Result<Preset, KinematicsQueryError> {
    Preset::from_name(name).ok_or_else(|| {
        let known: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
        KinematicsQueryError::UnknownPreset {
            name: name.to_string(),
            known: known.join(", "),
        }
    })
}

fn finite(name: &'static str, value: f64) -> Result<f64, KinematicsQueryError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(KinematicsQueryError::NonFinite { name, value })
    }
}

/// A geometry as the kinematics JSON objects carry it: `{r, b, l, L,
/// servo_range_rad, tool_length, mount_position_body, mount_rpy_body}`.
pub fn geometry_json(g: &Geometry<f64>) -> Value {
    let c = g.config();
    json!({
        "r": c.r, "b": c.b, "l": c.l, "L": c.big_l,
        "servo_range_rad": [c.servo_min_rad, c.servo_max_rad],
        "tool_length": c.tool_length,
        "mount_position_body": c.mount_position_body,
        "mount_rpy_body": c.mount_rpy_body,
    })
}

/// A pose solved for its servo angles ([`ik`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkReport {
    /// The geometry preset.
    pub preset: Preset,
    /// Its geometry.
    pub geometry: Geometry<f64>,
    /// The pose asked for.
    pub pose: ArmPose<f64>,
    /// Servo angles and parasitic x_e.
    pub solution: IkSolution<f64>,
    /// The scaled condition number of the Jacobian, where it exists.
    pub condition: Option<f64>,
}

impl IkReport {
    /// The object `apm ik --json` prints: `{preset, pose, servo_angles_rad,
    /// servo_angles_deg, x_e, condition, geometry: {r, b, l, L, ...}}`.
    pub fn to_json(&self) -> Value {
        let ik = &self.solution;
        json!({
            "preset": self.preset.name(),
            "pose": {"z_e": self.pose.z_e, "theta_e": self.pose.theta_e, "psi_e": self.pose.psi_e},
            "servo_angles_rad": ik.servo_angles_rad,
            "servo_angles_deg": ik.servo_angles_rad.map(f64::to_degrees),
            "x_e": ik.x_e,
            "condition": self.condition,
            "geometry": geometry_json(&self.geometry),
        })
    }
}

/// Inverse kinematics of `pose` (z_e m, θ_e and ψ_e rad) for `preset`:
/// the servo angles, x_e and the condition number (`apm ik`).
pub fn ik(pose: ArmPose<f64>, preset: Preset) -> Result<IkReport, KinematicsQueryError> {
    let g = Geometry::preset(preset);
    let pose = ArmPose::new(
        finite("z-e", pose.z_e)?,
        finite("theta-e", pose.theta_e)?,
        finite("psi-e", pose.psi_e)?,
    );
    let solution = g
        .inverse(&pose)
        .map_err(KinematicsQueryError::Unreachable)?;
    let condition = g.jacobian(&pose).ok().map(|j| j.condition);
    Ok(IkReport {
        preset,
        geometry: g,
        pose,
        solution,
        condition,
    })
}

/// Servo angles solved for their pose ([`fk`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FkReport {
    /// The geometry preset.
    pub preset: Preset,
    /// Its geometry.
    pub geometry: Geometry<f64>,
    /// Θ_1..3 asked for, rad.
    pub servo_angles_rad: [f64; 3],
    /// The pose, x_e, Newton's iterations and residual.
    pub solution: FkSolution<f64>,
    /// Whether the pose's inverse kinematics keeps every servo in range.
    pub in_servo_range: bool,
}

impl FkReport {
    /// The object `apm fk --json` prints: `{preset, servo_angles_rad, z_e,
    /// theta_e, psi_e, x_e, iterations, residual_m, in_servo_range,
    /// geometry}`.
    pub fn to_json(&self) -> Value {
        let s = &self.solution;
        let p = s.pose;
        json!({
            "preset": self.preset.name(),
            "servo_angles_rad": self.servo_angles_rad,
            "z_e": p.z_e, "theta_e": p.theta_e, "psi_e": p.psi_e, "x_e": s.x_e,
            "iterations": s.iterations,
            "residual_m": s.residual_m,
            "in_servo_range": self.in_servo_range,
            "geometry": geometry_json(&self.geometry),
        })
    }
}

/// Forward kinematics of the servo angles Θ_1..3 (rad) for `preset`,
/// Newton from the workspace centre (`apm fk`).
pub fn fk(servo_angles_rad: [f64; 3], preset: Preset) -> Result<FkReport, KinematicsQueryError> {
    let g = Geometry::preset(preset);
    let [a, b, c] = servo_angles_rad;
    let angles = [
        finite("theta1", a)?,
        finite("theta2", b)?,
        finite("theta3", c)?,
    ];
    let solution = g
        .forward_detailed(&angles, &ArmPose::workspace_centre())
        .map_err(KinematicsQueryError::Forward)?;
    let in_servo_range = g.inverse(&solution.pose).is_ok();
    Ok(FkReport {
        preset,
        geometry: g,
        servo_angles_rad: angles,
        solution,
        in_servo_range,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ik_json_has_the_documented_fields() {
        let r = ik(ArmPose::new(0.175, 0.0, 0.0), Preset::Default).unwrap();
        let v = r.to_json();
        let angles = v["servo_angles_rad"].as_array().unwrap();
        assert_eq!(angles.len(), 3);
        assert!((angles[0].as_f64().unwrap() - 0.074_718_737_866_221_75).abs() < 1e-15);
        assert_eq!(v["x_e"].as_f64(), Some(0.0));
        assert_eq!(v["geometry"]["L"].as_f64(), Some(0.18));
        assert_eq!(v["preset"], "default");
    }

    #[test]
    fn bad_inputs_say_what_is_wrong() {
        let e = parse_preset("nope").unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown preset 'nope' (known: default, authors)"
        );
        let e = ik(ArmPose::new(f64::NAN, 0.0, 0.0), Preset::Default).unwrap_err();
        assert_eq!(e.to_string(), "--z-e must be a finite number, got NaN");
        let e = ik(ArmPose::new(0.5, 0.0, 0.0), Preset::Default).unwrap_err();
        assert!(matches!(e, KinematicsQueryError::Unreachable(_)), "{e}");
        assert!(e.to_string().starts_with("unreachable pose: leg 1"), "{e}");
        let e = fk([0.0, f64::INFINITY, 0.0], Preset::Default).unwrap_err();
        assert_eq!(e.to_string(), "--theta2 must be a finite number, got inf");
    }

    #[test]
    fn fk_inverts_ik() {
        let pose = ArmPose::new(0.19, 0.3, -0.4);
        let a = ik(pose, Preset::Authors).unwrap().solution.servo_angles_rad;
        let r = fk(a, Preset::Authors).unwrap();
        let p = r.solution.pose;
        assert!((p.z_e - 0.19).abs() < 1e-12);
        assert!((p.theta_e - 0.3).abs() < 1e-12);
        assert!((p.psi_e + 0.4).abs() < 1e-12);
        assert!(r.in_servo_range);
        assert_eq!(r.to_json()["preset"], "authors");
    }
}
