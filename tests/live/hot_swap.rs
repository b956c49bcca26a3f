//! `teleimp swap stiffness-estimator` under the running graph, 20 times in a row, seen by a
//! subscriber of estimator/stiffness like the solvers': one stream with every seq exactly
//! once and in order, each handover adding no more to the sample-to-sample change than the
//! swap's agreement tolerance, each sample carrying its producer's instance id; the robot loop
//! keeps answering. Then candidates that fail (a bad config, a crash on start, a different
//! model, a process that cannot be swapped) leave the running estimator in place. And an old
//! instance stalled at the handover (SIGSTOP) does not break the stream's order: the new
//! instance holds its first estimates back until the old one's last is out.

use crate::common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::{ESTIMATOR_CONTROL, STIFFNESS};
use ipc_types::{EstimatorCommand, EstimatorCounters, StiffnessEstimate};
use teleimp_runtime::Context;

#[derive(Debug, Clone, Copy)]
struct Seen {
    seq: u64,
    stamp_ns: u64,
    origin_ns: u64,
    instance: u64,
    k_h: [f64; 36],
}

/// `teleimp swap`'s default agreement tolerance (relative Frobenius difference of K_h), which
/// the test graph keeps.
const SWAP_TOLERANCE: f64 = 1e-3;

fn step(a: &Seen, b: &Seen) -> f64 {
    a.k_h
        .iter()
        .zip(&b.k_h)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Reads estimator/stiffness in its own thread (iceoryx2 ports stay in the thread that
/// made them) until `stop`; returns every sample. Within one read the samples are put in
/// seq order: iceoryx2 drains one publisher after the other, and a consumer (the solvers'
/// `latest()`) takes the newest; across reads nothing is reordered.
fn record(prefix: String, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<Seen>> {
    std::thread::spawn(move || {
        let ctx =
            Context::without_signal_handler(&format!("test-swap-{}", std::process::id()), &prefix)
                .unwrap();
        let sub = ctx.subscriber::<StiffnessEstimate>(&STIFFNESS).unwrap();
        let mut all = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(1));
            let mut batch = Vec::new();
            sub.receive_all(|e| {
                batch.push(Seen {
                    seq: e.header.seq,
                    stamp_ns: e.header.stamp_ns,
                    origin_ns: e.header.origin_ns,
                    instance: e.instance,
                    k_h: e.k_h,
                })
            })
            .unwrap();
            batch.sort_by_key(|s| s.seq);
            all.extend(batch);
        }
        all
    })
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// The full graph, a candidate that never agrees given up after 2 s.
fn swap_graph(tag: &str) -> SimGraph {
    SimGraph::start_graph(tag, |dir, port| {
        let graph = write_full_graph(dir, port, "");
        let text = std::fs::read_to_string(&graph).unwrap();
        let text = text.replace("[graph]\n", "[graph]\nswap_timeout_s = 2.0\n");
        std::fs::write(&graph, text).unwrap();
        graph
    })
    .0
}

#[test]
fn twenty_swaps_without_a_gap_and_failing_candidates_change_nothing() {
    let mut g = swap_graph("swap");
    let prefix = g.prefix.clone();
    let first = g
        .obs()
        .wait_for("stiffness-estimator", Duration::from_secs(10), |h| {
            h.counters_as::<ipc_types::EstimatorCounters>().estimates > 200
        });
    assert_eq!(first.instance, 1);
    let stop = Arc::new(AtomicBool::new(false));
    let recorder = record(prefix.clone(), stop.clone());
    std::thread::sleep(Duration::from_millis(300));
    let robot_before = g.obs().fresh("robot-sim");

    let mut timelines = Vec::new();
    for _ in 0..20 {
        let out = teleimp(&prefix, &["swap", "stiffness-estimator"]);
        assert!(out.status.success(), "a swap failed");
        timelines.push(String::from_utf8_lossy(&out.stdout).to_string());
    }
    std::thread::sleep(Duration::from_millis(300));
    let robot_after = g.obs().fresh("robot-sim");
    let running = g.obs().fresh("stiffness-estimator");
    assert_eq!(running.instance, 21, "20 swaps: instances 1 to 21");

    // Failing candidates.
    let bad_config = g.tmp.0.join("bad_operator.toml");
    std::fs::write(&bad_config, "name = 'x'\nrate_hz = 'fast'\n").unwrap();
    let crash = g.tmp.0.join("crash.sh");
    std::fs::write(&crash, "#!/bin/sh\necho 'crash on start' >&2\nexit 3\n").unwrap();
    std::fs::set_permissions(&crash, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    // A valid operator file whose model is not the running one's.
    let other = g.tmp.0.join("other_operator.toml");
    let shipped = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/operator/sim_operator_1.toml"
    ))
    .unwrap();
    let changed: String = shipped
        .lines()
        .map(|l| {
            if l.starts_with("sigma_0 = ") {
                "sigma_0 = [900.0, 900.0, 900.0]".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&other, changed).unwrap();
    let cases: [(&[&str], &str); 4] = [
        (
            &["--config", bad_config.to_str().unwrap()],
            "the candidate exit 1 during warm-up",
        ),
        (
            &["--binary", crash.to_str().unwrap()],
            "the candidate exit 3 during warm-up",
        ),
        (
            &["--config", other.to_str().unwrap()],
            "did not agree with the running instance",
        ),
        (&[], ""),
    ];
    for (extra, why) in cases {
        let (name, why) = if extra.is_empty() {
            ("min-effort-solver", "does not support a hot swap")
        } else {
            ("stiffness-estimator", why)
        };
        let mut args = vec!["swap", name];
        args.extend(extra);
        let out = teleimp(&prefix, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "swap {extra:?} succeeded");
        assert!(err.contains(why), "swap {extra:?}: '{why}' not in {err}");
        if name == "stiffness-estimator" {
            assert!(err.contains("keeps running"), "{err}");
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    let still = g.obs().fresh("stiffness-estimator");
    assert_eq!(
        (still.pid, still.instance),
        (running.pid, 21),
        "a failed candidate replaced the estimator"
    );
    stop.store(true, Ordering::Relaxed);
    let seen = recorder.join().unwrap();

    // One stream: every seq once, in order, across all handovers and failed swaps.
    assert!(seen.len() > 2000, "only {} estimates seen", seen.len());
    let mut handovers = Vec::new();
    let mut excesses = Vec::new();
    let mut normal_steps = Vec::new();
    let mut normal_gaps_ms = Vec::new();
    for (i, w) in seen.windows(2).enumerate() {
        let (a, b) = (&w[0], &w[1]);
        assert_eq!(
            b.seq,
            a.seq + 1,
            "seq {} (instance {}) followed by {} (instance {})",
            a.seq,
            a.instance,
            b.seq,
            b.instance
        );
        if a.instance != b.instance {
            assert_eq!(
                b.instance,
                a.instance + 1,
                "handover to an unexpected instance"
            );
            handovers.push((*a, *b));
            // The stream moves on its own (the operator moves): what the handover adds is its
            // step beyond the larger of the two neighbouring steps within one instance, and
            // that may be at most the tolerance the candidate was warmed up against.
            let before = if i > 0 && seen[i - 1].instance == a.instance {
                step(&seen[i - 1], a)
            } else {
                0.0
            };
            let after = seen
                .get(i + 2)
                .filter(|c| c.instance == b.instance)
                .map(|c| step(b, c))
                .unwrap_or(0.0);
            let k_norm = a.k_h.iter().map(|x| x * x).sum::<f64>().sqrt();
            excesses.push((step(a, b) - before.max(after)).max(0.0) / k_norm);
        } else {
            normal_steps.push(step(a, b));
            normal_gaps_ms.push(b.stamp_ns.saturating_sub(a.stamp_ns) as f64 * 1e-6);
        }
    }
    assert_eq!(handovers.len(), 20, "20 handovers expected");
    let normal_max = normal_steps.iter().cloned().fold(0.0, f64::max);
    let mut gaps: Vec<f64> = handovers
        .iter()
        .map(|(a, b)| b.stamp_ns.saturating_sub(a.stamp_ns) as f64 * 1e-6)
        .collect();
    let origin_gaps: Vec<f64> = handovers
        .iter()
        .map(|(a, b)| b.origin_ns.saturating_sub(a.origin_ns) as f64 * 1e-6)
        .collect();
    let jumps: Vec<f64> = handovers.iter().map(|(a, b)| step(a, b)).collect();
    let worst_jump = jumps.iter().cloned().fold(0.0, f64::max);
    let worst_gap = gaps.iter().cloned().fold(0.0, f64::max);
    let worst_excess = excesses.iter().cloned().fold(0.0, f64::max);
    let worst_origin_gap = origin_gaps.iter().cloned().fold(0.0, f64::max);
    let normal_gap_max = normal_gaps_ms.iter().cloned().fold(0.0, f64::max);
    let normal_gap_p99 = percentile(&mut normal_gaps_ms, 0.99);
    println!(
        "{} estimates seen, 20 handovers: gap between the last sample of the old instance \
         and the first of the new: median {:.3} ms, max {worst_gap:.3} ms (EMG origin max \
         {worst_origin_gap:.3} ms); elsewhere in the stream: p99 {normal_gap_p99:.3} ms, \
         max {normal_gap_max:.3} ms. K_h step at the handovers: max {worst_jump:.3} N/m, \
         normal sample-to-sample max {normal_max:.3} N/m; added by a handover beyond its \
         neighbouring steps: max {worst_excess:.2e} of ||K_h||",
        seen.len(),
        percentile(&mut gaps, 0.5),
    );
    println!("first swap:\n{}", timelines[0]);
    assert!(
        worst_excess <= SWAP_TOLERANCE,
        "a handover added {worst_excess:.2e} of ||K_h|| to the stream's own step, more than \
         the swap's tolerance {:.1e}",
        SWAP_TOLERANCE
    );
    // 2 ms is the figure; on a loaded shared machine the stream itself sometimes
    // stalls longer (its own max is printed above), and a handover may then be no worse.
    assert!(
        worst_gap <= 2.0f64.max(normal_gap_max),
        "a handover left a {worst_gap:.3} ms gap in estimator/stiffness (elsewhere at most \
         {normal_gap_max:.3} ms)"
    );

    let late = robot_after
        .counters_as::<ipc_types::RobotSimCounters>()
        .late
        - robot_before
            .counters_as::<ipc_types::RobotSimCounters>()
            .late;
    let missing = robot_after
        .counters_as::<ipc_types::RobotSimCounters>()
        .missing
        - robot_before
            .counters_as::<ipc_types::RobotSimCounters>()
            .missing;
    let drops = robot_after
        .counters_as::<ipc_types::RobotSimCounters>()
        .drops_to_monitor
        - robot_before
            .counters_as::<ipc_types::RobotSimCounters>()
            .drops_to_monitor;
    println!(
        "robot-sim over the 20 swaps ({:.2} s): {late} late, {missing} missing answers, {drops} \
         drops to monitor mode",
        (robot_after.header.stamp_ns - robot_before.header.stamp_ns) as f64 * 1e-9
    );
    // What the operator feels: the robot stays in command mode through every swap.
    assert_eq!(drops, 0, "the robot left command mode during the swaps");
    assert_eq!(
        robot_after
            .counters_as::<ipc_types::RobotSimCounters>()
            .fri_state,
        ipc_types::fri_state::COMMAND
    );

    let pid = still.pid;
    g.down();
    assert_graph_gone(&prefix, &[pid, running.pid, first.pid]);
}

/// Stops `pid` (SIGSTOP) for `stall` as soon as the supervisor sends its first window command
/// (the handover) on estimator/control; false if none came within 10 s.
fn stall_at_handover(prefix: String, pid: u64, stall: Duration) -> std::thread::JoinHandle<bool> {
    std::thread::spawn(move || {
        let name = format!("test-stall-{}", std::process::id());
        let ctx = Context::without_signal_handler(&name, &prefix).unwrap();
        let sub = ctx
            .subscriber::<EstimatorCommand>(&ESTIMATOR_CONTROL)
            .unwrap();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if sub.receive_all(|_| {}).unwrap() > 0 {
                signal(pid, libc::SIGSTOP);
                std::thread::sleep(stall);
                signal(pid, libc::SIGCONT);
                return true;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        false
    })
}

#[test]
fn an_old_instance_stalled_at_the_handover_keeps_the_stream_in_order() {
    let mut g = swap_graph("swap-stall");
    let prefix = g.prefix.clone();
    let old = g
        .obs()
        .wait_for("stiffness-estimator", Duration::from_secs(10), |h| {
            h.counters_as::<EstimatorCounters>().estimates > 200
        });
    let stop = Arc::new(AtomicBool::new(false));
    let recorder = record(prefix.clone(), stop.clone());
    std::thread::sleep(Duration::from_millis(300));
    // The old instance stops for longer than the boundary is ahead (50 ms): the new one
    // reaches its first seq while the old one is still short of its last.
    let stalled = stall_at_handover(prefix.clone(), old.pid, Duration::from_millis(80));
    let out = teleimp(&prefix, &["swap", "stiffness-estimator"]);
    let timeline = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(stalled.join().unwrap(), "no handover command seen");
    assert!(
        out.status.success(),
        "the swap failed: {timeline}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::thread::sleep(Duration::from_millis(300));
    let new = g.obs().fresh("stiffness-estimator");
    stop.store(true, Ordering::Relaxed);
    let seen = recorder.join().unwrap();
    println!("{timeline}");

    for w in seen.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert_eq!(
            (b.seq, b.instance - a.instance <= 1),
            (a.seq + 1, true),
            "seq {} (instance {}) followed by {} (instance {})",
            a.seq,
            a.instance,
            b.seq,
            b.instance
        );
    }
    let ends = (
        seen.first().unwrap().instance,
        seen.last().unwrap().instance,
    );
    assert_eq!(ends, (1, 2), "one handover, from instance 1 to 2");
    let c = new.counters_as::<EstimatorCounters>();
    println!(
        "{} estimates seen in order; instance 2 held {} back, {} hold timeouts, {} superseded",
        seen.len(),
        c.held_back,
        c.hold_timeouts,
        c.superseded
    );
    assert_eq!(new.instance, 2);
    assert!(
        c.held_back > 0,
        "the new instance did not wait for the stalled one"
    );
    assert_eq!(c.hold_timeouts, 0, "an 80 ms stall is within the hold-back");
    let pid = new.pid;
    g.down();
    assert_graph_gone(&prefix, &[pid, old.pid]);
}

/// The pid of a stiffness-estimator of the graph `prefix` other than `running`, once one
/// runs (within 10 s).
fn candidate_pid(prefix: &str, running: u64) -> Option<u64> {
    let estimator = std::fs::canonicalize(ESTIMATOR).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(10) {
        let found = graph_pids(prefix).into_iter().find(|&pid| {
            pid != running
                && std::fs::read_link(format!("/proc/{pid}/exe")).is_ok_and(|e| e == estimator)
        });
        if found.is_some() {
            return found;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

#[test]
fn a_running_instance_that_dies_mid_swap_hands_over_to_the_warm_candidate() {
    let mut g = swap_graph("swap-die");
    let prefix = g.prefix.clone();
    let old = g
        .obs()
        .wait_for("stiffness-estimator", Duration::from_secs(10), |h| {
            h.counters_as::<EstimatorCounters>().estimates > 200
        });
    let stop = Arc::new(AtomicBool::new(false));
    let recorder = record(prefix.clone(), stop.clone());
    std::thread::sleep(Duration::from_millis(300));
    let swap = {
        let prefix = prefix.clone();
        std::thread::spawn(move || teleimp(&prefix, &["swap", "stiffness-estimator"]))
    };
    // The running instance stops as soon as the candidate exists (before it has published a
    // standby estimate, so the warm-up cannot be done), and is killed once the candidate has
    // had 400 ms to warm up: it dies in the middle of the swap.
    let candidate = candidate_pid(&prefix, old.pid).expect("no candidate started");
    signal(old.pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(400));
    // (Unless the supervisor's stall check has killed it already.)
    // SAFETY: a signal to a process of the test's own graph.
    unsafe { libc::kill(old.pid as i32, libc::SIGKILL) };
    let out = swap.join().unwrap();
    let timeline = String::from_utf8_lossy(&out.stdout).to_string();
    println!("{timeline}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "the swap failed although its candidate was warm"
    );
    for said in [
        "ended during the warm-up",
        "takeover: instance 2",
        "no cold restart of instance 1",
        "first estimate of instance 2 on the main stream",
        "swap done: stiffness-estimator is instance 2",
    ] {
        assert!(timeline.contains(said), "'{said}' not in the timeline");
    }
    assert!(!timeline.contains("keeps running"), "it did not");
    // Longer than any restart backoff: the candidate is the estimator, and no cold restart
    // of instance 1 came (it would be instance 3).
    std::thread::sleep(Duration::from_millis(1500));
    let now = g.obs().fresh("stiffness-estimator");
    assert_eq!((now.pid, now.instance), (candidate, 2));
    let estimators: Vec<u64> = graph_pids(&prefix)
        .into_iter()
        .filter(|&p| {
            std::fs::read_link(format!("/proc/{p}/exe"))
                .is_ok_and(|e| e.ends_with("stiffness-estimator"))
        })
        .collect();
    assert_eq!(estimators, [candidate], "one estimator runs");
    let status = String::from_utf8_lossy(&teleimp(&prefix, &["status"]).stdout).to_string();
    println!("{status}");
    stop.store(true, Ordering::Relaxed);
    let seen = recorder.join().unwrap();

    // One stream in order: instance 1 up to where it died, then instance 2 from the
    // takeover; never a repeat or a step back.
    let switch = seen
        .windows(2)
        .position(|w| w[0].instance != w[1].instance)
        .expect("instance 2 never published on the main stream");
    for w in seen.windows(2) {
        assert!(w[1].seq > w[0].seq, "seq {} then {}", w[0].seq, w[1].seq);
    }
    let (a, b) = (&seen[switch], &seen[switch + 1]);
    assert_eq!((a.instance, b.instance), (1, 2));
    assert!(seen[switch + 1..].iter().all(|s| s.instance == 2));
    let after = seen.len() - switch - 1;
    println!(
        "instance 1's last estimate seq {}, instance 2's first seq {} ({} seqs not published, \
         {:.1} ms apart); {after} estimates of instance 2 after it",
        a.seq,
        b.seq,
        b.seq - a.seq - 1,
        b.stamp_ns.saturating_sub(a.stamp_ns) as f64 * 1e-6
    );
    assert!(after > 300, "instance 2 published only {after} estimates");
    let robot = g.obs().fresh("robot-sim");
    assert_eq!(
        robot.counters_as::<ipc_types::RobotSimCounters>().fri_state,
        ipc_types::fri_state::COMMAND,
        "the robot left command mode"
    );
    g.down();
    assert_graph_gone(&prefix, &[candidate, old.pid]);
}
