//! Issue #15 against the closed-loop simulator: the certificate's
//! predictions, the allocation's targets, and both admittances at once.
//! Every wall run goes through `compliance::verify::wall_run` (one plant,
//! pinned in `verification_plant`); tolerances leave room for sensor noise.

use apm_core::paper::PaperConfig;
use apm_sim::compliance::allocate::{allocate, Target};
use apm_sim::compliance::verify::{verification_plant, wall_run, WallFigures};
use apm_sim::compliance::{certify_config, Certificate};
use apm_sim::registry::{self, BoxedController, BuildOptions};
use apm_sim::scenarios::{self, ScenarioOptions};

/// The surface damping `certify` pairs with `k_c` (the plant's 60 N·s/m
/// at 1000 N/m, same damping ratio).
fn damping(k_c: f64) -> f64 {
    60.0 * (k_c / 1000.0).sqrt()
}

fn controller(name: &str, config: &PaperConfig<f64>) -> BoxedController {
    let entry = registry::find(name).unwrap();
    let toml = if entry.family == "qp" {
        let mut qp: apm_qp_admittance::QpConfig =
            toml::from_str(&entry.default_config_toml().unwrap()).unwrap();
        qp.paper = *config;
        toml::to_string(&qp).unwrap()
    } else {
        toml::to_string(config).unwrap()
    };
    entry
        .build(&BuildOptions {
            config_toml: Some(toml),
            ..BuildOptions::default()
        })
        .unwrap()
        .controller
}

fn certify_and_fly(name: &str, config: &PaperConfig<f64>, k_c: f64) -> (Certificate, WallFigures) {
    let cert = certify_config(name, config, &verification_plant(1), k_c).unwrap();
    let mut c = controller(name, config);
    let (_, figures) = wall_run(&mut c, k_c, damping(k_c), 1).unwrap();
    eprintln!("{name} k_c {k_c}: touch {:?}; wall {figures:?}", cert.touch);
    (cert, figures)
}

/// Two controllers, paper-soft (K_v 5) and paper-compliant (K_v 25), with
/// the stiff arm, on both sides of their predicted touch boundaries (99 and
/// 170 N/m): on a 50 N/m surface the certificate says the touch keeps
/// pushing and the simulated tip stays on the wall for the 2 s after it
/// touches; on the 1000 N/m wall the certificate says the contact opens
/// ≈ 0.11 s after touching and the simulated tip leaves the wall within
/// 0.3 s. Both loops are certified linearly stable on both surfaces.
/// paper-soft's bounce on the wall does not end (today's contact fraction
/// 0.17 and ≈ 6 cm of oscillation); qp-osqp, the same law with its
/// constraint layer, does the same.
#[test]
fn certificate_predicts_the_wall_on_both_sides() {
    let soft = PaperConfig::<f64>::soft().with_stiff_arm(true);
    let compliant = PaperConfig::<f64>::compliant().with_stiff_arm(true);
    for (name, config) in [("paper-soft", &soft), ("paper-compliant", &compliant)] {
        let (cert, fig) = certify_and_fly(name, config, 50.0);
        assert!(cert.stable, "{name}: {cert:?}");
        assert!(cert.touch.opens_at_s.is_none(), "{name}: {:?}", cert.touch);
        assert!(
            !fig.crashed && fig.touch_opens_after_s.is_none(),
            "{name} 50 N/m: {fig:?}"
        );
        let (cert, fig) = certify_and_fly(name, config, 1000.0);
        assert!(cert.stable, "{name}: {cert:?}");
        let predicted = cert.touch.opens_at_s.unwrap();
        assert!(
            predicted > 0.05 && predicted < 0.2,
            "{name}: {:?}",
            cert.touch
        );
        let opened = fig.touch_opens_after_s.unwrap();
        assert!(opened > 0.05 && opened < 0.3, "{name} 1000 N/m: {fig:?}");
    }
    for name in ["paper-soft", "qp-osqp"] {
        let (_, fig) = certify_and_fly(name, &soft, 1000.0);
        assert!(fig.contact_fraction < 0.5, "{name} 1000 N/m: {fig:?}");
        assert!(fig.x_peak_to_peak_m > 0.02, "{name} 1000 N/m: {fig:?}");
    }
}

/// Three targets: the wall flown with the allocated K_v and caps measures
/// the tip stiffness within 10 % and the base excursion within the bound.
#[test]
fn allocation_meets_three_targets_in_the_wall() {
    let bound = 0.25;
    for k in [10.0, 14.0, 18.0] {
        let a = allocate(
            &Target {
                tip_stiffness_n_per_m: k,
                max_base_excursion_m: bound,
                force_n: None,
                contact_stiffness_n_per_m: 1000.0,
            },
            &verification_plant(1),
        )
        .unwrap();
        let mut c = controller("paper-compliant", &a.config);
        let (_, fig) = wall_run(&mut c, 1000.0, 60.0, 1).unwrap();
        assert!(
            !fig.crashed && fig.contact_fraction > 0.95,
            "K {k}: {fig:?}"
        );
        eprintln!(
            "target {k} N/m: K_v {:.3}, cap {:.4} N·m; wall {fig:?}",
            a.admittance_stiffness_n_per_m, a.torque_cap_nm
        );
        let err = (fig.tip_stiffness_n_per_m - k).abs() / k;
        assert!(
            err < 0.10,
            "K {k}: measured {} ({fig:?})",
            fig.tip_stiffness_n_per_m
        );
        assert!(fig.base_excursion_m <= bound, "K {k}: {fig:?}");
    }
}

fn metric(scenario: &str, controller: &str, name: &str) -> f64 {
    let entry = registry::find(controller).unwrap();
    let out = scenarios::find(scenario)
        .unwrap()
        .run(entry, &ScenarioOptions::default())
        .unwrap();
    assert!(!out.crashed(), "{scenario} {controller}");
    out.metric(name).unwrap()
}

/// Both layers at once still yield as each does alone: the string pull
/// shifts the reference by F/K_v (± 10 %), and in the yaw pull the
/// combined controller deflects more than the stiff base and no more than
/// K = 25 alone.
#[test]
fn both_admittances_yield_as_alone() {
    let shift = metric(
        "string-pull",
        "paper-compliant-yaw",
        "steady_reference_shift_y_m",
    );
    let force = metric("string-pull", "paper-compliant-yaw", "applied_force_y_n");
    let expect = force / 25.0;
    assert!(
        (shift - expect).abs() < 0.1 * expect.abs(),
        "{shift} vs {expect}"
    );
    let yaw = |c| metric("yaw-pull", c, "steady_yaw_deflection_rad").abs();
    let (stiff, k50, k25, both) = (
        yaw("paper-stiff"),
        yaw("paper-yaw-k50"),
        yaw("paper-yaw-k25"),
        yaw("paper-compliant-yaw"),
    );
    assert!(stiff < k50 && k50 < k25, "{stiff} {k50} {k25}");
    eprintln!("string-pull shift {shift} (F/K_v {expect}); yaw-pull stiff {stiff} k50 {k50} k25 {k25} both {both}");
    assert!(stiff < both && both < k25, "{stiff} {both} {k25}");
}
