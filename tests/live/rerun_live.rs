//! `teleimp rerun` of a live session: the full graph recorded from its start, with one
//! `teleimp swap stiffness-estimator` inside, re-run in process from the recording: every
//! target of both solvers and every answer of fri-bridge identical to the bit.

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::STIFFNESS;
use ipc_types::StiffnessEstimate;

#[test]
fn a_recorded_session_with_a_hot_swap_reruns_bit_for_bit() {
    // Outside the graph's directory, which goes with the graph.
    let keep = TempDir::new(&unique_prefix("rerun-rec"));
    let rec = keep.0.join("session.mcap");
    let (g, _) = SimGraph::start_graph("rerun", |dir, port| {
        let out = rec.clone();
        let graph = write_full_graph(dir, port, "");
        let text = std::fs::read_to_string(&graph).unwrap();
        // The recorder first, every other process after it: it sees the first samples.
        let mut text = text.replace("binary = \"", "after = [\"recorder\"]\nbinary = \"");
        text = text.replace("after = [\"recorder\"]\nbinary = \"{ROBOT_SIM}\"", "");
        let recorder = format!(
            "[[process]]\nname = \"recorder\"\nbinary = \"{RECORDER}\"\nargs = [\"--out\", \"{}\"]\n\n[[process]]",
            out.display()
        );
        let text = text.replacen("[[process]]", &recorder, 1);
        // robot-sim keeps its own `after` (fri-bridge) alone.
        let text = text.replace(
            &format!("after = [\"recorder\"]\nbinary = \"{ROBOT_SIM}\""),
            &format!("binary = \"{ROBOT_SIM}\""),
        );
        std::fs::write(&graph, text).unwrap();
        graph
    });
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(8));
    let swap = teleimp(&g.prefix, &["swap", "stiffness-estimator"]);
    assert!(
        swap.status.success(),
        "the swap failed: {}",
        String::from_utf8_lossy(&swap.stderr)
    );
    std::thread::sleep(Duration::from_secs(20).saturating_sub(start.elapsed()));
    g.down();

    // The swap is inside the recording: estimates of both instances.
    let estimates = teleimp_recording::read_samples::<StiffnessEstimate>(&rec, STIFFNESS.name)
        .expect("estimates recorded");
    let instances: std::collections::BTreeSet<u64> =
        estimates.iter().map(|(_, e)| e.instance).collect();
    assert_eq!(instances.into_iter().collect::<Vec<_>>(), vec![1, 2]);

    let out = run_teleimp(&["rerun", rec.to_str().unwrap(), "--json"]);
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "teleimp rerun failed");
    let v: serde_json::Value = serde_json::from_str(&text).expect("one JSON object");
    let compared = v["targets_compared"].as_u64().unwrap();
    assert_eq!(v["targets_identical"].as_u64().unwrap(), compared);
    assert!(v["first_divergence"].is_null());
    // Both solvers at 1 kHz for about 19.5 s of command mode.
    assert!(compared >= 38_000, "{compared} targets compared");
    for s in v["solvers"].as_array().unwrap() {
        assert!(s["compared"].as_u64().unwrap() >= 19_000, "{s}");
    }
    // Every answer of fri-bridge from its first, the robot's command mode and before.
    let commands = v["commands_compared"].as_u64().unwrap();
    assert_eq!(v["commands_identical"].as_u64().unwrap(), commands);
    assert!(commands >= 19_000, "{commands} commands compared");
}
