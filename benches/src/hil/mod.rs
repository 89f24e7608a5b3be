//! Hardware in the loop: `apm vehicle` (the plant served as a MAVLink
//! vehicle) and the serial ports of `apm fly`'s servos.

pub mod mocap;
pub mod px4;
pub mod servo_port;
pub mod vehicle;
