//! [`ArmBus`]: the arm's three XH430s on one Protocol 2.0 bus, through the
//! `dynamixel2` crate (a U2D2 or any RS-485 adapter the OS shows as a serial
//! port).

use std::fmt;
use std::io;

use dynamixel2::instructions::{instruction_id, packet_id, SyncWriteData};
use dynamixel2::{ReadError, TransferError};
use thiserror::Error;

use super::calibration::{ConfigError, ServoBusConfig, AMPS_PER_UNIT, XH430_BAUD_RATES};
use super::control_table as ct;
use super::packet::status_error;
use crate::arm::{ArmReport, ArmSink};

/// The start-up or step stage an error happened in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// PING before anything else.
    Ping,
    /// Torque Enable (64) = 0.
    TorqueOff,
    /// Operating Mode (11) = 5.
    OperatingMode,
    /// READ of Current Limit (38).
    CurrentLimit,
    /// READ of Present Position (132).
    PresentPosition,
    /// Goal Position (116).
    GoalPosition,
    /// Goal Current (102).
    GoalCurrent,
    /// Torque Enable (64) = 1.
    TorqueOn,
    /// SYNC_READ of Present Current (126).
    PresentCurrent,
}

impl fmt::Display for Stage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stage::Ping => "to PING",
            Stage::TorqueOff => "to Torque Enable = 0",
            Stage::OperatingMode => "to Operating Mode = 5",
            Stage::CurrentLimit => "to the Current Limit read",
            Stage::PresentPosition => "to the Present Position read",
            Stage::GoalPosition => "to the Goal Position write",
            Stage::GoalCurrent => "to the Goal Current write",
            Stage::TorqueOn => "to Torque Enable = 1",
            Stage::PresentCurrent => "to the Present Current sync read",
        })
    }
}

/// Why the servo bus could not be opened or started.
#[derive(Debug, Error)]
pub enum ServoError {
    /// The configuration (or the baud rate given to [`ArmBus::open`]) was
    /// refused.
    #[error("servo bus configuration: {0}")]
    Config(#[from] ConfigError),
    /// The serial port could not be opened or configured.
    #[error("cannot open the servo bus {path} at {baud} baud: {source}")]
    Open {
        /// The port's path.
        path: String,
        /// The baud rate asked for.
        baud: u32,
        /// What the OS said.
        source: io::Error,
    },
    /// A servo did not answer in time.
    #[error("servo ID {id} did not answer {stage}")]
    NoAnswer {
        /// The silent servo.
        id: u8,
        /// What it was asked.
        stage: Stage,
    },
    /// A servo answered with an error number.
    #[error("servo ID {id} answered {stage} with error {error:#04x} ({})", status_error::name(*error))]
    Status {
        /// The servo.
        id: u8,
        /// What it was asked.
        stage: Stage,
        /// The status packet's error byte.
        error: u8,
    },
    /// A servo raised the hardware-error alert (its torque is off until it
    /// is rebooted; Hardware Error Status 70 says why).
    #[error("servo ID {id} raised the hardware-error alert answering {stage}")]
    HardwareAlert {
        /// The servo.
        id: u8,
        /// What it was asked.
        stage: Stage,
    },
    /// A servo's Current Limit (38), read at start, is below the Goal
    /// Current the start torque cap needs (a limit of 0 always is): the cap
    /// could not be honoured, and Goal Current is never clamped to it
    /// silently. Start stops with the servos' torque off.
    #[error(
        "servo {} (ID {id}): Current Limit {limit_ma:.0} mA ({limit_units} units) is below \
         the {need_ma:.0} mA ({need_units} units) the {cap_nm} N·m start cap needs; \
         raise Current Limit (address 38) or lower the cap",
        servo + 1
    )]
    CurrentLimitTooLow {
        /// Servo index, 0-based (leg order).
        servo: usize,
        /// The servo's ID.
        id: u8,
        /// Its Current Limit (38), units of 2.69 mA.
        limit_units: u16,
        /// Its Current Limit, mA.
        limit_ma: f64,
        /// Goal Current the cap needs through the current fit, units.
        need_units: u32,
        /// Goal Current the cap needs, mA.
        need_ma: f64,
        /// The torque cap, N·m ([`ServoBusConfig::start_torque_cap_nm`]).
        cap_nm: f64,
    },
    /// Any other transfer failure (port I/O, a corrupt or foreign reply).
    #[error("servo ID {id}, {stage}: {source}")]
    Transfer {
        /// The servo.
        id: u8,
        /// What it was asked.
        stage: Stage,
        /// The `dynamixel2` error.
        source: TransferError,
    },
}

impl ServoError {
    fn from_transfer(id: u8, stage: Stage, e: TransferError) -> Self {
        match e {
            TransferError::ReadError(ReadError::Io(ref io))
                if io.kind() == io::ErrorKind::TimedOut =>
            {
                ServoError::NoAnswer { id, stage }
            }
            TransferError::ReadError(ReadError::MotorError(m)) => ServoError::Status {
                id,
                stage,
                error: m.raw,
            },
            source => ServoError::Transfer { id, stage, source },
        }
    }
}

/// What one servo's reply to the Present Current sync read was.
#[derive(Clone, Debug, PartialEq)]
enum Reply {
    Value(u16),
    NoAnswer,
    Error(u8),
    Alert,
    Corrupt(String),
}

impl fmt::Display for Reply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reply::Value(v) => write!(f, "read {v}"),
            Reply::NoAnswer => f.write_str("did not answer"),
            Reply::Error(e) => write!(
                f,
                "answered with error {e:#04x} ({})",
                status_error::name(*e)
            ),
            Reply::Alert => f.write_str("raised the hardware-error alert"),
            Reply::Corrupt(what) => write!(f, "sent a bad reply: {what}"),
        }
    }
}

/// The arm's three XH430s on a Protocol 2.0 bus.
///
/// [`ArmSink::start`] brings them up: PING each, torque off, Operating Mode
/// 5 (current-based position), read each Current Limit (38), goal = present
/// position, Goal Current for [`ServoBusConfig::start_torque_cap_nm`],
/// torque on. A Current Limit below that Goal Current (or 0) stops the
/// start with [`ServoError::CurrentLimitTooLow`] before any goal is
/// written, torque left off. Each [`ArmSink::write`] then
///
/// 1. sync-reads Present Current (126) from all three, the step's
///    `servo_torques_nm` through the inverted current fit;
/// 2. if every servo answered without an error or alert bit, and the goals
///    pass [`ServoBusConfig::goals`], sync-writes Goal Position (116) and
///    Goal Current (102), one packet each;
/// 3. otherwise sends nothing: the arm is *held* on its previous goals (all
///    three, since the parallel legs must move together) and
///    [`ArmReport::message`] says which servo failed and how.
///
/// Reading first is what makes "held" exact: no goal leaves for a bus that
/// has a failing servo. The torques are those before the step's goals, one
/// bus transaction old, as they would be read after the write too.
///
/// After a step held for a servo that did not answer or reported an error,
/// the next step whose replies are all good first sync-reads Torque Enable
/// (64): a servo back with its torque off (rebooted, or shut down by a
/// hardware error) keeps the arm held until [`ArmSink::start`] runs again.
///
/// A servo that stops answering costs up to one reply timeout per step
/// (`dynamixel2`'s: 34 ms plus the transfer time) while it is missing.
pub struct ArmBus {
    bus: dynamixel2::Bus<Vec<u8>, Vec<u8>>,
    config: ServoBusConfig,
    current_limit_units: [u16; 3],
    models: [u16; 3],
    started: bool,
    recheck_torque: bool,
}

impl fmt::Debug for ArmBus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ArmBus")
            .field("bus", &self.bus)
            .field("config", &self.config)
            .field("current_limit_units", &self.current_limit_units)
            .field("models", &self.models)
            .field("started", &self.started)
            .field("recheck_torque", &self.recheck_torque)
            .finish()
    }
}

impl ArmBus {
    /// Opens the serial port at `path` at `baud` (one of
    /// [`XH430_BAUD_RATES`]; it replaces `config.baud_rate`) for the servos
    /// of `config`, validated first. Nothing is sent until
    /// [`ArmSink::start`].
    pub fn open(path: &str, baud: u32, config: ServoBusConfig) -> Result<ArmBus, ServoError> {
        if !XH430_BAUD_RATES.contains(&baud) {
            return Err(ConfigError::BaudRate { baud }.into());
        }
        let config = ServoBusConfig {
            baud_rate: baud,
            ..config
        };
        config.validate()?;
        let bus = dynamixel2::Bus::open(path, baud).map_err(|source| ServoError::Open {
            path: path.to_string(),
            baud,
            source,
        })?;
        Ok(ArmBus {
            bus,
            config,
            current_limit_units: config.servos.map(|s| s.current_limit_units),
            models: [0; 3],
            started: false,
            recheck_torque: false,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ServoBusConfig {
        &self.config
    }

    /// Per servo, the current limit Goal Current is clamped to: the lower of
    /// the configured clamp and the servo's Current Limit (38) read at start
    /// (a start refused for a Current Limit leaves the previous values).
    pub fn current_limit_units(&self) -> [u16; 3] {
        self.current_limit_units
    }

    /// Per servo, the Model Number its PING reported (0 before start).
    pub fn models(&self) -> [u16; 3] {
        self.models
    }

    /// Whether [`ArmSink::start`] completed.
    pub fn is_started(&self) -> bool {
        self.started
    }

    fn check_alert<T>(id: u8, stage: Stage, r: dynamixel2::Response<T>) -> Result<T, ServoError> {
        if r.alert {
            Err(ServoError::HardwareAlert { id, stage })
        } else {
            Ok(r.data)
        }
    }

    fn write_u8(
        &mut self,
        id: u8,
        address: u16,
        value: u8,
        stage: Stage,
    ) -> Result<(), ServoError> {
        let r = self
            .bus
            .write_u8(id, address, value)
            .map_err(|e| ServoError::from_transfer(id, stage, e))?;
        Self::check_alert(id, stage, r)
    }

    /// One sync read of a 1- or 2-byte register from all three servos,
    /// matched to them by the replies' IDs (a missing reply does not shift
    /// the others).
    fn sync_read(&mut self, address: u16, len: u16) -> Result<[Reply; 3], String> {
        let ids = self.config.ids();
        self.bus
            .write_instruction(
                packet_id::BROADCAST,
                instruction_id::SYNC_READ,
                4 + ids.len(),
                |b| {
                    b[0..2].copy_from_slice(&address.to_le_bytes());
                    b[2..4].copy_from_slice(&len.to_le_bytes());
                    b[4..].copy_from_slice(&ids);
                },
            )
            .map_err(|e| format!("the sync read of address {address} could not be sent: {e}"))?;
        let mut replies = [Reply::NoAnswer, Reply::NoAnswer, Reply::NoAnswer];
        let mut next = 0;
        // At most one status per servo is expected; a foreign ID is skipped,
        // within a bound so a babbling device cannot stall the step.
        for _ in 0..2 * ids.len() {
            if next == ids.len() {
                break;
            }
            match self.bus.read_status_response(len) {
                Ok(status) => {
                    let (id, alert, params) =
                        (status.packet_id(), status.alert(), status.parameters());
                    let Some(k) = (next..ids.len()).find(|&k| ids[k] == id) else {
                        continue;
                    };
                    replies[k] = if alert {
                        Reply::Alert
                    } else {
                        match *params {
                            [lo] if len == 1 => Reply::Value(u16::from(lo)),
                            [lo, hi] if len == 2 => Reply::Value(u16::from_le_bytes([lo, hi])),
                            _ => Reply::Corrupt(format!(
                                "{} bytes for a {len}-byte register",
                                params.len()
                            )),
                        }
                    };
                    next = k + 1;
                }
                Err(ReadError::Io(e)) if e.kind() == io::ErrorKind::TimedOut => break,
                // Replies come in the order of the IDs in the instruction
                // (Protocol 2.0, SYNC_READ), and `dynamixel2` does not say
                // whose error status this was: it is pinned on the next
                // servo still expected (on a silent one before the sender,
                // if any; the step is held either way).
                Err(ReadError::MotorError(m)) => {
                    replies[next] = Reply::Error(m.raw);
                    next += 1;
                }
                Err(e) => {
                    replies[next] = Reply::Corrupt(e.to_string());
                    next += 1;
                }
            }
        }
        Ok(replies)
    }

    /// The three values of a sync read, or why the step is held.
    fn sync_read_values(&mut self, address: u16, len: u16, what: &str) -> Result<[u16; 3], String> {
        let ids = self.config.ids();
        let replies = self.sync_read(address, len)?;
        let mut values = [0u16; 3];
        let mut faults = Vec::new();
        for (i, reply) in replies.iter().enumerate() {
            match reply {
                Reply::Value(v) => values[i] = *v,
                fault => faults.push(format!("servo {} (ID {}) {fault}", i + 1, ids[i])),
            }
        }
        if faults.is_empty() {
            Ok(values)
        } else {
            Err(format!("{} to the {what} sync read", faults.join(", ")))
        }
    }
}

fn held(torques_nm: Option<[f64; 3]>, message: String) -> ArmReport {
    ArmReport {
        torques_nm,
        held: true,
        clamped: [false; 3],
        message: Some(message),
    }
}

impl ArmSink for ArmBus {
    type Error = ServoError;

    fn start(&mut self) -> Result<(), ServoError> {
        self.started = false;
        let ids = self.config.ids();
        for (i, &id) in ids.iter().enumerate() {
            let r = self
                .bus
                .ping(id)
                .map_err(|e| ServoError::from_transfer(id, Stage::Ping, e))?;
            self.models[i] = Self::check_alert(id, Stage::Ping, r)?.model;
        }
        for &id in &ids {
            self.write_u8(id, ct::TORQUE_ENABLE, 0, Stage::TorqueOff)?;
        }
        for &id in &ids {
            self.write_u8(
                id,
                ct::OPERATING_MODE,
                ct::MODE_CURRENT_BASED_POSITION,
                Stage::OperatingMode,
            )?;
        }
        // Every Current Limit is read and checked before any goal is
        // written: a servo that cannot carry the start cap stops the start
        // with all torque off and nothing else changed.
        let fit = self.config.current_fit;
        let cap_nm = self.config.start_torque_cap_nm;
        let need_units = fit.units_from_torque(cap_nm);
        let mut limits = [0u16; 3];
        for (i, &id) in ids.iter().enumerate() {
            let stage = Stage::CurrentLimit;
            let r = self
                .bus
                .read_u16(id, ct::CURRENT_LIMIT)
                .map_err(|e| ServoError::from_transfer(id, stage, e))?;
            let servo_limit = Self::check_alert(id, stage, r)?;
            if servo_limit == 0 || u32::from(servo_limit) < need_units {
                return Err(ServoError::CurrentLimitTooLow {
                    servo: i,
                    id,
                    limit_units: servo_limit,
                    limit_ma: f64::from(servo_limit) * AMPS_PER_UNIT * 1e3,
                    need_units,
                    need_ma: f64::from(need_units) * AMPS_PER_UNIT * 1e3,
                    cap_nm,
                });
            }
            limits[i] = servo_limit.min(self.config.servos[i].current_limit_units);
        }
        self.current_limit_units = limits;
        for (i, &id) in ids.iter().enumerate() {
            // Hold where it is when torque comes on, at the start cap.
            let stage = Stage::PresentPosition;
            let r = self
                .bus
                .read_u32(id, ct::PRESENT_POSITION)
                .map_err(|e| ServoError::from_transfer(id, stage, e))?;
            let present = Self::check_alert(id, stage, r)?;
            let stage = Stage::GoalPosition;
            let r = self
                .bus
                .write_u32(id, ct::GOAL_POSITION, present)
                .map_err(|e| ServoError::from_transfer(id, stage, e))?;
            Self::check_alert(id, stage, r)?;
            let units = need_units.min(u32::from(self.current_limit_units[i])) as u16;
            let stage = Stage::GoalCurrent;
            let r = self
                .bus
                .write_u16(id, ct::GOAL_CURRENT, units)
                .map_err(|e| ServoError::from_transfer(id, stage, e))?;
            Self::check_alert(id, stage, r)?;
        }
        for &id in &ids {
            self.write_u8(id, ct::TORQUE_ENABLE, 1, Stage::TorqueOn)?;
        }
        self.started = true;
        self.recheck_torque = false;
        Ok(())
    }

    fn write(&mut self, angles_rad: [f64; 3], caps_nm: [f64; 3]) -> ArmReport {
        if !self.started {
            return held(None, "servo bus not started: no goal sent".to_string());
        }
        let ids = self.config.ids();
        let currents = match self.sync_read_values(ct::PRESENT_CURRENT, 2, "Present Current") {
            Ok(c) => c.map(|u| u as i16),
            Err(why) => {
                self.recheck_torque = true;
                return held(None, format!("held: {why}; no goal sent"));
            }
        };
        let fit = self.config.current_fit;
        let torques: [f64; 3] = core::array::from_fn(|i| {
            self.config.servos[i].torque_from_present_current(&fit, currents[i])
        });
        if self.recheck_torque {
            // Back after a fault: a rebooted or shut-down servo is limp.
            match self.sync_read_values(ct::TORQUE_ENABLE, 1, "Torque Enable") {
                Ok(enabled) if enabled.contains(&0) => {
                    let off: Vec<String> = (0..3)
                        .filter(|&i| enabled[i] == 0)
                        .map(|i| format!("servo {} (ID {})", i + 1, ids[i]))
                        .collect();
                    return held(
                        Some(torques),
                        format!(
                            "held: torque is off on {} after a fault (rebooted?); start the bus again",
                            off.join(", ")
                        ),
                    );
                }
                Ok(_) => self.recheck_torque = false,
                Err(why) => return held(Some(torques), format!("held: {why}; no goal sent")),
            }
        }

        let goals = match self
            .config
            .goals(angles_rad, caps_nm, self.current_limit_units)
        {
            Ok(g) => g,
            Err(e) => return held(Some(torques), format!("held: {e}; no goal sent")),
        };
        let positions = (0..3).map(|i| SyncWriteData {
            motor_id: ids[i],
            data: goals.position_counts[i] as u32,
        });
        if let Err(e) = self.bus.sync_write_u32(ct::GOAL_POSITION, positions) {
            return held(
                Some(torques),
                format!("held: the Goal Position sync write failed: {e}"),
            );
        }
        let currents = (0..3).map(|i| SyncWriteData {
            motor_id: ids[i],
            data: goals.current_units[i],
        });
        if let Err(e) = self.bus.sync_write_u16(ct::GOAL_CURRENT, currents) {
            return ArmReport {
                torques_nm: Some(torques),
                held: true,
                clamped: goals.clamped(),
                message: Some(format!(
                    "held in part: Goal Position was sent, the Goal Current sync write \
                     failed (the previous caps stand): {e}"
                )),
            };
        }
        let clamped = goals.clamped();
        let message = clamped.iter().any(|&c| c).then(|| {
            let mut parts = Vec::new();
            for i in 0..3 {
                let who = format!("servo {} (ID {})", i + 1, ids[i]);
                if goals.angle_clamped[i] {
                    let s = &self.config.servos[i];
                    parts.push(format!(
                        "{who} angle {} rad clamped to [{}, {}]",
                        angles_rad[i], s.min_angle_rad, s.max_angle_rad
                    ));
                }
                if goals.cap_clamped[i] {
                    parts.push(format!(
                        "{who} cap {} N·m clamped to the fit's {} N·m",
                        caps_nm[i], fit.max_torque_nm
                    ));
                }
                if goals.current_clamped[i] {
                    parts.push(format!(
                        "{who} current clamped to its limit {} units",
                        goals.current_units[i]
                    ));
                }
            }
            format!("clamped: {}", parts.join(", "))
        });
        ArmReport {
            torques_nm: Some(torques),
            held: false,
            clamped,
            message,
        }
    }
}
