//! The arm's Dynamixel XH430 servos over Protocol 2.0 (paper section IV-B:
//! angle commands with on-board trajectories, compliance by current
//! limiting), and three emulated ones behind a pseudo-terminal.
//!
//! | item | what |
//! | --- | --- |
//! | [`ArmBus`] | the [`ArmSink`](crate::arm::ArmSink) on a real bus (U2D2, `dynamixel2` crate) |
//! | [`ServoBusConfig`] | IDs, zero offsets, directions, ranges, current fit (TOML) |
//! | [`spawn_emulated_bus`] | three XH430s answering on a pty, for `apm vehicle` and the tests |
//! | [`packet`] | Protocol 2.0 framing, CRC-16, byte stuffing |
//! | [`control_table`] | the XH430 registers used |
//!
//! Calibration and the current fit are in [`calibration`]; wiring and how to
//! measure the offsets are in the README ("Dynamixel wiring and
//! calibration").
//!
//! # Example
//!
//! The emulated bus stands in for `/dev/ttyUSB0` here; on the vehicle only
//! the path changes.
//!
//! ```
//! use std::sync::{Arc, Mutex};
//! use std::time::Duration;
//! use apm_adapters::arm::{ArmSink, EmulatedArmState};
//! use apm_adapters::dynamixel::{spawn_emulated_bus, ArmBus, ServoBusConfig};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let config = ServoBusConfig::default(); // IDs 1, 2, 3 at 57 600 baud
//! let state = Arc::new(Mutex::new(EmulatedArmState::at([0.0; 3])));
//! let link = std::env::temp_dir().join(format!("apm-doc-servos-{}", std::process::id()));
//! let emulated = spawn_emulated_bus(&link, &config, Arc::clone(&state))?;
//!
//! let mut arm = ArmBus::open(link.to_str().unwrap(), config.baud_rate, config)?;
//! arm.start()?; // torque off, mode 5, torque on
//! state.lock().unwrap().present_torques_nm = [0.05, -0.05, 0.0];
//!
//! let report = arm.write([0.2, -0.1, 0.3], [0.06, 0.06, 0.28]);
//! assert!(!report.held);
//! let torques = report.torques_nm.unwrap(); // through the inverted fit
//! assert!((torques[0] - 0.05).abs() < 3e-3 && (torques[1] + 0.05).abs() < 3e-3);
//! emulated.settle(Duration::from_secs(1)); // sync writes have no reply
//! let seen = *state.lock().unwrap();
//! assert!((seen.goal_angles_rad[2] - 0.3).abs() < 1e-3); // 1.5 mrad per count
//! assert_eq!(seen.operating_mode, [5; 3]);
//! # Ok(())
//! # }
//! ```

mod bus;
pub mod calibration;
pub mod control_table;
mod emulator;
pub mod packet;

pub use bus::{ArmBus, ServoError, Stage};
pub use calibration::{
    ConfigError, CurrentFit, Direction, GoalError, Goals, LimitPolicy, ServoBusConfig,
    ServoCalibration,
};
pub use emulator::{spawn_emulated_bus, EmulatedBus, RegisterWrite, ServoFault};
