//! The paper's experiments (section V) as closed-loop scenarios, one file
//! each. Every scenario runs one registered controller against the plant of
//! [`apm_plant`] and returns named metrics in SI units plus the time
//! series it was computed from.
//!
//! | name | paper | what is measured |
//! | --- | --- | --- |
//! | `string-pull` | fig. 6 | force in y at the CoM while hovering |
//! | `yaw-pull` | fig. 7 | string at the tool tip, a torque about z |
//! | `yaw-shaping` | fig. 8 | ψ_r shaped by ψ under a yaw torque |
//! | `wall` | fig. 9 | vertical wall, x_d behind it, base × arm compliance |
//! | `angled-wall` | fig. 10 | the wall turned 15° about z |
//! | `tracking` | Table I | 16 approaches to a vertical target |
//! | `workspace-limits` | (stress case) | wall pushed hard, θ_e asked past π/4: limits kept or not |
//! | `moves` | (flight envelope) | large steps: descents, climb, lateral, diagonal, yaw, a stop from 5 m/s |

pub mod angled_wall;
pub mod manoeuvres;
pub mod moves;
pub mod string_pull;
pub mod tracking;
pub mod wall;
pub mod workspace_limits;
pub mod yaw_pull;
pub mod yaw_shaping;

use crate::registry::{BuildError, BuildOptions, Compliance, Entry};
use crate::run::{Run, SimError};
use apm_core::vehicle::{Vehicle, VehicleDescription};
use apm_plant::{Crash, Fault, FaultError, LabParams, Plant, PlantConfig, Realism, StepRecord};

/// Options of one scenario run (the CLI's flags).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScenarioOptions {
    /// Seed of the plant's random streams.
    pub seed: u64,
    /// Base compliance override (`wall`, `angled-wall`).
    pub base: Option<Compliance>,
    /// Arm compliance override.
    pub arm: Option<Compliance>,
    /// A TOML configuration for the controller.
    pub config_toml: Option<String>,
    /// The file `config_toml` was read from, named in its errors.
    pub config_file: Option<String>,
    /// `KEY=VALUE` assignments laid over the configuration
    /// ([`BuildOptions::config_set`]).
    pub config_set: Vec<String>,
    /// A configuration that is already a table (Python's `config=` dict)
    /// ([`BuildOptions::config_table`]).
    pub config_table: Option<toml::Table>,
    /// Yaw-shaping stiffness K_ψ override (turns shaping on).
    pub yaw_shaping_stiffness: Option<f64>,
    /// A fault armed in the plant of every run (`apm scenario --fault`).
    pub fault: Option<Fault<f64>>,
    /// End every simulation here instead of at the scenario's end, s (the
    /// fault table's runs; metrics over later windows are then NaN).
    pub stop_s: Option<f64>,
    /// The plant model (`apm scenario --realism`): the lab's imperfections
    /// (the default) or the ideal plant ([`apm_plant::realism`]).
    pub realism: Realism,
    /// Magnitudes of the lab's imperfections instead of
    /// [`LabParams::cited`] (the report's parameter sweeps; lab only).
    pub lab_params: Option<LabParams<f64>>,
    /// The inner loop's yaw-rate integral limit instead of PX4's default,
    /// rad/s² (the angled wall's sweep; both models).
    pub yaw_rate_integral_limit_radps2: Option<f64>,
    /// The move of the `moves` family to fly (`apm scenario moves --move`);
    /// `None` flies them all.
    pub motion: Option<moves::Move>,
    /// The vehicle the plant is built for ([`crate::run::vehicle_plant`]);
    /// `None`: the paper's ([`crate::run::paper_plant`]). The scenarios'
    /// hover points, walls and targets stay where they are; the controller
    /// is built as before (its options do not take a vehicle yet).
    pub vehicle: Option<VehicleDescription<f64>>,
}

impl ScenarioOptions {
    /// The default seed of every scenario.
    pub const DEFAULT_SEED: u64 = 1;

    /// The scenario's run length `full_s`, or [`Self::stop_s`] if shorter.
    pub fn duration_s(&self, full_s: f64) -> f64 {
        self.stop_s.map_or(full_s, |s| s.min(full_s))
    }

    /// The plant of a simulation with seed `seed` under these options: the
    /// scenarios' plant ([`crate::run::paper_plant`], or
    /// [`crate::run::vehicle_plant`] for [`Self::vehicle`]) with the
    /// realism, the lab magnitudes (as given, or the cited ones sized to
    /// the vehicle: [`LabParams::for_vehicle`]) and the yaw-rate integral
    /// limit asked for. Fails only on a vehicle the plant cannot take.
    pub fn plant_config(&self, seed: u64) -> Result<PlantConfig<f64>, SimError> {
        let mut c = match &self.vehicle {
            None => crate::run::paper_plant(seed),
            Some(v) => crate::run::vehicle_plant(v, seed).map_err(SimError::Vehicle)?,
        };
        if self.realism == Realism::Lab {
            let params = self
                .lab_params
                .unwrap_or_else(|| LabParams::for_vehicle(&c.vehicle));
            c = c.with_lab(params);
        }
        if let Some(l) = self.yaw_rate_integral_limit_radps2 {
            c.attitude.rate_integral_limit.z = l;
        }
        Ok(c)
    }

    /// The registry options these scenario options ask for.
    pub fn build_options(&self) -> BuildOptions {
        BuildOptions {
            config_toml: self.config_toml.clone(),
            config_file: self.config_file.clone(),
            config_set: self.config_set.clone(),
            config_table: self.config_table.clone(),
            base: self.base,
            arm: self.arm,
            yaw_shaping: self.yaw_shaping_stiffness.map(|_| true),
            yaw_shaping_stiffness: self.yaw_shaping_stiffness,
            vehicle: self.vehicle,
            ..BuildOptions::default()
        }
    }

    /// A short label of the overrides, e.g. `"base stiff, arm compliant"`
    /// (empty without overrides).
    pub fn variant_label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(b) = self.base {
            parts.push(format!("base {}", b.as_str()));
        }
        if let Some(a) = self.arm {
            parts.push(format!("arm {}", a.as_str()));
        }
        if let Some(k) = self.yaw_shaping_stiffness {
            parts.push(format!("K_psi {k}"));
        }
        if let Some(f) = &self.fault {
            parts.push(format!("fault {} at {} s", f.kind.as_str(), f.start_s));
        }
        if self.lab_params.is_some() && self.realism == Realism::Lab {
            parts.push(String::from("lab magnitudes swept"));
        }
        if let Some(l) = self.yaw_rate_integral_limit_radps2 {
            parts.push(format!("yaw I limit {l} rad/s²"));
        }
        if let Some(m) = self.motion {
            parts.push(format!("move {}", m.as_str()));
        }
        if let Some(v) = &self.vehicle {
            match Vehicle::ALL
                .into_iter()
                .find(|p| p.description::<f64>() == *v)
            {
                Some(p) => parts.push(format!("vehicle {}", p.name())),
                None => parts.push(format!("vehicle described ({} kg)", v.mass_kg)),
            }
        }
        parts.join(", ")
    }
}

/// A labelled time series (one simulation) of a scenario.
#[derive(Clone, Debug)]
pub struct Trace {
    /// Label, used in file names (`[a-z0-9-]`).
    pub label: String,
    /// The records (up to the crash, if the run crashed).
    pub records: Vec<StepRecord<f64>>,
    /// The crash that ended this simulation early.
    pub crash: Option<Crash<f64>>,
    /// Outer steps at which the controller refused its input.
    pub rejected_steps: u64,
    /// Outer steps at which it returned a non-finite command.
    pub nonfinite_commands: u64,
}

/// The first crash among an outcome's simulations.
#[derive(Clone, Debug, PartialEq)]
pub struct CrashReport {
    /// The crash.
    pub crash: Crash<f64>,
    /// Label of the simulation that crashed.
    pub trace: String,
}

/// What one scenario run produced.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Scenario name.
    pub scenario: &'static str,
    /// Controller name.
    pub controller: &'static str,
    /// Overrides applied (see [`ScenarioOptions::variant_label`]).
    pub variant: String,
    /// Seed.
    pub seed: u64,
    /// Named metrics, SI units, in a stable order.
    pub metrics: Vec<(&'static str, f64)>,
    /// The simulations behind the metrics.
    pub traces: Vec<Trace>,
    /// Simulated seconds, all simulations together.
    pub sim_s: f64,
    /// Wall-clock seconds spent simulating.
    pub wall_s: f64,
    /// CPU seconds of the simulating thread (wall time where unknown).
    pub cpu_s: f64,
    /// The first crash among the simulations: when set, every metric of
    /// this outcome comes from a run that ended early and is marked so.
    pub crash: Option<CrashReport>,
    /// Outer steps, all simulations together, at which the controller
    /// refused its input (the previous command was held).
    pub rejected_steps: u64,
    /// Outer steps at which it returned a non-finite command (not sent).
    pub nonfinite_commands: u64,
}

impl Outcome {
    /// The metric called `name`.
    pub fn metric(&self, name: &str) -> Option<f64> {
        self.metrics
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
    }

    /// Whether any of the simulations crashed.
    pub fn crashed(&self) -> bool {
        self.crash.is_some()
    }

    /// The `--json` object: scenario, controller, seed, variant, `crashed`
    /// with `crash_cause` and `crash_time_s` (null without a crash),
    /// `rejected_steps`, `nonfinite_commands`, metrics (a flat map of
    /// numbers; non-finite values become null).
    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        for (k, v) in &self.metrics {
            m.insert(
                (*k).to_string(),
                serde_json::Number::from_f64(*v).map_or(serde_json::Value::Null, Into::into),
            );
        }
        let crash = self.crash.as_ref().map(|c| c.crash);
        serde_json::json!({
            "scenario": self.scenario,
            "controller": self.controller,
            "seed": self.seed,
            "variant": self.variant,
            "crashed": crash.is_some(),
            "crash_cause": crash.map(|c| c.cause.as_str()),
            "crash_time_s": crash.map(|c| c.time_s),
            "rejected_steps": self.rejected_steps,
            "nonfinite_commands": self.nonfinite_commands,
            "metrics": m,
        })
    }
}

/// Why a scenario did not produce metrics.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The controller refused the options (or its configuration).
    #[error("{0}")]
    Build(#[from] BuildError),
    /// The simulation failed.
    #[error("{0}")]
    Sim(#[from] SimError),
    /// The fault does not fit the scenario's plant (e.g. contact loss with
    /// no plane).
    #[error("{scenario}: {error}")]
    Fault {
        /// The scenario.
        scenario: &'static str,
        /// Why.
        error: FaultError<f64>,
    },
}

impl ScenarioError {
    /// Whether the controller simply lacks the mode asked for (skipped, not
    /// a failure, in `apm reproduce`).
    pub fn is_unsupported(&self) -> bool {
        matches!(self, ScenarioError::Build(BuildError::Unsupported { .. }))
    }
}

/// One scenario of the list.
pub struct Scenario {
    /// Name on the command line.
    pub name: &'static str,
    /// One line for `apm list` and the report.
    pub summary: &'static str,
    /// The paper's figure or table.
    pub figure: &'static str,
    /// The paper's own figures for our metrics, where it gives one.
    pub paper_values: &'static [(&'static str, &'static str)],
    /// The metric columns the report shows, in order.
    pub report_metrics: &'static [&'static str],
    /// The option sets `apm reproduce` runs for a controller (the seed is
    /// set by the caller).
    pub reproduce_variants: fn(&'static Entry) -> Vec<ScenarioOptions>,
    /// When `apm scenario --fault` injects a fault by default, s: in the
    /// scenario's most loaded phase (under the pull, in contact).
    pub fault_start_s: f64,
    run: fn(&'static Entry, &ScenarioOptions) -> Result<Outcome, ScenarioError>,
}

impl Scenario {
    /// Runs the scenario for `entry`.
    pub fn run(
        &self,
        entry: &'static Entry,
        options: &ScenarioOptions,
    ) -> Result<Outcome, ScenarioError> {
        (self.run)(entry, options)
    }
}

fn defaults_only(_: &'static Entry) -> Vec<ScenarioOptions> {
    vec![ScenarioOptions::default()]
}

/// Every scenario, in report order.
pub static SCENARIOS: &[Scenario] = &[
    Scenario {
        name: string_pull::NAME,
        summary: string_pull::SUMMARY,
        figure: "fig. 6",
        paper_values: string_pull::PAPER,
        report_metrics: string_pull::REPORT,
        reproduce_variants: defaults_only,
        fault_start_s: 12.0,
        run: string_pull::run,
    },
    Scenario {
        name: yaw_pull::NAME,
        summary: yaw_pull::SUMMARY,
        figure: "fig. 7",
        paper_values: yaw_pull::PAPER,
        report_metrics: yaw_pull::REPORT,
        reproduce_variants: defaults_only,
        fault_start_s: 12.0,
        run: yaw_pull::run,
    },
    Scenario {
        name: yaw_shaping::NAME,
        summary: yaw_shaping::SUMMARY,
        figure: "fig. 8",
        paper_values: yaw_shaping::PAPER,
        report_metrics: yaw_shaping::REPORT,
        reproduce_variants: defaults_only,
        fault_start_s: 12.0,
        run: yaw_shaping::run,
    },
    Scenario {
        name: wall::NAME,
        summary: wall::SUMMARY,
        figure: "fig. 9",
        paper_values: wall::PAPER,
        report_metrics: wall::REPORT,
        reproduce_variants: wall::variants,
        fault_start_s: 20.0,
        run: wall::run,
    },
    Scenario {
        name: angled_wall::NAME,
        summary: angled_wall::SUMMARY,
        figure: "fig. 10",
        paper_values: angled_wall::PAPER,
        report_metrics: angled_wall::REPORT,
        reproduce_variants: angled_wall::variants,
        fault_start_s: 20.0,
        run: angled_wall::run,
    },
    Scenario {
        name: tracking::NAME,
        summary: tracking::SUMMARY,
        figure: "Table I",
        paper_values: tracking::PAPER,
        report_metrics: tracking::REPORT,
        reproduce_variants: defaults_only,
        fault_start_s: 6.0,
        run: tracking::run,
    },
    Scenario {
        name: workspace_limits::NAME,
        summary: workspace_limits::SUMMARY,
        figure: "stress case",
        paper_values: workspace_limits::PAPER,
        report_metrics: workspace_limits::REPORT,
        reproduce_variants: defaults_only,
        fault_start_s: 20.0,
        run: workspace_limits::run,
    },
    Scenario {
        name: moves::NAME,
        summary: moves::SUMMARY,
        figure: "flight envelope",
        paper_values: moves::PAPER,
        report_metrics: moves::REPORT,
        reproduce_variants: moves::variants,
        fault_start_s: 1.0,
        run: moves::run,
    },
    Scenario {
        name: manoeuvres::NAME,
        summary: manoeuvres::SUMMARY,
        figure: "free flight on any vehicle",
        paper_values: &[],
        report_metrics: manoeuvres::REPORT,
        reproduce_variants: not_in_the_report,
        fault_start_s: 3.0,
        run: manoeuvres::run,
    },
];

/// No variant: `apm reproduce` leaves the scenario out of its report.
fn not_in_the_report(_: &'static Entry) -> Vec<ScenarioOptions> {
    Vec::new()
}

/// Every scenario.
pub fn all() -> &'static [Scenario] {
    SCENARIOS
}

/// The scenario called `name`.
pub fn find(name: &str) -> Option<&'static Scenario> {
    SCENARIOS.iter().find(|s| s.name == name)
}

/// The plant with `options.fault` armed, if any.
pub(crate) fn armed(
    scenario: &'static str,
    mut plant: Plant<f64>,
    options: &ScenarioOptions,
) -> Result<Plant<f64>, ScenarioError> {
    if options.fault.is_some() {
        plant
            .set_fault(options.fault)
            .map_err(|error| ScenarioError::Fault { scenario, error })?;
    }
    Ok(plant)
}

/// Builds `entry` with `options`.
pub(crate) fn build(
    entry: &'static Entry,
    options: &ScenarioOptions,
) -> Result<crate::registry::BoxedController, ScenarioError> {
    Ok(entry.build(&options.build_options())?.controller)
}

/// An [`Outcome`] from the runs and metrics.
pub(crate) fn outcome(
    scenario: &'static str,
    entry: &'static Entry,
    options: &ScenarioOptions,
    metrics: Vec<(&'static str, f64)>,
    runs: Vec<(String, Run)>,
) -> Outcome {
    let sim_s = runs.iter().map(|(_, r)| r.sim_s).sum();
    let wall_s = runs.iter().map(|(_, r)| r.wall_s).sum();
    let cpu_s = runs.iter().map(|(_, r)| r.cpu_s).sum();
    let crash = runs.iter().find_map(|(label, r)| {
        r.crash.map(|crash| CrashReport {
            crash,
            trace: label.clone(),
        })
    });
    let rejected_steps = runs.iter().map(|(_, r)| r.rejected_steps).sum();
    let nonfinite_commands = runs.iter().map(|(_, r)| r.nonfinite_commands).sum();
    Outcome {
        scenario,
        controller: entry.name,
        variant: options.variant_label(),
        seed: options.seed,
        metrics,
        traces: runs
            .into_iter()
            .map(|(label, r)| Trace {
                label,
                records: r.records,
                crash: r.crash,
                rejected_steps: r.rejected_steps,
                nonfinite_commands: r.nonfinite_commands,
            })
            .collect(),
        sim_s,
        wall_s,
        cpu_s,
        crash,
        rejected_steps,
        nonfinite_commands,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apm_plant::PlantVehicleError;

    fn with_vehicle(v: Option<Vehicle>, realism: Realism) -> ScenarioOptions {
        ScenarioOptions {
            vehicle: v.map(|v| v.description()),
            realism,
            ..ScenarioOptions::default()
        }
    }

    #[test]
    fn no_vehicle_and_the_papers_give_todays_plant() {
        for realism in Realism::ALL {
            let none = with_vehicle(None, realism);
            let paper = with_vehicle(Some(Vehicle::Paper), realism);
            for seed in [1, 9] {
                let a = none.plant_config(seed).unwrap();
                let b = paper.plant_config(seed).unwrap();
                assert_eq!(a, b);
                assert_eq!(format!("{a:?}"), format!("{b:?}"));
                let mut today = crate::run::paper_plant(seed);
                if realism == Realism::Lab {
                    today = today.with_lab(LabParams::cited());
                }
                assert_eq!(a, today);
            }
        }
        assert_eq!(with_vehicle(None, Realism::Lab).variant_label(), "");
        assert_eq!(
            with_vehicle(Some(Vehicle::Px4Sih), Realism::Lab).variant_label(),
            "vehicle px4-sih"
        );
    }

    #[test]
    fn a_vehicle_gets_its_own_plant_in_the_arena() {
        let o = with_vehicle(Some(Vehicle::Crazyflie), Realism::Lab);
        let c = o.plant_config(1).unwrap();
        let d = Vehicle::Crazyflie.description::<f64>();
        assert_eq!(c.vehicle, d);
        assert_eq!(c.inner_rate_hz, 500.0);
        assert_eq!(c.crash.rotor_disc_radius_m, d.rotor_radius_m);
        assert!(c.crash.hull_radius_m < 0.03);
        assert_eq!(c.crash.ground_z_m, Some(0.0));
        let lab = c.lab.unwrap();
        assert_eq!(lab.params, LabParams::for_vehicle(&d));
        // The true mass is off by hundredths of a gram, not the paper's
        // grams (σ = 2.9 g × 0.03 / 3.53 = 0.025 g).
        let off = (c.body.mass() - d.mass_kg).abs();
        assert!(off > 0.0 && off < 1e-4, "{off}");
        assert!(Plant::new(c).is_ok());
        // Swept magnitudes are taken as given.
        let swept = ScenarioOptions {
            lab_params: Some(LabParams::cited()),
            ..o.clone()
        };
        assert_eq!(
            swept.plant_config(1).unwrap().lab.unwrap().params,
            LabParams::cited()
        );
        let mut hexa = d;
        hexa.rotor_count = 6;
        let e = ScenarioOptions {
            vehicle: Some(hexa),
            ..o
        }
        .plant_config(1)
        .unwrap_err();
        assert!(matches!(
            e,
            SimError::Vehicle(PlantVehicleError::RotorCount { count: 6 })
        ));
        assert!(e.to_string().starts_with("vehicle: rotor_count = 6"));
    }
}
