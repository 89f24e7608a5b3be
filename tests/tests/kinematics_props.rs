//! Property tests of the arm's kinematics (paper section III-A-2/B,
//! `shared/design/KINEMATICS.md`) over the paper's box, Default preset:
//! IK/FK round trips, loop closure from the joint positions, the Jacobian
//! against finite differences, virtual work, the exact `b_i = 0` poses, the
//! reachability boundary, and the workspace figures of fig. 4.

use apm_core::kinematics::workspace::{self, Grid};
use apm_core::kinematics::{
    ArmPose, FkError, Geometry, GeometryConfig, GeometryError, IkError, Leg, Preset, WorkspaceBox,
};
use nalgebra::Vector3;
use proptest::prelude::*;

/// Shared bounded strategies and helpers.
mod strategies {
    use super::*;

    /// The Default preset.
    pub fn geometry() -> Geometry<f64> {
        Geometry::preset(Preset::Default)
    }

    /// Any pose of the paper's box (reachable or not).
    pub fn box_pose() -> impl Strategy<Value = ArmPose<f64>> {
        let b = WorkspaceBox::<f64>::paper();
        (b.z_min..=b.z_max, -b.tilt_max..=b.tilt_max, -b.tilt_max..=b.tilt_max)
            .prop_map(|(z, t, p)| ArmPose::new(z, t, p))
    }

    /// A reachable pose of the box (about 98 % of it).
    pub fn reachable_pose() -> impl Strategy<Value = ArmPose<f64>> {
        box_pose().prop_filter("unreachable", |p| geometry().is_reachable(p))
    }

    /// A unit direction in (z_e, θ_e, ψ_e).
    pub fn direction() -> impl Strategy<Value = Vector3<f64>> {
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64)
            .prop_map(|(a, b, c)| Vector3::new(a, b, c))
            .prop_filter("degenerate", |v| v.norm() > 0.1)
            .prop_map(|v| v.normalize())
    }

    /// A bounded vector.
    pub fn vector(scale: f64) -> impl Strategy<Value = Vector3<f64>> {
        (-scale..scale, -scale..scale, -scale..scale).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }
}

use strategies::*;

fn v(p: &ArmPose<f64>) -> Vector3<f64> {
    p.to_vector()
}

fn pose(x: &Vector3<f64>) -> ArmPose<f64> {
    ArmPose::from_vector(x)
}

/// The "+" roots regardless of the servo range (for finite differences that
/// may step over a servo limit).
fn plus_roots(g: &Geometry<f64>, p: &ArmPose<f64>) -> [f64; 3] {
    Leg::ALL.map(|leg| g.leg_roots_rad(p, leg).expect("leg closes").0)
}

/// IK, loop closure, FK from the centre and warm-started: the checks every
/// pose must pass.
fn round_trip(g: &Geometry<f64>, p: &ArmPose<f64>, warm: &ArmPose<f64>) -> Result<(), TestCaseError> {
    let ik = g.inverse(p).map_err(|e| TestCaseError::fail(format!("{p:?}: {e}")))?;
    for (i, res) in g.loop_closure_residuals_m(p, &ik.servo_angles_rad).iter().enumerate() {
        prop_assert!(*res < 1e-12, "{:?} leg {} residual {:e}", p, i + 1, res);
    }
    for start in [ArmPose::workspace_centre(), *warm] {
        let fk = g.forward(&ik.servo_angles_rad, &start).map_err(|e| TestCaseError::fail(format!("{p:?} from {start:?}: {e}")))?;
        let err = (v(&fk) - v(p)).amax();
        prop_assert!(err < 1e-10, "{:?} from {:?}: FK error {:e}", p, start, err);
    }
    Ok(())
}

/// Bisects the ray `start + t d` between a reachable `t_in` and an
/// unreachable `t_out` to 1e-15.
fn bisect(g: &Geometry<f64>, start: &Vector3<f64>, d: &Vector3<f64>, mut t_in: f64, mut t_out: f64) -> (f64, f64) {
    while t_out - t_in > 1e-15 {
        let mid = 0.5 * (t_in + t_out);
        if mid <= t_in || mid >= t_out {
            break;
        }
        if g.is_reachable(&pose(&(start + d * mid))) {
            t_in = mid;
        } else {
            t_out = mid;
        }
    }
    (t_in, t_out)
}

/// The float next to `x` (non-zero), larger if `increase`.
fn next_float(x: f64, increase: bool) -> f64 {
    let bits = x.to_bits();
    f64::from_bits(if (x > 0.0) == increase { bits + 1 } else { bits - 1 })
}

/// Walks a coordinate ulp by ulp from `start`, in the direction that shrinks
/// `|b_leg|`, until `b_leg` is exactly 0.0 (`None` if it steps over zero).
fn exact_b_zero(
    g: &Geometry<f64>,
    leg: Leg,
    start: ArmPose<f64>,
    set: fn(&mut ArmPose<f64>, f64),
    get: fn(&ArmPose<f64>) -> f64,
) -> Option<ArmPose<f64>> {
    let b_of = |p: &ArmPose<f64>| g.leg_coefficients(p, leg).1;
    let mut p = start;
    let b0 = b_of(&p);
    if b0 == 0.0 {
        return Some(p);
    }
    let mut probe = p;
    set(&mut probe, get(&p) + 1e-9);
    let increase = b_of(&probe).abs() < b0.abs();
    for _ in 0..20_000 {
        set(&mut p, next_float(get(&p), increase));
        let b = b_of(&p);
        if b == 0.0 {
            return Some(p);
        }
        if b.signum() != b0.signum() {
            return None;
        }
    }
    None
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(10_000))]

    /// IK then FK (Newton from the workspace centre, and from a nearby pose)
    /// returns the pose to 1e-10; every loop closes to 1e-12 m.
    #[test]
    fn ik_then_fk_returns_the_pose(p in reachable_pose(), dz in -0.01..0.01f64, dt in -0.05..0.05f64, dp in -0.05..0.05f64) {
        let g = geometry();
        round_trip(&g, &p, &ArmPose::new(p.z_e + dz, p.theta_e + dt, p.psi_e + dp))?;
        let ik = g.inverse(&p).unwrap();
        let fk = g.forward_detailed(&ik.servo_angles_rad, &ArmPose::workspace_centre()).unwrap();
        prop_assert!(fk.iterations <= 12, "{} iterations", fk.iterations);
        prop_assert!((fk.x_e - ik.x_e).abs() < 1e-12);
    }

    /// J matches central differences of IK (h = 1e-6, relative 1e-6 of each
    /// column), and J = -G_Θ⁻¹ G_x with G_Θ < 0 and det G_x < 0 throughout.
    #[test]
    fn jacobian_matches_central_differences(p in reachable_pose()) {
        let g = geometry();
        let jac = g.jacobian(&p).unwrap();
        let h = 1e-6;
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            let (fp, fm) = (plus_roots(&g, &pose(&(v(&p) + d))), plus_roots(&g, &pose(&(v(&p) - d))));
            let col = jac.j.column(k).norm();
            for i in 0..3 {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                prop_assert!((fd - jac.j[(i, k)]).abs() <= 1e-6 * col, "{:?}: J[{},{}] = {} vs {}", p, i, k, jac.j[(i, k)], fd);
            }
        }
        prop_assert!(jac.g_theta_diag.iter().all(|x| *x < 0.0));
        prop_assert!(jac.g_x.determinant() < 0.0);
        prop_assert!(jac.condition >= 1.0 && jac.condition < 30.0, "condition {}", jac.condition);
    }

    /// Virtual work: τ·Θ̇ = F·ẋ with τ = J⁻ᵀ F, Θ̇ = J ẋ; the torque map never
    /// refuses a reachable pose of the box.
    #[test]
    fn torques_satisfy_virtual_work(p in reachable_pose(), f in vector(10.0), xdot in vector(1.0)) {
        let g = geometry();
        let jac = g.jacobian(&p).unwrap();
        let tau = Vector3::from(g.servo_torques(&p, &f).unwrap());
        let theta_dot = jac.j * xdot;
        let (lhs, rhs) = (tau.dot(&theta_dot), f.dot(&xdot));
        let scale = f.norm() * xdot.norm() + tau.norm() * theta_dot.norm();
        prop_assert!((lhs - rhs).abs() <= 1e-12 * scale.max(1e-300), "{} vs {}", lhs, rhs);
    }

    /// The tip-force map satisfies virtual work with the tip's velocity
    /// `ṗ_tip = J_tip ẋ` (parasitic x_e included), and J_tip matches
    /// central differences of the tip position.
    #[test]
    fn tip_force_map_satisfies_virtual_work(p in reachable_pose(), f in vector(10.0), xdot in vector(1.0)) {
        let g = geometry();
        let jt = g.tip_jacobian(&p);
        let h = 1e-6;
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            let fd = (g.tip_position_manipulator(&pose(&(v(&p) + d))) - g.tip_position_manipulator(&pose(&(v(&p) - d)))) / (2.0 * h);
            prop_assert!((fd - jt.column(k)).norm() < 1e-9);
        }
        let tau = Vector3::from(g.servo_torques_for_tip_force(&p, &f).unwrap());
        let theta_dot = g.jacobian(&p).unwrap().j * xdot;
        let tip_velocity = jt * xdot;
        let (lhs, rhs) = (tau.dot(&theta_dot), f.dot(&tip_velocity));
        let scale = f.norm() * tip_velocity.norm() + tau.norm() * theta_dot.norm();
        prop_assert!((lhs - rhs).abs() <= 1e-12 * scale.max(1e-300), "{} vs {}", lhs, rhs);
    }

    /// Poses on the reachability boundary (bisected along a random ray from
    /// a reachable pose to 1e-15): the last reachable point and the point
    /// 1e-9 inside pass every check; the first unreachable point and the
    /// point 1e-9 outside are typed errors with finite payloads.
    #[test]
    fn reachability_boundary(p in reachable_pose(), d in direction()) {
        let g = geometry();
        let start = v(&p);
        // March out (at most 1 unit along d, beyond the box) to a failure.
        let mut t_out = None;
        let mut t = 0.0;
        while t < 1.0 {
            t += 0.005;
            if !g.is_reachable(&pose(&(start + d * t))) {
                t_out = Some(t);
                break;
            }
        }
        let t_out = t_out.expect("the reachable set is bounded");
        let (t_in, t_out) = bisect(&g, &start, &d, t_out - 0.005, t_out);
        prop_assert!(t_out - t_in <= 1e-15);
        for t in [t_in, t_in - 1e-9] {
            let q = pose(&(start + d * t));
            round_trip(&g, &q, &ArmPose::new(q.z_e + 1e-3, q.theta_e - 1e-3, q.psi_e + 1e-3))?;
            let s = workspace::sample(&g, &q);
            prop_assert!(s.reachable && s.condition.unwrap().is_finite());
        }
        for t in [t_out, t_out + 1e-9] {
            let q = pose(&(start + d * t));
            match g.inverse(&q) {
                Ok(s) => return Err(TestCaseError::fail(format!("{q:?} reached: {s:?}"))),
                Err(IkError::NoRealRoot { ratio, .. }) => prop_assert!(ratio.is_finite() && ratio > 1.0),
                Err(IkError::OutOfRange { angle, .. }) => prop_assert!(angle.is_finite() && angle.abs() > std::f64::consts::FRAC_PI_2),
                Err(IkError::Ambiguous { plus, minus, .. }) => prop_assert!(plus.is_finite() && minus.is_finite() && plus != minus),
                Err(e) => return Err(TestCaseError::fail(format!("{q:?}: unexpected {e:?}"))),
            }
        }
    }

    /// Exact `b_i = 0` (the paper's special case): solved for, then walked
    /// ulp by ulp until the computed b_i is exactly 0.0. IK needs no special
    /// case there: Θ_i = asin(c_i / a_i), the loops close and FK inverts.
    #[test]
    fn exact_b_zero_poses(z in 0.13..0.22f64, other in -0.78..0.78f64, leg_index in 0..3usize, sign in prop::bool::ANY) {
        let g = geometry();
        let leg = Leg::ALL[leg_index];
        let q = g.b() / g.r();
        let s = if sign { 1.0 } else { -1.0 };
        // b_2 = b - r cψ: ψ = ±acos(b/r), any θ. b_1, b_3 = b - r (cθ ∓ sψ sθ):
        // for a given ψ, cθ ∓ sψ sθ = k cos(θ ± φ) with k = sqrt(1 + sψ²),
        // φ = atan(sψ), so θ = ±acos(q/k) ∓ φ.
        let (start, set, get): (ArmPose<f64>, fn(&mut ArmPose<f64>, f64), fn(&ArmPose<f64>) -> f64) = match leg {
            Leg::Two => (ArmPose::new(z, other, s * q.acos()), |p, x| p.psi_e = x, |p| p.psi_e),
            Leg::One | Leg::Three => {
                let sp: f64 = other.sin();
                let (k, phi) = ((1.0 + sp * sp).sqrt(), sp.atan());
                let theta = if leg == Leg::One { s * (q / k).acos() - phi } else { s * (q / k).acos() + phi };
                (ArmPose::new(z, theta, other), |p, x| p.theta_e = x, |p| p.theta_e)
            }
        };
        prop_assume!(g.leg_coefficients(&start, leg).1.abs() < 1e-15);
        let Some(p) = exact_b_zero(&g, leg, start, set, get) else {
            return Err(TestCaseError::reject("no float gives b_i = 0 exactly"));
        };
        let (a, b, c) = g.leg_coefficients(&p, leg);
        prop_assert_eq!(b, 0.0);
        match g.inverse(&p) {
            Ok(ik) => {
                let theta = ik.servo_angles_rad[leg.index()];
                prop_assert!((theta - (c / a).asin()).abs() < 1e-14, "{} vs {}", theta, (c / a).asin());
                round_trip(&g, &p, &ArmPose::new(p.z_e - 2e-3, p.theta_e + 2e-3, p.psi_e))?;
                let jac = g.jacobian(&p).unwrap();
                prop_assert!(jac.j.iter().all(|x| x.is_finite()));
            }
            Err(e) => {
                // Outside the box or unreachable: still a typed leg error.
                prop_assert!(e.leg().is_some(), "{:?}", e);
            }
        }
    }

    /// Any box pose: IK is Ok or a typed leg error with finite payload, never
    /// NaN; the workspace sample agrees with IK.
    #[test]
    fn ik_never_returns_nan(p in box_pose()) {
        let g = geometry();
        let s = workspace::sample(&g, &p);
        match g.inverse(&p) {
            Ok(ik) => {
                prop_assert!(ik.servo_angles_rad.iter().all(|a| a.is_finite()) && ik.x_e.is_finite());
                prop_assert!(s.reachable && s.servo_angles_rad == Some(ik.servo_angles_rad));
            }
            Err(e) => {
                prop_assert!(e.leg().is_some());
                prop_assert!(!s.reachable && s.failure == Some(e));
            }
        }
    }

    /// Geometry validation errors carry the offending value.
    #[test]
    fn geometry_errors_carry_the_value(x in -1.0..=0.0f64, field in 0..4usize) {
        let base = GeometryConfig::<f64>::preset(Preset::Default);
        let mut cfg = base;
        let name = ["r", "b", "l", "big_l"][field];
        match field {
            0 => cfg.r = x,
            1 => cfg.b = x,
            2 => cfg.l = x,
            _ => cfg.big_l = x,
        }
        prop_assert_eq!(Geometry::new(cfg).unwrap_err(), GeometryError::NonPositiveLength { field: name, value: x });
        let e = Geometry::new(GeometryConfig { servo_min_rad: 1.0 + x, servo_max_rad: 0.5 + x, ..base }).unwrap_err();
        prop_assert_eq!(e, GeometryError::ServoRange { min: 1.0 + x, max: 0.5 + x });
    }
}

/// FK of angles no pose closes: a typed error, no NaN, no panic.
#[test]
fn fk_of_impossible_angles_is_a_typed_error() {
    let g = geometry();
    let centre = ArmPose::workspace_centre();
    for angles in [[1.5, -1.5, 1.5], [-1.5, -1.5, -1.5], [3.0, 3.0, 3.0], [1e6, -1e6, 0.0]] {
        match g.forward(&angles, &centre) {
            Ok(p) => {
                // Some pose closes them after all: then it must be consistent.
                let res = g.loop_closure_residuals_m(&p, &angles);
                assert!(res.iter().all(|r| *r < 1e-12), "{angles:?} -> {p:?}: {res:?}");
            }
            Err(FkError::NoConvergence { residual_m, last, .. }) => {
                assert!(!residual_m.is_nan() && last.z_e.is_finite(), "{angles:?}");
            }
            Err(FkError::Singular { at, .. }) => assert!(at.z_e.is_finite()),
            Err(FkError::WrongBranch { pose, .. }) => assert!(pose.z_e.is_finite()),
            Err(e) => panic!("{angles:?}: {e:?}"),
        }
    }
}

/// Paper fig. 4 figures for both presets, printed; the Default preset
/// reaches 90-99 % of the box with one sign of det G_x, the Authors preset
/// about half, and KINEMATICS.md's 0.04/0.05/0.08/0.16 set crosses a
/// singular surface.
#[test]
fn workspace_figures() {
    let grid = Grid::cube(60, WorkspaceBox::paper());
    for preset in Preset::ALL {
        let s = workspace::analyse(&Geometry::<f64>::preset(preset), &grid);
        let negative = s.det_sign_negative as f64 / s.reachable.max(1) as f64;
        println!(
            "{}: reachable {:.2} % of {} points, det G_x < 0 at {:.2} % of them (> 0: {}, = 0: {}), crosses singularity: {}, \
             ambiguous {}, max condition {:.2}, min servo margin {:.4} rad, max torque per N along z_e {:.4} N·m",
            preset.name(),
            100.0 * s.reachable_fraction,
            s.points,
            100.0 * negative,
            s.det_sign_positive,
            s.det_sign_zero,
            s.crosses_singularity,
            s.ambiguous,
            s.max_condition.unwrap(),
            s.min_servo_margin.unwrap(),
            s.max_unit_force_torque_nm.unwrap()
        );
        assert!(!s.crosses_singularity, "{preset}: {s:?}");
        match preset {
            Preset::Default => {
                assert!(s.reachable_fraction > 0.90 && s.reachable_fraction < 0.99, "{s:?}");
                assert_eq!(s.det_sign_positive + s.det_sign_zero, 0);
                assert!(s.max_condition.unwrap() < 30.0);
            }
            Preset::Authors => assert!(s.reachable_fraction > 0.4 && s.reachable_fraction < 0.6, "{s:?}"),
        }
    }
    let crossing = Geometry::new(GeometryConfig { r: 0.04, b: 0.05, l: 0.08, big_l: 0.16, ..GeometryConfig::preset(Preset::Default) }).unwrap();
    let s = workspace::analyse(&crossing, &grid);
    println!(
        "r 0.04 b 0.05 l 0.08 L 0.16: reachable {:.2} %, det > 0 at {}, < 0 at {}, crosses singularity: {}, max condition {:.3e}",
        100.0 * s.reachable_fraction,
        s.det_sign_positive,
        s.det_sign_negative,
        s.crosses_singularity,
        s.max_condition.unwrap()
    );
    assert!(s.crosses_singularity && s.det_sign_positive > 0 && s.det_sign_negative > 0);
}

/// KINEMATICS.md: on the crossing geometry, Newton FK from the workspace
/// centre lands on the wrong pose (the other assembly mode) for some tilts;
/// on the Default preset it never does (the property tests above).
#[test]
fn crossing_geometry_fk_from_centre_can_land_on_the_other_mode() {
    let g = Geometry::new(GeometryConfig { r: 0.04, b: 0.05, l: 0.08, big_l: 0.16, ..GeometryConfig::preset(Preset::Default) }).unwrap();
    let grid = Grid::cube(25, WorkspaceBox::paper());
    let mut worst = 0.0f64;
    workspace::sweep(&g, &grid, |s| {
        if let (true, Some(angles)) = (s.reachable, s.servo_angles_rad) {
            if let Ok(p) = g.forward(&angles, &ArmPose::workspace_centre()) {
                worst = worst.max((v(&p) - v(&s.pose)).amax());
            }
        }
    });
    println!("crossing geometry: worst FK-from-centre error {worst:.3} (rad or m)");
    assert!(worst > 0.01, "{worst}");
}
