//! A Dynamixel XH430 servo in current-based position mode (paper section
//! IV-B): a position PID drives the motor as a voltage (PWM) command, the
//! present current, hence the output torque, is clamped to the torque cap,
//! so a load above the cap back-drives the servo while a load below it is
//! held.
//!
//! ```text
//! u   = clamp(K_P e + K_I ∫e − K_D Θ̇, ±τ_stall)      e = Θ_goal − Θ   (PWM as torque)
//! τ_m = clamp(u − (τ_stall / ω_nl) Θ̇, ±min(cap, τ_stall))        (back-EMF, current limit)
//! J Θ̈ = τ_m + τ_load + τ_stop − b Θ̇ − τ_c sgn(Θ̇)
//! ```
//!
//! `τ_load` is the torque the environment exerts on the output shaft (the
//! tip force through the arm's Jacobian), `τ_stop` a stiff spring-damper at
//! the mechanical range limits, `τ_c` the gearbox's Coulomb friction (it
//! sticks while the other torques stay below it, so the servo back-drives
//! once the load exceeds the cap plus `τ_c`). Integrated by semi-implicit
//! Euler at the inner rate, the friction as a velocity clamp (stable for any
//! step). Every figure is an assumption unless it is from the XH430-W350
//! datasheet (stall torque, no-load speed at 12 V); see
//! [`ServoParams::xh430`].

use apm_core::scalar::{lit, Real};

/// Servo figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoParams<T: Real> {
    /// Output-side inertia (rotor reflected through the gear, plus the
    /// proximal link), kg·m².
    pub inertia: T,
    /// Viscous friction at the output, N·m·s/rad.
    pub viscous_friction: T,
    /// Coulomb (gear) friction at the output, N·m.
    pub coulomb_friction: T,
    /// Position P gain, N·m/rad (PWM expressed as stall-torque fraction).
    pub kp: T,
    /// Position I gain, N·m/(rad·s).
    pub ki: T,
    /// Position D gain, N·m·s/rad.
    pub kd: T,
    /// Stall torque at the supply voltage, N·m.
    pub stall_torque: T,
    /// No-load speed, rad/s.
    pub no_load_speed: T,
    /// Lower mechanical limit, rad.
    pub angle_min: T,
    /// Upper mechanical limit, rad.
    pub angle_max: T,
    /// Stiffness of the end stops, N·m/rad.
    pub stop_stiffness: T,
    /// Damping of the end stops, N·m·s/rad.
    pub stop_damping: T,
}

impl<T: Real> ServoParams<T> {
    /// XH430-W350 at 12 V: stall 4.1 N·m, no-load 46 rpm (4.82 rad/s), from
    /// the datasheet. Assumed: output inertia 0.01 kg·m² (≈0.8 g·cm² rotor ×
    /// 353.5² gear ratio); viscous friction 0.02 N·m·s/rad, gear Coulomb
    /// friction 0.02 N·m (a third of the compliant cap); P 15 N·m/rad
    /// (Dynamixel's default position P of 800, full PWM at ≈12°), I and D 0
    /// (Dynamixel defaults); end stops at ±π/2 (the plant narrows them to the
    /// arm's range), 50 N·m/rad and 1 N·m·s/rad.
    pub fn xh430() -> Self {
        Self {
            inertia: lit(0.01),
            viscous_friction: lit(0.02),
            coulomb_friction: lit(0.02),
            kp: lit(15.0),
            ki: T::zero(),
            kd: T::zero(),
            stall_torque: lit(4.1),
            no_load_speed: lit(46.0 * core::f64::consts::TAU / 60.0),
            angle_min: -T::frac_pi_2(),
            angle_max: T::frac_pi_2(),
            stop_stiffness: lit(50.0),
            stop_damping: lit(1.0),
        }
    }

    /// Whether every figure is finite, the inertia, stall torque and
    /// no-load speed positive, the rest non-negative, and min < max.
    pub fn is_valid(&self) -> bool {
        let pos = |v: T| v.is_finite() && v > T::zero();
        let nonneg = |v: T| v.is_finite() && v >= T::zero();
        pos(self.inertia)
            && nonneg(self.viscous_friction)
            && nonneg(self.coulomb_friction)
            && nonneg(self.kp)
            && nonneg(self.ki)
            && nonneg(self.kd)
            && pos(self.stall_torque)
            && pos(self.no_load_speed)
            && self.angle_min.is_finite()
            && self.angle_max.is_finite()
            && self.angle_min < self.angle_max
            && nonneg(self.stop_stiffness)
            && nonneg(self.stop_damping)
    }
}

/// One servo's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Servo<T: Real> {
    params: ServoParams<T>,
    angle: T,
    velocity: T,
    integral: T,
    motor_torque: T,
    load_torque: T,
    stalled: bool,
}

impl<T: Real> Servo<T> {
    /// At rest at `angle` rad.
    pub fn new(params: ServoParams<T>, angle: T) -> Self {
        Self {
            params,
            angle,
            velocity: T::zero(),
            integral: T::zero(),
            motor_torque: T::zero(),
            load_torque: T::zero(),
            stalled: false,
        }
    }

    /// The figures.
    pub fn params(&self) -> &ServoParams<T> {
        &self.params
    }

    /// Mutable figures (the plant narrows the end stops).
    pub fn params_mut(&mut self) -> &mut ServoParams<T> {
        &mut self.params
    }

    /// Output angle Θ, rad.
    pub fn angle(&self) -> T {
        self.angle
    }

    /// Output speed Θ̇, rad/s.
    pub fn velocity(&self) -> T {
        self.velocity
    }

    /// Motor torque of the last step (what the present current reports), N·m.
    pub fn motor_torque(&self) -> T {
        self.motor_torque
    }

    /// Load torque of the last step, N·m.
    pub fn load_torque(&self) -> T {
        self.load_torque
    }

    /// Puts the servo at rest at `angle`.
    pub fn set_angle(&mut self, angle: T) {
        self.angle = angle;
        self.velocity = T::zero();
        self.integral = T::zero();
    }

    /// Jams (`true`) or frees the output shaft: while stalled the angle
    /// stays where it is and the speed is zero whatever the load, the
    /// position loop still drives the motor against the jam (its torque
    /// still capped), and the integrator holds.
    pub fn set_stalled(&mut self, stalled: bool) {
        self.stalled = stalled;
        if stalled {
            self.velocity = T::zero();
        }
    }

    /// Whether the output shaft is jammed.
    pub fn is_stalled(&self) -> bool {
        self.stalled
    }

    /// One step of `dt` towards `goal` rad with torque cap `cap` N·m (the
    /// current limit; non-finite or negative caps count as 0) against
    /// `load` N·m. Non-finite goals hold the present angle.
    pub fn step(&mut self, goal: T, cap: T, load: T, dt: T) {
        let p = self.params;
        if !(dt.is_finite() && dt > T::zero()) {
            return;
        }
        let goal = if goal.is_finite() { goal } else { self.angle };
        let cap = if cap.is_finite() {
            cap.max(T::zero())
        } else {
            T::zero()
        };
        let load = if load.is_finite() { load } else { T::zero() };
        let limit = cap.min(p.stall_torque);
        let e = goal - self.angle;
        // PWM command (as a fraction of stall torque), saturated at 100 %.
        let u_raw = p.kp * e + p.ki * self.integral - p.kd * self.velocity;
        let u = u_raw.max(-p.stall_torque).min(p.stall_torque);
        // Integrator with conditional anti-windup: only while unsaturated.
        if p.ki > T::zero() && u == u_raw && !self.stalled {
            let next = self.integral + e * dt;
            let bound = p.stall_torque / p.ki;
            self.integral = next.max(-bound).min(bound);
        }
        let emf = p.stall_torque / p.no_load_speed * self.velocity;
        let tau_m = (u - emf).max(-limit).min(limit);
        let mut tau_stop = T::zero();
        if self.angle < p.angle_min {
            tau_stop = p.stop_stiffness * (p.angle_min - self.angle)
                - p.stop_damping * self.velocity.min(T::zero());
        } else if self.angle > p.angle_max {
            tau_stop = p.stop_stiffness * (p.angle_max - self.angle)
                - p.stop_damping * self.velocity.max(T::zero());
        }
        if self.stalled {
            self.motor_torque = tau_m;
            self.load_torque = load;
            return;
        }
        let acc = (tau_m + load + tau_stop - p.viscous_friction * self.velocity) / p.inertia;
        let v_free = self.velocity + acc * dt;
        // Coulomb friction: removes up to τ_c dt / J of speed, never reverses it.
        let dv = p.coulomb_friction * dt / p.inertia;
        let v = if v_free > dv {
            v_free - dv
        } else if v_free < -dv {
            v_free + dv
        } else {
            T::zero()
        };
        let a = self.angle + v * dt;
        if v.is_finite() && a.is_finite() {
            self.velocity = v;
            self.angle = a;
        }
        self.motor_torque = tau_m;
        self.load_torque = load;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cap: f64, load: f64, seconds: f64) -> Servo<f64> {
        let mut s = Servo::<f64>::new(ServoParams::xh430(), 0.0);
        let n = (seconds / 1e-3) as usize;
        for _ in 0..n {
            s.step(0.0, cap, load, 1e-3);
        }
        s
    }

    #[test]
    fn load_below_cap_is_held() {
        // 0.05 N·m against the 0.06 N·m cap: held, deflected by at most
        // (load ± friction) / K_P.
        let s = run(0.06, 0.05, 3.0);
        assert!(
            s.angle() > 0.03 / 15.0 - 1e-9 && s.angle() < 0.05 / 15.0 + 1e-9,
            "{}",
            s.angle()
        );
        assert!(s.velocity().abs() < 1e-12);
        // 0.07 N·m: above the cap but within cap + friction, still held.
        let s = run(0.06, 0.07, 3.0);
        assert!(
            s.angle() < 0.01 && s.velocity().abs() < 1e-12,
            "{}",
            s.angle()
        );
    }

    #[test]
    fn load_above_cap_back_drives() {
        // 0.10 N·m against the same 0.06 N·m cap: the servo turns away and
        // keeps turning until the end stop carries the excess.
        let s = run(0.06, 0.10, 1.0);
        assert!(s.angle() > 0.5, "{}", s.angle());
        assert!((s.motor_torque() + 0.06).abs() < 1e-12, "motor at the cap");
        let s = run(0.06, 0.10, 10.0);
        // Stop spring: the 0.04 N·m excess, give or take the 0.02 N·m
        // friction, over 50 N·m/rad beyond π/2.
        let beyond = s.angle() - core::f64::consts::FRAC_PI_2;
        assert!(
            beyond > 0.02 / 50.0 - 1e-6 && beyond < 0.06 / 50.0 + 1e-6,
            "{}",
            s.angle()
        );
        // The stiff cap (0.28 N·m) holds the same load.
        let s = run(0.28, 0.10, 3.0);
        assert!(
            s.angle() > 0.08 / 15.0 - 1e-9 && s.angle() < 0.10 / 15.0 + 1e-9,
            "{}",
            s.angle()
        );
    }

    #[test]
    fn a_stalled_servo_holds_its_angle_and_drives_against_the_jam_at_its_cap() {
        let mut s = Servo::<f64>::new(ServoParams::xh430(), 0.1);
        s.set_stalled(true);
        for _ in 0..500 {
            s.step(0.5, 0.06, -1.0, 1e-3);
        }
        assert_eq!((s.angle(), s.velocity()), (0.1, 0.0));
        // P 15 N·m/rad × 0.4 rad saturates at the 0.06 N·m cap.
        assert_eq!(s.motor_torque(), 0.06);
        s.set_stalled(false);
        s.step(0.5, 0.06, 0.0, 1e-3);
        assert!(s.angle() > 0.1);
    }

    #[test]
    fn step_response_settles_without_exceeding_cap() {
        let mut s = Servo::<f64>::new(ServoParams::xh430(), 0.0);
        let mut max_tau: f64 = 0.0;
        for _ in 0..2000 {
            s.step(0.3, 0.28, 0.0, 1e-3);
            max_tau = max_tau.max(s.motor_torque().abs());
        }
        assert!((s.angle() - 0.3).abs() < 2e-3, "{}", s.angle());
        assert!(max_tau <= 0.28 + 1e-15);
        // NaN inputs change nothing fatal.
        s.step(f64::NAN, f64::NAN, f64::NAN, 1e-3);
        assert!(s.angle().is_finite());
    }
}
