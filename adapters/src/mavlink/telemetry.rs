//! Telemetry from the autopilot into the controller's
//! [`Measurements`], with every message that cannot be trusted counted and
//! kept out, and the freshness gate that decides whether setpoints may be
//! streamed.
//!
//! | stream | message | gives |
//! | --- | --- | --- |
//! | attitude | ATTITUDE_QUATERNION (or ODOMETRY) | `W q_B`, body rates |
//! | position | LOCAL_POSITION_NED (or ODOMETRY) | `W p_B`, `W v_B` |
//! | IMU | HIGHRES_IMU | specific force (FRD accelerometer) |
//!
//! The specific force a step receives is the mean of the HIGHRES_IMU
//! samples accepted since the previous step took its measurements
//! ([`Tracker::take_measurements`]), or the previous step's value when none
//! came: a decimated accelerometer aliases its noise into the force
//! estimate (paper section IV-A-2), a mean over the control period is the
//! velocity change the thrust of that period gave. PX4 v1.16's SIH adds
//! 0.5, 1.7 and 1.4 m/s² of noise (x, y, z) to each accelerometer sample
//! while its rotors turn (`sih.cpp`, `reconstruct_sensors_signals`); at
//! PX4's default 50 Hz on the onboard link one sample in four reached the
//! estimate, and the admittance's reference acceleration, `f / M_v` with
//! `M_v` 0.28 of the vehicle's mass, turned it into 10-12° of tilt in a
//! still hover (docs/src/flying.md).
//!
//! The autopilot is the first system whose HEARTBEAT names an autopilot
//! (not MAV_AUTOPILOT_INVALID) and a vehicle type (not a GCS nor an onboard
//! controller); its system and component become the setpoints' target, and
//! telemetry from any other system is skipped.
//!
//! A message is skipped, and counted by its reason, when a value is not
//! finite, when its quaternion is not unit (to 1e-3), when its timestamp is
//! not newer than the last one of its stream (out of order), or when it is
//! older than the newest autopilot time by more than the stop age (stale).
//! Fifty out-of-order messages in a row on one stream are taken as an
//! autopilot reboot: the stream restarts from the next one.

use crate::frames::{attitude_enu_flu_from_ned_frd, enu_from_ned, flu_from_frd};
use ::mavlink::dialects::common::{
    MavAutopilot, MavFrame, MavLandedState, MavMessage, MavModeFlag, MavType,
};
use ::mavlink::MavHeader;
use apm_core::interface::{BaseState, Measurements};
use nalgebra::{Quaternion, Unit, UnitQuaternion, Vector3};
use std::time::{Duration, Instant};

/// Freshness thresholds of the setpoint stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Freshness {
    /// Streaming starts only when every stream is younger than this, s
    /// (default 0.2 s).
    pub start_age_s: f64,
    /// Streaming stops when any stream is older than this, s (default
    /// 0.5 s, so PX4's own offboard failsafe, COM_OF_LOSS_T, takes over).
    pub stop_age_s: f64,
    /// Streaming stops when the autopilot's HEARTBEAT is older than this, s
    /// (three missed 1 Hz heartbeats).
    pub heartbeat_timeout_s: f64,
}

impl Default for Freshness {
    fn default() -> Self {
        Self {
            start_age_s: 0.2,
            stop_age_s: 0.5,
            heartbeat_timeout_s: 3.0,
        }
    }
}

/// The three telemetry streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Attitude and body rates.
    Attitude,
    /// Position and velocity.
    Position,
    /// Accelerometer.
    Imu,
}

impl Stream {
    /// All of them.
    pub const ALL: [Stream; 3] = [Stream::Attitude, Stream::Position, Stream::Imu];

    /// Name for the log.
    pub fn name(self) -> &'static str {
        match self {
            Stream::Attitude => "attitude",
            Stream::Position => "position",
            Stream::Imu => "imu",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Why a telemetry message was kept out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Skip {
    /// No autopilot heartbeat yet, so no system to trust.
    NoAutopilot,
    /// From another system or component.
    Foreign,
    /// A value is NaN or infinite.
    NonFinite,
    /// The quaternion is not unit.
    NonUnitQuaternion,
    /// Not newer than the last of its stream.
    OutOfOrder,
    /// Older than the newest autopilot time by more than the stop age.
    Stale,
    /// An ODOMETRY in frames other than LOCAL_NED / BODY_FRD.
    UnsupportedFrame,
}

/// Counts of what the tracker accepted and skipped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TelemetryCounters {
    /// Messages accepted into a stream.
    pub accepted: u64,
    /// Autopilot heartbeats.
    pub heartbeats: u64,
    /// Skipped: before any autopilot heartbeat.
    pub no_autopilot: u64,
    /// Skipped: another system.
    pub foreign: u64,
    /// Skipped: non-finite values.
    pub non_finite: u64,
    /// Skipped: non-unit quaternion.
    pub non_unit_quaternion: u64,
    /// Skipped: out-of-order timestamp.
    pub out_of_order: u64,
    /// Skipped: stale timestamp.
    pub stale: u64,
    /// Skipped: ODOMETRY frames not supported.
    pub unsupported_frame: u64,
    /// Streams restarted after a run of out-of-order timestamps.
    pub resyncs: u64,
}

impl TelemetryCounters {
    fn count(&mut self, s: Skip) {
        match s {
            Skip::NoAutopilot => self.no_autopilot += 1,
            Skip::Foreign => self.foreign += 1,
            Skip::NonFinite => self.non_finite += 1,
            Skip::NonUnitQuaternion => self.non_unit_quaternion += 1,
            Skip::OutOfOrder => self.out_of_order += 1,
            Skip::Stale => self.stale += 1,
            Skip::UnsupportedFrame => self.unsupported_frame += 1,
        }
    }

    /// Messages skipped for any reason.
    pub fn skipped(&self) -> u64 {
        self.no_autopilot
            + self.foreign
            + self.non_finite
            + self.non_unit_quaternion
            + self.out_of_order
            + self.stale
            + self.unsupported_frame
    }
}

/// What one message did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ingest {
    /// The autopilot's heartbeat (the first one locks the target).
    Heartbeat {
        /// Whether this one locked the target.
        locked: bool,
    },
    /// A sample of these streams was taken.
    Accepted(&'static [Stream]),
    /// Kept out, for this reason.
    Skipped(Skip),
    /// Not telemetry (e.g. a COMMAND_ACK, another vehicle's status).
    Ignored,
}

#[derive(Clone, Copy, Debug)]
struct Slot {
    /// Autopilot time of the sample, µs since its boot.
    boot_us: u64,
    received: Instant,
    rejects_in_a_row: u32,
}

/// The newest accepted telemetry and what was skipped.
#[derive(Clone, Debug)]
pub struct Tracker {
    freshness: Freshness,
    target: Option<(u8, u8)>,
    heartbeat_at: Option<Instant>,
    slots: [Option<Slot>; 3],
    newest_boot_us: u64,
    attitude: UnitQuaternion<f64>,
    rates_flu: Vector3<f64>,
    position_enu: Vector3<f64>,
    velocity_enu: Vector3<f64>,
    specific_force_flu: Vector3<f64>,
    /// Sum and count of the IMU samples since the last
    /// [`Tracker::take_measurements`].
    imu_sum_flu: Vector3<f64>,
    imu_pending: u32,
    /// The specific force the last step took.
    imu_taken_flu: Option<Vector3<f64>>,
    counters: TelemetryCounters,
    /// The armed flag of the autopilot's last heartbeat.
    armed: Option<bool>,
    /// The `custom_mode` of the autopilot's last heartbeat (PX4: the main
    /// mode in bits 16-23, OFFBOARD = 6).
    custom_mode: Option<u32>,
    /// The landed state of its last EXTENDED_SYS_STATE.
    landed_state: Option<MavLandedState>,
}

/// PX4's main mode of a heartbeat's `custom_mode` (bits 16-23:
/// `px4_custom_mode.h`, MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5,
/// OFFBOARD 6, STABILIZED 7).
pub fn px4_main_mode(custom_mode: u32) -> u8 {
    ((custom_mode >> 16) & 0xff) as u8
}

/// PX4's OFFBOARD main mode ([`px4_main_mode`]).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;

/// The message ids of ATTITUDE_QUATERNION, LOCAL_POSITION_NED and
/// HIGHRES_IMU, the three streams' messages, in that order (the order of
/// `apm vehicle`'s telemetry and of the stream-rate requests).
pub const TELEMETRY_IDS: [u32; 3] = [
    <::mavlink::dialects::common::ATTITUDE_QUATERNION_DATA as ::mavlink::MessageData>::ID,
    <::mavlink::dialects::common::LOCAL_POSITION_NED_DATA as ::mavlink::MessageData>::ID,
    <::mavlink::dialects::common::HIGHRES_IMU_DATA as ::mavlink::MessageData>::ID,
];

/// A reboot is assumed after this many out-of-order samples in a row.
const RESYNC_AFTER: u32 = 50;

/// At most this many IMU samples are averaged into one step's specific
/// force; past it the mean starts again from the newest sample (a step
/// that came this late is refused by the freshness gate anyway, and the
/// sum stays bounded).
pub const IMU_MEAN_MAX_SAMPLES: u32 = 64;

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(x as f64, y as f64, z as f64)
}

fn unit(q: [f32; 4]) -> Result<UnitQuaternion<f64>, Skip> {
    let q = Quaternion::new(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
    if (q.norm() - 1.0).abs() > apm_core::interface::QUATERNION_NORM_TOLERANCE {
        return Err(Skip::NonUnitQuaternion);
    }
    Ok(Unit::new_normalize(q))
}

impl Tracker {
    /// An empty tracker.
    pub fn new(freshness: Freshness) -> Self {
        Self {
            freshness,
            target: None,
            heartbeat_at: None,
            slots: [None; 3],
            newest_boot_us: 0,
            attitude: UnitQuaternion::identity(),
            rates_flu: Vector3::zeros(),
            position_enu: Vector3::zeros(),
            velocity_enu: Vector3::zeros(),
            specific_force_flu: Vector3::zeros(),
            imu_sum_flu: Vector3::zeros(),
            imu_pending: 0,
            imu_taken_flu: None,
            counters: TelemetryCounters::default(),
            armed: None,
            custom_mode: None,
            landed_state: None,
        }
    }

    /// Whether the autopilot's last heartbeat said armed (`None`: none yet).
    pub fn armed(&self) -> Option<bool> {
        self.armed
    }

    /// The `custom_mode` of the autopilot's last heartbeat (`None`: none
    /// yet). PX4 puts its main mode in bits 16-23 ([`px4_main_mode`]).
    pub fn custom_mode(&self) -> Option<u32> {
        self.custom_mode
    }

    /// The autopilot's last reported landed state (EXTENDED_SYS_STATE;
    /// `None`: none yet).
    pub fn landed_state(&self) -> Option<MavLandedState> {
        self.landed_state
    }

    /// The freshness thresholds.
    pub fn freshness(&self) -> Freshness {
        self.freshness
    }

    /// The autopilot's system and component, once its heartbeat came.
    pub fn target(&self) -> Option<(u8, u8)> {
        self.target
    }

    /// What was accepted and skipped.
    pub fn counters(&self) -> TelemetryCounters {
        self.counters
    }

    /// Newest accepted position (ENU world), m.
    pub fn position_enu(&self) -> Option<Vector3<f64>> {
        self.slots[Stream::Position.index()].map(|_| self.position_enu)
    }

    /// Newest accepted attitude `W q_B`.
    pub fn attitude_enu_flu(&self) -> Option<UnitQuaternion<f64>> {
        self.slots[Stream::Attitude.index()].map(|_| self.attitude)
    }

    /// Autopilot time of the newest accepted sample, s since its boot.
    pub fn autopilot_time_s(&self) -> f64 {
        self.newest_boot_us as f64 * 1e-6
    }

    /// Age of each stream at `now`, s (`None`: never received).
    pub fn ages_s(&self, now: Instant) -> [Option<f64>; 3] {
        self.slots.map(|s| s.map(|s| age(now, s.received)))
    }

    /// Age of the autopilot's heartbeat at `now`, s.
    pub fn heartbeat_age_s(&self, now: Instant) -> Option<f64> {
        self.heartbeat_at.map(|t| age(now, t))
    }

    /// Takes one message received at `now`.
    pub fn ingest(&mut self, header: &MavHeader, message: &MavMessage, now: Instant) -> Ingest {
        let r = self.classify(header, message, now);
        match r {
            Ingest::Skipped(s) => self.counters.count(s),
            Ingest::Accepted(_) => self.counters.accepted += 1,
            Ingest::Heartbeat { .. } => self.counters.heartbeats += 1,
            Ingest::Ignored => {}
        }
        r
    }

    fn classify(&mut self, header: &MavHeader, message: &MavMessage, now: Instant) -> Ingest {
        if let MavMessage::HEARTBEAT(hb) = message {
            let vehicle = hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                && !matches!(
                    hb.mavtype,
                    MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER
                );
            if !vehicle {
                return Ingest::Ignored;
            }
            // A system id past one byte (the mavlink crate's 32-bit
            // extension) is no PX4's.
            let Ok(system) = u8::try_from(header.system_id) else {
                return Ingest::Skipped(Skip::Foreign);
            };
            let id = (system, header.component_id);
            let armed = hb
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            return match self.target {
                None => {
                    self.target = Some(id);
                    self.heartbeat_at = Some(now);
                    self.armed = Some(armed);
                    self.custom_mode = Some(hb.custom_mode);
                    Ingest::Heartbeat { locked: true }
                }
                Some(t) if t == id => {
                    self.heartbeat_at = Some(now);
                    self.armed = Some(armed);
                    self.custom_mode = Some(hb.custom_mode);
                    Ingest::Heartbeat { locked: false }
                }
                Some(_) => Ingest::Skipped(Skip::Foreign),
            };
        }
        if let MavMessage::EXTENDED_SYS_STATE(e) = message {
            if self
                .target
                .is_some_and(|(s, c)| (u32::from(s), c) == (header.system_id, header.component_id))
            {
                self.landed_state = Some(e.landed_state);
            }
            return Ingest::Ignored;
        }
        let telemetry = matches!(
            message,
            MavMessage::ATTITUDE_QUATERNION(_)
                | MavMessage::LOCAL_POSITION_NED(_)
                | MavMessage::HIGHRES_IMU(_)
                | MavMessage::ODOMETRY(_)
        );
        if !telemetry {
            return Ingest::Ignored;
        }
        match self.target {
            None => return Ingest::Skipped(Skip::NoAutopilot),
            Some((sys, _)) if u32::from(sys) != header.system_id => {
                return Ingest::Skipped(Skip::Foreign)
            }
            Some(_) => {}
        }
        match self.take(message, now) {
            Ok(streams) => Ingest::Accepted(streams),
            Err(s) => Ingest::Skipped(s),
        }
    }

    /// Checks a sample's time against its streams; on success marks them.
    fn stamp(&mut self, streams: &[Stream], boot_us: u64, now: Instant) -> Result<(), Skip> {
        let stop_us = (self.freshness.stop_age_s * 1e6) as u64;
        for &s in streams {
            if let Some(slot) = &mut self.slots[s.index()] {
                if boot_us <= slot.boot_us {
                    slot.rejects_in_a_row += 1;
                    if slot.rejects_in_a_row < RESYNC_AFTER {
                        return Err(Skip::OutOfOrder);
                    }
                    // A reboot: restart every stream from here.
                    self.slots = [None; 3];
                    self.imu_sum_flu = Vector3::zeros();
                    self.imu_pending = 0;
                    self.imu_taken_flu = None;
                    self.newest_boot_us = 0;
                    self.counters.resyncs += 1;
                    break;
                }
            }
        }
        // Saturating: a sample stamped near u64::MAX (HIGHRES_IMU's and
        // ODOMETRY's `time_usec` come straight off the wire) overflowed
        // here, found by the `mavlink_rx` fuzz target.
        if boot_us.saturating_add(stop_us) < self.newest_boot_us {
            return Err(Skip::Stale);
        }
        for &s in streams {
            self.slots[s.index()] = Some(Slot {
                boot_us,
                received: now,
                rejects_in_a_row: 0,
            });
        }
        self.newest_boot_us = self.newest_boot_us.max(boot_us);
        Ok(())
    }

    fn take(&mut self, message: &MavMessage, now: Instant) -> Result<&'static [Stream], Skip> {
        match message {
            MavMessage::ATTITUDE_QUATERNION(a) => {
                if !finite(&[
                    a.q1,
                    a.q2,
                    a.q3,
                    a.q4,
                    a.rollspeed,
                    a.pitchspeed,
                    a.yawspeed,
                ]) {
                    return Err(Skip::NonFinite);
                }
                let q = unit([a.q1, a.q2, a.q3, a.q4])?;
                self.stamp(&[Stream::Attitude], a.time_boot_ms as u64 * 1000, now)?;
                self.attitude = attitude_enu_flu_from_ned_frd(&q);
                self.rates_flu = flu_from_frd(&v3(a.rollspeed, a.pitchspeed, a.yawspeed));
                Ok(&[Stream::Attitude])
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                if !finite(&[p.x, p.y, p.z, p.vx, p.vy, p.vz]) {
                    return Err(Skip::NonFinite);
                }
                self.stamp(&[Stream::Position], p.time_boot_ms as u64 * 1000, now)?;
                self.position_enu = enu_from_ned(&v3(p.x, p.y, p.z));
                self.velocity_enu = enu_from_ned(&v3(p.vx, p.vy, p.vz));
                Ok(&[Stream::Position])
            }
            MavMessage::HIGHRES_IMU(m) => {
                if !finite(&[m.xacc, m.yacc, m.zacc]) {
                    return Err(Skip::NonFinite);
                }
                self.stamp(&[Stream::Imu], m.time_usec, now)?;
                let f = flu_from_frd(&v3(m.xacc, m.yacc, m.zacc));
                self.specific_force_flu = f;
                if self.imu_pending >= IMU_MEAN_MAX_SAMPLES {
                    self.imu_sum_flu = Vector3::zeros();
                    self.imu_pending = 0;
                }
                self.imu_sum_flu += f;
                self.imu_pending += 1;
                Ok(&[Stream::Imu])
            }
            MavMessage::ODOMETRY(o) => {
                if o.frame_id != MavFrame::MAV_FRAME_LOCAL_NED
                    || o.child_frame_id != MavFrame::MAV_FRAME_BODY_FRD
                {
                    return Err(Skip::UnsupportedFrame);
                }
                let vals = [
                    o.x,
                    o.y,
                    o.z,
                    o.vx,
                    o.vy,
                    o.vz,
                    o.rollspeed,
                    o.pitchspeed,
                    o.yawspeed,
                ];
                if !finite(&vals) || !finite(&o.q) {
                    return Err(Skip::NonFinite);
                }
                let q = unit(o.q)?;
                self.stamp(&[Stream::Attitude, Stream::Position], o.time_usec, now)?;
                let att = attitude_enu_flu_from_ned_frd(&q);
                self.attitude = att;
                self.rates_flu = flu_from_frd(&v3(o.rollspeed, o.pitchspeed, o.yawspeed));
                self.position_enu = enu_from_ned(&v3(o.x, o.y, o.z));
                // BODY_FRD child frame: the velocity is in the body.
                self.velocity_enu = att * flu_from_frd(&v3(o.vx, o.vy, o.vz));
                Ok(&[Stream::Attitude, Stream::Position])
            }
            _ => Err(Skip::UnsupportedFrame),
        }
    }

    /// The newest accepted specific force (FLU body), m/s², one sample.
    pub fn specific_force_flu(&self) -> Option<Vector3<f64>> {
        self.slots[Stream::Imu.index()].map(|_| self.specific_force_flu)
    }

    /// IMU samples accepted since the last [`Tracker::take_measurements`].
    pub fn imu_samples_pending(&self) -> u32 {
        self.imu_pending
    }

    /// The specific force a step taking its input now would get: the mean
    /// of the samples since the last [`Tracker::take_measurements`] (module
    /// doc), or, when none came, what the last step took.
    fn specific_force_mean_flu(&self) -> Vector3<f64> {
        if self.imu_pending > 0 {
            self.imu_sum_flu / f64::from(self.imu_pending)
        } else {
            // Nothing taken yet: the newest sample.
            self.imu_taken_flu.unwrap_or(self.specific_force_flu)
        }
    }

    /// [`Tracker::measurements`], and the IMU mean starts again: what one
    /// control step calls.
    pub fn take_measurements(&mut self, now: Instant) -> Option<Measurements<f64>> {
        let m = self.measurements(now)?;
        self.imu_taken_flu = Some(m.specific_force_body);
        self.imu_sum_flu = Vector3::zeros();
        self.imu_pending = 0;
        Some(m)
    }

    /// The controller's input from the newest samples (the specific force
    /// as the mean of the module doc), when every stream has one no older
    /// than the stop age at `now`. Takes nothing: see
    /// [`Tracker::take_measurements`].
    pub fn measurements(&self, now: Instant) -> Option<Measurements<f64>> {
        let stop = self.freshness.stop_age_s;
        if !self
            .ages_s(now)
            .iter()
            .all(|a| a.is_some_and(|a| a <= stop))
        {
            return None;
        }
        Some(Measurements {
            state: BaseState {
                position_world: self.position_enu,
                velocity_world: self.velocity_enu,
                attitude: self.attitude.into_inner(),
                angular_velocity_body: self.rates_flu,
            },
            specific_force_body: self.specific_force_mean_flu(),
            servo_torques_nm: None,
        })
    }

    /// Whether telemetry is fresh enough to start (`start = true`) or to
    /// keep streaming, and if not, why.
    pub fn check(&self, now: Instant, start: bool) -> Result<(), String> {
        let f = self.freshness;
        let limit = if start { f.start_age_s } else { f.stop_age_s };
        match self.heartbeat_age_s(now) {
            None => return Err("no autopilot heartbeat".into()),
            Some(a) if a > f.heartbeat_timeout_s => {
                return Err(format!(
                    "autopilot heartbeat {a:.2} s old (limit {} s)",
                    f.heartbeat_timeout_s
                ))
            }
            Some(_) => {}
        }
        for (s, a) in Stream::ALL.iter().zip(self.ages_s(now)) {
            match a {
                None => return Err(format!("no {} telemetry yet", s.name())),
                Some(a) if a > limit => {
                    return Err(format!(
                        "{} telemetry {a:.3} s old (limit {limit} s)",
                        s.name()
                    ))
                }
                Some(_) => {}
            }
        }
        Ok(())
    }
}

fn age(now: Instant, then: Instant) -> f64 {
    now.checked_duration_since(then)
        .unwrap_or(Duration::ZERO)
        .as_secs_f64()
}

/// Whether setpoints are being streamed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GateState {
    /// Waiting for fresh telemetry (never streamed, or stopped).
    Waiting,
    /// Streaming since this instant.
    Streaming(Instant),
}

/// A change of the gate, for the log.
#[derive(Clone, Debug, PartialEq)]
pub enum GateEvent {
    /// Streaming starts: every stream younger than the start age.
    Started,
    /// Streaming stops, for this reason (PX4's failsafe takes over).
    Stopped(String),
}

/// Start at fresh telemetry, stop at stale: the hysteresis of the offboard rules
/// (start within 0.2 s, stop beyond 0.5 s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gate {
    state: GateState,
}

impl Default for Gate {
    fn default() -> Self {
        Self {
            state: GateState::Waiting,
        }
    }
}

impl Gate {
    /// The state.
    pub fn state(&self) -> GateState {
        self.state
    }

    /// Whether setpoints may be sent.
    pub fn streaming(&self) -> bool {
        matches!(self.state, GateState::Streaming(_))
    }

    /// Seconds streamed without a break, at `now`.
    pub fn streamed_s(&self, now: Instant) -> f64 {
        match self.state {
            GateState::Streaming(t) => age(now, t),
            GateState::Waiting => 0.0,
        }
    }

    /// Updates the gate from the tracker at `now`.
    pub fn update(&mut self, tracker: &Tracker, now: Instant) -> Option<GateEvent> {
        match self.state {
            GateState::Waiting => tracker.check(now, true).ok().map(|()| {
                self.state = GateState::Streaming(now);
                GateEvent::Started
            }),
            GateState::Streaming(_) => tracker.check(now, false).err().map(|why| {
                self.state = GateState::Waiting;
                GateEvent::Stopped(why)
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::common::{
        MavModeFlag, MavState, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
        LOCAL_POSITION_NED_DATA,
    };

    const AP: MavHeader = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };

    fn hb(autopilot: MavAutopilot, mavtype: MavType) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn att(ms: u32, q1: f32) -> MavMessage {
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: ms,
            q1,
            q2: 0.0,
            q3: 0.0,
            q4: 0.0,
            rollspeed: 0.1,
            pitchspeed: 0.2,
            yawspeed: 0.3,
        })
    }

    fn pos(ms: u32, z: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x: 1.0,
            y: 2.0,
            z,
            vx: 0.5,
            vy: 0.0,
            vz: 0.0,
        })
    }

    fn imu(us: u64) -> MavMessage {
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: us,
            zacc: -9.81,
            ..Default::default()
        })
    }

    fn fed(t0: Instant, ms: u32) -> Tracker {
        let mut tr = Tracker::new(Freshness::default());
        tr.ingest(
            &AP,
            &hb(MavAutopilot::MAV_AUTOPILOT_PX4, MavType::MAV_TYPE_QUADROTOR),
            t0,
        );
        tr.ingest(&AP, &att(ms, 1.0), t0);
        tr.ingest(&AP, &pos(ms, -1.5), t0);
        tr.ingest(&AP, &imu(ms as u64 * 1000), t0);
        tr
    }

    /// The `mavlink_rx` fuzz target's crash (`fuzz/seeds/mavlink_rx/
    /// crash_stamp_overflow`): an IMU time stamp near u64::MAX overflowed
    /// the staleness sum (a panic with overflow checks, a wrong verdict
    /// without). It is a sample like any other, and older ones after it are
    /// out of order.
    #[test]
    fn a_time_stamp_near_u64_max_does_not_overflow() {
        let t0 = Instant::now();
        let mut tr = fed(t0, 100);
        assert!(matches!(
            tr.ingest(&AP, &imu(u64::MAX - 1), t0),
            Ingest::Accepted(_)
        ));
        assert_eq!(
            tr.ingest(&AP, &imu(200_000), t0),
            Ingest::Skipped(Skip::OutOfOrder)
        );
        assert!(matches!(
            tr.ingest(&AP, &imu(u64::MAX), t0),
            Ingest::Accepted(_)
        ));
    }

    fn imu_x(us: u64, xacc: f32) -> MavMessage {
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: us,
            xacc,
            zacc: -9.81,
            ..Default::default()
        })
    }

    /// Each step takes the mean of the accelerometer samples since the
    /// previous step (FRD x is FLU x); a step with none new takes the
    /// previous step's value again, not the newest sample alone.
    #[test]
    fn a_step_takes_the_mean_of_the_imu_samples_since_the_last() {
        let t0 = Instant::now();
        let mut tr = fed(t0, 100);
        // The first step: the one sample there is.
        let m = tr.take_measurements(t0).unwrap();
        assert_eq!(m.specific_force_body.x, 0.0);
        assert_eq!(tr.imu_samples_pending(), 0);
        for (k, x) in [1.0f32, 2.0, 6.0].into_iter().enumerate() {
            tr.ingest(&AP, &imu_x(101_000 + 1000 * k as u64, x), t0);
        }
        assert_eq!(tr.imu_samples_pending(), 3);
        // Looking does not take.
        assert_eq!(tr.measurements(t0).unwrap().specific_force_body.x, 3.0);
        assert_eq!(tr.imu_samples_pending(), 3);
        assert_eq!(tr.take_measurements(t0).unwrap().specific_force_body.x, 3.0);
        // Nothing new: the last step's mean, though the newest sample is 6.
        assert_eq!(tr.specific_force_flu().unwrap().x, 6.0);
        assert_eq!(tr.take_measurements(t0).unwrap().specific_force_body.x, 3.0);
        // A refused sample is not averaged in.
        tr.ingest(&AP, &imu_x(104_000, -8.0), t0);
        assert_eq!(
            tr.ingest(&AP, &imu_x(104_000, 100.0), t0),
            Ingest::Skipped(Skip::OutOfOrder)
        );
        assert_eq!(
            tr.take_measurements(t0).unwrap().specific_force_body.x,
            -8.0
        );
    }

    /// Past [`IMU_MEAN_MAX_SAMPLES`] untaken samples the mean starts again
    /// from the newest: the sum stays bounded however long no step comes.
    #[test]
    fn the_imu_mean_is_over_at_most_its_cap_of_samples() {
        let t0 = Instant::now();
        let mut tr = fed(t0, 100);
        tr.take_measurements(t0).unwrap();
        let n = IMU_MEAN_MAX_SAMPLES as u64;
        for k in 0..n {
            tr.ingest(&AP, &imu_x(101_000 + k, 1.0), t0);
        }
        assert_eq!(tr.imu_samples_pending(), IMU_MEAN_MAX_SAMPLES);
        tr.ingest(&AP, &imu_x(101_000 + n, 5.0), t0);
        tr.ingest(&AP, &imu_x(101_001 + n, 7.0), t0);
        assert_eq!(tr.imu_samples_pending(), 2);
        assert_eq!(tr.take_measurements(t0).unwrap().specific_force_body.x, 6.0);
    }

    #[test]
    fn telemetry_becomes_enu_flu_measurements() {
        let t0 = Instant::now();
        let tr = fed(t0, 100);
        assert_eq!(tr.target(), Some((1, 1)));
        let m = tr.measurements(t0).unwrap();
        // NED (1, 2, −1.5) is ENU (2, 1, 1.5); NED velocity north is ENU y.
        assert_eq!(m.state.position_world, Vector3::new(2.0, 1.0, 1.5));
        assert_eq!(m.state.velocity_world, Vector3::new(0.0, 0.5, 0.0));
        // FRD rates (p, q, r) are FLU (p, −q, −r).
        let w = m.state.angular_velocity_body;
        assert!((w - Vector3::new(0.1, -0.2, -0.3)).norm() < 1e-7, "{w}");
        assert!((m.specific_force_body.z - 9.81).abs() < 1e-6);
        // NED identity is FLU facing north: yaw +90° in ENU.
        let yaw = apm_core::rotation::yaw_of(&Unit::new_normalize(m.state.attitude));
        assert!((yaw - core::f64::consts::FRAC_PI_2).abs() < 1e-6, "{yaw}");
    }

    #[test]
    fn bad_messages_are_counted_and_kept_out() {
        let t0 = Instant::now();
        let mut tr = fed(t0, 100);
        assert_eq!(
            tr.ingest(&AP, &att(100, 1.0), t0),
            Ingest::Skipped(Skip::OutOfOrder)
        );
        assert_eq!(
            tr.ingest(&AP, &att(90, 1.0), t0),
            Ingest::Skipped(Skip::OutOfOrder)
        );
        assert_eq!(
            tr.ingest(&AP, &att(101, f32::NAN), t0),
            Ingest::Skipped(Skip::NonFinite)
        );
        assert_eq!(
            tr.ingest(&AP, &att(102, 1.1), t0),
            Ingest::Skipped(Skip::NonUnitQuaternion)
        );
        assert_eq!(
            tr.ingest(&AP, &pos(103, f32::INFINITY), t0),
            Ingest::Skipped(Skip::NonFinite)
        );
        let other = MavHeader { system_id: 9, ..AP };
        assert_eq!(
            tr.ingest(&other, &pos(104, -1.0), t0),
            Ingest::Skipped(Skip::Foreign)
        );
        // mavlink 0.21's 32-bit system id: one whose low byte is the
        // autopilot's is still another system (no truncation).
        let wide = MavHeader {
            system_id: AP.system_id + 256,
            ..AP
        };
        assert_eq!(
            tr.ingest(&wide, &pos(105, -1.0), t0),
            Ingest::Skipped(Skip::Foreign)
        );
        // The position stream moves on to 2000 ms; an IMU sample of 1000 ms
        // is then more than 0.5 s behind the autopilot's newest time.
        assert!(matches!(
            tr.ingest(&AP, &pos(2000, -1.0), t0),
            Ingest::Accepted(_)
        ));
        assert_eq!(
            tr.ingest(&AP, &imu(1_000_000), t0),
            Ingest::Skipped(Skip::Stale)
        );
        let c = tr.counters();
        assert_eq!(
            (
                c.out_of_order,
                c.non_finite,
                c.non_unit_quaternion,
                c.foreign,
                c.stale
            ),
            (2, 2, 1, 2, 1)
        );
        assert_eq!(c.skipped(), 8);
        // None of it reached the measurements: z is still the 2000 ms one.
        let m = tr.measurements(t0).unwrap();
        assert_eq!(m.state.position_world.z, 1.0);
        assert!(m.state.attitude.w.is_finite());
    }

    #[test]
    fn telemetry_before_a_heartbeat_and_from_a_gcs_is_not_trusted() {
        let t0 = Instant::now();
        let mut tr = Tracker::new(Freshness::default());
        assert_eq!(
            tr.ingest(&AP, &att(1, 1.0), t0),
            Ingest::Skipped(Skip::NoAutopilot)
        );
        let gcs = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        assert_eq!(
            tr.ingest(
                &gcs,
                &hb(MavAutopilot::MAV_AUTOPILOT_INVALID, MavType::MAV_TYPE_GCS),
                t0
            ),
            Ingest::Ignored
        );
        assert_eq!(tr.target(), None);
    }

    #[test]
    fn reboot_resyncs_after_fifty_out_of_order_samples() {
        let t0 = Instant::now();
        let mut tr = fed(t0, 60_000);
        for k in 0..(RESYNC_AFTER - 1) {
            assert_eq!(
                tr.ingest(&AP, &att(10 + k, 1.0), t0),
                Ingest::Skipped(Skip::OutOfOrder)
            );
        }
        assert!(matches!(
            tr.ingest(&AP, &att(100, 1.0), t0),
            Ingest::Accepted(_)
        ));
        assert_eq!(tr.counters().resyncs, 1);
    }

    #[test]
    fn gate_starts_fresh_and_stops_stale_with_a_reason() {
        let t0 = Instant::now();
        let tr = fed(t0, 100);
        let mut g = Gate::default();
        // 0.25 s after the samples: too old to start (0.2 s).
        assert_eq!(g.update(&tr, t0 + Duration::from_millis(250)), None);
        assert!(!g.streaming());
        assert_eq!(
            g.update(&tr, t0 + Duration::from_millis(150)),
            Some(GateEvent::Started)
        );
        // 0.45 s: still within the stop age (0.5 s).
        assert_eq!(g.update(&tr, t0 + Duration::from_millis(450)), None);
        assert!((g.streamed_s(t0 + Duration::from_millis(450)) - 0.3).abs() < 1e-9);
        match g.update(&tr, t0 + Duration::from_millis(510)) {
            Some(GateEvent::Stopped(why)) => {
                assert!(why.contains("attitude telemetry 0.510 s old"), "{why}")
            }
            e => panic!("{e:?}"),
        }
        assert!(tr.measurements(t0 + Duration::from_millis(510)).is_none());
    }
}
