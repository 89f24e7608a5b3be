//! Numbers and series as the report prints them: one module below every
//! part of the harness that formats (faults, fidelity, the report).

use crate::scenarios::Trace;
use apm_plant::StepRecord;

/// A number as the report prints it: 4 significant digits, `—` for NaN.
pub fn fmt_num(v: f64) -> String {
    if v.is_nan() {
        return String::from("—");
    }
    if v == 0.0 {
        return String::from("0");
    }
    if !v.is_finite() {
        return if v > 0.0 {
            String::from("∞")
        } else {
            String::from("-∞")
        };
    }
    let a = v.abs();
    if !(1e-4..1e5).contains(&a) {
        return format!("{v:.3e}");
    }
    let digits = (4 - 1 - a.log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// Every `decimate`-th record of `trace` as `(t, f(record))`.
pub fn series(trace: &Trace, f: fn(&StepRecord<f64>) -> f64, decimate: usize) -> Vec<(f64, f64)> {
    trace
        .records
        .iter()
        .step_by(decimate.max(1))
        .map(|r| (r.time_s, f(r)))
        .collect()
}
