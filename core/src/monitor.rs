//! Fault detection on the live input: what a controller can tell about a
//! sensor from the input alone, step by step ("where a controller
//! can detect a fault, it must").
//!
//! The paper assumes clean motion capture and a healthy accelerometer. A
//! flight stack cannot: a spike, a stuck sensor or a frozen pose arrive as
//! perfectly finite numbers inside the envelope of [`crate::safety`], so the
//! input check passes them. The monitor flags three such faults in
//! [`Faults`], and the paper's controller (and force-pi) act on the first two:
//!
//! | fault | test | action |
//! | --- | --- | --- |
//! | [`Faults::FORCE_IMPLAUSIBLE`] | the raw estimate `f_e = m R a_B - λ R e3` (section IV-A-2) exceeds `max_force_n` (default λ_max): a force the thrust can neither balance nor comply with | the sample is not fed to the force filter: f̃_e holds its last value |
//! | [`Faults::ACCEL_STALE`] | the accelerometer reads bit-identical for `stale_steps` steps while the gyro's reading changes (a live IMU never repeats all three axes bit for bit under noise) | f̃_e holds, as above |
//! | [`Faults::POSITION_STALE`] | the position reads bit-identical for `stale_steps` steps while the velocity estimate or the accelerometer says the base moves (`|v| > min_speed_mps` or `|R a_B - g e3| > min_acceleration_mps2`) | flagged only: eq. 9 has nothing better to track |
//!
//! A perfectly still, noise-free simulation repeats every reading and is not
//! flagged: the accelerometer test needs a changing gyro, and the position
//! test needs motion. The thresholds are configured ([`MonitorConfig`]).

use crate::interface::{Faults, Measurements};
use crate::scalar::{lit, Real};
use core::fmt;
use nalgebra::{Matrix3, Vector3};

/// Thresholds of the monitor (module doc).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorConfig<T> {
    /// Largest plausible external force, N (> 0); `None` (the default):
    /// the controller's λ_max.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_force_n: Option<T>,
    /// Consecutive bit-identical readings that make a sensor stale (>= 2).
    pub stale_steps: u32,
    /// Speed above which a frozen position is stale, m/s (> 0).
    pub min_speed_mps: T,
    /// Acceleration above which a frozen position is stale, m/s² (> 0).
    pub min_acceleration_mps2: T,
}

impl<T: Real> Default for MonitorConfig<T> {
    /// The force limit at the controller's λ_max, stale after 10 steps
    /// (0.1 s at 100 Hz, ten motion-capture frames), moving above 0.05 m/s
    /// or 1 m/s² (several times the hover noise of the plant's sensors).
    fn default() -> Self {
        Self {
            max_force_n: None,
            stale_steps: 10,
            min_speed_mps: lit(0.05),
            min_acceleration_mps2: lit(1.0),
        }
    }
}

impl<T: Real> MonitorConfig<T> {
    /// Thresholds positive and finite, `stale_steps >= 2`.
    pub fn validate(&self) -> Result<(), MonitorConfigError<T>> {
        for (field, value) in [
            ("max_force_n", self.max_force_n.unwrap_or(T::one())),
            ("min_speed_mps", self.min_speed_mps),
            ("min_acceleration_mps2", self.min_acceleration_mps2),
        ] {
            if !(value.is_finite() && value > T::zero()) {
                return Err(MonitorConfigError::NotPositive { field, value });
            }
        }
        if self.stale_steps < 2 {
            return Err(MonitorConfigError::StaleSteps(self.stale_steps));
        }
        Ok(())
    }
}

/// Why a [`MonitorConfig`] was refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MonitorConfigError<T> {
    /// A threshold not finite and positive.
    NotPositive {
        /// Which.
        field: &'static str,
        /// Its value.
        value: T,
    },
    /// `stale_steps` below 2.
    StaleSteps(u32),
}

impl<T: fmt::Display> fmt::Display for MonitorConfigError<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MonitorConfigError::NotPositive { field, value } => {
                write!(f, "monitor.{field} = {value} must be finite and positive")
            }
            MonitorConfigError::StaleSteps(n) => {
                write!(f, "monitor.stale_steps = {n} must be at least 2")
            }
        }
    }
}

/// The monitor's memory: the previous readings and how long they repeated.
/// `Copy`; a step assesses on a copy and commits it with the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultMonitor<T: Real> {
    config: MonitorConfig<T>,
    max_force_n: T,
    last_position: Option<Vector3<T>>,
    last_accel: Vector3<T>,
    last_gyro: Vector3<T>,
    position_repeats: u32,
    accel_repeats: u32,
}

impl<T: Real> FaultMonitor<T> {
    /// A monitor with a validated `config` and no history, for a vehicle
    /// whose thrust tops out at `max_thrust_n` (the force limit unless the
    /// config sets one).
    pub fn new(config: MonitorConfig<T>, max_thrust_n: T) -> Self {
        Self {
            config,
            max_force_n: config.max_force_n.unwrap_or(max_thrust_n),
            last_position: None,
            last_accel: Vector3::zeros(),
            last_gyro: Vector3::zeros(),
            position_repeats: 0,
            accel_repeats: 0,
        }
    }

    /// The thresholds.
    pub fn config(&self) -> &MonitorConfig<T> {
        &self.config
    }

    /// The faults of this step's input, and the monitor to commit with the
    /// step. `raw_force_world` is the unfiltered `f_e` (section IV-A-2),
    /// `gravity` the controller's `g`.
    #[inline]
    pub fn assess(
        &self,
        m: &Measurements<T>,
        rotation: &Matrix3<T>,
        raw_force_world: &Vector3<T>,
        gravity: T,
    ) -> (Faults, Self) {
        let mut faults = Faults::default();
        let mut next = *self;
        let c = &self.config;
        if raw_force_world.norm_squared() > self.max_force_n * self.max_force_n {
            faults.insert(Faults::FORCE_IMPLAUSIBLE);
        }
        let p = m.state.position_world;
        let a = m.specific_force_body;
        let w = m.state.angular_velocity_body;
        // Bit-identical, not approximately equal: a live sensor's noise
        // changes its last bits at every sample.
        let same_p = self.last_position == Some(p);
        next.position_repeats = if same_p {
            self.position_repeats.saturating_add(1)
        } else {
            0
        };
        next.accel_repeats = if a == self.last_accel && self.last_position.is_some() {
            self.accel_repeats.saturating_add(1)
        } else {
            0
        };
        let stale = c.stale_steps - 1;
        if next.accel_repeats >= stale && w != self.last_gyro {
            faults.insert(Faults::ACCEL_STALE);
        }
        if next.position_repeats >= stale {
            let mut accel_world = rotation * a;
            accel_world.z -= gravity;
            let moving = m.state.velocity_world.norm_squared() > c.min_speed_mps * c.min_speed_mps
                || accel_world.norm_squared() > c.min_acceleration_mps2 * c.min_acceleration_mps2;
            if moving {
                faults.insert(Faults::POSITION_STALE);
            }
        }
        next.last_position = Some(p);
        next.last_accel = a;
        next.last_gyro = w;
        (faults, next)
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        *self = Self::new(self.config, self.max_force_n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn monitor() -> FaultMonitor<f64> {
        FaultMonitor::new(MonitorConfig::default(), 76.0)
    }

    fn hover(k: u32) -> Measurements<f64> {
        // Hover with sensor noise: every reading differs in its last bits.
        let e = 1e-4 * f64::from(k % 7) - 3e-4;
        let mut m = Measurements::at_rest(Vector3::new(e, -e, 1.0 + e), G);
        m.specific_force_body += Vector3::new(e, 2.0 * e, -e);
        m.state.angular_velocity_body = Vector3::new(e, e, 0.0);
        m
    }

    fn run(mon: &mut FaultMonitor<f64>, m: &Measurements<f64>, f: Vector3<f64>) -> Faults {
        let (faults, next) = mon.assess(m, &Matrix3::identity(), &f, G);
        *mon = next;
        faults
    }

    #[test]
    fn a_force_beyond_the_thrust_limit_is_flagged_and_holds_the_estimate() {
        let mut mon = monitor();
        assert!(run(&mut mon, &hover(0), Vector3::new(0.0, 75.9, 0.0)).is_empty());
        // The accel-spike: 50 m/s² on a 3.53 kg base is 176 N.
        let f = run(&mut mon, &hover(1), Vector3::new(3.53 * 50.0, 0.0, 0.0));
        assert_eq!(f, Faults(Faults::FORCE_IMPLAUSIBLE));
        assert!(f.holds_force());
        assert!(run(&mut mon, &hover(2), Vector3::new(0.0, 0.0, -76.1)).holds_force());
    }

    #[test]
    fn a_noisy_hover_is_never_flagged_and_a_still_noise_free_one_neither() {
        let mut mon = monitor();
        for k in 0..1000 {
            assert!(run(&mut mon, &hover(k), Vector3::zeros()).is_empty(), "{k}");
        }
        let still = Measurements::at_rest(Vector3::new(0.0, 0.0, 1.0), G);
        let mut mon = monitor();
        for k in 0..1000 {
            assert!(run(&mut mon, &still, Vector3::zeros()).is_empty(), "{k}");
        }
    }

    #[test]
    fn a_stuck_accelerometer_beside_a_live_gyro_is_flagged_after_stale_steps() {
        let mut mon = monitor();
        let mut m = hover(0);
        for k in 0..9u32 {
            m.state.angular_velocity_body.z = 1e-3 * f64::from(k);
            m.state.position_world.x = 1e-3 * f64::from(k);
            assert!(run(&mut mon, &m, Vector3::zeros()).is_empty(), "{k}");
        }
        m.state.angular_velocity_body.z = 0.5;
        assert_eq!(
            run(&mut mon, &m, Vector3::zeros()),
            Faults(Faults::ACCEL_STALE)
        );
        // A fresh reading clears it at once.
        m.specific_force_body.x += 1e-6;
        m.state.angular_velocity_body.z = 0.6;
        assert!(run(&mut mon, &m, Vector3::zeros()).is_empty());
    }

    #[test]
    fn a_frozen_position_is_stale_only_while_the_base_moves() {
        let mut mon = monitor();
        let mut m = hover(0);
        m.state.velocity_world = Vector3::new(0.3, 0.0, 0.0);
        let mut flagged_at = None;
        for k in 0..20u32 {
            m.specific_force_body.x = 1e-5 * f64::from(k);
            if run(&mut mon, &m, Vector3::zeros()).contains(Faults::POSITION_STALE) {
                flagged_at.get_or_insert(k);
            }
        }
        // Ten identical readings: the tenth step (k = 9) is the first flag.
        assert_eq!(flagged_at, Some(9));
        // At rest (velocity and acceleration below the thresholds) the same
        // frozen position is not a fault.
        let mut mon = monitor();
        let mut m = hover(0);
        for k in 0..20u32 {
            m.specific_force_body.x = 1e-5 * f64::from(k);
            assert!(run(&mut mon, &m, Vector3::zeros()).is_empty());
        }
        // The accelerometer alone can say it moves.
        let mut mon = monitor();
        let mut m = hover(0);
        let mut flagged = false;
        for k in 0..20u32 {
            m.specific_force_body = Vector3::new(2.0 + 1e-5 * f64::from(k), 0.0, G);
            flagged |= run(&mut mon, &m, Vector3::zeros()).contains(Faults::POSITION_STALE);
        }
        assert!(flagged);
    }

    #[test]
    fn config_errors_carry_the_value() {
        let c = MonitorConfig::<f64> {
            min_speed_mps: -1.0,
            ..MonitorConfig::default()
        };
        assert_eq!(
            c.validate(),
            Err(MonitorConfigError::NotPositive {
                field: "min_speed_mps",
                value: -1.0
            })
        );
        let c = MonitorConfig::<f64> {
            stale_steps: 1,
            ..MonitorConfig::default()
        };
        assert_eq!(c.validate(), Err(MonitorConfigError::StaleSteps(1)));
        let c = MonitorConfig {
            max_force_n: Some(f64::NAN),
            ..MonitorConfig::default()
        };
        assert!(c.validate().is_err());
        // A configured limit replaces λ_max.
        let c = MonitorConfig {
            max_force_n: Some(10.0),
            ..MonitorConfig::default()
        };
        let mon = FaultMonitor::new(c, 76.0);
        let m = hover(0);
        let (f, _) = mon.assess(&m, &Matrix3::identity(), &Vector3::new(11.0, 0.0, 0.0), G);
        assert!(f.contains(Faults::FORCE_IMPLAUSIBLE));
    }
}
