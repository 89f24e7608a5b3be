//! `ArmBus` (through `dynamixel2`) against the emulated XH430s over a real
//! pseudo-terminal: the start sequence, one step's sync writes and reads,
//! the clamps, and servos that stop answering or answer with an error.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use apm_adapters::arm::{ArmReport, ArmSink, EmulatedArmState};
use apm_adapters::dynamixel::calibration::COUNTS_PER_RAD;
use apm_adapters::dynamixel::packet::{self, instruction, status_error};
use apm_adapters::dynamixel::{
    control_table as ct, spawn_emulated_bus, ArmBus, Direction, EmulatedBus, LimitPolicy,
    ServoBusConfig, ServoError, ServoFault, Stage,
};

/// One torque quantum of Present Current: 2.69 mA / 0.66733 A/(N·m).
const TORQUE_PER_UNIT_NM: f64 = 2.69e-3 / 0.66733;

struct Rig {
    arm: ArmBus,
    state: Arc<Mutex<EmulatedArmState>>,
    bus: EmulatedBus,
    config: ServoBusConfig,
}

impl Rig {
    /// One `ArmBus::write`, then (sync writes have no reply) until the
    /// emulator has executed what it was sent.
    fn step(&mut self, angles_rad: [f64; 3], caps_nm: [f64; 3]) -> ArmReport {
        let report = self.arm.write(angles_rad, caps_nm);
        assert!(self.bus.settle(Duration::from_secs(2)));
        report
    }
}

fn link(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("apm-dxl-{name}-{}", std::process::id()))
}

fn config() -> ServoBusConfig {
    // A calibration that is not the identity: offsets off centre, servo 2
    // mounted mirrored.
    let mut c = ServoBusConfig::default();
    c.servos[0].zero_offset_counts = 1900;
    c.servos[1].zero_offset_counts = 2200;
    c.servos[1].direction = Direction::Negative;
    c.servos[2].zero_offset_counts = 2048;
    c
}

fn rig(name: &str, config: ServoBusConfig, initial: EmulatedArmState) -> Rig {
    let state = Arc::new(Mutex::new(initial));
    let path = link(name);
    let bus = spawn_emulated_bus(&path, &config, Arc::clone(&state)).expect("emulated bus");
    let arm = ArmBus::open(path.to_str().unwrap(), config.baud_rate, config).expect("open the pty");
    Rig {
        arm,
        state,
        bus,
        config,
    }
}

fn started(name: &str) -> Rig {
    let mut r = rig(name, config(), EmulatedArmState::at([0.0; 3]));
    r.arm.start().expect("start");
    r
}

#[test]
fn start_turns_torque_off_sets_mode_5_then_turns_torque_on() {
    // Servos powered with torque on: the mode write would be refused
    // (EEPROM, access error) unless torque goes off first.
    let mut initial = EmulatedArmState::at([0.1, -0.2, 0.3]);
    initial.torque_enabled = [true; 3];
    let mut r = rig("start", config(), initial);
    r.arm.start().expect("start");
    assert!(r.arm.is_started());
    assert_eq!(r.arm.models(), [ct::XH430_W350_MODEL; 3]);

    let s = *r.state.lock().unwrap();
    assert_eq!(s.torque_enabled, [true; 3]);
    assert_eq!(s.operating_mode, [ct::MODE_CURRENT_BASED_POSITION; 3]);
    // Goal = present position, so torque-on does not move the arm.
    for i in 0..3 {
        assert!(
            (s.goal_angles_rad[i] - initial.present_angles_rad[i]).abs() <= 0.5 / COUNTS_PER_RAD
        );
    }
    // The start cap, 0.06 N·m -> 35 units -> 0.0588 N·m back.
    for cap in s.torque_caps_nm {
        assert!((cap - 0.058_787).abs() < 1e-6, "{cap}");
    }

    let writes = r.bus.writes();
    for id in 1..=3u8 {
        let order: Vec<(u16, Vec<u8>)> = writes
            .iter()
            .filter(|w| {
                w.id == id && (w.address == ct::TORQUE_ENABLE || w.address == ct::OPERATING_MODE)
            })
            .map(|w| (w.address, w.data.clone()))
            .collect();
        assert_eq!(
            order,
            vec![
                (ct::TORQUE_ENABLE, vec![0]),
                (ct::OPERATING_MODE, vec![5]),
                (ct::TORQUE_ENABLE, vec![1])
            ],
            "servo {id}"
        );
        let current = writes
            .iter()
            .find(|w| w.id == id && w.address == ct::GOAL_CURRENT)
            .expect("goal current at start");
        assert_eq!(current.data, 35u16.to_le_bytes());
    }
}

#[test]
fn one_step_sends_calibrated_goals_and_reads_torques_back() {
    let mut r = started("step");
    let present = [0.05, -0.12, 0.2];
    r.state.lock().unwrap().present_torques_nm = present;
    let before = r.bus.writes().len();

    let angles = [0.2, -0.1, 0.3];
    let report = r.step(angles, [0.06, 0.28, 0.06]);
    assert!(!report.held, "{report:?}");
    assert_eq!(report.clamped, [false; 3]);
    assert_eq!(report.message, None);
    let torques = report.torques_nm.expect("torques");
    for i in 0..3 {
        assert!(
            (torques[i] - present[i]).abs() <= TORQUE_PER_UNIT_NM / 2.0,
            "{torques:?}"
        );
        assert_eq!(torques[i].signum(), present[i].signum());
    }

    // Exactly two sync writes reached the servos, with the calibrated counts:
    // 1900 + 0.2·651.9 = 2030.4, 2200 - (-0.1)·651.9 = 2265.2, 2048 + 195.6.
    let writes: Vec<_> = r.bus.writes()[before..].to_vec();
    assert_eq!(writes.len(), 6);
    assert!(writes.iter().all(|w| w.sync));
    let position = |id: u8| {
        let w = writes
            .iter()
            .find(|w| w.id == id && w.address == ct::GOAL_POSITION)
            .unwrap();
        i32::from_le_bytes(w.data[..].try_into().unwrap())
    };
    assert_eq!([position(1), position(2), position(3)], [2030, 2265, 2244]);
    let current = |id: u8| {
        let w = writes
            .iter()
            .find(|w| w.id == id && w.address == ct::GOAL_CURRENT)
            .unwrap();
        u16::from_le_bytes(w.data[..].try_into().unwrap())
    };
    assert_eq!([current(1), current(2), current(3)], [35, 89, 35]);

    // The emulator maps them back through the same calibration.
    let s = *r.state.lock().unwrap();
    for i in 0..3 {
        assert!(
            (s.goal_angles_rad[i] - angles[i]).abs() <= 0.5 / COUNTS_PER_RAD,
            "{s:?}"
        );
    }
    assert!((s.torque_caps_nm[1] - 0.276_460).abs() < 1e-6);
    assert!(s.torque_caps_nm[0] < 0.06 && 0.06 - s.torque_caps_nm[0] < TORQUE_PER_UNIT_NM);
}

#[test]
fn the_current_is_clamped_to_the_servos_own_limit_and_reported() {
    let mut r = rig("limit", config(), EmulatedArmState::at([0.0; 3]));
    // Servo 2's Current Limit lowered to 50 units on the servo itself.
    assert_eq!(
        r.bus
            .write_register(2, ct::CURRENT_LIMIT, &50u16.to_le_bytes()),
        Some(0)
    );
    r.arm.start().unwrap();
    assert_eq!(r.arm.current_limit_units(), [1193, 50, 1193]);
    let report = r.step([0.0; 3], [0.28; 3]);
    assert!(!report.held);
    assert_eq!(report.clamped, [false, true, false]);
    let message = report.message.unwrap();
    assert!(
        message.contains("ID 2") && message.contains("limit 50"),
        "{message}"
    );
    let s = *r.state.lock().unwrap();
    let at_50 = (50.0 * 2.69e-3 - 0.05492) / 0.66733;
    assert!((s.torque_caps_nm[1] - at_50).abs() < 1e-9, "{s:?}");
    assert!((s.torque_caps_nm[0] - 0.276_460).abs() < 1e-6);
}

/// IDs 11, 12, 13, so a message's servo number and ID differ.
fn config_11_12_13() -> ServoBusConfig {
    let mut c = config();
    for (i, s) in c.servos.iter_mut().enumerate() {
        s.id = 11 + i as u8;
    }
    c
}

/// Servos powered with torque on and these Current Limits (38).
fn powered_with_limits(limits: [u16; 3]) -> EmulatedArmState {
    let mut s = EmulatedArmState::at([0.0; 3]);
    s.torque_enabled = [true; 3];
    s.current_limit_units = limits;
    s
}

/// The start refused for a Current Limit: its fields, the servos' torque
/// off, no goal written and the bus not started.
fn assert_refused_for_the_current_limit(r: &Rig, err: &ServoError) {
    assert!(
        matches!(err, ServoError::CurrentLimitTooLow { .. }),
        "{err:?}"
    );
    assert!(!r.arm.is_started());
    assert!(r.bus.settle(Duration::from_secs(2)));
    let s = *r.state.lock().unwrap();
    assert_eq!(s.torque_enabled, [false; 3], "torque left off");
    let goals: Vec<_> = r
        .bus
        .writes()
        .into_iter()
        .filter(|w| w.address == ct::GOAL_CURRENT || w.address == ct::GOAL_POSITION)
        .collect();
    assert!(goals.is_empty(), "no goal written: {goals:?}");
    // The clamps stay as they were (the configured ones, before a start).
    assert_eq!(r.arm.current_limit_units(), [1193; 3]);
}

#[test]
fn a_current_limit_of_0_is_a_start_error_naming_the_servo_never_a_clamp_to_0() {
    let mut r = rig(
        "limit-0",
        config_11_12_13(),
        powered_with_limits([1193, 0, 1193]),
    );
    let err = r.arm.start().unwrap_err();
    match err {
        ServoError::CurrentLimitTooLow {
            servo: 1,
            id: 12,
            limit_units: 0,
            limit_ma,
            need_units: 35,
            need_ma,
            cap_nm,
        } => {
            assert_eq!(limit_ma, 0.0);
            assert!((need_ma - 94.15).abs() < 1e-9, "{need_ma}"); // 35 · 2.69 mA
            assert_eq!(cap_nm, 0.06);
        }
        ref other => panic!("{other:?}"),
    }
    assert_eq!(
        err.to_string(),
        "servo 2 (ID 12): Current Limit 0 mA (0 units) is below the 94 mA (35 units) \
         the 0.06 N·m start cap needs; raise Current Limit (address 38) or lower the cap"
    );
    assert_refused_for_the_current_limit(&r, &err);
    let report = r.arm.write([0.0; 3], [0.06; 3]);
    assert!(report.held && report.message.unwrap().contains("not started"));
}

#[test]
fn a_current_limit_just_below_the_start_caps_need_is_a_start_error() {
    // 34 units (91.46 mA) against the 35 units (94.15 mA) of 0.06 N·m, on
    // the last servo.
    let mut r = rig(
        "limit-34",
        config_11_12_13(),
        powered_with_limits([1193, 1193, 34]),
    );
    let err = r.arm.start().unwrap_err();
    assert!(
        matches!(
            err,
            ServoError::CurrentLimitTooLow {
                servo: 2,
                id: 13,
                limit_units: 34,
                need_units: 35,
                ..
            }
        ),
        "{err:?}"
    );
    assert_eq!(
        err.to_string(),
        "servo 3 (ID 13): Current Limit 91 mA (34 units) is below the 94 mA (35 units) \
         the 0.06 N·m start cap needs; raise Current Limit (address 38) or lower the cap"
    );
    assert_refused_for_the_current_limit(&r, &err);

    // Raised to exactly the need (torque is off, so EEPROM is writable):
    // the start goes through with today's Goal Current.
    assert_eq!(
        r.bus
            .write_register(13, ct::CURRENT_LIMIT, &35u16.to_le_bytes()),
        Some(0)
    );
    r.arm.start().expect("start at the limit");
    assert_eq!(r.arm.current_limit_units(), [1193, 1193, 35]);
    assert!(r.state.lock().unwrap().torque_enabled.iter().all(|&t| t));
}

#[test]
fn a_current_limit_at_or_above_the_need_starts_with_todays_goal_currents() {
    let mut r = rig(
        "limit-ok",
        config_11_12_13(),
        powered_with_limits([35, 36, 1193]),
    );
    r.arm.start().expect("start");
    assert!(r.arm.is_started());
    assert_eq!(r.arm.current_limit_units(), [35, 36, 1193]);
    let currents: Vec<(u8, Vec<u8>)> = r
        .bus
        .writes()
        .into_iter()
        .filter(|w| w.address == ct::GOAL_CURRENT)
        .map(|w| (w.id, w.data))
        .collect();
    let units = 35u16.to_le_bytes().to_vec();
    assert_eq!(
        currents,
        vec![(11, units.clone()), (12, units.clone()), (13, units)]
    );
    let s = *r.state.lock().unwrap();
    assert_eq!(s.torque_enabled, [true; 3]);
    for cap in s.torque_caps_nm {
        assert!((cap - 0.058_787).abs() < 1e-6, "{cap}");
    }
}

#[test]
fn the_need_follows_the_configured_start_cap() {
    // 0.28 N·m needs 89 units (239.41 mA); 60 units (161.4 mA) do not do.
    let mut c = config_11_12_13();
    c.start_torque_cap_nm = 0.28;
    let mut r = rig("limit-cap", c, powered_with_limits([1193, 60, 1193]));
    let err = r.arm.start().unwrap_err();
    assert_eq!(
        err.to_string(),
        "servo 2 (ID 12): Current Limit 161 mA (60 units) is below the 239 mA (89 units) \
         the 0.28 N·m start cap needs; raise Current Limit (address 38) or lower the cap"
    );
    assert_refused_for_the_current_limit(&r, &err);
}

#[test]
fn the_emulator_refuses_a_current_limit_above_the_xh430s() {
    let path = link("limit-1194");
    let state = Arc::new(Mutex::new(powered_with_limits([1193, 1194, 1193])));
    let err = spawn_emulated_bus(&path, &config(), state).unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
    assert!(
        err.to_string().contains("servo 2 Current Limit 1194 units"),
        "{err}"
    );
    assert!(std::fs::symlink_metadata(&path).is_err());
}

#[test]
fn an_angle_outside_the_range_holds_the_arm_or_is_clamped_as_configured() {
    let mut r = started("range");
    assert!(!r.step([0.1; 3], [0.06; 3]).held);
    let goals = r.state.lock().unwrap().goal_angles_rad;
    let report = r.step([0.1, 1.8, 0.1], [0.06; 3]);
    assert!(report.held);
    assert!(report.torques_nm.is_some());
    assert!(report.message.unwrap().contains("1.8 rad"));
    assert_eq!(r.state.lock().unwrap().goal_angles_rad, goals);

    let mut c = config();
    c.on_limit = LimitPolicy::Clamp;
    let mut r = rig("range-clamp", c, EmulatedArmState::at([0.0; 3]));
    r.arm.start().unwrap();
    let report = r.step([0.1, 1.8, 0.1], [0.06; 3]);
    assert!(!report.held);
    assert_eq!(report.clamped, [false, true, false]);
    assert!(report.message.unwrap().contains("clamped to [-1.57"));
    let s = *r.state.lock().unwrap();
    assert!((s.goal_angles_rad[1] - std::f64::consts::FRAC_PI_2).abs() <= 0.5 / COUNTS_PER_RAD);
}

#[test]
fn a_silent_servo_holds_the_arm_until_it_answers_again() {
    let mut r = started("silent");
    assert!(!r.step([0.1; 3], [0.06; 3]).held);
    let goals = r.state.lock().unwrap().goal_angles_rad;

    assert!(r.bus.set_fault(2, Some(ServoFault::Silent)));
    let report = r.step([0.3; 3], [0.28; 3]);
    assert!(report.held);
    assert_eq!(report.torques_nm, None);
    let message = report.message.unwrap();
    assert!(
        message.contains("servo 2 (ID 2) did not answer"),
        "{message}"
    );
    assert!(!message.contains("ID 3"), "{message}");
    assert_eq!(r.state.lock().unwrap().goal_angles_rad, goals);

    // The last servo silent: the reply timeout, and still no shift.
    r.bus.set_fault(2, None);
    r.bus.set_fault(3, Some(ServoFault::Silent));
    let report = r.step([0.3; 3], [0.28; 3]);
    assert!(report.held);
    assert!(report
        .message
        .unwrap()
        .contains("servo 3 (ID 3) did not answer"));

    r.bus.set_fault(3, None);
    let report = r.step([0.3; 3], [0.28; 3]);
    assert!(!report.held, "{report:?}");
    let s = *r.state.lock().unwrap();
    assert!((s.goal_angles_rad[2] - 0.3).abs() <= 0.5 / COUNTS_PER_RAD);
}

#[test]
fn a_servo_back_with_its_torque_off_keeps_the_arm_held_until_restarted() {
    let mut r = started("reboot");
    assert!(!r.step([0.1; 3], [0.06; 3]).held);
    r.bus.set_fault(2, Some(ServoFault::Silent));
    assert!(r.step([0.2; 3], [0.06; 3]).held);
    // It comes back rebooted: torque off.
    r.bus.set_fault(2, None);
    assert_eq!(r.bus.write_register(2, ct::TORQUE_ENABLE, &[0]), Some(0));
    let goals = r.state.lock().unwrap().goal_angles_rad;
    let report = r.step([0.2; 3], [0.06; 3]);
    assert!(report.held);
    assert!(report.torques_nm.is_some());
    let message = report.message.unwrap();
    assert!(
        message.contains("torque is off on servo 2 (ID 2)"),
        "{message}"
    );
    assert_eq!(r.state.lock().unwrap().goal_angles_rad, goals);
    assert!(
        r.step([0.2; 3], [0.06; 3]).held,
        "still held before a restart"
    );

    r.arm.start().unwrap();
    assert!(!r.step([0.2; 3], [0.06; 3]).held);
    let s = *r.state.lock().unwrap();
    assert_eq!(s.torque_enabled, [true; 3]);
    assert!((s.goal_angles_rad[1] - 0.2).abs() <= 0.5 / COUNTS_PER_RAD);
}

#[test]
fn an_error_number_or_a_hardware_alert_holds_the_arm() {
    let mut r = started("error");
    assert!(!r.step([0.1; 3], [0.06; 3]).held);
    let goals = r.state.lock().unwrap().goal_angles_rad;

    r.bus
        .set_fault(3, Some(ServoFault::Error(status_error::RESULT_FAIL)));
    let report = r.step([0.2; 3], [0.06; 3]);
    assert!(report.held);
    let message = report.message.unwrap();
    assert!(
        message.contains("servo 3 (ID 3) answered with error 0x01 (result fail)"),
        "{message}"
    );
    assert_eq!(r.state.lock().unwrap().goal_angles_rad, goals);

    r.bus.set_fault(3, None);
    r.bus.set_fault(1, Some(ServoFault::HardwareAlert));
    let report = r.step([0.2; 3], [0.06; 3]);
    assert!(report.held);
    let message = report.message.unwrap();
    assert!(
        message.contains("servo 1 (ID 1) raised the hardware-error alert"),
        "{message}"
    );
    assert!(!r.state.lock().unwrap().torque_enabled[0]);
    assert_eq!(r.state.lock().unwrap().goal_angles_rad, goals);
}

#[test]
fn start_reports_the_servo_that_fails_and_steps_before_start_are_held() {
    let mut r = rig("start-fail", config(), EmulatedArmState::at([0.0; 3]));
    let report = r.arm.write([0.0; 3], [0.06; 3]);
    assert!(report.held && report.message.unwrap().contains("not started"));

    r.bus.set_fault(2, Some(ServoFault::Silent));
    match r.arm.start() {
        Err(ServoError::NoAnswer {
            id: 2,
            stage: Stage::Ping,
        }) => {}
        other => panic!("{other:?}"),
    }
    r.bus
        .set_fault(2, Some(ServoFault::Error(status_error::ACCESS)));
    match r.arm.start() {
        Err(ServoError::Status {
            id: 2,
            stage: Stage::Ping,
            error: 0x07,
        }) => {}
        other => panic!("{other:?}"),
    }
    assert!(!r.arm.is_started());
    r.bus.set_fault(2, None);
    r.arm.start().unwrap();
    assert_eq!(r.config.ids(), [1, 2, 3]);
}

#[test]
fn the_recommended_1_mbaud_works_on_the_pty_too() {
    let mut c = config();
    c.baud_rate = 1_000_000;
    let mut r = rig("1mbaud", c, EmulatedArmState::at([0.0; 3]));
    r.arm.start().unwrap();
    assert_eq!(r.arm.config().baud_rate, 1_000_000);
    assert!(!r.step([0.25; 3], [0.28; 3]).held);
    let s = *r.state.lock().unwrap();
    assert!((s.goal_angles_rad[1] - 0.25).abs() <= 0.5 / COUNTS_PER_RAD);
}

#[test]
fn the_bus_and_its_emulator_can_move_to_another_thread() {
    fn send<T: Send>() {}
    send::<ArmBus>();
    send::<EmulatedBus>();
}

#[test]
fn the_emulator_replaces_a_stale_link_but_not_a_file() {
    let path = link("stale");
    let state = Arc::new(Mutex::new(EmulatedArmState::at([0.0; 3])));
    let c = ServoBusConfig::default();
    std::fs::write(&path, b"not a link").unwrap();
    let err = spawn_emulated_bus(&path, &c, Arc::clone(&state)).unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::AlreadyExists);
    assert_eq!(std::fs::read(&path).unwrap(), b"not a link");
    std::fs::remove_file(&path).unwrap();
    std::os::unix::fs::symlink("/nonexistent/pts", &path).unwrap();
    let bus = spawn_emulated_bus(&path, &c, state).unwrap();
    assert_eq!(std::fs::read_link(&path).unwrap(), bus.device());
    // An invalid configuration is refused before anything is created.
    drop(bus);
    let mut bad = c;
    bad.servos[1].id = 1;
    let err = spawn_emulated_bus(
        &path,
        &bad,
        Arc::new(Mutex::new(EmulatedArmState::at([0.0; 3]))),
    )
    .unwrap_err();
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
    assert!(err.to_string().contains("share ID 1"), "{err}");
    assert!(std::fs::symlink_metadata(&path).is_err());
}

#[test]
fn open_refuses_bad_baud_rates_and_missing_ports() {
    match ArmBus::open("/nonexistent/tty", 57_600, ServoBusConfig::default()) {
        Err(ServoError::Open { baud: 57_600, .. }) => {}
        other => panic!("{other:?}"),
    }
    match ArmBus::open("/nonexistent/tty", 250_000, ServoBusConfig::default()) {
        Err(ServoError::Config(apm_adapters::dynamixel::ConfigError::BaudRate {
            baud: 250_000,
        })) => {}
        other => panic!("{other:?}"),
    }
}

#[test]
fn stuffed_goals_from_dynamixel2_reach_the_emulator_intact() {
    let state = Arc::new(Mutex::new(EmulatedArmState::at([0.0; 3])));
    let path = link("stuffing");
    let c = ServoBusConfig::default();
    let _bus = spawn_emulated_bus(&path, &c, Arc::clone(&state)).unwrap();
    let mut d = dynamixel2::Bus::open(&path, 57_600).unwrap();
    // -131 073 counts is FF FF FD FF: dynamixel2 stuffs it to
    // FF FF FD FD FF, which the emulator must undo (else 5 bytes at 116
    // would reach the read-only area and be refused).
    let goal = 0xFFFD_FFFFu32;
    assert!(!d.write_u32(2, ct::GOAL_POSITION, goal).unwrap().alert);
    assert_eq!(d.read_u32(2, ct::GOAL_POSITION).unwrap().data, goal);
    let expected = f64::from(goal as i32 - 2048) / COUNTS_PER_RAD;
    assert!((state.lock().unwrap().goal_angles_rad[1] - expected).abs() < 1e-12);
    assert_eq!(d.ping(3).unwrap().data.model, ct::XH430_W350_MODEL);
}

/// Raw bytes on the link, as any Protocol 2.0 master would send them.
fn exchange(port: &dynamixel2::serial2::SerialPort, request: &[u8], expect_len: usize) -> Vec<u8> {
    port.write_all(request).unwrap();
    let mut reply = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut buffer = [0u8; 64];
    while reply.len() < expect_len && Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buffer) {
            reply.extend_from_slice(&buffer[..n]);
        }
    }
    reply
}

#[test]
fn the_emulator_answers_the_manuals_bytes_and_flags_a_bad_crc() {
    let state = Arc::new(Mutex::new(EmulatedArmState::at([0.0; 3])));
    let path = link("raw");
    let c = ServoBusConfig::default();
    let bus = spawn_emulated_bus(&path, &c, Arc::clone(&state)).unwrap();
    let mut port = dynamixel2::serial2::SerialPort::open(&path, 57_600).unwrap();
    port.set_read_timeout(Duration::from_millis(200)).unwrap();

    // The e-manual's PING for ID 1; the reply carries model 1000, fw 48.
    let ping = [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E];
    let expected = packet::encode_status(1, 0, &[0xE8, 0x03, 48]);
    assert_eq!(exchange(&port, &ping, expected.len()), expected);

    // The e-manual's READ of Present Position (132) from ID 1: π/4 is
    // 2048 + 512 counts.
    state.lock().unwrap().present_angles_rad[0] = std::f64::consts::FRAC_PI_4;
    let read = [
        0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02, 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15,
    ];
    let expected = packet::encode_status(1, 0, &2560u32.to_le_bytes());
    assert_eq!(exchange(&port, &read, expected.len()), expected);

    // A corrupted CRC gets the CRC error status.
    let mut bad = ping;
    bad[8] ^= 0xFF;
    let expected = packet::encode_status(1, status_error::CRC, &[]);
    assert_eq!(exchange(&port, &bad, expected.len()), expected);

    // Operating Mode with torque on: access error, as on the servo.
    assert_eq!(bus.write_register(3, ct::TORQUE_ENABLE, &[1]), Some(0));
    let write = packet::encode(3, instruction::WRITE, &[11, 0, 5]);
    let expected = packet::encode_status(3, status_error::ACCESS, &[]);
    assert_eq!(exchange(&port, &write, expected.len()), expected);
    assert!(state.lock().unwrap().packets_served >= 3);

    drop(port);
    drop(bus);
    assert!(
        std::fs::symlink_metadata(&path).is_err(),
        "the link is removed on drop"
    );
}
