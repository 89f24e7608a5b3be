//! `apm`: the command-line front end. Each subcommand is one variant of
//! [`Cmd`] dispatching to a function of an `apm_benches` module; adding one
//! is a variant, its `clap::Args` struct in the library, and one match arm in
//! [`run`]. Numbers go to stdout, progress to stderr; exit status 0 on
//! success, 2 on bad input (one-line reason on stderr), 1 on I/O failure.

use apm_benches::cli::compliance::{self, AllocateArgs, CertifyArgs};
use apm_benches::cli::control::{self, BenchArgs, ControllerArgs};
use apm_benches::cli::fly::{self, FlyArgs};
use apm_benches::cli::kinematics::{self, FkArgs, IkArgs, WorkspaceArgs};
use apm_benches::cli::scenario::{self, FaultsArgs, ReproduceArgs, ScenarioArgs};
use apm_benches::cli::sitl::{self, SitlArgs};
use apm_benches::cli::soak::SoakArgs;
use apm_benches::hil::vehicle::{self, VehicleArgs};
use apm_sim::soak;
use clap::{Parser, Subcommand};
use std::alloc::{GlobalAlloc, Layout, System};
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

/// Controllers, kinematics and experiments of the aerial parallel
/// manipulator with shared compliance.
#[derive(Parser, Debug)]
#[command(name = "apm", version)]
struct Cli {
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
        Cmd::Config(args) => control::config(&args).map_err(Failure::from)?,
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
                print!(
                    "{}",
                    apm_benches::cli::bench_table::markdown(&rows, firmware.as_ref())
                );
            } else {
                control::print_bench(&rows, args.json);
            }
        }
        Cmd::Fly(args) => fly::fly(&args, &mut out)?,
        Cmd::Vehicle(args) => vehicle::vehicle(&args, &mut out)?,
        Cmd::Sitl(args) => sitl::sitl(&args, &mut out).map_err(|e| Failure {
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

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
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
            // clap's message spans several lines (usage, tip): keep the first.
            // A first line ending in ':' ("required arguments were not
            // provided:") is joined with the next, which names them.
            let text = e.render().to_string();
            let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
            let first = lines.next().unwrap_or("bad arguments");
            let line = match (first.ends_with(':'), lines.next()) {
                (true, Some(next)) => format!("{first} {next}"),
                _ => first.to_string(),
            };
            eprintln!("apm: {}", line.trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    match run(cli.cmd) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("apm: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}
