//! `teleimp record` and `teleimp replay` on live graphs: the recorder as a process of the
//! graph keeps every sample the publishers sent; a recorder killed with SIGKILL leaves a
//! file that `--recover` makes whole again; replayed EMG gives a fresh estimator the
//! original run's estimates; damaged files are refused with reasons.

use crate::common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

use common::*;
use ipc_types::StiffnessEstimate;
use teleimp_recording::{read_samples, scan, Scan, Selection};

const EMG_ACQ: &str = env!("CARGO_BIN_EXE_emg-acquisition");
const MOCAP_ACQ: &str = env!("CARGO_BIN_EXE_mocap-acquisition");
const FT_ACQ: &str = env!("CARGO_BIN_EXE_ft-acquisition");
const ESTIMATOR: &str = env!("CARGO_BIN_EXE_stiffness-estimator");

/// One `[[process]]` of a test graph.
struct Proc<'a> {
    name: &'a str,
    binary: &'a str,
    args: Vec<String>,
    after: &'a [&'a str],
}

fn proc<'a>(name: &'a str, binary: &'a str, args: &[&str], after: &'a [&'a str]) -> Proc<'a> {
    Proc {
        name,
        binary,
        args: args.iter().map(|a| a.to_string()).collect(),
        after,
    }
}

fn write_graph(path: &Path, procs: &[Proc]) {
    let mut text =
        String::from("[graph]\ndescription = \"recording test\"\nstartup_timeout_s = 20.0\n");
    for p in procs {
        let quoted = |v: &[String]| {
            v.iter()
                .map(|a| format!("{a:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let after: Vec<String> = p.after.iter().map(|a| a.to_string()).collect();
        text += &format!(
            "\n[[process]]\nname = {:?}\nbinary = {:?}\nargs = [{}]\nafter = [{}]\n",
            p.name,
            p.binary,
            quoted(&p.args),
            quoted(&after)
        );
    }
    std::fs::write(path, text).unwrap();
}

/// The recorder as the graph's first process, then the sensors, the FRI loop and the
/// Net F/T reader; every publisher starts once the recorder is up, so it sees their first
/// sample.
fn sensor_graph(dir: &Path, recorder: Option<&Path>) -> PathBuf {
    let fri = free_udp_port();
    let netft = free_udp_port();
    let (fri_bind, netft_addr) = (format!("127.0.0.1:{fri}"), format!("127.0.0.1:{netft}"));
    let rec: &[&str] = if recorder.is_some() {
        &["recorder"]
    } else {
        &[]
    };
    let mut procs = Vec::new();
    if let Some(out) = recorder {
        procs.push(proc(
            "recorder",
            RECORDER,
            &["--out", out.to_str().unwrap()],
            &[],
        ));
    }
    procs.extend([
        proc("emg-acquisition", EMG_ACQ, &[], rec),
        proc("mocap-acquisition", MOCAP_ACQ, &[], rec),
        proc("fri-bridge", FRI_BRIDGE, &["--bind", &fri_bind], rec),
        proc(
            "robot-sim",
            ROBOT_SIM,
            &["--remote", &fri_bind, "--netft-port", &netft.to_string()],
            &["fri-bridge"],
        ),
        proc(
            "ft-acquisition",
            FT_ACQ,
            &["--netft-addr", &netft_addr],
            &["robot-sim"],
        ),
    ]);
    let path = dir.join("graph.toml");
    write_graph(&path, &procs);
    path
}

/// Waits until `name`'s heartbeat says it has handled `n` samples (its counter `samples`).
fn wait_for_samples(obs: &mut Observer, name: &str, n: u64) {
    obs.wait_for(name, Duration::from_secs(30), |h| {
        h.named_counters()
            .any(|(counter, v)| counter == "samples" && v >= n)
    });
}

/// The run's log directory, from the supervisor's first line.
fn log_dir(lines: &[String]) -> PathBuf {
    let line = lines
        .iter()
        .find(|l| l.contains(", logs in "))
        .expect("teleimp up names its log directory");
    PathBuf::from(line.rsplit_once(", logs in ").unwrap().1.trim())
}

/// N from the "NAME: stopped after N WORD" line of a process's log.
fn stopped_after(logs: &Path, name: &str) -> u64 {
    let log = std::fs::read_to_string(logs.join(format!("{name}.log"))).unwrap();
    let line = log
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{name}: stopped after ")))
        .unwrap_or_else(|| panic!("{name}.log has no 'stopped after' line:\n{log}"));
    line.split_whitespace().next().unwrap().parse().unwrap()
}

/// Per channel: (first, last) header.seq and whether the seqs are consecutive from the
/// first, for the channels of one publisher each.
fn seq_runs(path: &Path, services: &[&str]) -> HashMap<String, (u64, u64, bool)> {
    let mut out: HashMap<String, (u64, u64, bool)> = HashMap::new();
    let sel = Selection::new(&services.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    for m in teleimp_recording::Reader::open_selected(path, sel).unwrap() {
        let m = m.unwrap();
        let seq = u64::from_le_bytes(m.bytes()[..8].try_into().unwrap());
        out.entry(m.service.to_string())
            .and_modify(|(_, last, ok)| {
                *ok &= seq == *last + 1;
                *last = seq;
            })
            .or_insert((seq, seq, true));
    }
    out
}

fn rate(s: &Scan, service: &str) -> f64 {
    let c = &s.channels[service];
    (c.messages - 1) as f64 / ((c.last_publish_time - c.first_publish_time) as f64 * 1e-9)
}

#[test]
fn the_recorder_in_the_graph_keeps_every_sample_the_publishers_sent() {
    let prefix = unique_prefix("rec");
    let tmp = TempDir::new(&prefix);
    let file = tmp.0.join("run.mcap");
    let graph = sensor_graph(&tmp.0, Some(&file));
    let sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    // About 3 s of EMG.
    wait_for_samples(&mut obs, "emg-acquisition", 6000);
    drop(obs);
    // The graph stops in reverse order: the recorder, first in the file, stops last.
    let lines = down(&prefix, sup);
    let logs = log_dir(&lines);
    let recorder_log = std::fs::read_to_string(logs.join("recorder.log")).unwrap();
    println!("{recorder_log}");
    assert!(
        recorder_log.contains("losses: 0 (0 seq gaps, 0 dropped"),
        "{recorder_log}"
    );

    let s = scan(&file, &Selection::default()).unwrap();
    for (service, process) in [
        ("sensors/emg", "emg-acquisition"),
        ("sensors/mocap", "mocap-acquisition"),
        ("sensors/ft", "ft-acquisition"),
    ] {
        assert_eq!(
            s.channels[service].messages,
            stopped_after(&logs, process),
            "{service}: recorded messages vs what {process} says it published"
        );
    }
    // robot/state (fri-bridge, one per FRI datagram) has no count in the log; the
    // publisher numbers its samples from 0, so seq 0..=last must all be there.
    let runs = seq_runs(
        &file,
        &[
            "sensors/emg",
            "sensors/mocap",
            "sensors/ft",
            "robot/state",
            "robot/command",
        ],
    );
    for (service, (first, last, consecutive)) in &runs {
        assert_eq!(*first, 0, "{service}");
        assert!(consecutive, "{service}: a seq is missing");
        assert_eq!(s.channels[service].messages, last + 1, "{service}");
    }
    let (emg, mocap, ft, robot) = (
        rate(&s, "sensors/emg"),
        rate(&s, "sensors/mocap"),
        rate(&s, "sensors/ft"),
        rate(&s, "robot/state"),
    );
    let robot_sent = rate(&s, "trace/robot");
    println!(
        "rates by sample stamps: emg {emg:.1} Hz, mocap {mocap:.1} Hz, ft {ft:.1} Hz, \
     robot/state {robot:.1} Hz"
    );
    // The acquisitions stamp their samples on their own period grid; robot/state is
    // stamped on receipt of robot-sim's datagrams, so it comes at the rate robot-sim
    // sends (trace/robot, one per cycle): 1 kHz, less when the VM stalls robot-sim's
    // clock (800 Hz seen on a machine with 200 wake-ups later than 1 ms in 10 s).
    assert!((emg - 2000.0).abs() < 2.0, "{emg}");
    assert!((mocap - 200.0).abs() < 1.0, "{mocap}");
    assert!((ft - 200.0).abs() < 5.0, "{ft}");
    assert!(
        robot_sent > 250.0 && (robot - robot_sent).abs() < 0.02 * robot_sent,
        "robot/state {robot} Hz, robot-sim sent {robot_sent} Hz"
    );

    let meta = teleimp_recording::metadata(&file).unwrap();
    let names: Vec<_> = meta.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "teleimp/run",
            "teleimp/graph",
            "teleimp/config",
            "teleimp/robot",
            "teleimp/calibration",
            "teleimp/recorder"
        ]
    );
    let graph_text = std::fs::read_to_string(&graph).unwrap();
    assert_eq!(meta[1].1["text"], graph_text);
    assert!(meta[3].1["urdf"].contains("<robot"));
    assert_eq!(meta[0].1["prefix"], prefix);
    // The revision the binary was built from (embedded at build time): the tests run in a
    // checkout, where cargo builds again whenever HEAD moves.
    let head = std::process::Command::new("git")
        .args(["-C", env!("CARGO_MANIFEST_DIR"), "rev-parse", "HEAD"])
        .output()
        .unwrap();
    assert!(head.status.success(), "the tests need a git checkout");
    let head = String::from_utf8_lossy(&head.stdout).trim().to_string();
    assert_eq!(meta[0].1["git_revision"], head);
    assert_eq!(
        meta[5].1["sensors/emg received"],
        s.channels["sensors/emg"].messages.to_string()
    );
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Refused with a reason naming the file, exit status 1, no panic.
fn refused(out: &Output, file: &Path, reason: &str) {
    let t = text(out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(!t.contains("panicked"), "{t}");
    assert!(t.contains(&file.display().to_string()), "{t}");
    assert!(t.contains(reason), "expected '{reason}' in:\n{t}");
}

#[test]
fn a_recorder_killed_after_5_s_is_recovered_and_damaged_files_are_refused() {
    let prefix = unique_prefix("kill");
    let tmp = TempDir::new(&prefix);
    let graph = sensor_graph(&tmp.0, None);
    let sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    obs.wait_for("ft-acquisition", Duration::from_secs(20), |h| {
        h.counters_as::<ipc_types::FtCounters>().samples > 10
    });
    let file = tmp.0.join("killed.mcap");
    let mut rec = spawn(
        TELEIMP,
        &prefix,
        &["record", "--out", file.to_str().unwrap()],
    );
    obs.wait_for("recorder", Duration::from_secs(10), |h| {
        h.counters_as::<ipc_types::RecorderCounters>().written > 0
    });
    std::thread::sleep(Duration::from_secs(5));
    rec.child.kill().unwrap();
    rec.child.wait().unwrap();
    drop(obs);
    down(&prefix, sup);

    // Without its footer the file is refused, and the reason says what to do.
    let replay = run_teleimp(&["replay", file.to_str().unwrap(), "--prefix", &prefix]);
    refused(&replay, &file, "--recover");

    let fixed = tmp.0.join("fixed.mcap");
    let out = run_teleimp(&[
        "record",
        "--recover",
        file.to_str().unwrap(),
        "--out",
        fixed.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("kept "), "{}", text(&out));
    let s = scan(&fixed, &Selection::default()).unwrap();
    let live = [
        "sensors/emg",
        "sensors/mocap",
        "sensors/ft",
        "robot/state",
        "robot/command",
        "trace/loop",
        "system/heartbeat",
    ];
    for service in live {
        let c = &s.channels[service];
        println!(
            "{service}: {} messages over {:.3} s",
            c.messages,
            c.span_s()
        );
        assert!(c.span_s() >= 3.5, "{service}: {:.3} s kept", c.span_s());
    }
    for (service, (_, _, consecutive)) in seq_runs(&fixed, &live[..6]) {
        assert!(consecutive, "{service}: a hole in the recovered samples");
    }

    // Damaged copies of the recovered file: cut in the middle, bytes overwritten inside
    // the data, not MCAP at all, empty.
    let bytes = std::fs::read(&fixed).unwrap();
    let cut = tmp.0.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    // Three places, so that one lands inside a chunk (whose CRC the recovery checks): a
    // single one sometimes fell in the message indexes between chunks, which a recovery
    // does not copy, and the damaged copy was then complete.
    let mut flipped = bytes.clone();
    for at in [bytes.len() / 3, bytes.len() / 2, 2 * bytes.len() / 3] {
        flipped[at..at + 64].fill(0xa5);
    }
    let corrupt = tmp.0.join("corrupt.mcap");
    std::fs::write(&corrupt, &flipped).unwrap();
    let garbage = tmp.0.join("garbage.mcap");
    std::fs::write(
        &garbage,
        b"this is not an MCAP file at all, just some text\n",
    )
    .unwrap();
    let empty = tmp.0.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let missing = tmp.0.join("missing.mcap");

    for f in [&cut, &corrupt, &garbage, &empty] {
        let out = run_teleimp(&["replay", f.to_str().unwrap(), "--prefix", &prefix]);
        refused(&out, f, "");
    }
    refused(
        &run_teleimp(&["replay", missing.to_str().unwrap(), "--prefix", &prefix]),
        &missing,
        "cannot open",
    );
    let recover = |f: &Path| {
        let out = tmp.0.join("again.mcap");
        run_teleimp(&[
            "record",
            "--recover",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    refused(&recover(&garbage), &garbage, "nothing to recover");
    refused(&recover(&empty), &empty, "nothing to recover");
    refused(&recover(&missing), &missing, "cannot open");
    // A cut or damaged file keeps what comes before the damage, and says where it stopped.
    for f in [&cut, &corrupt] {
        let out = recover(f);
        let t = text(&out);
        assert!(out.status.success(), "{t}");
        assert!(t.contains("stopped: "), "{t}");
        assert!(!t.contains("panicked"), "{t}");
        let again = scan(&tmp.0.join("again.mcap"), &Selection::default()).unwrap();
        assert!(again.messages > 0 && again.messages < s.messages, "{t}");
    }
}

fn estimator_graph(dir: &Path, out: &Path, services: &str, with_emg: bool) -> PathBuf {
    let mut procs = vec![proc(
        "recorder",
        RECORDER,
        &["--out", out.to_str().unwrap(), "--services", services],
        &[],
    )];
    if with_emg {
        procs.push(proc("emg-acquisition", EMG_ACQ, &[], &["recorder"]));
    }
    procs.push(proc("stiffness-estimator", ESTIMATOR, &[], &["recorder"]));
    let path = dir.join(if with_emg { "live.toml" } else { "replay.toml" });
    write_graph(&path, &procs);
    path
}

#[test]
fn replayed_emg_reproduces_the_estimates_of_the_original_run() {
    let live = unique_prefix("live");
    let tmp = TempDir::new(&live);
    let first = tmp.0.join("live.mcap");
    let graph = estimator_graph(&tmp.0, &first, "sensors/emg,estimator/stiffness", true);
    let sup = Supervisor::start(&graph, &live);
    let mut obs = Observer::new(&live);
    wait_for_samples(&mut obs, "emg-acquisition", 4000);
    drop(obs);
    down(&live, sup);

    // A fresh graph with only the estimator (and a recorder of its output) is fed the
    // recorded EMG, at twice the original pace.
    let fresh = unique_prefix("again");
    let second = tmp.0.join("replayed.mcap");
    let graph = estimator_graph(&tmp.0, &second, "estimator/stiffness", false);
    let sup = Supervisor::start(&graph, &fresh);
    let mut obs = Observer::new(&fresh);
    let out = run_teleimp(&[
        "replay",
        first.to_str().unwrap(),
        "--services",
        "sensors/emg",
        "--speed",
        "2",
        "--prefix",
        &fresh,
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let emg = read_samples::<ipc_types::EmgSample>(&first, "sensors/emg").unwrap();
    assert!(text(&out).contains(&format!("published {} messages", emg.len())));
    wait_for_samples(&mut obs, "stiffness-estimator", emg.len() as u64);
    // The recorder drains every 5 ms: give it a moment to read the last estimates.
    std::thread::sleep(Duration::from_millis(200));
    drop(obs);
    down(&fresh, sup);

    let original = read_samples::<StiffnessEstimate>(&first, "estimator/stiffness").unwrap();
    let replayed = read_samples::<StiffnessEstimate>(&second, "estimator/stiffness").unwrap();
    let by_origin: HashMap<u64, &StiffnessEstimate> = replayed
        .iter()
        .map(|(_, e)| (e.header.origin_ns, e))
        .collect();
    println!(
        "{} EMG samples replayed; {} original estimates, {} replayed",
        emg.len(),
        original.len(),
        replayed.len()
    );
    assert!(original.len() >= 1900, "{}", original.len());
    assert_eq!(replayed.len(), emg.len() / 2);
    let mut worst = 0.0f64;
    for (_, a) in &original {
        let b = by_origin.get(&a.header.origin_ns).unwrap_or_else(|| {
            panic!("no replayed estimate for EMG origin {}", a.header.origin_ns)
        });
        let pairs = a
            .k_h
            .iter()
            .zip(&b.k_h)
            .chain(a.k_h_dot.iter().zip(&b.k_h_dot))
            .chain(a.sigma.iter().zip(&b.sigma))
            .chain(a.activation.iter().zip(&b.activation));
        for (x, y) in pairs {
            let d = (x - y).abs() / x.abs().max(1.0);
            worst = worst.max(d);
        }
    }
    println!("largest relative difference: {worst:e}");
    assert!(worst <= 1e-12, "{worst}");
}

#[test]
fn a_service_that_appears_later_is_recorded_too() {
    let prefix = unique_prefix("late");
    let tmp = TempDir::new(&prefix);
    let file = tmp.0.join("late.mcap");
    let mut obs = Observer::new(&prefix);
    let mut rec = spawn(
        TELEIMP,
        &prefix,
        &["record", "--out", file.to_str().unwrap()],
    );
    let services = ipc_types::services::ALL.len() as u64;
    obs.wait_for("recorder", Duration::from_secs(10), |h| {
        h.counters_as::<ipc_types::RecorderCounters>().services == services
    });
    // A service outside ipc_types::services::ALL, of a known sample type, published at
    // 1 kHz until the recorder (listing the services once a second) has found it, then for
    // 100 more samples; its history holds the samples sent before the recorder subscribed.
    let late = ipc_types::services::ServiceSpec {
        name: "late/emg",
        history: 3000,
        buffer: 3000,
        ..ipc_types::services::EMG
    };
    let ctx =
        teleimp_runtime::Context::without_signal_handler("test-late-publisher", &prefix).unwrap();
    let publisher = ctx.publisher::<ipc_types::EmgSample>(&late).unwrap();
    let mut sent = 0u64;
    let mut after_found = None;
    while after_found.is_none_or(|n| sent < n + 100) {
        assert!(sent < 2900, "the recorder did not find late/emg");
        let mut s = ipc_types::EmgSample::default();
        s.header.stamp_ns = ipc_types::monotonic_ns();
        s.raw[0] = sent as f64;
        publisher.send(s).unwrap();
        sent += 1;
        std::thread::sleep(Duration::from_millis(1));
        if after_found.is_none() {
            obs.poll();
            if obs.latest["recorder"]
                .counters_as::<ipc_types::RecorderCounters>()
                .services
                == services + 1
            {
                after_found = Some(sent);
            }
        }
    }
    obs.wait_for("recorder", Duration::from_secs(10), |h| {
        h.counters_as::<ipc_types::RecorderCounters>().written >= sent
    });
    drop((publisher, ctx));
    let status = rec
        .stop(Duration::from_secs(10))
        .expect("the recorder stops");
    assert!(status.success(), "{status:?}");
    drop(obs);

    let got = read_samples::<ipc_types::EmgSample>(&file, "late/emg").unwrap();
    assert_eq!(got.len() as u64, sent);
    for (k, (_, s)) in got.iter().enumerate() {
        assert_eq!((s.header.seq, s.raw[0]), (k as u64, k as f64));
    }
}

/// `teleimp record --rotate-seconds`: the recording is split into files of about that
/// span (run-0000.mcap, run-0001.mcap, ...), each a valid file on its own, and together
/// they hold the stream without a hole or a repeat.
#[test]
fn rotated_recordings_split_the_stream_without_loss() {
    let prefix = unique_prefix("rot");
    let tmp = TempDir::new(&prefix);
    let base = tmp.0.join("run.mcap");
    let mut obs = Observer::new(&prefix);
    let mut acq = spawn(EMG_ACQ, &prefix, &[]);
    wait_for_samples(&mut obs, "emg-acquisition", 200);
    let out = run_teleimp(&[
        "record",
        "--prefix",
        &prefix,
        "--out",
        base.to_str().unwrap(),
        "--services",
        "sensors/emg",
        "--rotate-seconds",
        "0.5",
        "--seconds",
        "2.2",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(acq.stop(Duration::from_secs(5)).is_some());
    drop(obs);
    let mut files: Vec<PathBuf> = (0..100)
        .map(|i| teleimp_recording::rotated_path(&base, i))
        .filter(|p| p.exists())
        .collect();
    files.sort();
    assert!(
        (4..=6).contains(&files.len()),
        "{} files for 2.2 s at 0.5 s each: {files:?}",
        files.len()
    );
    let mut seqs = Vec::new();
    for f in &files {
        let samples = read_samples::<ipc_types::EmgSample>(f, "sensors/emg")
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let span = (samples.last().unwrap().0 - samples[0].0) as f64 * 1e-9;
        // At most the rotation span plus one drain period of log time.
        assert!(span <= 0.52, "{}: {span} s", f.display());
        seqs.extend(samples.iter().map(|(_, s)| s.header.seq));
    }
    println!("{} files, {} samples", files.len(), seqs.len());
    assert!(
        seqs.len() > 3500,
        "{} samples in 2.2 s at 2 kHz",
        seqs.len()
    );
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "a hole or a repeat between rotated files"
    );
}

#[test]
fn a_directory_or_a_full_disk_as_the_output_is_named() {
    let prefix = unique_prefix("out");
    let tmp = TempDir::new(&prefix);
    // A directory: refused before anything is recorded (no graph needed).
    let out = teleimp(&prefix, &["record", "--out", tmp.0.to_str().unwrap()]);
    refused(&out, &tmp.0, &format!("{} is a directory", tmp.0.display()));
    let file = tmp.0.join("some.mcap");
    std::fs::create_dir(&file).unwrap();
    let out = teleimp(&prefix, &["replay", file.to_str().unwrap()]);
    refused(
        &out,
        &file,
        &format!("{} is a directory (not an MCAP file)", file.display()),
    );
    // Writes to /dev/full fail with ENOSPC, as on a full disk.
    let out = teleimp(&prefix, &["record", "--out", "/dev/full", "--seconds", "1"]);
    refused(
        &out,
        Path::new("/dev/full"),
        "disk full (ENOSPC) writing /dev/full",
    );
}

/// 10 s of the full graph recorded: pymcap-cli's `doctor` (PyPI, tools/mcap-check/doctor.sh,
/// which makes its own venv) finds 0 errors and 0 warnings, and rosbags decodes every
/// message with the exported teleimp_msgs types (tools/mcap-check/rosbags.sh). With one log_time per drain, a
/// sample published during the drain had its publish_time after its log_time: 8 warnings
/// in a 12 s recording of configs/graphs/sim_recorded.toml.
#[test]
fn a_recording_of_the_full_graph_passes_the_mcap_doctor() {
    let prefix = unique_prefix("doctor");
    let tmp = TempDir::new(&prefix);
    let file = tmp.0.join("run.mcap");
    let graph = write_full_graph(&tmp.0, free_udp_port(), "");
    let mut text = std::fs::read_to_string(&graph).unwrap();
    text.push_str(&format!(
        "\n[[process]]\nname = \"recorder\"\nbinary = \"{RECORDER}\"\nargs = [\"--out\", \"{}\"]\n",
        file.display()
    ));
    std::fs::write(&graph, text).unwrap();
    let sup = Supervisor::start(&graph, &prefix);
    std::thread::sleep(Duration::from_secs(10));
    down(&prefix, sup);
    let doctor = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/mcap-check/doctor.sh");
    let out = std::process::Command::new(doctor)
        .arg(&file)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "{text}");
    assert!(text.contains(" 0 errors, 0 warnings"), "{text}");
    assert!(scan(&file, &Selection::default()).unwrap().channels["robot/state"].messages > 5000);

    // The same recording as a ROS 2 bag: rosbags (PyPI) decodes 100 % of it with the types
    // of the exported teleimp_msgs package only, and re-encodes each to the same bytes.
    let export = std::process::Command::new(TELEIMP)
        .args(["record", "--export-msgs"])
        .arg(&tmp.0)
        .output()
        .unwrap();
    assert!(export.status.success(), "{export:?}");
    let rosbags = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/mcap-check/rosbags.sh");
    let out = std::process::Command::new(rosbags)
        .arg(tmp.0.join("teleimp_msgs"))
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{text}");
    let summary: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(summary["decoded"], summary["messages"], "{summary}");
    assert_eq!(
        summary["topics"]["robot/state"][0], "teleimp_msgs/msg/RobotState",
        "{summary}"
    );
}
