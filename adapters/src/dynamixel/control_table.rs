//! The XH430 control table entries this adapter uses (ROBOTIS e-manual,
//! XH430-W350/W210, "Control Table of EEPROM Area" and "of RAM Area"):
//! address and size in bytes. Addresses below 64 are EEPROM, writable only
//! with torque off.

/// Model Number (0), 2 bytes, read only.
pub const MODEL_NUMBER: u16 = 0;
/// Firmware Version (6), 1 byte, read only.
pub const FIRMWARE_VERSION: u16 = 6;
/// ID (7), 1 byte, EEPROM.
pub const ID: u16 = 7;
/// Baud Rate (8), 1 byte, EEPROM (1: 57 600, 3: 1 M).
pub const BAUD_RATE: u16 = 8;
/// Operating Mode (11), 1 byte, EEPROM.
pub const OPERATING_MODE: u16 = 11;
/// Current Limit (38), 2 bytes, EEPROM, 0-1193 units.
pub const CURRENT_LIMIT: u16 = 38;
/// Torque Enable (64), 1 byte, RAM: the first RAM address.
pub const TORQUE_ENABLE: u16 = 64;
/// Hardware Error Status (70), 1 byte, read only.
pub const HARDWARE_ERROR_STATUS: u16 = 70;
/// Goal Current (102), 2 bytes, signed, 2.69 mA per unit.
pub const GOAL_CURRENT: u16 = 102;
/// Goal Position (116), 4 bytes, signed, 4096 counts per turn.
pub const GOAL_POSITION: u16 = 116;
/// Realtime Tick (120), 2 bytes: the first of the read-only RAM entries
/// that run to Present Temperature (146).
pub const REALTIME_TICK: u16 = 120;
/// Present Current (126), 2 bytes, signed, read only.
pub const PRESENT_CURRENT: u16 = 126;
/// Present Position (132), 4 bytes, signed, read only.
pub const PRESENT_POSITION: u16 = 132;
/// One past the last address of the RAM area used here (Present Temperature
/// 146 is the last entry an emulated servo keeps).
pub const TABLE_LEN: usize = 147;

/// Operating Mode value for current-based position control.
pub const MODE_CURRENT_BASED_POSITION: u8 = 5;
/// Operating Mode value for position control (the factory setting).
pub const MODE_POSITION: u8 = 3;
/// Operating modes an XH430 accepts: current, velocity, position, extended
/// position, current-based position, PWM.
pub const OPERATING_MODES: [u8; 6] = [0, 1, 3, 4, 5, 16];
/// The largest Current Limit (38), units (3.21 A).
pub const XH430_MAX_CURRENT_LIMIT_UNITS: u16 = 1193;
/// Goal Position range in current-based position mode (±256 turns).
pub const GOAL_POSITION_MIN: i32 = -1_048_575;
/// Goal Position range in current-based position mode (±256 turns).
pub const GOAL_POSITION_MAX: i32 = 1_048_575;
/// Model Number of the XH430-W350.
pub const XH430_W350_MODEL: u16 = 1000;
