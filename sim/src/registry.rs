//! Every controller `apm` and the benches know, in one list.
//!
//! Adding a controller is one constructor function and one [`Entry`] in
//! [`ENTRIES`]; the CLI (`apm list`, `config`, `step`, `scenario`,
//! `reproduce`, `bench-step`) and the tests that iterate over the registry
//! pick it up from there.

use apm_baselines::{ForcePi, ForcePiConfig, LeeSe3, LeeSe3Config, Px4Cascade, Px4CascadeConfig};
use apm_core::design::{LateralLoop, PaperDesign};
use apm_core::laws::position_pd::PositionPdConfig;
use apm_core::paper::{PaperConfig, PaperController};
use apm_core::vehicle::{Vehicle, VehicleDescription};
use apm_core::Controller;

/// A boxed controller as the CLI and the simulator drive it.
pub type BoxedController = Box<dyn Controller<f64> + Send>;

/// Stiff or compliant, for the base (admittance off/on) or the arm (torque
/// caps 0.28 / 0.06 N·m), as in the paper's fig. 9.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Compliance {
    /// Base: admittance off. Arm: 0.28 N·m caps.
    Stiff,
    /// Base: translational admittance on. Arm: 0.06 N·m caps.
    Compliant,
}

impl Compliance {
    /// `"stiff"` or `"compliant"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Compliance::Stiff => "stiff",
            Compliance::Compliant => "compliant",
        }
    }

    /// Parses `"stiff"` / `"compliant"`.
    pub fn parse(s: &str) -> Result<Self, crate::names::UnknownName> {
        match s {
            "stiff" => Ok(Compliance::Stiff),
            "compliant" => Ok(Compliance::Compliant),
            other => Err(crate::names::UnknownName::new(
                "compliance",
                other,
                ["stiff", "compliant"],
            )),
        }
    }
}

/// Overrides a scenario or the CLI applies on top of an entry's defaults.
/// A controller that has no such mode refuses it with
/// [`BuildError::Unsupported`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BuildOptions {
    /// A TOML configuration: full, as `apm config` prints it, or partial,
    /// setting some keys over the derived default ([`parse_config`]).
    pub config_toml: Option<String>,
    /// The file `config_toml` was read from, named in its errors.
    pub config_file: Option<String>,
    /// `KEY=VALUE` assignments laid over the default and `config_toml`
    /// in order (`apm --set position_pd.kp=[30,30,40]`;
    /// [`crate::config_text::set_text`]).
    pub config_set: Vec<String>,
    /// A configuration that is already a table (Python's `config=` dict),
    /// full or partial, laid over the default (and `config_toml`,
    /// `config_set`) last, with no text in between
    /// ([`crate::config_text::table_over`]).
    pub config_table: Option<toml::Table>,
    /// Base compliance (paper controllers: admittance off/on).
    pub base: Option<Compliance>,
    /// Arm compliance (torque caps).
    pub arm: Option<Compliance>,
    /// Yaw attitude admittance on, with this stiffness.
    pub yaw_stiffness: Option<f64>,
    /// Yaw state shaping on (`Some(true)`) with this entry's stiffness, or off.
    pub yaw_shaping: Option<bool>,
    /// Yaw state shaping stiffness `K_ψ`, when shaping is on.
    pub yaw_shaping_stiffness: Option<f64>,
    /// Translational admittance stiffness `K_v` (turns it on).
    pub translational_stiffness: Option<f64>,
    /// The vehicle the default configuration is derived for
    /// ([`apm_core::design`]); `None`: the paper's ([`Vehicle::Paper`]),
    /// whose derived configs are the presets bit for bit. A full
    /// `config_toml` replaces the derived config, a partial one (and
    /// `config_set`) is laid over it; either way the thrust range is
    /// checked against the vehicle.
    pub vehicle: Option<VehicleDescription<f64>>,
}

impl BuildOptions {
    /// The vehicle these options fly ([`BuildOptions::vehicle`]).
    pub fn vehicle(&self) -> VehicleDescription<f64> {
        self.vehicle.unwrap_or_else(|| Vehicle::Paper.description())
    }

    /// The paper config `design` gives on [`BuildOptions::vehicle`].
    pub fn paper_config(&self, design: &PaperDesign<f64>) -> PaperConfig<f64> {
        PaperConfig::for_vehicle(&self.vehicle(), design)
    }
}

/// The start check every controller's thrust range gets against the
/// vehicle: a minimum thrust at or above what the rotors can give cannot
/// be flown.
pub fn check_thrust_range(
    min_thrust_n: f64,
    vehicle: &VehicleDescription<f64>,
) -> Result<(), BuildError> {
    let t_max = vehicle.max_total_thrust_n();
    if min_thrust_n >= t_max {
        return Err(BuildError::Invalid(format!(
            "thrust.min_thrust_n = {min_thrust_n} N is not below the vehicle's maximum {t_max} N \
             ({} rotors × {} N)",
            vehicle.rotor_count, vehicle.max_thrust_per_rotor_n
        )));
    }
    Ok(())
}

/// Why a controller could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BuildError {
    /// The TOML does not parse or does not fit the controller's config
    /// (the key, its table and the file; the nearest known key for an
    /// unknown one).
    #[error("{0}")]
    Config(Box<crate::config_text::ConfigError>),
    /// The configuration parses but is invalid.
    #[error("invalid configuration: {0}")]
    Invalid(String),
    /// The controller has no such mode.
    #[error("controller '{controller}' has no {option} option")]
    Unsupported {
        /// The entry's name.
        controller: &'static str,
        /// The option it lacks.
        option: &'static str,
    },
}

/// A built controller and the full effective configuration it runs.
pub struct Built {
    /// The controller.
    pub controller: BoxedController,
    /// Its configuration as TOML (`--config` accepts it back unchanged).
    pub config_toml: String,
    /// The same configuration as a table, serialised with no text in
    /// between ([`to_table`]): `config_toml` is its text, and parsing that
    /// text gives this table back (Python's `Controller.config()`).
    pub config: toml::Table,
    /// What the start checks found worth saying that does not stop it,
    /// one line each (a position loop faster than the vehicle's attitude
    /// loop can follow: [`lateral_warnings`]). The CLI prints them on
    /// stderr (`apm: warning: ...`), Python as `UserWarning`s.
    pub warnings: Vec<String>,
}

/// The warnings of a position loop whose horizontal axes are `lateral`
/// (x, y) on `vehicle`: one per axis the attitude loop cannot follow
/// ([`LateralLoop::check`]).
pub fn lateral_warnings(
    lateral: [LateralLoop<f64>; 2],
    vehicle: &VehicleDescription<f64>,
) -> Vec<String> {
    lateral
        .iter()
        .zip(['x', 'y'])
        .filter_map(|(l, axis)| l.check(axis, vehicle).err())
        .map(|w| w.to_string())
        .collect()
}

/// eq. 9's PD on x and y (the diagonal of `K_p`, `K_d`) as
/// [`LateralLoop`]s on `mass_kg`.
pub fn pd_lateral(pd: &PositionPdConfig<f64>, mass_kg: f64) -> [LateralLoop<f64>; 2] {
    [0, 1].map(|i| LateralLoop::of_pd(pd.kp[i][i], pd.kd[i][i], mass_kg))
}

/// One registered controller.
pub struct Entry {
    /// The name used on the command line.
    pub name: &'static str,
    /// One line for `apm list`.
    pub summary: &'static str,
    /// `"paper"`, `"qp"` or `"baseline"`.
    pub family: &'static str,
    build: fn(&'static str, &BuildOptions) -> Result<Built, BuildError>,
}

impl Entry {
    /// An entry outside the registry (tests wrap registered controllers,
    /// e.g. two QP back ends in lockstep, and run them through the
    /// scenarios, which take an entry).
    pub const fn new(
        name: &'static str,
        summary: &'static str,
        family: &'static str,
        build: fn(&'static str, &BuildOptions) -> Result<Built, BuildError>,
    ) -> Self {
        Self {
            name,
            summary,
            family,
            build,
        }
    }

    /// Builds the controller with `options` applied.
    pub fn build(&self, options: &BuildOptions) -> Result<Built, BuildError> {
        (self.build)(self.name, options)
    }

    /// The default configuration as TOML.
    pub fn default_config_toml(&self) -> Result<String, BuildError> {
        Ok(self.build(&BuildOptions::default())?.config_toml)
    }
}

/// `default` with `options.config_toml` (errors naming
/// `options.config_file`) and then each of `options.config_set` laid over
/// it ([`crate::config_text::parse_over`]), then `options.config_table`
/// ([`crate::config_text::table_over`]): a full configuration replaces
/// what it is laid over, a partial one sets its keys over it, and the
/// result is read as a whole.
pub fn parse_config<C: serde::de::DeserializeOwned + serde::Serialize>(
    options: &BuildOptions,
    default: C,
) -> Result<C, BuildError> {
    let layered = parse_text_layers(options, default)?;
    match &options.config_table {
        Some(table) => crate::config_text::table_over(&layered, table).map_err(BuildError::Config),
        None => Ok(layered),
    }
}

/// `default` with the text layers of `options` (`config_toml`, then each
/// `config_set`) laid over it.
fn parse_text_layers<C: serde::de::DeserializeOwned + serde::Serialize>(
    options: &BuildOptions,
    default: C,
) -> Result<C, BuildError> {
    use crate::config_text::{parse_over, set_text, Layer};
    if options.config_toml.is_none() && options.config_set.is_empty() {
        return Ok(default);
    }
    let sets = options
        .config_set
        .iter()
        .map(|a| Ok((format!("--set {a}"), set_text(a)?)))
        .collect::<Result<Vec<_>, Box<_>>>()
        .map_err(BuildError::Config)?;
    let mut layers = Vec::with_capacity(1 + sets.len());
    if let Some(text) = &options.config_toml {
        layers.push(Layer {
            text,
            source: options.config_file.as_deref(),
        });
    }
    layers.extend(sets.iter().map(|(source, text)| Layer {
        text,
        source: Some(source),
    }));
    parse_over(&default, &layers).map_err(BuildError::Config)
}

/// Serialises a config to TOML.
pub fn to_toml<C: serde::Serialize>(config: &C) -> Result<String, BuildError> {
    toml::to_string(config).map_err(|e| {
        BuildError::Config(Box::new(crate::config_text::ConfigError::other(
            e.to_string(),
        )))
    })
}

/// `config` serialised to the table `apm config` prints, with no text in
/// between (the table [`to_toml`]'s text parses back to).
pub fn to_table<C: serde::Serialize>(config: &C) -> Result<toml::Table, BuildError> {
    match toml::Value::try_from(config) {
        Ok(toml::Value::Table(t)) => Ok(t),
        Ok(_) => Err(BuildError::Config(Box::new(
            crate::config_text::ConfigError::other("the configuration is not a TOML table"),
        ))),
        Err(e) => Err(BuildError::Config(Box::new(
            crate::config_text::ConfigError::other(e.to_string()),
        ))),
    }
}

/// Applies the paper-level options (base, arm, yaw) to a paper config. Used
/// by every controller whose configuration embeds a [`PaperConfig`].
pub fn apply_paper_options(mut c: PaperConfig<f64>, o: &BuildOptions) -> PaperConfig<f64> {
    match o.base {
        Some(Compliance::Stiff) => c.translational_admittance.enabled = false,
        Some(Compliance::Compliant) => c.translational_admittance.enabled = true,
        None => {}
    }
    if let Some(k) = o.translational_stiffness {
        c.translational_admittance.enabled = true;
        c.translational_admittance.params.stiffness = [k; 3];
    }
    if let Some(arm) = o.arm {
        c = c.with_stiff_arm(arm == Compliance::Stiff);
    }
    if let Some(k) = o.yaw_stiffness {
        c = c.with_yaw_admittance(k);
    }
    match o.yaw_shaping {
        Some(true) => {
            let k = o
                .yaw_shaping_stiffness
                .unwrap_or(c.yaw_shaping.params.stiffness);
            c = c.with_yaw_shaping(k);
        }
        Some(false) => c.yaw_shaping.enabled = false,
        None => {
            if let Some(k) = o.yaw_shaping_stiffness {
                c = c.with_yaw_shaping(k);
            }
        }
    }
    c
}

fn paper_with(
    _name: &'static str,
    o: &BuildOptions,
    default: PaperConfig<f64>,
) -> Result<Built, BuildError> {
    let config = apply_paper_options(parse_config(o, default)?, o);
    check_thrust_range(config.thrust.min_thrust_n, &o.vehicle())?;
    let controller =
        PaperController::new(config).map_err(|e| BuildError::Invalid(e.to_string()))?;
    Ok(Built {
        controller: Box::new(controller),
        config_toml: to_toml(&config)?,
        config: to_table(&config)?,
        warnings: lateral_warnings(
            pd_lateral(&config.position_pd, config.mass_kg),
            &o.vehicle(),
        ),
    })
}

fn paper_stiff(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    paper_with(n, o, o.paper_config(&PaperDesign::stiff()))
}
fn paper_compliant(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    paper_with(n, o, o.paper_config(&PaperDesign::compliant()))
}
/// Fig. 6's soft base: the compliant one with `K_v = 5` N/m (the damping
/// kept, as [`PaperConfig::soft`]).
fn paper_soft(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    let mut c = o.paper_config(&PaperDesign::compliant());
    c.translational_admittance.params.stiffness = [5.0; 3];
    paper_with(n, o, c)
}
fn paper_yaw_k50(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    paper_with(
        n,
        o,
        o.paper_config(&PaperDesign::stiff())
            .with_yaw_admittance(50.0),
    )
}
fn paper_yaw_k25(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    paper_with(
        n,
        o,
        o.paper_config(&PaperDesign::stiff())
            .with_yaw_admittance(25.0),
    )
}
fn paper_compliant_yaw(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    paper_with(
        n,
        o,
        o.paper_config(&PaperDesign::compliant())
            .with_yaw_admittance(50.0),
    )
}
fn paper_yaw_shaping(n: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    paper_with(
        n,
        o,
        o.paper_config(&PaperDesign::stiff()).with_yaw_shaping(1.5),
    )
}

/// Refuses the paper-only options a baseline lacks (it has no admittance
/// or yaw law); returns the arm option (`Some(true)`: stiff caps).
fn baseline_options(name: &'static str, o: &BuildOptions) -> Result<Option<bool>, BuildError> {
    let refuse = |option| {
        Err(BuildError::Unsupported {
            controller: name,
            option,
        })
    };
    if o.base == Some(Compliance::Compliant) {
        return refuse("compliant-base (admittance)");
    }
    if o.translational_stiffness.is_some() {
        return refuse("translational admittance");
    }
    if o.yaw_stiffness.is_some() {
        return refuse("yaw admittance");
    }
    if o.yaw_shaping == Some(true) || o.yaw_shaping_stiffness.is_some() {
        return refuse("yaw shaping");
    }
    Ok(o.arm.map(|a| a == Compliance::Stiff))
}

fn px4_cascade(name: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    let stiff_arm = baseline_options(name, o)?;
    let mut config = parse_config(
        o,
        Px4CascadeConfig::for_vehicle(
            &o.vehicle(),
            &apm_baselines::design::Px4CascadeDesign::paper(),
        ),
    )?;
    if let Some(stiff) = stiff_arm {
        config = config.with_stiff_arm(stiff);
    }
    check_thrust_range(config.thrust.min_thrust_n, &o.vehicle())?;
    let controller = Px4Cascade::new(config).map_err(|e| BuildError::Invalid(e.to_string()))?;
    let lateral =
        [0, 1].map(|i| LateralLoop::of_cascade(config.position_p[i], config.velocity_p[i]));
    Ok(Built {
        controller: Box::new(controller),
        config_toml: to_toml(&config)?,
        config: to_table(&config)?,
        warnings: lateral_warnings(lateral, &o.vehicle()),
    })
}
fn lee_se3(name: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    let stiff_arm = baseline_options(name, o)?;
    let mut config = parse_config(
        o,
        LeeSe3Config::for_vehicle(&o.vehicle(), &apm_baselines::design::LeeSe3Design::paper()),
    )?;
    if let Some(stiff) = stiff_arm {
        config = config.with_stiff_arm(stiff);
    }
    check_thrust_range(config.thrust.min_thrust_n, &o.vehicle())?;
    let controller = LeeSe3::new(config).map_err(|e| BuildError::Invalid(e.to_string()))?;
    Ok(Built {
        controller: Box::new(controller),
        config_toml: to_toml(&config)?,
        config: to_table(&config)?,
        warnings: lateral_warnings(
            pd_lateral(&config.position_pd, config.mass_kg),
            &o.vehicle(),
        ),
    })
}
fn force_pi(name: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    let stiff_arm = baseline_options(name, o)?;
    let mut config = parse_config(
        o,
        ForcePiConfig::for_vehicle(&o.vehicle(), &apm_baselines::design::ForcePiDesign::paper()),
    )?;
    if let Some(stiff) = stiff_arm {
        config = config.with_stiff_arm(stiff);
    }
    check_thrust_range(config.thrust.min_thrust_n, &o.vehicle())?;
    let controller = ForcePi::new(config).map_err(|e| BuildError::Invalid(e.to_string()))?;
    Ok(Built {
        controller: Box::new(controller),
        config_toml: to_toml(&config)?,
        config: to_table(&config)?,
        warnings: lateral_warnings(
            pd_lateral(&config.position_pd, config.mass_kg),
            &o.vehicle(),
        ),
    })
}

/// `default` with `o` applied as the QP entry `name` applies it (the TOML,
/// then the paper-level options); refuses a TOML naming another solver.
pub fn qp_config_applied(
    name: &str,
    o: &BuildOptions,
    default: apm_qp_admittance::QpConfig,
) -> Result<apm_qp_admittance::QpConfig, BuildError> {
    let mut config = parse_config(o, default)?;
    config.paper = apply_paper_options(config.paper, o);
    if config.solver.name() != default.solver.name() {
        return Err(BuildError::Invalid(format!(
            "controller '{name}' runs {}, but the configuration names solver '{}'",
            default.solver.name(),
            config.solver.name()
        )));
    }
    Ok(config)
}

/// The QP controllers: the config embeds a [`PaperConfig`] (the paper-level
/// options apply to it) and names its solver, which must be the entry's.
fn qp_with(
    name: &'static str,
    o: &BuildOptions,
    default: apm_qp_admittance::QpConfig,
) -> Result<Built, BuildError> {
    let config = qp_config_applied(name, o, default)?;
    check_thrust_range(config.paper.thrust.min_thrust_n, &o.vehicle())?;
    let controller = apm_qp_admittance::QpController::new(config)
        .map_err(|e| BuildError::Invalid(e.to_string()))?;
    let paper = &config.paper;
    Ok(Built {
        controller: Box::new(controller),
        config_toml: to_toml(&config)?,
        config: to_table(&config)?,
        warnings: lateral_warnings(pd_lateral(&paper.position_pd, paper.mass_kg), &o.vehicle()),
    })
}
/// The default configuration of the QP controller registered as `name`
/// (`qp-clarabel`, `qp-osqp`, `qp-dense`), or `None` for the others
/// (`apm bench-step` builds these concretely to read their iterations).
pub fn qp_config(name: &str) -> Option<apm_qp_admittance::QpConfig> {
    let paper = PaperConfig::compliant();
    match name {
        "qp-clarabel" => Some(apm_qp_admittance::QpConfig::clarabel(paper)),
        "qp-osqp" => Some(apm_qp_admittance::QpConfig::osqp(paper)),
        "qp-dense" => Some(apm_qp_admittance::QpConfig::dense(paper)),
        _ => None,
    }
}

fn qp_clarabel(name: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    qp_with(
        name,
        o,
        apm_qp_admittance::QpConfig::clarabel(o.paper_config(&PaperDesign::compliant())),
    )
}
/// `qp-dense` runs the firmware's step, [`apm_qp_admittance::embedded::EmbeddedQp`]
/// in `f64`: the program of [`apm_qp_admittance::QpController`] with the
/// dense back end, written on fixed arrays (its commands agree to 1e-9,
/// `tests/tests/qp_embedded.rs`), in two thirds of the instructions. The
/// configuration is the same `QpConfig`, validated whole first (the
/// workspace sweeps the embedded step leaves to the host).
fn qp_dense(name: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    let default = apm_qp_admittance::QpConfig::dense(o.paper_config(&PaperDesign::compliant()));
    let config = qp_config_applied(name, o, default)?;
    check_thrust_range(config.paper.thrust.min_thrust_n, &o.vehicle())?;
    let controller = qp_dense_controller(&config)?;
    let paper = &config.paper;
    Ok(Built {
        controller: Box::new(controller),
        config_toml: to_toml(&config)?,
        config: to_table(&config)?,
        warnings: lateral_warnings(pd_lateral(&paper.position_pd, paper.mass_kg), &o.vehicle()),
    })
}

/// The `qp-dense` controller of a dense `config`: set up as
/// [`apm_qp_admittance::QpController`] first (its validation and the dense
/// back end's checks, with their errors), then converted for
/// [`apm_qp_admittance::embedded::EmbeddedQp`].
pub fn qp_dense_controller(
    config: &apm_qp_admittance::QpConfig,
) -> Result<apm_qp_admittance::embedded::EmbeddedQp<f64>, BuildError> {
    use apm_qp_admittance::embedded::{EmbeddedConfig, EmbeddedQp};
    apm_qp_admittance::QpController::new(*config)
        .map_err(|e| BuildError::Invalid(e.to_string()))?;
    let embedded =
        EmbeddedConfig::from_program(config).map_err(|e| BuildError::Invalid(e.to_string()))?;
    EmbeddedQp::new(embedded).map_err(|e| BuildError::Invalid(e.to_string()))
}
fn qp_osqp(name: &'static str, o: &BuildOptions) -> Result<Built, BuildError> {
    qp_with(
        name,
        o,
        apm_qp_admittance::QpConfig::osqp(o.paper_config(&PaperDesign::compliant())),
    )
}

/// The registry. Order is the order of `apm list` and of the report's rows.
pub static ENTRIES: &[Entry] = &[
    Entry {
        name: "paper-stiff",
        summary: "paper's cascaded PD, admittance off (the paper's own baseline, b_s in fig. 9)",
        family: "paper",
        build: paper_stiff,
    },
    Entry {
        name: "paper-compliant",
        summary: "paper's translational admittance M_v=I, B_v=10I, K_v=25I (fig. 6 'stiff', b_c in fig. 9)",
        family: "paper",
        build: paper_compliant,
    },
    Entry {
        name: "paper-soft",
        summary: "paper's translational admittance with K_v=5I (fig. 6 'soft')",
        family: "paper",
        build: paper_soft,
    },
    Entry {
        name: "paper-yaw-k50",
        summary: "paper's yaw attitude admittance, K=50 (fig. 7)",
        family: "paper",
        build: paper_yaw_k50,
    },
    Entry {
        name: "paper-yaw-k25",
        summary: "paper's yaw attitude admittance, K=25 (fig. 7)",
        family: "paper",
        build: paper_yaw_k25,
    },
    Entry {
        name: "paper-compliant-yaw",
        summary: "translational admittance K_v=25I and yaw attitude admittance K=50 together (the paper's future work)",
        family: "paper",
        build: paper_compliant_yaw,
    },
    Entry {
        name: "paper-yaw-shaping",
        summary: "paper's yaw state shaping, eq. 12, K_psi=1.5 (figs. 8, 10)",
        family: "paper",
        build: paper_yaw_shaping,
    },
    Entry {
        name: "qp-clarabel",
        summary: "paper-compliant plus a convex program per step (Clarabel, exact cones): arm box, rate, servo range and torque caps, thrust limits",
        family: "qp",
        build: qp_clarabel,
    },
    Entry {
        name: "qp-osqp",
        summary: "paper-compliant plus the same program with polyhedral thrust cones (OSQP, warm-started)",
        family: "qp",
        build: qp_osqp,
    },
    Entry {
        name: "qp-dense",
        summary: "paper-compliant plus the same program as qp-clarabel (exact cones), solved by the crate's no_std dense solver: exact thrust projection, warm-started Goldfarb-Idnani arm part",
        family: "qp",
        build: qp_dense,
    },
    Entry {
        name: "px4-cascade",
        summary: "PX4 position cascade: P position, PID velocity, tilt limit, vertical priority, NaN = not controlled",
        family: "baseline",
        build: px4_cascade,
    },
    Entry {
        name: "lee-se3",
        summary: "Lee-Leok-McClamroch geometric SE(3) tracking: thrust on the current body z, SO(3) attitude error",
        family: "baseline",
        build: lee_se3,
    },
    Entry {
        name: "force-pi",
        summary: "explicit force PI along the contact normal (+x, 3 N) in contact, eq. 9 PD outside it",
        family: "baseline",
        build: force_pi,
    },
];

/// Every registered controller.
pub fn all() -> &'static [Entry] {
    ENTRIES
}

/// The entry called `name`.
pub fn find(name: &str) -> Option<&'static Entry> {
    ENTRIES.iter().find(|e| e.name == name)
}

/// The names, for error messages.
pub fn names() -> Vec<&'static str> {
    ENTRIES.iter().map(|e| e.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The serialised table is the table the text parses back to, for
    /// every controller (keys, order, types and values), and for a
    /// partial configuration over one.
    #[test]
    fn the_config_table_is_the_config_text_parsed() {
        for entry in all() {
            let built = entry.build(&BuildOptions::default()).unwrap();
            let parsed: toml::Table = toml::from_str(&built.config_toml).unwrap();
            assert!(!built.config.is_empty(), "{}", entry.name);
            assert_eq!(built.config, parsed, "{}", entry.name);
            let a: Vec<_> = built.config.keys().collect();
            let b: Vec<_> = parsed.keys().collect();
            assert_eq!(a, b, "{}", entry.name);
        }
        let options = BuildOptions {
            config_set: vec!["mass_kg=3.53".into()],
            ..BuildOptions::default()
        };
        let built = find("paper-compliant").unwrap().build(&options).unwrap();
        assert_eq!(built.config["mass_kg"].as_float(), Some(3.53));
        assert_eq!(
            built.config,
            toml::from_str::<toml::Table>(&built.config_toml).unwrap()
        );
    }
}
