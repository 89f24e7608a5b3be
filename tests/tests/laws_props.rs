//! Property tests of the paper's laws (section IV) across random inputs.

use apm_core::laws::admittance::{Translational, TranslationalConfig};
use apm_core::laws::decomposition::{decompose, ThrustLimits};
use apm_core::laws::force_estimator::ForceEstimator;
use apm_core::laws::second_order::{SecondOrder, SecondOrderParams};
use apm_core::paper::{PaperConfig, PaperController};
use apm_core::rotation::from_rpy;
use apm_core::{Controller, Measurements, Setpoint};
use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use std::f64::consts::PI;

fn limits() -> ThrustLimits<f64> {
    PaperConfig::<f64>::compliant().thrust
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, rng_seed: proptest::test_runner::RngSeed::Fixed(0x6170_6d5f_6c61_7773), ..ProptestConfig::default() })]

    /// R_z(ψ_d) R_y(θ_d) R_x(φ_d) e3 λ = Λ for every Λ inside the limits
    /// (the feasible set C: Λ_z >= λ_min, tilt <= α_max, ‖Λ‖ <= λ_max).
    #[test]
    fn decomposition_inverts(tilt in 0.0..0.599f64, azimuth in -PI..PI, frac in 0.0..1.0f64, yaw in -PI..PI) {
        let l = limits();
        let (lo, hi) = (l.min_thrust_n / tilt.cos() * (1.0 + 1e-9), l.max_thrust_n * (1.0 - 1e-9));
        let n = lo + frac * (hi - lo);
        let lam = Vector3::new(tilt.sin() * azimuth.cos(), tilt.sin() * azimuth.sin(), tilt.cos()) * n;
        prop_assert!(l.strictly_inside(&lam), "{:?}", lam);
        let d = decompose(&lam, yaw, &l).unwrap();
        prop_assert!(d.active.is_empty());
        let [r, p, w] = d.attitude_rpy;
        prop_assert_eq!(w, yaw);
        let back = from_rpy(r, p, w) * Vector3::z() * d.thrust_n;
        prop_assert!((back - lam).norm() < 1e-10 * (1.0 + lam.norm()), "{:?} vs {:?}", back, lam);
    }

    /// Outside the limits the safe output is finite and within them.
    #[test]
    fn decomposition_safe_output_is_finite_and_limited(x in -200.0..200.0f64, y in -200.0..200.0f64, z in -200.0..200.0f64, yaw in -PI..PI) {
        let l = limits();
        let d = decompose(&Vector3::new(x, y, z), yaw, &l).unwrap();
        prop_assert!(d.thrust_n.is_finite() && d.attitude_rpy.iter().all(|a| a.is_finite()));
        prop_assert!(d.thrust_n >= l.min_thrust_n - 1e-9 && d.thrust_n <= l.max_thrust_n + 1e-9);
        let v = d.thrust_vector_world;
        prop_assert!(v.z >= l.min_thrust_n);
        prop_assert!(v.xy().norm() <= l.max_tilt_rad.tan() * v.z * (1.0 + 1e-9));
        // Vertical priority: the vertical is the demand's, clamped.
        prop_assert_eq!(v.z, z.clamp(l.min_thrust_n, l.max_thrust_n));
        // A downward (or weak) demand never pushes up by more than λ_min.
        if z <= l.min_thrust_n {
            prop_assert_eq!(v.z, l.min_thrust_n);
        }
    }

    /// For a fixed horizontal demand, the saturated vertical never decreases
    /// as the vertical demand grows.
    #[test]
    fn saturated_vertical_is_monotone(x in -200.0..200.0f64, y in -200.0..200.0f64, z in -200.0..200.0f64, dz in 0.0..50.0f64) {
        let l = limits();
        let (a, _) = l.saturate(&Vector3::new(x, y, z));
        let (b, _) = l.saturate(&Vector3::new(x, y, z + dz));
        prop_assert!(b.z >= a.z, "{} then {}", a.z, b.z);
    }

    /// A constant force gives e = K_v⁻¹ F for any positive-definite diagonal M, B, K.
    #[test]
    fn admittance_steady_state(m in 0.2..3.0f64, b in 2.0..30.0f64, k in 2.0..60.0f64, fx in -10.0..10.0f64, fy in -10.0..10.0f64) {
        let cfg = TranslationalConfig::isotropic(m, b, k);
        let mut a = Translational::new(&cfg, 0.01).unwrap();
        let f = Vector3::new(fx, fy, 0.0);
        let z = Vector3::zeros();
        // Settle for 40 slowest time constants.
        let p = SecondOrderParams::new(m, b, k);
        let zeta = p.damping_ratio();
        let wn = p.natural_frequency();
        let slowest = if zeta >= 1.0 { wn * (zeta - (zeta * zeta - 1.0).sqrt()) } else { zeta * wn };
        let steps = ((40.0 / slowest) / 0.01).ceil() as usize;
        for _ in 0..steps.min(200_000) {
            a.step(&f, &z, &z, &z, 0.01);
        }
        let e = a.deviation();
        prop_assert!((e - f / k).norm() < 1e-6 * (1.0 + f.norm() / k), "{:?} vs {:?}", e, f / k);
    }

    /// With F = 0 the filter's virtual energy never increases, whatever dt.
    #[test]
    fn unforced_energy_non_increasing(m in 0.1..5.0f64, b in 0.01..50.0f64, k in 0.1..100.0f64, kick in 0.1..20.0f64, dt in 1e-4..0.5f64) {
        let mut f = SecondOrder::new(SecondOrderParams::new(m, b, k), dt).unwrap();
        f.step(kick, dt);
        let mut e = f.energy();
        for _ in 0..200 {
            f.step(0.0, dt);
            let e2 = f.energy();
            prop_assert!(e2 <= e * (1.0 + 1e-12) + 1e-300);
            e = e2;
        }
    }

    /// The estimator returns the true external force on data generated from eq. 5.
    #[test]
    fn estimator_recovers_eq5_force(roll in -0.5..0.5f64, pitch in -0.5..0.5f64, yaw in -3.0..3.0f64,
                                    fx in -10.0..10.0f64, fy in -10.0..10.0f64, fz in -10.0..10.0f64, thrust in 10.0..60.0f64) {
        let m = 3.53;
        let r = from_rpy(roll, pitch, yaw);
        let f = Vector3::new(fx, fy, fz);
        let a_body = r.transpose() * (r * Vector3::z() * thrust + f) / m;
        let mut est = ForceEstimator::new(1.0, m);
        let out = est.update(&r, &a_body, thrust);
        prop_assert!((out - f).norm() < 1e-10);
    }

    /// With admittance off the paper's controller is the bare PD + decomposition,
    /// for any state; with admittance on at rest (no force) it is the same too.
    #[test]
    fn stiff_equals_compliant_without_force(px in -0.5..0.5f64, py in -0.5..0.5f64, pz in 0.5..1.5f64,
                                            vx in -1.0..1.0f64, vy in -1.0..1.0f64, yaw in -0.5..0.5f64) {
        let mut stiff = PaperController::new(PaperConfig::stiff()).unwrap();
        let mut compliant = PaperController::new(PaperConfig::compliant()).unwrap();
        let mut meas = Measurements::at_rest(Vector3::new(px, py, pz), 9.81);
        meas.state.velocity_world = Vector3::new(vx, vy, 0.0);
        meas.state.attitude = *UnitQuaternion::from_euler_angles(0.0, 0.0, yaw).quaternion();
        // The accelerometer reads exactly what hover thrust gives: f̃_e = 0.
        meas.specific_force_body = Vector3::new(0.0, 0.0, 3.53 * 9.81 / 3.53);
        let sp = Setpoint::hover(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let a = stiff.step(&meas, &sp, 0.01).unwrap();
        let b = compliant.step(&meas, &sp, 0.01).unwrap();
        prop_assert!((a.thrust_vector_world - b.thrust_vector_world).norm() < 1e-12);
        prop_assert_eq!(a.attitude_rpy, b.attitude_rpy);
    }
}
