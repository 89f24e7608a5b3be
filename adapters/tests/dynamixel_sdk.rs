//! Cross-check of the emulated bus against ROBOTIS's Python SDK (PyPI
//! `dynamixel-sdk`), an implementation of Protocol 2.0 independent of this
//! crate's packet layer and of `dynamixel2`.
//!
//! Set up with `adapters/tests/sdk/setup`, run with
//! `cargo test --release -p apm-adapters --features sdk-crosscheck --test dynamixel_sdk`.
//! Built only with the feature; with it, a missing venv fails the test
//! rather than skipping it.
#![cfg(feature = "sdk-crosscheck")]

use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use apm_adapters::arm::EmulatedArmState;
use apm_adapters::dynamixel::calibration::COUNTS_PER_RAD;
use apm_adapters::dynamixel::{spawn_emulated_bus, ServoBusConfig};
use serde_json::Value;

#[test]
fn robotis_sdk_sees_three_xh430s_and_its_goals_reach_the_state() {
    let sdk = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/sdk");
    let python = sdk.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run adapters/tests/sdk/setup first",
        python.display()
    );

    let config = ServoBusConfig::default();
    let mut initial = EmulatedArmState::at([0.1, -0.2, 0.3]);
    initial.present_torques_nm = [0.05, -0.12, 0.2];
    let state = Arc::new(Mutex::new(initial));
    let link = std::env::temp_dir().join(format!("apm-dxl-sdk-{}", std::process::id()));
    let bus = spawn_emulated_bus(&link, &config, Arc::clone(&state)).unwrap();

    let output = Command::new(&python)
        .arg(sdk.join("crosscheck.py"))
        .arg(&link)
        .arg(config.baud_rate.to_string())
        .output()
        .expect("run the SDK script");
    assert!(
        output.status.success(),
        "crosscheck.py failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let out: Value = serde_json::from_slice(&output.stdout).expect("JSON from crosscheck.py");
    assert!(bus.settle(Duration::from_secs(2)));

    assert_eq!(out["open"], true);
    for step in out["steps"].as_array().unwrap() {
        assert_eq!(
            (step["comm"].as_i64(), step["error"].as_i64()),
            (Some(0), Some(0)),
            "{step}"
        );
    }
    assert_eq!(out["steps"].as_array().unwrap().len(), 3 + 9 + 3 + 3 + 2);
    for id in ["1", "2", "3"] {
        assert_eq!(out["models"][id], 1000);
    }
    // EEPROM with torque on: comm fine, access error 0x07.
    assert_eq!(out["mode_with_torque_on"]["comm"], 0);
    assert_eq!(out["mode_with_torque_on"]["error"], 7);
    assert_eq!(out["sync_write_position"], 0);
    assert_eq!(out["sync_write_current"], 0);
    assert_eq!(out["sync_read"], 0);
    assert_eq!(out["goal_positions"]["1"], 2100);
    assert_eq!(out["goal_positions"]["3"], 2500);
    // COMM_RX_TIMEOUT for the absent ID 7.
    assert_eq!(out["absent_ping"], -3001);
    // 0xFFFDFFFF (FF FF FD FF on the wire) written and read back intact:
    // the emulator's status stuffs it and the SDK unstuffs it. (SDK 4.1.0
    // sends its instructions unstuffed: `txPacket` drops the list that
    // `addStuffing` returns; the emulator's decoder reads them either way.
    // The emulator's own unstuffing is checked against `dynamixel2`, which
    // does stuff, in dynamixel_bus.rs.)
    assert_eq!(out["stuffed_readback"], 0xFFFD_FFFFu32);

    let fit = config.current_fit;
    for (i, id) in ["1", "2", "3"].iter().enumerate() {
        let servo = &config.servos[i];
        let current = servo.present_current_from_torque(&fit, initial.present_torques_nm[i], 1193);
        assert_eq!(
            out["present_currents"][id],
            i64::from(current),
            "servo {id}"
        );
        let position = servo.counts_from_angle(initial.present_angles_rad[i]);
        assert_eq!(
            out["present_positions"][id],
            i64::from(position),
            "servo {id}"
        );
    }
    // 0.05 N·m: 0.0882 A -> 33 units; -0.12 N·m: -50 units.
    assert_eq!(out["present_currents"]["1"], 33);
    assert_eq!(out["present_currents"]["2"], -50);

    let s = *state.lock().unwrap();
    assert_eq!(s.torque_enabled, [true; 3]);
    assert_eq!(s.operating_mode, [5; 3]);
    let expect = |counts: i32| f64::from(counts - 2048) / COUNTS_PER_RAD;
    assert!((s.goal_angles_rad[0] - expect(2100)).abs() < 1e-12);
    assert!((s.goal_angles_rad[1] - expect(-131_073)).abs() < 1e-12);
    assert!((s.goal_angles_rad[2] - expect(2500)).abs() < 1e-12);
    assert!((s.torque_caps_nm[1] - fit.torque_from_units(89)).abs() < 1e-15);
    assert!((s.torque_caps_nm[2] - (120.0 * 2.69e-3 - 0.05492) / 0.66733).abs() < 1e-12);
}
