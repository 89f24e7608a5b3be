//! The paper's behaviour (section V), asserted on the closed-loop scenarios
//! with the paper's registered controllers; the gains come from each
//! controller's own configuration, not from constants here.

use apm_benches::cli::control::ControllerArgs;
use apm_benches::cli::scenario::{self, ScenarioArgs};
use apm_plant::Realism;
use apm_sim::registry::{self, Compliance};
use apm_sim::scenarios::{self, Outcome, ScenarioOptions};

fn run(scenario: &str, controller: &str, options: ScenarioOptions) -> Outcome {
    let sc = scenarios::find(scenario).unwrap();
    let entry =
        registry::find(controller).unwrap_or_else(|| panic!("{controller} is not registered"));
    sc.run(entry, &options)
        .unwrap_or_else(|e| panic!("{scenario} / {controller}: {e}"))
}

fn metric(o: &Outcome, name: &str) -> f64 {
    o.metric(name)
        .unwrap_or_else(|| panic!("{} has no metric {name}", o.scenario))
}

/// A number from the controller's effective TOML, e.g.
/// `translational_admittance.params.stiffness[1]`.
fn config_value(controller: &str, path: &[&str], index: Option<(usize, Option<usize>)>) -> f64 {
    let text = registry::find(controller)
        .unwrap()
        .default_config_toml()
        .unwrap();
    let mut v: toml::Value = text.parse::<toml::Table>().unwrap().into();
    for key in path {
        v = v
            .get(*key)
            .unwrap_or_else(|| panic!("{controller}: no {key}"))
            .clone();
    }
    if let Some((i, j)) = index {
        v = v.get(i).unwrap().clone();
        if let Some(j) = j {
            v = v.get(j).unwrap().clone();
        }
    }
    v.as_float().unwrap()
}

thread_local! {
    /// The plant model of the test running on this thread: ideal unless
    /// [`both`] runs it under each model.
    static REALISM: std::cell::Cell<Realism> = const { std::cell::Cell::new(Realism::Ideal) };
}

/// Options with seed `s` under this thread's plant model.
fn seed(s: u64) -> ScenarioOptions {
    ScenarioOptions {
        seed: s,
        realism: REALISM.with(|r| r.get()),
        ..ScenarioOptions::default()
    }
}

/// Runs `test` under `realism`.
fn under(realism: Realism, test: fn()) {
    REALISM.with(|r| r.set(realism));
    test();
}

/// The paper's directions of figs. 6-9 hold under both plant models (issue
/// #14): `name::lab` and `name::ideal` run the test `name` under each.
macro_rules! both {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            use super::*;
            #[test]
            fn lab() {
                under(Realism::Lab, super::$name);
            }
            #[test]
            fn ideal() {
                under(Realism::Ideal, super::$name);
            }
        }
    )*};
}

both!(
    string_pull_reference_shift_is_force_over_kv_and_the_base_adds_the_pds_compliance,
    yaw_pull_smaller_k_turns_further,
    yaw_shaping_reference_follows_the_yaw,
    wall_orders_as_fig_9_and_servos_respect_their_caps,
);

fn string_pull_reference_shift_is_force_over_kv_and_the_base_adds_the_pds_compliance() {
    let mut shifts = Vec::new();
    for controller in ["paper-compliant", "paper-soft"] {
        let o = run("string-pull", controller, seed(1));
        let f = metric(&o, "applied_force_y_n");
        let kv = config_value(
            controller,
            &["translational_admittance", "params", "stiffness"],
            Some((1, None)),
        );
        let kp = config_value(controller, &["position_pd", "kp"], Some((1, Some(1))));
        let shift = metric(&o, "steady_reference_shift_y_m");
        assert!(
            (shift - f / kv).abs() < 0.1 * f / kv,
            "{controller}: p_r - p_d = {shift}, F/K_v = {}",
            f / kv
        );
        // Eq. 9 has no force feed-forward: the base sits F/K_p + F/K_v out.
        let disp = metric(&o, "steady_displacement_y_m");
        let series = f / kp + f / kv;
        assert!(
            (disp - series).abs() < 0.1 * series,
            "{controller}: y - y_d = {disp}, F/K_p + F/K_v = {series}"
        );
        // The pull in y leaves x and z where the hover before it had them:
        // within 3 cm on the ideal plant; on the lab's, whose force
        // estimate carries the thrust mismatch and the IMU misalignment as
        // a bias the admittance still settles on (time constant B_v/K_v),
        // within 30 % of the y response.
        let bound = match REALISM.with(|r| r.get()) {
            Realism::Ideal => 0.03,
            Realism::Lab => 0.3 * disp,
        };
        assert!(
            metric(&o, "max_abs_displacement_x_from_hover_m") < bound
                && metric(&o, "max_abs_displacement_z_from_hover_m") < bound,
            "{controller}: x {} m, z {} m from the hover before the pull",
            metric(&o, "max_abs_displacement_x_from_hover_m"),
            metric(&o, "max_abs_displacement_z_from_hover_m")
        );
        shifts.push(shift);
    }
    let ratio = shifts[1] / shifts[0];
    assert!((ratio - 5.0).abs() < 0.5, "K_v 5 vs 25 shift ratio {ratio}");
}

fn yaw_pull_smaller_k_turns_further() {
    let k50 = run("yaw-pull", "paper-yaw-k50", seed(1));
    let k25 = run("yaw-pull", "paper-yaw-k25", seed(1));
    let (d50, d25) = (
        metric(&k50, "steady_yaw_deflection_rad"),
        metric(&k25, "steady_yaw_deflection_rad"),
    );
    assert!(d25 > d50 && d50 > 0.0, "K 25: {d25} rad, K 50: {d50} rad");
    // The admittance's own output is τ̃ / K.
    let (s50, s25) = (
        metric(&k50, "steady_reference_yaw_shift_rad"),
        metric(&k25, "steady_reference_yaw_shift_rad"),
    );
    let t = metric(&k25, "steady_torque_estimate_z_nm");
    assert!(
        (s25 - t / 25.0).abs() < 0.1 * t / 25.0,
        "{s25} vs {}",
        t / 25.0
    );
    assert!((s25 / s50 - 2.0).abs() < 0.2, "{s25} / {s50}");
}

fn yaw_shaping_reference_follows_the_yaw() {
    let o = run("yaw-shaping", "paper-yaw-shaping", seed(1));
    let k = config_value(
        "paper-yaw-shaping",
        &["yaw_shaping", "params", "stiffness"],
        None,
    );
    let ratio = metric(&o, "reference_to_yaw_ratio");
    assert!(
        (ratio - 1.0 / k).abs() < 0.15 / k,
        "ψ_r / ψ = {ratio}, 1/K_ψ = {}",
        1.0 / k
    );
    let plain = run("yaw-shaping", "paper-stiff", seed(1));
    assert!(
        metric(&o, "steady_yaw_rad") > 1.5 * metric(&plain, "steady_yaw_rad"),
        "shaping gives way"
    );
}

fn wall_orders_as_fig_9_and_servos_respect_their_caps() {
    let x = |controller: &str, arm: Compliance| {
        let o = run(
            "wall",
            controller,
            ScenarioOptions {
                arm: Some(arm),
                ..seed(1)
            },
        );
        assert!(
            metric(&o, "contact_fraction") > 0.99,
            "{controller} {arm:?}: lost contact"
        );
        assert!(
            metric(&o, "max_servo_torque_over_cap_nm") <= 1e-12,
            "{controller} {arm:?}: over the cap"
        );
        metric(&o, "contact_x_minus_xd_m").abs()
    };
    let (bs_ms, bs_mc) = (
        x("paper-stiff", Compliance::Stiff),
        x("paper-stiff", Compliance::Compliant),
    );
    let (bc_ms, bc_mc) = (
        x("paper-compliant", Compliance::Stiff),
        x("paper-compliant", Compliance::Compliant),
    );
    assert!(
        bs_ms < bc_ms && bs_mc < bc_mc,
        "stiff base closer: {bs_ms} < {bc_ms}, {bs_mc} < {bc_mc}"
    );
    assert!(
        bs_mc < bs_ms && bc_mc < bc_ms,
        "compliant arm closer: {bs_mc} < {bs_ms}, {bc_mc} < {bc_ms}"
    );
    // The same through --base on one controller.
    let via_option = run(
        "wall",
        "paper-compliant",
        ScenarioOptions {
            base: Some(Compliance::Stiff),
            arm: Some(Compliance::Compliant),
            ..seed(1)
        },
    );
    assert_eq!(
        metric(&via_option, "contact_x_minus_xd_m").abs().to_bits(),
        bs_mc.to_bits()
    );
}

/// Fig. 10: with yaw shaping on, the base turns towards the 15° wall (its
/// nose towards the wall's inward normal), by less than the wall's 15°, and
/// further for a lower K_ψ. The mechanism (`angled_wall`'s module docs): the
/// flush plate's moment, which the stiff arm's servos pass on to the base,
/// outweighs the lever of the tip force; with the compliant caps the servos
/// hold much less of it and the base turns less (here: slightly away).
///
/// On the ideal plant only: the turn is a fraction of a degree, and the
/// lab's imperfections move it by as much (`apm reproduce`'s fidelity
/// section, which explains why this plant cannot hold ≈6°).
#[test]
fn angled_wall_turns_towards_the_wall_by_less_than_it_and_further_with_a_lower_k_psi() {
    use apm_plant::contact::Plane;
    let shaped = |k: Option<f64>, arm: Option<Compliance>| {
        run(
            "angled-wall",
            "paper-yaw-shaping",
            ScenarioOptions {
                yaw_shaping_stiffness: k,
                arm,
                ..seed(1)
            },
        )
    };
    let (soft, default, stiff) = (
        shaped(Some(1.2), None),
        shaped(None, None),
        shaped(Some(3.0), None),
    );
    let wall = metric(&default, "wall_yaw_rad");
    assert!((wall - 15f64.to_radians()).abs() < 1e-12);
    // "Towards": the base's x axis turns towards the wall's inward normal −n.
    let n = Plane::<f64>::vertical_wall(0.0, 0.0, wall)
        .unwrap()
        .normal_world
        .into_inner();
    let facing = |yaw: f64| -n.dot(&nalgebra::Vector3::new(yaw.cos(), yaw.sin(), 0.0));
    let mut yaws = Vec::new();
    for (label, o) in [("K_ψ 1.2", &soft), ("K_ψ 1.5", &default), ("K_ψ 3", &stiff)] {
        let yaw = metric(o, "steady_yaw_rad");
        let (plate, lever) = (
            metric(o, "steady_plate_moment_z_nm"),
            metric(o, "steady_lever_torque_z_nm"),
        );
        assert!(
            facing(yaw) > facing(0.0) && yaw > 0.0 && yaw < wall,
            "{label}: steady yaw {yaw} rad, the wall {wall} rad"
        );
        assert!(
            plate > 0.0 && plate + lever > 0.0,
            "{label}: plate moment {plate} N·m, lever {lever} N·m"
        );
        assert_eq!(metric(o, "contact_fraction"), 1.0, "{label}: held on");
        yaws.push(yaw);
    }
    assert!(
        yaws[0] > yaws[1] && yaws[1] > yaws[2],
        "a lower K_ψ turns further: {yaws:?} for K_ψ 1.2, 1.5, 3"
    );
    // The compliant caps pass on less of the plate's moment, and the base
    // turns less.
    let compliant = shaped(None, Some(Compliance::Compliant));
    assert!(
        metric(&compliant, "steady_plate_moment_z_nm")
            < 0.5 * metric(&default, "steady_plate_moment_z_nm")
    );
    assert!(metric(&compliant, "steady_yaw_rad") < yaws[1]);
}

#[test]
fn same_seed_same_metrics_bit_for_bit() {
    for (scenario, controller) in [("string-pull", "paper-compliant"), ("wall", "paper-stiff")] {
        let a = run(scenario, controller, seed(9));
        let b = run(scenario, controller, seed(9));
        let bits = |o: &Outcome| {
            o.metrics
                .iter()
                .map(|(n, v)| (*n, v.to_bits()))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b), "{scenario} / {controller}");
        let c = run(scenario, controller, seed(10));
        assert_ne!(bits(&a), bits(&c), "{scenario}: the seed changes the noise");
    }
}

#[test]
fn scenario_json_has_the_contract_fields() {
    let args = ScenarioArgs {
        name: "string-pull".into(),
        controller: ControllerArgs {
            controller: "paper-compliant".into(),
            ..ControllerArgs::default()
        },
        k_psi: None,
        seed: 4,
        fault: None,
        realism: Realism::Ideal,
        fault_at: None,
        json: true,
        out: None,
        motion: None,
    };
    let mut out = Vec::new();
    scenario::scenario(&args, &mut out).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(v["scenario"], "string-pull");
    assert_eq!(v["controller"], "paper-compliant");
    assert_eq!(v["seed"], 4);
    for k in [
        "applied_force_y_n",
        "steady_displacement_y_m",
        "steady_reference_shift_y_m",
        "steady_force_estimate_y_n",
        "max_abs_displacement_x_m",
        "max_abs_displacement_z_m",
    ] {
        assert!(v["metrics"][k].is_number(), "{k} missing");
    }
    // Unknown names are bad input (exit status 2).
    let bad = ScenarioArgs {
        name: "nope".into(),
        ..args
    };
    assert_eq!(
        scenario::scenario(&bad, &mut Vec::new())
            .unwrap_err()
            .exit_code(),
        2
    );
}

#[test]
fn every_scenario_runs_for_every_registered_controller_or_says_why_not() {
    // Short of a full reproduce: the cheapest scenario for everyone.
    let sc = scenarios::find("yaw-shaping").unwrap();
    for entry in registry::all() {
        match sc.run(entry, &seed(1)) {
            Ok(o) => assert!(
                o.metrics.iter().all(|(_, v)| !v.is_infinite()),
                "{}",
                entry.name
            ),
            Err(e) => assert!(e.is_unsupported(), "{}: {e}", entry.name),
        }
    }
}
