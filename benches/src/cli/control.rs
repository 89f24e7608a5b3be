//! `apm config`, `apm step` and `apm bench-step`: the controllers of the
//! registry, driven from the command line.

use apm_core::controller::Controller;
use apm_core::interface::{Measurements, Setpoint, Status};
use apm_core::kinematics::ArmPose;
use apm_sim::protocol::*;
use apm_sim::registry::{self, BuildOptions, Compliance};
use nalgebra::Vector3;
use std::io::{BufRead, Write};
use std::time::Instant;

/// Errors of the control commands (exit status 2).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Unknown controller.
    #[error("unknown controller '{0}' (known: {1})")]
    UnknownController(String, String),
    /// Could not build it.
    #[error("{0}")]
    Build(#[from] registry::BuildError),
    /// I/O.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// `--vehicle` named no preset and no valid description.
    #[error("{0}")]
    Vehicle(#[from] apm_sim::vehicle::VehicleArgError),
    /// Anything else worth one line.
    #[error("{0}")]
    Other(String),
}

/// Options shared by every command that builds a controller.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ControllerArgs {
    /// Controller name (see `apm list`).
    #[arg(long, default_value = "paper-compliant")]
    pub controller: String,
    /// A TOML configuration: full, as `apm config` prints it, or partial,
    /// setting some keys over the default (derived for `--vehicle`).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Sets one key over the default and `--config`, e.g.
    /// `--set position_pd.kp=[30,30,40]` (repeatable, applied in order;
    /// the value is TOML, a bare word a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Base compliance, where the controller has one: stiff | compliant.
    #[arg(long, value_parser = Compliance::parse)]
    pub base: Option<Compliance>,
    /// Arm compliance (servo torque caps 0.28 / 0.06 N·m): stiff | compliant.
    #[arg(long, value_parser = Compliance::parse)]
    pub arm: Option<Compliance>,
    /// The vehicle the configuration is derived for: a preset (paper,
    /// hummingbird, crazyflie, px4-sih) or a TOML vehicle description.
    /// Default: paper (3.53 kg).
    #[arg(long, value_name = "NAME|FILE")]
    pub vehicle: Option<String>,
}

impl ControllerArgs {
    /// The registry entry and the options these arguments ask for.
    pub fn resolve(&self) -> Result<(&'static registry::Entry, BuildOptions), CliError> {
        let entry = registry::find(&self.controller).ok_or_else(|| {
            CliError::UnknownController(self.controller.clone(), registry::names().join(", "))
        })?;
        let config_toml = match &self.config {
            Some(p) => Some(
                std::fs::read_to_string(p)
                    .map_err(|e| CliError::Other(format!("{}: {e}", p.display())))?,
            ),
            None => None,
        };
        Ok((
            entry,
            BuildOptions {
                config_toml,
                config_file: self.config.as_ref().map(|p| p.display().to_string()),
                config_set: self.set.clone(),
                base: self.base,
                arm: self.arm,
                vehicle: self
                    .vehicle
                    .as_deref()
                    .map(apm_sim::vehicle::resolve)
                    .transpose()?,
                ..BuildOptions::default()
            },
        ))
    }
}

/// Prints each of `built`'s start warnings on stderr, one line each
/// (`apm: warning: ...`).
pub fn print_warnings(built: &registry::Built) {
    for w in &built.warnings {
        eprintln!("apm: warning: {w}");
    }
}

/// The start warnings of `entry` built with `options`, printed
/// ([`print_warnings`]), for the commands that build it further down (a
/// scenario, a certification); a build that fails says nothing here (it
/// fails again where it is used, with its error).
pub fn warn_for(entry: &registry::Entry, options: &BuildOptions) {
    if let Ok(built) = entry.build(options) {
        print_warnings(&built);
    }
}

/// `apm config`: the full effective configuration as TOML; with
/// `--vehicle`, each number derived from the vehicle carries its formula
/// as a comment ([`apm_sim::derivation::annotate`]).
pub fn config(args: &ControllerArgs, out: &mut impl Write) -> Result<(), CliError> {
    let (entry, options) = args.resolve()?;
    let built = entry.build(&options)?;
    print_warnings(&built);
    match (&options.vehicle, &options.config_toml) {
        (Some(v), None) if options.config_set.is_empty() => write!(
            out,
            "{}",
            apm_sim::derivation::annotate(entry, &built.config_toml, v)
        )?,
        _ => write!(out, "{}", built.config_toml)?,
    }
    out.flush()?;
    Ok(())
}

/// `apm step`: JSON lines in, JSON lines out, state kept across lines; a bad
/// line is answered with `{"status":"rejected","error":...}` and changes
/// nothing.
pub fn step(
    args: &ControllerArgs,
    input: impl BufRead,
    mut out: impl Write,
) -> Result<(), CliError> {
    let (entry, options) = args.resolve()?;
    let built = entry.build(&options)?;
    print_warnings(&built);
    let mut controller = built.controller;
    // Lines as bytes: a line that is not UTF-8 is a bad line like any
    // other (a `rejected` reply), not the end of the stream.
    for line in input.split(b'\n') {
        let bytes = line?;
        let bytes = bytes.strip_suffix(b"\r").unwrap_or(&bytes);
        let Ok(line) = std::str::from_utf8(bytes) else {
            let reply = serde_json::json!({"status": "rejected", "error": "bad frame: not UTF-8"});
            writeln!(out, "{reply}")?;
            continue;
        };
        if line.trim().is_empty() {
            continue;
        }
        let reply = step_line(controller.as_mut(), line);
        writeln!(out, "{reply}")?;
    }
    out.flush()?;
    Ok(())
}

/// `apm bench-step` options.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Print a JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed steps per controller (after warm-up).
    #[arg(long, default_value_t = 100_000)]
    pub steps: usize,
    /// Only these controllers (comma-separated); all by default.
    #[arg(long, value_delimiter = ',')]
    pub controllers: Vec<String>,
    /// Run the whole timed sequence this many times, each on a freshly
    /// built controller (the steps are deterministic, so pass k repeats
    /// pass 1 step for step), and report besides the first pass's figures
    /// the per-step minimum over the passes (`repeat_*`): a preemption or
    /// an interrupt would have to hit the same step in every pass to show
    /// in it, so its maximum is the step's own worst case.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub passes: u32,
    /// Print the README's Markdown table instead (the host's figures are
    /// the per-step minimum over `--passes` when there are several).
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,
    /// The firmware's output, as `scripts/firmware-check FILE` keeps it:
    /// `--markdown` adds the Cortex-M4F's instructions and stack per step
    /// of the controllers it runs.
    #[arg(long, value_name = "FILE", requires = "markdown")]
    pub firmware: Option<std::path::PathBuf>,
}

/// One controller's timing.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    /// Registry name.
    pub controller: String,
    /// Median wall time of one `step`, ns (timer overhead subtracted).
    pub median_ns: f64,
    /// 99th percentile, ns.
    pub p99_ns: f64,
    /// Slowest timed step, ns.
    pub max_ns: f64,
    /// Median solver iterations per timed step (QP controllers only; the
    /// steps that skip the solver count 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub median_iterations: Option<f64>,
    /// Most solver iterations of a timed step (QP controllers only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
    /// Heap allocations per step (mean over the timed steps).
    pub allocations_per_step: f64,
    /// Share of the timed steps whose command's status is `constrained`
    /// (a constraint layer changed the command: for the QP controllers,
    /// the steps that called the solver).
    pub constrained_share: f64,
    /// Median of the `constrained` steps alone, ns (`NaN` if none).
    pub median_constrained_ns: f64,
    /// Timed steps whose status is `fallback` (the solver's point was not
    /// used).
    pub fallback_steps: u64,
    /// With `--passes K > 1`: the per-step minimum over the K passes
    /// (module doc of [`BenchArgs::passes`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub repeat: Option<RepeatTiming>,
}

/// The per-step minimum of a step's time over `--passes` identical passes.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RepeatTiming {
    /// Passes (K).
    pub passes: u32,
    /// Median over the steps of the per-step minimum, ns.
    pub median_ns: f64,
    /// Its 99th percentile, ns.
    pub p99_ns: f64,
    /// Its maximum, ns: the slowest step with the host's interference
    /// taken out.
    pub max_ns: f64,
    /// Whether every pass returned the same statuses and solver iterations
    /// as the first, step for step (the passes' premise).
    pub identical: bool,
}

/// 1024 varied frames around hover (position and velocity errors, small
/// tilts, accelerometer noise and contact-like forces, arm poses inside the
/// box), the same for every controller. The desired arm pose jumps by up
/// to 0.5 rad from one frame to the next, so the QP controllers' rate limit
/// binds at every step: their median is the constrained (solver) case, and
/// `constrained_share` / `median_constrained_ns` say so per run.
pub fn varied_inputs() -> Vec<(Measurements<f64>, Setpoint<f64>)> {
    let mut r = apm_sim::seeded::Rng(0x5EED);
    (0..1024)
        .map(|_| {
            let mut m =
                Measurements::at_rest(Vector3::new(r.sym(0.3), r.sym(0.3), 1.0 + r.sym(0.3)), 9.81);
            m.state.velocity_world = Vector3::new(r.sym(0.5), r.sym(0.5), r.sym(0.3));
            let q =
                nalgebra::UnitQuaternion::from_euler_angles(r.sym(0.15), r.sym(0.15), r.sym(0.5));
            m.state.attitude = *q.quaternion();
            m.state.angular_velocity_body = Vector3::new(r.sym(0.5), r.sym(0.5), r.sym(0.5));
            m.specific_force_body = Vector3::new(r.sym(1.5), r.sym(1.5), 9.81 + r.sym(1.5));
            let mut sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
            sp.ee_desired = Some(ArmPose {
                z_e: 0.175 + r.sym(0.03),
                theta_e: r.sym(0.5),
                psi_e: r.sym(0.5),
            });
            (m, sp)
        })
        .collect()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let idx = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

/// A controller under `bench-step`: the QP controllers concretely (their
/// iterations are read after each step), the others boxed.
enum Timed {
    Qp(Box<apm_qp_admittance::QpController>),
    /// `qp-dense` (the registry runs it on the embedded step).
    Dense(Box<apm_qp_admittance::embedded::EmbeddedQp<f64>>),
    Other(registry::BoxedController),
}

impl Timed {
    fn controller(&mut self) -> &mut dyn Controller<f64> {
        match self {
            Timed::Qp(c) => c.as_mut(),
            Timed::Dense(c) => c.as_mut(),
            Timed::Other(c) => c.as_mut(),
        }
    }

    /// The last step's solver iterations (QP controllers).
    fn iterations(&self) -> Option<u32> {
        match self {
            Timed::Qp(c) => Some(c.last_trace().map_or(0, |t| t.iterations)),
            Timed::Dense(c) => Some(c.last_trace().iterations),
            Timed::Other(_) => None,
        }
    }
}

/// One pass of `bench-step`: a controller from `build`, 2,000 warm-up
/// steps, then `steps` steps each timed alone (timer overhead subtracted);
/// `timing_starts` runs just before the first timed step, `each(i, ns,
/// status, iterations)` after step i (outside its timing).
fn timed_pass(
    build: &dyn Fn() -> Result<Timed, CliError>,
    inputs: &[(Measurements<f64>, Setpoint<f64>)],
    dt: f64,
    steps: usize,
    overhead: f64,
    timing_starts: impl FnOnce(),
    mut each: impl FnMut(usize, f64, Option<Status>, Option<u32>),
) -> Result<(), CliError> {
    let mut c = build()?;
    for i in 0..2000 {
        let (m, sp) = &inputs[i % inputs.len()];
        let _ = c.controller().step(m, sp, dt);
    }
    timing_starts();
    for i in 0..steps {
        let (m, sp) = &inputs[i % inputs.len()];
        let t = Instant::now();
        let r = c.controller().step(m, sp, dt);
        let ns = t.elapsed().as_nanos() as f64;
        std::hint::black_box(&r);
        each(
            i,
            (ns - overhead).max(0.0),
            r.map(|cmd| cmd.status).ok(),
            c.iterations(),
        );
    }
    Ok(())
}

/// Times every selected controller in-process: `steps` timed steps after
/// 2,000 warm-up steps, each step timed alone; `allocations` reads the
/// process's allocation counter (the binary's counting allocator).
pub fn bench_step(
    args: &BenchArgs,
    allocations: &dyn Fn() -> u64,
) -> Result<Vec<BenchRow>, CliError> {
    let inputs = varied_inputs();
    let dt = 0.01;
    let entries: Vec<&registry::Entry> = if args.controllers.is_empty() {
        registry::all().iter().collect()
    } else {
        args.controllers
            .iter()
            .map(|n| {
                registry::find(n).ok_or_else(|| {
                    CliError::UnknownController(n.clone(), registry::names().join(", "))
                })
            })
            .collect::<Result<_, _>>()?
    };
    // Timer overhead: the median of back-to-back Instant pairs.
    let mut overhead: Vec<f64> = (0..10_000)
        .map(|_| {
            let t = Instant::now();
            t.elapsed().as_nanos() as f64
        })
        .collect();
    overhead.sort_by(f64::total_cmp);
    let overhead = percentile(&overhead, 0.5);
    let mut rows = Vec::new();
    let mut times = vec![0.0f64; args.steps.max(1)];
    // Allocated before any timed step (the allocation count stays the controller's).
    let mut statuses: Vec<Option<Status>> = Vec::with_capacity(times.len());
    let mut iterations: Vec<u32> = Vec::with_capacity(times.len());
    for (k, entry) in entries.iter().enumerate() {
        eprint!(
            "\rbench-step: {} ({}/{})        ",
            entry.name,
            k + 1,
            entries.len()
        );
        // The QP controllers are built concretely (the registry's default
        // configuration) so that their iterations can be read after a step.
        let build = || -> Result<Timed, CliError> {
            Ok(match registry::qp_config(entry.name) {
                Some(cfg) if entry.name == "qp-dense" => Timed::Dense(Box::new(
                    registry::qp_dense_controller(&cfg)
                        .map_err(|e| CliError::Other(e.to_string()))?,
                )),
                Some(cfg) => Timed::Qp(Box::new(
                    apm_qp_admittance::QpController::new(cfg)
                        .map_err(|e| CliError::Other(e.to_string()))?,
                )),
                None => Timed::Other(entry.build(&BuildOptions::default())?.controller),
            })
        };
        statuses.clear();
        iterations.clear();
        let mut a0 = 0;
        timed_pass(
            &build,
            &inputs,
            dt,
            times.len(),
            overhead,
            || a0 = allocations(),
            |i, ns, status, iters| {
                times[i] = ns;
                statuses.push(status);
                if let Some(n) = iters {
                    iterations.push(n);
                }
            },
        )?;
        let allocs = allocations() - a0;
        let repeat = if args.passes > 1 {
            let mut best = times.clone();
            let mut identical = true;
            for _ in 1..args.passes {
                timed_pass(
                    &build,
                    &inputs,
                    dt,
                    best.len(),
                    overhead,
                    || {},
                    |i, ns, status, iters| {
                        best[i] = best[i].min(ns);
                        identical &= status == statuses[i]
                            && iters.is_none_or(|n| iterations.get(i) == Some(&n));
                    },
                )?;
            }
            best.sort_by(f64::total_cmp);
            Some(RepeatTiming {
                passes: args.passes,
                median_ns: percentile(&best, 0.5),
                p99_ns: percentile(&best, 0.99),
                max_ns: best.last().copied().unwrap_or(f64::NAN),
                identical,
            })
        } else {
            None
        };
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        let mut constrained: Vec<f64> = times
            .iter()
            .zip(&statuses)
            .filter(|(_, s)| **s == Some(Status::Constrained))
            .map(|(t, _)| *t)
            .collect();
        constrained.sort_by(f64::total_cmp);
        rows.push(BenchRow {
            controller: entry.name.to_string(),
            median_ns: percentile(&sorted, 0.5),
            p99_ns: percentile(&sorted, 0.99),
            max_ns: sorted.last().copied().unwrap_or(f64::NAN),
            median_iterations: (!iterations.is_empty()).then(|| {
                let mut it: Vec<f64> = iterations.iter().map(|&n| f64::from(n)).collect();
                it.sort_by(f64::total_cmp);
                percentile(&it, 0.5)
            }),
            max_iterations: iterations.iter().copied().max(),
            allocations_per_step: allocs as f64 / times.len() as f64,
            constrained_share: constrained.len() as f64 / times.len() as f64,
            median_constrained_ns: percentile(&constrained, 0.5),
            fallback_steps: statuses
                .iter()
                .filter(|s| **s == Some(Status::Fallback))
                .count() as u64,
            repeat,
        });
    }
    eprintln!();
    Ok(rows)
}

/// Writes bench rows as a table with the ratio to `paper-compliant`.
pub fn print_bench(rows: &[BenchRow], json: bool, out: &mut impl Write) -> std::io::Result<()> {
    if json {
        writeln!(
            out,
            "{}",
            serde_json::to_string_pretty(rows).unwrap_or_default()
        )?;
        return out.flush();
    }
    let base = rows
        .iter()
        .find(|r| r.controller == "paper-compliant")
        .map(|r| r.median_ns);
    writeln!(
        out,
        "{:<20} {:>10} {:>10} {:>10} {:>8} {:>12} {:>12} {:>16} {:>10} {:>9} {:>9}",
        "controller",
        "median_ns",
        "p99_ns",
        "max_ns",
        "ratio",
        "allocs/step",
        "constrained",
        "median_constr_ns",
        "fallbacks",
        "med_iter",
        "max_iter"
    )?;
    let repeated = rows
        .iter()
        .find_map(|r| r.repeat.as_ref().map(|p| p.passes));
    for r in rows {
        let ratio = base.map(|b| r.median_ns / b).unwrap_or(f64::NAN);
        let iter = |v: Option<String>| v.unwrap_or_else(|| "-".to_string());
        writeln!(
            out,
            "{:<20} {:>10.0} {:>10.0} {:>10.0} {:>8.2} {:>12.3} {:>11.1}% {:>16.0} {:>10} {:>9} {:>9}",
            r.controller,
            r.median_ns,
            r.p99_ns,
            r.max_ns,
            ratio,
            r.allocations_per_step,
            100.0 * r.constrained_share,
            r.median_constrained_ns,
            r.fallback_steps,
            iter(r.median_iterations.map(|v| format!("{v}"))),
            iter(r.max_iterations.map(|v| v.to_string()))
        )?;
    }
    if let Some(k) = repeated {
        writeln!(
            out,
            "\nper-step minimum over {k} identical passes (the host's interference taken out):"
        )?;
        writeln!(
            out,
            "{:<20} {:>10} {:>10} {:>10} {:>10}",
            "controller", "median_ns", "p99_ns", "max_ns", "identical"
        )?;
        for r in rows {
            if let Some(p) = &r.repeat {
                writeln!(
                    out,
                    "{:<20} {:>10.0} {:>10.0} {:>10.0} {:>10}",
                    r.controller, p.median_ns, p.p99_ns, p.max_ns, p.identical
                )?;
            }
        }
    }
    out.flush()
}
