//! The one trait every full controller implements (the paper's, the QP
//! variants, the baselines); the data that crosses it is
//! [`crate::interface`].
//!
//! A step takes the state estimate, the accelerometer, the task setpoint and
//! the time since the previous step, and returns a [`Command`] for the
//! flight-stack adapter (thrust and attitude setpoint, paper section IV-A) and
//! for the servo adapter (servo angles and torque caps, section IV-B). Bad
//! input is a [`StepError`] and leaves the controller exactly as it was; how a
//! step ended (nominal, saturated, constrained, fallback) is a [`Status`](crate::interface::Status).

use crate::interface::{Command, Measurements, Setpoint, StepError};
use crate::safety::CommandLimits;
use crate::scalar::Real;

/// A full shared-compliance controller: one step per outer-loop tick.
///
/// Implementations never allocate in [`Controller::step`], never panic, and
/// leave their state untouched when they return an error.
pub trait Controller<T: Real = f64> {
    /// One control step over `dt` seconds.
    fn step(
        &mut self,
        measurements: &Measurements<T>,
        setpoint: &Setpoint<T>,
        dt: T,
    ) -> Result<Command<T>, StepError<T>>;

    /// Forgets all internal state (filters, integrators, held angles).
    fn reset(&mut self);

    /// The physical range every command this controller returns lies in
    /// ([`crate::safety::CommandLimits::check`] holds each one to it before
    /// the step commits).
    fn command_limits(&self) -> CommandLimits<T>;

    /// The hover thrust `m g` of the vehicle the controller is configured
    /// for, N: the force its commands balance gravity with, which an
    /// adapter's thrust curve must map to the autopilot's hover throttle
    /// (`apm fly` checks it at start).
    fn hover_thrust_n(&self) -> T;
}
