//! The fixed frame sequence: 393 outer-loop frames at 100 Hz, the same bits
//! on the host and on the microcontroller.
//!
//! The frames are synthetic, shaped like the paper's experiments but not a
//! simulation (the base does not respond to the commands): a hover with
//! sensor noise, a step disturbance that displaces and rolls the base, a
//! push, a setpoint change, an arm sweep through the workspace, single
//! frames at the extremes of the valid input (near-largest and tiny `dt`,
//! 69° of roll, upside down, 50 m from the setpoint, 30 m/s, yaw across ±π,
//! a quaternion at the edge of the norm tolerance, an unreachable arm pose,
//! about 500 g on the accelerometer), frames that every controller must reject
//! (NaN, ±∞, a bad `dt`, a non-unit quaternion), and a hover to close.
//!
//! Each frame is a closed-form function of its index, evaluated in `f32`
//! with `+ − × ÷` and `libm`'s `sinf`, `cosf`, `expf`, whose results do not
//! depend on the platform (IEEE 754 rounds the four operations exactly;
//! `libm` is the same Rust code everywhere). The host widens the frames to
//! `f64` exactly, so both runs see the same inputs; [`fingerprint`] proves
//! it (the firmware prints its own).
//!
//! The base's kinematics are consistent: the accelerometer reads the
//! specific force `B a = Rᵀ (p̈ + g e3)` of the trajectory's acceleration,
//! plus noise.

use apm_core::interface::BaseState;
use apm_core::kinematics::ArmPose;
use apm_core::{Measurements, Setpoint};
use core::f32::consts::{PI, TAU};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Number of frames in the sequence.
pub const FRAME_COUNT: usize = 393;

/// The outer-loop step of every frame but the `dt` extremes and the bad
/// ones, s (100 Hz, the paper's motion-capture rate).
pub const DT_S: f32 = 0.01;

/// Gravity the accelerometer readings are generated with, m/s² (the
/// controllers' `PaperConfig::stiff` value).
pub const GRAVITY_MPS2: f32 = 9.81;

/// One outer-loop frame: what a controller reads, and the time since the
/// previous frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame<T: apm_core::Real> {
    /// State estimate, accelerometer and servo loads.
    pub measurements: Measurements<T>,
    /// The task.
    pub setpoint: Setpoint<T>,
    /// Time since the previous frame, s.
    pub dt_s: T,
}

impl Frame<f32> {
    /// The same frame in `f64`; exact, since every `f32` is an `f64`.
    pub fn to_f64(&self) -> Frame<f64> {
        let m = &self.measurements;
        let s = &self.setpoint;
        let v = |x: &Vector3<f32>| x.map(f64::from);
        let a = |x: [f32; 3]| x.map(f64::from);
        Frame {
            measurements: Measurements {
                state: BaseState {
                    position_world: v(&m.state.position_world),
                    velocity_world: v(&m.state.velocity_world),
                    attitude: Quaternion::from(m.state.attitude.coords.map(f64::from)),
                    angular_velocity_body: v(&m.state.angular_velocity_body),
                },
                specific_force_body: v(&m.specific_force_body),
                servo_torques_nm: m.servo_torques_nm.map(a),
            },
            setpoint: Setpoint {
                position_world: v(&s.position_world),
                velocity_world: v(&s.velocity_world),
                acceleration_world: v(&s.acceleration_world),
                yaw: f64::from(s.yaw),
                ee_desired: s.ee_desired.map(|p| {
                    ArmPose::new(f64::from(p.z_e), f64::from(p.theta_e), f64::from(p.psi_e))
                }),
            },
            dt_s: f64::from(self.dt_s),
        }
    }
}

/// The part of the sequence a frame belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Phase {
    /// Hover at `(0, 0, 1)` m with sensor noise.
    Hover,
    /// A force along +y displaces the base by 0.12 m and rolls it by
    /// 0.085 rad (3 N against 3.53 kg · g); the servos report a load.
    StepDisturbance,
    /// A push along +x (0.8 m/s, then back), the y displacement decaying.
    Push,
    /// The setpoint jumps to `(0.5, -0.3, 1.3)` m, yaw 0.6 rad, with an arm
    /// pose; the base follows (critically damped, τ = 0.25 s).
    SetpointChange,
    /// The arm pose sweeps the workspace while the base closes in on the
    /// new setpoint.
    ArmSweep,
    /// Single frames at the extremes of the valid input ([`Extreme`]).
    Extreme(Extreme),
    /// Frames every controller must reject, bar one PX4 accepts
    /// ([`Invalid`]).
    Invalid(Invalid),
    /// Hover at the new setpoint to the end.
    Recovery,
}

/// The valid extremes, one frame each, in sequence order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Extreme {
    /// `dt` = 39 ms, just under the controllers' largest accepted step
    /// (40 ms, PX4's: `0.04_f32` and `0.04_f64` differ in their last bits,
    /// so the bound itself could be accepted in one type and refused in the
    /// other).
    LargestDt,
    /// `dt` = 2.1 ms, just above the smallest accepted step (2 ms, PX4's;
    /// the same care at the bound).
    SmallestDt,
    /// Roll 1.2 rad, pitch -0.9 rad, body rates (8, -6, 3) rad/s,
    /// acceleration (15, -20, 40) m/s².
    Aggressive,
    /// Upside down (roll π).
    Inverted,
    /// (49.5, -49.7, 18.7) m from the setpoint: thrust and tilt saturate.
    FarAway,
    /// Moving at (30, -25, 10) m/s.
    Fast,
    /// Yaw 3.13 rad, desired yaw -3.13 rad: the error is 0.023 rad across ±π.
    YawWrap,
    /// Attitude quaternion of norm 1.0009 (the tolerance is 1e-3).
    QuaternionAtTolerance,
    /// Arm pose (0.30 m, 1.2 rad, 0): outside the workspace.
    UnreachableArm,
    /// Arm pose at a corner of the paper's box, (0.13 m, 0.78, -0.78 rad),
    /// which the default geometry cannot reach.
    ArmBoxCorner,
    /// Accelerometer (156.9, -156.9, 156.9) m/s²: the ±16 g full scale,
    /// the largest reading the input envelope accepts (the fault monitor
    /// flags the force it implies and the estimate holds).
    HugeAcceleration,
    /// Servo loads (4, -4, 3.5) N·m, the Dynamixel's stall torque.
    HugeServoLoads,
}

/// The frames a controller must refuse, one each, in sequence order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Invalid {
    /// Position x is NaN.
    NanPosition,
    /// Accelerometer z is +∞.
    InfiniteAcceleration,
    /// `dt` = 0.
    ZeroDt,
    /// `dt` = 0.06 s, above the largest accepted step.
    LongDt,
    /// `dt` is NaN.
    NanDt,
    /// Attitude quaternion of norm 1.01.
    NonUnitQuaternion,
    /// The desired arm extension is NaN.
    NanArmPose,
    /// Setpoint position x is NaN, y is set (PX4 needs them set or NaN
    /// together).
    NanSetpointX,
    /// Setpoint position all NaN, velocity set: PX4 flies it as a velocity
    /// setpoint ("NaN means not controlled"); the paper's law rejects it.
    VelocityOnlySetpoint,
    /// Body rate y is -∞.
    InfiniteRate,
    /// A servo load is NaN.
    NanServoLoad,
}

const EXTREMES: [Extreme; 12] = [
    Extreme::LargestDt,
    Extreme::SmallestDt,
    Extreme::Aggressive,
    Extreme::Inverted,
    Extreme::FarAway,
    Extreme::Fast,
    Extreme::YawWrap,
    Extreme::QuaternionAtTolerance,
    Extreme::UnreachableArm,
    Extreme::ArmBoxCorner,
    Extreme::HugeAcceleration,
    Extreme::HugeServoLoads,
];

const INVALIDS: [Invalid; 11] = [
    Invalid::NanPosition,
    Invalid::InfiniteAcceleration,
    Invalid::ZeroDt,
    Invalid::LongDt,
    Invalid::NanDt,
    Invalid::NonUnitQuaternion,
    Invalid::NanArmPose,
    Invalid::NanSetpointX,
    Invalid::VelocityOnlySetpoint,
    Invalid::InfiniteRate,
    Invalid::NanServoLoad,
];

// First frame of each phase.
const DISTURBANCE: usize = 40;
const PUSH: usize = 140;
const SETPOINT: usize = 200;
const ARM: usize = 280;
const EXTREME: usize = 340;
const INVALID: usize = EXTREME + EXTREMES.len();
const RECOVERY: usize = INVALID + INVALIDS.len();
const _: () = assert!(RECOVERY + 30 == FRAME_COUNT);

/// The phase of frame `index` (`None` past the end).
pub fn phase(index: usize) -> Option<Phase> {
    Some(match index {
        i if i < DISTURBANCE => Phase::Hover,
        i if i < PUSH => Phase::StepDisturbance,
        i if i < SETPOINT => Phase::Push,
        i if i < ARM => Phase::SetpointChange,
        i if i < EXTREME => Phase::ArmSweep,
        i if i < INVALID => Phase::Extreme(EXTREMES[i - EXTREME]),
        i if i < RECOVERY => Phase::Invalid(INVALIDS[i - INVALID]),
        i if i < FRAME_COUNT => Phase::Recovery,
        _ => return None,
    })
}

/// Hover point of the first phases, m.
const P0: [f32; 3] = [0.0, 0.0, 1.0];
/// The setpoint after the change, m, and its yaw, rad.
const P1: [f32; 3] = [0.5, -0.3, 1.3];
const YAW1: f32 = 0.6;
/// Step disturbance: displacement along y, m, its time constant, s; the
/// roll that holds the force, rad, and its time constant, s.
const DISTURBANCE_Y_M: f32 = 0.12;
const DISTURBANCE_TAU_S: f32 = 0.15;
const DISTURBANCE_ROLL_RAD: f32 = 0.085;
const ROLL_TAU_S: f32 = 0.05;
/// Push: peak-speed scale along x, m/s, and its time constant, s.
const PUSH_SPEED_MPS: f32 = 0.8;
const PUSH_TAU_S: f32 = 0.12;
/// Setpoint change: time constant of the base's approach, s.
const APPROACH_TAU_S: f32 = 0.25;

/// Frame `index` of the sequence (`None` past the end).
pub fn frame(index: usize) -> Option<Frame<f32>> {
    let phase = phase(index)?;
    let mut k = Kinematics::hover(index, P0, 0.0);
    let mut setpoint = Setpoint::hover(Vector3::from(P0), 0.0);
    let mut servo_torques_nm = None;
    let mut dt_s = DT_S;
    match phase {
        Phase::Hover => {}
        Phase::StepDisturbance => {
            let t = time_since(index, DISTURBANCE);
            let (y, vy, ay) = critically_damped(DISTURBANCE_Y_M, DISTURBANCE_TAU_S, t);
            k.position[1] += y;
            k.velocity[1] += vy;
            k.acceleration[1] = ay;
            let e = libm::expf(-t / ROLL_TAU_S);
            k.rpy[0] += -DISTURBANCE_ROLL_RAD * (1.0 - e);
            k.rates[0] += -DISTURBANCE_ROLL_RAD / ROLL_TAU_S * e;
            let load = 1.0 - libm::expf(-t / DISTURBANCE_TAU_S);
            servo_torques_nm = Some([0.01 * load, 0.02 * load, 0.015 * load]);
        }
        Phase::Push => {
            let t = time_since(index, PUSH);
            let ey = libm::expf(-t / 0.3);
            k.position[1] += DISTURBANCE_Y_M * ey;
            k.velocity[1] += -DISTURBANCE_Y_M / 0.3 * ey;
            k.acceleration[1] = DISTURBANCE_Y_M / 0.09 * ey;
            let er = libm::expf(-t / ROLL_TAU_S);
            k.rpy[0] += -DISTURBANCE_ROLL_RAD * er;
            k.rates[0] += DISTURBANCE_ROLL_RAD / ROLL_TAU_S * er;
            // x = A t e^{-t/τ}: out and back.
            let ex = libm::expf(-t / PUSH_TAU_S);
            let s = t / PUSH_TAU_S;
            k.position[0] += PUSH_SPEED_MPS * t * ex;
            k.velocity[0] += PUSH_SPEED_MPS * (1.0 - s) * ex;
            k.acceleration[0] = PUSH_SPEED_MPS * (s - 2.0) / PUSH_TAU_S * ex;
            k.rpy[1] += k.acceleration[0] / GRAVITY_MPS2;
        }
        Phase::SetpointChange => {
            k.approach(time_since(index, SETPOINT));
            setpoint = Setpoint::hover(Vector3::from(P1), YAW1);
            setpoint.ee_desired = Some(ArmPose::new(0.19, 0.2, -0.15));
        }
        Phase::ArmSweep => {
            // The base goes on approaching the new setpoint.
            k.approach(time_since(index, SETPOINT));
            let t = time_since(index, ARM);
            setpoint = Setpoint::hover(Vector3::from(P1), YAW1);
            setpoint.ee_desired = Some(ArmPose::new(
                0.175 + 0.035 * libm::sinf(TAU * t / 0.6),
                0.5 * libm::sinf(TAU * t / 0.45),
                0.4 * libm::cosf(TAU * t / 0.5),
            ));
            let w = libm::sinf(TAU * t / 0.3);
            servo_torques_nm = Some([0.1 * w, -0.08 * w, 0.05 * w]);
        }
        Phase::Extreme(x) => {
            k = Kinematics::hover(index, P1, YAW1);
            setpoint = Setpoint::hover(Vector3::from(P1), YAW1);
            match x {
                Extreme::LargestDt => dt_s = 0.039,
                Extreme::SmallestDt => dt_s = 0.0021,
                Extreme::Aggressive => {
                    k.rpy = [1.2, -0.9, YAW1];
                    k.rates = [8.0, -6.0, 3.0];
                    k.acceleration = [15.0, -20.0, 40.0];
                }
                Extreme::Inverted => k.rpy = [PI, 0.0, YAW1],
                Extreme::FarAway => k.position = [50.0, -50.0, 20.0],
                Extreme::Fast => k.velocity = [30.0, -25.0, 10.0],
                Extreme::YawWrap => {
                    k.rpy[2] = 3.13;
                    setpoint.yaw = -3.13;
                }
                Extreme::QuaternionAtTolerance => k.quaternion_scale = 1.0009,
                Extreme::UnreachableArm => setpoint.ee_desired = Some(ArmPose::new(0.30, 1.2, 0.0)),
                Extreme::ArmBoxCorner => {
                    setpoint.ee_desired = Some(ArmPose::new(0.13, 0.78, -0.78))
                }
                Extreme::HugeAcceleration => {
                    k.specific_force = Some([156.9, -156.9, 156.9]);
                }
                Extreme::HugeServoLoads => servo_torques_nm = Some([4.0, -4.0, 3.5]),
            }
        }
        Phase::Invalid(x) => {
            k = Kinematics::hover(index, P1, YAW1);
            setpoint = Setpoint::hover(Vector3::from(P1), YAW1);
            match x {
                Invalid::NanPosition => k.position[0] = f32::NAN,
                Invalid::InfiniteAcceleration => k.specific_force = Some([0.0, 0.0, f32::INFINITY]),
                Invalid::ZeroDt => dt_s = 0.0,
                Invalid::LongDt => dt_s = 0.06,
                Invalid::NanDt => dt_s = f32::NAN,
                Invalid::NonUnitQuaternion => k.quaternion_scale = 1.01,
                Invalid::NanArmPose => setpoint.ee_desired = Some(ArmPose::new(f32::NAN, 0.0, 0.0)),
                Invalid::NanSetpointX => setpoint.position_world.x = f32::NAN,
                Invalid::VelocityOnlySetpoint => {
                    setpoint.position_world = Vector3::repeat(f32::NAN)
                }
                Invalid::InfiniteRate => k.rates[1] = f32::NEG_INFINITY,
                Invalid::NanServoLoad => servo_torques_nm = Some([0.0, f32::NAN, 0.0]),
            }
        }
        Phase::Recovery => {
            k = Kinematics::hover(index, P1, YAW1);
            setpoint = Setpoint::hover(Vector3::from(P1), YAW1);
        }
    }
    let mut measurements = k.measurements();
    measurements.servo_torques_nm = servo_torques_nm;
    Some(Frame {
        measurements,
        setpoint,
        dt_s,
    })
}

/// Every frame, in order.
pub fn frames() -> impl Iterator<Item = Frame<f32>> {
    (0..FRAME_COUNT).filter_map(frame)
}

/// FNV-1a (32 bit) over the bits of every number of every frame, with a
/// word for each `Option`'s presence: equal fingerprints mean the host and
/// the firmware replayed the same inputs.
pub fn fingerprint() -> u32 {
    let mut h = Fnv1a::new();
    for f in frames() {
        let m = &f.measurements;
        let s = &f.setpoint;
        h.floats(m.state.position_world.as_slice());
        h.floats(m.state.velocity_world.as_slice());
        h.floats(m.state.attitude.coords.as_slice());
        h.floats(m.state.angular_velocity_body.as_slice());
        h.floats(m.specific_force_body.as_slice());
        match &m.servo_torques_nm {
            Some(t) => {
                h.word(1);
                h.floats(t);
            }
            None => h.word(0),
        }
        h.floats(s.position_world.as_slice());
        h.floats(s.velocity_world.as_slice());
        h.floats(s.acceleration_world.as_slice());
        h.floats(&[s.yaw]);
        match &s.ee_desired {
            Some(p) => {
                h.word(1);
                h.floats(&[p.z_e, p.theta_e, p.psi_e]);
            }
            None => h.word(0),
        }
        h.floats(&[f.dt_s]);
    }
    h.finish()
}

struct Fnv1a(u32);

impl Fnv1a {
    fn new() -> Self {
        Self(0x811c_9dc5)
    }
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ u32::from(b)).wrapping_mul(0x0100_0193);
        }
    }
    fn floats(&mut self, xs: &[f32]) {
        for x in xs {
            self.word(x.to_bits());
        }
    }
    fn finish(&self) -> u32 {
        self.0
    }
}

/// Seconds from frame `start` to frame `index`.
fn time_since(index: usize, start: usize) -> f32 {
    // The index difference converts exactly (it is below 2^24).
    (index - start) as f32 * DT_S
}

/// `d (1 - (1 + t/τ) e^{-t/τ})` and its first two derivatives: a critically
/// damped approach to `d`, at rest at both ends.
fn critically_damped(d: f32, tau: f32, t: f32) -> (f32, f32, f32) {
    let s = t / tau;
    let e = libm::expf(-s);
    (
        d * (1.0 - (1.0 + s) * e),
        d * s / tau * e,
        d * (1.0 - s) / (tau * tau) * e,
    )
}

/// A noise sample in `[-1, 1)` for frame `index` and channel `channel`: a
/// 32-bit integer hash (the `lowbias32` finaliser), its top 24 bits scaled
/// exactly.
fn noise(index: usize, channel: u32) -> f32 {
    let mut x = (index as u32).wrapping_mul(32).wrapping_add(channel);
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    (x >> 8) as f32 / 8_388_608.0 - 1.0
}

/// The base's motion at one frame, before it becomes [`Measurements`].
struct Kinematics {
    position: [f32; 3],
    velocity: [f32; 3],
    acceleration: [f32; 3],
    /// Roll, pitch, yaw, rad (Z-Y-X).
    rpy: [f32; 3],
    /// Body rates, rad/s.
    rates: [f32; 3],
    /// Overrides the accelerometer (else `Rᵀ (p̈ + g e3)` plus noise).
    specific_force: Option<[f32; 3]>,
    /// Scales the attitude quaternion (1 keeps it unit).
    quaternion_scale: f32,
    /// Accelerometer noise, m/s².
    accel_noise: [f32; 3],
}

impl Kinematics {
    /// Hover at `position`, yaw `yaw`, with the noise of frame `index`:
    /// 1 mm, 5 mm/s, 2 mrad, 10 mrad/s and 0.05 m/s² (uniform, peak).
    fn hover(index: usize, position: [f32; 3], yaw: f32) -> Self {
        let n = |c: u32, scale: f32| noise(index, c) * scale;
        Self {
            position: [
                position[0] + n(0, 1e-3),
                position[1] + n(1, 1e-3),
                position[2] + n(2, 1e-3),
            ],
            velocity: [n(3, 5e-3), n(4, 5e-3), n(5, 5e-3)],
            acceleration: [0.0; 3],
            rpy: [n(6, 2e-3), n(7, 2e-3), yaw + n(8, 2e-3)],
            rates: [n(9, 1e-2), n(10, 1e-2), n(11, 1e-2)],
            specific_force: None,
            quaternion_scale: 1.0,
            accel_noise: [n(12, 5e-2), n(13, 5e-2), n(14, 5e-2)],
        }
    }

    /// Adds the approach from `P0`, yaw 0, to `P1`, yaw `YAW1`, `t` s
    /// after the setpoint changed (critically damped).
    fn approach(&mut self, t: f32) {
        let (s, ds, dds) = critically_damped(1.0, APPROACH_TAU_S, t);
        for i in 0..3 {
            let d = P1[i] - P0[i];
            self.position[i] += d * s;
            self.velocity[i] += d * ds;
            self.acceleration[i] = d * dds;
        }
        self.rpy[2] += YAW1 * s;
        self.rates[2] += YAW1 * ds;
    }

    fn measurements(&self) -> Measurements<f32> {
        let [roll, pitch, yaw] = self.rpy;
        let (sr, cr) = (libm::sinf(0.5 * roll), libm::cosf(0.5 * roll));
        let (sp, cp) = (libm::sinf(0.5 * pitch), libm::cosf(0.5 * pitch));
        let (sy, cy) = (libm::sinf(0.5 * yaw), libm::cosf(0.5 * yaw));
        // q_z(ψ) q_y(θ) q_x(φ).
        let q = Quaternion::new(
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        );
        let specific_force_body = match self.specific_force {
            Some(f) => Vector3::from(f),
            None => {
                let a = Vector3::from(self.acceleration) + Vector3::new(0.0, 0.0, GRAVITY_MPS2);
                UnitQuaternion::new_unchecked(q).inverse_transform_vector(&a)
                    + Vector3::from(self.accel_noise)
            }
        };
        Measurements {
            state: BaseState {
                position_world: Vector3::from(self.position),
                velocity_world: Vector3::from(self.velocity),
                attitude: q * self.quaternion_scale,
                angular_velocity_body: Vector3::from(self.rates),
            },
            specific_force_body,
            servo_torques_nm: None,
        }
    }
}
