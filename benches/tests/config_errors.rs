//! A misspelt key in a `--config` file (or a thrust-curve / servo file) is
//! refused by `apm` with exit status 2 and one line on stderr naming the
//! file, the line, the key, its table and the nearest known key; the same
//! file with the key spelt right runs.

use std::path::PathBuf;
use std::process::{Command, Output};

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn apm(args: &[&str]) -> Output {
    Command::new(APM).args(args).output().expect("apm runs")
}

/// A scratch directory of this test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("apm-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn write(&self, name: &str, text: &str) -> String {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `text` with `line` added right after the header `[table]`, and the
/// 1-based number of the added line.
fn with_line_in(text: &str, table: &str, line: &str) -> (String, usize) {
    let header = format!("[{table}]\n");
    let at = text.find(&header).expect("the table") + header.len();
    let number = text[..at].lines().count() + 1;
    (format!("{}{line}\n{}", &text[..at], &text[at..]), number)
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_misspelt_key_under_thrust_exits_2_with_one_line_naming_file_key_table_and_suggestion() {
    let dir = Scratch::new("config-errors");
    for (controller, table) in [
        ("paper-compliant", "thrust"),
        ("qp-clarabel", "paper.thrust"),
        ("px4-cascade", "thrust"),
    ] {
        let config = apm(&["config", "--controller", controller]);
        assert!(config.status.success(), "{}", stderr(&config));
        let text = String::from_utf8(config.stdout).unwrap();
        let (bad, line) = with_line_in(&text, table, "max_tilt_deg = 10.0");
        let file = dir.write(&format!("{controller}.toml"), &bad);
        let expected = format!(
            "apm: error: {file}:{line}:1: unknown field `max_tilt_deg` in [{table}]; \
             did you mean `max_tilt_rad`?\n"
        );
        for args in [
            vec!["scenario", "string-pull"],
            vec!["config"],
            vec!["step"],
        ] {
            let mut args = args.clone();
            args.extend(["--controller", controller, "--config", &file]);
            let out = apm(&args);
            assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
            assert_eq!(stderr(&out), expected, "{args:?}");
            assert!(out.stdout.is_empty(), "{args:?}");
        }
        // The printed configuration is accepted back unchanged.
        let good = dir.write(&format!("{controller}-good.toml"), &text);
        let out = apm(&["config", "--controller", controller, "--config", &good]);
        assert!(out.status.success(), "{}", stderr(&out));
        assert_eq!(String::from_utf8(out.stdout).unwrap(), text);
    }
}

#[test]
fn a_misspelt_key_in_the_thrust_curve_or_servo_file_is_named_too() {
    let dir = Scratch::new("config-errors-hil");
    let curve = dir.write(
        "curve.toml",
        "hover_thrust = 0.5\nhover_force = 34.6293\nlinear = 1.0\nquadratic = 0.0\n",
    );
    let out = apm(&[
        "fly",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--thrust-curve",
        &curve,
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(
        stderr(&out),
        format!(
            "apm: error: {curve}:2:1: unknown field `hover_force` at the top level; \
             did you mean `hover_force_n`?\n"
        )
    );
    let servo = |id: u8, offset_key: &str| {
        format!("[[servos]]\nid = {id}\n{offset_key} = 2048\ndirection = \"positive\"\n")
    };
    let servos = dir.write(
        "servos.toml",
        &format!(
            "baud_rate = 57600\n{}{}{}",
            servo(1, "zero_offset_counts"),
            servo(2, "zero_ofset_counts"),
            servo(3, "zero_offset_counts")
        ),
    );
    let out = apm(&[
        "fly",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--servos",
        "/nonexistent/tty",
        "--servo-config",
        &servos,
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert_eq!(
        stderr(&out),
        format!(
            "apm: error: {servos}:8:1: unknown field `zero_ofset_counts` in `servos[1]`; \
             did you mean `zero_offset_counts`?\n"
        )
    );
}

/// `--config` with only some keys and `--set` are laid over the default
/// (derived for `--vehicle`): `apm config` prints the merged whole, which
/// differs from the default only where set; a bad `--set` is one line and
/// exit 2, and so is a merged result that cannot fly.
#[test]
fn a_partial_config_and_set_are_laid_over_the_default() {
    let dir = Scratch::new("config-partial");
    let default = apm(&["config", "--controller", "paper-compliant"]);
    let default = String::from_utf8(default.stdout).unwrap();
    let part = dir.write("part.toml", "[thrust]\nmax_tilt_rad = 0.5\n");
    let out = apm(&[
        "config",
        "--controller",
        "paper-compliant",
        "--config",
        &part,
        "--set",
        "position_pd.kp=[30,30,40]",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let merged = String::from_utf8(out.stdout).unwrap();
    let changed: Vec<(&str, &str)> = default
        .lines()
        .zip(merged.lines())
        .filter(|(a, b)| a != b)
        .collect();
    assert_eq!(
        changed,
        [
            (
                "kp = [[25.0, 0.0, 0.0], [0.0, 25.0, 0.0], [0.0, 0.0, 35.0]]",
                "kp = [[30.0, 0.0, 0.0], [0.0, 30.0, 0.0], [0.0, 0.0, 40.0]]"
            ),
            ("max_tilt_rad = 0.6", "max_tilt_rad = 0.5"),
        ]
    );
    assert_eq!(default.lines().count(), merged.lines().count());
    // A scenario flies the merged configuration: the string pull's
    // reference compliance is about 1 / K_v (eq. 10's steady state), for
    // the default K_v = 25 N/m and for K_v = 5 N/m set.
    for (set, k_v) in [
        (None, 25.0),
        (
            Some("translational_admittance.params.stiffness=[5,5,5]"),
            5.0,
        ),
    ] {
        let mut args = vec![
            "scenario",
            "string-pull",
            "--controller",
            "paper-compliant",
            "--json",
        ];
        args.extend(set.iter().flat_map(|s| ["--set", *s]));
        let out = apm(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let c = v["metrics"]["reference_compliance_m_per_n"]
            .as_f64()
            .unwrap();
        assert!((c * k_v - 1.0).abs() < 0.1, "K_v {k_v}: compliance {c} m/N");
    }
    for (set, expected) in [
        (
            "position_pd.kpp=[1,1,1]",
            "apm: error: --set position_pd.kpp=[1,1,1]: unknown field `kpp` in [position_pd]; \
             did you mean `kp`?\n",
        ),
        (
            "position_pd.kp",
            "apm: error: --set position_pd.kp: expected KEY=VALUE, e.g. position_pd.kp=[30,30,40]\n",
        ),
    ] {
        let out = apm(&["config", "--controller", "paper-compliant", "--set", set]);
        assert_eq!(out.status.code(), Some(2), "{set}: {}", stderr(&out));
        assert_eq!(stderr(&out), expected);
        assert!(out.stdout.is_empty());
    }
    let out = apm(&[
        "config",
        "--controller",
        "px4-cascade",
        "--vehicle",
        "crazyflie",
        "--set",
        "thrust.min_thrust_n=3.46",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.starts_with(
            "apm: error: invalid configuration: thrust.min_thrust_n = 3.46 N is not below"
        ),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
}

/// A `--vehicle FILE` is refused as a `--config` file is: exit 2 and one
/// line `apm: error: FILE:LINE:COLUMN: ...`, the column the offending
/// value's for a wrong type and the key's for a figure the vehicle cannot
/// fly.
#[test]
fn a_bad_vehicle_file_is_named_with_its_line_and_column() {
    let dir = Scratch::new("config-vehicle");
    let good = "mass_kg = 1.0\ninertia_kg_m2 = [0.005, 0.005, 0.009]\nrotor_count = 4\n\
                arm_length_m = 0.17\nrotor_radius_m = 0.06\nmax_thrust_per_rotor_n = 5.0\n\
                max_tilt_rad = 0.6\nouter_loop_hz = 100.0\nattitude_loop_hz = 250.0\n\
                accel_full_scale_mps2 = 156.9\ngyro_full_scale_radps = 34.9\n\
                tilt_bandwidth_radps = 12.0\n";
    let run = |name: &str, text: &str| {
        let file = dir.write(name, text);
        let out = apm(&[
            "config",
            "--controller",
            "paper-compliant",
            "--vehicle",
            &file,
        ]);
        (file, out)
    };
    let (_, out) = run("good.toml", good);
    assert!(out.status.success(), "{}", stderr(&out));
    for (name, text, at, words) in [
        (
            "type.toml",
            good.replace("rotor_count = 4", "rotor_count = \"four\""),
            "3:15",
            "invalid type: string \"four\"",
        ),
        (
            "key.toml",
            good.replace("max_tilt_rad", "  max_tilt_deg"),
            "7:3",
            "unknown field `max_tilt_deg` at the top level; did you mean `max_tilt_rad`?",
        ),
        (
            "inertia.toml",
            good.replace("0.005, 0.009]", "0.005, -0.009]"),
            "2:1",
            "inertia_kg_m2[2] = -0.009: must be positive",
        ),
        (
            "weak.toml",
            good.replace(
                "max_thrust_per_rotor_n = 5.0",
                "max_thrust_per_rotor_n = 2.0",
            ),
            "6:1",
            "cannot hover",
        ),
    ] {
        let (file, out) = run(name, &text);
        assert_eq!(out.status.code(), Some(2), "{name}: {}", stderr(&out));
        let e = stderr(&out);
        assert!(
            e.starts_with(&format!("apm: error: {file}:{at}: ")),
            "{name}: {e}"
        );
        assert!(e.contains(words), "{name}: {e}");
        assert_eq!(e.lines().count(), 1, "{name}: {e}");
        assert!(out.stdout.is_empty(), "{name}");
    }
}
