//! The independent oracle: `tests/oracle/generate.py` poses the same
//! programs in CasADi (exact cones with `nlpsol` ipopt, polyhedral cones
//! with `qpsol` daqp) from the seeded cases in `tests/oracle/cases.json` and
//! writes `tests/oracle/fixture.json`; this test solves the same cases with
//! the crate's Clarabel (exact and polyhedral) and OSQP back ends and
//! compares (each point polished on its active set, as the controller
//! does): Clarabel exact to 1e-5 of ipopt, Clarabel polyhedral to 1e-6 and
//! OSQP to 1e-4 of daqp, in the solvers' variables. CI regenerates the fixture before `cargo test`, so the
//! comparison runs against a live CasADi; without Python the committed
//! fixture is used.
//!
//! The cases are generated here, deterministically; `cases_are_current`
//! fails when the committed file differs from what this code generates
//! (regenerate with `APM_WRITE_ORACLE_CASES=1 cargo test --release -p
//! apm-tests --test qp_oracle`, then run the script).

#[path = "qp_support.rs"]
#[allow(unused)]
mod support;

use apm_core::kinematics::{ArmPose, Geometry};
use apm_core::paper::PaperConfig;
use apm_qp_admittance::linearise::{linearise, TipLoad};
use apm_qp_admittance::solver::{
    Backend, ClarabelBackend, DenseBackend, DenseSettings, OsqpBackend,
};
use apm_qp_admittance::{
    ClarabelSettings, ConeModel, OsqpSettings, Program, ProgramSpec, QpConfig, StepData,
};
use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Value};
use std::path::PathBuf;
use support::*;

const CASES: usize = 120;

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("oracle")
}

fn fnv1a64(data: &[u8]) -> String {
    let mut h: u64 = 0xCBF2_9CE4_8422_2325;
    for &b in data {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01B3);
    }
    format!("{h:016x}")
}

fn spec() -> ProgramSpec {
    let (spec, _) = QpConfig::clarabel(PaperConfig::compliant())
        .validate()
        .unwrap();
    spec
}

/// The seeded cases: previous poses over the interior, loads from none to
/// 12 N, nominal thrusts and desired poses inside and well outside the limits.
fn cases() -> Vec<StepData> {
    let s = spec();
    let cfg = QpConfig::clarabel(PaperConfig::compliant());
    let g = Geometry::new(cfg.paper.manipulator.geometry).unwrap();
    let mut rng = Rng(0x5EED_0A11);
    let mut out = Vec::new();
    while out.len() < CASES {
        let qp = interior_pose(&mut rng, &g);
        let load = match rng.next_u64() % 3 {
            0 => TipLoad::None,
            _ => TipLoad::TipForceManipulator(rng.vec(12.0)),
        };
        let Ok(arm) = linearise(&g, &ArmPose::from_vector(&qp), &load) else {
            continue;
        };
        let lh = s.thrust_scale_n;
        let spread = if rng.next_u64().is_multiple_of(2) {
            0.2
        } else {
            1.5
        };
        let lam = Vector3::new(
            rng.range(-spread, spread),
            rng.range(-spread, spread),
            rng.range(0.5, 1.0 + spread),
        ) * lh;
        let qd = qp
            + Vector3::new(
                rng.range(-0.05, 0.05),
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
            );
        let frac = rng.range(0.2, 1.0);
        out.push(StepData {
            thrust_nominal_n: lam,
            pose_desired: qd,
            max_step: Vector3::from(cfg.program.max_rate) * cfg.paper.nominal_dt_s * frac,
            arm,
        });
    }
    out
}

fn rows(m: &Matrix3<f64>) -> Value {
    json!([
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]]
    ])
}

fn v3(v: &Vector3<f64>) -> Value {
    json!([v[0], v[1], v[2]])
}

fn cases_json() -> String {
    let cases: Vec<Value> = cases()
        .iter()
        .map(|d| {
            json!({
                "thrust_nominal_n": v3(&d.thrust_nominal_n),
                "pose_desired": v3(&d.pose_desired),
                "max_step": v3(&d.max_step),
                "pose_previous": v3(&d.arm.pose),
                "servo_angles_rad": v3(&d.arm.servo_angles_rad),
                "servo_jacobian": rows(&d.arm.servo_jacobian),
                "closure": v3(&d.arm.closure),
                "closure_gradient": rows(&d.arm.closure_gradient),
                "torque_nm": v3(&d.arm.torque_nm),
                "torque_jacobian": rows(&d.arm.torque_jacobian),
                "torque_valid": d.arm.torque_valid,
            })
        })
        .collect();
    let doc = json!({
        "about": "seeded cases of the apm-qp-admittance program; written by tests/tests/qp_oracle.rs, solved by tests/oracle/generate.py",
        "spec": serde_json::to_value(spec()).unwrap(),
        "cases": cases,
    });
    serde_json::to_string_pretty(&doc).unwrap() + "\n"
}

#[test]
fn cases_are_current() {
    let path = dir().join("cases.json");
    let want = cases_json();
    if std::env::var_os("APM_WRITE_ORACLE_CASES").is_some() {
        std::fs::write(&path, &want).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let have = std::fs::read_to_string(&path).expect("tests/oracle/cases.json is committed");
    let (a, b): (Value, Value) = (
        serde_json::from_str(&have).unwrap(),
        serde_json::from_str(&want).unwrap(),
    );
    assert!(a == b, "tests/oracle/cases.json is stale: regenerate it (module doc) and rerun tests/oracle/generate.py");
}

fn get3(v: &Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

#[test]
fn clarabel_and_osqp_match_the_casadi_fixture() {
    let raw = std::fs::read(dir().join("cases.json")).unwrap();
    let fixture: Value = serde_json::from_slice(
        &std::fs::read(dir().join("fixture.json")).expect("fixture.json is committed"),
    )
    .unwrap();
    assert_eq!(
        fixture["cases_fnv1a64"].as_str().unwrap(),
        fnv1a64(&raw),
        "fixture.json was made from other cases: rerun generate.py"
    );
    let solutions = fixture["solutions"].as_array().unwrap();
    let cases = cases();
    assert_eq!(solutions.len(), cases.len());
    let base = spec();
    let mut exact = Program::new(base);
    let mut poly = Program::new(ProgramSpec {
        model: ConeModel::Polyhedral,
        ..base
    });
    exact.update(&cases[0]).unwrap();
    poly.update(&cases[0]).unwrap();
    let mut cl_exact = ClarabelBackend::new(&exact, &ClarabelSettings::default()).unwrap();
    let mut cl_poly = ClarabelBackend::new(
        &poly,
        &ClarabelSettings {
            cones: ConeModel::Polyhedral,
            ..Default::default()
        },
    )
    .unwrap();
    let mut osqp = OsqpBackend::new(&poly, &OsqpSettings::default()).unwrap();
    let mut worst = [0.0f64; 3];
    for (k, (d, sol)) in cases.iter().zip(solutions).enumerate() {
        for m in ["exact", "polyhedral"] {
            assert!(
                sol[m]["success"].as_bool().unwrap(),
                "case {k}: CasADi {m} did not succeed: {}",
                sol[m]["status"]
            );
        }
        let scaled = |p: &Program, s: &Value| {
            p.scale(
                &get3(&s["thrust_n"]),
                &get3(&s["pose"]),
                &get3(&s["slack_nm"]),
            )
        };
        exact.update(d).unwrap();
        poly.update(d).unwrap();
        let mut x = [0.0; 9];
        let cmp =
            |x: &[f64; 9], o: &[f64; 9]| (0..9).map(|i| (x[i] - o[i]).abs()).fold(0.0, f64::max);
        cl_exact.solve_polished(&mut exact, &mut x, 1e-6).unwrap();
        let o = scaled(&exact, &sol["exact"]);
        let e0 = cmp(&x, &o);
        cl_poly.solve_polished(&mut poly, &mut x, 1e-6).unwrap();
        let o = scaled(&poly, &sol["polyhedral"]);
        let e1 = cmp(&x, &o);
        osqp.solve_polished(&mut poly, &mut x, 1e-6).unwrap();
        let e2 = cmp(&x, &o);
        for (w, e) in worst.iter_mut().zip([e0, e1, e2]) {
            *w = w.max(e);
        }
        // On a cone's boundary both interior points stop at their own accuracy.
        assert!(e0 <= 1e-5, "case {k}: Clarabel (exact) vs ipopt: {e0:e}");
        assert!(
            e1 <= 1e-6,
            "case {k}: Clarabel (polyhedral) vs daqp: {e1:e}"
        );
        assert!(e2 <= 1e-4, "case {k}: OSQP vs daqp: {e2:e}");
    }
    eprintln!(
        "largest scaled gaps to CasADi: Clarabel exact {:e}, Clarabel polyhedral {:e}, OSQP {:e}",
        worst[0], worst[1], worst[2]
    );
}

/// The dense solver (exact cones) on the same cases: to ipopt within 1e-6
/// (measured 7e-8, ipopt's own accuracy on a cone; Clarabel is held to
/// 1e-5), every point with a KKT residual <= 1e-10.
#[test]
fn dense_matches_the_casadi_fixture() {
    let fixture: Value = serde_json::from_slice(
        &std::fs::read(dir().join("fixture.json")).expect("fixture.json is committed"),
    )
    .unwrap();
    let solutions = fixture["solutions"].as_array().unwrap();
    let cases = cases();
    assert_eq!(solutions.len(), cases.len());
    let mut exact = Program::new(spec());
    exact.update(&cases[0]).unwrap();
    let mut dense = DenseBackend::<f64>::new(&exact, &DenseSettings::default()).unwrap();
    let mut worst = 0.0f64;
    let mut worst_kkt = 0.0f64;
    for (k, (d, sol)) in cases.iter().zip(solutions).enumerate() {
        exact.update(d).unwrap();
        let mut x = [0.0; 9];
        dense
            .solve_blocks(&exact, &mut x, apm_qp_admittance::Blocks::BOTH)
            .unwrap_or_else(|f| panic!("case {k}: dense failed: {f}"));
        let (rt, ra) = dense.last_kkt_residuals();
        worst_kkt = worst_kkt.max(rt).max(ra);
        let s = &sol["exact"];
        let o = exact.scale(
            &get3(&s["thrust_n"]),
            &get3(&s["pose"]),
            &get3(&s["slack_nm"]),
        );
        let e = (0..9).map(|i| (x[i] - o[i]).abs()).fold(0.0, f64::max);
        worst = worst.max(e);
        assert!(e <= 1e-6, "case {k}: dense vs ipopt: {e:e}");
    }
    eprintln!("dense: largest scaled gap to ipopt {worst:e}, largest KKT residual {worst_kkt:e}");
    assert!(worst_kkt <= 1e-10);
}
