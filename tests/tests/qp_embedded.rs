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
