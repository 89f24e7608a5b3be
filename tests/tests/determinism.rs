//! Same seed, same bytes: the simulator's records, `apm scenario --json` and
//! every deterministic file of `apm reproduce` (everything but
//! `timings.md`), across runs and across `--threads 1` and `--threads 2`
//! (the latter against the golden digests of a two-thread run).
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
            set: Vec::new(),
            base: None,
            arm: None,
            vehicle: None,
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
        "1".to_string(),
        "--threads".to_string(),
        threads.to_string(),
    ];
    let parsed = Reproduce::try_parse_from(argv).unwrap();
    assert_eq!(parsed.args.threads, Some(threads));
    scenario::reproduce(&parsed.args).unwrap();
    let map = files(&dir);
    (dir, map)
}

/// `sha256sum`'s digest of every file `files` holds, keyed as
/// `scripts/golden` names them (`./` and the path in the report directory).
fn sha256_of(dir: &Path, files: &BTreeMap<String, Vec<u8>>) -> BTreeMap<String, String> {
    let names: Vec<String> = files.keys().map(|k| format!("./{k}")).collect();
    let out = std::process::Command::new("sha256sum")
        .args(&names)
        .current_dir(dir)
        .output()
        .expect("sha256sum runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| l.split_once("  "))
        .map(|(h, n)| (n.to_string(), h.to_string()))
        .collect()
}

/// The committed digests of `apm reproduce --seed 1 --threads 2`
/// (benches/tests/golden/reproduce.sha256, `scripts/golden`'s output),
/// report files only.
fn golden_report_digests() -> BTreeMap<String, String> {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../benches/tests/golden/reproduce.sha256");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter_map(|l| l.split_once("  "))
        .filter(|(_, n)| n.starts_with("./"))
        .map(|(h, n)| (n.to_string(), h.to_string()))
        .collect()
}

/// One run on one worker thread against the golden digests, which
/// `scripts/golden` takes from a run on two (the golden test,
/// benches/tests/golden.rs, repeats that run): same bytes across runs and
/// across thread counts, without running the report three times here.
#[test]
fn apm_reproduce_output_is_byte_identical_across_runs_and_thread_counts() {
    let (dir1, mut one) = reproduce(1, "t1");
    let timings = one
        .remove(TIMINGS_FILE)
        .unwrap_or_else(|| panic!("no {TIMINGS_FILE}"));
    let text = String::from_utf8(timings).unwrap();
    assert!(text.contains("on 1 worker threads"), "{text}");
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
    let now = sha256_of(&dir1, &one);
    let golden = golden_report_digests();
    assert_eq!(
        now.keys().collect::<Vec<_>>(),
        golden.keys().collect::<Vec<_>>(),
        "--threads 1 wrote other files than the golden --threads 2 run"
    );
    let differ: Vec<&String> = golden
        .iter()
        .filter(|(name, h)| now.get(*name) != Some(h))
        .map(|(name, _)| name)
        .collect();
    assert!(
        differ.is_empty(),
        "--threads 1 differs from the golden --threads 2 run in {differ:?} \
         (if the golden file is stale, the golden test says so too)"
    );
    let _ = std::fs::remove_dir_all(dir1);
}
