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
        (
            b.z_min..=b.z_max,
            -b.tilt_max..=b.tilt_max,
            -b.tilt_max..=b.tilt_max,
        )
            .prop_map(|(z, t, p)| ArmPose::new(z, t, p))
    }

    /// A reachable pose of the box (about 98 % of it).
    pub fn reachable_pose() -> impl Strategy<Value = ArmPose<f64>> {
        box_pose().prop_filter("unreachable", |p| geometry().is_reachable(p))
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

/// The unreachable poses of a 40³ grid of the box (the targets of the
/// boundary search), computed once.
fn unreachable_grid_poses() -> &'static [ArmPose<f64>] {
    static POSES: std::sync::OnceLock<Vec<ArmPose<f64>>> = std::sync::OnceLock::new();
    POSES.get_or_init(|| {
        let mut out = Vec::new();
        workspace::sweep(&geometry(), &Grid::cube(40, WorkspaceBox::paper()), |s| {
            if !s.reachable {
                out.push(s.pose);
            }
        });
        assert!(out.len() > 100, "{} unreachable grid poses", out.len());
        out
    })
}

/// IK, loop closure, FK from the centre and warm-started: the checks every
/// pose must pass.
fn round_trip(
    g: &Geometry<f64>,
    p: &ArmPose<f64>,
    warm: &ArmPose<f64>,
) -> Result<(), TestCaseError> {
    let ik = g
        .inverse(p)
        .map_err(|e| TestCaseError::fail(format!("{p:?}: {e}")))?;
    for (i, res) in g
        .loop_closure_residuals_m(p, &ik.servo_angles_rad)
        .iter()
        .enumerate()
    {
        prop_assert!(*res < 1e-12, "{:?} leg {} residual {:e}", p, i + 1, res);
    }
    for start in [ArmPose::workspace_centre(), *warm] {
        let fk = g
            .forward(&ik.servo_angles_rad, &start)
            .map_err(|e| TestCaseError::fail(format!("{p:?} from {start:?}: {e}")))?;
        let err = (v(&fk) - v(p)).amax();
        prop_assert!(err < 1e-10, "{:?} from {:?}: FK error {:e}", p, start, err);
    }
    Ok(())
}

/// Bisects the ray `start + t d` between a reachable `t_in` and an
/// unreachable `t_out` to 1e-15.
fn bisect(
    g: &Geometry<f64>,
    start: &Vector3<f64>,
    d: &Vector3<f64>,
    mut t_in: f64,
    mut t_out: f64,
) -> (f64, f64) {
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

/// Sets one pose coordinate.
type Setter = fn(&mut ArmPose<f64>, f64);
/// Reads one pose coordinate.
type Getter = fn(&ArmPose<f64>) -> f64;

/// The float next to `x` (non-zero), larger if `increase`.
fn next_float(x: f64, increase: bool) -> f64 {
    let bits = x.to_bits();
    f64::from_bits(if (x > 0.0) == increase {
        bits + 1
    } else {
        bits - 1
    })
}

/// Walks a coordinate ulp by ulp from `start`, in the direction that shrinks
/// `|b_leg|`, until `b_leg` is exactly 0.0 (`None` if it steps over zero).
fn exact_b_zero(
    g: &Geometry<f64>,
    leg: Leg,
    start: ArmPose<f64>,
    set: Setter,
    get: Getter,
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
        let x = next_float(get(&p), increase);
        set(&mut p, x);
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

/// 10,000 cases, generous rejection budget (a few % of the box is
/// unreachable), no regression files written into the source tree.
fn config() -> ProptestConfig {
    ProptestConfig {
        max_global_rejects: 100_000,
        max_local_rejects: 1_000_000,
        failure_persistence: None,
        // A fixed seed: CI sees the same 10^4 cases every run.
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6170_6d5f_6b69_6e65),
        ..ProptestConfig::with_cases(10_000)
    }
}

proptest! {
    #![proptest_config(config())]

    /// The IK's straight-through path and its leg-by-leg reference agree
    /// bit for bit, angles and errors alike, on poses well beyond the box
    /// (unreachable, out of servo range, ambiguous) and non-finite ones.
    #[test]
    fn ik_fast_path_equals_the_leg_by_leg_reference(
        z in -0.1..0.4f64, t in -3.5..3.5f64, p in -3.5..3.5f64, bad in 0..8usize,
    ) {
        let g = geometry();
        let special = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300];
        let mut pose = ArmPose::new(z, t, p);
        match bad {
            0..=3 => {}
            4 => pose.z_e = special[(z.to_bits() % 4) as usize],
            5 => pose.theta_e = special[(t.to_bits() % 4) as usize],
            6 => pose.psi_e = special[(p.to_bits() % 4) as usize],
            _ => pose = ArmPose::new(z * 0.4 + 0.1, t * 0.25, p * 0.25),
        }
        let (fast, reference) = (g.inverse(&pose), g.inverse_checked(&pose));
        // NaN payloads compare unequal: compare the debug text, which spells them out.
        prop_assert_eq!(format!("{:?}", fast), format!("{:?}", reference));
    }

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

    /// J matches central differences of IK (h = 1e-6, Richardson-extrapolated
    /// with h/2, to 1e-6 of each column plus the step-halving error
    /// estimate: near a servo limit a leg can
    /// sit close to its stretched or folded singularity, where the plain
    /// central difference's O(h²) error reaches 1e-5), and
    /// J = -G_Θ⁻¹ G_x with G_Θ < 0 and det G_x < 0 throughout.
    #[test]
    fn jacobian_matches_central_differences(p in reachable_pose()) {
        let g = geometry();
        let jac = g.jacobian(&p).unwrap();
        let h = 1e-6;
        let central = |k: usize, h: f64| {
            let mut d = Vector3::zeros();
            d[k] = h;
            let (fp, fm) = (plus_roots(&g, &pose(&(v(&p) + d))), plus_roots(&g, &pose(&(v(&p) - d))));
            [0, 1, 2].map(|i| (fp[i] - fm[i]) / (2.0 * h))
        };
        for k in 0..3 {
            let (d1, d2) = (central(k, h), central(k, 0.5 * h));
            let col = jac.j.column(k).norm();
            for i in 0..3 {
                let fd = (4.0 * d2[i] - d1[i]) / 3.0;
                // Tolerance: 1e-6 of the column, plus the step-halving
                // difference |d2 - d1|, which bounds the extrapolated value's
                // own error where a leg nears its fold and the IK's higher
                // derivatives grow (J entries above 10^3 rad/m there).
                let tol = 1e-6 * col + (d2[i] - d1[i]).abs();
                prop_assert!((fd - jac.j[(i, k)]).abs() <= tol, "{:?}: J[{},{}] = {} vs {} (tol {})", p, i, k, jac.j[(i, k)], fd, tol);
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

    /// Poses on the reachability boundary inside the box, bisected to 1e-15
    /// on the segment from a reachable pose to an unreachable grid pose: the
    /// last reachable point and the point 1e-9 inside pass every check (FK
    /// from the centre and warm included); the first unreachable point and
    /// the point 1e-9 outside are typed errors with finite payloads.
    #[test]
    fn reachability_boundary(p in reachable_pose(), k in 0..usize::MAX) {
        let g = geometry();
        let targets = unreachable_grid_poses();
        let q = targets[k % targets.len()];
        let start = v(&p);
        let span = v(&q) - start;
        let (len, d) = (span.norm(), span.normalize());
        // March from p to the first failure (q itself at the latest).
        let steps = 400;
        let first_bad = (1..=steps)
            .map(|s| len * s as f64 / steps as f64)
            .find(|t| !g.is_reachable(&pose(&(start + d * *t))))
            .unwrap_or(len);
        let (t_in, t_out) = bisect(&g, &start, &d, first_bad - len / steps as f64, first_bad);
        prop_assert!(t_out - t_in <= 1e-15);
        for t in [t_in, t_in - 1e-9] {
            let x = pose(&(start + d * t));
            prop_assert!(WorkspaceBox::paper().contains(&x));
            round_trip(&g, &x, &ArmPose::new(x.z_e + 1e-3, x.theta_e - 1e-3, x.psi_e + 1e-3))?;
            let s = workspace::sample(&g, &x);
            prop_assert!(s.reachable && s.condition.unwrap().is_finite());
        }
        for t in [t_out, t_out + 1e-9] {
            let x = pose(&(start + d * t));
            match g.inverse(&x) {
                Ok(s) => return Err(TestCaseError::fail(format!("{x:?} reached: {s:?}"))),
                Err(IkError::NoRealRoot { ratio, .. }) => prop_assert!(ratio.is_finite() && ratio > 1.0),
                Err(IkError::OutOfRange { angle, .. }) => prop_assert!(angle.is_finite() && angle.abs() > std::f64::consts::FRAC_PI_2),
                Err(IkError::Ambiguous { plus, minus, .. }) => prop_assert!(plus.is_finite() && minus.is_finite() && plus != minus),
                Err(e) => return Err(TestCaseError::fail(format!("{x:?}: unexpected {e:?}"))),
            }
        }
    }

    /// Exact `b_i = 0` (the paper's special case): solved for, then walked
    /// ulp by ulp until the computed b_i is exactly 0.0. IK needs no special
    /// case there: Θ_i = asin(c_i / a_i), the loops close and FK inverts.
    #[test]
    fn exact_b_zero_poses(z in 0.13..0.22f64, other in -0.78..0.78f64, leg_index in 0..3usize, sign in prop::bool::ANY) {
        let g = geometry();
        let bounds = WorkspaceBox::<f64>::paper();
        let leg = Leg::ALL[leg_index];
        let q = g.b() / g.r();
        let s = if sign { 1.0 } else { -1.0 };
        // b_2 = b - r cψ: ψ = ±acos(b/r), any θ. b_1, b_3 = b - r (cθ ∓ sψ sθ):
        // for a given ψ, cθ ∓ sψ sθ = k cos(θ ± φ) with k = sqrt(1 + sψ²),
        // φ = atan(sψ), so θ = ±acos(q/k) ∓ φ.
        let (start, set, get): (ArmPose<f64>, Setter, Getter) = match leg {
            Leg::Two => (ArmPose::new(z, other, s * q.acos()), |p, x| p.psi_e = x, |p| p.psi_e),
            Leg::One | Leg::Three => {
                let sp: f64 = other.sin();
                let (k, phi) = ((1.0 + sp * sp).sqrt(), sp.atan());
                let shift = if leg == Leg::One { -phi } else { phi };
                // The root of the two inside the box, `sign` breaking ties.
                let (t1, t2) = ((q / k).acos() + shift, -(q / k).acos() + shift);
                let theta = match (t1.abs() <= bounds.tilt_max, t2.abs() <= bounds.tilt_max) {
                    (true, false) => t1,
                    (false, true) => t2,
                    _ => if sign { t1 } else { t2 },
                };
                (ArmPose::new(z, theta, other), |p, x| p.theta_e = x, |p| p.theta_e)
            }
        };
        prop_assume!(g.leg_coefficients(&start, leg).1.abs() < 1e-15);
        let Some(p) = exact_b_zero(&g, leg, start, set, get) else {
            return Err(TestCaseError::reject("no float gives b_i = 0 exactly"));
        };
        prop_assume!(bounds.contains(&p));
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
                // Unreachable (a few such poses sit in the box): a typed leg
                // error, and the case does not count.
                prop_assert!(e.leg().is_some(), "{:?}", e);
                return Err(TestCaseError::reject("unreachable b_i = 0 pose"));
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
    for angles in [
        [1.5, -1.5, 1.5],
        [-1.5, -1.5, -1.5],
        [3.0, 3.0, 3.0],
        [1e6, -1e6, 0.0],
    ] {
        match g.forward(&angles, &centre) {
            Ok(p) => {
                // Some pose closes them after all: then it must be consistent.
                let res = g.loop_closure_residuals_m(&p, &angles);
                assert!(
                    res.iter().all(|r| *r < 1e-12),
                    "{angles:?} -> {p:?}: {res:?}"
                );
            }
            Err(FkError::NoConvergence {
                residual_m, last, ..
            }) => {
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
                assert!(
                    s.reachable_fraction > 0.90 && s.reachable_fraction < 0.99,
                    "{s:?}"
                );
                assert_eq!(s.det_sign_positive + s.det_sign_zero, 0);
                assert!(s.max_condition.unwrap() < 30.0);
            }
            Preset::Authors => assert!(
                s.reachable_fraction > 0.4 && s.reachable_fraction < 0.6,
                "{s:?}"
            ),
        }
    }
    let crossing = Geometry::new(GeometryConfig::singularity_crossing()).unwrap();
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
    let g = Geometry::new(GeometryConfig::singularity_crossing()).unwrap();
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

/// The pose a random seed once drew next to leg 2's fold (dΘ₂/dz ≈ 1084
/// rad/m), where the plain 1e-6 relative bound was 1.4e-6 short: J agrees
/// with the extrapolated difference within its step-halving error bound.
#[test]
fn jacobian_near_a_fold_matches_within_the_difference_bound() {
    let g = geometry();
    let p = ArmPose::new(
        0.13347095760596014,
        -0.5442465233110333,
        -0.7555423083776663,
    );
    let jac = g.jacobian(&p).unwrap();
    assert!(jac.j[(1, 0)].abs() > 1000.0, "{}", jac.j[(1, 0)]);
    let h = 1e-6;
    let central = |h: f64| {
        let d = Vector3::new(h, 0.0, 0.0);
        let (fp, fm) = (
            plus_roots(&g, &pose(&(v(&p) + d))),
            plus_roots(&g, &pose(&(v(&p) - d))),
        );
        [0, 1, 2].map(|i| (fp[i] - fm[i]) / (2.0 * h))
    };
    let (d1, d2) = (central(h), central(0.5 * h));
    let col = jac.j.column(0).norm();
    for i in 0..3 {
        let fd = (4.0 * d2[i] - d1[i]) / 3.0;
        let tol = 1e-6 * col + (d2[i] - d1[i]).abs();
        assert!(
            (fd - jac.j[(i, 0)]).abs() <= tol,
            "J[{i},0] = {} vs {fd} (tol {tol})",
            jac.j[(i, 0)]
        );
        // The bound loosens here (plain differences at h and h/2 differ by
        // ≈1e-3 of the column) but stays under 1 %: a wrong J still fails.
        assert!(tol < 1e-2 * col, "tol {tol} vs column {col}");
    }
}
