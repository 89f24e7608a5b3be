//! Point contact of the tool tip with a plane of any orientation (the paper
//! assumes single-point contact, section III-C), with an optional magnetic
//! tip that holds until a pull-off force (the paper's permanent magnet,
//! section V-C).
//!
//! With `n` the plane's unit normal pointing into free space and `p_0` a
//! point of it, the penetration of the tip `p` is `δ = −n·(p − p_0)`:
//!
//! ```text
//! f_n = max(0, k δ + c δ̇)                        (spring-damper, no pull)
//! f_t = clamp(−k_t s − c_t v_t, |f_t| ≤ μ f_n)    (Coulomb, regularised)
//! f   = f_n n + f_t                               (force on the tip, world)
//! ```
//!
//! The friction is Coulomb's law regularised by a tangential stick spring
//! (one bristle): `s` is the tangential displacement of the tip from the
//! point where it stuck; when the spring would exceed `μ f_n` the stick point
//! slides so that it does not. A tangential load below `μ f_n` is therefore
//! held without creep, and above it the tip slides at the Coulomb force.
//!
//! A magnetic tip attaches on touching; while attached the normal law is
//! bilateral (`f_n = k δ + c δ̇`, negative values pull) until the pull
//! exceeds the pull-off force, when it detaches and acts as a plain tip until
//! the next touch.
//!
//! Friction and the plate's tipping limit below act on the *interface load*
//! ([`Plane::interface_load`]): `max(f_n, 0)`, and `f_n + F_mag` while a
//! magnet of pull-off `F_mag` holds. `f_n` is the net normal force on the
//! tip; an attached magnet pulls the surface with `F_mag` (its pull-off *is*
//! its attraction at zero gap), so the surface pushes back on the magnet's
//! face with `f_n + F_mag`, and that is what friction and the tipping edge
//! carry (a seated magnet holds a sideways load of μ F_mag with no push at
//! all, and more when pushed). The paper gives no friction or magnet figure
//! (section V-C only says the permanent magnet held until the base pulled
//! away); the defaults are assumptions, see [`Plane::new`].
//!
//! Optionally the tool is a flat plate (the paper's magnetic sensor plate,
//! fig. 1: "orthogonal interaction"): while it touches, it also pushes the
//! tool axis `a` (z_E in the world) towards flush, `−n`, with a moment
//!
//! ```text
//! M = k_r φ − c_r ω_⊥,   |M| ≤ ρ · interface load     φ = angle(a, −n) · unit(a × −n)
//! ```
//!
//! the bound being what a plate of radius ρ can carry before it tips over
//! its edge (the magnet's clamp adding to the normal load while it holds).
//!
//! The force on the tip acts on the base through the (quasi-static) arm, at
//! the tip, so its torque about the CoM is eq. 8: `τ_e = (p_tip − p_B) × f`
//! (plus the plate's moment, when there is one). How much of the plate's
//! moment the arm passes on depends on the arm: its servos carry the tilt
//! part up to their torque caps, and the plate turns against them beyond
//! that ([`super::system`]).

use apm_core::scalar::{lit, Real};
use nalgebra::{Unit, Vector3};

/// A contact plane and its contact law. Every default figure is an
/// assumption, see [`Plane::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane<T: Real> {
    /// A point of the plane, world frame, m.
    pub point_world: Vector3<T>,
    /// Unit normal into free space, world frame.
    pub normal_world: Unit<Vector3<T>>,
    /// Normal stiffness k, N/m.
    pub stiffness: T,
    /// Normal damping c, N·s/m.
    pub damping: T,
    /// Friction coefficient μ.
    pub friction: T,
    /// Tangential stick stiffness k_t, N/m.
    pub tangential_stiffness: T,
    /// Tangential damping c_t, N·s/m.
    pub tangential_damping: T,
    /// Pull-off force of a magnetic tip on this surface, N; `None`: no magnet.
    pub magnet_pull_off_n: Option<T>,
    /// A flat tool plate that aligns with the surface; `None`: a point tip.
    pub plate: Option<Plate<T>>,
}

/// A flat tool plate (module docs). Figures are assumptions, see
/// [`Plate::assumed`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plate<T: Real> {
    /// Radius ρ, m.
    pub radius_m: T,
    /// Rotational stiffness towards flush k_r, N·m/rad.
    pub rotational_stiffness: T,
    /// Rotational damping c_r, N·m·s/rad.
    pub rotational_damping: T,
}

impl<T: Real> Plate<T> {
    /// Assumed: a 25 mm radius magnet plate, 5 N·m/rad, 0.05 N·m·s/rad.
    pub fn assumed() -> Self {
        Self {
            radius_m: lit(0.025),
            rotational_stiffness: lit(5.0),
            rotational_damping: lit(0.05),
        }
    }
}

impl<T: Real> Plane<T> {
    /// A plane through `point_world` with normal `normal_world` (normalised
    /// here; a zero or non-finite normal gives `None`). Assumed contact law
    /// (the paper's target is a board on a stand, the tool a sensor pad:
    /// some give): k = 1000 N/m, c = 60 N·s/m (damping ratio ≈ 0.5 against
    /// the 3.53 kg base), μ = 0.3 (dry pad on a painted board or sheet
    /// steel, the low middle of the usual 0.2-0.6; the paper gives none),
    /// k_t = 1000 N/m, c_t = 20 N·s/m, no magnet.
    /// Much stiffer contacts (3000 N/m) make the paper's admittance (virtual
    /// mass 1 kg, below the vehicle's 3.53 kg) bounce off the wall in this
    /// simulation.
    pub fn new(point_world: Vector3<T>, normal_world: Vector3<T>) -> Option<Self> {
        let n = normal_world.norm();
        if !(n.is_finite() && n > T::zero()) || !point_world.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(Self {
            point_world,
            normal_world: Unit::new_unchecked(normal_world / n),
            stiffness: lit(1000.0),
            damping: lit(60.0),
            friction: lit(0.3),
            tangential_stiffness: lit(1000.0),
            tangential_damping: lit(20.0),
            magnet_pull_off_n: None,
            plate: None,
        })
    }

    /// A vertical wall through `(x_wall, y_pivot, ·)` facing −x (the
    /// approach from −x), turned by `yaw` rad about world z; `None` for
    /// non-finite input.
    pub fn vertical_wall(x_wall: T, y_pivot: T, yaw: T) -> Option<Self> {
        let (s, c) = yaw.sin_cos();
        Self::new(
            Vector3::new(x_wall, y_pivot, T::zero()),
            Vector3::new(-c, -s, T::zero()),
        )
    }

    /// With a magnetic tip of pull-off force `pull_off_n` N.
    pub fn with_magnet(mut self, pull_off_n: T) -> Self {
        self.magnet_pull_off_n = Some(pull_off_n.max(T::zero()));
        self
    }

    /// With a flat tool plate.
    pub fn with_plate(mut self, plate: Plate<T>) -> Self {
        self.plate = Some(plate);
        self
    }

    /// Signed distance of `p` from the plane along the normal (negative:
    /// penetration), m.
    pub fn signed_distance(&self, p: &Vector3<T>) -> T {
        self.normal_world.dot(&(p - self.point_world))
    }
}

/// Memory of one tip-plane contact (stick point, magnet).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactState<T: Real> {
    /// Where the tip stuck, world frame, while in contact.
    pub stick_point: Option<Vector3<T>>,
    /// Whether the magnet holds.
    pub attached: bool,
}

impl<T: Real> Default for ContactState<T> {
    fn default() -> Self {
        Self {
            stick_point: None,
            attached: false,
        }
    }
}

/// The contact's result at one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactForce<T: Real> {
    /// Force on the tip, world frame, N.
    pub force_world: Vector3<T>,
    /// Normal force (negative: magnet pulling), N.
    pub normal_force: T,
    /// Penetration δ, m (negative: gap).
    pub penetration: T,
    /// Whether the tip touches (or the magnet holds).
    pub in_contact: bool,
    /// Whether the tip slides (friction at its Coulomb bound).
    pub sliding: bool,
    /// Aligning moment of a tool plate on the tool, world frame, N·m.
    pub moment_world: Vector3<T>,
}

impl<T: Real> ContactForce<T> {
    /// No contact.
    pub fn none() -> Self {
        Self {
            force_world: Vector3::zeros(),
            normal_force: T::zero(),
            penetration: T::zero(),
            in_contact: false,
            sliding: false,
            moment_world: Vector3::zeros(),
        }
    }
}

impl<T: Real> Plane<T> {
    /// The force on a tip at `tip` moving at `tip_velocity` (world frame),
    /// updating the contact memory. Non-finite input gives no force.
    pub fn contact(
        &self,
        state: &mut ContactState<T>,
        tip: &Vector3<T>,
        tip_velocity: &Vector3<T>,
    ) -> ContactForce<T> {
        if !tip.iter().chain(tip_velocity.iter()).all(|v| v.is_finite()) {
            *state = ContactState::default();
            return ContactForce::none();
        }
        let n = self.normal_world.into_inner();
        let delta = -self.signed_distance(tip);
        let delta_dot = -n.dot(tip_velocity);
        let mut out = ContactForce {
            penetration: delta,
            ..ContactForce::none()
        };
        if !state.attached && delta >= T::zero() && self.magnet_pull_off_n.is_some() {
            state.attached = true;
        }
        let law = self.stiffness * delta + self.damping * delta_dot;
        let f_n = if state.attached {
            let pull_off = self.magnet_pull_off_n.unwrap_or(T::zero());
            if law < -pull_off {
                state.attached = false;
                T::zero()
            } else {
                law
            }
        } else if delta > T::zero() {
            law.max(T::zero())
        } else {
            T::zero()
        };
        let touching = state.attached || delta > T::zero();
        if !touching {
            state.stick_point = None;
            return out;
        }
        out.in_contact = true;
        out.normal_force = f_n;
        // Tangential: stick spring from the stick point, bounded by μ times
        // the pressure in the interface, `f_n + F_mag` while a magnet holds
        // (module docs).
        let anchor = *state.stick_point.get_or_insert(*tip);
        let d = tip - anchor;
        let s = d - n * n.dot(&d);
        let v_t = tip_velocity - n * n.dot(tip_velocity);
        let mut f_t = -(s * self.tangential_stiffness) - v_t * self.tangential_damping;
        let bound = self.friction * self.interface_load(state, f_n);
        let mag = f_t.norm();
        if mag > bound {
            out.sliding = true;
            let dir = if mag > T::zero() {
                f_t / mag
            } else {
                Vector3::zeros()
            };
            f_t = dir * bound;
            // Move the stick point so the spring alone carries the bound.
            let sn = s.norm();
            if sn > T::zero() && self.tangential_stiffness > T::zero() {
                let keep = (bound / self.tangential_stiffness).min(sn);
                state.stick_point = Some(tip - s * (keep / sn) - n * n.dot(&d));
            }
        }
        out.force_world = n * f_n + f_t;
        out
    }

    /// The load pressing tip and surface together for a net normal force
    /// `f_n` on the tip: `max(f_n, 0)`, plus the magnet's clamp `F_mag`
    /// while it holds (the wall then pushes back with `f_n + F_mag`;
    /// `f_n ≥ −F_mag` while attached), N.
    pub fn interface_load(&self, state: &ContactState<T>, f_n: T) -> T {
        if state.attached {
            (f_n + self.magnet_pull_off_n.unwrap_or(T::zero())).max(T::zero())
        } else {
            f_n.max(T::zero())
        }
    }

    /// The plate's aligning moment (module docs) for tool axis `axis`
    /// (unit, world) turning at `axis_rate` (its time derivative), given the
    /// contact result `c` of the same step and the contact memory. Zero
    /// without a plate or contact.
    pub fn plate_moment(
        &self,
        state: &ContactState<T>,
        c: &ContactForce<T>,
        axis: &Vector3<T>,
        axis_rate: &Vector3<T>,
    ) -> Vector3<T> {
        let Some(plate) = self.plate else {
            return Vector3::zeros();
        };
        if !c.in_contact || !axis.iter().chain(axis_rate.iter()).all(|v| v.is_finite()) {
            return Vector3::zeros();
        }
        let target = -self.normal_world.into_inner();
        let cross = axis.cross(&target);
        let sin = cross.norm();
        let cos = axis.dot(&target);
        let phi = if sin > T::zero() {
            cross * (sin.atan2(cos) / sin)
        } else {
            Vector3::zeros()
        };
        // Angular velocity of the axis, without its spin about itself.
        let omega = axis.cross(axis_rate);
        let mut m = phi * plate.rotational_stiffness - omega * plate.rotational_damping;
        // Only tilt moments: no twist about the normal.
        m -= target * target.dot(&m);
        let cap = plate.radius_m * self.interface_load(state, c.normal_force);
        let mag = m.norm();
        if mag > cap && mag > T::zero() {
            m *= cap / mag;
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall with round test figures: k 3000, c 30, μ 0.5, k_t 3000.
    fn wall_at(x: f64, yaw: f64) -> Plane<f64> {
        let mut p = Plane::<f64>::vertical_wall(x, 0.0, yaw).unwrap();
        p.stiffness = 3000.0;
        p.damping = 30.0;
        p.friction = 0.5;
        p.tangential_stiffness = 3000.0;
        p
    }

    #[test]
    fn normal_force_is_k_delta_at_rest() {
        let wall = wall_at(1.0, 0.0);
        let mut st = ContactState::default();
        let tip = Vector3::new(1.002, 0.3, 1.0);
        let f = wall.contact(&mut st, &tip, &Vector3::zeros());
        assert!(f.in_contact);
        assert!((f.penetration - 0.002).abs() < 1e-12);
        assert!(
            (f.force_world - Vector3::new(-6.0, 0.0, 0.0)).norm() < 1e-9,
            "{}",
            f.force_world
        );
        // Damping adds while pressing in, and there is no pull when leaving.
        let f = wall.contact(&mut st, &tip, &Vector3::new(0.1, 0.0, 0.0));
        assert!((f.normal_force - (6.0 + 3.0)).abs() < 1e-9);
        let f = wall.contact(&mut st, &tip, &Vector3::new(-1.0, 0.0, 0.0));
        assert_eq!(f.normal_force, 0.0);
        let f = wall.contact(&mut st, &Vector3::new(0.99, 0.0, 0.0), &Vector3::zeros());
        assert!(!f.in_contact && f.force_world == Vector3::zeros());
    }

    #[test]
    fn friction_sticks_below_mu_and_slides_above() {
        let wall = wall_at(0.0, 0.0);
        let mut st = ContactState::default();
        // 10 N normal (3.33 mm), tip pushed 1 mm sideways: 3 N < μ f_n = 5 N.
        let _ = wall.contact(
            &mut st,
            &Vector3::new(10.0 / 3000.0, 0.0, 0.0),
            &Vector3::zeros(),
        );
        let f = wall.contact(
            &mut st,
            &Vector3::new(10.0 / 3000.0, 0.001, 0.0),
            &Vector3::zeros(),
        );
        assert!(
            !f.sliding && (f.force_world.y + 3.0).abs() < 1e-9,
            "{}",
            f.force_world
        );
        // 5 mm: the spring would give 15 N, friction caps at 5 N.
        let f = wall.contact(
            &mut st,
            &Vector3::new(10.0 / 3000.0, 0.005, 0.0),
            &Vector3::zeros(),
        );
        assert!(
            f.sliding && (f.force_world.y + 5.0).abs() < 1e-9,
            "{}",
            f.force_world
        );
        // Back to 1 mm past the new stick point region: the stick point moved.
        let f = wall.contact(
            &mut st,
            &Vector3::new(10.0 / 3000.0, 0.005, 0.0),
            &Vector3::zeros(),
        );
        assert!((f.force_world.y + 5.0).abs() < 1e-9);
    }

    #[test]
    fn magnet_holds_until_pull_off() {
        let wall = wall_at(0.0, 0.0).with_magnet(6.0);
        let mut st = ContactState::default();
        let _ = wall.contact(&mut st, &Vector3::new(0.001, 0.0, 0.0), &Vector3::zeros());
        assert!(st.attached);
        // 1.5 mm gap: k δ = -4.5 N pull, held.
        let f = wall.contact(&mut st, &Vector3::new(-0.0015, 0.0, 0.0), &Vector3::zeros());
        assert!(st.attached && (f.normal_force + 4.5).abs() < 1e-9);
        assert!(
            (f.force_world.x - 4.5).abs() < 1e-9,
            "pulls the tip towards the wall"
        );
        // 2.5 mm: -7.5 N beyond the 6 N pull-off, released.
        let f = wall.contact(&mut st, &Vector3::new(-0.0025, 0.0, 0.0), &Vector3::zeros());
        assert!(!st.attached && f.force_world == Vector3::zeros());
    }

    #[test]
    fn an_attached_magnet_clamps_the_interface() {
        let wall = wall_at(0.0, 0.0).with_magnet(6.0);
        let mut st = ContactState::default();
        // Attach, pressing with 3 N (1 mm).
        let at = |y: f64| Vector3::new(0.001, y, 0.0);
        let _ = wall.contact(&mut st, &at(0.0), &Vector3::zeros());
        assert!(st.attached);
        assert!((wall.interface_load(&st, 3.0) - 9.0).abs() < 1e-12);
        // 10 mm sideways: the spring asks 30 N, friction carries
        // μ (f_n + F_mag) = 0.5 (3 + 6) = 4.5 N (not μ max(f_n, F_mag) = 3 N).
        let f = wall.contact(&mut st, &at(0.01), &Vector3::zeros());
        assert!(
            f.sliding && (f.force_world.y + 4.5).abs() < 1e-9,
            "{}",
            f.force_world
        );
        // Pulling with 4.5 N (1.5 mm gap) leaves 1.5 N in the interface.
        assert!((wall.interface_load(&st, -4.5) - 1.5).abs() < 1e-12);
        let f = wall.contact(
            &mut st,
            &Vector3::new(-0.0015, 0.02, 0.0),
            &Vector3::zeros(),
        );
        assert!(
            st.attached && (f.force_world.y + 0.75).abs() < 1e-9,
            "{}",
            f.force_world
        );
        // No magnet: the push alone, and no pull.
        let plain = wall_at(0.0, 0.0);
        let st = ContactState::default();
        assert_eq!(plain.interface_load(&st, 3.0), 3.0);
        assert_eq!(plain.interface_load(&st, -1.0), 0.0);
    }

    #[test]
    fn plate_moment_turns_the_tool_flush_within_its_capacity() {
        let wall = wall_at(0.0, 0.0).with_plate(Plate::assumed());
        let mut st = ContactState::default();
        let c = wall.contact(&mut st, &Vector3::new(0.002, 0.0, 0.0), &Vector3::zeros());
        // Tool axis 0.1 rad off +x towards +y: the moment turns it back (-z).
        let axis = Vector3::new(0.1f64.cos(), 0.1f64.sin(), 0.0);
        let m = wall.plate_moment(&st, &c, &axis, &Vector3::zeros());
        // k_r φ = 0.5 N·m exceeds ρ f_n = 0.025 · 6 N = 0.15 N·m: capped.
        assert!((m - Vector3::new(0.0, 0.0, -0.15)).norm() < 1e-9, "{m}");
        let small = Vector3::new(0.01f64.cos(), 0.01f64.sin(), 0.0);
        let m = wall.plate_moment(&st, &c, &small, &Vector3::zeros());
        assert!((m.z + 0.05).abs() < 1e-9, "{m}");
        // No plate, no moment.
        assert_eq!(
            wall_at(0.0, 0.0).plate_moment(&st, &c, &axis, &Vector3::zeros()),
            Vector3::zeros()
        );
    }

    #[test]
    fn angled_plane_normal() {
        let yaw = 15f64.to_radians();
        let wall = wall_at(1.0, yaw);
        let mut st = ContactState::default();
        let tip = Vector3::new(1.0, 0.0, 0.0) + Vector3::new(yaw.cos(), yaw.sin(), 0.0) * 0.001;
        let f = wall.contact(&mut st, &tip, &Vector3::zeros());
        assert!((f.force_world - Vector3::new(-yaw.cos(), -yaw.sin(), 0.0) * 3.0).norm() < 1e-9);
        assert!(Plane::<f64>::new(Vector3::zeros(), Vector3::zeros()).is_none());
        // The documented defaults.
        let d = Plane::<f64>::new(Vector3::zeros(), Vector3::x()).unwrap();
        assert_eq!(
            (d.stiffness, d.damping, d.friction, d.magnet_pull_off_n),
            (1000.0, 60.0, 0.3, None)
        );
    }
}
