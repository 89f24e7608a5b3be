//! Issue #11, section 2: the bounded property version of the cargo-fuzz
//! targets (`fuzz/`), run by the README's test command.
//!
//! - Every registered controller steps the same hostile frame sequences
//!   (`apm_tests::frames`), held frame by frame to the safety contract of
//!   section 1 (`apm_tests::lockstep`: the output invariant, a rejection
//!   changes nothing, invalid input rejected alike). At least 1e5 frames
//!   per controller; `APM_FUZZ_FRAMES=N` sets the count (the long run of
//!   the README uses 1e7) and `APM_FUZZ_CONTROLLERS=a,b` restricts the
//!   run to those registry entries ("rejected alike" then holds among
//!   them).
//! - `apm step` over JSON lines rendered from those frames, textually
//!   mutated, and over raw bytes (`apm_tests::replies::check_step_lines`).
//! - Every entry built from mutated configurations
//!   (`apm_tests::replies::check_config`).
//!
//! The seeds are fixed, so CI runs the same inputs every time; on a failure
//! proptest shrinks the bytes towards hover frames and prints the culprit.
//! Run with `--nocapture` for the counts.

use apm_sim::registry;
use apm_tests::frames::{ByteStream, FrameGen, FrameKind};
use apm_tests::lockstep::{counts_table, InputCounts, Lockstep, INPUT_ERROR_KINDS, STATUSES};
use apm_tests::replies::{
    check_config, check_step_lines, mutate_config, step_lines, ConfigCounts, StepLineCounts,
};
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{RngSeed, TestCaseError, TestRunner};
use std::cell::RefCell;
use std::time::Instant;

/// Frames per controller unless `APM_FUZZ_FRAMES` says otherwise.
const DEFAULT_FRAMES: u64 = 100_000;

/// Frames per proptest case: one sequence, controllers built fresh.
const FRAMES_PER_CASE: usize = 250;

/// Bytes per case: a frame reads 60-140 of them, so 250 frames rarely run
/// out (a stream that does reads as hover frames).
const BYTES_PER_CASE: std::ops::RangeInclusive<usize> = 24_576..=32_768;

fn config(cases: u32, seed: u64) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        rng_seed: RngSeed::Fixed(seed),
        max_shrink_iters: 256,
        ..ProptestConfig::default()
    }
}

fn frames_per_controller() -> u64 {
    match std::env::var("APM_FUZZ_FRAMES") {
        Ok(v) => v
            .trim()
            .replace('_', "")
            .parse::<f64>()
            .ok()
            .filter(|n| n.is_finite() && *n >= 1.0)
            .map(|n| n as u64)
            .unwrap_or_else(|| panic!("APM_FUZZ_FRAMES={v} is not a positive count")),
        Err(_) => DEFAULT_FRAMES,
    }
}

#[test]
fn every_controller_keeps_the_safety_contract_over_hostile_frames() {
    let frames = frames_per_controller();
    let controllers = std::env::var("APM_FUZZ_CONTROLLERS").unwrap_or_default();
    let cases = frames.div_ceil(FRAMES_PER_CASE as u64);
    let cases = u32::try_from(cases).expect("at most 2^32 cases");
    let gen = FrameGen::default();
    let totals: RefCell<Option<Vec<(&'static str, InputCounts)>>> = RefCell::new(None);
    let kinds = RefCell::new([0u64; FrameKind::ALL.len()]);
    let exhausted = RefCell::new(0u64);
    let start = Instant::now();
    let mut runner = TestRunner::new(config(cases, 0x6170_6d5f_6675_7a7a));
    let result = runner.run(&vec(any::<u8>(), BYTES_PER_CASE), |bytes| {
        let mut lockstep =
            Lockstep::named(&controllers).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let mut s = ByteStream::new(&bytes);
        let mut case_kinds = [0u64; FrameKind::ALL.len()];
        for k in 0..FRAMES_PER_CASE {
            let (frame, kind) = gen.frame(&mut s);
            case_kinds[FrameKind::ALL.iter().position(|&x| x == kind).unwrap_or(0)] += 1;
            lockstep.feed(&frame).map_err(|v| {
                TestCaseError::fail(format!(
                    "frame {k} ({}): {v}\n{frame:?}\nas a line: {}",
                    kind.as_str(),
                    frame.to_json_line()
                ))
            })?;
        }
        let mut t = totals.borrow_mut();
        let t = t.get_or_insert_with(|| {
            lockstep
                .names()
                .into_iter()
                .map(|n| (n, InputCounts::default()))
                .collect()
        });
        for ((_, total), (_, c)) in t.iter_mut().zip(lockstep.counts()) {
            total.add(&c);
        }
        for (total, c) in kinds.borrow_mut().iter_mut().zip(case_kinds) {
            *total += c;
        }
        *exhausted.borrow_mut() += u64::from(s.is_exhausted());
        Ok(())
    });
    let elapsed = start.elapsed();
    if let Err(e) = result {
        panic!("{e}");
    }
    let totals = totals.into_inner().expect("at least one case ran");
    let kinds = kinds.into_inner();
    println!(
        "{cases} sequences of {FRAMES_PER_CASE} frames per controller in {:.1} s ({} streams ran out)",
        elapsed.as_secs_f64(),
        exhausted.into_inner()
    );
    println!(
        "frame kinds: {}",
        FrameKind::ALL
            .iter()
            .zip(kinds)
            .map(|(k, n)| format!("{} {n}", k.as_str()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    print!("{}", counts_table(&totals));
    println!("violations: 0");

    let expected = u64::from(cases) * FRAMES_PER_CASE as u64;
    assert!(expected >= frames);
    assert_eq!(kinds.iter().sum::<u64>(), expected);
    for (name, c) in &totals {
        assert_eq!(c.frames, expected, "{name}");
        assert_eq!(c.accepted_total() + c.rejected_total(), expected, "{name}");
        // The generator reaches every kind of rejection, and most frames
        // are good ones (hover and stressed frames are 70 %).
        for (k, n) in INPUT_ERROR_KINDS.iter().zip(c.rejected) {
            assert!(n > 0, "{name}: no {k} rejection in {expected} frames");
        }
        assert!(
            c.accepted_total() * 2 > expected,
            "{name}: only {} of {expected} frames accepted",
            c.accepted_total()
        );
    }
    // Saturation is reached (stressed frames ask for far more than λ_max).
    let saturated = STATUSES
        .iter()
        .position(|s| s.as_str() == "saturated")
        .unwrap_or(1);
    if let Some((_, paper)) = totals.iter().find(|(n, _)| *n == "paper-stiff") {
        assert!(paper.accepted[saturated] > 0, "{paper:?}");
    }
    if let Some((_, px4)) = totals.iter().find(|(n, _)| *n == "px4-cascade") {
        assert!(px4.nan_setpoint_accepted > 0, "{px4:?}");
    }
}

#[test]
fn apm_step_replies_are_json_commands_within_the_invariant_or_rejections() {
    let gen = FrameGen::default();
    let mut totals = StepLineCounts::default();
    for (k, entry) in registry::all().iter().enumerate() {
        let mut runner = TestRunner::new(config(40, 0x6170_6d5f_6c69_6e65 + k as u64));
        let counts = RefCell::new(StepLineCounts::default());
        let result = runner.run(
            &(vec(any::<u8>(), 2048..=4096), any::<bool>()),
            |(bytes, raw)| {
                let mut s = ByteStream::new(&bytes);
                let input: Vec<u8> = if raw {
                    // Raw bytes, split into lines at newlines of their own.
                    bytes[..bytes.len() / 8].to_vec()
                } else {
                    step_lines(&mut s, &gen, 25).into_bytes()
                };
                let c = check_step_lines(entry, &input)
                    .map_err(|v| TestCaseError::fail(format!("{v}")))?;
                counts.borrow_mut().add(&c);
                Ok(())
            },
        );
        if let Err(e) = result {
            panic!("{}: {e}", entry.name);
        }
        let c = counts.into_inner();
        println!(
            "{:<18} commands {:>5}, rejected {:>5}, non-UTF-8 inputs {:>3}",
            entry.name, c.commands, c.rejected, c.not_utf8
        );
        assert!(c.commands > 0 && c.rejected > 0, "{}: {c:?}", entry.name);
        totals.add(&c);
    }
    assert!(totals.not_utf8 > 0, "{totals:?}");
}

#[test]
fn mutated_configurations_are_refused_or_build_safe_controllers() {
    let entries = registry::all();
    let mut totals = ConfigCounts::default();
    for (k, entry) in entries.iter().enumerate() {
        let base = entry.default_config_toml().expect("default configuration");
        let mut runner = TestRunner::new(config(150, 0x6170_6d5f_746f_6d6c + k as u64));
        let counts = RefCell::new(ConfigCounts::default());
        let result = runner.run(&vec(any::<u8>(), 64..=256), |bytes| {
            let text = mutate_config(&base, &mut ByteStream::new(&bytes));
            let c = check_config(entries, &text)
                .map_err(|v| TestCaseError::fail(format!("{v}\nconfiguration:\n{text}")))?;
            counts.borrow_mut().add(&c);
            Ok(())
        });
        if let Err(e) = result {
            panic!("{}: {e}", entry.name);
        }
        let c = counts.into_inner();
        println!(
            "{:<18} mutations of its default: refused {:>5}, built and stepped {:>4}, built, step refused {:>3}",
            entry.name, c.refused, c.built_stepped, c.built_step_refused
        );
        // Some mutations stay valid (a hostile value inside the field's
        // range), most are refused.
        assert!(
            c.built_stepped > 0 && c.refused > 0,
            "{}: {c:?}",
            entry.name
        );
        totals.add(&c);
    }
    println!("{totals:?}");
}
