//! The TOML configuration loader (`registry::parse_config` through
//! `Entry::build` with `config_toml`) for every registered controller,
//! checked by `apm_tests::replies::check_config`: a typed error or a
//! controller whose effective TOML round-trips and whose hover step passes
//! the invariant or is a typed error; no panic on any text.
//!
//! The first byte picks the entry (its low seven bits, modulo the
//! registry's size) and the text: the rest of the bytes as UTF-8 (high bit
//! clear; input that is not UTF-8 is skipped, the loader takes `&str`), or
//! that entry's default configuration with a few lines edited from the
//! bytes (`apm_tests::replies::mutate_config`, high bit set). One entry per
//! input: building all 13 from each text (as until 2026-12-25) ran 220-640
//! inputs a second, the three QP controllers' set-up (the workspace sweep)
//! most of it; the text mode still feeds any family's configuration to any
//! entry, and the proptest twin in the test command checks every entry on
//! each text.

#![no_main]

use apm_sim::registry;
use apm_tests::frames::ByteStream;
use apm_tests::replies::{check_config, mutate_config};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

/// Every entry's default configuration, in registry order.
static DEFAULTS: OnceLock<Vec<String>> = OnceLock::new();

fuzz_target!(|data: &[u8]| {
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let entries = registry::all();
    let pick = usize::from(selector & 0x7F) % entries.len();
    let text = if selector & 0x80 == 0 {
        match std::str::from_utf8(rest) {
            Ok(t) => t.to_string(),
            Err(_) => return,
        }
    } else {
        let defaults = DEFAULTS.get_or_init(|| {
            entries
                .iter()
                .map(|e| e.default_config_toml().expect("default configuration"))
                .collect()
        });
        mutate_config(&defaults[pick], &mut ByteStream::new(rest))
    };
    if let Err(v) = check_config(&entries[pick..=pick], &text) {
        panic!("{v}\nconfiguration:\n{text}");
    }
});
