//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>):
//! the key file, the signer of outgoing frames and the verifier of incoming
//! ones, with its replay table.
//!
//! A signed frame carries 13 bytes after its CRC: the link id (1 byte), a
//! timestamp (6 bytes, little-endian, units of 10 µs since
//! 2015-01-01 00:00:00 UTC) and the first 6 bytes of
//! `SHA-256(key ‖ frame up to and with its CRC ‖ link id ‖ timestamp)`.
//! The hash is the `mavlink` crate's
//! ([`MAVLinkV2MessageRaw::calculate_signature`]); the key handling, the
//! timestamps and the replay table are ours: the crate's own `SigningData`
//! keeps its streams in a map behind a mutex that grows with every new
//! stream, where this table has a fixed size and allocates nothing.
//!
//! What the verifier accepts, in this order:
//! 1. an unsigned frame (MAVLink 1, or MAVLink 2 without the signed flag)
//!    only with `allow_unsigned`;
//! 2. a signed frame only if its signature is the key's;
//! 3. and only if its timestamp is newer than the last one accepted from
//!    its stream, the triple (system id, component id, link id); a stream
//!    not seen before only if its first timestamp is less than a minute
//!    behind the newest time known (our clock, or the newest accepted
//!    timestamp), as the specification asks;
//! 4. a new stream only while the table has room
//!    ([`REPLAY_STREAMS`]; only frames with a good signature take a
//!    place, so only a key holder can fill it).

use ::mavlink::dialects::common::MavMessage;
use ::mavlink::{MAVLinkV2MessageRaw, MavHeader};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Length of a signing key, bytes.
pub const KEY_LEN: usize = 32;
/// Length of the signature block after a signed frame's CRC, bytes.
pub const SIGNATURE_LEN: usize = 13;
/// Incompatibility flag of a signed MAVLink 2 frame.
pub const IFLAG_SIGNED: u8 = 0x01;
/// 2015-01-01 00:00:00 UTC, s since the UNIX epoch: the signature
/// timestamp's origin.
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// A new stream's first timestamp may be this far behind the newest time
/// known, in 10 µs units (one minute, as the specification says).
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Streams the replay table holds.
pub const REPLAY_STREAMS: usize = 32;
/// Mode bits a key file may have: none for group or others (0600 or
/// stricter).
pub const KEY_FILE_FORBIDDEN_MODE: u32 = 0o077;

/// Why a key file was refused.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The file cannot be read.
    #[error("signing key {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Group or others may read or write it.
    #[error(
        "signing key {path}: mode {mode:04o} lets group or others at it; it must be 0600 or \
         stricter (chmod 600 {path})"
    )]
    Mode {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Neither 32 raw bytes nor 64 hex digits.
    #[error(
        "signing key {path}: {len} bytes ({trimmed} after trimming whitespace); a key is 32 raw \
         bytes or 64 hex digits"
    )]
    Length {
        /// The file.
        path: PathBuf,
        /// Bytes in the file.
        len: usize,
        /// Bytes after trimming ASCII whitespace.
        trimmed: usize,
    },
    /// 64 characters, but not all hex digits.
    #[error("signing key {path}: character {at} ({found:?}) of its 64 is not a hex digit")]
    Hex {
        /// The file.
        path: PathBuf,
        /// Index of the first bad character.
        at: usize,
        /// The character.
        found: char,
    },
}

/// A 32-byte signing key (its `Debug` does not print it).
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey([u8; KEY_LEN]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

impl SigningKey {
    /// The key of these bytes.
    pub const fn new(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// The key's bytes.
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// Reads a key file: on unix its mode must give group and others
    /// nothing ([`KEY_FILE_FORBIDDEN_MODE`]), then its content is parsed
    /// by [`Self::parse`].
    pub fn from_file(path: &Path) -> Result<Self, KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = file.metadata().map_err(io)?.permissions().mode() & 0o7777;
            if mode & KEY_FILE_FORBIDDEN_MODE != 0 {
                return Err(KeyError::Mode {
                    path: path.to_path_buf(),
                    mode,
                });
            }
        }
        use std::io::Read;
        // A key file is small: read at most a little more than the
        // longest accepted form, so that a wrong path (a device, a large
        // file) cannot take memory.
        let mut content = Vec::with_capacity(128);
        file.take(4096).read_to_end(&mut content).map_err(io)?;
        Self::parse(&content, path)
    }

    /// A key from a file's content: exactly 32 bytes are the key itself;
    /// otherwise, with ASCII whitespace trimmed at both ends, 64 hex
    /// digits (either case). `path` is for the error.
    pub fn parse(content: &[u8], path: &Path) -> Result<Self, KeyError> {
        if content.len() == KEY_LEN {
            let mut k = [0u8; KEY_LEN];
            k.copy_from_slice(content);
            return Ok(Self(k));
        }
        let trimmed = content.trim_ascii();
        if trimmed.len() != 2 * KEY_LEN {
            return Err(KeyError::Length {
                path: path.to_path_buf(),
                len: content.len(),
                trimmed: trimmed.len(),
            });
        }
        let digit = |at: usize| {
            let c = trimmed[at];
            (c as char).to_digit(16).ok_or(KeyError::Hex {
                path: path.to_path_buf(),
                at,
                found: c as char,
            })
        };
        let mut k = [0u8; KEY_LEN];
        for (i, b) in k.iter_mut().enumerate() {
            *b = ((digit(2 * i)? << 4) | digit(2 * i + 1)?) as u8;
        }
        Ok(Self(k))
    }
}

/// Now as a signature timestamp: 10 µs units since 2015-01-01 UTC (0
/// before it).
pub fn timestamp_now() -> u64 {
    let us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros());
    (us.saturating_sub(u128::from(SIGNING_EPOCH_UNIX_S) * 1_000_000) / 10) as u64
}

/// Signs outgoing frames with one key and link id, each timestamp newer
/// than the one before.
#[derive(Clone, Debug)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last: u64,
}

impl Signer {
    /// Signs with `key` as link `link_id`.
    pub fn new(key: SigningKey, link_id: u8) -> Self {
        Self {
            key,
            link_id,
            last: 0,
        }
    }

    /// The link id it signs with.
    pub fn link_id(&self) -> u8 {
        self.link_id
    }

    /// The timestamp of the last frame signed (0: none yet).
    pub fn last_timestamp(&self) -> u64 {
        self.last
    }

    /// Signs `raw`, a frame serialised with the signed flag
    /// ([`MAVLinkV2MessageRaw::serialize_message_for_signing`]), stamped
    /// now, or one unit after the previous frame if the clock has not
    /// moved on (or went back): timestamps strictly increase.
    pub fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw) {
        self.sign_at(raw, timestamp_now());
    }

    /// [`Self::sign`] with the clock read as `now` (10 µs units).
    pub fn sign_at(&mut self, raw: &mut MAVLinkV2MessageRaw, now: u64) {
        // 48 bits: good until 2104.
        let ts = now.max(self.last + 1) & 0xFFFF_FFFF_FFFF;
        self.last = ts;
        *raw.signature_link_id_mut() = self.link_id;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }
}

/// Serialises `message` as one MAVLink 2 frame signed by `signer` (now),
/// as [`super::link::Link::send_message`] sends it.
pub fn encode_signed(signer: &mut Signer, header: MavHeader, message: &MavMessage) -> Vec<u8> {
    encode_signed_at(signer, header, message, timestamp_now())
}

/// [`encode_signed`] with the clock read as `now` (10 µs units since
/// 2015-01-01).
pub fn encode_signed_at(
    signer: &mut Signer,
    header: MavHeader,
    message: &MavMessage,
    now: u64,
) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message_for_signing(header, message);
    signer.sign_at(&mut raw, now);
    raw.raw_bytes().to_vec()
}

/// Why the verifier dropped a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Reject {
    /// Not signed, and unsigned frames are not allowed.
    #[error("unsigned (signing is on; --allow-unsigned accepts it)")]
    Unsigned,
    /// The signature is not the key's.
    #[error("bad signature")]
    BadSignature,
    /// Its timestamp is not newer than its stream's last (or, for a new
    /// stream, more than a minute behind the newest time known).
    #[error("replayed (signature timestamp not newer than its stream's)")]
    Replayed,
    /// A new stream, and the replay table is full.
    #[error("replay table full ({REPLAY_STREAMS} streams)")]
    TableFull,
}

/// How a link signs and verifies.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SigningConfig {
    /// The shared key.
    pub key: SigningKey,
    /// The link id outgoing frames carry.
    pub link_id: u8,
    /// Accept unsigned incoming frames (still counted).
    pub allow_unsigned: bool,
}

/// One stream of the replay table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Stream {
    system: u8,
    component: u8,
    link: u8,
    last: u64,
}

/// The last accepted timestamp of each (system, component, link id)
/// stream, in a table of fixed size ([`REPLAY_STREAMS`]).
#[derive(Clone, Debug)]
pub struct ReplayTable {
    streams: [Stream; REPLAY_STREAMS],
    len: usize,
    /// Newest timestamp accepted from any stream.
    newest: u64,
}

impl Default for ReplayTable {
    fn default() -> Self {
        Self {
            streams: [Stream {
                system: 0,
                component: 0,
                link: 0,
                last: 0,
            }; REPLAY_STREAMS],
            len: 0,
            newest: 0,
        }
    }
}

impl ReplayTable {
    /// Streams held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no stream is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn find(&self, system: u8, component: u8, link: u8) -> Option<usize> {
        self.streams[..self.len]
            .iter()
            .position(|s| (s.system, s.component, s.link) == (system, component, link))
    }

    /// Whether a frame of this stream stamped `ts` may be accepted, with
    /// `now` our clock (10 µs units); nothing is recorded.
    pub fn check(
        &self,
        (system, component, link): (u8, u8, u8),
        ts: u64,
        now: u64,
    ) -> Result<(), Reject> {
        match self.find(system, component, link) {
            Some(i) if ts <= self.streams[i].last => Err(Reject::Replayed),
            Some(_) => Ok(()),
            None if ts + NEW_STREAM_WINDOW < now.max(self.newest) => Err(Reject::Replayed),
            None if self.len == REPLAY_STREAMS => Err(Reject::TableFull),
            None => Ok(()),
        }
    }

    /// Records `ts` as the stream's last accepted timestamp (after
    /// [`Self::check`] passed and the signature was good).
    pub fn record(&mut self, (system, component, link): (u8, u8, u8), ts: u64) {
        self.newest = self.newest.max(ts);
        match self.find(system, component, link) {
            Some(i) => self.streams[i].last = self.streams[i].last.max(ts),
            None if self.len < REPLAY_STREAMS => {
                self.streams[self.len] = Stream {
                    system,
                    component,
                    link,
                    last: ts,
                };
                self.len += 1;
            }
            None => {}
        }
    }
}

/// Counts of what the verifier accepted and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SigningCounters {
    /// Signed frames accepted.
    pub signed: u64,
    /// Unsigned frames accepted (with `allow_unsigned`).
    pub unsigned_accepted: u64,
    /// Unsigned frames dropped.
    pub unsigned: u64,
    /// Frames whose signature is not the key's.
    pub bad_signature: u64,
    /// Frames replayed (timestamp not newer than their stream's).
    pub replayed: u64,
    /// New streams refused because the replay table was full.
    pub table_full: u64,
}

impl SigningCounters {
    /// Frames dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.unsigned + self.bad_signature + self.replayed + self.table_full
    }
}

/// The stream (system, component, link id) and the signature timestamp of
/// a signed MAVLink 2 frame (`frame`: start byte to the end of its
/// signature, as long as its length byte says); `None` for an unsigned
/// frame or one of another length. Nothing is verified.
pub fn signature_stamp(frame: &[u8]) -> Option<((u8, u8, u8), u64)> {
    // 1 + 9 header bytes, the payload, 2 CRC bytes, 13 signature bytes.
    let signed = frame.len() >= 10 && frame[0] == 0xFD && frame[2] & IFLAG_SIGNED != 0;
    if !signed || frame.len() != 1 + 9 + usize::from(frame[1]) + 2 + SIGNATURE_LEN {
        return None;
    }
    let sig = &frame[frame.len() - SIGNATURE_LEN..];
    let mut ts = [0u8; 8];
    ts[..6].copy_from_slice(&sig[1..7]);
    Some(((frame[5], frame[6], sig[0]), u64::from_le_bytes(ts)))
}

/// Checks incoming frames' signatures and timestamps.
#[derive(Clone, Debug)]
pub struct Verifier {
    key: SigningKey,
    allow_unsigned: bool,
    table: ReplayTable,
    counters: SigningCounters,
}

impl Verifier {
    /// Verifies with `key`; unsigned frames pass only if `allow_unsigned`.
    pub fn new(key: SigningKey, allow_unsigned: bool) -> Self {
        Self {
            key,
            allow_unsigned,
            table: ReplayTable::default(),
            counters: SigningCounters::default(),
        }
    }

    /// What it counted.
    pub fn counters(&self) -> SigningCounters {
        self.counters
    }

    /// The replay table.
    pub fn table(&self) -> &ReplayTable {
        &self.table
    }

    /// Checks one whole frame (`frame`: start byte to the end of its
    /// signature, CRC already checked), counting the outcome.
    pub fn verify(&mut self, frame: &[u8]) -> Result<(), Reject> {
        self.verify_at(frame, timestamp_now())
    }

    /// [`Self::verify`] with our clock read as `now` (10 µs units).
    pub fn verify_at(&mut self, frame: &[u8], now: u64) -> Result<(), Reject> {
        let r = self.check(frame, now);
        match r {
            Ok(true) => self.counters.signed += 1,
            Ok(false) => self.counters.unsigned_accepted += 1,
            Err(Reject::Unsigned) => self.counters.unsigned += 1,
            Err(Reject::BadSignature) => self.counters.bad_signature += 1,
            Err(Reject::Replayed) => self.counters.replayed += 1,
            Err(Reject::TableFull) => self.counters.table_full += 1,
        }
        r.map(|_| ())
    }

    /// `Ok(true)`: signed and good; `Ok(false)`: unsigned and allowed.
    fn check(&mut self, frame: &[u8], now: u64) -> Result<bool, Reject> {
        // 1 + 9 header bytes, the payload, 2 CRC bytes, 13 signature bytes.
        let signed = frame.len() >= 10 && frame[0] == 0xFD && frame[2] & IFLAG_SIGNED != 0;
        if !signed {
            return if self.allow_unsigned {
                Ok(false)
            } else {
                Err(Reject::Unsigned)
            };
        }
        let len = frame.len();
        let Some((stream, ts)) = signature_stamp(frame) else {
            return Err(Reject::BadSignature);
        };
        if len > ::mavlink::consts::MAX_FRAME_SIZE {
            return Err(Reject::BadSignature);
        }
        let sig = &frame[len - SIGNATURE_LEN..];
        // The replay check first: it is cheap, and a replayed frame's
        // signature is good by construction.
        self.table.check(stream, ts, now)?;
        let mut raw = [0u8; ::mavlink::consts::MAX_FRAME_SIZE];
        raw[..len].copy_from_slice(frame);
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(raw);
        let mut want = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut want);
        if want != sig[7..13] {
            return Err(Reject::BadSignature);
        }
        self.table.record(stream, ts);
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA};
    use ::mavlink::MavHeader;

    fn key(b: u8) -> SigningKey {
        SigningKey::new([b; KEY_LEN])
    }

    fn signed(signer: &mut Signer, sys: u8, seq: u8, now: u64) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        let h = MavHeader {
            system_id: u32::from(sys),
            component_id: 1,
            sequence: seq,
        };
        raw.serialize_message_for_signing(h, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        signer.sign_at(&mut raw, now);
        raw.raw_bytes().to_vec()
    }

    fn unsigned() -> Vec<u8> {
        crate::mavlink::codec::encode(
            MavHeader::default(),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
    }

    /// The signature block's layout and its hash, checked by hand here
    /// (SHA-256 from sha2 directly); `benches/tests/pymavlink.rs` checks
    /// the same against pymavlink on live frames both ways.
    #[test]
    fn a_signed_frame_carries_link_id_timestamp_and_the_keys_hash() {
        let mut s = Signer::new(key(7), 3);
        let f = signed(&mut s, 1, 0, 0x0102_0304_0506);
        assert_eq!(f[2] & IFLAG_SIGNED, 1);
        let sig = &f[f.len() - SIGNATURE_LEN..];
        assert_eq!(sig[0], 3);
        assert_eq!(&sig[1..7], &[6, 5, 4, 3, 2, 1]);
        // The hash over key ‖ frame ‖ link ‖ timestamp, by sha2 directly.
        use sha2::Digest;
        let mut h = sha2::Sha256::new();
        h.update([7u8; 32]);
        h.update(&f[..f.len() - 6]);
        assert_eq!(&h.finalize()[..6], &sig[7..]);
    }

    #[test]
    fn timestamps_strictly_increase_even_when_the_clock_stands_or_goes_back() {
        let mut s = Signer::new(key(1), 0);
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(
            MavHeader::default(),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        let mut last = 0;
        for now in [100, 100, 100, 50, 200, 199] {
            s.sign_at(&mut raw, now);
            assert!(raw.signature_timestamp() > last, "{now}");
            last = raw.signature_timestamp();
        }
        assert_eq!(last, 201);
        // The wall clock: after 2015, in 10 µs units (2024-01-01 is
        // 283,996,800 s after 2015-01-01).
        assert!(timestamp_now() > 283_996_800 * 100_000);
    }

    #[test]
    fn the_verifier_accepts_its_key_and_drops_a_wrong_key_a_replay_and_unsigned() {
        let now = 1_000_000_000;
        let mut v = Verifier::new(key(7), false);
        let mut good = Signer::new(key(7), 0);
        let mut wrong = Signer::new(key(8), 0);
        let a = signed(&mut good, 1, 0, now);
        let b = signed(&mut good, 1, 1, now);
        assert_eq!(v.verify_at(&a, now), Ok(()));
        assert_eq!(v.verify_at(&b, now), Ok(()));
        // The same frame again, or an older one: replayed.
        assert_eq!(v.verify_at(&b, now), Err(Reject::Replayed));
        assert_eq!(v.verify_at(&a, now), Err(Reject::Replayed));
        // A wrong key, with a newer timestamp than any accepted.
        let w = signed(&mut wrong, 1, 2, now + 10);
        assert_eq!(v.verify_at(&w, now), Err(Reject::BadSignature));
        // A flipped signature byte, a flipped timestamp byte.
        let mut c = signed(&mut good, 1, 3, now);
        let n = c.len();
        c[n - 1] ^= 1;
        assert_eq!(v.verify_at(&c, now), Err(Reject::BadSignature));
        let mut d = signed(&mut good, 1, 4, now);
        d[n - 12] ^= 0x40; // timestamp byte 0: still newer, hash differs
        assert_eq!(v.verify_at(&d, now), Err(Reject::BadSignature));
        assert_eq!(v.verify_at(&unsigned(), now), Err(Reject::Unsigned));
        // Cut short: bad, never a panic.
        assert_eq!(v.verify_at(&b[..n - 1], now), Err(Reject::BadSignature));
        assert_eq!(v.verify_at(&[0xFD], now), Err(Reject::Unsigned));
        let c = v.counters();
        assert_eq!(
            (c.signed, c.replayed, c.bad_signature, c.unsigned),
            (2, 2, 4, 2)
        );
        assert_eq!(c.dropped(), 8);
        // The bad frames did not move the stream on: the next good one passes.
        let e = signed(&mut good, 1, 5, now);
        assert_eq!(v.verify_at(&e, now), Ok(()));
        let mut open = Verifier::new(key(7), true);
        assert_eq!(open.verify_at(&unsigned(), now), Ok(()));
        assert_eq!(open.counters().unsigned_accepted, 1);
        // Still no replays and no wrong keys with unsigned allowed.
        assert_eq!(open.verify_at(&w, now), Err(Reject::BadSignature));
    }

    #[test]
    fn the_replay_table_is_per_stream_and_bounded() {
        let now = 10 * NEW_STREAM_WINDOW;
        let mut t = ReplayTable::default();
        t.record((1, 1, 0), now);
        // Another link id, component or system is another stream.
        for s in [(1, 1, 1), (1, 2, 0), (2, 1, 0)] {
            assert_eq!(t.check(s, now - 5, now), Ok(()), "{s:?}");
        }
        assert_eq!(t.check((1, 1, 0), now, now), Err(Reject::Replayed));
        assert_eq!(t.check((1, 1, 0), now + 1, now), Ok(()));
        // A new stream more than a minute behind: refused; within: taken.
        assert_eq!(
            t.check((3, 1, 0), now - NEW_STREAM_WINDOW - 1, now),
            Err(Reject::Replayed)
        );
        assert_eq!(t.check((3, 1, 0), now - NEW_STREAM_WINDOW, now), Ok(()));
        for i in 1..REPLAY_STREAMS as u8 {
            t.record((10 + i, 1, 0), now);
        }
        assert_eq!(t.len(), REPLAY_STREAMS);
        assert_eq!(t.check((99, 1, 0), now, now), Err(Reject::TableFull));
        t.record((99, 1, 0), now);
        assert_eq!(t.len(), REPLAY_STREAMS);
        // Known streams go on.
        assert_eq!(t.check((1, 1, 0), now + 1, now), Ok(()));
    }

    #[test]
    fn key_files_are_hex_or_raw_and_refused_with_the_reason() {
        let p = Path::new("k");
        let hex = "00112233445566778899aabbccddeeffFFEEDDCCBBAA99887766554433221100";
        let k = SigningKey::parse(format!("  {hex}\n").as_bytes(), p).unwrap();
        assert_eq!(k.bytes()[..3], [0x00, 0x11, 0x22]);
        assert_eq!(k.bytes()[16], 0xFF);
        assert_eq!(k.bytes()[31], 0x00);
        let raw: Vec<u8> = (0..32u8).map(|i| i.wrapping_mul(37) | 0x80).collect();
        assert_eq!(SigningKey::parse(&raw, p).unwrap().bytes()[..], raw[..]);
        // 32 raw bytes that happen to be whitespace at the ends are still raw.
        let spaces = [b' '; 32];
        assert_eq!(SigningKey::parse(&spaces, p).unwrap().bytes(), &[b' '; 32]);
        match SigningKey::parse(&hex.as_bytes()[..62], p) {
            Err(KeyError::Length { len: 62, .. }) => {}
            r => panic!("{r:?}"),
        }
        match SigningKey::parse(&[1u8; 31], p) {
            Err(e @ KeyError::Length { len: 31, .. }) => {
                assert!(e.to_string().contains("31 bytes"), "{e}")
            }
            r => panic!("{r:?}"),
        }
        let bad = hex.replace("ee", "eg");
        match SigningKey::parse(bad.as_bytes(), p) {
            Err(KeyError::Hex {
                at: 29, found: 'g', ..
            }) => {}
            r => panic!("{r:?}"),
        }
        assert_eq!(format!("{k:?}"), "SigningKey(..)");
    }

    #[cfg(unix)]
    #[test]
    fn a_key_file_readable_by_others_is_refused_with_its_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("apm-signing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("key");
        std::fs::write(&p, [9u8; 32]).unwrap();
        for (mode, ok) in [(0o600, true), (0o400, true), (0o644, false), (0o640, false)] {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
            match SigningKey::from_file(&p) {
                Ok(k) if ok => assert_eq!(k.bytes(), &[9u8; 32]),
                Err(KeyError::Mode { mode: m, .. }) if !ok => assert_eq!(m, mode),
                r => panic!("{mode:o}: {r:?}"),
            }
        }
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = SigningKey::from_file(&p).unwrap_err().to_string();
        assert!(e.contains("mode 0644") && e.contains("0600"), "{e}");
        assert!(matches!(
            SigningKey::from_file(&dir.join("none")),
            Err(KeyError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
