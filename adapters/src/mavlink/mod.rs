//! MAVLink offboard control of a PX4 autopilot (common dialect): the
//! companion computer's [`offboard::Offboard`] and the emulated vehicle's
//! [`vehicle`] messages.
//!
//! | module | does |
//! | --- | --- |
//! | [`codec`] | framing, CRC and the counters of everything refused |
//! | [`link`] | `udpin:` / `udpout:` / `serial:` transports |
//! | [`telemetry`] | HEARTBEAT, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU, ODOMETRY into [`apm_core::interface::Measurements`]; the freshness gate |
//! | [`thrust`] | newtons to PX4's normalised thrust and back |
//! | [`setpoint`] | SET_ATTITUDE_TARGET both ways |
//! | [`signing`] | MAVLink 2 message signing: key file, signer, verifier and replay table |
//! | [`offboard`] | the companion's loop: heartbeat, gate, setpoints, offboard mode |
//! | [`vehicle`] | the autopilot's telemetry, for an emulated vehicle |
//! | [`tlog`] | the `.tlog` telemetry log |
//!
//! Frames change once, in [`crate::frames`].
//!
//! ```no_run
//! use apm_adapters::mavlink::offboard::{Offboard, OffboardConfig};
//! use apm_core::controller::Controller;
//! use apm_core::interface::Setpoint;
//! use std::time::{Duration, Instant};
//!
//! # fn run(controller: &mut dyn Controller<f64>) -> Result<(), Box<dyn std::error::Error>> {
//! // PX4 SITL's offboard port; a serial link is "serial:/dev/ttyAMA0:921600".
//! let mut link = Offboard::connect("udpout:127.0.0.1:14580", OffboardConfig::default())?;
//! let period = Duration::from_millis(10); // 100 Hz
//! let mut next = Instant::now();
//! let mut events = Vec::new();
//! loop {
//!     next += period;
//!     link.poll_until(next, &mut events)?; // telemetry in, heartbeat out
//!     for e in events.drain(..) {
//!         eprintln!("{e:?}"); // stream started/stopped and why, skipped frames
//!     }
//!     let now = Instant::now();
//!     // Only while every telemetry stream is fresh.
//!     if let Some(m) = link.measurements(now) {
//!         let hold = Setpoint::hover(m.state.position_world, 0.0);
//!         let command = controller.step(&m, &hold, period.as_secs_f64())?;
//!         let thrust = link.send_setpoint(&command, &mut events)?;
//!         if thrust.clamped {
//!             eprintln!("thrust {} N clamped to the curve", command.thrust_n);
//!         }
//!     }
//! }
//! # }
//! ```

/// The common dialect's messages, as the `mavlink` crate generates them.
pub use ::mavlink::dialects::common as messages;
/// A frame's sender and sequence.
pub use ::mavlink::MavHeader;
/// MAVLink 1 or 2 (a frame's version, what `Message::parse` reads).
pub use ::mavlink::MavlinkVersion;
/// What every message of a dialect offers (id, name, serialisation).
pub use ::mavlink::Message;

pub mod codec;
pub mod link;
pub mod offboard;
pub mod setpoint;
pub mod signing;
pub mod telemetry;
pub mod thrust;
pub mod tlog;
pub mod vehicle;
