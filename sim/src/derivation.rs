//! `apm config --vehicle`: the derived configuration, each number that came
//! from the vehicle with its formula beside it as a TOML comment, so that a
//! porting engineer can see where every figure comes from (the formulas:
//! [`apm_core::design`]).

use crate::registry::Entry;
use apm_core::design::PaperDesign;
use apm_core::vehicle::VehicleDescription;
use std::fmt::Write as _;

/// `(table, key, comment)` for one derived number; the table as the TOML
/// names it without the QP's `paper.` prefix.
type Note = (&'static str, &'static str, String);

/// The figures every controller takes from the vehicle as they are.
fn vehicle_notes(v: &VehicleDescription<f64>) -> Vec<Note> {
    vec![
        ("", "mass_kg", "the vehicle's mass_kg".into()),
        (
            "",
            "nominal_dt_s",
            format!("1 / outer_loop_hz = 1 / {} Hz", v.outer_loop_hz),
        ),
        (
            "thrust",
            "max_tilt_rad",
            "the vehicle's max_tilt_rad".into(),
        ),
        (
            "input_limits",
            "max_specific_force_mps2",
            "the vehicle's accel_full_scale_mps2".into(),
        ),
        (
            "input_limits",
            "max_angular_rate_radps",
            "the vehicle's gyro_full_scale_radps".into(),
        ),
    ]
}

fn paper_notes(v: &VehicleDescription<f64>, d: &PaperDesign<f64>) -> Vec<Note> {
    let m = v.mass_kg;
    let w = d.natural_frequency_radps;
    let z = d.damping_ratio;
    let t_max = v.max_total_thrust_n();
    let a = d.translational_admittance.params;
    let y = d.yaw_admittance.params;
    let f3 = |x: [f64; 3]| format!("{:.4}, {:.4}, {:.4}", x[0], x[1], x[2]);
    vec![
        (
            "position_pd",
            "kp",
            format!("K_p = m ω_n² per axis: m = {m} kg, ω_n = {} rad/s", f3(w)),
        ),
        (
            "position_pd",
            "kd",
            format!("K_d = 2 ζ m ω_n per axis: ζ = {}", f3(z)),
        ),
        (
            "thrust",
            "max_thrust_n",
            format!(
                "f_max × rotor_count × max_thrust_per_rotor_n = {:.4} × {} × {} N",
                d.max_thrust_fraction, v.rotor_count, v.max_thrust_per_rotor_n
            ),
        ),
        (
            "thrust",
            "min_thrust_n",
            format!(
                "f_min × max_thrust_n = {:.6} × {:.4} N",
                d.min_thrust_fraction_of_max,
                d.max_thrust_fraction * t_max
            ),
        ),
        (
            "translational_admittance.params",
            "mass",
            format!("M_v = μ_v m = {:.6} × {m} kg", a.mass_ratio),
        ),
        (
            "translational_admittance.params",
            "damping",
            format!(
                "B_v = 2 ζ_v √(K_v M_v), ζ_v = {} (at the design's K_v = {} N/m)",
                a.damping_ratio, a.stiffness
            ),
        ),
        (
            "yaw_admittance.params",
            "mass",
            format!(
                "M_ψ = μ_ψ I_zz = {:.6} × {} kg·m²",
                y.mass_ratio, v.inertia_kg_m2[2]
            ),
        ),
        (
            "yaw_admittance.params",
            "damping",
            format!(
                "B_ψ = 2 ζ_ψ √(K_ψ M_ψ), ζ_ψ = {:.6} (at the design's K_ψ = {} N·m/rad)",
                y.damping_ratio, y.stiffness
            ),
        ),
    ]
}

/// The baselines' vehicle figures (their formulas: `apm_baselines::design`).
fn baseline_notes(v: &VehicleDescription<f64>) -> Vec<Note> {
    let t_max = v.max_total_thrust_n();
    vec![
        ("", "inertia_kg_m2", "the vehicle's inertia_kg_m2".into()),
        (
            "thrust",
            "max_thrust_n",
            format!(
                "a design fraction of T_max = {} × {} N = {t_max} N",
                v.rotor_count, v.max_thrust_per_rotor_n
            ),
        ),
        (
            "thrust",
            "min_thrust_n",
            format!("a design fraction of T_max = {t_max} N"),
        ),
    ]
}

/// `config_toml` (the entry's derived configuration on `vehicle`) with a
/// header naming the vehicle and each number taken or derived from it with
/// its formula as a trailing comment (the gains' formulas in full for the
/// paper and QP families). The TOML parses back to
/// the same configuration.
pub fn annotate(entry: &Entry, config_toml: &str, vehicle: &VehicleDescription<f64>) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# {}: derived for a {} kg vehicle, {} rotors × {} N, tilt ≤ {} rad, {} Hz outer loop.",
        entry.name,
        vehicle.mass_kg,
        vehicle.rotor_count,
        vehicle.max_thrust_per_rotor_n,
        vehicle.max_tilt_rad,
        vehicle.outer_loop_hz
    );
    let mut notes = vehicle_notes(vehicle);
    notes.extend(match entry.family {
        "paper" | "qp" => paper_notes(vehicle, &PaperDesign::stiff()),
        _ => baseline_notes(vehicle),
    });
    let mut table = String::new();
    for line in config_toml.lines() {
        let trimmed = line.trim();
        if let Some(name) = trimmed.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
            table = name
                .trim_start_matches('[')
                .trim_end_matches(']')
                .to_string();
        }
        let local =
            table
                .strip_prefix("paper.")
                .unwrap_or(if table == "paper" { "" } else { &table });
        let key = trimmed.split_once(" = ").map(|(k, _)| k);
        match key.and_then(|k| notes.iter().find(|(t, n, _)| *t == local && *n == k)) {
            Some((_, _, note)) => {
                let _ = writeln!(out, "{line}  # {note}");
            }
            None => {
                let _ = writeln!(out, "{line}");
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::registry::{self, BuildOptions};
    use apm_core::paper::PaperConfig;
    use apm_core::vehicle::Vehicle;

    #[test]
    fn the_annotated_config_parses_back_and_names_each_formula() {
        let v = Vehicle::Px4Sih.description();
        for name in ["paper-compliant", "qp-dense"] {
            let entry = registry::find(name).unwrap();
            let options = BuildOptions {
                vehicle: Some(v),
                ..BuildOptions::default()
            };
            let built = entry.build(&options).unwrap();
            let text = annotate(entry, &built.config_toml, &v);
            // The comments change nothing: it builds the same controller.
            let again = entry
                .build(&BuildOptions {
                    config_toml: Some(text.clone()),
                    ..options.clone()
                })
                .unwrap();
            assert_eq!(again.config_toml, built.config_toml, "{name}");
            for needle in [
                "kp = ",
                "K_p = m ω_n² per axis: m = 1 kg",
                "K_d = 2 ζ m ω_n",
                "f_max × rotor_count × max_thrust_per_rotor_n = 0.9518 × 4 × 5 N",
                "M_v = μ_v m = 0.283286 × 1 kg",
                "1 / outer_loop_hz = 1 / 100 Hz",
            ] {
                let line = text.lines().find(|l| l.contains(needle));
                assert!(line.is_some(), "{name}: no '{needle}' in\n{text}");
            }
            // The kp line carries the formula and the derived numbers.
            let kp = text.lines().find(|l| l.starts_with("kp = ")).unwrap();
            assert!(kp.contains("# K_p"), "{kp}");
        }
        // On the px4-sih vehicle, K_p scales by 1/3.53 from the paper's.
        let c = PaperConfig::<f64>::for_preset(Vehicle::Px4Sih, &PaperDesign::compliant());
        assert!((c.position_pd.kp[0][0] - 25.0 / 3.53).abs() < 1e-12);
    }

    #[test]
    fn a_minimum_thrust_above_the_vehicles_maximum_is_a_start_error() {
        // px4-cascade's paper config asks 3.46 N at least; the Crazyflie's
        // four rotors give 0.575 N. Derived for the Crazyflie it builds.
        let entry = registry::find("px4-cascade").unwrap();
        let options = BuildOptions {
            vehicle: Some(Vehicle::Crazyflie.description()),
            ..BuildOptions::default()
        };
        let derived = entry.build(&options).unwrap();
        assert!(derived.config_toml.contains("mass_kg = 0.03"));
        let options = BuildOptions {
            config_toml: Some(entry.default_config_toml().unwrap()),
            ..options
        };
        let e = entry.build(&options).err().expect("refused");
        let text = e.to_string();
        assert!(
            text.contains("thrust.min_thrust_n = 3.46") && text.contains("0.575 N"),
            "{text}"
        );
        // The paper law derived for the Crazyflie flies inside it.
        let paper = registry::find("paper-compliant")
            .unwrap()
            .build(&BuildOptions {
                config_toml: None,
                ..options
            })
            .unwrap();
        assert!(paper.config_toml.contains("mass_kg = 0.03"));
    }
}
