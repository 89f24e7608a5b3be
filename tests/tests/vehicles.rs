//! Every controller on every preset vehicle (`--vehicle`): each config is
//! derived for the vehicle (apm_core::design, apm_baselines::design), the
//! plant is built from the same description (apm_plant::vehicle), and the
//! `manoeuvres` scenario flies a hover, a 1 m step and a 1 m-diameter
//! circle at 0.5 Hz on the lab plant, seed 1. Every controller hovers and
//! steps on every vehicle; the porting guide's table of them
//! (docs/src/porting.md, "Every controller on every preset") is this run's
//! (`APM_BLESS=1 cargo test --release -p apm-tests --test vehicles`
//! rewrites it).

use apm_sim::scenarios::manoeuvres::{every_vehicle, vehicle_table_markdown};
use std::path::Path;

const BEGIN: &str = "<!-- BEGIN vehicles: tests/tests/vehicles.rs -->\n";
const END: &str = "<!-- END vehicles -->";

#[test]
fn every_controller_hovers_and_steps_on_every_preset_vehicle_and_the_guide_says_so() {
    let rows = every_vehicle(1, 2).expect("every run builds and flies");
    assert_eq!(rows.len(), 4 * 13);
    let mut failed = Vec::new();
    for r in &rows {
        let what = format!("{} on {}", r.controller, r.vehicle);
        // Two known looser cases, as in the flight-envelope test: paper-soft's
        // K_v = 5 admittance holds the lab plant's constant disturbances
        // 0.1-0.15 m off (it never settles into 0.1 m), and force-pi reads
        // the lab's vibration and drag as contact on the lightest vehicles.
        let soft = r.controller == "paper-soft";
        let (hover_max, final_max) = match r.controller {
            "paper-soft" => (0.2, 0.2),
            "force-pi" => (0.5, 0.1),
            _ => (0.1, 0.1),
        };
        let checks = [
            (!r.crashed, "crashed"),
            (r.metric("hover_rms_m") < hover_max, "hover RMS"),
            (r.metric("step_overshoot_m") < 0.2, "step overshoot"),
            (soft || r.metric("step_settling_s") < 5.0, "step settling"),
            (
                r.metric("step_final_error_m") < final_max,
                "step final error",
            ),
            (r.metric("circle_peak_tilt_rad") < 0.7, "circle tilt"),
        ];
        for (ok, name) in checks {
            if !ok {
                failed.push(format!("{what}: {name}: {:?}", r.metrics));
            }
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
    let table = vehicle_table_markdown(&rows);
    let guide_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/src/porting.md");
    let guide = std::fs::read_to_string(&guide_path).unwrap();
    let (start, end) = (
        guide
            .find(BEGIN)
            .expect("docs/src/porting.md has the vehicle table's markers")
            + BEGIN.len(),
        guide
            .find(END)
            .expect("docs/src/porting.md has the vehicle table's end marker"),
    );
    if std::env::var_os("APM_BLESS").is_some() {
        let text = format!("{}{table}{}", &guide[..start], &guide[end..]);
        std::fs::write(&guide_path, text).unwrap();
        return;
    }
    assert!(
        guide[start..end] == table,
        "docs/src/porting.md's vehicle table is not this run's: APM_BLESS=1 cargo test --release -p apm-tests --test vehicles\n{table}"
    );
}

/// The paper's vehicle with the attitude loop's tilt bandwidth `w` rad/s.
fn with_tilt_bandwidth(w: f64) -> apm_core::vehicle::VehicleDescription<f64> {
    apm_core::vehicle::VehicleDescription {
        tilt_bandwidth_radps: Some(w),
        ..apm_core::vehicle::Vehicle::Paper.description()
    }
}

/// The start warning's rule (apm_core::design::LateralLoop: a first-order
/// tilt lag at ω_a makes the lateral loop unstable for ω_n > 2 ζ ω_a, and
/// it warns above ζ ω_a) against the plant, whose inner loop is retimed to
/// the description's tilt bandwidth. eq. 9's x/y loop is ω_n = 2.661 rad/s
/// at ζ = 0.852: no warning at PX4's 6.5 /s, and the 1 m step settles
/// cleanly; warned at 2.5 /s (stable, poorly damped: overshoot); at
/// 1.4 /s, past the stability bound 2 ζ ω_a = 2.38 rad/s, the step does
/// not settle (the ideal plant, seed 1).
#[test]
fn the_attitude_following_warning_predicts_the_plant() {
    use apm_sim::experiment::ScenarioRequest;
    let entry = apm_sim::registry::find("paper-stiff").unwrap();
    for (w, warned) in [(6.5, false), (2.5, true), (1.4, true)] {
        let vehicle = with_tilt_bandwidth(w);
        let built = entry
            .build(&apm_sim::registry::BuildOptions {
                vehicle: Some(vehicle),
                ..Default::default()
            })
            .unwrap();
        assert_eq!(
            !built.warnings.is_empty(),
            warned,
            "ω_a {w}: {:?}",
            built.warnings
        );
        if warned {
            assert_eq!(built.warnings.len(), 2, "x and y");
            assert!(built.warnings[0].contains(&format!(
                "natural frequency 2.661 rad/s (damping ratio 0.852) is above the {:.3} rad/s",
                0.851_594_072_659_759_2 * w
            )));
        }
        let mut request = ScenarioRequest::new("manoeuvres", "paper-stiff");
        request.vehicle = Some(vehicle);
        request.realism = apm_plant::Realism::Ideal;
        let outcome = request.run().unwrap();
        let m = |k: &str| outcome.metric(k).unwrap();
        let (overshoot, settled) = (m("step_overshoot_m"), m("step_final_error_m") < 0.05);
        match w {
            6.5 => assert!(overshoot < 0.05 && settled, "ω_a {w}: {overshoot} m"),
            2.5 => assert!(overshoot > 0.2, "ω_a {w}: {overshoot} m"),
            _ => assert!(outcome.crash.is_some() || !settled, "ω_a {w}: settled"),
        }
    }
}

/// No derived configuration warns on a preset vehicle: every controller's
/// lateral loop is inside what PX4's default attitude loop follows.
#[test]
fn no_derived_configuration_warns_on_a_preset_vehicle() {
    for v in apm_core::vehicle::Vehicle::ALL {
        for entry in apm_sim::registry::all() {
            let built = entry
                .build(&apm_sim::registry::BuildOptions {
                    vehicle: Some(v.description()),
                    ..Default::default()
                })
                .unwrap();
            assert!(
                built.warnings.is_empty(),
                "{} on {v}: {:?}",
                entry.name,
                built.warnings
            );
        }
    }
}
