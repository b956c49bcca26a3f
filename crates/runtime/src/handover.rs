//! The hot-swap handover of a stream between two instances of one process (the stiffness
//! estimator): how both number the same input, which seqs each publishes, and how the
//! window moves at a boundary so that the consumers see every seq once.
//!
//! Pure: the estimator applies a [`Window`] to what it computes, the supervisor chooses the
//! boundary and sends the two windows of [`Window::handover`]. [`Bookkeeping`] is an
//! estimator instance's side of it all: which input it takes, where each estimate goes,
//! what its heartbeat counts and says.

use ipc_types::{process_state, EstimatorCommand, EstimatorCounters};

/// The seqs an instance publishes on the main service: `from <= seq <= until`; the others
/// go to the standby service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub from: u64,
    pub until: u64,
}

impl Window {
    /// A running instance: every seq.
    pub const ALL: Window = Window {
        from: 0,
        until: u64::MAX,
    };
    /// A standby candidate: none.
    pub const NONE: Window = Window {
        from: u64::MAX,
        until: u64::MAX,
    };

    pub fn contains(&self, seq: u64) -> bool {
        self.from <= seq && seq <= self.until
    }

    /// True if moving to `next` comes too late for an instance that has already computed
    /// up to seq `last`: a new start that has passed, or a new end already exceeded.
    pub fn too_late(&self, next: &Window, last: Option<u64>) -> bool {
        last.is_some_and(|last| {
            (next.from != self.from && next.from <= last)
                || (next.until != self.until && next.until < last)
        })
    }

    /// The windows of a handover at `boundary`: the old instance publishes up to it, the
    /// new one from the seq after it.
    pub fn handover(boundary: u64) -> (Window, Window) {
        (
            Window {
                from: 0,
                until: boundary,
            },
            Window {
                from: boundary + 1,
                until: u64::MAX,
            },
        )
    }
}

/// One instance's side of a handover: its window, the last seq it computed, and how many of
/// the supervisor's commands came too late for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Instance {
    pub window: Window,
    pub last: Option<u64>,
    pub late_commands: u64,
}

impl Instance {
    /// A running instance (every seq), or a standby candidate (none).
    pub fn new(standby: bool) -> Self {
        Self {
            window: if standby { Window::NONE } else { Window::ALL },
            last: None,
            late_commands: 0,
        }
    }

    /// The supervisor's command: `next` is the window from now on; counted when it comes
    /// too late for what was already computed ([`Window::too_late`]).
    pub fn command(&mut self, next: Window) {
        self.late_commands += self.window.too_late(&next, self.last) as u64;
        self.window = next;
    }

    /// Seq `seq` computed: true if it goes to the main service, false for standby.
    pub fn computed(&mut self, seq: u64) -> bool {
        self.last = Some(seq);
        self.window.contains(seq)
    }

    /// Whether the instance publishes on the main service now (before its first estimate:
    /// unless it started in standby).
    pub fn active(&self) -> bool {
        self.last
            .map_or(self.window.from == 0, |s| self.window.contains(s))
    }
}

/// The seq of the estimate that ends on input sample `sample_seq`: estimates end on odd
/// samples (one estimate per two samples, 2 kHz EMG to 1 kHz), numbered `sample_seq / 2`,
/// so every instance numbers the same input the same way. `None` for an even sample.
pub fn estimate_seq(sample_seq: u64) -> Option<u64> {
    (sample_seq % 2 == 1).then_some(sample_seq / 2)
}

/// Where an input sample stands against the newest one processed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// Newer: process it; `gaps` samples were lost before it.
    Next { gaps: u64 },
    /// A lower seq but a newer origin: the source started over (process it).
    SourceRestart,
    /// Already processed (the service's history replayed after a reconnect): skip it.
    AlreadySeen,
}

/// Classifies a sample of `seq` and `origin_ns` after the newest processed, `last` (its seq
/// and origin_ns; `None` before the first).
pub fn arrival(last: Option<(u64, u64)>, seq: u64, origin_ns: u64) -> Arrival {
    match last {
        None => Arrival::Next { gaps: 0 },
        Some((prev, _)) if seq > prev => Arrival::Next {
            gaps: seq - prev - 1,
        },
        Some((_, prev_origin)) if origin_ns > prev_origin => Arrival::SourceRestart,
        Some(_) => Arrival::AlreadySeen,
    }
}

/// Where an estimate goes (the value is the index of its port in an instance's pair).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// The main service (its window holds the seq).
    Main = 0,
    /// The standby service.
    Standby = 1,
}

/// One estimator instance's bookkeeping around its per-sample chain: which input samples it
/// takes ([`arrival`]), where each estimate goes ([`Instance`]), what its heartbeat counts
/// ([`EstimatorCounters`]) and says (running or standby), and when that must go out at
/// once.
#[derive(Debug, Clone)]
pub struct Bookkeeping {
    /// This instance's id (`--instance`): the commands for it, the estimates it signs.
    pub id: u64,
    pub instance: Instance,
    /// Input and output counts; the window's part is filled in by [`Bookkeeping::counters`].
    pub counts: EstimatorCounters,
    /// seq and origin_ns of the newest input sample processed.
    last: Option<(u64, u64)>,
    /// The state and window the heartbeat last said.
    reported: (u64, Window),
}

impl Bookkeeping {
    /// A running instance, or a standby candidate.
    pub fn new(id: u64, standby: bool) -> Self {
        let instance = Instance::new(standby);
        Self {
            id,
            instance,
            counts: EstimatorCounters::default(),
            last: None,
            reported: (process_state::STARTING, instance.window),
        }
    }

    /// A command of the supervisor: applied if it is for this instance.
    pub fn command(&mut self, c: &EstimatorCommand) {
        if c.instance == self.id {
            let (from, until) = (c.publish_from, c.publish_until);
            self.instance.command(Window { from, until });
        }
    }

    /// An input sample of `seq` and `origin_ns`, counted with the gaps before it or a
    /// restart of the source: `None` if it was already processed (skip it), else the seq of
    /// the estimate that ends on it, if one does ([`estimate_seq`]).
    pub fn accept(&mut self, seq: u64, origin_ns: u64) -> Option<Option<u64>> {
        let c = &mut self.counts;
        match arrival(self.last, seq, origin_ns) {
            Arrival::Next { gaps } => c.gaps += gaps,
            Arrival::SourceRestart => c.source_restarts += 1,
            Arrival::AlreadySeen => return None,
        }
        self.last = Some((seq, origin_ns));
        c.samples += 1;
        Some(estimate_seq(seq))
    }

    /// The estimate of `seq` computed: where it goes (counted).
    pub fn route(&mut self, seq: u64) -> Route {
        if self.instance.computed(seq) {
            self.counts.estimates += 1;
            Route::Main
        } else {
            self.counts.standby_estimates += 1;
            Route::Standby
        }
    }

    /// The heartbeat's state: running while the instance publishes on the main service.
    pub fn state(&self) -> u64 {
        if self.instance.active() {
            process_state::RUNNING
        } else {
            process_state::STANDBY
        }
    }

    /// Whether the heartbeat must go out at once: the state or the window changed since it
    /// was last asked (the handover: standby -> running, a window moved).
    pub fn heartbeat_due(&mut self) -> bool {
        let now = (self.state(), self.instance.window);
        let due = now != self.reported;
        self.reported = now;
        due
    }

    /// The exit summary.
    pub fn summary(&self) -> String {
        let c = &self.counts;
        let (samples, estimates, gaps) = (c.samples, c.estimates, c.gaps);
        format!("stopped after {samples} samples, {estimates} estimates, {gaps} gaps")
    }

    /// The heartbeat's counters: the counts with the window and the newest seq computed.
    pub fn counters(&self) -> EstimatorCounters {
        let i = &self.instance;
        EstimatorCounters {
            last_seq: i.last.unwrap_or(0),
            publish_from: i.window.from,
            publish_until: i.window.until,
            late_commands: i.late_commands,
            ..self.counts
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(instance: u64, w: Window) -> EstimatorCommand {
        EstimatorCommand {
            instance,
            publish_from: w.from,
            publish_until: w.until,
            ..Default::default()
        }
    }

    #[test]
    fn bookkeeping_counts_input_routes_estimates_and_reports_changes() {
        let mut b = Bookkeeping::new(7, true);
        assert_eq!(b.state(), process_state::STANDBY);
        assert!(
            b.heartbeat_due(),
            "the first heartbeat says standby at once"
        );
        assert!(!b.heartbeat_due());
        // Input: in order, a gap of 2, a repeat (skipped), a restart of the source.
        assert_eq!(b.accept(1, 10), Some(Some(0)));
        assert_eq!(b.accept(2, 20), Some(None));
        assert_eq!(b.accept(5, 50), Some(Some(2)));
        assert_eq!((b.accept(5, 50), b.accept(3, 30)), (None, None));
        assert_eq!(b.accept(0, 60), Some(None));
        let c = b.counters();
        assert_eq!((c.samples, c.gaps, c.source_restarts), (4, 2, 1));
        assert_eq!(b.summary(), "stopped after 4 samples, 0 estimates, 2 gaps");
        // Commands for another instance are not this one's.
        let (old, new) = Window::handover(10);
        b.command(&command(8, new));
        assert_eq!(b.instance.window, Window::NONE);
        assert!(!b.heartbeat_due());
        b.command(&command(7, new));
        assert!(b.heartbeat_due(), "a moved window is reported at once");
        assert_eq!(b.route(10), Route::Standby);
        assert!(!b.heartbeat_due());
        assert_eq!(b.route(11), Route::Main);
        assert_eq!(b.state(), process_state::RUNNING);
        assert!(b.heartbeat_due(), "standby -> running is reported at once");
        let c = b.counters();
        assert_eq!((c.estimates, c.standby_estimates, c.last_seq), (1, 1, 11));
        assert_eq!(
            (c.publish_from, c.publish_until, c.late_commands),
            (11, u64::MAX, 0)
        );
        // The running side: its end at 10 comes after 11 was computed.
        let mut r = Bookkeeping::new(1, false);
        assert_eq!(r.state(), process_state::RUNNING);
        assert_eq!(r.route(11), Route::Main);
        r.command(&command(1, old));
        assert_eq!(r.counters().late_commands, 1);
        assert_eq!(r.route(12), Route::Standby);
        assert_eq!(r.state(), process_state::STANDBY);
    }

    #[test]
    fn an_instance_follows_its_window_and_counts_late_commands() {
        let mut standby = Instance::new(true);
        assert!(!standby.active());
        assert!(!standby.computed(10));
        let (old, new) = Window::handover(20);
        standby.command(new);
        assert_eq!(standby.late_commands, 0);
        assert!(!standby.active() && !standby.computed(20));
        assert!(standby.computed(21) && standby.active());
        let mut running = Instance::new(false);
        assert!(running.active() && running.computed(25));
        // The end at 20 comes after 25 was computed: too late.
        running.command(old);
        assert_eq!(running.late_commands, 1);
        assert!(!running.active() && !running.computed(26));
    }

    #[test]
    fn a_handover_gives_every_seq_to_exactly_one_instance() {
        for boundary in [0, 1, 49, 1_000_000] {
            let (old, new) = Window::handover(boundary);
            for seq in boundary.saturating_sub(3)..boundary + 4 {
                assert!(old.contains(seq) ^ new.contains(seq), "seq {seq}");
            }
            assert!(old.contains(boundary) && new.contains(boundary + 1));
        }
        assert!(Window::ALL.contains(0) && Window::ALL.contains(u64::MAX));
        assert!(!Window::NONE.contains(0) && !Window::NONE.contains(u64::MAX - 1));
    }

    #[test]
    fn a_window_that_moves_behind_what_was_computed_is_too_late() {
        let (old, new) = Window::handover(100);
        // The old instance has computed up to 99: ending at 100 is in time, at 98 not.
        assert!(!Window::ALL.too_late(&old, Some(99)));
        assert!(!Window::ALL.too_late(&old, Some(100)));
        assert!(Window::ALL.too_late(&old, Some(101)));
        // The candidate must start after what it has already computed.
        assert!(!Window::NONE.too_late(&new, Some(100)));
        assert!(Window::NONE.too_late(&new, Some(101)));
        // Nothing computed yet: never too late; an unchanged window: never too late.
        assert!(!Window::ALL.too_late(&old, None));
        assert!(!old.too_late(&old, Some(1_000)));
    }

    #[test]
    fn estimates_are_numbered_by_the_odd_sample_they_end_on() {
        assert_eq!(estimate_seq(0), None);
        assert_eq!(estimate_seq(1), Some(0));
        assert_eq!(estimate_seq(2), None);
        assert_eq!(estimate_seq(201), Some(100));
        // Two instances that start on different samples agree on every seq they share.
        let a: Vec<_> = (10..40).filter_map(estimate_seq).collect();
        let b: Vec<_> = (17..40).filter_map(estimate_seq).collect();
        assert!(b.iter().all(|s| a.contains(s)));
    }

    #[test]
    fn arrivals_tell_gaps_restarts_and_repeats_apart() {
        assert_eq!(arrival(None, 7, 70), Arrival::Next { gaps: 0 });
        assert_eq!(arrival(Some((7, 70)), 8, 80), Arrival::Next { gaps: 0 });
        assert_eq!(arrival(Some((7, 70)), 10, 100), Arrival::Next { gaps: 2 });
        assert_eq!(arrival(Some((7, 70)), 0, 200), Arrival::SourceRestart);
        assert_eq!(arrival(Some((7, 70)), 5, 50), Arrival::AlreadySeen);
        assert_eq!(arrival(Some((7, 70)), 7, 70), Arrival::AlreadySeen);
    }
}
