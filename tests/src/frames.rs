//! Hostile step inputs, decoded from bytes: the frame generator that the
//! bounded property test (`tests/tests/fuzz_frames.rs`) and the cargo-fuzz
//! targets (`fuzz/`) share.
//!
//! Every decision is read from a [`ByteStream`], so the same bytes give the
//! same frames: the property test feeds it proptest's seeded random bytes
//! (and shrinks them on a failure), libFuzzer feeds it its own mutated
//! inputs. A stream that has run out reads as zeros, and zero bytes decode to
//! the plainest choice everywhere (a level hover at rest, `dt` = 10 ms), so a
//! shrunk input is a hover frame with only the culprit left in it.
//!
//! A sequence is mostly good frames with bad ones interleaved, so that
//! filter and integrator state is live when a bad frame arrives
//! ([`FrameKind`] gives the shares). Each hostile `f64` field is drawn from a
//! mixture of plausible hover values, the field's envelope bound
//! ([`InputLimits::px4_class`]) and its neighbours one ulp inside and
//! outside, huge finite values (±`f64::MAX`, ±1e300), subnormals, ±0, NaN
//! (with a payload), ±∞ and raw bit patterns ([`hostile`]). Quaternions are
//! mostly unit (random rotations) with near-unit ones just inside and just
//! outside [`QUATERNION_NORM_TOLERANCE`]; `dt` is mostly 10 ms, with the
//! bounds `[min_dt, max_dt]` ± 1 ulp, subnormal, ±0, negative and
//! non-finite steps among the hostile values.

use apm_core::interface::QUATERNION_NORM_TOLERANCE;
use apm_core::kinematics::ArmPose;
use apm_core::safety::InputLimits;
use apm_core::{Measurements, Setpoint};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// Standard gravity as the accelerometer reads it in hover, m/s².
const G_MPS2: f64 = 9.81;

/// The default arm extension of the paper's geometry, m (the hover pose
/// `z_e`; `apm_core::kinematics` defaults).
const HOVER_Z_E_M: f64 = 0.175;

/// The nominal outer-loop step every registered controller is built for, s.
pub const NOMINAL_DT_S: f64 = 0.01;

/// The largest `dt` every registered controller accepts, s (their
/// `max_dt_s` default, PX4's 40 ms; see [`InputLimits`]' module doc).
pub const MAX_DT_S: f64 = 0.04;

/// Bytes read as a stream of decisions; reads past the end give zeros.
#[derive(Clone, Debug)]
pub struct ByteStream<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> ByteStream<'a> {
    /// A stream over `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }

    /// Whether every byte has been read (further reads give zeros).
    pub fn is_exhausted(&self) -> bool {
        self.pos >= self.bytes.len()
    }

    /// Bytes read so far (capped at the input's length).
    pub fn consumed(&self) -> usize {
        self.pos.min(self.bytes.len())
    }

    /// The next byte, 0 past the end.
    pub fn u8(&mut self) -> u8 {
        let b = self.bytes.get(self.pos).copied().unwrap_or(0);
        self.pos = self.pos.saturating_add(1);
        b
    }

    /// The next two bytes, little-endian.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }

    /// The next eight bytes, little-endian.
    pub fn u64(&mut self) -> u64 {
        let mut b = [0u8; 8];
        for x in &mut b {
            *x = self.u8();
        }
        u64::from_le_bytes(b)
    }

    /// A number in `[-1, 1)` from two bytes (zero bytes give 0).
    pub fn signed_unit(&mut self) -> f64 {
        f64::from(self.u16() as i16) / 32768.0
    }

    /// A number in `[0, 1]` from two bytes (zero bytes give 0).
    pub fn unit(&mut self) -> f64 {
        f64::from(self.u16()) / f64::from(u16::MAX)
    }

    /// `true` with probability `numerator / 256` (zero bytes give `false`).
    pub fn chance(&mut self, numerator: u8) -> bool {
        u16::from(self.u8()) + u16::from(numerator) > 255
    }
}

/// One controller step's input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// State estimate, accelerometer, servo torques.
    pub measurements: Measurements<f64>,
    /// The task.
    pub setpoint: Setpoint<f64>,
    /// Time since the previous step, s.
    pub dt_s: f64,
}

impl Frame {
    /// Level hover at rest at (0, 0, 1) m, holding it, 10 ms step: what an
    /// all-zero input decodes to.
    pub fn hover() -> Self {
        Self {
            measurements: Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), G_MPS2),
            setpoint: Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0),
            dt_s: NOMINAL_DT_S,
        }
    }

    /// The frame as one `apm step` input line (docs/src/cli.md, "`apm step` frame
    /// format"). Numbers are written with Rust's shortest round-trip
    /// formatting, so a finite frame parses back to the same bits; NaN and
    /// ±∞ come out as `NaN` / `inf` / `-inf`, which are not JSON, so such a
    /// line is a bad line for `apm step` (JSON has no non-finite numbers).
    pub fn to_json_line(&self) -> String {
        let n = |x: f64| format!("{x:?}");
        let v = |x: &Vector3<f64>| format!("[{},{},{}]", n(x.x), n(x.y), n(x.z));
        let m = &self.measurements;
        let st = &m.state;
        let q = &st.attitude;
        let sp = &self.setpoint;
        let mut line = format!(
            concat!(
                r#"{{"dt":{},"state":{{"p":{},"v":{},"q":[{},{},{},{}],"omega":{}}},"#,
                r#""accel_body":{},"reference":{{"p":{},"v":{},"a":{},"yaw":{}}}"#
            ),
            n(self.dt_s),
            v(&st.position_world),
            v(&st.velocity_world),
            n(q.w),
            n(q.i),
            n(q.j),
            n(q.k),
            v(&st.angular_velocity_body),
            v(&m.specific_force_body),
            v(&sp.position_world),
            v(&sp.velocity_world),
            v(&sp.acceleration_world),
            n(sp.yaw),
        );
        if let Some(ee) = &sp.ee_desired {
            line += &format!(
                r#","ee_desired":{{"z_e":{},"theta_e":{},"psi_e":{}}}"#,
                n(ee.z_e),
                n(ee.theta_e),
                n(ee.psi_e)
            );
        }
        if let Some(t) = &m.servo_torques_nm {
            line += &format!(
                r#","servo_torques_nm":[{},{},{}]"#,
                n(t[0]),
                n(t[1]),
                n(t[2])
            );
        }
        line.push('}');
        line
    }
}

/// How a frame was drawn (the first byte of each frame picks it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// Around hover, every field plausible (first byte 0..=140, 55 %).
    Hover,
    /// Valid but far from hover: fields anywhere inside the envelope,
    /// on its bounds, any attitude, any `dt` in `[min_dt, max_dt]`
    /// (141..=160, 8 %).
    Stressed,
    /// A hover or stressed frame with one to three fields replaced by
    /// [`hostile`] values (161..=239, 31 %).
    Corrupted,
    /// Every field hostile (240..=251, 5 %).
    Wild,
    /// Every field (`dt` too) an arbitrary bit pattern, both options on
    /// (252..=255, 1.6 %).
    Raw,
}

impl FrameKind {
    /// Every kind, in the order of the first byte's ranges.
    pub const ALL: [FrameKind; 5] = [
        FrameKind::Hover,
        FrameKind::Stressed,
        FrameKind::Corrupted,
        FrameKind::Wild,
        FrameKind::Raw,
    ];

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            FrameKind::Hover => "hover",
            FrameKind::Stressed => "stressed",
            FrameKind::Corrupted => "corrupted",
            FrameKind::Wild => "wild",
            FrameKind::Raw => "raw",
        }
    }

    fn from_byte(b: u8) -> Self {
        match b {
            0..=140 => FrameKind::Hover,
            141..=160 => FrameKind::Stressed,
            161..=239 => FrameKind::Corrupted,
            240..=251 => FrameKind::Wild,
            _ => FrameKind::Raw,
        }
    }
}

/// The smallest `f64` above `x` (`f64::next_up`, which is newer than the
/// workspace's minimum Rust).
pub fn next_up(x: f64) -> f64 {
    if x.is_nan() || x == f64::INFINITY {
        return x;
    }
    if x == 0.0 {
        return f64::from_bits(1);
    }
    let b = x.to_bits();
    f64::from_bits(if x > 0.0 { b + 1 } else { b - 1 })
}

/// The largest `f64` below `x`.
pub fn next_down(x: f64) -> f64 {
    -next_up(-x)
}

/// One hostile value for a field whose plausible values are `center ±
/// spread` and whose envelope bound is `|x| <= bound` (one byte picks the
/// kind, the following bytes the details).
pub fn hostile(s: &mut ByteStream, center: f64, spread: f64, bound: f64) -> f64 {
    let sign = |s: &mut ByteStream| if s.u8() & 1 == 0 { 1.0 } else { -1.0 };
    match s.u8() % 20 {
        0 => center + spread * s.signed_unit(),
        1 => sign(s) * bound,
        2 => sign(s) * next_up(bound),
        3 => sign(s) * next_down(bound),
        4 => sign(s) * f64::MAX,
        5 => sign(s) * 1e300,
        // A subnormal: zero exponent, any non-zero fraction.
        6 => sign(s) * f64::from_bits((s.u64() & ((1 << 52) - 1)).max(1)),
        7 => sign(s) * f64::MIN_POSITIVE,
        8 => 0.0,
        9 => -0.0,
        // NaN with a sign and a payload (quiet or signalling).
        10 => f64::from_bits(
            0x7FF0_0000_0000_0000 | (s.u64() & 0x800F_FFFF_FFFF_FFFF).max(1) | (1 << 51),
        ),
        11 => f64::from_bits(0x7FF0_0000_0000_0001 | (s.u64() & 0x800F_FFFF_FFFF_FFFF)),
        12 => f64::INFINITY,
        13 => f64::NEG_INFINITY,
        // Ten times the bound and a thousandth of it, either sign.
        14 => sign(s) * bound * 10.0,
        15 => sign(s) * bound * 1e-3,
        _ => f64::from_bits(s.u64()),
    }
}

/// One hostile `dt`: the bounds ± 1 ulp, subnormal, ±0, negative,
/// non-finite, huge, raw bits, or the nominal step.
pub fn hostile_dt(s: &mut ByteStream, limits: &InputLimits<f64>) -> f64 {
    let min = limits.min_dt_s;
    match s.u8() % 18 {
        0 => min,
        1 => next_down(min),
        2 => next_up(min),
        3 => MAX_DT_S,
        4 => next_up(MAX_DT_S),
        5 => next_down(MAX_DT_S),
        6 => f64::from_bits(1),
        7 => f64::MIN_POSITIVE / 2.0,
        8 => 0.0,
        9 => -0.0,
        10 => -NOMINAL_DT_S,
        11 => f64::NAN,
        12 => f64::INFINITY,
        13 => f64::NEG_INFINITY,
        14 => 1e300,
        15 => f64::from_bits(s.u64()),
        _ => NOMINAL_DT_S,
    }
}

/// A unit quaternion: a small rotation (roll and pitch within ±`tilt` rad,
/// any yaw) or, when `any` is set, any rotation.
fn attitude(s: &mut ByteStream, tilt: f64, any: bool) -> Quaternion<f64> {
    if any {
        let q = Quaternion::new(
            s.signed_unit(),
            s.signed_unit(),
            s.signed_unit(),
            s.signed_unit(),
        );
        // A quaternion too short to normalise is the identity.
        if q.norm() < 1e-3 {
            Quaternion::identity()
        } else {
            q.normalize()
        }
    } else {
        *UnitQuaternion::from_euler_angles(
            tilt * s.signed_unit(),
            tilt * s.signed_unit(),
            PI * s.signed_unit(),
        )
        .quaternion()
    }
}

/// A hostile attitude: a hostile component, a unit quaternion scaled just
/// inside or just outside the norm tolerance, the zero quaternion, or a
/// random unnormalised one.
fn hostile_attitude(s: &mut ByteStream, q: Quaternion<f64>) -> Quaternion<f64> {
    let tol = QUATERNION_NORM_TOLERANCE;
    match s.u8() % 8 {
        0 | 1 => {
            let mut q = q;
            let i = usize::from(s.u8() % 4);
            q.coords[i] = hostile(s, q.coords[i], 0.1, 1.0);
            q
        }
        2 => q * (1.0 + tol * 0.999),
        3 => q * (1.0 - tol * 0.999),
        4 => q * (1.0 + tol * 1.001),
        5 => q * (1.0 - tol * 1.001),
        6 => Quaternion::new(0.0, 0.0, 0.0, 0.0),
        _ => Quaternion::new(
            2.0 * s.signed_unit(),
            2.0 * s.signed_unit(),
            2.0 * s.signed_unit(),
            2.0 * s.signed_unit(),
        ),
    }
}

/// The number of scalar slots [`FrameGen`] can corrupt: 3 position, 3
/// velocity, the attitude, 3 angular rate, 3 accelerometer, 3 servo
/// torques, 3 + 3 + 3 setpoint position, velocity, acceleration, yaw, 3 arm
/// pose, `dt`, and the two options (servo torques, arm pose) switched off.
const SLOTS: u8 = 34;

/// Decodes frames from bytes (module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameGen {
    limits: InputLimits<f64>,
}

impl Default for FrameGen {
    fn default() -> Self {
        Self::new(InputLimits::px4_class())
    }
}

impl FrameGen {
    /// A generator whose boundary values are those of `limits` (every
    /// registered controller's default is [`InputLimits::px4_class`]).
    pub fn new(limits: InputLimits<f64>) -> Self {
        Self { limits }
    }

    /// The next frame and how it was drawn.
    pub fn frame(&self, s: &mut ByteStream) -> (Frame, FrameKind) {
        let kind = FrameKind::from_byte(s.u8());
        let frame = match kind {
            FrameKind::Hover => self.hover(s),
            FrameKind::Stressed => self.stressed(s),
            FrameKind::Corrupted => {
                let mut f = if s.chance(160) {
                    self.hover(s)
                } else {
                    self.stressed(s)
                };
                for _ in 0..=(s.u8() % 3) {
                    let slot = s.u8() % SLOTS;
                    self.corrupt(&mut f, slot, s);
                }
                f
            }
            FrameKind::Wild => {
                let mut f = self.hover(s);
                for slot in 0..SLOTS - 2 {
                    self.corrupt(&mut f, slot, s);
                }
                f
            }
            FrameKind::Raw => Self::raw(s),
        };
        (frame, kind)
    }

    /// Every field an arbitrary bit pattern.
    pub fn raw(s: &mut ByteStream) -> Frame {
        let mut f = Frame::hover();
        let m = &mut f.measurements;
        m.state.position_world = bits3(s);
        m.state.velocity_world = bits3(s);
        m.state.angular_velocity_body = bits3(s);
        m.specific_force_body = bits3(s);
        let sp = &mut f.setpoint;
        sp.position_world = bits3(s);
        sp.velocity_world = bits3(s);
        sp.acceleration_world = bits3(s);
        let [a, b, c] = bits3(s).into();
        m.servo_torques_nm = Some([a, b, c]);
        let [z_e, theta_e, psi_e] = bits3(s).into();
        sp.ee_desired = Some(ArmPose::new(z_e, theta_e, psi_e));
        let [w, x, y] = bits3(s).into();
        m.state.attitude = Quaternion::new(w, x, y, bits(s));
        sp.yaw = bits(s);
        f.dt_s = bits(s);
        f
    }

    /// Around hover: small errors, tilts and forces, the options on or off.
    fn hover(&self, s: &mut ByteStream) -> Frame {
        let mut f = Frame::hover();
        let m = &mut f.measurements;
        m.state.position_world += Vector3::new(
            0.5 * s.signed_unit(),
            0.5 * s.signed_unit(),
            0.5 * s.signed_unit(),
        );
        m.state.velocity_world = vec3(s, 0.5);
        m.state.attitude = attitude(s, 0.2, false);
        m.state.angular_velocity_body = vec3(s, 0.5);
        m.specific_force_body += vec3(s, 2.0);
        if s.chance(64) {
            m.servo_torques_nm = Some([
                0.3 * s.signed_unit(),
                0.3 * s.signed_unit(),
                0.3 * s.signed_unit(),
            ]);
        }
        let sp = &mut f.setpoint;
        sp.position_world += vec3(s, 0.5);
        sp.velocity_world = vec3(s, 0.3);
        sp.acceleration_world = vec3(s, 0.5);
        sp.yaw = PI * s.signed_unit();
        if s.chance(192) {
            sp.ee_desired = Some(ArmPose {
                z_e: HOVER_Z_E_M + 0.03 * s.signed_unit(),
                theta_e: 0.3 * s.signed_unit(),
                psi_e: 0.3 * s.signed_unit(),
            });
        }
        // Mostly the nominal step, sometimes any accepted one.
        if s.chance(32) {
            f.dt_s = self.limits.min_dt_s + (MAX_DT_S - self.limits.min_dt_s) * s.unit();
        }
        f
    }

    /// Valid, far from hover: every field anywhere in its envelope.
    fn stressed(&self, s: &mut ByteStream) -> Frame {
        let l = &self.limits;
        let mut f = self.hover(s);
        let m = &mut f.measurements;
        m.state.position_world = inside3(s, m.state.position_world, l.max_position_m);
        m.state.velocity_world = inside3(s, m.state.velocity_world, l.max_speed_mps);
        let any = s.chance(128);
        m.state.attitude = attitude(s, PI, any);
        m.state.angular_velocity_body =
            inside3(s, m.state.angular_velocity_body, l.max_angular_rate_radps);
        m.specific_force_body = inside3(s, m.specific_force_body, l.max_specific_force_mps2);
        if let Some(t) = &mut m.servo_torques_nm {
            for x in t.iter_mut() {
                *x = inside(s, *x, l.max_servo_torque_nm);
            }
        }
        let sp = &mut f.setpoint;
        sp.position_world = inside3(s, sp.position_world, l.max_position_m);
        sp.velocity_world = inside3(s, sp.velocity_world, l.max_speed_mps);
        sp.acceleration_world = inside3(s, sp.acceleration_world, l.max_acceleration_mps2);
        sp.yaw = inside(s, sp.yaw, l.max_yaw_rad);
        if let Some(ee) = &mut sp.ee_desired {
            ee.z_e = inside(s, ee.z_e, l.max_arm_extension_m);
            ee.theta_e = inside(s, ee.theta_e, l.max_arm_angle_rad);
            ee.psi_e = inside(s, ee.psi_e, l.max_arm_angle_rad);
        }
        f.dt_s = match s.u8() % 4 {
            0 => l.min_dt_s,
            1 => MAX_DT_S,
            _ => l.min_dt_s + (MAX_DT_S - l.min_dt_s) * s.unit(),
        };
        f
    }

    /// Replaces one slot (see [`SLOTS`]) with a hostile value.
    fn corrupt(&self, f: &mut Frame, slot: u8, s: &mut ByteStream) {
        let l = &self.limits;
        let m = &mut f.measurements;
        let sp = &mut f.setpoint;
        let i = usize::from(slot % 3);
        match slot {
            0..=2 => {
                let x = &mut m.state.position_world[i];
                *x = hostile(s, *x, 0.5, l.max_position_m);
            }
            3..=5 => {
                let x = &mut m.state.velocity_world[i];
                *x = hostile(s, *x, 0.5, l.max_speed_mps);
            }
            6 => m.state.attitude = hostile_attitude(s, m.state.attitude),
            7..=9 => {
                let x = &mut m.state.angular_velocity_body[i];
                *x = hostile(s, *x, 0.5, l.max_angular_rate_radps);
            }
            10..=12 => {
                let x = &mut m.specific_force_body[i];
                *x = hostile(s, *x, 2.0, l.max_specific_force_mps2);
            }
            13..=15 => {
                let t = m.servo_torques_nm.get_or_insert([0.0; 3]);
                t[i] = hostile(s, t[i], 0.3, l.max_servo_torque_nm);
            }
            16..=18 => {
                let x = &mut sp.position_world[i];
                *x = hostile(s, *x, 0.5, l.max_position_m);
            }
            19..=21 => {
                let x = &mut sp.velocity_world[i];
                *x = hostile(s, *x, 0.3, l.max_speed_mps);
            }
            22..=24 => {
                let x = &mut sp.acceleration_world[i];
                *x = hostile(s, *x, 0.5, l.max_acceleration_mps2);
            }
            25 => sp.yaw = hostile(s, sp.yaw, PI, l.max_yaw_rad),
            26..=28 => {
                let ee = sp
                    .ee_desired
                    .get_or_insert(ArmPose::new(HOVER_Z_E_M, 0.0, 0.0));
                match slot {
                    26 => ee.z_e = hostile(s, ee.z_e, 0.03, l.max_arm_extension_m),
                    27 => ee.theta_e = hostile(s, ee.theta_e, 0.3, l.max_arm_angle_rad),
                    _ => ee.psi_e = hostile(s, ee.psi_e, 0.3, l.max_arm_angle_rad),
                }
            }
            29..=31 => f.dt_s = hostile_dt(s, l),
            32 => m.servo_torques_nm = None,
            _ => sp.ee_desired = None,
        }
    }
}

fn bits(s: &mut ByteStream) -> f64 {
    f64::from_bits(s.u64())
}

fn bits3(s: &mut ByteStream) -> Vector3<f64> {
    Vector3::new(bits(s), bits(s), bits(s))
}

fn vec3(s: &mut ByteStream, a: f64) -> Vector3<f64> {
    Vector3::new(
        a * s.signed_unit(),
        a * s.signed_unit(),
        a * s.signed_unit(),
    )
}

/// A valid value for a field with bound `bound`: the hover value kept,
/// anywhere inside `±bound`, or exactly on it.
fn inside(s: &mut ByteStream, hover: f64, bound: f64) -> f64 {
    match s.u8() % 8 {
        0..=2 => hover,
        3 => bound,
        4 => -bound,
        5 => next_down(bound) * s.signed_unit().signum(),
        _ => bound * s.signed_unit(),
    }
}

fn inside3(s: &mut ByteStream, hover: Vector3<f64>, bound: f64) -> Vector3<f64> {
    Vector3::new(
        inside(s, hover.x, bound),
        inside(s, hover.y, bound),
        inside(s, hover.z, bound),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_bytes_decode_to_hover() {
        let g = FrameGen::default();
        let mut s = ByteStream::new(&[]);
        let (f, kind) = g.frame(&mut s);
        assert_eq!(kind, FrameKind::Hover);
        assert_eq!(f, Frame::hover());
        assert!(s.is_exhausted());
    }

    #[test]
    fn ulp_neighbours() {
        assert_eq!(next_up(1.0), 1.0 + f64::EPSILON);
        assert_eq!(next_down(1.0), 1.0 - f64::EPSILON / 2.0);
        assert_eq!(next_up(0.0), f64::from_bits(1));
        assert_eq!(next_down(0.0), -f64::from_bits(1));
        assert_eq!(next_up(-f64::MIN_POSITIVE), -next_down(f64::MIN_POSITIVE));
        assert_eq!(next_up(f64::MAX), f64::INFINITY);
        assert!(next_up(0.002) > 0.002 && next_down(0.002) < 0.002);
    }

    #[test]
    fn hostile_values_reach_every_class() {
        let (mut nan, mut inf, mut sub, mut outside) = (0, 0, 0, 0);
        for kind in 0u8..20 {
            let mut bytes = vec![kind];
            bytes.extend_from_slice(&[0x5A; 9]);
            let x = hostile(&mut ByteStream::new(&bytes), 0.0, 1.0, 50.0);
            nan += usize::from(x.is_nan());
            inf += usize::from(x.is_infinite());
            sub += usize::from(x.is_subnormal());
            outside += usize::from(x.is_finite() && x.abs() > 50.0);
        }
        assert_eq!((nan, inf, sub), (2, 2, 1));
        // next_up(bound), f64::MAX, 1e300, 10 bound, and four draws of the
        // raw bits 0x5A5A..., about 1.4e127.
        assert_eq!(outside, 8);
    }

    #[test]
    fn json_line_round_trips_finite_frames() {
        let line = Frame::hover().to_json_line();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["dt"], 0.01);
        assert_eq!(v["accel_body"][2], 9.81);
        assert_eq!(v["state"]["q"][0], 1.0);
    }
}
