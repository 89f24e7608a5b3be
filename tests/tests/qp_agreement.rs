//! Clarabel and OSQP agree on the polyhedral program: 2,000 random steps
//! (previous poses over the workspace, tip loads up to 15 N, nominal thrusts
//! and desired poses well outside the limits, rate steps from 0 to the
//! nominal one), each posed once and solved by both back ends; OSQP is
//! warm-started from the previous case, as in the controller, and both
//! points are polished on their active sets, as in the controller (OSQP's
//! unpolishable points solved again with OSQP's own polish, the
//! controller's `polish_retry`: `solve_polished`). They
//! agree to 1e-4 in the solvers' variables, and Clarabel's satisfies the
//! program's rows to 1e-4 (the controller's verify tolerance). An OSQP point
//! that fails that check is one the controller would not pass on (it falls
//! back): those are counted and must stay under 2 %.

#[path = "qp_support.rs"]
#[allow(unused)]
mod support;

use apm_core::kinematics::ArmPose;
use apm_core::paper::PaperConfig;
use apm_qp_admittance::linearise::{linearise, TipLoad};
use apm_qp_admittance::solver::{Backend, ClarabelBackend, OsqpBackend};
use apm_qp_admittance::{ClarabelSettings, ConeModel, OsqpSettings, Program, QpConfig, StepData};
use nalgebra::Vector3;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use support::*;

#[test]
fn clarabel_and_osqp_agree_on_the_polyhedral_program() {
    let cfg = QpConfig::osqp(PaperConfig::compliant());
    let (spec, _) = cfg.validate().unwrap();
    assert_eq!(spec.model, ConeModel::Polyhedral);
    let geometry = apm_core::kinematics::Geometry::new(cfg.paper.manipulator.geometry).unwrap();
    let lh = spec.thrust_scale_n;
    let data =
        |seed: u64, lam: [f64; 3], qd: [f64; 3], f: [f64; 3], frac: f64| -> Option<StepData> {
            let mut rng = Rng(seed);
            let qp = interior_pose(&mut rng, &geometry);
            let load = if f[0] > 0.0 {
                TipLoad::TipForceManipulator(Vector3::from(f))
            } else {
                TipLoad::None
            };
            let arm = linearise(&geometry, &ArmPose::from_vector(&qp), &load).ok()?;
            Some(StepData {
                thrust_nominal_n: Vector3::new(lam[0] * lh, lam[1] * lh, lam[2] * lh),
                pose_desired: qp + Vector3::from(qd),
                max_step: Vector3::from(cfg.program.max_rate) * cfg.paper.nominal_dt_s * frac,
                arm,
            })
        };
    let mut program = Program::new(spec);
    program
        .update(&data(1, [0.0, 0.0, 1.0], [0.0; 3], [-1.0, 0.0, 0.0], 1.0).unwrap())
        .unwrap();
    let clarabel = ClarabelBackend::new(
        &program,
        &ClarabelSettings {
            cones: ConeModel::Polyhedral,
            ..Default::default()
        },
    )
    .unwrap();
    let osqp = OsqpBackend::new(&program, &OsqpSettings::default()).unwrap();
    let cell = std::cell::RefCell::new((program, clarabel, osqp, 0.0f64));
    let unverified = std::cell::RefCell::new(0u64);
    let strategy = (
        any::<u64>(),
        [-1.5f64..1.5, -1.5f64..1.5, -0.5f64..3.0],
        [-0.06f64..0.06, -0.6f64..0.6, -0.6f64..0.6],
        [-15.0f64..15.0, -15.0f64..15.0, -15.0f64..15.0],
        0.0f64..1.0,
    );
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 2000,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let result = runner.run(&strategy, |(seed, lam, qd, f, frac)| {
        let Some(d) = data(seed, lam, qd, f, frac) else {
            return Err(TestCaseError::reject("linearisation"));
        };
        let mut guard = cell.borrow_mut();
        let (program, clarabel, osqp, worst) = &mut *guard;
        program
            .update(&d)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        let mut xc = [0.0; 9];
        let mut xo = [0.0; 9];
        // As the controller does: solve, polish each point on its active set
        // (OSQP: with its second chance when the polish finds none).
        clarabel
            .solve_polished(program, &mut xc, 1e-6)
            .map_err(|e| TestCaseError::fail(format!("clarabel: {e}")))?;
        osqp.solve_polished(program, &mut xo, 1e-6)
            .map_err(|e| TestCaseError::fail(format!("osqp: {e}")))?;
        let ec = program.evaluate(&xc, 1e-6);
        let eo = program.evaluate(&xo, 1e-6);
        prop_assert!(
            ec.max_violation <= 1e-4,
            "Clarabel violation {}",
            ec.max_violation
        );
        if eo.max_violation > 1e-4 {
            // The controller would not pass this OSQP point on (it falls back).
            *unverified.borrow_mut() += 1;
            return Ok(());
        }
        let gap = (0..9).map(|i| (xc[i] - xo[i]).abs()).fold(0.0, f64::max);
        *worst = worst.max(gap);
        let f = |x: &[f64; 9]| (0..3).map(|i| (x[i] + program.q()[i]).powi(2)).sum::<f64>();
        prop_assert!(
            gap <= 1e-4,
            "clarabel {xc:?}\nosqp     {xo:?}\nthrust objective {} vs {}, violation {} vs {}",
            f(&xc),
            f(&xo),
            ec.max_violation,
            eo.max_violation
        );
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    let unverified = *unverified.borrow();
    eprintln!("largest gap between Clarabel and OSQP: {:e}; OSQP points failing verification: {unverified} of 2000", cell.borrow().3);
    assert!(
        unverified <= 40,
        "{unverified} OSQP points would have sent the controller to its fallback"
    );
}
