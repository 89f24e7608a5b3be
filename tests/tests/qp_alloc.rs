//! What a QP step allocates, counted by a global allocator that wraps the
//! system one (per thread). Each controller is built, warmed up, then
//! stepped 500 times over seeded inputs that keep constraints active (so
//! every step calls the solver; `always_solve = true`).
//!
//! - the crate's own code allocates nothing per step (the skip path, the
//!   linearisation, the program update, the polish and the verification):
//!   the certified-inactive steps count zero;
//! - `qp-osqp` counts zero: OSQP's C solve does not use the Rust allocator
//!   and its Rust wrapper borrows the preallocated buffers;
//! - `qp-dense` counts zero (fixed-size arrays throughout), on the active
//!   inputs and on `apm bench-step`'s;
//! - `qp-clarabel` counts what Clarabel's `solve` still allocates per call
//!   (measured: one allocation of about 400 bytes per solve); the test
//!   prints the count and asserts it stays a small constant per step.
#![allow(unsafe_code)] // `GlobalAlloc` is an unsafe trait: the counting allocator below.

use apm_core::kinematics::ArmPose;
use apm_core::paper::PaperConfig;
use apm_core::{Controller, Measurements, Setpoint};
use apm_qp_admittance::{QpConfig, QpController};
use nalgebra::Vector3;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static BYTES: Cell<u64> = const { Cell::new(0) };
}

fn bump(bytes: usize) {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    let _ = BYTES.try_with(|c| c.set(c.get() + bytes as u64));
}

// SAFETY: every method forwards to `System` with the caller's arguments
// unchanged; the counters are const-initialised thread-local `Cell`s that
// need no allocation and have no destructor.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counts() -> (u64, u64) {
    (ALLOCATIONS.with(|c| c.get()), BYTES.with(|c| c.get()))
}

/// Inputs that keep the arm past its box and the thrust past its tilt.
fn inputs(n: usize, active: bool) -> Vec<(Measurements<f64>, Setpoint<f64>)> {
    (0..n)
        .map(|k| {
            let s = (k as f64 * 0.37).sin();
            let mut m = Measurements::at_rest(
                Vector3::new(if active { 3.0 * s } else { 0.01 * s }, 0.0, 1.0),
                9.81,
            );
            m.specific_force_body = Vector3::new(if active { 2.0 * s } else { 0.0 }, 0.0, 9.81);
            let mut sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
            sp.ee_desired = Some(if active {
                ArmPose::new(0.25, 1.0 * s, -0.9)
            } else {
                ArmPose::workspace_centre()
            });
            (m, sp)
        })
        .collect()
}

/// (allocations, bytes) per step over the inputs, after a warm-up, and
/// the number of solver calls in the counted steps.
fn per_step(c: &mut QpController, data: &[(Measurements<f64>, Setpoint<f64>)]) -> (f64, f64, u64) {
    for (m, sp) in data.iter().take(50) {
        c.step(m, sp, 0.01).unwrap();
    }
    let before_solves = c.stats().solved - c.stats().skipped;
    let (a0, b0) = counts();
    for (m, sp) in data {
        c.step(m, sp, 0.01).unwrap();
    }
    let (a1, b1) = counts();
    let solves = c.stats().solved - c.stats().skipped - before_solves;
    let n = data.len() as f64;
    ((a1 - a0) as f64 / n, (b1 - b0) as f64 / n, solves)
}

fn build(osqp: bool, always: bool) -> QpController {
    let paper = PaperConfig::compliant();
    let mut c = if osqp {
        QpConfig::osqp(paper)
    } else {
        QpConfig::clarabel(paper)
    };
    c.program.always_solve = always;
    QpController::new(c).unwrap()
}

#[test]
fn the_certified_inactive_step_allocates_nothing() {
    let data = inputs(500, false);
    for osqp in [false, true] {
        let mut c = build(osqp, false);
        let (allocs, _, solves) = per_step(&mut c, &data);
        assert_eq!(solves, 0, "the inactive inputs should not need the solver");
        assert_eq!(allocs, 0.0, "osqp = {osqp}: {allocs} allocations per step");
    }
}

#[test]
fn an_osqp_step_allocates_nothing() {
    let data = inputs(500, true);
    let mut c = build(true, true);
    let (allocs, bytes, solves) = per_step(&mut c, &data);
    assert_eq!(solves, 500);
    assert_eq!(c.stats().fallbacks, 0);
    assert_eq!(
        allocs, 0.0,
        "{allocs} allocations ({bytes} bytes) per OSQP step"
    );
}

#[test]
fn a_clarabel_step_allocates_a_small_constant() {
    let data = inputs(500, true);
    let mut c = build(false, true);
    let (allocs, bytes, solves) = per_step(&mut c, &data);
    assert_eq!(solves, 500);
    assert_eq!(c.stats().fallbacks, 0);
    eprintln!("Clarabel: {allocs} allocations, {bytes} bytes per step (every step solves)");
    assert!(
        allocs > 0.0,
        "Clarabel stopped allocating: update the crate docs"
    );
    assert!(
        allocs <= 64.0 && bytes <= 16384.0,
        "{allocs} allocations, {bytes} bytes per step"
    );
}

#[test]
fn a_dense_step_allocates_nothing() {
    let mut cfg = QpConfig::dense(PaperConfig::compliant());
    cfg.program.always_solve = true;
    let mut c = QpController::new(cfg).unwrap();
    let data = inputs(500, true);
    let (allocs, bytes, solves) = per_step(&mut c, &data);
    assert_eq!(solves, 500);
    assert_eq!(c.stats().fallbacks, 0);
    assert_eq!(
        allocs, 0.0,
        "{allocs} allocations ({bytes} bytes) per dense step"
    );
    // And on bench-step's inputs, with the default configuration.
    let mut c = QpController::new(QpConfig::dense(PaperConfig::compliant())).unwrap();
    let data: Vec<_> = apm_benches::cli::control::varied_inputs();
    let (allocs, bytes, solves) = per_step(&mut c, &data);
    assert!(solves > 500, "{solves} solves");
    assert_eq!(
        allocs, 0.0,
        "{allocs} allocations ({bytes} bytes) per dense step"
    );
}
