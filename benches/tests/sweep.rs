//! `apm sweep --grid FILE --out FILE.parquet`: the file read back with the
//! parquet crate's own reader holds one row per run of the plan, each
//! equal bit for bit to the library's [`Run::execute`] of that run, and is
//! byte-identical whatever `--threads`; a bad grid is refused with exit
//! status 2, its file, line and column, before anything runs or is
//! written.

use apm_sim::sweep::{Grid, Run};
use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::Field;
use std::path::PathBuf;
use std::process::{Command, Output};

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn apm(args: &[&str]) -> Output {
    Command::new(APM)
        .args(args)
        .env("CI", "1")
        .output()
        .expect("apm runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A scratch directory of this test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("apm-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    fn path(&self, name: &str) -> String {
        self.0.join(name).display().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const GRID: &str = r#"scenario = "string-pull"
controllers = ["paper-compliant", "paper-soft"]
seeds = { first = 7, count = 3 }
realism = "lab"

[grid]
"translational_admittance.params.stiffness" = [[5.0, 5.0, 5.0], [25.0, 25.0, 25.0]]
force_estimator_alpha = [0.05, 0.2]
"position_pd.max_approach_speed_mps" = 2
"#;

#[test]
fn every_run_is_one_row_equal_to_the_librarys_run() {
    let dir = Scratch::new("sweep");
    let grid = dir.path("grid.toml");
    std::fs::write(&grid, GRID).unwrap();
    let (two, one) = (dir.path("two.parquet"), dir.path("one.parquet"));
    let out = apm(&[
        "sweep",
        "--grid",
        &grid,
        "--out",
        &two,
        "--threads",
        "2",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["runs"], 24);
    assert_eq!(summary["failed"], 0);
    let out = apm(&["sweep", "--grid", &grid, "--out", &one, "--threads", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout)
            .starts_with("24 runs of string-pull (0 crashed, 0 failed)"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // A reader gone before the summary: SIGPIPE, quietly, as every
    // printing command (tests/cli_contract.rs), the file written.
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        let piped = dir.path("piped.parquet");
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(APM)
            .args(["sweep", "--grid", &grid, "--out", &piped])
            .env("CI", "1")
            .stdout(writer)
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{}", stderr(&out));
        assert_eq!(stderr(&out), "");
        assert_eq!(std::fs::read(&piped).unwrap(), std::fs::read(&one).unwrap());
    }
    let bytes = std::fs::read(&two).unwrap();
    assert!(bytes.starts_with(b"PAR1") && bytes.ends_with(b"PAR1"));
    assert_eq!(bytes, std::fs::read(&one).unwrap(), "depends on --threads");

    let plan = Grid::from_toml(GRID, "grid.toml").unwrap().plan().unwrap();
    let reader = SerializedFileReader::new(std::fs::File::open(&two).unwrap()).unwrap();
    let meta = reader.metadata().file_metadata();
    assert_eq!(meta.num_rows(), 24);
    let kv = meta.key_value_metadata().unwrap();
    assert!(kv
        .iter()
        .any(|k| k.key == "apm.grid" && k.value.as_deref() == Some(GRID)));
    let rows: Vec<_> = reader
        .get_row_iter(None)
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    let names: Vec<String> = rows[0].get_column_iter().map(|(n, _)| n.clone()).collect();
    // Grid keys in sorted order, as the file's table holds them.
    assert_eq!(
        names[..7],
        [
            "run",
            "scenario",
            "controller",
            "seed",
            "force_estimator_alpha",
            "position_pd.max_approach_speed_mps",
            "translational_admittance.params.stiffness"
        ]
    );
    assert_eq!(
        names[names.len() - 5..],
        [
            "crashed",
            "rejected_steps",
            "nonfinite_commands",
            "sim_s",
            "error"
        ]
    );
    let field = |row: &parquet::record::Row, name: &str| {
        row.get_column_iter()
            .find(|(n, _)| n.as_str() == name)
            .map(|(_, f)| f.clone())
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    // Three runs of the plan, computed here, against their rows.
    for index in [0usize, 13, 23] {
        let run: &Run = &plan.runs[index];
        let row = &rows[index];
        assert_eq!(field(row, "run"), Field::Long(index as i64));
        assert_eq!(field(row, "controller"), Field::Str(run.controller.clone()));
        assert_eq!(field(row, "seed"), Field::Long(run.seed as i64));
        assert_eq!(
            field(row, "position_pd.max_approach_speed_mps"),
            Field::Long(2)
        );
        let expected = run.execute();
        assert_eq!(expected.error, None);
        assert_eq!(field(row, "error"), Field::Null);
        assert!(!expected.metrics.is_empty());
        for (name, value) in &expected.metrics {
            match field(row, name) {
                Field::Double(x) => assert_eq!(x.to_bits(), value.to_bits(), "{index} {name}"),
                f => panic!("{name}: {f:?}"),
            }
        }
        assert_eq!(field(row, "sim_s"), Field::Double(expected.sim_s));
        assert_eq!(field(row, "crashed"), Field::Bool(expected.crashed));
    }
    // The plan's order: each controller's 12 runs, the first key slowest
    // and the seed fastest; run 13 is paper-soft's second (alpha 0.05,
    // K_v 5, seed 8).
    assert_eq!(
        field(&rows[13], "controller"),
        Field::Str("paper-soft".into())
    );
    assert_eq!(field(&rows[13], "seed"), Field::Long(8));
    assert_eq!(
        field(&rows[13], "translational_admittance.params.stiffness"),
        Field::Str("[5.0, 5.0, 5.0]".into())
    );
    assert_eq!(
        field(&rows[13], "force_estimator_alpha"),
        Field::Double(0.05)
    );
    // K_v 5 against 25: the reference shifts F/K_v, five times further.
    let shift = |i: usize| match field(&rows[i], "steady_reference_shift_y_m") {
        Field::Double(x) => x,
        f => panic!("{f:?}"),
    };
    // Run 0: alpha 0.05, K_v 5, seed 7; run 3: K_v 25, same alpha and seed.
    let ratio = shift(0) / shift(3);
    assert!((4.0..6.0).contains(&ratio), "{ratio}");
}

#[test]
fn a_bad_grid_is_refused_with_its_line_and_column_before_anything_runs() {
    let dir = Scratch::new("sweep-bad");
    let grid = dir.path("grid.toml");
    let out_file = dir.path("out.parquet");
    for (text, at, says) in [
        (
            GRID.replace("force_estimator_alpha", "force_estimator_alpa"),
            ":8:1: ",
            "grid key `force_estimator_alpa` = 0.05 for paper-compliant",
        ),
        (
            GRID.replace("\"paper-soft\"", "\"paper-sfot\""),
            ":2:1: ",
            "unknown controller 'paper-sfot'",
        ),
        (
            GRID.replace("[0.05, 0.2]", "[0.05, true]"),
            ":8:1: ",
            "level 1 (true) is not of the kind of the first (0.05)",
        ),
        (
            GRID.replace("seeds = {", "seedz = {"),
            ":3:1: ",
            "unknown field `seedz`",
        ),
    ] {
        std::fs::write(&grid, &text).unwrap();
        let out = apm(&["sweep", "--grid", &grid, "--out", &out_file]);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        let err = stderr(&out);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with(&format!("apm: error: {grid}{at}")),
            "{at}: {err}"
        );
        assert!(err.contains(says), "{says}: {err}");
        assert!(!std::path::Path::new(&out_file).exists());
    }
    std::fs::write(&grid, GRID).unwrap();
    let out = apm(&[
        "sweep",
        "--grid",
        &grid,
        "--out",
        &out_file,
        "--threads",
        "0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(stderr(&out), "apm: error: --threads must be at least 1\n");
    let out = apm(&[
        "sweep",
        "--grid",
        &dir.path("none.toml"),
        "--out",
        &out_file,
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(!std::path::Path::new(&out_file).exists());
}
