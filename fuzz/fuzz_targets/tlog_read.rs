//! The `--record` telemetry log reader, `apm_adapters::mavlink::tlog`'s
//! `read_tlog` and `read_tlog_until_cut` (8-byte big-endian time stamps,
//! MAVLink 1 and 2 frames with or without a signature, each through the
//! frame scanner), checked by `apm_benches::parser_checks::check_tlog`: the
//! two readers agree, the entries read are the log's bytes again up to the
//! offset of the typed `TlogError`, memory bounded by the input (16 bytes
//! an entry at least); a log written by `TlogWriter` reads back whole, cut
//! inside entry k it keeps k entries and says `Truncated` at k; no panic
//! on any bytes.
//!
//! The first byte picks the log: the rest of the bytes (high bit clear),
//! or 1-8 entries written by the project's writer from the rest of the
//! bytes, then cut, bit-flipped or left whole (high bit set).

#![no_main]

use apm_benches::parser_checks::check_tlog;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(v) = check_tlog(data) {
        panic!("{v}\ninput: {data:02x?}");
    }
});
