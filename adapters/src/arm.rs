//! The seam between a controller's arm command (servo angles and torque
//! caps, paper section IV-B) and whatever drives the servos: a real
//! Dynamixel bus on the vehicle, or the simulated arm behind an emulated bus.
//!
//! Both directions are small on purpose (embedded-hal style): a flight loop
//! needs one call per control step, and a simulated vehicle needs one shared
//! snapshot of what the bus was told and what it reports back.

/// What one arm write produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArmReport {
    /// Present servo load torques, N·m (for the controller's
    /// `Measurements::servo_torques_nm`), when every servo answered.
    pub torques_nm: Option<[f64; 3]>,
    /// Whether the arm is held (a servo did not answer or reported an error:
    /// no new goal was sent, the previous one stands).
    pub held: bool,
    /// Per servo: whether the goal angle or current was clamped by an
    /// explicit, configured clamp (never silently).
    pub clamped: [bool; 3],
    /// Why the arm is held or clamped, for the log.
    pub message: Option<String>,
}

/// Drives the arm's three servos, one call per control step.
pub trait ArmSink {
    /// The error of [`ArmSink::start`].
    type Error: std::error::Error;

    /// Brings the servos up (for a Dynamixel bus: torque off, operating mode,
    /// torque on).
    fn start(&mut self) -> Result<(), Self::Error>;

    /// Sends goal angles (rad, the IK's convention) and torque caps (N·m),
    /// and reads back the present load torques. Never panics; a failing
    /// servo is reported in [`ArmReport::held`].
    fn write(&mut self, angles_rad: [f64; 3], caps_nm: [f64; 3]) -> ArmReport;
}

/// What an emulated bus was last told and what it reports back, shared
/// between the bus thread and the simulated vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmulatedArmState {
    /// Goal angles from the last Goal Position write, rad (IK convention).
    pub goal_angles_rad: [f64; 3],
    /// Torque caps from the last Goal Current write, N·m.
    pub torque_caps_nm: [f64; 3],
    /// Torque Enable per servo.
    pub torque_enabled: [bool; 3],
    /// Operating mode per servo (5: current-based position).
    pub operating_mode: [u8; 3],
    /// Current Limit (38) per servo, units of 2.69 mA, 0-1193: what the
    /// servos power up with, then what their control tables hold (a
    /// technician may have lowered it, even to 0).
    pub current_limit_units: [u16; 3],
    /// Present load torques the plant computed, N·m (Present Current).
    pub present_torques_nm: [f64; 3],
    /// Present angles the plant computed, rad (Present Position).
    pub present_angles_rad: [f64; 3],
    /// Instruction packets the bus executed so far (SYNC_WRITE included,
    /// which has no reply).
    pub packets_served: u64,
}

impl EmulatedArmState {
    /// A bus at power-up: torque off, goals at `angles_rad`, zero caps, the
    /// factory Current Limit (1193 units).
    pub fn at(angles_rad: [f64; 3]) -> Self {
        Self {
            goal_angles_rad: angles_rad,
            torque_caps_nm: [0.0; 3],
            torque_enabled: [false; 3],
            operating_mode: [3; 3],
            current_limit_units: [crate::dynamixel::control_table::XH430_MAX_CURRENT_LIMIT_UNITS;
                3],
            present_torques_nm: [0.0; 3],
            present_angles_rad: angles_rad,
            packets_served: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn power_up_state_has_torque_off_and_position_mode() {
        let s = EmulatedArmState::at([0.1, -0.2, 0.3]);
        assert_eq!(s.torque_enabled, [false; 3]);
        // XH430's factory operating mode is 3 (position control).
        assert_eq!(s.operating_mode, [3; 3]);
        assert_eq!(s.current_limit_units, [1193; 3]);
        assert_eq!(s.present_angles_rad, [0.1, -0.2, 0.3]);
    }
}
