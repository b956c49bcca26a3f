//! The hot-swap handover of a stream between two instances of one process (the stiffness
//! estimator): how both number the same input, which seqs each publishes, and how the
//! window moves at a boundary so that the consumers see every seq once, and in order.
//!
//! Pure: the estimator applies a [`Window`] to what it computes, the supervisor chooses the
//! boundary and sends the two windows of [`Window::handover`]. The windows alone give every
//! seq to one instance; the order on the main service is the [`Gate`]'s: the new instance
//! holds its first estimates back until the old one's last is out, so a slow old instance
//! cannot publish its end after the new one's start. [`Bookkeeping`] is an estimator
//! instance's side of it all: which input it takes, where and when each estimate goes, what
//! its heartbeat counts and says.
//!
//! Not for the processes' I/O: the estimator and the supervisor (`teleimp swap`) publish
//! and send what this decides.

use std::time::Duration;

use ipc_types::{process_state, EstimatorCommand, EstimatorCounters, StiffnessEstimate};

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
    /// up to seq `last`: a new start that has passed, or a new end already exceeded. A
    /// start of 0 is never late: it is no handover's start but "from now on, whatever came
    /// before" (the old side of a handover whose own window began at an earlier swap's
    /// boundary; a candidate that takes over from an instance that ended).
    pub fn too_late(&self, next: &Window, last: Option<u64>) -> bool {
        last.is_some_and(|last| {
            (next.from != self.from && next.from != 0 && next.from <= last)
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

/// At most how many estimates a new instance holds back at the start of its window while
/// it waits for the old instance's last one on the main service (100 ms of a 1 kHz
/// stream). An old instance that far behind (stalled, or gone) is waited for no longer.
pub const HOLD_MAX: usize = 100;
/// How long an instance that holds estimates back sleeps at most before it looks at the main
/// service again.
pub const HOLD_POLL: Duration = Duration::from_micros(200);

/// The order of the main service across a handover. The windows give every seq to one
/// instance, but the old one may be slower than the new: the new instance holds the
/// estimates of its window back (at most `max`, allocated once) until it has seen the seq
/// before its window's start on the main service, or until it has held `max` (then it
/// waits no longer), and then sends them in order. And in a handover's windows (any but
/// [`Window::ALL`]) an instance does not send a seq on the main service that another one
/// has already sent there (a repeat, or one out of order: the old instance, later still
/// than the hold-back): it is dropped as superseded.
///
/// A window that starts at 0 never waits; [`Window::ALL`] (an instance without a handover)
/// sends every seq, whatever else is on the main service.
#[derive(Debug, Clone)]
pub struct Gate<T> {
    held: Vec<(u64, T)>,
    max: usize,
    /// The newest seq another instance sent on the main service.
    newest_other: Option<u64>,
    /// The window start that was waited for long enough.
    gave_up: Option<u64>,
    /// Estimates held back, hold-backs ended by `max`, estimates dropped as superseded.
    pub held_back: u64,
    pub hold_timeouts: u64,
    pub superseded: u64,
}

impl<T: Copy> Gate<T> {
    /// A gate that holds at most `max` (at least 1) estimates back.
    pub fn new(max: usize) -> Self {
        let max = max.max(1);
        Self {
            held: Vec::with_capacity(max),
            max,
            newest_other: None,
            gave_up: None,
            held_back: 0,
            hold_timeouts: 0,
            superseded: 0,
        }
    }

    /// Another instance sent `seq` on the main service.
    pub fn seen(&mut self, seq: u64) {
        self.newest_other = Some(self.newest_other.map_or(seq, |n| n.max(seq)));
    }

    /// The input started over, and with it the seqs: what was seen orders nothing now, and
    /// the seq before the start of window `w` is not waited for.
    pub fn restart(&mut self, w: &Window) {
        self.newest_other = None;
        self.gave_up = Some(w.from);
    }

    /// Whether estimates are held back now.
    pub fn holding(&self) -> bool {
        !self.held.is_empty()
    }

    /// Whether the estimates of window `w` wait: it starts after 0 and neither the seq
    /// before its start was seen on the main service nor was it waited for long enough.
    pub fn waits(&self, w: &Window) -> bool {
        w.from != 0
            && w.from != u64::MAX
            && self.gave_up != Some(w.from)
            && self.newest_other.is_none_or(|n| n + 1 < w.from)
    }

    /// The estimate `sample` of `seq` computed, with window `w`: `out(route, seq, sample)`
    /// now, after the held ones (standby outside `w`), or held back; or dropped as
    /// superseded.
    pub fn publish<E>(
        &mut self,
        w: &Window,
        seq: u64,
        sample: T,
        out: &mut impl FnMut(Route, u64, T) -> Result<(), E>,
    ) -> Result<(), E> {
        if w.contains(seq) && self.waits(w) {
            if self.held.len() < self.max {
                self.held.push((seq, sample));
                self.held_back += 1;
                return Ok(());
            }
            // Held long enough: the old instance is not waited for any longer.
            self.hold_timeouts += 1;
            self.gave_up = Some(w.from);
        }
        self.release(w, out)?;
        self.send(w, seq, sample, out)
    }

    /// Sends the held estimates, in seq order, once window `w` does not wait (any longer):
    /// after [`Gate::seen`], and after the window moved.
    pub fn release<E>(
        &mut self,
        w: &Window,
        out: &mut impl FnMut(Route, u64, T) -> Result<(), E>,
    ) -> Result<(), E> {
        if self.held.is_empty() || self.waits(w) {
            return Ok(());
        }
        let mut result = Ok(());
        for i in 0..self.held.len() {
            let (seq, sample) = self.held[i];
            if result.is_ok() {
                result = self.send(w, seq, sample, out);
            }
        }
        self.held.clear();
        result
    }

    fn send<E>(
        &mut self,
        w: &Window,
        seq: u64,
        sample: T,
        out: &mut impl FnMut(Route, u64, T) -> Result<(), E>,
    ) -> Result<(), E> {
        if !w.contains(seq) {
            out(Route::Standby, seq, sample)
        } else if *w != Window::ALL && self.newest_other.is_some_and(|n| seq <= n) {
            self.superseded += 1;
            Ok(())
        } else {
            out(Route::Main, seq, sample)
        }
    }
}

/// One estimator instance's bookkeeping around its per-sample chain: which input samples it
/// takes ([`arrival`]), where each estimate goes ([`Instance`]) and when ([`Gate`]), what
/// its heartbeat counts ([`EstimatorCounters`]) and says (running or standby), and when that
/// must go out at once.
#[derive(Debug, Clone)]
pub struct Bookkeeping {
    /// This instance's id (`--instance`): the commands for it, the estimates it signs.
    pub id: u64,
    pub instance: Instance,
    pub gate: Gate<StiffnessEstimate>,
    /// Input and output counts; the window's and the gate's are added by
    /// [`Bookkeeping::counters`].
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
            gate: Gate::new(HOLD_MAX),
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
            Arrival::SourceRestart => {
                c.source_restarts += 1;
                self.gate.restart(&self.instance.window);
            }
            Arrival::AlreadySeen => return None,
        }
        self.last = Some((seq, origin_ns));
        c.samples += 1;
        Some(estimate_seq(seq))
    }

    /// An estimate on the main service (this instance's own included).
    pub fn seen(&mut self, e: &StiffnessEstimate) {
        if e.instance != self.id {
            self.gate.seen(e.header.seq);
        }
    }

    /// The estimate `e` of `seq` computed: `out(route, seq, e)` now (counted), later
    /// ([`Bookkeeping::release`]) or never (superseded), as the window and the [`Gate`] say.
    pub fn publish<E>(
        &mut self,
        seq: u64,
        e: StiffnessEstimate,
        out: impl FnMut(Route, u64, StiffnessEstimate) -> Result<(), E>,
    ) -> Result<(), E> {
        self.instance.computed(seq);
        let w = self.instance.window;
        self.gate
            .publish(&w, seq, e, &mut counted(&mut self.counts, out))
    }

    /// Sends the estimates held back once they need not wait (any longer): after
    /// [`Bookkeeping::seen`] and the commands.
    pub fn release<E>(
        &mut self,
        out: impl FnMut(Route, u64, StiffnessEstimate) -> Result<(), E>,
    ) -> Result<(), E> {
        let w = self.instance.window;
        self.gate.release(&w, &mut counted(&mut self.counts, out))
    }

    /// How long the instance may sleep at most: `max`, or [`HOLD_POLL`] while it holds
    /// estimates back; and whether it has something to do after that sleep in any case (look
    /// at the main service again for what it holds back).
    pub fn sleep(&self, max: Duration) -> (Duration, bool) {
        if self.gate.holding() {
            (max.min(HOLD_POLL), true)
        } else {
            (max, false)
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
            held_back: self.gate.held_back,
            hold_timeouts: self.gate.hold_timeouts,
            superseded: self.gate.superseded,
            ..self.counts
        }
    }
}

/// `out`, counting what goes to each service.
fn counted<'a, T, E>(
    counts: &'a mut EstimatorCounters,
    mut out: impl FnMut(Route, u64, T) -> Result<(), E> + 'a,
) -> impl FnMut(Route, u64, T) -> Result<(), E> + 'a {
    move |route, seq, sample| {
        match route {
            Route::Main => counts.estimates += 1,
            Route::Standby => counts.standby_estimates += 1,
        }
        out(route, seq, sample)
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
        let mut sent = Vec::new();
        let mut out = |r, seq, _e| -> Result<(), ()> {
            sent.push((r, seq));
            Ok(())
        };
        b.publish(10, estimate(7, 10), &mut out).unwrap();
        assert!(!b.heartbeat_due());
        // 11 waits for the old instance's 10 on the main service; its own do not count.
        b.publish(11, estimate(7, 11), &mut out).unwrap();
        assert_eq!(b.state(), process_state::RUNNING);
        assert!(b.heartbeat_due(), "standby -> running is reported at once");
        assert!(b.gate.holding());
        assert_eq!(b.sleep(Duration::from_millis(100)), (HOLD_POLL, true));
        b.seen(&estimate(7, 10));
        b.release(&mut out).unwrap();
        assert!(b.gate.holding());
        b.seen(&estimate(1, 10));
        b.release(&mut out).unwrap();
        assert!(!b.gate.holding());
        let max = Duration::from_millis(100);
        assert_eq!(b.sleep(max), (max, false));
        b.publish(12, estimate(7, 12), &mut out).unwrap();
        assert_eq!(
            sent,
            [(Route::Standby, 10), (Route::Main, 11), (Route::Main, 12)]
        );
        let c = b.counters();
        assert_eq!((c.estimates, c.standby_estimates, c.last_seq), (2, 1, 12));
        assert_eq!((c.held_back, c.hold_timeouts, c.superseded), (1, 0, 0));
        assert_eq!(
            (c.publish_from, c.publish_until, c.late_commands),
            (11, u64::MAX, 0)
        );
        // The running side: its end at 10 comes after 11 was computed.
        let mut r = Bookkeeping::new(1, false);
        assert_eq!(r.state(), process_state::RUNNING);
        let mut sent = Vec::new();
        let mut out = |r, seq, _e| -> Result<(), ()> {
            sent.push((r, seq));
            Ok(())
        };
        r.publish(11, estimate(1, 11), &mut out).unwrap();
        r.command(&command(1, old));
        assert_eq!(r.counters().late_commands, 1);
        r.publish(12, estimate(1, 12), &mut out).unwrap();
        assert_eq!(r.state(), process_state::STANDBY);
        assert_eq!(sent, [(Route::Main, 11), (Route::Standby, 12)]);
        // A restart of the input: the seqs start over, what was seen orders nothing now.
        let mut b = Bookkeeping::new(3, true);
        b.command(&command(3, Window::handover(1000).1));
        b.accept(4001, 100);
        b.seen(&estimate(2, 2000));
        let mut n = 0;
        let mut count = |_, _, _| -> Result<(), ()> {
            n += 1;
            Ok(())
        };
        b.publish(2000, estimate(3, 2000), &mut count).unwrap();
        assert_eq!(b.counters().superseded, 1);
        b.accept(1, 200);
        b.publish(1500, estimate(3, 1500), &mut count).unwrap();
        assert_eq!((n, b.counters().superseded), (1, 1));
    }

    fn estimate(instance: u64, seq: u64) -> StiffnessEstimate {
        let mut e = StiffnessEstimate {
            instance,
            ..Default::default()
        };
        e.header.seq = seq;
        e
    }

    /// A gate's sends: (route, seq, sample).
    type Sent = Vec<(Route, u64, u64)>;

    fn sink(sent: &mut Sent) -> impl FnMut(Route, u64, u64) -> Result<(), ()> + '_ {
        |r, seq, sample| {
            sent.push((r, seq, sample));
            Ok(())
        }
    }

    fn mains(sent: &Sent) -> Vec<u64> {
        sent.iter()
            .filter(|s| s.0 == Route::Main)
            .map(|s| s.1)
            .collect()
    }

    #[test]
    fn a_new_instance_holds_its_start_until_the_old_ones_end_is_out() {
        let (_, new) = Window::handover(10);
        let mut g = Gate::new(8);
        let mut sent = Sent::new();
        // The old instance's 9 is out, its 10 not yet.
        g.seen(9);
        for seq in 9..=13 {
            g.publish(&new, seq, seq * 100, &mut sink(&mut sent))
                .unwrap();
        }
        assert_eq!(sent, [(Route::Standby, 9, 900), (Route::Standby, 10, 1000)]);
        assert!(g.holding() && g.waits(&new));
        g.release(&new, &mut sink(&mut sent)).unwrap();
        assert_eq!(sent.len(), 2, "nothing before the old instance's 10");
        g.seen(10);
        assert!(!g.waits(&new));
        g.release(&new, &mut sink(&mut sent)).unwrap();
        assert!(!g.holding());
        // Released once, in order, with their samples; later ones go out at once.
        g.release(&new, &mut sink(&mut sent)).unwrap();
        g.publish(&new, 14, 1400, &mut sink(&mut sent)).unwrap();
        assert_eq!(
            sent[2..],
            [
                (Route::Main, 11, 1100),
                (Route::Main, 12, 1200),
                (Route::Main, 13, 1300),
                (Route::Main, 14, 1400)
            ]
        );
        assert_eq!((g.held_back, g.hold_timeouts, g.superseded), (3, 0, 0));
        // The predecessor already out when the window starts: nothing is held.
        let mut g = Gate::new(8);
        let mut sent = Sent::new();
        g.seen(10);
        g.publish(&new, 11, 0, &mut sink(&mut sent)).unwrap();
        assert_eq!((mains(&sent), g.held_back), (vec![11], 0));
    }

    #[test]
    fn an_old_instance_that_does_not_come_is_waited_for_at_most_max_estimates() {
        let (_, new) = Window::handover(10);
        let mut g = Gate::new(3);
        let mut sent = Sent::new();
        for seq in 11..=13 {
            g.publish(&new, seq, seq, &mut sink(&mut sent)).unwrap();
        }
        assert!(sent.is_empty());
        // The fourth does not fit: all out, in order, and the window waits no longer.
        g.publish(&new, 14, 14, &mut sink(&mut sent)).unwrap();
        assert_eq!(mains(&sent), [11, 12, 13, 14]);
        assert!(!g.holding() && !g.waits(&new));
        g.publish(&new, 15, 15, &mut sink(&mut sent)).unwrap();
        assert_eq!(mains(&sent), [11, 12, 13, 14, 15]);
        assert_eq!((g.held_back, g.hold_timeouts), (3, 1));
        // The old instance's 10, late: nothing is sent twice.
        g.seen(10);
        g.release(&new, &mut sink(&mut sent)).unwrap();
        assert_eq!(sent.len(), 5);
        // A later handover to this instance waits again.
        let (_, next) = Window::handover(40);
        assert!(g.waits(&next));
    }

    #[test]
    fn a_seq_another_instance_already_sent_is_not_sent_again() {
        // The old instance, late: the new one gave up waiting and sent 11 and 12.
        let (old, _) = Window::handover(10);
        let mut g = Gate::new(8);
        let mut sent = Sent::new();
        g.publish(&old, 9, 9, &mut sink(&mut sent)).unwrap();
        g.seen(11);
        g.seen(12);
        for seq in 10..=12 {
            g.publish(&old, seq, seq, &mut sink(&mut sent)).unwrap();
        }
        assert_eq!(
            sent,
            [
                (Route::Main, 9, 9),
                (Route::Standby, 11, 11),
                (Route::Standby, 12, 12)
            ]
        );
        assert_eq!(g.superseded, 1);
        // After the hold-back: the old instance's 10 (at last) is dropped too.
        let (_, new) = Window::handover(10);
        g.seen(12);
        g.publish(&new, 12, 12, &mut sink(&mut sent)).unwrap();
        g.publish(&new, 13, 13, &mut sink(&mut sent)).unwrap();
        assert_eq!((mains(&sent), g.superseded), (vec![9, 13], 2));
        // Input that started over: what was seen orders nothing now.
        g.restart(&new);
        g.publish(&new, 11, 11, &mut sink(&mut sent)).unwrap();
        assert_eq!(mains(&sent), [9, 13, 11]);
        // An instance without a handover (every seq) sends all, as it always did.
        let mut g = Gate::new(8);
        let mut sent = Sent::new();
        g.seen(100);
        for seq in 98..=102 {
            g.publish(&Window::ALL, seq, seq, &mut sink(&mut sent))
                .unwrap();
        }
        assert_eq!(
            (mains(&sent), g.superseded),
            (vec![98, 99, 100, 101, 102], 0)
        );
    }

    #[test]
    fn windows_all_and_none_never_hold() {
        let mut g = Gate::new(2);
        let mut sent = Sent::new();
        for seq in 0..5 {
            g.publish(&Window::ALL, seq, seq, &mut sink(&mut sent))
                .unwrap();
            g.publish(&Window::NONE, seq, seq, &mut sink(&mut sent))
                .unwrap();
        }
        assert!(!g.waits(&Window::ALL) && !g.waits(&Window::NONE));
        let (all, none): (Sent, Sent) = sent.iter().partition(|s| s.0 == Route::Main);
        assert_eq!(mains(&all), [0, 1, 2, 3, 4]);
        assert_eq!(
            none.iter().map(|s| s.1).collect::<Vec<_>>(),
            [0, 1, 2, 3, 4]
        );
        assert_eq!((g.held_back, g.hold_timeouts, g.superseded), (0, 0, 0));
    }

    #[test]
    fn held_estimates_follow_a_window_moved_back() {
        // The handover fails while the new instance holds 11 and 12: the supervisor gives
        // it no seqs; the held ones go to standby, in order.
        let (_, new) = Window::handover(10);
        let mut g = Gate::new(8);
        let mut sent = Sent::new();
        g.publish(&new, 11, 11, &mut sink(&mut sent)).unwrap();
        g.publish(&new, 12, 12, &mut sink(&mut sent)).unwrap();
        g.release(&Window::NONE, &mut sink(&mut sent)).unwrap();
        g.publish(&Window::NONE, 13, 13, &mut sink(&mut sent))
            .unwrap();
        let all: Vec<_> = sent.iter().map(|s| (s.0, s.1)).collect();
        assert_eq!(
            all,
            [
                (Route::Standby, 11),
                (Route::Standby, 12),
                (Route::Standby, 13)
            ]
        );
    }

    #[test]
    fn an_error_of_out_is_returned_and_nothing_stays_held() {
        let (_, new) = Window::handover(10);
        let mut g = Gate::new(8);
        let mut ok = Sent::new();
        g.publish(&new, 11, 11, &mut sink(&mut ok)).unwrap();
        g.publish(&new, 12, 12, &mut sink(&mut ok)).unwrap();
        g.seen(10);
        let mut calls = 0;
        let mut failing = |_, _, _| {
            calls += 1;
            Err("send failed")
        };
        assert_eq!(g.release(&new, &mut failing), Err("send failed"));
        assert_eq!(calls, 1, "stops at the first error");
        assert!(!g.holding());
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
        // The second swap: the instance that took over at 100 is told to end at 300 while
        // at 250 (in time), or at 301 (late for its end, not for its start of 0).
        let (old2, _) = Window::handover(300);
        assert!(!new.too_late(&old2, Some(250)));
        assert!(new.too_late(&old2, Some(301)));
        // A candidate taking every seq from now on (its running instance ended) is in time.
        assert!(!Window::NONE.too_late(&Window::ALL, Some(5_000)));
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
