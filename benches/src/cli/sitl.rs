//! `apm sitl`: every controller (or one) flown by `apm fly` against PX4
//! SITL with SIH ([`crate::hil::px4`]), from the ground, on the vehicle's
//! SIH parameters, with the flight's figures against the targets.
//!
//! **The flight** ([`plan`]; times from the start of streaming, world ENU,
//! the heading held at PX4's start, north):
//!
//! | phase | from | to | what |
//! | --- | --- | --- | --- |
//! | rest | 0 s | 1 s | on the ground; OFFBOARD and arming asked at 1 s |
//! | climb | 1 s | 4 s | a ramp to 1.5 m |
//! | hover | 4 s | 28 s | figures over 8-28 s (20 s) |
//! | step | 28 s | 36 s | 1 m in +x (east) |
//! | climb | 36 s | 40 s | a ramp to 3.5 m, held to 44 s |
//! | descent | 44 s | 52 s | a 2 m step down to 1.5 m |
//! | yaw | 52 s | 60 s | a 90° yaw step (to west) |
//!
//! **The figures** (from `apm fly`'s lines: PX4's own position and
//! attitude estimate, and the setpoints sent): time to OFFBOARD (armed, main
//! mode 6, from the first setpoint), hover error RMS and maximum and tilt
//! maximum, the step's overshoot and settling time (within 0.1 m for good),
//! the descent's rise above its start and settling time, the yaw step's
//! settling time (within 5° for good), and the first failsafe line of
//! PX4's log. Each flight starts once PX4 says "Ready for takeoff" (its
//! arming checks passed; at most 15 s after its start). **The targets** ([`Targets::issue`]): OFFBOARD within 2 s,
//! hover RMS at most 0.10 m, maximum at most 0.25 m, tilt at most 10°, step
//! overshoot at most 0.2 m and settled in 5 s, the descent never more than
//! 0.3 m above its start, no failsafe.
//!
//! **The failsafe flights** ([`FlightKind`]; `--flight all` flies them for
//! the first controller of each family):
//! - *link loss*: the plan's climb and hover, `apm fly` killed (SIGKILL) at
//!   [`KILL_S`]. PX4's offboard-loss failsafe ("Failsafe activated" in its
//!   log) must come within `COM_OF_LOSS_T` + 0.5 s of the kill, and PX4
//!   must land ("Landing detected") within [`LAND_WITHIN_S`];
//! - *envelope*: the climb and hover, then a 10 m step east with the
//!   controller's measured-speed bound at [`ENVELOPE_SPEED_MPS`]. The step
//!   is faster, its steps are refused ("measurements outside the
//!   envelope"), `apm fly` hands the vehicle to PX4's land mode and exits
//!   with status 3, and PX4 must land, with no failsafe of its own.
//!
//! Every flight sets `COM_OF_LOSS_T` 1 s and `COM_OBL_RC_ACT` 4 (land)
//! ([`failsafe_parameters`]). PX4's log is read every 20 ms for the
//! failsafe flights' times. `benches/tests/pymavlink/px4_ulog.py FLIGHT_DIR`
//! reads PX4's own ULog of any flight (pyulog): the setpoints PX4 saw
//! against those `apm fly` sent, its attitude against them, and its mode
//! changes.

use crate::cli::fly::SigningArgs;
use crate::hil::px4::{self, Instance, Px4Error};
use apm_sim::registry;
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// `apm sitl` options.
#[derive(clap::Args, Debug, Clone)]
pub struct SitlArgs {
    /// A controller's name (see `apm list`), or `all`.
    #[arg(long, default_value = "all")]
    pub controller: String,
    /// The PX4 SITL folder (holding run-sih.sh). Default: $PX4_SITL_DIR,
    /// else shared/px4-sitl beside a folder above the working directory
    /// or this program.
    #[arg(long, value_name = "DIR")]
    pub px4: Option<PathBuf>,
    /// The vehicle: a preset or a TOML description; SIH is set to it and
    /// every controller derived for it.
    #[arg(long, value_name = "NAME|FILE", default_value = "px4-sih")]
    pub vehicle: String,
    /// PX4 instances flying side by side, 1 to 9.
    #[arg(long, default_value_t = 3)]
    pub jobs: u8,
    /// Which flights: `full` (the plan of the module docs) for every
    /// controller chosen, `link-loss` or `envelope` (the failsafe flights)
    /// for every controller chosen, or `all`: `full` for every one, and
    /// the two failsafe flights for the first chosen of each family
    /// (paper, QP, baselines).
    #[arg(long, value_enum, default_value_t = FlightChoice::All)]
    pub flight: FlightChoice,
    /// Flights per controller; a controller passes only if every one does.
    #[arg(long, default_value_t = 1)]
    pub repeat: u32,
    /// Where PX4's estimator takes its position from: `mocap`, SIH's
    /// ground truth sent back as a 100 Hz motion-capture pose (the paper's
    /// Vicon; [`crate::hil::mocap`]), or `gps`, SIH's simulated GPS and
    /// barometer (PX4's own default, whose estimate wanders 0.1-0.2 m).
    #[arg(long, value_enum, default_value_t = PositionSource::Mocap)]
    pub position_source: PositionSource,
    /// One JSON object per flight instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Where each flight's files go (PX4's log and ULog, `apm fly`'s lines
    /// and stderr, the setpoints): DIR/CONTROLLER-RUN/; the table also goes
    /// to DIR/sitl.md.
    #[arg(long, default_value = "sitl")]
    pub out: PathBuf,
    /// MAVLink 2 signing, passed on to every `apm fly` (the key is read
    /// and checked once, before PX4 starts). PX4 v1.16 neither signs nor
    /// checks signatures (docs/src/security.md): against it, give
    /// `--allow-unsigned` too.
    #[command(flatten)]
    pub signing: SigningArgs,
}

/// Why `apm sitl` could not run (exit status 2; a flight short of its
/// targets is exit status 1).
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// Bad arguments.
    #[error("{0}")]
    Args(String),
    /// PX4 not found or not configurable for the vehicle.
    #[error("{0}")]
    Px4(#[from] Px4Error),
    /// I/O.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// Some flight fell short of its targets.
    #[error("{0} of {1} flights fell short of their targets")]
    ShortOfTargets(usize, usize),
}

impl SitlError {
    /// 1 when a flight fell short, 2 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            SitlError::ShortOfTargets(..) => 1,
            SitlError::Io(_) => 1,
            _ => 2,
        }
    }
}

/// Where PX4's estimator takes its position from
/// ([`SitlArgs::position_source`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PositionSource {
    /// SIH's ground truth as a 100 Hz motion-capture pose, fused as
    /// external vision (the paper's Vicon).
    Mocap,
    /// SIH's simulated GPS and barometer.
    Gps,
}

/// Which flights `apm sitl` flies ([`SitlArgs::flight`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FlightChoice {
    /// `full` for every controller chosen, the failsafe flights for the
    /// first of each family.
    All,
    /// [`FlightKind::Full`] for every controller chosen.
    Full,
    /// [`FlightKind::LinkLoss`] for every controller chosen.
    LinkLoss,
    /// [`FlightKind::Envelope`] for every controller chosen.
    Envelope,
}

/// One kind of flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlightKind {
    /// The plan of the module docs: hover, step, descent, yaw.
    Full,
    /// The plan's climb and hover; `apm fly` killed (SIGKILL) at
    /// [`KILL_S`]. PX4's offboard-loss failsafe must engage within
    /// `COM_OF_LOSS_T` plus 0.5 s ([`OFFBOARD_LOSS_S`]) and land the
    /// vehicle (`COM_OBL_RC_ACT` 4, land: [`failsafe_parameters`]).
    LinkLoss,
    /// The plan's climb and hover, then a 10 m step east at
    /// [`ENVELOPE_STEP_S`] with the controller's measured-speed envelope
    /// (`input_limits.max_speed_mps`) set to [`ENVELOPE_SPEED_MPS`]: the
    /// step's speed lies outside it, the steps are refused, and `apm fly`
    /// hands the vehicle to PX4's land mode (exit status 3) and PX4 lands.
    Envelope,
}

impl FlightKind {
    /// The folder of its flights under `--out` (`full` ones directly).
    fn folder(self) -> &'static str {
        match self {
            FlightKind::Full => "",
            FlightKind::LinkLoss => "link-loss",
            FlightKind::Envelope => "envelope",
        }
    }
}

/// When `apm fly` is killed in the link-loss flight, s after it started
/// (about 0.5 s before its first setpoint): 11.5 s into the hover.
pub const KILL_S: f64 = 16.0;
/// `COM_OF_LOSS_T`, s: PX4's default, set explicitly.
pub const COM_OF_LOSS_T_S: f64 = 1.0;
/// The real-PX4 issue's bound on the offboard-loss failsafe: within
/// `COM_OF_LOSS_T` plus 0.5 s of the last setpoint.
pub const OFFBOARD_LOSS_S: f64 = COM_OF_LOSS_T_S + 0.5;
/// When the envelope flight's 10 m step comes, s from the first setpoint.
pub const ENVELOPE_STEP_S: f64 = 14.0;
/// The envelope flight's measured-speed bound, m/s (per axis). Above the
/// takeoff's transient (paper-stiff measured 1.25 m/s vertically half a
/// second after arming, in a CI run where 0.8 m/s was the bound) and
/// px4-cascade's 1.5 m/s climb limit; below the 2 m/s every controller
/// approaches a far horizontal goal at (eq. 9's `max_approach_speed_mps`,
/// PX4's `max_velocity_horizontal_mps`), which the 10 m step reaches.
pub const ENVELOPE_SPEED_MPS: f64 = 1.6;
/// How long after the kill or hand-over the vehicle must have landed
/// (PX4's "Landing detected"), s.
pub const LAND_WITHIN_S: f64 = 30.0;

/// The PX4 parameters of the failsafe flights, set for every flight:
/// `COM_OF_LOSS_T` 1 s (PX4's default, made explicit) and
/// `COM_OBL_RC_ACT` 4, land on offboard loss (PX4's default 0, position
/// mode, needs a position controller's pilot input, which SIH without RC
/// has not: the issue asks for a landing).
pub fn failsafe_parameters() -> Vec<(String, String)> {
    vec![
        ("COM_OF_LOSS_T".into(), format!("{COM_OF_LOSS_T_S}")),
        ("COM_OBL_RC_ACT".into(), "4".into()),
    ]
}

/// The envelope flight's setpoint at `t`: the plan's climb and hover,
/// then 10 m east from [`ENVELOPE_STEP_S`].
pub fn envelope_setpoint(t: f64) -> ([f64; 3], f64) {
    if t < ENVELOPE_STEP_S {
        setpoint(t)
    } else {
        ([10.0, 0.0, HOVER_Z_M], NORTH)
    }
}

/// The table and key of `max_speed_mps` in a controller's configuration
/// (`input_limits.max_speed_mps`, or under `paper.` for the QP variants),
/// for `--set`.
pub fn speed_limit_key(config_toml: &str) -> Option<String> {
    let mut table = String::new();
    for line in config_toml.lines() {
        let l = line.trim();
        if let Some(t) = l.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            table = t.trim().to_string();
        } else if l.split('=').next().map(str::trim) == Some("max_speed_mps") {
            return Some(if table.is_empty() {
                "max_speed_mps".into()
            } else {
                format!("{table}.max_speed_mps")
            });
        }
    }
    None
}

/// Hover height, m.
const HOVER_Z_M: f64 = 1.5;
/// Where the descent starts, m.
const HIGH_Z_M: f64 = 3.5;
/// The heading held, world ENU yaw (north: PX4's start).
const NORTH: f64 = core::f64::consts::FRAC_PI_2;
/// The flight's end, s from the start of streaming.
pub const FLIGHT_S: f64 = 60.0;

/// The setpoint of the flight (module docs) at `t` s from the start of
/// streaming: position (ENU, m) and yaw (rad).
pub fn setpoint(t: f64) -> ([f64; 3], f64) {
    let ramp = |t: f64, t0: f64, t1: f64, a: f64, b: f64| {
        a + (b - a) * ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
    };
    match t {
        t if t < 1.0 => ([0.0, 0.0, 0.0], NORTH),
        t if t < 4.0 => ([0.0, 0.0, ramp(t, 1.0, 4.0, 0.0, HOVER_Z_M)], NORTH),
        t if t < 28.0 => ([0.0, 0.0, HOVER_Z_M], NORTH),
        t if t < 36.0 => ([1.0, 0.0, HOVER_Z_M], NORTH),
        t if t < 44.0 => ([1.0, 0.0, ramp(t, 36.0, 40.0, HOVER_Z_M, HIGH_Z_M)], NORTH),
        t if t < 52.0 => ([1.0, 0.0, HOVER_Z_M], NORTH),
        _ => ([1.0, 0.0, HOVER_Z_M], NORTH + core::f64::consts::FRAC_PI_2),
    }
}

/// The flight as `apm fly --setpoint` lines, every 50 ms.
pub fn plan() -> String {
    plan_of(setpoint)
}

/// `setpoint` as `apm fly --setpoint` lines, every 50 ms to [`FLIGHT_S`].
fn plan_of(setpoint: fn(f64) -> ([f64; 3], f64)) -> String {
    let mut s = String::new();
    let mut k = 0u32;
    loop {
        let t = f64::from(k) * 0.05;
        if t > FLIGHT_S {
            break;
        }
        let (p, yaw) = setpoint(t);
        let _ = writeln!(
            s,
            "{}",
            serde_json::json!({"t": (t * 1000.0).round() / 1000.0, "p": p, "yaw": yaw})
        );
        k += 1;
    }
    s
}

/// What a flight must achieve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Targets {
    /// OFFBOARD and armed within this of the first setpoint, s.
    pub offboard_s: f64,
    /// Hover error RMS, m.
    pub hover_rms_m: f64,
    /// Hover error maximum, m.
    pub hover_max_m: f64,
    /// Hover tilt maximum, degrees.
    pub hover_tilt_deg: f64,
    /// Step overshoot, m.
    pub step_overshoot_m: f64,
    /// Step settled (within 0.1 m for good) by, s.
    pub step_settling_s: f64,
    /// The descent never this far above its start, m.
    pub descent_rise_m: f64,
}

impl Targets {
    /// The real-PX4 issue's targets.
    pub fn issue() -> Self {
        Self {
            offboard_s: 2.0,
            hover_rms_m: 0.10,
            hover_max_m: 0.25,
            hover_tilt_deg: 10.0,
            step_overshoot_m: 0.2,
            step_settling_s: 5.0,
            descent_rise_m: 0.3,
        }
    }
}

/// The figures of one flight.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Flight {
    /// Controller.
    pub controller: String,
    /// Which flight.
    pub kind: FlightKind,
    /// Run (0-based).
    pub run: u32,
    /// From the start of streaming to PX4's acceptance of both the
    /// OFFBOARD mode and the arming (their COMMAND_ACKs in `apm fly`'s
    /// log), s (NaN: never).
    pub offboard_s: f64,
    /// From the first setpoint to the first heartbeat saying armed in
    /// OFFBOARD, s (NaN: never). PX4 sends its heartbeat at 1 Hz on this
    /// link, so this is up to 1 s later than [`Self::offboard_s`].
    pub offboard_heartbeat_s: f64,
    /// Hover error RMS over 8-28 s, m.
    pub hover_rms_m: f64,
    /// Hover error maximum, m.
    pub hover_max_m: f64,
    /// Hover tilt maximum, degrees.
    pub hover_tilt_deg: f64,
    /// The median normalised thrust sent in the hover: on SIH's linear
    /// rotors, `MPC_THR_HOVER` ([`px4::hover_thrust`]) if the thrust curve
    /// is right.
    pub hover_thrust: f64,
    /// How far past the 1 m step's goal along x, m (0 if never).
    pub step_overshoot_m: f64,
    /// From the step until within 0.1 m of the goal for good, s (NaN:
    /// never).
    pub step_settling_s: f64,
    /// The descent's highest point above its start (3.5 m), m.
    pub descent_rise_m: f64,
    /// From the descent until within 0.1 m of 1.5 m for good, s.
    pub descent_settling_s: f64,
    /// From the yaw step until within 5° for good, s.
    pub yaw_settling_s: f64,
    /// The yaw's distance from its setpoint at the flight's end, degrees
    /// (yaw shaping, eq. 12, moves its reference towards the yaw: it ends
    /// a few degrees short).
    pub yaw_final_error_deg: f64,
    /// The first failsafe line of PX4's log, if any.
    pub failsafe: Option<String>,
    /// The failsafe flights' event: `apm fly` killed (link loss) or its
    /// hand-over to PX4's land mode (envelope), s after `apm fly` started
    /// (NaN: none, or a full flight).
    pub event_s: f64,
    /// From the event to PX4's "Failsafe activated", s (its log, polled
    /// every 20 ms; NaN: never).
    pub failsafe_after_s: f64,
    /// From the event to PX4's "Landing detected", s (NaN: never).
    pub landed_after_s: f64,
    /// From the event to PX4's "Disarmed by landing", s (NaN: never).
    pub disarmed_after_s: f64,
    /// `apm fly`'s hand-over line (envelope flight), if any.
    pub handover: Option<String>,
    /// How far `apm fly`'s control ticks ran behind its clock, ms: median,
    /// p99 and maximum (its summary line; NaN if it printed none, as when
    /// killed).
    pub tick_late_ms: [f64; 3],
    /// `apm fly`'s exit status.
    pub fly_status: Option<i32>,
    /// The targets missed, one line each (empty: passed).
    pub missed: Vec<String>,
}

/// A line of `apm fly`'s stdout, the parts used here.
struct Sample {
    t: f64,
    p: [f64; 3],
    sp: [f64; 3],
    sp_yaw: f64,
    tilt_rad: f64,
    yaw_rad: f64,
    thrust: f64,
    offboard: bool,
}

fn sample(v: &serde_json::Value) -> Option<Sample> {
    let f = |x: &serde_json::Value| x.as_f64();
    let v3 = |x: &serde_json::Value| Some([f(&x[0])?, f(&x[1])?, f(&x[2])?]);
    let q = &v["q"];
    let (w, x, y, z) = (f(&q[0])?, f(&q[1])?, f(&q[2])?, f(&q[3])?);
    let main_mode = v["custom_mode"]
        .as_u64()
        .map(|m| apm_adapters::mavlink::telemetry::px4_main_mode(m as u32));
    Some(Sample {
        t: f(&v["t"])?,
        p: v3(&v["p"])?,
        sp: v3(&v["setpoint"]["p"])?,
        sp_yaw: f(&v["setpoint"]["yaw"])?,
        tilt_rad: (1.0 - 2.0 * (x * x + y * y)).clamp(-1.0, 1.0).acos(),
        yaw_rad: (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
        thrust: v["thrust_normalised"].as_f64().unwrap_or(f64::NAN),
        offboard: v["armed"].as_bool() == Some(true)
            && main_mode == Some(apm_adapters::mavlink::telemetry::PX4_MAIN_MODE_OFFBOARD),
    })
}

/// The samples of `apm fly`'s lines (a line that is not one is skipped).
fn samples(fly_stdout: &str) -> Vec<Sample> {
    fly_stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| sample(&v))
        .collect()
}

/// From `from` until `error` stays within `within` to the window's end
/// `to` (times from the start of streaming); NaN if it never does.
fn settling(
    samples: &[Sample],
    t0: f64,
    from: f64,
    to: f64,
    within: f64,
    error: impl Fn(&Sample) -> f64,
) -> f64 {
    let w: Vec<&Sample> = samples
        .iter()
        .filter(|s| s.t - t0 >= from && s.t - t0 < to)
        .collect();
    match w.iter().rposition(|s| error(s) > within) {
        None if !w.is_empty() => 0.0,
        None => f64::NAN,
        Some(i) if i + 1 < w.len() => w[i + 1].t - t0 - from,
        Some(_) => f64::NAN,
    }
}

fn wrap(a: f64) -> f64 {
    let two_pi = 2.0 * core::f64::consts::PI;
    (a + core::f64::consts::PI).rem_euclid(two_pi) - core::f64::consts::PI
}

/// The figures of `apm fly`'s lines `fly_stdout` and PX4's log `px4_log`,
/// checked against `targets`.
pub fn figures(
    controller: &str,
    run: u32,
    fly_stdout: &str,
    fly_stderr: &str,
    px4_log: &str,
    targets: &Targets,
) -> Flight {
    let samples = samples(fly_stdout);
    let t0 = samples.first().map_or(0.0, |s| s.t);
    let window = |a: f64, b: f64| {
        samples
            .iter()
            .filter(move |s| s.t - t0 >= a && s.t - t0 < b)
    };
    let dist = |s: &Sample| {
        ((s.p[0] - s.sp[0]).powi(2) + (s.p[1] - s.sp[1]).powi(2) + (s.p[2] - s.sp[2]).powi(2))
            .sqrt()
    };
    // The samples whose setpoint is the hover point (the first line's
    // time is not exactly the setpoint file's zero: the window's last
    // samples may already carry the step).
    let hover: Vec<&Sample> = window(8.0, 28.0)
        .filter(|s| s.sp == [0.0, 0.0, HOVER_Z_M])
        .collect();
    let n = hover.len().max(1) as f64;
    let hover_rms_m = if hover.is_empty() {
        f64::NAN
    } else {
        (hover.iter().map(|s| dist(s).powi(2)).sum::<f64>() / n).sqrt()
    };
    let max_of = |it: &mut dyn Iterator<Item = f64>| it.fold(f64::NAN, f64::max);
    let hover_max_m = max_of(&mut hover.iter().map(|s| dist(s)));
    let hover_tilt_deg = max_of(&mut hover.iter().map(|s| s.tilt_rad.to_degrees()));
    let mut thrusts: Vec<f64> = hover
        .iter()
        .map(|s| s.thrust)
        .filter(|u| u.is_finite())
        .collect();
    thrusts.sort_by(f64::total_cmp);
    let hover_thrust = thrusts.get(thrusts.len() / 2).copied().unwrap_or(f64::NAN);
    let step_overshoot_m = max_of(&mut window(28.0, 36.0).map(|s| s.p[0] - 1.0)).max(0.0);
    let step_settling_s = settling(&samples, t0, 28.0, 36.0, 0.1, dist);
    let descent_rise_m = max_of(&mut window(44.0, 52.0).map(|s| s.p[2] - HIGH_Z_M));
    let descent_settling_s = settling(&samples, t0, 44.0, 52.0, 0.1, dist);
    let yaw_settling_s = settling(&samples, t0, 52.0, FLIGHT_S, 5f64.to_radians(), |s| {
        wrap(s.yaw_rad - s.sp_yaw).abs()
    });
    let yaw_final_error_deg = samples
        .last()
        .map_or(f64::NAN, |s| wrap(s.yaw_rad - s.sp_yaw).abs().to_degrees());
    let offboard_heartbeat_s = samples
        .iter()
        .find(|s| s.offboard)
        .map_or(f64::NAN, |s| s.t - t0);
    // `apm fly:    1.570 s: ack MAV_CMD_DO_SET_MODE: MAV_RESULT_ACCEPTED`.
    let at = |needle: &str| {
        fly_stderr
            .lines()
            .find(|l| l.contains(needle))
            .and_then(|l| {
                l.strip_prefix("apm fly:")?
                    .split(" s:")
                    .next()?
                    .trim()
                    .parse::<f64>()
                    .ok()
            })
            .unwrap_or(f64::NAN)
    };
    let streaming = at("streaming setpoints");
    let offboard_s = at("ack MAV_CMD_DO_SET_MODE: MAV_RESULT_ACCEPTED")
        .max(at("ack MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_ACCEPTED"))
        - streaming;
    let failsafe = px4_log
        .lines()
        .find(|l| l.to_lowercase().contains("failsafe"))
        .map(|l| l.trim().to_string());
    let mut missed = Vec::new();
    let mut check = |ok: bool, what: String| {
        if !ok {
            missed.push(what);
        }
    };
    let reached = samples.last().is_some_and(|s| s.t - t0 >= FLIGHT_S - 1.0);
    check(reached, "the flight did not reach its end".into());
    check(
        offboard_heartbeat_s.is_finite(),
        "no heartbeat said armed in OFFBOARD".into(),
    );
    check(
        offboard_s <= targets.offboard_s,
        format!(
            "OFFBOARD after {offboard_s:.2} s (at most {} s)",
            targets.offboard_s
        ),
    );
    check(
        hover_rms_m <= targets.hover_rms_m,
        format!(
            "hover RMS {hover_rms_m:.3} m (at most {} m)",
            targets.hover_rms_m
        ),
    );
    check(
        hover_max_m <= targets.hover_max_m,
        format!(
            "hover max {hover_max_m:.3} m (at most {} m)",
            targets.hover_max_m
        ),
    );
    check(
        hover_tilt_deg <= targets.hover_tilt_deg,
        format!(
            "hover tilt {hover_tilt_deg:.1}° (at most {}°)",
            targets.hover_tilt_deg
        ),
    );
    check(
        step_overshoot_m <= targets.step_overshoot_m,
        format!(
            "step overshoot {step_overshoot_m:.3} m (at most {} m)",
            targets.step_overshoot_m
        ),
    );
    check(
        step_settling_s <= targets.step_settling_s,
        format!(
            "step settling {step_settling_s:.2} s (at most {} s)",
            targets.step_settling_s
        ),
    );
    check(
        descent_rise_m <= targets.descent_rise_m,
        format!(
            "descent rose {descent_rise_m:.3} m above its start (at most {} m)",
            targets.descent_rise_m
        ),
    );
    check(
        failsafe.is_none(),
        format!("PX4: {}", failsafe.clone().unwrap_or_default()),
    );
    Flight {
        controller: controller.to_string(),
        kind: FlightKind::Full,
        run,
        offboard_s,
        offboard_heartbeat_s,
        hover_rms_m,
        hover_max_m,
        hover_tilt_deg,
        hover_thrust,
        step_overshoot_m,
        step_settling_s,
        descent_rise_m,
        descent_settling_s,
        yaw_settling_s,
        yaw_final_error_deg,
        failsafe,
        event_s: f64::NAN,
        failsafe_after_s: f64::NAN,
        landed_after_s: f64::NAN,
        disarmed_after_s: f64::NAN,
        handover: None,
        tick_late_ms: tick_lateness(fly_stderr),
        fly_status: None,
        missed,
    }
}

/// `apm fly`'s "ticks behind the clock: median A ms, p99 B ms, max C ms".
fn tick_lateness(fly_stderr: &str) -> [f64; 3] {
    let mut out = [f64::NAN; 3];
    if let Some(rest) = fly_stderr
        .lines()
        .rev()
        .find_map(|l| l.split("ticks behind the clock: ").nth(1))
    {
        for (slot, key) in out.iter_mut().zip(["median ", "p99 ", "max "]) {
            *slot = rest
                .split(key)
                .nth(1)
                .and_then(|v| v.split(" ms").next())
                .and_then(|v| v.trim().parse().ok())
                .unwrap_or(f64::NAN);
        }
    }
    out
}

/// PX4's log lines a failsafe flight is timed by ([`PxEvents`]).
const FAILSAFE_LINE: &str = "Failsafe activated";
const LANDED_LINE: &str = "Landing detected";
const DISARMED_LINE: &str = "Disarmed by landing";

/// When PX4's log first said each of its failsafe lines, s after `apm fly`
/// started (polled every 20 ms, so up to 20 ms late).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PxEvents {
    /// "Failsafe activated".
    pub failsafe_s: Option<f64>,
    /// "Landing detected".
    pub landed_s: Option<f64>,
    /// "Disarmed by landing".
    pub disarmed_s: Option<f64>,
    /// `apm fly` killed (link-loss flight).
    pub killed_s: Option<f64>,
}

impl PxEvents {
    /// Notes the lines `log` holds that were not seen before, at `now_s`.
    fn update(&mut self, log: &str, now_s: f64) {
        for (line, seen) in [
            (FAILSAFE_LINE, &mut self.failsafe_s),
            (LANDED_LINE, &mut self.landed_s),
            (DISARMED_LINE, &mut self.disarmed_s),
        ] {
            if seen.is_none() && log.contains(line) {
                *seen = Some(now_s);
            }
        }
    }
}

/// The figures of a failsafe flight ([`FlightKind::LinkLoss`] or
/// [`FlightKind::Envelope`]): OFFBOARD as in [`figures`], then the event
/// (the kill, or `apm fly`'s hand-over line) and PX4's failsafe, landing
/// and disarming after it, against the real-PX4 issue's bounds.
#[allow(clippy::too_many_arguments)]
pub fn failsafe_figures(
    kind: FlightKind,
    controller: &str,
    run: u32,
    fly_stdout: &str,
    fly_stderr: &str,
    px4_log: &str,
    events: &PxEvents,
    fly_status: Option<i32>,
    targets: &Targets,
) -> Flight {
    let mut f = figures(controller, run, fly_stdout, fly_stderr, px4_log, targets);
    f.kind = kind;
    f.fly_status = fly_status;
    // Of the full flight's figures only OFFBOARD's apply; the hover's are
    // kept for information, over what there was of it.
    f.missed
        .retain(|m| m.starts_with("OFFBOARD") || m.starts_with("no heartbeat"));
    for x in [
        &mut f.step_overshoot_m,
        &mut f.step_settling_s,
        &mut f.descent_rise_m,
        &mut f.descent_settling_s,
        &mut f.yaw_settling_s,
        &mut f.yaw_final_error_deg,
    ] {
        *x = f64::NAN;
    }
    let stamp = |l: &str| -> Option<f64> {
        l.strip_prefix("apm fly:")?
            .split(" s:")
            .next()?
            .trim()
            .parse()
            .ok()
    };
    let handover = fly_stderr
        .lines()
        .find(|l| l.contains("handing over to the autopilot"));
    f.handover = handover.map(|l| l.trim().to_string());
    let streaming = fly_stderr
        .lines()
        .find(|l| l.contains("streaming setpoints"))
        .and_then(stamp)
        .unwrap_or(f64::NAN);
    let event = match kind {
        FlightKind::LinkLoss => events.killed_s,
        _ => handover.and_then(stamp),
    };
    f.event_s = event.unwrap_or(f64::NAN);
    let after = |t: Option<f64>| match (t, event) {
        (Some(t), Some(e)) if t >= e => t - e,
        _ => f64::NAN,
    };
    f.failsafe_after_s = after(events.failsafe_s);
    f.landed_after_s = after(events.landed_s);
    f.disarmed_after_s = after(events.disarmed_s);
    let mut check = |ok: bool, what: String| {
        if !ok {
            f.missed.push(what);
        }
    };
    match kind {
        FlightKind::LinkLoss => {
            check(
                event.is_some(),
                "apm fly was not killed (it ended first)".into(),
            );
            check(
                f.failsafe_after_s <= OFFBOARD_LOSS_S,
                format!(
                    "PX4's failsafe {} s after the kill (at most COM_OF_LOSS_T + 0.5 = {OFFBOARD_LOSS_S} s)",
                    num(f.failsafe_after_s, 2)
                ),
            );
        }
        _ => {
            check(
                event.is_some_and(|t| t - streaming >= ENVELOPE_STEP_S),
                format!(
                    "no hand-over after the step at {ENVELOPE_STEP_S} s (hand-over at {} s of streaming)",
                    num(f.event_s - streaming, 2)
                ),
            );
            check(
                fly_status == Some(3),
                format!("apm fly exited with {fly_status:?}, not 3 (handed over)"),
            );
            check(
                f.failsafe.is_none(),
                format!("PX4: {}", f.failsafe.clone().unwrap_or_default()),
            );
        }
    }
    check(
        f.landed_after_s <= LAND_WITHIN_S,
        format!(
            "PX4 detected no landing within {LAND_WITHIN_S} s ({} s)",
            num(f.landed_after_s, 1)
        ),
    );
    f
}

/// What every flight of one `apm sitl` run shares, worked out once.
struct Setup<'a> {
    /// The SITL folder.
    px4_dir: PathBuf,
    /// SIH's parameters for the vehicle (and EKF2's for the
    /// motion-capture feed).
    parameters: Vec<(String, String)>,
    /// Whether each flight has a motion-capture feed
    /// ([`crate::hil::mocap::Feed`]).
    mocap: bool,
    /// `--vehicle` as given (passed on to `apm fly`).
    vehicle_arg: &'a str,
    /// The thrust curve, TOML.
    curve_toml: String,
    /// The vehicle.
    vehicle: apm_core::vehicle::VehicleDescription<f64>,
    /// The setpoints, `apm fly --setpoint` lines.
    plan: String,
    /// The envelope flight's setpoints.
    envelope_plan: String,
    /// The targets.
    targets: Targets,
    /// `apm fly`'s signing options.
    signing: &'a SigningArgs,
}

/// One flight of `kind`: PX4 instance `instance` started with the setup's
/// parameters, `apm fly` (this program) flying `controller` against it,
/// both stopped.
fn fly_once(
    setup: &Setup<'_>,
    instance: u8,
    (controller, kind, run): (&str, FlightKind, u32),
    dir: &Path,
) -> Result<Flight, SitlError> {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir)?;
    let plan_path = dir.join("setpoints.jsonl");
    std::fs::write(
        &plan_path,
        match kind {
            FlightKind::Envelope => &setup.envelope_plan,
            _ => &setup.plan,
        },
    )?;
    let curve_path = dir.join("thrust-curve.toml");
    std::fs::write(&curve_path, &setup.curve_toml)?;
    let log = dir.join("px4.log");
    // Listening before PX4 starts: EKF2 has poses from its first second.
    let feed = if setup.mocap {
        Some(crate::hil::mocap::Feed::start(instance, instance + 1)?)
    } else {
        None
    };
    let mut px4 = Instance::start(
        &setup.px4_dir,
        instance,
        &dir.join("px4"),
        &log,
        &setup.parameters,
        60,
    )?;
    // `run-sih.sh --wait` returns at "home set" and the startup script's
    // end; the estimator may not have converged then (a flight armed 1.6 s
    // after that, its EKF still reporting a high gyro bias, flew away
    // when the EKF reset). Wait for PX4's own "Ready for takeoff" (its
    // arming checks passed), at most 15 s.
    if !px4.wait_for_log("Ready for takeoff", Duration::from_secs(15)) {
        eprintln!(
            "apm sitl: {controller} run {run}: PX4 instance {instance} never said \"Ready for takeoff\"; flying anyway"
        );
    }
    let mut fly = Command::new(std::env::current_exe()?);
    fly.args([
        "fly",
        "--controller",
        controller,
        "--vehicle",
        setup.vehicle_arg,
        "--offboard-mode",
    ])
    .arg("--mavlink")
    .arg(px4.mavlink_url())
    .arg("--autopilot-system")
    .arg(px4.system_id().to_string())
    .arg("--thrust-curve")
    .arg(&curve_path)
    .arg("--setpoint")
    .arg(&plan_path)
    .arg("--record")
    .arg(dir.join("fly.tlog"));
    if let Some(key) = &setup.signing.signing_key {
        fly.arg("--signing-key")
            .arg(key)
            .arg("--signing-link-id")
            .arg(setup.signing.signing_link_id.to_string());
        if setup.signing.allow_unsigned {
            fly.arg("--allow-unsigned");
        }
    }
    if kind == FlightKind::Envelope {
        let key = envelope_key(setup, controller)?;
        fly.args(["--set", &format!("{key}={ENVELOPE_SPEED_MPS}")])
            .args(["--land-timeout", &format!("{LAND_WITHIN_S}")]);
    }
    let stdout = std::fs::File::create(dir.join("fly.jsonl"))?;
    let stderr = std::fs::File::create(dir.join("fly.err"))?;
    let spawned = Instant::now();
    let mut child = fly
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()?;
    // The flight plus a margin for PX4's link to come up.
    let limit_s = match kind {
        FlightKind::LinkLoss => KILL_S + LAND_WITHIN_S + 10.0,
        _ => FLIGHT_S + 30.0,
    };
    let mut events = PxEvents::default();
    let mut status = None;
    let mut exited_s = None;
    loop {
        let now_s = spawned.elapsed().as_secs_f64();
        events.update(&px4.log_text(), now_s);
        if exited_s.is_none() {
            if let Some(s) = child.try_wait()? {
                status = s.code();
                exited_s = Some(now_s);
            }
        }
        if kind == FlightKind::LinkLoss && exited_s.is_none() && now_s >= KILL_S {
            // The link lost: no setpoint, no heartbeat from here on.
            let _ = child.kill();
            let _ = child.wait();
            events.killed_s = Some(spawned.elapsed().as_secs_f64());
            exited_s = events.killed_s;
        }
        let done = match (kind, exited_s) {
            (_, None) => false,
            (FlightKind::Full, Some(_)) => true,
            // After the kill or the hand-over, until PX4 disarms (or gives
            // up waiting).
            (_, Some(e)) => events.disarmed_s.is_some() || now_s > e + LAND_WITHIN_S,
        };
        if done {
            break;
        }
        if now_s > limit_s {
            let _ = child.kill();
            let _ = child.wait();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    px4.stop();
    let fed = feed.map(crate::hil::mocap::Feed::stop).transpose()?;
    let fly_stdout = std::fs::read_to_string(dir.join("fly.jsonl"))?;
    let fly_stderr = std::fs::read_to_string(dir.join("fly.err"))?;
    let flight = match kind {
        FlightKind::Full => {
            let mut f = figures(
                controller,
                run,
                &fly_stdout,
                &fly_stderr,
                &px4.log_text(),
                &setup.targets,
            );
            f.fly_status = status;
            if status != Some(0) {
                f.missed.push(format!("apm fly exited with {status:?}"));
            }
            f
        }
        _ => failsafe_figures(
            kind,
            controller,
            run,
            &fly_stdout,
            &fly_stderr,
            &px4.log_text(),
            &events,
            status,
            &setup.targets,
        ),
    };
    let mut flight = flight;
    // A flight on the feed with no pose sent flew on nothing PX4 could
    // fuse: it is not the flight asked for, whatever its figures.
    if let Some(c) = fed {
        if c.sent == 0 {
            flight.missed.push(format!(
                "motion capture: no pose sent to PX4 ({} ground-truth samples received)",
                c.truth
            ));
        }
    }
    plot_position(&fly_stdout, controller, &dir.join("position.png"));
    Ok(flight)
}

/// The `--set` key of `controller`'s measured-speed bound on the setup's
/// vehicle ([`speed_limit_key`]).
fn envelope_key(setup: &Setup<'_>, controller: &str) -> Result<String, SitlError> {
    let entry = registry::find(controller)
        .ok_or_else(|| SitlError::Args(format!("unknown controller '{controller}'")))?;
    let options = registry::BuildOptions {
        vehicle: Some(setup.vehicle),
        ..Default::default()
    };
    let built = entry
        .build(&options)
        .map_err(|e| SitlError::Args(format!("{controller}: {e}")))?;
    speed_limit_key(&built.config_toml).ok_or_else(|| {
        SitlError::Args(format!(
            "{controller}: no max_speed_mps in its configuration"
        ))
    })
}

/// Position against setpoint over the flight (x, z and their setpoints;
/// y and its setpoint 0), as `path` (PNG); a plot that cannot be drawn is
/// said on stderr and skipped (the figures stand without it).
fn plot_position(fly_stdout: &str, controller: &str, path: &Path) {
    let samples = samples(fly_stdout);
    let t0 = samples.first().map_or(0.0, |s| s.t);
    let series = |f: &dyn Fn(&Sample) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|s| (s.t - t0, f(s))).collect()
    };
    let lines = [
        ("x (east)", series(&|s| s.p[0])),
        ("x setpoint", series(&|s| s.sp[0])),
        ("y (north)", series(&|s| s.p[1])),
        ("z (up)", series(&|s| s.p[2])),
        ("z setpoint", series(&|s| s.sp[2])),
    ];
    let refs: Vec<(&str, &[(f64, f64)])> = lines.iter().map(|(n, d)| (*n, d.as_slice())).collect();
    let title = format!("{controller} on PX4 SITL (SIH): position (PX4's estimate) and setpoint");
    if let Err(e) = crate::report::plot::line_chart(path, &title, "t [s]", "m", &refs) {
        eprintln!("apm sitl: {}: {e}", path.display());
    }
}

/// The flights of `choice` for `controllers` (registry order): see
/// [`SitlArgs::flight`].
pub fn work_list(
    controllers: &[&'static str],
    choice: FlightChoice,
) -> Vec<(&'static str, FlightKind)> {
    let each = |k: FlightKind| controllers.iter().map(move |c| (*c, k));
    match choice {
        FlightChoice::Full => each(FlightKind::Full).collect(),
        FlightChoice::LinkLoss => each(FlightKind::LinkLoss).collect(),
        FlightChoice::Envelope => each(FlightKind::Envelope).collect(),
        FlightChoice::All => {
            let mut families = Vec::new();
            let mut firsts = Vec::new();
            for c in controllers {
                let family = registry::find(c).map_or("", |e| e.family);
                if !families.contains(&family) {
                    families.push(family);
                    firsts.push(*c);
                }
            }
            let mut w: Vec<_> = each(FlightKind::Full).collect();
            for k in [FlightKind::LinkLoss, FlightKind::Envelope] {
                w.extend(firsts.iter().map(|c| (*c, k)));
            }
            w
        }
    }
}

/// Runs the flights `args` asks for, `args.jobs` side by side, in
/// registry order (then run order), the full flights first.
pub fn flights(args: &SitlArgs) -> Result<Vec<Flight>, SitlError> {
    if !(1..=9).contains(&args.jobs) {
        return Err(SitlError::Args(format!(
            "--jobs {}: 1 to 9 instances",
            args.jobs
        )));
    }
    if args.repeat == 0 {
        return Err(SitlError::Args("--repeat 0: at least one flight".into()));
    }
    // A key `apm fly` would refuse (missing, short, readable by others)
    // stops the run before any PX4 starts.
    args.signing
        .load()
        .map_err(|e| SitlError::Args(e.to_string()))?;
    let controllers: Vec<&'static str> = if args.controller == "all" {
        registry::names()
    } else {
        vec![
            registry::find(&args.controller)
                .ok_or_else(|| {
                    SitlError::Args(format!(
                        "unknown controller '{}' (known: all, {})",
                        args.controller,
                        registry::names().join(", ")
                    ))
                })?
                .name,
        ]
    };
    let vehicle =
        apm_sim::vehicle::resolve(&args.vehicle).map_err(|e| SitlError::Args(e.to_string()))?;
    let mut parameters = px4::sih_parameters(&vehicle)?;
    parameters.extend(failsafe_parameters());
    let mocap = args.position_source == PositionSource::Mocap;
    if mocap {
        parameters.extend(crate::hil::mocap::parameters());
    }
    let setup = Setup {
        parameters,
        mocap,
        px4_dir: px4::locate(args.px4.as_deref())?,
        vehicle_arg: &args.vehicle,
        curve_toml: toml::to_string(&px4::thrust_curve(&vehicle))
            .map_err(|e| SitlError::Args(e.to_string()))?,
        vehicle,
        plan: plan(),
        envelope_plan: plan_of(envelope_setpoint),
        targets: Targets::issue(),
        signing: &args.signing,
    };
    let work: VecDeque<(&'static str, FlightKind, u32)> = work_list(&controllers, args.flight)
        .into_iter()
        .flat_map(|(c, k)| (0..args.repeat).map(move |r| (c, k, r)))
        .collect();
    let total = work.len();
    let queue = Mutex::new(work);
    let done: Mutex<Vec<Result<Flight, SitlError>>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for instance in 1..=args.jobs.min(total as u8) {
            let (queue, done, setup) = (&queue, &done, &setup);
            // The queue's lock is taken and released inside `next`, not
            // held over a flight.
            let next = move || queue.lock().ok().and_then(|mut q| q.pop_front());
            s.spawn(move || {
                while let Some((controller, kind, run)) = next() {
                    let dir = args
                        .out
                        .join(kind.folder())
                        .join(format!("{controller}-{run}"));
                    let r = fly_once(setup, instance, (controller, kind, run), &dir);
                    if let Ok(f) = &r {
                        eprintln!(
                            "apm sitl: {controller} {kind:?} run {run} on instance {instance}: {}",
                            if f.missed.is_empty() {
                                "passed".to_string()
                            } else {
                                f.missed.join("; ")
                            }
                        );
                    }
                    if let Ok(mut d) = done.lock() {
                        d.push(r);
                    }
                }
            });
        }
    });
    let mut out = done
        .into_inner()
        .map_err(|_| SitlError::Args("a flight thread panicked".into()))?
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
    let order = |f: &Flight| {
        (
            f.kind as u8,
            controllers.iter().position(|c| *c == f.controller),
            f.run,
        )
    };
    out.sort_by_key(order);
    Ok(out)
}

fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "—".into()
    }
}

/// The flights as a Markdown table, one row per flight.
pub fn markdown(flights: &[Flight]) -> String {
    let mut s = String::from(
        "| controller | run | OFFBOARD accepted (s) | hover RMS (m) | hover max (m) | tilt max (°) | hover thrust | step overshoot (m) | step settling (s) | descent rise (m) | descent settling (s) | yaw settling (s) | loop late median / p99 / max (ms) | failsafe | passed |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |\n",
    );
    let passed = |f: &Flight| {
        if f.missed.is_empty() {
            "yes".to_string()
        } else {
            format!("no: {}", f.missed.join("; "))
        }
    };
    for f in flights.iter().filter(|f| f.kind == FlightKind::Full) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} / {} | {} | {} |",
            f.controller,
            f.run,
            num(f.offboard_s, 2),
            num(f.hover_rms_m, 3),
            num(f.hover_max_m, 3),
            num(f.hover_tilt_deg, 1),
            num(f.hover_thrust, 3),
            num(f.step_overshoot_m, 3),
            num(f.step_settling_s, 2),
            num(f.descent_rise_m, 3),
            num(f.descent_settling_s, 2),
            num(f.yaw_settling_s, 2),
            num(f.tick_late_ms[0], 2),
            num(f.tick_late_ms[1], 2),
            num(f.tick_late_ms[2], 1),
            f.failsafe.as_deref().map_or("none", |_| "yes"),
            passed(f),
        );
    }
    let failsafe: Vec<&Flight> = flights
        .iter()
        .filter(|f| f.kind != FlightKind::Full)
        .collect();
    if !failsafe.is_empty() {
        s.push_str(
            "\n| controller | flight | run | OFFBOARD accepted (s) | event at (s) | PX4 failsafe after (s) | landed after (s) | disarmed after (s) | apm fly status | passed |\n\
             | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n",
        );
        for f in failsafe {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                f.controller,
                f.kind.folder(),
                f.run,
                num(f.offboard_s, 2),
                num(f.event_s, 2),
                num(f.failsafe_after_s, 2),
                num(f.landed_after_s, 1),
                num(f.disarmed_after_s, 1),
                f.fly_status.map_or("killed".into(), |c| c.to_string()),
                passed(f),
            );
        }
    }
    s
}

/// `apm sitl`: the flights, their table (or JSON lines) on `out`; exit
/// status 1 if a flight fell short.
pub fn sitl(args: &SitlArgs, mut out: impl Write) -> Result<(), SitlError> {
    let flights = flights(args)?;
    // The table goes to DIR/sitl.md whatever the output's form.
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("sitl.md"), markdown(&flights))?;
    if args.json {
        for f in &flights {
            writeln!(
                out,
                "{}",
                serde_json::to_string(f).map_err(|e| SitlError::Args(e.to_string()))?
            )?;
        }
    } else {
        write!(out, "{}", markdown(&flights))?;
    }
    out.flush()?;
    let short = flights.iter().filter(|f| !f.missed.is_empty()).count();
    if short > 0 {
        return Err(SitlError::ShortOfTargets(short, flights.len()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_is_the_table_of_the_module_docs() {
        assert_eq!(setpoint(0.5), ([0.0, 0.0, 0.0], NORTH));
        assert_eq!(setpoint(2.5).0[2], 0.75);
        assert_eq!(setpoint(10.0), ([0.0, 0.0, 1.5], NORTH));
        assert_eq!(setpoint(30.0).0, [1.0, 0.0, 1.5]);
        assert_eq!(setpoint(38.0).0[2], 2.5);
        assert_eq!(setpoint(43.0).0[2], 3.5);
        assert_eq!(setpoint(45.0).0[2], 1.5);
        assert!((setpoint(55.0).1 - core::f64::consts::PI).abs() < 1e-15);
        let text = plan();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1201);
        assert!(
            lines[0].starts_with("{\"p\":[0.0,0.0,0.0],\"t\":0.0,"),
            "{}",
            lines[0]
        );
    }

    /// Every controller's measured-speed bound can be set by the key
    /// found, and setting it changes the bound.
    #[test]
    fn every_controller_has_a_speed_limit_key() {
        let vehicle = apm_sim::vehicle::resolve("px4-sih").unwrap();
        for entry in registry::all() {
            let options = registry::BuildOptions {
                vehicle: Some(vehicle),
                ..Default::default()
            };
            let built = entry.build(&options).unwrap();
            let key = speed_limit_key(&built.config_toml).unwrap();
            let set = registry::BuildOptions {
                config_set: vec![format!("{key}={ENVELOPE_SPEED_MPS}")],
                ..options
            };
            let text = entry.build(&set).unwrap().config_toml;
            let speeds: Vec<&str> = text
                .lines()
                .filter(|l| l.trim_start().starts_with("max_speed_mps"))
                .collect();
            assert_eq!(speeds.len(), 1, "{}: {speeds:?}", entry.name);
            assert!(
                speeds[0].contains(&format!("= {ENVELOPE_SPEED_MPS}")),
                "{}: {key}: {}",
                entry.name,
                speeds[0]
            );
        }
        assert_eq!(speed_limit_key("[a]\nx = 1\n"), None);
    }

    #[test]
    fn all_flies_the_failsafe_flights_for_the_first_of_each_family() {
        let names = registry::names();
        let w = work_list(&names, FlightChoice::All);
        let of = |k: FlightKind| -> Vec<&str> {
            w.iter()
                .filter(|(_, kk)| *kk == k)
                .map(|(c, _)| *c)
                .collect()
        };
        assert_eq!(of(FlightKind::Full), names);
        let firsts = ["paper-stiff", "qp-clarabel", "px4-cascade"];
        assert_eq!(of(FlightKind::LinkLoss), firsts);
        assert_eq!(of(FlightKind::Envelope), firsts);
        assert_eq!(w.len(), names.len() + 6);
        // Full flights first: the long ones, so the short ones fill the
        // tail.
        assert!(w[..names.len()].iter().all(|(_, k)| *k == FlightKind::Full));
        assert_eq!(
            work_list(&["lee-se3"], FlightChoice::LinkLoss),
            [("lee-se3", FlightKind::LinkLoss)]
        );
    }

    /// The failsafe figures are the events' times from the kill or the
    /// hand-over, against COM_OF_LOSS_T + 0.5 s and a landing in 30 s.
    #[test]
    fn failsafe_figures_time_px4_from_the_event() {
        let err = "apm fly:    0.750 s: streaming setpoints: telemetry fresh\n\
                   apm fly:    1.760 s: ack MAV_CMD_DO_SET_MODE: MAV_RESULT_ACCEPTED\n\
                   apm fly:    1.760 s: ack MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_ACCEPTED\n";
        let t = Targets::issue();
        // One line: armed in OFFBOARD (its heartbeat).
        let line = serde_json::json!({"t": 2.0, "p": [0.0, 0.0, 0.0], "setpoint": {"p": [0.0, 0.0, 0.0], "yaw": NORTH}, "q": [1.0, 0.0, 0.0, 0.0], "armed": true, "custom_mode": 6u64 << 16, "thrust_normalised": 0.49}).to_string();
        let events = PxEvents {
            failsafe_s: Some(17.05),
            landed_s: Some(24.5),
            disarmed_s: Some(26.5),
            killed_s: Some(16.0),
        };
        let f = failsafe_figures(
            FlightKind::LinkLoss,
            "x",
            0,
            &line,
            err,
            "",
            &events,
            None,
            &t,
        );
        assert!((f.offboard_s - 1.01).abs() < 1e-9, "{}", f.offboard_s);
        assert!((f.failsafe_after_s - 1.05).abs() < 1e-9);
        assert!((f.landed_after_s - 8.5).abs() < 1e-9);
        assert!((f.disarmed_after_s - 10.5).abs() < 1e-9);
        assert!(f.missed.is_empty(), "{:?}", f.missed);
        // Late, or never landed.
        let late = PxEvents {
            failsafe_s: Some(17.6),
            landed_s: None,
            ..events
        };
        let f = failsafe_figures(
            FlightKind::LinkLoss,
            "x",
            0,
            &line,
            err,
            "",
            &late,
            None,
            &t,
        );
        assert_eq!(f.missed.len(), 2, "{:?}", f.missed);
        // The envelope: the hand-over line is the event.
        let handed = format!(
            "{err}apm fly:   15.300 s: handing over to the autopilot: 20 steps in a row refused\n"
        );
        let px4 = PxEvents {
            failsafe_s: None,
            killed_s: None,
            ..events
        };
        let f = failsafe_figures(
            FlightKind::Envelope,
            "x",
            0,
            &line,
            &handed,
            "",
            &px4,
            Some(3),
            &t,
        );
        assert!((f.event_s - 15.3).abs() < 1e-9 && (f.landed_after_s - 9.2).abs() < 1e-9);
        assert!(f.missed.is_empty(), "{:?}", f.missed);
        assert!(f
            .handover
            .as_deref()
            .is_some_and(|h| h.contains("20 steps")));
        // No hand-over (exit 0), or one in the hover, or PX4's own
        // failsafe, are missed.
        let f = failsafe_figures(
            FlightKind::Envelope,
            "x",
            0,
            &line,
            err,
            "",
            &px4,
            Some(0),
            &t,
        );
        assert_eq!(f.missed.len(), 3, "{:?}", f.missed);
        let early = handed.replace("15.300", "12.000");
        let f = failsafe_figures(
            FlightKind::Envelope,
            "x",
            0,
            &line,
            &early,
            "WARN  [failsafe] Failsafe activated\n",
            &px4,
            Some(3),
            &t,
        );
        assert_eq!(f.missed.len(), 2, "{:?}", f.missed);
    }

    /// A synthetic flight: the figures are what the samples say.
    #[test]
    fn figures_read_the_flights_lines() {
        let mut text = String::new();
        for k in 0..=6000 {
            let t = 100.0 + f64::from(k) * 0.01;
            let rel = t - 100.0;
            let (sp, yaw) = setpoint(rel);
            // 0.05 m east of the setpoint in hover; the step overshoots
            // 0.15 m for 1 s; the descent rises 0.1 m first; yaw lags 2 s.
            let mut p = sp;
            if (8.0..28.0).contains(&rel) {
                p[0] += 0.05;
            }
            if (28.0..29.0).contains(&rel) {
                p[0] = 1.15;
            }
            if (44.0..44.5).contains(&rel) {
                p[2] = 3.6;
            }
            let yaw_now = if (52.0..54.0).contains(&rel) {
                NORTH
            } else {
                yaw
            };
            let (h, tilt) = (yaw_now / 2.0, 0.1f64 / 2.0);
            // Yaw about z then a small roll: q = q_z q_x.
            let q = [
                h.cos() * tilt.cos(),
                h.cos() * tilt.sin(),
                h.sin() * tilt.sin(),
                h.sin() * tilt.cos(),
            ];
            let mode = if rel >= 1.5 { 6u64 << 16 } else { 0 };
            let v = serde_json::json!({"t": t, "p": p, "setpoint": {"p": sp, "yaw": yaw}, "q": q, "armed": rel >= 1.5, "custom_mode": mode, "thrust_normalised": 0.49 + 0.001 * f64::from(k % 3)});
            text.push_str(&v.to_string());
            text.push('\n');
        }
        let err = "apm fly:    0.560 s: streaming setpoints: telemetry fresh\n\
                   apm fly:    1.570 s: ack MAV_CMD_DO_SET_MODE: MAV_RESULT_ACCEPTED\n\
                   apm fly:    1.580 s: ack MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_ACCEPTED\n\
                   apm fly: done after 60.860 s: 6001 setpoints sent (0 thrust-clamped), 0 steps refused, 0 ticks skipped, ticks behind the clock: median 0.20 ms, p99 1.50 ms, max 16.57 ms; frames 24365 ok\n";
        let f = figures(
            "x",
            0,
            &text,
            err,
            "INFO [commander] armed\n",
            &Targets::issue(),
        );
        assert!((f.offboard_s - 1.02).abs() < 1e-9, "{}", f.offboard_s);
        assert_eq!(f.tick_late_ms, [0.20, 1.50, 16.57]);
        assert!(
            (f.offboard_heartbeat_s - 1.5).abs() < 1e-9,
            "{}",
            f.offboard_heartbeat_s
        );
        assert!((f.hover_rms_m - 0.05).abs() < 1e-9 && (f.hover_max_m - 0.05).abs() < 1e-9);
        assert!(
            (f.hover_tilt_deg - 0.1f64.to_degrees()).abs() < 1e-6,
            "{}",
            f.hover_tilt_deg
        );
        assert!((f.hover_thrust - 0.491).abs() < 1e-12);
        assert!((f.step_overshoot_m - 0.15).abs() < 1e-9);
        assert!(
            (f.step_settling_s - 1.0).abs() < 0.011,
            "{}",
            f.step_settling_s
        );
        assert!((f.descent_rise_m - 0.1).abs() < 1e-9);
        assert!(
            (f.yaw_settling_s - 2.0).abs() < 0.011,
            "{}",
            f.yaw_settling_s
        );
        assert!(f.missed.is_empty(), "{:?}", f.missed);
        // A failsafe line and a slow OFFBOARD are missed targets.
        let late = text.replace("\"armed\":true", "\"armed\":false");
        let f = figures(
            "x",
            0,
            &late,
            "",
            "WARN [failsafe] Failsafe activated\n",
            &Targets::issue(),
        );
        assert_eq!(
            f.failsafe.as_deref(),
            Some("WARN [failsafe] Failsafe activated")
        );
        assert!(f.offboard_s.is_nan() && f.offboard_heartbeat_s.is_nan());
        assert_eq!(f.missed.len(), 3, "{:?}", f.missed);
    }
}
