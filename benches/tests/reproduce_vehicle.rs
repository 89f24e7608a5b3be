//! `apm reproduce --vehicle`: the paper's experiments on another vehicle,
//! every controller derived for it and the plant built from it. The
//! report says which vehicle, leaves out the fidelity section (the paper's
//! own figures against its vehicle), and the admittance, whose stiffness
//! stays absolute across vehicles, gives the same compliance 1 / K_v on
//! PX4's 1 kg SIH quadrotor as on the paper's 3.53 kg vehicle.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn apm(args: &[&str]) -> Output {
    Command::new(APM).args(args).output().expect("apm runs")
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "apm-reproduce-vehicle-{name}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The number in column `column` of the row of `controller` (its label
/// starting the row) in the first table of `report` that has the column.
fn cell(report: &str, column: &str, controller: &str) -> f64 {
    let mut index = None;
    for line in report.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        if let Some(i) = cells.iter().position(|c| *c == column) {
            index = Some(i);
            continue;
        }
        if let (Some(i), Some(label)) = (index, cells.get(1)) {
            if label.split(' ').next() == Some(controller) {
                return cells[i].parse().unwrap_or_else(|_| panic!("{line}"));
            }
        }
    }
    panic!("no {column} for {controller}");
}

fn reproduce(dir: &Path, vehicle: Option<&str>, threads: &str) -> String {
    let mut args = vec![
        "reproduce",
        "--only",
        "string-pull,faults",
        "--threads",
        threads,
    ];
    let out = dir.display().to_string();
    args.extend(["--out", &out]);
    args.extend(vehicle.iter().flat_map(|v| ["--vehicle", *v]));
    let run = apm(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    std::fs::read_to_string(dir.join("report.md")).unwrap()
}

#[test]
fn reproduce_flies_the_experiments_on_the_vehicle_given() {
    let (a, b, paper) = (out_dir("a"), out_dir("b"), out_dir("paper"));
    let report = reproduce(&a, Some("px4-sih"), "2");
    assert!(
        report
            .contains("**Vehicle: `px4-sih`** (1 kg, 4 rotors × 5 N), not the paper's 3.53 kg one"),
        "{}",
        &report[..400]
    );
    assert!(report.contains("| paper-compliant [vehicle px4-sih] |"));
    assert!(!report.contains("## Fidelity"));
    // Byte-identical on one thread.
    assert_eq!(reproduce(&b, Some("px4-sih"), "1"), report);
    // The paper's own run names no vehicle.
    let paper_report = reproduce(&paper, None, "2");
    assert!(!paper_report.contains("**Vehicle:"));
    // eq. 10's compliance 1 / K_v (K_v = 25 N/m) on either vehicle, within
    // 10 %; the stiff base has none. The displacement under the same 3 N
    // pull differs: the position loop is derived for each mass.
    for r in [&report, &paper_report] {
        let c = cell(r, "reference_compliance_m_per_n", "paper-compliant");
        assert!((c * 25.0 - 1.0).abs() < 0.1, "compliance {c} m/N");
        assert_eq!(cell(r, "reference_compliance_m_per_n", "paper-stiff"), 0.0);
    }
    let d = |r: &str| cell(r, "steady_displacement_y_m", "paper-stiff");
    assert!((d(&report) - d(&paper_report)).abs() > 1e-3);
    // The fault table flies the vehicle too.
    let faults = std::fs::read_to_string(a.join("faults.jsonl")).unwrap();
    assert_eq!(faults.lines().count(), 91);
    for d in [a, b, paper] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn an_unknown_vehicle_is_refused_before_anything_runs() {
    let dir = out_dir("bad");
    let out = dir.display().to_string();
    let run = apm(&["reproduce", "--vehicle", "nope", "--out", &out]);
    assert_eq!(run.status.code(), Some(2));
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(
        e.starts_with("apm: error: --vehicle nope: no preset of that name"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(!dir.exists());
}
