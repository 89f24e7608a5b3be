//! Minimal plants for the crate's unit tests: a point mass whose attitude
//! follows the command exactly (ideal inner loop, the thrust vector applied
//! exactly), optionally against a spring-damper wall; and a rigid body driven
//! by thrust and body torque, for the geometric controller's own attitude
//! law. Both take any mass (`with_mass`; `new` is the paper's 3.53 kg), so
//! a config derived for another vehicle flies its own. The full plant
//! (rotors, inner loop, servos, contact) is `apm_plant`, used by the
//! workspace's integration tests.

use apm_core::rng::Rng;
use apm_core::rotation::from_rpy;
use apm_core::{Command, Measurements};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

pub const MASS: f64 = 3.53;
pub const G: f64 = 9.81;

/// Uniform on `[lo, hi)` from core's seeded generator.
pub fn uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.uniform()
}

/// A plane the body cannot enter without a spring-damper reaction:
/// penetration `δ = n·p − offset`, force `−n max(k δ + c n·v, 0)` for `δ > 0`.
#[derive(Clone, Copy, Debug)]
pub struct Wall {
    pub normal: Vector3<f64>,
    pub offset_m: f64,
    pub stiffness_n_per_m: f64,
    pub damping_n_s_per_m: f64,
}

impl Wall {
    pub fn force(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let depth = self.normal.dot(p) - self.offset_m;
        if depth <= 0.0 {
            return Vector3::zeros();
        }
        let push =
            (self.stiffness_n_per_m * depth + self.damping_n_s_per_m * self.normal.dot(v)).max(0.0);
        -self.normal * push
    }
}

/// Point mass, ideal attitude: the commanded thrust vector acts exactly.
pub struct PointMass {
    pub mass_kg: f64,
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub rotation: Matrix3<f64>,
    pub thrust_n: f64,
    pub external_force: Vector3<f64>,
    pub wall: Option<Wall>,
}

impl PointMass {
    /// The paper's 3.53 kg at rest at `position`.
    pub fn new(position: Vector3<f64>) -> Self {
        Self::with_mass(position, MASS)
    }

    /// A point mass of `mass_kg` at rest at `position`, hovering.
    pub fn with_mass(position: Vector3<f64>, mass_kg: f64) -> Self {
        Self {
            mass_kg,
            position,
            velocity: Vector3::zeros(),
            rotation: Matrix3::identity(),
            thrust_n: mass_kg * G,
            external_force: Vector3::zeros(),
            wall: None,
        }
    }

    pub fn wall_force(&self) -> Vector3<f64> {
        self.wall.map_or(Vector3::zeros(), |w| {
            w.force(&self.position, &self.velocity)
        })
    }

    fn force(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let wall = self.wall.map_or(Vector3::zeros(), |w| w.force(p, v));
        self.rotation * Vector3::z() * self.thrust_n + self.external_force + wall
            - Vector3::z() * self.mass_kg * G
    }

    /// State estimate and accelerometer (eq. 5's specific force) now.
    pub fn measurements(&self) -> Measurements<f64> {
        let mut m = Measurements::at_rest(self.position, G);
        m.state.velocity_world = self.velocity;
        m.state.attitude = *UnitQuaternion::from_matrix(&self.rotation).quaternion();
        let specific = self.force(&self.position, &self.velocity) + Vector3::z() * self.mass_kg * G;
        m.specific_force_body = self.rotation.transpose() * specific / self.mass_kg;
        m
    }

    /// Holds the command over `dt` (1 ms semi-implicit Euler sub-steps).
    pub fn apply(&mut self, cmd: &Command<f64>, dt: f64) {
        let [r, p, y] = cmd.attitude_rpy;
        self.rotation = from_rpy(r, p, y);
        self.thrust_n = cmd.thrust_n;
        let n = (dt / 1e-3).round().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            let a = self.force(&self.position, &self.velocity) / self.mass_kg;
            self.velocity += a * h;
            self.position += self.velocity * h;
        }
    }
}

/// Rigid body under thrust along its body z and a body torque.
pub struct RigidBody {
    pub mass_kg: f64,
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub rotation: Matrix3<f64>,
    pub omega_body: Vector3<f64>,
    pub inertia: Matrix3<f64>,
    thrust_n: f64,
}

impl RigidBody {
    /// The paper's 3.53 kg with principal inertia `inertia_diag`, at rest.
    pub fn new(position: Vector3<f64>, inertia_diag: [f64; 3]) -> Self {
        Self::with_mass(position, MASS, inertia_diag)
    }

    /// A body of `mass_kg` and principal inertia `inertia_diag` (kg·m²),
    /// at rest and level at `position`.
    pub fn with_mass(position: Vector3<f64>, mass_kg: f64, inertia_diag: [f64; 3]) -> Self {
        Self {
            mass_kg,
            position,
            velocity: Vector3::zeros(),
            rotation: Matrix3::identity(),
            omega_body: Vector3::zeros(),
            inertia: Matrix3::from_diagonal(&Vector3::from(inertia_diag)),
            thrust_n: mass_kg * G,
        }
    }

    pub fn measurements(&self) -> Measurements<f64> {
        let mut m = Measurements::at_rest(self.position, G);
        m.state.velocity_world = self.velocity;
        m.state.attitude = *UnitQuaternion::from_matrix(&self.rotation).quaternion();
        m.state.angular_velocity_body = self.omega_body;
        m.specific_force_body = Vector3::z() * self.thrust_n / self.mass_kg;
        m
    }

    /// Thrust `f` along the current body z and body torque `moment` held
    /// over `dt` (0.5 ms sub-steps).
    pub fn apply(&mut self, thrust_n: f64, moment_body: &Vector3<f64>, dt: f64) {
        self.thrust_n = thrust_n;
        let n = (dt / 5e-4).round().max(1.0) as usize;
        let h = dt / n as f64;
        let j_inv = self.inertia.try_inverse().unwrap();
        for _ in 0..n {
            let a = self.rotation * Vector3::z() * thrust_n / self.mass_kg - Vector3::z() * G;
            self.velocity += a * h;
            self.position += self.velocity * h;
            let w = self.omega_body;
            let w_dot = j_inv * (moment_body - w.cross(&(self.inertia * w)));
            self.omega_body += w_dot * h;
            self.rotation *= Rotation3::from_scaled_axis(self.omega_body * h).into_inner();
        }
        // Re-orthonormalise.
        self.rotation = Rotation3::from_matrix(&self.rotation).into_inner();
    }
}
