//! The supervisor under the whole simulated graph: every non-critical process killed with
//! SIGKILL is restarted by its policy (measured from the kill to the new process's first
//! heartbeat) while the FRI loop keeps answering (robot-sim's counters); a stopped
//! (SIGSTOP) process is reported stalled and replaced, or only reported under `never`;
//! `teleimp status`, `logs` and `restart` show and act on it; `teleimp down` stops
//! everything in order and leaves no process and no iceoryx2 file.

use crate::common;

use std::time::Duration;

use common::*;
use ipc_types::{monotonic_ns, Heartbeat};

/// robot-sim's (late, missing) answers.
fn misses(h: &Heartbeat) -> (u64, u64) {
    (
        h.counters_as::<ipc_types::RobotSimCounters>().late,
        h.counters_as::<ipc_types::RobotSimCounters>().missing,
    )
}

#[test]
fn kill_and_stop_are_detected_restarted_and_the_robot_loop_keeps_answering() {
    let (mut g, _) = SimGraph::start_graph("health", |dir, port| write_full_graph(dir, port, ""));
    let prefix = g.prefix.clone();

    // A quiet second for reference: the machine's own rate of late answers.
    let q0 = g.obs().fresh("robot-sim");
    std::thread::sleep(Duration::from_secs(1));
    let q1 = g.obs().fresh("robot-sim");
    println!(
        "quiet {:.2} s: {} late, {} missing answers",
        (q1.header.stamp_ns - q0.header.stamp_ns) as f64 * 1e-9,
        misses(&q1).0 - misses(&q0).0,
        misses(&q1).1 - misses(&q0).1
    );

    let mut old_pids = Vec::new();
    for name in [
        "emg-acquisition",
        "stiffness-estimator",
        "min-effort-solver",
        "cms-cds-solver",
    ] {
        let victim = g.obs().fresh(name);
        let before = g.obs().fresh("robot-sim");
        let killed_ns = monotonic_ns();
        signal(victim.pid, libc::SIGKILL);
        let back = g
            .obs()
            .wait_for(name, Duration::from_secs(5), |h| h.pid != victim.pid);
        // The first heartbeat seen of the new process: its stamp bounds the restart time
        // from above (the process may have been up a little earlier).
        let restart_ms = back.header.stamp_ns.saturating_sub(killed_ns) as f64 * 1e-6;
        // Let the restarted process settle in before robot-sim's counters are read again.
        g.obs().wait_for(name, Duration::from_secs(5), |h| {
            h.pid == back.pid && h.rate_hz > 0.0
        });
        let after = g.obs().fresh("robot-sim");
        let (late, missing) = (
            misses(&after).0 - misses(&before).0,
            misses(&after).1 - misses(&before).1,
        );
        println!(
            "kill -9 {name} (pid {}): new pid {} heartbeat {restart_ms:.1} ms after the kill; \
             robot-sim over {:.2} s: {late} late, {missing} missing answers",
            victim.pid,
            back.pid,
            (after.header.stamp_ns - before.header.stamp_ns) as f64 * 1e-9
        );
        assert!(
            restart_ms <= 500.0,
            "{name} restarted after {restart_ms:.1} ms"
        );
        assert_eq!(
            missing, 0,
            "the FRI loop missed answers while {name} restarted"
        );
        assert!(
            !alive(victim.pid),
            "{name}'s old pid {} not reaped",
            victim.pid
        );
        g.sup.wait_for_line(
            &format!(
                "removed the resources of dead node {name} (pid {})",
                victim.pid
            ),
            Duration::from_secs(5),
        );
        old_pids.push(victim.pid);
    }

    // A hung process with a restart policy: reported stalled, killed, replaced.
    let hung = g.obs().fresh("min-effort-solver");
    signal(hung.pid, libc::SIGSTOP);
    g.sup.wait_for_line(
        &format!(
            "min-effort-solver (pid {}) stalled: no heartbeat for",
            hung.pid
        ),
        Duration::from_secs(5),
    );
    let replaced = g
        .obs()
        .wait_for("min-effort-solver", Duration::from_secs(5), |h| {
            h.pid != hung.pid
        });
    assert!(!alive(hung.pid));
    old_pids.push(hung.pid);

    // Under `never` (mocap-acquisition in this graph) it is only reported, and recovers.
    let mocap = g.obs().fresh("mocap-acquisition");
    signal(mocap.pid, libc::SIGSTOP);
    g.sup.wait_for_line(
        &format!("mocap-acquisition (pid {}) stalled", mocap.pid),
        Duration::from_secs(5),
    );
    let status = teleimp(&prefix, &["status"]);
    assert!(status.status.success());
    let table = String::from_utf8_lossy(&status.stdout).to_string();
    let row = |name: &str| -> Vec<String> {
        table
            .lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("{name} missing from\n{table}"))
            .split_whitespace()
            .map(str::to_string)
            .collect()
    };
    // PROCESS PID HEALTH STATE UPTIME s RESTARTS ...
    assert_eq!(row("mocap-acquisition")[2], "stalled", "{table}");
    assert_eq!(row("min-effort-solver")[1], replaced.pid.to_string());
    assert_eq!(row("min-effort-solver")[6], "2", "{table}");
    for name in ["emg-acquisition", "stiffness-estimator", "cms-cds-solver"] {
        assert_eq!(row(name)[2], "alive", "{table}");
        assert_eq!(row(name)[6], "1", "{table}");
    }
    assert_eq!(row("fri-bridge")[6], "0", "{table}");
    assert!(
        table.contains("last error: == teleimp: failed: pid")
            && table.contains("stalled: no heartbeat"),
        "{table}"
    );
    signal(mocap.pid, libc::SIGCONT);
    g.sup.wait_for_line(
        &format!("mocap-acquisition (pid {}) heartbeat again", mocap.pid),
        Duration::from_secs(5),
    );

    // The logs of this run, with the supervisor's notes.
    let logs = teleimp(&prefix, &["logs", "cms-cds-solver"]);
    assert!(logs.status.success());
    let text = String::from_utf8_lossy(&logs.stdout);
    assert_eq!(text.matches("== teleimp: starting").count(), 2, "{text}");
    assert!(text.contains("killed by signal 9"), "{text}");
    assert!(!teleimp(&prefix, &["logs", "no-such-process"])
        .status
        .success());

    // An explicit restart.
    let before = g.obs().fresh("emg-acquisition");
    let out = teleimp(&prefix, &["restart", "emg-acquisition"]);
    assert!(out.status.success());
    let again = g
        .obs()
        .wait_for("emg-acquisition", Duration::from_secs(5), |h| {
            h.pid != before.pid
        });
    assert!(!alive(before.pid));
    old_pids.push(before.pid);

    let mut pids: Vec<u64> = [
        "emg-acquisition",
        "mocap-acquisition",
        "stiffness-estimator",
        "fri-bridge",
        "min-effort-solver",
        "cms-cds-solver",
        "robot-sim",
        "supervisor",
    ]
    .iter()
    .map(|n| g.obs().fresh(n).pid)
    .collect();
    assert!(pids.contains(&again.pid));
    pids.extend(old_pids);
    let lines = g.down();
    // Reverse start order, the bridge last.
    let stopped: Vec<&str> = lines
        .iter()
        .skip_while(|l| !l.contains("stopping the graph"))
        .filter_map(|l| l.trim().strip_prefix("stopped "))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        stopped,
        [
            "robot-sim",
            "cms-cds-solver",
            "min-effort-solver",
            "stiffness-estimator",
            "mocap-acquisition",
            "emg-acquisition",
            "fri-bridge"
        ],
        "{lines:?}"
    );
    assert_graph_gone(&prefix, &pids);
}
