//! `apm bench-step --markdown --firmware FILE`, end to end: the table's
//! rows and the firmware's counts from a record written as the firmware
//! writes it, and a bad firmware file refused (exit 2) before any timing.

use apm_core::paper::{PaperConfig, PaperController};
use apm_core::{Controller, Measurements, Setpoint};
use apm_replay::record::{write_step, Metrics};
use std::process::Command;

const APM: &str = env!("CARGO_BIN_EXE_apm");

#[test]
fn the_markdown_table_carries_the_firmware_s_counts() {
    let mut c = PaperController::new(PaperConfig::<f64>::compliant()).unwrap();
    let m = Measurements::at_rest(nalgebra::Vector3::new(0.0, 0.0, 1.0), 9.81);
    let cmd = c.step(&m, &Setpoint::hover(m.state.position_world, 0.0), 0.01);
    let mut text = String::from("frames 3 0000abcd\n");
    for (i, insns) in [30_000u32, 10_000, 20_000].into_iter().enumerate() {
        let metrics = Metrics {
            instructions: Some(insns),
            stack_bytes: Some(3_000 + i as u32),
        };
        write_step(&mut text, "qp-dense", i, metrics, &cmd).unwrap();
    }
    text.push_str("done\n");
    let dir = std::env::temp_dir().join(format!("apm-bench-table-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fw = dir.join("firmware.out");
    std::fs::write(&fw, text).unwrap();
    let out = Command::new(APM)
        .args([
            "bench-step",
            "--steps",
            "300",
            "--passes",
            "2",
            "--controllers",
            "paper-compliant,qp-dense",
            "--markdown",
            "--firmware",
        ])
        .arg(&fw)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 4, "{table}");
    assert!(
        lines[0].contains("per-step minimum over 2 passes"),
        "{table}"
    );
    assert!(lines[1].starts_with("| --- |"), "{table}");
    // paper-compliant: ratio 1, not run by this firmware record.
    assert!(lines[2].starts_with("| paper-compliant |") && lines[2].contains("| 1.00 |"));
    assert!(lines[2].contains("not in the firmware"), "{table}");
    // qp-dense: median, p99 and max of 10k, 20k, 30k (nearest rank), the
    // deepest stack, and no allocation on the host.
    let cells: Vec<&str> = lines[3].split('|').map(str::trim).collect();
    assert_eq!(cells[1], "qp-dense", "{table}");
    assert_eq!(cells[6], "0.000", "{table}");
    assert_eq!(
        &cells[7..11],
        ["20000", "30000", "30000", "3002"],
        "{table}"
    );
    let host: Vec<f64> = cells[2..5].iter().map(|c| c.parse().unwrap()).collect();
    assert!(
        host[0] > 0.0 && host[0] <= host[1] && host[1] <= host[2],
        "{table}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_firmware_file_is_refused_before_the_timing() {
    let out = Command::new(APM)
        .args([
            "bench-step",
            "--markdown",
            "--firmware",
            "/nonexistent/firmware.out",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/firmware.out"), "{err}");
    assert!(!err.contains("bench-step: paper-stiff"), "{err}");
    // --firmware without --markdown is a usage error.
    let out = Command::new(APM)
        .args(["bench-step", "--firmware", "x"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
