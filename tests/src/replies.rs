//! The safety contract at the two text interfaces: `apm step`'s JSON lines
//! and the TOML configuration loader (the cargo-fuzz targets `step_line`
//! and `config_toml`, and their bounded property tests).
//!
//! - [`check_step_lines`]: any bytes on `apm step`'s stdin give exactly one
//!   reply line per non-blank input line (a line that is not UTF-8 is a
//!   bad line, answered `rejected`). Every reply is a JSON object without a
//!   `null` anywhere; a `rejected` one carries an error message; any other
//!   is a command that, read back, passes the controller's
//!   `command_limits().check`.
//! - [`check_config`]: any text as a configuration either fails to build
//!   with a typed error or builds a controller whose effective TOML builds
//!   again to the same TOML and whose hover step either passes the
//!   invariant or is a typed error.
//! - [`mutate_config`]: a default configuration with a few lines edited
//!   from bytes (hostile numbers, deletions, duplicates, junk), so that most
//!   inputs reach the validation of the configuration rather than the TOML
//!   parser's first error.

use crate::frames::{hostile, ByteStream, Frame, FrameGen};
use apm_benches::cli::control::{self, ControllerArgs};
use apm_core::interface::{ActiveSet, Command, Status};
use apm_core::kinematics::ArmPose;
use apm_core::StepError;
use apm_sim::registry::{BuildOptions, Entry};
use nalgebra::Vector3;
use serde_json::Value;

/// A broken contract at a text interface.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReplyViolation {
    /// `apm step` failed on UTF-8 input.
    #[error("{controller}: apm step failed on UTF-8 input: {error}")]
    StepFailed {
        /// The controller.
        controller: &'static str,
        /// The error's message.
        error: String,
    },
    /// One reply line per non-blank input line, as UTF-8.
    #[error("{controller}: {inputs} non-blank input lines, {replies} replies")]
    LineCount {
        /// The controller.
        controller: &'static str,
        /// Non-blank input lines.
        inputs: usize,
        /// Reply lines.
        replies: usize,
    },
    /// A reply line that breaks the format or the invariant.
    #[error("{controller}: reply {line:?}: {reason}")]
    BadReply {
        /// The controller.
        controller: &'static str,
        /// The line.
        line: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A configuration that builds, but whose effective TOML does not build
    /// back to itself.
    #[error("{controller}: effective configuration does not round-trip: {reason}")]
    ConfigRoundTrip {
        /// The controller.
        controller: &'static str,
        /// What differs or fails.
        reason: String,
    },
    /// An accepted configuration whose hover command breaks the invariant.
    #[error("{controller}: hover command under an accepted configuration: {error}")]
    ConfigInvariant {
        /// The controller.
        controller: &'static str,
        /// What the check found.
        error: StepError<f64>,
    },
}

/// What [`check_step_lines`] saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepLineCounts {
    /// Input lines that are not UTF-8 (each answered `rejected`).
    pub not_utf8: u64,
    /// Reply lines that are commands.
    pub commands: u64,
    /// `rejected` reply lines.
    pub rejected: u64,
}

impl StepLineCounts {
    /// Adds `other` to `self`.
    pub fn add(&mut self, other: &StepLineCounts) {
        self.not_utf8 += other.not_utf8;
        self.commands += other.commands;
        self.rejected += other.rejected;
    }
}

/// Runs `input` through `apm step --controller entry` (the library
/// function the binary calls) and checks every reply (module doc).
pub fn check_step_lines(entry: &Entry, input: &[u8]) -> Result<StepLineCounts, ReplyViolation> {
    let controller = entry.name;
    let args = ControllerArgs {
        controller: controller.to_string(),
        ..ControllerArgs::default()
    };
    let limits = entry
        .build(&BuildOptions::default())
        .map_err(|e| ReplyViolation::StepFailed {
            controller,
            error: e.to_string(),
        })?
        .controller
        .command_limits();
    let mut out = Vec::new();
    let mut counts = StepLineCounts::default();
    if let Err(e) = control::step(&args, input, &mut out) {
        return Err(ReplyViolation::StepFailed {
            controller,
            error: format!("{e:?}"),
        });
    }
    let text = String::from_utf8(out).map_err(|e| ReplyViolation::BadReply {
        controller,
        line: String::new(),
        reason: format!("output is not UTF-8: {e}"),
    })?;
    let replies: Vec<&str> = text.lines().collect();
    // One reply per input line that is not blank: a line that is not
    // UTF-8 is a bad line (a `rejected` reply), not the end of the input.
    let mut inputs = 0;
    for l in input.split(|&b| b == b'\n') {
        let l = l.strip_suffix(b"\r").unwrap_or(l);
        match std::str::from_utf8(l) {
            Ok(t) if t.trim().is_empty() => {}
            Ok(_) => inputs += 1,
            Err(_) => {
                inputs += 1;
                counts.not_utf8 += 1;
            }
        }
    }
    if inputs != replies.len() {
        return Err(ReplyViolation::LineCount {
            controller,
            inputs,
            replies: replies.len(),
        });
    }
    for line in replies {
        let bad = |reason: String| ReplyViolation::BadReply {
            controller,
            line: line.to_string(),
            reason,
        };
        let v: Value = serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
        if contains_null(&v) {
            return Err(bad("a null in the reply".into()));
        }
        match v["status"].as_str() {
            Some("rejected") => {
                if !v["error"].as_str().is_some_and(|e| !e.is_empty()) {
                    return Err(bad("rejected without an error message".into()));
                }
                counts.rejected += 1;
            }
            Some(_) => {
                let cmd = command_from_json(&v).map_err(bad)?;
                limits
                    .check(&cmd)
                    .map_err(|e| bad(format!("breaks the invariant: {e}")))?;
                counts.commands += 1;
            }
            None => return Err(bad("no status".into())),
        }
    }
    Ok(counts)
}

fn contains_null(v: &Value) -> bool {
    match v {
        Value::Null => true,
        Value::Array(a) => a.iter().any(contains_null),
        Value::Object(o) => o.values().any(contains_null),
        _ => false,
    }
}

/// A command read back from its `apm step` reply
/// (`control::command_json`). The reply has no reference velocity (it
/// is set to zero) and names the active constraints (their bits are set).
pub fn command_from_json(v: &Value) -> Result<Command<f64>, String> {
    let num = |key: &str| -> Result<f64, String> {
        v[key]
            .as_f64()
            .ok_or_else(|| format!("{key} is not a number"))
    };
    let arr = |key: &str| -> Result<[f64; 3], String> {
        let a = v[key]
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or_else(|| format!("{key} is not an array of three"))?;
        let mut out = [0.0; 3];
        for (o, x) in out.iter_mut().zip(a) {
            *o = x
                .as_f64()
                .ok_or_else(|| format!("{key} holds a non-number"))?;
        }
        Ok(out)
    };
    let status = match v["status"].as_str() {
        Some("nominal") => Status::Nominal,
        Some("saturated") => Status::Saturated,
        Some("arm-held") => Status::ArmHeld,
        Some("constrained") => Status::Constrained,
        Some("fallback") => Status::Fallback,
        other => return Err(format!("unknown status {other:?}")),
    };
    let mut active = ActiveSet::default();
    for name in v["active"]
        .as_array()
        .ok_or("active is not an array")?
        .iter()
    {
        let bit = ActiveSet::NAMES
            .iter()
            .position(|n| Some(*n) == name.as_str())
            .ok_or_else(|| format!("unknown active constraint {name}"))?;
        active.insert(1 << bit);
    }
    let mut faults = apm_core::interface::Faults::default();
    for name in v["faults"]
        .as_array()
        .ok_or("faults is not an array")?
        .iter()
    {
        let bit = apm_core::interface::Faults::NAMES
            .iter()
            .position(|n| Some(*n) == name.as_str())
            .ok_or_else(|| format!("unknown fault {name}"))?;
        faults.insert(1 << bit);
    }
    let pose = arr("arm_pose")?;
    Ok(Command {
        status,
        active,
        thrust_n: num("thrust_n")?,
        attitude_rpy: arr("attitude_rpy")?,
        thrust_vector_world: Vector3::from(arr("thrust_vector")?),
        reference_position_world: Vector3::from(arr("reference_p")?),
        reference_velocity_world: Vector3::zeros(),
        reference_yaw: num("reference_yaw")?,
        force_estimate_world: Vector3::from(arr("force_estimate")?),
        torque_estimate_world: Vector3::from(arr("torque_estimate")?),
        arm_pose: ArmPose::new(pose[0], pose[1], pose[2]),
        servo_angles_rad: arr("servo_angles_rad")?,
        torque_caps_nm: arr("torque_caps_nm")?,
        faults,
    })
}

/// Up to `max_lines` `apm step` input lines decoded from `s` (at least
/// one; fewer when the stream runs out): frames of `gen` as JSON
/// ([`Frame::to_json_line`]), about one in five edited as text
/// ([`mutate_line`]), ended by `\n` or now and then by a bare `\r` (which
/// joins two lines into one bad one).
pub fn step_lines(s: &mut ByteStream, gen: &FrameGen, max_lines: usize) -> String {
    let mut text = String::new();
    for _ in 0..max_lines.max(1) {
        let line = gen.frame(s).0.to_json_line();
        let line = if s.chance(48) {
            mutate_line(&line, s)
        } else {
            line
        };
        text += &line;
        text.push(if s.chance(16) { '\r' } else { '\n' });
        if s.is_exhausted() {
            break;
        }
    }
    text
}

/// One text edit of an `apm step` line: truncated, `0.01` (the nominal
/// `dt`, or a value) replaced by `null`, an overflowing or quoted number or
/// `-0`, a key renamed or doubled, a character inserted, or nothing.
pub fn mutate_line(line: &str, s: &mut ByteStream) -> String {
    let at = usize::from(s.u16()) % line.len().max(1);
    let at = (0..=at)
        .rev()
        .find(|&i| line.is_char_boundary(i))
        .unwrap_or(0);
    match s.u8() % 6 {
        0 => line[..at].to_string(),
        1 => line.replacen("0.01", ["null", "1e999", "\"0.01\"", "-0"][at % 4], 1),
        2 => line.replacen("\"v\":", "\"w\":", 1),
        3 => line.replacen("\"dt\":", "\"dt\":0.01,\"dt\":", 1),
        4 => format!("{}{}{}", &line[..at], char::from(s.u8() % 128), &line[at..]),
        _ => line.to_string(),
    }
}

/// What [`check_config`] saw, over every entry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ConfigCounts {
    /// Configurations refused (TOML or validation error).
    pub refused: u64,
    /// Configurations that built, hover step accepted.
    pub built_stepped: u64,
    /// Configurations that built, hover step a typed error.
    pub built_step_refused: u64,
}

impl ConfigCounts {
    /// Adds `other` to `self`.
    pub fn add(&mut self, other: &ConfigCounts) {
        self.refused += other.refused;
        self.built_stepped += other.built_stepped;
        self.built_step_refused += other.built_step_refused;
    }
}

/// Builds every entry of `entries` from `text` and checks the module doc's
/// contract.
pub fn check_config(entries: &[Entry], text: &str) -> Result<ConfigCounts, ReplyViolation> {
    let mut counts = ConfigCounts::default();
    let hover = Frame::hover();
    for entry in entries {
        let controller = entry.name;
        let options = |toml: &str| BuildOptions {
            config_toml: Some(toml.to_string()),
            ..BuildOptions::default()
        };
        let Ok(mut built) = entry.build(&options(text)) else {
            counts.refused += 1;
            continue;
        };
        let again = entry.build(&options(&built.config_toml)).map_err(|e| {
            ReplyViolation::ConfigRoundTrip {
                controller,
                reason: format!("refused: {e}"),
            }
        })?;
        if again.config_toml != built.config_toml {
            return Err(ReplyViolation::ConfigRoundTrip {
                controller,
                reason: format!("first\n{}\nthen\n{}", built.config_toml, again.config_toml),
            });
        }
        let c = &mut built.controller;
        match c.step(&hover.measurements, &hover.setpoint, hover.dt_s) {
            Ok(cmd) => {
                c.command_limits()
                    .check(&cmd)
                    .map_err(|error| ReplyViolation::ConfigInvariant { controller, error })?;
                counts.built_stepped += 1;
            }
            Err(_) => counts.built_step_refused += 1,
        }
    }
    Ok(counts)
}

/// A TOML literal for `x` (TOML spells the non-finite floats `nan`, `inf`,
/// `-inf`; a finite one keeps Rust's shortest round-trip digits).
fn toml_float(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 { "inf" } else { "-inf" }.into()
    } else {
        format!("{x:?}")
    }
}

/// Literals of other TOML types and edge spellings.
const ODD_LITERALS: [&str; 12] = [
    "true", "false", "0", "-1", "\"text\"", "[]", "[1.0]", "{}", "1e999", "-0.0", "+inf", "",
];

/// `base` (a TOML configuration) with one to four lines edited from the
/// bytes of `s`: a value replaced by a hostile float or an odd literal, one
/// element of an array replaced, the line deleted, duplicated or replaced
/// by junk.
pub fn mutate_config(base: &str, s: &mut ByteStream) -> String {
    let mut lines: Vec<String> = base.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return String::new();
    }
    for _ in 0..=(s.u8() % 4) {
        let i = usize::from(s.u16()) % lines.len();
        let edit = s.u8() % 8;
        let Some(eq) = lines[i].find(" = ") else {
            // A table header: delete it, or leave it.
            if edit == 0 {
                lines.remove(i);
                if lines.is_empty() {
                    break;
                }
            }
            continue;
        };
        let key = lines[i][..eq].to_string();
        let value = lines[i][eq + 3..].to_string();
        match edit {
            0..=2 => {
                let x = value.parse::<f64>().unwrap_or(1.0);
                let v = hostile(s, x, x.abs().max(1.0), x.abs().max(1.0));
                lines[i] = format!("{key} = {}", toml_float(v));
            }
            3 => {
                let odd = ODD_LITERALS[usize::from(s.u8()) % ODD_LITERALS.len()];
                lines[i] = format!("{key} = {odd}");
            }
            4 if value.starts_with('[') => {
                lines[i] = format!("{key} = {}", mutate_array(&value, s));
            }
            4 | 5 => {
                lines.remove(i);
                if lines.is_empty() {
                    break;
                }
            }
            6 => {
                let dup = lines[i].clone();
                lines.insert(i, dup);
            }
            _ => {
                let junk: String = (0..s.u8() % 12)
                    .map(|_| char::from(b' ' + s.u8() % 95))
                    .collect();
                lines[i] = format!("{key} = {junk}");
            }
        }
    }
    let mut out = lines.join("\n");
    out.push('\n');
    out
}

/// One number of a (possibly nested) TOML array replaced by a hostile
/// float.
fn mutate_array(value: &str, s: &mut ByteStream) -> String {
    let numbers: Vec<(usize, usize)> = {
        let b = value.as_bytes();
        let mut spans = Vec::new();
        let mut i = 0;
        while i < b.len() {
            if b[i] == b'-' || b[i].is_ascii_digit() {
                let start = i;
                while i < b.len() && !matches!(b[i], b',' | b']' | b' ') {
                    i += 1;
                }
                spans.push((start, i));
            } else {
                i += 1;
            }
        }
        spans
    };
    if numbers.is_empty() {
        return value.to_string();
    }
    let (start, end) = numbers[usize::from(s.u8()) % numbers.len()];
    let x = value[start..end].parse::<f64>().unwrap_or(1.0);
    let v = hostile(s, x, x.abs().max(1.0), x.abs().max(1.0));
    format!("{}{}{}", &value[..start], toml_float(v), &value[end..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_mutation_replaces_one_number() {
        // Element 1 (byte 1), hostile kind 12: +inf.
        let out = mutate_array("[[1.0, 0.0], [2.5, -3.0]]", &mut ByteStream::new(&[1, 12]));
        assert_eq!(out, "[[1.0, inf], [2.5, -3.0]]");
    }

    #[test]
    fn toml_floats() {
        assert_eq!(toml_float(f64::NAN), "nan");
        assert_eq!(toml_float(f64::NEG_INFINITY), "-inf");
        assert_eq!(toml_float(1e300), "1e300");
        assert_eq!(toml_float(-0.0), "-0.0");
    }
}
