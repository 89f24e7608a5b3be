//! Every registered controller's `step` over frames decoded from the
//! input (`apm_tests::frames`: hostile values in every field, arbitrary
//! bit patterns among them, mostly good frames with bad ones interleaved),
//! held frame by frame to the safety contract (`apm_tests::lockstep`): the
//! output invariant, a rejection changes nothing (A/B twins), invalid input
//! rejected alike. A violation panics, which libFuzzer reports as a crash.
//!
//! The first byte's low bit picks the frames: structured (`FrameGen`) or
//! every field a raw bit pattern (`FrameGen::raw`).

#![no_main]

use apm_tests::frames::{ByteStream, FrameGen};
use apm_tests::lockstep::Lockstep;
use libfuzzer_sys::fuzz_target;
use std::sync::{Mutex, OnceLock};

/// Frames per input at most (a sequence long enough for filter state).
const MAX_FRAMES: usize = 512;

/// Built once; reset at the start of every input, which makes each input
/// a run from a fresh start (`tests/tests/bad_input.rs` checks that reset
/// is one).
static LOCKSTEP: OnceLock<Mutex<Lockstep>> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let lockstep =
        LOCKSTEP.get_or_init(|| Mutex::new(Lockstep::all().expect("every entry builds")));
    let mut lockstep = lockstep.lock().unwrap_or_else(|p| p.into_inner());
    lockstep.reset();
    let gen = FrameGen::default();
    let mut s = ByteStream::new(rest);
    for k in 0..MAX_FRAMES {
        let frame = if mode & 1 == 0 {
            gen.frame(&mut s).0
        } else {
            FrameGen::raw(&mut s)
        };
        if let Err(v) = lockstep.feed(&frame) {
            panic!(
                "frame {k}: {v}\n{frame:?}\nas a line: {}",
                frame.to_json_line()
            );
        }
        if s.is_exhausted() {
            break;
        }
    }
});
