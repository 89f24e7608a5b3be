//! The flight envelope, for every registered controller:
//!
//! - the issue's one frame (the base level and at rest 3 m above a
//!   reference at 1 m, 1 cm to the side): less vertical thrust than hover,
//!   and at most the controller's own minimum with no approach limit;
//! - the commanded vertical thrust is monotone in the vertical error, over
//!   random states and setpoints up to the envelope (property);
//! - a point mass that flies the commanded thrust and attitude at once, at
//!   100 Hz, from any start at rest inside a 20 m box reaches any goal in
//!   it within 0.1 m in 30 s and never climbs more than 0.5 m above the
//!   higher of start and goal (property).
//!
//! Before the vertical-priority saturation, nine of the thirteen
//! controllers turned a downward demand into an upward push and climbed
//! away (paper-compliant to 900 m).

use apm_core::paper::PaperConfig;
use apm_core::rotation::from_rpy;
use apm_core::{Command, Measurements, Setpoint};
use apm_qp_admittance::QpConfig;
use apm_sim::registry::{self, BoxedController, BuildOptions, Entry};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

const MASS: f64 = 3.53;
const G: f64 = 9.81;

fn build(entry: &'static Entry) -> BoxedController {
    entry.build(&BuildOptions::default()).unwrap().controller
}

/// The minimum vertical thrust a controller's saturation gives: its own
/// limits, or for a QP variant its program's (2 % inside them).
fn own_min_thrust(entry: &'static Entry, c: &BoxedController) -> f64 {
    if entry.family == "qp" {
        QpConfig::clarabel(PaperConfig::compliant())
            .program
            .thrust
            .min_thrust_n
    } else {
        c.command_limits().thrust.min_thrust_n
    }
}

fn level_at(p: Vector3<f64>, v: Vector3<f64>) -> Measurements<f64> {
    let mut m = Measurements::at_rest(p, G);
    m.state.velocity_world = v;
    m
}

#[test]
fn the_issues_frame_never_pushes_up() {
    // Base at 4 m, level, at rest, 1 cm to the side; the reference at 1 m.
    let m = level_at(Vector3::new(0.0, 0.01, 4.0), Vector3::zeros());
    let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
    let hover = MASS * G;
    for entry in registry::all() {
        let mut c = build(entry);
        let cmd = c.step(&m, &sp, 0.01).unwrap();
        let z = cmd.thrust_vector_world.z;
        assert!(z < hover, "{}: {z} N up", entry.name);
        if entry.name != "px4-cascade" {
            let lo = own_min_thrust(entry, &c);
            assert!(z <= lo + 1e-9, "{}: {z} N up, minimum {lo} N", entry.name);
        }
    }
    // px4-cascade limits its descent rate (PX4's MPC_Z_VEL_MAX_DN, 1 m/s),
    // which is its own position-error limit: with it off (1 km/s) it gives
    // the minimum too; with it on, the thrust of a 1 m/s descent.
    let cfg = apm_baselines::px4_cascade::Px4CascadeConfig::<f64> {
        max_velocity_down_mps: 1e3,
        max_velocity_horizontal_mps: 1e3,
        ..Default::default()
    };
    let mut px4 = apm_baselines::px4_cascade::Px4Cascade::new(cfg).unwrap();
    use apm_core::Controller;
    let cmd = px4.step(&m, &sp, 0.01).unwrap();
    assert!(
        cmd.thrust_vector_world.z <= cfg.thrust.min_thrust_n + 1e-9,
        "{:?}",
        cmd.thrust_vector_world
    );
}

/// (position, velocity, tilt, azimuth, yaw, setpoint position, velocity,
/// acceleration, dz).
type MonoInput = (
    [f64; 3],
    [f64; 3],
    f64,
    f64,
    f64,
    [f64; 3],
    [f64; 3],
    [f64; 3],
    f64,
);

#[test]
fn the_vertical_thrust_is_monotone_in_the_vertical_error() {
    let controllers: Vec<(&'static Entry, BoxedController, BoxedController)> = registry::all()
        .iter()
        .map(|e| (e, build(e), build(e)))
        .collect();
    let cell = std::cell::RefCell::new(controllers);
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 400,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let strategy = (
        prop::array::uniform3(-100.0f64..100.0),
        prop::array::uniform3(-20.0f64..20.0),
        0.0f64..0.5,
        -core::f64::consts::PI..core::f64::consts::PI,
        -core::f64::consts::PI..core::f64::consts::PI,
        prop::array::uniform3(-1.0e4f64..1.0e4),
        prop::array::uniform3(-50.0f64..50.0),
        prop::array::uniform3(-50.0f64..50.0),
        0.0f64..30.0,
    );
    runner
        .run(
            &strategy,
            |(p, v, tilt, az, yaw, sp_p, sp_v, sp_a, dz): MonoInput| {
                let mut m = level_at(Vector3::from(p), Vector3::from(v));
                let q = from_rpy(tilt * az.cos(), tilt * az.sin(), yaw);
                m.state.attitude = *UnitQuaternion::from_matrix(&q).quaternion();
                m.specific_force_body = q.transpose() * Vector3::new(0.0, 0.0, G);
                // Half the cases ask for far setpoints, half for near ones.
                let near = sp_p[0] > 0.0;
                let target = if near {
                    Vector3::from(p) + Vector3::from(sp_p) * 1e-3
                } else {
                    Vector3::from(sp_p)
                };
                let low = Setpoint {
                    position_world: target,
                    velocity_world: Vector3::from(sp_v) * if near { 0.01 } else { 1.0 },
                    acceleration_world: Vector3::from(sp_a) * if near { 0.01 } else { 1.0 },
                    yaw: 0.0,
                    ee_desired: None,
                };
                let mut high = low;
                high.position_world.z += dz;
                let mut cs = cell.borrow_mut();
                for (entry, a, b) in cs.iter_mut() {
                    a.reset();
                    b.reset();
                    let lo: Command<f64> = a.step(&m, &low, 0.01).unwrap();
                    let hi: Command<f64> = b.step(&m, &high, 0.01).unwrap();
                    let (zl, zh) = (lo.thrust_vector_world.z, hi.thrust_vector_world.z);
                    prop_assert!(
                        zh >= zl - 1e-9 * (1.0 + zl.abs()),
                        "{}: the setpoint {dz} m higher gave less vertical thrust: {zh} < {zl}",
                        entry.name
                    );
                }
                Ok(())
            },
        )
        .unwrap();
}

/// A point mass flying the command exactly: the commanded attitude at
/// once, the commanded thrust along its body z; the accelerometer reads the
/// thrust's specific force.
struct PointMass {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    thrust_n: f64,
}

impl PointMass {
    fn at_rest(p: Vector3<f64>) -> Self {
        Self {
            p,
            v: Vector3::zeros(),
            q: Quaternion::identity(),
            thrust_n: MASS * G,
        }
    }

    fn measurements(&self) -> Measurements<f64> {
        let mut m = level_at(self.p, self.v);
        m.state.attitude = self.q;
        m.specific_force_body = Vector3::new(0.0, 0.0, self.thrust_n / MASS);
        m
    }

    fn fly(&mut self, cmd: &Command<f64>, dt: f64) {
        let [r, p, y] = cmd.attitude_rpy;
        let rot = from_rpy(r, p, y);
        self.q = *UnitQuaternion::from_matrix(&rot).quaternion();
        self.thrust_n = cmd.thrust_n;
        let a = rot * Vector3::new(0.0, 0.0, cmd.thrust_n / MASS) - Vector3::new(0.0, 0.0, G);
        self.p += self.v * dt + a * (0.5 * dt * dt);
        self.v += a * dt;
    }
}

#[test]
fn from_anywhere_in_a_20_m_box_every_controller_arrives_without_climbing_away() {
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 24,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    let corner = || (-10.0f64..10.0, -10.0f64..10.0, 1.0f64..21.0);
    let mut controllers: Vec<(&'static Entry, BoxedController)> =
        registry::all().iter().map(|e| (e, build(e))).collect();
    let mut worst = (0.0f64, 0.0f64);
    let cell = std::cell::RefCell::new((&mut controllers, &mut worst));
    runner
        .run(&(corner(), corner()), |(s, g)| {
            let start = Vector3::new(s.0, s.1, s.2);
            let goal = Vector3::new(g.0, g.1, g.2);
            let top = start.z.max(goal.z);
            let mut guard = cell.borrow_mut();
            let (cs, worst) = &mut *guard;
            for (entry, c) in cs.iter_mut() {
                c.reset();
                let mut body = PointMass::at_rest(start);
                let sp = Setpoint::hover(goal, 0.0);
                let mut highest = start.z;
                for _ in 0..3000 {
                    let cmd = c.step(&body.measurements(), &sp, 0.01).unwrap();
                    body.fly(&cmd, 0.01);
                    highest = highest.max(body.p.z);
                }
                let err = (body.p - goal).norm();
                worst.0 = worst.0.max(err);
                worst.1 = worst.1.max(highest - top);
                prop_assert!(
                    err <= 0.1,
                    "{}: from {start} to {goal}: {err} m off after 30 s",
                    entry.name
                );
                prop_assert!(
                    highest <= top + 0.5,
                    "{}: from {start} to {goal}: climbed to {highest} m",
                    entry.name
                );
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "worst final error {:.3e} m, worst climb above start and goal {:.3e} m",
        worst.0, worst.1
    );
}
