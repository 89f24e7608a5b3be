//! Forward kinematics: servo angles to pose, by Newton's method on the three
//! loop-closure equations (KINEMATICS.md; no closed form exists, and the
//! paper gives none).
//!
//! ```text
//! g_i(x) = |A_i(x) - B_i(Θ_i)|² - L² = (a_i + l sΘ_i)² + (b_i + l cΘ_i)² - L²
//! x_{k+1} = x_k - G_x(x_k)⁻¹ g(x_k)
//! ```
//!
//! The step is measured in the scaled coordinates `(z_e, r θ_e, r ψ_e)` (m),
//! capped at r per iteration, and the iteration stops when it falls below
//! `1000 ε (L + l)`; Newton converges quadratically, so the last step leaves
//! an error of order its square. The solution is checked against the "+"
//! branch of every leg, so that `inverse(forward(Θ)) = Θ` whenever the
//! angles are in range.
//!
//! Which assembly mode Newton lands in depends on the initial guess: for a
//! geometry whose box crosses `det G_x = 0` (see [`super::workspace`]), FK
//! from the workspace centre can converge to the wrong one. Warm-start from
//! the last solution in a control loop.

use super::geometry::{Geometry, Leg};
use super::inverse::PoseTrig;
use super::jacobian::constraint_derivatives;
use super::ArmPose;
use crate::scalar::is_nan;
use crate::scalar::{lit, Real};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// Newton iterations allowed by [`Geometry::forward`].
pub const FK_MAX_ITERATIONS: usize = 50;

/// A converged forward-kinematics solution with its diagnostics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FkSolution<T: Real> {
    /// The pose.
    pub pose: ArmPose<T>,
    /// Parasitic translation x_e at the pose (eq. 3), m.
    pub x_e: T,
    /// Newton iterations used.
    pub iterations: usize,
    /// Largest loop-closure residual `| |A_i - B_i| - L |`, m.
    pub residual_m: T,
}

/// Why forward kinematics failed.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FkError<T: Real> {
    /// A servo angle or initial-guess coordinate is NaN or infinite.
    NonFinite {
        /// Which input (`theta1`..`theta3`, `initial.z_e`, ...).
        field: &'static str,
        /// The offending value.
        value: T,
    },
    /// No convergence within [`FK_MAX_ITERATIONS`].
    NoConvergence {
        /// Iterations run.
        iterations: usize,
        /// Largest loop-closure residual at the last iterate, m.
        residual_m: T,
        /// The last iterate.
        last: ArmPose<T>,
    },
    /// `G_x` is singular (to 1e-12 relative to its rows) at an iterate: a
    /// parallel singularity, or angles no pose closes.
    Singular {
        /// The iteration at which it happened (0 = the initial guess).
        iteration: usize,
        /// The iterate.
        at: ArmPose<T>,
    },
    /// Newton converged to a pose where a leg sits on its "−" root (the other
    /// working mode), so IK would not return the given angles.
    WrongBranch {
        /// The leg.
        leg: Leg,
        /// The converged pose.
        pose: ArmPose<T>,
    },
}

impl<T: Real + fmt::Display> fmt::Display for FkError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FkError::NonFinite { field, value } => write!(f, "{field} is not finite ({value})"),
            FkError::NoConvergence { iterations, residual_m, .. } => write!(
                f,
                "forward kinematics did not converge in {iterations} iterations (residual {residual_m} m)"
            ),
            FkError::Singular { iteration, at } => write!(
                f,
                "forward kinematics met a singular G_x at iteration {iteration} (z_e {}, theta_e {}, psi_e {})",
                at.z_e, at.theta_e, at.psi_e
            ),
            FkError::WrongBranch { leg, pose } => write!(
                f,
                "forward kinematics converged to the other working mode of {leg} (z_e {}, theta_e {}, psi_e {})",
                pose.z_e, pose.theta_e, pose.psi_e
            ),
        }
    }
}

impl<T: Real + fmt::Debug + fmt::Display> core::error::Error for FkError<T> {}

impl<T: Real> Geometry<T> {
    /// Forward kinematics: the pose whose IK gives `servo_angles_rad`, by
    /// Newton from `initial` (the workspace centre, or better the last
    /// solution). See [`Geometry::forward_detailed`].
    #[inline]
    pub fn forward(
        &self,
        servo_angles_rad: &[T; 3],
        initial: &ArmPose<T>,
    ) -> Result<ArmPose<T>, FkError<T>> {
        self.forward_detailed(servo_angles_rad, initial)
            .map(|s| s.pose)
    }

    /// Forward kinematics with iteration count and residual (module docs).
    /// The servo range is not checked: any angles some pose closes are
    /// accepted.
    pub fn forward_detailed(
        &self,
        servo_angles_rad: &[T; 3],
        initial: &ArmPose<T>,
    ) -> Result<FkSolution<T>, FkError<T>> {
        const NAMES: [&str; 3] = ["theta1", "theta2", "theta3"];
        for (field, value) in NAMES.into_iter().zip(*servo_angles_rad) {
            if !value.is_finite() {
                return Err(FkError::NonFinite { field, value });
            }
        }
        for (field, value) in [
            ("initial.z_e", initial.z_e),
            ("initial.theta_e", initial.theta_e),
            ("initial.psi_e", initial.psi_e),
        ] {
            if !value.is_finite() {
                return Err(FkError::NonFinite { field, value });
            }
        }
        let sc = servo_angles_rad.map(|a| a.sin_cos());
        let (l, big_l, r) = (self.l(), self.big_l(), self.r());
        let tol = lit::<T>(1e3) * T::default_epsilon() * (big_l + l);
        let max_step = r;
        let singular_rel = lit::<T>(1e-12);
        let mut x = *initial;
        for iteration in 0..FK_MAX_ITERATIONS {
            let t = PoseTrig::new(&x);
            let (a, b) = self.coefficients(x.z_e, &t);
            let g = residuals(l, big_l, &a, &b, &sc);
            let (gx, _) = constraint_derivatives(self, &t, &a, &b, &sc);
            let inv = match invert_checked(&gx, r, singular_rel) {
                Some(inv) => inv,
                None => return Err(FkError::Singular { iteration, at: x }),
            };
            let mut dx = -(inv * g);
            let scaled = dx[0].abs().max(r * dx[1].abs()).max(r * dx[2].abs());
            if !scaled.is_finite() {
                return Err(FkError::Singular { iteration, at: x });
            }
            if scaled > max_step {
                dx *= max_step / scaled;
            }
            x = ArmPose {
                z_e: x.z_e + dx[0],
                theta_e: x.theta_e + dx[1],
                psi_e: x.psi_e + dx[2],
            };
            if scaled <= tol {
                return self.finish(x, iteration + 1, &sc);
            }
        }
        let t = PoseTrig::new(&x);
        let (a, b) = self.coefficients(x.z_e, &t);
        Err(FkError::NoConvergence {
            iterations: FK_MAX_ITERATIONS,
            residual_m: max_residual_m(l, big_l, &a, &b, &sc),
            last: x,
        })
    }

    fn finish(
        &self,
        x: ArmPose<T>,
        iterations: usize,
        sc: &[(T, T); 3],
    ) -> Result<FkSolution<T>, FkError<T>> {
        let t = PoseTrig::new(&x);
        let (a, b) = self.coefficients(x.z_e, &t);
        let (l, big_l) = (self.l(), self.big_l());
        let branch_tol = lit::<T>(1e3) * T::default_epsilon();
        for leg in Leg::ALL {
            let i = leg.index();
            let (s, c) = sc[i];
            // G_Θ_i / (2 l ρ_i) = -sin α_i: must be <= 0 on the "+" branch.
            let rho = (a[i] * a[i] + b[i] * b[i]).sqrt();
            if a[i] * c - b[i] * s > branch_tol * rho {
                return Err(FkError::WrongBranch { leg, pose: x });
            }
        }
        Ok(FkSolution {
            pose: x,
            x_e: -self.r() * t.st * t.sp,
            iterations,
            residual_m: max_residual_m(l, big_l, &a, &b, sc),
        })
    }

    /// Largest loop-closure residual `| |A_i - B_i| - L |` (m) of the three
    /// legs at `pose` with servo angles `servo_angles_rad`, computed from the
    /// joint positions themselves (not from the a_i, b_i, c_i reduction), so
    /// it checks the whole derivation.
    pub fn loop_closure_residuals_m(&self, pose: &ArmPose<T>, servo_angles_rad: &[T; 3]) -> [T; 3] {
        let (r, b, l, big_l) = (self.r(), self.b(), self.l(), self.big_l());
        let rot = self.end_effector_rotation_manipulator(pose);
        let centre = self.centre_position_manipulator(pose);
        let z = T::zero();
        let radial = [
            Vector3::new(T::one(), z, z),
            Vector3::new(z, T::one(), z),
            Vector3::new(-T::one(), z, z),
        ];
        let mut out = [z; 3];
        for i in 0..3 {
            let a_i = centre + rot * (radial[i] * r);
            let (s, c) = servo_angles_rad[i].sin_cos();
            let b_i = radial[i] * b + (radial[i] * c + Vector3::z() * s) * l;
            out[i] = ((a_i - b_i).norm() - big_l).abs();
        }
        out
    }
}

#[inline]
fn residuals<T: Real>(l: T, big_l: T, a: &[T; 3], b: &[T; 3], sc: &[(T, T); 3]) -> Vector3<T> {
    let f = |i: usize| {
        let (s, c) = sc[i];
        let (p, q) = (a[i] + l * s, b[i] + l * c);
        p * p + q * q - big_l * big_l
    };
    Vector3::new(f(0), f(1), f(2))
}

fn max_residual_m<T: Real>(l: T, big_l: T, a: &[T; 3], b: &[T; 3], sc: &[(T, T); 3]) -> T {
    let g = residuals(l, big_l, a, b, sc);
    let mut worst = T::zero();
    for i in 0..3 {
        let r = ((g[i] + big_l * big_l).max(T::zero()).sqrt() - big_l).abs();
        // NaN only from overflow far from any solution.
        worst = if is_nan(r) {
            crate::scalar::infinity()
        } else {
            worst.max(r)
        };
    }
    worst
}

/// `G_x⁻¹`, or `None` when `|det|` of the scaled matrix `G_x diag(1, 1/r,
/// 1/r)` is below `rel` times the product of its row norms (Hadamard's
/// bound), i.e. the rows are nearly dependent.
#[inline]
fn invert_checked<T: Real>(gx: &Matrix3<T>, r: T, rel: T) -> Option<Matrix3<T>> {
    // det and the adjugate of G_x; scaling columns 1 and 2 by 1/r scales
    // det by 1/r² and leaves the row-norm test scale-free.
    let m = gx;
    let adj = Matrix3::new(
        m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)],
        m[(0, 2)] * m[(2, 1)] - m[(0, 1)] * m[(2, 2)],
        m[(0, 1)] * m[(1, 2)] - m[(0, 2)] * m[(1, 1)],
        m[(1, 2)] * m[(2, 0)] - m[(1, 0)] * m[(2, 2)],
        m[(0, 0)] * m[(2, 2)] - m[(0, 2)] * m[(2, 0)],
        m[(0, 2)] * m[(1, 0)] - m[(0, 0)] * m[(1, 2)],
        m[(1, 0)] * m[(2, 1)] - m[(1, 1)] * m[(2, 0)],
        m[(0, 1)] * m[(2, 0)] - m[(0, 0)] * m[(2, 1)],
        m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)],
    );
    let det = m[(0, 0)] * adj[(0, 0)] + m[(0, 1)] * adj[(1, 0)] + m[(0, 2)] * adj[(2, 0)];
    let inv_r2 = T::one() / (r * r);
    let row2 =
        |i: usize| m[(i, 0)] * m[(i, 0)] + (m[(i, 1)] * m[(i, 1)] + m[(i, 2)] * m[(i, 2)]) * inv_r2;
    // |det G̃_x| <= rel ∏ |row_i(G̃_x)|, squared to avoid the square roots.
    let scaled_det = det * inv_r2;
    if is_nan(det) || scaled_det * scaled_det <= rel * rel * row2(0) * row2(1) * row2(2) {
        return None;
    }
    let inv = adj / det;
    inv.iter().all(|v| v.is_finite()).then_some(inv)
}
