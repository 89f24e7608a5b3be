//! What `apm` computes, pinned: the digests of `apm reproduce --seed 1`'s
//! files (all but `timings.md`) and of every scenario's `--json` output for
//! every controller (`scripts/golden`), against the committed
//! `tests/golden/reproduce.sha256`; and the docs' copies of the report's
//! figures against the same run (`scripts/docs-figures` refreshes them).
//!
//! A change that moves a figure on purpose regenerates both:
//! `scripts/golden > benches/tests/golden/reproduce.sha256 && scripts/docs-figures`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const APM: &str = env!("CARGO_BIN_EXE_apm");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

fn digests(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter_map(|l| l.split_once("  "))
        .map(|(h, n)| (n.to_string(), h.to_string()))
        .collect()
}

#[test]
fn reproduce_and_every_scenario_match_the_golden_digests_and_the_docs() {
    let root = root();
    // Kept where .ci/run copies the book's plots from.
    let keep = root.join("target").join("golden-report");
    let _ = std::fs::remove_dir_all(&keep);
    let out = Command::new("bash")
        .arg(root.join("scripts/golden"))
        .arg(APM)
        .env("GOLDEN_KEEP", &keep)
        .current_dir(&root)
        .output()
        .expect("scripts/golden runs");
    assert!(
        out.status.success(),
        "scripts/golden: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let now = digests(&String::from_utf8_lossy(&out.stdout));
    let golden_path = root.join("benches/tests/golden/reproduce.sha256");
    let golden = digests(&std::fs::read_to_string(&golden_path).expect("golden file"));
    assert!(now.len() > 300, "{} digests", now.len());
    let mut changed: Vec<String> = Vec::new();
    for (name, h) in &golden {
        match now.get(name) {
            Some(n) if n == h => {}
            Some(_) => changed.push(format!("changed: {name}")),
            None => changed.push(format!("missing: {name}")),
        }
    }
    for name in now.keys().filter(|n| !golden.contains_key(*n)) {
        changed.push(format!("new: {name}"));
    }
    assert!(
        changed.is_empty(),
        "{} outputs differ from {} (if on purpose: scripts/golden > {0} and say why in the commit):\n{}",
        changed.len(),
        golden_path.display(),
        changed.join("\n")
    );

    // The docs' figures are this run's.
    let report = std::fs::read_to_string(keep.join("report.md")).expect("report.md");
    let expected: String = report
        .lines()
        .map(|l| {
            if l.starts_with("![") {
                l.replacen("](", "](figures/", 1)
            } else {
                l.to_string()
            }
        })
        .map(|l| l + "\n")
        .collect();
    let docs = std::fs::read_to_string(root.join("docs/src/figures/report.md"))
        .expect("docs/src/figures/report.md");
    assert!(
        docs == expected,
        "docs/src/figures/report.md is not this run's report.md: run scripts/docs-figures"
    );
    let png = std::fs::read(keep.join("string-pull.png")).expect("string-pull.png");
    let docs_png = std::fs::read(root.join("docs/src/figures/string-pull.png")).expect("docs png");
    assert!(
        png == docs_png,
        "docs/src/figures/string-pull.png: run scripts/docs-figures"
    );
    let headline = std::fs::read_to_string(keep.join("headline.md")).expect("headline.md");
    assert!(headline.lines().count() >= 4, "{headline}");
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md");
    let block = readme
        .split_once("-->\n")
        .and_then(|_| {
            let start = readme.find("<!-- BEGIN headline")?;
            let body = &readme[start..];
            let body = &body[body.find("-->\n")? + 4..];
            Some(&body[..body.find("<!-- END headline -->")?])
        })
        .expect("README.md has the headline markers");
    assert!(
        block == headline,
        "README.md's headline figures are not this run's headline.md: run scripts/docs-figures"
    );
    // Every anchor the book includes exists in the report.
    for chapter in std::fs::read_dir(root.join("docs/src")).expect("docs/src") {
        let path = chapter.expect("entry").path();
        if path.extension().is_none_or(|e| e != "md") {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("chapter");
        for inc in text.split("{{#include figures/report.md:").skip(1) {
            let name = inc.split("}}").next().unwrap_or("");
            assert!(
                report.contains(&format!("<!-- ANCHOR: {name} -->")),
                "{}: includes anchor {name:?}, which report.md lacks",
                path.display()
            );
        }
    }
}
