//! One named scenario for one named controller, as `apm scenario` runs it
//! (and `apm.scenario` from Python): a typed [`ScenarioRequest`] in, the
//! [`Outcome`] out (its [`Outcome::to_json`] is the object `apm scenario
//! --json` prints), every refusal a typed [`ExperimentError`]. Also the
//! sections of `apm list` ([`list_sections`]).

use crate::faults::FaultName;
use crate::registry::{self, BuildError, BuildOptions, Compliance, Entry};
use crate::scenarios::{self, moves::Move, Outcome, Scenario, ScenarioError, ScenarioOptions};
use apm_core::kinematics::Preset;
use apm_plant::Realism;

/// What one `apm scenario` run asks for. [`ScenarioRequest::new`] gives
/// the command's defaults (seed 1, the lab plant, no override).
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioRequest {
    /// Scenario name (see `apm list`).
    pub scenario: String,
    /// Registered controller name (see `apm list`).
    pub controller: String,
    /// Seed of the plant's random streams.
    pub seed: u64,
    /// The plant model: the lab's imperfections or the ideal plant.
    pub realism: Realism,
    /// Base compliance, where the controller has one.
    pub base: Option<Compliance>,
    /// Arm compliance (servo torque caps).
    pub arm: Option<Compliance>,
    /// Yaw-shaping stiffness K_ψ (turns eq. 12 on), finite and > 1.
    pub k_psi: Option<f64>,
    /// One fault injected in the plant.
    pub fault: Option<FaultName>,
    /// When the fault starts, s (needs [`Self::fault`]; default: where
    /// `apm faults` puts it in its own scenario, else the scenario's
    /// loaded phase).
    pub fault_at: Option<f64>,
    /// The move of the `moves` family (only there); `None` flies all nine.
    pub motion: Option<Move>,
    /// The controller's full configuration as TOML text (as `apm config`
    /// prints it), in place of its defaults.
    pub config_toml: Option<String>,
    /// The vehicle flown, plant and controller alike (`None`: the
    /// paper's).
    pub vehicle: Option<apm_core::vehicle::VehicleDescription<f64>>,
    /// The file `config_toml` was read from, named in its errors.
    pub config_file: Option<String>,
    /// `KEY=VALUE` assignments laid over the configuration
    /// ([`BuildOptions::config_set`]).
    pub config_set: Vec<String>,
    /// The controller's configuration as a table (Python's `config=`
    /// dict), full or partial, laid over the rest with no text in between
    /// ([`BuildOptions::config_table`]).
    pub config_table: Option<toml::Table>,
}

impl ScenarioRequest {
    /// `scenario` for `controller` with every other option at its default.
    pub fn new(scenario: impl Into<String>, controller: impl Into<String>) -> Self {
        Self {
            scenario: scenario.into(),
            controller: controller.into(),
            seed: ScenarioOptions::DEFAULT_SEED,
            realism: Realism::default(),
            base: None,
            arm: None,
            k_psi: None,
            fault: None,
            fault_at: None,
            motion: None,
            config_toml: None,
            vehicle: None,
            config_file: None,
            config_set: Vec::new(),
            config_table: None,
        }
    }

    /// The scenario and the registry entry named, checked in `apm
    /// scenario`'s order: the scenario, that a move is only given to the
    /// `moves` family, the controller.
    pub fn resolve(&self) -> Result<(&'static Scenario, &'static Entry), ExperimentError> {
        let sc = scenarios::find(&self.scenario).ok_or_else(|| {
            let names: Vec<_> = scenarios::all().iter().map(|s| s.name).collect();
            ExperimentError::UnknownScenario {
                name: self.scenario.clone(),
                known: names.join(", "),
            }
        })?;
        if self.motion.is_some() && sc.name != scenarios::moves::NAME {
            return Err(ExperimentError::MoveNotForScenario { scenario: sc.name });
        }
        let entry =
            registry::find(&self.controller).ok_or_else(|| ExperimentError::UnknownController {
                name: self.controller.clone(),
                known: registry::names().join(", "),
            })?;
        Ok((sc, entry))
    }

    /// The options `apm config --controller C --config F --base B --arm A`
    /// builds the controller with: the configuration and the compliance
    /// overrides, without the scenario's own (yaw shaping).
    pub fn controller_options(&self) -> BuildOptions {
        BuildOptions {
            config_toml: self.config_toml.clone(),
            config_file: self.config_file.clone(),
            config_set: self.config_set.clone(),
            config_table: self.config_table.clone(),
            base: self.base,
            arm: self.arm,
            vehicle: self.vehicle,
            ..BuildOptions::default()
        }
    }

    /// Every check of `apm scenario` (names, then K_ψ, then the fault's
    /// start), and the scenario options that run it.
    pub fn prepare(&self) -> Result<Prepared, ExperimentError> {
        let (scenario, entry) = self.resolve()?;
        if let Some(k) = self.k_psi {
            if !(k.is_finite() && k > 1.0) {
                return Err(ExperimentError::KPsi(k));
            }
        }
        if self.fault_at.is_some() && self.fault.is_none() {
            return Err(ExperimentError::FaultAtWithoutFault);
        }
        let fault = match self.fault {
            Some(f) => {
                let start = self.fault_at.unwrap_or_else(|| match f.placement() {
                    (name, t) if name == scenario.name => t,
                    _ => scenario.fault_start_s,
                });
                if !(start.is_finite() && start >= 0.0) {
                    return Err(ExperimentError::FaultAt(start));
                }
                Some(f.fault(start))
            }
            None => None,
        };
        let options = ScenarioOptions {
            seed: self.seed,
            base: self.base,
            arm: self.arm,
            config_toml: self.config_toml.clone(),
            config_file: self.config_file.clone(),
            config_set: self.config_set.clone(),
            config_table: self.config_table.clone(),
            yaw_shaping_stiffness: self.k_psi,
            fault,
            stop_s: None,
            realism: self.realism,
            motion: self.motion,
            vehicle: self.vehicle,
            ..ScenarioOptions::default()
        };
        Ok(Prepared {
            scenario,
            entry,
            options,
        })
    }

    /// Runs it: [`Self::prepare`], then [`Prepared::run`].
    pub fn run(&self) -> Result<Outcome, ExperimentError> {
        self.prepare()?.run()
    }
}

/// A checked [`ScenarioRequest`]: the scenario, the controller's entry and
/// the options of the run.
pub struct Prepared {
    /// The scenario.
    pub scenario: &'static Scenario,
    /// The controller.
    pub entry: &'static Entry,
    /// The options of the run.
    pub options: ScenarioOptions,
}

impl Prepared {
    /// Runs the scenario (the controller may still refuse its options or
    /// configuration, the fault may not fit the scenario's plant).
    pub fn run(&self) -> Result<Outcome, ExperimentError> {
        self.scenario
            .run(self.entry, &self.options)
            .map_err(ExperimentError::Scenario)
    }
}

/// Why `apm scenario` has no outcome. The messages are `apm`'s (they name
/// its flags); [`ExperimentError::is_bad_input`] tells a refused request
/// from a failed simulation.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// No scenario has this name.
    #[error("unknown scenario '{name}' (known: {known})")]
    UnknownScenario {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// A move was given to a scenario other than `moves`.
    #[error(
        "--move applies to the {} scenario, not {scenario}",
        scenarios::moves::NAME
    )]
    MoveNotForScenario {
        /// The scenario it was given to.
        scenario: &'static str,
    },
    /// No registered controller has this name.
    #[error("unknown controller '{name}' (known: {known})")]
    UnknownController {
        /// The name asked for.
        name: String,
        /// The registered names, comma-separated.
        known: String,
    },
    /// K_ψ is not finite and > 1.
    #[error("--k-psi {0} must be finite and > 1")]
    KPsi(f64),
    /// A fault start without a fault.
    #[error("--fault-at needs --fault")]
    FaultAtWithoutFault,
    /// The fault's start is not finite and >= 0.
    #[error("--fault-at {0} must be finite and >= 0")]
    FaultAt(f64),
    /// The scenario refused the controller's options or configuration, or
    /// the fault, or its simulation failed.
    #[error("{0}")]
    Scenario(ScenarioError),
}

impl ExperimentError {
    /// Whether the request is at fault (an unknown name, a refused option
    /// or configuration, a fault that does not fit the scenario: `apm`'s
    /// exit status 2) rather than the simulation (exit status 1).
    pub fn is_bad_input(&self) -> bool {
        match self {
            ExperimentError::Scenario(ScenarioError::Build(
                BuildError::Config(_) | BuildError::Invalid(_) | BuildError::Unsupported { .. },
            ))
            | ExperimentError::Scenario(ScenarioError::Fault { .. }) => true,
            ExperimentError::Scenario(_) => false,
            _ => true,
        }
    }
}

/// `--realism`'s names: `lab` or `ideal`.
pub fn parse_realism(s: &str) -> Result<Realism, crate::names::UnknownName> {
    Realism::from_name(s)
        .ok_or_else(|| crate::names::UnknownName::new("realism", s, ["lab", "ideal"]))
}

/// One titled list of `apm list`.
#[derive(Clone, Debug, PartialEq)]
pub struct ListSection {
    /// Heading, e.g. `presets`.
    pub title: String,
    /// `(name, one-line description)` pairs.
    pub items: Vec<(String, String)>,
}

/// Every section of `apm list`, in its order: presets, scenarios,
/// controllers, faults.
pub fn list_sections() -> Vec<ListSection> {
    vec![
        preset_section(),
        scenario_section(),
        controller_section(),
        fault_section(),
    ]
}

/// The arm's geometry presets as an `apm list` section.
pub fn preset_section() -> ListSection {
    ListSection {
        title: "presets".into(),
        items: Preset::ALL
            .iter()
            .map(|p| (p.name().to_string(), p.description().to_string()))
            .collect(),
    }
}

/// The scenarios as an `apm list` section.
pub fn scenario_section() -> ListSection {
    ListSection {
        title: "scenarios".into(),
        items: scenarios::all()
            .iter()
            .map(|s| (s.name.to_string(), s.summary.to_string()))
            .collect(),
    }
}

/// The registered controllers as an `apm list` section.
pub fn controller_section() -> ListSection {
    ListSection {
        title: "controllers".into(),
        items: registry::all()
            .iter()
            .map(|e| (e.name.to_string(), e.summary.to_string()))
            .collect(),
    }
}

/// The faults as an `apm list` section.
pub fn fault_section() -> ListSection {
    ListSection {
        title: "faults".into(),
        items: FaultName::ALL
            .iter()
            .map(|f| {
                let (sc, t) = f.placement();
                (
                    f.as_str().to_string(),
                    format!("{} (apm faults: {sc} at {t} s)", f.summary()),
                )
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_come_in_apm_scenarios_order_with_its_messages() {
        let e = ScenarioRequest::new("nope", "nope").run().unwrap_err();
        assert!(
            e.to_string()
                .starts_with("unknown scenario 'nope' (known: string-pull"),
            "{e}"
        );
        let mut r = ScenarioRequest::new("wall", "nope");
        r.motion = Some(Move::Descend3);
        let e = r.run().unwrap_err();
        assert_eq!(
            e.to_string(),
            "--move applies to the moves scenario, not wall"
        );
        r.motion = None;
        let e = r.run().unwrap_err();
        assert!(
            e.to_string()
                .starts_with("unknown controller 'nope' (known: paper-stiff"),
            "{e}"
        );
        let mut r = ScenarioRequest::new("wall", "paper-compliant");
        r.k_psi = Some(0.5);
        r.fault_at = Some(3.0);
        assert_eq!(
            r.run().unwrap_err().to_string(),
            "--k-psi 0.5 must be finite and > 1"
        );
        r.k_psi = None;
        assert_eq!(r.run().unwrap_err().to_string(), "--fault-at needs --fault");
        r.fault = Some(FaultName::ServoStall);
        r.fault_at = Some(-1.0);
        assert_eq!(
            r.run().unwrap_err().to_string(),
            "--fault-at -1 must be finite and >= 0"
        );
        for e in [
            ExperimentError::KPsi(0.5),
            ExperimentError::FaultAtWithoutFault,
        ] {
            assert!(e.is_bad_input());
        }
    }

    #[test]
    fn a_fault_starts_where_apm_faults_puts_it_or_in_the_loaded_phase() {
        let mut r = ScenarioRequest::new("wall", "paper-compliant");
        r.fault = Some(FaultName::ServoStall);
        let p = r.prepare().unwrap();
        assert_eq!(p.options.fault.map(|f| f.start_s), Some(19.0));
        assert_eq!(p.options.variant_label(), "fault servo-stall at 19 s");
        r.fault = Some(FaultName::AccelSpike);
        let p = r.prepare().unwrap();
        assert_eq!(p.options.fault.map(|f| f.start_s), Some(20.0));
    }

    #[test]
    fn an_unsupported_option_is_bad_input() {
        let mut r = ScenarioRequest::new("wall", "px4-cascade");
        r.base = Some(Compliance::Compliant);
        let e = r.run().unwrap_err();
        assert!(e.is_bad_input());
        assert_eq!(
            e.to_string(),
            "controller 'px4-cascade' has no compliant-base (admittance) option"
        );
    }

    #[test]
    fn list_has_its_four_sections() {
        let titles: Vec<String> = list_sections().into_iter().map(|s| s.title).collect();
        assert_eq!(titles, ["presets", "scenarios", "controllers", "faults"]);
        assert_eq!(parse_realism("ideal"), Ok(Realism::Ideal));
        assert_eq!(
            parse_realism("real").unwrap_err().to_string(),
            "unknown realism 'real' (known: lab, ideal)"
        );
    }
}
