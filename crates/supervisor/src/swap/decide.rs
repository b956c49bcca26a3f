//! The hot swap's decisions, as pure functions of what it has seen: whether a slot may be
//! swapped, the tolerance asked for, which candidate samples have a running counterpart
//! and how far apart they are ([`Matcher`]), when the candidate agrees ([`Agreement`]),
//! what a warm-up round and the handover come to, and what became of the running instance
//! meanwhile ([`Running`]). No processes, no clock.

use std::collections::BTreeMap;

use ipc_types::control::health;

/// Default largest relative difference between the candidate's samples and the running
/// ones (for the estimator: ||K_candidate - K_running||_F / ||K_running||_F).
pub const DEFAULT_TOLERANCE: f64 = 1e-3;
/// Samples in a row that must agree before the handover (100 ms of a 1 kHz stream).
pub const WARM_MATCHES: u64 = 100;
/// How far ahead of the newest sample the boundary is set, in samples (ms at 1 kHz): long
/// enough for the command to reach both instances before either gets there.
pub const HANDOVER_MARGIN: u64 = 50;

/// Why a swap is refused before it starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// The slot is not marked hot_swap in the graph.
    NotHotSwap(String),
    /// The slot's process is not running (its health).
    NotRunning(String, u64),
    /// The requested tolerance is not within 0..1.
    Tolerance(f64),
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotHotSwap(name) => write!(
                f,
                "{name} does not support a hot swap (hot_swap = true in the graph); \
                 `teleimp restart {name}` restarts it"
            ),
            Self::NotRunning(name, h) => {
                write!(f, "{name} is not running (health {})", health::name(*h))
            }
            Self::Tolerance(t) => write!(f, "tolerance {t} must be within 0..1"),
        }
    }
}

impl std::error::Error for Refusal {}

/// Why the slot `name` cannot be swapped now, if it cannot.
pub fn swappable(name: &str, hot_swap: bool, running: bool, health: u64) -> Result<(), Refusal> {
    if !hot_swap {
        return Err(Refusal::NotHotSwap(name.to_string()));
    }
    if !running || health != health::ALIVE {
        return Err(Refusal::NotRunning(name.to_string(), health));
    }
    Ok(())
}

/// The tolerance of a request (0: [`DEFAULT_TOLERANCE`]), if it is within 0..1.
pub fn tolerance(requested: f64) -> Result<f64, Refusal> {
    let t = if requested > 0.0 {
        requested
    } else {
        DEFAULT_TOLERANCE
    };
    if !(t.is_finite() && t < 1.0) {
        return Err(Refusal::Tolerance(t));
    }
    Ok(t)
}

/// `args` with its configuration file replaced by `config`: every one of `flags` (the
/// process's names for that flag, the first the one used) goes, with its value.
pub fn with_config(args: &[String], config: &str, flags: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if flags.contains(&a.as_str()) {
            it.next();
        } else if !flags
            .iter()
            .any(|f| a.strip_prefix(f).is_some_and(|v| v.starts_with('=')))
        {
            out.push(a.clone());
        }
    }
    out.extend([flags[0].to_string(), config.to_string()]);
    out
}

/// The handover boundary: a little ahead of the newest seq of either stream.
pub fn boundary(newest_running: u64, newest_candidate: u64) -> u64 {
    newest_running.max(newest_candidate) + HANDOVER_MARGIN
}

/// The running stream and the candidate's standby stream by seq, for matching samples of
/// the same seq. Keeps the newest `keep` running samples; a candidate sample waits for
/// its counterpart until that can no longer come.
#[derive(Debug, Clone)]
pub struct Matcher<T> {
    keep: u64,
    running: BTreeMap<u64, T>,
    pending: BTreeMap<u64, T>,
    newest_candidate: u64,
}

impl<T: Copy> Matcher<T> {
    pub fn new(keep: u64) -> Self {
        Self {
            keep,
            running: BTreeMap::new(),
            pending: BTreeMap::new(),
            newest_candidate: 0,
        }
    }

    /// A sample of the main stream (whoever published it).
    pub fn running(&mut self, seq: u64, sample: T) {
        self.running.insert(seq, sample);
    }

    /// A sample of the candidate on the standby stream.
    pub fn candidate(&mut self, seq: u64, sample: T) {
        self.newest_candidate = self.newest_candidate.max(seq);
        self.pending.insert(seq, sample);
    }

    /// Forgets the running samples older than the newest `keep`.
    pub fn prune(&mut self) {
        let oldest = self.newest_running().saturating_sub(self.keep);
        self.running = self.running.split_off(&oldest);
    }

    pub fn newest_running(&self) -> u64 {
        self.running.keys().next_back().copied().unwrap_or(0)
    }

    pub fn newest_candidate(&self) -> u64 {
        self.newest_candidate
    }

    /// `difference(candidate, running)` of the candidate's samples that now have a running
    /// counterpart, in seq order; forgets those that never will.
    pub fn matches(&mut self, difference: impl Fn(&T, &T) -> f64) -> Vec<f64> {
        let (running, keep) = (&self.running, self.keep);
        let newest = running.keys().next_back().copied().unwrap_or(0);
        let mut out = Vec::new();
        self.pending.retain(|seq, c| match running.get(seq) {
            Some(r) => {
                out.push(difference(c, r));
                false
            }
            None => seq + keep > newest,
        });
        out
    }

    /// The main stream's sample of `seq`.
    pub fn running_at(&self, seq: u64) -> Option<&T> {
        self.running.get(&seq)
    }

    /// The main stream's first sample after `seq`.
    pub fn running_after(&self, seq: u64) -> Option<&T> {
        self.running.range(seq + 1..).next().map(|(_, s)| s)
    }
}

/// Whether the candidate agrees with the running instance: `needed` differences in a row
/// within `tolerance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Agreement {
    pub tolerance: f64,
    pub needed: u64,
    pub in_a_row: u64,
    /// The largest difference of the current run.
    pub worst_in_run: f64,
    /// The newest difference (NaN before the first).
    pub last: f64,
}

impl Agreement {
    pub fn new(tolerance: f64, needed: u64) -> Self {
        Self {
            tolerance,
            needed,
            in_a_row: 0,
            worst_in_run: 0.0,
            last: f64::NAN,
        }
    }

    /// One more difference; one beyond the tolerance starts the run over.
    pub fn add(&mut self, difference: f64) {
        self.last = difference;
        if difference <= self.tolerance {
            self.in_a_row += 1;
            self.worst_in_run = self.worst_in_run.max(difference);
        } else {
            self.in_a_row = 0;
            self.worst_in_run = 0.0;
        }
    }

    pub fn agreed(&self) -> bool {
        self.in_a_row >= self.needed
    }
}

/// What became of the running instance since the swap began, from the slot's pid now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Running {
    /// Still the process the swap began with.
    Same,
    /// Ended, and not (yet) restarted: the slot holds no process.
    Gone,
    /// Ended and restarted by its policy: the slot holds another process.
    Restarted,
}

impl Running {
    pub fn of(pid_now: u64, pid_at_start: u64) -> Self {
        match pid_now {
            p if p == pid_at_start => Running::Same,
            0 => Running::Gone,
            _ => Running::Restarted,
        }
    }
}

/// What becomes of a live candidate whose running instance ended before the handover was
/// done: it was started to replace that instance, and it is warm (it computes every
/// sample), so it takes over the main stream at once, unless what it computed so far
/// disagrees with what the running instance published: then it is stopped, and the
/// slot's restart policy decides, as without a swap.
#[derive(Debug, Clone, PartialEq)]
pub enum Orphaned {
    TakeOver,
    Stop { why: String },
}

/// [`Orphaned`] from the candidate's agreement so far (no difference measured yet, or the
/// newest within the tolerance: it takes over).
pub fn orphaned(agreement: &Agreement) -> Orphaned {
    if agreement.last.is_nan() || agreement.last <= agreement.tolerance {
        Orphaned::TakeOver
    } else {
        Orphaned::Stop {
            why: format!(
                "its newest sample differed from the running one by {:.2e}, beyond the \
                 tolerance {:.1e}",
                agreement.last, agreement.tolerance
            ),
        }
    }
}

/// Where a warm-up stands after one round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WarmUp {
    /// Not agreed yet: go on.
    Wait,
    /// Agreed: hand over.
    Ready,
    /// The candidate ended: the swap fails.
    CandidateEnded,
    /// The running instance ended: there is nothing to agree with ([`orphaned`] decides).
    RunningEnded,
}

/// One warm-up round: the candidate's end first, then the running instance's, then the
/// agreement.
pub fn warm_up(candidate_ended: bool, running: Running, agreed: bool) -> WarmUp {
    if candidate_ended {
        WarmUp::CandidateEnded
    } else if running != Running::Same {
        WarmUp::RunningEnded
    } else if agreed {
        WarmUp::Ready
    } else {
        WarmUp::Wait
    }
}

/// How a handover came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handover {
    /// The first sample after the boundary came from the candidate.
    Done,
    CandidateEnded,
    /// No sample after the boundary arrived in time.
    NothingAfterBoundary,
    /// The sample after the boundary came from `instance`, not the candidate: the old
    /// instance published past its end.
    OldMissedBoundary {
        seq: u64,
        instance: u64,
    },
}

/// The handover's outcome from the candidate's end, whether the main stream passed the
/// boundary, and the (seq, instance) of the first main sample after it.
pub fn handover(
    candidate_ended: bool,
    passed_boundary: bool,
    first_after: Option<(u64, u64)>,
    candidate: u64,
) -> Handover {
    match (candidate_ended, passed_boundary, first_after) {
        (true, _, _) => Handover::CandidateEnded,
        (_, false, _) | (_, _, None) => Handover::NothingAfterBoundary,
        (_, _, Some((seq, instance))) if instance != candidate => {
            Handover::OldMissedBoundary { seq, instance }
        }
        _ => Handover::Done,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn config_flags_are_replaced() {
        let args = strings(&["--calibration", "a.toml", "--x", "--config=b.toml"]);
        let flags = ["--config", "--calibration"];
        assert_eq!(
            with_config(&args, "c.toml", &flags),
            ["--x", "--config", "c.toml"]
        );
        // A flag that only starts like one of them stays.
        let args = strings(&["--configure", "--config-dir=x"]);
        assert_eq!(
            with_config(&args, "c.toml", &flags),
            ["--configure", "--config-dir=x", "--config", "c.toml"]
        );
    }

    #[test]
    fn only_a_running_hot_swap_slot_is_swappable() {
        assert!(swappable("e", true, true, health::ALIVE).is_ok());
        let no = swappable("s", false, true, health::ALIVE)
            .unwrap_err()
            .to_string();
        assert!(no.contains("does not support a hot swap"), "{no}");
        assert!(no.contains("`teleimp restart s`"), "{no}");
        for (running, h) in [(false, health::DEAD), (true, health::STALLED)] {
            let e = swappable("e", true, running, h).unwrap_err().to_string();
            assert_eq!(e, format!("e is not running (health {})", health::name(h)));
        }
    }

    #[test]
    fn tolerance_defaults_and_bounds() {
        assert_eq!(tolerance(0.0), Ok(DEFAULT_TOLERANCE));
        assert_eq!(tolerance(0.01), Ok(0.01));
        assert!(tolerance(1.0).is_err());
        assert!(tolerance(f64::INFINITY).is_err());
        // NaN is not > 0: the default.
        assert_eq!(tolerance(f64::NAN), Ok(DEFAULT_TOLERANCE));
    }

    #[test]
    fn candidate_samples_match_running_ones_of_the_same_seq() {
        let mut m = Matcher::new(10);
        for seq in 1..=5 {
            m.running(seq, seq as f64);
        }
        m.candidate(4, 4.5);
        m.candidate(6, 6.0);
        m.candidate(2, 2.0);
        let diff = |c: &f64, r: &f64| c - r;
        assert_eq!(m.matches(diff), [0.0, 0.5], "in seq order");
        assert_eq!(m.matches(diff), Vec::<f64>::new(), "each matched once");
        m.running(6, 5.0);
        assert_eq!(m.matches(diff), [1.0], "a later counterpart still matches");
        assert_eq!((m.newest_running(), m.newest_candidate()), (6, 6));
    }

    #[test]
    fn old_samples_are_forgotten() {
        let mut m = Matcher::new(10);
        m.candidate(1, 0.0);
        for seq in 1..=30 {
            m.running(seq, 0.0);
        }
        m.prune();
        assert_eq!(m.running_at(19), None);
        assert_eq!(m.running_at(20), Some(&0.0));
        // The candidate's seq 1 lost its counterpart to the pruning and is dropped.
        assert!(m.matches(|_, _| 0.0).is_empty());
        m.running(31, 0.0);
        assert!(m.matches(|_, _| 0.0).is_empty());
    }

    #[test]
    fn running_after_the_boundary() {
        let mut m = Matcher::new(100);
        for seq in [5, 7, 8] {
            m.running(seq, seq);
        }
        assert_eq!(m.running_after(5), Some(&7));
        assert_eq!(m.running_after(8), None);
        assert_eq!(boundary(8, 12), 12 + HANDOVER_MARGIN);
    }

    #[test]
    fn agreement_needs_a_run_within_tolerance() {
        let mut a = Agreement::new(0.1, 3);
        for d in [0.05, 0.08] {
            a.add(d);
        }
        assert!(!a.agreed());
        a.add(0.2);
        assert_eq!((a.in_a_row, a.worst_in_run, a.last), (0, 0.0, 0.2));
        for d in [0.01, 0.1, 0.02] {
            a.add(d);
        }
        assert!(a.agreed());
        assert_eq!(a.worst_in_run, 0.1);
    }

    #[test]
    fn what_became_of_the_running_instance() {
        assert_eq!(Running::of(42, 42), Running::Same);
        assert_eq!(Running::of(0, 42), Running::Gone);
        assert_eq!(Running::of(43, 42), Running::Restarted);
    }

    #[test]
    fn a_warm_up_fails_when_either_instance_ends() {
        use Running::*;
        assert_eq!(warm_up(false, Same, false), WarmUp::Wait);
        assert_eq!(warm_up(false, Same, true), WarmUp::Ready);
        assert_eq!(warm_up(true, Same, true), WarmUp::CandidateEnded);
        assert_eq!(warm_up(true, Gone, false), WarmUp::CandidateEnded);
        // Agreement with an instance that ended does not count.
        assert_eq!(warm_up(false, Gone, true), WarmUp::RunningEnded);
        assert_eq!(warm_up(false, Restarted, true), WarmUp::RunningEnded);
    }

    #[test]
    fn a_warm_candidate_takes_over_from_an_instance_that_ended() {
        let mut a = Agreement::new(1e-3, WARM_MATCHES);
        // Nothing compared yet (the running instance ended first): it takes over.
        assert_eq!(orphaned(&a), Orphaned::TakeOver);
        a.add(1e-5);
        a.add(5e-4);
        assert_eq!(orphaned(&a), Orphaned::TakeOver);
        // The newest sample disagreed: stopped, with the figures.
        a.add(2e-2);
        match orphaned(&a) {
            Orphaned::Stop { why } => assert_eq!(
                why,
                "its newest sample differed from the running one by 2.00e-2, beyond the \
                 tolerance 1.0e-3"
            ),
            other => panic!("{other:?}"),
        }
        // Agreeing again counts: only the newest difference decides.
        a.add(0.0);
        assert_eq!(orphaned(&a), Orphaned::TakeOver);
    }

    #[test]
    fn a_handover_is_done_when_the_candidate_publishes_after_the_boundary() {
        assert_eq!(handover(false, true, Some((51, 2)), 2), Handover::Done);
        assert_eq!(
            handover(false, true, Some((51, 1)), 2),
            Handover::OldMissedBoundary {
                seq: 51,
                instance: 1
            }
        );
        assert_eq!(
            handover(false, false, None, 2),
            Handover::NothingAfterBoundary
        );
        assert_eq!(
            handover(false, true, None, 2),
            Handover::NothingAfterBoundary
        );
        assert_eq!(
            handover(true, true, Some((51, 2)), 2),
            Handover::CandidateEnded
        );
    }
}
