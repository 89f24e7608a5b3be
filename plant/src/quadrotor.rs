//! The quadrotor's actuators: X-configuration control allocation `F = B u`
//! (paper eq. 7, `u_i = ω̄_i²`), a saturating mixer, and first-order rotor
//! lag.
//!
//! Body frame x forward, y left, z up. Rotor `i` sits at `(x_i, y_i)` on an
//! arm of length `l` at 45° to the axes (PX4's quad-X numbering):
//!
//! | rotor | position      | spin (seen from above) | yaw reaction |
//! |-------|---------------|------------------------|--------------|
//! | 1     | front right   | CCW                    | −k_m ω̄²      |
//! | 2     | rear left     | CCW                    | −k_m ω̄²      |
//! | 3     | front left    | CW                     | +k_m ω̄²      |
//! | 4     | rear right    | CW                     | +k_m ω̄²      |
//!
//! Rotor thrust `k_f ω̄²` along body z gives `τ = r_i × f_i e3 =
//! (y_i f_i, −x_i f_i, 0)`, so, with `a = l/√2`,
//!
//! ```text
//!         ⎡  0      0      0      0   ⎤
//!         ⎢  0      0      0      0   ⎥
//! B = k_f ⎢  1      1      1      1   ⎥      F = [λ e3; τ] = B u
//!         ⎢ −a      a      a     −a   ⎥
//!         ⎢ −a      a     −a      a   ⎥
//!         ⎣ −c     −c      c      c   ⎦      c = k_m / k_f
//! ```

use apm_core::scalar::{lit, Real};
use nalgebra::{Matrix4, Matrix6x4, Vector3, Vector4};

/// Rotor and frame figures. Every default is an assumption (the paper gives
/// none): see [`QuadrotorParams::assumed`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuadrotorParams<T: Real> {
    /// Distance from the CoM to each rotor axis, m.
    pub arm_length_m: T,
    /// Thrust coefficient `k_f`: thrust = `k_f ω̄²`, N/(rad/s)².
    pub thrust_coefficient: T,
    /// Drag-torque coefficient `k_m`: reaction torque = `k_m ω̄²`, N·m/(rad/s)².
    pub torque_coefficient: T,
    /// First-order rotor-speed time constant, s.
    pub rotor_time_constant_s: T,
    /// Lowest rotor speed (idle), rad/s.
    pub rotor_speed_min: T,
    /// Highest rotor speed, rad/s.
    pub rotor_speed_max: T,
}

impl<T: Real> QuadrotorParams<T> {
    /// Assumed figures for a 3.5 kg quad-X with 12-13" propellers:
    /// arm 0.25 m; `k_f = 1.5e-5 N/(rad/s)²` (hover at ≈760 rad/s, 8.66 N per
    /// rotor); `k_m = 2.4e-7 N·m/(rad/s)²` (`k_m/k_f = 0.016 m`); rotor time
    /// constant 30 ms; speed range 140..1155 rad/s, i.e. per-rotor thrust
    /// 0.29..20 N (thrust-to-weight ≈ 2.3).
    pub fn assumed() -> Self {
        Self {
            arm_length_m: lit(0.25),
            thrust_coefficient: lit(1.5e-5),
            torque_coefficient: lit(2.4e-7),
            rotor_time_constant_s: lit(0.03),
            rotor_speed_min: lit(140.0),
            rotor_speed_max: lit(1155.0),
        }
    }

    /// Each rotor axis' offset from the CoM in the body's x-y plane, in
    /// PX4's quad-X order (module table: front right, rear left, front
    /// left, rear right), `(±l/√2, ±l/√2, 0)`, m.
    pub fn rotor_offsets_body(&self) -> [Vector3<T>; 4] {
        let a = self.arm_length_m / lit::<T>(2.0).sqrt();
        [(a, -a), (-a, a), (a, a), (-a, -a)].map(|(x, y)| Vector3::new(x, y, T::zero()))
    }

    /// Per-rotor thrust limits `(k_f ω̄_min², k_f ω̄_max²)`, N.
    pub fn thrust_limits(&self) -> (T, T) {
        let kf = self.thrust_coefficient;
        (
            kf * self.rotor_speed_min * self.rotor_speed_min,
            kf * self.rotor_speed_max * self.rotor_speed_max,
        )
    }
}

/// Invalid rotor figures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QuadrotorError {
    /// A figure is not finite and positive, or min speed >= max speed.
    Parameter(&'static str),
    /// The allocation matrix is singular.
    Singular,
}

impl core::fmt::Display for QuadrotorError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            QuadrotorError::Parameter(p) => write!(f, "quadrotor parameter {p} is not valid"),
            QuadrotorError::Singular => write!(f, "allocation matrix is singular"),
        }
    }
}

/// Which limits the mixer hit at a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MixerSaturation {
    /// Roll/pitch torque had to be scaled down.
    pub roll_pitch: bool,
    /// Collective thrust was shifted to fit roll/pitch.
    pub thrust: bool,
    /// Yaw torque was scaled down.
    pub yaw: bool,
}

/// Rotors with lag, the allocation `B` and its inverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quadrotor<T: Real> {
    params: QuadrotorParams<T>,
    /// Rows (λ, τx, τy, τz) of B per unit thrust (B / k_f without the zero rows).
    b_thrust: Matrix4<T>,
    b_thrust_inv: Matrix4<T>,
    rotor_speed: [T; 4],
    lag_dt: T,
    lag_alpha: T,
}

impl<T: Real> Quadrotor<T> {
    /// Validates `params` and builds the allocation; rotors start at hover
    /// speed for `hover_thrust_n` (total).
    pub fn new(params: QuadrotorParams<T>, hover_thrust_n: T) -> Result<Self, QuadrotorError> {
        let pos = |v: T| v.is_finite() && v > T::zero();
        if !pos(params.arm_length_m) {
            return Err(QuadrotorError::Parameter("arm_length_m"));
        }
        if !pos(params.thrust_coefficient) {
            return Err(QuadrotorError::Parameter("thrust_coefficient"));
        }
        if !pos(params.torque_coefficient) {
            return Err(QuadrotorError::Parameter("torque_coefficient"));
        }
        if !pos(params.rotor_time_constant_s) {
            return Err(QuadrotorError::Parameter("rotor_time_constant_s"));
        }
        if !(params.rotor_speed_min.is_finite() && params.rotor_speed_min >= T::zero()) {
            return Err(QuadrotorError::Parameter("rotor_speed_min"));
        }
        if !(pos(params.rotor_speed_max) && params.rotor_speed_max > params.rotor_speed_min) {
            return Err(QuadrotorError::Parameter("rotor_speed_max"));
        }
        let a = params.arm_length_m / lit::<T>(2.0).sqrt();
        let c = params.torque_coefficient / params.thrust_coefficient;
        let o = T::one();
        #[rustfmt::skip]
        let b_thrust = Matrix4::new(
            o, o, o, o,
            -a, a, a, -a,
            -a, a, -a, a,
            -c, -c, c, c,
        );
        let b_thrust_inv = b_thrust.try_inverse().ok_or(QuadrotorError::Singular)?;
        let mut q = Self {
            params,
            b_thrust,
            b_thrust_inv,
            rotor_speed: [T::zero(); 4],
            lag_dt: T::zero(),
            lag_alpha: T::zero(),
        };
        let per = if hover_thrust_n.is_finite() {
            hover_thrust_n / lit(4.0)
        } else {
            T::zero()
        };
        let w = q.speed_for_thrust(per);
        q.rotor_speed = [w; 4];
        Ok(q)
    }

    /// The figures this was built from.
    pub fn params(&self) -> &QuadrotorParams<T> {
        &self.params
    }

    /// The allocation matrix `B` of eq. 7 (6×4, on `u_i = ω̄_i²`).
    pub fn allocation_matrix(&self) -> Matrix6x4<T> {
        let mut b = Matrix6x4::zeros();
        for r in 0..4 {
            for col in 0..4 {
                b[(r + 2, col)] = self.b_thrust[(r, col)] * self.params.thrust_coefficient;
            }
        }
        b
    }

    /// `(λ, τ_body)` for per-rotor thrusts `f` (N): rows 3-6 of `B u`.
    pub fn wrench_of_thrusts(&self, f: &[T; 4]) -> (T, Vector3<T>) {
        let w = self.b_thrust * Vector4::new(f[0], f[1], f[2], f[3]);
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }

    /// Unsaturated per-rotor thrusts for `(λ, τ)`: `B⁻¹ [λ; τ]`.
    pub fn thrusts_for_wrench(&self, thrust: T, torque: &Vector3<T>) -> [T; 4] {
        let f = self.b_thrust_inv * Vector4::new(thrust, torque.x, torque.y, torque.z);
        [f[0], f[1], f[2], f[3]]
    }

    /// Saturating mixer: per-rotor thrusts within the limits, with priority
    /// roll/pitch, then collective thrust, then yaw (as PX4's mixer
    /// desaturates). Non-finite demands give the hover split of zero torque.
    pub fn mix(&self, thrust: T, torque: &Vector3<T>) -> ([T; 4], MixerSaturation) {
        let (lo, hi) = self.params.thrust_limits();
        let mut sat = MixerSaturation::default();
        let finite = thrust.is_finite() && torque.iter().all(|v| v.is_finite());
        let (thrust, torque) = if finite {
            (thrust, *torque)
        } else {
            (T::zero(), Vector3::zeros())
        };
        let quarter: T = lit(0.25);
        let mean = (thrust * quarter).max(lo).min(hi);
        if mean != thrust * quarter {
            sat.thrust = true;
        }
        let rp = self.thrusts_for_wrench(T::zero(), &Vector3::new(torque.x, torque.y, T::zero()));
        let yaw = self.thrusts_for_wrench(T::zero(), &Vector3::new(T::zero(), T::zero(), torque.z));
        let (mut rp_min, mut rp_max) = (rp[0], rp[0]);
        for &v in &rp[1..] {
            rp_min = rp_min.min(v);
            rp_max = rp_max.max(v);
        }
        // Roll/pitch: scale if their spread exceeds the thrust range.
        let span = hi - lo;
        let mut scale = T::one();
        if rp_max - rp_min > span {
            scale = span / (rp_max - rp_min);
            sat.roll_pitch = true;
        }
        // Collective: shift so the scaled roll/pitch fits.
        let lo_mean = lo - rp_min * scale;
        let hi_mean = hi - rp_max * scale;
        let shifted = mean.max(lo_mean).min(hi_mean);
        if shifted != mean {
            sat.thrust = true;
        }
        let mut base = [T::zero(); 4];
        for i in 0..4 {
            base[i] = shifted + rp[i] * scale;
        }
        // Yaw: the largest fraction k in [0, 1] that keeps every rotor inside.
        let mut k = T::one();
        for i in 0..4 {
            if yaw[i] > T::zero() {
                k = k.min(((hi - base[i]) / yaw[i]).max(T::zero()));
            } else if yaw[i] < T::zero() {
                k = k.min(((lo - base[i]) / yaw[i]).max(T::zero()));
            }
        }
        if k < T::one() {
            sat.yaw = true;
        }
        let mut out = [T::zero(); 4];
        for i in 0..4 {
            out[i] = (base[i] + yaw[i] * k).max(lo).min(hi);
        }
        (out, sat)
    }

    /// Rotor speed that produces thrust `f` (N), clamped to the speed range.
    pub fn speed_for_thrust(&self, f: T) -> T {
        let f = if f.is_finite() {
            f.max(T::zero())
        } else {
            T::zero()
        };
        (f / self.params.thrust_coefficient)
            .sqrt()
            .max(self.params.rotor_speed_min)
            .min(self.params.rotor_speed_max)
    }

    /// Advances the rotor speeds over `dt` towards the speeds of the thrust
    /// commands `f_cmd` (N): exact solution of `τ_m ω̄̇ = ω̄_cmd − ω̄` with the
    /// command held.
    pub fn step(&mut self, f_cmd: &[T; 4], dt: T) {
        if !(dt.is_finite() && dt > T::zero()) {
            return;
        }
        if dt != self.lag_dt {
            self.lag_dt = dt;
            self.lag_alpha = T::one() - (-dt / self.params.rotor_time_constant_s).exp();
        }
        for i in 0..4 {
            let target = self.speed_for_thrust(f_cmd[i]);
            self.rotor_speed[i] += (target - self.rotor_speed[i]) * self.lag_alpha;
        }
    }

    /// Present rotor speeds ω̄_i, rad/s.
    pub fn rotor_speeds(&self) -> [T; 4] {
        self.rotor_speed
    }

    /// Present per-rotor thrusts `k_f ω̄_i²`, N.
    pub fn rotor_thrusts(&self) -> [T; 4] {
        let kf = self.params.thrust_coefficient;
        let w = self.rotor_speed;
        [
            kf * w[0] * w[0],
            kf * w[1] * w[1],
            kf * w[2] * w[2],
            kf * w[3] * w[3],
        ]
    }

    /// Present `(λ, τ_body)` produced by the rotors: `B Ω²` (eq. 7).
    pub fn wrench(&self) -> (T, Vector3<T>) {
        self.wrench_of_thrusts(&self.rotor_thrusts())
    }

    /// Sets all rotors to the speed of `total_thrust_n / 4` each.
    pub fn set_hover(&mut self, total_thrust_n: T) {
        let w = self.speed_for_thrust(total_thrust_n / lit(4.0));
        self.rotor_speed = [w; 4];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rigid_body::{GRAVITY, PAPER_MASS_KG};

    fn quad() -> Quadrotor<f64> {
        Quadrotor::new(QuadrotorParams::assumed(), PAPER_MASS_KG * GRAVITY).unwrap()
    }

    /// The hub offsets are the ones the allocation puts the thrust at: rotor
    /// `i`'s thrust `f` gives the torque `r_i × f e3 = (y_i f, −x_i f, 0)`.
    #[test]
    fn rotor_offsets_are_where_the_allocation_acts() {
        let q = quad();
        let r = q.params().rotor_offsets_body();
        for (i, hub) in r.iter().enumerate() {
            let mut f = [0.0; 4];
            f[i] = 2.0;
            let (lambda, tau) = q.wrench_of_thrusts(&f);
            assert_eq!(lambda, 2.0);
            let expect = hub.cross(&Vector3::new(0.0, 0.0, 2.0));
            assert!(
                (tau.xy() - expect.xy()).norm() < 1e-12,
                "rotor {i}: {tau} vs {expect}"
            );
            assert!((hub.norm() - 0.25).abs() < 1e-12 && hub.z == 0.0);
        }
    }

    #[test]
    fn hover_splits_mg_over_four_rotors() {
        let q = quad();
        let mg = PAPER_MASS_KG * GRAVITY;
        let (f, sat) = q.mix(mg, &Vector3::zeros());
        assert_eq!(sat, MixerSaturation::default());
        for fi in f {
            assert!((fi - mg / 4.0).abs() < 1e-12, "{fi}");
        }
        // The rotors start at that speed and produce exactly m g, no torque.
        let (lambda, tau) = q.wrench();
        assert!((lambda - mg).abs() < 1e-9, "{lambda}");
        assert!(tau.norm() < 1e-9);
        assert!((q.rotor_speeds()[0] - (mg / 4.0 / 1.5e-5).sqrt()).abs() < 1e-9);
    }

    #[test]
    fn allocation_inverts() {
        let q = quad();
        let tau = Vector3::new(0.4, -0.3, 0.05);
        let f = q.thrusts_for_wrench(30.0, &tau);
        let (l, t) = q.wrench_of_thrusts(&f);
        assert!((l - 30.0).abs() < 1e-12 && (t - tau).norm() < 1e-12);
        // B (6×4, on ω̄²) has zero x/y force rows and the documented entries.
        let b = q.allocation_matrix();
        let a = 0.25 / 2f64.sqrt();
        assert_eq!(b[(0, 0)], 0.0);
        assert!((b[(2, 1)] - 1.5e-5).abs() < 1e-18);
        assert!((b[(3, 0)] + a * 1.5e-5).abs() < 1e-15);
        assert!((b[(5, 2)] - 2.4e-7).abs() < 1e-18);
        // Roll torque from the left rotors (2, 3) raised: positive τx.
        let (_, t) = q.wrench_of_thrusts(&[5.0, 6.0, 6.0, 5.0]);
        assert!((t.x - 2.0 * a).abs() < 1e-12 && t.y.abs() < 1e-12);
    }

    #[test]
    fn mixer_gives_up_yaw_before_roll() {
        let q = quad();
        let mg = PAPER_MASS_KG * GRAVITY;
        // A yaw demand far beyond authority with a moderate roll demand.
        let (f, sat) = q.mix(mg, &Vector3::new(0.5, 0.0, 5.0));
        assert!(sat.yaw && !sat.roll_pitch);
        let (l, t) = q.wrench_of_thrusts(&f);
        assert!((t.x - 0.5).abs() < 1e-9, "roll kept: {}", t.x);
        assert!((l - mg).abs() < 1e-9, "thrust kept: {l}");
        assert!(t.z > 0.1 && t.z < 5.0, "yaw partly delivered: {}", t.z);
        let (lo, hi) = q.params().thrust_limits();
        assert!(f.iter().all(|&x| x >= lo - 1e-12 && x <= hi + 1e-12));
    }

    #[test]
    fn rotor_lag_is_first_order() {
        let mut q = quad();
        let f0 = q.rotor_thrusts()[0];
        let w0 = q.rotor_speeds()[0];
        let target = q.speed_for_thrust(f0 * 1.5);
        // After one time constant: 63.2 % of the speed step.
        for _ in 0..30 {
            q.step(&[f0 * 1.5; 4], 1e-3);
        }
        let frac = (q.rotor_speeds()[0] - w0) / (target - w0);
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{frac}");
    }

    #[test]
    fn thrust_limits_hold_and_nan_is_harmless() {
        let q = quad();
        let (lo, hi) = q.params().thrust_limits();
        let (f, sat) = q.mix(1000.0, &Vector3::zeros());
        assert!(sat.thrust && f.iter().all(|&x| (x - hi).abs() < 1e-12));
        let (f, _) = q.mix(f64::NAN, &Vector3::new(f64::INFINITY, 0.0, 0.0));
        assert!(f.iter().all(|&x| (x - lo).abs() < 1e-12));
    }
}
