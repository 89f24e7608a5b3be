//! Thrust-vector decomposition (paper section IV-A, after eq. 9, following
//! its ref. \[29\]):
//!
//! ```text
//! λ = ‖Λ‖,   Λ̂ = R_z(ψ_d)ᵀ Λ / λ,   φ_d = -asin(Λ̂₂),   θ_d = atan2(Λ̂₁, Λ̂₃)
//! ```
//!
//! so that `R_z(ψ_d) R_y(θ_d) R_x(φ_d) e3 λ = Λ` (the paper writes
//! `tan⁻¹(Λ̂₁/Λ̂₃)`; atan2 is the same on `Λ̂₃ > 0` and defined everywhere).
//!
//! # Where the paper is silent: the thrust saturation
//!
//! A quadrotor cannot push down, cannot tilt past its attitude loop's limit
//! and has a finite collective thrust; eq. 9 knows none of this. Every
//! controller of the workspace that saturates (the paper family, the QP
//! variants' fallback and snap, force-pi, lee-se3, and px4-cascade after
//! its own PX4 stages) maps its demanded thrust vector through one
//! function, [`ThrustLimits::saturate`], onto the feasible set
//!
//! ```text
//! C = { f :  f_z >= λ_min,   ‖(f_x, f_y)‖ <= tan α_max · f_z,   ‖f‖ <= λ_max }
//! ```
//!
//! `C` is the convex version of `F = {λ_min <= ‖f‖ <= λ_max, tilt(f) <= α_max}`
//! (the norm's lower bound is not convex; `f_z >= λ_min` is its inner bound,
//! and the one the QP variants' thrust block has always used). `C ⊂ F`, and
//! `F \ C` is the sliver `λ_min cos α_max <= f_z < λ_min` at the cone's
//! bottom, demands that fall at more than `(1 − λ_min/mg)` of g.
//!
//! **The rule: vertical priority** (PX4's, `PositionControl::_velocityControl`,
//! "prioritize vertical control", and `_accelerationControl`; PX4-Autopilot
//! `src/modules/mc_pos_control/PositionControl/PositionControl.cpp`). With
//! `h = ‖(Λ_x, Λ_y)‖`:
//!
//! ```text
//! f_z  = clamp(Λ_z, λ_min, λ_max)                                 (vertical first)
//! r    = min(tan α_max · f_z,  √(λ_max² − f_z²))                  (what is left)
//! f_xy = Λ_xy · min(1, r / h)                                      (horizontal within it)
//! ```
//!
//! Derivation. Vertical priority is the lexicographic program "first make
//! `|f_z − Λ_z|` least over `C`, then `‖f_xy − Λ_xy‖` least among those
//! minimisers" (a two-level hierarchical QP: Kanoun, Lamiraux and Wieber,
//! IEEE T-RO 27(4), 2011; Escande, Mansard and Wieber, IJRR 33(7), 2014).
//! Its first level is one-dimensional: every height in `[λ_min, λ_max]` is
//! feasible with `f_xy = 0`, and no other is, so its minimiser is the clamp.
//! At that height the slice of `C` is the disc of radius `r` (the tilt cone
//! and the ball, each a disc about the z axis), and the nearest point of a
//! disc is the radial clamp. Hence the three lines above, exactly.
//!
//! What it guarantees, each held by a test below:
//!
//! - **Inside `C` the demand is returned bit for bit**: eq. 9 is the paper's
//!   law there. Of `F` only the sliver `F \ C` moves (its vertical rises to
//!   `λ_min`, by at most `λ_min (1 − cos α_max)`); no reproduce figure visits
//!   it.
//! - **A downward demand is never an upward push.** `Λ_z <= λ_min` gives
//!   `f_z = λ_min` exactly: a level attitude at `λ_min`, or a tilt towards
//!   the horizontal demand of at most `λ_min tan α_max`. (The tilt rule this
//!   replaced turned the vector to `α_max` *keeping its magnitude*, so a
//!   demand of −70 N became 58 N upwards and the vehicle climbed away.)
//! - **Monotone**: for a fixed horizontal demand, `f_z` never decreases as
//!   `Λ_z` grows.
//! - **The QP variants realise the same rule** (`apm-qp-admittance`'s
//!   program: its first level is the bounds of its vertical row, its second
//!   the weighted horizontal distance), so with only thrust constraints
//!   active their command equals this function on the program's limits.
//!
//! Where it differs from PX4, and why: PX4 keeps a horizontal margin
//! (`MPC_THR_XY_MARG`) below full thrust and bounds the collective (`‖f‖`)
//! from below along a tilted axis; here the rule is the plain lexicographic
//! one, which a convex program can state exactly. px4-cascade keeps PX4's
//! own stages (it is the PX4 baseline) and its output then passes through
//! this function, which leaves it unchanged except in the sliver.
//!
//! A finite vector so large that its norm overflows (only a constraint
//! layer or a future law could hand one over: eq. 9 cannot inside the input
//! envelope of [`crate::safety`]) takes the same rule: the clamp and the
//! horizontal direction need no norm of the whole vector.
//!
//! Each limit hit sets its bit in the returned [`ActiveSet`]
//! (`THRUST_MIN`, `THRUST_TILT`, `THRUST_MAGNITUDE`), and the step's status
//! becomes `Saturated`.

use crate::fast_math::{atan2_lanes, sin_cos};
use crate::interface::ActiveSet;
use crate::scalar::Real;
use core::fmt;
use nalgebra::Vector3;

/// Limits of the safe output.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrustLimits<T> {
    /// λ_min, N (> 0).
    pub min_thrust_n: T,
    /// λ_max, N (> λ_min).
    pub max_thrust_n: T,
    /// α_max, rad, in (0, π/2).
    pub max_tilt_rad: T,
}

/// Which limit is invalid, with its value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ThrustLimitsError<T> {
    /// λ_min not positive.
    MinThrust(T),
    /// λ_max not above λ_min.
    MaxThrust(T),
    /// α_max not in (0, π/2).
    MaxTilt(T),
}

impl<T: fmt::Display> fmt::Display for ThrustLimitsError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ThrustLimitsError::MinThrust(v) => write!(f, "min thrust {v} N must be positive"),
            ThrustLimitsError::MaxThrust(v) => write!(f, "max thrust {v} N must exceed min thrust"),
            ThrustLimitsError::MaxTilt(v) => write!(f, "max tilt {v} rad must be in (0, pi/2)"),
        }
    }
}

impl<T: Real> ThrustLimits<T> {
    /// Checks `0 < λ_min < λ_max` and `0 < α_max < π/2`.
    pub fn validate(&self) -> Result<(), ThrustLimitsError<T>> {
        if !(self.min_thrust_n.is_finite() && self.min_thrust_n > T::zero()) {
            return Err(ThrustLimitsError::MinThrust(self.min_thrust_n));
        }
        if !(self.max_thrust_n.is_finite() && self.max_thrust_n > self.min_thrust_n) {
            return Err(ThrustLimitsError::MaxThrust(self.max_thrust_n));
        }
        if !(self.max_tilt_rad > T::zero() && self.max_tilt_rad < T::frac_pi_2()) {
            return Err(ThrustLimitsError::MaxTilt(self.max_tilt_rad));
        }
        Ok(())
    }

    /// Whether Λ lies strictly inside `C` (module doc): the region where
    /// the decomposition is the paper's, untouched, with a margin.
    pub fn strictly_inside(&self, lam: &Vector3<T>) -> bool {
        let n = lam.norm();
        lam.z > self.min_thrust_n && n < self.max_thrust_n && {
            let (st, ct) = sin_cos(self.max_tilt_rad);
            lam.xy().norm() * ct < st * lam.z
        }
    }

    /// Whether Λ lies in the closed feasible set `C` (module doc), where
    /// [`Self::saturate`] returns it unchanged.
    pub fn contains(&self, lam: &Vector3<T>) -> bool {
        self.contains_with_tilt(lam, self.tilt_sin_cos())
    }

    /// [`Self::contains`] with `(sin α_max, cos α_max)` precomputed: `h / Λ_z
    /// <= tan α_max` as `h cos α_max <= Λ_z sin α_max`, squared to keep the
    /// square root `h` off the common path.
    #[inline(always)]
    fn contains_with_tilt(&self, lam: &Vector3<T>, (st, ct): (T, T)) -> bool {
        let h2 = lam.x * lam.x + lam.y * lam.y;
        lam.z >= self.min_thrust_n
            && h2 * ct * ct <= st * st * lam.z * lam.z
            && h2 + lam.z * lam.z <= self.max_thrust_n * self.max_thrust_n
    }

    /// `(sin α_max, cos α_max)`, for [`Self::saturate_with_tilt`] (a
    /// controller computes it once).
    pub fn tilt_sin_cos(&self) -> (T, T) {
        sin_cos(self.max_tilt_rad)
    }

    /// The vertical-priority saturation of Λ onto `C` (module doc) and the
    /// limits hit. `lam` must be finite (as [`decompose`] checks); a NaN
    /// gives a NaN, never a panic.
    pub fn saturate(&self, lam: &Vector3<T>) -> (Vector3<T>, ActiveSet) {
        self.saturate_with_tilt(lam, self.tilt_sin_cos())
    }

    /// [`Self::saturate`] with `(sin α_max, cos α_max)` precomputed
    /// ([`Self::tilt_sin_cos`]).
    pub fn saturate_with_tilt(&self, lam: &Vector3<T>, tilt: (T, T)) -> (Vector3<T>, ActiveSet) {
        let (v, _, active) = self.saturate_with_norm(lam, tilt);
        (v, active)
    }

    /// [`Self::saturate_with_tilt`], and the saturated vector's magnitude.
    #[inline]
    fn saturate_with_norm(&self, lam: &Vector3<T>, tilt: (T, T)) -> (Vector3<T>, T, ActiveSet) {
        // Inside C: the demand itself, with the norm the paper's λ = ‖Λ‖.
        if self.contains_with_tilt(lam, tilt) {
            return (*lam, lam.norm(), ActiveSet::default());
        }
        self.saturate_outside(lam, tilt)
    }

    /// The three lines of the module doc, for a demand outside `C`.
    #[cold]
    #[inline(never)]
    fn saturate_outside(&self, lam: &Vector3<T>, (st, ct): (T, T)) -> (Vector3<T>, T, ActiveSet) {
        let mut active = ActiveSet::default();
        let (lo, hi) = (self.min_thrust_n, self.max_thrust_n);
        // Level 1: the vertical, clamped into [λ_min, λ_max].
        let z = if lam.z < lo {
            active.insert(ActiveSet::THRUST_MIN);
            lo
        } else if lam.z > hi {
            active.insert(ActiveSet::THRUST_MAGNITUDE);
            hi
        } else {
            lam.z
        };
        // Level 2: the horizontal, radially clamped into the slice of C at
        // that height: the tilt cone's disc and the ball's, the smaller.
        let r_tilt = z * st / ct;
        let r_ball = (hi * hi - z * z).max(T::zero()).sqrt();
        let (r, bit) = if r_tilt <= r_ball {
            (r_tilt, ActiveSet::THRUST_TILT)
        } else {
            (r_ball, ActiveSet::THRUST_MAGNITUDE)
        };
        // The horizontal direction without the norm of Λ_xy itself, which
        // may overflow: scaled by its largest entry first (a, in [1, √2]·a).
        let a = lam.x.abs().max(lam.y.abs());
        let (mut x, mut y) = (lam.x, lam.y);
        if a > T::zero() {
            let (ux, uy) = (lam.x / a, lam.y / a);
            let un = (ux * ux + uy * uy).sqrt();
            if a * un > r {
                active.insert(bit);
                let k = r / un;
                (x, y) = (ux * k, uy * k);
            }
        }
        let v = Vector3::new(x, y, z);
        (v, v.norm(), active)
    }
}

/// The attitude setpoint and thrust the inner loop receives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decomposed<T: Real> {
    /// λ, N.
    pub thrust_n: T,
    /// (φ_d, θ_d, ψ_d), rad.
    pub attitude_rpy: [T; 3],
    /// The thrust vector actually decomposed (limited), world, N.
    pub thrust_vector_world: Vector3<T>,
    /// Limits hit (empty inside them).
    pub active: ActiveSet,
}

/// Decomposes `Λ` for yaw `ψ_d`; `None` only for non-finite input.
#[inline]
pub fn decompose<T: Real>(
    lam: &Vector3<T>,
    yaw: T,
    limits: &ThrustLimits<T>,
) -> Option<Decomposed<T>> {
    decompose_with_tilt(lam, yaw, limits, limits.tilt_sin_cos())
}

/// [`decompose`] with the tilt limit's `(sin, cos)` precomputed
/// ([`ThrustLimits::tilt_sin_cos`]).
#[inline(always)]
pub fn decompose_with_tilt<T: Real>(
    lam: &Vector3<T>,
    yaw: T,
    limits: &ThrustLimits<T>,
    tilt: (T, T),
) -> Option<Decomposed<T>> {
    if !(lam.iter().all(|v| v.is_finite()) && yaw.is_finite()) {
        return None;
    }
    let (v, thrust, active) = limits.saturate_with_norm(lam, tilt);
    Some(Decomposed {
        thrust_n: thrust,
        attitude_rpy: attitude_of(&v, yaw),
        thrust_vector_world: v,
        active,
    })
}

/// `(φ_d, θ_d, ψ_d)` of the module doc for a thrust vector `v` with
/// `v_z > 0`. λ Λ̂ = R_z(ψ)ᵀ Λ: atan2 is scale-free, so the angles need no
/// division by λ; φ_d = -asin(Λ̂₂) as -atan2(Λ̂₂, √(Λ̂₁² + Λ̂₃²)) (the same on
/// a unit vector, better conditioned near ±π/2), in one pair of atan2 lanes
/// with θ_d.
#[inline(always)]
fn attitude_of<T: Real>(v: &Vector3<T>, yaw: T) -> [T; 3] {
    let (s, c) = sin_cos(yaw);
    let hx = c * v.x + s * v.y;
    let hy = -s * v.x + c * v.y;
    let hz = v.z;
    let [roll, pitch] = atan2_lanes([hy, hx], [(hx * hx + hz * hz).sqrt(), hz]);
    [-roll, pitch, yaw]
}

/// [`decompose`] for a law that saturates by a rule of its own and hands
/// over a vector of the norm set `F = {λ_min <= ‖Λ‖ <= λ_max, tilt(Λ) <=
/// α_max}` (px4-cascade's PX4 stages: PX4's vertical priority with its
/// horizontal margin, and its minimum on the collective along a tilted
/// axis, which PX4's own unit tests pin): such a vector is decomposed as it
/// is (to the rounding of [`crate::scalar::limit_tolerance`]);
/// anything else takes [`ThrustLimits::saturate`]. `None` only for
/// non-finite input.
pub fn decompose_own_saturation<T: Real>(
    lam: &Vector3<T>,
    yaw: T,
    limits: &ThrustLimits<T>,
) -> Option<Decomposed<T>> {
    if !(lam.iter().all(|v| v.is_finite()) && yaw.is_finite()) {
        return None;
    }
    let tol = crate::scalar::limit_tolerance::<T>();
    let one = T::one();
    let n = lam.norm();
    let (st, ct) = limits.tilt_sin_cos();
    let h2 = lam.x * lam.x + lam.y * lam.y;
    let in_f = n >= limits.min_thrust_n * (one - tol)
        && n <= limits.max_thrust_n * (one + tol)
        && lam.z > T::zero()
        && h2 * ct * ct <= st * st * lam.z * lam.z * (one + tol);
    if !in_f {
        return decompose(lam, yaw, limits);
    }
    Some(Decomposed {
        thrust_n: n,
        attitude_rpy: attitude_of(lam, yaw),
        thrust_vector_world: *lam,
        active: ActiveSet::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rotation::from_rpy;

    fn limits() -> ThrustLimits<f64> {
        ThrustLimits {
            min_thrust_n: 2.0,
            max_thrust_n: 80.0,
            max_tilt_rad: 0.7,
        }
    }

    #[test]
    fn inverts_inside_the_limits() {
        let lam = Vector3::new(3.0, -4.0, 33.0);
        let d = decompose(&lam, 0.8, &limits()).unwrap();
        assert!(d.active.is_empty());
        let [r, p, y] = d.attitude_rpy;
        let back = from_rpy(r, p, y) * Vector3::z() * d.thrust_n;
        assert!((back - lam).norm() < 1e-12);
    }

    #[test]
    fn zero_vector_gives_min_thrust_level() {
        let d = decompose(&Vector3::zeros(), 0.3, &limits()).unwrap();
        assert_eq!(d.thrust_n, 2.0);
        assert_eq!(d.attitude_rpy, [0.0, 0.0, 0.3]);
        assert!(d.active.contains(ActiveSet::THRUST_MIN));
    }

    #[test]
    fn a_downward_demand_gives_the_minimum_vertical_tilted_towards_the_horizontal() {
        // Λ_z < 0 with a horizontal part: f_z = λ_min, the horizontal kept
        // up to λ_min tan α_max, in its own direction.
        let l = limits();
        let d = decompose(&Vector3::new(10.0, 0.0, -5.0), 0.0, &l).unwrap();
        let v = d.thrust_vector_world;
        assert_eq!(v.z, 2.0);
        assert!((v.x - 2.0 * 0.7f64.tan()).abs() < 1e-12, "{v:?}");
        assert_eq!(v.y, 0.0);
        assert!(
            (d.attitude_rpy[1] - 0.7).abs() < 1e-12,
            "{:?}",
            d.attitude_rpy
        );
        assert!((d.thrust_n - 2.0 / 0.7f64.cos()).abs() < 1e-12);
        assert!(
            d.active.contains(ActiveSet::THRUST_MIN) && d.active.contains(ActiveSet::THRUST_TILT)
        );
        // A small horizontal part is kept whole, and the attitude tilts by
        // exactly its angle.
        let d = decompose(&Vector3::new(0.0, -0.25, -70.0), 0.0, &l).unwrap();
        assert_eq!(d.thrust_vector_world, Vector3::new(0.0, -0.25, 2.0));
        assert!(!d.active.contains(ActiveSet::THRUST_TILT));
        assert!((d.attitude_rpy[0] - (0.25f64 / 2.0).atan()).abs() < 1e-12);
    }

    #[test]
    fn the_issues_frame_is_never_an_upward_push() {
        // The paper's vehicle, 3 m above a reference at 1 m, 1 cm to the
        // side: eq. 9 asks Λ ≈ (−0.25, 0, 34.6 − 35·3) N. The rule this
        // replaced answered 70.4 N at −0.6 rad pitch (58 N up).
        let (m, g) = (3.53f64, 9.81f64);
        let l = ThrustLimits {
            min_thrust_n: 0.1 * m * g,
            max_thrust_n: 2.2 * m * g,
            max_tilt_rad: 0.6,
        };
        for height in [1.5, 2.0, 3.0, 10.0, 1e3] {
            let lam = Vector3::new(-25.0 * 0.01, 0.0, m * g - 35.0 * height);
            let d = decompose(&lam, 0.0, &l).unwrap();
            assert_eq!(d.thrust_vector_world.z, l.min_thrust_n, "{height}");
            // The 0.25 N horizontal demand is kept whole, tilting the base
            // by atan(0.25 / λ_min) towards it.
            let norm = (l.min_thrust_n * l.min_thrust_n + 0.0625).sqrt();
            assert!((d.thrust_n - norm).abs() < 1e-12, "{height}: {d:?}");
        }
    }

    #[test]
    fn straight_down_gives_level_min_thrust() {
        for z in [-5.0, -300.0, -0.0, 1.999] {
            let d = decompose(&Vector3::new(0.0, 0.0, z), 0.2, &limits()).unwrap();
            assert_eq!(d.thrust_n, 2.0);
            assert_eq!(d.attitude_rpy, [0.0, 0.0, 0.2]);
            assert!(d.active.contains(ActiveSet::THRUST_MIN));
            assert!(!d.active.contains(ActiveSet::THRUST_TILT));
        }
    }

    #[test]
    fn inside_the_set_the_demand_is_returned_bit_for_bit() {
        let l = limits();
        for lam in [
            Vector3::new(3.0, -4.0, 33.0),
            Vector3::new(0.0, 0.0, 2.0),
            Vector3::new(0.0, 0.0, 80.0),
            Vector3::new(1e-300, -1e-300, 40.0),
        ] {
            assert!(l.contains(&lam));
            let (v, active) = l.saturate(&lam);
            assert_eq!(v, lam);
            assert!(active.is_empty());
            assert_eq!(decompose(&lam, 0.1, &l).unwrap().thrust_n, lam.norm());
        }
    }

    #[test]
    fn the_sliver_of_the_norm_set_below_the_minimum_vertical_is_raised_to_it() {
        // ‖Λ‖ >= λ_min and tilt <= α_max, but Λ_z < λ_min: in F, not in C.
        let l = limits();
        let lam = Vector3::new(1.0, 0.0, 1.9);
        assert!(lam.norm() > 2.0 && (1.0f64 / 1.9).atan() < 0.7);
        let (v, active) = l.saturate(&lam);
        assert_eq!(v, Vector3::new(1.0, 0.0, 2.0));
        assert_eq!(active.0, ActiveSet::THRUST_MIN);
    }

    #[test]
    fn above_full_thrust_the_vertical_wins_and_the_horizontal_gets_the_rest() {
        let l = limits();
        // Λ_z above λ_max: level at λ_max.
        let (v, a) = l.saturate(&Vector3::new(30.0, 0.0, 200.0));
        assert_eq!(v, Vector3::new(0.0, 0.0, 80.0));
        assert!(a.contains(ActiveSet::THRUST_MAGNITUDE));
        // Λ_z below λ_max, horizontal beyond the ball: the ball's disc.
        let (v, a) = l.saturate(&Vector3::new(0.0, 60.0, 75.0));
        assert_eq!(v.z, 75.0);
        assert!((v.norm() - 80.0).abs() < 1e-12, "{v:?}");
        assert!(a.contains(ActiveSet::THRUST_MAGNITUDE) && !a.contains(ActiveSet::THRUST_TILT));
        // Λ_z low enough that the tilt cone's disc is the smaller one.
        let (v, a) = l.saturate(&Vector3::new(0.0, 60.0, 20.0));
        assert_eq!(v.z, 20.0);
        assert!((v.y - 20.0 * 0.7f64.tan()).abs() < 1e-12, "{v:?}");
        assert_eq!(a.0, ActiveSet::THRUST_TILT);
    }

    /// The rule is the lexicographic program it is derived from: over a
    /// dense sample of `C`, no point is nearer vertically, and among the
    /// points at the same height none is nearer horizontally.
    #[test]
    fn it_is_the_lexicographic_minimiser_over_a_sample_of_the_set() {
        let l = limits();
        let t = 0.7f64.tan();
        let mut rng = crate::rng::Rng::new(7);
        for _ in 0..400 {
            let mut u = || 300.0 * rng.uniform() - 150.0;
            let lam = Vector3::new(u(), u(), u());
            let (v, _) = l.saturate(&lam);
            assert!(l.contains(&(v * (1.0 - 1e-12) + Vector3::new(0.0, 0.0, 2e-12))));
            let dz = (v.z - lam.z).abs();
            let dh = (v.xy() - lam.xy()).norm();
            for i in 0..=60 {
                let z = 2.0 + 78.0 * i as f64 / 60.0;
                let r = (z * t).min((80.0f64 * 80.0 - z * z).max(0.0).sqrt());
                // Level 1: no height in C is nearer.
                assert!((z - lam.z).abs() >= dz - 1e-9, "{lam:?} -> {v:?} (z {z})");
                // Level 2, at the chosen height: the nearest point of the
                // disc is no nearer than the chosen one.
                if (z - v.z).abs() < 1e-12 {
                    let h = lam.xy().norm();
                    assert!((h - r).max(0.0) >= dh - 1e-9);
                }
            }
            let h = lam.xy().norm();
            let r = (v.z * t).min((80.0f64 * 80.0 - v.z * v.z).max(0.0).sqrt());
            assert!(((h - r).max(0.0) - dh).abs() < 1e-9, "{lam:?} -> {v:?}");
        }
    }

    #[test]
    fn the_vertical_is_monotone_in_the_vertical_demand() {
        let l = limits();
        for h in [0.0, 0.5, 1.4, 1.6, 10.0, 60.0, 300.0] {
            let mut last = f64::NEG_INFINITY;
            for i in 0..=4000 {
                let z = -200.0 + 0.1 * i as f64;
                let (v, _) = l.saturate(&Vector3::new(h * 0.6, h * 0.8, z));
                assert!(v.z >= last, "h {h}, z {z}: {} < {last}", v.z);
                last = v.z;
            }
        }
    }

    #[test]
    fn a_vector_whose_norm_overflows_gets_the_finite_safe_output() {
        // The issue's frame: eq. 9 on a setpoint velocity of -1e300 gives a
        // finite Λ whose squared norm overflows.
        let l = limits();
        let cases = [
            (
                Vector3::new(0.0, 2.5e301, 0.28),
                Vector3::new(0.0, 2.0 * 0.7f64.tan(), 2.0),
            ),
            (
                Vector3::new(-1.0e300, 1.0e300, 1.0e300),
                Vector3::new(0.0, 0.0, 80.0),
            ),
            (
                Vector3::new(f64::MAX, 0.0, f64::MAX),
                Vector3::new(0.0, 0.0, 80.0),
            ),
            (Vector3::new(f64::MAX, f64::MAX, 40.0), {
                let r = 40.0 * 0.7f64.tan() / 2f64.sqrt();
                Vector3::new(r, r, 40.0)
            }),
        ];
        for (lam, want) in cases {
            assert!(lam.norm().is_infinite());
            let d = decompose(&lam, 0.3, &l).unwrap();
            assert!(d.attitude_rpy.iter().all(|a| a.is_finite()), "{d:?}");
            assert!(
                (d.thrust_vector_world - want).norm() < 1e-9,
                "{lam:?}: {d:?}"
            );
            assert!((d.thrust_n - want.norm()).abs() < 1e-9);
            let v = d.thrust_vector_world;
            let tilt = v.xy().norm().atan2(v.z);
            assert!(tilt <= 0.7 + 1e-12, "{tilt}");
        }
    }

    #[test]
    fn magnitude_is_capped() {
        let d = decompose(&Vector3::new(0.0, 0.0, 200.0), 0.0, &limits()).unwrap();
        assert_eq!(d.thrust_n, 80.0);
        assert!(d.active.contains(ActiveSet::THRUST_MAGNITUDE));
    }

    #[test]
    fn non_finite_is_none() {
        assert!(decompose(&Vector3::new(f64::NAN, 0.0, 1.0), 0.0, &limits()).is_none());
    }

    #[test]
    fn limits_validate_with_values() {
        let mut l = limits();
        l.max_tilt_rad = 2.0;
        assert_eq!(l.validate(), Err(ThrustLimitsError::MaxTilt(2.0)));
    }
}
