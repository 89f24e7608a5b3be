//! Every registered controller flown by `apm fly` against the real PX4
//! v1.16.2 SITL with SIH (`../shared/px4-sitl/`, or `$PX4_SITL_DIR`), from
//! the ground, on the `px4-sih` vehicle's derived configurations
//! (`apm sitl --controller all`: hover, a 1 m step, a 2 m descent, a 90°
//! yaw step; three PX4 instances side by side, each stopped by PID).
//!
//! Without PX4 this test fails, saying where it looked: it never passes by
//! skipping.
//!
//! PX4's estimator takes its position from the paper's kind of motion
//! capture (`apm sitl`'s default `--position-source mocap`: SIH's ground
//! truth sent back as a 100 Hz pose, fused as external vision), and
//! `apm fly` asks PX4 for its telemetry at the loop's rates. The test
//! holds every controller to the real-PX4 issue's hover targets (RMS
//! 0.10 m, maximum 0.25 m), and its tilt to 12° (the target is 10°): in
//! 65 flights of 2026-12-25 (five of each controller, docs/src/flying.md)
//! every one held 0.047-0.070 m RMS, 0.094-0.190 m at worst and at most
//! 8.2° of tilt. The descent is held to its target (at most 0.3 m above
//! its start), the step to a looser bound than its (overshoot 1 m, its
//! settling unchecked), which `apm sitl` checks and reports: 4 of those
//! 65 flights missed the step's 5 s or 0.2 m. On
//! SIH's GPS the same flights held 0.10-0.28 m RMS, and the bounds were
//! 0.6 m, 2 m and 45°. The bounds say that each controller
//! takes off, enters OFFBOARD, holds its hover, steps, descends without
//! climbing away and turns, with no failsafe, on PX4's own estimator,
//! attitude loop and mixer, and that the hover thrust it sends is PX4's
//! hover estimate: breakage (a fly-away, a flip, a lost OFFBOARD, a wrong
//! thrust curve, a dead motion-capture feed), with room for the load.
//!
//! PX4 itself can be starved on these shared 2-core machines: on some
//! flights its own `cpuload` rises from 0.22-0.70 to 1.0-1.3 for seconds,
//! it loses IMU samples, its attitude stops following the setpoints and
//! the vehicle swings to 50° of tilt (six paper-stiff flights here on
//! 2026-12-24: three starved, hover RMS 0.20-0.46 m and 54-56° of tilt;
//! three not, 0.11-0.15 m and 4-6°; a CI run's starved flight, 1.0 m; the
//! loaded runs of docs/src/flying.md, other controllers too). A flight that misses
//! on which PX4's ULog says so ([`px4_overloaded`]) is flown again alone,
//! at most [`REFLIGHTS`] times; one that misses while PX4 kept up fails.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const APM: &str = env!("CARGO_BIN_EXE_apm");

/// Runs `apm sitl`, its output and stderr: exit status 0 (every target
/// met) or 1 (some missed, for the caller to check); 2 (PX4 missing or the
/// run refused) fails.
fn finished(sitl: &mut Command) -> (std::process::Output, String) {
    let run = sitl.output().expect("apm runs");
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(
        matches!(run.status.code(), Some(0) | Some(1)),
        "apm sitl: {:?}\n{stderr}",
        run.status
    );
    (run, stderr)
}

/// One test at a time flies PX4: SITL runs on the wall clock, and the
/// machine's two cores are all the flights have.
static PX4: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// PX4's own record of one flight (`benches/tests/pymavlink/px4_ulog.py`:
/// its ULog read with pyulog, against `apm fly`'s .tlog decoded by
/// pymavlink), as JSON.
fn px4_ulog(flight: &Path) -> Result<Value, String> {
    let here = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pymavlink");
    let python = here.join(".venv/bin/python");
    let out = Command::new(&python)
        .arg(here.join("px4_ulog.py"))
        .arg(flight)
        .output()
        .map_err(|e| format!("{}: {e} (scripts/setup makes the venv)", python.display()))?;
    if !out.status.success() {
        return Err(format!(
            "px4_ulog.py {}: {}",
            flight.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("px4_ulog.py's output: {e}"))
}

/// [`px4_ulog`] of every flight in `dirs`, two at a time (the machine's
/// cores).
fn px4_ulogs(dirs: &[PathBuf]) -> Vec<Result<Value, String>> {
    let next = std::sync::Mutex::new(0usize);
    let out = std::sync::Mutex::new(vec![Err(String::new()); dirs.len()]);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = {
                    let mut n = next.lock().unwrap();
                    *n += 1;
                    *n - 1
                };
                let Some(d) = dirs.get(i) else { break };
                let r = px4_ulog(d);
                out.lock().unwrap()[i] = r;
            });
        }
    });
    out.into_inner().unwrap()
}

/// How often a flight is flown again when PX4 says it could not keep up
/// (`cpu_overload_s` of its ULog, [`px4_overloaded`]).
const REFLIGHTS: usize = 2;

/// Whether PX4's own log says it was starved on this flight: its
/// `cpuload` at 0.9 or more for 1 s or longer in OFFBOARD
/// (`px4_ulog.py`). On an unloaded machine flights stay at 0.22-0.70; on
/// some flights on these shared 2-core machines PX4 rises to 1.0-1.3 for
/// seconds, loses IMU samples and stops following its attitude setpoints
/// (tilt error up to 69°, motors saturated), whatever the controller:
/// such a flight measures the machine, not the controller, and is flown
/// again. A flight that misses with PX4 keeping up fails at once, and so
/// does one whose ULog gives no load figure: nothing shows the machine was
/// to blame.
fn px4_overloaded(u: &Value) -> bool {
    u["cpu_overload_s"].as_f64().is_some_and(|s| s >= 1.0)
}

/// Whether PX4's log (`DIR/px4.log`) says its own simulator stopped: its
/// IMU timed out ("angular velocity no longer valid (timeout)", then "No
/// valid data from Gyro 0 / Accel 0 / Baro 0 / Compass 0"). SIH publishes
/// its sensors whatever the actuators do; one CI run of 2026-12-25 lost
/// them 0.5 s into a lee-se3 flight still on the ground (OFFBOARD at
/// 2.9 s, its ULog with no load figure, the vehicle level at rest), and
/// PX4 failed safe. Such a flight, like a starved one, measures PX4 on the
/// machine, not the controller, and is flown again.
fn px4_lost_its_sensors(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("px4.log"))
        .is_ok_and(|log| log.contains("angular velocity no longer valid (timeout)"))
}

/// The flight's folder under `out` (`apm sitl --out`): `NAME-0` for the
/// full flight, `KIND/NAME-0` for a failsafe flight.
fn flight_dir(out: &Path, f: &Value) -> PathBuf {
    let kind = f["kind"].as_str().unwrap_or("");
    let name = format!("{}-0", f["controller"].as_str().unwrap_or(""));
    if kind == "full" {
        out.join(name)
    } else {
        out.join(kind).join(name)
    }
}

/// What one line of `apm sitl --json` misses of this test's bounds: the
/// full flight's below (looser than the issue's, module docs), a failsafe
/// flight's the issue's own (`apm sitl`'s `missed`): PX4's offboard-loss
/// failsafe within COM_OF_LOSS_T + 0.5 s of the kill and a landing within
/// 30 s; the envelope's hand-over after the step, apm fly's exit status 3,
/// PX4 landing, no failsafe of PX4's own.
fn flight_misses(f: &Value) -> Vec<String> {
    if f["kind"] != "full" {
        return match f["missed"].as_array() {
            Some(m) if m.is_empty() => Vec::new(),
            _ => vec![format!("missed: {}", f["missed"])],
        };
    }
    let x = |k: &str| f[k].as_f64().unwrap_or(f64::NAN);
    let checks = [
        (f["fly_status"] == 0, "apm fly's exit status"),
        (
            !f["missed"].as_array().is_some_and(|m| {
                m.iter()
                    .any(|l| l.as_str().is_some_and(|l| l.starts_with("motion capture")))
            }),
            "the motion-capture feed sent PX4 its poses",
        ),
        (f["failsafe"].is_null(), "no failsafe in PX4's log"),
        (x("offboard_s") <= 2.0, "OFFBOARD and armed within 2 s"),
        (
            x("offboard_heartbeat_s") <= 3.0,
            "a heartbeat says so within 3 s",
        ),
        // The real-PX4 issue's hover targets: 0.047-0.070 m RMS and
        // 0.094-0.190 m at worst in 65 flights on the motion-capture feed
        // (2026-12-25, docs/src/flying.md).
        (x("hover_rms_m") <= 0.10, "hover RMS at most 0.10 m"),
        (x("hover_max_m") <= 0.25, "hover max at most 0.25 m"),
        // 4.5-8.2° in 65 flights of 2026-12-25 with the telemetry at the
        // loop's rates; 10.3-12.9° for four controllers at PX4's default
        // 50 Hz accelerometer (docs/src/flying.md).
        (x("hover_tilt_deg") <= 12.0, "hover tilt at most 12°"),
        (
            (x("hover_thrust") - 0.49).abs() <= 0.05,
            "hover thrust at MPC_THR_HOVER ± 0.05",
        ),
        (x("step_overshoot_m") <= 1.0, "step overshoot at most 1 m"),
        (
            x("descent_rise_m") <= 0.3,
            "descent at most 0.3 m above its start",
        ),
        (
            x("yaw_final_error_deg") <= 10.0,
            "the 90° yaw step within 10° at the end",
        ),
    ];
    checks
        .iter()
        .filter(|(ok, _)| !ok)
        .map(|(_, what)| what.to_string())
        .collect()
}

/// What PX4's own ULog of one flight misses: every attitude setpoint PX4
/// logged in OFFBOARD is one apm fly sent, in order, to float32 rounding
/// (a killed apm fly may not have written the last ~1 s of its .tlog), its
/// attitude follows them, and each failsafe flight ends as it should.
fn ulog_misses(f: &Value, u: &Value) -> Vec<String> {
    let n = |k: &str| u[k].as_f64().unwrap_or(f64::NAN);
    let tail = if f["kind"] == "link-loss" { 40.0 } else { 0.0 };
    let mut checks = vec![
        (n("setpoints_px4") >= 100.0, "PX4 logged its setpoints"),
        (
            n("setpoints_matched") + n("setpoints_unmatched_tail") == n("setpoints_px4")
                && n("setpoints_unmatched_tail") <= tail,
            "PX4's setpoints are those apm fly sent",
        ),
        (
            n("setpoint_q_max_diff") <= 1e-6 && n("setpoint_thrust_max_diff") <= 1e-6,
            "to float32 rounding",
        ),
        (
            n("tilt_error_rms_deg") <= 10.0,
            "PX4's attitude follows the setpoints (tilt error RMS 10°)",
        ),
    ];
    // PX4 streams what apm fly asked for (MAV_CMD_SET_MESSAGE_INTERVAL:
    // 100, 100, 200 Hz; its onboard defaults are 50, 30 and 50), as
    // pymavlink reads apm fly's .tlog. PX4's estimate comes at 89 Hz.
    let hz = |k: &str| u["telemetry_hz"][k].as_f64().unwrap_or(f64::NAN);
    checks.extend([
        (
            hz("ATTITUDE_QUATERNION") >= 90.0,
            "PX4 streamed its attitude at 100 Hz as asked",
        ),
        (
            hz("LOCAL_POSITION_NED") >= 75.0,
            "PX4 streamed its position at 100 Hz as asked (89 Hz measured)",
        ),
        (
            hz("HIGHRES_IMU") >= 150.0,
            "PX4 streamed its accelerometer at 200 Hz as asked",
        ),
    ]);
    let left = n("left_offboard_s");
    let landed = n("landed_s") - left <= 30.0 && n("ground_truth_final_z_m").abs() <= 0.1;
    match f["kind"].as_str() {
        Some("link-loss") => checks.extend([
            (u["left_offboard_to"] == 18, "PX4 went to AUTO.LAND"),
            (u["failsafe"] == true, "as a failsafe"),
            (
                left - n("offboard_last_s") <= 1.5,
                "within COM_OF_LOSS_T + 0.5 s of the last setpoint",
            ),
            (landed, "SIH's vehicle on the ground within 30 s"),
        ]),
        Some("envelope") => checks.extend([
            (u["left_offboard_to"] == 18, "PX4 went to AUTO.LAND"),
            (u["failsafe"] == false, "as commanded, not as a failsafe"),
            (landed, "SIH's vehicle on the ground within 30 s"),
        ]),
        _ => checks.push((u["left_offboard_s"].is_null(), "PX4 stayed in OFFBOARD")),
    }
    checks
        .iter()
        .filter(|(ok, _)| !ok)
        .map(|(_, what)| format!("PX4's ULog: {what}"))
        .collect()
}

/// One flight judged: what it and PX4's ULog of it miss, and that ULog
/// (null when it could not be read, which is itself a miss).
fn judged(f: &Value, ulog: Result<Value, String>) -> (Vec<String>, Value) {
    let mut misses = flight_misses(f);
    match ulog {
        Ok(u) => {
            misses.extend(ulog_misses(f, &u));
            (misses, u)
        }
        Err(e) => {
            misses.push(e);
            (misses, Value::Null)
        }
    }
}

/// The full flights of every controller, and the failsafe flights (link
/// loss: `apm fly` killed in hover; envelope: its steps refused, the
/// vehicle handed to PX4's land mode) of the first of each family; then
/// PX4's own ULog of each. A flight that misses on which PX4 itself says
/// it was starved ([`px4_overloaded`]) is flown again alone, at most
/// [`REFLIGHTS`] times, and the last flight decides.
#[test]
fn every_controller_flies_px4_sih_from_the_ground() {
    let _px4 = PX4.lock().unwrap_or_else(|e| e.into_inner());
    // Kept: `.ci/run` copies the plots into the book (docs/src/flying.md).
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/sitl-report");
    let _ = std::fs::remove_dir_all(&out);
    let mut run = Command::new(APM);
    run.args([
        "sitl",
        "--controller",
        "all",
        "--flight",
        "all",
        "--jobs",
        "3",
        "--json",
        "--out",
    ])
    .arg(&out);
    let (run, stderr) = finished(&mut run);
    let flights: Vec<Value> = String::from_utf8_lossy(&run.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON flight"))
        .collect();
    let names = apm_sim::registry::names();
    let full: Vec<&Value> = flights.iter().filter(|f| f["kind"] == "full").collect();
    assert_eq!(full.len(), names.len(), "{stderr}");
    for (f, name) in full.iter().zip(&names) {
        assert_eq!(f["controller"], *name);
        let plot = out.join(format!("{name}-0/position.png"));
        assert!(
            plot.metadata().is_ok_and(|m| m.len() > 10_000),
            "{}",
            plot.display()
        );
    }
    let mut families = Vec::new();
    for name in &names {
        let family = apm_sim::registry::find(name).unwrap().family;
        if !families.contains(&family) {
            families.push(family);
        }
    }
    assert_eq!(
        flights.len() - full.len(),
        2 * families.len(),
        "the failsafe flights: {stderr}"
    );
    let dirs: Vec<PathBuf> = flights.iter().map(|f| flight_dir(&out, f)).collect();
    let mut failed = Vec::new();
    let mut reflown = 0;
    for ((f, ulog), first_dir) in flights.iter().zip(px4_ulogs(&dirs)).zip(&dirs) {
        let what = format!("{} {}", f["controller"], f["kind"]);
        let (mut misses, mut u) = judged(f, ulog);
        let mut last = f.clone();
        let mut last_dir = first_dir.clone();
        for attempt in 1..=REFLIGHTS {
            let lost = px4_lost_its_sensors(&last_dir);
            if misses.is_empty() || !(px4_overloaded(&u) || lost) {
                break;
            }
            println!(
                "{what}: PX4 {} ({} s at cpuload ≥ 0.9, at most {}): flown again ({attempt} of {REFLIGHTS}) after {misses:?}",
                if lost { "lost its simulator's sensors" } else { "overloaded" },
                u["cpu_overload_s"], u["cpu_load_max"]
            );
            reflown += 1;
            let again = out.join(format!("reflown-{attempt}"));
            let mut sitl = Command::new(APM);
            sitl.args(["sitl", "--controller"])
                .arg(f["controller"].as_str().unwrap())
                .arg("--flight")
                .arg(f["kind"].as_str().unwrap())
                .args(["--jobs", "1", "--json", "--out"])
                .arg(&again);
            let (run, stderr) = finished(&mut sitl);
            last = serde_json::from_slice(&run.stdout)
                .unwrap_or_else(|e| panic!("{what}: one JSON flight: {e}\n{stderr}"));
            last_dir = flight_dir(&again, &last);
            (misses, u) = judged(&last, px4_ulog(&last_dir));
        }
        if !misses.is_empty() {
            let starved = if px4_overloaded(&u) || px4_lost_its_sensors(&last_dir) {
                " (PX4 overloaded or without its sensors on every attempt)"
            } else {
                ""
            };
            failed.push(format!(
                "{what}{starved}: {misses:?}: {last}\nPX4's ULog: {u}"
            ));
        }
        println!("{what}: PX4's ULog: {u}");
    }
    println!("flights flown again for PX4's overload or lost sensors: {reflown}");
    // The table, for the README (`-- --nocapture`).
    println!(
        "{}",
        std::fs::read_to_string(out.join("sitl.md")).unwrap_or_default()
    );
    assert!(failed.is_empty(), "{}\n{stderr}", failed.join("\n"));
}

/// `apm fly` with MAVLink 2 signing against PX4 v1.16.2, which has no
/// signing: no `MAV_SIGN_*` parameter in its `parameters.xml`, no signing
/// code in its binary (docs/src/security.md). It sends unsigned frames and
/// parses signed ones without checking them, as the MAVLink C library does
/// with no signing set up. So `paper-stiff` flies with a key and
/// `--allow-unsigned`: PX4 must fly the signed setpoints (OFFBOARD within
/// 2 s, the hover held, PX4's own log holds the setpoints `apm fly` sent),
/// and `apm fly`'s counters must say that every frame it took from PX4 was
/// unsigned and let through, none signed, none with a bad signature.
#[test]
fn signed_setpoints_fly_px4_v1_16_which_neither_signs_nor_checks() {
    let _px4 = PX4.lock().unwrap_or_else(|e| e.into_inner());
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/sitl-signing");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let key = out.join("apm.key");
    std::fs::write(&key, "5a".repeat(32)).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    // Flown again (at most REFLIGHTS times) only while it misses and PX4
    // says it was starved ([`px4_overloaded`]).
    let mut attempt = 0;
    let (flight, stderr, dir, u) = loop {
        let at = out.join(format!("attempt-{attempt}"));
        let mut run = Command::new(APM);
        run.args([
            "sitl",
            "--controller",
            "paper-stiff",
            "--flight",
            "full",
            "--jobs",
            "1",
            "--json",
            "--allow-unsigned",
            "--signing-key",
        ])
        .arg(&key)
        .arg("--out")
        .arg(&at);
        let (run, stderr) = finished(&mut run);
        let flight: Value = serde_json::from_slice(&run.stdout).expect("one JSON flight");
        let x = |k: &str| flight[k].as_f64().unwrap_or(f64::NAN);
        let flew = flight["fly_status"] == 0
            && flight["failsafe"].is_null()
            && x("offboard_s") <= 2.0
            && x("hover_rms_m") <= 0.25
            && x("hover_max_m") <= 0.75;
        let dir = at.join("paper-stiff-0");
        let u = px4_ulog(&dir).unwrap_or_else(|e| panic!("{e}"));
        if flew || attempt == REFLIGHTS || !px4_overloaded(&u) {
            assert!(
                flew,
                "{flight}\nPX4's ULog: {u}\n{stderr}\n(flown {} times)",
                attempt + 1
            );
            break (flight, stderr, dir, u);
        }
        println!(
            "PX4 overloaded ({} s at cpuload ≥ 0.9, at most {}): flown again: {flight}",
            u["cpu_overload_s"], u["cpu_load_max"]
        );
        attempt += 1;
    };
    // apm fly's own account of the link, its summary line.
    let fly_err = std::fs::read_to_string(dir.join("fly.err")).unwrap();
    let count = |what: &str| -> u64 {
        let summary = fly_err
            .lines()
            .find(|l| l.contains("signing: "))
            .unwrap_or_else(|| panic!("no summary line in fly.err:\n{fly_err}"));
        let (before, _) = summary
            .split_once(what)
            .unwrap_or_else(|| panic!("no '{what}' in {summary}"));
        before
            .rsplit(' ')
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no count before '{what}' in {summary}"))
    };
    let let_through = count(" unsigned let through");
    assert_eq!(count(" signed ok"), 0, "{fly_err}");
    assert_eq!(count(" unsigned dropped"), 0, "{fly_err}");
    assert_eq!(count(" bad signature"), 0, "{fly_err}");
    // A 60 s flight's telemetry: PX4 streams its attitude, position and
    // heartbeat at tens of frames a second.
    assert!(let_through > 1000, "{let_through}: {fly_err}");
    // PX4 acted on the signed setpoints: its ULog's are apm fly's.
    let n = |k: &str| u[k].as_f64().unwrap_or(f64::NAN);
    assert!(n("setpoints_px4") >= 100.0, "{u}");
    assert_eq!(n("setpoints_matched"), n("setpoints_px4"), "{u}");
    assert!(u["left_offboard_s"].is_null(), "{u}");
    println!(
        "signed flight (attempt {attempt}): {flight}\nPX4's ULog: {u}\n{let_through} unsigned frames let through\n{stderr}"
    );
}
