//! The arm's kinematics (Default preset): closed-form IK, Newton FK from the
//! workspace centre and warm-started from a nearby pose, the Jacobian with
//! its condition numbers, the torque map, and the 100³ = 1e6-point workspace
//! sweep of the paper's box (fig. 4).
//!
//! Inputs are 1024 seeded reachable poses of the box; each timed call takes
//! the next one in turn, so branch prediction sees varied data.
//!
//! Run: `cargo bench -p apm-benches --bench kinematics`; criterion writes
//! each median to `target/criterion/kinematics/<name>/new/estimates.json`.

use apm_core::kinematics::workspace::{self, Grid};
use apm_core::kinematics::{ArmPose, Geometry, Preset, WorkspaceBox};
use apm_sim::seeded::Rng;
use criterion::{criterion_main, Criterion};
use nalgebra::Vector3;
use std::hint::black_box;
use std::time::Duration;

/// 1024 reachable poses of the paper's box, with their servo angles.
fn inputs(g: &Geometry<f64>) -> Vec<(ArmPose<f64>, [f64; 3])> {
    let b = WorkspaceBox::<f64>::paper();
    let mut rng = Rng(0x5eed_0fa9);
    let mut out = Vec::with_capacity(1024);
    while out.len() < 1024 {
        let p = ArmPose::new(
            rng.range(b.z_min, b.z_max),
            rng.range(-b.tilt_max, b.tilt_max),
            rng.range(-b.tilt_max, b.tilt_max),
        );
        if let Ok(ik) = g.inverse(&p) {
            out.push((p, ik.servo_angles_rad));
        }
    }
    out
}

fn kinematics(c: &mut Criterion) {
    let g = Geometry::<f64>::preset(Preset::Default);
    let data = inputs(&g);
    let n = data.len();
    let mut group = c.benchmark_group("kinematics");

    let mut k = 0;
    group.bench_function("ik", |bch| {
        bch.iter(|| {
            k = (k + 1) % n;
            black_box(g.inverse(black_box(&data[k].0)))
        })
    });
    let centre = ArmPose::workspace_centre();
    group.bench_function("fk_from_centre", |bch| {
        bch.iter(|| {
            k = (k + 1) % n;
            black_box(g.forward(black_box(&data[k].1), &centre))
        })
    });
    // Warm start: the last solution of a 100 Hz loop moving the pose by
    // ~1e-3 per step.
    let warm: Vec<ArmPose<f64>> = data
        .iter()
        .map(|(p, _)| ArmPose::new(p.z_e + 5e-4, p.theta_e - 1e-3, p.psi_e + 1e-3))
        .collect();
    group.bench_function("fk_warm", |bch| {
        bch.iter(|| {
            k = (k + 1) % n;
            black_box(g.forward(black_box(&data[k].1), &warm[k]))
        })
    });
    group.bench_function("jacobian", |bch| {
        bch.iter(|| {
            k = (k + 1) % n;
            black_box(g.jacobian(black_box(&data[k].0)))
        })
    });
    let f = Vector3::new(0.0, 0.0, -2.0);
    group.bench_function("servo_torques_for_tip_force", |bch| {
        bch.iter(|| {
            k = (k + 1) % n;
            black_box(g.servo_torques_for_tip_force(black_box(&data[k].0), &f))
        })
    });
    group.finish();

    let mut group = c.benchmark_group("kinematics_sweep");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8));
    let grid = Grid::cube(100, WorkspaceBox::paper());
    group.bench_function("analyse_100x100x100", |bch| {
        bch.iter(|| black_box(workspace::analyse(&g, black_box(&grid))))
    });
    group.finish();
}

// In a private module, so the `pub fn` criterion_group! generates needs no
// doc comment.
mod group {
    criterion::criterion_group!(benches, super::kinematics);
}
criterion_main!(group::benches);
