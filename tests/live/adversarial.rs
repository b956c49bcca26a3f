//! The robot loop's trust boundaries against a hostile local process (issue 13), on
//! loopback only: foreign FRI datagrams at both ends of the loop and foreign Net F/T
//! requests are counted and change nothing the robot sees; random datagrams at every UDP
//! port crash nothing; two default graphs run side by side under two prefixes.

use crate::common;

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::*;
use ipc_types::{FriBridgeCounters, FtCounters, Heartbeat, RobotSimCounters};

/// Ports of one test graph: the bridge's, robot-sim's own, the Net F/T's.
struct Ports {
    fri: u16,
    robot: u16,
    netft: u16,
}

/// fri-bridge (answering 127.0.0.1, any port), robot-sim with its Net F/T, ft-acquisition.
fn write_graph(dir: &Path, p: &Ports) -> PathBuf {
    let text = format!(
        r#"
[graph]
startup_timeout_s = 20.0

[[process]]
name = "fri-bridge"
binary = "{FRI_BRIDGE}"
args = ["--bind", "127.0.0.1:{fri}"]

[[process]]
name = "robot-sim"
binary = "{ROBOT_SIM}"
args = ["--remote", "127.0.0.1:{fri}", "--bind", "127.0.0.1:{robot}", "--netft-port", "{netft}"]
after = ["fri-bridge"]

[[process]]
name = "ft-acquisition"
binary = "{FT_ACQUISITION}"
args = ["--source", "netft", "--netft-addr", "127.0.0.1:{netft}"]
after = ["robot-sim"]
"#,
        fri = p.fri,
        robot = p.robot,
        netft = p.netft
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn start() -> (SimGraph, Ports) {
    let ports = Ports {
        fri: 0,
        robot: free_udp_port(),
        netft: free_udp_port(),
    };
    let (robot, netft) = (ports.robot, ports.netft);
    let (mut g, _) = SimGraph::start_graph("adv", |dir, fri| {
        write_graph(dir, &Ports { fri, robot, netft })
    });
    g.obs()
        .wait_for("ft-acquisition", Duration::from_secs(10), |h| {
            h.counters_as::<FtCounters>().samples > 0
        });
    let ports = Ports {
        fri: g.port,
        ..ports
    };
    (g, ports)
}

/// The three heartbeats the checks read.
struct Seen {
    bridge: FriBridgeCounters,
    robot: RobotSimCounters,
    ft: FtCounters,
    pids: [u64; 3],
}

fn seen(g: &mut SimGraph) -> Seen {
    let obs = g.obs();
    let [b, r, f]: [Heartbeat; 3] =
        ["fri-bridge", "robot-sim", "ft-acquisition"].map(|n| obs.fresh(n));
    Seen {
        bridge: b.counters_as(),
        robot: r.counters_as(),
        ft: f.counters_as(),
        pids: [b.pid, r.pid, f.pid],
    }
}

/// Datagrams the kernel dropped for full receive buffers, machine-wide (UDP RcvbufErrors
/// of /proc/net/snmp): what a socket never saw cannot be counted by its process.
fn udp_rcvbuf_errors() -> u64 {
    let snmp = std::fs::read_to_string("/proc/net/snmp").unwrap();
    let mut udp = snmp.lines().filter(|l| l.starts_with("Udp:"));
    let (names, values) = (udp.next().unwrap(), udp.next().unwrap());
    let i = names
        .split_whitespace()
        .position(|n| n == "RcvbufErrors")
        .unwrap();
    values.split_whitespace().nth(i).unwrap().parse().unwrap()
}

/// Sends `per_target` datagrams to each target, ten per target every 10 ms (so robot-sim,
/// which reads its socket once a cycle, is not asked to buffer more than a stall's worth),
/// `make(k, target)` making the k-th. Returns the bytes each `from` socket received back.
fn flood(
    targets: &[(UdpSocket, SocketAddr)],
    per_target: usize,
    mut make: impl FnMut(usize, usize) -> Vec<u8>,
) -> Vec<usize> {
    let t0 = Instant::now();
    let mut k = 0;
    let mut back = vec![0; targets.len()];
    let mut buf = [0u8; 2048];
    while k < per_target {
        for (t, (from, to)) in targets.iter().enumerate() {
            for j in k..(k + 10).min(per_target) {
                from.send_to(&make(j, t), to).unwrap();
            }
            while let Ok(n) = from.recv(&mut buf) {
                back[t] += n.max(1);
            }
        }
        k += 10;
        let due = t0 + Duration::from_millis(k as u64);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
    }
    std::thread::sleep(Duration::from_millis(200));
    for (t, (from, _)) in targets.iter().enumerate() {
        while let Ok(n) = from.recv(&mut buf) {
            back[t] += n.max(1);
        }
    }
    back
}

fn foreign_socket(ip: &str) -> UdpSocket {
    let s = UdpSocket::bind(format!("{ip}:0")).unwrap();
    s.set_nonblocking(true).unwrap();
    s
}

fn misses(r: &RobotSimCounters) -> u64 {
    r.late + r.missing
}

/// Acceptance of issue 13: 10 000 foreign FRI datagrams at each end of the loop and 10 000
/// foreign Net F/T requests in 10 s: none answered, each counted as foreign, robot-sim's
/// misses no more than in the 10 s before, the F/T stream to ft-acquisition unbroken.
#[test]
fn a_foreign_flood_changes_nothing_the_robot_sees() {
    let (mut g, ports) = start();
    let n = 10_000;
    let quiet0 = seen(&mut g);
    std::thread::sleep(Duration::from_secs(10));
    let quiet1 = seen(&mut g);
    let drops0 = udp_rcvbuf_errors();
    let to = |port: u16| SocketAddr::from(([127, 0, 0, 1], port));
    let targets = [
        // A fake robot at the bridge: well-formed measurements in command mode.
        (foreign_socket("127.0.0.2"), to(ports.fri)),
        // A fake remote at the robot: well-formed commands with guessed sequence numbers.
        (foreign_socket("127.0.0.2"), to(ports.robot)),
        // A fake client at the Net F/T: start (to move the stream), stop, bias.
        (foreign_socket("127.0.0.3"), to(ports.netft)),
    ];
    let back = flood(&targets, n, |k, t| match t {
        0 => {
            let mut m = teleimp_fri::Measurement {
                state: teleimp_fri::State::Command,
                ..Default::default()
            };
            m.header.send_seq = k as u16;
            let mut b = [0u8; teleimp_fri::MSR_SIZE];
            m.encode(&mut b);
            b.to_vec()
        }
        1 => {
            let mut c = teleimp_fri::Command::default();
            c.header.refl_seq = k as u16;
            let mut b = [0u8; teleimp_fri::CMD_SIZE];
            c.encode(&mut b);
            b.to_vec()
        }
        _ => {
            use teleimp_netft::{Command, Request};
            let cmd = [
                Command::StartRealTime,
                Command::Stop,
                Command::SetSoftwareBias,
            ][k % 3];
            Request::new(cmd).encode().to_vec()
        }
    });
    let flood1 = seen(&mut g);
    let dropped = udp_rcvbuf_errors() - drops0;
    println!(
        "sent {n} to each of bridge, robot, Net F/T; kernel drops {dropped}; answered {back:?}"
    );

    assert_eq!(back, [0, 0, 0], "a foreign peer was answered");
    assert_eq!(flood1.pids, quiet0.pids, "a process was restarted");
    let counted = [
        flood1.bridge.foreign - quiet1.bridge.foreign,
        flood1.robot.fri_foreign - quiet1.robot.fri_foreign,
        flood1.robot.netft_foreign - quiet1.robot.netft_foreign,
    ];
    println!("counted as foreign: {counted:?}");
    for c in counted {
        assert!(
            c <= n as u64 && c + dropped >= n as u64,
            "counted {counted:?} of {n} each"
        );
    }
    let (bad_before, bad_after) = (quiet1.robot.bad_answers, flood1.robot.bad_answers);
    assert_eq!(bad_after, bad_before, "a foreign command reached the robot");
    let quiet = misses(&quiet1.robot) - misses(&quiet0.robot);
    let flooded = misses(&flood1.robot) - misses(&quiet1.robot);
    println!("robot-sim misses: {quiet} in the quiet 10 s, {flooded} in the flood");
    // A starved robot misses hundreds (100 junk datagrams once stopped it); this machine's
    // own stalls cost a few either way.
    assert!(flooded <= 2 * quiet + 20, "{flooded} misses vs {quiet}");
    // The stream was never moved or stopped: no restart of it, no sequence gap.
    assert_eq!(
        flood1.ft.restarts, quiet1.ft.restarts,
        "the F/T stream broke"
    );
    assert_eq!(flood1.ft.gaps, quiet1.ft.gaps, "records were lost");
    assert!(flood1.ft.samples > quiet1.ft.samples);
    g.down();
}

/// 10 000 random datagrams at each UDP port, from the robot's and the client's own
/// address (so the decoders read them) and from a foreign one: nothing crashes, every
/// datagram is counted as foreign or refused.
#[test]
fn random_datagrams_at_every_port_crash_nothing() {
    let (mut g, ports) = start();
    let n = 10_000;
    let before = seen(&mut g);
    let drops0 = udp_rcvbuf_errors();
    let to = |port: u16| SocketAddr::from(([127, 0, 0, 1], port));
    let targets = [
        (foreign_socket("127.0.0.1"), to(ports.fri)),
        (foreign_socket("127.0.0.2"), to(ports.fri)),
        (foreign_socket("127.0.0.1"), to(ports.robot)),
        (foreign_socket("127.0.0.1"), to(ports.netft)),
    ];
    // xorshift64*: reproducible, no dependency.
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    let sizes = [0usize, 1, 8, 35, 36, 37, 375, 376, 377, 915, 916, 917, 1500];
    let back = flood(&targets, n, |_, _| {
        let len = sizes[(next() % sizes.len() as u64) as usize];
        (0..len).map(|_| next() as u8).collect()
    });
    let after = seen(&mut g);
    let dropped = udp_rcvbuf_errors() - drops0;
    println!("kernel drops {dropped}; bytes back {back:?}");
    assert_eq!(
        after.pids, before.pids,
        "a process crashed or was restarted"
    );
    let bridge_counted = (after.bridge.bad_datagrams + after.bridge.foreign)
        - (before.bridge.bad_datagrams + before.bridge.foreign);
    let robot_counted = after.robot.fri_foreign - before.robot.fri_foreign;
    let netft_counted = after.robot.netft_bad_requests - before.robot.netft_bad_requests
        + (after.robot.netft_requests - before.robot.netft_requests);
    println!("counted: bridge {bridge_counted}, robot {robot_counted}, Net F/T {netft_counted}");
    // Random bytes of a measurement's length may pass the decoder (FRI has no checksum):
    // those are the robot's address's own, answered and counted as answers, not lost.
    for (what, c, sent) in [
        ("bridge", bridge_counted, 2 * n),
        ("robot-sim", robot_counted, n),
        ("Net F/T", netft_counted, n),
    ] {
        assert!(
            c <= sent as u64 && c + dropped >= sent as u64,
            "{what}: {c} of {sent}"
        );
    }
    assert_eq!(after.robot.bad_answers, before.robot.bad_answers);
    g.down();
}

/// Two default graphs, the second with --port-offset, run side by side under two prefixes,
/// each in command mode and answering only its own robot.
#[test]
fn two_default_graphs_run_side_by_side() {
    let _exclusive = fri_loop_exclusive();
    let (a, b) = (unique_prefix("sideA"), unique_prefix("sideB"));
    let up = |prefix: &str, offset: &str| {
        let child = std::process::Command::new(TELEIMP)
            .args(["up", "--prefix", prefix, "--port-offset", offset])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        Guard {
            child,
            name: format!("teleimp up {prefix}"),
        }
    };
    // Offsets off the shipped ports, so a graph of the developer's own is not in the way.
    let mut sups = [up(&a, "1000"), up(&b, "1100")];
    for prefix in [&a, &b] {
        let mut obs = Observer::new(prefix);
        let h = obs.wait_for("robot-sim", Duration::from_secs(30), |h| {
            h.counters_as::<RobotSimCounters>().answers_ok > 10_000
        });
        let r: RobotSimCounters = h.counters_as();
        let bridge: FriBridgeCounters = obs.fresh("fri-bridge").counters_as();
        println!("{prefix}: {r:?}\n{bridge:?}");
        assert_eq!((r.fri_foreign, bridge.foreign), (0, 0), "{prefix}");
        assert!(bridge.answered > 10_000, "{prefix}");
    }
    for (prefix, sup) in [&a, &b].into_iter().zip(sups.iter_mut()) {
        let pids = graph_pids(prefix);
        assert!(teleimp(prefix, &["down"]).status.success());
        let exit = sup.stop(Duration::from_secs(10)).expect("exited");
        assert!(exit.success(), "{prefix}: {exit:?}");
        assert_graph_gone(prefix, &pids);
    }
}
