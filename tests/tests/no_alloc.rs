//! `Controller::step` allocates nothing, for every controller in the
//! registry (a new entry is covered without a new test).
//!
//! A counting global allocator (per thread, so the test harness's own
//! threads do not interfere) wraps the system allocator. Each controller is
//! built, warmed up for a few steps, then stepped 1000 times over seeded,
//! varied inputs (including bad ones, whose error path must not allocate
//! either), prepared before counting. Entries of family `"qp"` are reported,
//! not asserted (Clarabel allocates a little inside its solve); every other
//! family must count zero.
#![allow(unsafe_code)] // `GlobalAlloc` is an unsafe trait: the counting allocator below.

use apm_core::kinematics::ArmPose;
use apm_core::{Measurements, Setpoint};
use apm_sim::registry::{self, BuildOptions};
use apm_sim::seeded::Rng;
use nalgebra::{UnitQuaternion, Vector3};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn bump() {
    // `try_with`: never panics, even while the thread is being torn down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments
// unchanged; the counter is a const-initialised thread-local `Cell` that
// needs no allocation and has no destructor.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

/// Varied near-hover inputs: offsets, velocities, tilts, accelerometer
/// readings with contact-like forces, arm poses inside and outside the
/// workspace, and every so often a bad one.
fn inputs(seed: u64, n: usize) -> Vec<(Measurements<f64>, Setpoint<f64>, f64)> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|k| {
            let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0) + rng.vec(0.5), 9.81);
            m.state.velocity_world = rng.vec(0.8);
            let q = UnitQuaternion::from_euler_angles(
                rng.range(-0.3, 0.3),
                rng.range(-0.3, 0.3),
                rng.range(-3.0, 3.0),
            );
            m.state.attitude = *q.quaternion();
            m.state.angular_velocity_body = rng.vec(1.0);
            m.specific_force_body = Vector3::new(0.0, 0.0, 9.81) + rng.vec(2.5);
            if k % 3 == 0 {
                m.servo_torques_nm = Some([
                    rng.range(-0.1, 0.1),
                    rng.range(-0.1, 0.1),
                    rng.range(-0.1, 0.1),
                ]);
            }
            let mut sp = Setpoint::hover(
                Vector3::new(0.0, 0.0, 1.0) + rng.vec(1.0),
                rng.range(-3.0, 3.0),
            );
            sp.velocity_world = rng.vec(0.5);
            sp.acceleration_world = rng.vec(1.0);
            if k % 4 == 0 {
                sp.ee_desired = Some(ArmPose {
                    z_e: rng.range(0.10, 0.25),
                    theta_e: rng.range(-0.9, 0.9),
                    psi_e: rng.range(-0.9, 0.9),
                });
            }
            let mut dt = 0.01;
            match k % 97 {
                13 => m.state.velocity_world.y = f64::NAN,
                29 => m.state.attitude.coords *= 1.2,
                41 => dt = 0.0,
                57 => sp.position_world.x = f64::INFINITY,
                _ => {}
            }
            (m, sp, dt)
        })
        .collect()
}

#[test]
fn step_allocates_nothing_for_every_registered_controller() {
    let entries = registry::all();
    assert!(
        entries.iter().any(|e| e.family == "paper")
            && entries.iter().any(|e| e.family == "baseline")
    );
    let warm = inputs(1, 5);
    let run = inputs(2, 1000);
    let mut failures = Vec::new();
    for entry in entries {
        let mut built = entry
            .build(&BuildOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", entry.name));
        let controller = built.controller.as_mut();
        for (m, sp, dt) in &warm {
            let _ = controller.step(m, sp, *dt);
        }
        let mut ok_steps = 0u32;
        let before = allocations();
        for (m, sp, dt) in &run {
            if std::hint::black_box(controller.step(m, sp, *dt)).is_ok() {
                ok_steps += 1;
            }
        }
        let counted = allocations() - before;
        assert!(
            ok_steps >= 900,
            "{}: only {ok_steps} of 1000 steps succeeded",
            entry.name
        );
        if entry.family == "qp" {
            eprintln!("{} (qp): {counted} allocations over 1000 steps", entry.name);
        } else if counted != 0 {
            failures.push(format!("{}: {counted} allocations", entry.name));
        }
    }
    assert!(failures.is_empty(), "step allocated: {failures:?}");
}

#[test]
fn the_counter_counts() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(allocations() > before);
    drop(v);
}
