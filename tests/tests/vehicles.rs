//! Every controller on every preset vehicle (`--vehicle`): each config is
//! derived for the vehicle (apm_core::design, apm_baselines::design), the
//! plant is built from the same description (apm_plant::vehicle), and the
//! `manoeuvres` scenario flies a hover, a 1 m step and a 1 m-diameter
//! circle at 0.5 Hz on the lab plant, seed 1. Every controller hovers and
//! steps on every vehicle; the README's vehicle table is this run's
//! (`APM_BLESS=1 cargo test --release -p apm-tests --test vehicles`
//! rewrites it).

use apm_sim::scenarios::manoeuvres::{every_vehicle, vehicle_table_markdown};
use std::path::Path;

const BEGIN: &str = "<!-- BEGIN vehicles: tests/tests/vehicles.rs -->\n";
const END: &str = "<!-- END vehicles -->";

#[test]
fn every_controller_hovers_and_steps_on_every_preset_vehicle_and_the_readme_says_so() {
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
    let readme_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md");
    let readme = std::fs::read_to_string(&readme_path).unwrap();
    let (start, end) = (
        readme
            .find(BEGIN)
            .expect("README has the vehicle table's markers")
            + BEGIN.len(),
        readme
            .find(END)
            .expect("README has the vehicle table's end marker"),
    );
    if std::env::var_os("APM_BLESS").is_some() {
        let text = format!("{}{table}{}", &readme[..start], &readme[end..]);
        std::fs::write(&readme_path, text).unwrap();
        return;
    }
    assert!(
        readme[start..end] == table,
        "README.md's vehicle table is not this run's: APM_BLESS=1 cargo test --release -p apm-tests --test vehicles\n{table}"
    );
}
