//! `apm fly`: a registered controller against an autopilot over MAVLink
//! ([`apm_adapters::mavlink::offboard::Offboard`]), at a fixed rate, in real
//! time.
//!
//! One JSON line per setpoint sent goes to stdout: the command (as
//! `apm step` prints it) with `t` (s since start), `autopilot_time_s`, the
//! measured position `p`, the `setpoint` position and yaw, and the
//! normalised thrust sent. Events (stream started or stopped and why,
//! skipped telemetry, refused frames) go to stderr, with a summary of the
//! counters at the end.
//!
//! **Refused input.** A controller refuses a step whose measurements lie
//! outside its envelope (a diverged estimate, a sensor past its full
//! scale). One refused step holds nothing (PX4 keeps the last setpoint);
//! `--failsafe-after N` of them in a row (default: 0.2 s of steps) hand the
//! vehicle over for good: `apm fly` stops streaming, commands the
//! autopilot's land mode (MAV_CMD_NAV_LAND, repeated until acknowledged),
//! logs why, and waits until the vehicle reports it has landed (landed
//! state ON_GROUND, or disarmed) or the link is gone (no heartbeat for 3 s),
//! then exits with status 3; after `--land-timeout` seconds it gives up
//! waiting, status 3 too.
//!
//! **The link** (docs/src/security.md). Only frames from
//! `--autopilot-system` / `--autopilot-component` (PX4's 1 / 1 by default)
//! are acted on; the rest are dropped and counted. With `--signing-key`
//! every frame sent is signed (MAVLink 2 signing, link id
//! `--signing-link-id`) and every frame received must carry a good
//! signature with a fresh timestamp, or it is dropped and counted
//! (unsigned ones are accepted, still counted, with `--allow-unsigned`).
//! The counters are in the summary line at the end. With no heartbeat
//! from the autopilot within `--connect-timeout` (30 s), `apm fly` gives
//! up with exit status 3 and says what the link dropped: a signed `apm
//! fly` facing an autopilot that does not sign (PX4 v1.16) ends here
//! unless `--allow-unsigned` is given.

use crate::cli::control::ControllerArgs;
use crate::hil::servo_port::ServoPort;
use apm_adapters::arm::ArmSink;
use apm_adapters::dynamixel::ArmBus;
use apm_adapters::mavlink::codec::LinkCounters;
use apm_adapters::mavlink::link::{Endpoint, Link};
use apm_adapters::mavlink::offboard::{Event, Offboard, OffboardConfig, OffboardError};
use apm_adapters::mavlink::signing::{KeyError, SigningConfig, SigningKey};
use apm_adapters::mavlink::telemetry::GateEvent;
use apm_adapters::mavlink::thrust::ThrustCurve;
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_core::rotation::yaw_of;
use apm_sim::lateness::Lateness;
use apm_sim::protocol::command_json;
use nalgebra::{Unit, Vector3};
use serde::Deserialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `apm fly` options.
#[derive(clap::Args, Debug, Clone)]
pub struct FlyArgs {
    /// The controller, its configuration and compliance.
    #[command(flatten)]
    pub controller: ControllerArgs,
    /// MAVLink connection: udpin:HOST:PORT, udpout:HOST:PORT or
    /// serial:PATH:BAUD.
    #[arg(long)]
    pub mavlink: String,
    /// The arm's Dynamixel bus: PATH or PATH:BAUD (the servo configuration's baud
    /// rate by default, 57600).
    #[arg(long, value_parser = ServoPort::parse)]
    pub servos: Option<ServoPort>,
    /// The servo bus configuration, TOML (IDs, offsets, directions, ranges,
    /// current fit; the book, docs/src/flying.md, "The Dynamixel servo bus").
    #[arg(long)]
    pub servo_config: Option<PathBuf>,
    /// Control rate, Hz, in [25, 500] (the controllers take 2-40 ms steps).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Stop after this many seconds (default: at the end of the setpoint
    /// file, or never).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Timed setpoints, JSON lines `{"t": s, "p": [x, y, z], "yaw": rad}`
    /// (optional "v", "a", "ee_desired"), t from the start of streaming.
    /// Default: hold the first received position and yaw.
    #[arg(long)]
    pub setpoint: Option<PathBuf>,
    /// Write every MAVLink frame received and sent to this .tlog.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Arm and switch the vehicle to offboard after 1 s of streaming.
    #[arg(long)]
    pub offboard_mode: bool,
    /// The thrust curve, TOML (`hover_thrust`, `hover_force_n`, `linear`,
    /// `quadratic`, `limit` = "clamp" | "reject").
    #[arg(long)]
    pub thrust_curve: Option<PathBuf>,
    /// Refused steps in a row after which control is handed to the
    /// autopilot's land mode (default: 0.2 s worth at --rate).
    #[arg(long)]
    pub failsafe_after: Option<u32>,
    /// Seconds to wait, after the hand-over, for the vehicle to report it
    /// has landed.
    #[arg(long, default_value_t = 60.0)]
    pub land_timeout: f64,
    /// Seconds to wait at the start for the autopilot's first heartbeat
    /// (from --autopilot-system / --autopilot-component, and signed if
    /// signing is on); without one by then, exit status 3, with what the
    /// link dropped.
    #[arg(long, default_value_t = 30.0)]
    pub connect_timeout: f64,
    /// MAVLink 2 signing.
    #[command(flatten)]
    pub signing: SigningArgs,
    /// The autopilot's system id: frames from any other system are
    /// dropped and counted (PX4's MAV_SYS_ID, 1; SITL instance i: i + 1).
    #[arg(long, default_value_t = 1)]
    pub autopilot_system: u8,
    /// The autopilot's component id: frames from any other component are
    /// dropped and counted (MAV_COMP_ID_AUTOPILOT1).
    #[arg(long, default_value_t = 1)]
    pub autopilot_component: u8,
    /// Leave the autopilot's telemetry rates as they are. By default
    /// MAV_CMD_SET_MESSAGE_INTERVAL asks for the attitude and position at
    /// --rate and the accelerometer at twice it (PX4 v1.16 streams 50, 30
    /// and 50 Hz on its onboard link), each step taking the mean of the
    /// accelerometer samples since the last.
    #[arg(long)]
    pub keep_stream_rates: bool,
}

/// MAVLink 2 signing options of `apm fly` and `apm vehicle`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SigningArgs {
    /// Sign every frame sent and accept only signed frames: the shared
    /// key, 32 bytes as 64 hex digits (whitespace around them trimmed) or
    /// raw, in a file of mode 0600 or stricter.
    #[arg(long)]
    pub signing_key: Option<PathBuf>,
    /// With --signing-key: accept unsigned frames too (counted). Signed
    /// frames are still checked.
    #[arg(long, requires = "signing_key")]
    pub allow_unsigned: bool,
    /// The link id of the frames we sign (MAVLink's per-link stream id).
    #[arg(long, default_value_t = 0, requires = "signing_key")]
    pub signing_link_id: u8,
}

impl SigningArgs {
    /// The signing configuration, the key read and checked; `None`
    /// without --signing-key.
    pub fn load(&self) -> Result<Option<SigningConfig>, KeyError> {
        let Some(path) = &self.signing_key else {
            return Ok(None);
        };
        Ok(Some(SigningConfig {
            key: SigningKey::from_file(path)?,
            link_id: self.signing_link_id,
            allow_unsigned: self.allow_unsigned,
        }))
    }
}

/// The receive path's counters as one summary fragment: junk, CRC,
/// foreign and overflow, then signing.
pub fn link_summary(l: &LinkCounters) -> String {
    let s = &l.signing;
    format!(
        "link: {} junk bytes, {} foreign frames, {} overflow; signing: {} signed ok, \
         {} unsigned dropped, {} unsigned let through, {} bad signature, {} replayed, {} table full",
        l.bytes_skipped,
        l.foreign,
        l.overflow,
        s.signed,
        s.unsigned,
        s.unsigned_accepted,
        s.bad_signature,
        s.replayed,
        s.table_full,
    )
}

/// Logs refused frames at most once a second, with the count of those
/// not logged since: a flood must not become a flood of log lines.
#[derive(Debug, Default)]
pub struct RefusalLog {
    last: Option<Instant>,
    unlogged: u64,
}

impl RefusalLog {
    /// Whether to log a refusal now, and how many went unlogged before it.
    pub fn admit(&mut self, now: Instant) -> Option<u64> {
        if self
            .last
            .is_some_and(|t| now.saturating_duration_since(t) < Duration::from_secs(1))
        {
            self.unlogged += 1;
            return None;
        }
        self.last = Some(now);
        Some(std::mem::take(&mut self.unlogged))
    }
}

/// Seconds without an autopilot heartbeat after which the link counts as
/// gone (after a hand-over).
pub const LINK_GONE_S: f64 = 3.0;

/// Why `apm fly` or `apm vehicle` stopped.
#[derive(Debug, thiserror::Error)]
pub enum FlyError {
    /// A bad argument or input file (exit status 2).
    #[error("{0}")]
    Args(String),
    /// The controller could not be built (exit status 2).
    #[error("{0}")]
    Control(#[from] crate::cli::control::CliError),
    /// The link (exit status 1 for I/O, 2 otherwise).
    #[error("{0}")]
    Offboard(#[from] OffboardError),
    /// The signing key file (exit status 2).
    #[error("--signing-key: {0}")]
    Key(#[from] KeyError),
    /// I/O on stdout, the link or a log (exit status 1).
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// Control was handed over to the autopilot's failsafe, and how it
    /// ended (exit status 3: the vehicle or the link failed).
    #[error("{0}")]
    Failsafe(String),
    /// No heartbeat from the autopilot within --connect-timeout (exit
    /// status 3): nothing listens, or every frame was dropped (a foreign
    /// system, an unsigned or badly signed link), as the counts say.
    #[error("{0}")]
    NoAutopilot(String),
}

impl FlyError {
    /// The exit status: 1 for I/O, 2 for bad input, 3 after a hand-over to
    /// the autopilot's failsafe.
    pub fn exit_code(&self) -> u8 {
        match self {
            FlyError::Io(_) | FlyError::Offboard(OffboardError::Io(_)) => 1,
            FlyError::Control(crate::cli::control::CliError::Io(_)) => 1,
            FlyError::Failsafe(_) | FlyError::NoAutopilot(_) => 3,
            _ => 2,
        }
    }
}

/// The attitude loop `apm fly`'s setpoints go to, Hz: PX4's
/// `mc_att_control` on a Pixhawk 4 runs on each attitude estimate, 250 Hz.
pub const AUTOPILOT_ATTITUDE_RATE_HZ: f64 = 250.0;

/// `apm fly`'s flight-envelope checks at start (the flight-envelope issue,
/// §3), each refused with its numbers:
///
/// - `--rate` at most the autopilot's attitude loop
///   ([`AUTOPILOT_ATTITUDE_RATE_HZ`]): a faster outer loop changes the
///   setpoint before it has been flown;
/// - the thrust curve's hover force within 10 % of the controller's own
///   hover thrust `m g`: a curve for another vehicle maps the controller's
///   hover to the wrong throttle (a 1 kg configuration flown through the
///   3.53 kg curve asks 14 % throttle to hover);
/// - the curve's full-throttle force at least 1.1 `m g`: the hover margin
///   of `apm_core::envelope`, on what the autopilot can actually produce.
pub fn check_flight_envelope(
    rate_hz: f64,
    curve: &ThrustCurve,
    controller: &dyn apm_core::Controller<f64>,
) -> Result<(), FlyError> {
    if rate_hz > AUTOPILOT_ATTITUDE_RATE_HZ {
        return Err(FlyError::Args(format!(
            "--rate {rate_hz} Hz is faster than the autopilot's attitude loop \
             ({AUTOPILOT_ATTITUDE_RATE_HZ} Hz): its setpoints would change before they are flown"
        )));
    }
    let hover = controller.hover_thrust_n();
    if !((curve.hover_force_n - hover).abs() <= 0.1 * hover) {
        return Err(FlyError::Args(format!(
            "thrust curve: hover_force_n = {} N is not the controller's hover thrust m g = {hover:.4} N \
             (within 10 %): the curve is for another vehicle (set hover_force_n = {hover:.4}, or \
             configure the controller's mass_kg)",
            curve.hover_force_n
        )));
    }
    let full = curve.max_thrust_n();
    if !(full >= 1.1 * hover) {
        return Err(FlyError::Args(format!(
            "thrust curve: full throttle gives {full:.4} N, below 1.1 m g = {:.4} N: \
             the vehicle could not climb from hover",
            1.1 * hover
        )));
    }
    Ok(())
}

/// Reads a thrust curve from TOML, or the default; validated.
pub fn load_thrust_curve(path: Option<&Path>) -> Result<ThrustCurve, FlyError> {
    let curve = match path {
        None => ThrustCurve::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| FlyError::Args(format!("{}: {e}", p.display())))?;
            let name = p.display().to_string();
            apm_sim::config_text::parse(&text, Some(&name), &ThrustCurve::default())
                .map_err(|e| FlyError::Args(e.to_string()))?
        }
    };
    curve
        .validate()
        .map_err(|e| FlyError::Args(format!("thrust curve: {e}")))?;
    Ok(curve)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SetpointLine {
    t: f64,
    p: [f64; 3],
    #[serde(default)]
    v: [f64; 3],
    #[serde(default)]
    a: [f64; 3],
    #[serde(default)]
    yaw: f64,
    #[serde(default)]
    ee_desired: Option<[f64; 3]>,
}

/// Timed setpoints, each held until the next one.
#[derive(Clone, Debug, PartialEq)]
pub struct SetpointTrack {
    points: Vec<(f64, Setpoint<f64>)>,
}

impl SetpointTrack {
    /// Parses JSON lines (blank lines skipped); times must be finite,
    /// non-negative and non-decreasing, every number finite.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut points: Vec<(f64, Setpoint<f64>)> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let n = i + 1;
            let l: SetpointLine =
                serde_json::from_str(line).map_err(|e| format!("line {n}: {e}"))?;
            if !(l.t.is_finite() && l.t >= 0.0) {
                return Err(format!("line {n}: t = {} is not a finite time >= 0", l.t));
            }
            if let Some((t0, _)) = points.last() {
                if l.t < *t0 {
                    return Err(format!("line {n}: t = {} is before {t0}", l.t));
                }
            }
            let sp = Setpoint {
                position_world: Vector3::from(l.p),
                velocity_world: Vector3::from(l.v),
                acceleration_world: Vector3::from(l.a),
                yaw: l.yaw,
                ee_desired: l.ee_desired.map(|e| ArmPose {
                    z_e: e[0],
                    theta_e: e[1],
                    psi_e: e[2],
                }),
            };
            sp.check_finite().map_err(|e| format!("line {n}: {e}"))?;
            points.push((l.t, sp));
        }
        if points.is_empty() {
            return Err("no setpoints".into());
        }
        Ok(Self { points })
    }

    /// The setpoint in force at `t` (the first one before its time).
    pub fn at(&self, t: f64) -> Setpoint<f64> {
        let k = self.points.partition_point(|(ti, _)| *ti <= t);
        self.points[k.saturating_sub(1)].1
    }

    /// Time of the last setpoint, s.
    pub fn end_s(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.0)
    }
}

/// Writes one event line to stderr, stamped with seconds since `start`;
/// refused frames through `refusals`.
pub fn log_event(start: Instant, e: &Event, refusals: &mut RefusalLog) {
    let t = start.elapsed().as_secs_f64();
    let text = match e {
        Event::Frame(f) => match refusals.admit(Instant::now()) {
            None => return,
            Some(0) => format!("frame refused: {f}"),
            Some(n) => format!("frame refused: {f} ({n} more refused since the last such line)"),
        },
        Event::Target { system, component } => {
            format!("autopilot: system {system}, component {component}")
        }
        Event::Gate(GateEvent::Started) => "streaming setpoints: telemetry fresh".into(),
        Event::Gate(GateEvent::Stopped(why)) => {
            format!("stopped streaming setpoints ({why}); the autopilot's failsafe takes over")
        }
        Event::Skipped(s) => format!("telemetry skipped: {s:?}"),
        Event::OffboardRequested => "requested OFFBOARD mode and arming".into(),
        Event::ArmRetried(n) => format!(
            "arming refused: requested OFFBOARD mode and arming again (retry {n} of {})",
            apm_adapters::mavlink::offboard::ARM_REQUESTS_MAX
        ),
        Event::StreamRatesRequested(n) => {
            format!("asked for the telemetry rates (MAV_CMD_SET_MESSAGE_INTERVAL, request {n})")
        }
        Event::CommandAck { command, result } => format!("ack {command:?}: {result:?}"),
    };
    eprintln!("apm fly: {t:8.3} s: {text}");
}

/// `apm fly`.
pub fn fly(args: &FlyArgs, mut out: impl Write) -> Result<(), FlyError> {
    // The key first: a command that cannot trust its link does not start.
    let signing = args.signing.load()?;
    // 25-500 Hz: the controllers accept steps of 2-40 ms (PX4's position
    // loop's bounds, apm_core::safety).
    if !(args.rate.is_finite() && args.rate >= 25.0 && args.rate <= 500.0) {
        return Err(FlyError::Args(format!(
            "--rate {} is not in [25, 500] Hz",
            args.rate
        )));
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(FlyError::Args(format!("--duration {d} is not positive")));
        }
    }
    if !(args.connect_timeout.is_finite() && args.connect_timeout > 0.0) {
        return Err(FlyError::Args(format!(
            "--connect-timeout {}: a positive number of seconds",
            args.connect_timeout
        )));
    }
    if !(args.land_timeout.is_finite() && args.land_timeout > 0.0) {
        return Err(FlyError::Args(format!(
            "--land-timeout {} is not positive",
            args.land_timeout
        )));
    }
    let failsafe_after = match args.failsafe_after {
        Some(0) => return Err(FlyError::Args("--failsafe-after must be at least 1".into())),
        Some(n) => n,
        None => (0.2 * args.rate).ceil() as u32,
    };
    let track = match &args.setpoint {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| FlyError::Args(format!("{}: {e}", p.display())))?;
            Some(
                SetpointTrack::parse(&text)
                    .map_err(|e| FlyError::Args(format!("{}: {e}", p.display())))?,
            )
        }
        None => None,
    };
    let mut arm = match &args.servos {
        Some(s) => {
            let config =
                ServoPort::load_config(args.servo_config.as_deref()).map_err(FlyError::Args)?;
            let baud = s.baud.unwrap_or(config.baud_rate);
            let mut bus = ArmBus::open(&s.path, baud, config)
                .map_err(|e| FlyError::Args(format!("--servos {}: {e}", s.path)))?;
            bus.start()
                .map_err(|e| FlyError::Args(format!("--servos {}: {e}", s.path)))?;
            Some(bus)
        }
        None => None,
    };
    let thrust = load_thrust_curve(args.thrust_curve.as_deref())?;
    let (entry, options) = args.controller.resolve()?;
    let built = entry
        .build(&options)
        .map_err(crate::cli::control::CliError::from)?;
    crate::cli::control::print_warnings(&built);
    let mut controller = built.controller;
    check_flight_envelope(args.rate, &thrust, controller.as_ref())?;
    let config = OffboardConfig {
        thrust,
        offboard_mode: args.offboard_mode,
        autopilot: Some((args.autopilot_system, args.autopilot_component)),
        stream_rates: (!args.keep_stream_rates)
            .then(|| apm_adapters::mavlink::offboard::StreamRates::for_loop(args.rate)),
        ..OffboardConfig::default()
    };
    let endpoint: Endpoint = args
        .mavlink
        .parse()
        .map_err(|e| FlyError::Args(format!("--mavlink: {e}")))?;
    let link = Link::open(&endpoint)
        .map_err(|e| FlyError::Args(format!("--mavlink {}: {e}", args.mavlink)))?;
    let mut link = Offboard::new(link, config)?;
    if let Some(s) = &signing {
        link.set_signing(s);
    }
    if let Some(p) = &args.record {
        link.record(p)
            .map_err(|e| FlyError::Args(format!("--record {}: {e}", p.display())))?;
    }
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let nominal_dt = period.as_secs_f64();
    // The measured step, kept inside what every controller accepts
    // (apm_core::safety::InputLimits: PX4's [2 ms, 40 ms]).
    let max_dt = (3.0 * nominal_dt).min(0.04);
    let min_dt = (0.25 * nominal_dt).max(0.002);
    let start = Instant::now();
    let end = args.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut next = start;
    let mut events = Vec::new();
    let mut hold: Option<Setpoint<f64>> = None;
    let mut streaming_since: Option<Instant> = None;
    let mut last_step: Option<Instant> = None;
    let (mut refused_steps, mut late_ticks) = (0u64, 0u64);
    let mut refused_in_a_row = 0u32;
    let mut handed_over_at: Option<Instant> = None;
    let mut was_armed = false;
    let mut servo_torques: Option<[f64; 3]> = None;
    let mut lateness = Lateness::default();
    let mut arm_message: Option<String> = None;
    let mut refusals = RefusalLog::default();
    loop {
        next += period;
        let now = Instant::now();
        if now > next + period {
            // Far behind (a stalled host): skip the missed ticks.
            late_ticks += 1;
            next = now;
        }
        link.poll_until(next, &mut events)?;
        for e in events.drain(..) {
            log_event(start, &e, &mut refusals);
            match e {
                Event::Gate(GateEvent::Started) => {
                    // A new stream: the controller starts from scratch.
                    controller.reset();
                    last_step = None;
                    streaming_since.get_or_insert(Instant::now());
                }
                Event::Gate(GateEvent::Stopped(_)) => last_step = None,
                _ => {}
            }
        }
        let now = Instant::now();
        lateness.record(now.saturating_duration_since(next));
        if link.tracker().heartbeat_age_s(now).is_none()
            && now.duration_since(start).as_secs_f64() >= args.connect_timeout
        {
            out.flush()?;
            link.flush()?;
            return Err(FlyError::NoAutopilot(format!(
                "no heartbeat from the autopilot (system {}, component {}) within \
                 --connect-timeout {} s; {}",
                args.autopilot_system,
                args.autopilot_component,
                args.connect_timeout,
                link_summary(&link.link_counters())
            )));
        }
        was_armed |= link.tracker().armed() == Some(true);
        if let Some(t0) = handed_over_at {
            // Handed over: no more steps; wait for the landing or the end of
            // the link.
            let tracker = link.tracker();
            let landed = tracker.landed_state()
                == Some(
                    apm_adapters::mavlink::messages::MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                );
            let disarmed = was_armed && tracker.armed() == Some(false);
            let gone = tracker.heartbeat_age_s(now).is_none_or(|a| a > LINK_GONE_S);
            let waited = (now - t0).as_secs_f64();
            let why = link.handed_over().unwrap_or("").to_string();
            let outcome = if landed {
                Some(format!(
                    "the vehicle landed {waited:.1} s after the hand-over"
                ))
            } else if disarmed {
                Some(format!(
                    "the vehicle disarmed {waited:.1} s after the hand-over"
                ))
            } else if gone {
                Some(format!(
                    "the link is gone (no heartbeat for {LINK_GONE_S} s)"
                ))
            } else if waited >= args.land_timeout {
                Some(format!(
                    "no landing reported within --land-timeout {} s",
                    args.land_timeout
                ))
            } else {
                None
            };
            if let Some(outcome) = outcome {
                eprintln!(
                    "apm fly: {:8.3} s: {outcome}",
                    start.elapsed().as_secs_f64()
                );
                out.flush()?;
                link.flush()?;
                return Err(FlyError::Failsafe(format!(
                    "control handed to the autopilot's land mode ({why}); {outcome}{}",
                    if link.land_accepted() {
                        ""
                    } else {
                        "; the land command was never acknowledged"
                    }
                )));
            }
            continue;
        }
        if end.is_some_and(|e| now >= e) {
            break;
        }
        if let (Some(track), Some(t0), None) = (&track, streaming_since, args.duration) {
            if (now - t0).as_secs_f64() >= track.end_s() {
                break;
            }
        }
        let Some(mut m) = link.measurements(now) else {
            continue;
        };
        m.servo_torques_nm = servo_torques;
        let t_stream = streaming_since.map_or(0.0, |t0| (now - t0).as_secs_f64());
        let setpoint = match &track {
            Some(track) => track.at(t_stream),
            None => *hold.get_or_insert_with(|| {
                Setpoint::hover(
                    m.state.position_world,
                    yaw_of(&Unit::new_normalize(m.state.attitude)),
                )
            }),
        };
        let dt = last_step.map_or(nominal_dt, |t| {
            (now - t).as_secs_f64().clamp(min_dt, max_dt)
        });
        let command = match controller.step(&m, &setpoint, dt) {
            Ok(c) => {
                refused_in_a_row = 0;
                c
            }
            Err(e) => {
                refused_steps += 1;
                refused_in_a_row += 1;
                eprintln!(
                    "apm fly: {:8.3} s: controller refused the step: {e}",
                    start.elapsed().as_secs_f64()
                );
                if refused_in_a_row >= failsafe_after {
                    let why = format!("{refused_in_a_row} steps in a row refused, the last: {e}");
                    eprintln!(
                        "apm fly: {:8.3} s: handing over to the autopilot: {why}; \
                         setpoints stopped, commanding LAND",
                        start.elapsed().as_secs_f64()
                    );
                    link.hand_over_to_land(&why)?;
                    handed_over_at = Some(Instant::now());
                }
                continue;
            }
        };
        last_step = Some(now);
        if let Some(bus) = &mut arm {
            let r = bus.write(command.servo_angles_rad, command.torque_caps_nm);
            servo_torques = r.torques_nm;
            // Held or clamped arms are logged when the reason changes.
            if r.message != arm_message {
                if let Some(why) = &r.message {
                    eprintln!(
                        "apm fly: {:8.3} s: arm {}: {why}",
                        start.elapsed().as_secs_f64(),
                        if r.held { "held" } else { "clamped" }
                    );
                }
                arm_message = r.message;
            }
        }
        match link.send_setpoint(&command, &mut events) {
            Ok(thrust) => {
                if thrust.clamped {
                    eprintln!(
                        "apm fly: {:8.3} s: thrust {:.3} N clamped to the curve's range",
                        start.elapsed().as_secs_f64(),
                        command.thrust_n
                    );
                }
                let mut j = command_json(&command);
                let p = m.state.position_world;
                let sp = setpoint.position_world;
                j["t"] = serde_json::json!(start.elapsed().as_secs_f64());
                j["autopilot_time_s"] = serde_json::json!(link.tracker().autopilot_time_s());
                j["p"] = serde_json::json!([p.x, p.y, p.z]);
                j["setpoint"] = serde_json::json!({"p": [sp.x, sp.y, sp.z], "yaw": setpoint.yaw});
                j["thrust_normalised"] = serde_json::json!(thrust.value);
                j["thrust_clamped"] = serde_json::json!(thrust.clamped);
                let q = m.state.attitude;
                j["q"] = serde_json::json!([q.w, q.i, q.j, q.k]);
                j["armed"] = serde_json::json!(link.tracker().armed());
                j["custom_mode"] = serde_json::json!(link.tracker().custom_mode());
                writeln!(out, "{j}")?;
            }
            Err(OffboardError::NotStreaming(_)) => {}
            Err(OffboardError::Thrust(e)) => {
                eprintln!(
                    "apm fly: {:8.3} s: setpoint not sent: {e}",
                    start.elapsed().as_secs_f64()
                );
            }
            Err(e) => return Err(e.into()),
        }
    }
    out.flush()?;
    link.flush()?;
    let l = link.link_counters();
    let c = link.telemetry_counters();
    let (sent, clamped) = link.setpoints();
    eprintln!(
        "apm fly: done after {:.3} s: {sent} setpoints sent ({clamped} thrust-clamped), \
         {refused_steps} steps refused, {late_ticks} ticks skipped, ticks behind the clock: {}; frames {} ok, {} CRC errors, \
         {} unknown, {} malformed; telemetry {} accepted, {} skipped \
         (non-finite {}, non-unit quaternion {}, out of order {}, stale {}, foreign {}, \
         before heartbeat {}, unsupported frame {}); {}",
        start.elapsed().as_secs_f64(),
        lateness.summary(),
        l.frames,
        l.crc_errors,
        l.unknown_messages,
        l.malformed,
        c.accepted,
        c.skipped(),
        c.non_finite,
        c.non_unit_quaternion,
        c.out_of_order,
        c.stale,
        c.foreign,
        c.no_autopilot,
        c.unsupported_frame,
        link_summary(&l),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refused_frames_are_logged_at_most_once_a_second_with_the_rest_counted() {
        let t0 = Instant::now();
        let mut log = RefusalLog::default();
        assert_eq!(log.admit(t0), Some(0));
        for ms in [1, 500, 999] {
            assert_eq!(log.admit(t0 + Duration::from_millis(ms)), None, "{ms}");
        }
        assert_eq!(log.admit(t0 + Duration::from_millis(1000)), Some(3));
        assert_eq!(log.admit(t0 + Duration::from_millis(1500)), None);
        assert_eq!(log.admit(t0 + Duration::from_millis(2100)), Some(1));
    }

    #[test]
    fn setpoint_track_holds_each_point_until_the_next() {
        let t = SetpointTrack::parse(
            "{\"t\": 0, \"p\": [0, 0, 1]}\n\n{\"t\": 2.5, \"p\": [1, 0, 1], \"yaw\": 0.5}\n",
        )
        .unwrap();
        assert_eq!(t.at(0.0).position_world.x, 0.0);
        assert_eq!(t.at(2.4).position_world.x, 0.0);
        assert_eq!(t.at(2.5).position_world.x, 1.0);
        assert_eq!(t.at(9.0).yaw, 0.5);
        assert_eq!(t.end_s(), 2.5);
    }

    #[test]
    fn setpoint_track_refuses_bad_lines_by_number() {
        let e =
            SetpointTrack::parse("{\"t\": 1, \"p\": [0, 0, 1]}\n{\"t\": 0.5, \"p\": [0, 0, 1]}")
                .unwrap_err();
        assert!(e.starts_with("line 2: t = 0.5 is before 1"), "{e}");
        let e = SetpointTrack::parse("{\"t\": 0, \"p\": [0, 0]}").unwrap_err();
        assert!(e.starts_with("line 1:"), "{e}");
        assert_eq!(SetpointTrack::parse("\n").unwrap_err(), "no setpoints");
    }

    #[test]
    fn the_flight_envelope_is_checked_at_start_with_its_numbers() {
        let entry = apm_sim::registry::find("paper-compliant").unwrap();
        let c = entry
            .build(&apm_sim::registry::BuildOptions::default())
            .unwrap()
            .controller;
        let curve = ThrustCurve::default();
        check_flight_envelope(100.0, &curve, c.as_ref()).unwrap();
        check_flight_envelope(250.0, &curve, c.as_ref()).unwrap();
        let e = check_flight_envelope(300.0, &curve, c.as_ref())
            .unwrap_err()
            .to_string();
        assert!(e.contains("--rate 300 Hz") && e.contains("250 Hz"), "{e}");
        // A curve for a 1 kg vehicle under the 3.53 kg controller.
        let light = ThrustCurve {
            hover_force_n: 9.81,
            ..curve
        };
        let e = check_flight_envelope(100.0, &light, c.as_ref())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("hover_force_n = 9.81 N") && e.contains("34.6293 N"),
            "{e}"
        );
        // Hover at 95 % throttle: full throttle 36.45 N < 1.1 m g = 38.09 N.
        let weak = ThrustCurve {
            hover_thrust: 0.95,
            ..curve
        };
        let e = check_flight_envelope(100.0, &weak, c.as_ref())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("full throttle gives 36.45") && e.contains("38.0922"),
            "{e}"
        );
        // apm vehicle: the paper plant with its own curve passes; another
        // vehicle's curve does not.
        let plant = crate::hil::vehicle::vehicle_plant("hover", 1).unwrap();
        crate::hil::vehicle::check_vehicle_envelope(&plant, &curve).unwrap();
        let e = crate::hil::vehicle::check_vehicle_envelope(&plant, &light)
            .unwrap_err()
            .to_string();
        assert!(e.contains("hover_force_n = 9.81 N"), "{e}");
    }

    #[test]
    fn thrust_curve_file_is_validated() {
        let dir = std::env::temp_dir().join(format!("apm-fly-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("curve.toml");
        std::fs::write(
            &p,
            "hover_thrust = 0.4\nhover_force_n = 30.0\nlinear = 1.0\nquadratic = -0.9\n",
        )
        .unwrap();
        let e = load_thrust_curve(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("not monotonic") && e.contains("u = 1"), "{e}");
        std::fs::write(
            &p,
            "hover_thrust = 0.4\nhover_force_n = 30.0\nlinear = 0.7\nquadratic = 0.3\n",
        )
        .unwrap();
        let c = load_thrust_curve(Some(&p)).unwrap();
        assert!((c.normalise(30.0).unwrap().value - 0.4).abs() < 1e-12);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
