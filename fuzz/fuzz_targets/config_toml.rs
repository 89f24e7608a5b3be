//! The TOML configuration loader (`registry::parse_config` through
//! `Entry::build` with `config_toml`) for every registered controller,
//! checked by `apm_tests::replies::check_config`: a typed error or a
//! controller whose effective TOML round-trips and whose hover step passes
//! the invariant or is a typed error; no panic on any text.
//!
//! The first byte picks the text: the rest of the bytes as UTF-8 (high bit
//! clear; input that is not UTF-8 is skipped, the loader takes `&str`), or
//! an entry's default configuration (low bits) with a few lines edited from
//! the bytes (`apm_tests::replies::mutate_config`, high bit set).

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
        let base = &defaults[usize::from(selector & 0x7F) % defaults.len()];
        mutate_config(base, &mut ByteStream::new(rest))
    };
    if let Err(v) = check_config(entries, &text) {
        panic!("{v}\nconfiguration:\n{text}");
    }
});
