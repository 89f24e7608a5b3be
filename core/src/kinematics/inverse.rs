//! Closed-form inverse kinematics (paper section III-A-2, with the a_2 of
//! KINEMATICS.md) and the parasitic translation (eq. 3).
//!
//! Per leg, the loop closure `|A_i - B_i| = L` with
//! `B_i = C_i + l (cos Θ_i ê_i + sin Θ_i ẑ)` reduces to
//!
//! ```text
//! a_i sin Θ_i + b_i cos Θ_i = c_i,   c_i = (L² - a_i² - b_i² - l²) / (2 l)
//! a_1 = -z_e + r sθ_e            b_1 = b - r (cθ_e - sψ_e sθ_e)
//! a_2 = -z_e - r cθ_e sψ_e       b_2 = b - r cψ_e          (paper's a_2 is wrong)
//! a_3 = -z_e - r sθ_e            b_3 = b - r (cθ_e + sψ_e sθ_e)
//! ```
//!
//! With `ρ² = a² + b²` and `s = sqrt(ρ² - c²)`, the two roots
//! `Θ = atan2(a, b) ± acos(c/ρ)` are, without the acos and without the
//! paper's special case b_i = 0,
//!
//! ```text
//! Θ₊ = atan2(a c + b s, b c - a s)      ("+" root, the paper's n = 0)
//! Θ₋ = atan2(a c - b s, b c + a s)
//! ```
//!
//! **Branch choice.** The arm is assembled in the working mode of the "+"
//! root (`Θ₊ - atan2(a, b) = +acos(c/ρ) ∈ [0, π]`, so `G_Θ <= 0`), the one
//! FK, the Jacobian and the torque maps assume, and over the box it is the
//! root in [-π/2, π/2] wherever the pose is reachable. So the answer is
//! always Θ₊, never swapped for Θ₋: that is the other working mode, reached
//! only through a leg's stretched (`acos = π`) or folded (`acos = 0`) serial
//! singularity, where the two roots meet. Where Θ₋ lies in the servo range
//! too, the arm could be in either mode (the servos are torque-limited and
//! back-drivable), and IK says so with [`IkError::Ambiguous`] rather than
//! guessing (KINEMATICS.md). Because the roots meet at the serial
//! singularities, this rule also fences them off: inside the servo range a
//! leg becomes ambiguous before it can stretch or fold, so every boundary of
//! the reachable set in the box is a servo limit ([`IkError::OutOfRange`])
//! or an ambiguity surface (tested). Where Θ₊ is out of range the pose is
//! unreachable whatever Θ₋ does. A servo range wider than π would make most
//! poses ambiguous: with both working modes in reach, the pose alone does
//! not determine the servo angles.
//!
//! **Cost.** One `sin_cos` per pose angle (shared by the legs), and per leg
//! one `sqrt` and one `atan2` (an fdlibm-accurate version with a single
//! division, in `fast_math`); the "−" root's range test needs no
//! trigonometry.

use super::geometry::{Geometry, Leg};
use super::ArmPose;
use crate::fast_math::{atan2, atan2_lanes, sin_cos};
use crate::scalar::{all_finite, Real};
use crate::scalar::{infinity, is_nan};
use core::fmt;
use nalgebra::Vector3;

/// Servo angles for one pose.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IkSolution<T: Real> {
    /// Θ_1..3, rad, each in the servo range.
    pub servo_angles_rad: [T; 3],
    /// Parasitic translation `x_e = -r sθ_e sψ_e` (eq. 3 with
    /// KINEMATICS.md's sign), m.
    pub x_e: T,
    /// The tool tip in the manipulator frame at this pose, m (the same as
    /// [`Geometry::tip_position_manipulator`], from the IK's own sines and
    /// cosines): the contact lever of eq. 8 without a second evaluation.
    pub tip_manipulator: Vector3<T>,
}

/// Why a pose has no servo angles. Every variant names the leg and the value.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum IkError<T> {
    /// A pose coordinate is NaN or infinite.
    NonFinite {
        /// `z_e`, `theta_e` or `psi_e`.
        field: &'static str,
        /// The offending value.
        value: T,
    },
    /// The leg cannot close: `|c_i| / sqrt(a_i² + b_i²) > 1` (the platform
    /// joint is out of the leg's reach, too near or too far).
    NoRealRoot {
        /// The leg.
        leg: Leg,
        /// `|c_i| / sqrt(a_i² + b_i²)`, > 1.
        ratio: T,
    },
    /// The leg closes but its "+" root is outside the servo range.
    OutOfRange {
        /// The leg.
        leg: Leg,
        /// The "+" root, rad, in (-π, π].
        angle: T,
    },
    /// Both roots lie in the servo range: the leg's working mode cannot be
    /// told from the pose (module docs).
    Ambiguous {
        /// The leg.
        leg: Leg,
        /// The "+" root, rad (the assembled working mode).
        plus: T,
        /// The "−" root, rad.
        minus: T,
    },
    /// `A_i = C_i`: the leg's angle is undetermined (only when L = l).
    Degenerate {
        /// The leg.
        leg: Leg,
    },
}

impl<T> IkError<T> {
    /// The leg at fault, if the error is a leg's.
    pub fn leg(&self) -> Option<Leg> {
        match self {
            IkError::NonFinite { .. } => None,
            IkError::NoRealRoot { leg, .. }
            | IkError::OutOfRange { leg, .. }
            | IkError::Ambiguous { leg, .. }
            | IkError::Degenerate { leg } => Some(*leg),
        }
    }
}

impl<T: fmt::Display> fmt::Display for IkError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IkError::NonFinite { field, value } => {
                write!(f, "pose {field} is not finite ({value})")
            }
            IkError::NoRealRoot { leg, ratio } => {
                write!(f, "{leg} cannot close: |c|/sqrt(a^2+b^2) = {ratio} > 1")
            }
            IkError::OutOfRange { leg, angle } => {
                write!(
                    f,
                    "{leg} servo angle {angle} rad is outside the servo range"
                )
            }
            IkError::Ambiguous { leg, plus, minus } => write!(
                f,
                "{leg} is ambiguous: both roots {plus} and {minus} rad are in the servo range"
            ),
            IkError::Degenerate { leg } => write!(f, "{leg} is degenerate (A_i = C_i)"),
        }
    }
}

impl<T: fmt::Debug + fmt::Display> core::error::Error for IkError<T> {}

/// Sines and cosines of a pose's angles, computed once per pose.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PoseTrig<T> {
    pub st: T,
    pub ct: T,
    pub sp: T,
    pub cp: T,
}

impl<T: Real> PoseTrig<T> {
    #[inline]
    pub fn new(pose: &ArmPose<T>) -> Self {
        let (st, ct) = sin_cos(pose.theta_e);
        let (sp, cp) = sin_cos(pose.psi_e);
        Self { st, ct, sp, cp }
    }
}

/// The roots of one leg's closure equation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum LegRoots<T> {
    /// Real roots: the "+" root angle, and the "−" root when the "+" root
    /// and it are both in the servo range.
    Real {
        /// Θ₊, rad.
        plus: T,
        /// sin Θ₊.
        sin: T,
        /// cos Θ₊.
        cos: T,
        /// Θ₋ when it lies in the servo range too (and Θ₊ does).
        minus_in_range: Option<T>,
    },
    /// `|c|/ρ > 1`.
    NoRoot { ratio: T },
    /// ρ = 0 (A_i = C_i).
    Degenerate,
}

impl<T: Real> Geometry<T> {
    /// The coefficients `(a_i, b_i)` of the three legs (module docs), from
    /// the pose's extension and its precomputed sines and cosines.
    #[inline]
    pub(crate) fn coefficients(&self, z_e: T, t: &PoseTrig<T>) -> ([T; 3], [T; 3]) {
        let (r, b) = (self.r(), self.b());
        let a = [-z_e + r * t.st, -z_e - r * t.ct * t.sp, -z_e - r * t.st];
        let sp_st = t.sp * t.st;
        let bb = [b - r * (t.ct - sp_st), b - r * t.cp, b - r * (t.ct + sp_st)];
        (a, bb)
    }

    /// The coefficients `(a_i, b_i, c_i)` of leg `leg` at `pose` (module
    /// docs; KINEMATICS.md's corrected a_2). For tests and inspection.
    pub fn leg_coefficients(&self, pose: &ArmPose<T>, leg: Leg) -> (T, T, T) {
        let (a, b) = self.coefficients(pose.z_e, &PoseTrig::new(pose));
        let (a, b) = (a[leg.index()], b[leg.index()]);
        (a, b, self.closure(a, b).1)
    }

    /// [`Self::leg_coefficients`] of the three legs, in leg order, from one
    /// evaluation of the pose's sines and cosines.
    pub fn legs_coefficients(&self, pose: &ArmPose<T>) -> [(T, T, T); 3] {
        let (a, b) = self.coefficients(pose.z_e, &PoseTrig::new(pose));
        [0, 1, 2].map(|i| (a[i], b[i], self.closure(a[i], b[i]).1))
    }

    /// Whether `angle` is in the servo range (inclusive).
    #[inline]
    pub(crate) fn in_servo_range(&self, angle: T) -> bool {
        angle >= self.config().servo_min_rad && angle <= self.config().servo_max_rad
    }

    /// Whether the angle with `(sin, cos) = (s, c) / ρ²` is in the servo
    /// range, without computing it: `cos(Θ - mid) >= cos(half width)`. Agrees
    /// with [`Self::in_servo_range`] up to rounding at the limits.
    #[inline]
    pub(crate) fn in_servo_range_sc(&self, s: T, c: T, rho2: T) -> bool {
        let (cos_mid, sin_mid, cos_half) = self.servo_mid_trig();
        c * cos_mid + s * sin_mid >= rho2 * cos_half
    }

    /// Signed distance of `angle` to the servo range: positive inside (to the
    /// nearer limit), negative outside.
    #[inline]
    pub(crate) fn servo_margin(&self, angle: T) -> T {
        (angle - self.config().servo_min_rad).min(self.config().servo_max_rad - angle)
    }

    /// `c_i` and the discriminant `ρ² - c²` of leg `(a, b)`, with `ρ²`.
    #[inline(always)]
    fn closure(&self, a: T, b: T) -> (T, T, T) {
        let (k, inv_2l) = self.closure_constants();
        let rho2 = a * a + b * b;
        let c = (k - rho2) * inv_2l;
        (rho2, c, rho2 - c * c)
    }

    /// The roots of the three legs from their `(a_i, b_i)`. The legs are
    /// computed in lockstep (arrays, branch-free `atan2` lanes) so their
    /// latency chains overlap.
    #[inline(always)]
    pub(crate) fn legs_roots(&self, a: &[T; 3], b: &[T; 3]) -> [LegRoots<T>; 3] {
        let zero = T::zero();
        let mut rho2 = [zero; 3];
        let mut disc = [zero; 3];
        let (mut sp, mut cp, mut sm, mut cm) = ([zero; 3], [zero; 3], [zero; 3], [zero; 3]);
        let mut c = [zero; 3];
        for i in 0..3 {
            (rho2[i], c[i], disc[i]) = self.closure(a[i], b[i]);
            let s = disc[i].max(zero).sqrt();
            // (ρ² sin Θ₊, ρ² cos Θ₊) and the same for Θ₋.
            (sp[i], cp[i]) = (a[i] * c[i] + b[i] * s, b[i] * c[i] - a[i] * s);
            (sm[i], cm[i]) = (a[i] * c[i] - b[i] * s, b[i] * c[i] + a[i] * s);
        }
        let plus = atan2_lanes(sp, cp);
        let mut out = [LegRoots::Degenerate; 3];
        for i in 0..3 {
            out[i] = if is_nan(disc[i]) || disc[i] < zero {
                // NaN only from overflow (a finite but huge pose): report an
                // infinite ratio rather than NaN.
                let ratio = c[i].abs() / rho2[i].sqrt();
                LegRoots::NoRoot {
                    ratio: if is_nan(ratio) { infinity() } else { ratio },
                }
            } else if rho2[i] == zero {
                LegRoots::Degenerate
            } else {
                let minus_in_range = if self.in_servo_range(plus[i])
                    && self.in_servo_range_sc(sm[i], cm[i], rho2[i])
                {
                    Some(atan2(sm[i], cm[i]))
                } else {
                    None
                };
                let inv = T::one() / rho2[i];
                LegRoots::Real {
                    plus: plus[i],
                    sin: sp[i] * inv,
                    cos: cp[i] * inv,
                    minus_in_range,
                }
            };
        }
        out
    }

    /// The three legs' roots at `pose` (finite pose assumed).
    #[inline]
    pub(crate) fn all_roots(&self, pose: &ArmPose<T>) -> ([LegRoots<T>; 3], PoseTrig<T>) {
        let t = PoseTrig::new(pose);
        let (a, b) = self.coefficients(pose.z_e, &t);
        (self.legs_roots(&a, &b), t)
    }

    /// Parasitic translation `x_e = -r sθ_e sψ_e` (eq. 3; the paper prints
    /// `+r sθ_e sψ_e` in its own sign convention). Keeps A_2 in the plane x = 0.
    #[inline]
    pub fn parasitic_x(&self, pose: &ArmPose<T>) -> T {
        -self.r() * pose.theta_e.sin() * pose.psi_e.sin()
    }

    /// Inverse kinematics: servo angles Θ_1..3 for `pose` (paper section
    /// III-A-2, KINEMATICS.md's coefficients), closed form, "+" root (module
    /// docs). Legs are checked in order 1, 2, 3; the first failure is
    /// returned.
    ///
    /// The common case, a reachable pose, runs straight through: the three
    /// legs' success tests are folded into one flag and branched on once.
    /// Any failure (or a non-finite pose) is re-derived leg by leg on a cold
    /// path from the same arithmetic, so the error, and the angles it
    /// carries, are those of [`Self::inverse_checked`] bit for bit.
    #[inline]
    pub fn inverse(&self, pose: &ArmPose<T>) -> Result<IkSolution<T>, IkError<T>> {
        self.inverse_inline(pose)
    }

    /// [`Self::inverse`], always inlined: for the controllers' step, where
    /// an out-of-line call would spill every live float around it (all
    /// vector registers are caller-saved) and keep the IK's chain from
    /// interleaving with the base's laws.
    #[inline(always)]
    pub(crate) fn inverse_inline(&self, pose: &ArmPose<T>) -> Result<IkSolution<T>, IkError<T>> {
        let zero = T::zero();
        if !all_finite(&[pose.z_e, pose.theta_e, pose.psi_e]) {
            return self.inverse_checked(pose);
        }
        let t = PoseTrig::new(pose);
        let (a, b) = self.coefficients(pose.z_e, &t);
        let (mut sp, mut cp, mut sm, mut cm) = ([zero; 3], [zero; 3], [zero; 3], [zero; 3]);
        let mut rho2 = [zero; 3];
        let mut closes = true;
        for i in 0..3 {
            let (r2, c, disc) = self.closure(a[i], b[i]);
            // False for a NaN discriminant (overflow) as for a negative one.
            closes &= (disc >= zero) & (r2 != zero);
            let s = disc.max(zero).sqrt();
            rho2[i] = r2;
            (sp[i], cp[i]) = (a[i] * c + b[i] * s, b[i] * c - a[i] * s);
            (sm[i], cm[i]) = (a[i] * c - b[i] * s, b[i] * c + a[i] * s);
        }
        let plus = atan2_lanes(sp, cp);
        let mut unique = true;
        for i in 0..3 {
            unique &= self.in_servo_range(plus[i]) & !self.in_servo_range_sc(sm[i], cm[i], rho2[i]);
        }
        if !(closes & unique) {
            return self.inverse_checked(pose);
        }
        Ok(IkSolution {
            servo_angles_rad: plus,
            x_e: -self.r() * t.st * t.sp,
            tip_manipulator: self.tip_from_trig(pose.z_e, &t),
        })
    }

    /// [`Self::inverse`] leg by leg, every test in its own branch: the
    /// reference the fast path defers to whenever it does not succeed, and
    /// which the tests compare it against.
    #[cold]
    #[inline(never)]
    pub fn inverse_checked(&self, pose: &ArmPose<T>) -> Result<IkSolution<T>, IkError<T>> {
        check_pose(pose)?;
        let (roots, t) = self.all_roots(pose);
        let mut angles = [T::zero(); 3];
        for leg in Leg::ALL {
            angles[leg.index()] = leg_angle(self, leg, roots[leg.index()])?;
        }
        Ok(IkSolution {
            servo_angles_rad: angles,
            x_e: -self.r() * t.st * t.sp,
            tip_manipulator: self.tip_from_trig(pose.z_e, &t),
        })
    }

    /// Whether `pose` is reachable (IK succeeds).
    #[inline]
    pub fn is_reachable(&self, pose: &ArmPose<T>) -> bool {
        self.inverse(pose).is_ok()
    }
}

/// The servo angle of one leg from its roots, or why there is none.
#[inline]
pub(crate) fn leg_angle<T: Real>(
    g: &Geometry<T>,
    leg: Leg,
    roots: LegRoots<T>,
) -> Result<T, IkError<T>> {
    match roots {
        LegRoots::NoRoot { ratio } => Err(IkError::NoRealRoot { leg, ratio }),
        LegRoots::Degenerate => Err(IkError::Degenerate { leg }),
        LegRoots::Real {
            plus,
            minus_in_range,
            ..
        } => {
            if !g.in_servo_range(plus) {
                Err(IkError::OutOfRange { leg, angle: plus })
            } else if let Some(minus) = minus_in_range {
                Err(IkError::Ambiguous { leg, plus, minus })
            } else {
                Ok(plus)
            }
        }
    }
}

/// Rejects a non-finite pose, naming the coordinate.
#[inline]
pub(crate) fn check_pose<T: Real>(pose: &ArmPose<T>) -> Result<(), IkError<T>> {
    for (field, value) in [
        ("z_e", pose.z_e),
        ("theta_e", pose.theta_e),
        ("psi_e", pose.psi_e),
    ] {
        if !value.is_finite() {
            return Err(IkError::NonFinite { field, value });
        }
    }
    Ok(())
}

impl<T: Real> Geometry<T> {
    /// Both roots `(Θ₊, Θ₋)` of leg `leg` at `pose` in (-π, π], regardless
    /// of the servo range, or `None` if the pose is not finite or the leg
    /// cannot close. Bit-identical to the angles [`Geometry::inverse`] and
    /// [`IkError::Ambiguous`] report.
    pub fn leg_roots_rad(&self, pose: &ArmPose<T>, leg: Leg) -> Option<(T, T)> {
        check_pose(pose).ok()?;
        let (a, b) = self.coefficients(pose.z_e, &PoseTrig::new(pose));
        let (a, b) = (a[leg.index()], b[leg.index()]);
        let (rho2, c, disc) = self.closure(a, b);
        if is_nan(disc) || disc < T::zero() || rho2 == T::zero() {
            return None;
        }
        let s = disc.sqrt();
        Some((
            atan2(a * c + b * s, b * c - a * s),
            atan2(a * c - b * s, b * c + a * s),
        ))
    }
}
