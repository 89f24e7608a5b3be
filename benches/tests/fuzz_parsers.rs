//! Issue #26, part 2: the bounded proptest twin of the parser fuzz
//! targets (`fuzz/fuzz_targets/{mavlink_rx, dynamixel_status,
//! vehicle_toml, tlog_read}.rs`), run by the README's test command.
//!
//! Each target's check (`apm_benches::parser_checks`) runs on random
//! bytes, both raw and built by the project's encoders then mutated, and
//! on the seeds committed in `fuzz/seeds/<target>/` (valid inputs and any
//! crash found, as regressions). Beside them, direct properties that can
//! fail: a valid frame, packet, description or log is accepted as it was
//! written, and a one-bit flip behind the CRC or in the signature is
//! refused with the typed error of that check.
//!
//! The seeds are fixed, so CI runs the same inputs every time. With
//! `APM_WRITE_SEEDS=DIR`, `seeds_pass_their_checks` writes the seeds to
//! `DIR/<target>/<name>` first (`APM_WRITE_SEEDS=$PWD/fuzz/seeds`).
//! Run with `--nocapture` for the counts.

use apm_adapters::dynamixel::packet::{self, Decoder, PacketError, Status, StatusError};
use apm_adapters::mavlink::codec::{encode, FrameError, FrameScanner, RxPolicy};
use apm_adapters::mavlink::link::MAX_ERRORS_PER_CALL;
use apm_adapters::mavlink::signing::{
    encode_signed, encode_signed_at, timestamp_now, Reject, Signer, SigningKey, Verifier,
};
use apm_adapters::mavlink::tlog::{read_tlog, read_tlog_until_cut, TlogError, TlogWriter};
use apm_adapters::mavlink::MavHeader;
use apm_benches::parser_checks::{
    check_dynamixel_status, check_mavlink_rx, check_tlog, check_vehicle_toml, hover_telemetry,
    preset_toml, seeds, BuiltFrame, ReplayModel, RxCounts, RxSetup, StatusCounts, TlogCounts,
    VehicleCounts, KEY,
};
use apm_core::vehicle::Vehicle;
use apm_sim::vehicle::{parse as parse_vehicle, VehicleArgError};
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::test_runner::{RngSeed, TestCaseError, TestRunner};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn config(cases: u32, seed: u64) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        rng_seed: RngSeed::Fixed(seed),
        max_shrink_iters: 512,
        ..ProptestConfig::default()
    }
}

/// Inputs of a target: a selector byte (raw or built), then bytes.
fn inputs(max: usize) -> impl Strategy<Value = Vec<u8>> {
    (any::<u8>(), vec(any::<u8>(), 0..max)).prop_map(|(s, mut rest)| {
        rest.insert(0, s);
        rest
    })
}

/// Runs `check` on `cases` inputs, folding what it saw with `add`.
fn run<C: Default + std::fmt::Debug, E: std::fmt::Display>(
    name: &str,
    cases: u32,
    seed: u64,
    max: usize,
    check: impl Fn(&[u8]) -> Result<C, E>,
    add: impl Fn(&mut C, C),
) -> C {
    let t0 = Instant::now();
    let total = std::cell::RefCell::new(C::default());
    TestRunner::new(config(cases, seed))
        .run(&inputs(max), |data| {
            let c = check(&data).map_err(|e| TestCaseError::fail(e.to_string()))?;
            add(&mut total.borrow_mut(), c);
            Ok(())
        })
        .unwrap();
    let total = total.into_inner();
    println!(
        "{name}: {cases} inputs in {:.2} s: {total:?}",
        t0.elapsed().as_secs_f64()
    );
    total
}

#[test]
fn mavlink_rx_random_and_built_datagrams() {
    let c = run(
        "mavlink_rx",
        40_000,
        0x26_01,
        1_500,
        check_mavlink_rx,
        |t: &mut RxCounts, c| {
            t.datagrams += c.datagrams;
            t.accepted += c.accepted;
            t.errors += c.errors;
            t.crc += c.crc;
            t.signing += c.signing;
            t.measurements += c.measurements;
        },
    );
    // The built inputs reach past the CRC: frames accepted, signatures
    // checked, the tracker fed to measurements.
    assert!(
        c.accepted > 10_000 && c.crc > 1_000 && c.signing > 1_000,
        "{c:?}"
    );
    assert!(c.measurements > 0, "{c:?}");
}

#[test]
fn dynamixel_status_random_and_built_packets() {
    let c = run(
        "dynamixel_status",
        100_000,
        0x26_02,
        600,
        check_dynamixel_status,
        |t: &mut StatusCounts, c| {
            t.accepted += c.accepted;
            t.servo_errors += c.servo_errors;
            t.crc += c.crc;
            t.length += c.length;
            t.other += c.other;
        },
    );
    assert!(
        c.accepted > 10_000 && c.crc > 10_000 && c.servo_errors > 1_000 && c.other > 1_000,
        "{c:?}"
    );
}

#[test]
fn vehicle_toml_random_and_mutated_presets() {
    let c = run(
        "vehicle_toml",
        40_000,
        0x26_03,
        200,
        check_vehicle_toml,
        |t: &mut VehicleCounts, c| {
            t.accepted += c.accepted;
            t.parse += c.parse;
            t.invalid += c.invalid;
        },
    );
    assert!(
        c.accepted > 200 && c.parse > 10_000 && c.invalid > 200,
        "{c:?}"
    );
}

#[test]
fn tlog_random_and_written_logs() {
    let c = run(
        "tlog_read",
        60_000,
        0x26_04,
        1_200,
        check_tlog,
        |t: &mut TlogCounts, c| {
            t.whole += c.whole;
            t.entries += c.entries;
            t.refused += c.refused;
        },
    );
    assert!(
        c.whole > 10_000 && c.entries > 50_000 && c.refused > 10_000,
        "{c:?}"
    );
}

/// The committed seeds (`fuzz/seeds/<target>/`, each file) pass their
/// target's check, and are the ones `apm_benches::parser_checks::seeds`
/// makes (written first with `APM_WRITE_SEEDS=DIR`).
#[test]
fn seeds_pass_their_checks() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds");
    if let Ok(out) = std::env::var("APM_WRITE_SEEDS") {
        for s in seeds() {
            let d = Path::new(&out).join(s.target);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join(s.name), &s.bytes).unwrap();
        }
    }
    let mut n = 0;
    for target in [
        "mavlink_rx",
        "dynamixel_status",
        "vehicle_toml",
        "tlog_read",
    ] {
        let d = dir.join(target);
        let mut files: Vec<_> = std::fs::read_dir(&d)
            .unwrap_or_else(|e| panic!("{}: {e}", d.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "no seeds in {}", d.display());
        for f in files {
            let bytes = std::fs::read(&f).unwrap();
            let r = match target {
                "mavlink_rx" => check_mavlink_rx(&bytes).map(|_| ()),
                "dynamixel_status" => check_dynamixel_status(&bytes).map(|_| ()),
                "vehicle_toml" => check_vehicle_toml(&bytes).map(|_| ()),
                _ => check_tlog(&bytes).map(|_| ()),
            };
            r.unwrap_or_else(|v| panic!("{}: {v}", f.display()));
            n += 1;
        }
    }
    for s in seeds() {
        let f = dir.join(s.target).join(s.name);
        assert_eq!(
            std::fs::read(&f).ok().as_deref(),
            Some(&s.bytes[..]),
            "{} is not what seeds() makes (APM_WRITE_SEEDS=$PWD/fuzz/seeds rewrites it, from the workspace root)",
            f.display()
        );
    }
    println!("{n} seed files pass");
}

fn autopilot(sequence: u8) -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence,
    }
}

proptest! {
    #![proptest_config(config(2_000, 0x26_05))]

    /// An encoded telemetry frame is accepted as sent; one bit flipped
    /// from its compatibility flags to its CRC (outside the message id)
    /// is a CRC error, the frame refused.
    #[test]
    fn a_frame_round_trips_and_a_flipped_bit_is_a_crc_error(
        which in 0usize..4, t in any::<u32>(), at in any::<usize>(), bit in 0u8..8,
    ) {
        let m = &hover_telemetry(u64::from(t))[which];
        let good = encode(autopilot(7), m);
        let mut s = FrameScanner::with_policy(RxPolicy { source: Some((1, 1)), verifier: None });
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        s.scan_datagram(&good, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
        prop_assert!(errors.is_empty(), "{:?}", errors);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(&frames[0].message, m);
        prop_assert_eq!(&frames[0].bytes, &good);
        // Bytes 3..=6 (flags, sequence, sender) and 10.. (payload, CRC).
        let region: Vec<usize> = (3..7).chain(10..good.len()).collect();
        let i = region[at % region.len()];
        let mut bad = good.clone();
        bad[i] ^= 1 << bit;
        frames.clear();
        errors.clear();
        s.scan_datagram(&bad, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
        prop_assert!(frames.iter().all(|f| f.bytes != bad), "byte {} accepted", i);
        prop_assert!(
            matches!(errors.first(), Some(FrameError::Crc { .. })),
            "byte {}: {:?}", i, errors
        );
    }

    /// A signed frame passes the verifier; one bit flipped in its
    /// signature (link id, time stamp, signature) is a signing error,
    /// and an unsigned one is refused as unsigned.
    #[test]
    fn a_signed_frame_passes_and_a_flipped_signature_bit_is_refused(
        which in 0usize..4, at in 0usize..13, bit in 0u8..8,
    ) {
        let key = SigningKey::new(KEY);
        let mut signer = Signer::new(key.clone(), 3);
        let m = &hover_telemetry(1_000)[which];
        let good = encode_signed(&mut signer, autopilot(1), m);
        let policy = || RxPolicy { source: None, verifier: Some(Verifier::new(key.clone(), false)) };
        let mut s = FrameScanner::with_policy(policy());
        let (mut frames, mut errors) = (Vec::new(), Vec::new());
        s.scan_datagram(&good, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
        prop_assert!(errors.is_empty(), "{:?}", errors);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(&frames[0].message, m);
        let mut bad = good.clone();
        let i = good.len() - 13 + at;
        bad[i] ^= 1 << bit;
        let mut s = FrameScanner::with_policy(policy());
        frames.clear();
        s.scan_datagram(&bad, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
        prop_assert!(frames.is_empty());
        prop_assert!(
            matches!(
                errors[..],
                [FrameError::Signing { reason: Reject::BadSignature | Reject::Replayed, .. }]
            ),
            "signature byte {}: {:?}", at, errors
        );
        let unsigned = encode(autopilot(2), m);
        errors.clear();
        s.scan_datagram(&unsigned, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
        prop_assert!(frames.is_empty());
        prop_assert!(
            matches!(errors[..], [FrameError::Signing { reason: Reject::Unsigned, .. }]),
            "{:?}", errors
        );
    }

    /// A status packet decodes to its ID, error byte and data (stuffed or
    /// not); one bit flipped behind the header's first four bytes, outside
    /// the length field, is a CRC error.
    #[test]
    fn a_status_round_trips_and_a_flipped_bit_is_a_crc_error(
        id in any::<u8>(), alert in any::<bool>(),
        data in vec(prop_oneof![Just(0xFFu8), Just(0xFD), any::<u8>()], 0..40),
        at in any::<usize>(), bit in 0u8..8,
    ) {
        let error = if alert { packet::status_error::ALERT } else { 0 };
        let good = packet::encode_status(id, error, &data);
        let mut d = Decoder::new();
        d.push(&good);
        prop_assert_eq!(d.next_status(), Some(Ok(Status { id, error, data: data.clone() })));
        let region: Vec<usize> = std::iter::once(4).chain(7..good.len()).collect();
        let i = region[at % region.len()];
        let mut bad = good.clone();
        bad[i] ^= 1 << bit;
        d.push(&bad);
        d.push(&good);
        prop_assert!(
            matches!(d.next_status(), Some(Err(StatusError::Packet(PacketError::Crc { .. })))),
            "byte {}", i
        );
        // The next packet is read as usual.
        prop_assert_eq!(d.next_status(), Some(Ok(Status { id, error, data })));
    }

    /// A log written by the writer reads back whole; cut at any byte inside
    /// an entry, it keeps the entries before and names the cut one.
    #[test]
    fn a_written_log_reads_back_and_a_cut_one_names_the_entry(
        n in 1usize..6, cut in any::<usize>(),
    ) {
        let mut w = TlogWriter::new(Vec::new());
        let mut starts = Vec::new();
        let mut at = 0;
        for k in 0..n {
            let m = &hover_telemetry(1_000 * k as u64)[k % 4];
            let f = encode(autopilot(k as u8), m);
            w.write(1_000_000 + k as u64, &f).unwrap();
            starts.push(at);
            at += 8 + f.len();
        }
        let log = w.into_inner();
        let entries = read_tlog(&log).unwrap();
        prop_assert_eq!(entries.len(), n);
        prop_assert!(entries.iter().enumerate().all(|(k, (t, _))| *t == 1_000_000 + k as u64));
        let c = cut % log.len();
        let (kept, why) = read_tlog_until_cut(&log[..c]);
        let k = starts.iter().rposition(|&s| s <= c).unwrap();
        prop_assert_eq!(kept.len(), k);
        if c == starts[k] {
            prop_assert_eq!(why, None);
        } else {
            prop_assert!(
                matches!(why, Some(TlogError::Truncated { entry, offset, .. })
                    if entry == k && offset == starts[k]),
                "cut at {}: {:?}", c, why
            );
            prop_assert_eq!(read_tlog(&log[..c]).unwrap_err(), why.unwrap());
        }
    }
}

/// Every preset's TOML loads as the preset; a negative mass is refused as
/// a figure, a misspelt key as not a description, both naming the file.
#[test]
fn vehicle_presets_load_and_bad_figures_are_typed_errors() {
    let path = Path::new("v.toml");
    for v in Vehicle::ALL {
        let text = preset_toml(v);
        assert_eq!(parse_vehicle(&text, path).unwrap(), v.description::<f64>());
        let neg = text
            .lines()
            .map(|l| {
                if l.starts_with("mass_kg") {
                    "mass_kg = -1.0".to_string()
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let e = parse_vehicle(&neg, path).unwrap_err();
        assert!(matches!(e, VehicleArgError::Invalid { .. }), "{e}");
        let line = neg.lines().position(|l| l.starts_with("mass_kg")).unwrap() + 1;
        assert!(
            e.to_string().starts_with(&format!("v.toml:{line}:1: ")),
            "{e}"
        );
        let e = parse_vehicle(&text.replace("mass_kg", "mass_kgs"), path).unwrap_err();
        assert!(matches!(e, VehicleArgError::Parse { .. }), "{e}");
    }
}

/// A signed frame stamped ahead of the clock, once accepted, makes the
/// verifier drop its stream's older-stamped frames as replayed, as MAVLink
/// signing asks; other streams are not affected. The check's replay model
/// expects exactly that. Without it the check expected every intact frame
/// to pass, which is the open finding of `mavlink_rx`'s second long run
/// (docs/src/reliability.md): a false alarm, not a verifier bug.
#[test]
fn a_frame_stamped_ahead_makes_older_frames_of_its_stream_replays() {
    let setup = RxSetup {
        signing: true,
        allow_unsigned: true,
        source_filter: false,
    };
    let mut scanner = FrameScanner::with_policy(setup.policy());
    let hover = hover_telemetry(0);
    let header = |system_id| MavHeader {
        system_id,
        component_id: 1,
        sequence: 0,
    };
    // Signed 1 s ahead of now (10 µs units).
    let mut ahead = Signer::new(SigningKey::new(KEY), 0);
    let early = encode_signed_at(&mut ahead, header(1), &hover[0], timestamp_now() + 100_000);
    let (mut frames, mut errors) = (Vec::new(), Vec::new());
    scanner.scan_datagram(&early, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
    assert_eq!((frames.len(), errors.len()), (1, 0), "{errors:?}");
    let mut model = ReplayModel::default();
    model.record(&frames[0].bytes);
    // Now: two frames of that stream, one of another, signed by the clock.
    let mut signer = Signer::new(SigningKey::new(KEY), 0);
    let built: Vec<BuiltFrame> = [(1, 1), (2, 2), (1, 3)]
        .into_iter()
        .map(|(system, i)| BuiltFrame {
            bytes: encode_signed(&mut signer, header(system), &hover[i]),
            header: header(system),
            message: hover[i].clone(),
            signed: true,
        })
        .collect();
    assert_eq!(model.expect(&setup, &built), [false, true, false]);
    assert_eq!(
        ReplayModel::default().expect(&setup, &built),
        [true, true, true],
        "without the early frame"
    );
    let datagram: Vec<u8> = built.iter().flat_map(|f| f.bytes.clone()).collect();
    frames.clear();
    errors.clear();
    scanner.scan_datagram(&datagram, &mut frames, &mut errors, MAX_ERRORS_PER_CALL);
    assert_eq!(frames.len(), 1, "{errors:?}");
    assert_eq!(frames[0].bytes, built[1].bytes);
    assert_eq!(errors.len(), 2, "{errors:?}");
    assert!(errors.iter().all(|e| matches!(
        e,
        FrameError::Signing {
            system: 1,
            reason: Reject::Replayed,
            ..
        }
    )));
}
