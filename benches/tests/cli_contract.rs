//! The command line's contract with a shell (the CLI issue, part 1): a
//! reader that closes stdout ends the program by SIGPIPE with no message,
//! negative numbers are values, clap's hints and usage line are kept under
//! a first line that stands alone, and the exit statuses are the ones
//! `apm --help` prints.

use std::process::{Command, Output, Stdio};

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn apm(args: &[&str]) -> Output {
    Command::new(APM)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("apm runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Every command that prints, with arguments that make it print: run with
/// a stdout whose reader is already gone, each is ended by SIGPIPE (status
/// 141 in a shell) and says nothing on stderr.
#[cfg(unix)]
#[test]
fn a_closed_stdout_ends_every_printing_command_quietly_by_sigpipe() {
    use std::os::unix::process::ExitStatusExt;
    let commands: &[&[&str]] = &[
        &["list"],
        &["--help"],
        &["ik", "--z-e", "0.17", "--theta-e", "0", "--psi-e", "0"],
        &[
            "fk", "--theta1", "0.1", "--theta2", "0.1", "--theta3", "0.1",
        ],
        &["config", "--controller", "paper-stiff"],
        &["certify", "--controller", "paper-compliant"],
        &[
            "allocate",
            "--tip-stiffness",
            "12",
            "--max-base-excursion",
            "0.25",
        ],
    ];
    for args in commands {
        let (reader, writer) = std::io::pipe().unwrap();
        // Closed before the program starts: its first write fails.
        drop(reader);
        let out = Command::new(APM)
            .args(*args)
            .stdin(Stdio::null())
            .stdout(writer)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(
            out.status.signal(),
            Some(libc::SIGPIPE),
            "{args:?}: {:?}, stderr {}",
            out.status,
            stderr(&out)
        );
        assert_eq!(stderr(&out), "", "{args:?}");
    }
}

/// `apm step` (frames on stdin, commands on stdout) ends the same way once
/// its reader has gone, with frames still coming.
#[cfg(unix)]
#[test]
fn apm_step_ends_by_sigpipe_when_its_reader_closes() {
    use std::io::Write as _;
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let mut child = Command::new(APM)
        .args(["step", "--controller", "paper-stiff"])
        .stdin(Stdio::piped())
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let frame = r#"{"state":{"p":[0,0,1],"v":[0,0,0],"q":[1,0,0,0],"omega":[0,0,0],"a":[0,0,0]},"setpoint":{"p":[0,0,1],"yaw":0}}"#;
    let mut stdin = child.stdin.take().unwrap();
    // The program may die before all are written: a failed write here is
    // the expected end.
    for _ in 0..100 {
        if writeln!(stdin, "{frame}").is_err() {
            break;
        }
    }
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    // Taken or refused, every frame is answered on stdout: the first
    // answer meets the closed pipe.
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{out:?}: {err}");
    assert_eq!(err, "");
}

#[test]
fn negative_numbers_are_values() {
    let dashed = apm(&[
        "ik",
        "--z-e",
        "0.17",
        "--theta-e",
        "-1e-3",
        "--psi-e",
        "-0.01",
    ]);
    let joined = apm(&["ik", "--z-e=0.17", "--theta-e=-1e-3", "--psi-e=-0.01"]);
    assert_eq!(dashed.status.code(), Some(0), "{}", stderr(&dashed));
    assert_eq!(dashed.stdout, joined.stdout);
    // and not the pose of a positive angle
    let positive = apm(&[
        "ik",
        "--z-e",
        "0.17",
        "--theta-e",
        "1e-3",
        "--psi-e",
        "-0.01",
    ]);
    assert_ne!(dashed.stdout, positive.stdout);
    // A negative value where none can be: the error names the flag and its rule.
    let seed = apm(&[
        "scenario",
        "string-pull",
        "--controller",
        "paper-compliant",
        "--seed",
        "-1",
    ]);
    assert_eq!(seed.status.code(), Some(2));
    let first = stderr(&seed).lines().next().unwrap_or("").to_string();
    assert!(
        first.starts_with("apm: error: invalid value '-1' for '--seed <SEED>'"),
        "{first}"
    );
    assert!(first.contains("invalid digit"), "{first}");
}

/// clap's own suggestion and usage line follow the first line.
#[test]
fn usage_errors_keep_clap_s_hints_under_a_first_line_that_stands_alone() {
    let out = apm(&["lst"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(
        lines[0], "apm: error: unrecognized subcommand 'lst'",
        "{err}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.trim_start().starts_with("tip: ") && l.contains("'list'")),
        "{err}"
    );
    assert!(lines.iter().any(|l| l.starts_with("Usage: apm ")), "{err}");
    assert!(!err.contains("For more information"), "{err}");
    // A misspelt flag: the suggestion names the real one.
    let out = apm(&["ik", "--z-e", "0.17", "--theta", "0", "--psi-e", "0"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.starts_with("apm: error: unexpected argument '--theta' found\n"),
        "{err}"
    );
    assert!(err.contains("'--theta-e'"), "{err}");
    // A missing argument: the first line names it.
    let out = apm(&["ik", "--z-e", "0.17", "--psi-e", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).starts_with(
            "apm: error: the following required arguments were not provided: --theta-e <THETA_E>\n"
        ),
        "{}",
        stderr(&out)
    );
}

/// The statuses `apm --help` documents, one command each.
#[test]
fn the_exit_statuses_are_those_apm_help_prints() {
    let help = String::from_utf8(apm(&["--help"]).stdout).unwrap();
    for line in [
        "  0  success",
        "  1  the run failed, or a check fell short",
        "  2  usage or input error",
        "  3  the vehicle or the link failed (fly, vehicle, sitl)",
        "  141 (in a shell) stdout closed by its reader",
    ] {
        assert!(help.contains(line), "{line}\n{help}");
    }
    // 0
    assert_eq!(apm(&["list"]).status.code(), Some(0));
    // 2: usage, and input the command refuses (an unreachable pose).
    assert_eq!(apm(&["ik"]).status.code(), Some(2));
    let out = apm(&["ik", "--z-e", "0.5", "--theta-e", "0", "--psi-e", "0"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).starts_with("apm: error: "), "{}", stderr(&out));
    assert_eq!(stderr(&out).lines().count(), 1, "{}", stderr(&out));
    // 1: a write that fails (stdout a full device).
    #[cfg(target_os = "linux")]
    {
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let out = Command::new(APM)
            .args(["config", "--controller", "paper-stiff"])
            .stdout(full)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
        assert!(stderr(&out).starts_with("apm: error: "), "{}", stderr(&out));
    }
}

/// `--json`: an error is one JSON object on stderr, usage errors too.
#[test]
fn with_json_errors_are_json_objects_on_stderr() {
    let out = apm(&[
        "ik",
        "--z-e",
        "0.5",
        "--theta-e",
        "0",
        "--psi-e",
        "0",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let e: serde_json::Value = serde_json::from_str(stderr(&out).trim()).expect("one object");
    assert_eq!(e["exit_status"], 2);
    assert!(
        e["error"]
            .as_str()
            .is_some_and(|m| m.contains("unreachable")),
        "{e}"
    );
    assert_eq!(stderr(&out).lines().count(), 1);
    let out = apm(&["scenario", "string-pull", "--seed", "-1", "--json"]);
    assert_eq!(out.status.code(), Some(2));
    let e: serde_json::Value = serde_json::from_str(stderr(&out).trim()).expect("one object");
    assert_eq!(
        e["error"],
        "invalid value '-1' for '--seed <SEED>': invalid digit found in string"
    );
}

/// `apm completions SHELL` and `apm man`: scripts each shell reads, naming
/// every subcommand, and a roff page.
#[test]
fn completions_and_the_man_page_name_every_subcommand() {
    let names = [
        "ik",
        "fk",
        "workspace",
        "list",
        "scenario",
        "reproduce",
        "faults",
        "sweep",
        "config",
        "step",
        "bench-step",
        "soak",
        "fly",
        "vehicle",
        "sitl",
        "certify",
        "allocate",
    ];
    for (shell, marker) in [
        ("bash", "complete -F _apm"),
        ("zsh", "#compdef apm"),
        ("fish", "complete -c apm"),
    ] {
        let out = apm(&["completions", shell]);
        assert_eq!(out.status.code(), Some(0), "{shell}: {}", stderr(&out));
        let script = String::from_utf8(out.stdout).unwrap();
        assert!(script.contains(marker), "{shell}: no {marker}");
        for n in names {
            assert!(script.contains(n), "{shell}: no {n}");
        }
    }
    // bash parses it.
    let dir = std::env::temp_dir().join(format!("apm-completions-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("apm.bash");
    std::fs::write(&file, apm(&["completions", "bash"]).stdout).unwrap();
    let check = Command::new("bash").arg("-n").arg(&file).output().unwrap();
    assert!(check.status.success(), "{}", stderr(&check));
    std::fs::remove_dir_all(&dir).unwrap();
    let out = apm(&["man"]);
    assert_eq!(out.status.code(), Some(0));
    // roff writes a hyphen as `\-`.
    let page = String::from_utf8(out.stdout).unwrap().replace("\\-", "-");
    assert!(page.contains(".TH apm"), "{page}");
    for n in names {
        assert!(page.contains(n), "man: no {n}");
    }
    // A shell it does not know: usage error, the known ones listed.
    let out = apm(&["completions", "tcsh"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("bash"), "{}", stderr(&out));
}
