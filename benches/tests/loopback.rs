//! `apm vehicle` and `apm fly` as two processes on 127.0.0.1: the plant
//! served as a MAVLink vehicle, a controller flying it offboard.
//!
//! Each test runs in real time (≈ 13 s to ≈ 37 s, in parallel), picks free
//! ports, and bounds every wait; the processes are killed when a test ends,
//! passed or not.

use apm_adapters::mavlink::codec::FrameScanner;
use apm_adapters::mavlink::messages::{MavCmd, MavMessage, MavType};
use apm_adapters::mavlink::tlog::{read_tlog, read_tlog_until_cut, unix_time_us};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const APM: &str = env!("CARGO_BIN_EXE_apm");

/// A child process killed on drop, its stdout as parsed JSON lines and its
/// stderr kept for the failure message.
struct Proc {
    child: Child,
    lines: Receiver<Value>,
    stderr: Arc<Mutex<String>>,
}

impl Proc {
    fn spawn(args: &[&str]) -> Self {
        let mut child = Command::new(APM)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn apm");
        let (tx, lines) = channel();
        let out = child.stdout.take().expect("stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line) {
                    if tx.send(v).is_err() {
                        break;
                    }
                }
            }
        });
        let stderr = Arc::new(Mutex::new(String::new()));
        let mut err = child.stderr.take().expect("stderr");
        let keep = stderr.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = err.read(&mut buf) {
                if n == 0 {
                    break;
                }
                keep.lock()
                    .unwrap()
                    .push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        });
        Self {
            child,
            lines,
            stderr,
        }
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// Collects lines until `done(line)` or `timeout`.
    fn collect_until(
        &self,
        into: &mut Vec<Value>,
        timeout: Duration,
        done: impl Fn(&Value) -> bool,
    ) -> bool {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok(v) => {
                    let stop = done(&v);
                    into.push(v);
                    if stop {
                        return true;
                    }
                }
                Err(_) => return false,
            }
        }
        false
    }
}

impl Proc {
    /// The vehicle's truth (this process's lines) until it has followed
    /// setpoints for `follow_s` more seconds, within `within` of its first
    /// followed line, and that line's time; fails with both processes'
    /// stderr if it never follows (within 10 s) or stalls.
    fn truth_while_following(
        &self,
        fly: &Proc,
        follow_s: f64,
        within: Duration,
    ) -> (Vec<Value>, f64) {
        let mut truth = Vec::new();
        let started = self.collect_until(&mut truth, Duration::from_secs(10), |v| {
            v["offboard"].as_bool() == Some(true)
        });
        assert!(
            started,
            "vehicle never followed setpoints\nvehicle: {}\nfly: {}",
            self.stderr(),
            fly.stderr()
        );
        let t_follow = f(truth.last().unwrap(), &["t"]);
        let ok = self.collect_until(&mut truth, within, |v| f(v, &["t"]) >= t_follow + follow_s);
        assert!(ok, "vehicle stalled\n{}", self.stderr());
        (truth, t_follow)
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("apm-loopback-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn f(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64().unwrap_or(f64::NAN)
}

fn vec3(v: &Value) -> [f64; 3] {
    [0, 1, 2].map(|i| v[i].as_f64().unwrap_or(f64::NAN))
}

#[test]
fn hover_is_held_and_the_stream_stops_when_telemetry_dies() {
    let port = free_udp_port();
    let dir = temp_dir("hover");
    let tlog = dir.join("fly.tlog");
    let servos = dir.join("servos");
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--servos",
        servos.to_str().unwrap(),
        "--duration",
        "40",
    ]);
    // The emulated bus's pseudo-terminal, linked by the vehicle.
    let t0 = Instant::now();
    while !servos.exists() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        servos.exists(),
        "no servo bus
{}",
        vehicle.stderr()
    );
    let fly = Proc::spawn(&[
        "fly",
        "--controller",
        "paper-compliant",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--duration",
        "40",
        "--record",
        tlog.to_str().unwrap(),
        "--servos",
        servos.to_str().unwrap(),
    ]);
    // The vehicle's truth until it has followed setpoints for 10 s.
    let (truth, t_follow) = vehicle.truth_while_following(&fly, 10.0, Duration::from_secs(25));
    let first = fly
        .lines
        .recv_timeout(Duration::from_secs(1))
        .expect("fly prints its setpoints");
    let hold = vec3(&first["setpoint"]["p"]);
    let mut worst = 0.0f64;
    let mut n = 0;
    for v in truth.iter().filter(|v| f(v, &["t"]) >= t_follow) {
        assert_eq!(v["offboard"].as_bool(), Some(true), "stream broke: {v}");
        let p = vec3(&v["p"]);
        let d =
            ((p[0] - hold[0]).powi(2) + (p[1] - hold[1]).powi(2) + (p[2] - hold[2]).powi(2)).sqrt();
        worst = worst.max(d);
        n += 1;
    }
    assert!(n >= 990, "only {n} telemetry ticks in 10 s");
    // The arm's goals and caps came over the emulated Dynamixel bus: the
    // vehicle's match the controller's to the servos' resolution (4096
    // counts a turn, 1.5 mrad; the current limit's unit, ≈ 2 mN·m here).
    let mut sent = Vec::new();
    fly.collect_until(&mut sent, Duration::from_secs(1), |_| false);
    let last_cmd = sent.last().unwrap_or(&first);
    let (goal, cap) = (
        vec3(&truth.last().unwrap()["servo_goals_rad"]),
        vec3(&truth.last().unwrap()["torque_caps_nm"]),
    );
    let (want_goal, want_cap) = (
        vec3(&last_cmd["servo_angles_rad"]),
        vec3(&last_cmd["torque_caps_nm"]),
    );
    for i in 0..3 {
        assert!(
            (goal[i] - want_goal[i]).abs() < 2e-3,
            "{goal:?} vs {want_goal:?}"
        );
        assert!(
            (cap[i] - want_cap[i]).abs() < 3e-3,
            "{cap:?} vs {want_cap:?}"
        );
    }
    eprintln!("hover: largest distance from the held point over 10 s: {worst:.4} m");
    assert!(
        worst < 0.05,
        "hover error reached {worst} m (hold {hold:?})"
    );

    // Kill the vehicle; listen on its port for what the companion still sends.
    let mut vehicle = vehicle;
    vehicle.child.kill().unwrap();
    vehicle.child.wait().unwrap();
    let killed = Instant::now();
    let killed_us = unix_time_us();
    let sock = UdpSocket::bind(("127.0.0.1", port)).expect("the vehicle's port is free again");
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let (mut last_setpoint, mut heartbeats) = (None::<Duration>, 0);
    let mut buf = [0u8; 2048];
    let mut scanner = FrameScanner::new();
    while killed.elapsed() < Duration::from_millis(1500) {
        if let Ok(n) = sock.recv(&mut buf) {
            let mut frames = Vec::new();
            let _ = scanner.push_datagram(&buf[..n], &mut frames);
            for fr in frames {
                match fr.message {
                    MavMessage::SET_ATTITUDE_TARGET(_) => last_setpoint = Some(killed.elapsed()),
                    MavMessage::HEARTBEAT(_) => heartbeats += 1,
                    _ => {}
                }
            }
        }
    }
    // The companion is alive and sending here (heartbeats) ...
    assert!(
        heartbeats >= 1,
        "no heartbeat after the kill\n{}",
        fly.stderr()
    );
    // ... but its setpoints stop within 0.5 s of the last telemetry, which
    // came before the kill (0.1 s of slack for this thread's own wake-ups).
    eprintln!("after the kill: last setpoint seen at {last_setpoint:?}, {heartbeats} heartbeats");
    if let Some(t) = last_setpoint {
        assert!(
            t < Duration::from_millis(600),
            "setpoint {t:?} after the kill"
        );
    }
    drop(sock);
    let log = fly.stderr();
    assert!(
        log.contains("stopped streaming setpoints (") && log.contains("telemetry 0.5"),
        "{log}"
    );

    // The companion's own log, to the microsecond.
    let mut fly = fly;
    fly.child.kill().unwrap();
    fly.child.wait().unwrap();
    // Killed: the log may end inside an entry; every whole one counts.
    let (entries, _cut) = read_tlog_until_cut(&std::fs::read(&tlog).unwrap());
    let last_rx = entries
        .iter()
        .filter(|(_, fr)| fr.header.component_id == 1)
        .map(|(t, _)| *t)
        .max()
        .unwrap();
    let ours: Vec<_> = entries
        .iter()
        .filter(|(_, fr)| fr.header.component_id == 191)
        .collect();
    let setpoints: Vec<u64> = ours
        .iter()
        .filter(|(_, fr)| matches!(fr.message, MavMessage::SET_ATTITUDE_TARGET(_)))
        .map(|(t, _)| *t)
        .collect();
    let last_tx = *setpoints.last().unwrap();
    // Without --offboard-mode the vehicle is never armed nor switched:
    // the only commands are the three stream-rate requests, attitude and
    // position at the 100 Hz loop, the accelerometer at twice it, each
    // answered at once (so sent once).
    let commands: Vec<(MavCmd, f32, f32)> = ours
        .iter()
        .filter_map(|(_, fr)| match &fr.message {
            MavMessage::COMMAND_LONG(c) => Some((c.command, c.param1, c.param2)),
            _ => None,
        })
        .collect();
    let interval = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
    assert_eq!(
        commands,
        [
            (interval, 31.0, 10_000.0),
            (interval, 32.0, 10_000.0),
            (interval, 105.0, 5_000.0)
        ],
        "commands sent without --offboard-mode"
    );
    assert_eq!(
        log.matches("ack MAV_CMD_SET_MESSAGE_INTERVAL: MAV_RESULT_ACCEPTED")
            .count(),
        3,
        "{log}"
    );
    // And the vehicle streams as asked: by the telemetry's own stamps,
    // 100, 100 and 200 Hz over the flight's middle (PX4 does the same,
    // benches/tests/px4_sitl.rs).
    let stamps = |id: u32| -> Vec<u64> {
        entries
            .iter()
            .filter(|(_, fr)| fr.header.component_id == 1)
            .filter_map(|(_, fr)| match &fr.message {
                MavMessage::ATTITUDE_QUATERNION(m) if id == 31 => {
                    Some(u64::from(m.time_boot_ms) * 1000)
                }
                MavMessage::LOCAL_POSITION_NED(m) if id == 32 => {
                    Some(u64::from(m.time_boot_ms) * 1000)
                }
                MavMessage::HIGHRES_IMU(m) if id == 105 => Some(m.time_usec),
                _ => None,
            })
            .collect()
    };
    for (id, hz) in [(31, 100.0), (32, 100.0), (105, 200.0)] {
        let t = stamps(id);
        let mid = &t[t.len() / 4..3 * t.len() / 4];
        let rate = (mid.len() - 1) as f64 / ((mid[mid.len() - 1] - mid[0]) as f64 * 1e-6);
        assert!(
            (rate - hz).abs() < 0.02 * hz,
            "message {id}: {rate} Hz, not {hz}"
        );
    }
    assert!(last_rx <= killed_us);
    let gap_s = (last_tx as f64 - last_rx as f64) * 1e-6;
    assert!(
        (0.40..=0.505).contains(&gap_s),
        "last setpoint {gap_s} s after the last telemetry"
    );
    eprintln!("tlog: last setpoint {gap_s:.4} s after the last telemetry");
    // ≈ 100 Hz while streaming.
    let span_s = (last_tx - setpoints[0]) as f64 * 1e-6;
    let rate = setpoints.len() as f64 / span_s;
    assert!(rate > 80.0 && rate < 105.0, "setpoint rate {rate} Hz");
    // HEARTBEAT at 1 Hz as an onboard controller.
    let hb: Vec<u64> = ours
        .iter()
        .filter_map(|(t, fr)| match &fr.message {
            MavMessage::HEARTBEAT(h) => {
                assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
                Some(*t)
            }
            _ => None,
        })
        .collect();
    let hb_rate = (hb.len() - 1) as f64 / ((hb[hb.len() - 1] - hb[0]) as f64 * 1e-6);
    assert!((hb_rate - 1.0).abs() < 0.05, "heartbeat {hb_rate} Hz");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn string_pull_reference_shift_matches_the_in_process_scenario() {
    use apm_sim::scenarios::{self, string_pull, ScenarioOptions};
    let port = free_udp_port();
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--scenario",
        string_pull::NAME,
        "--duration",
        "24",
    ]);
    let fly = Proc::spawn(&[
        "fly",
        "--controller",
        "paper-compliant",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--duration",
        "40",
    ]);
    let (a, b) = string_pull::STEADY;
    let mut lines = Vec::new();
    let ok = fly.collect_until(&mut lines, Duration::from_secs(40), |v| {
        f(v, &["autopilot_time_s"]) >= b
    });
    assert!(
        ok,
        "fly stopped before {b} s\nfly: {}\nvehicle: {}",
        fly.stderr(),
        vehicle.stderr()
    );
    let shifts: Vec<f64> = lines
        .iter()
        .filter(|v| (a..b).contains(&f(v, &["autopilot_time_s"])))
        .map(|v| vec3(&v["reference_p"])[1] - vec3(&v["setpoint"]["p"])[1])
        .collect();
    assert!(shifts.len() > 600, "{} samples in the window", shifts.len());
    let loopback = shifts.iter().sum::<f64>() / shifts.len() as f64;
    let entry = apm_sim::registry::find("paper-compliant").unwrap();
    let in_process = scenarios::find(string_pull::NAME)
        .unwrap()
        .run(entry, &ScenarioOptions::default())
        .unwrap()
        .metric("steady_reference_shift_y_m")
        .unwrap();
    assert!(in_process > 0.01, "in-process shift {in_process} m");
    let rel = (loopback - in_process).abs() / in_process.abs();
    eprintln!(
        "string-pull reference shift: loopback {loopback:.5} m, in process {in_process:.5} m ({:.2} %)",
        100.0 * rel
    );
    assert!(
        rel < 0.10,
        "reference shift over MAVLink {loopback} m vs in process {in_process} m ({:.1} %)",
        100.0 * rel
    );
}

/// Runs `apm ARGS`, returning its exit status and stderr.
fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(APM)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run apm");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_exit_2_with_a_reason() {
    let dir = temp_dir("args");
    let curve = dir.join("curve.toml");
    std::fs::write(
        &curve,
        "hover_thrust = 0.5\nhover_force_n = 34.6\nlinear = 1.0\nquadratic = -0.6\n",
    )
    .unwrap();
    let setpoints = dir.join("sp.jsonl");
    std::fs::write(
        &setpoints,
        "{\"t\": 1, \"p\": [0, 0, 1]}\n{\"t\": 0, \"p\": [0, 0, 1]}\n",
    )
    .unwrap();
    let udp = "udpout:127.0.0.1:9";
    let cases: [(&[&str], &str); 7] = [
        (
            &["fly", "--mavlink", "tcp:1.2.3.4:5"],
            "is not udpin:HOST:PORT",
        ),
        (
            &["fly", "--mavlink", udp, "--rate", "0"],
            "--rate 0 is not in [25, 500] Hz",
        ),
        (
            &["fly", "--mavlink", udp, "--controller", "nope"],
            "unknown controller 'nope'",
        ),
        (
            &[
                "fly",
                "--mavlink",
                udp,
                "--thrust-curve",
                curve.to_str().unwrap(),
            ],
            "not monotonic over [0, 1]: slope -0.19999999999999996 at u = 1",
        ),
        (
            &[
                "fly",
                "--mavlink",
                udp,
                "--setpoint",
                setpoints.to_str().unwrap(),
            ],
            "line 2: t = 0 is before 1",
        ),
        (&["fly", "--controller", "paper-compliant"], "--mavlink"),
        (
            &[
                "vehicle",
                "--mavlink",
                "udpin:127.0.0.1:0",
                "--scenario",
                "nope",
            ],
            "--scenario nope: not one of hover, string-pull",
        ),
    ];
    for (args, reason) in cases {
        let (code, err) = run(args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        // One line that stands alone; a usage error (a missing argument)
        // keeps clap's usage line below it.
        let mut lines = err.lines();
        let first = lines.next().unwrap_or("");
        assert!(
            first.starts_with("apm: error: ") && first.contains(reason),
            "{args:?}: {err}"
        );
        assert!(
            lines.all(|l| l.starts_with("Usage: apm ")),
            "{args:?}: one line and at most clap's usage, got {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A servo left with Current Limit (38) 0: `apm fly --servos` refuses to
/// start (exit 2, one line naming the servo, its limit in mA and the start
/// cap in N·m) instead of sending Goal Current 0, and sends no setpoint.
#[test]
fn a_servo_with_current_limit_0_is_a_start_error_of_fly() {
    let port = free_udp_port();
    let dir = temp_dir("current-limit");
    let servos = dir.join("servos");
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--servos",
        servos.to_str().unwrap(),
        "--servo-current-limit",
        "1193,0,1193",
        "--duration",
        "30",
    ]);
    let t0 = Instant::now();
    while !servos.exists() && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(servos.exists(), "no servo bus\n{}", vehicle.stderr());
    let t0 = Instant::now();
    let out = Command::new(APM)
        .args([
            "fly",
            "--controller",
            "paper-compliant",
            "--mavlink",
            &format!("udpout:127.0.0.1:{port}"),
            "--servos",
            servos.to_str().unwrap(),
            "--duration",
            "20",
        ])
        .stdin(Stdio::null())
        .output()
        .expect("run apm");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(10), "refused at start");
    assert_eq!(err.lines().count(), 1, "one line, got {err}");
    assert_eq!(
        err.trim_end(),
        format!(
            "apm: error: --servos {}: servo 2 (ID 2): Current Limit 0 mA (0 units) is below the \
             94 mA (35 units) the 0.06 N·m start cap needs; raise Current Limit (address 38) \
             or lower the cap",
            servos.display()
        )
    );
    assert!(out.stdout.is_empty(), "no setpoint sent");
    drop(vehicle);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_current_limit_out_of_range_is_refused_by_apm_vehicle() {
    for (value, reason) in [
        (
            "1194",
            "Current Limit '1194' is not an integer in 0-1193 units",
        ),
        ("0,0", "'0,0' is not one Current Limit or three"),
    ] {
        let (code, err) = run(&[
            "vehicle",
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--servos",
            "/nonexistent/servos",
            "--servo-current-limit",
            value,
        ]);
        assert_eq!(code, Some(2), "{value}: {err}");
        assert!(err.contains(reason), "{value}: {err}");
        assert_eq!(err.lines().count(), 1, "{value}: one line, got {err}");
    }
}

#[test]
fn fly_without_an_autopilot_sends_nothing_and_exits_0_at_duration() {
    // Nobody listens on the port: the companion heartbeats, never streams.
    let port = free_udp_port();
    let t0 = Instant::now();
    let out = Command::new(APM)
        .args([
            "fly",
            "--mavlink",
            &format!("udpout:127.0.0.1:{port}"),
            "--duration",
            "0.5",
        ])
        .stdin(Stdio::null())
        .output()
        .expect("run apm");
    let wall = t0.elapsed();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.stdout.is_empty(), "no setpoint without telemetry");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("0 setpoints sent"), "{err}");
    assert!(wall >= Duration::from_millis(500), "{wall:?}");
}

/// `apm fly --offboard-mode --record` for `fly_s` seconds against an `apm
/// vehicle` given `vehicle_args` after its link; `apm fly` must exit 0.
/// The vehicle (still running), the test's folder, `apm fly`'s stderr and
/// its whole log.
fn offboard_flight(
    name: &str,
    vehicle_args: &[&str],
    fly_s: &str,
) -> (
    Proc,
    PathBuf,
    String,
    Vec<(u64, apm_adapters::mavlink::codec::Frame)>,
) {
    let port = free_udp_port();
    let dir = temp_dir(name);
    let tlog = dir.join("fly.tlog");
    let link = format!("udpin:127.0.0.1:{port}");
    let mut args = vec!["vehicle", "--mavlink", &link];
    args.extend_from_slice(vehicle_args);
    let vehicle = Proc::spawn(&args);
    let out = Command::new(APM)
        .args(["fly", "--mavlink", &format!("udpout:127.0.0.1:{port}")])
        .args(["--duration", fly_s, "--offboard-mode", "--record"])
        .arg(&tlog)
        .stdin(Stdio::null())
        .output()
        .expect("run apm fly");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(0), "{err}");
    let entries = read_tlog(&std::fs::read(&tlog).unwrap()).expect("a whole log");
    (vehicle, dir, err, entries)
}

#[test]
fn offboard_mode_is_requested_only_after_a_second_of_streaming() {
    use apm_adapters::mavlink::messages::MavCmd;
    // 4 s: the request comes 1-1.25 s after the first setpoint, and the
    // vehicle's 1 Hz heartbeat must follow it (3 s left one beat of
    // margin, which a loaded CI run missed).
    let (vehicle, dir, err, entries) = offboard_flight("offboard", &["--duration", "10"], "4.0");
    let first_setpoint = entries
        .iter()
        .find(|(_, fr)| matches!(fr.message, MavMessage::SET_ATTITUDE_TARGET(_)))
        .map(|(t, _)| *t)
        .expect("setpoints were streamed");
    // The three stream-rate requests (hover_is_held_and_...) aside.
    let commands: Vec<(u64, MavCmd, f32, f32)> = entries
        .iter()
        .filter_map(|(t, fr)| match &fr.message {
            MavMessage::COMMAND_LONG(c) => Some((*t, c.command, c.param1, c.param2)),
            _ => None,
        })
        .filter(|c| c.1 != MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        .collect();
    // Set mode (custom, PX4 main mode 6 = OFFBOARD), then arm; once.
    assert_eq!(commands.len(), 2, "{commands:?}");
    assert_eq!(
        (commands[0].1, commands[0].2, commands[0].3),
        (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 6.0)
    );
    assert_eq!(
        (commands[1].1, commands[1].2),
        (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    );
    let after_s = (commands[0].0 - first_setpoint) as f64 * 1e-6;
    // Never before 1 s; the upper bound leaves room for a loaded machine
    // (the request is made in the first poll after the second is up).
    assert!(
        (1.0..1.25).contains(&after_s),
        "offboard requested {after_s} s after the first setpoint"
    );
    // The vehicle acknowledged both, and now reports OFFBOARD and armed.
    let acks = entries
        .iter()
        .filter(|(_, fr)| {
            matches!(&fr.message, MavMessage::COMMAND_ACK(a)
            if a.result == apm_adapters::mavlink::messages::MavResult::MAV_RESULT_ACCEPTED
                && a.command != MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        })
        .count();
    assert_eq!(acks, 2, "{err}");
    let last_hb = entries
        .iter()
        .rev()
        .find_map(|(t, fr)| match &fr.message {
            MavMessage::HEARTBEAT(h) if fr.header.component_id == 1 => Some((*t, h.custom_mode)),
            _ => None,
        })
        .unwrap();
    assert!(
        last_hb.0 > commands[0].0,
        "no vehicle heartbeat after the request"
    );
    assert_eq!(last_hb.1, 6 << 16, "vehicle not in OFFBOARD");
    assert!(err.contains("requested OFFBOARD mode and arming"), "{err}");
    drop(vehicle);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// PX4 refuses to arm while a preflight check fails (on SIH, once in 113
/// flights, "vertical velocity unstable"): `apm fly` asks for OFFBOARD and
/// arming again a second after each refusal, and the vehicle that refused
/// twice is armed by the third request.
#[test]
fn a_refused_arming_is_requested_again_a_second_later() {
    use apm_adapters::mavlink::messages::{MavCmd, MavResult};
    // The first request 1 s after the first setpoint, the two retries
    // about 1 s after each refusal: 6 s leaves a loaded machine room.
    let (vehicle, dir, err, entries) = offboard_flight(
        "arm-retry",
        &["--duration", "12", "--deny-arming", "2"],
        "6.0",
    );
    let arms: Vec<u64> = entries
        .iter()
        .filter_map(|(t, fr)| match &fr.message {
            MavMessage::COMMAND_LONG(c)
                if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && c.param1 == 1.0 =>
            {
                Some(*t)
            }
            _ => None,
        })
        .collect();
    let acks: Vec<MavResult> = entries
        .iter()
        .filter_map(|(_, fr)| match &fr.message {
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                Some(a.result)
            }
            _ => None,
        })
        .collect();
    assert_eq!(arms.len(), 3, "arming requests at {arms:?}\n{err}");
    assert_eq!(
        acks,
        [
            MavResult::MAV_RESULT_DENIED,
            MavResult::MAV_RESULT_DENIED,
            MavResult::MAV_RESULT_ACCEPTED
        ],
        "{err}"
    );
    for w in arms.windows(2) {
        let gap_s = (w[1] - w[0]) as f64 * 1e-6;
        assert!(
            (1.0..1.5).contains(&gap_s),
            "retry {gap_s} s after the request before it\n{err}"
        );
    }
    assert!(err.contains("retry 2 of 10"), "{err}");
    assert!(!err.contains("retry 3 of"), "{err}");
    assert!(
        vehicle
            .stderr()
            .contains("arming denied: preflight check (--deny-arming, 2 of 2)"),
        "{}",
        vehicle.stderr()
    );
    drop(vehicle);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The vehicle's estimate diverges (80 m/s in x, outside every
/// controller's envelope) 4 s in: `apm fly`'s controller refuses every
/// step, and after 0.2 s of them `apm fly` stops streaming, commands LAND,
/// waits for the vehicle to report it is on the ground, and exits with
/// status 3; the vehicle descends at its land speed and stops on the
/// ground, with no climb on the way.
#[test]
fn refused_measurements_hand_the_vehicle_over_to_its_land_mode() {
    let port = free_udp_port();
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--duration",
        "30",
        "--estimate-fault",
        "velocity-glitch",
        "--estimate-fault-at",
        "4",
    ]);
    std::thread::sleep(Duration::from_millis(300));
    let mut fly = Proc::spawn(&[
        "fly",
        "--controller",
        "paper-compliant",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--offboard-mode",
    ]);
    let mut truth = Vec::new();
    let landed = vehicle.collect_until(&mut truth, Duration::from_secs(25), |v| {
        v["mode"].as_str() == Some("landed")
    });
    assert!(
        landed,
        "the vehicle never landed\nvehicle: {}\nfly: {}",
        vehicle.stderr(),
        fly.stderr()
    );
    // apm fly exits by itself, with status 3, once the landing is reported.
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = fly.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "apm fly did not exit after the landing\n{}",
            fly.stderr()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let err = fly.stderr();
    assert_eq!(status.code(), Some(3), "{err}");
    assert!(
        err.contains("handing over to the autopilot: 20 steps in a row refused")
            && err.contains("state.velocity_world")
            && err.contains("ack MAV_CMD_NAV_LAND: MAV_RESULT_ACCEPTED")
            && err.contains("the vehicle landed"),
        "{err}"
    );
    // The truth: hovering at 1.5 m until the fault, then a descent at the
    // land speed to the ground, never above the hover height.
    let start_z = vec3(&truth[0]["p"])[2];
    let z = |v: &Value| vec3(&v["p"])[2];
    let highest = truth.iter().map(z).fold(f64::NEG_INFINITY, f64::max);
    let last = truth.last().unwrap();
    assert!(
        highest < 1.5 + 0.1,
        "climbed to {highest} m (start {start_z})"
    );
    assert!(z(last) < 0.25, "stopped at {} m", z(last));
    assert_eq!(last["armed"].as_bool(), Some(false));
    let landing: Vec<&Value> = truth
        .iter()
        .filter(|v| v["mode"].as_str() == Some("land"))
        .collect();
    assert!(landing.len() > 100, "{} land ticks", landing.len());
    let fastest = landing
        .iter()
        .map(|v| vec3(&v["v"])[2])
        .fold(f64::INFINITY, f64::min);
    assert!(fastest > -1.0, "descended at {fastest} m/s");
    // The hand-over came 0.2 s (20 steps at 100 Hz) after the fault.
    let t_land = f(landing[0], &["t"]);
    assert!((4.0..5.0).contains(&t_land), "land mode at {t_land} s");
}

/// As PX4 with COM_OBL_RC_ACT 4: when the setpoints stop (here `apm fly`
/// ends at its `--duration`), `apm vehicle`'s offboard-loss failsafe
/// engages after COM_OF_LOSS_T (1 s) and lands the vehicle, where it used
/// to hold itself level in the air.
#[test]
fn the_offboard_loss_failsafe_lands_the_vehicle_as_px4_does() {
    let port = free_udp_port();
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--duration",
        "30",
    ]);
    let out = Command::new(APM)
        .args(["fly", "--mavlink", &format!("udpout:127.0.0.1:{port}")])
        .args(["--duration", "4.0", "--offboard-mode"])
        .stdin(Stdio::null())
        .output()
        .expect("run apm fly");
    let stopped = Instant::now();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut lines = Vec::new();
    let landing =
        vehicle.collect_until(&mut lines, Duration::from_secs(5), |v| v["mode"] == "land");
    let after = stopped.elapsed().as_secs_f64();
    assert!(
        landing,
        "no land mode after the stream stopped\n{}",
        vehicle.stderr()
    );
    // COM_OF_LOSS_T after the last setpoint, within the 0.5 s.
    assert!(
        (0.9..1.5).contains(&after),
        "failsafe {after} s after the stream stopped\n{}",
        vehicle.stderr()
    );
    let from = f(lines.last().unwrap(), &["p", "2"]);
    let landed = vehicle.collect_until(&mut lines, Duration::from_secs(15), |v| {
        v["mode"] == "landed"
    });
    assert!(landed, "never landed\n{}", vehicle.stderr());
    let last = lines.last().unwrap();
    assert_eq!(last["armed"], false, "{last}");
    let err = vehicle.stderr();
    assert!(
        err.contains("failsafe: no setpoint for 1 s: land mode"),
        "{err}"
    );
    // Down at the land speed, 0.7 m/s, never up.
    let zs: Vec<f64> = lines
        .iter()
        .filter(|v| v["mode"] == "land")
        .map(|v| f(v, &["p", "2"]))
        .collect();
    let climb = zs.windows(2).map(|w| w[1] - w[0]).fold(f64::MIN, f64::max);
    assert!(climb < 0.01, "climbed {climb} m in one tick from {from} m");
}

/// A ground station's HEARTBEAT.
fn setpoint_free_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(apm_adapters::mavlink::messages::HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        ..Default::default()
    })
}

/// As PX4 v1.16's commander (measured on its SITL): OFFBOARD is accepted
/// without setpoints, arming in it is refused (TEMPORARILY_REJECTED) until
/// the setpoint stream is alive, then accepted; the heartbeat reports the
/// change at its next 1 Hz beat, not at once.
#[test]
fn arming_in_offboard_is_refused_without_a_setpoint_stream() {
    use apm_adapters::mavlink::codec::encode;
    use apm_adapters::mavlink::messages::{MavCmd, MavResult};
    use apm_adapters::mavlink::MavHeader;
    let port = free_udp_port();
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--duration",
        "20",
    ]);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let mut seq = 0u8;
    let mut send = |m: &MavMessage| {
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        };
        seq = seq.wrapping_add(1);
        sock.send_to(&encode(h, m), ("127.0.0.1", port)).unwrap();
    };
    let set_offboard =
        MavMessage::COMMAND_LONG(apm_adapters::mavlink::messages::COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            param1: 1.0,
            param2: 6.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
    let setpoint = MavMessage::SET_ATTITUDE_TARGET(
        apm_adapters::mavlink::messages::SET_ATTITUDE_TARGET_DATA {
            q: [1.0, 0.0, 0.0, 0.0],
            thrust: 0.5,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        },
    );
    let mut scanner = FrameScanner::new();
    let mut buf = [0u8; 2048];
    // Reads for `for_s`: the first COMMAND_ACK's result, and the heartbeats'
    // custom modes with the time they came.
    let mut listen = |for_s: f64, streaming: bool, send: &mut dyn FnMut(&MavMessage)| {
        let t0 = Instant::now();
        let (mut ack, mut beats) = (None, Vec::new());
        while t0.elapsed().as_secs_f64() < for_s {
            if streaming {
                send(&setpoint);
            }
            if let Ok(n) = sock.recv(&mut buf) {
                let mut frames = Vec::new();
                let _ = scanner.push_datagram(&buf[..n], &mut frames);
                for fr in frames {
                    match fr.message {
                        MavMessage::COMMAND_ACK(a) if ack.is_none() => ack = Some(a.result),
                        MavMessage::HEARTBEAT(h) => {
                            beats.push((t0.elapsed().as_secs_f64(), h.custom_mode))
                        }
                        _ => {}
                    }
                }
            }
        }
        (ack, beats)
    };
    let arm = |on: f32| {
        MavMessage::COMMAND_LONG(apm_adapters::mavlink::messages::COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: on,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    // Until the vehicle answers (its port bound): the first frame it hears
    // is answered with a heartbeat.
    let t0 = Instant::now();
    loop {
        send(&setpoint_free_heartbeat());
        let (_, beats) = listen(0.1, false, &mut send);
        if !beats.is_empty() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no vehicle\n{}",
            vehicle.stderr()
        );
    }
    // The emulated vehicle starts armed, in the air: disarm it first.
    for (m, want) in [
        (&set_offboard, MavResult::MAV_RESULT_ACCEPTED),
        (&arm(0.0), MavResult::MAV_RESULT_ACCEPTED),
        (&arm(1.0), MavResult::MAV_RESULT_TEMPORARILY_REJECTED),
    ] {
        send(m);
        let (ack, _) = listen(0.3, false, &mut send);
        assert_eq!(ack, Some(want), "{m:?}\n{}", vehicle.stderr());
    }
    // Stream for 1 s, then arm again while streaming.
    let _ = listen(1.0, true, &mut send);
    send(&arm(1.0));
    let (ack, beats) = listen(2.5, true, &mut send);
    assert_eq!(
        ack,
        Some(MavResult::MAV_RESULT_ACCEPTED),
        "{}",
        vehicle.stderr()
    );
    assert!(vehicle
        .stderr()
        .contains("arming denied: no setpoint stream in OFFBOARD"));
    let offboard: Vec<&(f64, u32)> = beats.iter().filter(|(_, m)| *m == 6 << 16).collect();
    assert!(!offboard.is_empty(), "no heartbeat in OFFBOARD: {beats:?}");
    // 1 Hz, none sent at once on the change.
    let gaps: Vec<f64> = beats.windows(2).map(|w| w[1].0 - w[0].0).collect();
    assert!(
        gaps.iter().all(|g| *g > 0.8),
        "heartbeats not 1 Hz: {beats:?}"
    );
}

/// A signing key file of mode 0600 in `dir`.
#[cfg(unix)]
fn signing_key_file(dir: &std::path::Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join("signing.key");
    std::fs::write(
        &p,
        "a1b2c3d4e5f60718293a4b5c6d7e8f90a1b2c3d4e5f60718293a4b5c6d7e8f90\n",
    )
    .unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// The kernel's count of datagrams dropped on the UDP socket bound to
/// 127.0.0.1:`port` (its receive buffer full), from /proc/net/udp.
fn udp_drops(port: u16) -> u64 {
    let table = std::fs::read_to_string("/proc/net/udp").unwrap_or_default();
    let local = format!("0100007F:{port:04X}");
    table
        .lines()
        .filter(|l| l.split_whitespace().nth(1) == Some(local.as_str()))
        .filter_map(|l| l.split_whitespace().last()?.parse::<u64>().ok())
        .sum()
}

/// VmHWM (peak resident set) of process `pid`, KiB.
fn peak_rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// The number before `label` in `text`.
fn count_before(text: &str, label: &str) -> u64 {
    let at = text
        .rfind(label)
        .unwrap_or_else(|| panic!("no '{label}' in {text}"));
    text[..at]
        .split_whitespace()
        .last()
        .and_then(|w| w.trim_end_matches(',').parse().ok())
        .unwrap_or_else(|| panic!("no count before '{label}' in {text}"))
}

/// The flood of [`flood_flight`]: valid frames from system 42, junk
/// datagrams without a start byte, and frames "from the autopilot" with a
/// broken CRC, interleaved; FLOOD_FRAMES datagrams in all, one frame (or
/// run of junk) each.
const FLOOD_FRAMES: usize = 100_000;
const FLOOD_FOREIGN: usize = 40_000;
const FLOOD_JUNK: usize = 30_000;
const FLOOD_BAD_CRC: usize = 30_000;
const _: () = assert!(FLOOD_FOREIGN + FLOOD_JUNK + FLOOD_BAD_CRC == FLOOD_FRAMES);

/// What one flight of [`flood_flight`] measured.
struct FloodFlight {
    /// RMS distance of the vehicle's true position from the held point
    /// over the 10 s window, m.
    hover_rms_m: f64,
    /// `apm fly`'s peak resident set, KiB.
    peak_rss_kib: u64,
    /// `apm fly`'s summary line.
    summary: String,
    /// Datagrams the kernel dropped on `apm fly`'s socket.
    kernel_drops: u64,
    /// Junk bytes sent.
    junk_bytes: u64,
}

/// `apm fly` (udpin) flies `apm vehicle` (udpout to it), both signing with
/// the same key, for 18 s; with `flood`, from 3 s after the vehicle
/// follows setpoints, another socket sends [`FLOOD_FRAMES`] datagrams to
/// `apm fly`'s port over about 8 s. The hover error is measured over
/// 3-13 s after the vehicle follows (the flood's whole span inside it).
fn flood_flight(flood: bool, key: &std::path::Path) -> FloodFlight {
    use apm_adapters::mavlink::codec::encode;
    use apm_adapters::mavlink::messages::ATTITUDE_QUATERNION_DATA;
    use apm_adapters::mavlink::MavHeader;
    let port = free_udp_port();
    let key = key.to_str().unwrap();
    let fly = Proc::spawn(&[
        "fly",
        "--controller",
        "paper-compliant",
        "--mavlink",
        &format!("udpin:127.0.0.1:{port}"),
        "--duration",
        "18",
        "--signing-key",
        key,
    ]);
    let pid = fly.child.id();
    // Peak RSS, read until apm fly exits (VmHWM only grows).
    let peak = Arc::new(Mutex::new(0u64));
    let keep = peak.clone();
    let watcher = std::thread::spawn(move || {
        while let Some(kib) = peak_rss_kib(pid) {
            *keep.lock().unwrap() = kib;
            std::thread::sleep(Duration::from_millis(50));
        }
    });
    let t0 = Instant::now();
    while UdpSocket::bind(("127.0.0.1", port)).is_ok() {
        assert!(t0.elapsed() < Duration::from_secs(5), "apm fly never bound");
        std::thread::sleep(Duration::from_millis(10));
    }
    let vehicle = Proc::spawn(&[
        "vehicle",
        "--mavlink",
        &format!("udpout:127.0.0.1:{port}"),
        "--duration",
        "30",
        "--signing-key",
        key,
    ]);
    let (mut truth, t_follow) = vehicle.truth_while_following(&fly, 3.0, Duration::from_secs(5));
    let mut junk_bytes = 0u64;
    let flooder = flood.then(|| {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        // Built before the flood starts: the sender only sends.
        let mut datagrams: Vec<Vec<u8>> = Vec::with_capacity(FLOOD_FRAMES);
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        for i in 0..FLOOD_FRAMES {
            let att = |sys: u8, seq: u8| {
                encode(
                    MavHeader {
                        system_id: u32::from(sys),
                        component_id: 1,
                        sequence: seq,
                    },
                    &MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                        time_boot_ms: i as u32,
                        q1: 0.0,
                        q2: 1.0,
                        ..Default::default()
                    }),
                )
            };
            datagrams.push(match i % 10 {
                // 4 in 10: valid, from system 42.
                0..=3 => att(42, i as u8),
                // 3 in 10: junk, 8-280 bytes, never a start byte.
                4..=6 => {
                    let n = 8 + (next() % 273) as usize;
                    (0..n)
                        .map(|_| match (next() & 0xFF) as u8 {
                            0xFD | 0xFE => 0x00,
                            b => b,
                        })
                        .collect()
                }
                // 3 in 10: the autopilot's ids, the CRC broken.
                _ => {
                    let mut b = att(1, i as u8);
                    let n = b.len();
                    b[n - 1] ^= 0xA5;
                    b
                }
            });
        }
        junk_bytes = datagrams
            .iter()
            .enumerate()
            .filter(|(i, _)| (4..=6).contains(&(i % 10)))
            .map(|(_, d)| d.len() as u64)
            .sum();
        std::thread::spawn(move || {
            // 125 datagrams every 10 ms: 12,500 a second, 8 s in all.
            let start = Instant::now();
            for (k, chunk) in datagrams.chunks(125).enumerate() {
                for d in chunk {
                    let _ = sock.send_to(d, ("127.0.0.1", port));
                }
                let due = start + Duration::from_millis(10 * (k as u64 + 1));
                if let Some(w) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(w);
                }
            }
            start.elapsed()
        })
    });
    let ok = vehicle.collect_until(&mut truth, Duration::from_secs(15), |v| {
        f(v, &["t"]) >= t_follow + 13.0
    });
    assert!(ok, "vehicle stalled\n{}", vehicle.stderr());
    if let Some(h) = flooder {
        let took = h.join().unwrap();
        assert!(
            took < Duration::from_secs(10),
            "the flood took {took:?}: not inside the window"
        );
    }
    let first = fly
        .lines
        .recv_timeout(Duration::from_secs(1))
        .expect("fly prints its setpoints");
    let hold = vec3(&first["setpoint"]["p"]);
    let window: Vec<&Value> = truth
        .iter()
        .filter(|v| (t_follow + 3.0..t_follow + 13.0).contains(&f(v, &["t"])))
        .collect();
    assert!(window.len() >= 990, "{} ticks in 10 s", window.len());
    let mut sum = 0.0;
    for v in &window {
        assert_eq!(v["offboard"].as_bool(), Some(true), "stream broke: {v}");
        let p = vec3(&v["p"]);
        sum += (0..3).map(|i| (p[i] - hold[i]).powi(2)).sum::<f64>();
    }
    let hover_rms_m = (sum / window.len() as f64).sqrt();
    let kernel_drops = udp_drops(port);
    // apm fly ends at its --duration and prints its summary.
    let mut fly = fly;
    let t0 = Instant::now();
    while fly.child.try_wait().unwrap().is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "apm fly did not end\n{}",
            fly.stderr()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    watcher.join().unwrap();
    // Its stderr reader may lag the exit by a moment.
    std::thread::sleep(Duration::from_millis(200));
    let err = fly.stderr();
    let summary = err
        .lines()
        .find(|l| l.contains("apm fly: done"))
        .unwrap_or_else(|| panic!("no summary\n{err}"))
        .to_string();
    let peak_rss_kib = *peak.lock().unwrap();
    FloodFlight {
        hover_rms_m,
        peak_rss_kib,
        summary,
        kernel_drops,
        junk_bytes,
    }
}

/// The flood: while `apm fly` flies `apm vehicle` on loopback
/// (signed both ways), 1e5 datagrams of junk, valid frames from another
/// system and CRC-broken frames arrive at `apm fly`'s port over 8 s. The
/// flight is unaffected: the hover error is within 10 % of a quiet run's
/// (flown first, same seed), `apm fly`'s peak resident set within 2 MiB
/// of the quiet run's, and every foreign frame is counted. Kept, the
/// flood's 1e5 frames would take over 30 MB as decoded frames
/// (`size_of::<Frame>()` is over 300 bytes). Quiet runs' peaks differ by
/// up to 0.3 MiB from run to run; 2 MiB leaves room for that and for
/// stderr buffering, and no queue of the flood hides in it: keeping just
/// the raw bytes of the 40,000 foreign frames (a mutation tried once)
/// raised the peak by 2292 KiB and failed this test.
#[cfg(unix)]
#[test]
fn a_flood_of_junk_and_foreign_frames_leaves_the_flight_and_memory_unchanged() {
    // The bound's premise: a decoded frame is over 300 bytes.
    assert!(std::mem::size_of::<apm_adapters::mavlink::codec::Frame>() > 300);
    let dir = temp_dir("flood");
    let key = signing_key_file(&dir);
    let quiet = flood_flight(false, &key);
    let loud = flood_flight(true, &key);
    eprintln!(
        "flood: hover RMS quiet {:.5} m, flooded {:.5} m ({:+.1} %); peak RSS quiet {} KiB, \
         flooded {} KiB ({:+} KiB); kernel drops quiet {}, flooded {}\nquiet: {}\nflooded: {}",
        quiet.hover_rms_m,
        loud.hover_rms_m,
        100.0 * (loud.hover_rms_m / quiet.hover_rms_m - 1.0),
        quiet.peak_rss_kib,
        loud.peak_rss_kib,
        loud.peak_rss_kib as i64 - quiet.peak_rss_kib as i64,
        quiet.kernel_drops,
        loud.kernel_drops,
        quiet.summary,
        loud.summary
    );
    assert!(
        quiet.hover_rms_m > 0.0 && quiet.hover_rms_m < 0.05,
        "{}",
        quiet.hover_rms_m
    );
    // Worse by at most 10 % (a flooded run that happens to hover better
    // is no failure of the property).
    assert!(
        loud.hover_rms_m <= 1.1 * quiet.hover_rms_m,
        "hover RMS {} m flooded vs {} m quiet",
        loud.hover_rms_m,
        quiet.hover_rms_m
    );
    assert!(quiet.peak_rss_kib > 0 && loud.peak_rss_kib > 0);
    assert!(
        loud.peak_rss_kib <= quiet.peak_rss_kib + 2048,
        "peak RSS {} KiB flooded vs {} KiB quiet",
        loud.peak_rss_kib,
        quiet.peak_rss_kib
    );
    // Every datagram the kernel delivered was counted: all the foreign
    // frames but those it dropped (its buffer full), and the junk bytes.
    let s = &loud.summary;
    let foreign = count_before(s, "foreign frames");
    let lost = loud.kernel_drops;
    assert!(
        foreign <= FLOOD_FOREIGN as u64 && foreign + lost >= FLOOD_FOREIGN as u64,
        "{foreign} foreign counted, {lost} dropped by the kernel: {s}"
    );
    let junk = count_before(s, "junk bytes");
    assert!(
        junk >= loud.junk_bytes * 9 / 10 && lost < 2_000,
        "{junk} junk bytes of {}, {lost} datagrams lost: {s}",
        loud.junk_bytes
    );
    assert!(
        count_before(s, "CRC errors") + lost >= FLOOD_BAD_CRC as u64,
        "{s}"
    );
    assert_eq!(count_before(s, "overflow"), 0, "{s}");
    // The quiet flight, signed both ways: nothing dropped, nothing foreign.
    let q = &quiet.summary;
    assert_eq!(count_before(q, "foreign frames"), 0, "{q}");
    for label in [
        "unsigned dropped",
        "bad signature",
        "replayed",
        "table full",
    ] {
        assert_eq!(count_before(q, label), 0, "{label}: {q}");
        assert_eq!(count_before(s, label), 0, "{label}: {s}");
    }
    assert!(count_before(q, "signed ok") > 3000, "{q}");
    std::fs::remove_dir_all(&dir).unwrap();
}
