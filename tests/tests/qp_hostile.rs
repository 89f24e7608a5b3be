//! The QP controllers on hostile but valid input (`fallback`
//! means the solver failed on input the controller accepted as valid, so it
//! should be rare, not the answer to every extreme frame).
//!
//! - The demand limit (`ProgramConfig::demand_limit_ratio`): its unit
//!   behaviour, its validation, and the property its doc rests on: under
//!   vertical priority the limited demand has the same minimiser as the
//!   demand, the closed form of `ThrustLimits::saturate`.
//! - OSQP over the fuzzing's frames (`apm_tests::frames`): the iteration
//!   cap's iterate is kept only when the polish makes it an exact KKT point
//!   (`SolveQuality::Unconverged`); those steps happen, they agree with
//!   Clarabel on the same polyhedral program, and fallbacks stay rare.

#[path = "qp_support.rs"]
#[allow(unused)]
mod support;

use apm_core::paper::PaperConfig;
use apm_core::{Controller, Measurements, Setpoint};
use apm_qp_admittance::{
    ClarabelSettings, ConeModel, QpConfig, QpConfigError, QpController, SolverConfig,
};
use apm_tests::frames::{ByteStream, FrameGen};
use nalgebra::Vector3;
use support::Rng;

/// Deterministic bytes (the workspace's seeded generator) for the frame
/// generator.
fn bytes(seed: u64, n: usize) -> Vec<u8> {
    let mut rng = Rng(seed);
    (0..n).map(|_| (rng.next_u64() >> 56) as u8).collect()
}

#[test]
fn the_demand_limit_keeps_short_demands_and_clamps_long_ones() {
    let c = QpConfig::clarabel(PaperConfig::compliant()).program;
    let limit = c.demand_limit_ratio * c.thrust.max_thrust_n;
    assert_eq!(c.demand_limit_ratio, 4.0);
    let short = Vector3::new(0.3, -0.7, 0.6) * limit;
    let kept = c.limit_demand(&short);
    assert_eq!(
        [kept.x.to_bits(), kept.y.to_bits(), kept.z.to_bits()],
        [short.x.to_bits(), short.y.to_bits(), short.z.to_bits()]
    );
    // The vertical is clamped into [−L, L], the horizontal part shortened
    // to L along its direction.
    let long = Vector3::new(3e5, -4e5, 1.2e6);
    let cut = c.limit_demand(&long);
    assert_eq!(cut.z, limit);
    assert!((cut.xy().norm() - limit).abs() <= 1e-12 * limit, "{cut}");
    assert!((cut.xy().normalize() - long.xy().normalize()).amax() < 1e-15);
    let down = c.limit_demand(&Vector3::new(0.0, 1.0, -1e9));
    assert_eq!(down, Vector3::new(0.0, 1.0, -limit));
    // A norm that overflows: the direction survives.
    let huge = Vector3::new(f64::MAX, -f64::MAX, 0.5 * f64::MAX);
    let cut = c.limit_demand(&huge);
    assert!(cut.iter().all(|v| v.is_finite()));
    assert_eq!(cut.z, limit);
    assert!((cut.xy().normalize() - Vector3::new(1.0, -1.0, 0.0).normalize().xy()).amax() < 1e-15);
}

#[test]
fn the_demand_limit_is_validated_and_old_configs_take_its_default() {
    for bad in [0.5, f64::NAN, f64::INFINITY, -4.0] {
        let mut c = QpConfig::osqp(PaperConfig::compliant());
        c.program.demand_limit_ratio = bad;
        match QpController::new(c).unwrap_err() {
            QpConfigError::NonNegative { field, value } => {
                assert_eq!(field, "demand_limit_ratio");
                assert!(value.to_bits() == bad.to_bits());
            }
            e => panic!("unexpected {e}"),
        }
    }
    let c = QpConfig::osqp(PaperConfig::compliant());
    let text = toml::to_string(&c).unwrap();
    let old: String = text
        .lines()
        .filter(|l| !l.starts_with("demand_limit_ratio"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_ne!(old, text);
    let parsed: QpConfig = toml::from_str(&old).unwrap();
    assert_eq!(parsed, c);
}

/// Far demands in every direction (10 m to 10 km of position error): with
/// the demand limit and without it the command is the same, and it is the
/// vertical-priority saturation of the unlimited demand on the program's
/// limits (`ThrustLimits::saturate`), to round-off.
#[test]
fn a_limited_demand_keeps_its_exact_solution() {
    let cfg = QpConfig::clarabel(PaperConfig::compliant());
    assert_eq!(cfg.solver.cone_model(), ConeModel::Exact);
    let t = cfg.program.thrust;
    let mut limited = QpController::new(cfg).unwrap();
    let mut unlimited_cfg = cfg;
    unlimited_cfg.program.demand_limit_ratio = 1e12;
    let mut unlimited = QpController::new(unlimited_cfg).unwrap();
    let mut rng = Rng(11);
    let mut worst = [0.0f64; 2];
    let mut downward = 0;
    for _ in 0..300 {
        let m = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
        let dir = rng.vec(1.0).normalize();
        let dist = 10f64.powf(1.0 + 3.0 * rng.range(0.0, 1.0));
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0) + dir * dist, 0.0);
        limited.reset();
        unlimited.reset();
        let a = limited.step(&m, &sp, 0.01).unwrap();
        let b = unlimited.step(&m, &sp, 0.01).unwrap();
        let demand = limited.last_trace().unwrap().thrust_nominal_n;
        downward += usize::from(demand.z < 0.0);
        let (expected, _) = t.saturate(&demand);
        for (i, (name, cmd)) in [("limited", &a), ("unlimited", &b)].into_iter().enumerate() {
            let err = (cmd.thrust_vector_world - expected).amax() / t.max_thrust_n;
            worst[i] = worst[i].max(err);
            assert!(
                err < 1e-12,
                "{name}: demand {demand:?}: {:?} vs {expected:?} ({err:e})",
                cmd.thrust_vector_world
            );
        }
    }
    eprintln!(
        "worst relative error limited {:e}, unlimited {:e}; {downward} downward demands",
        worst[0], worst[1]
    );
    assert!(downward >= 100, "{downward}");
}

#[test]
fn osqp_keeps_verified_iterates_at_its_cap_and_rarely_falls_back() {
    let gen = FrameGen::default();
    let mut osqp = QpController::new(QpConfig::osqp(PaperConfig::compliant())).unwrap();
    let mut poly = QpConfig::clarabel(PaperConfig::compliant());
    poly.solver = SolverConfig::Clarabel(ClarabelSettings {
        cones: ConeModel::Polyhedral,
        ..Default::default()
    });
    let mut clarabel = QpController::new(poly).unwrap();
    let (mut accepted, mut fallbacks, mut kept, mut compared) = (0u64, 0u64, 0u64, 0u64);
    for case in 0..24u64 {
        let data = bytes(0x5eed_0000 + case, 32_768);
        let mut s = ByteStream::new(&data);
        osqp.reset();
        clarabel.reset();
        // Both have stepped the same frames to the same solutions so far.
        let mut in_step = true;
        for _ in 0..250 {
            let (f, _) = gen.frame(&mut s);
            let (m, sp, dt) = (&f.measurements, &f.setpoint, f.dt_s);
            let before = osqp.stats().unconverged_polished;
            let (a, b) = (osqp.step(m, sp, dt), clarabel.step(m, sp, dt));
            let (Ok(_), Ok(_)) = (&a, &b) else {
                assert_eq!(a.is_ok(), b.is_ok(), "the two reject alike");
                continue;
            };
            accepted += 1;
            let (ta, tb) = (osqp.last_trace().unwrap(), clarabel.last_trace().unwrap());
            if ta.failure.is_some() {
                fallbacks += 1;
            }
            let this_kept = osqp.stats().unconverged_polished > before;
            kept += u64::from(this_kept);
            let agree = |x: &Vector3<f64>, y: &Vector3<f64>| {
                (x - y).amax() <= 1e-6 * (1.0 + x.amax().max(y.amax()))
            };
            let same = ta.failure.is_none()
                && tb.failure.is_none()
                && agree(&ta.sent.0, &tb.sent.0)
                && agree(&ta.sent.1, &tb.sent.1);
            if this_kept && in_step && tb.failure.is_none() {
                compared += 1;
                assert!(
                    same,
                    "case {case}: OSQP's kept iterate {:?} vs Clarabel {:?}\n",
                    ta.sent, tb.sent
                );
            }
            in_step = same;
        }
    }
    eprintln!(
        "{accepted} accepted, {fallbacks} fallbacks, {kept} kept at the cap ({compared} compared)"
    );
    assert!(accepted > 2_000, "{accepted}");
    // Before the demand limit and the kept iterates: 7 % of accepted frames.
    assert!(
        (fallbacks as f64) < 0.005 * accepted as f64,
        "{fallbacks} of {accepted}"
    );
    assert!(kept >= 20, "{kept}");
    assert!(compared >= 10, "{compared}");
}
