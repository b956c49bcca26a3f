//! A critical process whose restarts are exhausted stops the graph in the safe order: the
//! emg-acquisition here replays a one-second file and ends each time (restart `always`,
//! exponential backoff, at most 2 in a row), then robot-sim is stopped and the FRI bridge,
//! which holds the robot, last. The supervisor reports the stop as a failure.

use crate::common;

use std::fmt::Write;
use std::time::Duration;

use common::*;

#[test]
fn exhausted_restarts_of_a_critical_process_stop_the_graph_bridge_last() {
    let prefix = unique_prefix("crit");
    let tmp = TempDir::new(&prefix);
    let emg = tmp.0.join("emg.csv");
    let mut csv = String::from("time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n");
    for k in 0..2000 {
        let t = k as f64 / 2000.0;
        let v = (t * 300.0).sin() * 1e-4;
        writeln!(csv, "{t},{v},{v},{v},{v},{v},{v},{v},{v}").unwrap();
    }
    std::fs::write(&emg, csv).unwrap();
    let port = free_udp_port();
    let graph = tmp.0.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"
[graph]
startup_timeout_s = 20.0
backoff_initial_ms = 20

[[process]]
name = "fri-bridge"
binary = "{FRI_BRIDGE}"
args = ["--bind", "127.0.0.1:{port}"]
critical = true
stop_last = true

[[process]]
name = "robot-sim"
binary = "{ROBOT_SIM}"
args = ["--remote", "127.0.0.1:{port}", "--netft-port", "0"]
after = ["fri-bridge"]
critical = true

[[process]]
name = "emg-acquisition"
binary = "{EMG_ACQUISITION}"
args = ["--source", "replay", "--file", "{}"]
restart = "always"
max_restarts = 2
critical = true
"#,
            emg.display()
        ),
    )
    .unwrap();
    let mut sup = Supervisor::start(&graph, &prefix);
    sup.wait_for_line("teleimp up: iceoryx2:", Duration::from_secs(20));
    let status = sup.guard.stop(Duration::from_secs(10)).expect("exited");
    assert!(
        !status.success(),
        "a critical failure must fail `teleimp up`"
    );
    let lines = sup.lines.lock().unwrap().clone();
    let find = |needle: &str| {
        lines
            .iter()
            .position(|l| l.contains(needle))
            .unwrap_or_else(|| panic!("no '{needle}' in {lines:#?}"))
    };
    // Backoff doubles: 20 ms, then 40 ms; then the limit.
    let first = find("emg-acquisition: restart in 20 ms (policy always, 1 of 2 in a row)");
    let second = find("emg-acquisition: restart in 40 ms (policy always, 2 of 2 in a row)");
    let exhausted = find("emg-acquisition: 2 restarts in a row exhausted");
    let stopping = find("stopping the graph (critical process emg-acquisition exit 0)");
    let robot = find("stopped robot-sim");
    let bridge = find("stopped fri-bridge");
    assert!(first < second && second < exhausted && exhausted < stopping);
    assert!(
        stopping < robot && robot < bridge,
        "the bridge must stop last: {lines:#?}"
    );
    assert_eq!(
        lines
            .iter()
            .filter(|l| l.contains("restarted emg-acquisition"))
            .count(),
        2
    );
    assert_eq!(
        leftover_iceoryx_files(&prefix),
        Vec::<std::path::PathBuf>::new()
    );
}
