//! What the parser fuzz targets (`fuzz/fuzz_targets/{mavlink_rx,
//! dynamixel_status, vehicle_toml, tlog_read}.rs`) and their bounded
//! proptest twin (`tests/fuzz_parsers.rs`) check, on the same bytes:
//!
//! - [`check_mavlink_rx`]: `apm fly`'s receive path, datagram bytes
//!   through [`FrameScanner::scan_datagram`] (framing, CRC, the source
//!   filter, the signature [`Verifier`]) into the telemetry [`Tracker`];
//! - [`check_dynamixel_status`]: Protocol 2.0 status packets through
//!   [`Decoder::next_status`] (header search, length field, CRC, byte
//!   stuffing, error byte);
//! - [`check_vehicle_toml`]: `--vehicle FILE`'s loader,
//!   [`apm_sim::vehicle::parse`];
//! - [`check_tlog`]: the `--record` log reader, [`read_tlog`] and
//!   [`read_tlog_until_cut`].
//!
//! Each takes arbitrary bytes. The first byte picks the input: the rest of
//! the bytes as they are (high bit clear), or valid inputs built by the
//! project's own encoders from the rest of the bytes, then perhaps
//! mutated (high bit set), so that the checks behind the CRC and the
//! signature are reached too. A check returns what it saw, or a
//! [`Violation`]: a typed rejection where the input is invalid and
//! acceptance where it is valid, bounded buffers, no forged frame through
//! the verifier. A panic is a failure of its own (the fuzzer reports it).

use apm_adapters::dynamixel::packet::{
    self, status_error, Decoder, PacketError, Status, StatusError, MAX_LENGTH,
};
use apm_adapters::mavlink::codec::{
    encode, Frame, FrameError, FrameScanner, RxPolicy, MAX_FRAMES_PER_CALL,
};
use apm_adapters::mavlink::link::MAX_ERRORS_PER_CALL;
use apm_adapters::mavlink::messages::MavMessage;
use apm_adapters::mavlink::signing::{
    encode_signed, encode_signed_at, signature_stamp, Reject, Signer, SigningKey, Verifier,
};
use apm_adapters::mavlink::telemetry::{Freshness, Tracker};
use apm_adapters::mavlink::tlog::{read_tlog, read_tlog_until_cut, TlogError, TlogWriter};
use apm_adapters::mavlink::{MavHeader, MavlinkVersion, Message};
use apm_core::vehicle::Vehicle;
use apm_sim::vehicle::{parse as parse_vehicle, VehicleArgError};
use std::path::Path;
use std::time::{Duration, Instant};

/// A broken property: what and on which input part.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Violation(pub String);

fn fail<T>(what: impl Into<String>) -> Result<T, Violation> {
    Err(Violation(what.into()))
}

/// Reads the fuzzer's bytes in order; past the end, zeros.
#[derive(Clone, Debug)]
pub struct Bytes<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Bytes<'a> {
    /// Reads `data` from its start.
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    /// Whether every byte was read.
    pub fn is_empty(&self) -> bool {
        self.at >= self.data.len()
    }

    /// The next byte (0 past the end).
    pub fn u8(&mut self) -> u8 {
        let b = self.data.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        b
    }

    /// The next two bytes, little-endian.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }

    /// Up to `n` next bytes (fewer at the end).
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let start = self.at.min(self.data.len());
        let end = start.saturating_add(n).min(self.data.len());
        self.at = start.max(self.at).saturating_add(n);
        &self.data[start..end]
    }
}

/// Flips bit `bit % 8` of byte `at % len` (nothing for no bytes); returns
/// the byte's index.
pub fn flip_bit(bytes: &mut [u8], at: usize, bit: u8) -> usize {
    if bytes.is_empty() {
        return 0;
    }
    let i = at % bytes.len();
    bytes[i] ^= 1 << (bit % 8);
    i
}

// ---------------------------------------------------------------- MAVLink

/// The key of the signing setups (any 32 bytes do).
pub const KEY: [u8; 32] = [0x5A; 32];

/// The configured autopilot of the source-filter setups (PX4's default).
pub const AUTOPILOT: (u8, u8) = (1, 1);

/// The messages `apm fly` reads: the telemetry [`Tracker`] takes HEARTBEAT
/// (0), ATTITUDE_QUATERNION (31), LOCAL_POSITION_NED (32), HIGHRES_IMU
/// (105), EXTENDED_SYS_STATE (245) and ODOMETRY (331); the offboard loop
/// COMMAND_ACK (77).
pub const READ_MESSAGES: [u32; 7] = [0, 31, 32, 105, 245, 331, 77];

/// The receive side's configuration: `apm fly` without a key, with
/// `--signing-key` (and `--allow-unsigned`), with or without the source
/// filter on the autopilot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RxSetup {
    /// A verifier with [`KEY`].
    pub signing: bool,
    /// It lets unsigned frames through.
    pub allow_unsigned: bool,
    /// Only frames from [`AUTOPILOT`].
    pub source_filter: bool,
}

impl RxSetup {
    /// From the low 3 bits of `b`.
    pub fn from_byte(b: u8) -> Self {
        Self {
            signing: b & 1 != 0,
            allow_unsigned: b & 2 != 0,
            source_filter: b & 4 != 0,
        }
    }

    /// The scanner's policy.
    pub fn policy(&self) -> RxPolicy {
        RxPolicy {
            source: self.source_filter.then_some(AUTOPILOT),
            verifier: self
                .signing
                .then(|| Verifier::new(SigningKey::new(KEY), self.allow_unsigned)),
        }
    }

    /// Whether an intact frame so signed and from `source` passes.
    pub fn passes(&self, signed: bool, source: (u32, u8)) -> bool {
        (!self.source_filter || source == (u32::from(AUTOPILOT.0), AUTOPILOT.1))
            && (!self.signing || signed || self.allow_unsigned)
    }
}

/// The last signature timestamp accepted on each (system, component,
/// link id) stream, kept by the check from the frames the scanner
/// delivered: MAVLink signing drops a signed frame whose timestamp is not
/// newer than its stream's last. A built frame, signed now, can meet a
/// newer one: a signed frame that an earlier input of the same process
/// signed ahead of the wall clock (the signer adds 10 µs a frame, so 1,024
/// frames in a millisecond run 10 ms ahead) and that the fuzzer learnt and
/// put in a payload, which the scanner finds when the frame around it
/// fails its CRC. The verifier is right to drop the later, older-stamped
/// frame as replayed, so the check expects it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReplayModel(std::collections::BTreeMap<(u8, u8, u8), u64>);

impl ReplayModel {
    /// Whether the signed frame `bytes` is newer than its stream's last
    /// (true for an unsigned frame).
    pub fn fresh(&self, bytes: &[u8]) -> bool {
        signature_stamp(bytes)
            .is_none_or(|(stream, ts)| self.0.get(&stream).is_none_or(|&l| ts > l))
    }

    /// Records the signed frame `bytes` as accepted.
    pub fn record(&mut self, bytes: &[u8]) {
        if let Some((stream, ts)) = signature_stamp(bytes) {
            let last = self.0.entry(stream).or_insert(ts);
            *last = (*last).max(ts);
        }
    }

    /// Which of the intact `built` frames, in order, `setup` passes: its
    /// source and signing rules, and with a verifier, a signed frame only
    /// if newer than its stream's last (the frames before it included).
    pub fn expect(&self, setup: &RxSetup, built: &[BuiltFrame]) -> Vec<bool> {
        let mut model = self.clone();
        built
            .iter()
            .map(|f| {
                let pass = setup.passes(f.signed, (f.header.system_id, f.header.component_id))
                    && (!setup.signing || model.fresh(&f.bytes));
                if pass && setup.signing {
                    model.record(&f.bytes);
                }
                pass
            })
            .collect()
    }
}

/// A frame built by the project's encoder.
#[derive(Clone, Debug)]
pub struct BuiltFrame {
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// Its header.
    pub header: MavHeader,
    /// Its message.
    pub message: MavMessage,
    /// Signed with [`KEY`].
    pub signed: bool,
}

/// One of [`READ_MESSAGES`] whose payload is read from `b` (a payload that
/// does not decode, an enum out of range, gives the message's default), or
/// (the first byte's high bit) a message of a vehicle hovering
/// ([`hover_telemetry`] at `time_boot_us`), from the autopilot or another
/// sender, signed by `signer` or not.
pub fn build_frame(b: &mut Bytes, signer: &mut Signer, time_boot_us: u64) -> BuiltFrame {
    let pick = b.u8();
    let msgid = READ_MESSAGES[usize::from(pick & 0x7F) % READ_MESSAGES.len()];
    let flags = b.u8();
    // Four systems by four components: 16 signature streams at most, so
    // the replay table (32) never fills and an intact signed frame always
    // passes.
    let header = MavHeader {
        system_id: if flags & 1 != 0 {
            u32::from([AUTOPILOT.0, 2, 42, 255][usize::from(b.u8() % 4)])
        } else {
            u32::from(AUTOPILOT.0)
        },
        component_id: if flags & 2 != 0 {
            [AUTOPILOT.1, 0, 190, 191][usize::from(b.u8() % 4)]
        } else {
            AUTOPILOT.1
        },
        sequence: b.u8(),
    };
    let n = usize::from(b.u8() % 64);
    let payload = b.take(n);
    let message = if pick & 0x80 != 0 {
        let mut hover = hover_telemetry(time_boot_us);
        hover.swap_remove(usize::from(pick & 0x7F) % hover.len())
    } else {
        MavMessage::parse(MavlinkVersion::V2, msgid, payload)
            .ok()
            .or_else(|| MavMessage::default_message_from_id(msgid))
            .unwrap_or_else(|| MavMessage::default_message_from_id(0).expect("HEARTBEAT"))
    };
    let signed = flags & 4 != 0;
    let bytes = if signed {
        encode_signed(signer, header, &message)
    } else {
        encode(header, &message)
    };
    BuiltFrame {
        bytes,
        header,
        message,
        signed,
    }
}

/// What [`check_mavlink_rx`] saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RxCounts {
    /// Datagrams scanned.
    pub datagrams: u64,
    /// Frames accepted.
    pub accepted: u64,
    /// Errors reported (within the per-call cap).
    pub errors: u64,
    /// CRC errors among them.
    pub crc: u64,
    /// Signature drops among them.
    pub signing: u64,
    /// Times the tracker had measurements (each validated).
    pub measurements: u64,
}

/// Receives `data` as `apm fly` does. The first byte's low 3 bits pick the
/// [`RxSetup`]; its high bit the datagrams: raw (a 2-byte length, then
/// that many bytes, until the input ends) or built (1-4 frames of
/// [`build_frame`] each, one bit of the datagram perhaps flipped).
///
/// Checked: at most [`MAX_FRAMES_PER_CALL`] frames and
/// [`MAX_ERRORS_PER_CALL`] errors a datagram; every accepted frame obeys
/// the setup (source, signed); an intact built datagram gives exactly the
/// frames the setup passes, in order, with their headers and messages; with
/// a verifier that refuses unsigned frames, an accepted frame of a built
/// datagram is always byte for byte in the datagram before its bit was
/// flipped (a flipped bit forges nothing); a
/// flipped bit in a built frame's header or payload is a CRC error without
/// signing; the tracker's measurements, whenever it has them, pass
/// [`apm_core::interface::Measurements::validate`].
pub fn check_mavlink_rx(data: &[u8]) -> Result<RxCounts, Violation> {
    let mut b = Bytes::new(data);
    let selector = b.u8();
    let setup = RxSetup::from_byte(selector);
    let built_mode = selector & 0x80 != 0;
    let mut scanner = FrameScanner::with_policy(setup.policy());
    let mut tracker = Tracker::new(Freshness::default());
    let mut signer = Signer::new(SigningKey::new(KEY), 0);
    let t0 = Instant::now();
    let mut counts = RxCounts::default();
    let mut replay = ReplayModel::default();
    let mut built_count = 0u64;
    let mut original = Vec::new();
    let (mut frames, mut errors): (Vec<Frame>, Vec<FrameError>) = (Vec::new(), Vec::new());
    // At most this many datagrams an input (the fuzzer's inputs are short
    // anyway).
    for _ in 0..256 {
        if b.is_empty() {
            break;
        }
        let mut built = Vec::new();
        let mut flipped = None;
        let datagram = if built_mode {
            let n = 1 + usize::from(b.u8() % 4);
            let mut dg = Vec::new();
            for _ in 0..n {
                // 2.5 ms of autopilot time a frame built.
                let f = build_frame(&mut b, &mut signer, 2_500 * built_count);
                built_count += 1;
                dg.extend_from_slice(&f.bytes);
                built.push(f);
            }
            original.clear();
            original.extend_from_slice(&dg);
            let m = b.u8();
            if m & 1 != 0 {
                let at = usize::from(b.u16());
                flipped = Some(flip_bit(&mut dg, at, m >> 1));
            }
            dg
        } else {
            let n = usize::from(b.u16());
            b.take(n).to_vec()
        };
        frames.clear();
        errors.clear();
        scanner.scan_datagram(&datagram, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
        counts.datagrams += 1;
        if frames.len() > MAX_FRAMES_PER_CALL || errors.len() > MAX_ERRORS_PER_CALL {
            return fail(format!(
                "{} frames, {} errors from one datagram: over the caps",
                frames.len(),
                errors.len()
            ));
        }
        for f in &frames {
            let source = (f.header.system_id, f.header.component_id);
            let signed = f.bytes.len() > 2 && f.bytes[0] == 0xFD && f.bytes[2] & 1 != 0;
            if !setup.passes(signed, source) {
                return fail(format!(
                    "{setup:?} accepted a frame from {source:?}, signed {signed}"
                ));
            }
            // A built datagram before its flip holds every frame signed
            // with the key (a payload may carry a whole signed frame the
            // fuzzer learnt, which the scanner finds when the frame around
            // it fails its CRC): any other accepted one was forged by the
            // flip.
            let forged = built_mode && !original.windows(f.bytes.len()).any(|w| w == &f.bytes[..]);
            if setup.signing && !setup.allow_unsigned && forged {
                return fail(format!(
                    "the verifier accepted a frame nobody signed: {:02x?}",
                    f.bytes
                ));
            }
        }
        for e in &errors {
            match e {
                FrameError::Crc { .. } => counts.crc += 1,
                FrameError::Signing { .. } => counts.signing += 1,
                _ => {}
            }
        }
        if built_mode {
            let expected = replay.expect(&setup, &built);
            check_built_datagram(
                &setup, &built, &expected, flipped, &datagram, &frames, &errors,
            )?;
        }
        if setup.signing {
            for f in &frames {
                replay.record(&f.bytes);
            }
        }
        counts.accepted += frames.len() as u64;
        counts.errors += errors.len() as u64;
        for f in &frames {
            let now = t0 + Duration::from_millis(5 * counts.accepted);
            tracker.ingest(&f.header, &f.message, now);
        }
        let now = t0 + Duration::from_millis(5 * counts.accepted);
        if let Some(m) = tracker.measurements(now) {
            if let Err(e) = m.validate() {
                return fail(format!(
                    "the tracker's measurements fail validation ({e:?}): {m:?}"
                ));
            }
            counts.measurements += 1;
        }
    }
    if scanner.counters().frames != counts.accepted {
        return fail(format!(
            "the scanner counted {} frames, {} were delivered",
            scanner.counters().frames,
            counts.accepted
        ));
    }
    Ok(counts)
}

/// The expectations on a built datagram (see [`check_mavlink_rx`]).
fn check_built_datagram(
    setup: &RxSetup,
    built: &[BuiltFrame],
    expected: &[bool],
    flipped: Option<usize>,
    datagram: &[u8],
    frames: &[Frame],
    errors: &[FrameError],
) -> Result<(), Violation> {
    match flipped {
        None => {
            let want: Vec<&BuiltFrame> = built
                .iter()
                .zip(expected)
                .filter_map(|(f, &pass)| pass.then_some(f))
                .collect();
            let same = want.len() == frames.len()
                && want.iter().zip(frames).all(|(w, f)| {
                    w.bytes == f.bytes
                        && w.header == f.header
                        && w.message.message_id() == f.message.message_id()
                });
            if !same {
                return fail(format!(
                    "{setup:?}: {} intact frames should pass, {} did; errors {errors:?}",
                    want.len(),
                    frames.len()
                ));
            }
            if errors.iter().any(|e| {
                matches!(
                    e,
                    FrameError::Crc { .. }
                        | FrameError::Truncated { .. }
                        | FrameError::UnknownMessage(_)
                )
            }) {
                return fail(format!("intact frames reported {errors:?}"));
            }
        }
        Some(at) => {
            // Which frame the flip is in, and where in it.
            let mut start = 0;
            for f in built {
                let end = start + f.bytes.len();
                if (start..end).contains(&at) {
                    let i = at - start;
                    // The CRC covers bytes 1 .. body end, checked before
                    // the policy; the framing bytes (length, flags) move
                    // the frame itself, a message id may become unknown.
                    let body_end = 10 + usize::from(f.bytes[1]);
                    if (3..body_end + 2).contains(&i) {
                        if frames.iter().any(|x| x.bytes == datagram[start..end]) {
                            return fail(format!("a frame with byte {i} flipped was accepted"));
                        }
                        let msgid = (7..10).contains(&i);
                        if !errors.iter().any(|e| {
                            matches!(e, FrameError::Crc { .. })
                                || (msgid && matches!(e, FrameError::UnknownMessage(_)))
                        }) {
                            return fail(format!(
                                "byte {i} of a frame flipped and no CRC error: {errors:?}"
                            ));
                        }
                    }
                    // A flip in the signature (past the CRC) of a frame the
                    // verifier checks.
                    let verified = setup.signing
                        && f.signed
                        && setup.passes(true, (f.header.system_id, f.header.component_id));
                    if verified && i >= body_end + 2 {
                        let bad = errors.iter().any(|e| {
                            matches!(
                                e,
                                FrameError::Signing {
                                    reason: Reject::BadSignature | Reject::Replayed,
                                    ..
                                }
                            )
                        });
                        if !bad {
                            return fail(format!(
                                "signature byte {i} flipped and no signing error: {errors:?}"
                            ));
                        }
                    }
                }
                start = end;
            }
        }
    }
    Ok(())
}

// -------------------------------------------------------------- Dynamixel

/// A packet built by [`packet::encode_status`] (or [`packet::encode`]),
/// and what [`Decoder::next_status`] must make of it intact.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BuiltStatus {
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// The status it is, or the refusal it must meet.
    pub expect: Result<Status, StatusError>,
}

/// A status packet from `b`: an ID, an error byte (no error, the alert
/// bit, or any), and up to 63 data bytes, often with the header pattern
/// `FF FF FD` that stuffing must escape; now and then an instruction
/// packet (an echo on a half-duplex bus) or a status without an error
/// byte.
pub fn build_status(b: &mut Bytes) -> BuiltStatus {
    let id = b.u8();
    let e = b.u8();
    let error = match e % 4 {
        0 | 1 => 0,
        2 => status_error::ALERT,
        _ => b.u8(),
    };
    let n = usize::from(b.u8() % 64);
    let mut data = b.take(n).to_vec();
    if e & 0x10 != 0 && !data.is_empty() {
        // Plant header patterns.
        let at = usize::from(b.u8()) % data.len();
        let tail = data.split_off(at);
        data.extend_from_slice(&[0xFF, 0xFF, 0xFD, 0xFD]);
        data.extend_from_slice(&tail);
    }
    if e & 0xE0 == 0xE0 {
        let instruction =
            [packet::instruction::READ, packet::instruction::WRITE][usize::from(e & 1)];
        return BuiltStatus {
            bytes: packet::encode(id, instruction, &data),
            expect: Err(StatusError::NotStatus { id, instruction }),
        };
    }
    if e & 0xE0 == 0xC0 {
        return BuiltStatus {
            bytes: packet::encode(id, packet::instruction::STATUS, &[]),
            expect: Err(StatusError::NoErrorByte { id }),
        };
    }
    BuiltStatus {
        bytes: packet::encode_status(id, error, &data),
        expect: if error & !status_error::ALERT != 0 {
            Err(StatusError::Servo { id, error })
        } else {
            Ok(Status { id, error, data })
        },
    }
}

/// What [`check_dynamixel_status`] saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StatusCounts {
    /// Status packets accepted.
    pub accepted: u64,
    /// Servo errors (an error number in the error byte).
    pub servo_errors: u64,
    /// CRC errors.
    pub crc: u64,
    /// Length-field errors.
    pub length: u64,
    /// Packets that were no status, or had no error byte.
    pub other: u64,
}

/// The next status packet's outcome, counted.
fn drain(d: &mut Decoder, counts: &mut StatusCounts) -> Vec<Result<Status, StatusError>> {
    let mut out = Vec::new();
    while let Some(r) = d.next_status() {
        match &r {
            Ok(_) => counts.accepted += 1,
            Err(StatusError::Servo { .. }) => counts.servo_errors += 1,
            Err(StatusError::Packet(PacketError::Crc { .. })) => counts.crc += 1,
            Err(StatusError::Packet(PacketError::Length { .. })) => counts.length += 1,
            Err(_) => counts.other += 1,
        }
        out.push(r);
    }
    out
}

/// Decodes `data` as a servo's replies. The first byte's high bit picks
/// raw bytes (pushed in chunks of 1-256 bytes, the chunk length read
/// first) or built status packets (1-4 of [`build_status`], one bit of
/// one of them perhaps flipped).
///
/// Checked: what waits in the decoder after it answers `None` is shorter
/// than a largest packet (7 + [`MAX_LENGTH`] bytes); every accepted status
/// re-encodes to a packet that decodes to it again; intact built packets
/// decode to exactly their ID, error byte and data (or, with an error
/// number, [`StatusError::Servo`], not a status
/// [`StatusError::NotStatus`], no error byte [`StatusError::NoErrorByte`]);
/// a flipped bit in the ID, the
/// instruction, the parameters or the CRC is a CRC error and the packets
/// after it still decode; one in the header loses the packet alone.
pub fn check_dynamixel_status(data: &[u8]) -> Result<StatusCounts, Violation> {
    let mut b = Bytes::new(data);
    let selector = b.u8();
    let mut d = Decoder::new();
    let mut counts = StatusCounts::default();
    let bound = 7 + usize::from(MAX_LENGTH);
    if selector & 0x80 == 0 {
        let mut got = Vec::new();
        while !b.is_empty() {
            let n = 1 + usize::from(b.u8());
            d.push(b.take(n));
            got.extend(drain(&mut d, &mut counts));
            if d.pending() >= bound {
                return fail(format!("{} bytes wait in the decoder", d.pending()));
            }
        }
        for s in got.into_iter().flatten() {
            let again = packet::encode_status(s.id, s.error, &s.data);
            let mut d2 = Decoder::new();
            d2.push(&again);
            let back = d2.next_status();
            if back.as_ref() != Some(&Ok(s.clone())) {
                return fail(format!("{s:?} re-encoded decodes to {back:?}"));
            }
        }
        return Ok(counts);
    }
    let n = 1 + usize::from(b.u8() % 4);
    let mut built: Vec<BuiltStatus> = (0..n).map(|_| build_status(&mut b)).collect();
    let m = b.u8();
    let flipped = (m & 1 != 0).then(|| {
        let j = usize::from(m >> 1) % built.len();
        let at = flip_bit(&mut built[j].bytes, usize::from(b.u16()), b.u8());
        (j, at)
    });
    for s in &built {
        d.push(&s.bytes);
    }
    let got = drain(&mut d, &mut counts);
    let want_of = |s: &BuiltStatus| s.expect.clone();
    let mut want = Vec::new();
    for (j, s) in built.iter().enumerate() {
        match flipped {
            Some((fj, at)) if fj == j => match at {
                0..=3 => {}
                4 | 7.. => want.push(Err(StatusError::Packet(PacketError::Crc {
                    id: s.bytes[4],
                    received: u16::from_le_bytes([
                        s.bytes[s.bytes.len() - 2],
                        s.bytes[s.bytes.len() - 1],
                    ]),
                    computed: packet::crc16(0, &s.bytes[..s.bytes.len() - 2]),
                }))),
                // The length field: anything but this packet decoded, and
                // nothing expected after it.
                _ => {
                    if got.iter().any(|g| g == &want_of(s)) && built.len() == 1 {
                        return fail(format!(
                            "a status with its length field flipped decoded: {got:?}"
                        ));
                    }
                    return Ok(counts);
                }
            },
            _ => want.push(want_of(s)),
        }
    }
    if got != want {
        return fail(format!(
            "built {built:?} (flip {flipped:?}) decoded to {got:?}, not {want:?}"
        ));
    }
    Ok(counts)
}

// ---------------------------------------------------------------- vehicle

/// A preset's description as TOML (what `toml::to_string` writes).
pub fn preset_toml(v: Vehicle) -> String {
    toml::to_string(&v.description::<f64>()).expect("a preset serialises")
}

/// Values a mutated line may take.
const VALUES: [&str; 16] = [
    "0",
    "-1",
    "1e309",
    "nan",
    "inf",
    "-inf",
    "\"x\"",
    "[]",
    "[1.0, 2.0]",
    "{}",
    "1e-300",
    "true",
    "18446744073709551616",
    "256",
    "0.5",
    "",
];

/// `base` with a few lines edited as `b` says: a value replaced, a line
/// dropped, doubled, cut short, its key misspelt, or bytes inserted.
pub fn mutate_toml(base: &str, b: &mut Bytes) -> String {
    let mut lines: Vec<String> = base.lines().map(str::to_string).collect();
    let edits = 1 + b.u8() % 4;
    for _ in 0..edits {
        if lines.is_empty() {
            lines.push(String::new());
        }
        let i = usize::from(b.u8()) % lines.len();
        match b.u8() % 6 {
            0 => {
                let key = lines[i].split('=').next().unwrap_or("").trim().to_string();
                let v = VALUES[usize::from(b.u8()) % VALUES.len()];
                lines[i] = format!("{key} = {v}");
            }
            1 => {
                lines.remove(i);
            }
            2 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            3 => {
                let cut = usize::from(b.u8()) % (lines[i].len() + 1);
                let cut = (0..=cut)
                    .rev()
                    .find(|&c| lines[i].is_char_boundary(c))
                    .unwrap_or(0);
                lines[i].truncate(cut);
            }
            4 => lines[i] = lines[i].replacen('_', "", 1),
            _ => {
                let n = usize::from(b.u8() % 16);
                let junk = String::from_utf8_lossy(b.take(n)).into_owned();
                lines.insert(i, junk);
            }
        }
    }
    lines.join("\n")
}

/// What [`check_vehicle_toml`] saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VehicleCounts {
    /// Descriptions accepted.
    pub accepted: u64,
    /// Refused as not a description (TOML, keys, types).
    pub parse: u64,
    /// Refused for a figure.
    pub invalid: u64,
}

/// The file name errors must name.
pub const VEHICLE_PATH: &str = "fuzzed-vehicle.toml";

/// Loads `text` as `--vehicle FILE` does. Checked: an accepted description
/// validates and round-trips through TOML to itself; a refusal is
/// [`VehicleArgError::Parse`] or [`VehicleArgError::Invalid`], and its
/// message starts with the file's name.
pub fn check_vehicle_text(text: &str, counts: &mut VehicleCounts) -> Result<(), Violation> {
    let path = Path::new(VEHICLE_PATH);
    match parse_vehicle(text, path) {
        Ok(d) => {
            if let Err(e) = d.validate() {
                return fail(format!("accepted an invalid description ({e}): {d:?}"));
            }
            let again = toml::to_string(&d).map_err(|e| Violation(e.to_string()))?;
            match parse_vehicle(&again, path) {
                Ok(d2) if d2 == d => {}
                other => return fail(format!("{d:?} round-trips to {other:?}")),
            }
            counts.accepted += 1;
        }
        Err(e) => {
            let message = e.to_string();
            // `FILE: ` or `FILE:LINE:COLUMN: `.
            let after = message.strip_prefix(VEHICLE_PATH).unwrap_or("");
            let located = after.starts_with(": ")
                || after
                    .strip_prefix(':')
                    .and_then(|r| r.split_once(": "))
                    .is_some_and(|(at, _)| {
                        at.split(':').count() == 2
                            && at
                                .split(':')
                                .all(|n| n.parse::<usize>().is_ok_and(|n| n > 0))
                    });
            if !located {
                return fail(format!("the error names no file: {message}"));
            }
            match e {
                VehicleArgError::Parse { .. } => counts.parse += 1,
                VehicleArgError::Invalid { .. } => counts.invalid += 1,
                e @ VehicleArgError::Unknown { .. } => {
                    return fail(format!("text gave a file error: {e}"))
                }
            }
        }
    }
    Ok(())
}

/// The first byte's high bit picks the text: the rest as UTF-8 (input
/// that is not UTF-8 is skipped: the loader takes `&str`), or a preset's
/// TOML (low bits) mutated by [`mutate_toml`]; both through
/// [`check_vehicle_text`].
pub fn check_vehicle_toml(data: &[u8]) -> Result<VehicleCounts, Violation> {
    let mut counts = VehicleCounts::default();
    let Some((&selector, rest)) = data.split_first() else {
        return Ok(counts);
    };
    if selector & 0x80 == 0 {
        if let Ok(text) = std::str::from_utf8(rest) {
            check_vehicle_text(text, &mut counts)?;
        }
    } else {
        let v = Vehicle::ALL[usize::from(selector & 0x7F) % Vehicle::ALL.len()];
        let text = mutate_toml(&preset_toml(v), &mut Bytes::new(rest));
        check_vehicle_text(&text, &mut counts)?;
    }
    Ok(counts)
}

// ------------------------------------------------------------------- tlog

/// What [`check_tlog`] saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TlogCounts {
    /// Logs read whole.
    pub whole: u64,
    /// Entries read.
    pub entries: u64,
    /// Logs cut short or garbled.
    pub refused: u64,
}

/// The invariants of any bytes: [`read_tlog`] and [`read_tlog_until_cut`]
/// agree; the entries read are the log's first bytes again (time stamp
/// then frame), up to where the error says the bad entry starts; the
/// error names the entry after the last one kept; each entry kept took at
/// least 16 input bytes (memory bounded by the input).
fn check_tlog_bytes(bytes: &[u8], counts: &mut TlogCounts) -> Result<Option<TlogError>, Violation> {
    let (entries, cut) = read_tlog_until_cut(bytes);
    let strict = read_tlog(bytes);
    match (&strict, cut) {
        (Ok(all), None) if all.len() == entries.len() => {}
        (Err(e), Some(c)) if *e == c => {}
        _ => {
            return fail(format!(
                "read_tlog {:?} and read_tlog_until_cut {cut:?} disagree",
                strict.as_ref().map(Vec::len)
            ))
        }
    }
    let mut again = Vec::with_capacity(bytes.len());
    for (t, f) in &entries {
        again.extend_from_slice(&t.to_be_bytes());
        again.extend_from_slice(&f.bytes);
    }
    let end = match cut {
        None => bytes.len(),
        Some(
            TlogError::Truncated { entry, offset, .. }
            | TlogError::NoFrame { entry, offset, .. }
            | TlogError::Frame { entry, offset, .. },
        ) => {
            if entry != entries.len() {
                return fail(format!("{cut:?} after {} entries", entries.len()));
            }
            offset
        }
    };
    if end > bytes.len() || again[..] != bytes[..end] {
        return fail(format!(
            "the {} entries read are not the log's first {end} bytes",
            entries.len()
        ));
    }
    if entries.len() * 16 > bytes.len() {
        return fail(format!(
            "{} entries from {} bytes",
            entries.len(),
            bytes.len()
        ));
    }
    counts.entries += entries.len() as u64;
    match cut {
        None => counts.whole += 1,
        Some(_) => counts.refused += 1,
    }
    Ok(cut)
}

/// Reads `data` as a `.tlog`. The first byte's high bit picks the log: the
/// rest of the bytes, or a log of 1-8 entries written by [`TlogWriter`]
/// (frames of [`build_frame`], time stamps from the bytes), then cut at a
/// byte, or one bit flipped, or left whole. Checked: the invariants of
/// any bytes (`check_tlog_bytes`); a whole written log reads back whole
/// with every time stamp and frame; one cut inside entry `k` keeps the `k`
/// entries before it and says [`TlogError::Truncated`] at entry `k`; a
/// flipped time-stamp bit reads whole with that one stamp changed.
pub fn check_tlog(data: &[u8]) -> Result<TlogCounts, Violation> {
    let mut counts = TlogCounts::default();
    let mut b = Bytes::new(data);
    let selector = b.u8();
    if selector & 0x80 == 0 {
        check_tlog_bytes(&data[data.len().min(1)..], &mut counts)?;
        return Ok(counts);
    }
    let mut signer = Signer::new(SigningKey::new(KEY), 0);
    let mut w = TlogWriter::new(Vec::new());
    let mut written = Vec::new();
    let mut starts = Vec::new();
    let n = 1 + usize::from(b.u8() % 8);
    let mut at = 0;
    for _ in 0..n {
        let t = (u64::from(b.u16()) << 32) | u64::from(b.u16());
        let f = build_frame(&mut b, &mut signer, t);
        w.write(t, &f.bytes)
            .map_err(|e| Violation(format!("write: {e}")))?;
        starts.push(at);
        at += 8 + f.bytes.len();
        written.push((t, f));
    }
    let mut log = w.into_inner();
    let op = b.u8();
    let pos = usize::from(b.u16()) % log.len();
    let entry_of = |p: usize| starts.iter().rposition(|&s| s <= p).unwrap_or(0);
    match op % 3 {
        0 => {
            let cut = check_tlog_bytes(&log, &mut counts)?;
            let (entries, _) = read_tlog_until_cut(&log);
            let same = cut.is_none()
                && entries.len() == written.len()
                && entries
                    .iter()
                    .zip(&written)
                    .all(|((t, f), (wt, wf))| t == wt && f.bytes == wf.bytes);
            if !same {
                return fail(format!("a whole log read back as {cut:?}"));
            }
        }
        1 => {
            log.truncate(pos);
            let cut = check_tlog_bytes(&log, &mut counts)?;
            let k = entry_of(pos);
            let cut_inside = pos > starts[k];
            match cut {
                Some(TlogError::Truncated { entry, .. }) if cut_inside && entry == k => {}
                // Cut between entries: a whole, shorter log.
                None if !cut_inside => {}
                other => {
                    return fail(format!(
                        "a log cut at byte {pos} (entry {k}) read as {other:?}"
                    ))
                }
            }
        }
        _ => {
            let i = flip_bit(&mut log, pos, op >> 2);
            let cut = check_tlog_bytes(&log, &mut counts)?;
            let k = entry_of(i);
            if i - starts[k] < 8 {
                let (entries, _) = read_tlog_until_cut(&log);
                let stamp_changed = cut.is_none()
                    && entries.len() == written.len()
                    && entries[k].0 != written[k].0
                    && entries
                        .iter()
                        .zip(&written)
                        .filter(|((t, _), (wt, _))| t != wt)
                        .count()
                        == 1;
                if !stamp_changed {
                    return fail(format!(
                        "time-stamp bit flipped at byte {i}: read as {cut:?}"
                    ));
                }
            }
        }
    }
    Ok(counts)
}

// ------------------------------------------------------------------ seeds

/// A seed input of a target: real, valid inputs made by the project's own
/// encoders and writers, and the inputs of bugs found (regressions).
#[derive(Clone, Debug)]
pub struct Seed {
    /// The fuzz target (`fuzz/seeds/<target>/`).
    pub target: &'static str,
    /// The file's name.
    pub name: &'static str,
    /// Its bytes.
    pub bytes: Vec<u8>,
}

/// Telemetry of an emulated vehicle hovering at 1 m: HEARTBEAT, then
/// ATTITUDE_QUATERNION, LOCAL_POSITION_NED and HIGHRES_IMU
/// ([`apm_adapters::mavlink::vehicle`]).
pub fn hover_telemetry(time_boot_us: u64) -> Vec<MavMessage> {
    use apm_adapters::mavlink::vehicle::{heartbeat, telemetry};
    use apm_core::interface::Measurements;
    use nalgebra::Vector3;
    let m = Measurements::<f64>::at_rest(Vector3::new(0.0, 0.0, 1.0), 9.81);
    let mut out = vec![heartbeat(true, true)];
    out.extend(telemetry(time_boot_us, &m));
    out
}

/// A raw-mode MAVLink input (selector `setup`, high bit clear): each
/// datagram with its 2-byte length.
pub fn raw_datagrams(setup: u8, datagrams: &[Vec<u8>]) -> Vec<u8> {
    let mut out = vec![setup & 0x7F];
    for d in datagrams {
        out.extend_from_slice(&(d.len() as u16).to_le_bytes());
        out.extend_from_slice(d);
    }
    out
}

/// The signature time of the signed seeds: 2026-12-24 00:00 UTC, in 10 µs
/// units since 2015-01-01.
pub const SEED_SIGNING_TIME: u64 = 378_000_000 * 100_000;

/// The seeds of the four parser targets.
pub fn seeds() -> Vec<Seed> {
    let autopilot = MavHeader {
        system_id: u32::from(AUTOPILOT.0),
        component_id: AUTOPILOT.1,
        sequence: 0,
    };
    let mut signer = Signer::new(SigningKey::new(KEY), 0);
    let mut plain = Vec::new();
    let mut signed = Vec::new();
    for (k, t) in [10_000u64, 20_000, 30_000].iter().enumerate() {
        let (mut p, mut s) = (Vec::new(), Vec::new());
        for (i, m) in hover_telemetry(*t).iter().enumerate() {
            let h = MavHeader {
                sequence: (4 * k + i) as u8,
                ..autopilot
            };
            p.extend(encode(h, m));
            // Signed at a fixed time (2026-12-24): the seed is the same
            // bytes every time it is made.
            s.extend(encode_signed_at(&mut signer, h, m, SEED_SIGNING_TIME));
        }
        plain.push(p);
        signed.push(s);
    }
    let mut log = TlogWriter::new(Vec::new());
    let mut t_us = 1_766_534_400_000_000u64; // 2025-12-24 UTC
    for d in &plain {
        let mut scanner = FrameScanner::new();
        let mut frames = Vec::new();
        let _errors = scanner.push_datagram(d, &mut frames);
        for f in frames {
            log.write(t_us, &f.bytes).expect("a Vec takes it");
            t_us += 2_500;
        }
    }
    let log = log.into_inner();
    let mut tlog_raw = vec![0x00];
    tlog_raw.extend_from_slice(&log);
    let mut dxl = vec![0x00, 0xFF];
    // The e-manual's PING and READ statuses, and one whose data needs
    // stuffing.
    dxl.extend(packet::encode_status(1, 0, &[0x06, 0x04, 0x26]));
    dxl.extend(packet::encode_status(1, 0, &166u32.to_le_bytes()));
    dxl.extend(packet::encode_status(
        2,
        status_error::ALERT,
        &[0xFF, 0xFF, 0xFD, 0x00],
    ));
    dxl.extend(packet::encode_status(3, status_error::DATA_LIMIT, &[]));
    let mut presets = Vec::new();
    for (v, name) in [(Vehicle::Paper, "paper"), (Vehicle::Px4Sih, "px4_sih")] {
        let mut text = vec![0x00];
        text.extend_from_slice(preset_toml(v).as_bytes());
        presets.push(Seed {
            target: "vehicle_toml",
            name,
            bytes: text,
        });
    }
    let mut out = vec![
        Seed {
            target: "mavlink_rx",
            name: "unsigned_hover",
            bytes: raw_datagrams(0b100, &plain),
        },
        Seed {
            target: "mavlink_rx",
            name: "signed_hover",
            bytes: raw_datagrams(0b101, &signed),
        },
        Seed {
            target: "mavlink_rx",
            name: "built_signed",
            bytes: vec![
                0x85, 3, 1, 4, 0, 0, 0, 1, 5, 4, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0,
            ],
        },
        Seed {
            target: "dynamixel_status",
            name: "manual_statuses",
            bytes: dxl,
        },
        Seed {
            target: "dynamixel_status",
            name: "built_stuffed",
            bytes: vec![
                0x80, 2, 1, 0x10, 8, 0xFF, 0xFF, 0xFD, 0, 1, 2, 3, 4, 2, 5, 0, 0, 0,
            ],
        },
        Seed {
            target: "vehicle_toml",
            name: "paper_mutated",
            bytes: vec![0x80, 2, 0, 0, 3, 1, 2, 5],
        },
        Seed {
            target: "tlog_read",
            name: "written_hover",
            bytes: tlog_raw,
        },
        Seed {
            target: "tlog_read",
            name: "built_cut",
            bytes: vec![
                0x80, 3, 0, 0, 1, 0, 1, 4, 0, 0, 0, 4, 1, 0, 0, 2, 0, 0, 0, 1, 40, 0,
            ],
        },
    ];
    out.extend(presets);
    out
}
