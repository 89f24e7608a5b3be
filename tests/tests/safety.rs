//! Flight-grade safety across the registry: the
//! issue's own overflowing frame through `apm step`, the shared input
//! envelope, and the fault monitor's silence in the paper's experiments.

use apm_benches::cli::control::{self, ControllerArgs};
use apm_core::interface::Faults;
use apm_core::{Measurements, Setpoint, StepError};
use apm_sim::registry::{self, BuildOptions};
use apm_sim::scenarios::{self, ScenarioOptions};
use nalgebra::Vector3;

const HOVER: &str = r#"{"dt": 0.01, "state": {"p": [0,0,1], "v": [0,0,0], "q": [1,0,0,0], "omega": [0,0,0]}, "accel_body": [0,0,9.81], "reference": {"p": [0,0,1], "v": [0,0,0], "a": [0,0,0], "yaw": 0}}"#;

fn step_lines(controller: &str, lines: &[String]) -> Vec<serde_json::Value> {
    let args = ControllerArgs {
        controller: controller.to_string(),
        ..ControllerArgs::default()
    };
    let mut out = Vec::new();
    control::step(&args, lines.join("\n").as_bytes(), &mut out).unwrap();
    String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn the_issues_overflowing_frame_is_clamped_by_every_controller_naming_the_field() {
    // A hovering frame whose reference.v is [0, -1e300, 0.28]: on an early
    // main, eq. 9 overflowed and `apm step` printed nulls as "saturated";
    // then it was refused; now the setpoint is clamped into the envelope
    // (|v| <= 50 m/s per axis), as PX4 constrains its setpoints, and the step
    // runs, saturated, with the field's bit.
    let bad = HOVER.replace(r#""v": [0,0,0], "a""#, r#""v": [0.0, -1e+300, 0.28], "a""#);
    assert_ne!(bad, HOVER);
    for entry in registry::all() {
        let out = step_lines(
            entry.name,
            &[HOVER.to_string(), bad.clone(), HOVER.to_string()],
        );
        assert_eq!(out.len(), 3);
        // Saturated; a QP variant whose program then limits the thrust
        // says constrained.
        let status = out[1]["status"].as_str().unwrap();
        assert!(
            status == "saturated" || (entry.family == "qp" && status == "constrained"),
            "{}: {}",
            entry.name,
            out[1]
        );
        let active: Vec<&str> = out[1]["active"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert!(
            active.contains(&"setpoint_velocity"),
            "{}: {active:?}",
            entry.name
        );
        assert!(
            !out[1].to_string().contains("null"),
            "{}: {}",
            entry.name,
            out[1]
        );
        let thrust = out[1]["thrust_n"].as_f64().unwrap();
        assert!(thrust.is_finite() && thrust <= 2.2 * 3.53 * 9.81 * (1.0 + 1e-9));

        // The good frames around it are commands, identical (the rejection
        // changed nothing), with no null anywhere.
        for line in [&out[0], &out[2]] {
            assert_ne!(line["status"], "rejected", "{}: {line}", entry.name);
            assert!(!line.to_string().contains("null"), "{}: {line}", entry.name);
        }
        let mut a = out[0].clone();
        let mut b = out[2].clone();
        // Filters advance between the two good frames; the arm and the
        // thrust of a still hover do not.
        for v in [&mut a, &mut b] {
            v.as_object_mut().unwrap().retain(|k, _| {
                matches!(k.as_str(), "servo_angles_rad" | "torque_caps_nm" | "status")
            });
        }
        assert_eq!(a, b, "{}", entry.name);
    }
}

#[test]
fn every_controller_refuses_the_same_out_of_envelope_input_with_the_same_error() {
    let hover = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
    let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
    type Poke = fn(&mut Measurements<f64>, &mut f64);
    let cases: [(&str, Poke); 7] = [
        ("state.position_world", |m, _| {
            m.state.position_world.x = 1.0e4 * (1.0 + 1e-15)
        }),
        ("state.velocity_world", |m, _| {
            m.state.velocity_world.z = -51.0
        }),
        ("state.angular_velocity_body", |m, _| {
            m.state.angular_velocity_body.y = 36.0
        }),
        ("specific_force_body", |m, _| {
            m.specific_force_body.x = 1e300
        }),
        ("servo_torques_nm", |m, _| {
            m.servo_torques_nm = Some([0.0, 0.0, -5.5])
        }),
        ("dt", |_, dt| *dt = 1e-310),
        ("dt", |_, dt| *dt = 0.0019),
    ];
    for entry in registry::all() {
        let mut c = entry.build(&BuildOptions::default()).unwrap().controller;
        let reference = c.step(&hover, &sp, 0.01).unwrap();
        for (field, poke) in cases {
            let (mut m, mut dt) = (hover, 0.01);
            poke(&mut m, &mut dt);
            match c.step(&m, &sp, dt) {
                Err(StepError::OutOfRange { field: f, .. }) => assert_eq!(f, field),
                Err(StepError::TimeStep { dt: got, min, .. }) => {
                    assert_eq!(field, "dt");
                    assert_eq!(got, dt);
                    assert_eq!(min, 0.002);
                }
                other => panic!("{} {field}: {other:?}", entry.name),
            }
        }
        // Inside the envelope by one step: accepted. The state the refusals
        // left is the one of a controller that saw only good frames.
        let mut fresh = entry.build(&BuildOptions::default()).unwrap().controller;
        fresh.step(&hover, &sp, 0.01).unwrap();
        let a = c.step(&hover, &sp, 0.01).unwrap();
        let b = fresh.step(&hover, &sp, 0.01).unwrap();
        assert_eq!(a, b, "{}", entry.name);
        assert_eq!(reference.torque_caps_nm, a.torque_caps_nm);
        let mut edge = hover;
        edge.state.velocity_world.x = 50.0;
        edge.specific_force_body.z = 160.0;
        let cmd = c.step(&edge, &sp, 0.04).unwrap();
        c.command_limits().check(&cmd).unwrap();
    }
}

/// A finite setpoint outside the envelope is clamped into it by every
/// controller: the step runs, `saturated`, with the bit of the field, and
/// the command is the one of the clamped setpoint, bit for bit. (PX4's own
/// PositionControlTest feeds −100 m/s² and 59 m/s setpoints.)
#[test]
fn every_controller_clamps_the_same_out_of_envelope_setpoint_naming_the_field() {
    use apm_core::interface::{ActiveSet, Status};
    let hover = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
    let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
    type Poke = fn(&mut Setpoint<f64>);
    let cases: [(u16, Poke, Poke); 6] = [
        (
            ActiveSet::SETPOINT_ACCELERATION,
            |s| s.acceleration_world.y = f64::MAX,
            |s| s.acceleration_world.y = 50.0,
        ),
        (
            ActiveSet::SETPOINT_ACCELERATION,
            |s| s.acceleration_world.z = -100.0,
            |s| s.acceleration_world.z = -50.0,
        ),
        (
            ActiveSet::SETPOINT_VELOCITY,
            |s| s.velocity_world.x = 59.0,
            |s| s.velocity_world.x = 50.0,
        ),
        (
            ActiveSet::SETPOINT_POSITION,
            |s| s.position_world.y = -1e9,
            |s| s.position_world.y = -1e4,
        ),
        (
            ActiveSet::SETPOINT_YAW,
            |s| s.yaw = 1.0e3 + 1.0,
            |s| s.yaw = apm_core::rotation::wrap_pi((1.0e3 + 1.0) % core::f64::consts::TAU),
        ),
        (
            ActiveSet::SETPOINT_ARM,
            |s| {
                s.ee_desired = Some(apm_core::kinematics::ArmPose {
                    z_e: 3.0,
                    theta_e: 0.0,
                    psi_e: -9.0,
                })
            },
            |s| {
                s.ee_desired = Some(apm_core::kinematics::ArmPose {
                    z_e: 1.0,
                    theta_e: 0.0,
                    psi_e: -core::f64::consts::PI,
                })
            },
        ),
    ];
    for entry in registry::all() {
        for (bit, outside, clamped) in cases {
            let mut a = entry.build(&BuildOptions::default()).unwrap().controller;
            let mut b = entry.build(&BuildOptions::default()).unwrap().controller;
            let (mut s, mut t) = (sp, sp);
            outside(&mut s);
            clamped(&mut t);
            let x = a
                .step(&hover, &s, 0.01)
                .unwrap_or_else(|e| panic!("{}: {e}", entry.name));
            let y = b.step(&hover, &t, 0.01).unwrap();
            assert!(x.active.contains(bit), "{}: {:?}", entry.name, x.active);
            assert!(
                matches!(
                    x.status,
                    Status::Saturated | Status::ArmHeld | Status::Constrained
                ),
                "{}: {:?}",
                entry.name,
                x.status
            );
            // The same command as the clamped setpoint's, but for the bit.
            let mut x_bits = x;
            x_bits.active = y.active;
            x_bits.status = y.status;
            assert_eq!(x_bits, y, "{}", entry.name);
            a.command_limits().check(&x).unwrap();
        }
    }
}

#[test]
fn the_fault_monitor_raises_no_false_alarm_in_the_paper_experiments() {
    // Every scenario of `apm reproduce` for the paper's controllers, with
    // the plant's sensor noise. A stale-sensor flag would be false (no
    // sensor fails there). An implausible-force flag is true only when the
    // plant really pushed the base harder than its thrust limit over the
    // accelerometer's window (the tip's peak force of the step before the
    // reading): a contact impact, which the estimate then ignores.
    let lambda_max = apm_core::paper::PaperConfig::<f64>::stiff()
        .thrust
        .max_thrust_n;
    let mut impacts = 0;
    for sc in scenarios::all() {
        for entry in registry::all().iter().filter(|e| e.family == "paper") {
            for mut options in (sc.reproduce_variants)(entry) {
                options.seed = ScenarioOptions::DEFAULT_SEED;
                let outcome = match sc.run(entry, &options) {
                    Ok(o) => o,
                    Err(e) if e.is_unsupported() => continue,
                    Err(e) => panic!("{} {}: {e}", sc.name, entry.name),
                };
                if outcome.crashed() {
                    // A crashed run's last steps are anything but nominal
                    // (workspace-limits' stress case crashes two of them).
                    continue;
                }
                for trace in &outcome.traces {
                    for (k, r) in trace.records.iter().enumerate() {
                        let f = r.command.faults;
                        let what =
                            format!("{} {} {} t={}", sc.name, entry.name, trace.label, r.time_s);
                        assert!(
                            !f.contains(Faults::ACCEL_STALE) && !f.contains(Faults::POSITION_STALE),
                            "{what}: {f:?}"
                        );
                        if f.contains(Faults::FORCE_IMPLAUSIBLE) {
                            let peak = trace.records[k.saturating_sub(1)].tip_force_peak_n;
                            assert!(peak > lambda_max, "{what}: peak {peak} N");
                            impacts += 1;
                        }
                    }
                }
            }
        }
    }
    // Impacts are rare: a handful of steps over every run.
    assert!(impacts < 20, "{impacts}");
}

#[test]
fn a_line_that_is_not_utf8_is_rejected_and_the_stream_goes_on() {
    let args = ControllerArgs {
        controller: "paper-compliant".to_string(),
        ..ControllerArgs::default()
    };
    let mut input = HOVER.as_bytes().to_vec();
    input.extend_from_slice(b"\n{\"dt\": \xff\xfe}\r\n");
    input.extend_from_slice(HOVER.as_bytes());
    input.push(b'\n');
    let mut out = Vec::new();
    control::step(&args, input.as_slice(), &mut out).unwrap();
    let lines: Vec<serde_json::Value> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[1]["status"], "rejected");
    assert_eq!(lines[1]["error"], "bad frame: not UTF-8");
    assert_ne!(lines[2]["status"], "rejected");
}
