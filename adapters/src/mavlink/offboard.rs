//! The companion computer's side of PX4 offboard control: telemetry in,
//! SET_ATTITUDE_TARGET and HEARTBEAT out, and its safety rules.
//!
//! - No setpoint leaves before every telemetry stream is younger than
//!   0.2 s; streaming stops as soon as one is older than 0.5 s (checked
//!   again at every send), so PX4's own offboard-loss failsafe
//!   (COM_OF_LOSS_T, COM_OBL_RC_ACT) takes over; each change is reported as
//!   a [`GateEvent`] with its reason.
//! - The vehicle is never armed nor switched to offboard unless
//!   [`OffboardConfig::offboard_mode`] is set, and then only after 1 s of
//!   uninterrupted streaming (PX4 refuses offboard without a setpoint
//!   stream above 2 Hz).
//! - HEARTBEAT at 1 Hz as MAV_TYPE_ONBOARD_CONTROLLER, from the start.
//! - [`Offboard::hand_over_to_land`] ends offboard control for good: no
//!   setpoint leaves after it, and MAV_CMD_NAV_LAND asks the autopilot's
//!   land mode (PX4: AUTO.LAND at the present position), repeated each
//!   second until acknowledged (the flight-envelope issue: a controller
//!   that refuses its input must not leave the vehicle to a setpoint
//!   timeout alone).
//! - [`OffboardConfig::stream_rates`]: once the autopilot's heartbeat
//!   came, MAV_CMD_SET_MESSAGE_INTERVAL asks for ATTITUDE_QUATERNION,
//!   LOCAL_POSITION_NED and HIGHRES_IMU at the control loop's rates
//!   ([`StreamRates::for_loop`]), repeated each second until each is
//!   answered, at most [`RATE_REQUESTS_MAX`] times. PX4 v1.16 streams 50,
//!   30 and 50 Hz on its onboard link by default (measured on its SITL):
//!   a 100 Hz loop saw every position twice or thrice, and one
//!   accelerometer sample in four.

use super::codec::{Frame, FrameError, LinkCounters};
use super::link::{Endpoint, EndpointError, Link};
use super::setpoint::encode_attitude_target;
use super::telemetry::{Freshness, Gate, GateEvent, Ingest, Skip, TelemetryCounters, Tracker};
use super::thrust::{Normalised, ThrustCurve, ThrustError};
use super::tlog::{unix_time_us, TlogWriter};
use ::mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType, COMMAND_LONG_DATA,
    HEARTBEAT_DATA,
};
use ::mavlink::MavHeader;
use apm_core::interface::{Command, Measurements};
use std::io;
use std::path::Path;
use std::time::{Duration, Instant};

/// PX4's custom main mode number of OFFBOARD (`px4_custom_mode.h`).
pub const PX4_MAIN_MODE_OFFBOARD: u8 = 6;

/// MAVLink component id of an onboard computer (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const COMPONENT_ONBOARD_COMPUTER: u8 = 191;

/// MAVLink component id of an autopilot (MAV_COMP_ID_AUTOPILOT1).
pub const COMPONENT_AUTOPILOT: u8 = 1;

/// Streamed setpoints needed before asking for offboard mode, s.
pub const OFFBOARD_AFTER_S: f64 = 1.0;

/// How the companion behaves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffboardConfig {
    /// Newtons to PX4's normalised thrust.
    pub thrust: ThrustCurve,
    /// Start and stop ages of the stream.
    pub freshness: Freshness,
    /// Arm and switch to offboard after 1 s of streaming (`--offboard-mode`).
    pub offboard_mode: bool,
    /// Our system id (PX4's companion convention: the autopilot's, 1).
    pub system_id: u8,
    /// Our component id.
    pub component_id: u8,
    /// The autopilot's (system id, component id): frames from anyone else
    /// are dropped and counted ([`LinkCounters::foreign`]); `None` takes
    /// any sender (the first vehicle heartbeat still picks the target).
    /// Default PX4's (1, 1): MAV_SYS_ID 1 (a SITL instance `i` uses
    /// `i + 1`), MAV_COMP_ID_AUTOPILOT1.
    pub autopilot: Option<(u8, u8)>,
    /// The telemetry rates to ask the autopilot for (module doc); `None`
    /// leaves its own.
    pub stream_rates: Option<StreamRates>,
}

/// Telemetry rates asked of the autopilot, Hz.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamRates {
    /// ATTITUDE_QUATERNION.
    pub attitude_hz: f64,
    /// LOCAL_POSITION_NED.
    pub position_hz: f64,
    /// HIGHRES_IMU.
    pub imu_hz: f64,
}

impl StreamRates {
    /// For a control loop at `loop_hz`: attitude and position at the
    /// loop's rate, the accelerometer at twice it (each step averages at
    /// least two samples: [`super::telemetry`]'s module doc). PX4 sends
    /// HIGHRES_IMU at most at its IMU integration rate (IMU_INTEG_RATE,
    /// 200 Hz by default) whatever is asked.
    pub fn for_loop(loop_hz: f64) -> Self {
        Self {
            attitude_hz: loop_hz,
            position_hz: loop_hz,
            imu_hz: 2.0 * loop_hz,
        }
    }

    /// (message id, interval in µs) of each request, in the order sent:
    /// [`super::telemetry::TELEMETRY_IDS`]'s, the messages the tracker reads.
    pub fn intervals_us(&self) -> [(u32, f32); 3] {
        let hz = [self.attitude_hz, self.position_hz, self.imu_hz];
        core::array::from_fn(|i| (super::telemetry::TELEMETRY_IDS[i], (1e6 / hz[i]) as f32))
    }

    /// Every rate finite and in (0, 1000] Hz.
    pub fn validate(&self) -> Result<(), String> {
        for (name, hz) in [
            ("attitude", self.attitude_hz),
            ("position", self.position_hz),
            ("imu", self.imu_hz),
        ] {
            if !(hz > 0.0 && hz <= 1000.0) {
                return Err(format!("{name} stream rate {hz} Hz is not in (0, 1000]"));
            }
        }
        Ok(())
    }
}

/// The stream-rate requests are sent again each second until each is
/// answered, at most this many times.
pub const RATE_REQUESTS_MAX: u32 = 5;

impl Default for OffboardConfig {
    fn default() -> Self {
        Self {
            thrust: ThrustCurve::default(),
            freshness: Freshness::default(),
            offboard_mode: false,
            system_id: 1,
            component_id: COMPONENT_ONBOARD_COMPUTER,
            autopilot: Some((1, COMPONENT_AUTOPILOT)),
            stream_rates: None,
        }
    }
}

/// What went wrong.
#[derive(Debug, thiserror::Error)]
pub enum OffboardError {
    /// The connection string.
    #[error("{0}")]
    Endpoint(#[from] EndpointError),
    /// The link or the log.
    #[error("{0}")]
    Io(#[from] io::Error),
    /// The thrust curve, or a thrust it refuses.
    #[error("{0}")]
    Thrust(#[from] ThrustError),
    /// A stream rate out of range.
    #[error("{0}")]
    StreamRates(String),
    /// No setpoint may be sent now, for this reason.
    #[error("not streaming: {0}")]
    NotStreaming(String),
}

/// Something worth a log line.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// The autopilot's first heartbeat: the setpoints' target.
    Target {
        /// System id.
        system: u8,
        /// Component id.
        component: u8,
    },
    /// The stream started or stopped.
    Gate(GateEvent),
    /// A telemetry message was skipped.
    Skipped(Skip),
    /// Bytes that made no frame.
    Frame(FrameError),
    /// Offboard mode and arming were requested.
    OffboardRequested,
    /// Offboard mode and arming were requested again after the autopilot
    /// refused to arm (the n-th retry, [`ARM_REQUESTS_MAX`]).
    ArmRetried(u32),
    /// The stream rates were asked for (this many times so far).
    StreamRatesRequested(u32),
    /// The autopilot answered a command.
    CommandAck {
        /// Which command.
        command: MavCmd,
        /// Its result.
        result: MavResult,
    },
}

/// The companion side of one MAVLink link.
#[derive(Debug)]
pub struct Offboard {
    link: Link,
    config: OffboardConfig,
    tracker: Tracker,
    gate: Gate,
    sequence: u8,
    started: Instant,
    next_heartbeat: Instant,
    tlog: Option<TlogWriter>,
    offboard_requested: bool,
    /// When the present stream's first setpoint left.
    first_setpoint: Option<Instant>,
    setpoints_sent: u64,
    setpoints_clamped: u64,
    frames: Vec<Frame>,
    errors: Vec<FrameError>,
    /// Why offboard control was handed over to the autopilot's land mode.
    handed_over: Option<String>,
    /// When to send MAV_CMD_NAV_LAND again (until acknowledged).
    next_land_request: Option<Instant>,
    land_requests: u32,
    land_accepted: bool,
    /// When to ask for OFFBOARD and arming again, after the autopilot
    /// refused to arm (its preflight checks, [`ARM_REQUESTS_MAX`]).
    next_arm_request: Option<Instant>,
    arm_retries: u32,
    /// When to ask for the stream rates again (until each is answered).
    next_rate_request: Option<Instant>,
    rate_requests: u32,
    /// The answer to each of [`StreamRates::intervals_us`], by position.
    rate_results: [Option<MavResult>; 3],
}

/// MAV_CMD_NAV_LAND is sent again each second until acknowledged, at most
/// this many times.
pub const LAND_REQUESTS_MAX: u32 = 10;

/// An arming request the autopilot refuses (MAV_RESULT_DENIED,
/// TEMPORARILY_REJECTED or FAILED) is made again, with the OFFBOARD mode
/// request, [`ARM_RETRY_S`] later, at most this many times in one stream.
///
/// PX4 refuses to arm while a preflight check fails, and some clear by
/// themselves within seconds: on SIH, with the motion-capture velocity
/// fused, EKF2's vertical-velocity innovation spiked on the ground in one
/// flight of 113, PX4 answered "Preflight Fail: vertical velocity
/// unstable", and a single request left the vehicle on the ground for the
/// whole flight. Ten retries a second apart outlast PX4's 5 s innovation
/// filter twice; a check that still fails then is not a transient.
pub const ARM_REQUESTS_MAX: u32 = 10;

/// Seconds between a refused arming request and the next.
pub const ARM_RETRY_S: f64 = 1.0;

impl Offboard {
    /// Opens `address` (a `mavlink` connection string, see
    /// [`super::link`]) with `config`.
    pub fn connect(address: &str, config: OffboardConfig) -> Result<Self, OffboardError> {
        let endpoint: Endpoint = address.parse()?;
        Self::new(Link::open(&endpoint)?, config)
    }

    /// Drives an open link; checks the thrust curve; filters the link to
    /// [`OffboardConfig::autopilot`].
    pub fn new(mut link: Link, config: OffboardConfig) -> Result<Self, OffboardError> {
        config.thrust.validate()?;
        if let Some(r) = &config.stream_rates {
            r.validate().map_err(OffboardError::StreamRates)?;
        }
        link.set_source_filter(config.autopilot);
        let now = Instant::now();
        Ok(Self {
            link,
            config,
            tracker: Tracker::new(config.freshness),
            gate: Gate::default(),
            sequence: 0,
            started: now,
            next_heartbeat: now,
            tlog: None,
            offboard_requested: false,
            first_setpoint: None,
            setpoints_sent: 0,
            setpoints_clamped: 0,
            frames: Vec::new(),
            errors: Vec::new(),
            handed_over: None,
            next_land_request: None,
            land_requests: 0,
            land_accepted: false,
            next_arm_request: None,
            arm_retries: 0,
            next_rate_request: None,
            rate_requests: 0,
            rate_results: [None; 3],
        })
    }

    /// The autopilot's answer to each stream-rate request (attitude,
    /// position, IMU; `None`: unanswered or not asked).
    pub fn stream_rate_results(&self) -> [Option<MavResult>; 3] {
        self.rate_results
    }

    fn request_rates(&mut self, events: &mut Vec<Event>) -> Result<(), OffboardError> {
        let (Some(rates), Some(target)) = (self.config.stream_rates, self.tracker.target()) else {
            return Ok(());
        };
        for (i, (id, us)) in rates.intervals_us().into_iter().enumerate() {
            if self.rate_results[i].is_none() {
                self.send(&command_long(
                    target,
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
                    self.rate_requests.min(255) as u8,
                ))?;
            }
        }
        self.rate_requests += 1;
        self.next_rate_request = Some(Instant::now() + Duration::from_secs(1));
        events.push(Event::StreamRatesRequested(self.rate_requests));
        Ok(())
    }

    /// Ends offboard control for good and asks the autopilot to land
    /// (module doc): every later [`Self::send_setpoint`] is refused.
    pub fn hand_over_to_land(&mut self, reason: &str) -> Result<(), OffboardError> {
        if self.handed_over.is_none() {
            self.handed_over = Some(reason.to_string());
            self.offboard_requested = true;
            self.request_land()?;
        }
        Ok(())
    }

    /// Why control was handed over, if it was.
    pub fn handed_over(&self) -> Option<&str> {
        self.handed_over.as_deref()
    }

    /// Whether the autopilot accepted MAV_CMD_NAV_LAND.
    pub fn land_accepted(&self) -> bool {
        self.land_accepted
    }

    fn request_land(&mut self) -> Result<(), OffboardError> {
        let Some((system, component)) = self.tracker.target() else {
            return Ok(());
        };
        // NaN position and yaw: land where it is, as it is (PX4).
        let nan = f32::NAN;
        self.send(&command_long(
            (system, component),
            MavCmd::MAV_CMD_NAV_LAND,
            [0.0, 0.0, 0.0, nan, nan, nan, nan],
            self.land_requests.min(255) as u8,
        ))?;
        self.land_requests += 1;
        self.next_land_request = Some(Instant::now() + Duration::from_secs(1));
        Ok(())
    }

    /// Signs what it sends and checks what it receives (see
    /// [`super::signing`]).
    pub fn set_signing(&mut self, config: &super::signing::SigningConfig) {
        self.link.set_signing(config);
    }

    /// Records every frame received and sent to a `.tlog` at `path`.
    pub fn record(&mut self, path: &Path) -> io::Result<()> {
        self.tlog = Some(TlogWriter::create(path)?);
        Ok(())
    }

    /// The telemetry tracker.
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// Whether setpoints are being streamed.
    pub fn streaming(&self) -> bool {
        self.gate.streaming()
    }

    /// Frame counters of the link.
    pub fn link_counters(&self) -> LinkCounters {
        self.link.counters()
    }

    /// Telemetry counters.
    pub fn telemetry_counters(&self) -> TelemetryCounters {
        self.tracker.counters()
    }

    /// SET_ATTITUDE_TARGETs sent, and how many of them had their thrust
    /// clamped.
    pub fn setpoints(&self) -> (u64, u64) {
        (self.setpoints_sent, self.setpoints_clamped)
    }

    /// Receives and handles telemetry until `deadline`, sends the heartbeat
    /// when due, updates the gate and, with `offboard_mode`, asks for
    /// offboard mode once setpoints have been streamed for 1 s without a
    /// break (counted from the stream's first setpoint). Log-worthy happenings go to
    /// `events`.
    pub fn poll_until(
        &mut self,
        deadline: Instant,
        events: &mut Vec<Event>,
    ) -> Result<(), OffboardError> {
        loop {
            let now = Instant::now();
            if now >= self.next_heartbeat {
                self.send_heartbeat()?;
                self.next_heartbeat = now + Duration::from_secs(1);
            }
            let until = deadline.min(self.next_heartbeat);
            self.frames.clear();
            self.errors.clear();
            self.link
                .recv_until(until, &mut self.frames, &mut self.errors)?;
            let now = Instant::now();
            let t_us = unix_time_us();
            for e in self.errors.drain(..) {
                events.push(Event::Frame(e));
            }
            // The vector is kept: no allocation per poll.
            let mut frames = std::mem::take(&mut self.frames);
            for f in frames.drain(..) {
                if let Some(w) = &mut self.tlog {
                    w.write(t_us, &f.bytes)?;
                }
                match self.tracker.ingest(&f.header, &f.message, now) {
                    Ingest::Heartbeat { locked: true } => {
                        if let Some((system, component)) = self.tracker.target() {
                            events.push(Event::Target { system, component });
                        }
                    }
                    Ingest::Skipped(s) => events.push(Event::Skipped(s)),
                    _ => {}
                }
                if let MavMessage::COMMAND_ACK(a) = &f.message {
                    if a.command == MavCmd::MAV_CMD_NAV_LAND
                        && a.result == MavResult::MAV_RESULT_ACCEPTED
                    {
                        self.land_accepted = true;
                    }
                    if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                        && matches!(
                            a.result,
                            MavResult::MAV_RESULT_DENIED
                                | MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                                | MavResult::MAV_RESULT_FAILED
                        )
                        && self.offboard_requested
                        && self.handed_over.is_none()
                        && self.arm_retries < ARM_REQUESTS_MAX
                    {
                        self.next_arm_request = Some(now + Duration::from_secs_f64(ARM_RETRY_S));
                    }
                    // The answers come in the order asked (an ACK names
                    // the command, not the message): the first unanswered.
                    if a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                        && a.result != MavResult::MAV_RESULT_IN_PROGRESS
                    {
                        if let Some(slot) = self.rate_results.iter_mut().find(|r| r.is_none()) {
                            *slot = Some(a.result);
                        }
                    }
                    events.push(Event::CommandAck {
                        command: a.command,
                        result: a.result,
                    });
                }
            }
            self.frames = frames;
            if self.config.stream_rates.is_some()
                && self.tracker.target().is_some()
                && self.rate_results.iter().any(Option::is_none)
                && self.rate_requests < RATE_REQUESTS_MAX
                && self.next_rate_request.is_none_or(|t| now >= t)
            {
                self.request_rates(events)?;
            }
            if self.handed_over.is_some()
                && !self.land_accepted
                && self.land_requests < LAND_REQUESTS_MAX
                && self.next_land_request.is_none_or(|t| now >= t)
            {
                self.request_land()?;
            }
            self.update_gate(now, events);
            let streamed_s = self
                .first_setpoint
                .filter(|_| self.gate.streaming())
                .map_or(0.0, |t| now.saturating_duration_since(t).as_secs_f64());
            if self.config.offboard_mode
                && !self.offboard_requested
                && self.handed_over.is_none()
                && streamed_s >= OFFBOARD_AFTER_S
            {
                self.request_offboard()?;
                self.offboard_requested = true;
                events.push(Event::OffboardRequested);
            }
            if self.next_arm_request.is_some_and(|t| now >= t)
                && self.offboard_requested
                && self.handed_over.is_none()
                && self.gate.streaming()
            {
                self.next_arm_request = None;
                self.arm_retries += 1;
                self.request_offboard()?;
                events.push(Event::ArmRetried(self.arm_retries));
            }
            if now >= deadline {
                // One write per control period: a log cut by a crash or a
                // kill keeps all but the last period.
                self.flush()?;
                return Ok(());
            }
        }
    }

    fn update_gate(&mut self, now: Instant, events: &mut Vec<Event>) {
        if let Some(e) = self.gate.update(&self.tracker, now) {
            if matches!(e, GateEvent::Stopped(_)) {
                self.offboard_requested = false;
                self.first_setpoint = None;
                self.next_arm_request = None;
                self.arm_retries = 0;
            }
            events.push(Event::Gate(e));
        }
    }

    /// The controller's input, while streaming (fresh telemetry), taken
    /// for one control step: the IMU mean starts again
    /// ([`Tracker::take_measurements`]).
    pub fn measurements(&mut self, now: Instant) -> Option<Measurements<f64>> {
        if self.gate.streaming() {
            self.tracker.take_measurements(now)
        } else {
            None
        }
    }

    /// Sends `command` as a SET_ATTITUDE_TARGET, if telemetry is still
    /// fresh now (the gate is checked again here, so no setpoint ever
    /// leaves on telemetry older than the stop age).
    ///
    /// The clock is read here, not taken from the caller: an instant taken
    /// before the controller's step and the servo bus's write would be
    /// stale by their duration, and a setpoint computed on 0.49 s old
    /// telemetry could leave after the 0.5 s stop age (it did, by 12 ms,
    /// with the emulated Dynamixel bus on a loaded machine).
    pub fn send_setpoint(
        &mut self,
        command: &Command<f64>,
        events: &mut Vec<Event>,
    ) -> Result<Normalised, OffboardError> {
        if let Some(why) = &self.handed_over {
            return Err(OffboardError::NotStreaming(format!(
                "handed over to the autopilot's land mode: {why}"
            )));
        }
        let now = Instant::now();
        self.update_gate(now, events);
        if !self.gate.streaming() {
            let why = self
                .tracker
                .check(now, false)
                .err()
                .unwrap_or_else(|| "waiting for fresh telemetry".into());
            return Err(OffboardError::NotStreaming(why));
        }
        let target = self
            .tracker
            .target()
            .ok_or_else(|| OffboardError::NotStreaming("no autopilot heartbeat".into()))?;
        let e = encode_attitude_target(command, &self.config.thrust, target, self.boot_ms())?;
        self.send(&MavMessage::SET_ATTITUDE_TARGET(e.message))?;
        self.setpoints_sent += 1;
        self.first_setpoint.get_or_insert(now);
        if e.thrust.clamped {
            self.setpoints_clamped += 1;
        }
        Ok(e.thrust)
    }

    fn boot_ms(&self) -> u32 {
        self.started.elapsed().as_millis() as u32
    }

    fn send(&mut self, message: &MavMessage) -> Result<(), OffboardError> {
        let header = MavHeader {
            system_id: u32::from(self.config.system_id),
            component_id: self.config.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        if self.link.send_message(header, message)? {
            if let Some(w) = &mut self.tlog {
                w.write(unix_time_us(), self.link.last_sent())?;
            }
        }
        Ok(())
    }

    fn send_heartbeat(&mut self) -> Result<(), OffboardError> {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }))
    }

    /// MAV_CMD_DO_SET_MODE (custom, PX4 OFFBOARD), then
    /// MAV_CMD_COMPONENT_ARM_DISARM (arm).
    fn request_offboard(&mut self) -> Result<(), OffboardError> {
        let Some((system, component)) = self.tracker.target() else {
            return Ok(());
        };
        let long = |command, p1: f32, p2: f32| {
            command_long(
                (system, component),
                command,
                [p1, p2, 0.0, 0.0, 0.0, 0.0, 0.0],
                0,
            )
        };
        let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
        self.send(&long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            custom,
            PX4_MAIN_MODE_OFFBOARD as f32,
        ))?;
        self.send(&long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0))
    }

    /// Writes the telemetry log out.
    pub fn flush(&mut self) -> io::Result<()> {
        match &mut self.tlog {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for Offboard {
    fn drop(&mut self) {
        // Best effort: a log that cannot be written was reported at write.
        let _ = self.flush();
    }
}

/// A COMMAND_LONG to `target` (system, component) with `params` 1-7.
fn command_long(
    (target_system, target_component): (u8, u8),
    command: MavCmd,
    params: [f32; 7],
    confirmation: u8,
) -> MavMessage {
    let [param1, param2, param3, param4, param5, param6, param7] = params;
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1,
        param2,
        param3,
        param4,
        param5,
        param6,
        param7,
        command,
        target_system,
        target_component,
        confirmation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_rates_ask_for_the_loop_rate_and_twice_it_for_the_imu() {
        let r = StreamRates::for_loop(100.0);
        assert_eq!(
            r.intervals_us(),
            [(31, 10_000.0), (32, 10_000.0), (105, 5_000.0)]
        );
        assert_eq!(r.validate(), Ok(()));
        for bad in [0.0, -5.0, 1000.5, f64::NAN, f64::INFINITY] {
            let r = StreamRates {
                imu_hz: bad,
                ..StreamRates::for_loop(100.0)
            };
            let e = r.validate().unwrap_err();
            assert!(e.starts_with(&format!("imu stream rate {bad} Hz")), "{e}");
        }
    }
}
