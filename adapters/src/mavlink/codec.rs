//! MAVLink framing with every failure counted: the `mavlink` crate's own
//! readers drop a frame whose CRC fails without a trace, so the link scans
//! bytes itself and uses the crate only for the dialect (payload layouts,
//! CRC_EXTRA bytes) and for serialising.
//!
//! A frame is, after its start byte (0xFD for MAVLink 2, 0xFE for 1), a
//! header, the payload, and a CRC-16/MCRF4XX over header and payload plus
//! the message's CRC_EXTRA (<https://mavlink.io/en/guide/serialization.html>).
//! A failed CRC resynchronises one byte further; an unknown message id (its
//! CRC_EXTRA is unknown, so its CRC cannot be checked) is skipped whole.
//!
//! After the CRC, and before the payload is decoded, a frame passes the
//! scanner's [`RxPolicy`]: the source filter (only the configured system
//! and component) and then the signature check
//! ([`super::signing::Verifier`]). The cheap checks come first, so that a
//! flood of foreign frames costs no hash and no decoding. Frames dropped
//! there are counted and reported as [`FrameError::Foreign`] and
//! [`FrameError::Signing`].

use super::signing::{Reject, SigningCounters, Verifier};
use ::mavlink::dialects::common::MavMessage;
use ::mavlink::{calculate_crc, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

/// Start byte of a MAVLink 2 frame.
const STX_V2: u8 = 0xFD;
/// Start byte of a MAVLink 1 frame.
const STX_V1: u8 = 0xFE;
/// MAVLink 2 header after the start byte: len, incompat, compat, seq,
/// sysid, compid, msgid (3).
const V2_HEADER: usize = 9;
/// MAVLink 1 header after the start byte: len, seq, sysid, compid, msgid.
const V1_HEADER: usize = 5;
/// Signature length of a signed MAVLink 2 frame.
const SIGNATURE: usize = 13;
/// Incompatibility flag: the frame is signed.
const IFLAG_SIGNED: u8 = 0x01;

/// One decoded frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Protocol version it came in.
    pub version: MavlinkVersion,
    /// Sender and sequence.
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
    /// The frame's bytes as received (for the telemetry log).
    pub bytes: Vec<u8>,
}

/// What was wrong with bytes that did not make a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The CRC does not match.
    #[error("CRC mismatch in message {msgid}: got {got:#06x}, computed {computed:#06x}")]
    Crc {
        /// Message id of the header.
        msgid: u32,
        /// CRC in the frame.
        got: u16,
        /// CRC over its bytes.
        computed: u16,
    },
    /// The dialect has no message with this id.
    #[error("unknown message id {0}")]
    UnknownMessage(u32),
    /// The payload does not decode (e.g. an enum value out of range).
    #[error("message {msgid} does not decode: {reason}")]
    Payload {
        /// Message id.
        msgid: u32,
        /// The parser's reason.
        reason: &'static str,
    },
    /// A datagram ended inside a frame.
    #[error("datagram ends {missing} bytes short of a frame")]
    Truncated {
        /// Bytes missing.
        missing: usize,
    },
    /// From a system or component other than the one configured
    /// ([`RxPolicy::source`]).
    #[error("frame from system {system}, component {component}: not the configured source")]
    Foreign {
        /// Its system id.
        system: u8,
        /// Its component id.
        component: u8,
    },
    /// Dropped by the signature check.
    #[error("frame from system {system}, component {component} dropped: {reason}")]
    Signing {
        /// Its system id.
        system: u8,
        /// Its component id.
        component: u8,
        /// Why.
        reason: Reject,
    },
}

/// Running counts of what the scanner saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames decoded.
    pub frames: u64,
    /// Frames whose CRC failed.
    pub crc_errors: u64,
    /// Frames of unknown message ids.
    pub unknown_messages: u64,
    /// Frames whose payload did not decode, or cut short.
    pub malformed: u64,
    /// Bytes between frames that started none (junk).
    pub bytes_skipped: u64,
    /// Frames from a source other than the configured one.
    pub foreign: u64,
    /// Good frames dropped because a receive call already held its
    /// maximum ([`MAX_FRAMES_PER_CALL`]).
    pub overflow: u64,
    /// What the signature check accepted and dropped (all zero without a
    /// key).
    pub signing: SigningCounters,
}

impl LinkCounters {
    /// Frames refused for any reason.
    pub fn rejected(&self) -> u64 {
        self.crc_errors
            + self.unknown_messages
            + self.malformed
            + self.foreign
            + self.overflow
            + self.signing.dropped()
    }
}

/// Most frames one receive call delivers; further good frames of the same
/// call are dropped and counted ([`LinkCounters::overflow`]). A flood then
/// costs at most this many [`Frame`]s of memory, whatever its rate.
pub const MAX_FRAMES_PER_CALL: usize = 256;

/// What the scanner lets through after the CRC.
#[derive(Clone, Debug, Default)]
pub struct RxPolicy {
    /// Only frames from this (system id, component id); `None`: any.
    pub source: Option<(u8, u8)>,
    /// The signature check; `None`: no signing.
    pub verifier: Option<Verifier>,
}

/// Finds frames in a byte stream (serial) or in datagrams (UDP).
#[derive(Debug, Default)]
pub struct FrameScanner {
    buffer: Vec<u8>,
    start: usize,
    counters: LinkCounters,
    policy: RxPolicy,
}

impl FrameScanner {
    /// An empty scanner.
    pub fn new() -> Self {
        Self::default()
    }

    /// A scanner that applies `policy` to every frame.
    pub fn with_policy(policy: RxPolicy) -> Self {
        Self {
            policy,
            ..Self::default()
        }
    }

    /// Replaces the policy (the replay table starts afresh with a new
    /// verifier).
    pub fn set_policy(&mut self, policy: RxPolicy) {
        self.policy = policy;
    }

    /// The policy, to change in place.
    pub fn policy_mut(&mut self) -> &mut RxPolicy {
        &mut self.policy
    }

    /// What it has seen so far.
    pub fn counters(&self) -> LinkCounters {
        let mut c = self.counters;
        if let Some(v) = &self.policy.verifier {
            c.signing = v.counters();
        }
        c
    }

    /// Appends bytes of a stream (a frame may continue in the next call).
    /// What was consumed is dropped first, so the buffer holds at most one
    /// partial frame (280 bytes) besides `bytes`.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            self.buffer.drain(..self.start);
            self.start = 0;
        }
        self.buffer.extend_from_slice(bytes);
    }

    /// [`Self::push_datagram`] into caller-owned vectors: frames go to
    /// `frames` until it holds [`MAX_FRAMES_PER_CALL`] (the rest are
    /// counted as overflow), errors to `errors` until it holds
    /// `max_errors` (the rest are counted only).
    pub fn scan_datagram(
        &mut self,
        datagram: &[u8],
        frames: &mut Vec<Frame>,
        errors: &mut Vec<FrameError>,
        max_errors: usize,
    ) {
        self.buffer.clear();
        self.start = 0;
        self.buffer.extend_from_slice(datagram);
        self.scan_into(frames, errors, max_errors);
        if let Some(missing) = self.pending_missing() {
            self.counters.malformed += 1;
            if errors.len() < max_errors {
                errors.push(FrameError::Truncated { missing });
            }
        }
        self.buffer.clear();
        self.start = 0;
    }

    /// Every frame and error in the buffer, within the caps.
    pub fn scan_into(
        &mut self,
        frames: &mut Vec<Frame>,
        errors: &mut Vec<FrameError>,
        max_errors: usize,
    ) {
        while let Some(r) = self.next_frame() {
            match r {
                Ok(f) if frames.len() < MAX_FRAMES_PER_CALL => frames.push(f),
                Ok(_) => {
                    self.counters.frames -= 1;
                    self.counters.overflow += 1;
                }
                Err(e) if errors.len() < max_errors => errors.push(e),
                Err(_) => {}
            }
        }
    }

    /// Decodes every frame of one datagram (which holds whole frames only)
    /// into `out`, returning the errors met; anything left of a previous
    /// stream is dropped first.
    pub fn push_datagram(&mut self, datagram: &[u8], out: &mut Vec<Frame>) -> Vec<FrameError> {
        self.buffer.clear();
        self.start = 0;
        self.buffer.extend_from_slice(datagram);
        let mut errors = Vec::new();
        while let Some(r) = self.next_frame() {
            match r {
                Ok(f) => out.push(f),
                Err(e) => errors.push(e),
            }
        }
        if let Some(missing) = self.pending_missing() {
            self.counters.malformed += 1;
            errors.push(FrameError::Truncated { missing });
        }
        self.buffer.clear();
        self.start = 0;
        errors
    }

    /// Bytes still missing for the frame that starts the buffer, if it
    /// starts one.
    fn pending_missing(&self) -> Option<usize> {
        let b = &self.buffer[self.start..];
        let need = frame_len(b)?;
        (need > b.len()).then(|| need - b.len())
    }

    /// The next frame or failure in the buffer; `None` when it needs more
    /// bytes.
    pub fn next_frame(&mut self) -> Option<Result<Frame, FrameError>> {
        let b = &self.buffer[self.start..];
        let Some(off) = b.iter().position(|&c| c == STX_V2 || c == STX_V1) else {
            self.counters.bytes_skipped += b.len() as u64;
            self.start = self.buffer.len();
            return None;
        };
        self.counters.bytes_skipped += off as u64;
        self.start += off;
        let b = &self.buffer[self.start..];
        let need = frame_len(b)?;
        if b.len() < need {
            return None;
        }
        let frame = &b[..need];
        let (version, header, msgid, payload, body_end) = split(frame);
        // The header's bytes: the crate's `MavHeader` holds a u32 system
        // id (its 32-bit extension), a frame of this codec one byte.
        let (system, component) = (
            frame[if version == MavlinkVersion::V2 { 5 } else { 3 }],
            header.component_id,
        );
        let Some(extra) = crc_extra(msgid) else {
            self.counters.unknown_messages += 1;
            self.start += need;
            return Some(Err(FrameError::UnknownMessage(msgid)));
        };
        let computed = calculate_crc(&frame[1..body_end], extra);
        let got = u16::from_le_bytes([frame[body_end], frame[body_end + 1]]);
        if computed != got {
            self.counters.crc_errors += 1;
            // Resynchronise on the next start byte.
            self.start += 1;
            return Some(Err(FrameError::Crc {
                msgid,
                got,
                computed,
            }));
        }
        self.start += need;
        if let Some(src) = self.policy.source {
            if (system, component) != src {
                self.counters.foreign += 1;
                return Some(Err(FrameError::Foreign { system, component }));
            }
        }
        if let Some(v) = &mut self.policy.verifier {
            if let Err(reason) = v.verify(frame) {
                return Some(Err(FrameError::Signing {
                    system,
                    component,
                    reason,
                }));
            }
        }
        Some(match MavMessage::parse(version, msgid, payload) {
            Ok(message) => {
                self.counters.frames += 1;
                Ok(Frame {
                    version,
                    header,
                    message,
                    bytes: frame.to_vec(),
                })
            }
            Err(e) => {
                self.counters.malformed += 1;
                Err(FrameError::Payload {
                    msgid,
                    reason: match e {
                        ::mavlink::error::ParserError::InvalidEnum { .. } => "enum out of range",
                        ::mavlink::error::ParserError::UnknownMessage { .. } => "unknown message",
                        _ => "bad payload",
                    },
                })
            }
        })
    }
}

/// Length of the frame starting `b` (which starts with a start byte), or
/// `None` if its header is not complete yet.
fn frame_len(b: &[u8]) -> Option<usize> {
    match *b.first()? {
        STX_V2 => {
            let len = *b.get(1)? as usize;
            let flags = *b.get(2)?;
            let sig = if flags & IFLAG_SIGNED != 0 {
                SIGNATURE
            } else {
                0
            };
            Some(1 + V2_HEADER + len + 2 + sig)
        }
        _ => Some(1 + V1_HEADER + *b.get(1)? as usize + 2),
    }
}

/// Version, header, message id, payload and end of the CRC'd body of a
/// complete frame.
fn split(frame: &[u8]) -> (MavlinkVersion, MavHeader, u32, &[u8], usize) {
    let len = frame[1] as usize;
    if frame[0] == STX_V2 {
        let header = MavHeader {
            sequence: frame[4],
            system_id: u32::from(frame[5]),
            component_id: frame[6],
        };
        let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        let end = 1 + V2_HEADER + len;
        (
            MavlinkVersion::V2,
            header,
            msgid,
            &frame[1 + V2_HEADER..end],
            end,
        )
    } else {
        let header = MavHeader {
            sequence: frame[2],
            system_id: u32::from(frame[3]),
            component_id: frame[4],
        };
        let msgid = frame[5] as u32;
        let end = 1 + V1_HEADER + len;
        (
            MavlinkVersion::V1,
            header,
            msgid,
            &frame[1 + V1_HEADER..end],
            end,
        )
    }
}

/// CRC_EXTRA of a message of the common dialect (`None` if unknown).
fn crc_extra(msgid: u32) -> Option<u8> {
    MavMessage::default_message_from_id(msgid).map(|_| MavMessage::extra_crc(msgid))
}

/// Serialises `message` as one MAVLink 2 frame.
pub fn encode(header: MavHeader, message: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, message);
    raw.raw_bytes().to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::common::{
        MavAutopilot, MavModeFlag, MavState, MavType, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA,
    };

    fn header(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        }
    }

    fn attitude(t: u32) -> MavMessage {
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: t,
            q1: 1.0,
            q2: 0.0,
            q3: 0.0,
            q4: 0.0,
            rollspeed: 0.1,
            pitchspeed: -0.2,
            yawspeed: 0.3,
        })
    }

    #[test]
    fn decodes_what_it_encodes_across_stream_chunks() {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let mut bytes = vec![0x00, 0x42]; // line noise before the first frame
        bytes.extend(encode(header(7), &hb));
        bytes.extend(encode(header(8), &attitude(1234)));
        let mut s = FrameScanner::new();
        let mut got = Vec::new();
        // Byte by byte, as a serial port may deliver them.
        for b in &bytes {
            s.push(std::slice::from_ref(b));
            while let Some(r) = s.next_frame() {
                got.push(r.unwrap());
            }
        }
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].header.sequence, 7);
        assert!(matches!(got[0].message, MavMessage::HEARTBEAT(_)));
        match &got[1].message {
            MavMessage::ATTITUDE_QUATERNION(a) => {
                assert_eq!(a.time_boot_ms, 1234);
                assert_eq!(a.pitchspeed, -0.2);
            }
            m => panic!("{m:?}"),
        }
        assert_eq!(s.counters().bytes_skipped, 2);
        assert_eq!(s.counters().frames, 2);
    }

    #[test]
    fn crc_errors_unknown_ids_and_truncation_are_counted_not_delivered() {
        let good = encode(header(1), &attitude(10));
        let mut bad = good.clone();
        let n = bad.len();
        bad[12] ^= 0x5A; // a payload byte
        let mut s = FrameScanner::new();
        let mut out = Vec::new();
        let errs = s.push_datagram(&bad, &mut out);
        assert!(out.is_empty());
        assert!(
            matches!(errs[0], FrameError::Crc { msgid: 31, .. }),
            "{errs:?}"
        );
        assert_eq!(s.counters().crc_errors, 1);
        // Truncated datagram.
        let errs = s.push_datagram(&good[..n - 3], &mut out);
        assert!(out.is_empty());
        assert_eq!(errs, vec![FrameError::Truncated { missing: 3 }]);
        // Unknown id 0xABCDE: skipped whole, the good frame after it decodes.
        let mut unknown = good.clone();
        unknown[7] = 0xDE;
        unknown[8] = 0xBC;
        unknown[9] = 0x0A;
        let mut dg = unknown;
        dg.extend(&good);
        let errs = s.push_datagram(&dg, &mut out);
        assert_eq!(errs, vec![FrameError::UnknownMessage(0x0ABCDE)]);
        assert_eq!(out.len(), 1);
        let c = s.counters();
        assert_eq!(
            (c.crc_errors, c.malformed, c.unknown_messages, c.frames),
            (1, 1, 1, 1)
        );
        assert_eq!(c.rejected(), 3);
    }

    #[test]
    fn a_stream_keeps_at_most_one_partial_frame_buffered() {
        let good = encode(header(1), &attitude(10));
        let mut s = FrameScanner::new();
        let mut n = 0;
        // Each push ends inside a frame: the consumed bytes before it go.
        for _ in 0..1000 {
            s.push(&good[..good.len() - 5]);
            s.push(&[]);
            while s.next_frame().is_some() {}
            s.push(&good[good.len() - 5..]);
            while let Some(r) = s.next_frame() {
                r.unwrap();
                n += 1;
            }
            assert!(s.buffer.len() <= good.len(), "{}", s.buffer.len());
        }
        assert_eq!(n, 1000);
    }

    #[test]
    fn the_policy_drops_foreign_and_unsigned_frames_before_decoding() {
        use crate::mavlink::signing::{SigningKey, Verifier};
        let mut s = FrameScanner::with_policy(RxPolicy {
            source: Some((1, 1)),
            verifier: Some(Verifier::new(SigningKey::new([3; 32]), false)),
        });
        let foreign = encode(
            MavHeader {
                system_id: 2,
                ..header(0)
            },
            &attitude(1),
        );
        let ours_unsigned = encode(header(1), &attitude(2));
        let mut dg = foreign.clone();
        dg.extend(&ours_unsigned);
        let (mut out, mut errs) = (Vec::new(), Vec::new());
        s.scan_datagram(&dg, &mut out, &mut errs, 1);
        assert!(out.is_empty());
        // One error kept (the cap), both counted.
        assert_eq!(
            errs,
            vec![FrameError::Foreign {
                system: 2,
                component: 1
            }]
        );
        let c = s.counters();
        assert_eq!((c.foreign, c.signing.unsigned, c.frames), (1, 1, 0));
        assert_eq!(c.rejected(), 2);
    }

    #[test]
    fn frames_past_the_per_call_cap_are_counted_as_overflow() {
        let good = encode(header(1), &attitude(10));
        let dg: Vec<u8> = good
            .iter()
            .copied()
            .cycle()
            .take((MAX_FRAMES_PER_CALL + 10) * good.len())
            .collect();
        let mut s = FrameScanner::new();
        let (mut out, mut errs) = (Vec::new(), Vec::new());
        s.scan_datagram(&dg, &mut out, &mut errs, 8);
        assert_eq!(out.len(), MAX_FRAMES_PER_CALL);
        let c = s.counters();
        assert_eq!((c.frames, c.overflow), (MAX_FRAMES_PER_CALL as u64, 10));
    }
}
