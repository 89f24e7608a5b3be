//! `apm soak` on a few cycles: its checks hold for the default controllers,
//! they catch what they are meant to catch, the cycles differ and are
//! reproducible. (The hour-long run is the command's job, not a test's.)

use apm_benches::cli::soak::SoakArgs;
use apm_core::interface::Setpoint;
use apm_core::kinematics::ArmPose;
use apm_plant::{ClosedLoop, Plant, PlantConfig};
use apm_sim::registry;
use apm_sim::soak::{
    self, first_non_finite, ranges, CyclePlan, SoakError, SoakOptions, SoakReport, CYCLE_S,
    RESIDUAL_LIMIT_M,
};
use clap::Parser;
use nalgebra::Vector3;
use std::sync::{Mutex, MutexGuard};

/// `apm soak`'s memory check reads the whole process's resident set, and
/// the harness runs this file's tests on parallel threads of one process:
/// a soak beside another test counts that test's memory as its own growth
/// (CI once saw 1028 KiB against the 1024 KiB limit that way). Every test
/// here holds this lock, so they run one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn soak_cycles(controller: &str, cycles: u64, seed: u64) -> SoakReport {
    let entry = registry::find(controller).unwrap();
    soak::soak_one(entry, &SoakOptions { cycles, seed }, &|| 0).unwrap()
}

#[test]
fn three_cycles_pass_every_check_for_the_default_controllers() {
    let _serial = one_at_a_time();
    for controller in soak::DEFAULT_CONTROLLERS {
        let r = soak_cycles(controller, 3, 1);
        assert_eq!(r.cycles, 3);
        assert_eq!(r.records, 3 * 6000, "{controller}: 100 Hz for 180 s");
        assert!((r.sim_s - 3.0 * CYCLE_S).abs() < 1e-9, "{}", r.sim_s);
        assert_eq!(r.non_finite_records, 0);
        assert_eq!(r.contact_cycles, 3, "{controller}: every cycle pushes");
        assert_eq!(r.stuck_cycles, 0);
        // The reference came back, but not trivially (it carries noise).
        assert!(
            r.worst_residual_m > 1e-6 && r.worst_residual_m < RESIDUAL_LIMIT_M,
            "{controller}: {} m",
            r.worst_residual_m
        );
        assert!(r.median_residual_m <= r.worst_residual_m);
        assert!(r.worst_last_sample_residual_m > 0.0);
        // The wall pushes back with a few newtons, not hundreds.
        assert!(
            r.peak_tip_force_n > 1.0 && r.peak_tip_force_n < 30.0,
            "{controller}: {} N",
            r.peak_tip_force_n
        );
        assert_eq!(r.fallback_steps, 0, "{controller}");
        // Resident memory is read on Linux (its growth is process-wide, so
        // other tests running beside this one could move it: not asserted).
        assert!(r.rss_end_kib.is_some_and(|k| k > 100));
        assert!(r.rss_after_warm_up_kib.is_some() && r.rss_max_kib.is_some());
    }
}

#[test]
fn the_qp_variant_is_constrained_in_the_soak_and_the_paper_law_is_not() {
    let _serial = one_at_a_time();
    // A seed whose first cycle asks for θ_e past the box's π/4: the
    // workspace and rate rows bind for a good part of the task's 10 s.
    let seed = (0..)
        .find(|&s| CyclePlan::draw(s, 0).arm_task.theta_e.abs() > 0.85)
        .unwrap();
    let qp = soak_cycles("qp-clarabel", 1, seed);
    let paper = soak_cycles("paper-compliant", 1, seed);
    assert!(qp.constrained_steps > 100, "{}", qp.constrained_steps);
    assert_eq!(paper.constrained_steps, 0);
}

#[test]
fn the_same_seed_soaks_identically_and_another_does_not() {
    let _serial = one_at_a_time();
    let a = soak_cycles("paper-compliant", 2, 9);
    let b = soak_cycles("paper-compliant", 2, 9);
    let c = soak_cycles("paper-compliant", 2, 10);
    let measured = |r: &SoakReport| {
        [
            r.worst_residual_m,
            r.median_residual_m,
            r.worst_last_sample_residual_m,
            r.peak_tip_force_n,
        ]
        .map(f64::to_bits)
    };
    assert_eq!(measured(&a), measured(&b));
    assert_ne!(measured(&a), measured(&c));
}

#[test]
fn cycles_draw_inside_their_ranges_differ_and_do_not_depend_on_the_run_length() {
    let _serial = one_at_a_time();
    let within = |v: f64, (lo, hi): (f64, f64)| (lo..=hi).contains(&v);
    let plans: Vec<CyclePlan> = (0..500).map(|k| CyclePlan::draw(1, k)).collect();
    let mut magnetic = 0;
    let mut past_box = 0;
    for p in &plans {
        assert!(within(p.wall_yaw_rad, ranges::WALL_YAW_RAD), "{p:?}");
        assert!(within(p.gap_m, ranges::GAP_M), "{p:?}");
        assert!(within(p.push_m, ranges::PUSH_M), "{p:?}");
        assert!(within(p.gust_world_n.norm(), ranges::GUST_N), "{p:?}");
        assert_eq!(p.gust_world_n.z, 0.0);
        assert!(within(p.gust_hold_s, ranges::GUST_HOLD_S), "{p:?}");
        assert!(within(p.arm_task.z_e, ranges::TASK_Z_E_M), "{p:?}");
        assert!(
            within(p.arm_task.theta_e, ranges::TASK_THETA_E_RAD),
            "{p:?}"
        );
        assert!(within(p.arm_task.psi_e, ranges::TASK_PSI_E_RAD), "{p:?}");
        if let Some(f) = p.magnet_pull_off_n {
            assert!(within(f, ranges::MAGNET_PULL_OFF_N), "{p:?}");
            magnetic += 1;
        }
        past_box += usize::from(p.arm_task.theta_e.abs() > std::f64::consts::FRAC_PI_4);
    }
    // Half magnetic, ≈ 21 % of θ_e draws past π/4 (0.215 of the range).
    assert!((200..300).contains(&magnetic), "{magnetic}");
    assert!((70..150).contains(&past_box), "{past_box}");
    // Every cycle differs from the next; a plan is a function of (seed, k).
    for w in plans.windows(2) {
        assert_ne!(w[0], w[1]);
    }
    assert_eq!(CyclePlan::draw(1, 17), plans[17]);
    assert_ne!(CyclePlan::draw(2, 17), plans[17]);
}

#[test]
fn the_cycle_setpoint_pushes_behind_the_wall_and_returns_to_hover() {
    let _serial = one_at_a_time();
    let plan = CyclePlan::draw(1, 0);
    let x_touch = 0.3;
    let at = |tau: f64| plan.setpoint(x_touch, tau);
    let hover = Vector3::from(soak::HOVER_M);
    assert_eq!(at(0.0).position_world, hover);
    // Pre-contact point at the end of the min-jerk approach.
    assert!((at(soak::APPROACH_S.1).position_world.x - (x_touch - 0.05)).abs() < 1e-12);
    // Held behind the wall just before the retreat.
    let held = at(soak::RETREAT_S.0 - 0.01).position_world.x;
    assert!((held - (x_touch + plan.push_m)).abs() < 1e-12, "{held}");
    // Back at the hover point, velocity zero, for the whole free phase.
    for tau in [soak::RETREAT_S.1, 40.0, CYCLE_S - 0.01] {
        let sp = at(tau);
        assert_eq!(sp.position_world, hover, "{tau}");
        assert_eq!(sp.velocity_world, Vector3::zeros(), "{tau}");
    }
    // The arm task only inside its window.
    assert_eq!(at(40.0).ee_desired, Some(plan.arm_task));
    assert_eq!(at(15.0).ee_desired, None);
    assert_eq!(at(CYCLE_S - 0.01).ee_desired, None);
}

#[test]
fn first_non_finite_names_the_field() {
    let _serial = one_at_a_time();
    let mut plant = Plant::new(PlantConfig::paper(1)).unwrap();
    plant
        .reset_hover(
            Vector3::new(0.0, 0.0, 1.5),
            0.0,
            &ArmPose::workspace_centre(),
        )
        .unwrap();
    let mut cl = ClosedLoop::with_default_rate(plant).unwrap();
    let mut c = registry::find("paper-compliant")
        .unwrap()
        .build(&registry::BuildOptions::default())
        .unwrap()
        .controller;
    let rec = cl
        .step(
            c.as_mut(),
            &Setpoint::hover(Vector3::new(0.0, 0.0, 1.5), 0.0),
        )
        .unwrap();
    assert_eq!(first_non_finite(&rec), None);
    let mut bad = rec;
    bad.command.reference_position_world.y = f64::NAN;
    assert_eq!(
        first_non_finite(&bad),
        Some("command.reference_position_world")
    );
    let mut bad = rec;
    bad.rotor_thrusts_n[3] = f64::INFINITY;
    assert_eq!(first_non_finite(&bad), Some("rotor_thrusts_n"));
    let mut bad = rec;
    bad.measurements.specific_force_body.z = f64::NEG_INFINITY;
    assert_eq!(
        first_non_finite(&bad),
        Some("measurements.specific_force_body")
    );
}

#[test]
fn hours_become_whole_cycles_and_bad_hours_are_bad_input() {
    let _serial = one_at_a_time();
    assert_eq!(SoakOptions::from_hours(1.0, 1).unwrap().cycles, 60);
    assert_eq!(SoakOptions::from_hours(0.5, 1).unwrap().cycles, 30);
    assert_eq!(SoakOptions::from_hours(1e-4, 1).unwrap().cycles, 1);
    assert_eq!(SoakOptions::from_hours(0.0251, 1).unwrap().cycles, 2);
    assert_eq!(SoakOptions::from_hours(1.0, 1).unwrap().warm_up_cycles(), 6);
    for h in [0.0, -1.0, f64::NAN, f64::INFINITY, 169.0] {
        let e = SoakOptions::from_hours(h, 1).unwrap_err();
        assert!(matches!(e, SoakError::Hours(v) if v.to_bits() == h.to_bits()));
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().starts_with(&format!("--hours {h}")), "{e}");
    }
}

#[test]
fn a_failed_check_is_reported_with_exit_status_1() {
    let _serial = one_at_a_time();
    let mut r = soak_cycles("paper-compliant", 1, 1);
    // One cycle: no memory sample after the warm-up, so no memory check.
    assert_eq!(r.rss_max_kib, None);
    assert!(r.failures().is_empty(), "{:?}", r.failures());
    r.residuals_over_limit = 1;
    r.worst_residual_m = 2.5e-3;
    r.rss_after_warm_up_kib = Some(5000);
    r.rss_max_kib = Some(7000);
    let f = r.failures();
    assert_eq!(f.len(), 2, "{f:?}");
    assert!(f[0].contains("worst 2.500 mm"), "{}", f[0]);
    assert!(f[1].contains("grew by 2000 KiB"), "{}", f[1]);
    assert_eq!(r.to_json()["passed"], false);
    assert_eq!(SoakError::Failed(f.join("; ")).exit_code(), 1);
}

/// `apm soak` as the command line gives it.
#[derive(Parser)]
struct Soak {
    #[command(flatten)]
    args: SoakArgs,
}

#[test]
fn apm_soak_json_reports_both_default_controllers() {
    let _serial = one_at_a_time();
    let parsed =
        Soak::try_parse_from(["soak", "--hours", "0.02", "--json", "--seed", "4"]).unwrap();
    assert_eq!(parsed.args.controllers, soak::DEFAULT_CONTROLLERS);
    let mut out = Vec::new();
    soak::run(&(&parsed.args).into(), &|| 0, &mut out).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(v["seed"], 4);
    assert_eq!(v["residual_limit_m"], RESIDUAL_LIMIT_M);
    let cs = v["controllers"].as_array().unwrap();
    assert_eq!(cs.len(), 2);
    for (c, name) in cs.iter().zip(soak::DEFAULT_CONTROLLERS) {
        assert_eq!(c["controller"], *name);
        assert_eq!(c["cycles"], 2);
        assert_eq!(c["records"], 12_000);
        assert_eq!(c["non_finite_records"], 0);
        assert_eq!(c["contact_cycles"], 2);
        assert!(c["worst_residual_m"].as_f64().unwrap() < RESIDUAL_LIMIT_M);
        assert!(c["passed"].is_boolean());
    }
    // Unknown controllers are bad input.
    let bad = Soak::try_parse_from(["soak", "--controllers", "nope"]).unwrap();
    let e = soak::run(&(&bad.args).into(), &|| 0, &mut Vec::new()).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("'nope'"), "{e}");
}
