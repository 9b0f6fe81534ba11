//! A progress bar for the localization stages.

use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};
use koala_scenarios::localization::Stage;

/// Draws one bar per stage on stderr (nothing with `--json`).
pub struct StageBar {
    quiet: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl StageBar {
    pub fn new(quiet: bool) -> Self {
        Self { quiet, bar: Mutex::new(None) }
    }

    pub fn update(&self, stage: Stage<'_>) {
        if self.quiet {
            return;
        }
        let Ok(mut bar) = self.bar.lock() else { return };
        match stage {
            Stage::Started { what, run, total } => {
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
                let b = ProgressBar::new(total);
                if let Ok(style) = ProgressStyle::with_template(
                    "{prefix:>20} [{bar:30}] {pos}/{len} frames {per_sec} eta {eta}",
                ) {
                    b.set_style(style.progress_chars("=> "));
                }
                b.set_prefix(format!("{what} {run}"));
                *bar = Some(b);
            }
            Stage::Advanced { done } => {
                if let Some(b) = bar.as_ref() {
                    b.set_position(done);
                }
            }
            Stage::Clustering => {
                if let Some(b) = bar.take() {
                    b.finish_and_clear();
                }
                eprintln!("{:>20} clustering and indexing", "map");
            }
        }
    }

    pub fn finish(&self) {
        if let Ok(mut bar) = self.bar.lock()
            && let Some(b) = bar.take()
        {
            b.finish_and_clear();
        }
    }
}
