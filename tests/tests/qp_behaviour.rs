//! Behaviour of the QP controllers by name: the configuration refuses what
//! it must (with the offending value), the fallback is the saturated
//! analytic command and is counted, the tip load has the right sign, the
//! linearisation error bounds hold for random steps, the polyhedral cones
//! lie inside the exact ones, and the registry builds both controllers and
//! round-trips their TOML.

#[path = "qp_support.rs"]
#[allow(unused)]
mod support;

use apm_core::kinematics::{ArmPose, Geometry, GeometryConfig, Preset};
use apm_core::paper::PaperConfig;
use apm_core::{Controller, Measurements, Setpoint, Status};
use apm_qp_admittance::linearise::{linearise, TipLoad};
use apm_qp_admittance::{
    ConeModel, Program, QpConfig, QpConfigError, QpController, SolveFailure, SolverConfig,
};
use apm_sim::registry::{self, BuildOptions, Compliance};
use nalgebra::Vector3;
use support::*;

#[test]
fn config_refuses_thrust_limits_looser_than_the_decomposition() {
    let mut c = QpConfig::clarabel(PaperConfig::compliant());
    c.program.thrust.max_tilt_rad = c.paper.thrust.max_tilt_rad + 0.01;
    match QpController::new(c).unwrap_err() {
        QpConfigError::ThrustOutsideDecomposition { field, qp, paper } => {
            assert_eq!(field, "max_tilt_rad");
            assert_eq!(qp, c.program.thrust.max_tilt_rad);
            assert_eq!(paper, c.paper.thrust.max_tilt_rad);
        }
        e => panic!("unexpected {e}"),
    }
}

#[test]
fn config_refuses_a_box_that_crosses_a_singularity() {
    // KINEMATICS.md: r 0.04, b 0.05, l 0.08, L 0.16 m changes the sign of det G_x inside the box.
    let mut c = QpConfig::clarabel(PaperConfig::compliant());
    c.paper.manipulator.geometry = GeometryConfig::singularity_crossing();
    let g = Geometry::new(c.paper.manipulator.geometry).unwrap();
    if !g.is_reachable(&c.paper.manipulator.default_pose) {
        c.paper.manipulator.default_pose = ArmPose::new(0.15, 0.0, 0.0);
    }
    match QpController::new(c) {
        Err(QpConfigError::SingularWorkspace {
            det_positive,
            det_negative,
            ..
        }) => {
            assert!(
                det_positive > 0 && det_negative > 0,
                "{det_positive} {det_negative}"
            );
        }
        Err(QpConfigError::Paper(_)) => panic!("the paper config should accept this geometry"),
        other => panic!("expected SingularWorkspace, got {:?}", other.map(|_| ())),
    }
    // The default geometry's box is accepted.
    assert!(QpController::new(QpConfig::clarabel(PaperConfig::compliant())).is_ok());
}

#[test]
fn config_errors_carry_the_value() {
    let base = QpConfig::osqp(PaperConfig::compliant());
    let mut c = base;
    c.program.pose_weight[1][1] = -1.0;
    assert!(matches!(
        QpController::new(c).unwrap_err(),
        QpConfigError::WeightNotPositiveDefinite { which: "pose_weight", min_eigenvalue } if min_eigenvalue == -1.0
    ));
    let mut c = base;
    c.program.max_rate[2] = 0.0;
    assert_eq!(
        QpController::new(c).unwrap_err(),
        QpConfigError::Rate {
            axis: 2,
            value: 0.0
        }
    );
    let mut c = base;
    c.program.servo_margin_rad = 1e-4;
    assert!(
        matches!(QpController::new(c).unwrap_err(), QpConfigError::ServoMargin { value, bound } if value == 1e-4 && bound > 1e-4)
    );
    let mut c = base;
    c.program.facets = 2;
    assert_eq!(
        QpController::new(c).unwrap_err(),
        QpConfigError::Count {
            field: "facets",
            value: 2
        }
    );
    let mut c = base;
    c.paper.manipulator.default_pose = ArmPose::new(0.125, 0.0, 0.0);
    assert!(matches!(
        QpController::new(c).unwrap_err(),
        QpConfigError::DefaultPoseOutsideBox { .. } | QpConfigError::Paper(_)
    ));
}

#[test]
fn a_solver_failure_sends_the_saturated_command_and_is_counted() {
    let mut c = QpConfig::clarabel(PaperConfig::compliant());
    c.program.always_solve = true;
    if let SolverConfig::Clarabel(s) = &mut c.solver {
        s.max_iter = 1;
    }
    let mut ctrl = QpController::new(c).unwrap();
    // Far from the setpoint: Λ_nom beyond the tilt limit; the arm asked past its box.
    let m = Measurements::at_rest(Vector3::new(3.0, 0.0, 1.0), 9.81);
    let mut sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
    sp.ee_desired = Some(ArmPose::new(0.3, 1.2, 0.0));
    let cmd = ctrl.step(&m, &sp, 0.01).unwrap();
    assert_eq!(cmd.status, Status::Fallback);
    assert_eq!(
        ctrl.last_trace().unwrap().failure,
        Some(SolveFailure::IterationLimit)
    );
    assert_eq!(ctrl.stats().fallbacks, 1);
    assert_eq!(
        ctrl.stats().failures[SolveFailure::IterationLimit.index()],
        1
    );
    let t = c.program.thrust;
    let lam = cmd.thrust_vector_world;
    let tilt = lam.xy().norm().atan2(lam.z);
    assert!((tilt - t.max_tilt_rad).abs() < 1e-9, "tilt {tilt}");
    assert!(cmd
        .active
        .contains(apm_core::interface::ActiveSet::THRUST_TILT));
    // The arm moved one rate step towards the clamped target, inside the box.
    let prev = ArmPose::<f64>::workspace_centre();
    let step = c.program.max_rate[1] * 0.01;
    assert!((cmd.arm_pose.theta_e - (prev.theta_e + step)).abs() < 1e-12);
    assert!((cmd.arm_pose.z_e - (prev.z_e + c.program.max_rate[0] * 0.01)).abs() < 1e-12);
}

#[test]
fn a_wall_ahead_compresses_the_arm() {
    // Level base pushing a wall ahead (+x, the arm's direction): the wall
    // pushes back, f̃_e = (−F, 0, 0). The tip must deliver +F along z_M (out
    // of the arm), so the generalised force on z_e is positive and the
    // torques are those that hold an outward push.
    let g = Geometry::preset(Preset::Default);
    let r = nalgebra::Matrix3::identity();
    let load = expected_load(&g, &r, &Vector3::new(-5.0, 0.0, 0.0), 1.0);
    let TipLoad::TipForceManipulator(f) = load else {
        panic!("5 N is above the threshold")
    };
    assert!((f - Vector3::new(0.0, 0.0, 5.0)).norm() < 1e-12, "{f}");
    let pose = ArmPose::<f64>::workspace_centre();
    let generalised = g.tip_jacobian(&pose).transpose() * f;
    assert!(generalised[0] > 4.9, "{generalised}");
    // And the controller linearises the same load.
    let mut c = controller(PaperConfig::compliant(), false, true);
    let mass = c.config().paper.mass_kg;
    let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
    let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
    let mut thrust = mass * 9.81;
    for _ in 0..200 {
        m.specific_force_body = (Vector3::z() * thrust + Vector3::new(-5.0, 0.0, 0.0)) / mass;
        thrust = c.step(&m, &sp, 0.01).unwrap().thrust_n;
    }
    let lin = linearise(
        &g,
        &ArmPose::from_vector(&c.paper().manipulator().last_pose().to_vector()),
        &TipLoad::TipForceManipulator(f),
    )
    .unwrap();
    let tau_expected = Vector3::from(
        g.servo_torques_for_tip_force(&ArmPose::from_vector(&lin.pose), &f)
            .unwrap(),
    );
    assert!((lin.torque_nm - tau_expected).norm() < 1e-12);
    // 5 N outward far exceeds the compliant caps: the torque rows bind.
    assert!(c.stats().active_steps[4] > 0, "{:?}", c.stats());
}

#[test]
fn linearisation_bounds_hold_for_random_steps() {
    let c = controller(PaperConfig::compliant(), false, false);
    let b = *c.linearisation_bounds();
    eprintln!("linearisation bounds: {b:?}");
    let g = *c.paper().manipulator().geometry();
    let p = &c.config().program;
    let step = Vector3::from(p.max_rate) * c.config().paper.nominal_dt_s;
    let mut rng = Rng(3);
    let mut worst = (0.0f64, 0.0f64);
    for _ in 0..2000 {
        let qp = interior_pose(&mut rng, &g);
        let d = Vector3::new(
            rng.range(-1.0, 1.0) * step[0],
            rng.range(-1.0, 1.0) * step[1],
            rng.range(-1.0, 1.0) * step[2],
        );
        let lin = lin_fd(&g, &qp, &TipLoad::None).unwrap();
        let q = qp + d;
        let true_kappa = closure_fd(&g, &q);
        let e_k = (true_kappa - lin.kappa - lin.dkappa * d).amax();
        let theta = Vector3::from(
            g.inverse(&ArmPose::from_vector(&q))
                .unwrap()
                .servo_angles_rad,
        );
        let e_t = (theta - lin.theta - lin.j * d).amax();
        worst = (worst.0.max(e_t), worst.1.max(e_k));
    }
    eprintln!(
        "largest random remainders: servo {:e} rad, closure {:e}",
        worst.0, worst.1
    );
    // The sampled bound covers random steps (with a factor 2 for what a grid can miss).
    assert!(worst.0 <= 2.0 * b.servo_angle_rad && worst.1 <= 2.0 * b.closure);
    assert!(p.servo_margin_rad > b.servo_angle_rad && p.closure_margin > b.closure);
}

#[test]
fn polyhedral_cones_lie_inside_the_exact_ones() {
    let (mut spec, _) = QpConfig::osqp(PaperConfig::compliant()).validate().unwrap();
    spec.model = ConeModel::Polyhedral;
    let mut program = Program::new(spec);
    let g = Geometry::preset(Preset::Default);
    let arm = linearise(&g, &ArmPose::workspace_centre(), &TipLoad::None).unwrap();
    let data = apm_qp_admittance::StepData {
        thrust_nominal_n: Vector3::new(0.0, 0.0, 30.0),
        pose_desired: arm.pose,
        max_step: Vector3::new(1e-3, 1e-2, 1e-2),
        arm,
    };
    program.update(&data).unwrap();
    let t = spec.thrust;
    let mut rng = Rng(5);
    let mut inside = 0;
    for _ in 0..20000 {
        let lam = Vector3::new(
            rng.range(-60.0, 60.0),
            rng.range(-60.0, 60.0),
            rng.range(0.0, 80.0),
        );
        // The vertical row holds Λ_z at the demand's clamped vertical: with
        // the point itself as the demand it is met, and only the cones'
        // facets (and the λ_min bound) decide.
        program
            .update(&apm_qp_admittance::StepData {
                thrust_nominal_n: lam,
                ..data
            })
            .unwrap();
        let x = program.scale(&lam, &arm.pose, &Vector3::zeros());
        let ev = program.evaluate(&x, 0.0);
        if ev.max_violation <= 1e-15 && lam.z >= t.min_thrust_n {
            inside += 1;
            assert!(
                lam.norm() <= t.max_thrust_n * (1.0 + 1e-12),
                "{lam} beyond the magnitude limit"
            );
            assert!(
                lam.xy().norm() <= t.max_tilt_rad.tan() * lam.z * (1.0 + 1e-12),
                "{lam} beyond the tilt limit"
            );
        }
    }
    assert!(inside > 1000, "{inside}");
}

#[test]
fn the_registry_builds_both_and_round_trips_their_toml() {
    for name in ["qp-clarabel", "qp-osqp"] {
        let entry = registry::find(name).unwrap();
        assert_eq!(entry.family, "qp");
        let built = entry.build(&BuildOptions::default()).unwrap();
        let again = entry
            .build(&BuildOptions {
                config_toml: Some(built.config_toml.clone()),
                ..Default::default()
            })
            .unwrap();
        assert_eq!(built.config_toml, again.config_toml);
        let parsed: QpConfig = toml::from_str(&built.config_toml).unwrap();
        assert_eq!(parsed.solver.name(), &name[3..]);
        // Paper-level options reach the embedded paper config.
        let stiff = entry
            .build(&BuildOptions {
                arm: Some(Compliance::Stiff),
                ..Default::default()
            })
            .unwrap();
        let parsed: QpConfig = toml::from_str(&stiff.config_toml).unwrap();
        assert_eq!(parsed.paper.manipulator.torque_cap_nm, [0.28; 3]);
        // A config written before the solver settings gained their newer
        // fields still loads, with those fields at their defaults.
        let older: String = built
            .config_toml
            .lines()
            .filter(|l| {
                ![
                    "iterative_refinement",
                    "polish_retry",
                    "adaptive_rho_interval",
                    "scaling",
                    "alpha",
                    "clamped_start",
                ]
                .iter()
                .any(|k| l.trim_start().starts_with(&format!("{k} =")))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        assert!(
            older.len() < built.config_toml.len(),
            "no field was removed"
        );
        let from_older: QpConfig = toml::from_str(&older).unwrap();
        let current: QpConfig = toml::from_str(&built.config_toml).unwrap();
        assert_eq!(from_older, current);
        // Unknown fields are refused.
        let bad = built.config_toml.replace("always_solve", "always_solved");
        assert!(entry
            .build(&BuildOptions {
                config_toml: Some(bad),
                ..Default::default()
            })
            .is_err());
    }
    // A config naming the other solver is refused.
    let osqp = registry::find("qp-osqp")
        .unwrap()
        .default_config_toml()
        .unwrap();
    assert!(registry::find("qp-clarabel")
        .unwrap()
        .build(&BuildOptions {
            config_toml: Some(osqp),
            ..Default::default()
        })
        .is_err());
}
