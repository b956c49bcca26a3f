//! The acquisition processes as real processes: replayed CSV files come out on their
//! services resampled to the stream's rate, sample for sample; files with bad rows are
//! refused with the line and the reason before anything starts; the simulated arm streams
//! 200 Hz frames with dropouts; the F/T replay and simulated hand force likewise.

use crate::common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::{EMG, FT, MOCAP};
use ipc_types::{mocap_valid, EmgSample, MocapFrame, Wrench};
use teleimp_runtime::{Context, Subscriber};

const MOCAP_ACQ: &str = env!("CARGO_BIN_EXE_mocap-acquisition");
const EMG_ACQ: &str = env!("CARGO_BIN_EXE_emg-acquisition");
const FT_ACQ: &str = env!("CARGO_BIN_EXE_ft-acquisition");

/// A 100 Hz mocap file of 1 s: the wrist moves along x at 0.1 m/s and turns about z at
/// 0.5 rad/s; the elbow is not seen in row 50.
fn write_mocap(path: &Path) {
    let mut text = String::from("# test file\n");
    text.push_str(&teleimp_replay::MOCAP.header());
    text.push('\n');
    for k in 0..=100 {
        let t = k as f64 / 100.0;
        let half = 0.25 * t;
        let valid = if k == 50 { 5 } else { 7 };
        text.push_str(&format!(
            "{t},{},0.2,1.0,{},0,0,{},0.3,0.2,0.8,0.2,0.4,1.2,{valid}\n",
            0.1 * t,
            half.cos(),
            half.sin()
        ));
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn replayed_files_come_out_resampled_sample_for_sample() {
    let prefix = unique_prefix("acq");
    let tmp = TempDir::new(&prefix);
    let mocap_file = tmp.0.join("mocap.csv");
    write_mocap(&mocap_file);
    // 2 kHz EMG, 1000 rows: passed through bit for bit.
    let emg_file = tmp.0.join("emg.csv");
    let raw = |k: usize, c: usize| ((k * 7 + c * 13) % 101) as f64 * 1e-3 - 0.05;
    let mut text = teleimp_replay::EMG.header() + "\n";
    for k in 0..1000 {
        text.push_str(&format!("{}", k as f64 / 2000.0));
        for c in 0..8 {
            text.push_str(&format!(",{}", raw(k, c)));
        }
        text.push('\n');
    }
    std::fs::write(&emg_file, text).unwrap();

    // Subscribe first: every sample the processes send reaches the test.
    let ctx = Context::without_signal_handler(&format!("test-acq-{}", std::process::id()), &prefix)
        .unwrap();
    let mocap: Subscriber<MocapFrame> = ctx.subscriber(&MOCAP).unwrap();
    let emg: Subscriber<EmgSample> = ctx.subscriber(&EMG).unwrap();
    let m = spawn(
        MOCAP_ACQ,
        &prefix,
        &["--source", "replay", "--file", mocap_file.to_str().unwrap()],
    );
    let e = spawn(
        EMG_ACQ,
        &prefix,
        &["--source", "replay", "--file", emg_file.to_str().unwrap()],
    );
    let (mut frames, mut samples) = (Vec::new(), Vec::new());
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
        mocap.receive_all(|f| frames.push(*f)).unwrap();
        emg.receive_all(|s| samples.push(*s)).unwrap();
    }
    let (ok_m, out_m, err_m) = finish(m, Duration::from_secs(10));
    let (ok_e, out_e, err_e) = finish(e, Duration::from_secs(10));
    assert!(ok_m && ok_e, "{err_m}\n{err_e}");
    mocap.receive_all(|f| frames.push(*f)).unwrap();
    emg.receive_all(|s| samples.push(*s)).unwrap();
    println!("{out_m}{out_e}");

    // The file at 100 Hz becomes 201 frames at 200 Hz, minus any the clock had to skip.
    let published = |out: &str, what: &str| -> (usize, usize) {
        let line = out.lines().find(|l| l.contains("stopped after")).unwrap();
        let n: usize = line
            .split(what)
            .next()
            .unwrap()
            .rsplit(" ")
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let gaps: usize = line
            .rsplit(", ")
            .next()
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        (n, gaps)
    };
    let (n, gaps) = published(&out_m, " frames");
    assert_eq!(n + gaps, 201);
    assert_eq!(frames.len(), n);
    let mut last_k = None;
    let mut elbow_missing = Vec::new();
    for f in &frames {
        assert_ne!(f.valid_mask & mocap_valid::WRIST, 0);
        // Which grid sample this is, from the position (x = 0.1 t).
        let k = (f.wrist_pose[3] / 0.1 * 200.0).round() as i64;
        assert!(last_k.is_none_or(|l| k > l), "frames out of order");
        last_k = Some(k);
        let t = k as f64 / 200.0;
        assert!((f.wrist_pose[3] - 0.1 * t).abs() < 1e-12);
        // Rotation about z by 0.5 t: R[0][0] = cos, R[1][0] = sin.
        assert!(
            (f.wrist_pose[0] - (0.5 * t).cos()).abs() < 1e-9,
            "frame {k}"
        );
        assert!(
            (f.wrist_pose[4] - (0.5 * t).sin()).abs() < 1e-9,
            "frame {k}"
        );
        assert_eq!(f.wrist_pose[15], 1.0);
        if f.valid_mask & mocap_valid::ELBOW == 0 {
            assert_eq!(f.elbow, [0.0; 3]);
            elbow_missing.push(k);
        } else {
            assert_eq!(f.elbow, [0.3, 0.2, 0.8]);
        }
    }
    // Row 50 (t = 0.5) lacks the elbow: the frames at 0.495, 0.5 and 0.505 s.
    if gaps == 0 {
        assert_eq!(elbow_missing, [99, 100, 101]);
    } else {
        assert!(elbow_missing.iter().all(|k| (99..=101).contains(k)));
    }

    let (n, gaps) = published(&out_e, " samples");
    assert_eq!(n + gaps, 1000);
    assert_eq!(samples.len(), n);
    if gaps == 0 {
        for (k, s) in samples.iter().enumerate() {
            assert_eq!(
                s.raw,
                core::array::from_fn::<f64, 8, _>(|c| raw(k, c)),
                "sample {k}"
            );
        }
    }
    drop((mocap, emg, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}

#[test]
fn files_with_bad_rows_are_refused_with_the_line() {
    let prefix = unique_prefix("acqbad");
    let tmp = TempDir::new(&prefix);
    let good = tmp.0.join("good.csv");
    write_mocap(&good);
    let text = std::fs::read_to_string(&good).unwrap();
    let lines: Vec<String> = text.lines().map(String::from).collect();
    let cases: Vec<(Vec<String>, &str, &str)> = vec![
        // (file lines, expected location, expected reason)
        (
            {
                let mut l = lines.clone();
                l[4] = l[4].replacen("0.2", "zero.two", 1);
                l
            },
            "bad.csv:5:",
            "(wrist_y): 'zero.two' is not a number",
        ),
        (
            {
                let mut l = lines.clone();
                l[7] = "0.05,1,2".into();
                l
            },
            "bad.csv:8:",
            "expected 15 values, found 3",
        ),
        (
            {
                let mut l = lines.clone();
                l[10] = "0.08,0.008,0.2,1.0,0,0,0,0,0.3,0.2,0.8,0.2,0.4,1.2,7".into();
                l
            },
            "bad.csv:11:",
            "the wrist quaternion (wrist_qw..wrist_qz) has norm 0.000",
        ),
        (
            {
                let mut l = lines.clone();
                l[6] = "0.04,1e308,0.2,0.3,1,0,0,0,0.3,0.2,0.8,0.2,0.4,1.2,7".into();
                l
            },
            "bad.csv:7:",
            "column 2 (wrist_x): 1e308 m is outside the physical range -10..=10 m",
        ),
        (
            {
                let mut l = lines.clone();
                l[1] = "time,x".into();
                l
            },
            "bad.csv:2:",
            "the header must be 'time_s,wrist_x,",
        ),
    ];
    for (file_lines, at, reason) in cases {
        let bad = tmp.0.join("bad.csv");
        std::fs::write(&bad, file_lines.join("\n")).unwrap();
        let g = spawn(
            MOCAP_ACQ,
            &prefix,
            &["--source", "replay", "--file", bad.to_str().unwrap()],
        );
        let (ok, _, err) = finish(g, Duration::from_secs(10));
        assert!(!ok, "a bad file was accepted");
        assert!(err.contains(at) && err.contains(reason), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let g = spawn(EMG_ACQ, &prefix, &["--source", "replay"]);
    let (ok, _, err) = finish(g, Duration::from_secs(10));
    assert!(!ok && err.contains("--file"), "{err}");
    // Refused before any IPC: nothing of the prefix exists.
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}

#[test]
fn the_simulated_arm_streams_200_hz_with_dropouts() {
    let prefix = unique_prefix("acqsim");
    let ctx = Context::without_signal_handler(&format!("test-arm-{}", std::process::id()), &prefix)
        .unwrap();
    let mocap: Subscriber<MocapFrame> = ctx.subscriber(&MOCAP).unwrap();
    let mut g = spawn(MOCAP_ACQ, &prefix, &["--seed", "4"]);
    let mut frames = Vec::new();
    let t0 = Instant::now();
    while frames.len() < 600 && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
        mocap.receive_all(|f| frames.push(*f)).unwrap();
    }
    assert!(g.stop(Duration::from_secs(5)).is_some_and(|s| s.success()));
    assert!(frames.len() >= 600);
    let seen = frames
        .iter()
        .filter(|f| f.valid_mask & mocap_valid::WRIST != 0)
        .count();
    println!("{} frames, wrist seen in {seen}", frames.len());
    // Dropouts: about 3 % of frames per marker.
    assert!(seen < frames.len() && seen as f64 > 0.85 * frames.len() as f64);
    for f in frames
        .iter()
        .filter(|f| f.valid_mask & mocap_valid::WRIST != 0)
    {
        let pose = teleimp_control::reference::wrist_pose(&f.wrist_pose);
        let p = pose.expect("a rigid wrist pose").translation.vector;
        assert!((p - nalgebra::Vector3::new(0.40, 0.20, 1.05)).norm() < 0.15);
    }
    let seq: Vec<u64> = frames.iter().map(|f| f.header.seq).collect();
    assert!(seq.windows(2).all(|w| w[1] == w[0] + 1), "frames lost");
    drop((mocap, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}

#[test]
fn ft_replay_is_resampled_and_bad_rows_refused() {
    let prefix = unique_prefix("ftrep");
    let tmp = TempDir::new(&prefix);
    // 100 Hz for 0.5 s: fx = 10 t, fy = -3, tz = 0.5 t; the rows of 0.20..0.22 missing.
    let file = tmp.0.join("ft.csv");
    let mut text = teleimp_replay::FT.header() + "\n";
    for k in (0..=50).filter(|k| !(20..23).contains(k)) {
        let t = k as f64 / 100.0;
        text.push_str(&format!("{t},{},-3,0,0,0,{}\n", 10.0 * t, 0.5 * t));
    }
    std::fs::write(&file, &text).unwrap();

    let ctx = Context::without_signal_handler(&format!("test-ft-{}", std::process::id()), &prefix)
        .unwrap();
    let ft: Subscriber<Wrench> = ctx.subscriber(&FT).unwrap();
    let g = spawn(
        FT_ACQ,
        &prefix,
        &["--source", "replay", "--file", file.to_str().unwrap()],
    );
    let mut samples = Vec::new();
    let t0 = Instant::now();
    while g_running(&g) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
        ft.receive_all(|w| samples.push(*w)).unwrap();
    }
    let (ok, out, err) = finish(g, Duration::from_secs(10));
    assert!(ok, "{err}");
    ft.receive_all(|w| samples.push(*w)).unwrap();
    println!("{out}");
    // 0.5 s at 200 Hz: 101 samples, less any the clock skipped (counted as gaps, with the
    // samples interpolated across the missing rows).
    let published = count_before(&out, " samples");
    let gaps = count_before(&out, " gaps");
    assert_eq!(samples.len() as u64, published);
    let skipped = 101 - published;
    let mut in_gap = 0;
    let mut last = None;
    for w in &samples {
        let k = (w.force[0] / 10.0 * 200.0).round() as i64;
        assert!(last.is_none_or(|l| k > l), "samples out of order");
        last = Some(k);
        let t = k as f64 / 200.0;
        assert!((w.force[0] - 10.0 * t).abs() < 1e-9, "sample {k}");
        assert!((w.torque[2] - 0.5 * t).abs() < 1e-9, "sample {k}");
        assert_eq!(w.force[1], -3.0);
        // Strictly between the rows of 0.19 and 0.23 s: interpolated across the gap.
        in_gap += (k > 38 && k < 46) as u64;
    }
    assert_eq!(gaps, skipped + in_gap, "gap count");
    drop((ft, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();

    // A bad row: refused with its line before anything starts.
    let bad = tmp.0.join("bad.csv");
    std::fs::write(&bad, text.replacen("-3", "nan", 4)).unwrap();
    let g = spawn(
        FT_ACQ,
        &prefix,
        &["--source", "replay", "--file", bad.to_str().unwrap()],
    );
    let (ok, _, err) = finish(g, Duration::from_secs(10));
    assert!(
        !ok && err.contains("bad.csv:2:") && err.contains("fy"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}

/// The process has not exited yet (a zombie has).
fn g_running(g: &Guard) -> bool {
    alive(g.child.id() as u64)
}

/// The simulated hand force follows eq. 1 of the simulated operator, F = T_F a(t), in step
/// with the graph's epoch: started 4 s into the script, it carries the push (4-5.5 s).
#[test]
fn the_simulated_hand_force_is_t_f_a_of_the_script() {
    let prefix = unique_prefix("ftsim");
    let ctx = Context::without_signal_handler(&format!("test-fts-{}", std::process::id()), &prefix)
        .unwrap();
    let ft: Subscriber<Wrench> = ctx.subscriber(&FT).unwrap();
    let epoch = ipc_types::monotonic_ns() - 4_000_000_000;
    let child = Command::new(FT_ACQ)
        .args(["--source", "sim", "--seed", "3"])
        .env(ipc_types::services::PREFIX_ENV, &prefix)
        .env(teleimp_runtime::clock::EPOCH_ENV, epoch.to_string())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mut g = Guard {
        child,
        name: "ft-acquisition".into(),
    };
    let mut samples = Vec::new();
    let t0 = Instant::now();
    while samples.len() < 300 && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(20));
        ft.receive_all(|w| samples.push(*w)).unwrap();
    }
    assert!(g.stop(Duration::from_secs(5)).is_some_and(|s| s.success()));
    assert!(samples.len() >= 300, "{} samples", samples.len());
    let operator = teleimp_sim::operator::Operator::new(3);
    let mut residuals: Vec<f64> = samples
        .iter()
        .map(|w| {
            // Published just after its due time epoch + k / 200 s.
            let k = ((w.header.stamp_ns - epoch) as f64 * 200e-9).floor();
            let (c, f) = teleimp_sim::operator::Operator::script(k / 200.0);
            let expected = operator.model.t_f * operator.activations(c, f);
            (nalgebra::Vector3::from(w.force) - expected).norm()
        })
        .collect();
    let first = samples[0].force;
    let last = samples[samples.len() - 1].force;
    residuals.sort_by(f64::total_cmp);
    let median = residuals[residuals.len() / 2];
    println!(
        "median |F - T_F a| {median:.3} N over {} samples; F from {first:?} to {last:?}",
        residuals.len()
    );
    // Sensor noise 0.2 N per axis: |noise| has a median of about 0.31 N.
    assert!(median < 0.6, "median residual {median} N");
    // The push moves the force by far more than the noise over these 1.5 s.
    assert!((nalgebra::Vector3::from(last) - nalgebra::Vector3::from(first)).norm() > 2.0);
    drop((ft, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}

/// A recording (MCAP, as `teleimp record` writes it) replays like a CSV file: the EMG
/// stream sample for sample on its seq grid with a lost sample counted as a gap, the
/// mocap frames with their orientations and masks.
#[test]
fn recorded_streams_replay_from_mcap() {
    use ipc_types::schema::Described;
    use std::collections::BTreeMap;
    use teleimp_recording::{RecordingWriter, WriterOptions};
    let prefix = unique_prefix("acqmcap");
    let tmp = TempDir::new(&prefix);
    let file = tmp.0.join("run.mcap");
    let mut w = RecordingWriter::create(&file, WriterOptions::default(), Vec::new(), 0).unwrap();
    let emg_id = w.add_service(EMG.name, &EmgSample::DESC, BTreeMap::new());
    let mocap_id = w.add_service(MOCAP.name, &MocapFrame::DESC, BTreeMap::new());
    let raw = |k: u64, c: usize| ((k * 3 + c as u64 * 11) % 97) as f64 * 1e-3;
    let ms = 1_000_000u64;
    for k in (0..1000u64).filter(|&k| k != 500) {
        let mut s = EmgSample {
            raw: core::array::from_fn(|c| raw(k, c)),
            ..Default::default()
        };
        // Stamps with jitter: the replay goes by seq, not by them.
        s.header.seq = k;
        s.header.stamp_ns = 1_000 * ms + k * 500_000 + (k % 7) * 40_000;
        let t = s.header.stamp_ns + 10_000;
        w.write_sample(
            emg_id,
            t,
            s.header.stamp_ns,
            k as u32,
            bytemuck::bytes_of(&s),
        )
        .unwrap();
        if k % 10 == 0 {
            let j = k / 10;
            let a = 0.01 * j as f64;
            let mut f = MocapFrame {
                valid_mask: if j == 20 { mocap_valid::WRIST } else { 7 },
                elbow: [0.3, 0.2, 0.8],
                shoulder: [0.2, 0.4, 1.2],
                ..Default::default()
            };
            if j == 20 {
                f.elbow = [0.0; 3];
                f.shoulder = [0.0; 3];
            }
            f.wrist_pose = [
                a.cos(),
                -a.sin(),
                0.0,
                0.001 * j as f64,
                a.sin(),
                a.cos(),
                0.0,
                0.1,
                0.0,
                0.0,
                1.0,
                1.0,
                0.0,
                0.0,
                0.0,
                1.0,
            ];
            f.header.seq = j;
            f.header.stamp_ns = s.header.stamp_ns;
            w.write_sample(
                mocap_id,
                t,
                f.header.stamp_ns,
                j as u32,
                bytemuck::bytes_of(&f),
            )
            .unwrap();
        }
    }
    w.finish().unwrap();

    let ctx =
        Context::without_signal_handler(&format!("test-mcap-{}", std::process::id()), &prefix)
            .unwrap();
    let emg: Subscriber<EmgSample> = ctx.subscriber(&EMG).unwrap();
    let mocap: Subscriber<MocapFrame> = ctx.subscriber(&MOCAP).unwrap();
    let path = file.to_str().unwrap();
    let e = spawn(EMG_ACQ, &prefix, &["--source", "replay", "--file", path]);
    let m = spawn(MOCAP_ACQ, &prefix, &["--source", "replay", "--file", path]);
    let (mut samples, mut frames) = (Vec::new(), Vec::new());
    let t0 = Instant::now();
    while (g_running(&e) || g_running(&m)) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
        emg.receive_all(|s| samples.push(*s)).unwrap();
        mocap.receive_all(|f| frames.push(*f)).unwrap();
    }
    let (ok_e, out_e, err_e) = finish(e, Duration::from_secs(10));
    let (ok_m, out_m, err_m) = finish(m, Duration::from_secs(10));
    assert!(ok_e && ok_m, "{err_e}\n{err_m}");
    emg.receive_all(|s| samples.push(*s)).unwrap();
    mocap.receive_all(|f| frames.push(*f)).unwrap();
    println!("{out_e}{out_m}");
    // 1000 grid samples (0.4995 s at 2 kHz); sample 500 interpolated across the lost one.
    let published = count_before(&out_e, " samples");
    let skipped = 1000 - published;
    assert_eq!(samples.len() as u64, published);
    if skipped == 0 {
        for (k, s) in samples.iter().enumerate() {
            let k = k as u64;
            let expected: [f64; 8] = if k == 500 {
                core::array::from_fn(|c| 0.5 * (raw(499, c) + raw(501, c)))
            } else {
                core::array::from_fn(|c| raw(k, c))
            };
            for (got, want) in s.raw.iter().zip(expected) {
                assert!((got - want).abs() < 1e-12, "sample {k}");
            }
        }
        assert_eq!(count_before(&out_e, " gaps"), 1, "the lost sample");
    }
    // Mocap: 100 frames at 200 Hz, x = 0.001 j and a rotation of 0.01 j about z.
    let published = count_before(&out_m, " frames");
    assert_eq!(frames.len() as u64, published);
    for f in &frames {
        let j = (f.wrist_pose[3] / 0.001).round();
        let a = 0.01 * j;
        assert!(
            (f.wrist_pose[0] - a.cos()).abs() < 1e-9 && (f.wrist_pose[4] - a.sin()).abs() < 1e-9
        );
        let expected_mask = if j == 20.0 { mocap_valid::WRIST } else { 7 };
        assert_eq!(f.valid_mask, expected_mask, "frame {j}");
    }
    drop((emg, mocap, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();

    // A damaged recording is refused with the reason, before anything starts.
    let bytes = std::fs::read(&file).unwrap();
    let cut = tmp.0.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let g = spawn(
        EMG_ACQ,
        &prefix,
        &["--source", "replay", "--file", cut.to_str().unwrap()],
    );
    let (ok, _, err) = finish(g, Duration::from_secs(10));
    assert!(!ok && err.contains("cut.mcap"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}
