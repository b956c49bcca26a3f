//! The device sources against independent peers on loopback: mocap-acquisition's NatNet
//! client against a NatNet 4.1 server written in Python from the SDK's packet description
//! (tools/natnet-server/server.py), emg-acquisition's LSL inlet against a pylsl outlet.

use crate::common;

use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::{EMG, MOCAP, STIFFNESS};
use ipc_types::{mocap_valid, EmgSample, MocapFrame, StiffnessEstimate, N_EMG};
use teleimp_runtime::{Context, Subscriber};

const MOCAP_ACQ: &str = env!("CARGO_BIN_EXE_mocap-acquisition");
const EMG_ACQ: &str = env!("CARGO_BIN_EXE_emg-acquisition");
const ESTIMATOR: &str = env!("CARGO_BIN_EXE_stiffness-estimator");
const LSL_OUTLET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/lsl-peer/outlet.sh");
const LIBLSL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/lsl-peer/liblsl.sh");
const NATNET_SERVER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/natnet-server/server.py");

/// Starts the Python NatNet server with `args`; returns it and its command port.
fn natnet_server(prefix: &str, args: &[&str]) -> (Guard, u16) {
    let mut all = vec![NATNET_SERVER, "--port", "0"];
    all.extend_from_slice(args);
    let mut g = spawn("python3", prefix, &all);
    let mut line = String::new();
    BufReader::new(g.child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    let port = line
        .strip_prefix("listening ")
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or_else(|| panic!("server said '{line}'"));
    (g, port)
}

/// Motive (Y up) to the robot base as the default registration means it, written out:
/// x stays, Motive's y becomes z, its z becomes -y.
fn y_up_to_z_up(p: [f64; 3]) -> [f64; 3] {
    [p[0], -p[2], p[1]]
}

/// The rotation matrix of unit quaternion (x, y, z, w), normalised first, row-major.
fn matrix(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let [x, y, z, w] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// A logged frame as the robot base should see it: wrist pose (row-major 4x4), elbow,
/// shoulder.
fn expected(record: &serde_json::Value) -> ([f64; 16], [f64; 3], [f64; 3]) {
    let v3 = |k: &str| -> [f64; 3] {
        let a = record[k].as_array().unwrap();
        std::array::from_fn(|i| a[i].as_f64().unwrap())
    };
    let q = record["q"].as_array().unwrap();
    let r = matrix(std::array::from_fn(|i| q[i].as_f64().unwrap()));
    // R_base = Rx(90°) R: row 0 stays, row 1 = -row 2, row 2 = row 1.
    let rb = [r[0], r[2].map(|v| -v), r[1]];
    let p = y_up_to_z_up(v3("p"));
    let mut pose = [0.0; 16];
    for i in 0..3 {
        pose[i * 4..i * 4 + 3].copy_from_slice(&rb[i]);
        pose[i * 4 + 3] = p[i];
    }
    pose[15] = 1.0;
    (
        pose,
        y_up_to_z_up(v3("elbow")),
        y_up_to_z_up(v3("shoulder")),
    )
}

fn max_diff(f: &MocapFrame, e: &([f64; 16], [f64; 3], [f64; 3])) -> f64 {
    let pairs = f
        .wrist_pose
        .iter()
        .zip(&e.0)
        .chain(f.elbow.iter().zip(&e.1))
        .chain(f.shoulder.iter().zip(&e.2));
    pairs.map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
}

/// 30 s at 200 Hz from the Python server, with a scripted 0.5 s loss of the wrist body, two
/// malformed datagrams every 100 frames and frame numbers that start over at 20 s: every
/// tracked frame reaches sensors/mocap once, in order, equal to what was sent (mapped to
/// the robot base) within 1e-6; the untracked ones are counted as dropouts and never
/// published; the malformed ones are counted and the stream goes on; the renumbering is
/// one restart, not thousands of late frames; origin_ns is the frame's mid-exposure.
#[test]
fn natnet_frames_reach_sensors_mocap_as_sent() {
    let prefix = unique_prefix("natnet");
    let tmp = TempDir::new(&prefix);
    let log = tmp.0.join("sent.jsonl");
    let ctx =
        Context::without_signal_handler(&format!("test-natnet-{}", std::process::id()), &prefix)
            .unwrap();
    let mocap: Subscriber<MocapFrame> = ctx.subscriber(&MOCAP).unwrap();
    let (server, port) = natnet_server(
        &prefix,
        &[
            "--seconds",
            "30",
            "--dropout",
            "10:0.5",
            "--garbage",
            "100",
            "--renumber-at",
            "20",
            "--log",
            log.to_str().unwrap(),
        ],
    );
    let port = port.to_string();
    let mut acq = spawn(
        MOCAP_ACQ,
        &prefix,
        &[
            "--source",
            "natnet",
            "--command-port",
            &port,
            "--elbow-marker",
            "3:1",
            "--shoulder-marker",
            "3:2",
        ],
    );
    let mut frames = Vec::new();
    let mut server = Some(server);
    let t0 = Instant::now();
    let server_out = loop {
        std::thread::sleep(Duration::from_millis(20));
        mocap.receive_all(|f| frames.push(*f)).unwrap();
        let ended = server.as_mut().unwrap().child.try_wait().unwrap().is_some();
        if ended {
            let (_, out, err) = finish(server.take().unwrap(), Duration::from_secs(1));
            std::thread::sleep(Duration::from_millis(200));
            mocap.receive_all(|f| frames.push(*f)).unwrap();
            break (out, err);
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the server did not finish"
        );
    };
    assert!(acq
        .stop(Duration::from_secs(5))
        .is_some_and(|s| s.success()));
    let (_, out, err) = finish(acq, Duration::from_secs(1));
    println!("{out}{err}{}", server_out.1);

    let sent: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let tracked: Vec<&serde_json::Value> = sent
        .iter()
        .filter(|r| r["tracked"].as_bool().unwrap())
        .collect();
    let untracked = sent.len() - tracked.len();
    assert!(sent.len() >= 5900, "{} frames sent in 30 s", sent.len());
    assert_eq!(untracked, 100, "0.5 s at 200 Hz");
    // The first frames may come before the model definitions name the wrist: at most a
    // few, counted as dropouts too.
    let first = tracked
        .iter()
        .position(|r| max_diff(&frames[0], &expected(r)) < 1e-6)
        .expect("the first published frame is one that was sent");
    assert!(first <= 3, "{first} frames before the wrist was known");
    assert_eq!(
        frames.len(),
        tracked.len() - first,
        "every tracked frame, once"
    );
    let worst = frames
        .iter()
        .zip(&tracked[first..])
        .map(|(f, r)| max_diff(f, &expected(r)))
        .fold(0.0, f64::max);
    println!(
        "{} frames published, worst difference {worst:.2e}",
        frames.len()
    );
    assert!(worst < 1e-6, "{worst}");
    let all = mocap_valid::WRIST | mocap_valid::ELBOW | mocap_valid::SHOULDER;
    assert!(frames.iter().all(|f| f.valid_mask == all));
    assert!(frames
        .windows(2)
        .all(|w| w[1].header.seq == w[0].header.seq + 1));
    // The server and this host share CLOCK_MONOTONIC: origin_ns is the mid-exposure it
    // logged, plus at most the least one-way delay the clock map absorbs.
    let mut lag: Vec<i64> = frames
        .iter()
        .zip(&tracked[first..])
        .map(|(f, r)| f.header.origin_ns as i64 - r["mid_ns"].as_i64().unwrap())
        .collect();
    lag.sort();
    println!(
        "origin_ns - mid-exposure: median {} us, max {} us",
        lag[lag.len() / 2] / 1000,
        lag[lag.len() - 1] / 1000
    );
    assert!(
        lag[lag.len() / 2].abs() < 1_000_000,
        "{:?}",
        &lag[lag.len() / 2]
    );
    assert!(frames
        .iter()
        .all(|f| f.header.origin_ns <= f.header.stamp_ns));

    assert_eq!(count_before(&out, "frames received"), sent.len() as u64);
    assert_eq!(count_before(&out, "dropouts"), (untracked + first) as u64);
    assert_eq!(count_before(&out, "gaps"), 0);
    // The server's frame numbers started over at 20 s: one new stream, nothing dropped.
    assert_eq!(count_before(&out, "restarts"), 1, "{out}");
    assert_eq!(count_before(&out, "reordered"), 0);
    let garbage = sent.len() / 100 * 2;
    assert_eq!(count_before(&out, "refused"), garbage as u64);
    assert!(
        err.contains("refused a frame") || err.contains("refused a"),
        "{err}"
    );
    drop((mocap, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();
}

/// A server of a bitstream version the client cannot decode, or without the wrist body:
/// a clear message, nothing published, and the process keeps running until stopped.
#[test]
fn a_natnet_server_it_cannot_use_is_refused_and_the_process_keeps_running() {
    for (args, needle) in [
        (
            vec!["--version", "9.0"],
            "NatNet 9.0 is not a bitstream version",
        ),
        (
            vec!["--body-name", "hand"],
            "has no rigid body 'wrist' (it has: hand, table)",
        ),
    ] {
        let prefix = unique_prefix("natbad");
        let ctx = Context::without_signal_handler(
            &format!("test-natbad-{}", std::process::id()),
            &prefix,
        )
        .unwrap();
        let mocap: Subscriber<MocapFrame> = ctx.subscriber(&MOCAP).unwrap();
        let mut all = vec!["--seconds", "3"];
        all.extend_from_slice(&args);
        let (server, port) = natnet_server(&prefix, &all);
        let port = port.to_string();
        let mut acq = spawn(
            MOCAP_ACQ,
            &prefix,
            &["--source", "natnet", "--command-port", &port],
        );
        std::thread::sleep(Duration::from_secs(2));
        assert!(
            acq.child.try_wait().unwrap().is_none(),
            "it must keep running"
        );
        let mut n = 0;
        mocap.receive_all(|_| n += 1).unwrap();
        assert_eq!(n, 0, "nothing published");
        assert!(acq
            .stop(Duration::from_secs(5))
            .is_some_and(|s| s.success()));
        let (_, out, err) = finish(acq, Duration::from_secs(1));
        drop(finish(server, Duration::from_secs(10)));
        assert!(err.contains(needle), "{out}{err}");
        drop((mocap, ctx));
        teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap())
            .unwrap();
    }
}

/// Flags refused before anything starts: a remote server without --allow-remote, a bad
/// marker id, a registration file with a bad value (file, key, reason).
#[test]
fn bad_natnet_flags_are_refused_before_start() {
    let prefix = unique_prefix("natflags");
    let tmp = TempDir::new(&prefix);
    let reg = tmp.0.join("reg.toml");
    std::fs::write(
        &reg,
        "[registration]\nrotation_rpy = [0.0, 0.0, 0.0]\ntranslation = [0.0, 500.0, 0.0]\n",
    )
    .unwrap();
    let reg = reg.to_str().unwrap().to_string();
    for (args, needle) in [
        (vec!["--server", "192.0.2.7"], "not a loopback address"),
        (vec!["--elbow-marker", "3"], "expected MODEL:MARKER"),
        (vec!["--elbow-marker", "3:70000"], "marker id"),
        (
            vec!["--registration", reg.as_str()],
            "registration.translation",
        ),
    ] {
        let mut all = vec!["--source", "natnet"];
        all.extend_from_slice(&args);
        let g = spawn(MOCAP_ACQ, &prefix, &all);
        let (_, out, err) = finish(g, Duration::from_secs(10));
        assert!(err.contains(needle), "{args:?}: {out}{err}");
    }
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}

/// The liblsl of pylsl's wheel (tools/lsl-peer makes its venv on first use).
fn liblsl() -> String {
    let out = std::process::Command::new(LIBLSL).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

/// A loopback-only LSL configuration in `dir` with the test's own session, so that
/// parallel tests never see each other's streams.
fn lsl_config(dir: &std::path::Path, session: &str) -> String {
    let path = dir.join("lsl_api.cfg");
    std::fs::write(
        &path,
        format!(
            "[ports]\nIPv6 = disable\n[multicast]\nResolveScope = machine\n[lab]\n\
             KnownPeers = {{127.0.0.1}}\nSessionID = {session}\n"
        ),
    )
    .unwrap();
    path.to_str().unwrap().to_string()
}

/// `seconds` of the simulated operator's raw EMG at 2 kHz (the scripted peg-in-hole task),
/// as teleimp_replay's CSV, every value in its shortest exact decimal form.
fn write_emg(path: &std::path::Path, seconds: f64, seed: u64) -> Vec<[f64; N_EMG]> {
    use teleimp_sim::operator::{EmgGenerator, Operator};
    let operator = Operator::new(seed);
    let mut generator = EmgGenerator::new(seed);
    let mut text = teleimp_replay::EMG.header() + "\n";
    let mut rows = Vec::new();
    for k in 0..(seconds * 2000.0) as usize {
        let t = k as f64 / 2000.0;
        let (c, f) = Operator::script(t);
        let raw = generator.sample(&operator.activations(c, f), &operator.mvc);
        text.push_str(&format!("{t:?}"));
        for v in raw {
            text.push_str(&format!(",{v:?}"));
        }
        text.push('\n');
        rows.push(raw);
    }
    std::fs::write(path, text).unwrap();
    rows
}

/// 60 s of a recorded 8-channel EMG file at 2 kHz from a pylsl outlet: every sample reaches
/// sensors/emg once, in order, with the same values; stiffness-estimator's K_h from it
/// equals `teleimp estimate` on the same file to 1e-9; origin_ns follows the outlet's
/// timestamps.
#[test]
fn lsl_emg_reaches_the_estimator_as_sent() {
    let prefix = unique_prefix("lsl");
    let tmp = TempDir::new(&prefix);
    let file = tmp.0.join("emg.csv");
    let seed = 3;
    let rows = write_emg(&file, 60.0, seed);
    let config = lsl_config(&tmp.0, &prefix);
    let lib = liblsl();
    let offline = tmp.0.join("offline.csv");
    let seed_arg = seed.to_string();
    let out = run_teleimp(&[
        "estimate",
        "--emg",
        file.to_str().unwrap(),
        "--rate",
        "2000",
        "--operator-seed",
        &seed_arg,
        "--out",
        offline.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{out:?}");

    let ctx = Context::without_signal_handler(&format!("test-lsl-{}", std::process::id()), &prefix)
        .unwrap();
    let emg: Subscriber<EmgSample> = ctx.subscriber(&EMG).unwrap();
    let stiffness: Subscriber<StiffnessEstimate> = ctx.subscriber(&STIFFNESS).unwrap();
    let mut estimator = spawn(ESTIMATOR, &prefix, &["--operator-seed", &seed_arg]);
    std::thread::sleep(Duration::from_millis(500));
    let mut outlet = Command::new(LSL_OUTLET)
        .args(["--file", file.to_str().unwrap(), "--name", "TestEMG"])
        .env("LSLAPICFG", &config)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut outlet_out = BufReader::new(outlet.stdout.take().unwrap());
    let mut line = String::new();
    outlet_out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "waiting");
    let mut acq = spawn(
        EMG_ACQ,
        &prefix,
        &[
            "--source",
            "lsl",
            "--stream",
            "TestEMG",
            "--liblsl",
            &lib,
            "--lsl-config",
            &config,
        ],
    );
    let (mut samples, mut estimates) = (Vec::new(), Vec::new());
    let t0 = Instant::now();
    let summary = loop {
        std::thread::sleep(Duration::from_millis(20));
        emg.receive_all(|s| samples.push(*s)).unwrap();
        stiffness.receive_all(|e| estimates.push(*e)).unwrap();
        if outlet.try_wait().unwrap().is_some() {
            std::thread::sleep(Duration::from_millis(300));
            emg.receive_all(|s| samples.push(*s)).unwrap();
            stiffness.receive_all(|e| estimates.push(*e)).unwrap();
            let mut rest = String::new();
            outlet_out.read_to_string(&mut rest).unwrap();
            break rest;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the outlet did not finish"
        );
    };
    assert!(acq
        .stop(Duration::from_secs(5))
        .is_some_and(|s| s.success()));
    assert!(estimator
        .stop(Duration::from_secs(5))
        .is_some_and(|s| s.success()));
    let (_, out, err) = finish(acq, Duration::from_secs(1));
    println!("outlet: {summary}{out}");
    assert!(
        summary.contains(&format!("\"samples\": {}", rows.len())),
        "{summary}"
    );

    // Every sample once, in order, the same values (bit for bit).
    assert_eq!(samples.len(), rows.len(), "{out}{err}");
    assert!(
        samples.iter().zip(&rows).all(|(s, r)| s.raw == *r),
        "values differ"
    );
    assert!(samples
        .windows(2)
        .all(|w| w[1].header.seq == w[0].header.seq + 1));
    assert_eq!(count_before(&out, "gaps"), 0);
    assert_eq!(count_before(&out, "reordered"), 0);
    assert_eq!(count_before(&out, "refused"), 0);
    // origin_ns: the outlet's timestamps, 500 us apart, on this host's clock.
    let o0 = samples[0].header.origin_ns as f64;
    let drift = samples
        .iter()
        .enumerate()
        .map(|(k, s)| (s.header.origin_ns as f64 - o0 - k as f64 * 500_000.0).abs())
        .fold(0.0, f64::max);
    println!(
        "origin_ns off the 2 kHz grid by at most {:.1} us",
        drift / 1000.0
    );
    assert!(drift < 200_000.0, "{drift} ns");

    // K_h: the estimate of seq s ends on EMG sample 2 s + 1 (its first is seq 0).
    let first_seq = samples[0].header.seq;
    let text = std::fs::read_to_string(&offline).unwrap();
    let k_h: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| {
            let cols: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            cols[cols.len() - 36..].to_vec()
        })
        .collect();
    assert_eq!(k_h.len(), rows.len());
    let mut worst = 0.0f64;
    for e in &estimates {
        let n = (2 * e.header.seq + 1 - first_seq) as usize;
        for (a, b) in e.k_h.iter().zip(&k_h[n]) {
            worst = worst.max((a - b).abs() / b.abs().max(1.0));
        }
    }
    println!(
        "{} estimates, largest relative K_h difference {worst:.2e}",
        estimates.len()
    );
    assert_eq!(estimates.len(), rows.len() / 2);
    assert!(worst < 1e-9, "{worst}");
    drop((emg, stiffness, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();
}

/// An outlet with the wrong channel count or rate, a stream that is not there, a file
/// that is not liblsl: refused with what was found, before the process joins the graph.
#[test]
fn an_lsl_stream_it_cannot_use_is_refused_before_start() {
    let prefix = unique_prefix("lslbad");
    let tmp = TempDir::new(&prefix);
    let file = tmp.0.join("emg.csv");
    write_emg(&file, 1.0, 1);
    let config = lsl_config(&tmp.0, &prefix);
    let lib = liblsl();
    for (outlet_args, acq_args, needle) in [
        (
            vec!["--channels", "6"],
            vec![],
            "has 6 channels, sensors/emg takes 8",
        ),
        (vec!["--rate", "1000"], vec![], "is at 1000 Hz nominal"),
        (
            vec!["--channels", "6"],
            vec!["--channels", "1,2,3,4,5,6,7,9"],
            "--channels: 7: LSL stream 'TestEMG' has 6 channels",
        ),
        (
            vec![],
            vec!["--stream", "Nobody"],
            "no LSL stream of name 'Nobody'",
        ),
        (
            vec![],
            vec!["--liblsl", "/etc/hostname"],
            "cannot load liblsl from /etc/hostname",
        ),
    ] {
        let mut o = vec![
            "--file",
            file.to_str().unwrap(),
            "--wait",
            "5",
            "--type",
            "EMG",
        ];
        o.extend_from_slice(&outlet_args);
        let mut outlet = Command::new(LSL_OUTLET)
            .args(&o)
            .env("LSLAPICFG", &config)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(outlet.stdout.as_mut().unwrap())
            .read_line(&mut line)
            .unwrap();
        let mut a = vec![
            "--source",
            "lsl",
            "--lsl-config",
            &config,
            "--resolve-timeout",
            "1",
        ];
        if !acq_args.contains(&"--liblsl") {
            a.extend_from_slice(&["--liblsl", &lib]);
        }
        a.extend_from_slice(&acq_args);
        let g = spawn(EMG_ACQ, &prefix, &a);
        let (_, out, err) = finish(g, Duration::from_secs(20));
        let _ = outlet.kill();
        let _ = outlet.wait();
        assert!(
            err.contains(needle),
            "{outlet_args:?} {acq_args:?}: {out}{err}"
        );
    }
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}
