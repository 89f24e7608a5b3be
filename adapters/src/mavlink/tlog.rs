//! The telemetry log (`.tlog`) that QGroundControl, MAVProxy and pymavlink
//! write and replay: each MAVLink frame, as on the wire, preceded by its
//! receive or send time as 8 bytes big-endian, microseconds since the UNIX
//! epoch.

use super::codec::{Frame, FrameError, FrameScanner};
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

/// Writes a `.tlog` (to a file, or to any writer: [`Self::new`]).
#[derive(Debug)]
pub struct TlogWriter<W: Write = BufWriter<std::fs::File>> {
    out: W,
    entries: u64,
}

impl TlogWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> io::Result<Self> {
        Ok(Self::new(BufWriter::new(std::fs::File::create(path)?)))
    }
}

impl<W: Write> TlogWriter<W> {
    /// Writes entries to `out`.
    pub fn new(out: W) -> Self {
        Self { out, entries: 0 }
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

    /// The writer (e.g. the bytes of a log written to a `Vec<u8>`).
    pub fn into_inner(self) -> W {
        self.out
    }
}

/// Why bytes are not a whole `.tlog`. Each names the entry (0-based) and
/// the byte offset where it starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TlogError {
    /// The log ends inside an entry (a cut log: a crash, a kill, a full
    /// disk).
    #[error("tlog entry {entry} at byte {offset}: {missing} bytes short of a whole entry")]
    Truncated {
        /// Index of the entry.
        entry: usize,
        /// Where it starts.
        offset: usize,
        /// Bytes missing: exactly, once the frame's header is whole;
        /// before that, at least (the smallest frame so started).
        missing: usize,
    },
    /// The byte after an entry's time stamp starts no MAVLink frame.
    #[error("tlog entry {entry} at byte {offset}: byte {byte:#04x} after the time stamp starts no MAVLink frame")]
    NoFrame {
        /// Index of the entry.
        entry: usize,
        /// Where it starts.
        offset: usize,
        /// The byte found.
        byte: u8,
    },
    /// The entry's frame is whole but does not decode (CRC, unknown
    /// message, payload).
    #[error("tlog entry {entry} at byte {offset}: {error}")]
    Frame {
        /// Index of the entry.
        entry: usize,
        /// Where it starts.
        offset: usize,
        /// Why the frame was refused.
        error: FrameError,
    },
}

/// Bytes of a time stamp.
const STAMP: usize = 8;

/// Length of the frame at the start of `body` (the scanner's rule: start
/// byte, length and, for MAVLink 2, the flags byte), `Err(least)` with the
/// least length a frame so started can have if `body` is too short to tell,
/// or `None` if its first byte starts no frame.
fn entry_frame_len(body: &[u8]) -> Option<Result<usize, usize>> {
    // Smallest frames: MAVLink 1 with an empty payload (start byte, 5
    // header bytes, CRC), MAVLink 2 likewise (start byte, 9, CRC).
    const V1_MIN: usize = 8;
    const V2_MIN: usize = 12;
    match *body {
        [] => Some(Err(V1_MIN)),
        [0xFD, len, flags, ..] => {
            let sig = if flags & 1 != 0 { 13 } else { 0 };
            Some(Ok(V2_MIN + usize::from(len) + sig))
        }
        [0xFD, len] => Some(Err(V2_MIN + usize::from(len))),
        [0xFD] => Some(Err(V2_MIN)),
        [0xFE, len, ..] => Some(Ok(V1_MIN + usize::from(len))),
        [0xFE] => Some(Err(V1_MIN)),
        _ => None,
    }
}

/// The entries of a whole `.tlog`: `(time_us, frame)` in file order, or
/// why the bytes are not one (the first bad entry). Memory is bounded by
/// the input: nothing is reserved from a length read in it, and every
/// entry kept consumed at least 16 of its bytes.
pub fn read_tlog(bytes: &[u8]) -> Result<Vec<(u64, Frame)>, TlogError> {
    match read_tlog_until_cut(bytes) {
        (entries, None) => Ok(entries),
        (_, Some(e)) => Err(e),
    }
}

/// The entries of a `.tlog` up to its first bad one, and why the read
/// stopped there (`None`: the log is whole). A log cut short by a crash
/// keeps every whole entry before the cut.
pub fn read_tlog_until_cut(bytes: &[u8]) -> (Vec<(u64, Frame)>, Option<TlogError>) {
    let mut out = Vec::new();
    let mut at = 0;
    let mut scanner = FrameScanner::new();
    let mut frames = Vec::with_capacity(1);
    while at < bytes.len() {
        let (entry, offset) = (out.len(), at);
        let rest = &bytes[at..];
        let truncated = |missing| TlogError::Truncated {
            entry,
            offset,
            missing,
        };
        if rest.len() < STAMP {
            return (out, Some(truncated(STAMP + 8 - rest.len())));
        }
        let body = &rest[STAMP..];
        let len = match entry_frame_len(body) {
            Some(Ok(len)) => len,
            Some(Err(least)) => return (out, Some(truncated(least - body.len()))),
            None => {
                return (
                    out,
                    Some(TlogError::NoFrame {
                        entry,
                        offset,
                        byte: body[0],
                    }),
                )
            }
        };
        if len > body.len() {
            return (out, Some(truncated(len - body.len())));
        }
        frames.clear();
        let errors = scanner.push_datagram(&body[..len], &mut frames);
        // `len` bytes from a start byte hold exactly one frame: it decodes
        // or its error comes first.
        if let Some(&error) = errors.first() {
            return (
                out,
                Some(TlogError::Frame {
                    entry,
                    offset,
                    error,
                }),
            );
        }
        let Some(frame) = frames.pop() else {
            return (out, Some(truncated(len)));
        };
        let mut ts = [0u8; STAMP];
        ts.copy_from_slice(&rest[..STAMP]);
        out.push((u64::from_be_bytes(ts), frame));
        at += STAMP + len;
    }
    (out, None)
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
        let entries = read_tlog(&bytes).unwrap();
        assert_eq!(entries.len(), 2);
        assert_eq!(entries[1].0, 1_700_000_000_000_001);
        match &entries[1].1.message {
            MavMessage::LOCAL_POSITION_NED(p) => assert_eq!(p.z, -1.5),
            m => panic!("{m:?}"),
        }
        // Cut short: the whole entries before the cut are kept, and the
        // cut is named.
        let cut = bytes.len() - 3;
        let (kept, why) = read_tlog_until_cut(&bytes[..cut]);
        assert_eq!(kept.len(), 1);
        let second = 8 + frame.len();
        assert_eq!(
            why,
            Some(TlogError::Truncated {
                entry: 1,
                offset: second,
                missing: 3
            })
        );
        assert_eq!(read_tlog(&bytes[..cut]).unwrap_err(), why.unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
