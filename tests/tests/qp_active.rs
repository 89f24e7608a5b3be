//! Active constraints: for random states, tasks and loads that push the
//! arm past its box, its rate, its servo range and its torque caps, and the
//! thrust past its tilt and magnitude limits, the command of `qp-clarabel`
//!
//! 1. satisfies every constraint of the program to solver tolerance,
//!    checked here from first principles (the config's limits, the rate box
//!    around the previous pose, core's Jacobian and central differences of
//!    core's maps for the linearised rows), plus the true servo angles in
//!    range and the decomposition not saturating what the program produced;
//! 2. is optimal: for the arm block the KKT conditions hold at the
//!    solver's point, certified by brute force over the active set (every
//!    subset of the active constraints small enough to be independent,
//!    least squares with faer, accepted when the multipliers are
//!    non-negative and the stationarity residual is below 1e-2 of the
//!    gradient); the thrust block is the vertical-priority minimiser,
//!    computed here from the config's limits alone, to 1e-9 of the hover
//!    thrust.
//!
//! `qp-osqp` is held to (1) on the same cases (its optimality is the
//! agreement with Clarabel on the polyhedral program, `qp_agreement`).

#[path = "qp_support.rs"]
#[allow(unused)]
mod support;

use apm_core::kinematics::{ArmPose, Geometry};
use apm_core::paper::PaperConfig;
use apm_core::{Controller, Setpoint, Status};
use apm_qp_admittance::QpController;
use faer::linalg::solvers::SolveLstsq;
use faer::Mat;
use nalgebra::{DVector, Matrix3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use support::*;

/// Finds μ >= 0 with `grad + Σ μ_j g_j = 0` over subsets of `active`
/// (brute force, faer least squares). Returns the best relative residual.
fn kkt_residual(grad: &DVector<f64>, active: &[DVector<f64>], floor: f64) -> f64 {
    let n = grad.len();
    let scale = grad.norm().max(1e-12);
    if grad.norm() <= floor {
        // Within solver tolerance of the unconstrained minimiser.
        return 0.0;
    }
    let k = active.len().min(12);
    let mut best = f64::INFINITY;
    for mask in 1u32..(1 << k) {
        let cols: Vec<usize> = (0..k).filter(|j| mask & (1 << j) != 0).collect();
        if cols.len() > n {
            continue;
        }
        let g = Mat::<f64>::from_fn(n, cols.len(), |i, j| active[cols[j]][i]);
        let rhs = Mat::<f64>::from_fn(n, 1, |i, _| -grad[i]);
        let mu = g.col_piv_qr().solve_lstsq(&rhs);
        if (0..cols.len()).any(|j| mu[(j, 0)] < -1e-9 * scale) {
            continue;
        }
        let mut r = grad.clone();
        for (j, &c) in cols.iter().enumerate() {
            r += &active[c] * mu[(j, 0)];
        }
        best = best.min(r.norm() / scale);
    }
    best
}

struct Outcome {
    /// Largest relative violation of a constraint (0 when all hold).
    violation: f64,
    /// Which constraint, for the message.
    worst: &'static str,
}

fn check_case(c: &mut QpController, case: &Case, kkt: bool) -> Result<(u16, f64), TestCaseError> {
    let cfg = *c.config();
    let p = &cfg.program;
    let g: Geometry<f64> = *c.paper().manipulator().geometry();
    let mass = cfg.paper.mass_kg;
    let mut m = case.measurements;
    let rot = UnitQuaternion::new_normalize(m.state.attitude)
        .to_rotation_matrix()
        .into_inner();
    let last = c
        .last_trace()
        .map(|t| t.sent.0.norm())
        .unwrap_or(mass * 9.81);
    m.specific_force_body = rot.transpose() * (rot * Vector3::z() * last + case.force_world) / mass;
    let qp = c.paper().manipulator().last_pose().to_vector();
    let plan = c
        .paper()
        .plan(&m, &case.setpoint, case.dt)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let cmd = c
        .step(&m, &case.setpoint, case.dt)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let trace = *c.last_trace().unwrap();
    if let Some(f) = trace.failure {
        // Allowed for OSQP within a small share (counted by the caller);
        // the fallback must be the saturated analytic command.
        prop_assert!(!kkt, "Clarabel fell back: {f:?}");
        prop_assert_eq!(cmd.status, Status::Fallback);
        let t = &p.thrust;
        let lam = cmd.thrust_vector_world;
        prop_assert!(
            lam.norm() <= t.max_thrust_n * (1.0 + 1e-12)
                && lam.xy().norm() <= t.max_tilt_rad.tan() * lam.z * (1.0 + 1e-12)
        );
        prop_assert!(p.workspace.contains(&cmd.arm_pose) || cmd.status == Status::ArmHeld);
        return Ok((u16::MAX, 0.0));
    }
    let (raw_l, raw_q, raw_s) = trace.raw_solution.unwrap();
    let load = expected_load(
        &g,
        &rot,
        &plan.force_estimate_world,
        p.contact_force_threshold_n,
    );
    let lin = lin_fd(&g, &qp, &load).ok_or_else(|| TestCaseError::reject("linearisation"))?;
    let q = cmd.arm_pose.to_vector();
    let lam = cmd.thrust_vector_world;
    let mut out = Outcome {
        violation: 0.0,
        worst: "",
    };
    let mut viol = |v: f64, what: &'static str| {
        if v > out.violation {
            out.violation = v;
            out.worst = what;
        }
    };
    // Thrust, as sent (and the decomposition did not touch it).
    let t = &p.thrust;
    prop_assert_eq!(
        lam,
        trace.sent.0,
        "the decomposition saturated the program's thrust"
    );
    viol(lam.norm() / t.max_thrust_n - 1.0, "thrust magnitude");
    viol(
        lam.xy().norm() - t.max_tilt_rad.tan() * lam.z,
        "thrust tilt",
    );
    viol(1.0 - lam.z / t.min_thrust_n, "thrust minimum");
    // Box and rate.
    let w = &p.workspace;
    let step = Vector3::from(p.max_rate) * case.dt.min(cfg.paper.nominal_dt_s);
    let lo = Vector3::new(w.z_min, -w.tilt_max, -w.tilt_max);
    let hi = Vector3::new(w.z_max, w.tilt_max, w.tilt_max);
    for i in 0..3 {
        viol(lo[i] - q[i], "workspace box");
        viol(q[i] - hi[i], "workspace box");
        viol((q[i] - qp[i]).abs() - step[i] * (1.0 + 1e-12), "rate limit");
    }
    // Linearised servo range and leg closure (relaxed to the previous value when already inside the margin).
    let d = q - qp;
    let (smin, smax) = g.servo_range_rad();
    let theta = lin.theta + lin.j * d;
    let kappa = lin.kappa + lin.dkappa * d;
    let tol_lin = 1e-6; // the tests' finite differences against the crate's
    for i in 0..3 {
        let lo_i = (smin + p.servo_margin_rad).min(lin.theta[i]);
        let hi_i = (smax - p.servo_margin_rad).max(lin.theta[i]);
        viol(lo_i - theta[i] - tol_lin, "servo range (linearised)");
        viol(theta[i] - hi_i - tol_lin, "servo range (linearised)");
        viol(
            p.closure_margin.min(lin.kappa[i]) - kappa[i] - tol_lin,
            "leg closure (linearised)",
        );
    }
    // The true servo angles: IK exists and stays in range.
    let ik = g
        .inverse(&cmd.arm_pose)
        .map_err(|e| TestCaseError::fail(format!("IK of the command: {e}")))?;
    prop_assert_eq!(ik.servo_angles_rad, cmd.servo_angles_rad);
    // Torque caps with the reported slack.
    let caps = cfg.paper.manipulator.torque_cap_nm;
    let tau = lin.tau + lin.dtau * (raw_q - qp);
    for i in 0..3 {
        viol(
            (tau[i].abs() - caps[i] - raw_s[i]) / caps[i] - 1e-5,
            "servo torque (with slack)",
        );
        viol(-raw_s[i] / caps[i], "slack sign");
    }
    let tol = p.verify_tolerance;
    prop_assert!(
        out.violation <= tol,
        "{} violated by {:e}",
        out.worst,
        out.violation
    );

    if !kkt {
        return Ok((cmd.active.0, 0.0));
    }
    // The thrust block's minimiser from first principles (vertical
    // priority, the lexicographic objective): level 1 the demand's vertical
    // clamped into [λ_min, λ_max], level 2 the nearest point of that
    // height's disc, radius min(tan α z, √(λ_max² − z²)), for W_Λ = w I.
    let demand = plan.thrust_vector_nominal;
    let z_want = demand.z.clamp(t.min_thrust_n, t.max_thrust_n);
    let radius = (t.max_tilt_rad.tan() * z_want)
        .min((t.max_thrust_n.powi(2) - z_want * z_want).max(0.0).sqrt());
    let h = demand.xy().norm();
    let k = if h > radius { radius / h } else { 1.0 };
    let want = Vector3::new(demand.x * k, demand.y * k, z_want);
    let r_thrust = (raw_l - want).norm() / (cfg.paper.mass_kg * 9.81);
    // KKT of the arm block (q, s) at the solver's point.
    let wq = Matrix3::from_fn(|i, j| p.pose_weight[i][j]);
    let gq = wq * (raw_q - plan.arm_pose_desired.to_vector());
    let mut grad = DVector::zeros(6);
    for i in 0..3 {
        grad[i] = gq[i];
        grad[3 + i] = p.torque_slack_linear + p.torque_slack_quadratic * raw_s[i];
    }
    let mut act: Vec<DVector<f64>> = Vec::new();
    let row =
        |gq: Vector3<f64>, gs: [f64; 3]| DVector::from_iterator(6, gq.iter().copied().chain(gs));
    let dr = raw_q - qp;
    let theta = lin.theta + lin.j * dr;
    let kappa = lin.kappa + lin.dkappa * dr;
    let tau = lin.tau + lin.dtau * dr;
    let e = |i: usize| Vector3::from_fn(|k, _| if k == i { 1.0 } else { 0.0 });
    let lo_b = Vector3::from_fn(|i, _| (qp[i] - step[i]).max(lo[i]));
    let hi_b = Vector3::from_fn(|i, _| (qp[i] + step[i]).min(hi[i]));
    let z3 = [0.0; 3];
    for i in 0..3 {
        let s = if i == 0 { 0.1 } else { 1.0 };
        if (hi_b[i] - raw_q[i]) / s <= 1e-6 {
            act.push(row(e(i), z3));
        }
        if (raw_q[i] - lo_b[i]) / s <= 1e-6 {
            act.push(row(-e(i), z3));
        }
        let lo_i = (smin + p.servo_margin_rad).min(lin.theta[i]);
        let hi_i = (smax - p.servo_margin_rad).max(lin.theta[i]);
        let ji = Vector3::new(lin.j[(i, 0)], lin.j[(i, 1)], lin.j[(i, 2)]);
        if hi_i - theta[i] <= 1e-6 {
            act.push(row(ji, z3));
        }
        if theta[i] - lo_i <= 1e-6 {
            act.push(row(-ji, z3));
        }
        if kappa[i] - p.closure_margin.min(lin.kappa[i]) <= 1e-6 {
            act.push(row(
                -Vector3::new(lin.dkappa[(i, 0)], lin.dkappa[(i, 1)], lin.dkappa[(i, 2)]),
                z3,
            ));
        }
        let ti = Vector3::new(lin.dtau[(i, 0)], lin.dtau[(i, 1)], lin.dtau[(i, 2)]);
        let mut es = [0.0; 3];
        es[i] = -1.0;
        if (caps[i] + raw_s[i] - tau[i]) / caps[i] <= 1e-5 {
            act.push(row(ti, es));
        }
        if (tau[i] + caps[i] + raw_s[i]) / caps[i] <= 1e-5 {
            act.push(row(-ti, es));
        }
        if raw_s[i] / caps[i] <= 1e-6 {
            act.push(row(Vector3::zeros(), es));
        }
    }
    let r_arm = kkt_residual(&grad, &act, 1e-5 * wq.diagonal().max());
    // Relative stationarity residual of the best certificate; gradients
    // below a floor (1e-5 of the hover thrust, 1e-5 m of z_e) count as
    // stationary. The polish makes most cases exact (about 1e-12); the
    // bound covers the cases it leaves to the interior point's accuracy.
    prop_assert!(
        r_thrust <= 1e-9,
        "thrust {raw_l} is not the vertical-priority minimiser {want} of the demand {demand} ({r_thrust:e})"
    );
    let r = r_thrust.max(r_arm);
    prop_assert!(
        r <= 1e-2,
        "KKT residual: thrust {r_thrust:e}, arm {r_arm:e} (active {:?})\ngrad {grad}\nactive rows {act:?}\nq {raw_q} s {raw_s} q_des {} qp {qp} step {step}\ntheta {theta} kappa {kappa} tau {tau}\nbounds {:?} sent {:?} cmd pose {:?}\nraw thrust {raw_l} nominal {} stats {:?} trace {:?}",
        cmd.active,
        plan.arm_pose_desired.to_vector(),
        c.program().pose_bounds(),
        trace.sent,
        cmd.arm_pose,
        plan.thrust_vector_nominal,
        c.stats(),
        trace
    );
    Ok((cmd.active.0, r))
}

/// (seed, position error, velocity, pose offset, force, dt, stiff arm).
type ActiveInput = (u64, [f64; 3], [f64; 3], [f64; 3], [f64; 3], f64, bool);

fn active_strategy() -> impl Strategy<Value = ActiveInput> {
    (
        any::<u64>(),
        prop::array::uniform3(-4.0f64..4.0), // position error, m (tilt and magnitude limits)
        prop::array::uniform3(-2.0f64..2.0), // velocity
        [-0.3f64..0.3, 0.0f64..0.2, 0.1f64..0.4], // q_des offset from the box centre (beyond the box at the top)
        prop::array::uniform3(-15.0f64..15.0),    // external force, N (servo caps)
        0.004f64..0.02,                           // dt
        any::<bool>(),                            // compliant or stiff arm
    )
}

fn run(osqp: bool) {
    let compliant = controller(PaperConfig::compliant(), osqp, true);
    let stiff = controller(PaperConfig::compliant().with_stiff_arm(true), osqp, true);
    let g = *compliant.paper().manipulator().geometry();
    let cells = std::cell::RefCell::new((compliant, stiff));
    // One continuing flight per arm (module doc of qp_equivalence): each case
    // starts where the previous one left the controller.
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 2000,
            max_global_rejects: 10_000,
            max_shrink_iters: 0,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let mut seen = [0u64; 7];
    let fallbacks = std::cell::RefCell::new(0u64);
    let seen_ref = std::cell::RefCell::new(&mut seen);
    let result = runner.run(
        &active_strategy(),
        |(seed, perr, vel, qoff, force, dt, arm_stiff)| {
            let mut rng = Rng(seed);
            let qp = interior_pose(&mut rng, &g);
            let _ = qp;
            let mut sign = |v: f64| if rng.next_u64() & 1 == 0 { v } else { -v };
            let q_des = Vector3::new(
                0.175 + sign(qoff[0]) * 0.2,
                sign(qoff[1] + qoff[2] * 2.0),
                sign(qoff[2] * 2.0 + qoff[1]),
            );
            let mut guard = cells.borrow_mut();
            let pair = &mut *guard;
            let c = if arm_stiff { &mut pair.1 } else { &mut pair.0 };
            let mass = c.config().paper.mass_kg;
            let p0 = Vector3::new(0.0, 0.0, 1.0);
            let case = Case {
                previous_pose: qp,
                measurements: measurements(
                    p0 + Vector3::from(perr),
                    [0.05, -0.05, 0.3],
                    Vector3::from(vel),
                    mass * 9.81,
                    Vector3::from(force),
                    mass,
                ),
                setpoint: Setpoint {
                    position_world: p0,
                    velocity_world: Vector3::zeros(),
                    acceleration_world: Vector3::zeros(),
                    yaw: 0.3,
                    ee_desired: Some(ArmPose::from_vector(&q_des)),
                },
                force_world: Vector3::from(force),
                dt,
            };
            let (bits, _) = check_case(c, &case, !osqp)?;
            if bits == u16::MAX {
                *fallbacks.borrow_mut() += 1;
                return Ok(());
            }
            let mut s = seen_ref.borrow_mut();
            for (b, n) in s.iter_mut().enumerate() {
                if bits & (1 << b) != 0 {
                    *n += 1;
                }
            }
            Ok(())
        },
    );
    if let Err(e) = result {
        panic!("{e}");
    }
    let fallbacks = *fallbacks.borrow();
    eprintln!("fallbacks: {fallbacks} of 2000");
    assert!(
        fallbacks <= 40,
        "{fallbacks} fallbacks in 2000 active cases"
    );
    // Every kind of constraint was exercised.
    eprintln!(
        "active counts by bit {:?}",
        apm_core::interface::ActiveSet::NAMES
            .iter()
            .zip(seen)
            .collect::<Vec<_>>()
    );
    for (name, n) in apm_core::interface::ActiveSet::NAMES.iter().zip(seen) {
        // The default arm keeps its servos in range and its legs closed over
        // these cases (the box cuts off before either binds); the rows are
        // checked above whenever they do.
        if *name != "servo_range" {
            assert!(n > 0, "no case made {name} active");
        }
    }
}

#[test]
fn clarabel_active_commands_are_feasible_and_optimal() {
    run(false);
}

#[test]
fn osqp_active_commands_are_feasible() {
    run(true);
}
