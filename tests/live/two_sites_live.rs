//! The graph split over two sites (configs/graphs/operator_site.toml and robot_site.toml),
//! each its own iceoryx2 domain, linked by their `teleimp link` over zenoh through
//! tools/link-proxy (20 ms +- 5 ms each way on TCP, no reordering): the operator's samples
//! arrive on the robot site in order, byte for byte, with their delay measured across the
//! two clocks; a 2 s cut of the link makes the robot site hold the flange and the safe
//! stiffness, and it resumes without a step; the robot never leaves command mode.
//!
//! The two sites are two hosts where this machine lets the test make network namespaces
//! (root): the operator's and the robot's, each with its own loopback (the robot's 1 kHz
//! loop on it), and between them a third where the proxy runs, joined by two veth pairs
//! whose addresses exist only inside those namespaces; the links connect over them with
//! --allow-remote. Elsewhere the two sites are two domains on this host's loopback, as the
//! shipped graphs run by default; the test says which it ran.

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ipc_types::services::{ALL, LINK_ARRIVALS, MOCAP, ROBOT_COMMAND, ROBOT_STATE, STIFFNESS};
use ipc_types::{
    fri_state, monotonic_ns, Heartbeat, JointCommand, LinkArrival, LinkCounters, MocapFrame,
    RobotSimCounters, RobotState, Sample, SolverCounters, StiffnessEstimate,
};
use teleimp_runtime::{Context, Polled};

use crate::common::*;

fn graph(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/graphs")
        .join(name)
}

/// A --port-offset for robot_site.toml (link 7447, fri 49938, robot 49939, netft 49152)
/// whose ports were all free a moment ago.
fn robot_offset() -> u16 {
    let mut k = 2000 + (std::process::id() % 13_000) as u16;
    loop {
        let tcp = TcpListener::bind(("127.0.0.1", 7447 + k)).is_ok();
        let udp = [49938, 49939, 49152]
            .iter()
            .all(|p| UdpSocket::bind(("127.0.0.1", p + k)).is_ok());
        if tcp && udp {
            return k;
        }
        k = 2000 + (k + 7) % 13_000;
    }
}

/// Three network namespaces, made for one test and deleted with it: the operator's host,
/// the robot's host and the network between them ("wan", where the proxy runs). veth pairs
/// join operator-wan (192.0.2.0/30) and wan-robot (192.0.2.4/30): TEST-NET-1 addresses,
/// which exist only inside these namespaces, so nothing leaves this machine.
struct Namespaces {
    operator: String,
    wan: String,
    robot: String,
    /// The robot host's end of its veth pair.
    robot_veth: String,
    made: Vec<String>,
}

impl Namespaces {
    /// The operator's address, where its link listens.
    const OPERATOR: &'static str = "192.0.2.1";
    /// The proxy's address on the robot's side, where the robot's link connects.
    const WAN_ROBOT_SIDE: &'static str = "192.0.2.6";

    /// Makes the namespaces and their links, or says why they cannot be made here.
    fn make(tag: &str) -> Result<Self, String> {
        let id = std::process::id() % 100_000;
        let (a, b, c, d) = (
            format!("ti{id}a"),
            format!("ti{id}b"),
            format!("ti{id}c"),
            format!("ti{id}d"),
        );
        let mut ns = Self {
            operator: format!("{tag}-op"),
            wan: format!("{tag}-wan"),
            robot: format!("{tag}-robot"),
            robot_veth: c.clone(),
            made: vec![],
        };
        for name in [ns.operator.clone(), ns.wan.clone(), ns.robot.clone()] {
            ip(&["netns", "add", &name])?;
            ns.made.push(name.clone());
            ip(&["-n", &name, "link", "set", "lo", "up"])?;
        }
        let (op, wan, robot) = (ns.operator.clone(), ns.wan.clone(), ns.robot.clone());
        for (x, x_ns, x_addr, y, y_ns, y_addr) in [
            (&a, &op, "192.0.2.1/30", &b, &wan, "192.0.2.2/30"),
            (&c, &robot, "192.0.2.5/30", &d, &wan, "192.0.2.6/30"),
        ] {
            ip(&[
                "link", "add", x, "netns", x_ns, "type", "veth", "peer", "name", y, "netns", y_ns,
            ])?;
            for (dev, ns_name, addr) in [(x, x_ns, x_addr), (y, y_ns, y_addr)] {
                ip(&["-n", ns_name, "addr", "add", addr, "dev", dev])?;
                ip(&["-n", ns_name, "link", "set", dev, "up"])?;
            }
        }
        // No routes between the two /30s and no forwarding in a new namespace: the
        // operator's and the robot's host reach each other only through the proxy.
        Ok(ns)
    }

    /// `ip netns exec NAME`: the wrapper that runs a program in namespace `name`.
    fn exec(name: &str) -> [&str; 4] {
        ["ip", "netns", "exec", name]
    }

    /// Bytes received on the robot's veth: what came over the "network".
    fn robot_rx_bytes(&self) -> u64 {
        let out = Command::new("ip")
            .args(["netns", "exec", &self.robot, "cat"])
            .arg(format!(
                "/sys/class/net/{}/statistics/rx_bytes",
                self.robot_veth
            ))
            .output()
            .expect("ip netns exec runs");
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .unwrap_or(0)
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        for name in self.made.drain(..).rev() {
            if let Err(e) = ip(&["netns", "del", &name]) {
                eprintln!("cannot delete network namespace {name}: {e}");
            }
        }
    }
}

/// Runs `ip ARGS`; its error output if it fails.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// `name` from configs/graphs with `from` replaced by `to` (which must be in it), written
/// to `dir` next to a copy of the link file it names.
fn graph_with(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(graph(name)).unwrap();
    assert!(text.contains(from), "{name} no longer has '{from}'");
    let path = dir.join(name);
    std::fs::write(&path, text.replace(from, to)).unwrap();
    std::fs::copy(
        graph("two_sites.link.toml"),
        dir.join("two_sites.link.toml"),
    )
    .unwrap();
    path
}

/// The proxy between the two links, its event lines (monotonic time, words) collected.
struct Proxy {
    guard: Guard,
    lines: Arc<Mutex<Vec<(f64, String)>>>,
}

impl Proxy {
    /// Accepts on `listen` and forwards to `target` (address, port), run through `wrapper`
    /// (e.g. `ip netns exec NS`; empty: here).
    fn start(wrapper: &[&str], listen: (&str, u16), target: (&str, u16)) -> Self {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/link-proxy/proxy.py");
        // On CPU 0, away from the robot loop's CPU 1: it stands in for the network between
        // two hosts, and its loopback traffic is kernel work no priority defers.
        let mut child = command_via(wrapper, "taskset")
            .args(["-c", "0", "python3"])
            .arg(script)
            .args([
                "--listen-host",
                listen.0,
                "--listen",
                &listen.1.to_string(),
                "--target-host",
                target.0,
                "--target",
                &target.1.to_string(),
            ])
            .args(["--delay-ms", "20", "--jitter-ms", "5", "--cut-seconds", "2"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("python3 runs tools/link-proxy/proxy.py");
        let lines = Arc::new(Mutex::new(Vec::new()));
        let (out, sink) = (child.stdout.take().unwrap(), lines.clone());
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                println!("[proxy] {line}");
                if let Some((t, rest)) = line.split_once(' ') {
                    if let Ok(t) = t.parse::<f64>() {
                        sink.lock().unwrap().push((t, rest.to_string()));
                    }
                }
            }
        });
        let proxy = Self {
            guard: Guard {
                child,
                name: "link proxy".into(),
            },
            lines,
        };
        proxy.wait_for("listening", Duration::from_secs(10));
        proxy
    }

    /// The monotonic time (ns) of the first event line starting with `what`.
    fn wait_for(&self, what: &str, timeout: Duration) -> u64 {
        let t0 = Instant::now();
        loop {
            if let Some((t, _)) = self
                .lines
                .lock()
                .unwrap()
                .iter()
                .find(|(_, l)| l.starts_with(what))
            {
                return (t * 1e9) as u64;
            }
            assert!(t0.elapsed() < timeout, "the proxy never said '{what}'");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Every sample of a service kept, by its header's seq.
fn collect<T: Sample + Copy>(p: &Polled<T>, into: &mut Vec<T>) {
    p.receive_all(|s| into.push(*s)).unwrap();
}

fn bytes_by_seq<T: Sample>(v: &[T]) -> HashMap<u64, Vec<u8>> {
    v.iter()
        .map(|s| (s.header().seq, bytemuck::bytes_of(s).to_vec()))
        .collect()
}

#[test]
fn the_operator_site_reaches_the_robot_site_and_a_cut_link_is_held_and_resumed() {
    let _exclusive = fri_loop_exclusive();
    let prefix = unique_prefix("two");
    let tmp = TempDir::new(&prefix);
    let namespaces = match Namespaces::make(&format!("teleimp-{prefix}")) {
        Ok(ns) => {
            println!(
                "two hosts: network namespaces {}, {} (the proxy) and {}",
                ns.operator, ns.wan, ns.robot
            );
            Some(ns)
        }
        Err(why) => {
            println!(
                "no network namespaces here ({why}): the two sites run as two iceoryx2 \
                 domains on this host's loopback"
            );
            None
        }
    };
    let (proxy, robot, operator) = match &namespaces {
        Some(ns) => {
            // Each host has its own ports: the graphs' own, with the links' endpoints on
            // the namespaces' addresses.
            let link = 7447;
            let proxy = Proxy::start(
                &Namespaces::exec(&ns.wan),
                (Namespaces::WAN_ROBOT_SIDE, link),
                (Namespaces::OPERATOR, link),
            );
            let robot_graph = graph_with(
                &tmp.0,
                "robot_site.toml",
                r#""--connect", "tcp/127.0.0.1:${ports.link}""#,
                &format!(
                    r#""--connect", "tcp/{}:${{ports.link}}", "--allow-remote""#,
                    Namespaces::WAN_ROBOT_SIDE
                ),
            );
            let operator_graph = graph_with(
                &tmp.0,
                "operator_site.toml",
                r#""--listen", "tcp/127.0.0.1:${ports.link}""#,
                &format!(
                    r#""--listen", "tcp/{}:${{ports.link}}", "--allow-remote""#,
                    Namespaces::OPERATOR
                ),
            );
            let robot =
                Supervisor::start_full(&Namespaces::exec(&ns.robot), &robot_graph, &prefix, &[]);
            let operator = Supervisor::start_full(
                &Namespaces::exec(&ns.operator),
                &operator_graph,
                &prefix,
                &[],
            );
            (proxy, robot, operator)
        }
        None => {
            let operator_port = free_tcp_port();
            let k = robot_offset();
            let proxy = Proxy::start(&[], ("127.0.0.1", 7447 + k), ("127.0.0.1", operator_port));
            let robot = Supervisor::start_with(
                &graph("robot_site.toml"),
                &prefix,
                &["--port-offset", &k.to_string()],
            );
            let operator = Supervisor::start_with(
                &graph("operator_site.toml"),
                &prefix,
                &["--port-offset", &(operator_port - 7447).to_string()],
            );
            (proxy, robot, operator)
        }
    };
    let mut robot_obs = Observer::in_site(&prefix, "robot");
    let op_obs = Observer::in_site(&prefix, "operator");

    // Linked: the clocks synchronised and samples arriving; the robot in command mode and
    // the solvers following the operator (no hold).
    robot_obs.wait_for("link", Duration::from_secs(30), |h| {
        let c: LinkCounters = h.counters_as();
        c.synchronised == 1 && c.imported > 1000
    });
    robot_obs.wait_for("robot-sim", Duration::from_secs(30), |h| {
        h.counters_as::<RobotSimCounters>().fri_state == fri_state::COMMAND
    });
    robot_obs.wait_for("cms-cds-solver", Duration::from_secs(10), |h| {
        h.counters_as::<SolverCounters>().holding == 0
    });
    let drops_before = robot_obs
        .fresh("robot-sim")
        .counters_as::<RobotSimCounters>()
        .drops_to_monitor;

    // The robot site's view of the samples, next to the operator site's own.
    let ctx: &Context = robot_obs.context();
    let (r_mocap, r_stiff) = (
        ctx.polled::<MocapFrame>(&MOCAP).unwrap(),
        ctx.polled::<StiffnessEstimate>(&STIFFNESS).unwrap(),
    );
    let arrivals = ctx.polled::<LinkArrival>(&LINK_ARRIVALS).unwrap();
    let states = ctx.polled::<RobotState>(&ROBOT_STATE).unwrap();
    let commands = ctx.polled::<JointCommand>(&ROBOT_COMMAND).unwrap();
    let octx = op_obs.context();
    let (o_mocap, o_stiff) = (
        octx.polled::<MocapFrame>(&MOCAP).unwrap(),
        octx.polled::<StiffnessEstimate>(&STIFFNESS).unwrap(),
    );
    let (mut rm, mut rs, mut om, mut os) = (vec![], vec![], vec![], vec![]);
    let (mut arr, mut st, mut cmd) = (vec![], vec![], vec![]);
    let mut drain_all = |until: Instant| {
        while Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
            collect(&r_mocap, &mut rm);
            collect(&r_stiff, &mut rs);
            collect(&o_mocap, &mut om);
            collect(&o_stiff, &mut os);
            collect(&arrivals, &mut arr);
            collect(&states, &mut st);
            collect(&commands, &mut cmd);
        }
    };

    // 15 s linked, then the cut, then 4 s after the proxy lets connections in again.
    drain_all(Instant::now() + Duration::from_secs(15));
    let linked_until = monotonic_ns();
    let held_before = robot_obs
        .fresh("cms-cds-solver")
        .counters_as::<SolverCounters>()
        .held_ticks;
    let pid = proxy.guard.pid();
    signal(pid as u64, libc::SIGUSR1);
    let cut_ns = proxy.wait_for("cut", Duration::from_secs(5));
    drain_all(Instant::now() + Duration::from_millis(2500));
    let restored_ns = proxy.wait_for("restored", Duration::from_secs(5));
    drain_all(Instant::now() + Duration::from_secs(4));

    // Samples that crossed are the operator site's, byte for byte.
    for (name, there, here) in [
        ("sensors/mocap", bytes_by_seq(&om), bytes_by_seq(&rm)),
        ("estimator/stiffness", bytes_by_seq(&os), bytes_by_seq(&rs)),
    ] {
        let common: Vec<_> = here.keys().filter(|s| there.contains_key(s)).collect();
        assert!(
            common.len() > 1000,
            "{name}: only {} samples on both sites",
            common.len()
        );
        for seq in common {
            assert_eq!(
                here[seq], there[seq],
                "{name} seq {seq} differs across the link"
            );
        }
    }

    // In order, with the delay measured across the two clocks. On one host the clocks are
    // one, so the estimated offset must be within half the round trip of 0, and the
    // corrected delay within as much of the true one.
    let linked: Vec<_> = arr
        .iter()
        .filter(|a| a.header.stamp_ns < linked_until)
        .collect();
    for service in [&MOCAP, &STIFFNESS] {
        let index = ALL.iter().position(|s| s.name == service.name).unwrap() as u64;
        let seqs: Vec<u64> = linked
            .iter()
            .filter(|a| a.service == index)
            .map(|a| a.sample_seq)
            .collect();
        assert!(
            seqs.len() > 1000,
            "{}: {} arrivals",
            service.name,
            seqs.len()
        );
        assert!(
            seqs.windows(2).all(|w| w[1] == w[0] + 1),
            "{}: arrivals out of order or missing while linked",
            service.name
        );
    }
    let mut transit: Vec<f64> = vec![];
    for a in linked.iter().filter(|a| a.round_trip_ns > 0) {
        assert!(
            a.offset_ns.unsigned_abs() <= a.round_trip_ns / 2,
            "offset {} ns beyond half the round trip {} ns",
            a.offset_ns,
            a.round_trip_ns
        );
        transit.push((a.header.stamp_ns - a.sample_stamp_ns) as f64 * 1e-6);
    }
    transit.sort_by(f64::total_cmp);
    let p50 = transit[transit.len() / 2];
    let p99 = transit[transit.len() * 99 / 100];
    println!("operator -> robot transit (same-host clock): p50 {p50:.2} ms, p99 {p99:.2} ms");
    assert!(
        p50 >= 15.0,
        "the proxy's 20 ms +- 5 ms are not in the delay: p50 {p50} ms"
    );

    // The cut: the hold engages after the last arrival, within the timeout (100 ms) and a
    // few ticks; the flange stays within 1 mm meanwhile.
    let last_before = arr
        .iter()
        .filter(|a| a.header.stamp_ns < cut_ns + 60_000_000)
        .map(|a| a.header.stamp_ns)
        .max()
        .unwrap();
    let first_after = arr
        .iter()
        .filter(|a| a.header.stamp_ns > restored_ns)
        .map(|a| a.header.stamp_ns)
        .min()
        .expect("samples arrive again after the link is back");
    assert!(
        arr.iter()
            .all(|a| a.header.stamp_ns <= last_before || a.header.stamp_ns >= first_after),
        "samples arrived while the link was cut"
    );
    robot_obs.poll();
    let solver: SolverCounters = robot_obs.latest["cms-cds-solver"].counters_as();
    assert_eq!(solver.holding, 0, "still holding after the link came back");
    assert!(
        solver.holds >= 1 && solver.stiffness_holds >= 1,
        "{solver:?}"
    );
    // The ticks held: from the hold's start to the first frame after the link returned.
    let silence_ms = (first_after - last_before) as f64 * 1e-6;
    let held_ms = (solver.held_ticks - held_before) as f64;
    println!(
        "link silent {silence_ms:.0} ms (cut {:.0} ms), held {held_ms:.0} ticks",
        (restored_ns - cut_ns) as f64 * 1e-6
    );
    assert!(
        held_ms <= silence_ms - 100.0 + 30.0,
        "held {held_ms} ticks of {silence_ms} ms"
    );
    assert!(
        held_ms >= silence_ms - 100.0 - 30.0,
        "held {held_ms} ticks of {silence_ms} ms"
    );

    let hold_start = last_before + 100_000_000;
    let held: Vec<&RobotState> = st
        .iter()
        .filter(|s| s.header.stamp_ns > hold_start + 2_000_000 && s.header.stamp_ns < first_after)
        .collect();
    assert!(held.len() > 1000, "{} states while held", held.len());
    let at = |s: &RobotState| [s.pose[3], s.pose[7], s.pose[11]];
    let p0 = at(held[0]);
    let moved = held
        .iter()
        .map(|s| {
            let p = at(s);
            ((p[0] - p0[0]).powi(2) + (p[1] - p0[1]).powi(2) + (p[2] - p0[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    // The flange's speed over the 20 ms before the hold began.
    let before: Vec<&RobotState> = st
        .iter()
        .filter(|s| s.header.stamp_ns > hold_start - 20_000_000 && s.header.stamp_ns <= hold_start)
        .collect();
    let (a, b) = (at(before[0]), at(before[before.len() - 1]));
    let v0 = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        / ((before[before.len() - 1].header.stamp_ns - before[0].header.stamp_ns) as f64 * 1e-9);
    println!(
        "flange moved {:.3} mm while held (moving {:.1} mm/s as the hold began)",
        moved * 1e3,
        v0 * 1e3
    );
    assert!(
        v0 > 5e-3,
        "the robot was not moving as the link dropped: {v0} m/s"
    );
    assert!(moved < 1e-3, "the flange moved {moved} m while held");

    // The resume: no step of q_cmd or of the joint stiffness larger than the largest of
    // the 15 s linked before the cut.
    let step = |a: &[f64; 7], b: &[f64; 7]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let in_window = |t0: u64, t1: u64| {
        st.windows(2)
            .filter(|w| w[0].header.stamp_ns > t0 && w[1].header.stamp_ns < t1)
            .filter(|w| w[1].header.seq == w[0].header.seq + 1)
            .map(|w| step(&w[1].q_cmd, &w[0].q_cmd))
            .fold(0.0, f64::max)
    };
    let normal = in_window(0, linked_until);
    let resume = in_window(first_after - 5_000_000, first_after + 2_000_000_000);
    println!("largest q_cmd step: linked {normal:.2e} rad, resuming {resume:.2e} rad");
    assert!(
        resume < normal,
        "resume step {resume} rad, normal {normal} rad"
    );
    let k_held = cmd
        .iter()
        .filter(|c| c.header.stamp_ns > hold_start + 20_000_000 && c.header.stamp_ns < first_after)
        .flat_map(|c| c.stiffness)
        .fold(0.0, f64::max);
    // Blended back over resume_blend_s (0.5 s) from the hold's stiffness: a smoothstep
    // changes at most 1.5 K_held / 0.5 s, so between two commands at most that times the
    // time between the CMS-CDS targets they carry (a tick, or two after a late one; 0.2 ms
    // more for the target's publication after its computation), plus 3 Nm/rad for what the
    // estimates change. A step would be thousands.
    let (t0, t1) = (first_after - 5_000_000, first_after + 2_000_000_000);
    let (mut k_resume, mut k_over) = (0.0f64, f64::NEG_INFINITY);
    for w in cmd
        .windows(2)
        .filter(|w| w[0].header.stamp_ns > t0 && w[1].header.stamp_ns < t1)
    {
        let dt_s = w[1]
            .inputs
            .cms_cds_stamp_ns
            .saturating_sub(w[0].inputs.cms_cds_stamp_ns) as f64
            * 1e-9;
        let bound = 1.5 * k_held * (dt_s + 0.2e-3) / 0.5 + 3.0;
        let k = step(&w[1].stiffness, &w[0].stiffness);
        k_resume = k_resume.max(k);
        k_over = k_over.max(k - bound);
    }
    println!(
        "largest K_c step resuming: {k_resume:.2} Nm/rad (held at {k_held:.0}; closest to \
         its blend's bound: {:.2} Nm/rad under it)",
        -k_over
    );
    assert!(k_held > 500.0, "not held stiff: {k_held} Nm/rad");
    assert!(
        k_over < 0.0,
        "K_c stepped {k_resume} Nm/rad on resume, {k_over} over its bound"
    );

    // The robot never left command mode.
    let after = robot_obs
        .fresh("robot-sim")
        .counters_as::<RobotSimCounters>();
    assert_eq!(
        after.drops_to_monitor, drops_before,
        "the robot left command mode"
    );
    assert_eq!(after.fri_state, fri_state::COMMAND);
    assert!(st.iter().all(|s| s.fri_state == fri_state::COMMAND));

    let hb: Heartbeat = robot_obs.latest["link"];
    println!("robot link: {:?}", hb.counters_as::<LinkCounters>());
    // The ports before their nodes.
    drop((
        r_mocap, r_stiff, arrivals, states, commands, o_mocap, o_stiff,
    ));
    drop(robot_obs);
    drop(op_obs);
    down_site(&prefix, "operator", operator);
    down_site(&prefix, "robot", robot);
    if let Some(ns) = &namespaces {
        let rx = ns.robot_rx_bytes();
        println!("the robot host received {rx} bytes over its veth");
        assert!(
            rx > 1_000_000,
            "the sites did not talk over the namespaces' link: {rx} bytes"
        );
    }
    drop(proxy);
    drop(namespaces);
}

/// `teleimp --site SITE down` and the supervisor's successful exit.
fn down_site(prefix: &str, site: &str, mut sup: Supervisor) {
    assert!(teleimp(prefix, &["--site", site, "down"]).status.success());
    let status = sup
        .guard
        .stop(Duration::from_secs(15))
        .expect("supervisor exited");
    assert!(
        status.success(),
        "teleimp up ({site}) ended with {status:?}"
    );
}
