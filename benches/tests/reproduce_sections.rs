//! `apm reproduce --only` / `--skip` over every part of the report: the
//! scenarios and the sections beside them (the fault table, the fidelity
//! section, the compliance region). Before, `--only` filtered the
//! scenarios alone and the whole fault table ran every time.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("apm-sections-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn reproduce(dir: &Path, selection: &[&str]) -> Output {
    Command::new(APM)
        .arg("reproduce")
        .args(selection)
        .args(["--threads", "2", "--out"])
        .arg(dir)
        .output()
        .unwrap()
}

fn sections(report: &str) -> Vec<&str> {
    report
        .lines()
        .filter_map(|l| l.strip_prefix("## "))
        .collect()
}

#[test]
fn only_one_section_runs_that_section_alone() {
    let dir = out_dir("compliance");
    let run = reproduce(&dir, &["--only", "compliance"]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(!err.contains("fault table"), "{err}");
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let s = sections(&report);
    assert!(s.contains(&"Designing the compliance"), "{s:?}");
    assert!(!s.contains(&"Faults in flight"), "{s:?}");
    assert!(!s.iter().any(|t| t.starts_with("`")), "no scenario: {s:?}");
    assert!(!dir.join("faults.jsonl").exists());
    assert!(err.contains("apm: 0 runs"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn skip_leaves_out_what_it_names() {
    let dir = out_dir("skip");
    let run = reproduce(
        &dir,
        &[
            "--only",
            "string-pull,faults,compliance",
            "--skip",
            "faults,compliance",
        ],
    );
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let s = sections(&report);
    assert!(s.iter().any(|t| t.starts_with("`string-pull`")), "{s:?}");
    assert_eq!(
        s.iter().filter(|t| t.starts_with("`")).count(),
        1,
        "one scenario: {s:?}"
    );
    assert!(!s.contains(&"Faults in flight"), "{s:?}");
    assert!(!s.contains(&"Designing the compliance"), "{s:?}");
    assert!(!dir.join("faults.jsonl").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_name_is_refused_before_anything_runs() {
    for flag in ["--only", "--skip"] {
        let dir = out_dir("bad");
        let run = reproduce(&dir, &[flag, "string-pull,nope"]);
        assert_eq!(run.status.code(), Some(2));
        let err = String::from_utf8_lossy(&run.stderr);
        assert!(
            err.starts_with("apm: error: unknown scenario or section 'nope' (known: "),
            "{err}"
        );
        for known in ["string-pull", "faults", "fidelity", "compliance"] {
            assert!(err.contains(known), "{err}");
        }
        assert!(!dir.exists(), "nothing written");
    }
}

/// The progress bar: drawn on a terminal (a pseudo-terminal by `script`),
/// with the runs done of the total, the rate and the time left; not with
/// `--quiet`, not under CI, not when stderr is a file.
#[cfg(target_os = "linux")]
#[test]
fn the_progress_bar_is_drawn_on_a_terminal_only() {
    let dir = out_dir("bar");
    let shell = |extra: &str, ci: bool| {
        let line = format!(
            "{APM} reproduce --only string-pull --threads 2 --out {} {extra}",
            dir.display()
        );
        let mut c = Command::new("script");
        c.args(["-qec", &line, "/dev/null"]);
        if ci {
            c.env("CI", "true");
        } else {
            c.env_remove("CI");
        }
        let out = c.output().expect("script (util-linux) runs");
        assert!(out.status.success(), "{out:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let terminal = shell("", false);
    assert!(terminal.contains("reproduce ["), "{terminal}");
    assert!(terminal.contains("ETA"), "{terminal}");
    assert!(terminal.contains("/s"), "a rate: {terminal}");
    // Runs done of the total: "N/M" after the bar.
    let after = terminal.split("] ").nth(1).unwrap_or("");
    let count = after.split(' ').next().unwrap_or("");
    let (done, total) = count.split_once('/').unwrap_or(("", ""));
    assert!(
        done.parse::<u32>().is_ok() && total.parse::<u32>().is_ok_and(|t| t > 1),
        "{count:?}: {terminal}"
    );
    for (extra, ci) in [("--quiet", false), ("", true)] {
        let quiet = shell(extra, ci);
        assert!(!quiet.contains("reproduce ["), "{extra} {ci}: {quiet}");
        assert!(quiet.contains("apm: "), "the summary line stays: {quiet}");
    }
    // stderr a file: no bar (the other tests' runs, captured).
    let run = reproduce(&dir, &["--only", "string-pull"]);
    assert!(!String::from_utf8_lossy(&run.stderr).contains("reproduce ["));
    let _ = std::fs::remove_dir_all(&dir);
}
