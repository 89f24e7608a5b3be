//! The porting guide's code blocks (docs/src/porting.md, "Flying apm on
//! your vehicle"), run against the `apm` binary:
//!
//! - its TOML description is written out as `mine.toml`, the file the
//!   guide's commands name;
//! - every `sh` block runs under `bash -e` in a scratch directory with
//!   `apm` on the `PATH`; a line that opens an editor is left out, and an
//!   `apm fly` command (it needs an autopilot and servos) is run with
//!   `--help` after its arguments, so that clap still checks every flag;
//! - the simulated first flight's output is the block the guide shows,
//!   line for line;
//! - every line of the derived configuration the guide shows is a line of
//!   `apm config --vehicle mine.toml`;
//! - a `text` block that starts with a `$ apm ...` command prints on stderr
//!   every `apm:` line the block shows.

use std::path::{Path, PathBuf};
use std::process::Command;

const APM: &str = env!("CARGO_BIN_EXE_apm");

/// Each fenced block of `text` as (its language, its lines, unindented).
fn blocks(text: &str) -> Vec<(String, Vec<String>)> {
    let mut out = Vec::new();
    let mut open: Option<(String, usize, Vec<String>)> = None;
    for line in text.lines() {
        let trimmed = line.trim_start();
        let indent = line.len() - trimmed.len();
        match (&mut open, trimmed.strip_prefix("```")) {
            (None, Some(lang)) => open = Some((lang.trim().to_string(), indent, Vec::new())),
            (Some(_), Some("")) => {
                let (lang, _, lines) = open.take().expect("an open block");
                out.push((lang, lines));
            }
            (Some((_, indent, lines)), _) => {
                lines.push(line.get(*indent..).unwrap_or(line.trim_start()).to_string())
            }
            (None, None) => {}
        }
    }
    assert!(open.is_none(), "an unclosed block");
    out
}

fn guide() -> Vec<(String, Vec<String>)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/src/porting.md");
    blocks(&std::fs::read_to_string(path).expect("the porting guide"))
}

/// A scratch directory holding the guide's description as `mine.toml`.
struct Scratch(PathBuf);

impl Scratch {
    fn new(description: &[String]) -> Self {
        let dir = std::env::temp_dir().join(format!("apm-porting-guide-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("mine.toml"), description.join("\n") + "\n").unwrap();
        Self(dir)
    }

    /// `script` under `bash -e` here, `apm` on the PATH: (status, stdout,
    /// stderr).
    fn bash(&self, script: &str) -> (bool, String, String) {
        let bin = Path::new(APM).parent().unwrap();
        let path = format!(
            "{}:{}",
            bin.display(),
            std::env::var("PATH").unwrap_or_default()
        );
        let out = Command::new("bash")
            .args(["-e", "-c", script])
            .current_dir(&self.0)
            .env("PATH", path)
            .output()
            .expect("bash runs");
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The commands of an `sh` block, continuation lines joined, comments
/// after a command kept (bash drops them).
fn commands(lines: &[String]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut joining = false;
    for line in lines {
        let code = line.split(" #").next().unwrap_or(line).trim_end();
        if joining {
            let last = out.last_mut().expect("a command to continue");
            last.push(' ');
            last.push_str(code.trim_end_matches('\\').trim());
        } else {
            out.push(code.trim_end_matches('\\').trim_end().to_string());
        }
        joining = code.ends_with('\\');
    }
    out
}

#[test]
fn the_porting_guides_blocks_run_as_shown() {
    let blocks = guide();
    let description = blocks
        .iter()
        .find(|(lang, _)| lang == "toml")
        .map(|(_, l)| l.clone())
        .expect("the guide's description");
    let dir = Scratch::new(&description);

    // Every sh block. A heredoc is kept whole (its lines are not commands).
    let mut ran = 0;
    for (_, lines) in blocks.iter().filter(|(lang, _)| lang == "sh") {
        let script = if lines.iter().any(|l| l.contains("<<")) {
            lines.join("\n")
        } else {
            commands(lines)
                .into_iter()
                .filter(|c| !c.starts_with("$EDITOR"))
                .map(|c| {
                    if c.starts_with("apm fly") {
                        format!("{c} --help > /dev/null")
                    } else {
                        c
                    }
                })
                .collect::<Vec<_>>()
                .join("\n")
        };
        let (ok, _, stderr) = dir.bash(&script);
        assert!(ok, "{script}\n{stderr}");
        ran += 1;
    }
    assert_eq!(ran, 4, "the guide's sh blocks");

    // The first flight, as the guide shows it.
    let shown = blocks
        .iter()
        .find(|(lang, l)| lang == "text" && l[0].starts_with("manoeuvres / paper-compliant"))
        .map(|(_, l)| l.join("\n"))
        .expect("the first flight's output");
    let (ok, stdout, stderr) =
        dir.bash("apm scenario manoeuvres --controller paper-compliant --vehicle mine.toml");
    assert!(ok, "{stderr}");
    assert_eq!(stdout.trim_end(), shown);

    // The derived configuration: each line shown is one apm prints.
    let (ok, config, stderr) =
        dir.bash("apm config --controller paper-compliant --vehicle mine.toml");
    assert!(ok, "{stderr}");
    let derived = blocks
        .iter()
        .find(|(lang, l)| lang == "text" && l[0].starts_with("# paper-compliant: derived for"))
        .map(|(_, l)| l.clone())
        .expect("the derived configuration");
    for line in derived.iter().filter(|l| *l != "...") {
        assert!(config.lines().any(|c| c == line), "not printed: {line}");
    }

    // `$ apm ...` blocks: the lines shown are on stderr.
    let (ok, _, stderr) = dir.bash("apm config --controller paper-compliant > paper.toml");
    assert!(ok, "{stderr}");
    let mut checked = 0;
    for (_, lines) in blocks
        .iter()
        .filter(|(lang, l)| lang == "text" && l[0].starts_with("$ apm "))
    {
        let command = lines[0].trim_start_matches("$ ");
        let (_, _, stderr) = dir.bash(command);
        for shown in lines[1..].iter().filter(|l| l.starts_with("apm:")) {
            assert!(
                stderr.lines().any(|l| l == shown),
                "{command}: {shown}\nprinted:\n{stderr}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 2, "{checked} lines checked");
}
