//! Progress on stderr: a bar on a terminal, a plain line every tenth of the work otherwise
//! (a CI log, `nohup`, a pipe), and at least every [`LOG_EVERY_S`] seconds, so that long runs
//! never go silent.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use koala_localize::geometry::OutlierMethod;
use koala_scenarios::localization::Stage;

/// The longest a log bar stays silent while its work advances, seconds.
const LOG_EVERY_S: u64 = 300;

/// One unit of progress: a bar when stderr is a terminal, log lines when it is not.
pub struct Bar {
    kind: Kind,
}

enum Kind {
    Hidden,
    /// The bar, and the units it was last told were done before (see [`Bar::set_progress`]).
    Terminal(ProgressBar, AtomicU64),
    Log(LogBar),
}

/// The plain-line form: prints when the position crosses each tenth of the total, or when
/// [`LOG_EVERY_S`] have passed since the last line.
struct LogBar {
    prefix: String,
    unit: &'static str,
    total: u64,
    pos: AtomicU64,
    /// Of `pos`, the units done before this run (read back, not worked): left out of the rate.
    kept: AtomicU64,
    /// The next tenth (1..=10) to report.
    next_tenth: AtomicU64,
    /// Whole seconds after `started` when the last line was printed.
    last_line_s: AtomicU64,
    started: Instant,
}

impl LogBar {
    fn new(prefix: String, unit: &'static str, total: u64) -> Self {
        Self {
            prefix,
            unit,
            total,
            pos: AtomicU64::new(0),
            kept: AtomicU64::new(0),
            next_tenth: AtomicU64::new(1),
            last_line_s: AtomicU64::new(0),
            started: Instant::now(),
        }
    }

    fn set_position(&self, pos: u64) {
        self.pos.store(pos, Ordering::Relaxed);
        self.report(pos);
    }

    /// Counts one more unit; safe from many threads (no count is lost).
    fn inc(&self) {
        self.report(self.pos.fetch_add(1, Ordering::Relaxed) + 1);
    }

    /// Prints a line if `pos` reached a tenth not printed yet, or the last line is
    /// [`LOG_EVERY_S`] old.
    fn report(&self, pos: u64) {
        let reached = tenths(pos, self.total);
        let mut next = self.next_tenth.load(Ordering::Relaxed);
        while next <= reached {
            match self.next_tenth.compare_exchange(next, reached + 1, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => return self.print(pos),
                Err(current) => next = current,
            }
        }
        let now = self.started.elapsed().as_secs();
        let last = self.last_line_s.load(Ordering::Relaxed);
        if now >= last + LOG_EVERY_S
            && self.last_line_s.compare_exchange(last, now, Ordering::Relaxed, Ordering::Relaxed).is_ok()
        {
            eprintln!("{}", self.line(pos, self.started.elapsed().as_secs_f64()));
        }
    }

    fn print(&self, pos: u64) {
        let secs = self.started.elapsed().as_secs_f64();
        self.last_line_s.store(secs as u64, Ordering::Relaxed);
        eprintln!("{}", self.line(pos, secs));
    }

    /// `prefix pos/total unit (pct%)[, K kept from before], rate/s, secs s[, eta …]`: the rate
    /// and the ETA count only the units done in this run.
    fn line(&self, pos: u64, secs: f64) -> String {
        let kept = self.kept.load(Ordering::Relaxed).min(pos);
        let rate = if secs > 0.0 { (pos - kept) as f64 / secs } else { 0.0 };
        let unit = if self.unit.is_empty() { String::new() } else { format!(" {}", self.unit) };
        let kept_note = if kept > 0 { format!(", {kept} kept from before") } else { String::new() };
        let left = self.total.saturating_sub(pos);
        let eta = if left > 0 && rate > 0.0 {
            format!(", eta {}", duration(left as f64 / rate))
        } else {
            String::new()
        };
        format!(
            "{} {pos}/{}{unit} ({}%){kept_note}, {rate:.1}/s, {secs:.0} s{eta}",
            self.prefix,
            self.total,
            (pos * 100).checked_div(self.total).unwrap_or(100)
        )
    }
}

/// How many whole tenths of `total` `pos` has reached (10 when `total` is 0).
fn tenths(pos: u64, total: u64) -> u64 {
    (pos.min(total) * 10).checked_div(total).unwrap_or(10)
}

impl Bar {
    /// A bar with `prefix` right-aligned to `width`, counting `total` `unit`s (`unit` may be
    /// empty); hidden when `quiet`.
    pub fn new(quiet: bool, prefix: &str, width: usize, total: u64, unit: &'static str) -> Self {
        let kind = if quiet {
            Kind::Hidden
        } else if std::io::stderr().is_terminal() {
            let b = ProgressBar::new(total);
            let unit = if unit.is_empty() { String::new() } else { format!(" {unit}") };
            let template =
                format!("{{prefix:>{width}}} [{{bar:30}}] {{pos}}/{{len}}{unit} {{per_sec}} eta {{eta}}");
            if let Ok(style) = ProgressStyle::with_template(&template) {
                b.set_style(style.progress_chars("=> "));
            }
            b.set_prefix(prefix.to_owned());
            Kind::Terminal(b, AtomicU64::new(0))
        } else {
            Kind::Log(LogBar::new(format!("{prefix:>width$}"), unit, total))
        };
        Self { kind }
    }

    pub fn set_position(&self, pos: u64) {
        match &self.kind {
            Kind::Hidden => {}
            Kind::Terminal(b, _) => b.set_position(pos),
            Kind::Log(l) => l.set_position(pos),
        }
    }

    /// `pos` units done, `kept` of them done before this run (read back from a checkpoint, not
    /// worked): the rate and the ETA leave those out.
    pub fn set_progress(&self, pos: u64, kept: u64) {
        match &self.kind {
            Kind::Hidden => {}
            Kind::Terminal(b, last_kept) => {
                b.set_position(pos);
                // indicatif's ETA follows the recent steps: start it again after a jump.
                if last_kept.swap(kept, Ordering::Relaxed) != kept {
                    b.reset_eta();
                }
            }
            Kind::Log(l) => {
                l.kept.store(kept, Ordering::Relaxed);
                l.set_position(pos);
            }
        }
    }

    pub fn inc(&self) {
        match &self.kind {
            Kind::Hidden => {}
            Kind::Terminal(b, _) => b.inc(1),
            Kind::Log(l) => l.inc(),
        }
    }

    /// Clears the bar (a terminal) or does nothing more (the last tenth was logged).
    pub fn finish(&self) {
        if let Kind::Terminal(b, _) = &self.kind {
            b.finish_and_clear();
        }
    }
}

/// Draws one bar per localization stage on stderr (nothing with `--json`), and, for a whole
/// run, what was resumed, what remains and when it should end.
pub struct StageBar {
    quiet: bool,
    bar: Mutex<Option<Bar>>,
    overall: Mutex<Overall>,
}

/// The whole run's frames, for its ETA.
struct Overall {
    /// Frames to extract in all, when a plan was given.
    total: Option<u64>,
    /// Frames of the stages finished so far.
    finished: u64,
    /// Frames of the stage under way.
    current: u64,
    started: Instant,
}

impl StageBar {
    pub fn new(quiet: bool) -> Self {
        let overall = Overall { total: None, finished: 0, current: 0, started: Instant::now() };
        Self { quiet, bar: Mutex::new(None), overall: Mutex::new(overall) }
    }

    pub fn update(&self, stage: Stage<'_>) {
        if let Stage::Unposed { run, frames } = stage {
            // A warning, printed with --json too: the map lacks these frames.
            eprintln!(
                "warning: mapping run `{run}`: {frames} frames have no recorded pose and are left out of the map"
            );
            return;
        }
        if self.quiet {
            return;
        }
        let Ok(mut bar) = self.bar.lock() else { return };
        match stage {
            Stage::Plan { runs, resumed, frames } => {
                if let Ok(mut o) = self.overall.lock() {
                    *o = Overall { total: Some(frames), finished: 0, current: 0, started: Instant::now() };
                }
                if resumed > 0 {
                    eprintln!(
                        "resuming: {resumed} of {runs} runs are read back from their checkpoints; {} runs (about \
                         {frames} frames) to go",
                        runs - resumed
                    );
                }
            }
            Stage::Started { what, run, total } => {
                if let Some(b) = bar.take() {
                    b.finish();
                }
                if let Some(line) = self.overall.lock().ok().and_then(|mut o| o.next_stage(total)) {
                    eprintln!("{line}");
                }
                *bar = Some(Bar::new(false, &format!("{what} {run}"), 20, total, "frames"));
            }
            Stage::Advanced { done } => {
                if let Some(b) = bar.as_ref() {
                    b.set_position(done);
                }
            }
            Stage::Resumed { what, run, frames } => {
                eprintln!("{:>20} resumed from its checkpoint ({frames} frames)", format!("{what} {run}"));
            }
            Stage::Unposed { .. } => {}
            Stage::Outliers { run, method, frames, position, heading } => {
                let name = match method {
                    OutlierMethod::WindowMean => "window mean",
                    OutlierMethod::LocalMotion => "local motion",
                };
                eprintln!(
                    "{:>20} outlier removal ({name}): {} of {frames} posed frames left out ({position} for their \
                     position, {heading} for their heading)",
                    format!("map {run}"),
                    position + heading
                );
            }
            Stage::Clustering => {
                if let Some(b) = bar.take() {
                    b.finish();
                }
                eprintln!("{:>20} clustering and indexing", "map");
            }
        }
    }

    pub fn finish(&self) {
        if let Ok(mut bar) = self.bar.lock()
            && let Some(b) = bar.take()
        {
            b.finish();
        }
    }
}

impl Overall {
    /// Starts a stage of `frames`; the line to print on where the whole run stands, once a
    /// stage has finished (so that the rate is measured).
    fn next_stage(&mut self, frames: u64) -> Option<String> {
        self.finished += self.current;
        self.current = frames;
        let total = self.total?;
        if self.finished == 0 {
            return None;
        }
        let secs = self.started.elapsed().as_secs_f64();
        let left = total.saturating_sub(self.finished);
        let eta = secs / self.finished as f64 * left as f64;
        Some(format!("{:>20} {} of about {total} frames done, eta {}", "run", self.finished, duration(eta)))
    }
}

/// `s` seconds as `1 h 05 min`, `12 min 30 s` or `40 s`.
fn duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s % 3600 / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_whole_run_reports_after_its_first_stage_and_durations_read_well() {
        let mut o = Overall { total: Some(300), finished: 0, current: 0, started: Instant::now() };
        assert_eq!(o.next_stage(100), None, "no rate before a stage has finished");
        let line = o.next_stage(200).unwrap();
        assert!(line.contains("100 of about 300 frames done, eta"), "{line}");
        assert_eq!(duration(40.4), "40 s");
        assert_eq!(duration(750.0), "12 min 30 s");
        assert_eq!(duration(3900.0), "1 h 05 min");
        assert_eq!(duration(f64::NAN), "0 s");
    }

    #[test]
    fn tenths_counts_whole_tenths_and_caps_at_ten() {
        assert_eq!(tenths(0, 100), 0);
        assert_eq!(tenths(9, 100), 0);
        assert_eq!(tenths(10, 100), 1);
        assert_eq!(tenths(99, 100), 9);
        assert_eq!(tenths(100, 100), 10);
        assert_eq!(tenths(250, 100), 10);
        assert_eq!(tenths(0, 0), 10);
        assert_eq!(tenths(2, 3), 6);
    }

    #[test]
    fn log_bar_reports_each_tenth_once() {
        let l = LogBar::new("map".into(), "frames", 20);
        l.set_position(1);
        assert_eq!(l.next_tenth.load(Ordering::Relaxed), 1, "no tenth reached yet");
        l.set_position(2);
        assert_eq!(l.next_tenth.load(Ordering::Relaxed), 2);
        l.set_position(2);
        assert_eq!(l.next_tenth.load(Ordering::Relaxed), 2, "the same tenth is not logged twice");
        l.set_position(11);
        assert_eq!(l.next_tenth.load(Ordering::Relaxed), 6, "skipped tenths make one line");
        assert!(
            l.line(11, 1.0).starts_with("map 11/20 frames (55%), 11.0/s, 1 s, eta"),
            "{}",
            l.line(11, 1.0)
        );
    }

    #[test]
    fn log_bar_rates_and_etas_leave_out_the_work_kept_from_before() {
        let l = LogBar::new("floor map views".into(), "views", 100);
        l.kept.store(40, Ordering::Relaxed);
        // 60 done, 40 of them read back: 20 worked in 10 s, 40 left at 2 a second.
        let line = l.line(60, 10.0);
        assert_eq!(line, "floor map views 60/100 views (60%), 40 kept from before, 2.0/s, 10 s, eta 20 s");
        assert!(!l.line(100, 10.0).contains("eta"), "no eta once done");
        assert!(!LogBar::new("x".into(), "", 5).line(0, 0.0).contains("eta"), "no eta without a rate");
    }

    #[test]
    fn log_bar_counts_every_inc_from_many_threads() {
        let l = LogBar::new("bench".into(), "", 4000);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| (0..1000).for_each(|_| l.inc()));
            }
        });
        assert_eq!(l.pos.load(Ordering::Relaxed), 4000);
        assert_eq!(l.next_tenth.load(Ordering::Relaxed), 11, "every tenth reported");
    }
}
