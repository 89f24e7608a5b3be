//! Bad input gives a typed error and leaves the controller exactly as it was,
//! for every controller in the registry (a new entry is covered without a
//! new test).
//!
//! `Box<dyn Controller>` has no `PartialEq`, so "as it was" is checked
//! through behaviour: a twin built the same way sees the same good steps but
//! never the bad ones, and after every bad input the next good step of both
//! must return exactly the same result.

use apm_core::kinematics::ArmPose;
use apm_core::{Measurements, Setpoint, StepError};
use apm_sim::registry::{self, BuildOptions};
use apm_sim::seeded::Rng;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn good(rng: &mut Rng) -> (Measurements<f64>, Setpoint<f64>) {
    let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0) + rng.vec(0.3), 9.81);
    m.state.velocity_world = rng.vec(0.5);
    let q = UnitQuaternion::from_euler_angles(
        rng.range(-0.2, 0.2),
        rng.range(-0.2, 0.2),
        rng.range(-1.0, 1.0),
    );
    m.state.attitude = *q.quaternion();
    m.state.angular_velocity_body = rng.vec(0.5);
    m.specific_force_body = Vector3::new(0.0, 0.0, 9.81) + rng.vec(2.0);
    let mut sp = Setpoint::hover(
        Vector3::new(0.0, 0.0, 1.0) + rng.vec(0.5),
        rng.range(-1.0, 1.0),
    );
    sp.velocity_world = rng.vec(0.3);
    sp.ee_desired = Some(ArmPose {
        z_e: rng.range(0.15, 0.20),
        theta_e: rng.range(-0.2, 0.2),
        psi_e: rng.range(-0.2, 0.2),
    });
    (m, sp)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    NonFinite,
    TimeStep,
    NonUnitQuaternion,
}

type Corrupt = fn(&mut Measurements<f64>, &mut Setpoint<f64>, &mut f64);

/// Every bad input, with the error kind it must produce.
fn bad_inputs() -> [(&'static str, Kind, Corrupt); 20] {
    [
        ("NaN position", Kind::NonFinite, |m, _, _| {
            m.state.position_world.x = f64::NAN
        }),
        ("+inf velocity", Kind::NonFinite, |m, _, _| {
            m.state.velocity_world.y = f64::INFINITY
        }),
        ("NaN angular velocity", Kind::NonFinite, |m, _, _| {
            m.state.angular_velocity_body.z = f64::NAN
        }),
        ("-inf accelerometer", Kind::NonFinite, |m, _, _| {
            m.specific_force_body.x = f64::NEG_INFINITY
        }),
        ("NaN quaternion", Kind::NonFinite, |m, _, _| {
            m.state.attitude.coords[3] = f64::NAN
        }),
        ("NaN servo torque", Kind::NonFinite, |m, _, _| {
            m.servo_torques_nm = Some([0.0, f64::NAN, 0.0])
        }),
        ("quaternion norm 1.1", Kind::NonUnitQuaternion, |m, _, _| {
            m.state.attitude.coords *= 1.1
        }),
        ("quaternion norm 0.5", Kind::NonUnitQuaternion, |m, _, _| {
            m.state.attitude.coords *= 0.5
        }),
        ("zero quaternion", Kind::NonUnitQuaternion, |m, _, _| {
            m.state.attitude = Quaternion::new(0.0, 0.0, 0.0, 0.0)
        }),
        ("dt 0", Kind::TimeStep, |_, _, dt| *dt = 0.0),
        ("dt negative", Kind::TimeStep, |_, _, dt| *dt = -0.01),
        ("dt NaN", Kind::TimeStep, |_, _, dt| *dt = f64::NAN),
        ("dt inf", Kind::TimeStep, |_, _, dt| *dt = f64::INFINITY),
        ("dt 1 s", Kind::TimeStep, |_, _, dt| *dt = 1.0),
        ("setpoint all NaN", Kind::NonFinite, |_, sp, _| {
            let nan = Vector3::repeat(f64::NAN);
            (
                sp.position_world,
                sp.velocity_world,
                sp.acceleration_world,
                sp.yaw,
            ) = (nan, nan, nan, f64::NAN);
        }),
        ("setpoint +inf position", Kind::NonFinite, |_, sp, _| {
            sp.position_world.z = f64::INFINITY
        }),
        ("setpoint -inf velocity", Kind::NonFinite, |_, sp, _| {
            sp.velocity_world.x = f64::NEG_INFINITY
        }),
        ("setpoint inf acceleration", Kind::NonFinite, |_, sp, _| {
            sp.acceleration_world.y = f64::INFINITY
        }),
        ("setpoint inf yaw", Kind::NonFinite, |_, sp, _| {
            sp.yaw = f64::INFINITY
        }),
        ("setpoint NaN arm pose", Kind::NonFinite, |_, sp, _| {
            sp.ee_desired = Some(ArmPose {
                z_e: f64::NAN,
                theta_e: 0.0,
                psi_e: 0.0,
            })
        }),
    ]
}

fn kind_of(e: &StepError<f64>) -> Option<Kind> {
    match e {
        StepError::NonFinite { .. } => Some(Kind::NonFinite),
        StepError::TimeStep { .. } => Some(Kind::TimeStep),
        StepError::NonUnitQuaternion { .. } => Some(Kind::NonUnitQuaternion),
        _ => None,
    }
}

#[test]
fn bad_input_is_a_typed_error_and_changes_nothing_for_every_registered_controller() {
    let cases = bad_inputs();
    for entry in registry::all() {
        let build = || {
            entry
                .build(&BuildOptions::default())
                .unwrap_or_else(|e| panic!("{}: {e}", entry.name))
        };
        let mut a = build().controller;
        let mut twin = build().controller;
        let mut rng = Rng(0xBAD1);
        // Warm up both identically, so filters and integrators hold state.
        for _ in 0..40 {
            let (m, sp) = good(&mut rng);
            assert_eq!(
                a.step(&m, &sp, 0.01),
                twin.step(&m, &sp, 0.01),
                "{}: twins differ",
                entry.name
            );
        }
        for (label, kind, corrupt) in &cases {
            let (m, sp) = good(&mut rng);
            let (mut bm, mut bsp, mut dt) = (m, sp, 0.01);
            corrupt(&mut bm, &mut bsp, &mut dt);
            match a.step(&bm, &bsp, dt) {
                Err(e) => assert_eq!(
                    kind_of(&e),
                    Some(*kind),
                    "{}: {label} gave {e:?}",
                    entry.name
                ),
                Ok(cmd) => panic!("{}: {label} was accepted: {cmd:?}", entry.name),
            }
            // The next good step is exactly what it would have been.
            let (m2, sp2) = good(&mut rng);
            let ra = a.step(&m2, &sp2, 0.01);
            let rb = twin.step(&m2, &sp2, 0.01);
            assert!(
                ra.is_ok(),
                "{}: good step after {label} failed: {ra:?}",
                entry.name
            );
            assert_eq!(ra, rb, "{}: state changed by {label}", entry.name);
        }
        // And reset really forgets: a reset controller equals a fresh one.
        a.reset();
        let mut fresh = build().controller;
        let (m, sp) = good(&mut rng);
        assert_eq!(
            a.step(&m, &sp, 0.01),
            fresh.step(&m, &sp, 0.01),
            "{}: reset is not a fresh start",
            entry.name
        );
    }
}
