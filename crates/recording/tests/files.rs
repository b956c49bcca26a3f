//! The writer, reader and recovery on real files: round trips, rotation, a writer that
//! died mid-chunk, and damaged input (never a panic, always a reason).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ipc_types::schema::Described;
use ipc_types::{EmgSample, RobotState, StiffnessEstimate};
use teleimp_recording::*;

struct Dir(PathBuf);

impl Dir {
    fn new(tag: &str) -> Self {
        let d =
            std::env::temp_dir().join(format!("teleimp-recording-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Self(d)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn emg(seq: u64) -> EmgSample {
    let mut s = EmgSample::default();
    s.header.seq = seq;
    s.header.stamp_ns = 1_000_000 + seq * 500_000;
    s.header.origin_ns = s.header.stamp_ns;
    s.raw = core::array::from_fn(|i| (seq as f64 * 0.01 + i as f64).sin() * 1e-3);
    s
}

fn state(seq: u64) -> RobotState {
    let mut s = RobotState::default();
    s.header.seq = seq;
    s.header.stamp_ns = 1_000_000 + seq * 1_000_000;
    s.q = core::array::from_fn(|i| i as f64 * 0.1 + seq as f64 * 1e-4);
    s.mass_matrix[48] = seq as f64;
    s
}

/// Writes `seconds` of EMG at 2 kHz and robot state at 1 kHz, flushing every 0.25 s of
/// log time; returns the writer unfinished.
fn write_run(path: &Path, options: WriterOptions, seconds: u64) -> RecordingWriter {
    let mut meta = BTreeMap::new();
    meta.insert("graph".to_string(), "[[process]]\nname = 'x'\n".to_string());
    let mut w =
        RecordingWriter::create(path, options, vec![("teleimp/graph".into(), meta)], 0).unwrap();
    let e = w.add_service("sensors/emg", &EmgSample::DESC, BTreeMap::new());
    let r = w.add_service("robot/state", &RobotState::DESC, BTreeMap::new());
    for k in 0..seconds * 2000 {
        let s = emg(k);
        let t = s.header.stamp_ns + 20_000;
        w.write_sample(e, t, s.header.stamp_ns, k as u32, bytemuck::bytes_of(&s))
            .unwrap();
        if k % 2 == 0 {
            let s = state(k / 2);
            w.write_sample(
                r,
                t,
                s.header.stamp_ns,
                (k / 2) as u32,
                bytemuck::bytes_of(&s),
            )
            .unwrap();
        }
        w.tick(t).unwrap();
    }
    w
}

fn options(flush_s: f64) -> WriterOptions {
    WriterOptions {
        flush_interval_ns: (flush_s * 1e9) as u64,
        ..Default::default()
    }
}

#[test]
fn a_recording_reads_back_sample_by_sample() {
    let dir = Dir::new("rt");
    let path = dir.0.join("run.mcap");
    let w = write_run(&path, options(0.25), 2);
    assert_eq!(w.stats()[0].messages, 4000);
    assert!(w.flushes() >= 7, "{}", w.flushes());
    assert_eq!(w.finish().unwrap(), vec![path.clone()]);

    let (mut n_emg, mut n_state) = (0u64, 0u64);
    for m in Reader::open(&path).unwrap() {
        let m = m.unwrap();
        match &*m.service {
            "sensors/emg" => {
                let s: EmgSample = m.decode().unwrap();
                assert_eq!(s, emg(n_emg));
                assert_eq!(m.publish_time, s.header.stamp_ns);
                assert_eq!(m.log_time, s.header.stamp_ns + 20_000);
                assert_eq!(&m.message()[..4], &[0, 1, 0, 0]);
                assert!(m.decode::<RobotState>().is_err());
                n_emg += 1;
            }
            "robot/state" => {
                assert_eq!(m.decode::<RobotState>().unwrap(), state(n_state));
                n_state += 1;
            }
            other => panic!("unexpected service {other}"),
        }
    }
    assert_eq!((n_emg, n_state), (4000, 2000));

    let sel = Selection::new(&["robot/*".into()]).unwrap();
    let s = scan(&path, &sel).unwrap();
    assert_eq!(s.messages, 2000);
    let c = &s.channels["robot/state"];
    assert_eq!(c.sample.name, "RobotState");
    assert!((c.rate_hz() - 1000.0).abs() < 1.0, "{}", c.rate_hz());
    let meta = metadata(&path).unwrap();
    assert_eq!(meta.len(), 1);
    assert_eq!(meta[0].0, "teleimp/graph");
    assert!(meta[0].1["graph"].contains("[[process]]"));
}

#[test]
fn read_samples_gives_one_service_typed_in_log_order() {
    let dir = Dir::new("rs");
    let path = dir.0.join("run.mcap");
    let mut w = RecordingWriter::create(&path, options(0.25), Vec::new(), 0).unwrap();
    let e = w.add_service("sensors/emg", &EmgSample::DESC, BTreeMap::new());
    let r = w.add_service("robot/state", &RobotState::DESC, BTreeMap::new());
    // Two drains whose samples arrive interleaved with another service's.
    for k in 0..600u64 {
        let s = emg(k);
        let log_time = 1_000_000 + (k / 10) * 5_000_000;
        w.write_sample(
            e,
            log_time,
            s.header.stamp_ns,
            k as u32,
            bytemuck::bytes_of(&s),
        )
        .unwrap();
        let st = state(k);
        w.write_sample(
            r,
            log_time,
            st.header.stamp_ns,
            k as u32,
            bytemuck::bytes_of(&st),
        )
        .unwrap();
    }
    w.finish().unwrap();

    let got = read_samples::<EmgSample>(&path, "sensors/emg").unwrap();
    assert_eq!(got.len(), 600);
    for (k, (log_time, s)) in got.iter().enumerate() {
        assert_eq!(*s, emg(k as u64));
        assert_eq!(*log_time, 1_000_000 + (k as u64 / 10) * 5_000_000);
    }
    let states = read_samples::<RobotState>(&path, "robot/state").unwrap();
    assert_eq!(states.last().unwrap().1, state(599));

    let wrong = read_samples::<RobotState>(&path, "sensors/emg").unwrap_err();
    assert!(
        wrong.reason.contains("carries EmgSample, not RobotState"),
        "{wrong}"
    );
    let missing = read_samples::<EmgSample>(&path, "sensors/mocap").unwrap_err();
    assert!(
        missing
            .reason
            .contains("no message of service 'sensors/mocap' (recorded: robot/state, sensors/emg)"),
        "{missing}"
    );
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.0.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_samples::<EmgSample>(&cut, "sensors/emg").unwrap_err();
    assert!(e.reason.contains("--recover"), "{e}");
}

#[test]
fn rotation_by_duration_and_size_splits_into_valid_files() {
    let dir = Dir::new("rot");
    let base = dir.0.join("run.mcap");
    let w = write_run(
        &base,
        WriterOptions {
            rotate_ns: Some(1_000_000_000),
            ..options(0.5)
        },
        3,
    );
    let files = w.finish().unwrap();
    assert_eq!(files.len(), 3, "{files:?}");
    assert_eq!(files[1], dir.0.join("run-0001.mcap"));
    let mut total = 0;
    for f in &files {
        let s = scan(f, &Selection::default()).unwrap();
        assert!(s.channels["sensors/emg"].span_s() < 1.0);
        assert_eq!(
            metadata(f).unwrap().len(),
            1,
            "every file carries the metadata"
        );
        total += s.messages;
    }
    assert_eq!(total, 9000);

    let w = write_run(
        &base,
        WriterOptions {
            rotate_size: Some(200_000),
            compression: false,
            ..options(0.1)
        },
        1,
    );
    let files = w.finish().unwrap();
    assert!(files.len() >= 3, "{files:?}");
    let total: u64 = files
        .iter()
        .map(|f| scan(f, &Selection::default()).unwrap().messages)
        .sum();
    assert_eq!(total, 3000);
}

/// The file as a killed writer leaves it: what reached the OS (the last flush, and
/// whatever part of the open chunk left the write buffer since); the memory is lost.
fn kill(w: RecordingWriter) {
    std::mem::forget(w);
}

#[test]
fn a_file_without_footer_is_recovered_up_to_the_last_flush() {
    let dir = Dir::new("rec");
    let path = dir.0.join("run.mcap");
    let w = write_run(&path, options(0.5), 3);
    kill(w);
    let cut = dir.0.join("cut.mcap");
    std::fs::rename(&path, &cut).unwrap();

    let e = Reader::open(&cut).unwrap().find_map(Result::err).unwrap();
    assert!(e.to_string().contains("--recover"), "{e}");
    assert!(scan(&cut, &Selection::default()).is_err());

    let out = dir.0.join("fixed.mcap");
    let report = recover(&cut, &out).unwrap();
    println!("{report:?}");
    assert!(report.stopped.is_some());
    // 3 s written, flushed every 0.5 s: at least 2.5 s survive.
    for topic in ["sensors/emg", "robot/state"] {
        assert!(
            report.span_s(topic) >= 2.4,
            "{topic}: {}",
            report.span_s(topic)
        );
    }
    assert_eq!(report.metadata, 1);
    let s = scan(&out, &Selection::default()).unwrap();
    assert_eq!(s.messages, report.messages);
    assert_eq!(
        s.channels["sensors/emg"].messages,
        report.channels["sensors/emg"].0
    );
    // The recovered file is indexed: it has a summary with every channel.
    let bytes = std::fs::read(&out).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert_eq!(summary.channels.len(), 2);
    assert_eq!(summary.stats.unwrap().message_count, report.messages);
    // Every EMG sample kept is in order and complete.
    let mut next = 0;
    for m in Reader::open(&out).unwrap() {
        let m = m.unwrap();
        if let Ok(s) = m.decode::<EmgSample>() {
            assert_eq!(s, emg(next));
            next += 1;
        }
    }
    assert!(next >= 5000);

    // A complete file is copied whole.
    write_run(&path, options(0.5), 3).finish().unwrap();
    let again = dir.0.join("again.mcap");
    let r = recover(&path, &again).unwrap();
    assert_eq!(r.stopped, None);
    assert_eq!(r.messages, 9000);
    assert!(recover(&path, &path).is_err());
}

#[test]
fn damaged_files_give_reasons_and_never_panic() {
    let dir = Dir::new("bad");
    let path = dir.0.join("run.mcap");
    let mut w = write_run(&path, options(0.05), 0);
    let e = w.add_service(
        "estimator/stiffness",
        &StiffnessEstimate::DESC,
        BTreeMap::new(),
    );
    for k in 0..600u64 {
        let mut s = StiffnessEstimate::default();
        s.header.seq = k;
        s.k_h[0] = k as f64;
        w.write_sample(
            e,
            k * 1_000_000,
            k * 1_000_000,
            k as u32,
            bytemuck::bytes_of(&s),
        )
        .unwrap();
        w.tick(k * 1_000_000).unwrap();
    }
    w.finish().unwrap();
    let good = std::fs::read(&path).unwrap();
    let bad = dir.0.join("bad.mcap");
    let out = dir.0.join("out.mcap");

    // Not MCAP at all, empty, shorter than the magic.
    for junk in [
        &b"hello, this is not a recording at all"[..],
        b"",
        b"\x89MC",
    ] {
        std::fs::write(&bad, junk).unwrap();
        let e = Reader::open(&bad).unwrap().find_map(Result::err).unwrap();
        assert!(!e.reason.is_empty());
        let e = recover(&bad, &out).unwrap_err();
        assert!(e.reason.contains("nothing to recover"), "{e}");
        assert!(!out.exists());
    }
    // Truncated anywhere; single bytes changed anywhere.
    let step = (good.len() / 150).max(1);
    let mut refused = 0;
    for cut in (0..good.len()).step_by(step) {
        std::fs::write(&bad, &good[..cut]).unwrap();
        assert!(scan(&bad, &Selection::default()).is_err(), "cut at {cut}");
        let _ = recover(&bad, &out);
        let mut flipped = good.clone();
        flipped[cut] ^= 0x5a;
        std::fs::write(&bad, &flipped).unwrap();
        refused += scan(&bad, &Selection::default()).is_err() as u32;
        let _ = recover(&bad, &out);
    }
    println!(
        "{refused} of {} flipped files refused",
        good.len().div_ceil(step)
    );
    assert!(refused > 0);
    assert!(Reader::open(&dir.0.join("missing.mcap")).is_err());
}

#[test]
fn a_foreign_or_mismatched_channel_is_refused_with_its_name() {
    let dir = Dir::new("foreign");
    let path = dir.0.join("f.mcap");
    {
        let f = std::fs::File::create(&path).unwrap();
        let mut w = mcap::Writer::new(std::io::BufWriter::new(f)).unwrap();
        let s = w
            .add_schema("teleimp/msg/EmgSample", "ros2msg", b"float64 x\n")
            .unwrap();
        let c = w
            .add_channel(s, "sensors/emg", "cdr", &BTreeMap::new())
            .unwrap();
        let s2 = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            .unwrap();
        let c2 = w
            .add_channel(s2, "chatter", "cdr", &BTreeMap::new())
            .unwrap();
        let h = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&h(c2), &[0, 1, 0, 0, 1, 0, 0, 0, 0])
            .unwrap();
        w.write_to_known_channel(&h(c), &[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
            .unwrap();
        w.finish().unwrap();
    }
    let e = Reader::open(&path).unwrap().find_map(Result::err).unwrap();
    assert!(
        e.reason.contains("'chatter'") && e.reason.contains("not a teleimp sample type"),
        "{e}"
    );
    let only_emg = Selection::new(&["sensors/emg".into()]).unwrap();
    let e = Reader::open_selected(&path, only_emg)
        .unwrap()
        .find_map(Result::err)
        .unwrap();
    assert!(e.reason.contains("differs from this build's"), "{e}");
}

#[test]
fn a_directory_is_named_as_one_before_anything_is_written() {
    let dir = Dir::new("isdir");
    let d = dir.0.join("out");
    std::fs::create_dir(&d).unwrap();
    let e = RecordingWriter::create(&d, options(1.0), Vec::new(), 0)
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        format!(
            "{} is a directory (the recording's path names its file)",
            d.display()
        )
    );
    // With rotation too (the numbered files would land beside it).
    let rotating = WriterOptions {
        rotate_size: Some(1 << 20),
        ..options(1.0)
    };
    let e = RecordingWriter::create(&d, rotating, Vec::new(), 0)
        .err()
        .unwrap();
    assert!(
        e.to_string()
            .starts_with(&format!("{} is a directory", d.display())),
        "{e}"
    );
    assert_eq!(
        std::fs::read_dir(&dir.0).unwrap().count(),
        1,
        "nothing written beside it"
    );
    // Read, scanned, recovered: named the same way, not "I/O error".
    let expected = format!("{} is a directory (not an MCAP file)", d.display());
    assert_eq!(Reader::open(&d).err().unwrap().to_string(), expected);
    assert_eq!(metadata(&d).unwrap_err().to_string(), expected);
    assert_eq!(
        recover(&d, &dir.0.join("r.mcap")).unwrap_err().to_string(),
        expected
    );
    let good = dir.0.join("good.mcap");
    write_run(&good, options(0.25), 1).finish().unwrap();
    assert_eq!(
        recover(&good, &d).unwrap_err().to_string(),
        format!(
            "{} is a directory (the output path names the recovered file)",
            d.display()
        )
    );
}

/// Writes to /dev/full fail with ENOSPC, as on a full disk.
#[test]
fn a_full_disk_is_named_as_one() {
    let full = Path::new("/dev/full");
    assert!(full.exists(), "this test needs /dev/full (Linux)");
    let meta = BTreeMap::from([("graph".to_string(), "x".repeat(100_000))]);
    let e = RecordingWriter::create(full, options(1.0), vec![("teleimp/graph".into(), meta)], 0)
        .err()
        .unwrap();
    assert_eq!(
        e.to_string(),
        "disk full (ENOSPC) writing /dev/full (cannot write the metadata)"
    );
    // The disk fills while recording: the flush that hands the data to the OS says so.
    let mut w = RecordingWriter::create(full, options(1.0), Vec::new(), 0).unwrap();
    let id = w.add_service("sensors/emg", &EmgSample::DESC, BTreeMap::new());
    let failed = (0..20_000u64)
        .find_map(|k| {
            let s = emg(k);
            let r = w.write_sample(id, k, k, k as u32, bytemuck::bytes_of(&s));
            r.and_then(|()| w.flush(k).map(|_| ())).err()
        })
        .expect("writes to /dev/full fail");
    assert!(
        failed
            .to_string()
            .starts_with("disk full (ENOSPC) writing /dev/full ("),
        "{failed}"
    );
    // A recovery into a full disk is the output's failure, not damaged input. (Through a
    // link: were the failed output ever removed, the link would go, not the device.)
    let dir = Dir::new("full");
    let good = dir.0.join("good.mcap");
    write_run(&good, options(0.25), 1).finish().unwrap();
    let link = dir.0.join("full.mcap");
    std::os::unix::fs::symlink(full, &link).unwrap();
    let e = recover(&good, &link).unwrap_err();
    assert!(
        e.to_string()
            .starts_with(&format!("disk full (ENOSPC) writing {} (", link.display())),
        "{e}"
    );
    assert!(full.exists() && link.exists());
}
