//! `apm vehicle`: the project's plant served as a PX4-like MAVLink vehicle,
//! in real time, so that `apm fly` (or any offboard program) can be tried
//! against it without hardware.
//!
//! - Telemetry at `--telemetry-rate` (100 Hz by default): ATTITUDE_QUATERNION,
//!   LOCAL_POSITION_NED and HIGHRES_IMU of the plant's measurements (delayed
//!   noisy motion capture, mean accelerometer, gyro), HEARTBEAT at 1 Hz as a
//!   PX4 quadrotor ([`apm_adapters::mavlink::vehicle`]).
//! - SET_ATTITUDE_TARGET into the plant's inner loop
//!   ([`apm_plant::InnerCommand`]), its thrust through the inverse of
//!   the same thrust curve `apm fly` uses.
//! - With `--servos PATH`, three emulated XH430s answer Protocol 2.0 on a
//!   pseudo-terminal linked at PATH
//!   ([`apm_adapters::dynamixel::spawn_emulated_bus`]): once their torque is
//!   on, the goal angles and current limits written there are the plant's
//!   servo goals and caps, and they report the plant's present angles and
//!   motor torques. Without it the arm holds the workspace centre at the
//!   stiff cap. `--servo-current-limit` sets their Current Limit (38) at
//!   power-up (e.g. 0, to try `apm fly`'s start check).
//! - Before the first setpoint the inner loop holds the vehicle level at
//!   hover thrust. When setpoints stop for longer than `--offboard-loss`
//!   (PX4's COM_OF_LOSS_T, 1 s by default), its offboard-loss failsafe
//!   engages as PX4's does with COM_OBL_RC_ACT 4 (what `apm sitl` sets):
//!   the land mode below ("failsafe: ..." on stderr; `--offboard-loss-action
//!   hold` holds level instead).
//! - The emulated vehicle takes setpoints in any mode (as if a pilot had
//!   switched it to offboard: PX4 does not; it follows them in OFFBOARD
//!   only). It acknowledges MAV_CMD_DO_SET_MODE and
//!   MAV_CMD_COMPONENT_ARM_DISARM at once. As PX4 v1.16 does (measured on
//!   its SITL), it accepts OFFBOARD without setpoints but refuses to arm in
//!   it (MAV_RESULT_TEMPORARILY_REJECTED) unless a setpoint came within
//!   `--offboard-loss`, and it reports the new state in its next 1 Hz
//!   heartbeat only (PX4's onboard link: up to 1 s after the COMMAND_ACK),
//!   EXTENDED_SYS_STATE on each change.
//!   `--deny-arming N` refuses the first N arming requests
//!   (MAV_RESULT_DENIED), as PX4 does while a preflight check fails.
//!
//! - MAV_CMD_NAV_LAND switches it to a land mode, as PX4's AUTO.LAND: it
//!   stops following setpoints, holds the horizontal position where the
//!   command found it and descends at 0.7 m/s (PX4's `MPC_LAND_SPEED`) on
//!   its own true state (an autopilot lands on its own estimator, which the
//!   `--estimate-fault` below leaves alone); 5 cm above the touchdown
//!   height (the landing gear, the crash model's 0.15 m hull) it is on the
//!   ground: it disarms and the plant stops. EXTENDED_SYS_STATE reports
//!   IN_AIR, LANDING and ON_GROUND (1 Hz and on each change), the heartbeat
//!   the AUTO.LAND mode and the disarm.
//! - `--estimate-fault velocity-glitch|position-jump --estimate-fault-at S`:
//!   from S on, the state estimate sent to the companion is broken as a
//!   diverged EKF's: the velocity 80 m/s off in x, or the position 20 km
//!   off, both outside every controller's input envelope
//!   (`apm_core::safety`), so `apm fly`'s controller refuses every step.
//!
//! - `--signing-key FILE` (as `apm fly`'s): every frame sent is signed,
//!   every frame received must be signed with the key and fresh, or it is
//!   dropped and counted (`--allow-unsigned` lets unsigned ones through);
//!   the counters are in the summary at the end.
//!
//! The plant steps at its inner rate (1 kHz) against the wall clock. One
//! JSON line per telemetry tick goes to stdout: plant time `t`, true
//! position `p`, velocity `v`, roll-pitch-yaw `rpy`, the inner loop's
//! `thrust_n`, and whether it is following setpoints (`offboard`).

use crate::cli::fly::{link_summary, load_thrust_curve, FlyError, RefusalLog, SigningArgs};
use crate::hil::servo_port::ServoPort;
use apm_adapters::arm::EmulatedArmState;
use apm_adapters::dynamixel::spawn_emulated_bus;
use apm_adapters::mavlink::codec::{Frame, FrameError};
use apm_adapters::mavlink::link::{Endpoint, Link};
use apm_adapters::mavlink::messages::MavLandedState;
use apm_adapters::mavlink::messages::{MavCmd, MavMessage, MavResult};
use apm_adapters::mavlink::offboard::PX4_MAIN_MODE_OFFBOARD;
use apm_adapters::mavlink::setpoint::decode_attitude_target;
use apm_adapters::mavlink::thrust::ThrustCurve;
use apm_adapters::mavlink::vehicle::{
    command_ack, extended_sys_state, heartbeat, heartbeat_landing, telemetry, TELEMETRY_IDS,
};
use apm_adapters::mavlink::MavHeader;
use apm_core::kinematics::ArmPose;
use apm_core::rotation::quaternion_from_rpy;
use apm_core::rotation::{to_rpy, yaw_of};
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::{InnerCommand, Plant};
use apm_sim::lateness::Lateness;
use apm_sim::run::paper_plant;
use nalgebra::Vector3;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// `apm vehicle` options.
#[derive(clap::Args, Debug, Clone)]
pub struct VehicleArgs {
    /// MAVLink connection: udpin:HOST:PORT, udpout:HOST:PORT or
    /// serial:PATH:BAUD.
    #[arg(long)]
    pub mavlink: String,
    /// Answer as the arm's Dynamixel bus on a pseudo-terminal linked here
    /// (a `:BAUD` suffix is accepted and ignored: a pty has no baud rate).
    #[arg(long, value_parser = ServoPort::parse)]
    pub servos: Option<ServoPort>,
    /// The servo bus configuration the emulated servos answer with, TOML.
    #[arg(long)]
    pub servo_config: Option<PathBuf>,
    /// The emulated servos' Current Limit (38) at power-up, units of
    /// 2.69 mA, 0-1193: one for all three or one per leg (`1193,0,1193`),
    /// as a technician might have left them (default: the factory 1193).
    #[arg(long, value_parser = parse_current_limits, requires = "servos")]
    pub servo_current_limit: Option<[u16; 3]>,
    /// hover (default) or string-pull (its disturbance on the paper's
    /// timeline).
    #[arg(long, default_value = "hover")]
    pub scenario: String,
    /// Stop after this many seconds of plant time (default: never).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Telemetry rate, Hz; must divide the plant's 1 kHz.
    #[arg(long, default_value_t = 100.0)]
    pub telemetry_rate: f64,
    /// Seconds without a setpoint after which the vehicle's offboard-loss
    /// failsafe engages (PX4's COM_OF_LOSS_T).
    #[arg(long, default_value_t = 1.0)]
    pub offboard_loss: f64,
    /// Refuse the first N requests to arm (MAV_RESULT_DENIED), as PX4 does
    /// while a preflight check fails ("Preflight Fail: vertical velocity
    /// unstable", seen on its SITL), to exercise `apm fly`'s retry.
    #[arg(long, default_value_t = 0)]
    pub deny_arming: u32,
    /// What the offboard-loss failsafe does: `land` (PX4 with
    /// COM_OBL_RC_ACT 4, as `apm sitl` sets it: its land mode) or `hold`
    /// (level at hover thrust, where it is).
    #[arg(long, value_enum, default_value_t = LossAction::Land)]
    pub offboard_loss_action: LossAction,
    /// The thrust curve, TOML (as for `apm fly`).
    #[arg(long)]
    pub thrust_curve: Option<PathBuf>,
    /// Seed of the plant's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Break the state estimate sent to the companion (module doc):
    /// velocity-glitch | position-jump.
    #[arg(long, value_parser = EstimateFault::parse)]
    pub estimate_fault: Option<EstimateFault>,
    /// When the estimate fault starts, s of plant time.
    #[arg(long, default_value_t = 5.0)]
    pub estimate_fault_at: f64,
    /// MAVLink 2 signing.
    #[command(flatten)]
    pub signing: SigningArgs,
}

/// The offboard-loss failsafe's action ([`VehicleArgs::offboard_loss_action`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LossAction {
    /// The land mode, as MAV_CMD_NAV_LAND's (PX4: COM_OBL_RC_ACT 4).
    Land,
    /// Level at hover thrust.
    Hold,
}

/// `--servo-current-limit`'s parser: `UNITS` or `UNITS,UNITS,UNITS`, each
/// 0-1193.
pub fn parse_current_limits(s: &str) -> Result<[u16; 3], String> {
    let max = apm_adapters::dynamixel::control_table::XH430_MAX_CURRENT_LIMIT_UNITS;
    let units = s
        .split(',')
        .map(|u| {
            u.trim()
                .parse::<u16>()
                .ok()
                .filter(|&u| u <= max)
                .ok_or_else(|| format!("Current Limit '{u}' is not an integer in 0-{max} units"))
        })
        .collect::<Result<Vec<u16>, String>>()?;
    match units[..] {
        [u] => Ok([u; 3]),
        [a, b, c] => Ok([a, b, c]),
        _ => Err(format!(
            "'{s}' is not one Current Limit or three (one per leg)"
        )),
    }
}

/// A fault of the state estimate the vehicle reports (module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EstimateFault {
    /// The velocity 80 m/s off along x.
    VelocityGlitch,
    /// The position 20 km off along x.
    PositionJump,
}

impl EstimateFault {
    /// `--estimate-fault`'s parser.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "velocity-glitch" => Ok(EstimateFault::VelocityGlitch),
            "position-jump" => Ok(EstimateFault::PositionJump),
            other => Err(format!(
                "unknown estimate fault '{other}' (known: velocity-glitch, position-jump)"
            )),
        }
    }

    /// Breaks `m` as this fault does.
    pub fn apply(self, m: &mut apm_core::interface::Measurements<f64>) {
        match self {
            EstimateFault::VelocityGlitch => m.state.velocity_world.x += 80.0,
            EstimateFault::PositionJump => m.state.position_world.x += 2.0e4,
        }
    }
}

/// `apm vehicle`'s flight-envelope checks at start (the flight-envelope
/// issue, §3): the plant's rotors hold hover with 10 % each side (its
/// total thrust from idle to full speed), and the thrust curve the
/// setpoints are read through maps hover to the plant's own weight
/// (within 10 %) and reaches 1.1 m g at full throttle.
pub fn check_vehicle_envelope(plant: &Plant<f64>, curve: &ThrustCurve) -> Result<(), FlyError> {
    let c = plant.config();
    let hover = c.body.mass() * c.body.gravity();
    let q = &c.rotors;
    let per_rotor = |w: f64| q.thrust_coefficient * w * w;
    let (lo, hi) = (
        4.0 * per_rotor(q.rotor_speed_min),
        4.0 * per_rotor(q.rotor_speed_max),
    );
    if !(lo <= 0.9 * hover && hi >= 1.1 * hover) {
        return Err(FlyError::Args(format!(
            "the vehicle's rotors give {lo:.4}..{hi:.4} N in all: hover m g = {hover:.4} N needs \
             10 % each side"
        )));
    }
    if !((curve.hover_force_n - hover).abs() <= 0.1 * hover) {
        return Err(FlyError::Args(format!(
            "thrust curve: hover_force_n = {} N is not the vehicle's weight m g = {hover:.4} N \
             (within 10 %)",
            curve.hover_force_n
        )));
    }
    if !(curve.max_thrust_n() >= 1.1 * hover) {
        return Err(FlyError::Args(format!(
            "thrust curve: full throttle gives {:.4} N, below 1.1 m g = {:.4} N",
            curve.max_thrust_n(),
            1.1 * hover
        )));
    }
    Ok(())
}

/// PX4's `MPC_LAND_SPEED` default, m/s.
pub const LAND_SPEED_MPS: f64 = 0.7;
/// Height above the touchdown height at which the land mode counts the
/// vehicle on the ground, m.
pub const TOUCHDOWN_MARGIN_M: f64 = 0.05;

/// What the emulated autopilot is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    /// Setpoints, or the level hold when they stop.
    Offboard,
    /// AUTO.LAND: hold `xy`, descend.
    Land { xy: [f64; 2], yaw: f64 },
    /// On the ground, disarmed; the plant stopped.
    Landed,
}

/// The land mode from where the plant is now (its horizontal position and
/// yaw held), said on stderr after `why`.
fn land_here(plant: &Plant<f64>, why: &str) -> Mode {
    let s = plant.state();
    eprintln!(
        "apm vehicle: {:8.3} s: {why}land mode: descending at {LAND_SPEED_MPS} m/s from {:.2} m",
        plant.time_s(),
        s.position_world.z
    );
    Mode::Land {
        xy: [s.position_world.x, s.position_world.y],
        yaw: yaw_of(&s.attitude),
    }
}

/// The land mode's command: hold `xy` (P on position 1 /s, limited to
/// 1 m/s, P on velocity 2 /s), descend at [`LAND_SPEED_MPS`] (P on the
/// vertical velocity 3 /s), through the one thrust saturation of the
/// workspace (tilt at most 0.35 rad).
fn land_command(
    plant: &Plant<f64>,
    xy: [f64; 2],
    yaw: f64,
    arm: &InnerCommand<f64>,
) -> InnerCommand<f64> {
    let body = plant.config().body;
    let (m, g) = (body.mass(), body.gravity());
    let s = plant.state();
    let (p, v) = (s.position_world, s.velocity_world);
    let mut v_sp = Vector3::new(xy[0] - p.x, xy[1] - p.y, 0.0);
    let n = v_sp.norm();
    if n > 1.0 {
        v_sp /= n;
    }
    let mut a = (v_sp - Vector3::new(v.x, v.y, 0.0)) * 2.0;
    a.z = (-LAND_SPEED_MPS - v.z) * 3.0;
    let limits = apm_core::laws::decomposition::ThrustLimits {
        min_thrust_n: 0.1 * m * g,
        max_thrust_n: 2.0 * m * g,
        max_tilt_rad: 0.35,
    };
    let lam = (a + Vector3::new(0.0, 0.0, g)) * m;
    match apm_core::laws::decomposition::decompose(&lam, yaw, &limits) {
        Some(d) => InnerCommand {
            thrust_n: d.thrust_n,
            attitude: quaternion_from_rpy(&d.attitude_rpy),
            ..*arm
        },
        None => hold(plant, arm),
    }
}

/// The scenarios `apm vehicle` serves.
pub const SCENARIOS: &[&str] = &["hover", apm_sim::scenarios::string_pull::NAME];

/// The plant of `scenario`, placed and disturbed as the in-process
/// scenario places and disturbs it.
pub fn vehicle_plant(scenario: &str, seed: u64) -> Result<Plant<f64>, FlyError> {
    use apm_sim::scenarios::string_pull as sp;
    let mut plant = Plant::new(paper_plant(seed)).map_err(|e| FlyError::Args(e.to_string()))?;
    plant
        .reset_hover(Vector3::from(sp::HOVER), 0.0, &ArmPose::workspace_centre())
        .map_err(|e| FlyError::Args(e.to_string()))?;
    match scenario {
        "hover" => {}
        sp::NAME => plant.set_disturbance(Disturbance::string(
            Vector3::new(0.0, sp::FORCE_Y_N, 0.0),
            Profile::ramp_hold_release(
                sp::PULL_START_S,
                sp::RAMP_S,
                sp::RELEASE_S - sp::PULL_START_S - sp::RAMP_S,
                0.0,
            ),
        )),
        other => {
            return Err(FlyError::Args(format!(
                "--scenario {other}: not one of {}",
                SCENARIOS.join(", ")
            )))
        }
    }
    Ok(plant)
}

/// Level at the present yaw, at hover thrust, the arm held at its goals.
fn hold(plant: &Plant<f64>, arm: &InnerCommand<f64>) -> InnerCommand<f64> {
    let body = plant.config().body;
    let yaw = yaw_of(&plant.state().attitude);
    InnerCommand {
        thrust_n: body.mass() * body.gravity(),
        attitude: quaternion_from_rpy(&[0.0, 0.0, yaw]),
        ..*arm
    }
}

/// `apm vehicle`.
pub fn vehicle(args: &VehicleArgs, mut out: impl Write) -> Result<(), FlyError> {
    let signing = args.signing.load()?;
    let inner_hz = 1000.0;
    let ratio = inner_hz / args.telemetry_rate;
    if !(args.telemetry_rate.is_finite()
        && args.telemetry_rate > 0.0
        && (ratio - ratio.round()).abs() < 1e-9)
    {
        return Err(FlyError::Args(format!(
            "--telemetry-rate {} does not divide the plant's {inner_hz} Hz",
            args.telemetry_rate
        )));
    }
    if !(args.offboard_loss.is_finite() && args.offboard_loss > 0.0) {
        return Err(FlyError::Args(format!(
            "--offboard-loss {} is not positive",
            args.offboard_loss
        )));
    }
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(FlyError::Args(format!("--duration {d} is not positive")));
        }
    }
    if !(args.estimate_fault_at.is_finite() && args.estimate_fault_at >= 0.0) {
        return Err(FlyError::Args(format!(
            "--estimate-fault-at {} must be finite and >= 0",
            args.estimate_fault_at
        )));
    }
    let curve = load_thrust_curve(args.thrust_curve.as_deref())?;
    let mut plant = vehicle_plant(&args.scenario, args.seed)?;
    check_vehicle_envelope(&plant, &curve)?;
    let endpoint: Endpoint = args
        .mavlink
        .parse()
        .map_err(|e| FlyError::Args(format!("--mavlink: {e}")))?;
    let mut link = Link::open(&endpoint)
        .map_err(|e| FlyError::Args(format!("--mavlink {}: {e}", args.mavlink)))?;
    if let Some(s) = &signing {
        link.set_signing(s);
    }

    let per_tick = ratio.round() as u64;
    let dt = plant.dt();
    // Plant steps between two of each of `telemetry`'s messages (0: off),
    // `--telemetry-rate` until MAV_CMD_SET_MESSAGE_INTERVAL says otherwise.
    let mut stream_steps = [per_tick; 3];
    let centre = plant
        .config()
        .geometry
        .inverse(&ArmPose::workspace_centre())
        .map_err(|e| FlyError::Args(format!("arm: {e:?}")))?;
    let mut arm = InnerCommand {
        thrust_n: 0.0,
        attitude: nalgebra::UnitQuaternion::identity(),
        servo_angles_rad: centre.servo_angles_rad,
        torque_caps_nm: [apm_core::laws::manipulator::STIFF_TORQUE_CAP_NM; 3],
    };
    // With --servos the arm's goals come from the emulated bus.
    let mut power_up = EmulatedArmState::at(centre.servo_angles_rad);
    if let Some(limits) = args.servo_current_limit {
        power_up.current_limit_units = limits;
    }
    let bus_state = Arc::new(Mutex::new(power_up));
    let _bus = match &args.servos {
        Some(s) => {
            let config =
                ServoPort::load_config(args.servo_config.as_deref()).map_err(FlyError::Args)?;
            Some(
                spawn_emulated_bus(Path::new(&s.path), &config, Arc::clone(&bus_state))
                    .map_err(|e| FlyError::Args(format!("--servos {}: {e}", s.path)))?,
            )
        }
        None => None,
    };
    let mut command = hold(&plant, &arm);
    let end_step = args.duration.map(|d| (d / dt).round() as u64);
    let header = |seq: u8| MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    };
    let mut seq = 0u8;
    let mut send = |link: &mut Link, m: &MavMessage| -> std::io::Result<()> {
        let h = header(seq);
        seq = seq.wrapping_add(1);
        link.send_message(h, m).map(|_| ())
    };
    let (mut armed, mut offboard) = (true, false);
    let mut mode = Mode::Offboard;
    let touchdown_z = plant.config().crash.ground_z_m.unwrap_or(0.0)
        + plant.config().crash.hull_radius_m
        + TOUCHDOWN_MARGIN_M;
    let heartbeat_now = |armed: bool, offboard: bool, mode: Mode| match mode {
        Mode::Offboard => heartbeat(armed, offboard),
        Mode::Land { .. } | Mode::Landed => heartbeat_landing(armed),
    };
    let landed_state = |mode: Mode| match mode {
        Mode::Offboard => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        Mode::Land { .. } => MavLandedState::MAV_LANDED_STATE_LANDING,
        Mode::Landed => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
    };
    let mut last_setpoint: Option<Instant> = None;
    let mut following = false;
    let mut heard = false;
    let mut refused = 0u64;
    let mut arming_denied = 0u32;
    let mut lateness = Lateness::default();
    let mut frames: Vec<Frame> = Vec::new();
    let mut errors: Vec<FrameError> = Vec::new();
    let mut refusals = RefusalLog::default();
    let start = Instant::now();
    let mut step = 0u64;
    loop {
        let due = start + Duration::from_secs_f64(step as f64 * dt);
        frames.clear();
        errors.clear();
        link.recv_until(due, &mut frames, &mut errors)?;
        let now = Instant::now();
        for e in &errors {
            match refusals.admit(now) {
                None => {}
                Some(0) => eprintln!("apm vehicle: frame refused: {e}"),
                Some(n) => eprintln!(
                    "apm vehicle: frame refused: {e} ({n} more refused since the last such line)"
                ),
            }
        }
        for f in &frames {
            if !heard {
                heard = true;
                send(&mut link, &heartbeat_now(armed, offboard, mode))?;
            }
            match &f.message {
                // The land mode follows no setpoint (PX4's AUTO.LAND).
                MavMessage::SET_ATTITUDE_TARGET(_) if mode != Mode::Offboard => {}
                MavMessage::SET_ATTITUDE_TARGET(m) => match decode_attitude_target(m, &curve) {
                    Ok(t) => {
                        command.thrust_n = t.thrust_n;
                        command.attitude = t.attitude_enu_flu;
                        last_setpoint = Some(now);
                        if !following {
                            following = true;
                            eprintln!("apm vehicle: {:8.3} s: following setpoints", plant.time_s());
                        }
                    }
                    Err(e) => {
                        refused += 1;
                        eprintln!("apm vehicle: setpoint refused: {e}");
                    }
                },
                MavMessage::COMMAND_LONG(c) => {
                    let before = (armed, offboard, mode);
                    let result = match c.command {
                        MavCmd::MAV_CMD_NAV_LAND if mode == Mode::Offboard && armed => {
                            mode = land_here(&plant, "");
                            offboard = false;
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        // Landing or landed already: accepted again, nothing changes.
                        MavCmd::MAV_CMD_NAV_LAND if mode != Mode::Offboard => {
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        MavCmd::MAV_CMD_NAV_LAND => MavResult::MAV_RESULT_DENIED,
                        MavCmd::MAV_CMD_DO_SET_MODE => {
                            offboard = c.param2 as u8 == PX4_MAIN_MODE_OFFBOARD;
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        // PX4 v1.16 (measured on its SITL): OFFBOARD is
                        // accepted without setpoints, but arming in it is
                        // refused, TEMPORARILY_REJECTED ("Arming denied:
                        // Resolve system health failures first"), unless a
                        // setpoint came within COM_OF_LOSS_T.
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                            if c.param1 == 1.0
                                && !armed
                                && offboard
                                && last_setpoint.is_none_or(|t| {
                                    (now - t).as_secs_f64() > args.offboard_loss
                                }) =>
                        {
                            eprintln!("apm vehicle: arming denied: no setpoint stream in OFFBOARD");
                            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                        }
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                            if c.param1 == 1.0 && arming_denied < args.deny_arming =>
                        {
                            arming_denied += 1;
                            eprintln!(
                                "apm vehicle: arming denied: preflight check (--deny-arming, {arming_denied} of {})",
                                args.deny_arming
                            );
                            MavResult::MAV_RESULT_DENIED
                        }
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                            armed = c.param1 == 1.0;
                            MavResult::MAV_RESULT_ACCEPTED
                        }
                        // PX4: each stream of the link at the interval
                        // asked (µs; -1 off, 0 its default), here in
                        // plant steps.
                        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                            match TELEMETRY_IDS.iter().position(|id| c.param1 == *id as f32) {
                                Some(i) => {
                                    let steps = match c.param2 {
                                        -1.0 => Some(0),
                                        0.0 => Some(per_tick),
                                        x if x.is_finite() && x > 0.0 => {
                                            Some(((f64::from(x) * 1e-6 / dt).round() as u64).max(1))
                                        }
                                        _ => None,
                                    };
                                    match steps {
                                        Some(n) => {
                                            stream_steps[i] = n;
                                            MavResult::MAV_RESULT_ACCEPTED
                                        }
                                        None => MavResult::MAV_RESULT_DENIED,
                                    }
                                }
                                None => MavResult::MAV_RESULT_DENIED,
                            }
                        }
                        _ => MavResult::MAV_RESULT_UNSUPPORTED,
                    };
                    eprintln!("apm vehicle: command {:?}: {result:?}", c.command);
                    send(&mut link, &command_ack(c.command, result))?;
                    // PX4 answers at once, but its heartbeat keeps its
                    // 1 Hz on the onboard link: the new mode is seen up to
                    // 1 s later. Its EXTENDED_SYS_STATE streams at 5 Hz,
                    // sent here on each change.
                    if (armed, offboard, mode) != before {
                        send(&mut link, &extended_sys_state(landed_state(mode)))?;
                    }
                }
                _ => {}
            }
        }
        // Catch the plant up with the wall clock.
        while start + Duration::from_secs_f64(step as f64 * dt) <= now {
            lateness.record(now - (start + Duration::from_secs_f64(step as f64 * dt)));
            if end_step.is_some_and(|e| step >= e) {
                out.flush()?;
                let l = link.counters();
                eprintln!(
                    "apm vehicle: done at {:.3} s: {refused} setpoints refused; plant steps behind \
                     the clock: {}; frames {} ok, {} CRC errors, {} unknown, {} malformed; {}",
                    plant.time_s(),
                    lateness.summary(),
                    l.frames,
                    l.crc_errors,
                    l.unknown_messages,
                    l.malformed,
                    link_summary(&l),
                );
                return Ok(());
            }
            let lost = last_setpoint.is_none_or(|t| (now - t).as_secs_f64() > args.offboard_loss);
            if let Mode::Land { xy, yaw } = mode {
                if plant.state().position_world.z <= touchdown_z {
                    mode = Mode::Landed;
                    armed = false;
                    eprintln!(
                        "apm vehicle: {:8.3} s: on the ground; disarmed",
                        plant.time_s()
                    );
                    send(&mut link, &extended_sys_state(landed_state(mode)))?;
                } else {
                    command = land_command(&plant, xy, yaw, &arm);
                }
            } else if lost && mode == Mode::Offboard {
                if following {
                    following = false;
                    if args.offboard_loss_action == LossAction::Land && armed {
                        // PX4: "Failsafe activated", then AUTO.LAND.
                        let why = format!("failsafe: no setpoint for {} s: ", args.offboard_loss);
                        mode = land_here(&plant, &why);
                        offboard = false;
                        send(&mut link, &extended_sys_state(landed_state(mode)))?;
                    } else {
                        eprintln!(
                            "apm vehicle: {:8.3} s: no setpoint for {} s: holding level at hover thrust",
                            plant.time_s(),
                            args.offboard_loss
                        );
                    }
                }
                if mode == Mode::Offboard {
                    command = hold(&plant, &arm);
                }
            }
            command.servo_angles_rad = arm.servo_angles_rad;
            command.torque_caps_nm = arm.torque_caps_nm;
            // On the ground the plant stops (the motors are off); time and
            // telemetry go on.
            if mode != Mode::Landed {
                plant.step(&command);
            }
            step += 1;
            let tick = step.is_multiple_of(per_tick);
            if tick && args.servos.is_some() {
                let mut st = bus_state.lock().unwrap_or_else(|p| p.into_inner());
                if st.torque_enabled.iter().all(|on| *on) {
                    arm.servo_angles_rad = st.goal_angles_rad;
                    arm.torque_caps_nm = st.torque_caps_nm;
                }
                st.present_torques_nm = plant.servo_motor_torques_nm();
                st.present_angles_rad = plant.servo_angles_rad();
            }
            let due = stream_steps.map(|n| n > 0 && step.is_multiple_of(n));
            if due.contains(&true) {
                let mut m = plant.measurements();
                if let Some(fault) = args.estimate_fault {
                    if plant.time_s() >= args.estimate_fault_at {
                        fault.apply(&mut m);
                    }
                }
                let time_us = (step as f64 * dt * 1e6).round() as u64;
                for (msg, due) in telemetry(time_us, &m).iter().zip(due) {
                    if due {
                        send(&mut link, msg)?;
                    }
                }
            }
            if tick {
                if step.is_multiple_of(1000) {
                    send(&mut link, &heartbeat_now(armed, offboard, mode))?;
                    send(&mut link, &extended_sys_state(landed_state(mode)))?;
                }
                let s = plant.state();
                let (p, v) = (s.position_world, s.velocity_world);
                let rpy = to_rpy(&s.attitude.to_rotation_matrix().into_inner());
                writeln!(
                    out,
                    "{}",
                    serde_json::json!({
                        "t": plant.time_s(),
                        "p": [p.x, p.y, p.z],
                        "v": [v.x, v.y, v.z],
                        "rpy": rpy,
                        "thrust_n": command.thrust_n,
                        "servo_goals_rad": arm.servo_angles_rad,
                        "torque_caps_nm": arm.torque_caps_nm,
                        "offboard": following && mode == Mode::Offboard,
                        "mode": match mode {
                            Mode::Offboard => "offboard",
                            Mode::Land { .. } => "land",
                            Mode::Landed => "landed",
                        },
                        "armed": armed,
                    })
                )?;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn current_limits_are_one_for_all_or_one_per_leg() {
        assert_eq!(parse_current_limits("0"), Ok([0; 3]));
        assert_eq!(parse_current_limits("1193, 0,35"), Ok([1193, 0, 35]));
        assert!(parse_current_limits("1194").unwrap_err().contains("0-1193"));
        assert!(parse_current_limits("-1").is_err());
        assert!(parse_current_limits("1,2")
            .unwrap_err()
            .contains("one Current Limit or three"));
    }
}
