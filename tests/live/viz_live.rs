//! `teleimp viz` with the full graph, against a Foxglove WebSocket client written in Python
//! from the protocol's specification (tools/foxglove/client.py, decoding with
//! mcap-ros2-support): the decimated messages of three channels decode to the samples on
//! iceoryx2, and a client sending garbage or hanging breaks nothing.

use crate::common;

use std::collections::HashMap;
use std::process::Command;
use std::time::Duration;

use common::*;
use ipc_types::services::{MOCAP, ROBOT_STATE, STIFFNESS};
use ipc_types::{MocapFrame, RobotState, StiffnessEstimate};
use teleimp_runtime::{Context, Subscriber};

const CLIENT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/foxglove/client.sh");

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The fields a sample has in the client's JSON, by the names of its ros2msg schema.
fn fields(topic: &str, s: &Sample3) -> Vec<(&'static str, Vec<f64>)> {
    match (topic, s) {
        ("robot/state", Sample3::State(s)) => vec![
            ("q", s.q.to_vec()),
            ("tau", s.tau.to_vec()),
            ("pose", s.pose.to_vec()),
            ("ext_wrench", s.ext_wrench.to_vec()),
        ],
        ("sensors/mocap", Sample3::Mocap(m)) => vec![
            ("wrist_pose", m.wrist_pose.to_vec()),
            ("elbow", m.elbow.to_vec()),
            ("shoulder", m.shoulder.to_vec()),
            ("valid_mask", vec![m.valid_mask as f64]),
        ],
        ("estimator/stiffness", Sample3::Stiffness(e)) => vec![
            ("k_h", e.k_h.to_vec()),
            ("sigma", e.sigma.to_vec()),
            ("activation", e.activation.to_vec()),
        ],
        _ => panic!("{topic}"),
    }
}

enum Sample3 {
    State(Box<RobotState>),
    Mocap(Box<MocapFrame>),
    Stiffness(Box<StiffnessEstimate>),
}

/// 30 s of the full graph with viz: a client subscribed to robot/state, sensors/mocap and
/// estimator/stiffness decodes >= 95 % of the 100 Hz decimation of each (3000 in 30 s),
/// every decoded value equal to the iceoryx2 sample of the same seq; meanwhile a second
/// client sends garbage and a third subscribes to everything and hangs for 25 s.
#[test]
fn foxglove_clients_see_the_graphs_samples() {
    // A full graph with the robot loop's scheduling: one such graph at a time.
    let _exclusive = fri_loop_exclusive();
    let prefix = unique_prefix("viz");
    let tmp = TempDir::new(&prefix);
    let port = free_tcp_port();
    let graph = write_full_graph(&tmp.0, free_udp_port(), "");
    let mut text = std::fs::read_to_string(&graph).unwrap();
    text.push_str(&format!(
        "\n[[process]]\nname = \"viz\"\nbinary = \"{VIZ}\"\nargs = [\"--port\", \"{port}\"]\nafter = [\"robot-sim\"]\n"
    ));
    std::fs::write(&graph, text).unwrap();
    let ctx = Context::without_signal_handler(&format!("test-viz-{}", std::process::id()), &prefix)
        .unwrap();
    let state: Subscriber<RobotState> = ctx.subscriber(&ROBOT_STATE).unwrap();
    let mocap: Subscriber<MocapFrame> = ctx.subscriber(&MOCAP).unwrap();
    let stiffness: Subscriber<StiffnessEstimate> = ctx.subscriber(&STIFFNESS).unwrap();
    let sup = Supervisor::start(&graph, &prefix);
    sup.wait_for_line("graph up:", Duration::from_secs(30));
    let url = format!("ws://127.0.0.1:{port}");
    let out = tmp.0.join("client.jsonl");
    let topics = "robot/state,sensors/mocap,estimator/stiffness";
    let mut client = Command::new(CLIENT)
        .args([
            "--url",
            &url,
            "--topics",
            topics,
            "--seconds",
            "30",
            "--out",
        ])
        .arg(&out)
        .output_async();
    let mut garbage = Command::new(CLIENT)
        .args([
            "--url",
            &url,
            "--topics",
            "robot/command,/tf,/teleimp/scene,/teleimp/metrics",
            "--seconds",
            "20",
            "--garbage",
        ])
        .output_async();
    // A client that subscribes to every channel and then hangs, reading nothing.
    let all = "robot/state,robot/command,sensors/emg,sensors/mocap,estimator/stiffness,\
               solver/min_effort,solver/cms_cds,trace/loop,trace/robot,/tf,/teleimp/scene";
    let mut stalled = Command::new(CLIENT)
        .args(["--url", &url, "--topics", all, "--seconds", "25", "--stall"])
        .output_async();
    let mut seen: HashMap<(&str, u64), Sample3> = HashMap::new();
    let client_out = loop {
        std::thread::sleep(Duration::from_millis(20));
        state
            .receive_all(|s| {
                drop(seen.insert(("robot/state", s.header.seq), Sample3::State(Box::new(*s))))
            })
            .unwrap();
        mocap
            .receive_all(|s| {
                drop(seen.insert(
                    ("sensors/mocap", s.header.seq),
                    Sample3::Mocap(Box::new(*s)),
                ))
            })
            .unwrap();
        stiffness
            .receive_all(|s| {
                drop(seen.insert(
                    ("estimator/stiffness", s.header.seq),
                    Sample3::Stiffness(Box::new(*s)),
                ))
            })
            .unwrap();
        if let Some(o) = client.finished() {
            break o;
        }
    };
    let garbage_out = garbage.wait();
    let stalled_out = stalled.wait();
    assert!(stalled_out.1, "{}{}", stalled_out.0, stalled_out.2);
    let lines = down(&prefix, sup);
    println!(
        "client: {}\ngarbage client: {}",
        client_out.0, garbage_out.0
    );
    assert!(client_out.1, "{}{}", client_out.0, client_out.2);
    assert!(
        garbage_out.1,
        "the garbage client was not served: {}{}",
        garbage_out.0, garbage_out.2
    );
    assert!(lines.iter().all(|l| !l.contains("viz exited")), "{lines:?}");

    // The derived channels reach the other client: frames, scenes, metrics with a round
    // trip.
    let g: serde_json::Value = serde_json::from_str(garbage_out.0.lines().last().unwrap()).unwrap();
    for t in ["/tf", "/teleimp/scene", "/teleimp/metrics"] {
        assert!(g["messages"][t].as_u64().unwrap() > 1000, "{t}: {g}");
    }
    let mut counts: HashMap<String, usize> = HashMap::new();
    let mut compared = 0;
    for line in std::fs::read_to_string(&out).unwrap().lines() {
        let m: serde_json::Value = serde_json::from_str(line).unwrap();
        let topic = m["topic"].as_str().unwrap();
        *counts.entry(topic.to_string()).or_default() += 1;
        let seq = m["seq"].as_u64().unwrap();
        let key = (
            match topic {
                "robot/state" => "robot/state",
                "sensors/mocap" => "sensors/mocap",
                _ => "estimator/stiffness",
            },
            seq,
        );
        let Some(sample) = seen.get(&key) else {
            continue;
        };
        for (name, values) in fields(topic, sample) {
            // Floats come as exact decimal strings (Rust's parse rounds correctly).
            let number = |v: &serde_json::Value| match v {
                serde_json::Value::String(s) => s.parse::<f64>().unwrap(),
                v => v.as_f64().unwrap(),
            };
            let got: Vec<f64> = match &m["fields"][name] {
                serde_json::Value::Array(a) => a.iter().map(number).collect(),
                v => vec![number(v)],
            };
            assert_eq!(got, values, "{topic} seq {seq} {name}");
        }
        compared += 1;
    }
    println!("decoded per channel: {counts:?}; {compared} compared value by value");
    for t in topics.split(',') {
        let n = counts.get(t).copied().unwrap_or(0);
        assert!(n >= 2850, "{t}: {n} of the 3000 expected");
    }
    assert!(compared as f64 > 0.95 * counts.values().sum::<usize>() as f64);
    drop((state, mocap, stiffness, ctx));
}

/// A child whose output is collected; killed if dropped unfinished.
struct Async(Option<std::process::Child>);

trait OutputAsync {
    fn output_async(&mut self) -> Async;
}

impl OutputAsync for Command {
    fn output_async(&mut self) -> Async {
        Async(Some(
            self.stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap(),
        ))
    }
}

impl Async {
    /// (stdout, success, stderr) once it has exited.
    fn finished(&mut self) -> Option<(String, bool, String)> {
        let done = self.0.as_mut()?.try_wait().unwrap().is_some();
        done.then(|| self.wait())
    }

    fn wait(&mut self) -> (String, bool, String) {
        let o = self.0.take().unwrap().wait_with_output().unwrap();
        (
            String::from_utf8_lossy(&o.stdout).into_owned(),
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    }
}

impl Drop for Async {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
