//! `teleimp latency`'s statistics, as pure functions of what it collected over a window:
//! the loop's hops from the stamps of trace/loop and the solvers' targets (previous-tick and
//! this-tick), the control delay, robot-sim's own view from trace/robot (late and missing
//! answers, overruns, quality changes, drops to monitor mode, with counters that survive a
//! restart), the link's arrivals between two sites, and the nearest-rank percentiles of
//! all of them.
//!
//! Not for collecting (the CLI subscribes and polls) nor printing.

use std::collections::BTreeMap;

use ipc_types::services::ALL;
use ipc_types::{
    command_flags as cf, robot_trace_flags as tf, Heartbeat, JointTarget, LinkArrival, LoopTrace,
    RobotSimCounters, RobotTrace,
};
use serde::{Deserialize, Serialize};

/// The bare loop `teleimp latency --baseline` compares the graph's loop with: a plain
/// iceoryx2 ping-pong between two helper processes (processes/ping-pong) at 1 kHz.
pub mod baseline {
    use ipc_types::schema::Described;
    use ipc_types::services::ServiceSpec;
    use ipc_types::JointTarget;
    use serde::{Deserialize, Serialize};

    /// The ping side publishes here, the pong side answers on [`PONG`].
    pub const PING: ServiceSpec = ServiceSpec {
        name: "baseline/ping",
        sample: <JointTarget as Described>::DESC,
        rate_hz: 1000,
        history: 0,
        buffer: 4,
        max_publishers: 1,
        max_subscribers: 2,
        max_nodes: 4,
    };
    pub const PONG: ServiceSpec = ServiceSpec {
        name: "baseline/pong",
        ..PING
    };

    /// The ping helper's output held no report, or not one that reads.
    #[derive(Debug)]
    pub enum ReportError {
        Missing(String),
        Json(String, serde_json::Error),
    }

    impl std::fmt::Display for ReportError {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            match self {
                Self::Missing(out) => write!(f, "no report in the ping helper's output: {out:?}"),
                Self::Json(json, e) => write!(f, "the ping helper's report {json}: {e}"),
            }
        }
    }

    impl std::error::Error for ReportError {}

    /// What the ping side reports: its round trips and the pings not answered in 0.9 ms.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub struct Report {
        #[serde(flatten)]
        pub round_trip: super::Stats,
        pub missing: u64,
    }

    impl Report {
        /// The report in the helper's output (its exit summary, "NAME: {...}").
        pub fn parse(out: &str) -> Result<Self, ReportError> {
            let json = out
                .lines()
                .find_map(|l| l.find('{').map(|i| &l[i..]))
                .ok_or_else(|| ReportError::Missing(out.to_string()))?;
            serde_json::from_str(json).map_err(|e| ReportError::Json(json.to_string(), e))
        }
    }
}

/// Percentile of sorted `v` by the nearest-rank method.
pub fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    // The small epsilon keeps p * n exact where it is an integer (0.999 * 1000 is not, in f64).
    let rank = (p / 100.0 * sorted.len() as f64 - 1e-9).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// p50 / p99 / p99.9 / max of a set of durations, in us.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub n: usize,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p99_9_us: f64,
    pub max_us: f64,
}

impl Stats {
    pub fn of(mut v: Vec<u64>) -> Self {
        v.sort_unstable();
        let us = |p: f64| percentile(&v, p) as f64 / 1000.0;
        Self {
            n: v.len(),
            p50_us: us(50.0),
            p90_us: us(90.0),
            p99_us: us(99.0),
            p99_9_us: us(99.9),
            max_us: v.last().map_or(0.0, |&m| m as f64 / 1000.0),
        }
    }
}

/// robot-sim's view of the window.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RobotView {
    pub cycles: u64,
    pub round_trip: Stats,
    pub late: u64,
    pub missing: u64,
    pub overruns: u64,
    pub quality_changes: u64,
    pub drops_to_monitor: u64,
    /// Seconds from the window's start.
    pub drop_times_s: Vec<f64>,
}

/// Everything one window showed.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Report {
    pub seconds: f64,
    pub ticks: u64,
    /// The control delay: from a measurement's arrival (kernel stamp) to the command
    /// computed from it handed to the kernel, over the answers that used the solvers'
    /// targets ([`control_delays`]).
    pub control_delay: Stats,
    /// Which targets the bridge answered with: "previous-tick", "this-tick" (or "mixed").
    pub targets: String,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p99_9_us: f64,
    pub max_us: f64,
    pub deadline_misses: u64,
    pub stale_skipped: u64,
    pub trace_samples_lost: u64,
    pub hops: BTreeMap<String, Stats>,
    pub solver_compute: BTreeMap<String, Stats>,
    /// None: no trace/robot (a real robot); then late/missing below come from robot-sim's
    /// heartbeat if any, else are 0.
    pub robot: Option<RobotView>,
    pub late: u64,
    pub missing: u64,
    pub overruns: u64,
    pub drops_to_monitor: u64,
    pub baseline: Option<Stats>,
    pub baseline_p50_us: Option<f64>,
    pub baseline_p99_9_us: Option<f64>,
    pub ratio_p50: Option<f64>,
    pub ratio_p99_9: Option<f64>,
    /// The samples that crossed the link from the other site (link/arrivals), per
    /// service; None on a graph of one site.
    pub link: Option<BTreeMap<String, LinkView>>,
}

/// One crossing service's samples over the window, on this host's clock (the other
/// host's stamps moved by the measured offset; samples before the clocks were
/// synchronised are left out).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LinkView {
    pub samples: usize,
    pub unsynchronised: usize,
    /// Published on the other site -> arrived here.
    pub transit: Stats,
    /// Its origin (the measurement it was computed from: the EMG sample of an estimate) ->
    /// the first command sent to the robot after it arrived.
    pub origin_to_command: Stats,
    /// The clock estimate's round trip and offset (the other host minus this one) at the
    /// window's end, us.
    pub round_trip_us: f64,
    pub offset_us: f64,
}

/// The hops of one tick, in loop order: (name, start, end); a hop counts where both
/// stamps are set. Two shapes, after the bridge's `targets` setting: this-tick (state out,
/// targets waited for, answer) and previous-tick (answer from the targets of the previous
/// tick's state, whose solver chain then only has to fit in the period).
fn hops(t: &LoopTrace) -> Vec<(&'static str, u64, u64)> {
    let [woken_e, woken_c] = t.solver_woken_ns;
    let [done_e, done_c] = t.solver_done_ns;
    let any_woken = woken_e != 0 || woken_c != 0;
    if t.flags & cf::TARGETS_OF_PREVIOUS_TICK != 0 {
        let both_done = if done_e != 0 && done_c != 0 {
            done_e.max(done_c)
        } else {
            0
        };
        return vec![
            ("01 robot -> bridge woken", t.kernel_rx_ns, t.recv_ns),
            ("02 bridge receive -> targets read", t.recv_ns, t.targets_ns),
            (
                "03 targets read -> answer ready",
                t.targets_ns,
                t.answer_ready_ns,
            ),
            ("04 answer ready -> sent", t.answer_ready_ns, t.sent_ns),
            (
                "05 previous state published -> min-effort woken",
                t.state_published_ns,
                woken_e,
            ),
            ("06 min-effort woken -> computed", woken_e, done_e),
            (
                "07 previous state published -> cms-cds woken",
                t.state_published_ns,
                woken_c,
            ),
            ("08 cms-cds woken -> computed", woken_c, done_c),
            (
                "09 previous state published -> both computed",
                t.state_published_ns,
                both_done,
            ),
        ];
    }
    vec![
        ("01 robot -> bridge woken", t.kernel_rx_ns, t.recv_ns),
        (
            "02 bridge receive -> state published",
            t.recv_ns,
            t.state_published_ns,
        ),
        (
            "03 state published -> min-effort woken",
            t.state_published_ns,
            woken_e,
        ),
        ("04 min-effort woken -> computed", woken_e, done_e),
        (
            "05 min-effort computed -> read by bridge",
            done_e,
            t.target_rx_ns[0],
        ),
        (
            "06 state published -> cms-cds woken",
            t.state_published_ns,
            woken_c,
        ),
        ("07 cms-cds woken -> computed", woken_c, done_c),
        (
            "08 cms-cds computed -> read by bridge",
            done_c,
            t.target_rx_ns[1],
        ),
        (
            "09 state published -> targets in",
            t.state_published_ns,
            if any_woken { t.targets_ns } else { 0 },
        ),
        (
            "10 targets in -> answer ready",
            t.targets_ns,
            t.answer_ready_ns,
        ),
        ("11 answer ready -> sent", t.answer_ready_ns, t.sent_ns),
    ]
}

/// Counter difference that survives a restart of the counting process (the counter
/// starting over) without underflowing: a fall counts from zero.
fn delta(first: u64, last: u64) -> u64 {
    if last >= first {
        last - first
    } else {
        last
    }
}

/// What was collected over the window.
#[derive(Debug, Default)]
pub struct Window {
    pub start_ns: u64,
    pub loops: Vec<LoopTrace>,
    /// The last trace/robot sample before the window (the counters' baseline), if any.
    pub robot_before: Option<RobotTrace>,
    pub robot: Vec<RobotTrace>,
    pub targets: [Vec<JointTarget>; 2],
    /// robot-sim heartbeats (first, last) per pid, for a robot-sim without trace/robot.
    pub sim_heartbeats: BTreeMap<u64, (Heartbeat, Heartbeat)>,
    /// link/arrivals (a site of a graph of two).
    pub arrivals: Vec<LinkArrival>,
}

/// The crossing services' views (None without arrivals): each arrival against the first
/// answer fri-bridge sent after it (trace/loop's sent_ns, sorted by the loop's order).
fn link_views(w: &Window) -> Option<BTreeMap<String, LinkView>> {
    if w.arrivals.is_empty() {
        return None;
    }
    let sent: Vec<u64> = w.loops.iter().map(|t| t.sent_ns).collect();
    let mut per: BTreeMap<String, (LinkView, Vec<u64>, Vec<u64>)> = BTreeMap::new();
    for a in &w.arrivals {
        let name = ALL
            .get(a.service as usize)
            .map_or("unknown", |s| s.name)
            .to_string();
        let (view, transit, to_command) = per.entry(name).or_default();
        view.samples += 1;
        if a.round_trip_ns == 0 {
            view.unsynchronised += 1;
            continue;
        }
        // The other host's stamp on this host's clock, by the link's offset estimate
        // (teleimp_runtime::peer_clock; 0 stays 0: not set).
        let here = match a.sample_stamp_ns {
            0 => 0,
            t => (t as i128 - a.offset_ns as i128).max(0) as u64,
        };
        transit.push(a.header.stamp_ns.saturating_sub(here));
        let next = sent.partition_point(|&t| t < a.header.stamp_ns);
        if let (Some(&command), true) = (sent.get(next), a.header.origin_ns != 0) {
            to_command.push(command.saturating_sub(a.header.origin_ns));
        }
        (view.round_trip_us, view.offset_us) =
            (a.round_trip_ns as f64 / 1e3, a.offset_ns as f64 / 1e3);
    }
    Some(
        per.into_iter()
            .map(|(name, (mut v, transit, to_command))| {
                v.transit = Stats::of(transit);
                v.origin_to_command = Stats::of(to_command);
                (name, v)
            })
            .collect(),
    )
}

/// The control delay of every answer that used the solvers' targets (a target's stamps in
/// its trace, none missed, not a mirror), ns: with this-tick targets from its own
/// measurement's arrival to its sending; with previous-tick targets (computed from the
/// measurement before) from that one's arrival, so one period plus the answer. An answer
/// whose previous trace this reader did not see is left out; so is every answer of a
/// bridge without solvers (it holds the last command).
pub fn control_delays(loops: &[LoopTrace]) -> Vec<u64> {
    let used = |t: &LoopTrace| {
        t.flags & (cf::MISSED_MIN_EFFORT | cf::MISSED_CMS_CDS | cf::MIRRORED) == 0
            && t.solver_done_ns.iter().any(|&d| d != 0)
    };
    let arrival = |t: &LoopTrace| {
        if t.kernel_rx_ns != 0 {
            t.kernel_rx_ns
        } else {
            t.recv_ns
        }
    };
    let mut out = Vec::with_capacity(loops.len());
    for (i, t) in loops.iter().enumerate() {
        if !used(t) || t.sent_ns == 0 {
            continue;
        }
        if t.flags & cf::TARGETS_OF_PREVIOUS_TICK == 0 {
            out.push(t.sent_ns.saturating_sub(arrival(t)));
        } else if let Some(p) = i.checked_sub(1).map(|j| &loops[j]) {
            let consecutive =
                p.header.seq + 1 == t.header.seq && (p.fri_seq + 1) % 65536 == t.fri_seq % 65536;
            if consecutive {
                out.push(t.sent_ns.saturating_sub(arrival(p)));
            }
        }
    }
    out
}

/// Turns a window into its report (pure: unit-tested below).
pub fn summarize(w: &Window, baseline: Option<Stats>) -> Report {
    let mut r = Report::default();
    let loops = &w.loops;
    r.ticks = loops.len() as u64;
    r.control_delay = Stats::of(control_delays(loops));
    let previous = loops
        .iter()
        .filter(|t| t.flags & cf::TARGETS_OF_PREVIOUS_TICK != 0)
        .count();
    r.targets = match previous {
        0 => "this-tick",
        n if n == loops.len() => "previous-tick",
        _ => "mixed",
    }
    .into();
    if let (Some(a), Some(b)) = (loops.first(), loops.last()) {
        r.seconds = b.recv_ns.saturating_sub(a.recv_ns) as f64 * 1e-9;
        r.stale_skipped = delta(a.stale_skipped, b.stale_skipped);
    }
    r.trace_samples_lost = loops
        .windows(2)
        .map(|p| p[1].header.seq.saturating_sub(p[0].header.seq + 1))
        .sum();
    let total = Stats::of(loops.iter().map(|t| t.latency_ns).collect());
    (r.p50_us, r.p90_us, r.p99_us, r.p99_9_us, r.max_us) = (
        total.p50_us,
        total.p90_us,
        total.p99_us,
        total.p99_9_us,
        total.max_us,
    );
    r.deadline_misses = loops
        .iter()
        .filter(|t| t.flags & (cf::MISSED_MIN_EFFORT | cf::MISSED_CMS_CDS) != 0)
        .count() as u64;
    let mut per_hop: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    for t in loops {
        for (name, a, b) in hops(t) {
            if a != 0 && b != 0 {
                per_hop.entry(name).or_default().push(b.saturating_sub(a));
            }
        }
    }
    r.hops = per_hop
        .into_iter()
        .map(|(k, v)| (k.to_string(), Stats::of(v)))
        .collect();
    r.hops
        .insert("12 loop: receive -> answer sent".into(), total);
    for (name, targets) in ["min-effort", "cms-cds"].iter().zip(&w.targets) {
        if !targets.is_empty() {
            r.solver_compute.insert(
                name.to_string(),
                Stats::of(targets.iter().map(|t| t.compute_ns).collect()),
            );
        }
    }

    if let Some(last) = w.robot.last() {
        let base = w.robot_before.or(w.robot.first().copied()).unwrap_or(*last);
        let mut v = RobotView {
            cycles: w.robot.len() as u64,
            round_trip: Stats::of(
                w.robot
                    .iter()
                    .filter(|t| t.flags & tf::ANSWERED != 0)
                    .map(|t| t.round_trip_ns)
                    .collect(),
            ),
            ..Default::default()
        };
        // Totals per robot-sim run, last minus first: a restart (cycles falling) starts a
        // new run from zero. Differences of the ends, not sums of steps: `missing` falls by
        // one when a late answer turns up for a cycle already counted as missing.
        let mut add = |from: &RobotTrace, to: &RobotTrace| {
            v.late += delta(from.late, to.late);
            v.missing += delta(from.missing, to.missing);
            v.overruns += delta(from.overruns, to.overruns);
            v.quality_changes += delta(from.quality_changes, to.quality_changes);
        };
        let (mut run_base, mut prev) = (base, base);
        for t in &w.robot {
            if t.cycles < prev.cycles {
                add(&run_base, &prev);
                run_base = RobotTrace::default();
            }
            prev = *t;
        }
        add(&run_base, &prev);
        for t in &w.robot {
            if t.flags & tf::DROPPED_TO_MONITOR != 0 {
                v.drops_to_monitor += 1;
                v.drop_times_s
                    .push(t.send_ns.saturating_sub(w.start_ns) as f64 * 1e-9);
            }
        }
        (r.late, r.missing, r.overruns, r.drops_to_monitor) =
            (v.late, v.missing, v.overruns, v.drops_to_monitor);
        r.robot = Some(v);
    } else {
        for (a, b) in w.sim_heartbeats.values() {
            let (a, b): (RobotSimCounters, RobotSimCounters) = (a.counters_as(), b.counters_as());
            r.late += delta(a.late, b.late);
            r.missing += delta(a.missing, b.missing);
            r.overruns += delta(a.overruns, b.overruns);
            r.drops_to_monitor += delta(a.drops_to_monitor, b.drops_to_monitor);
        }
    }
    r.link = link_views(w);
    if let Some(b) = baseline {
        r.baseline_p50_us = Some(b.p50_us);
        r.baseline_p99_9_us = Some(b.p99_9_us);
        if b.p50_us > 0.0 && b.p99_9_us > 0.0 && r.ticks > 0 {
            r.ratio_p50 = Some(r.p50_us / b.p50_us);
            r.ratio_p99_9 = Some(r.p99_9_us / b.p99_9_us);
        }
        r.baseline = Some(b);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<u64> = (1..=1000).collect();
        assert_eq!(percentile(&v, 50.0), 500);
        assert_eq!(percentile(&v, 99.9), 999);
        assert_eq!(percentile(&v, 100.0), 1000);
        assert_eq!(percentile(&[7], 99.0), 7);
        assert_eq!(percentile(&[], 50.0), 0);
    }

    fn robot(cycles: u64, late: u64, missing: u64, flags: u64) -> RobotTrace {
        RobotTrace {
            cycles,
            late,
            missing,
            flags,
            send_ns: 1_000_000_000 + cycles * 1_000_000,
            round_trip_ns: 50_000,
            ..Default::default()
        }
    }

    #[test]
    fn counters_never_underflow_and_survive_a_restart() {
        let w = Window {
            start_ns: 1_000_000_000,
            loops: vec![LoopTrace::default(); 3],
            robot_before: Some(robot(100, 10, 5, tf::ANSWERED)),
            robot: vec![
                robot(101, 12, 5, tf::MISSED | tf::DROPPED_TO_MONITOR),
                robot(102, 12, 6, tf::ANSWERED),
                // robot-sim restarted: its totals start over.
                robot(1, 1, 0, tf::ANSWERED),
                robot(2, 1, 0, tf::ANSWERED),
            ],
            ..Default::default()
        };
        let r = summarize(&w, None);
        assert_eq!((r.late, r.missing, r.drops_to_monitor), (3, 1, 1));
        let v = r.robot.unwrap();
        assert_eq!(v.drop_times_s, vec![0.101]);
        assert_eq!(v.round_trip.n, 3);
        assert_eq!(delta(5, 2), 2);
    }

    #[test]
    fn a_late_answer_for_a_missing_cycle_is_not_counted_twice() {
        // Cycle 101 goes unanswered (missing 6), its answer turns up late during cycle 102
        // (late 11, missing back to 5), then cycle 103 is missed for good (missing 6).
        let w = Window {
            start_ns: 1_000_000_000,
            loops: vec![LoopTrace::default(); 3],
            robot_before: Some(robot(100, 10, 5, tf::ANSWERED)),
            robot: vec![
                robot(101, 10, 6, tf::MISSED),
                robot(102, 11, 5, tf::ANSWERED),
                robot(103, 11, 6, tf::MISSED),
            ],
            ..Default::default()
        };
        let r = summarize(&w, None);
        assert_eq!((r.late, r.missing), (1, 1));
    }

    #[test]
    fn hops_and_misses_come_from_the_stamps() {
        let t = LoopTrace {
            kernel_rx_ns: 100,
            recv_ns: 110,
            state_published_ns: 130,
            solver_woken_ns: [150, 0],
            solver_done_ns: [160, 0],
            target_rx_ns: [175, 0],
            targets_ns: 180,
            answer_ready_ns: 190,
            sent_ns: 200,
            latency_ns: 90,
            flags: cf::MISSED_CMS_CDS,
            ..Default::default()
        };
        let w = Window {
            loops: vec![t],
            ..Default::default()
        };
        let r = summarize(&w, Some(Stats::of(vec![45_000])));
        let hop = |k: &str| r.hops.iter().find(|(n, _)| n.contains(k)).unwrap().1.p50_us;
        assert_eq!(hop("robot -> bridge woken"), 0.010);
        assert_eq!(hop("min-effort woken -> computed"), 0.010);
        assert_eq!(hop("state published -> targets in"), 0.050);
        assert!(!r.hops.keys().any(|k| k.contains("cms-cds woken ->")));
        assert_eq!(r.deadline_misses, 1);
        assert_eq!(r.ratio_p50, Some(0.09 / 45.0));
        // No trace/robot and no heartbeat: nothing is invented.
        assert_eq!((r.late, r.missing, r.robot), (0, 0, None));
    }

    #[test]
    fn the_control_delay_counts_from_the_measurement_the_command_was_computed_from() {
        let trace = |seq: u64, fri: u64, rx: u64, sent: u64, flags: u64| {
            let mut t = LoopTrace {
                fri_seq: fri,
                kernel_rx_ns: rx,
                recv_ns: rx + 5_000,
                sent_ns: sent,
                flags,
                solver_done_ns: [rx - 500_000, rx - 400_000],
                ..Default::default()
            };
            t.header.seq = seq;
            t
        };
        let prev = cf::TARGETS_OF_PREVIOUS_TICK;
        let loops = [
            trace(0, 65535, 1_000_000, 1_020_000, prev),
            // Wraps, computed from the one before: 1 ms + 20 us.
            trace(1, 0, 2_000_000, 2_020_000, prev),
            // A miss and a mirror: no command computed from a measurement.
            trace(2, 1, 3_000_000, 3_020_000, prev | cf::MISSED_CMS_CDS),
            trace(3, 2, 4_000_000, 4_020_000, prev | cf::MIRRORED),
            // After the mirror the last command was held: no target, nothing computed.
            LoopTrace {
                solver_done_ns: [0; 2],
                ..trace(4, 3, 5_000_000, 5_020_000, prev)
            },
            trace(5, 4, 6_000_000, 6_030_000, prev),
            // The reader lost trace 6: trace 7's previous one is unknown.
            trace(7, 6, 8_000_000, 8_030_000, prev),
        ];
        assert_eq!(control_delays(&loops), [1_020_000, 1_030_000]);
        // A bridge without solvers holds its last command: no control delay.
        let alone = loops.map(|t| LoopTrace {
            solver_done_ns: [0; 2],
            ..t
        });
        assert!(control_delays(&alone).is_empty());
        // This tick's: the answer alone.
        let this = [trace(0, 7, 1_000_000, 1_060_000, 0)];
        assert_eq!(control_delays(&this), [60_000]);
        let w = Window {
            loops: this.to_vec(),
            ..Default::default()
        };
        let r = summarize(&w, None);
        assert_eq!(
            (r.targets.as_str(), r.control_delay.p50_us),
            ("this-tick", 60.0)
        );
    }

    #[test]
    fn previous_tick_hops_follow_the_previous_state() {
        // The answer at 1_000_100..1_000_130 used targets computed from the state published
        // at 2_000 (previous tick): woken 2_020 / 2_030, done 2_050 / 2_090.
        let t = LoopTrace {
            kernel_rx_ns: 1_000_090,
            recv_ns: 1_000_100,
            targets_ns: 1_000_110,
            answer_ready_ns: 1_000_120,
            sent_ns: 1_000_130,
            latency_ns: 30,
            state_published_ns: 2_000,
            solver_woken_ns: [2_020, 2_030],
            solver_done_ns: [2_050, 2_090],
            flags: cf::TARGETS_OF_PREVIOUS_TICK,
            ..Default::default()
        };
        let w = Window {
            loops: vec![t],
            ..Default::default()
        };
        let r = summarize(&w, None);
        let hop = |k: &str| {
            r.hops
                .iter()
                .find(|(n, _)| n.contains(k))
                .map(|h| h.1.p50_us)
        };
        assert_eq!(
            hop("previous state published -> both computed"),
            Some(0.090)
        );
        assert_eq!(hop("cms-cds woken -> computed"), Some(0.060));
        assert_eq!(hop("bridge receive -> targets read"), Some(0.010));
        assert_eq!(hop("read by bridge"), None);
        assert_eq!(r.deadline_misses, 0);
        assert_eq!(r.p50_us, 0.030);
    }
}
