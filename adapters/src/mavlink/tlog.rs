//! The telemetry log (`.tlog`) that QGroundControl, MAVProxy and pymavlink
//! write and replay: each MAVLink frame, as on the wire, preceded by its
//! receive or send time as 8 bytes big-endian, microseconds since the UNIX
//! epoch.

use super::codec::{Frame, FrameScanner};
use std::io::{self, BufWriter, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// Microseconds since the UNIX epoch now (0 if the clock is before it).
pub fn unix_time_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Writes a `.tlog`.
#[derive(Debug)]
pub struct TlogWriter {
    out: BufWriter<std::fs::File>,
    entries: u64,
}

impl TlogWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> io::Result<Self> {
        Ok(Self {
            out: BufWriter::new(std::fs::File::create(path)?),
            entries: 0,
        })
    }

    /// Appends one frame stamped `time_us` (µs since the UNIX epoch).
    pub fn write(&mut self, time_us: u64, frame: &[u8]) -> io::Result<()> {
        self.out.write_all(&time_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.entries += 1;
        Ok(())
    }

    /// Frames written.
    pub fn entries(&self) -> u64 {
        self.entries
    }

    /// Writes buffered entries out.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

/// The entries of a `.tlog`: `(time_us, frame)` in file order. An entry
/// whose frame does not decode ends the read (a log cut short by a crash
/// keeps everything before the cut).
pub fn read_tlog(bytes: &[u8]) -> Vec<(u64, Frame)> {
    let mut out = Vec::new();
    let mut at = 0;
    let mut scanner = FrameScanner::new();
    while at + 8 + 2 <= bytes.len() {
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&bytes[at..at + 8]);
        let body = &bytes[at + 8..];
        let len = match body[0] {
            0xFD => {
                let sig = if body.get(2).is_some_and(|f| f & 1 != 0) {
                    13
                } else {
                    0
                };
                12 + body[1] as usize + sig
            }
            0xFE => 8 + body[1] as usize,
            _ => break,
        };
        if len > body.len() {
            break;
        }
        let mut frames = Vec::with_capacity(1);
        if !scanner.push_datagram(&body[..len], &mut frames).is_empty() || frames.len() != 1 {
            break;
        }
        out.push((u64::from_be_bytes(ts), frames.remove(0)));
        at += 8 + len;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mavlink::codec::encode;
    use ::mavlink::dialects::common::{MavMessage, LOCAL_POSITION_NED_DATA};
    use ::mavlink::MavHeader;

    #[test]
    fn writes_big_endian_microseconds_then_the_frame() {
        let dir = std::env::temp_dir().join(format!("apm-tlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.tlog");
        let msg = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 5,
            z: -1.5,
            ..Default::default()
        });
        let frame = encode(MavHeader::default(), &msg);
        let mut w = TlogWriter::create(&path).unwrap();
        w.write(0x0102_0304_0506_0708, &frame).unwrap();
        w.write(1_700_000_000_000_001, &frame).unwrap();
        w.flush().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(&bytes[8..8 + frame.len()], &frame[..]);
        let entries = read_tlog(&bytes);
        assert_eq!(entries.len(), 2);
        assert_eq!(entries[1].0, 1_700_000_000_000_001);
        match &entries[1].1.message {
            MavMessage::LOCAL_POSITION_NED(p) => assert_eq!(p.z, -1.5),
            m => panic!("{m:?}"),
        }
        // Cut short: the whole entries before the cut are kept.
        assert_eq!(read_tlog(&bytes[..bytes.len() - 3]).len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
