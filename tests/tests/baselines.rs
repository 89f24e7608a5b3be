//! The baselines (`apm-baselines`) in the closed loop of `apm_plant`
//! (rotors with lag, PX4-style inner loop, noisy sensors, torque-limited
//! servos, tool-tip contact), and through the registry as the CLI builds
//! them.

use apm_baselines::{ForcePi, ForcePiConfig, LeeSe3, LeeSe3Config, Px4Cascade, Px4CascadeConfig};
use apm_core::kinematics::ArmPose;
use apm_core::paper::{PaperConfig, PaperController};
use apm_core::rotation::from_rpy;
use apm_core::{Controller, Setpoint};
use apm_plant::contact::Plane;
use apm_plant::{ClosedLoop, Plant, PlantConfig};
use apm_sim::registry::{self, BuildError, BuildOptions, Compliance};
use nalgebra::Vector3;

const SEED: u64 = 20240611;

fn hover_plant(position: Vector3<f64>, seed: u64) -> ClosedLoop<f64> {
    let mut plant = Plant::new(PlantConfig::paper(seed)).unwrap();
    plant
        .reset_hover(position, 0.0, &ArmPose::workspace_centre())
        .unwrap();
    ClosedLoop::with_default_rate(plant).unwrap()
}

fn circle(t: f64, radius: f64, w: f64) -> Setpoint<f64> {
    let (s, c) = (w * t).sin_cos();
    Setpoint {
        position_world: Vector3::new(radius * c, radius * s, 1.5),
        velocity_world: Vector3::new(-radius * w * s, radius * w * c, 0.0),
        acceleration_world: Vector3::new(-radius * w * w * c, -radius * w * w * s, 0.0),
        yaw: 0.0,
        ee_desired: None,
    }
}

/// Worst position error after 10 s on a 1 m circle at 0.5 rad/s over 25 s,
/// and the largest commanded tilt of the whole run, rad.
fn circle_run<C: Controller<f64>>(controller: &mut C) -> (f64, f64) {
    let mut cl = hover_plant(Vector3::new(1.0, 0.0, 1.5), SEED);
    let (mut worst, mut tilt) = (0.0f64, 0.0f64);
    cl.run(
        controller,
        25.0,
        |t| circle(t, 1.0, 0.5),
        |rec| {
            let [r, p, y] = rec.command.attitude_rpy;
            tilt = tilt.max((from_rpy(r, p, y) * Vector3::z()).z.acos());
            if rec.time_s > 10.0 {
                worst = worst.max((rec.truth.position_world - rec.setpoint.position_world).norm());
            }
        },
    )
    .unwrap();
    (worst, tilt)
}

#[test]
fn lee_se3_tracks_a_circle_with_bounded_error_in_the_full_plant() {
    let mut lee = LeeSe3::new(LeeSe3Config::default()).unwrap();
    let (worst, _) = circle_run(&mut lee);
    assert!(worst < 0.03, "worst error {worst} m");
}

#[test]
fn px4_cascade_tracks_the_circle_and_holds_its_tilt_limit() {
    let cfg = Px4CascadeConfig::default();
    let mut px4 = Px4Cascade::new(cfg).unwrap();
    let (worst, tilt) = circle_run(&mut px4);
    assert!(worst < 0.04, "worst error {worst} m");
    assert!(
        tilt <= cfg.thrust.max_tilt_rad + 1e-9,
        "commanded tilt {tilt} rad"
    );
    // A start far from the path saturates the tilt, which still holds.
    let mut px4 = Px4Cascade::new(cfg).unwrap();
    let mut cl = hover_plant(Vector3::new(-3.0, 2.0, 1.5), SEED);
    let mut tilt = 0.0f64;
    cl.run(
        &mut px4,
        5.0,
        |t| circle(t, 1.0, 0.5),
        |rec| {
            let [r, p, y] = rec.command.attitude_rpy;
            tilt = tilt.max((from_rpy(r, p, y) * Vector3::z()).z.acos());
        },
    )
    .unwrap();
    assert!(
        tilt <= cfg.thrust.max_tilt_rad + 1e-9 && tilt > 0.2,
        "commanded tilt {tilt} rad"
    );
}

/// A vertical wall facing −x, placed `gap_m` ahead of the tool tip of a base
/// hovering at the origin; returns the loop and the wall's x.
fn wall_ahead(gap_m: f64, seed: u64) -> (ClosedLoop<f64>, f64) {
    let mut cl = hover_plant(Vector3::new(0.0, 0.0, 1.0), seed);
    let tip_x = cl.plant_mut().tip_world().x;
    let x_wall = tip_x + gap_m;
    cl.plant_mut()
        .add_plane(Plane::vertical_wall(x_wall, 0.0, 0.0).unwrap())
        .unwrap();
    (cl, x_wall)
}

/// Mean pressing force (tip force along +x, N) over the last `tail_s` of a
/// `duration_s` run approaching a wall 0.1 m ahead with the setpoint 0.3 m
/// behind it.
fn pressing_force<C: Controller<f64>>(
    controller: &mut C,
    duration_s: f64,
    tail_s: f64,
) -> (f64, f64) {
    let (mut cl, _) = wall_ahead(0.1, SEED);
    let sp = Setpoint::hover(Vector3::new(0.4, 0.0, 1.0), 0.0);
    let (mut sum, mut n, mut worst) = (0.0, 0.0, 0.0f64);
    cl.run(
        controller,
        duration_s,
        |_| sp,
        |rec| {
            if rec.time_s > duration_s - tail_s {
                let f = -rec.tip_force_world.x;
                sum += f;
                n += 1.0;
                worst = worst.max((f - 3.0).abs());
            }
        },
    )
    .unwrap();
    (sum / n, worst)
}

#[test]
fn force_pi_converges_to_the_set_force_on_a_wall_in_the_full_plant() {
    let mut fpi = ForcePi::new(ForcePiConfig::default()).unwrap();
    let (mean, worst) = pressing_force(&mut fpi, 20.0, 5.0);
    assert!(fpi.in_contact());
    assert!((mean - 3.0).abs() < 0.15, "mean pressing force {mean} N");
    assert!(worst < 0.4, "pressing force strays {worst} N from 3 N");
    // The paper's stiff base presses with its PD's K_p × penetration instead.
    let mut stiff = PaperController::new(PaperConfig::stiff()).unwrap();
    let (stiff_mean, _) = pressing_force(&mut stiff, 20.0, 5.0);
    assert!(
        (stiff_mean - 3.0).abs() > 3.0 * (mean - 3.0).abs(),
        "paper-stiff {stiff_mean} N vs force-pi {mean} N"
    );
}

#[test]
fn every_baseline_is_registered_and_builds_with_the_arm_options() {
    let baselines: Vec<_> = registry::all()
        .iter()
        .filter(|e| e.family == "baseline")
        .map(|e| e.name)
        .collect();
    for name in ["px4-cascade", "lee-se3", "force-pi"] {
        assert!(
            baselines.contains(&name),
            "{name} not registered: {baselines:?}"
        );
    }
    // The paper's own baseline is listed as such.
    let stiff = registry::find("paper-stiff").unwrap();
    assert!(stiff.summary.contains("baseline"), "{}", stiff.summary);
    for name in baselines {
        let entry = registry::find(name).unwrap();
        let toml_text = entry.default_config_toml().unwrap();
        // `--config` accepts `apm config` back unchanged.
        let back = entry
            .build(&BuildOptions {
                config_toml: Some(toml_text.clone()),
                ..Default::default()
            })
            .unwrap();
        assert_eq!(back.config_toml, toml_text, "{name}");
        for (arm, cap) in [(Compliance::Stiff, 0.28), (Compliance::Compliant, 0.06)] {
            let mut built = entry
                .build(&BuildOptions {
                    arm: Some(arm),
                    ..Default::default()
                })
                .unwrap();
            let m = apm_core::Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
            let cmd = built
                .controller
                .step(&m, &Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0), 0.01)
                .unwrap();
            assert_eq!(cmd.torque_caps_nm, [cap; 3], "{name} {arm:?}");
        }
        // A baseline has no admittance: `--base compliant` is refused by name.
        let err = entry
            .build(&BuildOptions {
                base: Some(Compliance::Compliant),
                ..Default::default()
            })
            .err();
        assert!(
            matches!(err, Some(BuildError::Unsupported { controller, .. }) if controller == name),
            "{name}"
        );
        let err = entry
            .build(&BuildOptions {
                yaw_stiffness: Some(50.0),
                ..Default::default()
            })
            .err();
        assert!(
            matches!(err, Some(BuildError::Unsupported { .. })),
            "{name}"
        );
        // A stiff base is what it is: accepted.
        assert!(entry
            .build(&BuildOptions {
                base: Some(Compliance::Stiff),
                ..Default::default()
            })
            .is_ok());
        // An invalid config is refused with its value.
        let bad = toml_text.replacen("mass_kg = 3.53", "mass_kg = -1.0", 1);
        match entry.build(&BuildOptions {
            config_toml: Some(bad),
            ..Default::default()
        }) {
            Err(BuildError::Invalid(msg)) => assert!(msg.contains("-1"), "{name}: {msg}"),
            other => panic!("{name}: expected Invalid, got {:?}", other.err()),
        }
    }
}
