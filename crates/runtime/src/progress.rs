//! Progress bars on stderr for the long commands (experiment, calibrate, estimate) and
//! the replay process, one style for all: indicatif draws them only when stderr is a terminal, so
//! piped output and tests see none.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `total` units (bytes, simulated seconds, steps), with a label per phase.
pub struct Progress {
    bar: ProgressBar,
    total: f64,
    done: f64,
}

/// Bar positions are integers: a whole run is this many of them.
const TICKS: u64 = 1000;

impl Progress {
    /// `enabled` false: no bar even on a terminal (short inputs).
    pub fn new(total: f64, enabled: bool) -> Self {
        let bar = if enabled {
            ProgressBar::new(TICKS)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template("[{bar:30}] {percent:>3} % {msg:<28} {elapsed}")
                .expect("a valid template")
                .progress_chars("#>-"),
        );
        Self {
            bar,
            total: total.max(1e-9),
            done: 0.0,
        }
    }

    /// `by` more units done, in phase `what`.
    pub fn advance(&mut self, by: f64, what: &str) {
        self.set(self.done + by, what);
    }

    /// `done` units done, in phase `what`.
    pub fn set(&mut self, done: f64, what: &str) {
        self.done = done;
        if self.bar.message() != what {
            self.bar.set_message(what.to_string());
        }
        let pos = ((self.done / self.total).clamp(0.0, 1.0) * TICKS as f64) as u64;
        self.bar.set_position(pos);
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
