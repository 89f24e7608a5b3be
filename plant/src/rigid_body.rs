//! Rigid-body dynamics of the flying base, paper eqs. 5-7, integrated by a
//! fixed-step classical Runge-Kutta method (fourth order).
//!
//! Translational (eq. 5), world frame, z up:
//!
//! ```text
//! m v̇ = -m g e3 + R f_body + f_e          (f_body = λ e3 for the rotors)
//! ```
//!
//! Rotational (eq. 6). The paper writes it with world-frame symbols; it is
//! Euler's equation, integrated here in the body frame where the inertia is
//! constant:
//!
//! ```text
//! I ω̇ = (I ω) × ω + τ + Rᵀ τ_e,   q̇ = ½ q ⊗ (0, ω)   (ω in the body frame)
//! ```
//!
//! Attitude is a unit quaternion `W R_B`, renormalised after every step.
//! Inputs are held constant over a step (zero-order hold, as the 1 kHz inner
//! loop holds its rotor commands).

use apm_core::scalar::{lit, Real};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// The base's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidBodyState<T: Real> {
    /// CoM position `W p_B`, m.
    pub position_world: Vector3<T>,
    /// CoM velocity `W v_B`, m/s.
    pub velocity_world: Vector3<T>,
    /// Attitude `W R_B`.
    pub attitude: UnitQuaternion<T>,
    /// Angular velocity in the body frame, rad/s.
    pub angular_velocity_body: Vector3<T>,
}

impl<T: Real> RigidBodyState<T> {
    /// At rest, level, at `position_world`.
    pub fn at_rest(position_world: Vector3<T>) -> Self {
        Self {
            position_world,
            velocity_world: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            angular_velocity_body: Vector3::zeros(),
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position_world.iter().all(|v| v.is_finite())
            && self.velocity_world.iter().all(|v| v.is_finite())
            && self.attitude.coords.iter().all(|v| v.is_finite())
            && self.angular_velocity_body.iter().all(|v| v.is_finite())
    }
}

/// Forces and torques acting on the base over one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyInput<T: Real> {
    /// Control force in the body frame (the rotors' `λ e3`), N.
    pub force_body: Vector3<T>,
    /// Control torque τ in the body frame, N·m.
    pub torque_body: Vector3<T>,
    /// External force `f_e`, world frame, N (contact, string).
    pub force_world: Vector3<T>,
    /// External torque `τ_e` about the CoM, world frame, N·m (eq. 8 and
    /// disturbance torques).
    pub torque_world: Vector3<T>,
}

impl<T: Real> BodyInput<T> {
    /// No force, no torque.
    pub fn zero() -> Self {
        Self {
            force_body: Vector3::zeros(),
            torque_body: Vector3::zeros(),
            force_world: Vector3::zeros(),
            torque_world: Vector3::zeros(),
        }
    }
}

/// Mass properties and gravity; see [`RigidBody::paper`] for the assumed
/// figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidBody<T: Real> {
    mass: T,
    gravity: T,
    inertia: Matrix3<T>,
    inertia_inv: Matrix3<T>,
}

/// Invalid mass properties.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RigidBodyError {
    /// Mass or gravity not finite and positive (mass) / non-negative (gravity).
    Mass(f64),
    /// Inertia not symmetric positive definite.
    Inertia,
}

impl core::fmt::Display for RigidBodyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RigidBodyError::Mass(m) => write!(f, "mass/gravity {m} is not valid"),
            RigidBodyError::Inertia => write!(f, "inertia is not symmetric positive definite"),
        }
    }
}

/// Standard gravity used by the plant, m/s² (the same figure as the
/// controllers' default, 9.81).
pub const GRAVITY: f64 = 9.81;

/// Take-off mass of the paper's aerial manipulator, kg (section II).
pub const PAPER_MASS_KG: f64 = 3.53;

/// Assumed inertia of the whole vehicle about its CoM in the body frame,
/// kg·m² (the paper gives none). Point-mass estimate: four motor+propeller
/// units of 0.12 kg on 0.25 m X arms, a 2.5 kg central body (0.2×0.2×0.1 m
/// box), the 0.518 kg arm 0.25 m forward and 0.05 m up, the battery
/// counterweight 0.1 m aft: about (0.027, 0.064, 0.084), rounded to
/// `diag(0.030, 0.060, 0.085)`.
pub const ASSUMED_INERTIA_DIAG: [f64; 3] = [0.030, 0.060, 0.085];

impl<T: Real> RigidBody<T> {
    /// Builds from mass (kg), gravity (m/s²) and a symmetric positive
    /// definite inertia (kg·m², body frame).
    pub fn new(mass: T, gravity: T, inertia: Matrix3<T>) -> Result<Self, RigidBodyError> {
        let m64 = nalgebra::try_convert::<T, f64>(mass).unwrap_or(f64::NAN);
        if !(mass.is_finite() && mass > T::zero()) {
            return Err(RigidBodyError::Mass(m64));
        }
        if !(gravity.is_finite() && gravity >= T::zero()) {
            return Err(RigidBodyError::Mass(
                nalgebra::try_convert::<T, f64>(gravity).unwrap_or(f64::NAN),
            ));
        }
        if !inertia.iter().all(|v| v.is_finite())
            || (inertia - inertia.transpose()).amax() > lit(1e-12)
        {
            return Err(RigidBodyError::Inertia);
        }
        if inertia.cholesky().is_none() {
            return Err(RigidBodyError::Inertia);
        }
        let inertia_inv = inertia.try_inverse().ok_or(RigidBodyError::Inertia)?;
        Ok(Self {
            mass,
            gravity,
            inertia,
            inertia_inv,
        })
    }

    /// The paper's mass (3.53 kg), g = 9.81 m/s² and the assumed inertia
    /// [`ASSUMED_INERTIA_DIAG`].
    pub fn paper() -> Self {
        let d = ASSUMED_INERTIA_DIAG;
        let inertia = Matrix3::from_diagonal(&Vector3::new(lit(d[0]), lit(d[1]), lit(d[2])));
        Self {
            mass: lit(PAPER_MASS_KG),
            gravity: lit(GRAVITY),
            inertia,
            inertia_inv: inertia.try_inverse().unwrap_or(inertia),
        }
    }

    /// Mass, kg.
    pub fn mass(&self) -> T {
        self.mass
    }

    /// Gravity, m/s².
    pub fn gravity(&self) -> T {
        self.gravity
    }

    /// Inertia about the CoM, body frame, kg·m².
    pub fn inertia(&self) -> &Matrix3<T> {
        &self.inertia
    }

    /// Specific force `Rᵀ (v̇ + g e3)`, body frame: what an ideal accelerometer
    /// at the CoM reads (eq. 5 without gravity, divided by m).
    pub fn specific_force_body(
        &self,
        state: &RigidBodyState<T>,
        input: &BodyInput<T>,
    ) -> Vector3<T> {
        (input.force_body + state.attitude.inverse_transform_vector(&input.force_world)) / self.mass
    }

    /// Time derivative of the state (eqs. 5, 6): (ṗ, v̇, q̇, ω̇).
    fn derivative(
        &self,
        q: &Quaternion<T>,
        v: &Vector3<T>,
        w: &Vector3<T>,
        input: &BodyInput<T>,
    ) -> (Vector3<T>, Vector3<T>, Quaternion<T>, Vector3<T>) {
        // Rotations by a not-quite-unit intermediate quaternion: R(q) v =
        // ((w² − u·u) v + 2 (u·v) u + 2 w u × v) / |q|² (the inverse with −w).
        let n2 = q.norm_squared();
        let inv_n2 = if n2 > T::zero() {
            T::one() / n2
        } else {
            T::one()
        };
        let (qw, u) = (q.w, q.imag());
        let two: T = lit(2.0);
        let rotate = |v: &Vector3<T>, wv: T| -> Vector3<T> {
            (v * (wv * wv - u.dot(&u)) + u * (two * u.dot(v)) + u.cross(v) * (two * wv)) * inv_n2
        };
        let thrust_world = rotate(&input.force_body, qw);
        let mut acc = (thrust_world + input.force_world) / self.mass;
        acc.z -= self.gravity;
        let half: T = lit(0.5);
        let q_dot = q * Quaternion::from_parts(T::zero(), *w) * half;
        let tau = if input.torque_world == Vector3::zeros() {
            input.torque_body
        } else {
            input.torque_body + rotate(&input.torque_world, -qw)
        };
        let iw = self.inertia * w;
        let w_dot = self.inertia_inv * (iw.cross(w) + tau);
        (*v, acc, q_dot, w_dot)
    }

    /// One classical RK4 step of length `dt` with the input held. The result
    /// has a renormalised quaternion.
    pub fn step_rk4(
        &self,
        s: &RigidBodyState<T>,
        input: &BodyInput<T>,
        dt: T,
    ) -> RigidBodyState<T> {
        let half: T = lit(0.5);
        let sixth: T = lit(1.0 / 6.0);
        let two: T = lit(2.0);
        let (p0, v0, q0, w0) = (
            s.position_world,
            s.velocity_world,
            *s.attitude.quaternion(),
            s.angular_velocity_body,
        );

        let (k1p, k1v, k1q, k1w) = self.derivative(&q0, &v0, &w0, input);
        let h = dt * half;
        let (k2p, k2v, k2q, k2w) =
            self.derivative(&(q0 + k1q * h), &(v0 + k1v * h), &(w0 + k1w * h), input);
        let (k3p, k3v, k3q, k3w) =
            self.derivative(&(q0 + k2q * h), &(v0 + k2v * h), &(w0 + k2w * h), input);
        let (k4p, k4v, k4q, k4w) =
            self.derivative(&(q0 + k3q * dt), &(v0 + k3v * dt), &(w0 + k3w * dt), input);

        let c = dt * sixth;
        let p = p0 + (k1p + k2p * two + k3p * two + k4p) * c;
        let v = v0 + (k1v + k2v * two + k3v * two + k4v) * c;
        let q = q0 + (k1q + k2q * two + k3q * two + k4q) * c;
        let w = w0 + (k1w + k2w * two + k3w * two + k4w) * c;
        let n = q.norm();
        let attitude = if n.is_finite() && n > T::zero() {
            UnitQuaternion::new_unchecked(q / n)
        } else {
            s.attitude
        };
        RigidBodyState {
            position_world: p,
            velocity_world: v,
            attitude,
            angular_velocity_body: w,
        }
    }

    /// Rotational kinetic energy ½ ωᵀ I ω, J.
    pub fn rotational_energy(&self, s: &RigidBodyState<T>) -> T {
        let w = s.angular_velocity_body;
        (w.transpose() * self.inertia * w)[(0, 0)] * lit(0.5)
    }

    /// Angular momentum in the world frame, `R I ω`, N·m·s.
    pub fn angular_momentum_world(&self, s: &RigidBodyState<T>) -> Vector3<T> {
        s.attitude
            .transform_vector(&(self.inertia * s.angular_velocity_body))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torque_free_spin_conserves_energy_and_momentum() {
        let body = RigidBody::<f64>::paper();
        // Near the intermediate axis: the tumbling motion is a hard test.
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        s.angular_velocity_body = Vector3::new(0.3, 4.0, 0.2);
        let e0 = body.rotational_energy(&s);
        let h0 = body.angular_momentum_world(&s);
        let input = BodyInput::zero();
        let body_no_g = RigidBody::new(body.mass(), 0.0, *body.inertia()).unwrap();
        let mut max_dev: f64 = 0.0;
        for _ in 0..10_000 {
            s = body_no_g.step_rk4(&s, &input, 1e-3);
            max_dev = max_dev.max((s.angular_velocity_body - Vector3::new(0.3, 4.0, 0.2)).norm());
        }
        let e1 = body.rotational_energy(&s);
        let h1 = body.angular_momentum_world(&s);
        assert!(
            ((e1 - e0) / e0).abs() < 1e-9,
            "energy drift {}",
            (e1 - e0) / e0
        );
        assert!(
            (h1 - h0).norm() / h0.norm() < 1e-8,
            "momentum drift {}",
            (h1 - h0).norm()
        );
        // It did tumble: the body rate left its initial value by far.
        assert!(max_dev > 4.0, "{max_dev}");
    }

    #[test]
    fn free_fall_is_exact() {
        let body = RigidBody::<f64>::paper();
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        for _ in 0..1000 {
            s = body.step_rk4(&s, &BodyInput::zero(), 1e-3);
        }
        // z = -g t² / 2 at t = 1 s, exact for RK4 on a constant acceleration.
        assert!((s.position_world.z + 0.5 * GRAVITY).abs() < 1e-9);
        assert!((s.velocity_world.z + GRAVITY).abs() < 1e-9);
    }

    #[test]
    fn hover_thrust_balances_gravity() {
        let body = RigidBody::<f64>::paper();
        let mut s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, 1.0));
        let mut input = BodyInput::zero();
        input.force_body = Vector3::new(0.0, 0.0, PAPER_MASS_KG * GRAVITY);
        let sf = body.specific_force_body(&s, &input);
        assert!((sf - Vector3::new(0.0, 0.0, GRAVITY)).norm() < 1e-12);
        for _ in 0..1000 {
            s = body.step_rk4(&s, &input, 1e-3);
        }
        assert!((s.position_world - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn external_torque_world_is_rotated_into_body() {
        let body = RigidBody::<f64>::paper();
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        // Yawed 90°: a world x torque is a body -y torque.
        s.attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, core::f64::consts::FRAC_PI_2);
        let mut input = BodyInput::zero();
        input.torque_world = Vector3::new(0.06, 0.0, 0.0);
        let s1 = body.step_rk4(&s, &input, 1e-3);
        // ω̇_y = -0.06 / 0.06 = -1 rad/s² -> after 1 ms -1e-3 rad/s.
        assert!(
            (s1.angular_velocity_body.y + 1e-3).abs() < 1e-9,
            "{}",
            s1.angular_velocity_body
        );
        assert!(s1.angular_velocity_body.x.abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_mass_properties() {
        assert!(RigidBody::<f64>::new(0.0, 9.81, Matrix3::identity()).is_err());
        assert!(RigidBody::<f64>::new(1.0, 9.81, -Matrix3::identity()).is_err());
        let mut i = Matrix3::identity();
        i[(0, 1)] = 0.5;
        assert_eq!(
            RigidBody::<f64>::new(1.0, 9.81, i),
            Err(RigidBodyError::Inertia)
        );
    }
}
