//! Differential kinematics and quasi-static torques (KINEMATICS.md,
//! "Forward kinematics, Jacobian, static torques"; the paper treats the arm
//! as quasi-static and gives no Jacobian).
//!
//! With `g_i(Θ_i, x) = |A_i(x) - B_i(Θ_i)|² - L²`, `x = (z_e, θ_e, ψ_e)`,
//!
//! ```text
//! ∂g_i/∂x  = 2 (a_i + l sΘ_i) ∇a_i + 2 (b_i + l cΘ_i) ∇b_i      (row i of G_x)
//! ∂g_i/∂Θ_i = 2 l (a_i cΘ_i - b_i sΘ_i)                          (G_Θ, diagonal)
//! G_Θ Θ̇ + G_x ẋ = 0   ⇒   Θ̇ = J ẋ,   J = -G_Θ⁻¹ G_x
//! ```
//!
//! On the "+" branch `G_Θ_i = -2 l ρ_i sin α_i <= 0`, zero where leg i is
//! stretched or folded (a serial singularity: J unbounded, but `τ = J⁻ᵀ F`
//! goes to zero there, and IK's ambiguity rule keeps reachable poses away
//! from it). `det G_x = 0` is a parallel singularity: J loses rank and
//! `J⁻ᵀ` is unbounded, so the torque maps measure the distance to it by the
//! condition number of `G̃_x = G_x diag(1, 1/r, 1/r)` (angles scaled by the
//! platform radius, so unitless) and refuse poses above a threshold.
//!
//! Virtual work `τᵀ Θ̇ = Fᵀ ẋ` gives `τ = J⁻ᵀ F = -G_Θ G_x⁻ᵀ F`: the servo
//! torques (positive in the direction of increasing Θ_i) that make the
//! platform deliver the generalised force F to its surroundings. To hold an
//! external load, pass its negative.
//!
//! **Torque derivative.** With `w = G_x⁻ᵀ F`, `τ_i = -G_Θ,i w_i`. Along
//! `x_m`, with `Θ̇_i = J_im` and the Hessians of the affine-in-z_e
//! coefficients `a_i`, `b_i` (trigonometric in θ_e, ψ_e):
//!
//! ```text
//! ∂(G_x)_ik/∂x_m = 2(∂_m a_i + l cΘ_i J_im) ∂_k a_i + 2(a_i + l sΘ_i) ∂_km a_i
//!                + 2(∂_m b_i − l sΘ_i J_im) ∂_k b_i + 2(b_i + l cΘ_i) ∂_km b_i
//! ∂G_Θ,i/∂x_m    = 2 l (∂_m a_i cΘ_i − a_i sΘ_i J_im − ∂_m b_i sΘ_i − b_i cΘ_i J_im)
//! ∂w/∂x_m        = G_x⁻ᵀ (∂F/∂x_m − (∂G_x/∂x_m)ᵀ w)
//! ∂τ_i/∂x_m      = −∂G_Θ,i/∂x_m w_i − G_Θ,i ∂w_i/∂x_m
//! ```
//!
//! where `∂F/∂x_m = (∂J_tip/∂x_m)ᵀ f` for a tip force f held in M (the
//! Hessians of p_tip) and 0 for a held generalised force. One IK and one
//! inverse instead of the six torque evaluations of central differences;
//! the tests check it against them.

use super::geometry::Geometry;
use super::inverse::{check_pose, leg_angle, LegRoots, PoseTrig};
use super::{ArmPose, KinematicsError};
use crate::rotation::{rot_x, rot_y};
use crate::scalar::{infinity, is_nan, lit, Real};
use nalgebra::{Matrix3, Vector3};

/// The arm's Jacobian at one pose, with the constraint derivatives it is
/// built from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmJacobian<T: Real> {
    /// `J = -G_Θ⁻¹ G_x`: `Θ̇ = J ẋ`, `ẋ = (ż_e, θ̇_e, ψ̇_e)`; rad/m in the
    /// first column, rad/rad in the others.
    pub j: Matrix3<T>,
    /// `G_x = ∂g/∂x` (m in the first column, m² in the others).
    pub g_x: Matrix3<T>,
    /// Diagonal of `G_Θ = ∂g/∂Θ`, m²/rad.
    pub g_theta_diag: Vector3<T>,
    /// 2-norm condition number of `G̃_x = G_x diag(1, 1/r, 1/r)` (angles
    /// scaled by the platform radius r, so unitless): the distance to a
    /// parallel singularity, where `τ = J⁻ᵀ F` grows without bound
    /// (KINEMATICS.md's "scaled condition number"; about 28 at most over the
    /// Default preset's reachable box). The torque maps refuse poses above
    /// [`Geometry::max_condition`].
    pub condition: T,
    /// 2-norm condition number of `J̃ = J diag(1, 1/r, 1/r)`: also grows at
    /// serial singularities (a leg stretched or folded). Informative only.
    pub condition_j: T,
    /// The servo angles at the pose (IK), rad.
    pub servo_angles_rad: [T; 3],
}

/// Servo torques for a held load and their derivative with respect to the
/// pose ([`Geometry::servo_torques_with_derivative`],
/// [`Geometry::servo_torques_for_tip_force_with_derivative`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorqueDerivative<T: Real> {
    /// `τ`, N·m.
    pub torques_nm: Vector3<T>,
    /// `T = ∂τ/∂x`, `x = (z_e, θ_e, ψ_e)`: N·m/m in the first column, N·m/rad
    /// in the others.
    pub derivative: Matrix3<T>,
    /// The scaled condition number the refusal was checked on
    /// ([`ArmJacobian::condition`]).
    pub condition: T,
    /// `J = ∂Θ/∂x` at the pose ([`ArmJacobian::j`]).
    pub jacobian: Matrix3<T>,
    /// The servo angles at the pose (IK), rad.
    pub servo_angles_rad: [T; 3],
}

/// Servo angles, `G_x` and the diagonal of `G_Θ` at a pose.
pub(crate) type Derivatives<T> = ([T; 3], Matrix3<T>, Vector3<T>);

/// `∇a_i` and `∇b_i` (rows i) with respect to `(z_e, θ_e, ψ_e)`, from
/// KINEMATICS.md's coefficients (`a_1 = −z_e + r sθ`, `b_1 = b − r (cθ −
/// sψ sθ)`, `a_2 = −z_e − r cθ sψ`, `b_2 = b − r cψ`, `a_3 = −z_e − r sθ`,
/// `b_3 = b − r (cθ + sψ sθ)`).
#[inline]
pub(crate) fn coefficient_gradients<T: Real>(r: T, t: &PoseTrig<T>) -> ([[T; 3]; 3], [[T; 3]; 3]) {
    let (z, o) = (T::zero(), T::one());
    (
        [
            [-o, r * t.ct, z],
            [-o, r * t.st * t.sp, -r * t.ct * t.cp],
            [-o, -r * t.ct, z],
        ],
        [
            [z, r * (t.st + t.sp * t.ct), r * t.cp * t.st],
            [z, z, r * t.sp],
            [z, r * (t.st - t.sp * t.ct), -r * t.cp * t.st],
        ],
    )
}

/// One pose's IK and what its derivatives are built from: the pose's
/// trig, the legs' `(a_i, b_i)`, `(sin Θ_i, cos Θ_i)` and `Θ_i`.
pub(crate) struct LegSolution<T> {
    trig: PoseTrig<T>,
    a: [T; 3],
    b: [T; 3],
    sin_cos: [(T, T); 3],
    angles: [T; 3],
}

/// `∂g/∂x` and the diagonal of `∂g/∂Θ` from the pose's (a_i, b_i), trig and
/// `(sin Θ_i, cos Θ_i)`.
#[inline]
pub(crate) fn constraint_derivatives<T: Real>(
    g: &Geometry<T>,
    t: &PoseTrig<T>,
    a: &[T; 3],
    b: &[T; 3],
    sin_cos: &[(T, T); 3],
) -> (Matrix3<T>, Vector3<T>) {
    let l = g.l();
    let (grad_a, grad_b) = coefficient_gradients(g.r(), t);
    let two = T::one() + T::one();
    let mut gx = Matrix3::zeros();
    let mut gt = Vector3::zeros();
    for i in 0..3 {
        let (s, c) = sin_cos[i];
        let pa = two * (a[i] + l * s);
        let pb = two * (b[i] + l * c);
        for k in 0..3 {
            gx[(i, k)] = pa * grad_a[i][k] + pb * grad_b[i][k];
        }
        gt[i] = two * l * (a[i] * c - b[i] * s);
    }
    (gx, gt)
}

/// Largest eigenvalue of a symmetric 3×3 matrix (trigonometric method:
/// `λ = q + 2 p cos(acos(det(M - qI) / (2 p³)) / 3)`).
#[inline]
fn max_eigenvalue_sym<T: Real>(m: &Matrix3<T>) -> T {
    let p1 = m[(0, 1)] * m[(0, 1)] + m[(0, 2)] * m[(0, 2)] + m[(1, 2)] * m[(1, 2)];
    let three = lit::<T>(3.0);
    let q = m.trace() / three;
    let (d0, d1, d2) = (m[(0, 0)] - q, m[(1, 1)] - q, m[(2, 2)] - q);
    let p2 = d0 * d0 + d1 * d1 + d2 * d2 + (p1 + p1);
    if is_nan(p2) || p2 <= T::zero() {
        return q;
    }
    let p2_6 = p2 / lit(6.0);
    let p = p2_6.sqrt();
    // det(M - qI), expanded.
    let det = d0 * (d1 * d2 - m[(1, 2)] * m[(1, 2)])
        - m[(0, 1)] * (m[(0, 1)] * d2 - m[(1, 2)] * m[(0, 2)])
        + m[(0, 2)] * (m[(0, 1)] * m[(1, 2)] - d1 * m[(0, 2)]);
    let half_det = (det / (lit::<T>(2.0) * p * p2_6))
        .max(-T::one())
        .min(T::one());
    q + (p + p) * cos_third_acos(half_det)
}

/// Monomial coefficients (in `u = 2s - 1`, `s ∈ [0, 1]`) of
/// `cos(⅔ acos s)`, degree 16: its Chebyshev interpolant at 400 nodes,
/// converted (the coefficients decay, so the monomial form is as accurate);
/// largest error 2e-15 on a 2·10⁵-point check (unit test below).
pub(crate) const COS_TWO_THIRDS_ACOS: [f64; 17] = [
    0.7660444431189786,
    0.24740906632283885,
    -0.015509188436481972,
    0.0024663528157364482,
    -0.0005041246912900646,
    0.00011642544409650052,
    -2.8919934166744982e-05,
    7.541132904935766e-06,
    -2.0358838043623048e-06,
    5.639745646779983e-07,
    -1.594938315910894e-07,
    4.618327973349859e-08,
    -1.3446404176271667e-08,
    3.5991980809741647e-09,
    -1.075273233633097e-09,
    5.273801931764911e-10,
    -1.5772505923663482e-10,
];

/// `cos(acos(h) / 3)` for `h ∈ [-1, 1]` without `acos` and `cos`: with
/// `h = 2s² - 1`, `acos(h) / 3 = ⅔ acos(s)`, and `cos(⅔ acos s)` is analytic
/// on `s ∈ [0, 1]` (its nearest singularity is at `s = -1`; the `h = -1`
/// square-root branch point is absorbed by `s = √((1 + h)/2)`), so a
/// degree-16 polynomial gives it to a few ulps. Estrin's scheme keeps the
/// dependency chain five multiplies deep: one `sqrt` and ~36 flops instead
/// of two libm calls.
#[inline(always)]
fn cos_third_acos<T: Real>(h: T) -> T {
    let c = |k: usize| lit::<T>(COS_TWO_THIRDS_ACOS[k]);
    let s = ((h + T::one()) * lit::<T>(0.5)).max(T::zero()).sqrt();
    let u = s + s - T::one();
    let u2 = u * u;
    let u4 = u2 * u2;
    let u8 = u4 * u4;
    let pair = |k: usize| c(2 * k) + c(2 * k + 1) * u;
    let quad = |j: usize| pair(2 * j) + pair(2 * j + 1) * u2;
    let low = quad(0) + quad(1) * u4;
    let high = quad(2) + quad(3) * u4;
    low + (high + c(16) * u8) * u8
}

/// 2-norm condition number `σ_max / σ_min` of a 3×3 matrix M; `+∞` if M
/// is singular or not finite.
///
/// With `λ_1 >= λ_2 >= λ_3` the eigenvalues of `MᵀM`: `λ_1` by the
/// trigonometric method, then `λ_2 λ_3 = det(M)² / λ_1` and
/// `λ_2 + λ_3 = tr(MᵀM) - λ_1` give `λ_2` as the larger root of a
/// quadratic, and `κ² = λ_1 / λ_3 = λ_1² λ_2 / det(M)²`: one acos and one
/// cos instead of an SVD, and no cancellation for the small eigenvalue.
#[inline]
pub(crate) fn condition_number<T: Real>(m: &Matrix3<T>) -> T {
    condition_number_with_det(m, m.determinant())
}

/// [`condition_number`] with `det(M)` already known.
#[inline]
pub(crate) fn condition_number_with_det<T: Real>(m: &Matrix3<T>, det: T) -> T {
    if det == T::zero() || !det.is_finite() {
        return infinity();
    }
    let gram = m.transpose() * m;
    let l1 = max_eigenvalue_sym(&gram);
    let sum23 = (gram.trace() - l1).max(T::zero());
    let det2 = det * det;
    // (λ_2 + λ_3)² - 4 λ_2 λ_3, times λ_1 to keep the division out.
    let disc = (sum23 * sum23 * l1 - lit::<T>(4.0) * det2).max(T::zero());
    let l2 = (sum23 + (disc / l1).sqrt()) * lit(0.5);
    let k = l1 * l2.sqrt() / det.abs();
    if k.is_finite() {
        k.max(T::one())
    } else {
        infinity()
    }
}

/// `G̃_x = G_x diag(1, 1/r, 1/r)`.
#[inline]
pub(crate) fn scaled_g_x<T: Real>(gx: &Matrix3<T>, r: T) -> Matrix3<T> {
    let inv_r = T::one() / r;
    let mut m = *gx;
    for i in 0..3 {
        m[(i, 1)] *= inv_r;
        m[(i, 2)] *= inv_r;
    }
    m
}

/// `J = -G_Θ⁻¹ G_x`, or `None` when a `G_Θ_i` is zero (a leg exactly
/// stretched or folded, J unbounded).
#[inline]
pub(crate) fn jacobian_from<T: Real>(gx: &Matrix3<T>, gt: &Vector3<T>) -> Option<Matrix3<T>> {
    if gt.iter().any(|v| *v == T::zero()) {
        return None;
    }
    let mut j = Matrix3::zeros();
    for i in 0..3 {
        let inv = -T::one() / gt[i];
        for k in 0..3 {
            j[(i, k)] = gx[(i, k)] * inv;
        }
    }
    Some(j)
}

impl<T: Real> Geometry<T> {
    /// IK plus the constraint derivatives at `pose`.
    #[inline]
    pub(crate) fn solve_with_derivatives(
        &self,
        pose: &ArmPose<T>,
    ) -> Result<Derivatives<T>, KinematicsError<T>> {
        let s = self.leg_solution(pose)?;
        let (gx, gt) = constraint_derivatives(self, &s.trig, &s.a, &s.b, &s.sin_cos);
        Ok((s.angles, gx, gt))
    }

    /// The IK at `pose` with the intermediate values the derivatives use.
    #[inline]
    pub(crate) fn leg_solution(
        &self,
        pose: &ArmPose<T>,
    ) -> Result<LegSolution<T>, KinematicsError<T>> {
        check_pose(pose)?;
        let trig = PoseTrig::new(pose);
        let (a, b) = self.coefficients(pose.z_e, &trig);
        let roots = self.legs_roots(&a, &b);
        let mut angles = [T::zero(); 3];
        let mut sin_cos = [(T::zero(), T::one()); 3];
        for leg in super::Leg::ALL {
            let i = leg.index();
            angles[i] = leg_angle(self, leg, roots[i])?;
            if let LegRoots::Real { sin, cos, .. } = roots[i] {
                sin_cos[i] = (sin, cos);
            }
        }
        Ok(LegSolution {
            trig,
            a,
            b,
            sin_cos,
            angles,
        })
    }

    /// `∇a_i` and `∇b_i` (KINEMATICS.md's leg coefficients) with respect to
    /// `(z_e, θ_e, ψ_e)` at `pose`, leg by leg: what the constraint
    /// derivatives are built from, for callers that linearise functions of
    /// the coefficients (apm-qp-admittance's leg-closure rows).
    pub fn coefficient_gradients(&self, pose: &ArmPose<T>) -> ([Vector3<T>; 3], [Vector3<T>; 3]) {
        let (ga, gb) = coefficient_gradients(self.r(), &PoseTrig::new(pose));
        (ga.map(Vector3::from), gb.map(Vector3::from))
    }

    /// The Jacobian `J = -G_Θ⁻¹ G_x` at a reachable pose (KINEMATICS.md),
    /// with `G_x`, `G_Θ` and the scaled condition numbers. Errors: the pose
    /// is unreachable ([`KinematicsError::Ik`]), or a leg is exactly
    /// stretched or folded so that J does not exist
    /// ([`KinematicsError::NearSingular`] with an infinite condition).
    pub fn jacobian(&self, pose: &ArmPose<T>) -> Result<ArmJacobian<T>, KinematicsError<T>> {
        let (angles, gx, gt) = self.solve_with_derivatives(pose)?;
        let j = jacobian_from(&gx, &gt).ok_or(KinematicsError::NearSingular {
            condition: infinity(),
        })?;
        let r = self.r();
        Ok(ArmJacobian {
            j,
            g_x: gx,
            g_theta_diag: gt,
            condition: condition_number(&scaled_g_x(&gx, r)),
            condition_j: condition_number(&scaled_g_x(&j, r)),
            servo_angles_rad: angles,
        })
    }

    /// The servo angles (IK) and `J = -G_Θ⁻¹ G_x` at a reachable pose,
    /// without [`Self::jacobian`]'s two condition numbers (for a step that
    /// needs J only). Same errors as [`Self::jacobian`].
    pub fn servo_jacobian(
        &self,
        pose: &ArmPose<T>,
    ) -> Result<([T; 3], Matrix3<T>), KinematicsError<T>> {
        let (angles, gx, gt) = self.solve_with_derivatives(pose)?;
        let j = jacobian_from(&gx, &gt).ok_or(KinematicsError::NearSingular {
            condition: infinity(),
        })?;
        Ok((angles, j))
    }

    /// `τ = J⁻ᵀ F` (virtual work, KINEMATICS.md): servo torques, N·m, that
    /// make the platform deliver the generalised force
    /// `F = (force along z_e [N], torque about θ_e [N·m], torque about ψ_e
    /// [N·m])`. Refuses poses whose scaled condition number
    /// ([`ArmJacobian::condition`]) exceeds [`Geometry::max_condition`]
    /// (default [`super::DEFAULT_MAX_CONDITION`]).
    pub fn servo_torques(
        &self,
        pose: &ArmPose<T>,
        generalised_force: &Vector3<T>,
    ) -> Result<[T; 3], KinematicsError<T>> {
        check_force("generalised_force", generalised_force)?;
        let (_, gx, gt) = self.solve_with_derivatives(pose)?;
        self.torques_from(&gx, &gt, generalised_force)
    }

    /// Servo torques, N·m, that make the tool tip deliver the force
    /// `tip_force_manipulator` (N, frame M): `F = J_tipᵀ f`, then
    /// `τ = J⁻ᵀ F`, with `J_tip = ∂p_tip/∂x` including the parasitic x_e
    /// (see [`Geometry::tip_jacobian`]). Same refusal as
    /// [`Geometry::servo_torques`].
    pub fn servo_torques_for_tip_force(
        &self,
        pose: &ArmPose<T>,
        tip_force_manipulator: &Vector3<T>,
    ) -> Result<[T; 3], KinematicsError<T>> {
        check_force("tip_force_manipulator", tip_force_manipulator)?;
        let (_, gx, gt) = self.solve_with_derivatives(pose)?;
        let f = self.tip_jacobian(pose).transpose() * tip_force_manipulator;
        self.torques_from(&gx, &gt, &f)
    }

    /// `τ = J⁻ᵀ F = -G_Θ G_x⁻ᵀ F`, refused when `cond(G̃_x)` exceeds the
    /// threshold.
    fn torques_from(
        &self,
        gx: &Matrix3<T>,
        gt: &Vector3<T>,
        f: &Vector3<T>,
    ) -> Result<[T; 3], KinematicsError<T>> {
        let condition = condition_number(&scaled_g_x(gx, self.r()));
        if is_nan(condition) || condition > self.max_condition() {
            return Err(KinematicsError::NearSingular { condition });
        }
        let inv = gx.try_inverse().ok_or(KinematicsError::NearSingular {
            condition: infinity(),
        })?;
        let w = inv.transpose() * f;
        let tau = [-gt[0] * w[0], -gt[1] * w[1], -gt[2] * w[2]];
        if tau.iter().all(|v| v.is_finite()) {
            Ok(tau)
        } else {
            Err(KinematicsError::NearSingular {
                condition: infinity(),
            })
        }
    }

    /// [`Self::servo_torques`] and its derivative `T = ∂τ/∂x` at `pose`,
    /// the generalised force `F` held fixed: `(τ, T)`, N·m and N·m per
    /// unit of x (module doc, "Torque derivative"). Same refusal as
    /// [`Self::servo_torques`].
    pub fn servo_torques_with_derivative(
        &self,
        pose: &ArmPose<T>,
        generalised_force: &Vector3<T>,
    ) -> Result<TorqueDerivative<T>, KinematicsError<T>> {
        check_force("generalised_force", generalised_force)?;
        self.torque_derivative(pose, generalised_force, None)
    }

    /// [`Self::servo_torques_for_tip_force`] and its derivative
    /// `T = ∂τ/∂x` at `pose`, the tip force held fixed in frame M (so `F =
    /// J_tipᵀ f` varies with the pose through `J_tip`). Same refusal as
    /// [`Self::servo_torques`].
    pub fn servo_torques_for_tip_force_with_derivative(
        &self,
        pose: &ArmPose<T>,
        tip_force_manipulator: &Vector3<T>,
    ) -> Result<TorqueDerivative<T>, KinematicsError<T>> {
        check_force("tip_force_manipulator", tip_force_manipulator)?;
        let f = self.tip_jacobian(pose).transpose() * tip_force_manipulator;
        self.torque_derivative(pose, &f, Some(tip_force_manipulator))
    }

    /// `τ` and `∂τ/∂x` for the generalised force `f` at `pose`; with a tip
    /// force, `f = J_tipᵀ tip` and its derivative enters (module doc).
    fn torque_derivative(
        &self,
        pose: &ArmPose<T>,
        f: &Vector3<T>,
        tip: Option<&Vector3<T>>,
    ) -> Result<TorqueDerivative<T>, KinematicsError<T>> {
        let LegSolution {
            trig: t,
            a,
            b,
            sin_cos: sc,
            angles,
        } = self.leg_solution(pose)?;
        let (gx, gt) = constraint_derivatives(self, &t, &a, &b, &sc);
        let condition = condition_number(&scaled_g_x(&gx, self.r()));
        if is_nan(condition) || condition > self.max_condition() {
            return Err(KinematicsError::NearSingular { condition });
        }
        let singular = KinematicsError::NearSingular {
            condition: infinity(),
        };
        let j = jacobian_from(&gx, &gt).ok_or(singular)?;
        let inv_t = gx.try_inverse().ok_or(singular)?.transpose();
        let w = inv_t * f;
        let mut tau = Vector3::zeros();
        for i in 0..3 {
            tau[i] = -gt[i] * w[i];
        }
        let (r, l) = (self.r(), self.l());
        let (z, two) = (T::zero(), lit::<T>(2.0));
        let (st, ct, sp, cp) = (t.st, t.ct, t.sp, t.cp);
        // ∇a_i, ∇b_i and their Hessians, symmetric in (θ_e, ψ_e) (a_i and
        // b_i are affine in z_e): (θθ, θψ, ψψ) of a_i and b_i.
        let (grad_a, grad_b) = coefficient_gradients(r, &t);
        let hess_a = [
            (-r * st, z, z),
            (r * ct * sp, r * st * cp, r * ct * sp),
            (r * st, z, z),
        ];
        let hess_b = [
            (r * (ct - sp * st), r * cp * ct, -r * sp * st),
            (z, z, r * cp),
            (r * (ct + sp * st), -r * cp * ct, r * sp * st),
        ];
        let entry = |h: (T, T, T), k: usize, m: usize| match (k, m) {
            (1, 1) => h.0,
            (1, 2) | (2, 1) => h.1,
            (2, 2) => h.2,
            _ => z,
        };
        // The tip's Hessians (components of p_tip) for ∂F/∂x_m.
        let d = self.tool_length();
        let hess_tip = [
            (
                r * st * sp - d * st * cp,
                -r * ct * cp - d * ct * sp,
                r * st * sp - d * st * cp,
            ),
            (z, z, d * sp),
            (-d * ct * cp, d * st * sp, -d * ct * cp),
        ];
        let mut derivative = Matrix3::zeros();
        for m in 0..3 {
            let mut dgx = Matrix3::zeros();
            let mut dgt = Vector3::zeros();
            for i in 0..3 {
                let (s, c) = sc[i];
                let dtheta = j[(i, m)];
                let pa = two * (a[i] + l * s);
                let pb = two * (b[i] + l * c);
                let dpa = two * (grad_a[i][m] + l * c * dtheta);
                let dpb = two * (grad_b[i][m] - l * s * dtheta);
                for k in 0..3 {
                    dgx[(i, k)] = dpa * grad_a[i][k]
                        + pa * entry(hess_a[i], k, m)
                        + dpb * grad_b[i][k]
                        + pb * entry(hess_b[i], k, m);
                }
                dgt[i] = two
                    * l
                    * (grad_a[i][m] * c - a[i] * s * dtheta - grad_b[i][m] * s - b[i] * c * dtheta);
            }
            let mut rhs = -(dgx.transpose() * w);
            if let Some(tip) = tip {
                for k in 0..3 {
                    let mut df = z;
                    for (jj, h) in hess_tip.iter().enumerate() {
                        df += entry(*h, k, m) * tip[jj];
                    }
                    rhs[k] += df;
                }
            }
            let dw = inv_t * rhs;
            for i in 0..3 {
                derivative[(i, m)] = -dgt[i] * w[i] - gt[i] * dw[i];
            }
        }
        if tau.iter().chain(derivative.iter()).all(|v| v.is_finite()) {
            Ok(TorqueDerivative {
                torques_nm: tau,
                derivative,
                condition,
                jacobian: j,
                servo_angles_rad: angles,
            })
        } else {
            Err(singular)
        }
    }

    /// Platform centre E in M: `(x_e, 0, z_e)` (`M p_E` of eq. 1).
    #[inline]
    pub fn centre_position_manipulator(&self, pose: &ArmPose<T>) -> Vector3<T> {
        Vector3::new(self.parasitic_x(pose), T::zero(), pose.z_e)
    }

    /// `M R_E = R_y(θ_e) R_x(ψ_e)` (eq. 2's last factor).
    #[inline]
    pub fn end_effector_rotation_manipulator(&self, pose: &ArmPose<T>) -> Matrix3<T> {
        rot_y(pose.theta_e) * rot_x(pose.psi_e)
    }

    /// Tool tip in M: `(x_e, 0, z_e) + R_ME (0, 0, tool_length)`.
    #[inline]
    pub fn tip_position_manipulator(&self, pose: &ArmPose<T>) -> Vector3<T> {
        self.tip_from_trig(pose.z_e, &PoseTrig::new(pose))
    }

    /// [`Self::tip_position_manipulator`] from precomputed sines and cosines.
    #[inline]
    pub(crate) fn tip_from_trig(&self, z_e: T, t: &PoseTrig<T>) -> Vector3<T> {
        let d = self.tool_length();
        Vector3::new(
            -self.r() * t.st * t.sp + d * t.st * t.cp,
            -d * t.sp,
            z_e + d * t.ct * t.cp,
        )
    }

    /// `J_tip = ∂p_tip/∂x`, `ṗ_tip = J_tip ẋ` (tip in M, parasitic x_e
    /// included), m/m and m/rad.
    pub fn tip_jacobian(&self, pose: &ArmPose<T>) -> Matrix3<T> {
        let t = PoseTrig::new(pose);
        let (r, d) = (self.r(), self.tool_length());
        let z = T::zero();
        Matrix3::new(
            z,
            -r * t.ct * t.sp + d * t.ct * t.cp,
            -r * t.st * t.cp - d * t.st * t.sp,
            z,
            z,
            -d * t.cp,
            T::one(),
            -d * t.st * t.cp,
            -d * t.ct * t.sp,
        )
    }
}

fn check_force<T: Real>(field: &'static str, f: &Vector3<T>) -> Result<(), KinematicsError<T>> {
    match f.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(KinematicsError::NonFinite { field, value }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cos_third_acos_matches_libm_over_the_whole_range() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let h = -1.0 + 2.0 * f64::from(i) / 200_000.0;
            let err = (cos_third_acos(h) - (h.acos() / 3.0).cos()).abs();
            worst = worst.max(err);
        }
        assert!(worst < 4e-15, "{worst:e}");
        // The ends: cos(π/3) and cos 0.
        assert!((cos_third_acos(-1.0f64) - 0.5).abs() < 4e-15);
        assert!((cos_third_acos(1.0f64) - 1.0).abs() < 4e-15);
    }

    #[test]
    fn max_eigenvalue_matches_a_symmetric_eigen_decomposition() {
        let mut seed = 0x1234_5678_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..10_000 {
            let m = Matrix3::from_fn(|_, _| next());
            let g = m.transpose() * m;
            let want = g.symmetric_eigenvalues().max();
            let got = max_eigenvalue_sym(&g);
            assert!(
                (got - want).abs() <= 1e-12 * want.max(1.0),
                "{got} vs {want}"
            );
        }
        // Two equal top eigenvalues (h = -1): there λ depends on h through
        // √(1 + h) (as `acos` does), so a rounding of h in the last place
        // costs ~1e-8 of λ; the same bound holds for libm's acos.
        let g = Matrix3::from_diagonal(&Vector3::new(2.0f64, 2.0, 1.0));
        let lambda = max_eigenvalue_sym(&g);
        assert!((lambda - 2.0).abs() < 1e-7, "{lambda}");
        assert!((max_eigenvalue_sym(&Matrix3::<f64>::identity()) - 1.0).abs() < 1e-15);
    }
}
