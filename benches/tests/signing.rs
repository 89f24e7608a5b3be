//! `--signing-key` at the command line: the key file's mode and forms,
//! refused with exit status 2 and one line saying why, and a signed
//! vehicle that an unsigned companion cannot fly.

#![cfg(unix)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("apm-signing-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn key_file(dir: &Path, name: &str, content: &[u8], mode: u32) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
    p
}

/// Runs `apm ARGS`, returning its exit status and stderr.
fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(APM)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .output()
        .expect("run apm");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `apm vehicle` on a free loopback port for `duration_s`, with `extra`
/// arguments (stderr piped), and the port, once the vehicle has bound it.
fn spawn_vehicle(duration_s: &str, extra: &[&std::ffi::OsStr]) -> (std::process::Child, u16) {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let vehicle = Command::new(APM)
        .args(["vehicle", "--mavlink", &format!("udpin:127.0.0.1:{port}")])
        .args(["--duration", duration_s])
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    while std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok() {
        assert!(t0.elapsed().as_secs() < 5, "apm vehicle never bound");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    (vehicle, port)
}

const HEX: &[u8] = b"  00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";

#[test]
fn a_key_file_others_can_read_is_refused_with_its_path_and_mode() {
    let dir = temp_dir("mode");
    let key = key_file(&dir, "open.key", HEX, 0o644);
    let k = key.to_str().unwrap();
    for cmd in [
        &["fly", "--mavlink", "udpout:127.0.0.1:9", "--signing-key", k][..],
        &[
            "vehicle",
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--signing-key",
            k,
        ][..],
    ] {
        let (code, err) = run(cmd);
        assert_eq!(code, Some(2), "{cmd:?}: {err}");
        assert!(
            err.contains(k) && err.contains("mode 0644") && err.contains("0600 or stricter"),
            "{cmd:?}: {err}"
        );
        assert_eq!(err.lines().count(), 1, "one line: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_key_of_the_wrong_length_or_not_hex_is_refused() {
    let dir = temp_dir("length");
    let cases: [(&[u8], &str); 3] = [
        (&[7u8; 31], "31 bytes (31 after trimming whitespace)"),
        (&HEX[..40], "40 bytes (38 after trimming whitespace)"),
        (
            b"zz112233445566778899aabbccddeeff00112233445566778899aabbccddeeff",
            "character 0 ('z')",
        ),
    ];
    for (i, (content, why)) in cases.iter().enumerate() {
        let key = key_file(&dir, &format!("k{i}"), content, 0o600);
        let (code, err) = run(&[
            "fly",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--signing-key",
            key.to_str().unwrap(),
        ]);
        assert_eq!(code, Some(2), "{why}: {err}");
        assert!(err.contains(why), "{why}: {err}");
    }
    let (code, err) = run(&[
        "fly",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--signing-key",
        dir.join("missing").to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("missing") && err.contains("No such file"),
        "{err}"
    );
    // --allow-unsigned means nothing without a key.
    let (code, err) = run(&["fly", "--mavlink", "udpout:127.0.0.1:9", "--allow-unsigned"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--signing-key"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn hex_and_raw_keys_of_mode_0600_or_0400_are_taken() {
    let dir = temp_dir("forms");
    let raw: Vec<u8> = (0..32u8).map(|i| i.wrapping_mul(97)).collect();
    for (name, content, mode) in [
        ("hex", HEX, 0o600),
        ("raw", &raw[..], 0o600),
        ("ro", HEX, 0o400),
    ] {
        let key = key_file(&dir, name, content, mode);
        let (code, err) = run(&[
            "fly",
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--duration",
            "0.3",
            "--signing-key",
            key.to_str().unwrap(),
        ]);
        assert_eq!(code, Some(0), "{name}: {err}");
        assert!(err.contains("signing: 0 signed ok"), "{name}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A vehicle with a key, a companion without: the vehicle drops the
/// companion's unsigned heartbeats (and says how many), so it never takes
/// it for its peer, sends it no telemetry, and no setpoint is ever flown.
#[test]
fn an_unsigned_companion_cannot_fly_a_signed_vehicle() {
    let dir = temp_dir("unsigned");
    let key = key_file(&dir, "key", HEX, 0o600);
    let (vehicle, port) = spawn_vehicle("3", &["--signing-key".as_ref(), key.as_os_str()]);
    // Sent blind: a udpin vehicle answers only a sender it accepted.
    let (code, fly_err) = run(&[
        "fly",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--duration",
        "2",
    ]);
    assert_eq!(code, Some(0), "{fly_err}");
    let out = vehicle.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(!err.contains("following setpoints"), "{err}");
    let summary = err
        .lines()
        .find(|l| l.contains("apm vehicle: done"))
        .unwrap_or_else(|| panic!("{err}"));
    assert!(summary.contains("0 signed ok"), "{summary}");
    // apm fly heartbeats at 1 Hz from the start: two or three in 2 s, and
    // no setpoint, since the vehicle never answered it.
    let dropped: u64 = summary
        .split("signed ok, ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{summary}"));
    assert!((2..=3).contains(&dropped), "{summary}");
    assert!(fly_err.contains("0 setpoints sent"), "{fly_err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--allow-unsigned`: a signing companion flies an unsigned vehicle. It
/// takes the vehicle's unsigned telemetry (counted as let through, none
/// dropped) and streams signed setpoints, which the vehicle, checking
/// nothing, follows.
#[test]
fn allow_unsigned_lets_a_signing_companion_fly_an_unsigned_vehicle() {
    let dir = temp_dir("allow");
    let key = key_file(&dir, "key", HEX, 0o600);
    let (vehicle, port) = spawn_vehicle("4", &[]);
    let (code, err) = run(&[
        "fly",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--duration",
        "2.5",
        "--signing-key",
        key.to_str().unwrap(),
        "--allow-unsigned",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let summary = err.lines().find(|l| l.contains("apm fly: done")).unwrap();
    let n = |label: &str| -> u64 {
        let at = summary.find(label).unwrap_or_else(|| panic!("{summary}"));
        summary[..at]
            .split_whitespace()
            .last()
            .and_then(|w| w.parse().ok())
            .unwrap_or_else(|| panic!("{label}: {summary}"))
    };
    assert!(n("unsigned let through") > 300, "{summary}");
    assert_eq!(n("unsigned dropped"), 0, "{summary}");
    assert_eq!(n("signed ok"), 0, "{summary}");
    assert!(n("setpoints sent") > 100, "{summary}");
    let out = vehicle.wait_with_output().unwrap();
    let verr = String::from_utf8_lossy(&out.stderr);
    assert!(verr.contains("following setpoints"), "{verr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A signed `apm fly` facing a vehicle that does not sign, without
/// `--allow-unsigned` (PX4 v1.16's case): it drops every frame, hears no
/// heartbeat, and gives up after `--connect-timeout` with exit status 3,
/// saying how many unsigned frames it dropped.
#[test]
fn a_signed_companion_that_hears_no_signed_heartbeat_gives_up_with_status_3() {
    let dir = temp_dir("timeout");
    let key = key_file(&dir, "key", HEX, 0o600);
    let (vehicle, port) = spawn_vehicle("4", &[]);
    let t0 = std::time::Instant::now();
    let (code, err) = run(&[
        "fly",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--signing-key",
        key.to_str().unwrap(),
        "--connect-timeout",
        "1.5",
    ]);
    let took = t0.elapsed().as_secs_f64();
    assert_eq!(code, Some(3), "{err}");
    assert!((1.5..3.5).contains(&took), "{took} s: {err}");
    let last = err.lines().last().unwrap_or("");
    assert!(
        last.contains("no heartbeat from the autopilot (system 1, component 1)")
            && last.contains("--connect-timeout 1.5 s"),
        "{err}"
    );
    // The vehicle streams telemetry at tens of frames a second, each one
    // dropped as unsigned.
    let dropped: u64 = last
        .split(" unsigned dropped")
        .next()
        .and_then(|s| s.split_whitespace().last())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{last}"));
    assert!(dropped > 20, "{last}");
    assert!(last.contains("0 signed ok"), "{last}");
    let _ = vehicle.wait_with_output();
    // With nothing on the port at all, the same, with nothing dropped.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = silent.local_addr().unwrap().port();
    let (code, err) = run(&[
        "fly",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--connect-timeout",
        "0.5",
    ]);
    assert_eq!(code, Some(3), "{err}");
    assert!(err.contains("no heartbeat from the autopilot"), "{err}");
    let (code, err) = run(&["fly", "--connect-timeout", "0", "--mavlink", "udpin:"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--connect-timeout 0"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
