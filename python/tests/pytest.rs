//! The Python package's tests (`python/tests/test_*.py`), run by pytest in
//! the fresh venv that `scripts/setup` installed the abi3 wheel into
//! (`python/.venv`), from a directory outside the source tree, so that they
//! test the installed package, not `python/apm`. They compare the package
//! with `target/release/apm`. This test fails if the venv is missing, if
//! the installed build is older than the sources it is built from (run
//! `scripts/setup` again), if pytest fails, or if it ran no test.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::SystemTime;

/// The newest modification time of the files under `dir` (recursively)
/// whose extension is one of `exts`.
fn newest(dir: &Path, exts: &[&str]) -> Option<SystemTime> {
    let mut best = None;
    for entry in std::fs::read_dir(dir).ok()?.flatten() {
        let path = entry.path();
        let t = if path.is_dir() {
            newest(&path, exts)
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| exts.contains(&e))
        {
            entry.metadata().ok()?.modified().ok()
        } else {
            None
        };
        best = best.max(t);
    }
    best
}

#[test]
fn pytest_suite_passes() {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let root = here.parent().expect("python/ is in the workspace");
    let python = here.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} missing: run scripts/setup (it makes the venv and pip-installs ./python)",
        python.display()
    );
    // The installed extension must be built from the present sources.
    let out = Command::new(&python)
        .args(["-c", "import apm._apm as m; print(m.__file__)"])
        .current_dir(std::env::temp_dir())
        .output()
        .expect("running the venv's python");
    assert!(
        out.status.success(),
        "apm is not installed in {}: run scripts/setup\n{}",
        python.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let module = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    let mtime = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    // The later of the extension's install and scripts/setup's stamp (it
    // touches it when the wheel it built is the one installed).
    let built = mtime(&module)
        .max(mtime(&here.join(".venv/apm-wheel.sha256")))
        .expect("the extension's mtime");
    // The crates the extension is built from (python/Cargo.toml's path
    // dependencies and theirs).
    let sources = [
        "core/src",
        "plant/src",
        "qp-admittance/src",
        "baselines/src",
        "sim/src",
        "python/src",
    ]
    .iter()
    .filter_map(|d| newest(&root.join(d), &["rs"]))
    .chain(newest(&here.join("apm"), &["py", "pyi"]))
    .max()
    .expect("the package's sources");
    assert!(
        built >= sources,
        "{} is older than its sources: run scripts/setup (it builds the wheel and installs it)",
        module.display()
    );
    // The `apm` binary the tests compare with: target/release/apm, beside
    // this test's own binary (target/release/deps/pytest-*).
    let apm = std::env::current_exe()
        .ok()
        .and_then(|exe| Some(exe.parent()?.parent()?.join("apm")))
        .expect("this test's executable path");
    assert!(
        apm.exists(),
        "{} missing: build it (cargo build --release -p apm-benches)",
        apm.display()
    );
    // Run from a directory of its own, the tests imported by path
    // (importlib mode adds nothing to sys.path): python/apm, the sources,
    // cannot shadow the installed package (test_api.py checks it is the
    // venv's).
    let cwd = std::env::temp_dir().join(format!("apm-pytest-{}", std::process::id()));
    std::fs::create_dir_all(&cwd).expect("a directory to run pytest in");
    let out = Command::new(&python)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "--import-mode=importlib",
        ])
        .arg("--rootdir")
        .arg(&cwd)
        .arg(here.join("tests"))
        .env("APM_BIN", &apm)
        .current_dir(&cwd)
        .output()
        .expect("running pytest");
    let _ = std::fs::remove_dir_all(&cwd);
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "pytest failed ({})", out.status);
    let summary = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    assert!(
        summary.contains(" passed") && !summary.contains("failed"),
        "pytest summary: {summary}"
    );
}
