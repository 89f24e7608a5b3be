//! The report's fidelity section: the paper's figures beside
//! ours under both plant models with 95 % confidence intervals over the
//! trials, and the results plotted against the parameters that decide them
//! over their plausible ranges (no parameter is set to land on a figure).
//!
//! - **Table I** (`tracking`, paper-compliant): per-trial mean ± 95 % CI
//!   of the tracking rmse and the placement error, lab and ideal, and the
//!   ratio lab / paper.
//! - **Thrust mismatch** decides the z figures: the force estimate
//!   `f_e = m R a − Λ` (section IV-A-2) reads a thrust gain `k ≠ 1` as an
//!   external force `≈ m g (k − 1)`, and the translational admittance moves
//!   the reference by `f_e / K_v` (`K_v` = 25 N/m): 1 % of thrust is
//!   ≈ 14 mm. [`thrust_sweep`] plots the z figures against the thrust
//!   gain's spread, from a calibrated vehicle (0) to a battery flown from
//!   full to its nominal voltage uncalibrated (the lab's ±9 %).
//! - **Every other lab magnitude** ([`LAB_SWEEPS`]): each is swept over
//!   its plausible range with the others as cited, Table I against it
//!   ([`lab_sweep`]). The magnitudes with no published figure (module table
//!   of `apm_plant::realism`) are among them, so whatever decides a
//!   result is on a plot.
//! - **The angled wall** (`angled-wall`, paper-yaw-shaping): the steady
//!   yaw is `ψ = (τ − τ_I) / (J K_P,rate k_ψ (1 − 1/K_ψ))` in the inner
//!   loop's quasi-static balance, `τ` the net contact yaw torque, `τ_I` the
//!   part the yaw-rate integral carries, at most its limit (PX4's
//!   MC_YR_INT_LIM, 0.3 of full authority: 2 rad/s² × I_zz here). Below the
//!   limit the integral takes the whole torque and the yaw decays to
//!   zero; [`yaw_sweep`] plots the steady yaw against the limit.

use crate::registry::Compliance;
use crate::registry::{self, Entry};
use crate::scenarios::{self, angled_wall, tracking, wall, Outcome, ScenarioOptions};
use apm_plant::attitude::AttitudeGains;
use apm_plant::contact::Plane;
use apm_plant::realism::LabState;
use apm_plant::rigid_body::{ASSUMED_INERTIA_DIAG, GRAVITY, PAPER_MASS_KG};
use apm_plant::{LabEffects, LabParams, Realism};
use nalgebra::{UnitQuaternion, Vector3};

/// The controller of Table I's comparison (the paper's compliant law).
pub const TRACKING_CONTROLLER: &str = "paper-compliant";
/// The controller of the angled wall (eq. 12 with K_ψ 1.5).
pub const YAW_CONTROLLER: &str = "paper-yaw-shaping";

/// Table I in metres (cm in the paper), per metric of
/// [`tracking::TRIAL_METRICS`].
pub const TABLE_I_M: [f64; 5] = [0.01803, 0.00102, 0.03390, 0.02157, 0.11166];
/// Fig. 10's steady yaw, ≈6°, rad.
pub const FIG10_YAW_RAD: f64 = 6.0 * std::f64::consts::PI / 180.0;

/// Half-widths of the cell-voltage range swept by [`thrust_sweep`], V
/// (around the lab's mid-voltage 3.875 V; 0.175 V is the lab's own range).
pub const CELL_HALF_RANGES_V: [f64; 6] = [0.0, 0.02, 0.04, 0.07, 0.11, 0.175];
/// Yaw-rate integral limits swept by [`yaw_sweep`], rad/s² (PX4's default
/// here is 2).
pub const YAW_I_LIMITS: [f64; 8] = [0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 6.0];

/// The thrust-gain spread (±, fraction) of a cell-voltage half-range `h`:
/// `((m + h)/m)² − 1`.
pub fn thrust_spread(h: f64) -> f64 {
    let mid = 0.5 * (3.70 + 4.05);
    ((mid + h) / mid).powi(2) - 1.0
}

/// The translational admittance's stiffness of the paper-compliant law,
/// N/m (`K_v = 25 I`, fig. 6 "stiff").
pub const K_V_N_PER_M: f64 = 25.0;

/// One lab magnitude [`lab_sweep`] varies, in the unit it is shown in.
pub struct LabSweep {
    /// What it is, for the table and the plot.
    pub name: &'static str,
    /// The unit of [`LabSweep::values`].
    pub unit: &'static str,
    /// The plot's file name in the report directory.
    pub file: &'static str,
    /// Where the cited figure comes from, in a few words.
    pub source: &'static str,
    /// The values swept (the cited one among them).
    pub values: &'static [f64],
    /// Sets the magnitude to a value in [`LabSweep::unit`].
    pub set: fn(&mut LabParams<f64>, f64),
    /// The cited magnitude in [`LabSweep::unit`].
    pub cited: fn(&LabParams<f64>) -> f64,
}

fn set_vibration(p: &mut LabParams<f64>, v: f64) {
    p.accel_vibration_std_mps2 = v;
}
fn get_vibration(p: &LabParams<f64>) -> f64 {
    p.accel_vibration_std_mps2
}
fn set_misalignment(p: &mut LabParams<f64>, deg: f64) {
    p.misalignment_std_rad = deg.to_radians();
}
fn get_misalignment(p: &LabParams<f64>) -> f64 {
    p.misalignment_std_rad.to_degrees()
}
fn set_mass(p: &mut LabParams<f64>, g: f64) {
    p.mass_error_std_kg = g * 1e-3;
}
fn get_mass(p: &LabParams<f64>) -> f64 {
    p.mass_error_std_kg * 1e3
}
fn set_drag(p: &mut LabParams<f64>, d: f64) {
    p.drag_rotor_plane_per_s = d;
}
fn get_drag(p: &LabParams<f64>) -> f64 {
    p.drag_rotor_plane_per_s
}
fn set_wall(p: &mut LabParams<f64>, pct: f64) {
    p.wall_pull_fraction = pct * 1e-2;
}
fn get_wall(p: &LabParams<f64>) -> f64 {
    p.wall_pull_fraction * 1e2
}
fn set_moving_mass(p: &mut LabParams<f64>, g: f64) {
    p.arm_moving_mass_kg = g * 1e-3;
}
fn get_moving_mass(p: &LabParams<f64>) -> f64 {
    p.arm_moving_mass_kg * 1e3
}
/// The arm's mass less its three servos, g: the paper's 518 g (section II)
/// minus 3 × 82 g (ROBOTIS e-Manual, XH430), the most its moving links,
/// platform and tool can weigh.
pub const ARM_NON_SERVO_MASS_G: f64 = 518.0 - 3.0 * 82.0;
fn set_com(p: &mut LabParams<f64>, mm: f64) {
    p.com_offset_std_m = mm * 1e-3;
}
fn get_com(p: &LabParams<f64>) -> f64 {
    p.com_offset_std_m * 1e3
}

/// The lab magnitudes other than the thrust spread, each over its plausible
/// range (module table of `apm_plant::realism`).
pub const LAB_SWEEPS: [LabSweep; 7] = [
    LabSweep {
        name: "IMU vibration (σ per 1 kHz sample)",
        unit: "m/s²",
        file: "fidelity-lab-vibration.png",
        source: "ArduPilot's raw 15 m/s² at blade passing through PX4's 30 Hz filter; 2.9: the once-per-revolution line; 15: the raw figure as white",
        values: &[0.0, 1.5, 2.9, 5.0, 10.0, 15.0],
        set: set_vibration,
        cited: get_vibration,
    },
    LabSweep {
        name: "IMU / mocap misalignment (σ)",
        unit: "°",
        file: "fidelity-lab-misalignment.png",
        source: "no published figure",
        values: &[0.0, 0.1, 0.25, 0.5, 1.0],
        set: set_misalignment,
        cited: get_misalignment,
    },
    LabSweep {
        name: "mass error (σ)",
        unit: "g",
        file: "fidelity-lab-mass.png",
        source: "paper's 10 g step; per-flight spread unpublished",
        values: &[0.0, 10.0, 35.0, 50.0],
        set: set_mass,
        cited: get_mass,
    },
    LabSweep {
        name: "rotor drag (rotor plane, per unit mass)",
        unit: "1/s",
        file: "fidelity-lab-drag.png",
        source: "Faessler et al. 2018: 0.544 / 0.386, unscaled",
        values: &[0.0, 0.2, 0.465, 0.7, 1.0],
        set: set_drag,
        cited: get_drag,
    },
    LabSweep {
        name: "near-wall pull at zero gap",
        unit: "% of thrust",
        file: "fidelity-lab-wall.png",
        source: "no published figure",
        values: &[0.0, 1.0, 2.0, 4.0, 6.0],
        set: set_wall,
        cited: get_wall,
    },
    LabSweep {
        name: "CoM offset (σ, body x and y)",
        unit: "mm",
        file: "fidelity-lab-com.png",
        source: "no published figure",
        values: &[0.0, 2.5, 5.0, 10.0, 15.0],
        set: set_com,
        cited: get_com,
    },
    LabSweep {
        name: "arm's moving mass",
        unit: "g",
        file: "fidelity-lab-moving-mass.png",
        source: "no published figure; at most the arm's 518 g less three 82 g XH430s",
        values: &[0.0, 50.0, 100.0, 200.0, ARM_NON_SERVO_MASS_G],
        set: set_moving_mass,
        cited: get_moving_mass,
    },
];

/// Why a fidelity computation failed.
#[derive(Debug, thiserror::Error)]
pub enum FidelityError {
    /// A scenario or controller the section needs is not registered.
    #[error("not registered: {0}")]
    Missing(String),
    /// One of its runs failed.
    #[error("{scenario} / {controller}: {source}")]
    Scenario {
        /// The scenario.
        scenario: String,
        /// The controller.
        controller: String,
        /// Why.
        source: crate::scenarios::ScenarioError,
    },
}

fn entry(name: &str) -> Result<&'static Entry, FidelityError> {
    registry::find(name).ok_or_else(|| FidelityError::Missing(name.to_string()))
}

/// `scenario` for `controller` under `options`.
pub fn run(
    scenario: &str,
    controller: &str,
    options: &ScenarioOptions,
) -> Result<Outcome, FidelityError> {
    let sc = scenarios::find(scenario).ok_or_else(|| FidelityError::Missing(scenario.into()))?;
    sc.run(entry(controller)?, options)
        .map_err(|source| FidelityError::Scenario {
            scenario: scenario.into(),
            controller: controller.into(),
            source,
        })
}

/// One point of [`thrust_sweep`]: the spread (±, fraction) and the
/// tracking outcome.
pub struct ThrustPoint {
    /// Thrust-gain spread, ± fraction.
    pub spread: f64,
    /// The tracking run.
    pub outcome: Outcome,
}

/// `tracking` (paper-compliant, lab) for every half-range of
/// [`CELL_HALF_RANGES_V`], the other lab figures as cited.
pub fn thrust_sweep(seed: u64, threads: usize) -> Result<Vec<ThrustPoint>, FidelityError> {
    let runs = crate::pool::map(&CELL_HALF_RANGES_V, threads, |&h| {
        let mut p = LabParams::<f64>::cited();
        let mid = 0.5 * (p.cell_voltage_range_v.0 + p.cell_voltage_range_v.1);
        p.cell_voltage_range_v = (mid - h, mid + h);
        let o = ScenarioOptions {
            seed,
            realism: Realism::Lab,
            lab_params: Some(p),
            ..ScenarioOptions::default()
        };
        run(tracking::NAME, TRACKING_CONTROLLER, &o).map(|outcome| ThrustPoint {
            spread: thrust_spread(h),
            outcome,
        })
    });
    runs.into_iter().collect()
}

/// The values [`lab_sweep`] runs: [`LabSweep::values`] and the cited one,
/// ascending, each once.
pub fn sweep_values(sweep: &LabSweep) -> Vec<f64> {
    let mut v = sweep.values.to_vec();
    v.push((sweep.cited)(&LabParams::cited()));
    v.retain(|x| x.is_finite());
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs().max(1.0));
    v
}

/// Trials of `o` that crashed.
pub fn crashed_trials(o: &Outcome) -> usize {
    o.traces.iter().filter(|t| t.crash.is_some()).count()
}

/// `tracking` (paper-compliant, lab) for every value of [`sweep_values`], the other
/// lab magnitudes as cited: (value, outcome).
pub fn lab_sweep(
    sweep: &LabSweep,
    seed: u64,
    threads: usize,
) -> Result<Vec<(f64, Outcome)>, FidelityError> {
    let runs = crate::pool::map(&sweep_values(sweep), threads, |&v| {
        let mut p = LabParams::<f64>::cited();
        (sweep.set)(&mut p, v);
        let o = ScenarioOptions {
            seed,
            realism: Realism::Lab,
            lab_params: Some(p),
            ..ScenarioOptions::default()
        };
        run(tracking::NAME, TRACKING_CONTROLLER, &o).map(|r| (v, r))
    });
    runs.into_iter().collect()
}

/// `angled-wall` (paper-yaw-shaping) for every limit of [`YAW_I_LIMITS`]
/// under `realism`: (limit, outcome).
pub fn yaw_sweep(
    seed: u64,
    realism: Realism,
    threads: usize,
) -> Result<Vec<(f64, Outcome)>, FidelityError> {
    let runs = crate::pool::map(&YAW_I_LIMITS, threads, |&l| {
        let o = ScenarioOptions {
            seed,
            realism,
            yaw_rate_integral_limit_radps2: Some(l),
            ..ScenarioOptions::default()
        };
        run(angled_wall::NAME, YAW_CONTROLLER, &o).map(|r| (l, r))
    });
    runs.into_iter().collect()
}

/// The vehicle's yaw inertia I_zz, kg·m² (the plant's assumed inertia,
/// `apm_plant::rigid_body::ASSUMED_INERTIA_DIAG`).
pub const I_ZZ_KG_M2: f64 = ASSUMED_INERTIA_DIAG[2];

/// The inner loop's yaw gains of the plant (`AttitudeGains::assumed`, PX4's
/// defaults): (attitude P k_ψ, rate P K_P,rate), 1/s.
pub fn yaw_gains_per_s() -> (f64, f64) {
    let g = AttitudeGains::<f64>::assumed();
    (g.attitude_p.z, g.rate_p.z)
}

/// PX4's yaw-rate integral limit of the plant, rad/s² (MC_YR_INT_LIM, 0.3
/// of the authority; `AttitudeGains::assumed`).
pub fn yaw_integral_limit_radps2() -> f64 {
    AttitudeGains::<f64>::assumed().rate_integral_limit.z
}

/// The quasi-static yaw stiffness of eq. 12 with PX4's proportional loops,
/// `I_zz K_P,rate k_ψ (1 − 1/K_ψ)`, N·m/rad.
pub fn yaw_stiffness_nm_per_rad(k_psi: f64) -> f64 {
    let (k_att, k_rate) = yaw_gains_per_s();
    I_ZZ_KG_M2 * k_att * k_rate * (1.0 - 1.0 / k_psi)
}

/// K_ψ values of [`kpsi_sweep`] (the registered controller's is 1.5).
pub const K_PSI: [f64; 5] = [1.05, 1.1, 1.2, 1.5, 3.0];

/// `angled-wall` (paper-yaw-shaping, lab) for every K_ψ of [`K_PSI`], at
/// PX4's yaw-rate integral limit and without the integral: (K_ψ, with,
/// without).
pub fn kpsi_sweep(
    seed: u64,
    threads: usize,
) -> Result<Vec<(f64, Outcome, Outcome)>, FidelityError> {
    let mut items = Vec::new();
    for k in K_PSI {
        for limit in [None, Some(0.0)] {
            items.push((k, limit));
        }
    }
    let runs = crate::pool::map(&items, threads, |&(k, limit)| {
        let o = ScenarioOptions {
            seed,
            realism: Realism::Lab,
            yaw_shaping_stiffness: Some(k),
            yaw_rate_integral_limit_radps2: limit,
            ..ScenarioOptions::default()
        };
        run(angled_wall::NAME, YAW_CONTROLLER, &o)
    });
    let mut runs = runs.into_iter().collect::<Result<Vec<_>, _>>()?.into_iter();
    let mut v = Vec::new();
    for k in K_PSI {
        if let (Some(with), Some(without)) = (runs.next(), runs.next()) {
            v.push((k, with, without));
        }
    }
    Ok(v)
}

/// The near-wall models [`wall_model_check`] runs side by side: (label,
/// ramp fraction at zero gap, scale on the derived inflow). The first is
/// the cited set.
pub const WALL_MODELS: [(&str, f64, f64); 3] = [
    ("chosen ramp (cited)", 0.02, 0.0),
    ("derived inflow, whole-space sink", 0.0, 0.5),
    ("derived inflow, half-space sink", 0.0, 1.0),
];

/// Seeds `1..=CONTACT_SEEDS` of [`wall_model_check`]'s contact count.
pub const CONTACT_SEEDS: u64 = 8;

/// Fig. 9's combination that needs the wall to hold the tip: the compliant
/// base (`paper-compliant`) with the stiff arm.
pub const CONTACT_CONTROLLER: &str = "paper-compliant";

/// What "holding contact" means here: the `wall` scenario's contact
/// fraction over its contact window above this (as the fig. 9 test).
pub const CONTACT_HELD: f64 = 0.99;

/// One row of [`wall_model_check`].
pub struct WallModelPoint {
    /// [`WALL_MODELS`]' label, or "ideal plant".
    pub label: &'static str,
    /// The lab magnitudes of the row (`None`: the ideal plant).
    pub params: Option<LabParams<f64>>,
    /// `tracking` (paper-compliant) under them.
    pub tracking: Outcome,
    /// Seeds of `1..=CONTACT_SEEDS` on which `wall` ([`CONTACT_CONTROLLER`],
    /// stiff arm) held contact ([`CONTACT_HELD`]).
    pub contact_held: usize,
    /// `angled-wall` ([`YAW_CONTROLLER`]) without the yaw-rate integral,
    /// where the net contact torque shows in the steady yaw.
    pub angled_no_integral: Outcome,
}

/// The lab magnitudes of a [`WALL_MODELS`] row.
pub fn wall_model_params(ramp: f64, image: f64) -> LabParams<f64> {
    let mut p = LabParams::<f64>::cited();
    p.wall_pull_fraction = ramp;
    p.wall_image_scale = image;
    p
}

/// The near-wall pull of `params` on a level vehicle in hover (3.53 kg)
/// whose front rotor discs' edges touch a wall ahead, as a fraction of its
/// thrust: the ramp's and the derived inflow's together.
pub fn pull_at_the_wall(params: &LabParams<f64>) -> f64 {
    let s = LabState::new(LabEffects::draw(*params, 0), 0, [0.0; 3]);
    let thrust = PAPER_MASS_KG * GRAVITY;
    let rotors = apm_plant::quadrotor::QuadrotorParams::<f64>::assumed();
    let a = rotors.arm_length_m / 2f64.sqrt();
    let hubs = rotors.rotor_offsets_body();
    let Some(wall) = Plane::new(
        Vector3::new(a + params.rotor_radius_m, 0.0, 0.0),
        -Vector3::x(),
    ) else {
        return f64::NAN;
    };
    let (f, _) = s.near_wall_wrench_world(
        PAPER_MASS_KG,
        thrust,
        &UnitQuaternion::identity(),
        &Vector3::zeros(),
        &hubs,
        &wall,
    );
    (f.x + s.wall_pull_n(0.0, thrust)) / thrust
}

/// Every [`WALL_MODELS`] row and the ideal plant: Table I (`tracking`) and
/// how often fig. 9's compliant base with the stiff arm holds the wall.
pub fn wall_model_check(seed: u64, threads: usize) -> Result<Vec<WallModelPoint>, FidelityError> {
    let mut rows: Vec<(&'static str, Option<LabParams<f64>>)> = WALL_MODELS
        .iter()
        .map(|&(l, r, i)| (l, Some(wall_model_params(r, i))))
        .collect();
    rows.push(("ideal plant", None));
    let options = |p: Option<LabParams<f64>>, seed: u64| ScenarioOptions {
        seed,
        realism: if p.is_some() {
            Realism::Lab
        } else {
            Realism::Ideal
        },
        lab_params: p,
        ..ScenarioOptions::default()
    };
    // Per row, in this order: tracking, the angled wall without the yaw
    // integral, then the wall on each contact seed.
    let mut jobs: Vec<(&str, &str, ScenarioOptions)> = Vec::new();
    for (_, p) in &rows {
        jobs.push((tracking::NAME, TRACKING_CONTROLLER, options(*p, seed)));
        jobs.push((
            angled_wall::NAME,
            YAW_CONTROLLER,
            ScenarioOptions {
                yaw_rate_integral_limit_radps2: Some(0.0),
                ..options(*p, seed)
            },
        ));
        for sd in 1..=CONTACT_SEEDS {
            jobs.push((
                wall::NAME,
                CONTACT_CONTROLLER,
                ScenarioOptions {
                    arm: Some(Compliance::Stiff),
                    ..options(*p, sd)
                },
            ));
        }
    }
    let runs = crate::pool::map(&jobs, threads, |(scenario, controller, o)| {
        run(scenario, controller, o)
    });
    let mut runs = runs.into_iter();
    let mut out = Vec::new();
    for (label, params) in rows {
        let tracking = runs.next().ok_or(FidelityError::Missing(label.into()))??;
        let angled_no_integral = runs.next().ok_or(FidelityError::Missing(label.into()))??;
        let mut held = 0;
        for _ in 1..=CONTACT_SEEDS {
            let o = runs.next().ok_or(FidelityError::Missing(label.into()))??;
            if metric(&o, "contact_fraction") > CONTACT_HELD {
                held += 1;
            }
        }
        out.push(WallModelPoint {
            label,
            params,
            tracking,
            contact_held: held,
            angled_no_integral,
        });
    }
    Ok(out)
}

/// Metric `name` of `o`, NaN where the outcome lacks it.
pub fn metric(o: &Outcome, name: &str) -> f64 {
    o.metric(name).unwrap_or(f64::NAN)
}

/// Labels of [`tracking::TRIAL_METRICS`] in the report.
pub const TABLE_I_LABELS: [&str; 5] = [
    "tracking rmse x",
    "tracking rmse y",
    "tracking rmse z",
    "placement error y",
    "placement error z",
];

/// The lab magnitude (by name) whose range moves a Table I metric most, and
/// the metric's lowest and highest mean over that range, m.
#[derive(Clone, Debug, PartialEq)]
pub struct Decider {
    /// The magnitude's name ([`LabSweep::name`], or the thrust spread's).
    pub name: String,
    /// Lowest mean over the magnitude's range, m.
    pub low_m: f64,
    /// Highest mean over the magnitude's range, m.
    pub high_m: f64,
}

/// For metric `k` of [`tracking::TRIAL_METRICS`], the magnitude among
/// `sweeps` (name, runs) whose range spans the metric most.
pub fn decider(k: usize, sweeps: &[(String, Vec<&Outcome>)]) -> Option<Decider> {
    let name = tracking::TRIAL_METRICS.get(k)?.0;
    sweeps
        .iter()
        .filter_map(|(n, runs)| {
            let v: Vec<f64> = runs
                .iter()
                .map(|o| metric(o, name))
                .filter(|v| v.is_finite())
                .collect();
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (hi >= lo).then(|| Decider {
                name: n.clone(),
                low_m: lo,
                high_m: hi,
            })
        })
        .max_by(|a, b| (a.high_m - a.low_m).total_cmp(&(b.high_m - b.low_m)))
}

/// Table I's five figures ([`tracking::TRIAL_METRICS`]' means) of `o`, m
/// (NaN where the outcome lacks one).
pub fn table_i_means(o: &Outcome) -> [f64; 5] {
    tracking::TRIAL_METRICS.map(|(mean, _)| metric(o, mean))
}

/// The 95 % confidence half-widths of [`table_i_means`], m.
pub fn table_i_cis(o: &Outcome) -> [f64; 5] {
    tracking::TRIAL_METRICS.map(|(_, ci)| metric(o, ci))
}

/// Table I under one plant: the five figures with their 95 % confidence
/// half-widths over the trials, and how many trials crashed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TableI {
    /// Per-trial means ([`TABLE_I_LABELS`] order), m.
    pub mean_m: [f64; 5],
    /// Their 95 % confidence half-widths (Student t), m.
    pub ci_m: [f64; 5],
    /// Trials that crashed, of [`tracking::TRIALS`].
    pub crashed: usize,
}

impl TableI {
    fn of(o: &Outcome) -> Self {
        Self {
            mean_m: table_i_means(o),
            ci_m: table_i_cis(o),
            crashed: crashed_trials(o),
        }
    }
}

/// One point of the thrust-gain sweep: the spread and Table I there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThrustRow {
    /// Thrust-gain spread, ± fraction.
    pub spread: f64,
    /// Table I's figures ([`TABLE_I_LABELS`] order), m.
    pub figures_m: [f64; 5],
}

/// One value of a [`LabSweep`] and Table I there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SweepRow {
    /// The magnitude, in [`LabSweep::unit`].
    pub value: f64,
    /// Whether it is the cited value.
    pub cited: bool,
    /// Table I's figures ([`TABLE_I_LABELS`] order), m.
    pub figures_m: [f64; 5],
    /// Trials that crashed, of [`tracking::TRIALS`].
    pub crashed: usize,
}

/// One [`LabSweep`] over its range.
pub struct SweepTable {
    /// What was swept.
    pub sweep: &'static LabSweep,
    /// Its cited value, in [`LabSweep::unit`].
    pub cited: f64,
    /// Ascending values ([`sweep_values`]).
    pub rows: Vec<SweepRow>,
}

/// One near-wall model of [`wall_model_check`], reduced to its figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallModelRow {
    /// [`WALL_MODELS`]' label, or "ideal plant".
    pub label: &'static str,
    /// [`pull_at_the_wall`] of the row's magnitudes, fraction of thrust
    /// (`None`: the ideal plant).
    pub pull_fraction: Option<f64>,
    /// Table I's figures under it, m.
    pub figures_m: [f64; 5],
    /// Seeds of `1..=CONTACT_SEEDS` on which the wall held the tip.
    pub contact_held: usize,
    /// Steady yaw on the angled wall without the yaw-rate integral, rad.
    pub steady_yaw_no_integral_rad: f64,
}

/// One yaw-rate integral limit of the angled-wall sweep, lab and ideal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawRow {
    /// The yaw-rate integral limit, rad/s².
    pub limit_radps2: f64,
    /// Steady yaw on the lab plant, rad.
    pub lab_yaw_rad: f64,
    /// Net contact yaw torque on the lab plant (plate moment plus the tip
    /// force's lever), N·m.
    pub lab_net_torque_nm: f64,
    /// Steady yaw on the ideal plant, rad.
    pub ideal_yaw_rad: f64,
    /// Net contact yaw torque on the ideal plant, N·m.
    pub ideal_net_torque_nm: f64,
}

/// One K_ψ of the angled-wall sweep (lab), with PX4's yaw-rate integral
/// and without it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KpsiRow {
    /// eq. 12's K_ψ.
    pub k_psi: f64,
    /// [`yaw_stiffness_nm_per_rad`] at it, N·m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Steady yaw with PX4's integral, rad.
    pub yaw_with_integral_rad: f64,
    /// Steady yaw without it, rad.
    pub yaw_without_integral_rad: f64,
}

/// Every figure of the report's fidelity section, computed; the report
/// renders it (Markdown and plots) without running anything.
pub struct Study {
    /// The seed every run used.
    pub seed: u64,
    /// The cited lab magnitudes (the rows' baseline).
    pub cited: LabParams<f64>,
    /// Table I on the lab plant.
    pub lab: TableI,
    /// Table I on the ideal plant.
    pub ideal: TableI,
    /// For each of Table I's figures, the lab magnitude whose range moves
    /// it most ([`decider`] over the thrust spread and every sweep).
    pub deciders: [Option<Decider>; 5],
    /// The thrust-gain sweep, ascending spread.
    pub thrust: Vec<ThrustRow>,
    /// Every [`LAB_SWEEPS`] entry, in that order.
    pub sweeps: Vec<SweepTable>,
    /// [`WALL_MODELS`] and the ideal plant.
    pub wall_models: Vec<WallModelRow>,
    /// The angled wall against the yaw-rate integral limit
    /// ([`YAW_I_LIMITS`]).
    pub yaw: Vec<YawRow>,
    /// The angled wall against K_ψ ([`K_PSI`]).
    pub kpsi: Vec<KpsiRow>,
}

/// The net contact yaw torque of an angled-wall outcome: the flush plate's
/// moment plus the tip force's lever, N·m.
pub fn net_contact_yaw_torque_nm(o: &Outcome) -> f64 {
    metric(o, "steady_plate_moment_z_nm") + metric(o, "steady_lever_torque_z_nm")
}

/// Runs everything the fidelity section shows: Table I on both plants, the
/// thrust and lab sweeps, the near-wall models and the angled wall's yaw
/// against the integral limit and K_ψ.
pub fn study(seed: u64, threads: usize) -> Result<Study, FidelityError> {
    let options = |realism| ScenarioOptions {
        seed,
        realism,
        ..ScenarioOptions::default()
    };
    let lab = run(tracking::NAME, TRACKING_CONTROLLER, &options(Realism::Lab))?;
    let ideal = run(
        tracking::NAME,
        TRACKING_CONTROLLER,
        &options(Realism::Ideal),
    )?;
    let thrust = thrust_sweep(seed, threads)?;
    let mut lab_runs = Vec::new();
    for sw in &LAB_SWEEPS {
        lab_runs.push(lab_sweep(sw, seed, threads)?);
    }
    let mut all: Vec<(String, Vec<&Outcome>)> = vec![(
        String::from("thrust gain spread"),
        thrust.iter().map(|p| &p.outcome).collect(),
    )];
    for (sw, runs) in LAB_SWEEPS.iter().zip(&lab_runs) {
        all.push((sw.name.to_string(), runs.iter().map(|(_, o)| o).collect()));
    }
    let deciders = core::array::from_fn(|k| decider(k, &all));
    let cited = LabParams::<f64>::cited();
    let sweeps = LAB_SWEEPS
        .iter()
        .zip(&lab_runs)
        .map(|(sweep, runs)| {
            let c = (sweep.cited)(&cited);
            SweepTable {
                sweep,
                cited: c,
                rows: runs
                    .iter()
                    .map(|(v, o)| SweepRow {
                        value: *v,
                        cited: (v - c).abs() <= 1e-9 * c.abs().max(1.0),
                        figures_m: table_i_means(o),
                        crashed: crashed_trials(o),
                    })
                    .collect(),
            }
        })
        .collect();
    let wall_models = wall_model_check(seed, threads)?
        .iter()
        .map(|m| WallModelRow {
            label: m.label,
            pull_fraction: m.params.as_ref().map(pull_at_the_wall),
            figures_m: table_i_means(&m.tracking),
            contact_held: m.contact_held,
            steady_yaw_no_integral_rad: metric(&m.angled_no_integral, "steady_yaw_rad"),
        })
        .collect();
    let yaw_lab = yaw_sweep(seed, Realism::Lab, threads)?;
    let yaw_ideal = yaw_sweep(seed, Realism::Ideal, threads)?;
    let yaw = yaw_lab
        .iter()
        .zip(&yaw_ideal)
        .map(|((l, a), (_, b))| YawRow {
            limit_radps2: *l,
            lab_yaw_rad: metric(a, "steady_yaw_rad"),
            lab_net_torque_nm: net_contact_yaw_torque_nm(a),
            ideal_yaw_rad: metric(b, "steady_yaw_rad"),
            ideal_net_torque_nm: net_contact_yaw_torque_nm(b),
        })
        .collect();
    let kpsi = kpsi_sweep(seed, threads)?
        .iter()
        .map(|(k, with, without)| KpsiRow {
            k_psi: *k,
            stiffness_nm_per_rad: yaw_stiffness_nm_per_rad(*k),
            yaw_with_integral_rad: metric(with, "steady_yaw_rad"),
            yaw_without_integral_rad: metric(without, "steady_yaw_rad"),
        })
        .collect();
    Ok(Study {
        seed,
        cited,
        lab: TableI::of(&lab),
        ideal: TableI::of(&ideal),
        deciders,
        thrust: thrust
            .iter()
            .map(|p| ThrustRow {
                spread: p.spread,
                figures_m: table_i_means(&p.outcome),
            })
            .collect(),
        sweeps,
        wall_models,
        yaw,
        kpsi,
    })
}
