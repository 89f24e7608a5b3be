//! Three emulated XH430s behind a pseudo-terminal, for the simulated vehicle
//! and the tests: real Protocol 2.0 bytes (this crate's [`packet`] layer, not
//! `dynamixel2`'s), so whatever opens the link talks to them as to a U2D2.
//!
//! Each servo keeps a control table (the entries of [`control_table`]) and
//! enforces what the real one does to the instructions the adapter sends:
//! EEPROM (addresses below 64) is writable only with torque off, read-only
//! entries refuse writes (access error 0x07), Goal Current above Current
//! Limit and out-of-range values are refused (0x06, 0x04), an unknown
//! instruction gets 0x02 and a bad CRC 0x03. ID (7) and Baud Rate (8) are
//! read-only here: the emulated servos keep their configured IDs.
//!
//! Goals go into the shared [`EmulatedArmState`] in the IK's convention,
//! through the same [`ServoBusConfig`] calibration and current fit the
//! adapter uses; Present Current and Present Position are computed from it
//! at each read. Each servo's Current Limit (38) at power-up is the state's
//! (`current_limit_units`, e.g. 0 or a low value a technician left).
//! [`EmulatedBus::set_fault`] makes a servo silent, answer with an error
//! number, or raise the hardware-error alert.
//!
//! [`packet`]: super::packet
//! [`control_table`]: super::control_table

use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::fcntl::OFlag;
use nix::poll::{poll, PollFd, PollFlags};
use nix::pty::{grantpt, posix_openpt, ptsname_r, unlockpt, PtyMaster};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};

use super::calibration::{ServoBusConfig, XH430_BAUD_RATES};
use super::control_table as ct;
use super::packet::{self, instruction, status_error, Decoder, Packet, PacketError, BROADCAST_ID};
use crate::arm::EmulatedArmState;

/// How long the bus thread waits for bytes before it looks at its stop flag.
const POLL_PERIOD_MS: u16 = 20;
/// Firmware version the emulated servos report.
const FIRMWARE_VERSION: u8 = 48;
/// Hardware Error Status bit an alert sets (bit 5: overload error).
const OVERLOAD_ERROR_BIT: u8 = 1 << 5;

/// A fault injected into one emulated servo.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServoFault {
    /// The servo answers nothing (unplugged, wrong ID, wrong baud).
    Silent,
    /// Every status carries this error number (bits 0-6, e.g.
    /// [`status_error::RESULT_FAIL`]); instructions are not executed.
    Error(u8),
    /// The hardware-error alert (bit 7) is raised: torque goes off and stays
    /// off, Hardware Error Status reads overload, instructions still run.
    HardwareAlert,
}

/// One register write an emulated servo executed, in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RegisterWrite {
    /// The servo's ID.
    pub id: u8,
    /// First address written.
    pub address: u16,
    /// Bytes written (little-endian register values).
    pub data: Vec<u8>,
    /// Whether it came in a SYNC_WRITE (else a WRITE).
    pub sync: bool,
}

/// One emulated servo: its control table.
#[derive(Clone, Debug)]
struct Servo {
    id: u8,
    table: [u8; ct::TABLE_LEN],
}

impl Servo {
    fn u16_at(&self, address: u16) -> u16 {
        let a = usize::from(address);
        u16::from_le_bytes([self.table[a], self.table[a + 1]])
    }

    fn i32_at(&self, address: u16) -> i32 {
        let a = usize::from(address);
        i32::from_le_bytes([
            self.table[a],
            self.table[a + 1],
            self.table[a + 2],
            self.table[a + 3],
        ])
    }

    fn set(&mut self, address: u16, bytes: &[u8]) {
        let a = usize::from(address);
        self.table[a..a + bytes.len()].copy_from_slice(bytes);
    }

    /// Whether a write of `data` at `address` is allowed, as the status error
    /// number the servo would give otherwise.
    fn check_write(&self, address: u16, data: &[u8]) -> Result<(), u8> {
        let start = usize::from(address);
        let end = start + data.len();
        if data.is_empty() || end > ct::TABLE_LEN {
            return Err(status_error::DATA_RANGE);
        }
        let overlaps = |a: u16, len: usize| start < usize::from(a) + len && usize::from(a) < end;
        // Read-only: model and firmware (0-6), ID and baud (here), hardware
        // error status, everything from Realtime Tick (120) on.
        let read_only = overlaps(ct::MODEL_NUMBER, 7)
            || overlaps(ct::ID, 2)
            || overlaps(ct::HARDWARE_ERROR_STATUS, 1)
            || end > usize::from(ct::REALTIME_TICK);
        let torque_on = self.table[usize::from(ct::TORQUE_ENABLE)] != 0;
        if read_only || (start < usize::from(ct::TORQUE_ENABLE) && torque_on) {
            return Err(status_error::ACCESS);
        }
        let mut next = self.clone();
        next.set(address, data);
        let torque = next.table[usize::from(ct::TORQUE_ENABLE)];
        let mode = next.table[usize::from(ct::OPERATING_MODE)];
        if torque > 1 || !ct::OPERATING_MODES.contains(&mode) {
            return Err(status_error::DATA_RANGE);
        }
        let limit = next.u16_at(ct::CURRENT_LIMIT);
        let goal_current = next.u16_at(ct::GOAL_CURRENT) as i16;
        let goal_position = next.i32_at(ct::GOAL_POSITION);
        if limit > ct::XH430_MAX_CURRENT_LIMIT_UNITS
            || goal_current.unsigned_abs() > limit
            || !(ct::GOAL_POSITION_MIN..=ct::GOAL_POSITION_MAX).contains(&goal_position)
        {
            return Err(status_error::DATA_LIMIT);
        }
        Ok(())
    }
}

/// Everything the bus thread and the [`EmulatedBus`] handle share.
#[derive(Debug)]
struct Shared {
    config: ServoBusConfig,
    servos: [Servo; 3],
    faults: [Option<ServoFault>; 3],
    writes: Vec<RegisterWrite>,
}

impl Shared {
    fn new(config: &ServoBusConfig, state: &EmulatedArmState) -> Self {
        let servos = core::array::from_fn(|i| {
            let calibration = &config.servos[i];
            let mut s = Servo {
                id: calibration.id,
                table: [0; ct::TABLE_LEN],
            };
            s.set(ct::MODEL_NUMBER, &ct::XH430_W350_MODEL.to_le_bytes());
            s.set(ct::FIRMWARE_VERSION, &[FIRMWARE_VERSION]);
            s.set(ct::ID, &[calibration.id]);
            let baud = XH430_BAUD_RATES
                .iter()
                .position(|&b| b == config.baud_rate)
                .unwrap_or(1);
            s.set(ct::BAUD_RATE, &[baud as u8]);
            s.set(ct::OPERATING_MODE, &[state.operating_mode[i]]);
            let limit = state.current_limit_units[i];
            s.set(ct::CURRENT_LIMIT, &limit.to_le_bytes());
            s.set(ct::TORQUE_ENABLE, &[u8::from(state.torque_enabled[i])]);
            let goal = calibration.counts_from_angle(finite_or_zero(state.goal_angles_rad[i]));
            s.set(ct::GOAL_POSITION, &goal.to_le_bytes());
            let units = config
                .current_fit
                .units_from_torque(finite_or_zero(state.torque_caps_nm[i]))
                .min(u32::from(limit)) as u16;
            s.set(ct::GOAL_CURRENT, &units.to_le_bytes());
            s
        });
        Self {
            config: *config,
            servos,
            faults: [None; 3],
            writes: Vec::new(),
        }
    }

    fn index_of(&self, id: u8) -> Option<usize> {
        self.servos.iter().position(|s| s.id == id)
    }

    /// Present Current and Present Position from the plant's state.
    fn refresh_present(&mut self, state: &EmulatedArmState) {
        for i in 0..3 {
            let calibration = &self.config.servos[i];
            let limit = self.servos[i].u16_at(ct::CURRENT_LIMIT);
            let current = calibration.present_current_from_torque(
                &self.config.current_fit,
                state.present_torques_nm[i],
                limit,
            );
            let position =
                calibration.counts_from_angle(finite_or_zero(state.present_angles_rad[i]));
            self.servos[i].set(ct::PRESENT_CURRENT, &current.to_le_bytes());
            self.servos[i].set(ct::PRESENT_POSITION, &position.to_le_bytes());
        }
    }

    /// Goals and modes into the plant's state, through the calibration.
    fn publish(&self, state: &mut EmulatedArmState) {
        for i in 0..3 {
            let s = &self.servos[i];
            let calibration = &self.config.servos[i];
            state.goal_angles_rad[i] = calibration.angle_from_counts(s.i32_at(ct::GOAL_POSITION));
            let units = (s.u16_at(ct::GOAL_CURRENT) as i16).unsigned_abs();
            state.torque_caps_nm[i] = self.config.current_fit.torque_from_units(units);
            state.torque_enabled[i] = s.table[usize::from(ct::TORQUE_ENABLE)] != 0;
            state.operating_mode[i] = s.table[usize::from(ct::OPERATING_MODE)];
            state.current_limit_units[i] = s.u16_at(ct::CURRENT_LIMIT);
        }
    }

    /// The error byte servo `i` puts in a status with number `number`.
    fn error_byte(&self, i: usize, number: u8) -> u8 {
        match self.faults[i] {
            Some(ServoFault::Error(e)) => e & !status_error::ALERT,
            Some(ServoFault::HardwareAlert) => number | status_error::ALERT,
            _ => number,
        }
    }

    fn silent(&self, i: usize) -> bool {
        self.faults[i] == Some(ServoFault::Silent)
    }

    fn executes(&self, i: usize) -> bool {
        !matches!(
            self.faults[i],
            Some(ServoFault::Silent | ServoFault::Error(_))
        )
    }

    /// Applies a write to servo `i` if it is allowed; the status error number.
    fn write(&mut self, i: usize, address: u16, data: &[u8], sync: bool) -> u8 {
        if !self.executes(i) {
            return 0;
        }
        match self.servos[i].check_write(address, data) {
            Ok(()) => {
                self.servos[i].set(address, data);
                if self.faults[i] == Some(ServoFault::HardwareAlert) {
                    self.servos[i].set(ct::TORQUE_ENABLE, &[0]);
                }
                self.writes.push(RegisterWrite {
                    id: self.servos[i].id,
                    address,
                    data: data.to_vec(),
                    sync,
                });
                0
            }
            Err(e) => e,
        }
    }

    /// Servo `i`'s status for a READ of `len` bytes at `address`.
    fn read_status(&self, i: usize, address: u16, len: u16) -> Vec<u8> {
        let (start, end) = (
            usize::from(address),
            usize::from(address) + usize::from(len),
        );
        let id = self.servos[i].id;
        if len == 0 || end > ct::TABLE_LEN {
            return packet::encode_status(id, self.error_byte(i, status_error::DATA_RANGE), &[]);
        }
        if !self.executes(i) {
            return packet::encode_status(id, self.error_byte(i, 0), &[]);
        }
        packet::encode_status(id, self.error_byte(i, 0), &self.servos[i].table[start..end])
    }

    fn ping_status(&self, i: usize) -> Vec<u8> {
        let s = &self.servos[i];
        let model = s.u16_at(ct::MODEL_NUMBER).to_le_bytes();
        let data = [
            model[0],
            model[1],
            s.table[usize::from(ct::FIRMWARE_VERSION)],
        ];
        packet::encode_status(s.id, self.error_byte(i, 0), &data)
    }

    /// Executes one instruction packet; the status packets to send, in order.
    fn handle(&mut self, p: &Packet, state: &mut EmulatedArmState) -> Vec<Vec<u8>> {
        let target = self.index_of(p.id);
        if target.is_none() && p.id != BROADCAST_ID {
            return Vec::new(); // for another device on the bus
        }
        state.packets_served += 1;
        let mut out = Vec::new();
        let params = &p.parameters;
        let u16_at = |k: usize| u16::from_le_bytes([params[k], params[k + 1]]);
        match (p.instruction, target) {
            (instruction::PING, Some(i)) => out.push(self.ping_status(i)),
            (instruction::PING, None) => out.extend(
                (0..3)
                    .filter(|&i| !self.silent(i))
                    .map(|i| self.ping_status(i)),
            ),
            (instruction::READ, Some(i)) if params.len() == 4 => {
                self.refresh_present(state);
                out.push(self.read_status(i, u16_at(0), u16_at(2)));
            }
            (instruction::WRITE, _) if params.len() >= 3 => {
                let targets: Vec<usize> = target.map_or_else(|| (0..3).collect(), |i| vec![i]);
                for i in targets {
                    let e = self.write(i, u16_at(0), &params[2..], false);
                    if target.is_some() {
                        out.push(packet::encode_status(
                            self.servos[i].id,
                            self.error_byte(i, e),
                            &[],
                        ));
                    }
                }
            }
            (instruction::SYNC_READ, None) if params.len() >= 4 => {
                self.refresh_present(state);
                let (address, len) = (u16_at(0), u16_at(2));
                for &id in &params[4..] {
                    if let Some(i) = self.index_of(id) {
                        if !self.silent(i) {
                            out.push(self.read_status(i, address, len));
                        }
                    }
                }
            }
            (instruction::SYNC_WRITE, None) if params.len() >= 4 && u16_at(2) > 0 => {
                let (address, len) = (u16_at(0), usize::from(u16_at(2)));
                for chunk in params[4..].chunks_exact(1 + len) {
                    if let Some(i) = self.index_of(chunk[0]) {
                        // A sync write has no status: a refused one is lost.
                        self.write(i, address, &chunk[1..], true);
                    }
                }
            }
            (_, Some(i)) => {
                // Unknown instruction or wrong parameter count.
                let number = if matches!(
                    p.instruction,
                    instruction::PING | instruction::READ | instruction::WRITE
                ) {
                    status_error::DATA_LENGTH
                } else {
                    status_error::INSTRUCTION
                };
                out.push(packet::encode_status(
                    self.servos[i].id,
                    self.error_byte(i, number),
                    &[],
                ));
            }
            (_, None) => {}
        }
        if let Some(i) = target {
            if self.silent(i) {
                out.clear();
            }
        }
        for i in 0..3 {
            if self.faults[i] == Some(ServoFault::HardwareAlert) {
                self.servos[i].set(ct::TORQUE_ENABLE, &[0]);
                self.servos[i].set(ct::HARDWARE_ERROR_STATUS, &[OVERLOAD_ERROR_BIT]);
            }
        }
        self.publish(state);
        out
    }

    /// The reply to a frame with a bad CRC addressed to one of the servos.
    fn crc_status(&self, id: u8) -> Option<Vec<u8>> {
        let i = self.index_of(id)?;
        (!self.silent(i))
            .then(|| packet::encode_status(id, self.error_byte(i, status_error::CRC), &[]))
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking holder cannot leave these tables half-written in a way
    // that matters more than stopping the bus would.
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A running emulated bus; dropping it stops the thread and removes the
/// link.
#[derive(Debug)]
pub struct EmulatedBus {
    link: PathBuf,
    slave_path: PathBuf,
    stop: Arc<AtomicBool>,
    idle_polls: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
    shared: Arc<Mutex<Shared>>,
}

impl EmulatedBus {
    /// The link the bus answers on (a symlink to the pseudo-terminal).
    pub fn link(&self) -> &Path {
        &self.link
    }

    /// The pseudo-terminal's slave device (e.g. `/dev/pts/3`).
    pub fn device(&self) -> &Path {
        &self.slave_path
    }

    /// Injects a fault into the servo with this ID (`None` clears it).
    /// Unknown IDs are ignored; returns whether the ID is emulated.
    pub fn set_fault(&self, id: u8, fault: Option<ServoFault>) -> bool {
        let mut shared = lock(&self.shared);
        match shared.index_of(id) {
            Some(i) => {
                shared.faults[i] = fault;
                true
            }
            None => false,
        }
    }

    /// Writes a register directly, as a technician would with the Dynamixel
    /// Wizard (e.g. a lower Current Limit), with the servo's own checks; the
    /// status error number, or `None` for an unknown ID.
    pub fn write_register(&self, id: u8, address: u16, data: &[u8]) -> Option<u8> {
        let mut shared = lock(&self.shared);
        let i = shared.index_of(id)?;
        match shared.servos[i].check_write(address, data) {
            Ok(()) => {
                shared.servos[i].set(address, data);
                Some(0)
            }
            Err(e) => Some(e),
        }
    }

    /// Waits until the bus has executed everything sent to it before the
    /// call (SYNC_WRITE has no reply to wait for): two of its polls that
    /// found nothing to read, so at least one began after the call. Returns
    /// whether that happened within `timeout`.
    pub fn settle(&self, timeout: Duration) -> bool {
        let target = self.idle_polls.load(Ordering::Acquire) + 2;
        let deadline = Instant::now() + timeout;
        while self.idle_polls.load(Ordering::Acquire) < target {
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }

    /// Every register write the servos executed so far, in order.
    pub fn writes(&self) -> Vec<RegisterWrite> {
        lock(&self.shared).writes.clone()
    }
}

impl Drop for EmulatedBus {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            // The thread never panics by design; a join error leaves nothing
            // to clean up here.
            let _ = thread.join();
        }
        if fs::read_link(&self.link).is_ok_and(|target| target == self.slave_path) {
            // Best effort: another process may have replaced the link.
            let _ = fs::remove_file(&self.link);
        }
    }
}

/// Opens a pseudo-terminal, links its slave at `link` (replacing a stale
/// symlink there, refusing to replace anything else) and answers Protocol
/// 2.0 on it from a thread as the three XH430s of `config` would, sharing
/// goals and present values with `state`. The servos start as `state`
/// says (torque, operating mode, goals, Current Limit: any of 0-1193, the
/// factory 1193 from [`EmulatedArmState::at`]), Goal Current within that
/// limit.
pub fn spawn_emulated_bus(
    link: &Path,
    config: &ServoBusConfig,
    state: Arc<Mutex<EmulatedArmState>>,
) -> io::Result<EmulatedBus> {
    config
        .validate()
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
    let limits = lock(&state).current_limit_units;
    if let Some(i) = limits
        .iter()
        .position(|&u| u > ct::XH430_MAX_CURRENT_LIMIT_UNITS)
    {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "servo {} Current Limit {} units is not in 0-{}",
                i + 1,
                limits[i],
                ct::XH430_MAX_CURRENT_LIMIT_UNITS
            ),
        ));
    }
    let master = posix_openpt(OFlag::O_RDWR | OFlag::O_NOCTTY)?;
    grantpt(&master)?;
    unlockpt(&master)?;
    let slave_path = PathBuf::from(ptsname_r(&master)?);
    // The bus keeps the slave open so the master never reads EIO between
    // clients, and puts it in raw mode for clients that do not.
    let slave = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(OFlag::O_NOCTTY.bits())
        .open(&slave_path)?;
    let mut termios = tcgetattr(&slave)?;
    cfmakeraw(&mut termios);
    tcsetattr(&slave, SetArg::TCSANOW, &termios)?;

    match fs::symlink_metadata(link) {
        Ok(m) if m.file_type().is_symlink() => fs::remove_file(link)?,
        Ok(_) => {
            return Err(io::Error::new(
                io::ErrorKind::AlreadyExists,
                format!("{} exists and is not a symlink", link.display()),
            ))
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    std::os::unix::fs::symlink(&slave_path, link)?;

    let shared = {
        let s = lock(&state);
        Arc::new(Mutex::new(Shared::new(config, &s)))
    };
    let stop = Arc::new(AtomicBool::new(false));
    let idle_polls = Arc::new(AtomicU64::new(0));
    let thread = {
        let (shared, stop, idle) = (
            Arc::clone(&shared),
            Arc::clone(&stop),
            Arc::clone(&idle_polls),
        );
        std::thread::Builder::new()
            .name("dynamixel-emulator".into())
            .spawn(move || serve(&master, slave, &stop, &idle, &shared, &state))
    };
    let thread = match thread {
        Ok(t) => t,
        Err(e) => {
            let _ = fs::remove_file(link);
            return Err(e);
        }
    };
    Ok(EmulatedBus {
        link: link.to_path_buf(),
        slave_path,
        stop,
        idle_polls,
        thread: Some(thread),
        shared,
    })
}

/// The bus thread: read, decode, execute, answer, until `stop`.
fn serve(
    master: &PtyMaster,
    _slave: File,
    stop: &AtomicBool,
    idle_polls: &AtomicU64,
    shared: &Mutex<Shared>,
    state: &Mutex<EmulatedArmState>,
) {
    let mut port = master;
    let mut decoder = Decoder::new();
    let mut buffer = [0u8; 512];
    while !stop.load(Ordering::Acquire) {
        let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, POLL_PERIOD_MS) {
            Ok(0) => {
                idle_polls.fetch_add(1, Ordering::AcqRel);
                continue;
            }
            Err(Errno::EINTR) => continue,
            Ok(_) => {}
            Err(_) => {
                std::thread::sleep(Duration::from_millis(u64::from(POLL_PERIOD_MS)));
                continue;
            }
        }
        let readable = fds[0]
            .revents()
            .is_some_and(|r| r.contains(PollFlags::POLLIN));
        if !readable {
            // Hang-up or error without data: wait rather than spin.
            std::thread::sleep(Duration::from_millis(u64::from(POLL_PERIOD_MS)));
            continue;
        }
        let n = match port.read(&mut buffer) {
            Ok(n) => n,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(u64::from(POLL_PERIOD_MS)));
                continue;
            }
        };
        decoder.push(&buffer[..n]);
        while let Some(frame) = decoder.next_packet() {
            let replies = {
                let mut shared = lock(shared);
                match frame {
                    Ok(p) => {
                        let mut state = lock(state);
                        shared.handle(&p, &mut state)
                    }
                    Err(PacketError::Crc { id, .. }) => shared.crc_status(id).into_iter().collect(),
                    Err(PacketError::Length { .. }) => Vec::new(),
                }
            };
            for reply in replies {
                // A client that went away loses its replies; the bus stays up.
                let _ = port.write_all(&reply);
            }
        }
    }
}
