//! Unit tests of the kinematics, against first principles: joint positions
//! built from the frames of KINEMATICS.md, not from the a_i, b_i, c_i the
//! code uses.

use super::workspace::{self, Grid};
use super::*;
use crate::rotation::rot_y;
use nalgebra::Vector3;

fn default() -> Geometry<f64> {
    Geometry::preset(Preset::Default)
}

/// A_i - C_i in M, from the frames directly.
fn joint_offset(g: &Geometry<f64>, pose: &ArmPose<f64>, leg: Leg) -> Vector3<f64> {
    let radial = [Vector3::x(), Vector3::y(), -Vector3::x()][leg.index()];
    let a = g.centre_position_manipulator(pose)
        + g.end_effector_rotation_manipulator(pose) * (radial * g.r());
    a - radial * g.b()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn coefficients_match_the_frames_and_the_paper_except_a2() {
    let g = default();
    let pose: ArmPose<f64> = ArmPose::new(0.16, 0.31, -0.42);
    let (st, ct, sp, cp) = (
        pose.theta_e.sin(),
        pose.theta_e.cos(),
        pose.psi_e.sin(),
        pose.psi_e.cos(),
    );
    let (r, b, z) = (g.r(), g.b(), pose.z_e);
    let paper_b = [b - r * (ct - sp * st), b - r * cp, b - r * (ct + sp * st)];
    let paper_a = [-z + r * st, -z + r * ct * st, -z - r * st];
    for leg in Leg::ALL {
        let radial = [Vector3::x(), Vector3::y(), -Vector3::x()][leg.index()];
        let d = joint_offset(&g, &pose, leg);
        let (a, bb, c) = g.leg_coefficients(&pose, leg);
        assert!(
            close(a, -d.z, 1e-15) && close(bb, -d.dot(&radial), 1e-15),
            "{leg}"
        );
        // A_i stays in the plane of its leg (this is what fixes x_e).
        let off_plane = [d.y, d.x, d.y][leg.index()];
        assert!(
            off_plane.abs() < 1e-16,
            "{leg} leaves its plane by {off_plane}"
        );
        let (l, big_l) = (g.l(), g.big_l());
        assert!(close(
            c,
            (big_l * big_l - a * a - bb * bb - l * l) / (2.0 * l),
            1e-15
        ));
        assert!(
            close(bb, paper_b[leg.index()], 1e-15),
            "paper's b_{}",
            leg.number()
        );
        if leg != Leg::Two {
            assert!(
                close(a, paper_a[leg.index()], 1e-15),
                "paper's a_{}",
                leg.number()
            );
        }
    }
    // The paper's printed a_2 = -z_e + r cθ sθ is not the geometry's.
    let (a2, _, _) = g.leg_coefficients(&pose, Leg::Two);
    assert!((a2 - paper_a[1]).abs() > 1e-3);
}

#[test]
fn parasitic_x_keeps_the_spherical_joint_in_its_plane() {
    let g = default();
    let pose = ArmPose::new(0.2, -0.5, 0.6);
    let x_e = g.parasitic_x(&pose);
    assert!(close(x_e, -0.04 * (-0.5f64).sin() * 0.6f64.sin(), 1e-17));
    let a2 = g.centre_position_manipulator(&pose)
        + g.end_effector_rotation_manipulator(&pose) * Vector3::new(0.0, g.r(), 0.0);
    assert!(a2.x.abs() < 1e-17);
    assert_eq!(g.inverse(&pose).unwrap().x_e, x_e);
}

#[test]
fn centre_angles_match_an_independent_solution() {
    let g = default();
    let ik = g.inverse(&ArmPose::workspace_centre()).unwrap();
    // Every leg sees a = -0.175, b = 0.03 - 0.04 = -0.01 at the centre.
    let (a, b, l, big_l): (f64, f64, f64, f64) = (-0.175, -0.01, 0.07, 0.18);
    let c = (big_l * big_l - a * a - b * b - l * l) / (2.0 * l);
    let expected = a.atan2(b) + (c / (a * a + b * b).sqrt()).acos();
    for theta in ik.servo_angles_rad {
        assert!(close(theta, expected, 1e-15), "{theta} vs {expected}");
    }
    assert!(close(expected, 0.074_718_737_866_221_75, 1e-15));
    assert_eq!(ik.x_e, 0.0);
    // The paper's principal-value form acos(c/ρ) + tan⁻¹(a/b) is off by π
    // here (b < 0) and out of the servo range.
    let paper = (c / (a * a + b * b).sqrt()).acos() + (a / b).atan();
    assert!(close(paper - expected, core::f64::consts::PI, 1e-12));
}

#[test]
fn ik_closes_every_loop() {
    let g = default();
    for pose in [
        ArmPose::workspace_centre(),
        ArmPose::new(0.14, 0.6, -0.3),
        ArmPose::new(0.22, -0.3, 0.75),
        ArmPose::new(0.15, 0.5, 0.5),
        ArmPose::new(0.2, -0.6, -0.6),
        ArmPose::new(0.22, 0.78, 0.0),
    ] {
        let ik = g.inverse(&pose).unwrap_or_else(|e| panic!("{pose:?}: {e}"));
        for (i, res) in g
            .loop_closure_residuals_m(&pose, &ik.servo_angles_rad)
            .iter()
            .enumerate()
        {
            assert!(*res < 1e-15, "{pose:?} leg {} residual {res:e}", i + 1);
        }
        for a in ik.servo_angles_rad {
            assert!(a.abs() <= core::f64::consts::FRAC_PI_2);
        }
    }
}

/// The pose next to `start` (same z_e, θ_e) at which `fl(b_2) == 0` exactly.
fn exact_b2_zero(g: &Geometry<f64>, z_e: f64, theta_e: f64) -> ArmPose<f64> {
    let mut psi = (g.b() / g.r()).acos();
    for _ in 0..100_000 {
        let pose = ArmPose::new(z_e, theta_e, psi);
        let (_, b2, _) = g.leg_coefficients(&pose, Leg::Two);
        if b2 == 0.0 {
            return pose;
        }
        // Step one ulp towards the zero.
        let bits = psi.to_bits();
        psi = f64::from_bits(if b2 > 0.0 { bits - 1 } else { bits + 1 });
    }
    panic!("no float ψ gives b_2 = 0 exactly");
}

#[test]
fn exact_b_zero_needs_no_special_case() {
    let g = default();
    let pose = exact_b2_zero(&g, 0.17, 0.2);
    let (a, b, c) = g.leg_coefficients(&pose, Leg::Two);
    assert_eq!(b, 0.0);
    let ik = g.inverse(&pose).unwrap();
    let theta2 = ik.servo_angles_rad[1];
    // b = 0: a sin Θ = c, and the "+" root is asin(c/a) (a < 0).
    assert!(close(theta2, (c / a).asin(), 1e-15), "{theta2}");
    assert!(g.loop_closure_residuals_m(&pose, &ik.servo_angles_rad)[1] < 1e-15);
    // The paper's special case acos(c/a) + π/2 is the other root here.
    let paper = (c / a).acos() + core::f64::consts::FRAC_PI_2;
    let (plus, minus) = g.leg_roots_rad(&pose, Leg::Two).unwrap();
    assert_eq!(plus, theta2);
    assert!(close(crate::rotation::wrap_pi(paper), minus, 1e-15));
    // And the Jacobian is smooth there: central differences across b = 0.
    let j = g.jacobian(&pose).unwrap();
    let h = 1e-6;
    let f = |d: f64| {
        g.inverse(&ArmPose {
            psi_e: pose.psi_e + d,
            ..pose
        })
        .unwrap()
        .servo_angles_rad[1]
    };
    let fd = (f(h) - f(-h)) / (2.0 * h);
    assert!(
        close(fd, j.j[(1, 2)], 1e-7 * j.j[(1, 2)].abs().max(1.0)),
        "{fd} vs {}",
        j.j[(1, 2)]
    );
}

#[test]
fn unreachable_poses_are_typed_errors() {
    let g = default();
    // Too far: every leg overstretched.
    match g.inverse(&ArmPose::new(0.5, 0.0, 0.0)) {
        Err(IkError::NoRealRoot {
            leg: Leg::One,
            ratio,
        }) => assert!(ratio > 1.0 && ratio.is_finite()),
        other => panic!("{other:?}"),
    }
    // Low and tilted: leg 1 cannot close (its platform joint dips too near).
    match g.inverse(&ArmPose::new(0.13, 0.7, -0.2)) {
        Err(IkError::NoRealRoot {
            leg: Leg::One,
            ratio,
        }) => assert!(close(ratio, 1.136_093_742_423_655_7, 1e-12)),
        other => panic!("{other:?}"),
    }
    // At zero tilt, the top of the reach is where the "−" root enters the
    // servo range (the legs are nearly stretched): refused as ambiguous.
    match g.inverse(&ArmPose::new(0.24976, 0.0, 0.0)) {
        Err(IkError::Ambiguous {
            leg: Leg::One,
            plus,
            minus,
        }) => assert!(plus < minus && minus < core::f64::consts::FRAC_PI_2),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        g.inverse(&ArmPose::new(f64::NAN, 0.0, 0.0))
            .unwrap_err()
            .leg(),
        None
    );
    match g.inverse(&ArmPose::new(0.17, f64::INFINITY, 0.0)) {
        Err(IkError::NonFinite {
            field: "theta_e",
            value,
        }) => assert_eq!(value, f64::INFINITY),
        other => panic!("{other:?}"),
    }
    // A narrow servo range: the "+" root at the centre (0.0747 rad) is out.
    let narrow = Geometry::new(GeometryConfig {
        servo_max_rad: 0.05,
        ..GeometryConfig::preset(Preset::Default)
    })
    .unwrap();
    match narrow.inverse(&ArmPose::workspace_centre()) {
        Err(IkError::OutOfRange {
            leg: Leg::One,
            angle,
        }) => assert!(close(angle, 0.074_718_737_866_221_75, 1e-15)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn ambiguous_poses_name_both_roots() {
    let g = default();
    let grid = Grid::cube(40, WorkspaceBox::paper());
    let mut found = None;
    workspace::sweep(&g, &grid, |s| {
        if found.is_none() {
            if let Some(IkError::Ambiguous { .. }) = s.failure {
                found = Some(s.pose);
            }
        }
    });
    let pose = found.expect("the Default preset has ambiguous poses near its boundary");
    match g.inverse(&pose) {
        Err(IkError::Ambiguous { leg, plus, minus }) => {
            let (p, m) = g.leg_roots_rad(&pose, leg).unwrap();
            assert_eq!((plus, minus), (p, m));
            assert!(
                plus.abs() <= core::f64::consts::FRAC_PI_2
                    && minus.abs() <= core::f64::consts::FRAC_PI_2
            );
            assert!(plus != minus);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn forward_inverts_inverse() {
    let g = default();
    let centre = ArmPose::workspace_centre();
    for pose in [
        ArmPose::new(0.14, 0.6, -0.3),
        ArmPose::new(0.22, -0.3, 0.75),
        ArmPose::new(0.15, 0.5, 0.5),
    ] {
        let ik = g.inverse(&pose).unwrap();
        let fk = g.forward_detailed(&ik.servo_angles_rad, &centre).unwrap();
        let e = (fk.pose.to_vector() - pose.to_vector()).amax();
        assert!(e < 1e-13, "{pose:?}: error {e:e}");
        assert!(fk.iterations <= 10, "{} iterations", fk.iterations);
        assert!(fk.residual_m < 1e-15);
        assert!(close(fk.x_e, ik.x_e, 1e-15));
        // Warm start converges in fewer iterations.
        let warm = g
            .forward_detailed(
                &ik.servo_angles_rad,
                &ArmPose::new(pose.z_e + 1e-3, pose.theta_e - 1e-3, pose.psi_e),
            )
            .unwrap();
        assert!(warm.iterations < fk.iterations);
    }
}

#[test]
fn forward_failures_are_typed() {
    let g = default();
    let centre = ArmPose::workspace_centre();
    match g.forward(&[0.0, f64::NAN, 0.0], &centre) {
        Err(FkError::NonFinite {
            field: "theta2",
            value,
        }) => assert!(value.is_nan()),
        other => panic!("{other:?}"),
    }
    match g.forward(&[0.0; 3], &ArmPose::new(0.17, 0.0, f64::NEG_INFINITY)) {
        Err(FkError::NonFinite {
            field: "initial.psi_e",
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    // Angles no pose closes (servos at opposite limits): an error, no NaN.
    match g.forward(&[1.5, -1.5, 1.5], &centre) {
        Ok(p) => panic!("converged to {p:?}"),
        Err(FkError::NoConvergence {
            residual_m, last, ..
        }) => {
            assert!(residual_m.is_finite() && residual_m > 1e-6);
            assert!(last.z_e.is_finite());
        }
        Err(FkError::Singular { at, .. }) => assert!(at.z_e.is_finite()),
        Err(e) => panic!("{e:?}"),
    }
}

#[test]
fn forward_reports_the_other_working_mode() {
    let g = default();
    let pose = ArmPose::new(0.17, 0.2, -0.1);
    let ik = g.inverse(&pose).unwrap();
    let (_, minus) = g.leg_roots_rad(&pose, Leg::Three).unwrap();
    let angles = [ik.servo_angles_rad[0], ik.servo_angles_rad[1], minus];
    match g.forward(&angles, &pose) {
        Err(FkError::WrongBranch {
            leg: Leg::Three,
            pose: p,
        }) => {
            assert!((p.to_vector() - pose.to_vector()).amax() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn centre_condition_is_one_plus_root_two() {
    // At the centre G̃_x = G_x diag(1, 1/r, 1/r) is proportional to
    // [[1, -1, 0], [1, 0, 1], [1, 1, 0]] (legs 1 and 3 symmetric, leg 2 alone
    // on ψ_e), whose singular values are in the ratio 1 + √2; so is J̃ there.
    let g = default();
    let j = g.jacobian(&ArmPose::workspace_centre()).unwrap();
    assert!(
        close(j.condition, 1.0 + 2f64.sqrt(), 1e-12),
        "{}",
        j.condition
    );
    assert!(
        close(j.condition_j, 1.0 + 2f64.sqrt(), 1e-12),
        "{}",
        j.condition_j
    );
    // Cross-check the closed-form condition numbers against an SVD.
    let svd_condition = |m: &nalgebra::Matrix3<f64>| {
        let mut scaled = *m;
        for i in 0..3 {
            scaled[(i, 1)] /= g.r();
            scaled[(i, 2)] /= g.r();
        }
        let sv = scaled.svd(false, false).singular_values;
        sv.max() / sv.min()
    };
    for pose in [
        ArmPose::new(0.14, 0.6, -0.3),
        ArmPose::new(0.21, -0.4, 0.6),
        ArmPose::new(0.22, 0.78, 0.0),
    ] {
        let j = g.jacobian(&pose).unwrap();
        let (k, kj) = (svd_condition(&j.g_x), svd_condition(&j.j));
        assert!(close(j.condition, k, 1e-9 * k), "{} vs {k}", j.condition);
        assert!(
            close(j.condition_j, kj, 1e-9 * kj),
            "{} vs {kj}",
            j.condition_j
        );
        assert!(j.condition > 1.5 && j.condition_j > 1.5);
    }
}

#[test]
fn jacobian_matches_finite_differences_and_constraints() {
    let g = default();
    let pose = ArmPose::new(0.18, 0.35, -0.25);
    let jac = g.jacobian(&pose).unwrap();
    let h = 1e-6;
    for k in 0..3 {
        let mut dp = Vector3::zeros();
        dp[k] = h;
        let plus = g
            .inverse(&ArmPose::from_vector(&(pose.to_vector() + dp)))
            .unwrap()
            .servo_angles_rad;
        let minus = g
            .inverse(&ArmPose::from_vector(&(pose.to_vector() - dp)))
            .unwrap()
            .servo_angles_rad;
        for i in 0..3 {
            let fd = (plus[i] - minus[i]) / (2.0 * h);
            assert!(
                close(fd, jac.j[(i, k)], 1e-7 * jac.j[(i, k)].abs().max(1.0)),
                "J[{i},{k}] {} vs {fd}",
                jac.j[(i, k)]
            );
        }
    }
    // J = -G_Θ⁻¹ G_x, G_Θ < 0 on the "+" branch.
    for i in 0..3 {
        assert!(jac.g_theta_diag[i] < 0.0);
        for k in 0..3 {
            assert!(close(
                jac.j[(i, k)],
                -jac.g_x[(i, k)] / jac.g_theta_diag[i],
                1e-12
            ));
        }
    }
    assert!(jac.g_x.determinant() < 0.0);
}

#[test]
fn torques_satisfy_virtual_work_and_refuse_singular_poses() {
    let g = default();
    let pose = ArmPose::new(0.16, -0.4, 0.3);
    let jac = g.jacobian(&pose).unwrap();
    let f = Vector3::new(2.0, -0.05, 0.08);
    let tau = Vector3::from(g.servo_torques(&pose, &f).unwrap());
    for xdot in [
        Vector3::new(0.1, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.03, -0.7, 0.4),
    ] {
        let theta_dot = jac.j * xdot;
        assert!(
            close(tau.dot(&theta_dot), f.dot(&xdot), 1e-13),
            "{} vs {}",
            tau.dot(&theta_dot),
            f.dot(&xdot)
        );
    }
    // A pure push along z_e at the centre, no moment about E: legs 1 and 3
    // share it, and leg 2 (the only one that moves with ψ_e to first order)
    // carries nothing.
    let t = g
        .servo_torques(&ArmPose::workspace_centre(), &Vector3::new(1.0, 0.0, 0.0))
        .unwrap();
    assert!(close(t[0], t[2], 1e-15) && t[1].abs() < 1e-15, "{t:?}");
    assert!(close(t[0], 1.0 / (2.0 * jac_centre_dz()), 1e-12), "{t:?}");
    // Refusal above the threshold carries the condition.
    let strict = g.with_max_condition(2.0).unwrap();
    match strict.servo_torques(&ArmPose::workspace_centre(), &f) {
        Err(KinematicsError::NearSingular { condition }) => {
            assert!(close(condition, 1.0 + 2f64.sqrt(), 1e-12))
        }
        other => panic!("{other:?}"),
    }
    match g.servo_torques(&pose, &Vector3::new(0.0, f64::NAN, 0.0)) {
        Err(KinematicsError::NonFinite {
            field: "generalised_force",
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        g.servo_torques(&ArmPose::new(0.5, 0.0, 0.0), &f),
        Err(KinematicsError::Ik(IkError::NoRealRoot { .. }))
    ));
}

/// ∂Θ_i/∂z_e at the centre (the same for every leg).
fn jac_centre_dz() -> f64 {
    default().jacobian(&ArmPose::workspace_centre()).unwrap().j[(0, 0)]
}

/// Bisects `f(t)` between `ok` (true) and `bad` (false); returns the last
/// `t` where `f` holds.
fn bisect(mut ok: f64, mut bad: f64, f: impl Fn(f64) -> bool) -> f64 {
    for _ in 0..200 {
        let mid = 0.5 * (ok + bad);
        if f(mid) {
            ok = mid;
        } else {
            bad = mid;
        }
    }
    ok
}

#[test]
fn reach_ends_at_servo_limits_or_ambiguity_never_at_a_serial_singularity() {
    // Bisect every reachable/unreachable pair of grid neighbours: the first
    // failure beyond the boundary is a servo limit or the "−" root entering
    // the range, because both roots meet where a leg is stretched or folded,
    // so the ambiguity rule fences the serial singularities off. G_Θ stays
    // away from zero and the condition numbers stay bounded on the inside.
    let g = default();
    let grid = Grid::cube(12, WorkspaceBox::paper());
    let (mut pairs, mut worst_j) = (0, 0.0f64);
    for j in 0..12 {
        for i in 0..12 {
            for k in 0..11 {
                let (p, q) = (grid.pose([k, j, i]), grid.pose([k + 1, j, i]));
                for (inside, outside) in [(p, q), (q, p)] {
                    if !g.is_reachable(&inside) || g.is_reachable(&outside) {
                        continue;
                    }
                    let at = |z: f64| ArmPose { z_e: z, ..inside };
                    let z = bisect(inside.z_e, outside.z_e, |z| g.is_reachable(&at(z)));
                    let step = (outside.z_e - inside.z_e).signum() * 1e-12;
                    match g.inverse(&at(z + step)) {
                        Err(IkError::OutOfRange { .. } | IkError::Ambiguous { .. }) => {}
                        other => panic!("{:?}: {other:?}", at(z + step)),
                    }
                    let jac = g.jacobian(&at(z)).unwrap();
                    assert!(jac.condition < 30.0, "{}", jac.condition);
                    worst_j = worst_j.max(jac.condition_j);
                    pairs += 1;
                }
            }
        }
    }
    assert!(pairs > 20, "{pairs}");
    assert!(worst_j < 1e3, "{worst_j}");
}

#[test]
fn torques_refuse_a_parallel_singularity() {
    // KINEMATICS.md's r 0.04, b 0.05, l 0.08, L 0.16 geometry: det G_x
    // changes sign inside the box. Bisect between a pose of each sign.
    let g = Geometry::new(GeometryConfig::singularity_crossing()).unwrap();
    let grid = Grid::cube(15, WorkspaceBox::paper());
    let (mut pos, mut neg) = (None, None);
    workspace::sweep(&g, &grid, |s| {
        if s.reachable && s.det_sign > 0 && pos.is_none() {
            pos = Some(s.pose);
        }
        if s.reachable && s.det_sign < 0 && neg.is_none() && pos.is_some() {
            neg = Some(s.pose);
        }
    });
    let (p, n) = (pos.unwrap().to_vector(), neg.unwrap().to_vector());
    let at = |t: f64| ArmPose::from_vector(&(p + (n - p) * t));
    let sign = |t: f64| workspace::sample(&g, &at(t)).det_sign;
    // The segment may leave the reachable set; then this pair is not useful.
    assert!(
        (0..=20).all(|k| g.is_reachable(&at(k as f64 / 20.0))),
        "segment leaves the workspace"
    );
    let edge = bisect(0.0, 1.0, |t| sign(t) > 0);
    let jac = g.jacobian(&at(edge)).unwrap();
    assert!(jac.condition > 1e6, "{}", jac.condition);
    assert!(jac.condition_j > 1e6, "{}", jac.condition_j);
    assert!(matches!(
        g.servo_torques(&at(edge), &Vector3::new(1.0, 0.0, 0.0)),
        Err(KinematicsError::NearSingular { condition }) if condition > 1e3
    ));
}

#[test]
fn tip_map_satisfies_virtual_work_with_the_tip_velocity() {
    let g = default();
    let pose = ArmPose::new(0.19, 0.45, -0.3);
    let centre_tip = g.tip_position_manipulator(&ArmPose::workspace_centre());
    assert!((centre_tip - Vector3::new(0.0, 0.0, 0.205)).norm() < 1e-15);
    // Tip Jacobian against central differences of the tip position.
    let jt = g.tip_jacobian(&pose);
    let h = 1e-6;
    for k in 0..3 {
        let mut d = Vector3::zeros();
        d[k] = h;
        let fd = (g.tip_position_manipulator(&ArmPose::from_vector(&(pose.to_vector() + d)))
            - g.tip_position_manipulator(&ArmPose::from_vector(&(pose.to_vector() - d))))
            / (2.0 * h);
        assert!((fd - jt.column(k)).norm() < 1e-9, "column {k}");
    }
    let f = Vector3::new(-1.5, 0.4, 3.0);
    let tau = Vector3::from(g.servo_torques_for_tip_force(&pose, &f).unwrap());
    let jac = g.jacobian(&pose).unwrap();
    let xdot = Vector3::new(0.02, -0.3, 0.5);
    let lhs = tau.dot(&(jac.j * xdot));
    let rhs = f.dot(&(jt * xdot));
    assert!(close(lhs, rhs, 1e-13), "{lhs} vs {rhs}");
}

#[test]
fn end_effector_in_world_follows_eqs_1_and_2() {
    let g = default();
    let pose = ArmPose::new(0.2, 0.3, -0.2);
    let ee = end_effector_in_world(&Vector3::zeros(), &nalgebra::Matrix3::identity(), &g, &pose);
    // R_M = R_y(π/2) maps M's (x, y, z) to the body's (z, y, -x).
    let x_e = g.parasitic_x(&pose);
    let expected = Vector3::new(0.25, 0.0, 0.05) + Vector3::new(0.2, 0.0, -x_e);
    assert!(
        (ee.centre_world - expected).norm() < 1e-15,
        "{:?}",
        ee.centre_world
    );
    let tip_m = g.tip_position_manipulator(&pose);
    assert!(
        (ee.tip_world
            - (Vector3::new(0.25, 0.0, 0.05) + rot_y(core::f64::consts::FRAC_PI_2) * tip_m))
            .norm()
            < 1e-15
    );
    // Moving and turning the base moves the end effector rigidly.
    let p_b = Vector3::new(1.0, -2.0, 3.0);
    let r_b = crate::rotation::from_rpy(0.1, -0.2, 0.7);
    let moved = end_effector_in_world(&p_b, &r_b, &g, &pose);
    assert!((moved.centre_world - (p_b + r_b * ee.centre_world)).norm() < 1e-15);
    assert!((moved.tip_world - (p_b + r_b * ee.tip_world)).norm() < 1e-15);
    assert!((moved.rotation_world - r_b * ee.rotation_world).norm() < 1e-15);
    assert!(((moved.tip_world - moved.centre_world).norm() - g.tool_length()).abs() < 1e-15);
    assert!(
        (moved.rotation_world * Vector3::z() * g.tool_length()
            - (moved.tip_world - moved.centre_world))
            .norm()
            < 1e-15
    );
}

#[test]
fn workspace_box_and_grid() {
    let b = WorkspaceBox::<f64>::paper();
    assert!(b.contains(&ArmPose::workspace_centre()));
    assert!(b.contains(&ArmPose::new(
        0.13,
        core::f64::consts::FRAC_PI_4,
        -core::f64::consts::FRAC_PI_4
    )));
    assert!(!b.contains(&ArmPose::new(0.1299, 0.0, 0.0)));
    assert!(!b.contains(&ArmPose::new(0.17, 0.0, f64::NAN)));
    assert_eq!(
        b.clamp(&ArmPose::new(0.3, -1.0, 0.1)),
        ArmPose::new(0.22, -core::f64::consts::FRAC_PI_4, 0.1)
    );
    let grid = Grid {
        nz: 3,
        ntheta: 2,
        npsi: 1,
        bounds: b,
    };
    assert_eq!(grid.points(), 6);
    assert_eq!(
        grid.pose([2, 1, 0]),
        ArmPose::new(0.22, core::f64::consts::FRAC_PI_4, 0.0)
    );
    let mut seen = 0;
    workspace::sweep(&default(), &grid, |s| {
        assert_eq!(s.pose, grid.pose(s.index));
        seen += 1;
    });
    assert_eq!(seen, 6);
    let empty = workspace::analyse(&default(), &Grid { nz: 0, ..grid });
    assert_eq!(
        (empty.points, empty.reachable, empty.reachable_fraction),
        (0, 0, 0.0)
    );
    assert_eq!(empty.max_condition, None);
}

#[test]
fn samples_agree_with_ik_and_jacobian() {
    let g = default();
    let pose = ArmPose::new(0.16, -0.4, 0.3);
    let s = workspace::sample(&g, &pose);
    assert!(s.reachable && s.failure.is_none());
    let ik = g.inverse(&pose).unwrap();
    assert_eq!(s.servo_angles_rad, Some(ik.servo_angles_rad));
    let jac = g.jacobian(&pose).unwrap();
    assert!(close(
        s.condition.unwrap(),
        jac.condition,
        1e-12 * jac.condition
    ));
    assert_eq!(s.det_sign, -1);
    let tau = g
        .servo_torques(&pose, &Vector3::new(1.0, 0.0, 0.0))
        .unwrap();
    let max_tau = tau.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    assert!(close(s.unit_force_torque_nm.unwrap(), max_tau, 1e-12));
    let margin = ik.servo_angles_rad.iter().fold(f64::INFINITY, |m, a| {
        m.min(core::f64::consts::FRAC_PI_2 - a.abs())
    });
    assert!(close(s.servo_margin_rad.unwrap(), margin, 1e-15));
    // Unreachable: no angles, a reason.
    let far = workspace::sample(&g, &ArmPose::new(0.5, 0.0, 0.0));
    assert!(!far.reachable && far.servo_angles_rad.is_none() && far.det_sign == 0);
    assert!(matches!(far.failure, Some(IkError::NoRealRoot { .. })));
}

#[test]
fn default_preset_keeps_one_det_sign_and_the_crossing_geometry_does_not() {
    let grid = Grid {
        nz: 19,
        ntheta: 17,
        npsi: 17,
        bounds: WorkspaceBox::paper(),
    };
    let d = workspace::analyse(&default(), &grid);
    assert!(
        d.reachable_fraction > 0.9 && d.reachable_fraction < 0.99,
        "{d:?}"
    );
    assert!(!d.crosses_singularity && d.det_sign_positive == 0, "{d:?}");
    let crossing = Geometry::new(GeometryConfig::singularity_crossing()).unwrap();
    let c = workspace::analyse(&crossing, &grid);
    assert!(
        c.crosses_singularity && c.det_sign_positive > 0 && c.det_sign_negative > 0,
        "{c:?}"
    );
}

#[test]
fn works_in_f32() {
    let g = Geometry::<f32>::preset(Preset::Default);
    let pose = ArmPose::new(0.19f32, 0.3, -0.4);
    let ik = g.inverse(&pose).unwrap();
    let g64 = default();
    let ik64 = g64.inverse(&ArmPose::new(0.19, 0.3, -0.4)).unwrap();
    for i in 0..3 {
        assert!((f64::from(ik.servo_angles_rad[i]) - ik64.servo_angles_rad[i]).abs() < 1e-5);
    }
    let fk = g
        .forward(&ik.servo_angles_rad, &ArmPose::workspace_centre())
        .unwrap();
    assert!((fk.to_vector() - pose.to_vector()).amax() < 1e-4, "{fk:?}");
    let j = g.jacobian(&pose).unwrap();
    assert!(
        (f64::from(j.condition)
            - g64
                .jacobian(&ArmPose::new(0.19, 0.3, -0.4))
                .unwrap()
                .condition)
            .abs()
            < 1e-3
    );
    let s = workspace::analyse(&g, &Grid::cube(9, WorkspaceBox::paper()));
    let s64 = workspace::analyse(&g64, &Grid::cube(9, WorkspaceBox::paper()));
    assert_eq!(s.reachable, s64.reachable);
}

#[test]
fn ik_tip_is_the_tool_tip_of_the_frames() {
    let g = default();
    let d = g.tool_length();
    let mut checked = 0;
    for (z, t, p) in [
        (0.175, 0.0, 0.0),
        (0.15, 0.4, -0.3),
        (0.2, -0.6, 0.5),
        (0.14, 0.7, 0.7),
    ] {
        let pose = ArmPose::new(z, t, p);
        let Ok(sol) = g.inverse(&pose) else { continue };
        // The IK's own trig gives the same tip, bit for bit, as the
        // stand-alone map ...
        assert_eq!(sol.tip_manipulator, g.tip_position_manipulator(&pose));
        // ... and the frames' tip: the centre plus R_e d e3.
        let frames = g.centre_position_manipulator(&pose)
            + g.end_effector_rotation_manipulator(&pose) * Vector3::new(0.0, 0.0, d);
        assert!((sol.tip_manipulator - frames).norm() < 1e-15, "{pose:?}");
        checked += 1;
    }
    assert!(checked >= 3, "only {checked} reachable poses");
}

#[test]
fn torque_derivative_matches_central_differences_of_both_torque_maps() {
    // Reachable poses over the paper's box, both load forms, against a
    // fourth-order central difference (h = 1e-5: truncation ~h⁴, rounding
    // ~ε/h, both below 1e-10 of the torques' scale).
    let g = default();
    let mut rng = crate::rng::Rng::new(0x9e37_79b9_7f4a_7c15);
    let mut next = || rng.uniform();
    let h = 1e-5;
    let (mut checked, mut worst) = (0, 0.0f64);
    for _ in 0..400 {
        let pose = ArmPose::new(
            0.13 + 0.09 * next(),
            (next() * 2.0 - 1.0) * core::f64::consts::FRAC_PI_4,
            (next() * 2.0 - 1.0) * core::f64::consts::FRAC_PI_4,
        );
        let load = Vector3::new(next() * 8.0 - 4.0, next() * 8.0 - 4.0, next() * 8.0 - 4.0);
        // Legs closed with the program's margin (κ_i = 1 − c_i²/ρ_i² >=
        // 0.05, apm-qp-admittance's closure rows): nearer the serial
        // singularity the torques' third derivatives grow like 1/κ and no
        // finite difference is a reference.
        let kappa = Leg::ALL
            .iter()
            .map(|&leg| {
                let (a, b, c) = g.leg_coefficients(&pose, leg);
                1.0 - c * c / (a * a + b * b)
            })
            .fold(f64::INFINITY, f64::min);
        if kappa < 0.05 {
            continue;
        }
        let q = pose.to_vector();
        for tip in [false, true] {
            let map = |p: &Vector3<f64>| {
                let p = ArmPose::from_vector(p);
                if tip {
                    g.servo_torques_for_tip_force(&p, &load)
                } else {
                    g.servo_torques(&p, &load)
                }
            };
            let got = if tip {
                g.servo_torques_for_tip_force_with_derivative(&pose, &load)
            } else {
                g.servo_torques_with_derivative(&pose, &load)
            };
            let Ok(centre) = map(&q) else {
                assert!(got.is_err(), "{pose:?}: refused by the map only");
                continue;
            };
            let got = got.unwrap();
            assert_eq!(got.torques_nm, Vector3::from(centre), "{pose:?}");
            let mut fd = nalgebra::Matrix3::zeros();
            let mut ok = true;
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                // Fourth-order central difference (Richardson on h, 2h).
                match (
                    map(&(q + d)),
                    map(&(q - d)),
                    map(&(q + 2.0 * d)),
                    map(&(q - 2.0 * d)),
                ) {
                    (Ok(a), Ok(b), Ok(a2), Ok(b2)) => fd.set_column(
                        k,
                        &(((Vector3::from(a) - Vector3::from(b)) * 8.0
                            - (Vector3::from(a2) - Vector3::from(b2)))
                            / (12.0 * h)),
                    ),
                    _ => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let scale = fd.amax().max(1.0);
            let err = (got.derivative - fd).amax() / scale;
            worst = worst.max(err);
            checked += 1;
        }
    }
    assert!(checked > 600, "only {checked} poses checked");
    eprintln!("worst relative difference {worst:e} over {checked}");
    assert!(worst < 1e-9, "worst relative difference {worst:e}");
}

#[test]
fn torque_derivative_refuses_what_the_torque_map_refuses() {
    let g = default();
    let strict = g.with_max_condition(2.0).unwrap();
    let f = Vector3::new(0.0, 0.0, 1.0);
    assert!(matches!(
        strict.servo_torques_with_derivative(&ArmPose::workspace_centre(), &f),
        Err(KinematicsError::NearSingular { condition }) if close(condition, 1.0 + 2f64.sqrt(), 1e-12)
    ));
    assert!(matches!(
        g.servo_torques_for_tip_force_with_derivative(
            &ArmPose::workspace_centre(),
            &Vector3::new(f64::NAN, 0.0, 0.0)
        ),
        Err(KinematicsError::NonFinite {
            field: "tip_force_manipulator",
            ..
        })
    ));
    assert!(g
        .servo_torques_with_derivative(&ArmPose::new(0.5, 0.0, 0.0), &f)
        .is_err());
}
