//! `apm`: the command-line front end. Each subcommand is one variant of
//! [`Cmd`] dispatching to a function of an `apm_benches` module; adding one
//! is a variant, its `clap::Args` struct in the library, and one match arm in
//! [`run`]. Numbers go to stdout, progress to stderr; the exit statuses
//! are [`EXIT_STATUSES`] (`apm --help` prints them).
//!
//! A reader that closes stdout early (`apm list | head -1`) ends the
//! program as it ends coreutils: by SIGPIPE, quietly (status 141 in a
//! shell), not with a message. Not `apm fly`, `apm vehicle` or `apm sitl`:
//! a closed log reader must not kill a flight mid-air, so they keep Rust's
//! default (SIGPIPE ignored, the write fails, the command says so).

use apm_benches::cli::compliance::{self, AllocateArgs, CertifyArgs};
use apm_benches::cli::control::{self, BenchArgs, ControllerArgs};
use apm_benches::cli::fly::{self, FlyArgs};
use apm_benches::cli::kinematics::{self, FkArgs, IkArgs, WorkspaceArgs};
use apm_benches::cli::scenario::{self, FaultsArgs, ReproduceArgs, ScenarioArgs};
use apm_benches::cli::sitl::{self, SitlArgs};
use apm_benches::cli::soak::SoakArgs;
use apm_benches::cli::sweep::{self, SweepArgs};
use apm_benches::hil::vehicle::{self, VehicleArgs};
use apm_sim::soak;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::alloc::{GlobalAlloc, Layout, System};
use std::ffi::OsString;
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};

/// Counts heap allocations so `apm bench-step` can report them per step.
struct CountingAllocator;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: defers to the system allocator; only adds a relaxed counter.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// The exit statuses of every command, as `apm --help` prints them.
const EXIT_STATUSES: &str = "\
Exit status:
  0  success
  1  the run failed, or a check fell short (I/O, a failed scenario, a missed target)
  2  usage or input error (arguments, configuration, vehicle or frame files)
  3  the vehicle or the link failed (fly, vehicle, sitl)
  141 (in a shell) stdout closed by its reader: SIGPIPE, no message
With --json, an error is one JSON object on stderr: {\"error\": \"...\", \"exit_status\": N}";

/// Controllers, kinematics and experiments of the aerial parallel
/// manipulator with shared compliance.
#[derive(Parser, Debug)]
#[command(name = "apm", version, after_help = EXIT_STATUSES)]
struct Cli {
    /// No progress bar (it is drawn only when stderr is a terminal and
    /// `CI` is unset).
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

/// The subcommands.
#[derive(Subcommand, Debug)]
enum Cmd {
    /// Servo angles (rad) and parasitic x_e for an arm pose.
    Ik(IkArgs),
    /// The arm pose for three servo angles (Newton from the workspace centre).
    Fk(FkArgs),
    /// Reachable grid of the paper's box: CSV, PNG plots, figures (fig. 4).
    Workspace(WorkspaceArgs),
    /// Presets (and, as they are added, scenarios and controllers).
    List,
    /// One of the paper's experiments in closed loop for one controller.
    Scenario(ScenarioArgs),
    /// Every scenario for every controller: report.md, CSV, PNG plots
    /// (byte-identical for a seed) and timings.md (not).
    Reproduce(ReproduceArgs),
    /// Every fault of the plant's catalogue for every controller: the fault table.
    Faults(FaultsArgs),
    /// One scenario over controllers × a grid of configuration values ×
    /// seeds, checked before it runs: one Parquet row per run.
    Sweep(SweepArgs),
    /// The full effective configuration of a controller, as TOML.
    Config(ControllerArgs),
    /// JSON-lines frames on stdin to JSON-lines commands on stdout.
    Step(ControllerArgs),
    /// In-process median and p99 ns per step of every registered controller.
    BenchStep(BenchArgs),
    /// Hours of alternating contact and free flight with noise, checked as
    /// they run: finite values, the admittance reference back within 1 mm
    /// after each free phase, flat resident memory.
    Soak(SoakArgs),
    /// A controller against an autopilot over MAVLink (PX4 offboard).
    Fly(FlyArgs),
    /// The plant served as a PX4-like MAVLink vehicle, in real time.
    Vehicle(VehicleArgs),
    /// Every controller flown by `apm fly` against PX4 SITL (SIH) from the
    /// ground: hover, a 1 m step, a 2 m descent and a 90° yaw step, with
    /// the figures against their targets.
    Sitl(SitlArgs),
    /// Stability certificate of a controller's shared compliance against a
    /// surface: eigenvalues of the sampled loop, the stable k_c range.
    Certify(CertifyArgs),
    /// K_v and the servo caps for a tool-tip stiffness (closed form), with
    /// the certificate of the result.
    Allocate(AllocateArgs),
    /// Shell completions on stdout (`apm completions bash >
    /// /etc/bash_completion.d/apm`).
    Completions(CompletionsArgs),
    /// The manual page, roff, on stdout (`apm man > apm.1; man ./apm.1`).
    Man,
}

/// `apm completions`.
#[derive(clap::Args, Debug)]
struct CompletionsArgs {
    /// The shell.
    #[arg(value_enum)]
    shell: clap_complete::Shell,
}

/// A failed command: exit status and a one-line reason.
struct Failure {
    code: u8,
    message: String,
}

impl From<kinematics::KinCliError> for Failure {
    fn from(e: kinematics::KinCliError) -> Self {
        Self {
            code: e.exit_code(),
            message: e.to_string(),
        }
    }
}

impl From<control::CliError> for Failure {
    fn from(e: control::CliError) -> Self {
        let code = if matches!(e, control::CliError::Io(_)) {
            1
        } else {
            2
        };
        Self {
            code,
            message: e.to_string(),
        }
    }
}

impl From<fly::FlyError> for Failure {
    fn from(e: fly::FlyError) -> Self {
        Self {
            code: e.exit_code(),
            message: e.to_string(),
        }
    }
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Self {
            code: 1,
            message: format!("stdout: {e}"),
        }
    }
}

fn run(cmd: Cmd) -> Result<(), Failure> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match cmd {
        Cmd::Ik(args) => kinematics::ik(&args, &mut out)?,
        Cmd::Fk(args) => kinematics::fk(&args, &mut out)?,
        Cmd::Workspace(args) => kinematics::workspace(&args, &mut out)?,
        Cmd::List => kinematics::list(&scenario::list_sections(), &mut out)?,
        Cmd::Scenario(args) => scenario::scenario(&args, &mut out).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
        Cmd::Config(args) => control::config(&args, &mut out).map_err(Failure::from)?,
        Cmd::Step(args) => {
            control::step(&args, std::io::stdin().lock(), &mut out).map_err(Failure::from)?
        }
        Cmd::BenchStep(args) => {
            // The firmware's output is read first: a bad file fails before
            // the minutes of timing.
            let firmware = args
                .firmware
                .as_deref()
                .map(apm_benches::cli::bench_table::read_firmware)
                .transpose()
                .map_err(Failure::from)?;
            let rows = control::bench_step(&args, &|| ALLOCATIONS.load(Ordering::Relaxed))
                .map_err(Failure::from)?;
            if args.markdown {
                use std::io::Write as _;
                write!(
                    out,
                    "{}",
                    apm_benches::cli::bench_table::markdown(&rows, firmware.as_ref())
                )?;
                out.flush()?;
            } else {
                control::print_bench(&rows, args.json, &mut out)?;
            }
        }
        Cmd::Fly(args) => fly::fly(&args, &mut out)?,
        Cmd::Vehicle(args) => vehicle::vehicle(&args, &mut out)?,
        Cmd::Sitl(args) => sitl::sitl(&args, &mut out).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
        Cmd::Sweep(args) => sweep::sweep(&args, &mut out).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
        Cmd::Reproduce(args) => scenario::reproduce(&args).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
        Cmd::Soak(args) => {
            soak::run(
                &(&args).into(),
                &|| ALLOCATIONS.load(Ordering::Relaxed),
                &mut out,
            )
            .map_err(|e| Failure {
                code: e.exit_code(),
                message: e.to_string(),
            })?;
        }
        Cmd::Certify(args) => compliance::certify(&args, &mut out).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
        Cmd::Completions(args) => {
            use std::io::Write as _;
            // Into memory first: clap_complete panics on a failed write.
            let mut script = Vec::new();
            clap_complete::generate(args.shell, &mut Cli::command(), "apm", &mut script);
            out.write_all(&script)?;
            out.flush()?;
        }
        Cmd::Man => {
            use std::io::Write as _;
            clap_mangen::Man::new(Cli::command()).render(&mut out)?;
            out.flush()?;
        }
        Cmd::Allocate(args) => compliance::allocate_cmd(&args, &mut out).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
        Cmd::Faults(args) => scenario::faults(&args, &mut out).map_err(|e| Failure {
            code: e.exit_code(),
            message: e.to_string(),
        })?,
    }
    Ok(())
}

/// SIGPIPE's action: the default (end the process) or ignored (Rust's
/// start-up setting: writes to a closed pipe fail with `BrokenPipe`).
#[cfg(unix)]
fn sigpipe(default: bool) {
    let action = if default {
        libc::SIG_DFL
    } else {
        libc::SIG_IGN
    };
    // SAFETY: `signal` with SIG_DFL or SIG_IGN installs no handler code;
    // it is called before any thread is started (and again right after
    // parsing, still on the only thread).
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, action);
    }
}

#[cfg(not(unix))]
fn sigpipe(_default: bool) {}

/// Whether `token` is a negative number: `-1`, `-0.5`, `-1e-3`, `-inf`.
fn is_negative_number(token: &str) -> bool {
    token.starts_with('-') && token.len() > 1 && token.parse::<f64>().is_ok()
}

/// `argv` with each negative number that follows a long option taking a
/// value joined to it (`--theta-e -1e-3` → `--theta-e=-1e-3`), so that it
/// is read as the value, not as flags: clap's own `allow_negative_numbers`
/// takes `-0.5` but not `-1e-3`. A value that cannot be negative is then
/// refused by its parser, naming the flag (`invalid value '-1' for '--seed
/// <SEED>'`). Only the options of the subcommand named are looked up.
fn join_negative_values(cmd: &clap::Command, argv: Vec<OsString>) -> Vec<OsString> {
    let sub = argv
        .iter()
        .skip(1)
        .find_map(|a| a.to_str().and_then(|a| cmd.find_subcommand(a)));
    let Some(sub) = sub else { return argv };
    let takes_value = |long: &str| {
        sub.get_arguments()
            .any(|a| a.get_long() == Some(long) && a.get_action().takes_values())
    };
    let mut out = Vec::with_capacity(argv.len());
    let mut tokens = argv.into_iter().peekable();
    while let Some(token) = tokens.next() {
        let option = token
            .to_str()
            .and_then(|t| t.strip_prefix("--"))
            .filter(|long| !long.contains('=') && takes_value(long))
            .map(str::to_owned);
        let negative = tokens
            .peek()
            .and_then(|v| v.to_str())
            .is_some_and(is_negative_number);
        match option {
            Some(long) if negative => {
                let value = tokens.next().unwrap_or_default();
                let mut joined = OsString::from(format!("--{long}="));
                joined.push(value);
                out.push(joined);
            }
            _ => out.push(token),
        }
    }
    out
}

/// clap's error as the CLI prints it: the first line `apm: error: …`
/// standing alone (a first line ending in ':', "required arguments were
/// not provided:", joined with the next, which names them), then clap's
/// own hints ("tip: …", "did you mean …") and usage line as it renders
/// them.
fn usage_error(e: &clap::Error) -> String {
    let text = e.render().to_string();
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let first = lines.next().map(str::trim).unwrap_or("bad arguments");
    let first = first.trim_start_matches("error: ");
    let mut out = if first.ends_with(':') {
        match lines.next() {
            Some(next) => format!("apm: error: {first} {}", next.trim()),
            None => format!("apm: error: {first}"),
        }
    } else {
        format!("apm: error: {first}")
    };
    out.push('\n');
    for l in lines.filter(|l| !l.trim_start().starts_with("For more information")) {
        out.push_str(l);
        out.push('\n');
    }
    out
}

/// clap's first line, as [`usage_error`] prints it without `apm: error: `.
fn first_line(e: &clap::Error) -> String {
    let text = usage_error(e);
    let first = text.lines().next().unwrap_or("");
    first.trim_start_matches("apm: error: ").to_string()
}

/// An error as `--json` prints it on stderr: one object, one line:
/// `{"error": message, "exit_status": code}`.
fn json_error(message: &str, code: u8) -> String {
    serde_json::json!({"error": message, "exit_status": code}).to_string()
}

fn main() -> ExitCode {
    sigpipe(true);
    let cmd = Cli::command();
    let argv = join_negative_values(&cmd, std::env::args_os().collect());
    // `--json` anywhere: errors are JSON too (checked on the raw words, so
    // that a usage error, which has no parsed command, is one as well).
    let json = argv.iter().any(|a| a == "--json");
    let parsed = cmd
        .try_get_matches_from(argv)
        .and_then(|m| Cli::from_arg_matches(&m));
    let cli = match parsed {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                print!("{e}");
                return ExitCode::SUCCESS;
            }
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                eprint!("{e}");
                return ExitCode::from(2);
            }
            if json {
                eprintln!("{}", json_error(&first_line(&e), 2));
            } else {
                eprint!("{}", usage_error(&e));
            }
            return ExitCode::from(2);
        }
    };
    apm_benches::progress::set_quiet(cli.quiet);
    if matches!(cli.cmd, Cmd::Fly(_) | Cmd::Vehicle(_) | Cmd::Sitl(_)) {
        sigpipe(false);
    }
    match run(cli.cmd) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            if json {
                eprintln!("{}", json_error(&f.message, f.code));
            } else {
                eprintln!("apm: error: {}", f.message);
            }
            ExitCode::from(f.code)
        }
    }
}
