//! # apm-firmware
//!
//! Every `no_std` controller of the `apm` registry
//! ([`apm_replay::controllers::NAMES`]: the paper's seven modes, the
//! constrained controller with the dense solver, `qp-dense`
//! ([`apm_qp_admittance::embedded`]), and the three baselines) in `f32` on a Cortex-M4F
//! (`thumbv7em-none-eabihf`), replaying the fixed frame sequence of
//! [`apm_replay::frames`] and printing every command over semihosting
//! ([`apm_replay::record`]), with the instructions and stack each step
//! took (and, for `qp-dense`, its solver's iterations and active sets),
//! and the program's stack peak. Run under QEMU's
//! `mps2-an386` by `scripts/firmware-check`, which compares the commands
//! with the host's `f64` run.
//!
//! Exit status (semihosting `SYS_EXIT`, QEMU's own exit code): success
//! after the `done` line; failure on a configuration error, an output
//! error, a panic or a fault, each printed first. A rejected step is not a
//! failure: it is printed as such.
#![no_std]
#![no_main]

mod counter;
mod output;
mod stack;

use apm_core::{Command, Controller, StepError};
use apm_qp_admittance::embedded::EmbeddedConfigError;
#[cfg(feature = "qp-dense")]
use apm_qp_admittance::embedded::EmbeddedQp;
use apm_replay::controllers::{self, PaperMode, FORCE_PI, LEE_SE3, PX4, QP_DENSE};
use apm_replay::frames::{fingerprint, frames, Frame, FRAME_COUNT};
use apm_replay::record::Metrics;
#[cfg(feature = "qp-dense")]
use apm_replay::record::SolveRecord;
use core::fmt::{self, Write};
use core::hint::black_box;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hio};
use counter::{nop_block, InstructionCounter, NOP_BLOCK_LEN};
use output::{Output, OutputError};

#[entry]
fn main() -> ! {
    let status = match run() {
        Ok(()) => debug::EXIT_SUCCESS,
        Err(failure) => {
            report(format_args!("error {failure}"));
            debug::EXIT_FAILURE
        }
    };
    exit(status)
}

/// Why the run stopped before `done`.
enum Failure {
    /// The core peripherals were already taken.
    Peripherals,
    /// A paper mode's configuration was refused.
    Paper(&'static str, apm_core::paper::PaperConfigError<f32>),
    /// A baseline's configuration was refused.
    Baseline(&'static str, apm_baselines::ConfigError<f32>),
    /// qp-dense's configuration was refused.
    #[cfg_attr(not(feature = "qp-dense"), allow(dead_code))]
    QpDense(EmbeddedConfigError<f32>),
    /// Semihosting output failed.
    Output(OutputError),
}

impl From<OutputError> for Failure {
    fn from(e: OutputError) -> Self {
        Failure::Output(e)
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Failure::Peripherals => f.write_str("core peripherals already taken"),
            Failure::Paper(name, e) => write!(f, "{name} configuration: {e}"),
            Failure::Baseline(name, e) => write!(f, "{name} configuration: {e}"),
            Failure::QpDense(e) => write!(f, "{QP_DENSE} configuration: {e}"),
            Failure::Output(e) => write!(f, "output: {e}"),
        }
    }
}

fn run() -> Result<(), Failure> {
    let core = cortex_m::Peripherals::take().ok_or(Failure::Peripherals)?;
    let counter = InstructionCounter::start(core.SYST);
    let mut out = Output::open()?;
    out.line(format_args!("frames {FRAME_COUNT} {:08x}", fingerprint()))?;
    let (nops, ()) = counter.count(nop_block);
    out.line(format_args!("counter {nops} {NOP_BLOCK_LEN}"))?;

    // The controllers one after the other, as the registry lists them,
    // each built and flown in a call of its own ([`fly`]); the stack peak
    // covers each build and each step.
    let mut peak = 0;
    for mode in PaperMode::ALL {
        let name = mode.name();
        let flown = fly(
            &mut out,
            &counter,
            name,
            || mode.controller::<f32>(),
            |e| Failure::Paper(name, e),
            nothing,
        )?;
        peak = peak.max(flown);
    }
    #[cfg(feature = "qp-dense")]
    {
        let flown = fly(
            &mut out,
            &counter,
            QP_DENSE,
            controllers::qp_dense::<f32>,
            Failure::QpDense,
            solve_line,
        )?;
        peak = peak.max(flown);
    }
    let baselines = [
        fly(
            &mut out,
            &counter,
            PX4,
            controllers::px4::<f32>,
            |e| Failure::Baseline(PX4, e),
            nothing,
        )?,
        fly(
            &mut out,
            &counter,
            LEE_SE3,
            controllers::lee_se3::<f32>,
            |e| Failure::Baseline(LEE_SE3, e),
            nothing,
        )?,
        fly(
            &mut out,
            &counter,
            FORCE_PI,
            controllers::force_pi::<f32>,
            |e| Failure::Baseline(FORCE_PI, e),
            nothing,
        )?,
    ];
    peak = baselines.into_iter().fold(peak, u32::max);

    out.line(format_args!("stack {peak}"))?;
    out.line(format_args!("done"))?;
    Ok(())
}

/// Builds a controller and steps it through every frame ([`replay`]);
/// returns the deepest the stack went, from its top. Kept out of line so
/// that the controller, and the step's locals inlined with it, live in
/// this call's frame only: the program's stack peak is then that of its
/// deepest controller, as in a flight stack that runs one, not the sum of
/// all of them in `run`'s frame.
#[inline(never)]
fn fly<C: Controller<f32>, E>(
    out: &mut Output,
    counter: &InstructionCounter,
    name: &'static str,
    build: impl FnOnce() -> Result<C, E>,
    refused: impl FnOnce(E) -> Failure,
    after: impl FnMut(&mut Output, &C, usize) -> Result<(), OutputError>,
) -> Result<u32, Failure> {
    let mut peak = 0;
    let mut controller = built(&mut peak, build).map_err(refused)?;
    Ok(peak.max(replay(out, counter, name, &mut controller, after)?))
}

/// Steps `controller` through every frame, printing each outcome with the
/// instructions and stack the step took, then whatever `after` prints of
/// the controller; returns the deepest the stack went, from its top, over
/// the steps and their output.
fn replay<C: Controller<f32>>(
    out: &mut Output,
    counter: &InstructionCounter,
    name: &str,
    controller: &mut C,
    mut after: impl FnMut(&mut Output, &C, usize) -> Result<(), OutputError>,
) -> Result<u32, OutputError> {
    out.line(format_args!(
        "controller {name} {}",
        core::mem::size_of::<C>()
    ))?;
    let mut peak = 0;
    for (index, frame) in frames().enumerate() {
        let sp = cortex_m::register::msp::read();
        let painted = stack::paint(sp);
        let (instructions, outcome) =
            counter.count(|| black_box(step(black_box(&mut *controller), black_box(&frame))));
        let metrics = Metrics {
            instructions: Some(instructions),
            stack_bytes: Some(painted.used_bytes()),
        };
        out.step(name, index, metrics, &outcome)?;
        if outcome.is_ok() {
            after(out, controller, index)?;
        }
        peak = peak.max(stack::depth_of(sp) + painted.used_bytes());
    }
    Ok(peak)
}

/// The result of `build`, raising `peak` to the deepest the stack went,
/// from its top, while it ran.
fn built<R>(peak: &mut u32, build: impl FnOnce() -> R) -> R {
    let sp = cortex_m::register::msp::read();
    let painted = stack::paint(sp);
    let result = black_box(build());
    *peak = (*peak).max(stack::depth_of(sp) + painted.used_bytes());
    result
}

/// Prints nothing after a step.
fn nothing<C>(_: &mut Output, _: &C, _: usize) -> Result<(), OutputError> {
    Ok(())
}

/// The `solve` line of an accepted qp-dense step.
#[cfg(feature = "qp-dense")]
fn solve_line(out: &mut Output, qp: &EmbeddedQp<f32>, frame: usize) -> Result<(), OutputError> {
    let t = qp.last_trace();
    out.solve(&SolveRecord {
        controller: QP_DENSE,
        frame,
        iterations: t.iterations,
        active: t.active,
        arm_rows: t.arm_active_mask(),
    })
}

/// One control step, kept out of line so that the count and the stack
/// depth are those of a call a flight stack would make.
#[inline(never)]
fn step<C: Controller<f32>>(
    controller: &mut C,
    frame: &Frame<f32>,
) -> Result<Command<f32>, StepError<f32>> {
    controller.step(&frame.measurements, &frame.setpoint, frame.dt_s)
}

/// Prints one line to the host, if it listens (used on the failure paths,
/// which have nothing better to do with an error).
fn report(args: fmt::Arguments<'_>) {
    if let Ok(mut stdout) = hio::hstdout() {
        let _ = stdout.write_fmt(args);
        let _ = stdout.write_str("\n");
    }
}

fn exit(status: debug::ExitStatus) -> ! {
    debug::exit(status);
    // Under a debugger that ignores SYS_EXIT, stay here.
    loop {
        cortex_m::asm::wfi();
    }
}

/// A panic cannot happen by design (every step's error is a value); if one
/// does, it is printed and the run fails, so CI notices.
#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    report(format_args!("panic {info}"));
    exit(debug::EXIT_FAILURE)
}

/// A fault is printed with the faulting address and fails the run.
#[allow(unsafe_code)]
#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    report(format_args!("hard fault at pc {:#010x}", frame.pc()));
    exit(debug::EXIT_FAILURE)
}

/// No interrupt is enabled; one that fires anyway fails the run.
#[allow(unsafe_code)]
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    report(format_args!("unexpected exception {irqn}"));
    exit(debug::EXIT_FAILURE)
}
