//! `apm config` and `apm step` contracts, through the library functions the
//! binary calls.

use apm_benches::cli::control::{self, ControllerArgs};
use apm_sim::registry::{self, BuildOptions};

fn args(controller: &str) -> ControllerArgs {
    ControllerArgs {
        controller: controller.to_string(),
        ..ControllerArgs::default()
    }
}

#[test]
fn config_round_trips_unchanged_for_every_controller() {
    for entry in registry::all() {
        let text = entry.default_config_toml().unwrap();
        let again = entry
            .build(&BuildOptions {
                config_toml: Some(text.clone()),
                ..BuildOptions::default()
            })
            .unwrap_or_else(|e| panic!("{}: its own config is refused: {e}", entry.name));
        assert_eq!(
            again.config_toml, text,
            "{}: config changed on the round trip",
            entry.name
        );
    }
}

#[test]
fn config_rejects_an_invalid_value_with_it() {
    let entry = registry::find("paper-compliant").unwrap();
    let text = entry
        .default_config_toml()
        .unwrap()
        .replace("force_estimator_alpha = 0.1", "force_estimator_alpha = 1.5");
    let err = entry
        .build(&BuildOptions {
            config_toml: Some(text),
            ..BuildOptions::default()
        })
        .err()
        .unwrap();
    assert!(err.to_string().contains("1.5"), "{err}");
}

const GOOD: &str = r#"{"dt": 0.01, "state": {"p": [0.1,0,1], "v": [0,0.2,0], "q": [1,0,0,0], "omega": [0,0,0]}, "accel_body": [0,0.5,9.81], "reference": {"p": [0,0,1], "v": [0,0,0], "a": [0,0,0], "yaw": 0}}"#;
const GOOD2: &str = r#"{"dt": 0.01, "state": {"p": [0.1,0.01,1], "v": [0,0.2,0], "q": [1,0,0,0], "omega": [0,0,0]}, "accel_body": [0,0.8,9.7], "reference": {"p": [0,0,1], "v": [0,0,0], "a": [0,0,0], "yaw": 0}, "ee_desired": {"z_e": 0.17, "theta_e": 0.1, "psi_e": -0.1}}"#;

fn run(controller: &str, lines: &[&str]) -> Vec<serde_json::Value> {
    let input = lines.join("\n");
    let mut out = Vec::new();
    control::step(&args(controller), input.as_bytes(), &mut out).unwrap();
    String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn bad_lines_are_rejected_and_change_nothing() {
    let bad = [
        "not json",
        r#"{"dt": 0.01}"#,
        &GOOD.replace("\"dt\": 0.01", "\"dt\": -0.01"),
        &GOOD.replace("\"dt\": 0.01", "\"dt\": 0"),
        &GOOD.replace("[1,0,0,0]", "[2,0,0,0]"),
        &GOOD.replace("[0.1,0,1]", "[1e999,0,1]"),
    ];
    for name in ["paper-compliant", "paper-yaw-k50"] {
        let clean = run(name, &[GOOD, GOOD2]);
        for b in bad {
            let dirty = run(name, &[GOOD, b, GOOD2]);
            assert_eq!(dirty.len(), 3);
            assert_eq!(dirty[1]["status"], "rejected", "{b}");
            assert!(dirty[1]["error"].as_str().is_some_and(|e| !e.is_empty()));
            assert_eq!(dirty[0], clean[0]);
            assert_eq!(dirty[2], clean[1], "{name}: the line after '{b}' differs");
        }
    }
}

#[test]
fn command_fields_are_all_there() {
    let out = run("paper-compliant", &[GOOD]);
    let c = &out[0];
    for key in [
        "status",
        "thrust_n",
        "attitude_rpy",
        "thrust_vector",
        "reference_p",
        "reference_yaw",
        "force_estimate",
        "servo_angles_rad",
        "torque_caps_nm",
    ] {
        assert!(c.get(key).is_some(), "missing {key}");
    }
    // Hover thrust ± the PD's response to the 0.1 m x error and 0.2 m/s y rate.
    let t = c["thrust_n"].as_f64().unwrap();
    assert!((t - 3.53 * 9.81).abs() < 6.0, "{t}");
    assert_eq!(c["servo_angles_rad"].as_array().unwrap().len(), 3);
    assert_eq!(c["torque_caps_nm"][0].as_f64().unwrap(), 0.06);
}

#[test]
fn bench_step_passes_repeat_the_run_step_for_step() {
    use apm_benches::cli::control::{bench_step, BenchArgs};
    let args = BenchArgs {
        json: true,
        steps: 3000,
        controllers: vec!["paper-compliant".into(), "qp-dense".into()],
        passes: 3,
        markdown: false,
        firmware: None,
    };
    let rows = bench_step(&args, &|| 0).unwrap();
    assert_eq!(rows.len(), 2);
    for r in &rows {
        let p = r.repeat.as_ref().expect("repeat figures with --passes 3");
        assert_eq!(p.passes, 3);
        // Deterministic controllers: every pass saw the same statuses and
        // iterations as the first.
        assert!(p.identical, "{}: passes differ", r.controller);
        // A per-step minimum never exceeds the first pass's step, so no
        // order statistic of it does.
        assert!(p.median_ns <= r.median_ns, "{r:?}");
        assert!(p.p99_ns <= r.p99_ns, "{r:?}");
        assert!(p.max_ns <= r.max_ns, "{r:?}");
        assert!(p.max_ns > 0.0 && p.median_ns > 0.0, "{r:?}");
    }
    let dense = &rows[1];
    assert!(dense.median_iterations.is_some() && dense.max_iterations.is_some());
    assert!(rows[0].median_iterations.is_none());
    // One pass: no repeat figures.
    let one = bench_step(
        &BenchArgs {
            passes: 1,
            steps: 100,
            ..args
        },
        &|| 0,
    )
    .unwrap();
    assert!(one.iter().all(|r| r.repeat.is_none()));
}
