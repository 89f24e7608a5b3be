//! Faults in flight, injected in the plant's sensor, actuator and contact
//! models (never in a controller): a [`Fault`] is one [`FaultKind`] active
//! over `start_s <= t < start_s + duration_s`, with `t` the time at the
//! start of an inner step. [`Plant::set_fault`](super::Plant::set_fault)
//! arms it.
//!
//! | kind | in the plant | default |
//! | --- | --- | --- |
//! | [`FaultKind::AccelSpike`] | added to every accelerometer sample | 50 m/s² along body x, 0.05 s |
//! | [`FaultKind::AccelStuck`] | the accelerometer repeats the last reading it handed over | 2 s |
//! | [`FaultKind::MocapDropout`] | no motion-capture sample arrives; the estimator dead-reckons | 0.5 s |
//! | [`FaultKind::MocapFrozen`] | the position estimate repeats its value at the fault's start | 5 s |
//! | [`FaultKind::ServoStall`] | one servo's output stops where it is | 3 s |
//! | [`FaultKind::ContactLoss`] | a contact plane is taken out of the world | the rest of the run |
//! | [`FaultKind::MagnetRelease`] | a plane's magnet lets go and holds no more | the rest of the run |
//!
//! During a motion-capture dropout the estimator (the plant's model of the
//! flight stack's state estimate) *dead-reckons*: from the last fix it
//! holds the velocity, advances the position at that velocity, and turns
//! the attitude by the gyro's rate, as an EKF without its external aiding
//! does for a short outage. It holds nothing else.

use apm_core::scalar::{lit, Real};
use nalgebra::Vector3;

/// What goes wrong.
#[non_exhaustive]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultKind<T: Real> {
    /// A specific force added to every accelerometer sample, body frame,
    /// m/s².
    AccelSpike {
        /// The added specific force, body frame, m/s².
        specific_force_body: Vector3<T>,
    },
    /// The accelerometer output frozen at the last mean it handed over
    /// before the fault.
    AccelStuck,
    /// No new motion-capture sample; the estimator dead-reckons (module
    /// docs).
    MocapDropout,
    /// The position estimate stuck at its value when the fault starts
    /// (velocity and attitude still update).
    MocapFrozen,
    /// One servo's output shaft stops at its present angle (a jammed gear):
    /// its motor still drives against the jam, up to its torque cap.
    ServoStall {
        /// Which servo, 0..3.
        servo: usize,
    },
    /// The contact plane in slot `plane` disappears (no contact, no crash
    /// against it) and comes back, with no contact memory, when the fault
    /// ends.
    ContactLoss {
        /// The plane's slot.
        plane: usize,
    },
    /// The magnet of the plane in slot `plane` lets go (whatever its load)
    /// and does not hold again until the fault ends.
    MagnetRelease {
        /// The plane's slot.
        plane: usize,
    },
}

impl<T: Real> FaultKind<T> {
    /// Stable lower-case name (the `--fault` value).
    pub fn as_str(&self) -> &'static str {
        match self {
            FaultKind::AccelSpike { .. } => "accel-spike",
            FaultKind::AccelStuck => "accel-stuck",
            FaultKind::MocapDropout => "mocap-dropout",
            FaultKind::MocapFrozen => "mocap-frozen",
            FaultKind::ServoStall { .. } => "servo-stall",
            FaultKind::ContactLoss { .. } => "contact-loss",
            FaultKind::MagnetRelease { .. } => "magnet-release",
        }
    }
}

/// One fault over a time window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fault<T: Real> {
    /// What goes wrong.
    pub kind: FaultKind<T>,
    /// Start, simulated time, s.
    pub start_s: T,
    /// Length, s (`+∞`: to the end of the run).
    pub duration_s: T,
}

/// A fault's figures are not usable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FaultError<T> {
    /// The start is not finite or is negative, s.
    Start(T),
    /// The duration is NaN or not positive, s.
    Duration(T),
    /// The spike is not finite, m/s² (the offending component).
    Spike(T),
    /// No servo with this index.
    Servo(usize),
    /// No plane in this slot.
    Plane(usize),
    /// The plane in this slot has no magnet.
    NoMagnet(usize),
}

impl<T: core::fmt::Display> core::fmt::Display for FaultError<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FaultError::Start(v) => write!(f, "fault start {v} s is not finite and >= 0"),
            FaultError::Duration(v) => write!(f, "fault duration {v} s is not > 0"),
            FaultError::Spike(v) => write!(f, "accelerometer spike component {v} is not finite"),
            FaultError::Servo(i) => write!(f, "no servo {i} (there are 3)"),
            FaultError::Plane(i) => write!(f, "no contact plane in slot {i}"),
            FaultError::NoMagnet(i) => write!(f, "the plane in slot {i} has no magnet"),
        }
    }
}

impl<T: Real> Fault<T> {
    /// The spike's magnitude, m/s².
    pub const SPIKE_MPS2: f64 = 50.0;
    /// The spike's length, s.
    pub const SPIKE_S: f64 = 0.05;
    /// How long the accelerometer sticks, s.
    pub const ACCEL_STUCK_S: f64 = 2.0;
    /// How long motion capture drops out, s.
    pub const DROPOUT_S: f64 = 0.5;
    /// How long the position estimate is frozen, s.
    pub const FROZEN_S: f64 = 5.0;
    /// How long a servo stalls, s.
    pub const STALL_S: f64 = 3.0;

    /// 50 m/s² along body x for 0.05 s from `start_s`.
    pub fn accel_spike(start_s: T) -> Self {
        Self {
            kind: FaultKind::AccelSpike {
                specific_force_body: Vector3::new(lit(Self::SPIKE_MPS2), T::zero(), T::zero()),
            },
            start_s,
            duration_s: lit(Self::SPIKE_S),
        }
    }

    /// The accelerometer stuck for 2 s from `start_s`.
    pub fn accel_stuck(start_s: T) -> Self {
        Self::window(FaultKind::AccelStuck, start_s, Self::ACCEL_STUCK_S)
    }

    /// No motion capture for 0.5 s from `start_s`.
    pub fn mocap_dropout(start_s: T) -> Self {
        Self::window(FaultKind::MocapDropout, start_s, Self::DROPOUT_S)
    }

    /// The position estimate frozen for 5 s from `start_s`.
    pub fn mocap_frozen(start_s: T) -> Self {
        Self::window(FaultKind::MocapFrozen, start_s, Self::FROZEN_S)
    }

    /// Servo `servo` stalled for 3 s from `start_s`.
    pub fn servo_stall(start_s: T, servo: usize) -> Self {
        Self::window(FaultKind::ServoStall { servo }, start_s, Self::STALL_S)
    }

    /// The plane in slot `plane` gone from `start_s` on.
    pub fn contact_loss(start_s: T, plane: usize) -> Self {
        Self {
            kind: FaultKind::ContactLoss { plane },
            start_s,
            duration_s: lit(f64::INFINITY),
        }
    }

    /// The magnet of the plane in slot `plane` off from `start_s` on.
    pub fn magnet_release(start_s: T, plane: usize) -> Self {
        Self {
            kind: FaultKind::MagnetRelease { plane },
            start_s,
            duration_s: lit(f64::INFINITY),
        }
    }

    fn window(kind: FaultKind<T>, start_s: T, duration_s: f64) -> Self {
        Self {
            kind,
            start_s,
            duration_s: lit(duration_s),
        }
    }

    /// End of the window, s.
    pub fn end_s(&self) -> T {
        self.start_s + self.duration_s
    }

    /// Whether the fault acts at time `t_s`.
    pub fn is_active(&self, t_s: T) -> bool {
        t_s >= self.start_s && t_s < self.end_s()
    }

    /// Checks the window and the spike (the servo and plane indices are
    /// checked against the plant by [`Plant::set_fault`](super::Plant::set_fault)).
    pub fn validate(&self) -> Result<(), FaultError<T>> {
        if !(self.start_s.is_finite() && self.start_s >= T::zero()) {
            return Err(FaultError::Start(self.start_s));
        }
        // `+∞` is allowed; NaN and non-positive are not.
        if !(self.duration_s > T::zero()) {
            return Err(FaultError::Duration(self.duration_s));
        }
        match self.kind {
            FaultKind::AccelSpike {
                specific_force_body,
            } => match specific_force_body.iter().find(|v| !v.is_finite()) {
                Some(v) => Err(FaultError::Spike(*v)),
                None => Ok(()),
            },
            FaultKind::ServoStall { servo } if servo >= 3 => Err(FaultError::Servo(servo)),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_half_open_and_defaults_match_the_issue() {
        let f = Fault::<f64>::accel_spike(10.0);
        assert!(!f.is_active(9.999) && f.is_active(10.0) && f.is_active(10.049));
        assert!(!f.is_active(10.05));
        assert_eq!(f.kind.as_str(), "accel-spike");
        assert_eq!(Fault::<f64>::accel_stuck(1.0).end_s(), 3.0);
        assert_eq!(Fault::<f64>::mocap_dropout(1.0).end_s(), 1.5);
        assert_eq!(Fault::<f64>::mocap_frozen(1.0).end_s(), 6.0);
        assert_eq!(Fault::<f64>::servo_stall(1.0, 2).end_s(), 4.0);
        assert!(Fault::<f64>::contact_loss(1.0, 0).is_active(1e9));
    }

    #[test]
    fn validation_carries_the_offending_value() {
        let mut f = Fault::<f64>::accel_stuck(1.0);
        f.start_s = -1.0;
        assert_eq!(f.validate(), Err(FaultError::Start(-1.0)));
        let mut f = Fault::<f64>::accel_stuck(1.0);
        f.duration_s = 0.0;
        assert_eq!(f.validate(), Err(FaultError::Duration(0.0)));
        let mut f = Fault::<f64>::accel_spike(1.0);
        f.kind = FaultKind::AccelSpike {
            specific_force_body: Vector3::new(0.0, f64::INFINITY, 0.0),
        };
        assert_eq!(f.validate(), Err(FaultError::Spike(f64::INFINITY)));
        assert_eq!(
            Fault::<f64>::servo_stall(1.0, 3).validate(),
            Err(FaultError::Servo(3))
        );
        assert!(Fault::<f64>::magnet_release(1.0, 0).validate().is_ok());
    }
}
