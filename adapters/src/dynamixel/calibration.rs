//! Servo calibration and the bus configuration: IK angle ↔ Goal/Present
//! Position counts, torque cap ↔ Goal/Present Current units, and the limits
//! that are enforced (never silently) between them.
//!
//! # Position
//!
//! An XH430 counts 4096 per turn (e-manual, Goal Position 116: 0.088°/unit),
//! so with a per-servo zero offset `c₀` (the count at which the IK angle is
//! zero) and direction `d = ±1`:
//!
//! ```text
//! counts = c₀ + d · Θ · 4096 / 2π        Θ = d · (counts − c₀) · 2π / 4096
//! ```
//!
//! counts rounded to the nearest integer (resolution 1.53 mrad).
//!
//! # Current
//!
//! The authors' fit between the servo's load torque and its current draw
//! (KINEMATICS.md, "Servo current limits"), with the XH430's 2.69 mA per
//! register unit (e-manual, Goal Current 102 and Present Current 126):
//!
//! ```text
//! I [A] = 0.66733 · |τ| + 0.05492        units = ⌊I / 2.69 mA⌋
//! |τ| = max(0, (|units| · 2.69 mA − 0.05492) / 0.66733)
//! ```
//!
//! Goal Current is rounded *down*, so the servo never draws more than the fit
//! gives for the cap: 0.06 N·m → 35 units, 0.28 N·m → 89 units (KINEMATICS.md
//! gives "about 35" and "about 89"; `apm_core`'s
//! [`goal_current_units`](apm_core::laws::manipulator::goal_current_units)
//! rounds to nearest and gives 90 for 0.28 N·m). A Present Current below the
//! fit's offset (20 units) reads as zero torque: the fit has no meaning
//! there. The sign of a present torque is the sign of the present current
//! times the servo's direction.

use std::f64::consts::{PI, TAU};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::control_table::XH430_MAX_CURRENT_LIMIT_UNITS;

/// Position counts per servo turn (XH430 e-manual, Goal Position 116).
pub const COUNTS_PER_TURN: f64 = 4096.0;
/// Position counts per radian.
pub const COUNTS_PER_RAD: f64 = COUNTS_PER_TURN / TAU;
/// Current per register unit, A (XH430 e-manual, Goal Current 102 and
/// Present Current 126: 2.69 mA).
pub const AMPS_PER_UNIT: f64 = 2.69e-3;
/// The XH430's factory baud rate (e-manual, Baud Rate 8: value 1).
pub const FACTORY_BAUD_RATE: u32 = 57_600;
/// Baud rates an XH430 can be set to (e-manual, Baud Rate 8: values 0-7).
pub const XH430_BAUD_RATES: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// Which way a servo turns for a positive IK angle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Counts grow with the IK angle.
    Positive,
    /// Counts fall as the IK angle grows (a servo mounted mirrored).
    Negative,
}

impl Direction {
    /// `+1.0` or `-1.0`.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Positive => 1.0,
            Direction::Negative => -1.0,
        }
    }
}

/// What happens to a goal outside its configured range (an angle outside a
/// servo's range, a torque cap above the fit's range).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LimitPolicy {
    /// The step is refused: no goal is sent, the arm is held, and the report
    /// says why.
    Hold,
    /// The goal is clamped to the range, sent, and the clamp is reported in
    /// [`ArmReport::clamped`](crate::arm::ArmReport::clamped).
    Clamp,
}

/// One servo: its bus ID and how its counts relate to the IK's angle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoCalibration {
    /// Bus ID, 0-252 (253-255 are reserved by Protocol 2.0).
    pub id: u8,
    /// Position count at which the IK angle is zero, 0-4095 (measured:
    /// README, "Dynamixel wiring and calibration").
    pub zero_offset_counts: i32,
    /// Which way the servo turns for a positive IK angle.
    pub direction: Direction,
    /// Smallest IK angle the servo may be sent, rad (default -π/2, the IK's
    /// servo range).
    #[serde(default = "default_min_angle_rad")]
    pub min_angle_rad: f64,
    /// Largest IK angle the servo may be sent, rad (default π/2).
    #[serde(default = "default_max_angle_rad")]
    pub max_angle_rad: f64,
    /// Configured current clamp, register units (2.69 mA), 1-1193 (default
    /// 1193, the XH430's factory Current Limit); the servo's own Current
    /// Limit (38), read at start, lowers it further.
    #[serde(default = "default_current_limit_units")]
    pub current_limit_units: u16,
}

fn default_min_angle_rad() -> f64 {
    -std::f64::consts::FRAC_PI_2
}

fn default_max_angle_rad() -> f64 {
    std::f64::consts::FRAC_PI_2
}

fn default_current_limit_units() -> u16 {
    XH430_MAX_CURRENT_LIMIT_UNITS
}

impl ServoCalibration {
    /// The paper's servo `id`: zero at the XH430's centre count 2048, turning
    /// positive, over the IK's servo range [-π/2, π/2] (KINEMATICS.md), with
    /// the XH430's factory current limit. The offset and direction are
    /// assumptions until measured on the arm.
    pub fn centred(id: u8) -> Self {
        Self {
            id,
            zero_offset_counts: 2048,
            direction: Direction::Positive,
            min_angle_rad: default_min_angle_rad(),
            max_angle_rad: default_max_angle_rad(),
            current_limit_units: default_current_limit_units(),
        }
    }

    /// Goal Position counts for an IK angle (no range check; see
    /// [`ServoBusConfig::goals`]).
    pub fn counts_from_angle(&self, angle_rad: f64) -> i32 {
        let counts =
            f64::from(self.zero_offset_counts) + self.direction.sign() * angle_rad * COUNTS_PER_RAD;
        // Saturating float-to-int cast; the range check happens before.
        counts.round() as i32
    }

    /// IK angle of a Present/Goal Position count, rad.
    pub fn angle_from_counts(&self, counts: i32) -> f64 {
        self.direction.sign() * f64::from(counts - self.zero_offset_counts) / COUNTS_PER_RAD
    }

    /// Load torque in the IK's sign convention for a Present Current, N·m.
    pub fn torque_from_present_current(&self, fit: &CurrentFit, units: i16) -> f64 {
        let magnitude = fit.torque_from_units(units.unsigned_abs());
        self.direction.sign() * f64::from(units.signum()) * magnitude
    }

    /// Present Current register value a servo draws for a load torque in the
    /// IK's sign convention (what an emulated servo reports), limited to
    /// `limit_units`.
    pub fn present_current_from_torque(
        &self,
        fit: &CurrentFit,
        torque_nm: f64,
        limit_units: u16,
    ) -> i16 {
        if !torque_nm.is_finite() || torque_nm == 0.0 {
            return 0;
        }
        let amps = fit.amps_from_torque(torque_nm);
        let units = (amps / AMPS_PER_UNIT).round().min(f64::from(limit_units)) as i16;
        let sign = self.direction.sign() * torque_nm.signum();
        if sign < 0.0 {
            -units
        } else {
            units
        }
    }

    fn validate(&self, servo: usize) -> Result<(), ConfigError> {
        if self.id > MAX_SERVO_ID {
            return Err(ConfigError::Id { servo, id: self.id });
        }
        if !(0..=4095).contains(&self.zero_offset_counts) {
            return Err(ConfigError::ZeroOffset {
                servo,
                counts: self.zero_offset_counts,
            });
        }
        let (min, max) = (self.min_angle_rad, self.max_angle_rad);
        if !(min.is_finite() && max.is_finite() && min < max && min >= -PI && max <= PI) {
            return Err(ConfigError::AngleRange {
                servo,
                min_rad: min,
                max_rad: max,
            });
        }
        if self.current_limit_units == 0 || self.current_limit_units > XH430_MAX_CURRENT_LIMIT_UNITS
        {
            return Err(ConfigError::CurrentLimit {
                servo,
                units: self.current_limit_units,
            });
        }
        Ok(())
    }
}

/// Largest servo ID Protocol 2.0 allows (253 is reserved, 254 broadcast).
pub const MAX_SERVO_ID: u8 = 252;

/// The torque ↔ current fit `I [A] = amps_per_nm · |τ| + offset_a`, valid
/// for |τ| up to `max_torque_nm`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CurrentFit {
    /// Slope, A per N·m (the authors': 0.66733).
    pub amps_per_nm: f64,
    /// Current at zero load, A (the authors': 0.05492).
    pub offset_a: f64,
    /// Largest torque cap the fit is used for, N·m: a larger cap is handled
    /// by [`ServoBusConfig::on_limit`].
    pub max_torque_nm: f64,
}

impl Default for CurrentFit {
    /// The authors' fit (KINEMATICS.md, "Servo current limits"), used up to
    /// the XH430's 12 V stall torque
    /// ([`MAX_TORQUE_CAP_NM`](apm_core::laws::manipulator::MAX_TORQUE_CAP_NM),
    /// 4.1 N·m).
    fn default() -> Self {
        Self {
            amps_per_nm: 0.66733,
            offset_a: 0.05492,
            max_torque_nm: apm_core::laws::manipulator::MAX_TORQUE_CAP_NM,
        }
    }
}

impl CurrentFit {
    /// Current the fit gives for a load torque, A.
    pub fn amps_from_torque(&self, torque_nm: f64) -> f64 {
        self.amps_per_nm * torque_nm.abs() + self.offset_a
    }

    /// Goal Current units for a torque cap, rounded down (never above the
    /// fit's current), before any current-limit clamp.
    pub fn units_from_torque(&self, torque_nm: f64) -> u32 {
        // Saturating cast: validation bounds the torque long before u32::MAX.
        (self.amps_from_torque(torque_nm) / AMPS_PER_UNIT).floor() as u32
    }

    /// Torque magnitude for a current magnitude in register units, N·m
    /// (zero below the fit's offset current).
    pub fn torque_from_units(&self, units: u16) -> f64 {
        let amps = f64::from(units) * AMPS_PER_UNIT;
        ((amps - self.offset_a) / self.amps_per_nm).max(0.0)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let ok = self.amps_per_nm.is_finite()
            && self.amps_per_nm > 0.0
            && self.offset_a.is_finite()
            && self.offset_a >= 0.0
            && self.max_torque_nm.is_finite()
            && self.max_torque_nm > 0.0;
        if !ok {
            return Err(ConfigError::Fit {
                amps_per_nm: self.amps_per_nm,
                offset_a: self.offset_a,
                max_torque_nm: self.max_torque_nm,
            });
        }
        // The fit's largest current must fit the register (u16 units).
        if self.units_from_torque(self.max_torque_nm) > u32::from(u16::MAX) {
            return Err(ConfigError::Fit {
                amps_per_nm: self.amps_per_nm,
                offset_a: self.offset_a,
                max_torque_nm: self.max_torque_nm,
            });
        }
        Ok(())
    }
}

/// The arm's servo bus: baud rate, three calibrated servos (in the IK's leg
/// order), the current fit and what happens to goals outside their range.
/// A field missing from a TOML file takes its [`Default`] value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoBusConfig {
    /// Baud rate the servos are set to (one of [`XH430_BAUD_RATES`]).
    pub baud_rate: u32,
    /// Servos of legs 1, 2, 3 (KINEMATICS.md's order).
    pub servos: [ServoCalibration; 3],
    /// Torque ↔ current fit.
    pub current_fit: CurrentFit,
    /// Goals outside a servo's angle range or above the fit's torque range.
    pub on_limit: LimitPolicy,
    /// Torque cap the servos start with, before the first step, N·m.
    pub start_torque_cap_nm: f64,
}

impl Default for ServoBusConfig {
    /// The paper's arm: IDs 1, 2, 3 at the XH430's factory 57 600 baud,
    /// centred and turning positive (assumptions until measured), the
    /// authors' current fit, goals out of range held rather than clamped,
    /// and the paper's compliant cap (0.06 N·m) until the first step.
    fn default() -> Self {
        Self {
            baud_rate: FACTORY_BAUD_RATE,
            servos: [
                ServoCalibration::centred(1),
                ServoCalibration::centred(2),
                ServoCalibration::centred(3),
            ],
            current_fit: CurrentFit::default(),
            on_limit: LimitPolicy::Hold,
            start_torque_cap_nm: apm_core::laws::manipulator::COMPLIANT_TORQUE_CAP_NM,
        }
    }
}

/// Why a [`ServoBusConfig`] was refused; each variant carries the value.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum ConfigError {
    /// A baud rate an XH430 cannot be set to.
    #[error("baud rate {baud} is not one an XH430 supports ({XH430_BAUD_RATES:?})")]
    BaudRate {
        /// The refused rate.
        baud: u32,
    },
    /// An ID outside 0-252.
    #[error("servo {} has ID {id}, not in 0-{MAX_SERVO_ID}", servo + 1)]
    Id {
        /// Servo index (0-based).
        servo: usize,
        /// The refused ID.
        id: u8,
    },
    /// Two servos share an ID.
    #[error("servos {} and {} share ID {id}", first + 1, second + 1)]
    DuplicateId {
        /// First servo index (0-based).
        first: usize,
        /// Second servo index (0-based).
        second: usize,
        /// The shared ID.
        id: u8,
    },
    /// A zero offset outside one turn, 0-4095.
    #[error("servo {} has zero offset {counts} counts, not in 0-4095", servo + 1)]
    ZeroOffset {
        /// Servo index (0-based).
        servo: usize,
        /// The refused offset.
        counts: i32,
    },
    /// An angle range that is empty, not finite, or wider than ±π.
    #[error("servo {} has angle range [{min_rad}, {max_rad}] rad, not a finite range within [-π, π]", servo + 1)]
    AngleRange {
        /// Servo index (0-based).
        servo: usize,
        /// The refused lower bound.
        min_rad: f64,
        /// The refused upper bound.
        max_rad: f64,
    },
    /// A current limit outside 1-1193 units.
    #[error("servo {} has current limit {units} units, not in 1-{XH430_MAX_CURRENT_LIMIT_UNITS}", servo + 1)]
    CurrentLimit {
        /// Servo index (0-based).
        servo: usize,
        /// The refused limit.
        units: u16,
    },
    /// Fit coefficients that are not positive and finite.
    #[error("current fit I = {amps_per_nm}·|τ| + {offset_a} up to {max_torque_nm} N·m is not positive, finite and within the register")]
    Fit {
        /// The refused slope, A/(N·m).
        amps_per_nm: f64,
        /// The refused offset, A.
        offset_a: f64,
        /// The refused range, N·m.
        max_torque_nm: f64,
    },
    /// A start cap outside [0, the fit's range].
    #[error("start torque cap {nm} N·m is not in [0, {max_nm}]")]
    StartCap {
        /// The refused cap.
        nm: f64,
        /// The fit's range.
        max_nm: f64,
    },
}

/// Register values for one step's goals, from [`ServoBusConfig::goals`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Goals {
    /// Goal Position (116) per servo, counts.
    pub position_counts: [i32; 3],
    /// Goal Current (102) per servo, units.
    pub current_units: [u16; 3],
    /// Per servo: the angle was clamped to its range.
    pub angle_clamped: [bool; 3],
    /// Per servo: the cap was clamped to the fit's range.
    pub cap_clamped: [bool; 3],
    /// Per servo: the current was clamped to the current limit.
    pub current_clamped: [bool; 3],
}

impl Goals {
    /// Per servo: any clamp.
    pub fn clamped(&self) -> [bool; 3] {
        core::array::from_fn(|i| {
            self.angle_clamped[i] || self.cap_clamped[i] || self.current_clamped[i]
        })
    }
}

/// Why one step's goals were refused; each variant carries the value.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum GoalError {
    /// A non-finite angle (never clamped).
    #[error("servo {} angle {angle_rad} rad is not finite", servo + 1)]
    NonFiniteAngle {
        /// Servo index (0-based).
        servo: usize,
        /// The refused angle.
        angle_rad: f64,
    },
    /// An angle outside the servo's range with [`LimitPolicy::Hold`].
    #[error("servo {} angle {angle_rad} rad is outside its range [{min_rad}, {max_rad}]", servo + 1)]
    AngleOutOfRange {
        /// Servo index (0-based).
        servo: usize,
        /// The refused angle.
        angle_rad: f64,
        /// The range's lower bound.
        min_rad: f64,
        /// The range's upper bound.
        max_rad: f64,
    },
    /// A negative or non-finite torque cap (never clamped).
    #[error("servo {} torque cap {cap_nm} N·m is not a finite non-negative number", servo + 1)]
    InvalidCap {
        /// Servo index (0-based).
        servo: usize,
        /// The refused cap.
        cap_nm: f64,
    },
    /// A cap above the fit's range with [`LimitPolicy::Hold`].
    #[error("servo {} torque cap {cap_nm} N·m is above the current fit's range {max_nm} N·m", servo + 1)]
    CapAboveFit {
        /// Servo index (0-based).
        servo: usize,
        /// The refused cap.
        cap_nm: f64,
        /// The fit's range.
        max_nm: f64,
    },
}

impl ServoBusConfig {
    /// Checks every field; the error carries the offending value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !XH430_BAUD_RATES.contains(&self.baud_rate) {
            return Err(ConfigError::BaudRate {
                baud: self.baud_rate,
            });
        }
        for (i, servo) in self.servos.iter().enumerate() {
            servo.validate(i)?;
            if let Some(j) = self.servos[..i].iter().position(|s| s.id == servo.id) {
                return Err(ConfigError::DuplicateId {
                    first: j,
                    second: i,
                    id: servo.id,
                });
            }
        }
        self.current_fit.validate()?;
        let cap = self.start_torque_cap_nm;
        if !(cap >= 0.0 && cap <= self.current_fit.max_torque_nm) {
            return Err(ConfigError::StartCap {
                nm: cap,
                max_nm: self.current_fit.max_torque_nm,
            });
        }
        Ok(())
    }

    /// The three servo IDs in leg order.
    pub fn ids(&self) -> [u8; 3] {
        self.servos.map(|s| s.id)
    }

    /// Register values for IK angles (rad) and torque caps (N·m), with each
    /// current clamped to `current_limit_units` (reported) and out-of-range
    /// goals handled by [`Self::on_limit`]. Non-finite input is always an
    /// error.
    pub fn goals(
        &self,
        angles_rad: [f64; 3],
        caps_nm: [f64; 3],
        current_limit_units: [u16; 3],
    ) -> Result<Goals, GoalError> {
        let mut goals = Goals {
            position_counts: [0; 3],
            current_units: [0; 3],
            angle_clamped: [false; 3],
            cap_clamped: [false; 3],
            current_clamped: [false; 3],
        };
        for (i, servo) in self.servos.iter().enumerate() {
            let angle = angles_rad[i];
            if !angle.is_finite() {
                return Err(GoalError::NonFiniteAngle {
                    servo: i,
                    angle_rad: angle,
                });
            }
            let (min, max) = (servo.min_angle_rad, servo.max_angle_rad);
            let angle = if angle < min || angle > max {
                match self.on_limit {
                    LimitPolicy::Hold => {
                        return Err(GoalError::AngleOutOfRange {
                            servo: i,
                            angle_rad: angle,
                            min_rad: min,
                            max_rad: max,
                        })
                    }
                    LimitPolicy::Clamp => {
                        goals.angle_clamped[i] = true;
                        angle.clamp(min, max)
                    }
                }
            } else {
                angle
            };
            // |angle| <= π from an offset within one turn (validated): within
            // [-2048, 6144] counts, far inside mode 5's ±1 048 575.
            goals.position_counts[i] = servo.counts_from_angle(angle);

            let cap = caps_nm[i];
            if !(cap >= 0.0 && cap.is_finite()) {
                return Err(GoalError::InvalidCap {
                    servo: i,
                    cap_nm: cap,
                });
            }
            let fit = &self.current_fit;
            let cap = if cap > fit.max_torque_nm {
                match self.on_limit {
                    LimitPolicy::Hold => {
                        return Err(GoalError::CapAboveFit {
                            servo: i,
                            cap_nm: cap,
                            max_nm: fit.max_torque_nm,
                        })
                    }
                    LimitPolicy::Clamp => {
                        goals.cap_clamped[i] = true;
                        fit.max_torque_nm
                    }
                }
            } else {
                cap
            };
            let units = fit.units_from_torque(cap);
            let limit = current_limit_units[i].min(servo.current_limit_units);
            if units > u32::from(limit) {
                goals.current_clamped[i] = true;
                goals.current_units[i] = limit;
            } else {
                // units <= limit <= u16::MAX.
                goals.current_units[i] = units as u16;
            }
        }
        Ok(goals)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo(offset: i32, direction: Direction) -> ServoCalibration {
        ServoCalibration {
            zero_offset_counts: offset,
            direction,
            ..ServoCalibration::centred(1)
        }
    }

    #[test]
    fn angle_to_counts_with_offset_and_direction() {
        let s = servo(1000, Direction::Positive);
        assert_eq!(s.counts_from_angle(0.0), 1000);
        // A quarter turn is 1024 counts.
        assert_eq!(s.counts_from_angle(std::f64::consts::FRAC_PI_2), 2024);
        assert_eq!(s.counts_from_angle(-std::f64::consts::FRAC_PI_2), -24);
        let m = servo(3000, Direction::Negative);
        assert_eq!(m.counts_from_angle(std::f64::consts::FRAC_PI_2), 1976);
        assert_eq!(m.counts_from_angle(-0.5), 3000 + 326); // 0.5·4096/2π = 325.95
    }

    #[test]
    fn counts_to_angle_inverts_within_half_a_count() {
        for s in [
            servo(2048, Direction::Positive),
            servo(17, Direction::Negative),
        ] {
            for k in -20..=20 {
                let angle = f64::from(k) * 0.0731;
                let back = s.angle_from_counts(s.counts_from_angle(angle));
                assert!(
                    (back - angle).abs() <= 0.5 / COUNTS_PER_RAD + 1e-15,
                    "{angle} -> {back}"
                );
            }
        }
        let m = servo(3000, Direction::Negative);
        assert!((m.angle_from_counts(1976) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    }

    #[test]
    fn the_fit_maps_the_paper_caps_to_35_and_89_units() {
        let fit = CurrentFit::default();
        assert_eq!(fit.units_from_torque(0.06), 35); // 0.09496 A / 2.69 mA = 35.30
        assert_eq!(fit.units_from_torque(0.28), 89); // 0.24177 A / 2.69 mA = 89.88
        assert_eq!(fit.units_from_torque(0.0), 20); // the offset alone: 20.42
                                                    // Inverse: 35 units = 0.094 15 A -> 0.058 79 N·m, 89 units -> 0.276 46 N·m.
        assert!((fit.torque_from_units(35) - 0.058_787).abs() < 1e-6);
        assert!((fit.torque_from_units(89) - 0.276_460).abs() < 1e-6);
        assert_eq!(fit.torque_from_units(20), 0.0);
        // Rounding down loses less than one unit: 2.69 mA / 0.66733 = 4.03 mN·m.
        for k in 0..200 {
            let tau = f64::from(k) * 0.0137;
            let back = fit.torque_from_units(fit.units_from_torque(tau) as u16);
            assert!(
                back <= tau + 1e-12 && tau - back < AMPS_PER_UNIT / fit.amps_per_nm,
                "{tau} -> {back}"
            );
        }
    }

    #[test]
    fn present_current_signs_follow_the_direction() {
        let fit = CurrentFit::default();
        let p = servo(2048, Direction::Positive);
        let n = servo(2048, Direction::Negative);
        assert_eq!(p.present_current_from_torque(&fit, 0.28, 1193), 90); // 89.88 rounded
        assert_eq!(n.present_current_from_torque(&fit, 0.28, 1193), -90);
        assert_eq!(p.present_current_from_torque(&fit, -0.06, 1193), -35);
        assert_eq!(p.present_current_from_torque(&fit, 0.28, 50), 50);
        assert!((p.torque_from_present_current(&fit, -35) + 0.058_787).abs() < 1e-6);
        assert!((n.torque_from_present_current(&fit, -35) - 0.058_787).abs() < 1e-6);
        assert_eq!(p.torque_from_present_current(&fit, 0), 0.0);
    }

    #[test]
    fn goals_clamp_the_current_to_the_lower_limit_and_say_so() {
        let mut config = ServoBusConfig::default();
        config.servos[1].current_limit_units = 60;
        let g = config
            .goals([0.0, 0.1, -0.1], [0.28; 3], [1193, 1193, 40])
            .unwrap();
        assert_eq!(g.current_units, [89, 60, 40]);
        assert_eq!(g.current_clamped, [false, true, true]);
        assert_eq!(g.clamped(), [false, true, true]);
        assert_eq!(g.position_counts, [2048, 2048 + 65, 2048 - 65]); // 0.1 rad = 65.19 counts
    }

    #[test]
    fn out_of_range_angles_are_held_or_clamped_as_configured() {
        let mut config = ServoBusConfig::default();
        let angles = [0.0, 1.7, 0.0];
        assert_eq!(
            config.goals(angles, [0.06; 3], [1193; 3]),
            Err(GoalError::AngleOutOfRange {
                servo: 1,
                angle_rad: 1.7,
                min_rad: -std::f64::consts::FRAC_PI_2,
                max_rad: std::f64::consts::FRAC_PI_2,
            })
        );
        config.on_limit = LimitPolicy::Clamp;
        let g = config.goals(angles, [0.06; 3], [1193; 3]).unwrap();
        assert_eq!(g.angle_clamped, [false, true, false]);
        assert_eq!(g.position_counts[1], 2048 + 1024);
        // NaN is never clamped.
        assert!(matches!(
            config.goals([0.0, 0.0, f64::NAN], [0.06; 3], [1193; 3]),
            Err(GoalError::NonFiniteAngle { servo: 2, .. })
        ));
    }

    #[test]
    fn caps_above_the_fit_are_held_or_clamped_and_negative_caps_refused() {
        let mut config = ServoBusConfig::default();
        assert_eq!(
            config.goals([0.0; 3], [0.06, 5.0, 0.06], [1193; 3]),
            Err(GoalError::CapAboveFit {
                servo: 1,
                cap_nm: 5.0,
                max_nm: 4.1
            })
        );
        assert_eq!(
            config.goals([0.0; 3], [0.06, 0.06, -0.01], [1193; 3]),
            Err(GoalError::InvalidCap {
                servo: 2,
                cap_nm: -0.01
            })
        );
        config.on_limit = LimitPolicy::Clamp;
        let g = config
            .goals([0.0; 3], [0.06, 5.0, 0.06], [1193; 3])
            .unwrap();
        assert_eq!(g.cap_clamped, [false, true, false]);
        // 4.1 N·m: 2.791 A = 1037.6 units.
        assert_eq!(g.current_units, [35, 1037, 35]);
    }

    #[test]
    fn validation_errors_carry_the_value() {
        let ok = ServoBusConfig::default();
        assert_eq!(ok.validate(), Ok(()));
        let mut c = ok;
        c.baud_rate = 38_400;
        assert_eq!(c.validate(), Err(ConfigError::BaudRate { baud: 38_400 }));
        let mut c = ok;
        c.servos[2].id = 253;
        assert_eq!(c.validate(), Err(ConfigError::Id { servo: 2, id: 253 }));
        let mut c = ok;
        c.servos[2].id = 1;
        assert_eq!(
            c.validate(),
            Err(ConfigError::DuplicateId {
                first: 0,
                second: 2,
                id: 1
            })
        );
        let mut c = ok;
        c.servos[0].zero_offset_counts = 4096;
        assert_eq!(
            c.validate(),
            Err(ConfigError::ZeroOffset {
                servo: 0,
                counts: 4096
            })
        );
        let mut c = ok;
        c.servos[1].min_angle_rad = 0.5;
        c.servos[1].max_angle_rad = 0.5;
        assert_eq!(
            c.validate(),
            Err(ConfigError::AngleRange {
                servo: 1,
                min_rad: 0.5,
                max_rad: 0.5
            })
        );
        let mut c = ok;
        c.servos[1].max_angle_rad = 3.2;
        assert!(
            matches!(c.validate(), Err(ConfigError::AngleRange { servo: 1, max_rad, .. }) if max_rad == 3.2)
        );
        let mut c = ok;
        c.servos[0].current_limit_units = 1194;
        assert_eq!(
            c.validate(),
            Err(ConfigError::CurrentLimit {
                servo: 0,
                units: 1194
            })
        );
        let mut c = ok;
        c.current_fit.amps_per_nm = f64::NAN;
        assert!(
            matches!(c.validate(), Err(ConfigError::Fit { amps_per_nm, .. }) if amps_per_nm.is_nan())
        );
        let mut c = ok;
        c.start_torque_cap_nm = 4.2;
        assert_eq!(
            c.validate(),
            Err(ConfigError::StartCap {
                nm: 4.2,
                max_nm: 4.1
            })
        );
        // The message names the value too.
        assert!(ConfigError::ZeroOffset {
            servo: 0,
            counts: 4096
        }
        .to_string()
        .contains("4096"));
    }

    #[test]
    fn config_round_trips_through_toml() {
        let mut c = ServoBusConfig::default();
        c.servos[1].direction = Direction::Negative;
        c.servos[1].zero_offset_counts = 1987;
        c.on_limit = LimitPolicy::Clamp;
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("direction = \"negative\""), "{text}");
        let back: ServoBusConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn a_minimal_toml_takes_the_defaults_and_unknown_keys_are_refused() {
        let text = r#"
            baud_rate = 1000000
            [[servos]]
            id = 11
            zero_offset_counts = 2031
            direction = "positive"
            [[servos]]
            id = 12
            zero_offset_counts = 1990
            direction = "negative"
            [[servos]]
            id = 13
            zero_offset_counts = 2100
            direction = "positive"
            current_limit_units = 400
        "#;
        let c: ServoBusConfig = toml::from_str(text).unwrap();
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.ids(), [11, 12, 13]);
        assert_eq!(c.servos[1].direction, Direction::Negative);
        assert_eq!(c.servos[1].max_angle_rad, std::f64::consts::FRAC_PI_2);
        assert_eq!(c.servos[2].current_limit_units, 400);
        assert_eq!(c.servos[0].current_limit_units, 1193);
        assert_eq!(c.current_fit, CurrentFit::default());
        assert_eq!(c.on_limit, LimitPolicy::Hold);
        let typo = text.replace("current_limit_units", "current_limit");
        assert!(toml::from_str::<ServoBusConfig>(&typo).is_err());
        // Two servos only: refused, not padded.
        let two = &text[..text.rfind("[[servos]]").unwrap()];
        assert!(toml::from_str::<ServoBusConfig>(two).is_err());
    }
}
