//! `apm scenario` (one scenario for one controller, optionally with a
//! fault: the flags parsed into [`apm_sim::experiment::ScenarioRequest`],
//! run by `apm-sim`, printed), `apm reproduce` (every scenario for every
//! registered controller, written to a report) and `apm faults` (every
//! fault × controller).

use crate::cli::control::{CliError, ControllerArgs};
use crate::report::{self, ReproduceOptions};
use apm_plant::Realism;
use apm_sim::experiment::{ExperimentError, ScenarioRequest};
use apm_sim::faults::{self, FaultName};
use apm_sim::scenarios::{self, ScenarioOptions};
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

impl From<ExperimentError> for ScenarioCliError {
    fn from(e: ExperimentError) -> Self {
        if e.is_bad_input() {
            ScenarioCliError::BadInput(e.to_string())
        } else {
            ScenarioCliError::Failed(e.to_string())
        }
    }
}

impl From<std::io::Error> for ScenarioCliError {
    fn from(e: std::io::Error) -> Self {
        ScenarioCliError::Failed(format!("stdout: {e}"))
    }
}

pub use apm_sim::experiment::{
    controller_section, fault_section, list_sections, parse_realism, scenario_section,
};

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
    /// Plant model: lab (the lab's imperfections, each with its source) |
    /// ideal (the plant without them).
    #[arg(long, default_value = "lab", value_parser = parse_realism)]
    pub realism: Realism,
    /// Inject one fault in the plant (see `apm list`).
    #[arg(long, value_parser = FaultName::parse)]
    pub fault: Option<FaultName>,
    /// When the fault starts, s (default: where `apm faults` puts it in
    /// its own scenario, else the scenario's loaded phase).
    #[arg(long = "fault-at")]
    pub fault_at: Option<f64>,
    /// Print one JSON object (scenario, controller, seed, crash, metrics).
    #[arg(long)]
    pub json: bool,
    /// Also write the time series (CSV) and plots (PNG) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The move of the `moves` family (descend-3m, descend-5m, descend-10m,
    /// climb-3m, lateral-3m, lateral-5m, diagonal, yaw-180, stop-5mps);
    /// without it `moves` flies all nine and reports the worst of each
    /// metric.
    #[arg(long = "move", value_parser = scenarios::moves::Move::parse)]
    pub motion: Option<scenarios::moves::Move>,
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
    /// Plant model of every run: lab (the default) | ideal.
    #[arg(long, default_value = "lab", value_parser = parse_realism)]
    pub realism: Realism,
    /// Worker threads over the scenario × controller jobs (default: the
    /// available cores); the output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Only these scenarios and sections (comma-separated names: a
    /// scenario of `apm list`, or faults, fidelity, compliance); the
    /// flight-envelope matrix comes with the `moves` scenario.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// All but these scenarios and sections (the names of --only).
    #[arg(long, value_delimiter = ',')]
    pub skip: Vec<String>,
    /// The vehicle every run flies: a preset (paper, hummingbird,
    /// crazyflie, px4-sih) or a TOML vehicle description; every
    /// controller's configuration is derived for it and the plant built
    /// from it. Default: the paper's (the report the paper is checked by).
    #[arg(long, value_name = "NAME|FILE")]
    pub vehicle: Option<String>,
}

/// Arguments of `apm faults`.
#[derive(clap::Args, Debug, Clone)]
pub struct FaultsArgs {
    /// One JSON object per line instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write faults.md (the table with its explanation) and
    /// faults.jsonl here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of every run.
    #[arg(long, default_value_t = ScenarioOptions::DEFAULT_SEED)]
    pub seed: u64,
    /// Plant model of every run: lab (the default) | ideal.
    #[arg(long, default_value = "lab", value_parser = parse_realism)]
    pub realism: Realism,
    /// Worker threads (default: the machine's parallelism, at most 8; the
    /// output does not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
}

impl ScenarioArgs {
    /// The typed request of these flags, with the controller's
    /// configuration given as TOML text (the `--config` file's content).
    pub fn request(&self, config_toml: Option<String>) -> ScenarioRequest {
        ScenarioRequest {
            scenario: self.name.clone(),
            controller: self.controller.controller.clone(),
            seed: self.seed,
            realism: self.realism,
            base: self.controller.base,
            arm: self.controller.arm,
            k_psi: self.k_psi,
            fault: self.fault,
            fault_at: self.fault_at,
            motion: self.motion,
            config_toml,
            vehicle: None,
            config_file: None,
            config_set: Vec::new(),
            config_table: None,
        }
    }
}

/// Runs the scenario `apm scenario` asks for (the whole command but its
/// output). The names are checked before the `--config` file is read.
pub fn run(args: &ScenarioArgs) -> Result<scenarios::Outcome, ScenarioCliError> {
    let mut request = args.request(None);
    request.vehicle = args
        .controller
        .vehicle
        .as_deref()
        .map(apm_sim::vehicle::resolve)
        .transpose()
        .map_err(|e| ScenarioCliError::BadInput(e.to_string()))?;
    if args.controller.config.is_some() || !args.controller.set.is_empty() {
        request.resolve()?;
        let options = args.controller.resolve()?.1;
        request.config_toml = options.config_toml;
        request.config_file = options.config_file;
        request.config_set = options.config_set;
    }
    if let Ok((_, entry)) = request.resolve() {
        crate::cli::control::warn_for(entry, &request.controller_options());
    }
    Ok(request.run()?)
}

/// `apm scenario`: runs it, prints the metrics (a table, or JSON with
/// `--json`), writes CSV and plots with `--out`.
pub fn scenario(args: &ScenarioArgs, out: &mut impl Write) -> Result<(), ScenarioCliError> {
    let outcome = run(args)?;
    // `run` found it by this name.
    let sc = scenarios::find(outcome.scenario).ok_or_else(|| {
        ScenarioCliError::Failed(format!("unknown scenario '{}'", outcome.scenario))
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
        let crashed = outcome.crash.as_ref().map(|c| {
            format!(
                "yes: {} at {} s ({})",
                c.crash.cause,
                apm_sim::format::fmt_num(c.crash.time_s),
                c.trace
            )
        });
        let width = width.max("nonfinite_commands".len());
        writeln!(
            out,
            "  {:width$}  {}",
            "crashed",
            crashed.as_deref().unwrap_or("no")
        )?;
        writeln!(
            out,
            "  {:width$}  {}",
            "rejected_steps", outcome.rejected_steps
        )?;
        writeln!(
            out,
            "  {:width$}  {}",
            "nonfinite_commands", outcome.nonfinite_commands
        )?;
        let mark = if outcome.crashed() { " (crashed)" } else { "" };
        for (name, value) in &outcome.metrics {
            writeln!(
                out,
                "  {name:width$}  {}{mark}",
                apm_sim::format::fmt_num(*value)
            )?;
        }
    }
    if let Some(dir) = &args.out {
        report::write_outcome_files(dir, sc, &outcome)
            .map_err(|e| ScenarioCliError::Failed(e.to_string()))?;
        eprintln!("apm: wrote {}", dir.display());
    }
    Ok(())
}

/// `apm faults`: every fault × controller; the table (or JSON lines) on
/// stdout, with `--out` also `faults.md` and `faults.jsonl`.
pub fn faults(args: &FaultsArgs, out: &mut impl Write) -> Result<(), ScenarioCliError> {
    let jobs = worker_threads(args.threads)?;
    let start = std::time::Instant::now();
    let rows = faults::run_all_with(args.seed, jobs, args.realism);
    let lines: Vec<String> = rows
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .map(|r| r.to_json().to_string())
        .collect();
    let table = faults::markdown(&rows);
    if args.json {
        for l in &lines {
            writeln!(out, "{l}")?;
        }
    } else {
        write!(out, "{table}")?;
    }
    if let Some(dir) = &args.out {
        let fail = |p: &std::path::Path, e: std::io::Error| {
            ScenarioCliError::Failed(format!("{}: {e}", p.display()))
        };
        std::fs::create_dir_all(dir).map_err(|e| fail(dir, e))?;
        let md = dir.join("faults.md");
        let text = report::render_faults(&rows, Some(start.elapsed().as_secs_f64()));
        std::fs::write(&md, text).map_err(|e| fail(&md, e))?;
        let jl = dir.join("faults.jsonl");
        let mut text = lines.join("\n");
        text.push('\n');
        std::fs::write(&jl, text).map_err(|e| fail(&jl, e))?;
    }
    let failed = rows.iter().filter(|r| r.is_err()).count();
    eprintln!(
        "apm: {} fault runs ({failed} failed) in {:.1} s",
        rows.len(),
        start.elapsed().as_secs_f64()
    );
    if failed > 0 {
        return Err(ScenarioCliError::Failed(format!(
            "{failed} fault runs failed"
        )));
    }
    Ok(())
}

/// `--threads`, or the machine's parallelism (at most 8).
fn worker_threads(jobs: Option<usize>) -> Result<usize, ScenarioCliError> {
    let jobs = jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(2, |n| n.get())
            .min(8)
    });
    if jobs == 0 {
        return Err(ScenarioCliError::BadInput(String::from(
            "--threads must be at least 1",
        )));
    }
    Ok(jobs)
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
    let selection = report::Selection {
        only: args.only.clone(),
        skip: args.skip.clone(),
    };
    selection.check().map_err(ScenarioCliError::BadInput)?;
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if threads == 0 {
        return Err(ScenarioCliError::BadInput(String::from(
            "--threads 0: at least one thread is needed",
        )));
    }
    let vehicle = match args.vehicle.as_deref() {
        Some(name) => Some((
            name.to_string(),
            apm_sim::vehicle::resolve(name)
                .map_err(|e| ScenarioCliError::BadInput(e.to_string()))?,
        )),
        None => None,
    };
    let options = ReproduceOptions {
        out: args.out.clone(),
        seed: args.seed,
        threads,
        selection,
        realism: args.realism,
        vehicle,
    };
    let summary =
        report::reproduce(&options).map_err(|e| ScenarioCliError::Failed(e.to_string()))?;
    eprintln!(
        "apm: {} runs ({} failed, {} skipped, {} crashed; {} fault runs not survived) in {:.1} s; wrote {}",
        summary.runs,
        summary.failed,
        summary.skipped,
        summary.crashed,
        summary.faults_not_survived,
        summary.wall_s,
        args.out.join("report.md").display()
    );
    Ok(())
}
