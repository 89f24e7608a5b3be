//! Shared set-up of the QP tests (included by the other `qp_*` files with
//! `#[path]`), and its own checks: the independent linearisation the tests
//! hold the program to agrees with the crate's, and the approach that puts a
//! controller at a given previous pose gets there.
#![allow(dead_code)]

use apm_core::kinematics::{ArmPose, Geometry, Leg};
use apm_core::paper::PaperConfig;
use apm_core::{Controller, Measurements, Setpoint};
use apm_qp_admittance::linearise::TipLoad;
use apm_qp_admittance::{QpConfig, QpController};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Central-difference step of the tests' own derivatives.
pub(crate) const H: f64 = 1e-6;

/// `κ_i = 1 − c_i²/ρ_i²` from core's coefficients (no gradient formula).
pub(crate) fn closure_fd(g: &Geometry<f64>, q: &Vector3<f64>) -> Vector3<f64> {
    let p = ArmPose::from_vector(q);
    Vector3::from_fn(|i, _| {
        let (a, b, c) = g.leg_coefficients(&p, Leg::ALL[i]);
        1.0 - c * c / (a * a + b * b)
    })
}

/// Central-difference Jacobian of `f` at `q`.
pub(crate) fn jacobian_fd(
    q: &Vector3<f64>,
    f: impl Fn(&Vector3<f64>) -> Option<Vector3<f64>>,
) -> Option<Matrix3<f64>> {
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let mut hi = *q;
        let mut lo = *q;
        hi[k] += H;
        lo[k] -= H;
        j.set_column(k, &((f(&hi)? - f(&lo)?) / (2.0 * H)));
    }
    Some(j)
}

/// Servo torques for a load, from core (the tests' own dispatch).
pub(crate) fn torque_of(
    g: &Geometry<f64>,
    q: &Vector3<f64>,
    load: &TipLoad,
) -> Option<Vector3<f64>> {
    let p = ArmPose::from_vector(q);
    match load {
        TipLoad::None => Some(Vector3::zeros()),
        TipLoad::TipForceManipulator(f) => {
            g.servo_torques_for_tip_force(&p, f).ok().map(Vector3::from)
        }
        TipLoad::Generalised(f) => g.servo_torques(&p, f).ok().map(Vector3::from),
    }
}

/// The tests' independent linearisation at `q_p`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lin {
    pub(crate) qp: Vector3<f64>,
    pub(crate) theta: Vector3<f64>,
    pub(crate) j: Matrix3<f64>,
    pub(crate) kappa: Vector3<f64>,
    pub(crate) dkappa: Matrix3<f64>,
    pub(crate) tau: Vector3<f64>,
    pub(crate) dtau: Matrix3<f64>,
}

/// Linearises with core's Jacobian and finite differences of core's maps.
pub(crate) fn lin_fd(g: &Geometry<f64>, qp: &Vector3<f64>, load: &TipLoad) -> Option<Lin> {
    let jac = g.jacobian(&ArmPose::from_vector(qp)).ok()?;
    let dkappa = jacobian_fd(qp, |q| Some(closure_fd(g, q)))?;
    let (tau, dtau) = match load {
        TipLoad::None => (Vector3::zeros(), Matrix3::zeros()),
        _ => (
            torque_of(g, qp, load)?,
            jacobian_fd(qp, |q| torque_of(g, q, load))?,
        ),
    };
    Some(Lin {
        qp: *qp,
        theta: Vector3::from(jac.servo_angles_rad),
        j: jac.j,
        kappa: closure_fd(g, qp),
        dkappa,
        tau,
        dtau,
    })
}

/// The load the controller should see for `f̃_e` (world) at attitude `r`:
/// the tip carries `R_Mᵀ Rᵀ f̃_e` and delivers its negative.
pub(crate) fn expected_load(
    g: &Geometry<f64>,
    r: &Matrix3<f64>,
    force_world: &Vector3<f64>,
    threshold: f64,
) -> TipLoad {
    if force_world.norm() < threshold {
        TipLoad::None
    } else {
        TipLoad::TipForceManipulator(
            -(g.mount_rotation_body().transpose() * (r.transpose() * force_world)),
        )
    }
}

/// A seeded case: the state, the task and the previous pose to start from.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Case {
    pub(crate) previous_pose: Vector3<f64>,
    pub(crate) measurements: Measurements<f64>,
    pub(crate) setpoint: Setpoint<f64>,
    /// Raw external force the accelerometer shows during the approach, world, N.
    pub(crate) force_world: Vector3<f64>,
    pub(crate) dt: f64,
}

/// The workspace's seeded generator (SplitMix64) for the cases.
pub(crate) use apm_sim::seeded::Rng;

/// Measurements at `p`, attitude (roll, pitch, yaw), velocity `v`, with an
/// accelerometer consistent with thrust `thrust_n` along the body z axis
/// plus an external force `f` (world).
pub(crate) fn measurements(
    p: Vector3<f64>,
    rpy: [f64; 3],
    v: Vector3<f64>,
    thrust_n: f64,
    f: Vector3<f64>,
    mass: f64,
) -> Measurements<f64> {
    let q = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
    let r = q.to_rotation_matrix().into_inner();
    let mut m = Measurements::at_rest(p, 9.81);
    m.state.attitude = *q.quaternion();
    m.state.velocity_world = v;
    m.specific_force_body = r.transpose() * (r * Vector3::z() * thrust_n + f) / mass;
    m
}

/// Steps `c` (after a reset) with `ee_desired = target` until its previous
/// pose is `target` (the rate limit moves it a bounded amount per step),
/// with the case's measurements and the external force applied; returns the
/// number of steps, or `None` if it did not get there within `max_steps`.
pub(crate) fn approach(c: &mut QpController, case: &Case, max_steps: usize) -> Option<usize> {
    c.reset();
    let mass = c.config().paper.mass_kg;
    let mut sp = case.setpoint;
    sp.ee_desired = Some(ArmPose::from_vector(&case.previous_pose));
    let mut thrust = mass * 9.81;
    for k in 0..max_steps {
        let mut m = case.measurements;
        let r = m.state.attitude;
        let rot = UnitQuaternion::new_normalize(r)
            .to_rotation_matrix()
            .into_inner();
        m.specific_force_body =
            rot.transpose() * (rot * Vector3::z() * thrust + case.force_world) / mass;
        let cmd = c.step(&m, &sp, case.dt).ok()?;
        thrust = cmd.thrust_n;
        if (c.paper().manipulator().last_pose().to_vector() - case.previous_pose).amax() < 1e-12 {
            return Some(k + 1);
        }
    }
    None
}

/// A random previous pose near the workspace centre, reachable well inside
/// the servo range and away from the reachability edge.
pub(crate) fn interior_pose(rng: &mut Rng, g: &Geometry<f64>) -> Vector3<f64> {
    loop {
        let q = Vector3::new(
            0.175 + rng.range(-0.02, 0.02),
            rng.range(-0.2, 0.2),
            rng.range(-0.2, 0.2),
        );
        if let Ok(j) = g.jacobian(&ArmPose::from_vector(&q)) {
            let (lo, hi) = g.servo_range_rad();
            let margin = j
                .servo_angles_rad
                .iter()
                .map(|t| (t - lo).min(hi - t))
                .fold(f64::INFINITY, f64::min);
            if margin > 0.2 && closure_fd(g, &q).min() > 0.15 {
                return q;
            }
        }
    }
}

/// Builds the dense QP controller over `paper`.
pub(crate) fn dense_controller(paper: PaperConfig<f64>, always_solve: bool) -> QpController {
    let mut c = QpConfig::dense(paper);
    c.program.always_solve = always_solve;
    QpController::new(c).expect("default QP config validates")
}

/// Builds a QP controller (Clarabel or OSQP) over `paper`.
pub(crate) fn controller(paper: PaperConfig<f64>, osqp: bool, always_solve: bool) -> QpController {
    let mut c = if osqp {
        QpConfig::osqp(paper)
    } else {
        QpConfig::clarabel(paper)
    };
    c.program.always_solve = always_solve;
    QpController::new(c).expect("default QP config validates")
}

#[test]
fn independent_linearisation_matches_the_crate() {
    let g = Geometry::preset(apm_core::kinematics::Preset::Default);
    let mut rng = Rng(7);
    for _ in 0..200 {
        let q = interior_pose(&mut rng, &g);
        let load = TipLoad::TipForceManipulator(rng.vec(5.0));
        let mine = lin_fd(&g, &q, &load).unwrap();
        let crate_lin =
            apm_qp_admittance::linearise::linearise(&g, &ArmPose::from_vector(&q), &load).unwrap();
        assert!((mine.kappa - crate_lin.closure).amax() < 1e-12);
        assert!(
            (mine.dkappa - crate_lin.closure_gradient).amax() < 1e-7,
            "{} vs {}",
            mine.dkappa,
            crate_lin.closure_gradient
        );
        assert!((mine.j - crate_lin.servo_jacobian).amax() < 1e-12);
        assert!(crate_lin.torque_valid);
        assert!((mine.tau - crate_lin.torque_nm).amax() < 1e-12);
        assert!((mine.dtau - crate_lin.torque_jacobian).amax() < 1e-6);
    }
}

#[test]
fn approach_reaches_the_previous_pose() {
    let mut c = controller(PaperConfig::compliant(), false, false);
    let g = *c.paper().manipulator().geometry();
    let mut rng = Rng(11);
    for _ in 0..20 {
        let q = interior_pose(&mut rng, &g);
        let case = Case {
            previous_pose: q,
            measurements: Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81),
            setpoint: Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0),
            force_world: Vector3::zeros(),
            dt: 0.01,
        };
        let n = approach(&mut c, &case, 40).expect("reaches the pose");
        // The rate limit: at most 1 mm and 0.01 rad per 10 ms step.
        let d = q - apm_core::kinematics::ArmPose::<f64>::workspace_centre().to_vector();
        let need = (d[0].abs() / 1e-3)
            .max(d[1].abs() / 1e-2)
            .max(d[2].abs() / 1e-2)
            .ceil() as usize;
        assert!(n >= need && n <= need + 1, "{n} steps for {need}");
    }
}
