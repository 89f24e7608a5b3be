//! The Protocol 2.0 packet layer, written from the ROBOTIS e-manual
//! ("DYNAMIXEL Protocol 2.0"): framing, CRC-16 and byte stuffing, for both
//! instruction and status packets.
//!
//! ```text
//! FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM … | CRC_L CRC_H
//! ```
//!
//! `LEN` counts the bytes after itself (instruction, stuffed parameters,
//! CRC). A status packet is an instruction packet whose instruction is
//! `0x55` and whose first parameter is the error byte. Wherever `FF FF FD`
//! appears from the instruction onwards, a `FD` is inserted after it, so the
//! header cannot occur inside a packet; the CRC is computed over the stuffed
//! packet, header included.
//!
//! [`ArmBus`](super::ArmBus) sends and receives through the `dynamixel2`
//! crate; this module is the independent implementation the emulated servos
//! answer with, so the two check each other over the wire.

use thiserror::Error;

/// The header every packet starts with (the fourth byte is reserved, 0).
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Broadcast ID: every servo executes, none answers (except PING, SYNC_READ
/// and BULK_READ, which are answered in turn).
pub const BROADCAST_ID: u8 = 0xFE;
/// Largest `LEN` accepted when decoding; longer frames are garbage here.
pub const MAX_LENGTH: u16 = 1024;

/// Instruction codes (e-manual, "Instruction").
pub mod instruction {
    /// PING.
    pub const PING: u8 = 0x01;
    /// READ.
    pub const READ: u8 = 0x02;
    /// WRITE.
    pub const WRITE: u8 = 0x03;
    /// SYNC_READ.
    pub const SYNC_READ: u8 = 0x82;
    /// SYNC_WRITE.
    pub const SYNC_WRITE: u8 = 0x83;
    /// Status (the reply to an instruction).
    pub const STATUS: u8 = 0x55;
}

/// Error byte values of a status packet (e-manual, "Error"); bit 7 is the
/// hardware-error alert, independent of the number in bits 0-6.
pub mod status_error {
    /// The instruction failed.
    pub const RESULT_FAIL: u8 = 0x01;
    /// An undefined instruction, or ACTION without REG_WRITE.
    pub const INSTRUCTION: u8 = 0x02;
    /// The packet's CRC does not match.
    pub const CRC: u8 = 0x03;
    /// Data outside the register's range.
    pub const DATA_RANGE: u8 = 0x04;
    /// Data shorter than the register.
    pub const DATA_LENGTH: u8 = 0x05;
    /// Data beyond a limit (e.g. Goal Current above Current Limit).
    pub const DATA_LIMIT: u8 = 0x06;
    /// Write to a read-only or, with torque on, EEPROM address.
    pub const ACCESS: u8 = 0x07;
    /// Alert bit: the servo has a hardware error (Hardware Error Status 70).
    pub const ALERT: u8 = 0x80;

    /// The e-manual's name of an error byte's number (bits 0-6).
    pub fn name(error: u8) -> &'static str {
        match error & !ALERT {
            0 => "no error",
            RESULT_FAIL => "result fail",
            INSTRUCTION => "instruction error",
            CRC => "CRC error",
            DATA_RANGE => "data range error",
            DATA_LENGTH => "data length error",
            DATA_LIMIT => "data limit error",
            ACCESS => "access error",
            _ => "unknown error",
        }
    }
}

/// CRC-16 of Protocol 2.0 (polynomial 0x8005, initial value 0, MSB first,
/// no final XOR: CRC-16/BUYPASS), continuing from `crc`.
pub fn crc16(crc: u16, bytes: &[u8]) -> u16 {
    let mut crc = crc;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Appends `body` to `out` with a `FD` inserted after every `FF FF FD`.
pub fn stuff(body: &[u8], out: &mut Vec<u8>) {
    let mut run = 0u8; // how much of FF FF FD the last bytes matched
    for &b in body {
        out.push(b);
        run = match (run, b) {
            (0, 0xFF) | (1, 0xFF) => run + 1,
            (2, 0xFF) => 2,
            (2, 0xFD) => {
                out.push(0xFD);
                0
            }
            _ => 0,
        };
    }
}

/// `body` with the `FD` after every `FF FF FD` removed.
pub fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        out.push(body[i]);
        if i + 3 < body.len() && body[i..i + 4] == [0xFF, 0xFF, 0xFD, 0xFD] {
            out.extend_from_slice(&[0xFF, 0xFD]);
            i += 4;
        } else {
            i += 1;
        }
    }
    out
}

/// One decoded packet, stuffing removed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Packet {
    /// Packet ID (the addressee of an instruction, the sender of a status).
    pub id: u8,
    /// Instruction code ([`instruction::STATUS`] for a status packet).
    pub instruction: u8,
    /// Parameters (for a status packet: the error byte, then the data).
    pub parameters: Vec<u8>,
}

impl Packet {
    /// The wire bytes: header, ID, length, stuffed instruction and
    /// parameters, CRC.
    pub fn encode(&self) -> Vec<u8> {
        encode(self.id, self.instruction, &self.parameters)
    }
}

/// The wire bytes of a packet with this ID, instruction and parameters.
pub fn encode(id: u8, instruction: u8, parameters: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(1 + parameters.len());
    body.push(instruction);
    body.extend_from_slice(parameters);
    let mut out = Vec::with_capacity(HEADER.len() + 5 + body.len() + body.len() / 3);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&[0, 0]);
    stuff(&body, &mut out);
    let length = (out.len() - 7 + 2) as u16;
    out[5..7].copy_from_slice(&length.to_le_bytes());
    let crc = crc16(0, &out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// The wire bytes of a status packet.
pub fn encode_status(id: u8, error: u8, data: &[u8]) -> Vec<u8> {
    let mut parameters = Vec::with_capacity(1 + data.len());
    parameters.push(error);
    parameters.extend_from_slice(data);
    encode(id, instruction::STATUS, &parameters)
}

/// Why a frame was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum PacketError {
    /// The CRC in the frame is not the one computed over it.
    #[error("packet for ID {id}: CRC {received:#06x} received, {computed:#06x} computed")]
    Crc {
        /// The frame's ID.
        id: u8,
        /// CRC in the frame.
        received: u16,
        /// CRC computed over the frame.
        computed: u16,
    },
    /// A `LEN` too short to hold an instruction and a CRC, or above
    /// [`MAX_LENGTH`].
    #[error("packet for ID {id}: length field {length} is not in 3-{MAX_LENGTH}")]
    Length {
        /// The frame's ID.
        id: u8,
        /// The length field.
        length: u16,
    },
}

/// Splits a byte stream into packets, skipping garbage between them.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buffer: Vec<u8>,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Bytes waiting for the rest of their packet.
    pub fn pending(&self) -> usize {
        self.buffer.len()
    }

    /// The next complete packet, an error for a complete but bad frame
    /// (dropped), or `None` until more bytes arrive.
    pub fn next_packet(&mut self) -> Option<Result<Packet, PacketError>> {
        // Drop everything before the first (possibly partial) header.
        let start = find_header(&self.buffer);
        self.buffer.drain(..start);
        if self.buffer.len() < 7 {
            return None;
        }
        let id = self.buffer[4];
        let length = u16::from_le_bytes([self.buffer[5], self.buffer[6]]);
        if !(3..=MAX_LENGTH).contains(&length) {
            // Not a frame: resynchronise after this header.
            self.buffer.drain(..1);
            return Some(Err(PacketError::Length { id, length }));
        }
        let total = 7 + usize::from(length);
        if self.buffer.len() < total {
            return None;
        }
        let frame: Vec<u8> = self.buffer.drain(..total).collect();
        let received = u16::from_le_bytes([frame[total - 2], frame[total - 1]]);
        let computed = crc16(0, &frame[..total - 2]);
        if received != computed {
            return Some(Err(PacketError::Crc {
                id,
                received,
                computed,
            }));
        }
        let mut body = unstuff(&frame[7..total - 2]);
        let instruction = body.remove(0);
        Some(Ok(Packet {
            id,
            instruction,
            parameters: body,
        }))
    }
}

/// A status packet's content (e-manual, "Status Packet"): the replying
/// servo, its error byte and the data after it, for an instruction that
/// the servo executed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Status {
    /// The servo that answered.
    pub id: u8,
    /// The error byte: 0, or only [`status_error::ALERT`] (the servo has a
    /// hardware error, yet executed the instruction).
    pub error: u8,
    /// The data (e.g. the registers a READ asked for).
    pub data: Vec<u8>,
}

impl Status {
    /// Whether the hardware-error alert bit is set.
    pub fn alert(&self) -> bool {
        self.error & status_error::ALERT != 0
    }
}

/// Why a packet is not a usable status packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum StatusError {
    /// The frame itself was bad (CRC, length field).
    #[error(transparent)]
    Packet(#[from] PacketError),
    /// A packet whose instruction is not [`instruction::STATUS`] (an echo
    /// of an instruction on a half-duplex bus, another master).
    #[error("packet for ID {id}: instruction {instruction:#04x}, not a status")]
    NotStatus {
        /// The packet's ID.
        id: u8,
        /// Its instruction.
        instruction: u8,
    },
    /// A status packet without its error byte.
    #[error("status from ID {id} has no error byte")]
    NoErrorByte {
        /// The servo.
        id: u8,
    },
    /// The servo answered with an error number (bits 0-6 of the error
    /// byte): the instruction was not executed and the data means nothing.
    #[error("status from ID {id}: error {error:#04x} ({})", status_error::name(*error))]
    Servo {
        /// The servo.
        id: u8,
        /// The error byte, alert bit included.
        error: u8,
    },
}

impl TryFrom<Packet> for Status {
    type Error = StatusError;

    fn try_from(p: Packet) -> Result<Self, StatusError> {
        if p.instruction != instruction::STATUS {
            return Err(StatusError::NotStatus {
                id: p.id,
                instruction: p.instruction,
            });
        }
        let Some((&error, _)) = p.parameters.split_first() else {
            return Err(StatusError::NoErrorByte { id: p.id });
        };
        if error & !status_error::ALERT != 0 {
            return Err(StatusError::Servo { id: p.id, error });
        }
        let mut data = p.parameters;
        data.remove(0);
        Ok(Self {
            id: p.id,
            error,
            data,
        })
    }
}

impl Decoder {
    /// [`Self::next_packet`] read as a status packet.
    pub fn next_status(&mut self) -> Option<Result<Status, StatusError>> {
        self.next_packet()
            .map(|r| r.map_err(StatusError::from).and_then(Status::try_from))
    }
}

/// Index of the first byte that may start a header: a full header, or a
/// prefix of one at the end of the buffer (everything before it is garbage).
fn find_header(buffer: &[u8]) -> usize {
    (0..buffer.len())
        .find(|&i| {
            let n = HEADER.len().min(buffer.len() - i);
            buffer[i..i + n] == HEADER[..n]
        })
        .unwrap_or(buffer.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    // The e-manual's worked examples ("DYNAMIXEL Protocol 2.0", one per
    // instruction; ID 1 and 2 are XM/XH430s).
    #[test]
    fn ping_instruction_for_id_1_matches_the_manual() {
        assert_eq!(
            encode(1, instruction::PING, &[]),
            hex("FF FF FD 00 01 03 00 01 19 4E")
        );
        assert_eq!(crc16(0, &hex("FF FF FD 00 01 03 00 01")), 0x4E19);
    }

    #[test]
    fn ping_status_matches_the_manual() {
        // Model 1030 (0x0406), firmware 0x26.
        assert_eq!(
            encode_status(1, 0, &[0x06, 0x04, 0x26]),
            hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
        );
    }

    #[test]
    fn read_and_write_examples_match_the_manual() {
        // READ ID 1, Present Position (132), 4 bytes.
        assert_eq!(
            encode(1, instruction::READ, &[0x84, 0x00, 0x04, 0x00]),
            hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
        );
        // Its status: position 166.
        assert_eq!(
            encode_status(1, 0, &166u32.to_le_bytes()),
            hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")
        );
        // WRITE ID 1, Goal Position (116) = 512.
        assert_eq!(
            encode(1, instruction::WRITE, &[0x74, 0x00, 0x00, 0x02, 0x00, 0x00]),
            hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")
        );
        assert_eq!(
            encode_status(1, 0, &[]),
            hex("FF FF FD 00 01 04 00 55 00 A1 0C")
        );
    }

    #[test]
    fn sync_examples_match_the_manual() {
        // SYNC_READ Present Position (132), 4 bytes, of IDs 1 and 2.
        assert_eq!(
            encode(
                BROADCAST_ID,
                instruction::SYNC_READ,
                &[0x84, 0x00, 0x04, 0x00, 0x01, 0x02]
            ),
            hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
        );
        // SYNC_WRITE Goal Position (116): ID 1 = 150, ID 2 = 170.
        let mut p = vec![0x74, 0x00, 0x04, 0x00];
        p.push(1);
        p.extend_from_slice(&150u32.to_le_bytes());
        p.push(2);
        p.extend_from_slice(&170u32.to_le_bytes());
        assert_eq!(
            encode(BROADCAST_ID, instruction::SYNC_WRITE, &p),
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
        );
    }

    #[test]
    fn crc_agrees_with_the_dynamixel2_crate() {
        let bytes: Vec<u8> = (0u16..300).map(|i| (i * 37 % 251) as u8).collect();
        for n in [0, 1, 7, 64, 300] {
            assert_eq!(
                crc16(0, &bytes[..n]),
                dynamixel2::checksum::calculate_checksum(0, &bytes[..n])
            );
        }
    }

    #[test]
    fn stuffing_inserts_fd_after_every_header_pattern() {
        let mut out = Vec::new();
        stuff(&hex("FF FF FD 00 FF FF FF FD FF FD"), &mut out);
        assert_eq!(out, hex("FF FF FD FD 00 FF FF FF FD FD FF FD"));
        assert_eq!(unstuff(&out), hex("FF FF FD 00 FF FF FF FD FF FD"));
        // An existing FF FF FD FD in the data stuffs to FF FF FD FD FD.
        let mut out = Vec::new();
        stuff(&hex("FF FF FD FD"), &mut out);
        assert_eq!(out, hex("FF FF FD FD FD"));
        assert_eq!(unstuff(&out), hex("FF FF FD FD"));
    }

    #[test]
    fn a_stuffed_write_counts_the_stuffed_length_and_decodes_back() {
        // WRITE ID 1, Goal Position (116) = 0x00FDFFFF: parameters
        // 74 00 FF FF FD 00 carry the header pattern.
        let params = hex("74 00 FF FF FD 00");
        let wire = encode(1, instruction::WRITE, &params);
        // LEN = instruction + 7 stuffed parameter bytes + CRC = 10.
        assert_eq!(
            wire[..14],
            hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD")[..]
        );
        assert_eq!(wire[14], 0x00);
        let crc = crc16(0, &wire[..15]);
        assert_eq!(wire[15..], crc.to_le_bytes());
        let mut d = Decoder::new();
        d.push(&wire);
        assert_eq!(
            d.next_packet(),
            Some(Ok(Packet {
                id: 1,
                instruction: instruction::WRITE,
                parameters: params
            }))
        );
    }

    #[test]
    fn decoder_skips_garbage_waits_for_bytes_and_reports_bad_crc() {
        let ping = hex("FF FF FD 00 01 03 00 01 19 4E");
        let mut d = Decoder::new();
        d.push(&[0x00, 0xFF, 0x12]);
        d.push(&ping[..6]);
        assert_eq!(d.next_packet(), None);
        d.push(&ping[6..]);
        assert_eq!(
            d.next_packet().unwrap().unwrap().instruction,
            instruction::PING
        );
        assert_eq!(d.pending(), 0);
        let mut bad = ping.clone();
        bad[9] ^= 0x01;
        d.push(&bad);
        assert_eq!(
            d.next_packet(),
            Some(Err(PacketError::Crc {
                id: 1,
                received: 0x4F19,
                computed: 0x4E19
            }))
        );
        d.push(&hex("FF FF FD 00 01 02 00"));
        assert_eq!(
            d.next_packet(),
            Some(Err(PacketError::Length { id: 1, length: 2 }))
        );
        assert_eq!(status_error::name(0x86), "data limit error");
    }

    #[test]
    fn status_packets_split_into_error_byte_and_data_or_a_typed_error() {
        let mut d = Decoder::new();
        // The manual's READ status (position 166), then one with the alert
        // bit only: both executed.
        d.push(&hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0"));
        d.push(&encode_status(2, status_error::ALERT, &[7]));
        assert_eq!(
            d.next_status(),
            Some(Ok(Status {
                id: 1,
                error: 0,
                data: vec![0xA6, 0, 0, 0]
            }))
        );
        let alert = d.next_status().unwrap().unwrap();
        assert!(alert.alert() && alert.data == [7]);
        // An error number, an instruction, no error byte, a bad CRC.
        d.push(&encode_status(
            3,
            status_error::ACCESS | status_error::ALERT,
            &[],
        ));
        d.push(&encode(1, instruction::PING, &[]));
        d.push(&encode(4, instruction::STATUS, &[]));
        let mut bad = encode_status(5, 0, &[1, 2]);
        bad[8] ^= 0x10;
        d.push(&bad);
        let got: Vec<_> = std::iter::from_fn(|| d.next_status()).collect();
        assert!(
            matches!(
                got[..],
                [
                    Err(StatusError::Servo { id: 3, error: 0x87 }),
                    Err(StatusError::NotStatus {
                        id: 1,
                        instruction: instruction::PING
                    }),
                    Err(StatusError::NoErrorByte { id: 4 }),
                    Err(StatusError::Packet(PacketError::Crc { id: 5, .. })),
                ]
            ),
            "{got:?}"
        );
    }
}
