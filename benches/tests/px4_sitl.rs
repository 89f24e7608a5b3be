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
use std::process::Command;

const APM: &str = env!("CARGO_BIN_EXE_apm");

#[test]
fn every_controller_flies_px4_sih_from_the_ground() {
    // Kept: `.ci/run` copies the plots into the book (docs/src/flying.md).
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/sitl-report");
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(APM)
        .args([
            "sitl",
            "--controller",
            "all",
            "--jobs",
            "3",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("apm runs");
    let stderr = String::from_utf8_lossy(&run.stderr);
    // 0: every target met; 1: some missed (checked below); 2: PX4 missing
    // or the run refused.
    assert!(
        matches!(run.status.code(), Some(0) | Some(1)),
        "apm sitl: {:?}\n{stderr}",
        run.status
    );
    let flights: Vec<Value> = String::from_utf8_lossy(&run.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON flight"))
        .collect();
    let names = apm_sim::registry::names();
    assert_eq!(flights.len(), names.len(), "{stderr}");
    let mut failed = Vec::new();
    for (f, name) in flights.iter().zip(&names) {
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
    // The table, for the README (`-- --nocapture`).
    println!(
        "{}",
        std::fs::read_to_string(out.join("sitl.md")).unwrap_or_default()
    );
    assert!(failed.is_empty(), "{}\n{stderr}", failed.join("\n"));
}
