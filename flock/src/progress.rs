//! Progress on long work: a bar with rate and ETA on a terminal, plain periodic lines
//! when standard error is not a terminal (CI logs, pipes).

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// A progress report of one long job on standard error: a bar or periodic lines.
pub struct Reporter {
    bar: Option<ProgressBar>,
    label: String,
    total: u64,
    unit: &'static str,
    started: Instant,
    last_line: Instant,
    every: Duration,
    /// Units that were done before this run (resumed work): not part of the rate.
    carried: u64,
}

impl Reporter {
    /// `total` units of work (e.g. episodes); lines every `every` when not on a terminal.
    pub fn new(label: &str, total: u64, unit: &'static str) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::new(total);
            b.set_style(
                ProgressStyle::with_template(&format!(
                    "{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{per_sec}} ETA {{eta}} {{msg}}"
                ))
                .expect("valid template")
                .progress_chars("=> "),
            );
            b.set_prefix(label.to_string());
            b
        });
        Reporter {
            bar,
            label: label.to_string(),
            total,
            unit,
            started: Instant::now(),
            last_line: Instant::now(),
            every: Duration::from_secs(10),
            carried: 0,
        }
    }

    /// Counts `units` as done before this run started (a finished or checkpointed job an
    /// experiment resumes), so that the rate and the ETA measure this run's work alone.
    pub fn carry(&mut self, units: u64) {
        self.carried += units;
        if let Some(b) = &self.bar {
            // indicatif's rate counts from the position it is first given.
            b.reset_eta();
        }
    }

    /// Reports `done` units and a short message.
    pub fn update(&mut self, done: u64, msg: &str) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(msg.to_string());
            return;
        }
        if self.last_line.elapsed() >= self.every || done == self.total {
            self.last_line = Instant::now();
            let t = self.started.elapsed().as_secs_f64();
            let rate = done.saturating_sub(self.carried) as f64 / t.max(1e-9);
            let eta = if rate > 0.0 {
                format!("{:.0} s", self.total.saturating_sub(done) as f64 / rate)
            } else {
                "?".to_string()
            };
            eprintln!(
                "{}: {done}/{} {} ({rate:.1}/s, {t:.0} s elapsed, ETA {eta}) {msg}",
                self.label, self.total, self.unit
            );
        }
    }

    /// Ends the report with `msg` (on a terminal, the bar stays with it).
    pub fn finish(&self, msg: &str) {
        match &self.bar {
            Some(b) => b.finish_with_message(msg.to_string()),
            None => eprintln!("{}: done in {:.1} s {msg}", self.label, self.started.elapsed().as_secs_f64()),
        }
    }
}
