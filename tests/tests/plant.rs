//! The plant model (`apm_plant`) on its own and in closed loop with a
//! tiny PD written here (so these tests do not depend on any registered
//! controller): hover equilibrium, allocation, integrator accuracy, servo
//! back-driving, contact law, accelerometer, latency, eq. 8, determinism.

use apm_core::controller::Controller;
use apm_core::interface::{ActiveSet, Command, Measurements, Setpoint, Status, StepError};
use apm_core::kinematics::{ArmPose, Geometry, Preset};
use apm_plant::contact::Plane;
use apm_plant::disturbance::{Disturbance, Profile};
use apm_plant::quadrotor::{Quadrotor, QuadrotorParams};
use apm_plant::rigid_body::{BodyInput, RigidBody, RigidBodyState, GRAVITY, PAPER_MASS_KG};
use apm_plant::{ClosedLoop, Plant, PlantConfig, StepRecord};
use nalgebra::{UnitQuaternion, Vector3};

const MG: f64 = PAPER_MASS_KG * GRAVITY;

/// Eq. 9 with the paper's decomposition, nothing else: `Λ = m g e3 − K_d ė −
/// K_p e`, arm at the workspace centre with fixed caps.
struct TinyPd {
    kp: f64,
    kd: f64,
    caps: f64,
    angles: [f64; 3],
}

impl TinyPd {
    fn new(kp: f64, kd: f64, caps: f64) -> Self {
        let g = Geometry::<f64>::preset(Preset::Default);
        let angles = g
            .inverse(&ArmPose::workspace_centre())
            .unwrap()
            .servo_angles_rad;
        Self {
            kp,
            kd,
            caps,
            angles,
        }
    }
}

/// TinyPd's range: it limits nothing itself, so generous bounds.
fn tiny_limits() -> apm_core::safety::CommandLimits<f64> {
    apm_core::safety::CommandLimits::new(
        apm_core::laws::decomposition::ThrustLimits {
            min_thrust_n: 0.1 * MG,
            max_thrust_n: 3.0 * MG,
            max_tilt_rad: 1.2,
        },
        (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2),
    )
}

impl Controller<f64> for TinyPd {
    fn step(
        &mut self,
        m: &Measurements<f64>,
        sp: &Setpoint<f64>,
        _dt: f64,
    ) -> Result<Command<f64>, StepError<f64>> {
        m.validate()?;
        let e = m.state.position_world - sp.position_world;
        let de = m.state.velocity_world - sp.velocity_world;
        let lam = Vector3::new(0.0, 0.0, MG) + sp.acceleration_world * PAPER_MASS_KG
            - de * self.kd
            - e * self.kp;
        let thrust = lam.norm();
        let yaw = sp.yaw;
        let (s, c) = yaw.sin_cos();
        let h = Vector3::new(c * lam.x + s * lam.y, -s * lam.x + c * lam.y, lam.z) / thrust;
        let roll = -h.y.clamp(-1.0, 1.0).asin();
        let pitch = h.x.atan2(h.z);
        Ok(Command {
            status: Status::Nominal,
            active: ActiveSet::default(),
            thrust_n: thrust,
            attitude_rpy: [roll, pitch, yaw],
            thrust_vector_world: lam,
            reference_position_world: sp.position_world,
            reference_velocity_world: sp.velocity_world,
            reference_yaw: yaw,
            force_estimate_world: Vector3::zeros(),
            torque_estimate_world: Vector3::zeros(),
            arm_pose: ArmPose::workspace_centre(),
            servo_angles_rad: self.angles,
            torque_caps_nm: [self.caps; 3],
            faults: apm_core::interface::Faults::default(),
        })
    }

    fn reset(&mut self) {}

    fn command_limits(&self) -> apm_core::safety::CommandLimits<f64> {
        tiny_limits()
    }

    fn hover_thrust_n(&self) -> f64 {
        3.53 * 9.81
    }
}

fn hover_plant(config: PlantConfig<f64>, at: Vector3<f64>) -> Plant<f64> {
    let mut p = Plant::new(config).unwrap();
    p.reset_hover(at, 0.0, &ArmPose::workspace_centre())
        .unwrap();
    p
}

fn run(
    plant: Plant<f64>,
    ctrl: &mut TinyPd,
    seconds: f64,
    sp: Setpoint<f64>,
) -> (ClosedLoop<f64>, Vec<StepRecord<f64>>) {
    let mut cl = ClosedLoop::with_default_rate(plant).unwrap();
    let mut recs = Vec::new();
    cl.run(ctrl, seconds, |_| sp, |r| recs.push(*r)).unwrap();
    (cl, recs)
}

#[test]
fn hover_equilibrium_is_mg_split_over_four_rotors() {
    let p0 = Vector3::new(0.0, 0.0, 1.5);
    let plant = hover_plant(PlantConfig::paper(3).ideal_sensors(), p0);
    let mut pd = TinyPd::new(25.0, 16.0, 0.28);
    let (cl, _) = run(plant, &mut pd, 5.0, Setpoint::hover(p0, 0.0));
    let f = cl.plant().rotor_thrusts_n();
    for fi in f {
        assert!(
            (fi - MG / 4.0).abs() < 1e-6,
            "rotor thrust {fi} vs {}",
            MG / 4.0
        );
    }
    assert!((cl.plant().state().position_world - p0).norm() < 1e-6);
    let (lambda, tau) = cl.plant().quadrotor().wrench();
    assert!((lambda - MG).abs() < 1e-6 && tau.norm() < 1e-9);
}

#[test]
fn allocation_matrix_inverts() {
    let q = Quadrotor::new(QuadrotorParams::<f64>::assumed(), MG).unwrap();
    for (l, t) in [
        (MG, Vector3::new(0.3, -0.2, 0.05)),
        (20.0, Vector3::new(-1.0, 0.5, -0.1)),
    ] {
        let f = q.thrusts_for_wrench(l, &t);
        let (l2, t2) = q.wrench_of_thrusts(&f);
        assert!((l2 - l).abs() < 1e-12 && (t2 - t).norm() < 1e-12);
    }
    // B (eq. 7) on ω̄²: thrust row k_f, no force in body x or y.
    let b = q.allocation_matrix();
    assert!(b.row(0).iter().chain(b.row(1).iter()).all(|v| *v == 0.0));
    assert!(b.row(2).iter().all(|v| (*v - 1.5e-5).abs() < 1e-18));
}

#[test]
fn rk4_conserves_energy_of_a_torque_free_spinning_body() {
    let b = RigidBody::<f64>::paper();
    let body = RigidBody::new(b.mass(), 0.0, *b.inertia()).unwrap();
    let mut s = RigidBodyState::at_rest(Vector3::zeros());
    s.angular_velocity_body = Vector3::new(2.0, -1.0, 3.0);
    let (e0, h0) = (body.rotational_energy(&s), body.angular_momentum_world(&s));
    for _ in 0..20_000 {
        s = body.step_rk4(&s, &BodyInput::zero(), 1e-3);
    }
    let (e1, h1) = (body.rotational_energy(&s), body.angular_momentum_world(&s));
    assert!(
        ((e1 - e0) / e0).abs() < 1e-9,
        "relative energy drift {}",
        (e1 - e0) / e0
    );
    assert!((h1 - h0).norm() / h0.norm() < 1e-8);
    assert!((s.attitude.norm() - 1.0).abs() < 1e-12);
}

#[test]
fn accelerometer_reads_plus_g_at_rest() {
    let p0 = Vector3::new(0.0, 0.0, 1.0);
    let mut ideal = hover_plant(PlantConfig::paper(1).ideal_sensors(), p0);
    let m = ideal.measurements();
    assert!((m.specific_force_body - Vector3::new(0.0, 0.0, GRAVITY)).norm() < 1e-12);
    // With noise and bias: the mean over a held hover is g e3 + bias.
    let cfg = PlantConfig::paper(1);
    let mut noisy = hover_plant(cfg, p0);
    let cmd =
        apm_plant::InnerCommand::new(MG, [0.0; 3], TinyPd::new(0.0, 0.0, 0.28).angles, [0.28; 3]);
    let mut sum = Vector3::zeros();
    let n = 2000;
    for _ in 0..n {
        noisy.step(&cmd);
        sum += noisy.measurements().specific_force_body;
    }
    let mean = sum / n as f64;
    let expect = Vector3::new(0.0, 0.0, GRAVITY) + cfg.accelerometer.bias_body;
    assert!((mean - expect).amax() < 0.01, "mean {mean} vs {expect}");
}

#[test]
fn motion_capture_is_delayed_by_its_latency() {
    let p0 = Vector3::new(0.0, 0.0, 1.0);
    let mut plant = hover_plant(PlantConfig::paper(1).ideal_sensors(), p0);
    // Ideal sensors have no latency; the assumed ones 10 ms.
    let mut cfg = PlantConfig::paper(1).ideal_sensors();
    cfg.mocap.latency_s = 0.01;
    let mut delayed = hover_plant(cfg, p0);
    let cmd =
        apm_plant::InnerCommand::new(MG, [0.0; 3], TinyPd::new(0.0, 0.0, 0.28).angles, [0.28; 3]);
    let mut moved = *delayed.state();
    moved.position_world.x += 0.5;
    delayed.set_state(moved);
    plant.set_state(moved);
    for _ in 0..10 {
        plant.step(&cmd);
        delayed.step(&cmd);
    }
    assert!((plant.measurements().state.position_world.x - 0.5).abs() < 1e-3);
    assert!(
        delayed.measurements().state.position_world.x.abs() < 1e-3,
        "not seen before 10 ms + one sample"
    );
    for _ in 0..10 {
        delayed.step(&cmd);
    }
    assert!((delayed.measurements().state.position_world.x - 0.5).abs() < 1e-3);
}

/// A wall 2 cm ahead of the tip and a PD pushing 10 cm past it.
fn push_wall(caps: f64, seconds: f64) -> (ClosedLoop<f64>, Vec<StepRecord<f64>>, f64) {
    let p0 = Vector3::new(0.0, 0.0, 1.5);
    let mut plant = hover_plant(PlantConfig::paper(5).ideal_sensors(), p0);
    let tip = plant.tip_world();
    let x_wall = tip.x + 0.02;
    plant
        .add_plane(Plane::vertical_wall(x_wall, 0.0, 0.0).unwrap())
        .unwrap();
    let mut pd = TinyPd::new(25.0, 16.0, caps);
    let sp = Setpoint::hover(Vector3::new(0.12, 0.0, 1.5), 0.0);
    let (cl, recs) = run(plant, &mut pd, seconds, sp);
    (cl, recs, x_wall)
}

#[test]
fn contact_normal_force_is_k_delta_at_rest_and_balances_the_pd() {
    let (cl, recs, _) = push_wall(0.28, 12.0);
    let (plane, _, last) = cl.plant().plane(0).unwrap();
    assert!(last.in_contact);
    let k = plane.stiffness;
    assert!(last.penetration > 0.0);
    assert!(
        (last.normal_force - k * last.penetration).abs() < 0.01 * last.normal_force,
        "{} vs k δ {}",
        last.normal_force,
        k * last.penetration
    );
    // At rest the contact force carries the PD's push K_p (x_d − x).
    let r = recs.last().unwrap();
    let push = 25.0 * (0.12 - r.truth.position_world.x);
    assert!(
        (r.tip_force_world.x + push).abs() < 0.05 * push,
        "contact {} vs PD {}",
        r.tip_force_world.x,
        push
    );
    assert!(cl.plant().tip_velocity_world().norm() < 1e-3, "tip at rest");
}

#[test]
fn servo_under_a_load_above_its_cap_back_drives_and_below_holds() {
    // The PD pushes ≈2.5 N: above the compliant caps' yield (≈1.7 N at the
    // tip, 0.06 N·m), below the stiff caps' (≈7.8 N, 0.28 N·m).
    let (mut soft, recs_soft, _) = push_wall(0.06, 12.0);
    let (mut stiff, recs_stiff, _) = push_wall(0.28, 12.0);
    let z0 = ArmPose::<f64>::workspace_centre().z_e;
    let z_soft = soft.plant_mut().arm_pose().z_e;
    let z_stiff = stiff.plant_mut().arm_pose().z_e;
    assert!(
        z0 - z_soft > 0.01,
        "compliant arm retracted {} m",
        z0 - z_soft
    );
    assert!(
        z0 - z_stiff < 0.002,
        "stiff arm retracted {} m",
        z0 - z_stiff
    );
    // The motor torque never exceeds its cap.
    for r in recs_soft.iter().chain(&recs_stiff) {
        assert!(
            r.servo_torque_over_cap_nm <= 1e-12,
            "over cap by {}",
            r.servo_torque_over_cap_nm
        );
    }
    // The compliant servos sat at their cap while yielding.
    assert!(recs_soft.iter().any(|r| r
        .servo_motor_torques_nm
        .iter()
        .any(|t| (t.abs() - 0.06).abs() < 1e-12)));
}

#[test]
fn string_at_the_tool_tip_turns_the_base_by_eq_8() {
    let p0 = Vector3::new(0.0, 0.0, 1.5);
    let mut plant = hover_plant(PlantConfig::paper(2).ideal_sensors(), p0);
    plant.set_disturbance(Disturbance::string_at_tip(
        Vector3::new(0.0, 0.5, 0.0),
        Profile::ramp_hold_release(0.0, 0.0, 10.0, 0.0),
    ));
    let tip = plant.tip_world();
    let cmd =
        apm_plant::InnerCommand::new(MG, [0.0; 3], TinyPd::new(0.0, 0.0, 0.28).angles, [0.28; 3]);
    plant.step(&cmd);
    let d = tip - p0;
    let expect = d.cross(&Vector3::new(0.0, 0.5, 0.0));
    assert!(
        (plant.external_torque_world() - expect).norm() < 1e-9,
        "{} vs {}",
        plant.external_torque_world(),
        expect
    );
    assert!((expect.z - 0.5 * d.x).abs() < 1e-12 && d.x > 0.4);
    // A string at the CoM has no torque.
    let mut com = hover_plant(PlantConfig::paper(2).ideal_sensors(), p0);
    com.set_disturbance(Disturbance::string(
        Vector3::new(0.0, 0.5, 0.0),
        Profile::ramp_hold_release(0.0, 0.0, 10.0, 0.0),
    ));
    com.step(&cmd);
    assert_eq!(com.external_torque_world(), Vector3::zeros());
}

fn fingerprint(recs: &[StepRecord<f64>]) -> Vec<u64> {
    recs.iter()
        .flat_map(|r| {
            [
                r.truth.position_world.x,
                r.truth.position_world.y,
                r.measurements.specific_force_body.z,
                r.measurements.state.position_world.x,
            ]
        })
        .map(f64::to_bits)
        .collect()
}

#[test]
fn same_seed_gives_the_same_run_bit_for_bit() {
    let p0 = Vector3::new(0.0, 0.0, 1.5);
    let go = |seed| {
        let mut pd = TinyPd::new(25.0, 16.0, 0.06);
        let mut plant = hover_plant(PlantConfig::paper(seed), p0);
        let tip = plant.tip_world();
        plant
            .add_plane(Plane::vertical_wall(tip.x + 0.02, 0.0, 0.0).unwrap())
            .unwrap();
        run(
            plant,
            &mut pd,
            4.0,
            Setpoint::hover(Vector3::new(0.1, 0.0, 1.5), 0.0),
        )
        .1
    };
    let (a, b, c) = (go(7), go(7), go(8));
    assert_eq!(fingerprint(&a), fingerprint(&b));
    assert_ne!(fingerprint(&a), fingerprint(&c));
}

#[test]
fn a_non_finite_command_is_counted_and_the_previous_command_held() {
    struct Bad;
    impl Controller<f64> for Bad {
        fn step(
            &mut self,
            m: &Measurements<f64>,
            sp: &Setpoint<f64>,
            dt: f64,
        ) -> Result<Command<f64>, StepError<f64>> {
            let mut c = TinyPd::new(1.0, 1.0, 0.1).step(m, sp, dt)?;
            c.thrust_n = f64::NAN;
            Ok(c)
        }
        fn reset(&mut self) {}
        fn command_limits(&self) -> apm_core::safety::CommandLimits<f64> {
            tiny_limits()
        }

        fn hover_thrust_n(&self) -> f64 {
            3.53 * 9.81
        }
    }
    let plant = hover_plant(PlantConfig::paper(1), Vector3::zeros());
    let mut cl = ClosedLoop::with_default_rate(plant).unwrap();
    let rec = cl
        .step(&mut Bad, &Setpoint::hover(Vector3::zeros(), 0.0))
        .unwrap();
    assert_eq!(
        rec.outcome,
        apm_plant::StepOutcome::NonFiniteCommand { field: "thrust_n" }
    );
    // Before any command was sent, the held one is a level hover at m g.
    assert_eq!(rec.command.thrust_n, MG);
    assert_eq!(rec.command.attitude_rpy, [0.0, 0.0, 0.0]);
    assert_eq!((cl.nonfinite_commands(), cl.rejected_steps()), (1, 0));
    // The plant itself shrugs off NaN inner commands.
    let mut plant = hover_plant(PlantConfig::paper(1), Vector3::zeros());
    let cmd = apm_plant::InnerCommand {
        thrust_n: f64::NAN,
        attitude: UnitQuaternion::identity(),
        servo_angles_rad: [f64::NAN; 3],
        torque_caps_nm: [f64::INFINITY; 3],
    };
    for _ in 0..100 {
        plant.step(&cmd);
    }
    assert!(plant.state().is_finite());
}
