//! External disturbances of the string-pull experiments (paper section V-A):
//! a force at the CoM (a string tied to the vehicle) and a torque about world
//! z, each scaled by a time profile.

use apm_core::scalar::{lit, Real};
use nalgebra::Vector3;

/// Ramp-hold-release profile in `[0, 1]`: 0 before `start_s`, a linear ramp
/// to 1 over `ramp_s`, held for `hold_s`, a linear ramp back to 0 over
/// `release_s` (0 releases at once).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Profile<T: Real> {
    /// Start of the ramp, s.
    pub start_s: T,
    /// Ramp-up duration, s.
    pub ramp_s: T,
    /// Hold duration at full value, s.
    pub hold_s: T,
    /// Ramp-down duration, s.
    pub release_s: T,
}

impl<T: Real> Profile<T> {
    /// Never active.
    pub fn off() -> Self {
        Self {
            start_s: T::max_value().unwrap_or(lit(1e300)),
            ramp_s: T::zero(),
            hold_s: T::zero(),
            release_s: T::zero(),
        }
    }

    /// Ramp-hold-release.
    pub fn ramp_hold_release(start_s: T, ramp_s: T, hold_s: T, release_s: T) -> Self {
        Self {
            start_s,
            ramp_s,
            hold_s,
            release_s,
        }
    }

    /// The profile's value at `t` seconds; 0 for any non-finite input.
    pub fn value(&self, t: T) -> T {
        let (z, o) = (T::zero(), T::one());
        if !t.is_finite() || t < self.start_s {
            return z;
        }
        let ramp = self.ramp_s.max(z);
        let hold = self.hold_s.max(z);
        let release = self.release_s.max(z);
        let tau = t - self.start_s;
        if tau < ramp {
            return tau / ramp;
        }
        let tau = tau - ramp;
        if tau < hold {
            return o;
        }
        let tau = tau - hold;
        if tau < release {
            return o - tau / release;
        }
        z
    }

    /// End of the profile (back to 0), s.
    pub fn end_s(&self) -> T {
        self.start_s + self.ramp_s + self.hold_s + self.release_s
    }
}

/// Where the string force is applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ForcePoint {
    /// At the CoM (fig. 6): no torque.
    #[default]
    Com,
    /// At the tool tip (a string tied to the end-effector, as for fig. 7):
    /// it loads the servos through `J⁻ᵀ` and turns the base by eq. 8, the
    /// torque the paper's estimator recovers from the force estimate.
    ToolTip,
}

/// The disturbances acting on the base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disturbance<T: Real> {
    /// Peak string force, world frame, N.
    pub force_world: Vector3<T>,
    /// Where the string is tied.
    pub force_point: ForcePoint,
    /// Profile of the force.
    pub force_profile: Profile<T>,
    /// Peak torque about world z, N·m.
    pub yaw_torque_nm: T,
    /// Profile of the torque.
    pub torque_profile: Profile<T>,
}

impl<T: Real> Default for Disturbance<T> {
    fn default() -> Self {
        Self::none()
    }
}

impl<T: Real> Disturbance<T> {
    /// No disturbance.
    pub fn none() -> Self {
        Self {
            force_world: Vector3::zeros(),
            force_point: ForcePoint::Com,
            force_profile: Profile::off(),
            yaw_torque_nm: T::zero(),
            torque_profile: Profile::off(),
        }
    }

    /// A string force only.
    pub fn string(force_world: Vector3<T>, profile: Profile<T>) -> Self {
        Self {
            force_world,
            force_profile: profile,
            ..Self::none()
        }
    }

    /// A string force tied at the tool tip.
    pub fn string_at_tip(force_world: Vector3<T>, profile: Profile<T>) -> Self {
        Self {
            force_world,
            force_point: ForcePoint::ToolTip,
            force_profile: profile,
            ..Self::none()
        }
    }

    /// A yaw torque only.
    pub fn yaw_torque(torque_nm: T, profile: Profile<T>) -> Self {
        Self {
            yaw_torque_nm: torque_nm,
            torque_profile: profile,
            ..Self::none()
        }
    }

    /// Force (world) and torque (world) at `t`.
    pub fn at(&self, t: T) -> (Vector3<T>, Vector3<T>) {
        let f = self.force_world * self.force_profile.value(t);
        let tz = self.yaw_torque_nm * self.torque_profile.value(t);
        let f = if f.iter().all(|v| v.is_finite()) {
            f
        } else {
            Vector3::zeros()
        };
        let tz = if tz.is_finite() { tz } else { T::zero() };
        (f, Vector3::new(T::zero(), T::zero(), tz))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_hold_release_values() {
        let p = Profile::<f64>::ramp_hold_release(2.0, 1.0, 5.0, 0.5);
        assert_eq!(p.value(1.9), 0.0);
        assert!((p.value(2.25) - 0.25).abs() < 1e-12);
        assert_eq!(p.value(3.0), 1.0);
        assert_eq!(p.value(7.9), 1.0);
        assert!((p.value(8.25) - 0.5).abs() < 1e-12);
        assert_eq!(p.value(8.5), 0.0);
        assert_eq!(p.end_s(), 8.5);
        assert_eq!(p.value(f64::NAN), 0.0);
        assert_eq!(Profile::<f64>::off().value(1e9), 0.0);
        // Instant release.
        let q = Profile::<f64>::ramp_hold_release(0.0, 0.0, 1.0, 0.0);
        assert_eq!(q.value(0.0), 1.0);
        assert_eq!(q.value(1.0), 0.0);
    }

    #[test]
    fn disturbance_scales_by_profile() {
        let d = Disturbance::<f64>::string(
            Vector3::new(0.0, 3.0, 0.0),
            Profile::ramp_hold_release(0.0, 2.0, 10.0, 0.0),
        );
        let (f, t) = d.at(1.0);
        assert!((f.y - 1.5).abs() < 1e-12 && t.norm() == 0.0);
        let d =
            Disturbance::<f64>::yaw_torque(0.2, Profile::ramp_hold_release(0.0, 0.0, 10.0, 0.0));
        assert!((d.at(5.0).1.z - 0.2).abs() < 1e-12);
    }
}
