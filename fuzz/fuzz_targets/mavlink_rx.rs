//! `apm fly`'s MAVLink receive path: datagram bytes through the link's
//! `FrameScanner::scan_datagram` (start-byte search, MAVLink 1 and 2
//! framing, CRC with CRC_EXTRA, the source filter, the signature
//! `Verifier` and its replay table, payload decoding of the common
//! dialect) into the telemetry `Tracker` (HEARTBEAT, ATTITUDE_QUATERNION,
//! LOCAL_POSITION_NED, HIGHRES_IMU, EXTENDED_SYS_STATE, ODOMETRY), with and
//! without a signing key, checked by
//! `apm_benches::parser_checks::check_mavlink_rx`: bounded output a
//! datagram, nothing through that the setup refuses, no forged frame
//! through the verifier, intact built frames accepted and bit flips behind
//! the CRC refused with `FrameError::Crc` or `FrameError::Signing`,
//! measurements that validate; no panic on any bytes.
//!
//! The first byte picks the setup (bit 0: a key, bit 1: unsigned frames
//! allowed, bit 2: only the autopilot 1/1) and the datagrams: raw bytes
//! (high bit clear) or frames built by the project's encoder and signer
//! from the rest of the bytes, one bit perhaps flipped (high bit set).

#![no_main]

use apm_benches::parser_checks::check_mavlink_rx;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(v) = check_mavlink_rx(data) {
        panic!("{v}\ninput: {data:02x?}");
    }
});
