//! The sample clock of the acquisition processes: sample k is due at start + k / rate on
//! CLOCK_MONOTONIC, an absolute schedule that does not drift with the time spent per
//! sample. The clock sleeps (clock_nanosleep) until a sample is due, never spins.
//!
//! A sample taken more than a period after it was due is late. When the process fell
//! further behind than `max_backlog_ns` (it was not scheduled for a while), the samples it
//! could no longer take in time are skipped, as a sensor's buffer would overflow, and
//! counted as a gap; otherwise the backlog is taken at once and each such sample is late.

use ipc_types::clock::{monotonic_ns, sleep_until_ns};

/// The environment variable through which the supervisor gives every process of a graph
/// the same time origin (CLOCK_MONOTONIC ns), so simulated sources run one script in step.
pub const EPOCH_ENV: &str = "TELEIMP_EPOCH_NS";

/// The graph's time origin from [`EPOCH_ENV`], else now.
pub fn graph_epoch_ns() -> u64 {
    std::env::var(EPOCH_ENV)
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .filter(|&e| e <= monotonic_ns())
        .unwrap_or_else(monotonic_ns)
}

/// Sleeps (clock_nanosleep) until `due_ns`, but at most `max` (a node's wait: its heartbeat
/// goes on meanwhile); true once `due_ns` has come.
pub fn sleep_until_at_most(due_ns: u64, max: std::time::Duration) -> bool {
    let now = monotonic_ns();
    if due_ns > now {
        sleep_until_ns(due_ns.min(now.saturating_add(max.as_nanos() as u64)));
    }
    monotonic_ns() >= due_ns
}

/// What the clock says about one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Index of the sample (time = index / rate after the start).
    pub index: u64,
    /// Its due time, ns.
    pub due_ns: u64,
    /// Taken more than one period after it was due.
    pub late: bool,
    /// Samples skipped just before this one.
    pub skipped: u64,
}

/// An absolute-time sample clock.
#[derive(Debug, Clone)]
pub struct SampleClock {
    start_ns: u64,
    rate_hz: f64,
    next: u64,
    pub max_backlog_ns: u64,
    /// Samples per wake-up (see [`SampleClock::in_frames`]).
    frame: u64,
}

impl SampleClock {
    /// Sample 0 due at `start_ns`; the default backlog is 50 ms.
    pub fn new(rate_hz: f64, start_ns: u64) -> Self {
        Self {
            start_ns,
            rate_hz,
            next: 0,
            max_backlog_ns: 50_000_000,
            frame: 1,
        }
    }

    /// Takes the samples `frame` at a time: [`SampleClock::wait_frame`] wakes when the last
    /// sample of the next frame is due, and a sample is late only when taken more than a
    /// frame after it was due. Fewer wake-ups for a fast stream (2 kHz EMG in 1 ms frames),
    /// every sample still taken, on its own due time.
    pub fn in_frames(mut self, frame: u64) -> Self {
        self.frame = frame.max(1);
        self
    }

    /// Starts with the sample due first at or after `now_ns` (a clock joining a running
    /// epoch does not count the samples before it as skipped).
    pub fn starting_at(mut self, now_ns: u64) -> Self {
        self.next = self.index_due_after(now_ns);
        self
    }

    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// Seconds from the start to sample `index`.
    pub fn time_s(&self, index: u64) -> f64 {
        index as f64 / self.rate_hz
    }

    fn due_ns(&self, index: u64) -> u64 {
        self.start_ns + (index as f64 * 1e9 / self.rate_hz).round() as u64
    }

    fn index_due_after(&self, now_ns: u64) -> u64 {
        let since = now_ns.saturating_sub(self.start_ns) as f64;
        let mut k = (since * self.rate_hz / 1e9).floor() as u64;
        while self.due_ns(k) < now_ns {
            k += 1;
        }
        k
    }

    /// When the next sample is due, ns (a source that waits on its own, e.g. on a socket,
    /// waits until then and calls [`SampleClock::tick_at`]).
    pub fn next_due_ns(&self) -> u64 {
        self.due_ns(self.next)
    }

    /// The next sample as seen at `now_ns` (the pure part of [`SampleClock::wait`]).
    pub fn tick_at(&mut self, now_ns: u64) -> Tick {
        let mut skipped = 0;
        let due = self.due_ns(self.next);
        if now_ns > due + self.max_backlog_ns {
            let k = self
                .index_due_after(now_ns)
                .saturating_sub(1)
                .max(self.next);
            skipped = k - self.next;
            self.next = k;
        }
        let due_ns = self.due_ns(self.next);
        let period_ns = (self.frame as f64 * 1e9 / self.rate_hz) as u64;
        let tick = Tick {
            index: self.next,
            due_ns,
            late: now_ns > due_ns + period_ns,
            skipped,
        };
        self.next += 1;
        tick
    }

    /// Sleeps until the next sample is due and returns it.
    pub fn wait(&mut self) -> Tick {
        sleep_until_ns(self.next_due_ns());
        self.tick_at(monotonic_ns())
    }

    /// Sleeps until the next sample is due, but at most `max` (a node's wait: the heartbeat
    /// goes on meanwhile); the sample, once it is due.
    pub fn wait_at_most(&mut self, max: std::time::Duration) -> Option<Tick> {
        sleep_until_at_most(self.next_due_ns(), max).then(|| self.tick_at(monotonic_ns()))
    }

    /// When the last sample of the next frame is due, ns (one sample per frame: the next
    /// sample's due time).
    pub fn frame_due_ns(&self) -> u64 {
        self.due_ns(self.next + self.frame - 1)
    }

    /// Sleeps until the last sample of the next frame is due and returns the time of
    /// waking: take the samples with [`SampleClock::tick_at`] while
    /// [`SampleClock::next_due_ns`] is not after it.
    pub fn wait_frame(&mut self) -> u64 {
        sleep_until_ns(self.frame_due_ns());
        monotonic_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_late_and_skipped_samples() {
        // 200 Hz: a period of 5 ms.
        let ms = 1_000_000;
        let mut c = SampleClock::new(200.0, 1000 * ms);
        let t = c.tick_at(1000 * ms + 10_000);
        assert_eq!((t.index, t.late, t.skipped), (0, false, 0));
        let t = c.tick_at(1005 * ms + 4 * ms);
        assert_eq!((t.index, t.due_ns, t.late), (1, 1005 * ms, false));
        // 12 ms behind: taken at once, late, nothing skipped.
        let t = c.tick_at(1022 * ms);
        assert_eq!((t.index, t.late, t.skipped), (2, true, 0));
        let t = c.tick_at(1022 * ms);
        assert_eq!((t.index, t.late, t.skipped), (3, true, 0));
        // Asleep for 200 ms: the samples that cannot be caught up are skipped; the one
        // taken is the newest due.
        let t = c.tick_at(1222 * ms);
        assert_eq!((t.index, t.skipped), (44, 40));
        assert!(t.due_ns <= 1222 * ms && t.due_ns + 5 * ms > 1222 * ms);
        let t = c.tick_at(1225 * ms);
        assert_eq!((t.index, t.skipped, t.late), (45, 0, false));
        assert!((c.time_s(45) - 0.225).abs() < 1e-12);
    }

    #[test]
    fn frames_take_every_sample_and_late_means_a_frame_late() {
        let ms = 1_000_000;
        let mut c = SampleClock::new(2000.0, 0).in_frames(2);
        // Woken at the second sample's due time: both are due, neither late.
        let now = 500_000 + 20_000;
        let mut taken = vec![];
        while c.next_due_ns() <= now {
            taken.push(c.tick_at(now));
        }
        assert_eq!(taken.iter().map(|t| t.index).collect::<Vec<_>>(), [0, 1]);
        assert!(taken.iter().all(|t| !t.late && t.skipped == 0));
        // 1.2 ms after its due time a sample is more than a frame late.
        assert!(c.tick_at(ms + 1_200_000).late);
    }

    #[test]
    fn joining_a_running_epoch_skips_nothing() {
        let ms = 1_000_000;
        let mut c = SampleClock::new(2000.0, 0).starting_at(7 * ms + 1);
        let t = c.tick_at(7 * ms + 2);
        assert_eq!((t.index, t.skipped), (15, 0));
        assert_eq!(t.due_ns, 7_500_000);
    }
}
