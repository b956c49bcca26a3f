//! `teleimp up` with robot-sim and fri-bridge as real processes on real shared memory and
//! loopback UDP: the FRI loop runs at 1 kHz in command mode, status and latency report on
//! it, and `teleimp down` leaves no process and no iceoryx2 file behind.

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::{ROBOT_COMMAND, ROBOT_STATE};
use ipc_types::{fri_state, JointCommand, RobotState};
use teleimp_runtime::Context;

#[test]
fn five_seconds_of_fri_in_command_mode_then_clean_shutdown() {
    let (mut g, before) = SimGraph::start("up");
    let prefix = g.prefix.clone();
    let bridge = g.obs().fresh("fri-bridge");

    // Independently of robot-sim's counters, pair what the bridge published: every
    // command must reflect the sequence counter of the measurement it answers.
    let ctx =
        Context::without_signal_handler(&format!("test-pairs-{}", std::process::id()), &prefix)
            .unwrap();
    let states = ctx.subscriber::<RobotState>(&ROBOT_STATE).unwrap();
    let commands = ctx.subscriber::<JointCommand>(&ROBOT_COMMAND).unwrap();
    let mut sent = std::collections::HashMap::new();
    let (mut paired, mut mismatched) = (0u64, 0u64);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
        states
            .receive_all(|s| {
                sent.insert(s.header.origin_ns, s.fri_seq);
            })
            .unwrap();
        commands
            .receive_all(|c| match sent.remove(&c.header.origin_ns) {
                Some(seq) if seq == c.fri_seq => paired += 1,
                Some(_) => mismatched += 1,
                None => {}
            })
            .unwrap();
        g.obs().poll();
    }
    let after = g.obs().fresh("robot-sim");
    let answered = after
        .counters_as::<ipc_types::RobotSimCounters>()
        .answers_ok
        - before
            .counters_as::<ipc_types::RobotSimCounters>()
            .answers_ok;
    let measurements = after
        .counters_as::<ipc_types::RobotSimCounters>()
        .measurements
        - before
            .counters_as::<ipc_types::RobotSimCounters>()
            .measurements;
    let elapsed_s = (after.header.stamp_ns - before.header.stamp_ns) as f64 * 1e-9;
    println!(
        "robot-sim over {elapsed_s:.2} s: {measurements} measurements, {answered} answered in time, \
         {} late, {} missing; bridge pairs: {paired} matched, {mismatched} mismatched",
        after.counters_as::<ipc_types::RobotSimCounters>().late - before.counters_as::<ipc_types::RobotSimCounters>().late,
        after.counters_as::<ipc_types::RobotSimCounters>().missing - before.counters_as::<ipc_types::RobotSimCounters>().missing,
    );
    // Counts relative to what robot-sim sent: a VM stall that delays robot-sim's own clock
    // (CI: 4750 measurements in 5.13 s) is not the loop failing to answer.
    assert!(
        measurements >= 2500,
        "robot-sim sent only {measurements} measurements over {elapsed_s:.2} s"
    );
    assert!(
        answered * 100 >= measurements * 99,
        "only {answered} of {measurements} measurements answered in time over {elapsed_s:.2} s"
    );
    assert_eq!(
        after
            .counters_as::<ipc_types::RobotSimCounters>()
            .bad_answers,
        0,
        "robot-sim saw malformed answers"
    );
    assert_eq!(
        after.counters_as::<ipc_types::RobotSimCounters>().fri_state,
        fri_state::COMMAND,
        "robot left command mode"
    );
    assert_eq!(mismatched, 0);
    assert!(
        paired * 10 >= measurements * 9,
        "only {paired} state/command pairs seen for {measurements} measurements"
    );
    drop(commands);
    drop(states);
    drop(ctx);

    // The other commands read the same graph.
    let status = teleimp(&prefix, &["status"]);
    assert!(status.status.success());
    let table = String::from_utf8_lossy(&status.stdout);
    for name in ["fri-bridge", "robot-sim", "supervisor"] {
        assert!(
            table
                .lines()
                .any(|l| l.starts_with(name) && l.contains("running")),
            "{name} missing:\n{table}"
        );
    }
    let latency = teleimp(&prefix, &["latency", "--seconds", "1"]);
    assert!(latency.status.success());
    let report = String::from_utf8_lossy(&latency.stdout);
    for key in [
        "p50",
        "p99",
        "p99.9",
        "max",
        "loop: receive -> answer sent",
        "deadline misses",
        "robot-sim (its own view",
        "answer round trip",
        "drops to monitor mode",
    ] {
        assert!(report.contains(key), "'{key}' missing from:\n{report}");
    }

    let pids = [before.pid, bridge.pid, g.obs().fresh("supervisor").pid];
    let lines = g.down();
    assert!(
        lines.iter().any(|l| l.contains("domain released")),
        "{lines:?}"
    );
    assert_graph_gone(&prefix, &pids);
    let status = teleimp(&prefix, &["status"]);
    assert!(
        !status.status.success(),
        "status found processes after down"
    );
}

/// The README's example node (examples/hello.rs, built by `cargo test` with the other
/// examples) runs from a graph file of one entry: `teleimp up` starts it, `teleimp status`
/// lists it, `teleimp down` stops it cleanly.
#[test]
fn the_example_node_runs_from_one_graph_entry() {
    let prefix = unique_prefix("hello");
    let tmp = TempDir::new(&prefix);
    let graph = write_hello_graph(&tmp.0);
    let mut sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    let greeted = obs.wait_for("hello", Duration::from_secs(5), |h| h.ticks >= 2);
    assert_eq!(
        ipc_types::process_state::name(greeted.state),
        "running",
        "{greeted:?}"
    );
    let status = String::from_utf8_lossy(&teleimp(&prefix, &["status"]).stdout).to_string();
    assert!(
        status
            .lines()
            .any(|l| l.starts_with("hello") && l.contains("alive") && l.contains("running")),
        "{status}"
    );
    assert!(teleimp(&prefix, &["down"]).status.success());
    let exit = sup
        .guard
        .stop(Duration::from_secs(10))
        .expect("teleimp up exited");
    assert!(exit.success(), "{exit:?}");
    let log = std::fs::read_dir(std::env::temp_dir().join("teleimp").join(&prefix))
        .unwrap()
        .filter_map(Result::ok)
        .map(|run| run.path().join("hello.log"))
        .find(|p| p.exists())
        .expect("hello.log");
    let text = std::fs::read_to_string(log).unwrap();
    assert!(text.contains("hello #2"), "{text}");
    assert!(text.contains("hello: said hello"), "{text}");
}
