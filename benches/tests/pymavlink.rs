//! An independent MAVLink implementation reads what `apm fly --record`
//! writes: pymavlink decodes the .tlog of a short loopback flight, entry by
//! entry, to the same messages, senders, values and microsecond timestamps
//! as the Rust reader.
//!
//! Needs the venv of `benches/tests/pymavlink/setup`, which `scripts/setup`
//! makes; it is part of the README's test command. A missing venv fails the
//! test, naming the script, rather than skipping it.

use apm_adapters::mavlink::messages::MavMessage;
use apm_adapters::mavlink::tlog::read_tlog;
use apm_adapters::mavlink::Message;
use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn here() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/pymavlink")
}

#[test]
fn pymavlink_decodes_the_recorded_tlog_entry_by_entry() {
    let python = here().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run benches/tests/pymavlink/setup",
        python.display()
    );
    let dir = std::env::temp_dir().join(format!("apm-pymavlink-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tlog = dir.join("fly.tlog");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut vehicle = Command::new(APM)
        .args(["vehicle", "--mavlink", &format!("udpin:127.0.0.1:{port}")])
        .args(["--duration", "4"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let fly = Command::new(APM)
        .args(["fly", "--mavlink", &format!("udpout:127.0.0.1:{port}")])
        .args(["--duration", "2", "--record", tlog.to_str().unwrap()])
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let _ = vehicle.kill();
    let _ = vehicle.wait();
    assert_eq!(
        fly.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&fly.stderr)
    );

    let ours = read_tlog(&std::fs::read(&tlog).unwrap());
    let out = Command::new(&python)
        .arg(here().join("decode_tlog.py"))
        .arg(&tlog)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    // 2 s at 100 Hz: three telemetry streams in, setpoints and heartbeats out.
    assert!(ours.len() > 600, "{} entries", ours.len());
    assert_eq!(theirs.len(), ours.len());
    let mut setpoints = 0;
    for ((t_us, frame), py) in ours.iter().zip(&theirs) {
        assert_eq!(py["msg_type"], frame.message.message_name(), "{py}");
        assert_eq!(py["timestamp_us"].as_u64(), Some(*t_us), "{py}");
        assert_eq!(
            py["src_system"].as_u64(),
            Some(frame.header.system_id as u64)
        );
        assert_eq!(
            py["src_component"].as_u64(),
            Some(frame.header.component_id as u64)
        );
        let close = |a: f64, b: &Value| (a - b.as_f64().unwrap()).abs() <= 1e-12 * a.abs().max(1.0);
        match &frame.message {
            MavMessage::SET_ATTITUDE_TARGET(m) => {
                setpoints += 1;
                for k in 0..4 {
                    assert!(close(m.q[k] as f64, &py["q"][k]), "{py}");
                }
                assert!(close(m.thrust as f64, &py["thrust"]), "{py}");
                assert_eq!(py["type_mask"].as_u64(), Some(7));
                assert_eq!(py["target_system"].as_u64(), Some(1));
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                assert!(
                    close(m.z as f64, &py["z"]) && close(m.vx as f64, &py["vx"]),
                    "{py}"
                );
            }
            MavMessage::HIGHRES_IMU(m) => {
                assert!(close(m.zacc as f64, &py["zacc"]), "{py}");
                assert_eq!(py["time_usec"].as_u64(), Some(m.time_usec));
            }
            _ => {}
        }
    }
    assert!(setpoints > 150, "{setpoints} setpoints");
    std::fs::remove_dir_all(&dir).unwrap();
}
