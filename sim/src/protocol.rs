//! The `apm step` protocol: one JSON frame in (state estimate, specific
//! force, setpoint, time step) and one JSON reply out (the command, or
//! `{"status":"rejected","error":...}`) per control step. The CLI (`apm
//! step`), the Python package and the fuzz targets share these types.

use apm_core::interface::{BaseState, Command, Measurements, Setpoint};
use apm_core::kinematics::ArmPose;
use nalgebra::{Quaternion, Vector3};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameState {
    p: [f64; 3],
    v: [f64; 3],
    q: [f64; 4],
    omega: [f64; 3],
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
    yaw: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameArm {
    z_e: f64,
    theta_e: f64,
    psi_e: f64,
}

/// One `apm step` input line (README, "`apm step` frame format").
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
                ref_yaw: r.yaw,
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
    /// `reference.yaw`: desired yaw, rad.
    pub ref_yaw: f64,
    /// `ee_desired`: desired arm pose `[z_e (m), θ_e (rad), ψ_e (rad)]`.
    pub ee_desired: Option<[f64; 3]>,
}

/// The controller's inputs for one frame: what `apm step` builds from a
/// JSON line and `apm.Controller.step_arrays` from its arrays.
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
        yaw: f.ref_yaw,
        ee_desired: f.ee_desired.map(|[z_e, theta_e, psi_e]| ArmPose {
            z_e,
            theta_e,
            psi_e,
        }),
    };
    (m, sp)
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
}

impl Rejected {
    /// The `rejected` line: `{"status":"rejected","error":...}`, with
    /// `"field"` where one is known.
    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::json!({"status": "rejected", "error": self.message});
        if let Some(field) = &self.field {
            v["field"] = serde_json::Value::String(field.clone());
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

/// Parses one `apm step` line (README, "`apm step` frame format") into the
/// controller's inputs and `dt` (s). A line that is not a frame is
/// [`Rejected`] with `bad frame: ...` and the path of the offending key.
pub fn parse_frame(line: &str) -> Result<(Measurements<f64>, Setpoint<f64>, f64), Rejected> {
    let bad = |message: String, field: Option<String>| Rejected {
        message: format!("bad frame: {message}"),
        field,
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
            return Err(bad(plain.to_string(), field));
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

/// The JSON object of one command (README); see [`reply_json`] for the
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
