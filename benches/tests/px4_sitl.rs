//! Every registered controller flown by `apm fly` against the real PX4
//! v1.16.2 SITL with SIH (`../shared/px4-sitl/`, or `$PX4_SITL_DIR`), from
//! the ground, on the `px4-sih` vehicle's derived configurations
//! (`apm sitl --controller all`: hover, a 1 m step, a 2 m descent, a 90°
//! yaw step; three PX4 instances side by side, each stopped by PID).
//!
//! Without PX4 this test fails, saying where it looked: it never passes by
//! skipping.
//!
//! What it holds every controller to is looser than the real-PX4 issue's
//! targets (hover RMS 0.10 m, maximum 0.25 m), which `apm sitl` checks and
//! reports but every controller misses today (hover RMS 0.10-0.28 m
//! over runs here, more when the machine is busier: PX4 SITL runs on the
//! wall clock; the table in docs/src/flying.md): the bounds below say that
//! each controller takes off, enters OFFBOARD, holds its hover, steps,
//! descends without climbing away and turns, with no failsafe, on PX4's
//! own estimator, attitude loop and mixer, and that the hover thrust it
//! sends is PX4's hover estimate. Before the vehicle descriptions, the
//! same flights held hover at 0.3-46 m mean error, or not at all. The
//! bounds are for breakage (a fly-away, a flip, a lost OFFBOARD, a wrong
//! thrust curve), not for quality: over four runs of all 13 controllers
//! the hover RMS was 0.10-0.28 m, but one force-pi flight held 0.33 m RMS,
//! 1.1 m at worst and 32° of tilt (its hover on SIH is not understood yet).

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

/// The full flights of every controller, and the failsafe flights (link
/// loss: `apm fly` killed in hover; envelope: its steps refused, the
/// vehicle handed to PX4's land mode) of the first of each family; then
/// PX4's own ULog of each.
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
    let (full, failsafe): (Vec<&Value>, Vec<&Value>) =
        flights.iter().partition(|f| f["kind"] == "full");
    assert_eq!(full.len(), names.len(), "{stderr}");
    let mut failed = Vec::new();
    for (f, name) in full.iter().zip(&names) {
        assert_eq!(f["controller"], *name);
        let plot = out.join(format!("{name}-0/position.png"));
        assert!(
            plot.metadata().is_ok_and(|m| m.len() > 10_000),
            "{}",
            plot.display()
        );
        let x = |k: &str| f[k].as_f64().unwrap_or(f64::NAN);
        let checks = [
            (f["fly_status"] == 0, "apm fly's exit status"),
            (f["failsafe"].is_null(), "no failsafe in PX4's log"),
            (x("offboard_s") <= 2.0, "OFFBOARD and armed within 2 s"),
            (
                x("offboard_heartbeat_s") <= 3.0,
                "a heartbeat says so within 3 s",
            ),
            (x("hover_rms_m") <= 0.6, "hover RMS at most 0.6 m"),
            (x("hover_max_m") <= 2.0, "hover max at most 2 m"),
            (x("hover_tilt_deg") <= 45.0, "hover tilt at most 45°"),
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
        for (ok, what) in checks {
            if !ok {
                failed.push(format!("{name}: {what}: {f}"));
            }
        }
    }
    // The failsafe flights: one controller of each family, each flight
    // held to the issue's own bounds (`apm sitl`'s `missed`): PX4's
    // offboard-loss failsafe within COM_OF_LOSS_T + 0.5 s of the kill and
    // a landing within 30 s; the envelope's hand-over after the step, apm
    // fly's exit status 3, PX4 landing, no failsafe of PX4's own.
    let mut families = Vec::new();
    for name in &names {
        let family = apm_sim::registry::find(name).unwrap().family;
        if !families.contains(&family) {
            families.push(family);
        }
    }
    assert_eq!(failsafe.len(), 2 * families.len(), "{stderr}");
    for f in &failsafe {
        if f["missed"].as_array().is_none_or(|m| !m.is_empty()) {
            failed.push(format!("{} {}: {f}", f["controller"], f["kind"]));
        }
    }
    // PX4's own ULog of every flight.
    let dir = |f: &Value| {
        let kind = f["kind"].as_str().unwrap_or("");
        let name = format!("{}-0", f["controller"].as_str().unwrap_or(""));
        if kind == "full" {
            out.join(name)
        } else {
            out.join(kind).join(name)
        }
    };
    let dirs: Vec<PathBuf> = flights.iter().map(dir).collect();
    for (f, u) in flights.iter().zip(px4_ulogs(&dirs)) {
        let what = format!("{} {}", f["controller"], f["kind"]);
        let u = match u {
            Ok(u) => u,
            Err(e) => {
                failed.push(format!("{what}: {e}"));
                continue;
            }
        };
        let n = |k: &str| u[k].as_f64().unwrap_or(f64::NAN);
        // Every attitude setpoint PX4 logged in OFFBOARD is one apm fly
        // sent, in order, to float32 rounding; a killed apm fly may not
        // have written the last ~1 s of its .tlog.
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
        for (ok, check) in checks {
            if !ok {
                failed.push(format!("{what}: PX4's ULog: {check}: {u}"));
            }
        }
        println!("{what}: PX4's ULog: {u}");
    }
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
    .arg(&out);
    let (run, stderr) = finished(&mut run);
    let flight: Value = serde_json::from_slice(&run.stdout).expect("one JSON flight");
    let x = |k: &str| flight[k].as_f64().unwrap_or(f64::NAN);
    assert_eq!(flight["fly_status"], 0, "{flight}\n{stderr}");
    assert!(flight["failsafe"].is_null(), "{flight}");
    assert!(x("offboard_s") <= 2.0, "{flight}");
    assert!(
        x("hover_rms_m") <= 0.6 && x("hover_max_m") <= 2.0,
        "{flight}"
    );
    // apm fly's own account of the link, its summary line.
    let dir = out.join("paper-stiff-0");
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
    let u = px4_ulog(&dir).unwrap_or_else(|e| panic!("{e}"));
    let n = |k: &str| u[k].as_f64().unwrap_or(f64::NAN);
    assert!(n("setpoints_px4") >= 100.0, "{u}");
    assert_eq!(n("setpoints_matched"), n("setpoints_px4"), "{u}");
    assert!(u["left_offboard_s"].is_null(), "{u}");
    println!("signed flight: {flight}\nPX4's ULog: {u}\n{let_through} unsigned frames let through");
}
