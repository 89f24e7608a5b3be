//! One full `Controller::step` per registered controller (every entry of
//! `registry::all()`, so a new controller is benched without a new bench), on
//! seeded, varied near-hover inputs at the 100 Hz outer-loop step.
//!
//! Each timed call takes the next input of the pre-generated set by
//! reference (512 of them, L2-resident; drawing one is an index increment)
//! and its command is kept by reference and dropped at once; the
//! controller itself keeps its state across calls, as in flight. (An
//! earlier `iter_batched` version moved every input into the call and every
//! command into criterion's output vector, megabytes per sample: it timed
//! those copies too, about 250 ns on top of a paper step.)
//!
//! Run: `cargo bench -p apm-benches --bench controllers`; criterion writes
//! each median to `target/criterion/controller_step/<name>/new/estimates.json`.

use apm_core::kinematics::ArmPose;
use apm_core::{Measurements, Setpoint};
use apm_sim::registry::{self, BuildOptions};
use apm_sim::seeded::Rng;
use criterion::{criterion_main, Criterion};
use nalgebra::{UnitQuaternion, Vector3};
use std::hint::black_box;

/// Near-hover states and setpoints with reachable arm poses.
fn inputs(seed: u64, n: usize) -> Vec<(Measurements<f64>, Setpoint<f64>)> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0) + rng.vec(0.3), 9.81);
            m.state.velocity_world = rng.vec(0.5);
            let q = UnitQuaternion::from_euler_angles(
                rng.range(-0.2, 0.2),
                rng.range(-0.2, 0.2),
                rng.range(-1.0, 1.0),
            );
            m.state.attitude = *q.quaternion();
            m.state.angular_velocity_body = rng.vec(0.5);
            m.specific_force_body = Vector3::new(0.0, 0.0, 9.81) + rng.vec(1.5);
            let mut sp = Setpoint::hover(
                Vector3::new(0.0, 0.0, 1.0) + rng.vec(0.3),
                rng.range(-0.5, 0.5),
            );
            sp.velocity_world = rng.vec(0.3);
            sp.acceleration_world = rng.vec(0.5);
            sp.ee_desired = Some(ArmPose {
                z_e: rng.range(0.15, 0.20),
                theta_e: rng.range(-0.2, 0.2),
                psi_e: rng.range(-0.2, 0.2),
            });
            (m, sp)
        })
        .collect()
}

fn controller_step(c: &mut Criterion) {
    let set = inputs(0x5EED, 512);
    let mut group = c.benchmark_group("controller_step");
    for entry in registry::all() {
        let mut built = entry
            .build(&BuildOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", entry.name));
        let controller = built.controller.as_mut();
        for (m, sp) in set.iter().take(16) {
            let _ = controller.step(m, sp, 0.01);
        }
        let mut k = 0usize;
        group.bench_function(entry.name, |b| {
            b.iter(|| {
                k = (k + 1) % set.len();
                let (m, sp) = &set[k];
                // By reference: `black_box` of the command by value (as
                // criterion does with a routine's result) copies its
                // ~250 bytes piecewise, a third of the measured time.
                let command = controller.step(black_box(m), black_box(sp), 0.01);
                black_box(&command);
            })
        });
    }
    group.finish();
}

// In a private module, so the `pub fn` that criterion_group! generates needs
// no doc comment.
mod group {
    criterion::criterion_group!(benches, super::controller_step);
}
criterion_main!(group::benches);
