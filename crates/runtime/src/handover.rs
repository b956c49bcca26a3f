//! The hot-swap handover of a stream between two instances of one process (the stiffness
//! estimator): how both number the same input, which seqs each publishes, and how the
//! window moves at a boundary so that the consumers see every seq once.
//!
//! Pure: the estimator applies a [`Window`] to what it computes, the supervisor chooses the
//! boundary and sends the two windows of [`Window::handover`].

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

#[cfg(test)]
mod tests {
    use super::*;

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
