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
    /// Bytes between frames that started none.
    pub bytes_skipped: u64,
}

impl LinkCounters {
    /// Frames refused for any reason.
    pub fn rejected(&self) -> u64 {
        self.crc_errors + self.unknown_messages + self.malformed
    }
}

/// Finds frames in a byte stream (serial) or in datagrams (UDP).
#[derive(Debug, Default)]
pub struct FrameScanner {
    buffer: Vec<u8>,
    start: usize,
    counters: LinkCounters,
}

impl FrameScanner {
    /// An empty scanner.
    pub fn new() -> Self {
        Self::default()
    }

    /// What it has seen so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// Appends bytes of a stream (a frame may continue in the next call).
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start == self.buffer.len() {
            self.buffer.clear();
            self.start = 0;
        }
        self.buffer.extend_from_slice(bytes);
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
            system_id: frame[5],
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
            system_id: frame[3],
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
}
