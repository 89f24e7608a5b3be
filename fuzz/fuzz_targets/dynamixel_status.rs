//! Dynamixel Protocol 2.0 status packets as the servo bus reads them:
//! bytes through `apm_adapters::dynamixel::packet::Decoder::next_status`
//! (header search across chunks, the length field and its limit, the
//! CRC-16, byte unstuffing, the status instruction and the error byte),
//! checked by `apm_benches::parser_checks::check_dynamixel_status`: a
//! bounded decoder buffer, accepted statuses that re-encode to themselves,
//! intact built packets decoded exactly (an error number as
//! `StatusError::Servo`), a flipped bit behind the header a
//! `PacketError::Crc`; no panic on any bytes.
//!
//! The first byte picks raw bytes pushed in chunks (high bit clear) or
//! status packets built by `packet::encode_status` from the rest of the
//! bytes (header patterns planted in the data to exercise stuffing), one
//! bit perhaps flipped (high bit set).

#![no_main]

use apm_benches::parser_checks::check_dynamixel_status;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(v) = check_dynamixel_status(data) {
        panic!("{v}\ninput: {data:02x?}");
    }
});
