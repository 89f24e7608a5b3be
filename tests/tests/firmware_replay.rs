//! The host's half of the firmware example (`firmware/`, run under QEMU by
//! `scripts/firmware-check`): the frame sequence holds what it says, the
//! record format round-trips, the comparison refuses what it must, and the
//! `f32` tolerance passes an honest `f32` run (the host's own) while it
//! catches a modelling error of a ten-thousandth.

use apm_core::paper::PaperController;
use apm_core::{Command, Controller, StepError};
use apm_replay::compare::{deviation, Comparison, Mismatch, TOLERANCE};
use apm_replay::controllers::{
    self, replay, replay_all, PaperMode, FORCE_PI, LEE_SE3, NAMES, PAPER, PX4, QP_DENSE,
};
use apm_replay::frames::{frame, frames, phase, Extreme, Frame, Invalid, Phase, FRAME_COUNT};
use apm_replay::record::{
    parse_line, write_step, Line, Metrics, Outcome, ParseError, StepRecord, FIELDS,
};

type Outcomes<T> = Vec<(&'static str, usize, Result<Command<T>, StepError<T>>)>;

fn run<T: apm_core::Real>(convert: impl Fn(&Frame<f32>) -> Frame<T>) -> Outcomes<T> {
    let mut out = Vec::new();
    replay_all(convert, |name, i, r| out.push((name, i, *r))).expect("default configs are valid");
    out
}

fn records<T: apm_core::Real + Into<f64>>(outcomes: &Outcomes<T>) -> Vec<StepRecord<'static>> {
    outcomes
        .iter()
        .map(|(name, i, r)| StepRecord::from_outcome(name, *i, Metrics::default(), r))
        .collect()
}

fn index_of(p: Phase) -> usize {
    (0..FRAME_COUNT)
        .find(|&i| phase(i) == Some(p))
        .expect("every phase is in the sequence")
}

#[test]
fn the_sequence_has_its_phases_and_plausible_kinematics() {
    assert_eq!(frames().count(), FRAME_COUNT);
    assert!(frame(FRAME_COUNT).is_none() && phase(FRAME_COUNT).is_none());
    // Hover: unit attitude, the accelerometer reads g within the noise.
    let hover = frame(0).unwrap().measurements;
    assert!((hover.state.attitude.norm() - 1.0).abs() < 1e-6);
    let g = hover.specific_force_body;
    assert!((g.z - 9.81).abs() < 0.06 && g.x.abs() < 0.06 && g.y.abs() < 0.06);
    // The step disturbance has pushed the base 0.12 m along y by its end.
    let last = index_of(Phase::Push) - 1;
    let y = frame(last).unwrap().measurements.state.position_world.y;
    assert!((y - 0.12).abs() < 0.01, "y = {y}");
    // The base has closed in on the new setpoint by the end of the arm
    // sweep (97.6 % of the way), continuously (no jump between phases).
    let extremes = index_of(Phase::Extreme(Extreme::LargestDt));
    let p = frame(extremes - 1)
        .unwrap()
        .measurements
        .state
        .position_world;
    let gap = (p - nalgebra::Vector3::new(0.5, -0.3, 1.3)).norm();
    assert!(gap > 0.005 && gap < 0.02, "{gap}");
    let arm = index_of(Phase::ArmSweep);
    let step = |i: usize| {
        (frame(i).unwrap().measurements.state.position_world
            - frame(i - 1).unwrap().measurements.state.position_world)
            .norm()
    };
    assert!(step(arm) < 0.02, "{}", step(arm));
    // Each extreme and each invalid frame appears exactly once.
    let extremes = (0..FRAME_COUNT)
        .filter(|&i| matches!(phase(i), Some(Phase::Extreme(_))))
        .count();
    let invalids = (0..FRAME_COUNT)
        .filter(|&i| matches!(phase(i), Some(Phase::Invalid(_))))
        .count();
    assert_eq!((extremes, invalids), (12, 11));
    let q = frame(index_of(Phase::Extreme(Extreme::QuaternionAtTolerance)))
        .unwrap()
        .measurements
        .state
        .attitude
        .norm();
    assert!((q - 1.0009).abs() < 1e-6, "{q}");
}

#[test]
fn every_controller_rejects_the_invalid_frames_and_accepts_the_extremes() {
    let outcomes = run(Frame::to_f64);
    for (name, i, r) in &outcomes {
        match phase(*i).unwrap() {
            Phase::Invalid(Invalid::VelocityOnlySetpoint) if *name == PX4 => {
                // NaN means "not controlled" in PX4: a velocity setpoint.
                assert!(r.is_ok(), "{name} {i}: {r:?}")
            }
            Phase::Invalid(kind) => {
                let e = r.as_ref().expect_err("an invalid frame is rejected");
                let expected = match kind {
                    Invalid::ZeroDt | Invalid::LongDt | Invalid::NanDt => "time-step",
                    Invalid::NonUnitQuaternion => "non-unit-quaternion",
                    _ => "non-finite",
                };
                assert_eq!(apm_replay::record::rejection(e).0, expected, "{name} {i}");
            }
            Phase::Extreme(x) => {
                let c = r
                    .as_ref()
                    .unwrap_or_else(|e| panic!("{name} {i} {x:?}: {e}"));
                // qp-dense keeps the arm inside its workspace instead (its
                // pose rows bind: `constrained`).
                if matches!(x, Extreme::UnreachableArm | Extreme::ArmBoxCorner) && *name != QP_DENSE
                {
                    assert_eq!(c.status.as_str(), "arm-held", "{name} {x:?}");
                }
                if x == Extreme::FarAway {
                    // qp-dense's program binds there, and says so (as the
                    // registry's qp-dense does).
                    let expected = if *name == QP_DENSE {
                        "constrained"
                    } else {
                        "saturated"
                    };
                    assert_eq!(c.status.as_str(), expected, "{name} {x:?}");
                }
            }
            _ => assert!(r.is_ok(), "{name} {i}: {r:?}"),
        }
    }
    let rejected = |n: &str| {
        outcomes
            .iter()
            .filter(|(name, _, r)| *name == n && r.is_err())
            .count()
    };
    // Every invalid frame, but PX4's velocity setpoint.
    let counts: Vec<usize> = NAMES.iter().map(|n| rejected(n)).collect();
    let expected: Vec<usize> = NAMES
        .iter()
        .map(|n| if *n == PX4 { 10 } else { 11 })
        .collect();
    assert_eq!(counts, expected, "{NAMES:?}");
}

#[test]
fn the_host_f32_run_agrees_with_the_f64_run_well_inside_the_tolerance() {
    let narrow = records(&run(|f: &Frame<f32>| *f));
    let wide = records(&run(Frame::to_f64));
    let mut c = Comparison::new(TOLERANCE);
    // qp-dense's f32 run against its f64 one: tests/qp_embedded.rs and
    // `firmware-replay compare` (f32 changes its active set on two
    // extreme frames, and its arm state differs after).
    for (h, f) in wide
        .iter()
        .zip(&narrow)
        .filter(|(h, _)| h.controller != QP_DENSE)
    {
        let ctrl = NAMES.iter().position(|n| *n == h.controller).unwrap();
        c.check(ctrl, h, f).unwrap_or_else(|m| panic!("{m}"));
    }
    assert_eq!(
        (c.steps, c.rejected),
        ((NAMES.len() - 1) * FRAME_COUNT, 11 * (NAMES.len() - 1) - 1)
    );
    // An honest f32 run uses a small part of the allowance: a tolerance
    // this run came close to would be a guess, not a bound.
    assert!(c.worst_share() < 0.25, "worst share {}", c.worst_share());
    assert!(c.worst_share() > 0.0);
}

#[test]
fn a_mass_error_of_a_ten_thousandth_is_caught() {
    let reference: Vec<StepRecord<'static>> = records(&run(Frame::to_f64))
        .into_iter()
        .filter(|r| r.controller == PAPER)
        .collect();
    let mut config = PaperMode::Compliant.config::<f64>();
    config.mass_kg *= 1.0001;
    let mut paper = PaperController::new(config).unwrap();
    let mut wrong = Vec::new();
    replay(&mut paper, Frame::to_f64, |i, r| {
        wrong.push(StepRecord::from_outcome(PAPER, i, Metrics::default(), r))
    });
    let mut c = Comparison::new(TOLERANCE);
    let first = reference
        .iter()
        .zip(&wrong)
        .find_map(|(h, f)| c.check(0, h, f).err())
        .expect("a 0.01 % mass error must not pass");
    match first {
        Mismatch::Value { field, frame, .. } => {
            assert!(field.starts_with("thrust"), "{field}");
            // Caught in the first hover frame, not only at an extreme.
            assert_eq!(frame, 0);
        }
        other => panic!("expected a value mismatch, got {other}"),
    }
}

#[test]
fn records_round_trip_through_text_bit_for_bit() {
    let outcomes = run(|f: &Frame<f32>| *f);
    let mut line = String::new();
    for (name, i, r) in &outcomes {
        line.clear();
        let metrics = Metrics {
            instructions: Some(1234),
            stack_bytes: Some(344),
        };
        write_step(&mut line, name, *i, metrics, r).unwrap();
        assert!(line.ends_with('\n'));
        let Line::Step(parsed) = parse_line(line.trim_end()).unwrap() else {
            panic!("not a step line: {line}");
        };
        let expected = StepRecord::from_outcome(name, *i, metrics, r);
        assert_eq!(
            (parsed.controller, parsed.frame, parsed.metrics),
            (expected.controller, expected.frame, expected.metrics)
        );
        match (parsed.outcome, expected.outcome) {
            (
                Outcome::Command { status, values },
                Outcome::Command {
                    status: s,
                    values: v,
                },
            ) => {
                assert_eq!(status, s);
                for k in 0..FIELDS.len() {
                    // The shortest decimal of an f32 comes back as that f32.
                    assert_eq!((values[k] as f32).to_bits(), (v[k] as f32).to_bits());
                }
            }
            (
                Outcome::Rejected { kind, value, field },
                Outcome::Rejected {
                    kind: k,
                    value: v,
                    field: f,
                },
            ) => {
                assert_eq!((kind, field), (k, f));
                assert_eq!(value.map(|x| x.is_nan()), v.map(|x| x.is_nan()));
                if let (Some(a), Some(b)) = (value, v) {
                    assert!(a.is_nan() || (a as f32) == (b as f32), "{a} {b}");
                }
            }
            (a, b) => panic!("{a:?} vs {b:?}"),
        }
    }
    // PX4's field names contain spaces; they are the rest of the line.
    assert!(outcomes.iter().any(|(_, _, r)| matches!(
        r,
        Err(StepError::NonFinite { field, .. }) if field.contains(' ')
    )));
}

#[test]
fn the_other_lines_parse_and_bad_lines_name_the_culprit() {
    assert_eq!(
        parse_line("frames 393 42f80f40"),
        Ok(Line::Frames {
            count: 393,
            fingerprint: 0x42f8_0f40
        })
    );
    assert_eq!(
        parse_line("counter 999 1000"),
        Ok(Line::Counter {
            measured: 999,
            executed: 1000
        })
    );
    assert_eq!(
        parse_line("stack 6548"),
        Ok(Line::Stack { peak_bytes: 6548 })
    );
    assert_eq!(
        parse_line("controller px4-cascade 1180"),
        Ok(Line::Controller {
            name: "px4-cascade",
            size_bytes: 1180
        })
    );
    assert_eq!(parse_line("done"), Ok(Line::Done));
    assert_eq!(
        parse_line("panic panicked at src/main.rs"),
        Err(ParseError::UnknownLine("panic"))
    );
    assert_eq!(
        parse_line("step paper-compliant 3 - - nominal 34.6 0.1"),
        Err(ParseError::Missing { what: "pitch_rad" })
    );
    assert_eq!(
        parse_line("step paper-compliant 3 12x - nominal"),
        Err(ParseError::Bad {
            what: "instructions",
            token: "12x"
        })
    );
    assert_eq!(
        parse_line("frames 393 nothex"),
        Err(ParseError::Bad {
            what: "fingerprint (hex)",
            token: "nothex"
        })
    );
    assert_eq!(
        parse_line("step px4-cascade 9 - - rejected time-step 0"),
        Err(ParseError::Missing {
            what: "rejected field"
        })
    );
    assert_eq!(parse_line("done now"), Err(ParseError::Trailing("now")));
    let full =
        "step paper-compliant 0 - - nominal 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20";
    assert!(parse_line(full).is_ok());
    assert_eq!(
        parse_line(&format!("{full} 21")),
        Err(ParseError::Trailing("21"))
    );
}

fn command(status: &'static str, values: [f64; 20]) -> StepRecord<'static> {
    StepRecord {
        controller: PAPER,
        frame: 7,
        metrics: Metrics::default(),
        outcome: Outcome::Command { status, values },
    }
}

#[test]
fn the_comparison_refuses_other_outcomes_steps_and_values() {
    let values: [f64; 20] = core::array::from_fn(|i| 1.0 + i as f64);
    let host = command("nominal", values);
    let mut c = Comparison::new(TOLERANCE);
    assert_eq!(c.check(0, &host, &host), Ok(()));

    let saturated = command("saturated", values);
    assert!(matches!(
        c.check(0, &host, &saturated),
        Err(Mismatch::Outcome {
            host: ("nominal", ""),
            firmware: ("saturated", ""),
            ..
        })
    ));
    let mut later = host;
    later.frame = 8;
    assert!(matches!(
        c.check(0, &host, &later),
        Err(Mismatch::Step {
            host: (_, 7),
            firmware: (_, 8)
        })
    ));
    let rejected = StepRecord {
        outcome: Outcome::Rejected {
            kind: "time-step",
            value: Some(0.0),
            field: "dt",
        },
        ..host
    };
    assert!(matches!(
        c.check(0, &host, &rejected),
        Err(Mismatch::Outcome { .. })
    ));
    let other_field = StepRecord {
        outcome: Outcome::Rejected {
            kind: "time-step",
            value: Some(f64::NAN),
            field: "dt",
        },
        ..host
    };
    assert_eq!(c.check(0, &rejected, &rejected), Ok(()));
    assert!(matches!(
        c.check(0, &rejected, &other_field),
        Err(Mismatch::Value {
            field: "rejected value",
            ..
        })
    ));

    // Thrust (field 0): 1e-3 N + 2e-5 · 1 N allowed.
    let mut near = values;
    near[0] += 1.0e-3;
    assert_eq!(c.check(0, &host, &command("nominal", near)), Ok(()));
    let mut off = values;
    off[0] += 1.1e-3;
    match c.check(0, &host, &command("nominal", off)) {
        Err(Mismatch::Value { field, allowed, .. }) => {
            assert_eq!(field, "thrust_n");
            assert!((allowed - 1.02e-3).abs() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
    let mut nan = values;
    nan[14] = f64::NAN;
    assert!(matches!(
        c.check(0, &host, &command("nominal", nan)),
        Err(Mismatch::Value {
            field: "servo_1_rad",
            ..
        })
    ));
    // Only passing steps count.
    assert_eq!((c.steps, c.rejected), (3, 1));
}

#[test]
fn yaw_is_compared_across_the_wrap() {
    use std::f64::consts::PI;
    // A yaw of π - 1e-7 and one of -π + 1e-7 are 2e-7 rad apart.
    let d = deviation(3, PI - 1e-7, -PI + 1e-7);
    assert!((d - 2e-7).abs() < 1e-12, "{d}");
    // Servo angles are not wrapped: a 2π difference is a real one.
    assert!((deviation(14, 0.1, 0.1 + 2.0 * PI) - 2.0 * PI).abs() < 1e-12);
    let mut host = [0.0; 20];
    host[3] = PI - 1e-7;
    let mut firmware = host;
    firmware[3] = -PI + 1e-7;
    let mut c = Comparison::new(TOLERANCE);
    assert_eq!(
        c.check(0, &command("nominal", host), &command("nominal", firmware)),
        Ok(())
    );
}

#[test]
fn every_controller_builds_in_f32_as_on_the_firmware() {
    // The firmware's configurations validate in f32 too (their f32
    // rounding does not cross a validation bound).
    for mode in PaperMode::ALL {
        assert!(mode.controller::<f32>().is_ok(), "{}", mode.name());
    }
    assert!(controllers::px4::<f32>().is_ok());
    assert!(controllers::lee_se3::<f32>().is_ok());
    assert!(controllers::force_pi::<f32>().is_ok());
    assert!(controllers::qp_dense::<f32>().is_ok());
    let mut p = controllers::paper::<f32>().unwrap();
    let f = frame(0).unwrap();
    let c = p.step(&f.measurements, &f.setpoint, f.dt_s).unwrap();
    // Hover thrust m g = 3.53 · 9.81 = 34.63 N, within the frame's noise.
    assert!((c.thrust_n - 34.63).abs() < 0.5, "{}", c.thrust_n);
}

/// The firmware flies the registry's controllers: each configuration the
/// firmware builds is, value for value, the one `apm config NAME` prints
/// (`qp-dense`'s is held to the registry's by tests/qp_embedded.rs).
#[test]
fn the_firmware_configurations_are_the_registry_s() {
    use apm_sim::registry::{find, to_toml, BuildOptions};
    let registry = |name: &str| {
        find(name)
            .unwrap_or_else(|| panic!("{name} is registered"))
            .build(&BuildOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .config_toml
    };
    let mut checked = 0;
    for mode in PaperMode::ALL {
        assert_eq!(
            to_toml(&mode.config::<f64>()).unwrap(),
            registry(mode.name()),
            "{}",
            mode.name()
        );
        checked += 1;
    }
    for (name, toml) in [
        (PX4, to_toml(&controllers::px4_config::<f64>())),
        (LEE_SE3, to_toml(&controllers::lee_se3_config::<f64>())),
        (FORCE_PI, to_toml(&controllers::force_pi_config::<f64>())),
    ] {
        assert_eq!(toml.unwrap(), registry(name), "{name}");
        checked += 1;
    }
    // Every name but qp-dense's, and every registry entry that is not
    // std-only.
    assert_eq!(checked, NAMES.len() - 1);
    for entry in apm_sim::registry::all() {
        assert!(
            NAMES.contains(&entry.name) || ["qp-clarabel", "qp-osqp"].contains(&entry.name),
            "{} is neither in the firmware nor std-only",
            entry.name
        );
    }
}
