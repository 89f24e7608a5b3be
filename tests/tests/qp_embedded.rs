//! `apm_qp_admittance::embedded::EmbeddedQp`, the `no_std` step the
//! firmware runs, against the registry's `qp-dense` (`QpController` with
//! the f64 `DenseBackend`), and its `f32` run against its `f64` one.

use apm_core::paper::PaperConfig;
use apm_core::{Command, Controller, StepError};
use apm_qp_admittance::embedded::{EmbeddedConfig, EmbeddedQp};
use apm_qp_admittance::{QpConfig, QpController};
use apm_replay::controllers::qp_dense;
use apm_replay::frames::{frames, Frame};
use apm_replay::record::command_values;

/// `|a - b| <= abs + rel |b|` for every field of two commands.
fn close(a: &Command<f64>, b: &Command<f64>, abs: f64, rel: f64) -> Option<(usize, f64, f64)> {
    let (va, vb) = (command_values(a), command_values(b));
    (0..va.len()).find_map(|i| {
        let ok = (va[i] - vb[i]).abs() <= abs + rel * vb[i].abs();
        (!ok).then_some((i, va[i], vb[i]))
    })
}

#[test]
fn the_embedded_defaults_are_the_registry_configuration() {
    let qp = QpConfig::dense(PaperConfig::compliant());
    qp.validate()
        .expect("the registry's configuration is valid");
    let from = EmbeddedConfig::from_program(&qp).unwrap();
    assert_eq!(from, EmbeddedConfig::for_paper(PaperConfig::compliant()));
    assert!(EmbeddedConfig::from_program(&QpConfig::clarabel(PaperConfig::compliant())).is_err());
}

#[test]
fn the_embedded_f64_step_is_the_registry_qp_dense_on_the_firmware_frames() {
    let mut registry = QpController::new(QpConfig::dense(PaperConfig::compliant())).unwrap();
    let mut embedded: EmbeddedQp<f64> = qp_dense().unwrap();
    let (mut constrained, mut solved) = (0, 0);
    for (i, f32_frame) in frames().enumerate() {
        let f = Frame::to_f64(&f32_frame);
        let a = registry.step(&f.measurements, &f.setpoint, f.dt_s);
        let b = embedded.step(&f.measurements, &f.setpoint, f.dt_s);
        match (&a, &b) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.status, b.status, "frame {i}");
                assert_eq!(a.active, b.active, "frame {i}");
                if let Some((k, x, y)) = close(b, a, 1e-9, 1e-9) {
                    panic!("frame {i} field {k}: embedded {x}, registry {y}");
                }
                constrained += usize::from(!a.active.is_empty());
                let t = embedded.last_trace();
                solved += usize::from(t.solved.0 || t.solved.1);
                let trace = registry.last_trace().unwrap();
                assert_eq!(trace.iterations, t.iterations, "frame {i}");
            }
            (Err(a), Err(b)) => assert_eq!(
                std::mem::discriminant::<StepError<f64>>(a),
                std::mem::discriminant(b),
                "frame {i}"
            ),
            _ => panic!("frame {i}: registry {a:?}, embedded {b:?}"),
        }
    }
    eprintln!("constrained {constrained}, solved {solved}");
    assert!(constrained > 10 && solved > 10, "{constrained} {solved}");
}

/// The registry's `qp-dense` is the embedded step in f64, built from the
/// registry's configuration, and on `apm bench-step`'s inputs (4,096 steps,
/// every one constrained, the arm pose rate-limited at each) it sends what
/// `QpController` with the dense back end sends, to 1e-9: the commands
/// `tests/tests/qp_dense.rs` holds to Clarabel's per program.
#[test]
fn the_registry_s_qp_dense_is_the_embedded_step_on_the_bench_step_inputs() {
    let mut registry = apm_sim::registry::find("qp-dense")
        .unwrap()
        .build(&apm_sim::registry::BuildOptions::default())
        .unwrap()
        .controller;
    let config = apm_sim::registry::qp_config("qp-dense").unwrap();
    let mut back_end = QpController::new(config).unwrap();
    let mut embedded = apm_sim::registry::qp_dense_controller(&config).unwrap();
    let inputs = apm_benches::cli::control::varied_inputs();
    let (mut constrained, mut box_first) = (0, 0);
    for i in 0..4096 {
        let (m, sp) = &inputs[i % inputs.len()];
        let a = back_end.step(m, sp, 0.01).unwrap();
        let b = registry.step(m, sp, 0.01).unwrap();
        let c = embedded.step(m, sp, 0.01).unwrap();
        assert_eq!(
            command_values(&b),
            command_values(&c),
            "step {i}: the registry's qp-dense is not the embedded step"
        );
        assert_eq!((a.status, a.active), (b.status, b.active), "step {i}");
        if let Some((k, x, y)) = close(&b, &a, 1e-9, 1e-9) {
            panic!("step {i} field {k}: registry {x}, dense back end {y}");
        }
        let (ta, tb) = (back_end.last_trace().unwrap(), embedded.last_trace());
        assert_eq!(ta.iterations, tb.iterations, "step {i}");
        constrained += usize::from(b.status == apm_core::Status::Constrained);
        box_first += usize::from(tb.solved.1 && tb.iterations == 0);
    }
    eprintln!("constrained {constrained}, box-first arm parts {box_first}");
    assert!(
        constrained > 4000 && box_first > 1000,
        "{constrained} {box_first}"
    );
}

/// Whether two traces name the same active set: the command's constraint
/// bits, the arm part's active rows, the blocks solved and the fallback.
fn same_active_set<A, B>(
    a: &apm_qp_admittance::embedded::EmbeddedTrace<A>,
    b: &apm_qp_admittance::embedded::EmbeddedTrace<B>,
) -> bool {
    a.active == b.active
        && a.arm_active_mask() == b.arm_active_mask()
        && a.solved == b.solved
        && a.failure.is_some() == b.failure.is_some()
}

/// Steps compared and active-set changes seen by the property (printed
/// with each change).
static CASES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static CHANGED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

    /// The f32 step against the f64 one on the same (f32) inputs, over a
    /// few steps from rest towards a random setpoint, arm pose, contact
    /// push and time step: wherever f32 keeps f64's active set the
    /// commands agree to 1e-4; where it does not, the frame is counted and
    /// shown (f32 conditioning), not failed.
    #[test]
    fn f32_agrees_with_f64_where_the_active_set_is_the_same(
        offset in proptest::array::uniform3(-0.6f32..0.6),
        velocity in proptest::array::uniform3(-1.0f32..1.0),
        push in proptest::array::uniform3(-8.0f32..8.0),
        arm in (0.10f32..0.25, -1.0f32..1.0, -1.0f32..1.0),
        dt in 0.004f32..0.02,
    ) {
        use nalgebra::Vector3;
        let mut narrow: EmbeddedQp<f32> = qp_dense().unwrap();
        let mut wide: EmbeddedQp<f64> = qp_dense().unwrap();
        let p0 = Vector3::new(0.0f32, 0.0, 1.0);
        let mut m = apm_core::Measurements::at_rest(p0, 9.81f32);
        m.state.velocity_world = Vector3::from(velocity);
        // A push along the base: the specific force the accelerometer adds.
        m.specific_force_body += Vector3::from(push) / 3.53;
        let mut sp = apm_core::Setpoint::hover(p0 + Vector3::from(offset), 0.0f32);
        sp.ee_desired = Some(apm_core::kinematics::ArmPose::new(arm.0, arm.1, arm.2));
        let frame = Frame { measurements: m, setpoint: sp, dt_s: dt };
        let wide_frame = Frame::to_f64(&frame);
        for step in 0..6 {
            let a = narrow.step(&frame.measurements, &frame.setpoint, frame.dt_s);
            let b = wide.step(&wide_frame.measurements, &wide_frame.setpoint, wide_frame.dt_s);
            let (Ok(a), Ok(b)) = (a, b) else {
                proptest::prop_assert!(false, "step {step}: a rejection of valid input");
                unreachable!();
            };
            CASES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if !same_active_set(narrow.last_trace(), wide.last_trace()) {
                let n = CHANGED.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                eprintln!(
                    "active set changed by f32 ({n} so far): step {step}, f32 {:?}, f64 {:?}",
                    narrow.last_trace(),
                    wide.last_trace()
                );
                // The arm state differs from here on: the rest of the case
                // compares nothing.
                break;
            }
            // |a − b| / max(|b|, 1): relative above one unit, absolute below
            // (as `firmware-replay compare` reports it).
            let a = command_values(&a).map(f64::from);
            let d = a
                .iter()
                .zip(command_values(&b))
                .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
                .fold(0.0, f64::max);
            proptest::prop_assert!(d <= 1e-4, "step {step}: f32 off f64 by {d:e}");
        }
    }
}
