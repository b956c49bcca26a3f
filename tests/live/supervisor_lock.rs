//! One supervisor per graph (issue 13, finding 4) and the cleanup of a dead one's leftovers
//! (finding 8): a second `teleimp up` on a live prefix starts nothing and names the running
//! supervisor, two started at once leave one running, and what a `teleimp up` killed with
//! SIGKILL leaves is removed by the next `up` or by `teleimp down --force`.

use crate::common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

#[test]
fn a_second_up_on_a_live_prefix_starts_nothing_and_names_the_running_one() {
    let prefix = unique_prefix("lock2nd");
    let tmp = TempDir::new(&prefix);
    let graph = write_hello_graph(&tmp.0);
    let mut sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    let before = obs.wait_for("hello", Duration::from_secs(5), |h| h.ticks >= 1);
    let pids = graph_pids(&prefix);
    assert_eq!(pids.len(), 1, "the graph is one process: {pids:?}");

    let out = teleimp(&prefix, &["up", graph.to_str().unwrap()]);
    assert!(!out.status.success(), "a second supervisor ran");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let holder = format!("already run by the supervisor pid {}", sup.guard.pid());
    assert!(stderr.contains(&holder), "{stderr}");
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("pid"),
        "something was started"
    );
    // No new process, and the running one carries on (same pid and instance, its ticks
    // counting on: not restarted, no second publisher of its name).
    assert_eq!(graph_pids(&prefix), pids);
    let after = obs.wait_for("hello", Duration::from_secs(5), |h| h.ticks > before.ticks);
    assert_eq!(
        (after.pid, after.instance),
        (before.pid, before.instance),
        "{after:?}"
    );

    drop(obs);
    assert!(teleimp(&prefix, &["down"]).status.success());
    let exit = sup.guard.stop(Duration::from_secs(10)).expect("exited");
    assert!(exit.success(), "{exit:?}");
    assert_graph_gone(&prefix, &pids);
}

#[test]
fn of_two_ups_started_at_once_one_runs_the_graph() {
    let prefix = unique_prefix("lockrace");
    let tmp = TempDir::new(&prefix);
    let graph = write_hello_graph(&tmp.0);
    let start = || {
        Command::new(TELEIMP)
            .args(["up", "--prefix", &prefix])
            .arg(&graph)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut ups = [
        Guard {
            child: start(),
            name: "teleimp up 1".into(),
        },
        Guard {
            child: start(),
            name: "teleimp up 2".into(),
        },
    ];
    // The refused one ends at once; the other runs until `down`.
    let t0 = Instant::now();
    let refused = loop {
        if let Some(i) = (0..2).find(|&i| ups[i].child.try_wait().unwrap().is_some()) {
            break i;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "neither was refused"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let winner = 1 - refused;
    let out = std::mem::replace(&mut ups[refused].child, start_noop())
        .wait_with_output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    let holder = format!("already run by the supervisor pid {}", ups[winner].pid());
    assert!(stderr.contains(&holder), "{stderr}");

    let mut obs = Observer::new(&prefix);
    obs.wait_for("hello", Duration::from_secs(10), |h| h.ticks >= 1);
    let pids = graph_pids(&prefix);
    assert_eq!(pids.len(), 1, "one graph of one process: {pids:?}");
    drop(obs);
    assert!(teleimp(&prefix, &["down"]).status.success());
    let exit = ups[winner].stop(Duration::from_secs(10)).expect("exited");
    assert!(exit.success(), "{exit:?}");
    assert_graph_gone(&prefix, &pids);
}

/// A child that has ended, to stand in a Guard slot whose child was taken out.
fn start_noop() -> std::process::Child {
    let mut c = Command::new("true").spawn().unwrap();
    c.wait().unwrap();
    c
}

/// Kills `teleimp up` with SIGKILL once its graph is up; returns the graph's pids. Its
/// processes end by PR_SET_PDEATHSIG; iceoryx2's management segment stays behind.
fn up_then_kill9(prefix: &str, graph: &std::path::Path) -> Vec<u64> {
    let mut sup = Supervisor::start(graph, prefix);
    let pids = graph_pids(prefix);
    assert_eq!(pids.len(), 1, "{pids:?}");
    signal(sup.guard.pid() as u64, libc::SIGKILL);
    sup.guard.child.wait().unwrap();
    let t0 = Instant::now();
    while pids.iter().any(|&p| alive(p)) {
        assert!(t0.elapsed() < Duration::from_secs(10), "{pids:?} outlived");
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = leftover_iceoryx_files(prefix);
    assert!(
        left.iter()
            .any(|p| p.to_string_lossy().ends_with("global_mgmt")),
        "kill -9 left no management segment (what this test is about): {left:?}"
    );
    pids
}

#[test]
fn down_force_cleans_what_a_killed_supervisor_left() {
    let prefix = unique_prefix("lockforce");
    let tmp = TempDir::new(&prefix);
    let graph = write_hello_graph(&tmp.0);
    let pids = up_then_kill9(&prefix, &graph);
    // Plain `down` has nobody to ask.
    assert!(!teleimp(&prefix, &["down"]).status.success());
    let out = teleimp(&prefix, &["down", "--force"]);
    assert!(out.status.success());
    assert_graph_gone(&prefix, &pids);
}

#[test]
fn down_force_ends_a_process_that_outlived_its_supervisor() {
    let prefix = unique_prefix("lockorphan");
    // A node of the graph with no supervisor (as one started by hand, or one whose
    // supervisor was killed before it could set PR_SET_PDEATHSIG).
    let mut orphan = spawn(hello_binary().to_str().unwrap(), &prefix, &[]);
    let mut obs = Observer::new(&prefix);
    obs.wait_for("hello", Duration::from_secs(5), |h| h.ticks >= 1);
    drop(obs);
    let out = teleimp(&prefix, &["down", "--force"]);
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("SIGTERM to hello (pid {})", orphan.pid())),
        "{stdout}"
    );
    let status = orphan.stop(Duration::from_secs(5)).expect("ended");
    assert!(
        status.success(),
        "hello did not stop on SIGTERM: {status:?}"
    );
    assert_graph_gone(&prefix, &[]);
}

#[test]
fn the_next_up_removes_what_a_killed_supervisor_left() {
    let prefix = unique_prefix("lockstale");
    let tmp = TempDir::new(&prefix);
    let graph = write_hello_graph(&tmp.0);
    up_then_kill9(&prefix, &graph);
    let mut sup = Supervisor::start(&graph, &prefix);
    sup.wait_for_line("leftovers of an earlier run", Duration::from_secs(1));
    let pids = graph_pids(&prefix);
    assert!(teleimp(&prefix, &["down"]).status.success());
    let exit = sup.guard.stop(Duration::from_secs(10)).expect("exited");
    assert!(exit.success(), "{exit:?}");
    assert_graph_gone(&prefix, &pids);
}
