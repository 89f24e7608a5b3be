//! The constrained controllers against the paper's, in one run:
//! `paper-compliant`, `qp-clarabel`, `qp-osqp` and `qp-dense`, each on two seeded input
//! sets at the 100 Hz step:
//!
//! - `inactive`: near-hover states with the arm held at its pose, where no
//!   constraint binds (the QP controllers certify the nominal point and skip
//!   the solver, `always_solve = false`), and the same with
//!   `always_solve = true` (a solve every step);
//! - `active`: the arm asked past its box and rate, large position errors
//!   (tilt and magnitude limits), tip loads beyond the torque caps (a solve
//!   every step, A changing every step).
//!
//! Criterion times each; a closing table prints the median µs per step of
//! every controller and its ratio to `paper-compliant`, from a plain timing
//! loop in the same process. Run: `cargo bench -p apm-benches --bench qp`.

use apm_core::kinematics::ArmPose;
use apm_core::paper::PaperConfig;
use apm_core::{Measurements, Setpoint};
use apm_qp_admittance::{QpConfig, QpController};
use apm_sim::registry::{self, BoxedController, BuildOptions};
use apm_sim::seeded::Rng;
use criterion::{BatchSize, Criterion};
use nalgebra::{UnitQuaternion, Vector3};
use std::hint::black_box;
use std::time::Instant;

type Input = (Measurements<f64>, Setpoint<f64>);

fn inputs(seed: u64, n: usize, active: bool) -> Vec<Input> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let spread = if active { 3.0 } else { 0.1 };
            let mut m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0) + rng.vec(spread), 9.81);
            m.state.velocity_world = rng.vec(if active { 1.5 } else { 0.1 });
            let q = UnitQuaternion::from_euler_angles(
                rng.range(-0.1, 0.1),
                rng.range(-0.1, 0.1),
                rng.range(-1.0, 1.0),
            );
            m.state.attitude = *q.quaternion();
            // Specific force: hover plus an external force (N / 3.53 kg).
            m.specific_force_body =
                Vector3::new(0.0, 0.0, 9.81) + rng.vec(if active { 4.0 } else { 0.05 });
            let mut sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
            sp.ee_desired = Some(if active {
                ArmPose {
                    z_e: rng.range(0.10, 0.25),
                    theta_e: rng.range(-1.2, 1.2),
                    psi_e: rng.range(-1.2, 1.2),
                }
            } else {
                ArmPose::workspace_centre()
            });
            (m, sp)
        })
        .collect()
}

fn build(name: &str, always_solve: bool) -> BoxedController {
    if always_solve && name.starts_with("qp-") {
        let paper = PaperConfig::compliant();
        let mut c = match name {
            "qp-osqp" => QpConfig::osqp(paper),
            "qp-dense" => QpConfig::dense(paper),
            _ => QpConfig::clarabel(paper),
        };
        c.program.always_solve = true;
        return Box::new(QpController::new(c).expect("valid"));
    }
    registry::find(name)
        .expect("registered")
        .build(&BuildOptions::default())
        .expect("builds")
        .controller
}

const NAMES: [&str; 4] = ["paper-compliant", "qp-clarabel", "qp-osqp", "qp-dense"];
const SETS: [(&str, bool, bool); 3] = [
    ("inactive", false, false),
    ("inactive-always-solve", false, true),
    ("active", true, true),
];

fn criterion_benches(c: &mut Criterion) {
    for (set, active, always) in SETS {
        let data = inputs(7, 512, active);
        let mut group = c.benchmark_group(format!("qp_step/{set}"));
        for name in NAMES {
            let mut ctrl = build(name, always);
            let mut k = 0usize;
            group.bench_function(name, |b| {
                b.iter_batched(
                    || {
                        k = (k + 1) % data.len();
                        data[k]
                    },
                    |(m, sp)| black_box(ctrl.step(&m, &sp, 0.01)),
                    BatchSize::SmallInput,
                )
            });
        }
        group.finish();
    }
}

/// Median µs per step over `rounds` passes of `data`.
fn median_us(ctrl: &mut BoxedController, data: &[Input], rounds: usize) -> f64 {
    let mut t = Vec::with_capacity(data.len() * rounds);
    for _ in 0..rounds {
        for (m, sp) in data {
            let s = Instant::now();
            let _ = black_box(ctrl.step(m, sp, 0.01));
            t.push(s.elapsed().as_secs_f64() * 1e6);
        }
    }
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    criterion_benches(&mut c);
    c.final_summary();
    println!("\nmedian us per step (same run; ratio to paper-compliant):");
    println!(
        "{:<24} {:>16} {:>16} {:>16} {:>16}",
        "inputs", NAMES[0], NAMES[1], NAMES[2], NAMES[3]
    );
    for (set, active, always) in SETS {
        let data = inputs(11, 512, active);
        let mut row = Vec::new();
        for name in NAMES {
            let mut ctrl = build(name, always);
            median_us(&mut ctrl, &data, 1);
            row.push(median_us(&mut ctrl, &data, 8));
        }
        println!(
            "{:<24} {:>16.2} {:>9.2} ({:>4.1}x) {:>9.2} ({:>4.1}x) {:>9.2} ({:>4.1}x)",
            set,
            row[0],
            row[1],
            row[1] / row[0],
            row[2],
            row[2] / row[0],
            row[3],
            row[3] / row[0]
        );
    }
}
