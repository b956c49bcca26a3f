//! The instruments of the robot loop, not its timing: a stalled remote shows as a drop to
//! monitor mode at the moment it happened, in `teleimp latency --json` and in
//! `teleimp status`; a stalled robot-sim shows as its own overruns, not as the remote's
//! late answers. Latency figures are printed, never asserted.

use crate::common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

/// `teleimp latency --json` over `seconds`, started now.
fn latency_json(prefix: &str, seconds: f64) -> Child {
    Command::new(TELEIMP)
        .args(["latency", "--json", "--seconds", &seconds.to_string()])
        .args(["--prefix", prefix])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn report(child: Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "teleimp latency failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn count(r: &serde_json::Value, key: &str) -> u64 {
    r[key]
        .as_u64()
        .unwrap_or_else(|| panic!("no count {key} in {r}"))
}

/// Runs `teleimp latency --json` for 3 s over the graph and, 1.2 s into it, stops
/// `process` with SIGSTOP for 30 ms. Returns when it was stopped (s from just before the
/// window started) and the report.
fn latency_around_a_stall(g: &mut SimGraph, process: &str) -> (f64, serde_json::Value) {
    let pid = g.obs().fresh(process).pid;
    let t0 = Instant::now();
    let child = latency_json(&g.prefix, 3.0);
    std::thread::sleep(Duration::from_millis(1200));
    let stopped_at = t0.elapsed().as_secs_f64();
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(30));
    signal(pid, libc::SIGCONT);
    (stopped_at, report(child))
}

#[test]
fn a_stalled_bridge_is_a_drop_to_monitor_mode_at_its_time_in_latency_and_status() {
    let (mut g, _) = SimGraph::start("lat-bridge");
    let prefix = g.prefix.clone();
    let (stopped_at, r) = latency_around_a_stall(&mut g, "fri-bridge");
    println!(
        "bridge stopped 30 ms at +{stopped_at:.3} s: latency says drops {}, late {}, missing \
         {}, overruns {}, drop times {}; p50 {} us, p99.9 {} us",
        r["drops_to_monitor"],
        r["late"],
        r["missing"],
        r["overruns"],
        r["robot"]["drop_times_s"],
        r["p50_us"],
        r["p99_9_us"]
    );
    assert!(count(&r, "drops_to_monitor") >= 1, "{r}");
    // 30 cycles went unanswered in time: each is a late or a missing answer.
    assert!(count(&r, "late") + count(&r, "missing") >= 20, "{r}");
    // The drop is placed at the stall (the window started after t0; it drops within the
    // 30 ms, once more than the allowed misses are in its window).
    let times: Vec<f64> = r["robot"]["drop_times_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_f64().unwrap())
        .collect();
    assert!(
        times
            .iter()
            .any(|&t| t <= stopped_at + 0.1 && t >= stopped_at - 0.5),
        "drops at {times:?}, stall at +{stopped_at:.3} s"
    );
    for key in ["p50_us", "p99_9_us", "max_us", "ticks", "deadline_misses"] {
        assert!(r[key].is_number(), "{key} missing in {r}");
    }

    // teleimp status shows robot-sim's totals since its start: at least the window's.
    let sim = g.obs().fresh("robot-sim");
    let status = String::from_utf8(teleimp(&prefix, &["status"]).stdout).unwrap();
    let line = status
        .lines()
        .find(|l| l.contains("robot-sim"))
        .unwrap_or_else(|| panic!("{status}"));
    println!("{line}");
    let shown = |what: &str| -> u64 {
        let at = line
            .find(what)
            .unwrap_or_else(|| panic!("no '{what}' in {line}"));
        line[at + what.len()..]
            .trim_start()
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let drops = shown("drops to monitor");
    assert!(drops >= count(&r, "drops_to_monitor"), "{line}\n{r}");
    assert!(
        drops
            <= sim
                .counters_as::<ipc_types::RobotSimCounters>()
                .drops_to_monitor
                + 1,
        "{line}"
    );
    let (late, missing) = (shown("late "), shown("missing "));
    assert!(
        late + missing >= count(&r, "late") + count(&r, "missing"),
        "status: late {late}, missing {missing}\n{r}"
    );
    g.down();
}

#[test]
fn a_stalled_robot_sim_is_its_own_overrun_not_the_remotes_late_answer() {
    let (mut g, _) = SimGraph::start("lat-robot");
    let (_, r) = latency_around_a_stall(&mut g, "robot-sim");
    println!(
        "robot-sim stopped 30 ms: overruns {}, late {}, missing {}, drops {}",
        r["overruns"], r["late"], r["missing"], r["drops_to_monitor"]
    );
    assert!(count(&r, "overruns") >= 1, "{r}");
    // The answer to the measurement before the stall arrived in time (by its kernel
    // stamp), and no measurement went out while robot-sim was stopped: nothing is charged
    // to the remote (a few late answers may come from this machine's own noise).
    assert!(count(&r, "late") + count(&r, "missing") < 5, "{r}");
    assert_eq!(count(&r, "drops_to_monitor"), 0, "{r}");
    g.down();
}

#[test]
fn without_the_right_to_real_time_the_graph_runs_and_says_so_once_per_process() {
    let _exclusive = fri_loop_exclusive();
    let prefix = unique_prefix("lat-plain");
    let tmp = TempDir::new(&prefix);
    let port = free_udp_port();
    // The default graph itself (the file embedded in teleimp), on this test's own ports.
    let netft_port = free_udp_port();
    let default = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/graphs/sim.toml"),
    )
    .unwrap();
    let robot_port = free_udp_port();
    let text = default
        .replace("fri = 49938 ", &format!("fri = {port} "))
        .replace("robot = 49939 ", &format!("robot = {robot_port} "))
        .replace("netft = 49152 ", &format!("netft = {netft_port} "));
    for p in [port, robot_port, netft_port] {
        assert_eq!(text.matches(&format!(" = {p} ")).count(), 1, "{text}");
    }
    let graph = tmp.0.join("default.toml");
    std::fs::write(&graph, text).unwrap();
    // Root without CAP_SYS_NICE (and RLIMIT_RTPRIO 0) is a plain user for SCHED_FIFO.
    let sup = Supervisor::start_via(
        &["setpriv", "--bounding-set=-sys_nice,-ipc_lock", "--"],
        &graph,
        &prefix,
    );
    let mut obs = Observer::new(&prefix);
    obs.wait_for("robot-sim", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::RobotSimCounters>().fri_state == ipc_types::fri_state::COMMAND
    });
    let lines = sup.lines.lock().unwrap().clone();
    for (name, prio) in [
        ("fri-bridge", 70),
        ("robot-sim", 80),
        ("min-effort-solver", 60),
        ("cms-cds-solver", 60),
    ] {
        // The supervisor's note follows the process's own line.
        let refused = format!("SCHED_FIFO priority {prio} refused");
        let at = lines
            .iter()
            .position(|l| l.starts_with(&format!("  {name} ")))
            .unwrap_or_else(|| panic!("{name} not started: {lines:?}"));
        assert!(
            lines.get(at + 1).is_some_and(|l| l.contains(&refused)),
            "{name}: {lines:?}"
        );
        let log = String::from_utf8(teleimp(&prefix, &["logs", name]).stdout).unwrap();
        assert_eq!(
            log.lines()
                .filter(|l| l.contains("real-time refused: SCHED_FIFO"))
                .count(),
            1,
            "{log}"
        );
    }
    assert_eq!(
        lines.iter().filter(|l| l.contains("refused")).count(),
        4,
        "one note per process that asked: {lines:?}"
    );
    drop(obs);
    let mut sup = sup;
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}
