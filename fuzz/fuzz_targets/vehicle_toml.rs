//! The vehicle description loader of `--vehicle FILE` (and Python's
//! `vehicle=`), `apm_sim::vehicle::parse` (`config_text::parse` with its
//! key suggestions, then `VehicleDescription::validate`), beside
//! `config_toml` (the controllers' configurations), checked by
//! `apm_benches::parser_checks::check_vehicle_toml`: an accepted
//! description validates and round-trips through TOML; a refusal is
//! `VehicleArgError::Parse` or `Invalid` and names the file; no panic on
//! any text.
//!
//! The first byte picks the text: the rest of the bytes as UTF-8 (high bit
//! clear; input that is not UTF-8 is skipped, the loader takes `&str`), or
//! a preset's description (low bits) with a few lines edited from the
//! bytes (high bit set).

#![no_main]

use apm_benches::parser_checks::check_vehicle_toml;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(v) = check_vehicle_toml(data) {
        panic!("{v}\ninput: {data:02x?}");
    }
});
