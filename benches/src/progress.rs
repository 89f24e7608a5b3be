//! The one progress bar of every long command (`apm reproduce`, `apm
//! workspace`): indicatif, on stderr, drawn only when stderr is a terminal,
//! never under CI (`CI` set) and never with `--quiet`. It shows the runs
//! done and the total, the rate and the time left. Where it is not drawn
//! the command prints nothing in its place: logs and test output keep
//! their summary lines only.

use std::io::IsTerminal as _;
use std::sync::atomic::{AtomicBool, Ordering};

static QUIET: AtomicBool = AtomicBool::new(false);

/// `--quiet`: no bar from now on.
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Whether a bar is drawn: stderr a terminal, `CI` unset, not `--quiet`.
pub fn drawn() -> bool {
    !QUIET.load(Ordering::Relaxed)
        && std::env::var_os("CI").is_none()
        && std::io::stderr().is_terminal()
}

/// A bar over `total` runs; shared by worker threads (`&Bar` is `Sync`).
pub struct Bar(Option<indicatif::ProgressBar>);

impl Bar {
    /// A bar labelled `label` (hidden where [`drawn`] says no).
    pub fn new(total: usize, label: &str) -> Self {
        if !drawn() {
            return Bar(None);
        }
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(total as u64),
            indicatif::ProgressDrawTarget::stderr(),
        );
        let style = indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {per_sec} ETA {eta} {wide_msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("#>-");
        bar.set_style(style);
        bar.set_prefix(label.to_string());
        Bar(Some(bar))
    }

    /// One more done; `what` names it.
    pub fn inc(&self, what: &str) {
        if let Some(b) = &self.0 {
            b.set_message(what.to_string());
            b.inc(1);
        }
    }

    /// `done` of the total.
    pub fn set(&self, done: usize) {
        if let Some(b) = &self.0 {
            b.set_position(done as u64);
        }
    }

    /// Done: the bar is cleared.
    pub fn finish(&self) {
        if let Some(b) = &self.0 {
            b.finish_and_clear();
        }
    }
}
