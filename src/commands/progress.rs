//! The CLI's [`Reporter`]: a bar on a terminal, a log line every few seconds in a batch job
//! (stderr not a terminal, as under Slurm), nothing with `--quiet`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use vln::results::EpisodeRecord;
use vln::run::progress::Reporter;

/// Seconds between log lines when stderr is not a terminal.
const LOG_EVERY: Duration = Duration::from_secs(30);

pub struct Progress {
    quiet: bool,
    terminal: bool,
    bar: Mutex<Option<ProgressBar>>,
    name: Mutex<String>,
    total: AtomicUsize,
    done: AtomicUsize,
    scored: AtomicUsize,
    successes: AtomicUsize,
    started: Mutex<Instant>,
    last_log: Mutex<Instant>,
}

impl Progress {
    pub fn new(quiet: bool) -> Self {
        let now = Instant::now();
        Progress {
            quiet,
            terminal: std::io::stderr().is_terminal(),
            bar: Mutex::new(None),
            name: Mutex::new(String::new()),
            total: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
            scored: AtomicUsize::new(0),
            successes: AtomicUsize::new(0),
            started: Mutex::new(now),
            last_log: Mutex::new(now),
        }
    }

    fn running_sr(&self) -> String {
        let scored = self.scored.load(Ordering::Relaxed);
        if scored == 0 {
            "SR –".into()
        } else {
            format!("SR {:.1}%", 100.0 * self.successes.load(Ordering::Relaxed) as f64 / scored as f64)
        }
    }

    fn log_line(&self) {
        let (done, total) = (self.done.load(Ordering::Relaxed), self.total.load(Ordering::Relaxed));
        let secs = self.started.lock().map(|s| s.elapsed().as_secs_f64()).unwrap_or(0.0);
        let rate = done as f64 / secs.max(1e-9);
        let eta = if rate > 0.0 { format!("{:.0} s", total.saturating_sub(done) as f64 / rate) } else { "?".into() };
        let name = self.name.lock().map(|n| n.clone()).unwrap_or_default();
        errln!("{name}: {done}/{total} episodes, {rate:.2} episodes/s, elapsed {secs:.0} s, ETA {eta}, {}", self.running_sr());
    }
}

impl Reporter for Progress {
    fn start(&self, name: &str, total: usize, done: usize) {
        self.total.store(total, Ordering::Relaxed);
        self.done.store(done, Ordering::Relaxed);
        self.scored.store(0, Ordering::Relaxed);
        self.successes.store(0, Ordering::Relaxed);
        if let Ok(mut n) = self.name.lock() {
            *n = name.to_string();
        }
        let now = Instant::now();
        if let (Ok(mut s), Ok(mut l)) = (self.started.lock(), self.last_log.lock()) {
            (*s, *l) = (now, now);
        }
        if self.quiet || !self.terminal {
            return;
        }
        let bar = ProgressBar::with_draw_target(Some(total as u64), ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} episodes  {per_sec:.1}  elapsed {elapsed}  ETA {eta}  {msg}") {
            bar.set_style(style);
        }
        bar.set_prefix(name.to_string());
        bar.set_position(done as u64);
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(bar);
        }
    }

    fn episode(&self, record: &EpisodeRecord) {
        self.done.fetch_add(1, Ordering::Relaxed);
        if let Some(ok) = record.succeeded() {
            self.scored.fetch_add(1, Ordering::Relaxed);
            if ok {
                self.successes.fetch_add(1, Ordering::Relaxed);
            }
        }
        if self.quiet {
            return;
        }
        if let Ok(b) = self.bar.lock() {
            if let Some(bar) = b.as_ref() {
                bar.inc(1);
                bar.set_message(self.running_sr());
                return;
            }
        }
        let due = self.last_log.lock().map(|mut l| {
            let due = l.elapsed() >= LOG_EVERY;
            if due {
                *l = Instant::now();
            }
            due
        });
        if due.unwrap_or(false) {
            self.log_line();
        }
    }

    fn finish(&self) {
        if let Ok(mut b) = self.bar.lock() {
            if let Some(bar) = b.take() {
                bar.finish_and_clear();
            }
        }
        if !self.quiet && !self.terminal {
            self.log_line();
        }
    }
}
