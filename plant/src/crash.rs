//! Crashes: the states that end a flight, detected at every inner step.
//!
//! A run crashes when, at the end of an inner step,
//!
//! - the base's body touches a contact plane (a wall) or the ground: the
//!   body is the four rotor discs (radius [`CrashLimits::rotor_disc_radius_m`],
//!   centres at the rotor axes of [`QuadrotorParams`], in a plane
//!   [`CrashLimits::rotor_height_m`] above the CoM) and a hull sphere about
//!   the CoM ([`CrashLimits::hull_radius_m`]: frame, battery, landing gear);
//! - the tilt (angle between the body's and the world's z axes) exceeds
//!   [`CrashLimits::tilt_limit_rad`];
//! - the CoM leaves the box [`CrashLimits::bounds_min_world`] ..
//!   [`CrashLimits::bounds_max_world`];
//! - the integrator produced a non-finite state.
//!
//! The arm and its tool are not part of the body: they are meant to touch.
//!
//! A disc of centre `c`, unit axis `u` and radius `ρ` is nearest to a plane
//! through `p_0` with unit normal `n` (into free space) at the signed
//! distance
//!
//! ```text
//! d = n·(c − p_0) − ρ √(1 − (n·u)²)
//! ```
//!
//! (the disc's point furthest along `−n`); it touches when `d ≤ 0`.

use super::contact::Plane;
use super::quadrotor::QuadrotorParams;
use super::rigid_body::RigidBodyState;
use apm_core::scalar::{lit, Real};
use nalgebra::Vector3;

/// Why a run crashed.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CrashCause {
    /// A rotor disc or the hull touched a contact plane (a wall).
    Wall,
    /// A rotor disc or the hull touched the ground.
    Ground,
    /// The tilt exceeded the limit.
    Tilt,
    /// The CoM left the bounding box.
    OutOfBounds,
    /// The state became non-finite.
    NonFiniteState,
}

impl CrashCause {
    /// Stable lower-case name used in JSON output and tables.
    pub fn as_str(self) -> &'static str {
        match self {
            CrashCause::Wall => "wall",
            CrashCause::Ground => "ground",
            CrashCause::Tilt => "tilt",
            CrashCause::OutOfBounds => "out-of-bounds",
            CrashCause::NonFiniteState => "non-finite-state",
        }
    }
}

impl core::fmt::Display for CrashCause {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A crash: its cause and when it happened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crash<T> {
    /// What happened.
    pub cause: CrashCause,
    /// Simulated time at the end of the inner step that crashed, s.
    pub time_s: T,
}

/// The figures that decide a crash. [`CrashLimits::assumed`] gives the
/// vehicle's geometry with an unbounded floor and a ±1 km box (what the
/// plant alone needs); the scenarios put it in a room with
/// [`CrashLimits::in_arena`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrashLimits<T: Real> {
    /// Radius of each rotor disc (half the propeller diameter), m.
    pub rotor_disc_radius_m: T,
    /// Height of the rotor plane above the CoM along body z, m.
    pub rotor_height_m: T,
    /// Radius of the hull sphere about the CoM, m.
    pub hull_radius_m: T,
    /// Largest tilt (body z from world z), rad.
    pub tilt_limit_rad: T,
    /// Height of the ground plane (normal +z), world, m; `None`: no ground.
    pub ground_z_m: Option<T>,
    /// Lower corner of the box the CoM must stay in, world, m.
    pub bounds_min_world: Vector3<T>,
    /// Upper corner of the box, world, m.
    pub bounds_max_world: Vector3<T>,
}

impl<T: Real> CrashLimits<T> {
    /// The default tilt limit, rad (90°: the rotors no longer lift).
    pub const DEFAULT_TILT_LIMIT_RAD: f64 = core::f64::consts::FRAC_PI_2;

    /// The paper's vehicle (the paper gives only its mass, 3.53 kg, section
    /// II; every figure here is an assumption):
    ///
    /// - rotor discs of radius 0.1524 m: 12-inch propellers, the lower end
    ///   of the 12-13" that [`QuadrotorParams::assumed`] is sized for (arm
    ///   0.25 m, 8.66 N per rotor in hover); adjacent axes are 0.354 m
    ///   apart, so the discs clear each other by 5 cm;
    /// - rotor plane 0.04 m above the CoM (the battery hangs below the
    ///   frame and the arm is mounted above the CoM, section II, fig. 3);
    /// - hull sphere 0.15 m: the reach of the landing gear below the CoM;
    /// - tilt limit 90° ([`Self::DEFAULT_TILT_LIMIT_RAD`]);
    /// - no ground, CoM within ±1 km of the origin.
    pub fn assumed() -> Self {
        let km: T = lit(1e3);
        Self {
            rotor_disc_radius_m: lit(0.1524),
            rotor_height_m: lit(0.04),
            hull_radius_m: lit(0.15),
            tilt_limit_rad: lit(Self::DEFAULT_TILT_LIMIT_RAD),
            ground_z_m: None,
            bounds_min_world: Vector3::repeat(-km),
            bounds_max_world: Vector3::repeat(km),
        }
    }

    /// The same vehicle in a flight arena: the ground at z = 0 and the CoM
    /// inside `min .. max` (world, m).
    pub fn in_arena(mut self, min_world: Vector3<T>, max_world: Vector3<T>) -> Self {
        self.ground_z_m = Some(T::zero());
        self.bounds_min_world = min_world;
        self.bounds_max_world = max_world;
        self
    }

    /// Whether every figure is usable: finite, radii and heights ≥ 0, tilt
    /// limit in (0, π], `min < max` on every axis.
    pub fn is_valid(&self) -> bool {
        let ok = |v: T| v.is_finite() && v >= T::zero();
        ok(self.rotor_disc_radius_m)
            && self.rotor_height_m.is_finite()
            && ok(self.hull_radius_m)
            && self.tilt_limit_rad.is_finite()
            && self.tilt_limit_rad > T::zero()
            && self.tilt_limit_rad <= T::pi()
            && self.ground_z_m.is_none_or(|g| g.is_finite())
            && (0..3).all(|k| {
                self.bounds_min_world[k].is_finite()
                    && self.bounds_max_world[k].is_finite()
                    && self.bounds_min_world[k] < self.bounds_max_world[k]
            })
    }

    /// The crash, if any, of `state` among `planes`, for rotors at the
    /// axes of `rotors`; one cause is reported, in the order non-finite,
    /// bounds, tilt, ground, wall. (A plant checks every inner step through
    /// a [`CrashCheck`] built once.)
    pub fn check<'a>(
        &self,
        state: &RigidBodyState<T>,
        rotors: &QuadrotorParams<T>,
        planes: impl Iterator<Item = &'a Plane<T>>,
    ) -> Option<CrashCause>
    where
        T: 'a,
    {
        if !state.is_finite() {
            return Some(CrashCause::NonFiniteState);
        }
        CrashCheck::new(self, rotors).check_finite(state, planes)
    }
}

/// [`CrashLimits`] with the figures every check needs worked out once: the
/// cosine of the tilt limit, the rotor axes' offset, the body's reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrashCheck<T: Real> {
    limits: CrashLimits<T>,
    cos_tilt: T,
    /// The rotor hubs in the body frame: the axes' offsets, raised by the
    /// rotor height, m.
    hubs_body: [Vector3<T>; 4],
    /// Nothing of the body is further from the CoM, m.
    reach_m: T,
}

impl<T: Real> CrashCheck<T> {
    /// For `limits` and rotors at the axes of `rotors` (quad-X).
    pub fn new(limits: &CrashLimits<T>, rotors: &QuadrotorParams<T>) -> Self {
        let two: T = lit(2.0);
        let a = rotors.arm_length_m / two.sqrt();
        let disc = (a * a * two).sqrt() + limits.rotor_disc_radius_m + limits.rotor_height_m.abs();
        let h = limits.rotor_height_m;
        Self {
            limits: *limits,
            cos_tilt: limits.tilt_limit_rad.cos(),
            hubs_body: rotors
                .rotor_offsets_body()
                .map(|r| r + Vector3::new(T::zero(), T::zero(), h)),
            reach_m: disc.max(limits.hull_radius_m),
        }
    }

    /// The limits it checks.
    pub fn limits(&self) -> &CrashLimits<T> {
        &self.limits
    }

    /// The crash, if any, of a *finite* `state` among `planes`: bounds,
    /// tilt, ground, wall, in that order (a non-finite state reads as out
    /// of bounds).
    pub fn check_finite<'a>(
        &self,
        state: &RigidBodyState<T>,
        planes: impl Iterator<Item = &'a Plane<T>>,
    ) -> Option<CrashCause>
    where
        T: 'a,
    {
        let lim = &self.limits;
        let p = state.position_world;
        if (0..3).any(|k| !(p[k] >= lim.bounds_min_world[k] && p[k] <= lim.bounds_max_world[k])) {
            return Some(CrashCause::OutOfBounds);
        }
        // cos(tilt) = e3 · R e3 = 1 − 2 (q_x² + q_y²).
        let q = state.attitude.quaternion();
        if T::one() - lit::<T>(2.0) * (q.i * q.i + q.j * q.j) < self.cos_tilt {
            return Some(CrashCause::Tilt);
        }
        if let Some(g) = lim.ground_z_m {
            if p.z - g <= self.reach_m
                && self.touches(state, &Vector3::new(T::zero(), T::zero(), g), &Vector3::z())
            {
                return Some(CrashCause::Ground);
            }
        }
        for plane in planes {
            // A plane further than the body reaches needs no disc test (the
            // common case, kept cheap).
            if plane.signed_distance(&p) <= self.reach_m
                && self.touches(state, &plane.point_world, &plane.normal_world)
            {
                return Some(CrashCause::Wall);
            }
        }
        None
    }

    /// Whether the hull or a rotor disc reaches the plane through `point`
    /// with unit normal `normal` (module docs).
    #[cold]
    fn touches(&self, state: &RigidBodyState<T>, point: &Vector3<T>, normal: &Vector3<T>) -> bool {
        let lim = &self.limits;
        let p = state.position_world;
        if normal.dot(&(p - point)) <= lim.hull_radius_m {
            return true;
        }
        let r = state.attitude.to_rotation_matrix().into_inner();
        let u = normal.dot(&r.column(2).into_owned());
        let rim = lim.rotor_disc_radius_m * (T::one() - u * u).max(T::zero()).sqrt();
        self.hubs_body
            .iter()
            .any(|c| normal.dot(&(p + r * c - point)) <= rim)
    }
}

impl<T: Real> Default for CrashLimits<T> {
    fn default() -> Self {
        Self::assumed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn level(at: Vector3<f64>) -> RigidBodyState<f64> {
        RigidBodyState::at_rest(at)
    }

    #[test]
    fn a_level_disc_touches_a_wall_at_its_axis_plus_radius() {
        let lim = CrashLimits::<f64>::assumed();
        let rotors = QuadrotorParams::<f64>::assumed();
        // Rotor axes at x = ±0.25/√2 = ±0.1768; the discs reach 0.1524 more.
        let reach = 0.25 / 2f64.sqrt() + 0.1524;
        let wall = |x: f64| Plane::vertical_wall(x, 0.0, 0.0).unwrap();
        let s = level(Vector3::zeros());
        let near = wall(reach - 1e-6);
        let far = wall(reach + 1e-6);
        assert_eq!(
            lim.check(&s, &rotors, [near].iter()),
            Some(CrashCause::Wall)
        );
        assert_eq!(lim.check(&s, &rotors, [far].iter()), None);
    }

    #[test]
    fn yawing_by_45_degrees_puts_a_rotor_straight_at_the_wall() {
        let lim = CrashLimits::<f64>::assumed();
        let rotors = QuadrotorParams::<f64>::assumed();
        // Level quad-X: the front discs reach 0.1768 + 0.1524 = 0.3292 m;
        // yawed by 45° one rotor axis lies on x at 0.25 m, reaching 0.4024.
        let wall = [Plane::vertical_wall(0.35, 0.0, 0.0).unwrap()];
        let mut s = level(Vector3::zeros());
        assert_eq!(lim.check(&s, &rotors, wall.iter()), None);
        s.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, core::f64::consts::FRAC_PI_4);
        assert_eq!(lim.check(&s, &rotors, wall.iter()), Some(CrashCause::Wall));
        // Pitching nose-down by 0.6 rad does not: the front discs' extent
        // along x shrinks to a cos θ + h sin θ + ρ cos θ = 0.294 m.
        s.attitude = UnitQuaternion::from_euler_angles(0.0, 0.6, 0.0);
        assert_eq!(lim.check(&s, &rotors, wall.iter()), None);
    }

    #[test]
    fn tilt_bounds_ground_and_nan_are_each_a_crash() {
        let lim = CrashLimits::<f64>::assumed()
            .in_arena(Vector3::new(-3.0, -3.0, 0.0), Vector3::new(3.0, 3.0, 4.0));
        let rotors = QuadrotorParams::<f64>::assumed();
        let none = core::iter::empty();
        let mut s = level(Vector3::new(0.0, 0.0, 1.5));
        assert_eq!(lim.check(&s, &rotors, none), None);
        s.attitude = UnitQuaternion::from_euler_angles(1.58, 0.0, 0.0);
        assert_eq!(
            lim.check(&s, &rotors, core::iter::empty()),
            Some(CrashCause::Tilt)
        );
        s.attitude = UnitQuaternion::from_euler_angles(1.56, 0.0, 0.0);
        assert_eq!(lim.check(&s, &rotors, core::iter::empty()), None);
        let s = level(Vector3::new(3.01, 0.0, 1.5));
        assert_eq!(
            lim.check(&s, &rotors, core::iter::empty()),
            Some(CrashCause::OutOfBounds)
        );
        // Hull 0.15 m: the ground is touched with the CoM at 0.15 m.
        let s = level(Vector3::new(0.0, 0.0, 0.149));
        assert_eq!(
            lim.check(&s, &rotors, core::iter::empty()),
            Some(CrashCause::Ground)
        );
        let s = level(Vector3::new(0.0, 0.0, 0.151));
        assert_eq!(lim.check(&s, &rotors, core::iter::empty()), None);
        let mut s = level(Vector3::new(0.0, 0.0, 1.5));
        s.velocity_world.y = f64::NAN;
        assert_eq!(
            lim.check(&s, &rotors, core::iter::empty()),
            Some(CrashCause::NonFiniteState)
        );
    }

    #[test]
    fn validation_refuses_bad_figures() {
        let good = CrashLimits::<f64>::assumed();
        assert!(good.is_valid());
        let mut l = good;
        l.tilt_limit_rad = 0.0;
        assert!(!l.is_valid());
        let mut l = good;
        l.rotor_disc_radius_m = -0.1;
        assert!(!l.is_valid());
        let mut l = good;
        l.bounds_min_world.x = l.bounds_max_world.x;
        assert!(!l.is_valid());
        let mut l = good;
        l.ground_z_m = Some(f64::NAN);
        assert!(!l.is_valid());
    }
}
