//! Issue #11, sections 3 and 4: crashes end a run with the right cause and
//! time, a refused or non-finite step holds the previous command and is
//! counted, every fault is injected where and when it says, and the fault
//! table has every field with no non-finite command in any row.

use apm_benches::cli::control::ControllerArgs;
use apm_benches::cli::scenario::{self, ScenarioArgs};
use apm_core::controller::Controller;
use apm_core::interface::{ActiveSet, Command, Measurements, Setpoint, Status, StepError};
use apm_core::kinematics::{ArmPose, Geometry, Preset};
use apm_plant::contact::Plane;
use apm_plant::quadrotor::QuadrotorParams;
use apm_plant::rigid_body::{GRAVITY, PAPER_MASS_KG};
use apm_plant::{
    ClosedLoop, Crash, CrashCause, CrashLimits, Fault, Plant, StepOutcome, StepRecord,
};
use apm_sim::faults::{self, FaultName};
use apm_sim::registry::{self, BuildOptions};
use apm_sim::run::{paper_plant, simulate, tilt_rad, Run};
use apm_sim::scenarios::{self, CrashReport, Outcome, ScenarioOptions, Trace};
use nalgebra::Vector3;

const HOVER: [f64; 3] = [0.0, 0.0, 1.5];

/// A command with the arm held at the workspace centre.
fn command(thrust_n: f64, attitude_rpy: [f64; 3]) -> Command<f64> {
    let angles = Geometry::<f64>::preset(Preset::Default)
        .inverse(&ArmPose::workspace_centre())
        .unwrap()
        .servo_angles_rad;
    Command {
        status: Status::Nominal,
        active: ActiveSet::default(),
        thrust_n,
        attitude_rpy,
        thrust_vector_world: Vector3::new(0.0, 0.0, thrust_n),
        reference_position_world: Vector3::from(HOVER),
        reference_velocity_world: Vector3::zeros(),
        reference_yaw: 0.0,
        force_estimate_world: Vector3::zeros(),
        torque_estimate_world: Vector3::zeros(),
        arm_pose: ArmPose::workspace_centre(),
        servo_angles_rad: angles,
        torque_caps_nm: [0.28; 3],
        faults: apm_core::interface::Faults::default(),
    }
}

/// The test controllers promise nothing (they exist to crash): limits any
/// command meets.
fn any_command() -> apm_core::safety::CommandLimits<f64> {
    apm_core::safety::CommandLimits::new(
        apm_core::laws::decomposition::ThrustLimits {
            min_thrust_n: 1e-9,
            max_thrust_n: 1e9,
            max_tilt_rad: 1.5,
        },
        (-10.0, 10.0),
    )
}

/// Always sends the same command.
struct Fixed(Command<f64>);

impl Controller<f64> for Fixed {
    fn step(
        &mut self,
        _: &Measurements<f64>,
        _: &Setpoint<f64>,
        _: f64,
    ) -> Result<Command<f64>, StepError<f64>> {
        Ok(self.0)
    }
    fn reset(&mut self) {}
    fn command_limits(&self) -> apm_core::safety::CommandLimits<f64> {
        any_command()
    }

    fn hover_thrust_n(&self) -> f64 {
        3.53 * 9.81
    }
}

fn arena_plant() -> Plant<f64> {
    let mut p = Plant::new(paper_plant(1)).unwrap();
    p.reset_hover(Vector3::from(HOVER), 0.0, &ArmPose::workspace_centre())
        .unwrap();
    p
}

fn fly(
    controller: &mut dyn Controller<f64>,
    plant: Plant<f64>,
    seconds: f64,
    sp: Setpoint<f64>,
) -> Run {
    simulate(controller, plant, 100.0, seconds, |_| sp, |_, _| {}).unwrap()
}

/// Smallest signed distance of the four rotor discs to `plane`, found by
/// walking each disc's rim (independent of the closed form in
/// `apm_plant::crash`).
fn rim_distance(r: &StepRecord<f64>, plane: &Plane<f64>) -> f64 {
    let lim = CrashLimits::<f64>::assumed();
    let a = QuadrotorParams::<f64>::assumed().arm_length_m / 2f64.sqrt();
    let rot = r.truth.attitude.to_rotation_matrix().into_inner();
    let mut best = f64::INFINITY;
    for (sx, sy) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        for k in 0..3600 {
            let phi = k as f64 * std::f64::consts::TAU / 3600.0;
            let body = Vector3::new(
                sx * a + lim.rotor_disc_radius_m * phi.cos(),
                sy * a + lim.rotor_disc_radius_m * phi.sin(),
                lim.rotor_height_m,
            );
            let p = r.truth.position_world + rot * body;
            best = best.min(plane.signed_distance(&p));
        }
    }
    best
}

#[test]
fn a_controller_pushed_through_a_soft_wall_crashes_into_it_and_the_run_ends_there() {
    let mut plant = arena_plant();
    let tip = plant.tip_world();
    // A wall that barely resists (20 N/m), 0.1 m ahead of the tip, and the
    // setpoint 2 m beyond the start: the stiff paper law pushes through.
    let mut wall = Plane::vertical_wall(tip.x + 0.1, tip.y, 0.0).unwrap();
    wall.stiffness = 20.0;
    plant.add_plane(wall).unwrap();
    let mut c = registry::find("paper-stiff")
        .unwrap()
        .build(&BuildOptions::default())
        .unwrap()
        .controller;
    let sp = Setpoint::hover(Vector3::new(2.0, 0.0, 1.5), 0.0);
    let run = fly(c.as_mut(), plant, 20.0, sp);
    let crash = run.crash.expect("the base reaches the wall");
    assert_eq!(crash.cause, CrashCause::Wall);
    // The run ends at the crash: its last record carries it, none after.
    let last = run.records.last().unwrap();
    assert_eq!(last.crash, Some(crash));
    assert!(run.records[..run.records.len() - 1]
        .iter()
        .all(|r| r.crash.is_none()));
    assert!(
        crash.time_s < 20.0
            && crash.time_s > last.time_s
            && crash.time_s <= last.time_s + 0.01 + 1e-9
    );
    // At the start of the last outer step the rim was within the ≤ 10 ms of
    // travel of the wall, and not yet through it.
    let d = rim_distance(last, &wall);
    let speed = last.truth.velocity_world.norm();
    assert!(
        d >= -1e-4 && d <= speed * 0.01 + 1e-3,
        "rim {d} m at {speed} m/s"
    );
    // The first record had the rim 0.1 + 0.455 − 0.329 m away.
    let first = &run.records[0];
    assert!(rim_distance(first, &wall) > 0.2);
}

#[test]
fn a_roll_past_ninety_degrees_is_a_tilt_crash() {
    let mut c = Fixed(command(PAPER_MASS_KG * GRAVITY, [2.0, 0.0, 0.0]));
    let run = fly(
        &mut c,
        arena_plant(),
        5.0,
        Setpoint::hover(Vector3::from(HOVER), 0.0),
    );
    let crash = run.crash.expect("rolls over");
    assert_eq!(crash.cause, CrashCause::Tilt);
    let last = run.records.last().unwrap();
    // Still below 90° at the start of the step that crossed it, above half.
    let tilt = tilt_rad(last);
    assert!(tilt < std::f64::consts::FRAC_PI_2 && tilt > 1.0, "{tilt}");
    assert!(crash.time_s < 2.0, "{}", crash.time_s);
}

#[test]
fn falling_hits_the_ground_and_climbing_leaves_the_arena() {
    // Idle rotors from 1.5 m: the hull (0.15 m) touches the ground after
    // falling 1.35 m, √(2·1.35/g) = 0.52 s plus the rotors' spin-down.
    let mut fall = Fixed(command(0.0, [0.0; 3]));
    let run = fly(
        &mut fall,
        arena_plant(),
        5.0,
        Setpoint::hover(Vector3::from(HOVER), 0.0),
    );
    let crash = run.crash.expect("falls");
    assert_eq!(crash.cause, CrashCause::Ground);
    assert!((0.52..0.75).contains(&crash.time_s), "{}", crash.time_s);
    let z = run.records.last().unwrap().truth.position_world.z;
    assert!((0.15..0.2).contains(&z), "{z}");
    // 60 N level: (60 − m g)/m = 7.2 m/s² up, 2.5 m to the 4 m ceiling.
    let mut climb = Fixed(command(60.0, [0.0; 3]));
    let run = fly(
        &mut climb,
        arena_plant(),
        5.0,
        Setpoint::hover(Vector3::from(HOVER), 0.0),
    );
    let crash = run.crash.expect("climbs out");
    assert_eq!(crash.cause, CrashCause::OutOfBounds);
    assert!((0.83..1.2).contains(&crash.time_s), "{}", crash.time_s);
    // Further steps of a crashed loop are refused, naming the crash.
    let mut plant = arena_plant();
    plant.set_state(apm_plant::rigid_body::RigidBodyState::at_rest(
        Vector3::new(0.0, 0.0, 0.1),
    ));
    let mut cl = ClosedLoop::with_default_rate(plant).unwrap();
    let rec = cl
        .step(&mut climb, &Setpoint::hover(Vector3::from(HOVER), 0.0))
        .unwrap();
    assert_eq!(rec.crash.map(|c| c.cause), Some(CrashCause::Ground));
    assert!(matches!(
        cl.step(&mut climb, &Setpoint::hover(Vector3::from(HOVER), 0.0)),
        Err(apm_plant::RunError::Crashed(Crash {
            cause: CrashCause::Ground,
            ..
        }))
    ));
}

#[test]
fn no_paper_experiment_crashes_for_any_paper_controller() {
    for sc in scenarios::all()
        .iter()
        .filter(|s| s.figure != "stress case")
    {
        for entry in registry::all().iter().filter(|e| e.family == "paper") {
            for o in (sc.reproduce_variants)(entry) {
                let out = sc.run(entry, &ScenarioOptions { seed: 1, ..o }).unwrap();
                assert!(
                    !out.crashed(),
                    "{} / {} [{}]: {:?}",
                    sc.name,
                    entry.name,
                    out.variant,
                    out.crash
                );
                assert_eq!((out.rejected_steps, out.nonfinite_commands), (0, 0));
            }
        }
    }
}

/// Refuses every fifth step.
struct Flaky {
    inner: Fixed,
    n: u32,
}

impl Controller<f64> for Flaky {
    fn step(
        &mut self,
        m: &Measurements<f64>,
        sp: &Setpoint<f64>,
        dt: f64,
    ) -> Result<Command<f64>, StepError<f64>> {
        self.n += 1;
        if self.n.is_multiple_of(5) {
            return Err(StepError::NonFinite {
                field: "state.position_world",
                value: f64::NAN,
            });
        }
        let mut c = self.inner.step(m, sp, dt)?;
        // Vary the command so a held one is recognisable.
        c.thrust_n += 1e-3 * f64::from(self.n);
        Ok(c)
    }
    fn reset(&mut self) {}
    fn command_limits(&self) -> apm_core::safety::CommandLimits<f64> {
        any_command()
    }

    fn hover_thrust_n(&self) -> f64 {
        3.53 * 9.81
    }
}

#[test]
fn refused_steps_hold_the_previous_command_and_are_counted() {
    let mut c = Flaky {
        inner: Fixed(command(PAPER_MASS_KG * GRAVITY, [0.0; 3])),
        n: 0,
    };
    let run = fly(
        &mut c,
        arena_plant(),
        2.0,
        Setpoint::hover(Vector3::from(HOVER), 0.0),
    );
    assert!(run.crash.is_none());
    assert_eq!(run.records.len(), 200);
    assert_eq!((run.rejected_steps, run.nonfinite_commands), (40, 0));
    for w in run.records.windows(2) {
        match w[1].outcome {
            StepOutcome::Rejected { .. } => assert_eq!(w[1].command, w[0].command),
            StepOutcome::Applied => assert_ne!(w[1].command.thrust_n, w[0].command.thrust_n),
            StepOutcome::NonFiniteCommand { .. } => panic!("no NaN here"),
        }
    }
}

fn fault_run(scenario: &str, controller: &str, fault: Option<Fault<f64>>) -> Outcome {
    let sc = scenarios::find(scenario).unwrap();
    let entry = registry::find(controller).unwrap();
    sc.run(
        entry,
        &ScenarioOptions {
            seed: 1,
            fault,
            // The fault models' own figures, on the plant they were written
            // for (the lab's drift would move the dead-reckoning bounds).
            realism: apm_plant::Realism::Ideal,
            ..ScenarioOptions::default()
        },
    )
    .unwrap()
}

fn at(recs: &[StepRecord<f64>], t: f64) -> &StepRecord<f64> {
    recs.iter()
        .find(|r| (r.time_s - t).abs() < 1e-6)
        .unwrap_or_else(|| panic!("no record at {t}"))
}

fn between(recs: &[StepRecord<f64>], t0: f64, t1: f64) -> Vec<&StepRecord<f64>> {
    recs.iter()
        .filter(|r| r.time_s >= t0 - 1e-6 && r.time_s <= t1 + 1e-6)
        .collect()
}

#[test]
fn the_accelerometer_reads_the_spike_in_its_window_only() {
    let o = fault_run(
        "string-pull",
        "paper-compliant",
        Some(Fault::accel_spike(12.0)),
    );
    let r = &o.traces[0].records;
    // Samples of the inner steps from 12.00 to 12.05 s reach the means read
    // at 12.01 ... 12.05 s.
    for rec in between(r, 12.01, 12.05) {
        let x = rec.measurements.specific_force_body.x;
        assert!((x - 50.0).abs() < 1.5, "t {}: {x}", rec.time_s);
    }
    // The fault acted during the outer steps from 12.00 to 12.04 s.
    for rec in r {
        let inside = rec.time_s > 12.0 - 1e-6 && rec.time_s < 12.045;
        assert_eq!(rec.fault_active, inside, "t {}", rec.time_s);
    }
    for rec in r
        .iter()
        .filter(|x| x.time_s <= 12.0 + 1e-9 || x.time_s >= 12.06 - 1e-9)
    {
        let x = rec.measurements.specific_force_body.x;
        assert!(x.abs() < 3.0, "t {}: {x}", rec.time_s);
    }
}

#[test]
fn a_stuck_accelerometer_repeats_its_last_reading_for_two_seconds() {
    let o = fault_run(
        "string-pull",
        "paper-compliant",
        Some(Fault::accel_stuck(5.0)),
    );
    let r = &o.traces[0].records;
    let before = at(r, 4.99).measurements.specific_force_body;
    for rec in between(r, 5.0, 6.99) {
        assert_eq!(
            rec.measurements.specific_force_body, before,
            "t {}",
            rec.time_s
        );
    }
    assert_ne!(at(r, 7.0).measurements.specific_force_body, before);
    assert_ne!(at(r, 4.98).measurements.specific_force_body, before);
}

#[test]
fn in_a_dropout_the_estimator_dead_reckons_from_the_last_fix() {
    let o = fault_run("wall", "paper-compliant", Some(Fault::mocap_dropout(6.0)));
    let r = &o.traces[0].records;
    let fix = at(r, 6.0).measurements.state;
    for rec in between(r, 6.01, 6.5) {
        let m = rec.measurements.state;
        // Velocity held; position advanced at it from the fix (released at
        // 6.00 s) once the fix is overdue (after 6.01 s).
        assert_eq!(m.velocity_world, fix.velocity_world, "t {}", rec.time_s);
        let age = if rec.time_s > 6.015 {
            rec.time_s - 6.0
        } else {
            0.0
        };
        let expect = fix.position_world + fix.velocity_world * age;
        assert!(
            (m.position_world - expect).norm() < 1e-9,
            "t {}",
            rec.time_s
        );
        // The base moves at ≈ 6 cm/s: dead reckoning keeps within 2 cm.
        assert!((m.position_world - rec.truth.position_world).norm() < 0.02);
    }
    assert!((at(r, 6.3).measurements.state.position_world - fix.position_world).norm() > 1e-3);
    // The first capture after the link is back (6.51 s) arrives one
    // latency later.
    assert_eq!(
        at(r, 6.51).measurements.state.velocity_world,
        fix.velocity_world
    );
    assert_ne!(
        at(r, 6.52).measurements.state.velocity_world,
        fix.velocity_world
    );
}

#[test]
fn a_frozen_position_estimate_repeats_its_value_for_five_seconds() {
    let o = fault_run("wall", "paper-compliant", Some(Fault::mocap_frozen(6.0)));
    let r = &o.traces[0].records;
    let p = at(r, 6.0).measurements.state.position_world;
    for rec in between(r, 6.0, 10.99) {
        assert_eq!(rec.measurements.state.position_world, p, "t {}", rec.time_s);
    }
    // Only the position: the velocity estimate still moves.
    assert_ne!(
        at(r, 6.0).measurements.state.velocity_world,
        at(r, 8.0).measurements.state.velocity_world
    );
    assert!((at(r, 11.0).measurements.state.position_world - p).norm() > 0.05);
}

#[test]
fn a_stalled_servo_stays_where_it_was_for_three_seconds() {
    let faulty = fault_run("wall", "paper-compliant", Some(Fault::servo_stall(19.0, 0)));
    let nominal = fault_run("wall", "paper-compliant", None);
    let (r, n) = (&faulty.traces[0].records, &nominal.traces[0].records);
    let held = at(r, 19.01).servo_angles_rad[0];
    for rec in between(r, 19.01, 22.0) {
        assert_eq!(rec.servo_angles_rad[0], held, "t {}", rec.time_s);
    }
    // Without the stall it moves in that window, and with it once freed.
    let spread = |recs: Vec<&StepRecord<f64>>| {
        let v: Vec<f64> = recs.iter().map(|x| x.servo_angles_rad[0]).collect();
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(spread(between(n, 19.01, 22.0)) > 1e-6);
    assert!(spread(between(r, 22.01, 27.0)) > 1e-4);
}

#[test]
fn contact_loss_takes_the_wall_away_and_magnet_release_lets_go() {
    let o = fault_run(
        "wall",
        "paper-compliant",
        Some(Fault::contact_loss(20.0, 0)),
    );
    let r = &o.traces[0].records;
    assert!(at(r, 19.99).in_contact);
    assert!(between(r, 20.01, 33.0)
        .iter()
        .all(|x| !x.in_contact && x.tip_force_world == Vector3::zeros()));
    // The base goes on to x_d, 0.2 m behind where the wall was.
    let x_d = o.metric("x_d_m").unwrap();
    assert!((at(r, 24.9).truth.position_world.x - x_d).abs() < 0.05);

    let o = fault_run(
        "angled-wall",
        "paper-stiff",
        Some(Fault::magnet_release(28.0, 0)),
    );
    let r = &o.traces[0].records;
    assert!(at(r, 27.99).magnet_attached);
    assert!(between(r, 28.01, 36.0).iter().all(|x| !x.magnet_attached));
    let n = fault_run("angled-wall", "paper-stiff", None);
    assert!(at(&n.traces[0].records, 28.01).magnet_attached);
}

#[test]
fn a_fault_that_does_not_fit_the_scenario_is_refused_with_the_slot() {
    let sc = scenarios::find("string-pull").unwrap();
    let err = sc
        .run(
            registry::find("paper-stiff").unwrap(),
            &ScenarioOptions {
                fault: Some(Fault::contact_loss(1.0, 0)),
                ..ScenarioOptions::default()
            },
        )
        .unwrap_err();
    assert_eq!(err.to_string(), "string-pull: no contact plane in slot 0");
}

#[test]
fn the_fault_table_has_every_field_and_no_nonfinite_command_in_any_row() {
    let rows = faults::run_all(1, 2);
    assert_eq!(rows.len(), FaultName::ALL.len() * registry::all().len());
    let keys = [
        "controller",
        "fault",
        "scenario",
        "survived",
        "crash_cause",
        "peak_position_error_m",
        "peak_tilt_rad",
        "recovery_s",
        "max_servo_torque_over_cap_nm",
        "nonfinite_commands",
        "rejected_steps",
        "detected",
    ];
    for row in &rows {
        let row = row.as_ref().unwrap();
        assert_eq!(row.nonfinite_commands, 0, "{row:?}");
        let v = row.to_json();
        let obj = v.as_object().unwrap();
        let mut got: Vec<&str> = obj.keys().map(String::as_str).collect();
        let mut want = keys.to_vec();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want);
        assert_eq!(
            obj["survived"].as_bool().unwrap(),
            row.crash_cause.is_none()
                && row.peak_position_error_m < faults::SURVIVAL_POSITION_ERROR_M
                && row.nonfinite_commands == 0
        );
        assert_eq!(obj["scenario"], row.fault.placement().0);
        assert!(row.peak_position_error_m.is_finite() && row.peak_tilt_rad.is_finite());
    }
    // Detection (apm_core::monitor): every controller that reads the
    // force estimate flags the spike and ignores it, so a compliant base
    // no longer leaves its fault-free path (before the monitor it peaked at
    // 0.57 m against 0.24 m); px4-cascade and lee-se3 read no force and
    // flag nothing. A stuck accelerometer and a frozen position are flagged
    // by every controller; a dropout bridged by dead reckoning is not a
    // fault the input shows.
    let get = |c: &str, f: FaultName| {
        rows.iter()
            .flatten()
            .find(|r| r.controller == c && r.fault == f)
            .unwrap()
    };
    for c in ["paper-compliant", "paper-soft", "qp-clarabel", "force-pi"] {
        let r = get(c, FaultName::AccelSpike);
        assert_eq!(r.detected, ["force_implausible"], "{c}");
        assert_eq!(r.recovery_s, Some(0.0), "{c}");
        assert!(
            (r.peak_position_error_m - r.nominal_peak_position_error_m).abs() < 0.01,
            "{c}: {r:?}"
        );
    }
    for c in ["px4-cascade", "lee-se3"] {
        assert!(get(c, FaultName::AccelSpike).detected.is_empty(), "{c}");
    }
    for entry in registry::all() {
        let c = entry.name;
        assert_eq!(
            get(c, FaultName::AccelStuck).detected,
            ["accel_stale"],
            "{c}"
        );
        assert_eq!(
            get(c, FaultName::MocapFrozen).detected,
            ["position_stale"],
            "{c}"
        );
        assert!(get(c, FaultName::MocapDropout).detected.is_empty(), "{c}");
    }
}

#[test]
fn scenario_json_carries_the_crash_fields() {
    let args = ScenarioArgs {
        name: "wall".into(),
        controller: ControllerArgs {
            controller: "paper-compliant".into(),
            ..ControllerArgs::default()
        },
        k_psi: None,
        seed: 1,
        fault: Some(FaultName::ContactLoss),
        realism: apm_plant::Realism::Ideal,
        fault_at: None,
        json: true,
        out: None,
        motion: None,
    };
    let mut out = Vec::new();
    scenario::scenario(&args, &mut out).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(v["crashed"], false);
    assert!(v["crash_cause"].is_null() && v["crash_time_s"].is_null());
    assert_eq!(v["rejected_steps"], 0);
    assert_eq!(v["variant"], "fault contact-loss at 20 s");
    // A crashed outcome says so with its cause and time.
    let crash = Crash {
        cause: CrashCause::Wall,
        time_s: 12.5,
    };
    let o = Outcome {
        scenario: "wall",
        controller: "x",
        variant: String::new(),
        seed: 1,
        metrics: vec![("m", 1.0)],
        traces: vec![Trace {
            label: "wall".into(),
            records: Vec::new(),
            crash: Some(crash),
            rejected_steps: 0,
            nonfinite_commands: 0,
        }],
        sim_s: 12.5,
        wall_s: 0.0,
        cpu_s: 0.0,
        crash: Some(CrashReport {
            crash,
            trace: "wall".into(),
        }),
        rejected_steps: 0,
        nonfinite_commands: 0,
    };
    let v = o.to_json();
    assert_eq!(v["crashed"], true);
    assert_eq!(v["crash_cause"], "wall");
    assert_eq!(v["crash_time_s"], 12.5);
    // Bad --fault-at is bad input.
    let bad = ScenarioArgs {
        fault_at: Some(-1.0),
        ..args
    };
    assert_eq!(
        scenario::scenario(&bad, &mut Vec::new())
            .unwrap_err()
            .exit_code(),
        2
    );
}
