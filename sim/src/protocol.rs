//! The `apm step` protocol: one JSON frame in (state estimate, specific
//! force, setpoint, time step) and one JSON reply out (the command, or
//! `{"status":"rejected","error":...}`) per control step. The CLI (`apm
//! step`), the Python package and the fuzz targets share these types.

use apm_core::interface::{BaseState, Command, Measurements, Setpoint};
use apm_core::kinematics::ArmPose;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Deserializer};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameState {
    p: [f64; 3],
    v: [f64; 3],
    q: [f64; 4],
    omega: [f64; 3],
}

/// `reference.yaw`: an angle, rad; absent, 0 (as before there was a
/// hold); `null`, hold the present yaw ([`frame_inputs`]).
#[derive(Clone, Copy, Debug, PartialEq)]
enum FrameYaw {
    Angle(f64),
    Hold,
}

impl Default for FrameYaw {
    fn default() -> Self {
        FrameYaw::Angle(0.0)
    }
}

impl<'de> Deserialize<'de> for FrameYaw {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.map_or(FrameYaw::Hold, FrameYaw::Angle))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameReference {
    p: [f64; 3],
    #[serde(default)]
    v: [f64; 3],
    #[serde(default)]
    a: [f64; 3],
    #[serde(default)]
    yaw: FrameYaw,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameArm {
    z_e: f64,
    theta_e: f64,
    psi_e: f64,
}

/// One `apm step` input line (docs/src/cli.md, "`apm step` frame format").
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Frame {
    dt: f64,
    state: FrameState,
    accel_body: [f64; 3],
    reference: FrameReference,
    #[serde(default)]
    ee_desired: Option<FrameArm>,
    #[serde(default)]
    servo_torques_nm: Option<[f64; 3]>,
}

impl Frame {
    fn split(&self) -> (Measurements<f64>, Setpoint<f64>) {
        let s = &self.state;
        let r = &self.reference;
        frame_inputs(
            &FrameArrays {
                p: s.p,
                v: s.v,
                q: s.q,
                omega: s.omega,
                accel_body: self.accel_body,
                ref_p: r.p,
                ref_v: r.v,
                ref_a: r.a,
                ref_yaw: match r.yaw {
                    FrameYaw::Angle(yaw) => yaw,
                    FrameYaw::Hold => f64::NAN,
                },
                ee_desired: self
                    .ee_desired
                    .as_ref()
                    .map(|e| [e.z_e, e.theta_e, e.psi_e]),
            },
            self.servo_torques_nm,
        )
    }
}

/// The numbers of one `apm step` frame, flat: what `apm.Controller.step_arrays`
/// takes (world frame for `p`, `v` and the reference, body frame for
/// `omega` and `accel_body`; SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameArrays {
    /// `state.p`: position, world, m.
    pub p: [f64; 3],
    /// `state.v`: velocity, world, m/s.
    pub v: [f64; 3],
    /// `state.q`: attitude quaternion body→world, `[w, x, y, z]`.
    pub q: [f64; 4],
    /// `state.omega`: angular velocity, body, rad/s.
    pub omega: [f64; 3],
    /// `accel_body`: specific force (accelerometer), body, m/s².
    pub accel_body: [f64; 3],
    /// `reference.p`: desired position, world, m.
    pub ref_p: [f64; 3],
    /// `reference.v`: desired velocity, world, m/s.
    pub ref_v: [f64; 3],
    /// `reference.a`: feed-forward acceleration, world, m/s².
    pub ref_a: [f64; 3],
    /// `reference.yaw`: desired yaw, rad; NaN (a `null` in the JSON
    /// frame) holds the present yaw ([`frame_inputs`]).
    pub ref_yaw: f64,
    /// `ee_desired`: desired arm pose `[z_e (m), θ_e (rad), ψ_e (rad)]`.
    pub ee_desired: Option<[f64; 3]>,
}

/// The controller's inputs for one frame: what `apm step` builds from a
/// JSON line and `apm.Controller.step_arrays` from its arrays.
///
/// A NaN `ref_yaw` (`"yaw": null` in a frame) means "hold the present
/// yaw", as a NaN yaw does in PX4's `trajectory_setpoint`: the setpoint's
/// yaw is the yaw ψ (Z-Y-X) of this frame's attitude `q`, normalised, so
/// that the controller corrects no heading error on this step. It is read
/// again on every such frame: the heading is the vehicle's, not latched
/// (a yaw admittance's reference still moves under its torque). A `q` the
/// controller refuses (zero, not unit) is refused as before, by it.
pub fn frame_inputs(
    f: &FrameArrays,
    servo_torques_nm: Option<[f64; 3]>,
) -> (Measurements<f64>, Setpoint<f64>) {
    let m = Measurements {
        state: BaseState {
            position_world: Vector3::from(f.p),
            velocity_world: Vector3::from(f.v),
            attitude: Quaternion::new(f.q[0], f.q[1], f.q[2], f.q[3]),
            angular_velocity_body: Vector3::from(f.omega),
        },
        specific_force_body: Vector3::from(f.accel_body),
        servo_torques_nm,
    };
    let sp = Setpoint {
        position_world: Vector3::from(f.ref_p),
        velocity_world: Vector3::from(f.ref_v),
        acceleration_world: Vector3::from(f.ref_a),
        yaw: if f.ref_yaw.is_nan() {
            present_yaw(&m.state.attitude)
        } else {
            f.ref_yaw
        },
        ee_desired: f.ee_desired.map(|[z_e, theta_e, psi_e]| ArmPose {
            z_e,
            theta_e,
            psi_e,
        }),
    };
    (m, sp)
}

/// ψ of `q`, normalised; 0 for a zero or non-finite `q` (which the
/// controller refuses by its own check, naming `state.q`).
fn present_yaw(q: &Quaternion<f64>) -> f64 {
    let norm = q.norm();
    if !(norm.is_finite() && norm > 0.0) {
        // Any finite yaw: the controller's own check of `q` then refuses
        // the frame, naming `state.q` (a NaN here would be named first,
        // as `reference.yaw`).
        return 0.0;
    }
    apm_core::rotation::yaw_of(&UnitQuaternion::new_unchecked(q / norm))
}

/// Why one `apm step` frame got no command: the `error` its `rejected`
/// line prints and the field it is about, where one is known.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct Rejected {
    /// The message, as the `rejected` line's `error`.
    pub message: String,
    /// The field: a dotted path into the frame (`dt`, `state.q`,
    /// `reference.v[1]`, `ee_desired.z_e`) for a bad frame, or the command
    /// field (`thrust_n`, ...) for a computed value that is not finite or
    /// not safe. `None` where nothing narrower than the line is to blame
    /// (not UTF-8, not JSON).
    pub field: Option<String>,
    /// For a line that is not a frame (bad JSON, cut short, a wrong type):
    /// the 1-based byte column serde_json stopped at, as in the message's
    /// `at line 1 column N` (`"column"` in the `rejected` line).
    pub column: Option<usize>,
}

impl Rejected {
    /// The `rejected` line: `{"status":"rejected","error":...}`, with
    /// `"field"` where one is known.
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::json!({"status": "rejected", "error": self.message});
        if let Some(field) = &self.field {
            v["field"] = serde_json::Value::String(field.clone());
        }
        if let Some(column) = self.column {
            v["column"] = column.into();
        }
        v
    }

    /// A rejection for a controller's [`apm_core::StepError`], its field
    /// named as in the frame ([`frame_field`]).
    pub fn from_step_error(e: &apm_core::StepError<f64>) -> Self {
        use apm_core::StepError as E;
        let field = match e {
            E::NonFinite { field, .. } | E::OutOfRange { field, .. } => frame_field(field),
            E::TimeStep { .. } => "dt",
            E::NonUnitQuaternion { .. } => "state.q",
            E::NonFiniteOutput { field } | E::UnsafeOutput { field, .. } => field,
            _ => "",
        };
        Self {
            message: e.to_string(),
            field: (!field.is_empty()).then(|| field.to_string()),
            column: None,
        }
    }
}

/// The frame key (`apm step`'s JSON) of a controller input named as in
/// [`apm_core::StepError`] (`setpoint.velocity_world` → `reference.v`);
/// a name it does not know is returned as it is.
pub fn frame_field(input: &str) -> &str {
    match input {
        "state.position_world" => "state.p",
        "state.velocity_world" => "state.v",
        "state.attitude" => "state.q",
        "state.angular_velocity_body" => "state.omega",
        "specific_force_body" => "accel_body",
        "setpoint.position_world" => "reference.p",
        "setpoint.velocity_world" => "reference.v",
        "setpoint.acceleration_world" => "reference.a",
        "setpoint.yaw" => "reference.yaw",
        "setpoint.ee_desired.z_e" => "ee_desired.z_e",
        "setpoint.ee_desired.theta_e" => "ee_desired.theta_e",
        "setpoint.ee_desired.psi_e" => "ee_desired.psi_e",
        other => other,
    }
}

/// Parses one `apm step` line (docs/src/cli.md, "`apm step` frame format") into the
/// controller's inputs and `dt` (s). A line that is not a frame is
/// [`Rejected`] with `bad frame: ...` and the path of the offending key.
pub fn parse_frame(line: &str) -> Result<(Measurements<f64>, Setpoint<f64>, f64), Rejected> {
    let bad = |message: String, field: Option<String>, column: usize| Rejected {
        message: format!("bad frame: {message}"),
        field,
        column: (column > 0).then_some(column),
    };
    let frame: Frame = match serde_json::from_str(line) {
        Ok(frame) => frame,
        // Parsed again with the path tracked (its keys cost allocations a
        // good line does not pay): the same error, and where it is.
        Err(plain) => {
            let mut de = serde_json::Deserializer::from_str(line);
            let field = match serde_path_to_error::deserialize::<_, Frame>(&mut de) {
                Err(e) => bad_frame_field(&e.path().to_string(), &plain.to_string()),
                Ok(_) => None,
            };
            return Err(bad(plain.to_string(), field, plain.column()));
        }
    };
    let (m, sp) = frame.split();
    Ok((m, sp, frame.dt))
}

/// The dotted path of a serde error: the path it stopped at, with the key a
/// `missing field` / `unknown field` message names appended; `None` when
/// the line is not JSON at all.
fn bad_frame_field(path: &str, message: &str) -> Option<String> {
    let named = ["missing field `", "unknown field `"]
        .iter()
        .find_map(|lead| message.strip_prefix(lead))
        .and_then(|rest| rest.split('`').next());
    let path = if path == "." { "" } else { path };
    let field = match named {
        Some(key) if path.is_empty() => key.to_string(),
        Some(key) if !path.ends_with(key) => format!("{path}.{key}"),
        _ => path.to_string(),
    };
    (!field.is_empty()).then_some(field)
}

/// One step of `controller` over `dt` seconds: the command, or why there is
/// none. A command with a non-finite field is refused here too (the
/// writer's own guarantee; see [`reply_json`]).
pub fn step_inputs(
    controller: &mut dyn apm_core::Controller<f64>,
    m: &Measurements<f64>,
    sp: &Setpoint<f64>,
    dt: f64,
) -> Result<Command<f64>, Rejected> {
    checked(controller.step(m, sp, dt))
}

fn checked(
    result: Result<Command<f64>, apm_core::StepError<f64>>,
) -> Result<Command<f64>, Rejected> {
    let cmd = result.map_err(|e| Rejected::from_step_error(&e))?;
    match apm_core::safety::first_non_finite_field(&cmd) {
        None => Ok(cmd),
        Some(field) => Err(Rejected {
            message: format!("computed {field} is not finite"),
            field: Some(field.to_string()),
            column: None,
        }),
    }
}

/// One `apm step` line to its reply (the command's JSON object, or the
/// `rejected` object): the whole of `apm step` but the I/O.
pub fn step_line(controller: &mut dyn apm_core::Controller<f64>, line: &str) -> serde_json::Value {
    match parse_frame(line).and_then(|(m, sp, dt)| step_inputs(controller, &m, &sp, dt)) {
        Ok(cmd) => command_json(&cmd),
        Err(r) => r.to_json(),
    }
}

/// The JSON line of one step's result: the command, or a `rejected` line.
/// A command with a non-finite field is never printed (serde_json would print
/// a NaN as `null`): it becomes a `rejected` line naming the field. Every
/// registered controller already refuses such a command itself
/// (`apm_core::safety`); this is the writer's own guarantee.
pub fn reply_json(result: Result<Command<f64>, apm_core::StepError<f64>>) -> serde_json::Value {
    match checked(result) {
        Ok(cmd) => command_json(&cmd),
        Err(r) => r.to_json(),
    }
}

/// The JSON object of one command (docs/src/cli.md); see [`reply_json`] for the
/// line `apm step` prints.
pub fn command_json(cmd: &Command<f64>) -> serde_json::Value {
    let v = |x: &Vector3<f64>| [x.x, x.y, x.z];
    let active: Vec<&str> = apm_core::interface::ActiveSet::NAMES
        .iter()
        .enumerate()
        .filter(|(i, _)| cmd.active.contains(1 << i))
        .map(|(_, n)| *n)
        .collect();
    let faults: Vec<&str> = apm_core::interface::Faults::NAMES
        .iter()
        .enumerate()
        .filter(|(i, _)| cmd.faults.contains(1 << i))
        .map(|(_, n)| *n)
        .collect();
    serde_json::json!({
        "status": cmd.status.as_str(),
        "thrust_n": cmd.thrust_n,
        "attitude_rpy": cmd.attitude_rpy,
        "thrust_vector": v(&cmd.thrust_vector_world),
        "reference_p": v(&cmd.reference_position_world),
        "reference_yaw": cmd.reference_yaw,
        "force_estimate": v(&cmd.force_estimate_world),
        "torque_estimate": v(&cmd.torque_estimate_world),
        "arm_pose": [cmd.arm_pose.z_e, cmd.arm_pose.theta_e, cmd.arm_pose.psi_e],
        "servo_angles_rad": cmd.servo_angles_rad,
        "torque_caps_nm": cmd.torque_caps_nm,
        "active": active,
        "faults": faults,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use apm_core::paper::{PaperConfig, PaperController};

    fn frame(q: [f64; 4], yaw: &str) -> String {
        format!(
            r#"{{"dt":0.01,"state":{{"p":[0,0,1],"v":[0.1,0,0],"q":[{},{},{},{}],"omega":[0,0,0]}},"accel_body":[0,0,9.81],"reference":{{"p":[0.2,0,1]{yaw}}}}}"#,
            q[0], q[1], q[2], q[3]
        )
    }

    fn replies(lines: &[String]) -> Vec<serde_json::Value> {
        let mut c = PaperController::new(PaperConfig::<f64>::stiff()).unwrap();
        lines.iter().map(|l| step_line(&mut c, l)).collect()
    }

    /// A yaw of 1.2 rad with some roll and pitch, `[w, x, y, z]`.
    fn tilted_heading() -> [f64; 4] {
        let q = UnitQuaternion::from_euler_angles(0.05, -0.03, 1.2);
        [q.w, q.i, q.j, q.k]
    }

    #[test]
    fn a_null_yaw_holds_the_present_yaw() {
        let q = tilted_heading();
        let psi = apm_core::rotation::yaw_of(&UnitQuaternion::from_quaternion(Quaternion::new(
            q[0], q[1], q[2], q[3],
        )));
        assert!((psi - 1.2).abs() < 1e-6, "{psi}");
        let held = replies(&[frame(q, r#","yaw":null"#), frame(q, r#","yaw":null"#)]);
        let explicit = replies(&[
            frame(q, &format!(r#","yaw":{psi:?}"#)),
            frame(q, &format!(r#","yaw":{psi:?}"#)),
        ]);
        assert_eq!(held, explicit);
        assert_eq!(held[0]["status"], "nominal", "{}", held[0]);
        assert_eq!(held[0]["reference_yaw"].as_f64(), Some(psi));
        // Not the absent yaw's 0, which turns the vehicle.
        let absent = replies(&[frame(q, "")]);
        assert_eq!(absent[0]["reference_yaw"].as_f64(), Some(0.0));
        assert_ne!(absent[0]["attitude_rpy"], held[0]["attitude_rpy"]);
    }

    #[test]
    fn a_nan_yaw_in_the_arrays_holds_the_present_yaw_too() {
        let q = tilted_heading();
        let arrays = |ref_yaw| FrameArrays {
            p: [0.0, 0.0, 1.0],
            v: [0.0; 3],
            q,
            omega: [0.0; 3],
            accel_body: [0.0, 0.0, 9.81],
            ref_p: [0.0, 0.0, 1.0],
            ref_v: [0.0; 3],
            ref_a: [0.0; 3],
            ref_yaw,
            ee_desired: None,
        };
        let (_, held) = frame_inputs(&arrays(f64::NAN), None);
        assert!((held.yaw - 1.2).abs() < 1e-6, "{}", held.yaw);
        let (_, given) = frame_inputs(&arrays(0.4), None);
        assert_eq!(given.yaw, 0.4);
    }

    #[test]
    fn a_null_yaw_with_a_bad_attitude_is_refused_for_the_attitude() {
        let r = replies(&[frame([0.0; 4], r#","yaw":null"#)]);
        assert_eq!(r[0]["status"], "rejected", "{}", r[0]);
        assert_eq!(r[0]["field"], "state.q", "{}", r[0]);
    }

    #[test]
    fn a_line_cut_short_is_refused_with_its_byte_column() {
        let line = frame(tilted_heading(), "");
        for cut in [1, 10, 25, line.len() - 1] {
            let r = replies(&[line[..cut].to_string()]);
            assert_eq!(r[0]["status"], "rejected");
            assert_eq!(r[0]["column"].as_u64(), Some(cut as u64), "{cut}: {}", r[0]);
            let message = r[0]["error"].as_str().unwrap();
            assert!(
                message.ends_with(&format!("line 1 column {cut}")),
                "{message}"
            );
        }
        // A wrong byte in the middle: its own column.
        let bad = line.replacen("[0,0,1]", "[0,x,1]", 1);
        let r = replies(std::slice::from_ref(&bad));
        let column = bad.find('x').unwrap() + 1;
        assert_eq!(r[0]["column"].as_u64(), Some(column as u64), "{}", r[0]);
        assert_eq!(r[0]["field"], "state.p[1]", "{}", r[0]);
        // Multi-byte text before the end: bytes, not characters (`é` is 2).
        let r = replies(&["{\"é".to_string()]);
        assert_eq!(r[0]["column"].as_u64(), Some(4), "{}", r[0]);
    }
}
