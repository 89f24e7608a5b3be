//! Workspace analysis (paper section III-B, fig. 4): which poses of the box
//! `z_min <= z_e <= z_max`, `|θ_e|, |ψ_e| <= tilt_max` IK reaches, with the
//! servo margin, the sign of `det G_x` (constant over a usable workspace,
//! KINEMATICS.md "Singularities") and the scaled condition number at each.
//!
//! Allocation-free: [`sweep`] calls a visitor once per grid point and
//! [`analyse`] folds the samples into a [`WorkspaceSummary`].

use super::geometry::{Geometry, Leg};
use super::inverse::{check_pose, leg_angle, LegRoots, PoseTrig};
use super::{ArmPose, IkError};
use crate::fast_math::atan2;
use crate::scalar::{infinity, is_nan};
use crate::scalar::{lit, Real};
use lanes::Raw;

mod lanes;

/// The pose box the controllers keep the arm in.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceBox<T: Real> {
    /// Lowest extension, m.
    pub z_min: T,
    /// Highest extension, m.
    pub z_max: T,
    /// Largest |θ_e| and |ψ_e|, rad.
    pub tilt_max: T,
}

impl<T: Real> WorkspaceBox<T> {
    /// The paper's box (section III-B): `0.13 <= z_e <= 0.22` m,
    /// `|θ_e|, |ψ_e| <= π/4`.
    pub fn paper() -> Self {
        Self {
            z_min: lit(0.13),
            z_max: lit(0.22),
            tilt_max: T::frac_pi_4(),
        }
    }

    /// Whether `pose` lies in the box (inclusive; NaN is outside).
    #[inline]
    pub fn contains(&self, pose: &ArmPose<T>) -> bool {
        pose.z_e >= self.z_min
            && pose.z_e <= self.z_max
            && pose.theta_e.abs() <= self.tilt_max
            && pose.psi_e.abs() <= self.tilt_max
    }

    /// `pose` with each coordinate clamped into the box (NaN stays NaN).
    #[inline]
    pub fn clamp(&self, pose: &ArmPose<T>) -> ArmPose<T> {
        let c = |v: T, lo: T, hi: T| {
            if v < lo {
                lo
            } else if v > hi {
                hi
            } else {
                v
            }
        };
        ArmPose {
            z_e: c(pose.z_e, self.z_min, self.z_max),
            theta_e: c(pose.theta_e, -self.tilt_max, self.tilt_max),
            psi_e: c(pose.psi_e, -self.tilt_max, self.tilt_max),
        }
    }
}

impl<T: Real> Default for WorkspaceBox<T> {
    fn default() -> Self {
        Self::paper()
    }
}

/// A regular grid over a box, endpoints included (`n = 1` takes the middle).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid<T: Real> {
    /// Points along z_e.
    pub nz: usize,
    /// Points along θ_e.
    pub ntheta: usize,
    /// Points along ψ_e.
    pub npsi: usize,
    /// The box (named `bounds`: `box` is a Rust keyword).
    pub bounds: WorkspaceBox<T>,
}

impl<T: Real> Grid<T> {
    /// `n` points along each axis of `bounds`.
    pub fn cube(n: usize, bounds: WorkspaceBox<T>) -> Self {
        Self {
            nz: n,
            ntheta: n,
            npsi: n,
            bounds,
        }
    }

    /// Number of grid points (saturating).
    pub fn points(&self) -> usize {
        self.nz
            .saturating_mul(self.ntheta)
            .saturating_mul(self.npsi)
    }

    /// The `k`-th z_e value.
    #[inline]
    pub fn z_at(&self, k: usize) -> T {
        axis(self.bounds.z_min, self.bounds.z_max, self.nz, k)
    }
    /// The `j`-th θ_e value.
    #[inline]
    pub fn theta_at(&self, j: usize) -> T {
        axis(-self.bounds.tilt_max, self.bounds.tilt_max, self.ntheta, j)
    }
    /// The `i`-th ψ_e value.
    #[inline]
    pub fn psi_at(&self, i: usize) -> T {
        axis(-self.bounds.tilt_max, self.bounds.tilt_max, self.npsi, i)
    }

    /// The pose at index `[k (z_e), j (θ_e), i (ψ_e)]`.
    pub fn pose(&self, index: [usize; 3]) -> ArmPose<T> {
        ArmPose {
            z_e: self.z_at(index[0]),
            theta_e: self.theta_at(index[1]),
            psi_e: self.psi_at(index[2]),
        }
    }
}

#[inline]
fn axis<T: Real>(lo: T, hi: T, n: usize, k: usize) -> T {
    if n <= 1 {
        (lo + hi) * lit(0.5)
    } else {
        let f: T = nalgebra::convert(k as f64 / (n - 1) as f64);
        lo + (hi - lo) * f
    }
}

/// One evaluated pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample<T: Real> {
    /// Grid index `[k (z_e), j (θ_e), i (ψ_e)]` (zeros from [`sample`]).
    pub index: [usize; 3],
    /// The pose.
    pub pose: ArmPose<T>,
    /// Whether IK succeeds (every leg closes, its "+" root in range, not
    /// ambiguous).
    pub reachable: bool,
    /// Why not, when not reachable (the first failing leg).
    pub failure: Option<IkError<T>>,
    /// The "+" roots Θ_1..3, rad, when every leg closes (even out of range).
    pub servo_angles_rad: Option<[T; 3]>,
    /// Smallest signed distance of those angles to the servo range, rad
    /// (negative: outside by that much).
    pub servo_margin_rad: Option<T>,
    /// Largest |τ_i|, N·m, to deliver a unit generalised force along z_e
    /// (1 N): the torque cost of pushing along the extension axis.
    pub unit_force_torque_nm: Option<T>,
    /// Sign of `det G_x` at the "+" roots (0 when no angles or exactly zero).
    pub det_sign: i8,
    /// Scaled condition number of `G_x` ([`super::ArmJacobian::condition`]),
    /// when every leg closes (`+∞` where `det G_x = 0`).
    pub condition: Option<T>,
}

/// Folded figures of a sweep (paper fig. 4).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WorkspaceSummary<T: Real> {
    /// Grid points.
    pub points: usize,
    /// Reachable points.
    pub reachable: usize,
    /// `reachable / points` (0 for an empty grid).
    pub reachable_fraction: T,
    /// Reachable points with `det G_x > 0`.
    pub det_sign_positive: usize,
    /// Reachable points with `det G_x < 0`.
    pub det_sign_negative: usize,
    /// Reachable points with `det G_x = 0` exactly.
    pub det_sign_zero: usize,
    /// Whether the reachable set meets both signs of `det G_x` (or zero): it
    /// crosses a parallel singularity, and FK / torques cannot be trusted
    /// over all of it.
    pub crosses_singularity: bool,
    /// Points whose legs close with the "+" root in range but where the "−"
    /// root is in range too (refused by IK as ambiguous).
    pub ambiguous: usize,
    /// Largest scaled condition number over reachable points.
    pub max_condition: Option<T>,
    /// Smallest servo margin over reachable points, rad.
    pub min_servo_margin: Option<T>,
    /// Largest [`Sample::unit_force_torque_nm`] over reachable points.
    pub max_unit_force_torque_nm: Option<T>,
}

/// Evaluates one pose (IK, margins, det sign, condition).
pub fn sample<T: Real>(geometry: &Geometry<T>, pose: &ArmPose<T>) -> Sample<T> {
    if let Err(e) = check_pose(pose) {
        return unreachable_sample([0; 3], *pose, e);
    }
    let raw = Raw::new(geometry, &PoseTrig::new(pose), [pose.z_e]);
    finish(geometry, &raw, 0, [0; 3], *pose)
}

fn unreachable_sample<T: Real>(index: [usize; 3], pose: ArmPose<T>, e: IkError<T>) -> Sample<T> {
    Sample {
        index,
        pose,
        reachable: false,
        failure: Some(e),
        servo_angles_rad: None,
        servo_margin_rad: None,
        unit_force_torque_nm: None,
        det_sign: 0,
        condition: None,
    }
}

/// Leg `i`'s roots in lane `l` of `raw`, classified as
/// `Geometry::legs_roots` does (the "−" root's `atan2` only where it is
/// needed, rarely).
#[inline]
fn leg_roots<T: Real, const N: usize>(
    g: &Geometry<T>,
    raw: &Raw<T, N>,
    l: usize,
    i: usize,
) -> LegRoots<T> {
    let (rho2, disc) = (raw.rho2[i].0[l], raw.disc[i].0[l]);
    if is_nan(disc) || disc < T::zero() {
        // NaN only from overflow (a finite but huge pose): report an
        // infinite ratio rather than NaN.
        let ratio = raw.c[i].0[l].abs() / rho2.sqrt();
        LegRoots::NoRoot {
            ratio: if is_nan(ratio) { infinity() } else { ratio },
        }
    } else if rho2 == T::zero() {
        LegRoots::Degenerate
    } else {
        let plus = raw.plus[i].0[l];
        let (sm, cm) = (raw.sin_minus[i].0[l], raw.cos_minus[i].0[l]);
        let minus_in_range = if g.in_servo_range(plus) && g.in_servo_range_sc(sm, cm, rho2) {
            Some(atan2(sm, cm))
        } else {
            None
        };
        LegRoots::Real {
            plus,
            sin: raw.sin[i].0[l],
            cos: raw.cos[i].0[l],
            minus_in_range,
        }
    }
}

/// The sample of the (finite) pose in lane `l` of `raw`: the legs'
/// classification, the first failing leg, and where every leg closes the
/// servo margin, `det G̃_x`'s sign, the condition number and the
/// unit-force torque.
///
/// (`G̃_x = G_x diag(1, 1/r, 1/r)`, so `det G̃_x = det G_x / r²` has the
/// same sign; τ for F = e_1 (1 N along z_e) is `τ = -G_Θ G_x⁻ᵀ e_1`, and
/// row 0 of `G_x⁻¹` is row 0 of `G̃_x⁻¹`, the first row of its adjugate
/// over its determinant.)
#[inline]
fn finish<T: Real, const N: usize>(
    g: &Geometry<T>,
    raw: &Raw<T, N>,
    l: usize,
    index: [usize; 3],
    pose: ArmPose<T>,
) -> Sample<T> {
    // Written out: `array::map`'s closure is not always inlined.
    let roots = [
        leg_roots(g, raw, l, 0),
        leg_roots(g, raw, l, 1),
        leg_roots(g, raw, l, 2),
    ];
    let mut failure = None;
    for leg in Leg::ALL {
        if let Err(e) = leg_angle(g, leg, roots[leg.index()]) {
            failure = Some(e);
            break;
        }
    }
    for i in 0..3 {
        if !matches!(roots[i], LegRoots::Real { .. }) {
            return unreachable_sample(
                index,
                pose,
                failure.unwrap_or(IkError::Degenerate { leg: Leg::ALL[i] }),
            );
        }
    }
    let det = raw.det.0[l];
    let det_sign = if det > T::zero() {
        1
    } else if det < T::zero() {
        -1
    } else {
        0
    };
    let condition = raw.condition.0[l];
    Sample {
        index,
        pose,
        reachable: failure.is_none(),
        failure,
        servo_angles_rad: Some([raw.plus[0].0[l], raw.plus[1].0[l], raw.plus[2].0[l]]),
        servo_margin_rad: Some(raw.margin.0[l]),
        unit_force_torque_nm: condition.is_finite().then_some(raw.torque.0[l]),
        det_sign,
        condition: Some(condition),
    }
}

/// Poses [`sweep`] evaluates side by side: consecutive z_e of one
/// (θ_e, ψ_e) column. Four (two pairs of vector registers on baseline
/// x86-64) measured about 10 % faster than two on the 1e6-point bench, and
/// eight slower than four (register spills).
const LANES: usize = 4;

/// Calls `visit` once for every point of `grid` (θ_e outermost, then ψ_e,
/// then z_e innermost, so each (θ_e, ψ_e) pair's sines and cosines are
/// computed once). Allocation-free; `grid.points()` calls.
///
/// The z_e points of a column are evaluated four at a time, side by side so
/// that their dependency chains overlap, and visited in order; the last
/// group of a column whose `nz` is not a multiple of four repeats its last
/// point in the spare lanes, which are not visited. Each sample is
/// bit-identical to what [`sample`] computes for its pose from the same
/// sines and cosines of θ_e and ψ_e (here `T::sin_cos`, there the crate's
/// inline `sin_cos`, which may differ in the last bit).
pub fn sweep<T: Real, F: FnMut(&Sample<T>)>(geometry: &Geometry<T>, grid: &Grid<T>, mut visit: F) {
    for j in 0..grid.ntheta {
        let theta = grid.theta_at(j);
        let (st, ct) = theta.sin_cos();
        for i in 0..grid.npsi {
            let psi = grid.psi_at(i);
            let (sp, cp) = psi.sin_cos();
            let t = PoseTrig { st, ct, sp, cp };
            for k0 in (0..grid.nz).step_by(LANES) {
                let mut zs = [T::zero(); LANES];
                for l in 0..LANES {
                    zs[l] = grid.z_at((k0 + l).min(grid.nz - 1));
                }
                let raw = Raw::new(geometry, &t, zs);
                for l in 0..LANES.min(grid.nz - k0) {
                    let (k, pose) = (
                        k0 + l,
                        ArmPose {
                            z_e: zs[l],
                            theta_e: theta,
                            psi_e: psi,
                        },
                    );
                    let s = match check_pose(&pose) {
                        Ok(()) => finish(geometry, &raw, l, [k, j, i], pose),
                        Err(e) => unreachable_sample([k, j, i], pose, e),
                    };
                    visit(&s);
                }
            }
        }
    }
}

/// Sweeps `grid` and folds the samples (paper fig. 4's figures).
pub fn analyse<T: Real>(geometry: &Geometry<T>, grid: &Grid<T>) -> WorkspaceSummary<T> {
    let mut s = WorkspaceSummary {
        points: 0,
        reachable: 0,
        reachable_fraction: T::zero(),
        det_sign_positive: 0,
        det_sign_negative: 0,
        det_sign_zero: 0,
        crosses_singularity: false,
        ambiguous: 0,
        max_condition: None,
        min_servo_margin: None,
        max_unit_force_torque_nm: None,
    };
    // Running extremes as plain floats (seeded by the first reachable
    // point), folded into the summary's options at the end.
    let (mut max_cond, mut min_margin, mut max_torque) = (T::zero(), T::zero(), T::zero());
    let (mut has_cond, mut has_margin, mut has_torque) = (false, false, false);
    let fold = |acc: &mut T, has: &mut bool, v: Option<T>, larger: bool| {
        if let Some(v) = v {
            if !*has || (larger && v > *acc) || (!larger && v < *acc) {
                *acc = v;
                *has = true;
            }
        }
    };
    sweep(geometry, grid, |p| {
        s.points += 1;
        if !p.reachable {
            if matches!(p.failure, Some(IkError::Ambiguous { .. })) {
                s.ambiguous += 1;
            }
            return;
        }
        s.reachable += 1;
        match p.det_sign {
            1 => s.det_sign_positive += 1,
            -1 => s.det_sign_negative += 1,
            _ => s.det_sign_zero += 1,
        }
        fold(&mut max_cond, &mut has_cond, p.condition, true);
        fold(&mut min_margin, &mut has_margin, p.servo_margin_rad, false);
        fold(
            &mut max_torque,
            &mut has_torque,
            p.unit_force_torque_nm,
            true,
        );
    });
    s.max_condition = has_cond.then_some(max_cond);
    s.min_servo_margin = has_margin.then_some(min_margin);
    s.max_unit_force_torque_nm = has_torque.then_some(max_torque);
    if s.points > 0 {
        s.reachable_fraction = nalgebra::convert(s.reachable as f64 / s.points as f64);
    }
    s.crosses_singularity =
        s.det_sign_zero > 0 || (s.det_sign_positive > 0 && s.det_sign_negative > 0);
    s
}

#[cfg(test)]
mod tests {
    use super::super::geometry::{GeometryConfig, Preset};
    use super::super::jacobian::{condition_number_with_det, constraint_derivatives, scaled_g_x};
    use super::*;
    use nalgebra::Vector3;

    /// The scalar evaluation the lanes replace (the crate's code before
    /// them, verbatim): `Geometry::legs_roots`, then the Jacobian figures
    /// through jacobian.rs, one pose at a time.
    fn reference<T: Real>(
        g: &Geometry<T>,
        index: [usize; 3],
        pose: ArmPose<T>,
        t: &PoseTrig<T>,
    ) -> Sample<T> {
        if let Err(e) = check_pose(&pose) {
            return unreachable_sample(index, pose, e);
        }
        let (a, b) = g.coefficients(pose.z_e, t);
        let roots = g.legs_roots(&a, &b);
        let mut failure = None;
        for leg in Leg::ALL {
            if let Err(e) = leg_angle(g, leg, roots[leg.index()]) {
                failure = Some(e);
                break;
            }
        }
        let mut angles = [T::zero(); 3];
        let mut sc = [(T::zero(), T::one()); 3];
        for i in 0..3 {
            match roots[i] {
                LegRoots::Real { plus, sin, cos, .. } => {
                    angles[i] = plus;
                    sc[i] = (sin, cos);
                }
                _ => {
                    return unreachable_sample(
                        index,
                        pose,
                        failure.unwrap_or(IkError::Degenerate { leg: Leg::ALL[i] }),
                    )
                }
            }
        }
        let margin = g
            .servo_margin(angles[0])
            .min(g.servo_margin(angles[1]))
            .min(g.servo_margin(angles[2]));
        let (gx, gt) = constraint_derivatives(g, t, &a, &b, &sc);
        let m = scaled_g_x(&gx, g.r());
        let det = m.determinant();
        let det_sign = if det > T::zero() {
            1
        } else if det < T::zero() {
            -1
        } else {
            0
        };
        let condition = condition_number_with_det(&m, det);
        let torque = if condition.is_finite() {
            let inv_det = T::one() / det;
            let row = [
                m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)],
                m[(0, 2)] * m[(2, 1)] - m[(0, 1)] * m[(2, 2)],
                m[(0, 1)] * m[(1, 2)] - m[(0, 2)] * m[(1, 1)],
            ];
            let t = Vector3::new(gt[0] * row[0], gt[1] * row[1], gt[2] * row[2]) * inv_det;
            Some(t.amax())
        } else {
            None
        };
        Sample {
            index,
            pose,
            reachable: failure.is_none(),
            failure,
            servo_angles_rad: Some(angles),
            servo_margin_rad: Some(margin),
            unit_force_torque_nm: torque,
            det_sign,
            condition: Some(condition),
        }
    }

    /// Bit-for-bit equality of two floats (NaN equal to NaN, 0 ≠ -0).
    fn same_f(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits()
    }

    fn same_opt(a: Option<f64>, b: Option<f64>) -> bool {
        match (a, b) {
            (Some(a), Some(b)) => same_f(a, b),
            (None, None) => true,
            _ => false,
        }
    }

    /// Bit-for-bit equality of two samples, field by field.
    fn same(a: &Sample<f64>, b: &Sample<f64>) -> bool {
        let failure = match (a.failure, b.failure) {
            (
                Some(IkError::NonFinite { field, value }),
                Some(IkError::NonFinite {
                    field: f2,
                    value: v2,
                }),
            ) => field == f2 && same_f(value, v2),
            (x, y) => x == y,
        };
        let angles = match (a.servo_angles_rad, b.servo_angles_rad) {
            (Some(x), Some(y)) => (0..3).all(|i| same_f(x[i], y[i])),
            (None, None) => true,
            _ => false,
        };
        a.index == b.index
            && same_f(a.pose.z_e, b.pose.z_e)
            && same_f(a.pose.theta_e, b.pose.theta_e)
            && same_f(a.pose.psi_e, b.pose.psi_e)
            && a.reachable == b.reachable
            && failure
            && angles
            && same_opt(a.servo_margin_rad, b.servo_margin_rad)
            && same_opt(a.unit_force_torque_nm, b.unit_force_torque_nm)
            && a.det_sign == b.det_sign
            && same_opt(a.condition, b.condition)
    }

    /// Sweeps `grid` and checks every sample against the reference at the
    /// same pose (with the sweep's `T::sin_cos` trig) and `sample` against
    /// the reference (with its own trig); returns the samples' kinds seen:
    /// [reachable, no root, out of range, ambiguous, not finite].
    fn check_grid(g: &Geometry<f64>, grid: &Grid<f64>) -> [usize; 5] {
        let mut expected = [0usize; 3];
        let mut kinds = [0usize; 5];
        let mut visits = 0;
        sweep(g, grid, |s| {
            // Order: θ outermost, ψ, z innermost.
            assert_eq!(s.index, expected, "visit {visits}");
            let pose = grid.pose(s.index);
            let (st, ct) = pose.theta_e.sin_cos();
            let (sp, cp) = pose.psi_e.sin_cos();
            let want = reference(g, s.index, pose, &PoseTrig { st, ct, sp, cp });
            assert!(same(s, &want), "{s:?}\n{want:?}");
            let one = sample(g, &pose);
            let want = reference(g, [0; 3], pose, &PoseTrig::new(&pose));
            assert!(same(&one, &want), "{one:?}\n{want:?}");
            let kind = match s.failure {
                None => 0,
                Some(IkError::NoRealRoot { .. }) => 1,
                Some(IkError::OutOfRange { .. }) => 2,
                Some(IkError::Ambiguous { .. }) => 3,
                Some(IkError::NonFinite { .. }) => 4,
                Some(e) => panic!("{e:?}"),
            };
            kinds[kind] += 1;
            visits += 1;
            expected[0] += 1;
            if expected[0] == grid.nz {
                expected = [0, expected[1], expected[2] + 1];
                if expected[2] == grid.npsi {
                    expected = [0, expected[1] + 1, 0];
                }
            }
        });
        assert_eq!(visits, grid.points());
        kinds
    }

    fn grid(nz: usize, ntheta: usize, npsi: usize, z: (f64, f64), tilt: f64) -> Grid<f64> {
        Grid {
            nz,
            ntheta,
            npsi,
            bounds: WorkspaceBox {
                z_min: z.0,
                z_max: z.1,
                tilt_max: tilt,
            },
        }
    }

    #[test]
    fn lanes_match_the_scalar_evaluation_point_by_point() {
        let g = Geometry::<f64>::preset(Preset::Default);
        // The paper's box, odd and even nz, nz = 1 and 2, degenerate axes.
        for (nz, nt, np) in [(9, 9, 9), (8, 5, 7), (1, 4, 3), (2, 3, 1), (3, 1, 1)] {
            let b = WorkspaceBox::paper();
            let kinds = check_grid(&g, &grid(nz, nt, np, (b.z_min, b.z_max), b.tilt_max));
            assert!(kinds[0] > 0, "{nz} {nt} {np}: {kinds:?}");
        }
        // Beyond the legs' reach (too near and too far) and the servo range.
        let kinds = check_grid(&g, &grid(41, 9, 9, (0.0, 0.4), 1.3));
        assert!(kinds[..3].iter().all(|&n| n > 0), "{kinds:?}");
        // Ambiguous poses: a servo range wide enough that both roots fit.
        let wide = Geometry::new(GeometryConfig {
            servo_min_rad: -2.5,
            servo_max_rad: 2.5,
            ..GeometryConfig::preset(Preset::Default)
        })
        .unwrap();
        let kinds = check_grid(&wide, &grid(15, 7, 7, (0.05, 0.3), 1.0));
        assert!(kinds[3] > 0 && kinds[0] > 0, "{kinds:?}");
        // The other preset, with a det G_x sign change somewhere in its box.
        let authors = Geometry::<f64>::preset(Preset::Authors);
        let kinds = check_grid(&authors, &grid(11, 9, 9, (0.05, 0.3), 1.0));
        assert!(kinds[0] > 0, "{kinds:?}");
        // A geometry whose reachable set crosses det G_x = 0 in the box.
        let crossing = Geometry::new(GeometryConfig::singularity_crossing()).unwrap();
        let b = WorkspaceBox::paper();
        let kinds = check_grid(&crossing, &grid(15, 15, 15, (b.z_min, b.z_max), b.tilt_max));
        assert!(kinds[0] > 0, "{kinds:?}");
        // Non-finite poses (a NaN bound makes every z_e NaN; an infinite
        // tilt every θ_e and ψ_e).
        let kinds = check_grid(&g, &grid(5, 3, 3, (0.13, f64::NAN), 0.5));
        assert_eq!(kinds[4], 5 * 3 * 3, "{kinds:?}");
        let kinds = check_grid(&g, &grid(3, 3, 2, (0.13, 0.2), f64::INFINITY));
        assert_eq!(kinds[4], 3 * 3 * 2, "{kinds:?}");
        // An empty grid visits nothing.
        assert_eq!(check_grid(&g, &grid(0, 3, 3, (0.13, 0.2), 0.5)), [0; 5]);
    }
}
