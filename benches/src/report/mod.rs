//! `apm reproduce`: every scenario for every registered controller, run in
//! parallel, written to `report.md` (one table per scenario, the paper's
//! figure beside ours), CSV time series and PNG plots in the spirit of the
//! paper's figs. 6-10, and the fault table of [`apm_sim::faults`].
//!
//! A run that crashed ([`apm_plant::crash`]) is a result, not a
//! failure: its row says `crashed` with the cause and time, every figure of
//! it is followed by "(crashed)", and the paper's claims are checked only on
//! runs that did not crash (the crashed ones are listed).
//!
//! Determinism: the jobs are listed in a fixed order, run on any number of
//! threads, and merged by their index, so every file but [`TIMINGS_FILE`]
//! is a function of the seed and the code alone: byte for byte the same
//! across runs and thread counts. The wall-clock and CPU times, the thread
//! count and the real-time factors, which are not, go to [`TIMINGS_FILE`]
//! only.

use apm_sim::faults;
pub mod envelope;
pub mod fidelity;
pub mod plot;
pub mod region;

use apm_core::rotation::wrap_pi;
use apm_plant::StepRecord;
use apm_sim::format::{fmt_num, series};
use apm_sim::registry::{self, Entry};
use apm_sim::run::{csv_row, true_rpy, CSV_COLUMNS};
use apm_sim::scenarios::{self, Outcome, Scenario, ScenarioOptions, Trace};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of [`reproduce`].
#[derive(Clone, Debug)]
pub struct ReproduceOptions {
    /// Output directory.
    pub out: PathBuf,
    /// Seed of every run.
    pub seed: u64,
    /// Worker threads (the output does not depend on it).
    pub threads: usize,
    /// Which scenarios and sections run ([`Selection`]).
    pub selection: Selection,
    /// The plant model of every run.
    pub realism: apm_plant::Realism,
    /// The vehicle every run flies (controllers derived for it, the plant
    /// built from it), by the name the report gives it; `None`: the
    /// paper's. With one, the fidelity section (the paper's own figures
    /// against its vehicle) is left out.
    pub vehicle: Option<(String, apm_core::vehicle::VehicleDescription<f64>)>,
}

/// The report's sections beside the scenarios, by the names `--only` and
/// `--skip` take: the fault table, the fidelity section (the paper's
/// vehicle only) and the compliance region. The flight-envelope matrix is
/// the `moves` scenario's.
pub const SECTIONS: [&str; 3] = ["faults", "fidelity", "compliance"];

/// Which scenarios and sections of `apm reproduce` run: all (the default),
/// only those named (`--only`), or all but those named (`--skip`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Selection {
    /// `--only`: the scenario and section names to run; empty, all.
    pub only: Vec<String>,
    /// `--skip`: names not to run.
    pub skip: Vec<String>,
}

impl Selection {
    /// Every name given, checked against the scenarios and [`SECTIONS`]:
    /// the first that is neither, with the known names.
    pub fn check(&self) -> Result<(), String> {
        for name in self.only.iter().chain(&self.skip) {
            if scenarios::find(name).is_none() && !SECTIONS.contains(&name.as_str()) {
                let known: Vec<&str> = scenarios::all()
                    .iter()
                    .map(|s| s.name)
                    .chain(SECTIONS)
                    .collect();
                return Err(format!(
                    "unknown scenario or section '{name}' (known: {})",
                    known.join(", ")
                ));
            }
        }
        Ok(())
    }

    /// Whether the scenario or section `name` runs.
    pub fn runs(&self, name: &str) -> bool {
        (self.only.is_empty() || self.only.iter().any(|n| n == name))
            && !self.skip.iter().any(|n| n == name)
    }

    /// Whether everything runs.
    pub fn is_all(&self) -> bool {
        self.only.is_empty() && self.skip.is_empty()
    }
}

/// What [`reproduce`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Runs attempted (skipped ones excluded).
    pub runs: usize,
    /// Runs that failed.
    pub failed: usize,
    /// Runs the controller does not support (an option it lacks).
    pub skipped: usize,
    /// Runs that ended in a crash.
    pub crashed: usize,
    /// Fault runs (fault × controller) that did not survive.
    pub faults_not_survived: usize,
    /// Wall-clock time, s.
    pub wall_s: f64,
}

/// Errors writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// File system.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// A plot.
    #[error("{0}")]
    Plot(#[from] plot::PlotError),
    /// A computation of the fidelity section.
    #[error("{0}")]
    Fidelity(#[from] apm_sim::fidelity::FidelityError),
    /// The compliance region.
    #[error("{0}")]
    Region(#[from] region::RegionError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// A signal drawn from the records of a scenario's runs.
struct Signal {
    file: &'static str,
    title: &'static str,
    y_label: &'static str,
    value: fn(&StepRecord<f64>) -> f64,
}

fn signals(scenario: &str) -> &'static [Signal] {
    const STRING: &[Signal] = &[
        Signal {
            file: "",
            title: "string-pull: y - y_d (fig. 6)",
            y_label: "m",
            value: |r| r.truth.position_world.y - r.setpoint.position_world.y,
        },
        Signal {
            file: "reference",
            title: "string-pull: p_r,y - p_d,y (admittance output)",
            y_label: "m",
            value: |r| r.command.reference_position_world.y - r.setpoint.position_world.y,
        },
    ];
    const YAW_PULL: &[Signal] = &[
        Signal {
            file: "",
            title: "yaw-pull: yaw - yaw_d (fig. 7)",
            y_label: "rad",
            value: |r| wrap_pi(true_rpy(r)[2] - r.setpoint.yaw),
        },
        Signal {
            file: "torque",
            title: "yaw-pull: external torque about z",
            y_label: "N m",
            value: |r| r.external_torque_world.z,
        },
    ];
    const SHAPING: &[Signal] = &[
        Signal {
            file: "",
            title: "yaw-shaping: yaw (fig. 8)",
            y_label: "rad",
            value: |r| wrap_pi(true_rpy(r)[2]),
        },
        Signal {
            file: "reference",
            title: "yaw-shaping: reference yaw psi_r",
            y_label: "rad",
            value: |r| r.command.reference_yaw,
        },
    ];
    const WALL: &[Signal] = &[
        Signal {
            file: "",
            title: "wall: x - x_d (fig. 9)",
            y_label: "m",
            value: |r| r.truth.position_world.x - r.setpoint.position_world.x,
        },
        Signal {
            file: "force",
            title: "wall: tip contact force |f|",
            y_label: "N",
            value: |r| r.tip_force_world.norm(),
        },
    ];
    const ANGLED: &[Signal] = &[
        Signal {
            file: "",
            title: "angled-wall: yaw (fig. 10)",
            y_label: "rad",
            value: |r| wrap_pi(true_rpy(r)[2]),
        },
        Signal {
            file: "x",
            title: "angled-wall: x and contact (fig. 10 top): x - x_d",
            y_label: "m",
            value: |r| r.truth.position_world.x - r.setpoint.position_world.x,
        },
    ];
    const TRACKING: &[Signal] = &[
        Signal {
            file: "",
            title: "tracking (trial 0): |p - p_d| (Table I)",
            y_label: "m",
            value: |r| (r.truth.position_world - r.setpoint.position_world).norm(),
        },
        Signal {
            file: "tip",
            title: "tracking (trial 0): tip z - target z",
            y_label: "m",
            value: |r| r.tip_world.z - 1.5,
        },
    ];
    match scenario {
        "string-pull" => STRING,
        "yaw-pull" => YAW_PULL,
        "yaw-shaping" => SHAPING,
        "wall" => WALL,
        "angled-wall" => ANGLED,
        "tracking" => TRACKING,
        _ => &[],
    }
}

/// CSV text of every `decimate`-th record, 6 significant digits.
pub fn csv_text(records: &[StepRecord<f64>], decimate: usize) -> String {
    let mut s = String::with_capacity(records.len() / decimate.max(1) * 400 + 1000);
    s.push_str(&CSV_COLUMNS.join(","));
    s.push('\n');
    for r in records.iter().step_by(decimate.max(1)) {
        for (i, v) in csv_row(r).iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            let _ = write!(s, "{v:.6}");
        }
        s.push('\n');
    }
    s
}

fn file_stem(controller: &str, variant: &str) -> String {
    let mut s = controller.to_string();
    if !variant.is_empty() {
        s.push('-');
        s.push_str(
            &variant
                .replace(", ", "-")
                .replace(' ', "-")
                .replace('.', "p"),
        );
    }
    s
}

/// The traces worth a CSV file: all, except for tracking (first trial only).
fn csv_traces(outcome: &Outcome) -> impl Iterator<Item = &Trace> {
    let n = if outcome.scenario == scenarios::tracking::NAME {
        1
    } else {
        usize::MAX
    };
    outcome.traces.iter().take(n)
}

/// `apm scenario --out DIR`: the CSV of every trace (full rate) and one
/// PNG per signal of the scenario.
pub fn write_outcome_files(
    dir: &Path,
    scenario: &Scenario,
    outcome: &Outcome,
) -> Result<(), ReportError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let stem = file_stem(outcome.controller, &outcome.variant);
    for t in csv_traces(outcome) {
        let path = dir.join(format!("{}-{stem}.csv", t.label));
        std::fs::write(&path, csv_text(&t.records, 1)).map_err(io_err(&path))?;
    }
    for sig in signals(scenario.name) {
        let name = if sig.file.is_empty() {
            format!("{}-{stem}.png", scenario.name)
        } else {
            format!("{}-{}-{stem}.png", scenario.name, sig.file)
        };
        let path = dir.join(name);
        let data: Vec<(String, Vec<(f64, f64)>)> = csv_traces(outcome)
            .map(|t| (t.label.clone(), series(t, sig.value, 1)))
            .collect();
        let refs: Vec<(&str, &[(f64, f64)])> = data
            .iter()
            .map(|(n, d)| (n.as_str(), d.as_slice()))
            .collect();
        plot::line_chart(&path, sig.title, "t [s]", sig.y_label, &refs)?;
    }
    Ok(())
}

/// One run of the reproduction.
struct Job {
    scenario: &'static Scenario,
    entry: &'static Entry,
    options: ScenarioOptions,
}

/// What a finished job keeps (the records are written and dropped in the
/// worker).
struct Done {
    outcome: Result<Outcome, String>,
    skipped: bool,
    /// Per signal of the scenario: decimated series of the first trace.
    plots: Vec<Vec<(f64, f64)>>,
}

fn jobs(options: &ReproduceOptions) -> Vec<Job> {
    let mut v = Vec::new();
    for sc in scenarios::all() {
        if !options.selection.runs(sc.name) {
            continue;
        }
        for entry in registry::all() {
            for mut o in (sc.reproduce_variants)(entry) {
                o.seed = options.seed;
                o.realism = options.realism;
                o.vehicle = options.vehicle.as_ref().map(|(_, v)| *v);
                v.push(Job {
                    scenario: sc,
                    entry,
                    options: o,
                });
            }
        }
    }
    // Longest first (tracking runs 16 trials), so two workers finish together.
    v.sort_by_key(|j| std::cmp::Reverse(usize::from(j.scenario.name == scenarios::tracking::NAME)));
    v
}

fn run_job(job: &Job, csv_dir: &Path) -> Done {
    match job.scenario.run(job.entry, &job.options) {
        Ok(mut outcome) => {
            let stem = file_stem(outcome.controller, &outcome.variant);
            let dir = csv_dir.join(job.scenario.name);
            let mut write_error = None;
            if let Err(e) = std::fs::create_dir_all(&dir) {
                write_error = Some(format!("{}: {e}", dir.display()));
            }
            for t in csv_traces(&outcome) {
                let path = dir.join(format!("{stem}-{}.csv", t.label));
                if let Err(e) = std::fs::write(&path, csv_text(&t.records, 5)) {
                    write_error = Some(format!("{}: {e}", path.display()));
                }
            }
            let plots = match outcome.traces.first() {
                Some(t) => signals(job.scenario.name)
                    .iter()
                    .map(|s| series(t, s.value, 2))
                    .collect(),
                None => Vec::new(),
            };
            outcome.traces.clear();
            match write_error {
                Some(e) => Done {
                    outcome: Err(e),
                    skipped: false,
                    plots,
                },
                None => Done {
                    outcome: Ok(outcome),
                    skipped: false,
                    plots,
                },
            }
        }
        Err(e) => Done {
            skipped: e.is_unsupported(),
            outcome: Err(e.to_string()),
            plots: Vec::new(),
        },
    }
}

/// The one file of the output that is not deterministic: wall-clock and
/// CPU times, the thread count, real-time factors.
pub const TIMINGS_FILE: &str = "timings.md";

/// Runs every job on `options.threads` threads (each takes the next job of
/// the fixed list; results are stored at the job's index) and writes the
/// report, the plots and [`TIMINGS_FILE`].
pub fn reproduce(options: &ReproduceOptions) -> Result<Summary, ReportError> {
    let start = Instant::now();
    let out = &options.out;
    let csv_dir = out.join("csv");
    std::fs::create_dir_all(&csv_dir).map_err(io_err(&csv_dir))?;
    let jobs = jobs(options);
    let total = jobs.len();
    let bar = crate::progress::Bar::new(total, "reproduce");
    let results: Vec<Done> = apm_sim::pool::map(&jobs, options.threads, |job| {
        let done = run_job(job, &csv_dir);
        bar.inc(&format!("{} / {}", job.scenario.name, job.entry.name));
        done
    });
    bar.finish();
    let wall_s = start.elapsed().as_secs_f64();
    // Plots: per scenario signal, the paper's controllers on one chart and
    // the others (QP variants, baselines) on a second, every run a line.
    let mut plot_files: Vec<(&'static str, String)> = Vec::new();
    for sc in scenarios::all() {
        for (k, sig) in signals(sc.name).iter().enumerate() {
            for paper in [true, false] {
                let mut lines: Vec<(String, &[(f64, f64)])> = Vec::new();
                for (job, done) in jobs.iter().zip(&results) {
                    if job.scenario.name != sc.name || (job.entry.family == "paper") != paper {
                        continue;
                    }
                    if let (Ok(o), Some(p)) = (&done.outcome, done.plots.get(k)) {
                        lines.push((row_label(o), p.as_slice()));
                    }
                }
                if lines.is_empty() {
                    continue;
                }
                let mut name = String::from(sc.name);
                if !sig.file.is_empty() {
                    name.push('-');
                    name.push_str(sig.file);
                }
                let title = if paper {
                    format!("{} (paper's controllers)", sig.title)
                } else {
                    name.push_str("-others");
                    format!("{} (other controllers)", sig.title)
                };
                name.push_str(".png");
                let path = out.join(&name);
                let refs: Vec<(&str, &[(f64, f64)])> =
                    lines.iter().map(|(n, d)| (n.as_str(), *d)).collect();
                plot::line_chart(&path, &title, "t [s]", sig.y_label, &refs)?;
                plot_files.push((sc.name, name));
            }
        }
    }
    let skipped = results.iter().filter(|d| d.skipped).count();
    let failed = results
        .iter()
        .filter(|d| d.outcome.is_err() && !d.skipped)
        .count();
    let crashed = results
        .iter()
        .filter(|d| d.outcome.as_ref().is_ok_and(Outcome::crashed))
        .count();
    let fault_start = Instant::now();
    let vehicle = options.vehicle.as_ref().map(|(_, v)| *v);
    let selection = &options.selection;
    let fault_rows = if selection.runs("faults") {
        eprintln!("apm: fault table ...");
        let rows = faults::run_all_on(options.seed, options.threads, options.realism, vehicle);
        let path = out.join("faults.jsonl");
        let mut lines = String::new();
        for r in rows.iter().flatten() {
            lines.push_str(&r.to_json().to_string());
            lines.push('\n');
        }
        std::fs::write(&path, lines).map_err(io_err(&path))?;
        rows
    } else {
        Vec::new()
    };
    let fault_wall_s = fault_start.elapsed().as_secs_f64();
    let mut text = render(&jobs, &results, &plot_files, options);
    if selection.runs("fidelity") && vehicle.is_none() {
        eprintln!("apm: fidelity section ...");
        text.push_str(&fidelity::section(out, options.seed, options.threads)?);
    }
    // The flight-envelope matrix: this run's `moves` jobs for its own
    // plant, the other plant run here.
    let mut envelope_wall_s = 0.0;
    if selection.runs(scenarios::moves::NAME) {
        let mine: Vec<apm_sim::envelope::MoveRow> = jobs
            .iter()
            .zip(&results)
            .filter(|(j, _)| j.scenario.name == scenarios::moves::NAME)
            .filter_map(|(j, d)| match (&d.outcome, j.options.motion) {
                (Ok(o), Some(m)) => Some(apm_sim::envelope::MoveRow::from_outcome(m, o)),
                _ => None,
            })
            .collect();
        let other_realism = match options.realism {
            apm_plant::Realism::Lab => apm_plant::Realism::Ideal,
            apm_plant::Realism::Ideal => apm_plant::Realism::Lab,
        };
        eprintln!(
            "apm: flight envelope ({} plant) ...",
            other_realism.as_str()
        );
        let t0 = Instant::now();
        let other =
            apm_sim::envelope::run_all_on(options.seed, options.threads, other_realism, vehicle);
        envelope_wall_s = t0.elapsed().as_secs_f64();
        let (lab, ideal) = match options.realism {
            apm_plant::Realism::Lab => (mine, other),
            apm_plant::Realism::Ideal => (other, mine),
        };
        text.push_str(&envelope::render_section(&lab, &ideal));
    }
    // No time in report.md (it is byte-identical): the fault table's goes
    // to TIMINGS_FILE.
    if selection.runs("faults") {
        text.push_str(&render_faults(&fault_rows, None));
    }
    if selection.runs("compliance") {
        text.push_str(&render_compliance_region(out)?);
    }
    let faults_not_survived = fault_rows
        .iter()
        .filter(|r| r.as_ref().map_or(true, |r| !r.survived))
        .count();
    let text = anchored(&text);
    let path = out.join("report.md");
    std::fs::write(&path, &text).map_err(io_err(&path))?;
    let path = out.join(HEADLINE_FILE);
    let headline = render_headline(&text, total, crashed, fault_rows.len(), faults_not_survived);
    std::fs::write(&path, headline).map_err(io_err(&path))?;
    let path = out.join(TIMINGS_FILE);
    let mut timings = render_timings(&results, options, wall_s);
    let _ = writeln!(
        timings,
        "\nThe fault table (`apm faults`, {} runs): {fault_wall_s:.1} s (wall clock).",
        fault_rows.len()
    );
    let _ = writeln!(
        timings,
        "\nThe flight envelope's runs on the other plant: {envelope_wall_s:.1} s (wall clock)."
    );
    std::fs::write(&path, timings).map_err(io_err(&path))?;
    Ok(Summary {
        runs: total - skipped,
        failed,
        skipped,
        crashed,
        faults_not_survived,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// The headline figures of `report.md`, for the README's front page:
/// the section "The paper's claims, checked" and the run counts.
pub const HEADLINE_FILE: &str = "headline.md";

/// The name of the mdBook anchor around a `## ` section of `report.md`
/// (`docs/` includes the sections by these names): a scenario's own name,
/// else a fixed word per section.
fn anchor_name(heading: &str) -> String {
    let h = heading.trim_start_matches('#').trim();
    if let Some(rest) = h.strip_prefix('`') {
        return rest.split('`').next().unwrap_or(rest).to_string();
    }
    let first = h.split_whitespace().next().unwrap_or("");
    match first {
        "The" => "claims",
        "Crashed" => "crashed",
        "Fidelity:" | "Fidelity" => "fidelity",
        "Flight" => "envelope",
        "Faults" => "faults",
        "Designing" => "compliance",
        _ => "section",
    }
    .to_string()
}

/// `text` with each `## ` section between mdBook's `ANCHOR` and
/// `ANCHOR_END` comments (invisible in the rendered Markdown).
pub fn anchored(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 1024);
    let mut open: Option<String> = None;
    for line in text.lines() {
        if line.starts_with("## ") {
            if let Some(name) = open.take() {
                let _ = writeln!(out, "<!-- ANCHOR_END: {name} -->\n");
            }
            let name = anchor_name(line);
            let _ = writeln!(out, "<!-- ANCHOR: {name} -->");
            open = Some(name);
        }
        out.push_str(line);
        out.push('\n');
    }
    if let Some(name) = open {
        let _ = writeln!(out, "<!-- ANCHOR_END: {name} -->");
    }
    out
}

/// `headline.md`: the claims section's list and the counts of the run.
fn render_headline(
    report: &str,
    runs: usize,
    crashed: usize,
    fault_runs: usize,
    faults_not_survived: usize,
) -> String {
    let mut s = String::new();
    let claims: Vec<&str> = report
        .lines()
        .skip_while(|l| !l.starts_with("## The paper's claims"))
        .skip(1)
        .take_while(|l| !l.starts_with("<!-- ANCHOR_END"))
        .filter(|l| l.starts_with("- "))
        .collect();
    for c in claims {
        let _ = writeln!(s, "{c}");
    }
    let _ = writeln!(
        s,
        "- {runs} closed-loop runs of every scenario × controller, {crashed} crashed (report, \"Crashed runs\"); \
         {} of {fault_runs} fault runs survived (report, \"Faults in flight\")",
        fault_runs.saturating_sub(faults_not_survived)
    );
    s
}

/// The `## Designing the compliance` section: the stable
/// region in `(K_v, k_c)` for both arms, plotted to
/// `compliance-region.png`.
fn render_compliance_region(out: &Path) -> Result<String, ReportError> {
    use apm_sim::compliance::region;
    let path = out.join("compliance-region.png");
    let plant = apm_sim::compliance::verify::verification_plant(1);
    let arms = self::region::plot_region(&path, &plant).map_err(|e| match e {
        self::region::RegionError::Plot(p) => ReportError::Plot(p),
        self::region::RegionError::Model(m) => ReportError::Io {
            path: path.display().to_string(),
            source: std::io::Error::other(m.to_string()),
        },
    })?;
    let mut s = String::new();
    let _ = writeln!(s, "\n## Designing the compliance\n");
    let _ = writeln!(
        s,
        "![stable region](compliance-region.png)\n\nPaper-compliant's law (M_v 1, B_v 10) with K_v varied; \
         `apm certify` for each point. {} The touch curve is the largest k_c at which the linear response to the wall \
         scenario's touch (0.03 m/s) keeps pushing; above it the unilateral contact opens and the tip bounces.\n",
        if arms.iter().all(region::stable_throughout) {
            "The sampled linear loop is stable for every k_c in [10, 1e6] N/m at every K_v of the grid, with either arm."
        } else {
            "The sampled linear loop is unstable somewhere on the grid (the plot's linear boundary)."
        }
    );
    let _ = writeln!(
        s,
        "| K_v [N/m] | touch keeps contact up to k_c, stiff arm [N/m] | compliant arm [N/m] |"
    );
    let _ = writeln!(s, "| --- | --- | --- |");
    for (i, k) in region::KV_GRID.iter().enumerate() {
        let f = |b: &region::Boundaries| {
            b.touch_holds_up_to[i].map_or(String::from("< 10"), |v| format!("{v:.0}"))
        };
        let _ = writeln!(s, "| {k} | {} | {} |", f(&arms[0]), f(&arms[1]));
    }
    Ok(s)
}

/// The `## Faults in flight` section of the report (also `apm faults
/// --out`'s `faults.md`): what each fault is, where it runs, the table.
///
/// `wall_s`: the table's wall-clock time, printed when given (`apm faults
/// --out`); the reproduction's report leaves it out, to stay byte-identical.
pub fn render_faults(
    rows: &[Result<faults::FaultRow, faults::FaultRunError>],
    wall_s: Option<f64>,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "## Faults in flight\n");
    let _ = writeln!(
        s,
        "`apm faults`: every fault × controller in the scenario that fits the fault, injected in the plant's sensor, servo \
         and contact models (`apm_plant::fault`), {} runs{} (the fault-free run of each controller and \
         scenario beside them; each run ends {} s after its fault, or with the scenario). `survived`: no crash, peak |p − p_d| < {} m after the fault's start, no non-finite command. \
         `recovery_s`: from the fault's start until the base is back within {} m of the fault-free run for good (— : not \
         by the end of the run, or crashed). A step whose input the controller refuses, or whose command is not finite, \
         holds the previous command (`rejected_steps`, `nonfinite_commands`). Faults and their placement:\n",
        rows.len(),
        wall_s.map_or(String::new(), |w| format!(" in {w:.1} s")),
        faults::SETTLE_S,
        faults::SURVIVAL_POSITION_ERROR_M,
        faults::RECOVERY_TOLERANCE_M
    );
    for f in faults::FaultName::ALL {
        let (sc, t) = f.placement();
        let when = if f == faults::FaultName::MagnetRelease {
            format!(
                "when the fault-free run first pulls the magnet with {} of its pull-off, per controller",
                faults::MAGNET_LOAD_FRACTION
            )
        } else {
            format!("from {t} s")
        };
        let _ = writeln!(s, "- `{}`: {} (`{sc}`, {when})", f.as_str(), f.summary());
    }
    let _ = writeln!(
        s,
        "\nThe peak error counts what the task asks too: in `wall` the setpoint lies 0.2 m behind the wall, so the \
         fault-free run's own peak is beside it. A `recovery_s` of — for `magnet-release` with a compliant base means \
         the fault-free run is still held by its magnet at the end of the run (its base yields to the pull), not that \
         the faulty one is lost."
    );
    s.push('\n');
    s.push_str(&faults::markdown(rows));
    let lost: Vec<String> = rows
        .iter()
        .flatten()
        .filter(|r| !r.survived)
        .map(|r| format!("{} / `{}`", r.controller, r.fault.as_str()))
        .collect();
    let _ = writeln!(
        s,
        "\nNot survived ({} of {}): {}.\n",
        lost.len(),
        rows.len(),
        if lost.is_empty() {
            String::from("none")
        } else {
            lost.join(", ")
        }
    );
    s
}

/// `(crashed)` after a figure from a crashed run.
fn marked(v: f64, crashed: bool) -> String {
    if crashed {
        format!("{} (crashed)", fmt_num(v))
    } else {
        fmt_num(v)
    }
}

/// The `crashed` cell of a scenario table.
fn crash_cell(o: &Outcome) -> String {
    match &o.crash {
        Some(c) => {
            let trial = if o.traces.len() > 1 || o.scenario == scenarios::tracking::NAME {
                format!(" ({})", c.trace)
            } else {
                String::new()
            };
            format!(
                "**yes**: {} at {} s{trial}",
                c.crash.cause,
                fmt_num(c.crash.time_s)
            )
        }
        None => String::from("no"),
    }
}

/// `tracking`'s per-trial figures for every controller: mean ± the 95 %
/// confidence half-width over the trials (Student t,
/// [`apm_sim::stats::MeanCi`]), mm, with the ratio to Table I.
fn trial_table(rows: &[(&Job, &Done)]) -> String {
    use apm_sim::fidelity::{TABLE_I_LABELS, TABLE_I_M};
    use apm_sim::scenarios::tracking::{TRIALS, TRIAL_METRICS};
    let mut s = format!(
        "Per trial, as Table I averages its {TRIALS} trials: mean ± 95 % confidence half-width over the trials \
         (Student t), mm, and in brackets the ratio to Table I.\n\n| controller |"
    );
    for l in TABLE_I_LABELS {
        let _ = write!(s, " {l} |");
    }
    s.push_str("\n|---|");
    for _ in TABLE_I_LABELS {
        s.push_str("---:|");
    }
    s.push_str("\n| *paper (Table I)* |");
    for v in TABLE_I_M {
        let _ = write!(s, " *{:.1}* |", v * 1e3);
    }
    s.push('\n');
    for (_, done) in rows {
        let Ok(o) = &done.outcome else { continue };
        let _ = write!(s, "| {} |", row_label(o));
        for (k, (mean, ci)) in TRIAL_METRICS.iter().enumerate() {
            match (o.metric(mean), o.metric(ci)) {
                (Some(m), Some(c)) if m.is_finite() => {
                    let _ = write!(
                        s,
                        " {:.1} ± {:.1} ({:.2}) |",
                        m * 1e3,
                        c * 1e3,
                        m / TABLE_I_M[k]
                    );
                }
                _ => s.push_str(" - |"),
            }
        }
        s.push('\n');
    }
    s.push('\n');
    s
}

fn row_label(o: &Outcome) -> String {
    if o.variant.is_empty() {
        o.controller.to_string()
    } else {
        format!("{} [{}]", o.controller, o.variant)
    }
}

fn find<'a>(
    jobs: &[Job],
    results: &'a [Done],
    scenario: &str,
    controller: &str,
    variant: &str,
) -> Option<&'a Outcome> {
    jobs.iter()
        .zip(results)
        .find_map(|(j, d)| match &d.outcome {
            Ok(o)
                if j.scenario.name == scenario
                    && o.controller == controller
                    && o.variant == variant =>
            {
                Some(o)
            }
            _ => None,
        })
}

/// The paper's qualitative claims, checked on this run where the paper's
/// controllers are registered.
fn checks(jobs: &[Job], results: &[Done]) -> Vec<String> {
    let mut v = Vec::new();
    // A crashed run's figures are no evidence for or against a claim.
    let m = |s: &str, c: &str, var: &str, k: &str| {
        find(jobs, results, s, c, var)
            .filter(|o| !o.crashed())
            .and_then(|o| o.metric(k))
    };
    if let (Some(a), Some(b)) = (
        m(
            "string-pull",
            "paper-soft",
            "",
            "steady_reference_shift_y_m",
        ),
        m(
            "string-pull",
            "paper-compliant",
            "",
            "steady_reference_shift_y_m",
        ),
    ) {
        v.push(format!(
            "string-pull: reference shift K_v 5 / K_v 25 = {} (paper fig. 6: K_v 5 visibly softer; F/K_v predicts 5)",
            fmt_num(a / b)
        ));
    }
    if let (Some(a), Some(b)) = (
        m("yaw-pull", "paper-yaw-k25", "", "steady_yaw_deflection_rad"),
        m("yaw-pull", "paper-yaw-k50", "", "steady_yaw_deflection_rad"),
    ) {
        v.push(format!(
            "yaw-pull: yaw deflection K 25 = {} rad vs K 50 = {} rad ({}; paper fig. 7: K 25 softer)",
            fmt_num(a),
            fmt_num(b),
            if a.abs() > b.abs() { "holds" } else { "does not hold" }
        ));
    }
    let w = |c: &str, arm: &str| {
        m("wall", c, &format!("arm {arm}"), "contact_x_minus_xd_m").map(f64::abs)
    };
    if let (Some(ss), Some(sc), Some(cs), Some(cc)) = (
        w("paper-stiff", "stiff"),
        w("paper-stiff", "compliant"),
        w("paper-compliant", "stiff"),
        w("paper-compliant", "compliant"),
    ) {
        let base = ss < cs && sc < cc;
        let arm = sc < ss && cc < cs;
        v.push(format!(
            "wall: |x - x_d| b_s m_s {} · b_s m_c {} · b_c m_s {} · b_c m_c {} m: stiff base closer than compliant {}; compliant arm closer than stiff {} (paper fig. 9)",
            fmt_num(ss),
            fmt_num(sc),
            fmt_num(cs),
            fmt_num(cc),
            if base { "holds" } else { "does not hold" },
            if arm { "holds" } else { "does not hold" }
        ));
    }
    if let Some(y) = m("angled-wall", "paper-yaw-shaping", "", "steady_yaw_rad") {
        let lo = m(
            "angled-wall",
            "paper-yaw-shaping",
            "K_psi 1.2",
            "steady_yaw_rad",
        );
        let hi = m(
            "angled-wall",
            "paper-yaw-shaping",
            "K_psi 3",
            "steady_yaw_rad",
        );
        v.push(format!(
            "angled-wall: steady yaw {} rad ({}°) with K_psi 1.5{}{} (paper fig. 10: ≈ +6° towards the 15° wall)",
            fmt_num(y),
            fmt_num(y.to_degrees()),
            lo.map_or(String::new(), |l| format!(", {} rad with K_psi 1.2", fmt_num(l))),
            hi.map_or(String::new(), |h| format!(", {} rad with K_psi 3", fmt_num(h))),
        ));
    }
    v
}

fn render(
    jobs: &[Job],
    results: &[Done],
    plots: &[(&str, String)],
    options: &ReproduceOptions,
) -> String {
    let mut s = String::new();
    let ok = results.iter().filter(|d| d.outcome.is_ok()).count();
    let _ = writeln!(s, "# Closed-loop reproduction of the paper's experiments\n");
    if let Some((name, v)) = &options.vehicle {
        let _ = writeln!(
            s,
            "**Vehicle: `{name}`** ({} kg, {} rotors × {} N), not the paper's 3.53 kg one: every \
             controller's configuration is derived for it and the plant is built from it \
             (`apm reproduce --vehicle`). The scenarios' setpoints, walls and arm are the paper's; \
             the paper's figures quoted below are for its own vehicle, and the fidelity section \
             (the paper's figures against its vehicle) is left out.\n",
            v.mass_kg, v.rotor_count, v.max_thrust_per_rotor_n
        );
    }
    let _ = writeln!(
        s,
        "`apm reproduce --seed {} --realism {}`: {} runs of {} scenarios × {} registered controllers. \
         Plant: `apm_plant` (rigid body eqs. 5-7 by RK4 at 1 kHz, quad-X rotors with lag and limits, PX4-style attitude/rate loop, \
         IMU and 100 Hz motion capture with noise and 10 ms latency, XH430-like torque-capped servos, tool-tip contact with eq. 8); \
         every figure the paper does not give is an assumption documented in its source. Units: SI (m, rad, N, N·m). \
         This file, the plots and the CSV files depend on the seed only (byte-identical across runs and `--threads`); \
         times and real-time factors are in [`{TIMINGS_FILE}`]({TIMINGS_FILE}).\n",
        options.seed,
        options.realism.as_str(),
        ok,
        scenarios::all()
            .iter()
            .filter(|sc| jobs.iter().any(|j| j.scenario.name == sc.name))
            .count(),
        registry::all().len(),
    );
    let checks = checks(jobs, results);
    if !checks.is_empty() {
        let _ = writeln!(s, "## The paper's claims, checked\n");
        for c in checks {
            let _ = writeln!(s, "- {c}");
        }
        s.push('\n');
    }
    let crashed: Vec<&Outcome> = results
        .iter()
        .filter_map(|d| d.outcome.as_ref().ok())
        .filter(|o| o.crashed())
        .collect();
    let _ = writeln!(s, "## Crashed runs\n");
    let _ = writeln!(
        s,
        "A run crashes when a rotor disc (12\" propellers) or the hull touches a wall or the ground, the tilt passes 90°, \
         the base leaves the 6 × 6 × 4 m arena or its state is not finite (`apm_plant::crash`); the run ends there. \
         Their figures below are marked \"(crashed)\" and no claim above uses them.\n"
    );
    if crashed.is_empty() {
        let _ = writeln!(s, "None.\n");
    }
    for o in crashed {
        let _ = writeln!(
            s,
            "- `{}` / {}: {}",
            o.scenario,
            row_label(o),
            crash_cell(o)
        );
    }
    s.push('\n');
    for sc in scenarios::all() {
        let rows: Vec<(&Job, &Done)> = jobs
            .iter()
            .zip(results)
            .filter(|(j, _)| j.scenario.name == sc.name)
            .collect();
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(s, "## `{}` ({})\n\n{}\n", sc.name, sc.figure, sc.summary);
        let _ = write!(s, "| controller | crashed |");
        for m in sc.report_metrics {
            let _ = write!(s, " {m} |");
        }
        let _ = write!(s, "\n|---|---|");
        for _ in sc.report_metrics {
            let _ = write!(s, "---:|");
        }
        s.push('\n');
        if !sc.paper_values.is_empty() {
            let _ = write!(s, "| *paper ({})* |  |", sc.figure);
            for m in sc.report_metrics {
                let v = sc
                    .paper_values
                    .iter()
                    .find(|(k, _)| k == m)
                    .map_or("", |(_, v)| *v);
                if v.is_empty() {
                    s.push_str("  |");
                } else {
                    let _ = write!(s, " *{v}* |");
                }
            }
            s.push('\n');
        }
        let mut failures = Vec::new();
        for (job, done) in &rows {
            match &done.outcome {
                Ok(o) => {
                    let _ = write!(s, "| {} | {} |", row_label(o), crash_cell(o));
                    for m in sc.report_metrics {
                        let v = o.metric(m).unwrap_or(f64::NAN);
                        let _ = write!(s, " {} |", marked(v, o.crashed()));
                    }
                    s.push('\n');
                }
                Err(e) if !done.skipped => failures.push(format!(
                    "{} [{}]: {e}",
                    job.entry.name,
                    job.options.variant_label()
                )),
                Err(_) => {}
            }
        }
        s.push('\n');
        for f in failures {
            let _ = writeln!(s, "- failed: {f}");
        }
        for (scen, file) in plots.iter().filter(|(n, _)| *n == sc.name) {
            let _ = writeln!(s, "![{scen}]({file})");
        }
        s.push('\n');
        if sc.name == scenarios::tracking::NAME {
            let _ = writeln!(
                s,
                "Table I reports its tracking error as \"MSE [cm]\", a length: it is compared here with our root-mean-square error \
                 (metres). Placement error: mean |tip - target| in y and z, 1.5-2.5 s after first contact, over the trials.\n"
            );
            s.push_str(&trial_table(&rows));
        }
    }
    let _ = writeln!(s, "Time series: `csv/<scenario>/<controller>[-variant]-<run>.csv` (20 Hz; tracking: first trial only).\n");
    s
}

/// [`TIMINGS_FILE`]: the run's wall-clock time and thread count, then the
/// simulated seconds per CPU and per wall-clock second of each controller.
fn render_timings(results: &[Done], options: &ReproduceOptions, wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Timings of `apm reproduce --seed {}`\n", options.seed);
    let _ = writeln!(
        s,
        "{} runs in {:.1} s (wall clock) on {} worker threads. Not deterministic: excluded from the byte-identical output.\n",
        results.iter().filter(|d| d.outcome.is_ok()).count(),
        wall_s,
        options.threads
    );
    let _ = writeln!(s, "## Simulation speed\n");
    let _ = writeln!(
        s,
        "Simulated seconds per second, per controller, summed over its runs: per CPU second of the simulating thread \
         (the single-thread real-time factor, insensitive to other load) and per wall-clock second ({} threads sharing the machine).\n",
        options.threads
    );
    let _ = writeln!(
        s,
        "| controller | simulated s | CPU s | real-time factor (CPU) | wall s | real-time factor (wall) |\n|---|---:|---:|---:|---:|---:|"
    );
    for e in registry::all() {
        let (mut sim, mut cpu, mut wall) = (0.0, 0.0, 0.0);
        for d in results {
            if let Ok(o) = &d.outcome {
                if o.controller == e.name {
                    sim += o.sim_s;
                    cpu += o.cpu_s;
                    wall += o.wall_s;
                }
            }
        }
        if sim > 0.0 {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} |",
                e.name,
                fmt_num(sim),
                fmt_num(cpu),
                fmt_num(sim / cpu),
                fmt_num(wall),
                fmt_num(sim / wall)
            );
        }
    }
    s
}
