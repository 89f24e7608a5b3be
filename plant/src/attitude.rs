//! The flight controller's inner loop in the style of PX4 (the paper's
//! flying base runs PX4, section IV-A): attitude P on the quaternion error
//! with the tilt prioritised over yaw, then a rate PID, run at the inner rate
//! (1 kHz by default).
//!
//! Attitude (PX4 `AttitudeControl`): the desired attitude is split into the
//! shortest rotation that aligns the body z axis (the reduced attitude) and
//! the remaining yaw, the yaw part is scaled by `k_ψ / k_φ`, and
//!
//! ```text
//! q_e = q⁻¹ ⊗ q_d,   e = 2 sgn(q_e,w) q_e,xyz,   ω_sp = K_att e  (clamped)
//! ```
//!
//! Rate (PX4 `RateControl`), per axis, in angular-acceleration units and
//! multiplied by the plant's inertia to give torque (the assumption that PX4's
//! normalised gains were tuned for this vehicle):
//!
//! ```text
//! α = K_P (ω_sp − ω) + ∫ K_I (ω_sp − ω) dt − K_D ω̇_f,    τ = I α
//! ```
//!
//! with the integral clamped (anti-windup) and its growth attenuated at large
//! rate errors, and `ω̇_f` the low-pass-filtered derivative of the measured
//! rate (derivative on measurement).

use apm_core::scalar::{lit, Real};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Gains of the inner loop. Defaults are assumptions, see
/// [`AttitudeGains::assumed`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeGains<T: Real> {
    /// Attitude P (roll, pitch, yaw), 1/s.
    pub attitude_p: Vector3<T>,
    /// PX4's yaw weight (MC_YAW_WEIGHT) in `[0, 1]`: how much of the yaw
    /// error enters the reduced-attitude mix; the yaw gain is divided by it
    /// so that small yaw errors still see `attitude_p.z`.
    pub yaw_weight: T,
    /// Rate P, 1/s (angular acceleration per rate error).
    pub rate_p: Vector3<T>,
    /// Rate I, 1/s².
    pub rate_i: Vector3<T>,
    /// Rate D, dimensionless (angular acceleration per angular acceleration).
    pub rate_d: Vector3<T>,
    /// Bound on the rate integral, rad/s².
    pub rate_integral_limit: Vector3<T>,
    /// Bound on the rate setpoint, rad/s.
    pub max_rate: Vector3<T>,
    /// Cut-off of the derivative's low-pass filter, Hz.
    pub derivative_cutoff_hz: T,
}

impl<T: Real> AttitudeGains<T> {
    /// Assumed gains, PX4 defaults carried into SI: attitude P (6.5, 6.5,
    /// 2.8) /s (MC_ROLL_P, MC_PITCH_P, MC_YAW_P), yaw weight 0.4
    /// (MC_YAW_WEIGHT); rate P (20, 20, 8) /s, rate I
    /// (20, 20, 4) /s² (PX4's I/P ratios, ≈1 and 0.5 /s), rate D (0.01, 0.01,
    /// 0); integral limits (60, 60, 2) rad/s² (PX4's 0.3 of full authority
    /// with the assumed rotors and inertia); rate limits (220, 220, 200) °/s;
    /// derivative filter 30 Hz.
    pub fn assumed() -> Self {
        Self {
            attitude_p: Vector3::new(lit(6.5), lit(6.5), lit(2.8)),
            yaw_weight: lit(0.4),
            rate_p: Vector3::new(lit(20.0), lit(20.0), lit(8.0)),
            rate_i: Vector3::new(lit(20.0), lit(20.0), lit(4.0)),
            rate_d: Vector3::new(lit(0.01), lit(0.01), T::zero()),
            rate_integral_limit: Vector3::new(lit(60.0), lit(60.0), lit(2.0)),
            max_rate: Vector3::new(
                lit(220f64.to_radians()),
                lit(220f64.to_radians()),
                lit(200f64.to_radians()),
            ),
            derivative_cutoff_hz: lit(30.0),
        }
    }

    /// Whether every gain is finite and non-negative, attitude P and max
    /// rates positive.
    pub fn is_valid(&self) -> bool {
        let nonneg = |v: &Vector3<T>| v.iter().all(|x| x.is_finite() && *x >= T::zero());
        let pos = |v: &Vector3<T>| v.iter().all(|x| x.is_finite() && *x > T::zero());
        pos(&self.attitude_p)
            && self.yaw_weight.is_finite()
            && self.yaw_weight > T::zero()
            && self.yaw_weight <= T::one()
            && nonneg(&self.rate_p)
            && nonneg(&self.rate_i)
            && nonneg(&self.rate_d)
            && nonneg(&self.rate_integral_limit)
            && pos(&self.max_rate)
            && self.derivative_cutoff_hz.is_finite()
            && self.derivative_cutoff_hz > T::zero()
    }
}

/// PX4-style attitude and rate controller with its integrator state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeController<T: Real> {
    gains: AttitudeGains<T>,
    inertia: Matrix3<T>,
    rate_integral: Vector3<T>,
    previous_rate: Option<Vector3<T>>,
    filtered_angular_acceleration: Vector3<T>,
}

impl<T: Real> AttitudeController<T> {
    /// A controller for a body of inertia `inertia` (body frame, kg·m²).
    pub fn new(gains: AttitudeGains<T>, inertia: Matrix3<T>) -> Self {
        Self {
            gains,
            inertia,
            rate_integral: Vector3::zeros(),
            previous_rate: None,
            filtered_angular_acceleration: Vector3::zeros(),
        }
    }

    /// The gains.
    pub fn gains(&self) -> &AttitudeGains<T> {
        &self.gains
    }

    /// Clears the integrator and the derivative filter.
    pub fn reset(&mut self) {
        self.rate_integral = Vector3::zeros();
        self.previous_rate = None;
        self.filtered_angular_acceleration = Vector3::zeros();
    }

    /// The rate integral, rad/s².
    pub fn rate_integral(&self) -> Vector3<T> {
        self.rate_integral
    }

    /// Attitude P (PX4 `AttitudeControl::update`): the body-rate setpoint
    /// that turns `q` towards `q_sp`, rad/s.
    pub fn rate_setpoint(&self, q: &UnitQuaternion<T>, q_sp: &UnitQuaternion<T>) -> Vector3<T> {
        let g = &self.gains;
        let e_z = q.transform_vector(&Vector3::z());
        let e_z_d = q_sp.transform_vector(&Vector3::z());
        // Reduced attitude: shortest rotation from e_z to e_z_d, composed with
        // the present attitude.
        // Shortest rotation a -> b without trigonometry: normalise
        // (1 + a·b, a × b); near 180° (|x| or |y| of it ≈ 1) PX4 falls back
        // to the full setpoint.
        let one_eps: T = lit(1.0 - 1e-5);
        let half_way = Quaternion::from_parts(T::one() + e_z.dot(&e_z_d), e_z.cross(&e_z_d));
        let norm = half_way.norm();
        let qd_red = if norm > lit(1e-9) {
            let r = UnitQuaternion::new_unchecked(half_way / norm);
            if r.i.abs() <= one_eps && r.j.abs() <= one_eps {
                r * q
            } else {
                *q_sp
            }
        } else {
            *q_sp
        };
        // The yaw left between the reduced and the full setpoint, scaled by
        // the yaw weight.
        let yaw_w = g.yaw_weight.max(lit(1e-4)).min(T::one());
        let mut q_mix = qd_red.inverse() * q_sp;
        if q_mix.w < T::zero() {
            q_mix = UnitQuaternion::new_unchecked(-q_mix.into_inner());
        }
        // q_mix is a rotation about z by α (w = cos α/2, z = sin α/2, w >= 0);
        // PX4 takes (cos(k acos w), sin(k asin z)) = the same rotation by k α.
        let (s, c) = (yaw_w * q_mix.k.atan2(q_mix.w)).sin_cos();
        let yaw_part = Quaternion::new(c, T::zero(), T::zero(), s);
        let qd = UnitQuaternion::new_normalize(qd_red.into_inner() * yaw_part);
        let qe = q.inverse() * qd;
        let two: T = lit(2.0);
        let sign = if qe.w >= T::zero() { two } else { -two };
        let e = Vector3::new(qe.i, qe.j, qe.k) * sign;
        let mut gain = g.attitude_p;
        gain.z /= yaw_w;
        let mut rate = e.component_mul(&gain);
        for i in 0..3 {
            rate[i] = rate[i].max(-g.max_rate[i]).min(g.max_rate[i]);
        }
        rate
    }

    /// Rate PID (PX4 `RateControl::update`): body torque, N·m, for a rate
    /// setpoint; advances the integrator and derivative filter by `dt`.
    pub fn rate_torque(&mut self, rate_sp: &Vector3<T>, rate: &Vector3<T>, dt: T) -> Vector3<T> {
        let g = self.gains;
        if !(dt.is_finite() && dt > T::zero()) {
            return Vector3::zeros();
        }
        if let Some(prev) = self.previous_rate {
            let raw = (rate - prev) / dt;
            let rc = T::one() / (T::two_pi() * g.derivative_cutoff_hz);
            let a = dt / (rc + dt);
            self.filtered_angular_acceleration += (raw - self.filtered_angular_acceleration) * a;
        }
        self.previous_rate = Some(*rate);
        let err = rate_sp - rate;
        let alpha = err.component_mul(&g.rate_p) + self.rate_integral
            - self.filtered_angular_acceleration.component_mul(&g.rate_d);
        // Integral update with PX4's attenuation at large errors (400 °/s).
        let big: T = lit(400f64.to_radians());
        for i in 0..3 {
            let r = err[i] / big;
            let factor = (T::one() - r * r).max(T::zero());
            let next = self.rate_integral[i] + factor * g.rate_i[i] * err[i] * dt;
            let lim = g.rate_integral_limit[i];
            self.rate_integral[i] = next.max(-lim).min(lim);
        }
        self.inertia * alpha
    }

    /// One inner-loop step: attitude P then rate PID.
    pub fn update(
        &mut self,
        q: &UnitQuaternion<T>,
        rate: &Vector3<T>,
        q_sp: &UnitQuaternion<T>,
        dt: T,
    ) -> Vector3<T> {
        let sp = self.rate_setpoint(q, q_sp);
        self.rate_torque(&sp, rate, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rigid_body::{BodyInput, RigidBody, RigidBodyState};
    use apm_core::rotation::{from_rpy, quaternion_from_rpy, to_rpy};

    #[test]
    fn rpy_quaternion_matches_rotation_convention() {
        let rpy = [0.2, -0.3, 1.1];
        let q = quaternion_from_rpy(&rpy);
        let m = from_rpy(rpy[0], rpy[1], rpy[2]);
        assert!((q.to_rotation_matrix().into_inner() - m).amax() < 1e-12);
    }

    #[test]
    fn small_roll_error_gives_proportional_rate() {
        let c = AttitudeController::<f64>::new(AttitudeGains::assumed(), Matrix3::identity());
        let q = UnitQuaternion::identity();
        let sp = quaternion_from_rpy(&[0.05, 0.0, 0.0]);
        let r = c.rate_setpoint(&q, &sp);
        assert!((r.x - 6.5 * 0.05).abs() < 1e-4, "{r}");
        assert!(r.y.abs() < 1e-9 && r.z.abs() < 1e-9);
        // Yaw only: weighted by the yaw weight and compensated, so the rate
        // is k_ψ ψ for small errors.
        let sp = quaternion_from_rpy(&[0.0, 0.0, 0.1]);
        let r = c.rate_setpoint(&q, &sp);
        assert!((r.z - 2.8 * 0.1).abs() < 1e-3, "{r}");
    }

    #[test]
    fn closed_inner_loop_reaches_the_setpoint() {
        // Ideal torque actuator: the cascade converges to the setpoint.
        let body = RigidBody::<f64>::paper();
        let mut c = AttitudeController::new(AttitudeGains::assumed(), *body.inertia());
        let body = RigidBody::new(body.mass(), 0.0, *body.inertia()).unwrap();
        let mut s = RigidBodyState::at_rest(Vector3::zeros());
        let rpy_sp = [0.1, -0.15, 0.3];
        let sp = quaternion_from_rpy(&rpy_sp);
        // 8 s: the yaw rate integrator's slow tail (PI zero at 0.5 /s).
        for _ in 0..8000 {
            let tau = c.update(&s.attitude, &s.angular_velocity_body, &sp, 1e-3);
            let mut input = BodyInput::zero();
            input.torque_body = tau;
            s = body.step_rk4(&s, &input, 1e-3);
        }
        let rpy = to_rpy(&s.attitude.to_rotation_matrix().into_inner());
        for i in 0..3 {
            assert!(
                (rpy[i] - rpy_sp[i]).abs() < 1e-3,
                "axis {i}: {} vs {}",
                rpy[i],
                rpy_sp[i]
            );
        }
    }

    #[test]
    fn integral_is_clamped() {
        let mut c = AttitudeController::<f64>::new(AttitudeGains::assumed(), Matrix3::identity());
        for _ in 0..100_000 {
            c.rate_torque(&Vector3::new(1.0, 1.0, 1.0), &Vector3::zeros(), 1e-3);
        }
        let i = c.rate_integral();
        assert!((i.x - 60.0).abs() < 1e-9 && (i.z - 2.0).abs() < 1e-9, "{i}");
    }
}
