//! The operator-sensing part of the graph as real processes: emg-acquisition (2 kHz),
//! mocap-acquisition and ft-acquisition (200 Hz, the Net F/T of robot-sim over RDT on
//! loopback) and the stiffness estimator run at their rates under the supervisor, and
//! `teleimp status` shows their rates and gap counts.

use crate::common;

use std::time::Duration;

use common::*;

const EMG_ACQ: &str = env!("CARGO_BIN_EXE_emg-acquisition");
const MOCAP_ACQ: &str = env!("CARGO_BIN_EXE_mocap-acquisition");
const FT_ACQ: &str = env!("CARGO_BIN_EXE_ft-acquisition");
const ESTIMATOR: &str = env!("CARGO_BIN_EXE_stiffness-estimator");

/// The rate and the gap count `teleimp status` printed for `name`.
fn status_of(table: &str, name: &str) -> (f64, u64) {
    let line = table
        .lines()
        .find(|l| l.split_whitespace().next() == Some(name))
        .unwrap_or_else(|| panic!("no line for {name} in\n{table}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let hz = words.iter().position(|w| *w == "Hz").expect("a rate");
    let rate: f64 = words[hz - 1].parse().unwrap();
    let gaps = line
        .split("gaps ")
        .nth(1)
        .and_then(|g| g.split([',', ' ']).next())
        .and_then(|g| g.parse().ok())
        .unwrap_or_else(|| panic!("no gap count in '{line}'"));
    (rate, gaps)
}

#[test]
fn the_sensing_processes_run_at_their_rates() {
    let prefix = unique_prefix("sense");
    let tmp = TempDir::new(&prefix);
    let (fri, netft) = (free_udp_port(), free_udp_port());
    let graph = tmp.0.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            r#"
[graph]
description = "sensing test graph"
startup_timeout_s = 20.0

[[process]]
name = "emg-acquisition"
binary = "{EMG_ACQ}"

[[process]]
name = "mocap-acquisition"
binary = "{MOCAP_ACQ}"

[[process]]
name = "stiffness-estimator"
binary = "{ESTIMATOR}"

[[process]]
name = "fri-bridge"
binary = "{FRI_BRIDGE}"
args = ["--bind", "127.0.0.1:{fri}"]

[[process]]
name = "robot-sim"
binary = "{ROBOT_SIM}"
args = ["--remote", "127.0.0.1:{fri}", "--netft-port", "{netft}"]
after = ["fri-bridge"]

[[process]]
name = "ft-acquisition"
binary = "{FT_ACQ}"
args = ["--netft-addr", "127.0.0.1:{netft}"]
after = ["robot-sim"]
"#
        ),
    )
    .unwrap();
    let mut sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    // Two seconds of steady state after every stream has started.
    obs.wait_for("ft-acquisition", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::AcquisitionCounters>().samples > 100
    });
    std::thread::sleep(Duration::from_secs(2));
    let status = teleimp(&prefix, &["status"]);
    assert!(status.status.success());
    let table = String::from_utf8_lossy(&status.stdout).into_owned();
    let mut counts = Vec::new();
    for (name, nominal) in [
        ("emg-acquisition", 2000.0),
        ("mocap-acquisition", 200.0),
        ("ft-acquisition", 200.0),
        ("stiffness-estimator", 2000.0),
    ] {
        let (rate, gaps) = status_of(&table, name);
        // The heartbeat's rate is measured over its last period: within 5 % of nominal.
        assert!(
            (rate - nominal).abs() < 0.05 * nominal,
            "{name} at {rate} Hz, not {nominal}\n{table}"
        );
        let h = obs.fresh(name);
        counts.push((
            name,
            h.counters_as::<ipc_types::AcquisitionCounters>().samples,
            gaps,
        ));
    }
    for (name, samples, gaps) in counts {
        // Gaps are samples a stalled process had to skip (more than 50 ms behind) or
        // records lost on the wire: at most a few on a loaded machine, none on loopback
        // RDT normally.
        assert!(
            gaps * 100 <= samples,
            "{name}: {gaps} gaps in {samples} samples\n{table}"
        );
    }
    let ft = obs.fresh("ft-acquisition");
    assert_eq!(
        ft.counters_as::<ipc_types::AcquisitionCounters>().bad,
        0,
        "RDT datagrams refused"
    );
    assert!(
        ft.counters_as::<ipc_types::FtCounters>().records
            >= ft.counters_as::<ipc_types::AcquisitionCounters>().samples
    );
    drop(obs);
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}
