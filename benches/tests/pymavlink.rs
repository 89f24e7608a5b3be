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

    let ours = read_tlog(&std::fs::read(&tlog).unwrap()).expect("a whole log");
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

/// A key file of mode 0600 in a fresh directory.
#[cfg(unix)]
fn key_file(dir: &std::path::Path, content: &[u8]) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join("key");
    std::fs::write(&p, content).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// The number before `label` in `text` ("... 12 replayed ...").
fn count_before(text: &str, label: &str) -> u64 {
    let at = text
        .rfind(label)
        .unwrap_or_else(|| panic!("no '{label}' in {text}"));
    text[..at]
        .split_whitespace()
        .last()
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no count before '{label}' in {text}"))
}

/// MAVLink 2 signing against pymavlink with the same key: pymavlink, as
/// the autopilot, signs its telemetry and `apm fly` accepts every frame
/// and flies on it; `apm fly` signs its heartbeats and setpoints and
/// pymavlink accepts every one. The frames pymavlink forges (another key),
/// replays (its own earlier frames, byte for byte) and sends unsigned are
/// all dropped, and `apm fly`'s counters say how many of each, exactly.
#[cfg(unix)]
#[test]
fn signing_interoperates_with_pymavlink_and_drops_forged_replayed_and_unsigned_frames() {
    let python = here().join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run benches/tests/pymavlink/setup",
        python.display()
    );
    let dir = std::env::temp_dir().join(format!("apm-pymavlink-signing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key = key_file(
        &dir,
        b"0123456789abcdef0123456789ABCDEF00112233445566778899aabbccddeeff\n",
    );
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    // Into files: a pipe nobody reads while pymavlink runs would fill and
    // stall apm fly.
    let (out_path, err_path) = (dir.join("fly.jsonl"), dir.join("fly.err"));
    let mut fly = Command::new(APM)
        .args(["fly", "--mavlink", &format!("udpin:127.0.0.1:{port}")])
        .args(["--duration", "8", "--signing-key"])
        .arg(&key)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .unwrap();
    // apm fly has bound its port when ours cannot.
    let t0 = std::time::Instant::now();
    while std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok() {
        assert!(t0.elapsed() < Duration::from_secs(5), "apm fly never bound");
        std::thread::sleep(Duration::from_millis(10));
    }
    let (wrong, replay, unsigned) = (7, 11, 13);
    let peer = Command::new(&python)
        .arg(here().join("signing_peer.py"))
        .arg(format!("udpout:127.0.0.1:{port}"))
        .arg(&key)
        .args(["--seconds", "3"])
        .args(["--wrong", &wrong.to_string()])
        .args(["--replay", &replay.to_string()])
        .args(["--unsigned", &unsigned.to_string()])
        .output()
        .unwrap();
    let status = fly.wait().unwrap();
    let err = std::fs::read_to_string(&err_path).unwrap();
    let stdout = std::fs::read_to_string(&out_path).unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(
        peer.status.success(),
        "{}",
        String::from_utf8_lossy(&peer.stderr)
    );
    let py: Value = serde_json::from_slice(&peer.stdout).unwrap();
    eprintln!("pymavlink: {py}");
    let summary = err
        .lines()
        .find(|l| l.contains("apm fly: done"))
        .unwrap_or_else(|| panic!("no summary in {err}"));
    eprintln!("{summary}");

    // pymavlink signs, apm accepts: every good frame, and it flew on them.
    let good = py["sent"]["good"].as_u64().unwrap();
    assert!(good > 400, "{py}");
    assert_eq!(count_before(summary, "signed ok"), good, "{summary}");
    let setpoint_lines = stdout.lines().count() as u64;
    assert!(setpoint_lines > 150, "{setpoint_lines} setpoints");
    // The forged, replayed and unsigned frames: dropped, each counted.
    assert_eq!(py["sent"]["wrong"].as_u64(), Some(wrong));
    assert_eq!(py["sent"]["replay"].as_u64(), Some(replay));
    assert_eq!(py["sent"]["unsigned"].as_u64(), Some(unsigned));
    assert_eq!(count_before(summary, "bad signature"), wrong, "{summary}");
    assert_eq!(count_before(summary, "replayed"), replay, "{summary}");
    assert_eq!(
        count_before(summary, "unsigned dropped"),
        unsigned,
        "{summary}"
    );
    assert_eq!(
        count_before(summary, "unsigned let through"),
        0,
        "{summary}"
    );
    assert!(err.contains("frame refused: frame from system 1"), "{err}");
    // The forged attitude (q = (0, 1, 0, 0) in NED, upside down) never
    // reached the controller: every setpoint line's measured attitude is
    // the level one pymavlink sent.
    let q = |line: &str| {
        let v: Value = serde_json::from_str(line).unwrap();
        [0, 1, 2, 3].map(|i| v["q"][i].as_f64().unwrap())
    };
    let level = q(stdout.lines().next().unwrap());
    for line in stdout.lines() {
        let qi = q(line);
        assert!((0..4).all(|i| (qi[i] - level[i]).abs() < 1e-6), "{line}");
    }

    // apm signs, pymavlink accepts: every frame it got was signed and
    // good, heartbeats and setpoints among them.
    let received: u64 = py["received"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.as_str() != "BAD_DATA")
        .map(|(_, n)| n.as_u64().unwrap())
        .sum();
    let setpoints = py["received"]["SET_ATTITUDE_TARGET"].as_u64().unwrap_or(0);
    assert!(setpoints > 150, "{py}");
    assert!(
        py["received"]["HEARTBEAT"].as_u64().unwrap_or(0) >= 2,
        "{py}"
    );
    assert_eq!(py["received_signed"].as_u64(), Some(received), "{py}");
    assert_eq!(py["goodsig"].as_u64(), Some(received), "{py}");
    assert_eq!(py["badsig"].as_u64(), Some(0), "{py}");
    assert_eq!(py["reject"].as_u64(), Some(0), "{py}");
    assert_eq!(py["received"]["BAD_DATA"].as_u64().unwrap_or(0), 0, "{py}");
    std::fs::remove_dir_all(&dir).unwrap();
}
