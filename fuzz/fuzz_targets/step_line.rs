//! `apm step`'s line parser and writer (`apm_benches::cli::control::step`,
//! what the binary runs) over the input as stdin, checked by
//! `apm_tests::replies::check_step_lines`: one reply per non-blank line,
//! each a JSON object without `null`, a rejection with its reason or a
//! command inside the controller's invariant; no panic on any bytes.
//!
//! The first byte picks the controller (low bits) and the input: the rest
//! of the bytes as they are (high bit clear), or JSON frame lines decoded
//! from them (`apm_tests::replies::step_lines`, high bit set).

#![no_main]

use apm_sim::registry;
use apm_tests::frames::{ByteStream, FrameGen};
use apm_tests::replies::{check_step_lines, step_lines};
use libfuzzer_sys::fuzz_target;

/// Lines per structured input at most.
const MAX_LINES: usize = 64;

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let entries = registry::all();
    let entry = &entries[usize::from(selector & 0x7F) % entries.len()];
    let input = if selector & 0x80 == 0 {
        rest.to_vec()
    } else {
        step_lines(&mut ByteStream::new(rest), &FrameGen::default(), MAX_LINES).into_bytes()
    };
    if let Err(v) = check_step_lines(entry, &input) {
        panic!("{v}\ninput: {:?}", String::from_utf8_lossy(&input));
    }
});
