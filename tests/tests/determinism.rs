//! Same seed, same bytes: the simulator's records, `apm scenario --json` and
//! every deterministic file of `apm reproduce` (everything but
//! `timings.md`), across runs and across `--threads 1` and `--threads 2`.
//!
//! Each check also runs a different seed (or asserts the output is not
//! trivially small), so a comparison of two empty or constant outputs
//! cannot pass.

use apm_benches::cli::control::ControllerArgs;
use apm_benches::cli::scenario::{self, ReproduceArgs, ScenarioArgs};
use apm_benches::report::TIMINGS_FILE;
use apm_core::interface::Setpoint;
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::{ClosedLoop, StepRecord};
use apm_sim::registry::{self, BuildOptions};
use apm_sim::run::csv_row;
use apm_sim::scenarios::wall;
use clap::Parser;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Every value of a record that the CSV carries, as bits (NaN-safe).
fn record_bits(r: &StepRecord<f64>) -> Vec<u64> {
    csv_row(r).iter().map(|v| v.to_bits()).collect()
}

/// 12 s of the wall set-up for `controller` with seed `seed`: hover, a
/// string gust in y, then the tip pushed into the wall, every record kept.
fn wall_records(controller: &str, seed: u64) -> Vec<StepRecord<f64>> {
    let entry = registry::find(controller).unwrap();
    let mut c = entry.build(&BuildOptions::default()).unwrap().controller;
    let (mut plant, setup) = wall::wall_plant(seed, 0.2, None, None).unwrap();
    plant.set_disturbance(Disturbance::string(
        Vector3::new(0.0, 2.0, 0.0),
        Profile::ramp_hold_release(1.0, 0.5, 1.0, 0.0),
    ));
    let mut cl = ClosedLoop::with_default_rate(plant).unwrap();
    let x_push = setup.x_touch + 0.1;
    let mut records = Vec::new();
    cl.run(
        c.as_mut(),
        12.0,
        |t| {
            let (x, v, a) = apm_sim::run::min_jerk(0.0, x_push, 3.0, 9.0, t);
            Setpoint {
                position_world: Vector3::new(x, 0.0, wall::HOVER[2]),
                velocity_world: Vector3::new(v, 0.0, 0.0),
                acceleration_world: Vector3::new(a, 0.0, 0.0),
                ..Setpoint::hover(Vector3::from(wall::HOVER), 0.0)
            }
        },
        |r| records.push(*r),
    )
    .unwrap();
    records
}

#[test]
fn the_simulator_gives_identical_records_for_the_same_seed() {
    for controller in ["paper-compliant", "qp-clarabel"] {
        let a = wall_records(controller, 7);
        let b = wall_records(controller, 7);
        assert_eq!(a.len(), 1200, "{controller}");
        assert!(
            a.iter().any(|r| r.in_contact),
            "{controller}: the run must reach the wall"
        );
        for (i, (ra, rb)) in a.iter().zip(&b).enumerate() {
            assert_eq!(
                record_bits(ra),
                record_bits(rb),
                "{controller}: record {i} differs"
            );
            // Fields the CSV leaves out.
            assert_eq!(ra, rb, "{controller}: record {i} differs");
        }
        // The noise is seeded: another seed gives other measurements.
        let c = wall_records(controller, 8);
        let differing = a
            .iter()
            .zip(&c)
            .filter(|(ra, rc)| record_bits(ra) != record_bits(rc))
            .count();
        assert!(
            differing > 1100,
            "{controller}: seed 8 differs from seed 7 in only {differing} records"
        );
    }
}

fn scenario_json(name: &str, controller: &str, seed: u64) -> Vec<u8> {
    let args = ScenarioArgs {
        name: name.into(),
        controller: ControllerArgs {
            controller: controller.into(),
            config: None,
            base: None,
            arm: None,
        },
        k_psi: None,
        seed,
        json: true,
        out: None,
        fault: None,
        realism: apm_plant::Realism::Ideal,
        fault_at: None,
        motion: None,
    };
    let mut out = Vec::new();
    scenario::scenario(&args, &mut out).unwrap();
    out
}

#[test]
fn apm_scenario_json_is_byte_identical_for_the_same_seed() {
    for (name, controller) in [
        ("wall", "paper-compliant"),
        ("workspace-limits", "qp-clarabel"),
    ] {
        let a = scenario_json(name, controller, 5);
        let b = scenario_json(name, controller, 5);
        assert!(a.len() > 200, "{name} / {controller}: {} bytes", a.len());
        assert_eq!(
            String::from_utf8_lossy(&a),
            String::from_utf8_lossy(&b),
            "{name} / {controller}"
        );
        assert_ne!(
            a,
            scenario_json(name, controller, 6),
            "{name} / {controller}: seed 6 gave the same metrics as seed 5"
        );
    }
}

/// `apm reproduce` as the command line gives it: the arguments parsed by
/// clap into the binary's `ReproduceArgs`, then the function it dispatches to.
#[derive(Parser)]
struct Reproduce {
    #[command(flatten)]
    args: ReproduceArgs,
}

fn scratch_dir(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("apm-determinism-{}-{label}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Relative path → contents of every file under `root`.
fn files(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut map = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(root).unwrap().display().to_string();
                map.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    map
}

fn reproduce(threads: usize, label: &str) -> (PathBuf, BTreeMap<String, Vec<u8>>) {
    let dir = scratch_dir(label);
    let argv = [
        "reproduce".to_string(),
        "--out".to_string(),
        dir.display().to_string(),
        "--seed".to_string(),
        "3".to_string(),
        "--threads".to_string(),
        threads.to_string(),
    ];
    let parsed = Reproduce::try_parse_from(argv).unwrap();
    assert_eq!(parsed.args.threads, Some(threads));
    scenario::reproduce(&parsed.args).unwrap();
    let map = files(&dir);
    (dir, map)
}

#[test]
fn apm_reproduce_output_is_byte_identical_across_runs_and_thread_counts() {
    let (dir1, mut one) = reproduce(1, "t1");
    let (dir2a, mut two_a) = reproduce(2, "t2a");
    let (dir2b, mut two_b) = reproduce(2, "t2b");
    // The timings are the one file allowed to differ; each run writes it.
    for (label, map, threads) in [
        ("t1", &mut one, 1),
        ("t2a", &mut two_a, 2),
        ("t2b", &mut two_b, 2),
    ] {
        let timings = map
            .remove(TIMINGS_FILE)
            .unwrap_or_else(|| panic!("{label}: no {TIMINGS_FILE}"));
        let text = String::from_utf8(timings).unwrap();
        assert!(
            text.contains(&format!("on {threads} worker threads")),
            "{label}: {text}"
        );
    }
    // A full report: report.md, every scenario's plots and CSV files.
    assert!(one.len() > 100, "only {} files", one.len());
    let report = String::from_utf8(one["report.md"].clone()).unwrap();
    assert!(report.contains("## `wall` (fig. 9)"), "{report}");
    // Every controller's tracking figures per trial, mean ± CI and ratio;
    // paper-compliant's rmse x is the Fidelity section's (a separate run of
    // the same plant and seed).
    let per_trial = report
        .split("Per trial, as Table I averages")
        .nth(1)
        .expect("the per-trial table");
    let row = per_trial
        .lines()
        .find(|l| l.starts_with("| paper-compliant |"))
        .expect("paper-compliant's row");
    let rmse_x = row.split('|').nth(2).unwrap().trim();
    let (mean_ci, ratio) = rmse_x.split_once(" (").unwrap();
    let fidelity = report
        .lines()
        .find(|l| l.starts_with("| tracking rmse x |"))
        .expect("the Fidelity section's Table I");
    let cells: Vec<&str> = fidelity.split('|').map(str::trim).collect();
    assert_eq!(cells[3], mean_ci, "{row} vs {fidelity}");
    assert_eq!(cells[4], ratio.trim_end_matches(')'), "{row} vs {fidelity}");
    assert!(!report.contains("worker threads"), "{report}");
    assert!(one.keys().any(|k| k.ends_with(".png")));
    assert!(one
        .keys()
        .any(|k| k.starts_with("csv") && k.ends_with(".csv")));
    for (label, other) in [("--threads 2", &two_a), ("--threads 2, again", &two_b)] {
        assert_eq!(
            one.keys().collect::<Vec<_>>(),
            other.keys().collect::<Vec<_>>(),
            "{label}: other files"
        );
        for (name, bytes) in &one {
            assert!(
                &other[name] == bytes,
                "{label}: {name} differs from the --threads 1 run"
            );
        }
    }
    for dir in [dir1, dir2a, dir2b] {
        let _ = std::fs::remove_dir_all(dir);
    }
}
