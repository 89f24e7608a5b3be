//! Issue #14: the ideal plant is the model as it was, bit for bit; the lab
//! plant adds its imperfections repeatably; the figures the report sweeps
//! move the way the physics says.

use apm_benches::cli::scenario::parse_realism;
use apm_plant::rigid_body::PAPER_MASS_KG;
use apm_plant::{LabEffects, LabParams, Plant, Realism};
use apm_sim::fidelity::{self, CELL_HALF_RANGES_V, LAB_SWEEPS, YAW_I_LIMITS};
use apm_sim::registry;
use apm_sim::run::paper_plant;
use apm_sim::scenarios::{self, Outcome, ScenarioOptions};

fn run(scenario: &str, controller: &str, options: &ScenarioOptions) -> Outcome {
    scenarios::find(scenario)
        .unwrap()
        .run(registry::find(controller).unwrap(), options)
        .unwrap_or_else(|e| panic!("{scenario} / {controller}: {e}"))
}

fn ideal() -> ScenarioOptions {
    ScenarioOptions {
        seed: ScenarioOptions::DEFAULT_SEED,
        realism: Realism::Ideal,
        ..ScenarioOptions::default()
    }
}

fn lab() -> ScenarioOptions {
    ScenarioOptions {
        seed: ScenarioOptions::DEFAULT_SEED,
        realism: Realism::Lab,
        ..ScenarioOptions::default()
    }
}

fn m(o: &Outcome, name: &str) -> f64 {
    o.metric(name)
        .unwrap_or_else(|| panic!("{}: no {name}", o.scenario))
}

/// `--realism ideal` gives today's figures exactly: these are the metrics of
/// `apm scenario NAME --controller C --json` (seed 1) on the tree before
/// the lab-realism change (commit 93cb7d2), which had no realism.
#[test]
fn ideal_pins_the_model_before_issue_14_bit_for_bit() {
    let t = run("tracking", "paper-compliant", &ideal());
    assert_eq!(m(&t, "rmse_x_m"), 0.002399106280934863);
    assert_eq!(m(&t, "rmse_y_m"), 0.0016016601233098569);
    assert_eq!(m(&t, "rmse_z_m"), 0.002875755271048827);
    assert_eq!(m(&t, "placement_error_y_m"), 0.0013995701263519555);
    assert_eq!(m(&t, "placement_error_z_m"), 0.0013085158992255108);
    let a = run("angled-wall", "paper-yaw-shaping", &ideal());
    assert_eq!(m(&a, "steady_yaw_rad"), 0.007228065482243909);
    assert_eq!(m(&a, "steady_plate_moment_z_nm"), 0.11887568664027875);
    assert_eq!(m(&a, "magnet_release_s"), 28.51);
    let s = run("string-pull", "paper-compliant", &ideal());
    assert_eq!(m(&s, "reference_compliance_m_per_n"), 0.03944624382953392);
    assert_eq!(m(&s, "base_compliance_m_per_n"), 0.07936874664688835);
    let w = run("wall", "paper-compliant", &ideal());
    assert_eq!(m(&w, "contact_x_minus_xd_m"), -0.15774924284654337);
    assert_eq!(m(&w, "arm_retraction_m"), 0.026254375556100634);
    // And the ideal plant has no lab state at all.
    assert!(Plant::new(ideal().plant_config(1).unwrap())
        .unwrap()
        .lab_effects()
        .is_none());
}

#[test]
fn lab_is_the_default_repeatable_and_differs_from_ideal() {
    assert_eq!(ScenarioOptions::default().realism, Realism::Lab);
    let a = run("tracking", "paper-compliant", &lab());
    let b = run("tracking", "paper-compliant", &lab());
    assert_eq!(a.metrics, b.metrics, "same seed, same lab run");
    let i = run("tracking", "paper-compliant", &ideal());
    // The thrust mismatch alone moves z by centimetres (module doc of
    // apm_sim::fidelity); the ideal plant's error is millimetres.
    assert!(
        m(&a, "rmse_z_m") > 5.0 * m(&i, "rmse_z_m"),
        "lab {} vs ideal {}",
        m(&a, "rmse_z_m"),
        m(&i, "rmse_z_m")
    );
    // The trial statistics: mean within its own interval's reach of the
    // pooled figure, a positive half-width over 16 trials.
    let ci = m(&a, "rmse_z_m_trial_ci95");
    assert!(ci > 0.0 && ci < m(&a, "rmse_z_m_trial_mean"));
}

#[test]
fn lab_plant_draws_its_flight_from_the_seed() {
    let c = lab().plant_config(4).unwrap();
    let e = c.lab.expect("lab effects");
    assert_eq!(e, LabEffects::draw(LabParams::cited(), 4));
    assert!((c.body.mass() - (PAPER_MASS_KG + e.mass_error_kg)).abs() < 1e-12);
    // Vibration (0.73 m/s² per sample, module table of realism) in
    // quadrature with the sensor's 0.1 m/s².
    let base = paper_plant(4).accelerometer.noise_std;
    let v = LabParams::<f64>::cited().accel_vibration_std_mps2;
    assert!((v - 0.7295).abs() < 0.002, "{v}");
    assert!((c.accelerometer.noise_std - (base * base + v * v).sqrt()).abs() < 1e-12);
    assert_ne!(
        e.mass_error_kg,
        lab().plant_config(5).unwrap().lab.unwrap().mass_error_kg
    );
    let plant = Plant::new(c).unwrap();
    assert_eq!(plant.lab_effects(), Some(&e));
    // Invalid magnitudes are refused by name.
    let mut p = LabParams::<f64>::cited();
    p.gust_correlation_s = 0.0;
    let mut bad = paper_plant(1);
    bad.lab = Some(LabEffects::draw(p, 1));
    assert!(matches!(
        Plant::new(bad),
        Err(apm_plant::PlantError::Parameter("lab"))
    ));
}

#[test]
fn realism_flag_parses_both_names_and_refuses_others() {
    assert_eq!(parse_realism("lab"), Ok(Realism::Lab));
    assert_eq!(parse_realism("ideal"), Ok(Realism::Ideal));
    let e = parse_realism("real").unwrap_err();
    assert_eq!((e.kind, e.name.as_str()), ("realism", "real"));
    assert_eq!(e.known, ["lab", "ideal"]);
    assert!(e.to_string().contains("'real' (known: lab, ideal)"), "{e}");
}

/// The report's thrust sweep: with the other lab effects as cited, the z
/// figures grow with the thrust gain's spread, from the calibrated vehicle
/// to the lab's uncalibrated battery, while x barely moves.
#[test]
fn z_figures_grow_with_the_thrust_spread() {
    let sweep = fidelity::thrust_sweep(1, 2).unwrap();
    assert_eq!(sweep.len(), CELL_HALF_RANGES_V.len());
    let z: Vec<f64> = sweep
        .iter()
        .map(|p| m(&p.outcome, "rmse_z_m_trial_mean"))
        .collect();
    let x: Vec<f64> = sweep
        .iter()
        .map(|p| m(&p.outcome, "rmse_x_m_trial_mean"))
        .collect();
    assert!(z[z.len() - 1] > 3.0 * z[0], "{z:?}");
    assert!(z.windows(2).all(|w| w[1] >= w[0] * 0.95), "{z:?}");
    assert!((x[x.len() - 1] - x[0]).abs() < 0.2 * x[0], "{x:?}");
    assert!((fidelity::thrust_spread(0.175) - 0.0924).abs() < 1e-3);
}

/// The angled wall's steady yaw: PX4's yaw-rate integral takes the contact
/// torque at its default limit and the yaw decays; without the integral the
/// base keeps a larger yaw towards the wall.
#[test]
fn the_yaw_integral_limit_decides_the_angled_walls_steady_yaw() {
    let sweep = fidelity::yaw_sweep(1, Realism::Ideal, 2).unwrap();
    assert_eq!(sweep.len(), YAW_I_LIMITS.len());
    let yaw = |l: f64| {
        sweep
            .iter()
            .find(|(x, _)| *x == l)
            .map(|(_, o)| m(o, "steady_yaw_rad"))
            .unwrap()
    };
    assert!(yaw(0.0) > 2.0 * yaw(2.0), "{} vs {}", yaw(0.0), yaw(2.0));
    assert!(yaw(0.0) > 0.0 && yaw(0.0) < fidelity::FIG10_YAW_RAD);
    // The default limit is PX4's: the sweep's 2 rad/s² run is the plain one.
    let plain = run("angled-wall", "paper-yaw-shaping", &ideal());
    assert_eq!(yaw(2.0), m(&plain, "steady_yaw_rad"));
}

/// Every lab magnitude but the thrust spread is swept around its cited
/// value, and the sweeps move Table I the way the physics says: the wall's
/// pull on the approach shifts the x tracking, the vibration's random force
/// estimate the y tracking, and the thrust spread, not these, decides z.
#[test]
fn every_lab_magnitude_is_swept_and_moves_table_i_as_the_physics_says() {
    let cited = LabParams::<f64>::cited();
    let names: Vec<&str> = LAB_SWEEPS.iter().map(|s| s.name).collect();
    for part in [
        "vibration",
        "misalignment",
        "mass error",
        "drag",
        "wall",
        "CoM",
        "moving mass",
    ] {
        assert!(
            names.iter().any(|n| n.contains(part)),
            "{part} not swept: {names:?}"
        );
    }
    for sw in &LAB_SWEEPS {
        let v = fidelity::sweep_values(sw);
        let c = (sw.cited)(&cited);
        assert!(v.windows(2).all(|w| w[0] < w[1]), "{}: {v:?}", sw.name);
        assert!(v[0] < c && c < v[v.len() - 1], "{}: {c} in {v:?}", sw.name);
        assert!(
            v.iter().any(|x| (x - c).abs() < 1e-9),
            "{}: cited run",
            sw.name
        );
    }
    let sweep = |part: &str| {
        let sw = LAB_SWEEPS.iter().find(|s| s.name.contains(part)).unwrap();
        fidelity::lab_sweep(sw, 1, 2).unwrap()
    };
    let ends = |runs: &[(f64, Outcome)], metric: &str| {
        (m(&runs[0].1, metric), m(&runs[runs.len() - 1].1, metric))
    };
    // 6 % of the 34.6 N thrust is 2 N of pull towards the target's wall
    // while the base approaches it: the x error grows with it.
    let wall = sweep("wall");
    let (x0, x6) = ends(&wall, "rmse_x_m_trial_mean");
    assert!(x6 > 3.0 * x0, "wall pull 0 → 6 %: rmse x {x0} → {x6}");
    // Vibration enters the force estimate as a random force: 15 m/s² per
    // sample gives a y tracking error several times the noiseless one.
    let vib = sweep("vibration");
    let (y0, y15) = ends(&vib, "rmse_y_m_trial_mean");
    assert!(y15 > 2.0 * y0, "vibration 0 → 15 m/s²: rmse y {y0} → {y15}");
    // The z figures: the thrust spread's span dwarfs the others'.
    let thrust = fidelity::thrust_sweep(1, 2).unwrap();
    let mut all = vec![(
        String::from("thrust"),
        thrust.iter().map(|p| &p.outcome).collect::<Vec<_>>(),
    )];
    all.push((String::from("wall"), wall.iter().map(|(_, o)| o).collect()));
    all.push((
        String::from("vibration"),
        vib.iter().map(|(_, o)| o).collect(),
    ));
    let d = fidelity::decider(2, &all).unwrap();
    assert_eq!(d.name, "thrust", "{d:?}");
    assert!(d.high_m > 5.0 * d.low_m, "{d:?}");
    let d = fidelity::decider(0, &all).unwrap();
    assert_eq!(d.name, "wall", "{d:?}");
}

/// The chosen near-wall ramp is run beside its derivation: the pulls at the
/// wall are the derivation's (2.25 % and 4.51 % of thrust for the two sinks,
/// against the ramp's 2 %), the stronger pull moves the base further in x on
/// the approach and its yaw torque turns the base away from the angled
/// wall, the ideal plant holds fig. 9's compliant-base, stiff-arm wall on
/// every seed, and the cited row is the default lab plant's.
#[test]
fn the_near_wall_ramp_is_checked_against_its_derivation() {
    let pulls: Vec<f64> = fidelity::WALL_MODELS
        .iter()
        .map(|&(_, r, i)| fidelity::pull_at_the_wall(&fidelity::wall_model_params(r, i)))
        .collect();
    assert!((pulls[0] - 0.02).abs() < 1e-12, "{pulls:?}");
    assert!((pulls[1] - 0.02253).abs() < 1e-4, "{pulls:?}");
    assert!((pulls[2] - 2.0 * pulls[1]).abs() < 1e-12, "{pulls:?}");
    assert_eq!(
        fidelity::wall_model_params(0.02, 0.0),
        LabParams::<f64>::cited()
    );
    let rows = fidelity::wall_model_check(1, 2).unwrap();
    assert_eq!(rows.len(), fidelity::WALL_MODELS.len() + 1);
    let x = |k: usize| m(&rows[k].tracking, "rmse_x_m_trial_mean");
    assert!(
        x(2) > 1.5 * x(1),
        "half-space {} vs whole-space {}",
        x(2),
        x(1)
    );
    // The derived inflow's yaw torque turns the base away from the angled
    // wall: less yaw towards it than under the ramp (no yaw integral).
    let yaw = |k: usize| m(&rows[k].angled_no_integral, "steady_yaw_rad");
    assert!(
        yaw(2) < yaw(0) && yaw(1) < yaw(0),
        "{} {} {}",
        yaw(0),
        yaw(1),
        yaw(2)
    );
    let ideal = &rows[rows.len() - 1];
    assert!(ideal.params.is_none());
    assert_eq!(ideal.contact_held, fidelity::CONTACT_SEEDS as usize);
    // The cited row's tracking is the lab default's.
    let plain = run(
        "tracking",
        "paper-compliant",
        &ScenarioOptions {
            seed: 1,
            realism: Realism::Lab,
            ..ScenarioOptions::default()
        },
    );
    assert_eq!(x(0).to_bits(), m(&plain, "rmse_x_m_trial_mean").to_bits());
}
