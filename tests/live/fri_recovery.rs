//! kill -9 of fri-bridge under a running robot-sim: the robot counts the missing answers
//! and falls back to monitor mode; a restarted fri-bridge brings it back to command mode.

use crate::common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;
use ipc_types::fri_state;

#[test]
fn killed_bridge_drops_robot_to_monitor_and_a_new_bridge_recovers_it() {
    let (mut g, before) = SimGraph::start("kill");
    let (prefix, port) = (g.prefix.clone(), g.port);
    let obs = g.obs();
    let bridge = obs.fresh("fri-bridge");
    // SAFETY: SIGKILL to the bridge the supervisor started for this test's graph.
    assert_eq!(unsafe { libc::kill(bridge.pid as i32, libc::SIGKILL) }, 0);

    let dropped = obs.wait_for("robot-sim", Duration::from_secs(5), |h| {
        h.counters_as::<ipc_types::RobotSimCounters>().fri_state == fri_state::MONITOR
            && h.counters_as::<ipc_types::RobotSimCounters>().missing
                > before.counters_as::<ipc_types::RobotSimCounters>().missing
    });
    println!(
        "robot-sim after the kill: monitor mode, quality {}, {} missing answers",
        dropped
            .counters_as::<ipc_types::RobotSimCounters>()
            .fri_quality,
        dropped.counters_as::<ipc_types::RobotSimCounters>().missing
            - before.counters_as::<ipc_types::RobotSimCounters>().missing
    );
    g.sup
        .wait_for_line("fri-bridge (pid", Duration::from_secs(5));

    // A new bridge on the same port and graph.
    let mut restarted = Guard {
        child: Command::new(FRI_BRIDGE)
            .args(["--bind", &format!("127.0.0.1:{port}"), "--prefix", &prefix])
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
        name: "restarted fri-bridge".into(),
    };
    let obs = g.obs();
    let back = obs.wait_for("robot-sim", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::RobotSimCounters>().fri_state == fri_state::COMMAND
            && h.header.stamp_ns > dropped.header.stamp_ns
    });
    let settled = obs.fresh("robot-sim");
    assert_eq!(
        settled
            .counters_as::<ipc_types::RobotSimCounters>()
            .fri_state,
        fri_state::COMMAND
    );
    assert!(
        settled
            .counters_as::<ipc_types::RobotSimCounters>()
            .answers_ok
            > back.counters_as::<ipc_types::RobotSimCounters>().answers_ok
    );

    assert!(restarted
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    // The killed bridge's node was cleaned up (by the new bridge's node creation or by the
    // supervisor's final cleanup) and the domain released: nothing is left on disk.
    let lines = g.down();
    assert!(
        lines.iter().any(|l| l.contains("domain released")),
        "{lines:?}"
    );
    assert_eq!(
        leftover_iceoryx_files(&prefix),
        Vec::<std::path::PathBuf>::new()
    );
}
