//! `apm scenario` (one scenario for one controller) and `apm reproduce`
//! (every scenario for every registered controller, written to a report).

use crate::cli_control::{CliError, ControllerArgs};
use crate::cli_kinematics::ListSection;
use crate::registry::BuildError;
use crate::report::{self, ReproduceOptions};
use crate::scenarios::{self, ScenarioOptions};
use std::io::Write;
use std::path::PathBuf;

/// Why `apm scenario` or `apm reproduce` failed.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioCliError {
    /// Unknown name, refused option, invalid configuration (exit status 2).
    #[error("{0}")]
    BadInput(String),
    /// The simulation or writing the output failed (exit status 1).
    #[error("{0}")]
    Failed(String),
}

impl ScenarioCliError {
    /// The process exit status.
    pub fn exit_code(&self) -> u8 {
        match self {
            ScenarioCliError::BadInput(_) => 2,
            ScenarioCliError::Failed(_) => 1,
        }
    }
}

impl From<CliError> for ScenarioCliError {
    fn from(e: CliError) -> Self {
        match e {
            CliError::Io(_) => ScenarioCliError::Failed(e.to_string()),
            other => ScenarioCliError::BadInput(other.to_string()),
        }
    }
}

impl From<std::io::Error> for ScenarioCliError {
    fn from(e: std::io::Error) -> Self {
        ScenarioCliError::Failed(format!("stdout: {e}"))
    }
}

/// Arguments of `apm scenario`.
#[derive(clap::Args, Debug, Clone)]
pub struct ScenarioArgs {
    /// Scenario name (see `apm list`).
    pub name: String,
    /// The controller and its overrides.
    #[command(flatten)]
    pub controller: ControllerArgs,
    /// Yaw-shaping stiffness K_ψ (turns eq. 12 on), where the controller has it.
    #[arg(long = "k-psi")]
    pub k_psi: Option<f64>,
    /// Seed of the plant's random streams.
    #[arg(long, default_value_t = ScenarioOptions::DEFAULT_SEED)]
    pub seed: u64,
    /// Print one JSON object (scenario, controller, seed, metrics).
    #[arg(long)]
    pub json: bool,
    /// Also write the time series (CSV) and plots (PNG) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Arguments of `apm reproduce`.
///
/// Every file it writes but `timings.md` (report.md, csv/, the plots) is a
/// function of the seed alone: byte-identical across runs and whatever
/// `--threads`. Wall-clock and CPU times, the thread count and the real-time
/// factors go to `timings.md` only.
#[derive(clap::Args, Debug, Clone)]
#[command(
    after_help = "Output: report.md, csv/ and the PNG plots are byte-identical for the same seed, \
                  whatever --threads; timings.md (wall-clock and CPU times, real-time factors) is not."
)]
pub struct ReproduceArgs {
    /// Output directory (report.md, csv/, plots, timings.md).
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// Seed of every run (tracking adds the trial index).
    #[arg(long, default_value_t = ScenarioOptions::DEFAULT_SEED)]
    pub seed: u64,
    /// Worker threads over the scenario × controller jobs (default: the
    /// available cores); the output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Only these scenarios (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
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
        items: crate::registry::all()
            .iter()
            .map(|e| (e.name.to_string(), e.summary.to_string()))
            .collect(),
    }
}

/// `apm scenario`: runs it, prints the metrics (a table, or JSON with
/// `--json`), writes CSV and plots with `--out`.
pub fn scenario(args: &ScenarioArgs, out: &mut impl Write) -> Result<(), ScenarioCliError> {
    let sc = scenarios::find(&args.name).ok_or_else(|| {
        let names: Vec<_> = scenarios::all().iter().map(|s| s.name).collect();
        ScenarioCliError::BadInput(format!(
            "unknown scenario '{}' (known: {})",
            args.name,
            names.join(", ")
        ))
    })?;
    let (entry, build) = args.controller.resolve()?;
    if let Some(k) = args.k_psi {
        if !(k.is_finite() && k > 1.0) {
            return Err(ScenarioCliError::BadInput(format!(
                "--k-psi {k} must be finite and > 1"
            )));
        }
    }
    let options = ScenarioOptions {
        seed: args.seed,
        base: build.base,
        arm: build.arm,
        config_toml: build.config_toml,
        yaw_shaping_stiffness: args.k_psi,
    };
    let outcome = sc.run(entry, &options).map_err(|e| match e {
        scenarios::ScenarioError::Build(
            b @ (BuildError::Config(_) | BuildError::Invalid(_) | BuildError::Unsupported { .. }),
        ) => ScenarioCliError::BadInput(b.to_string()),
        other => ScenarioCliError::Failed(other.to_string()),
    })?;
    if args.json {
        writeln!(out, "{}", outcome.to_json())?;
    } else {
        writeln!(
            out,
            "{} / {} (seed {}){}",
            outcome.scenario,
            outcome.controller,
            outcome.seed,
            variant(&outcome.variant)
        )?;
        let width = outcome
            .metrics
            .iter()
            .map(|(n, _)| n.len())
            .max()
            .unwrap_or(0);
        for (name, value) in &outcome.metrics {
            writeln!(out, "  {name:width$}  {}", report::fmt_num(*value))?;
        }
    }
    if let Some(dir) = &args.out {
        report::write_outcome_files(dir, sc, &outcome)
            .map_err(|e| ScenarioCliError::Failed(e.to_string()))?;
        eprintln!("apm: wrote {}", dir.display());
    }
    Ok(())
}

fn variant(v: &str) -> String {
    if v.is_empty() {
        String::new()
    } else {
        format!(" [{v}]")
    }
}

/// `apm reproduce`: every scenario × controller × variant, then the report.
pub fn reproduce(args: &ReproduceArgs) -> Result<(), ScenarioCliError> {
    for name in &args.only {
        if scenarios::find(name).is_none() {
            return Err(ScenarioCliError::BadInput(format!(
                "unknown scenario '{name}'"
            )));
        }
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if threads == 0 {
        return Err(ScenarioCliError::BadInput(String::from(
            "--threads 0: at least one thread is needed",
        )));
    }
    let options = ReproduceOptions {
        out: args.out.clone(),
        seed: args.seed,
        threads,
        only: args.only.clone(),
    };
    let summary =
        report::reproduce(&options).map_err(|e| ScenarioCliError::Failed(e.to_string()))?;
    eprintln!(
        "apm: {} runs ({} failed, {} skipped) in {:.1} s; wrote {}",
        summary.runs,
        summary.failed,
        summary.skipped,
        summary.wall_s,
        args.out.join("report.md").display()
    );
    Ok(())
}
