//! `teleimp calibrate`: the simulated calibration of operator 1 (raw EMG through the envelope
//! chain) predicts a fresh session of the operator's task within 5 % RMS of the truth and
//! is what configs/operator/sim_operator_1.toml holds; the CSV sessions it writes give the
//! same model; bad rows and bad arguments are refused with their reason.

use crate::common;

use std::path::{Path, PathBuf};

use common::{run_teleimp, TempDir};
use nalgebra::{Matrix3, SVector, Vector3};
use teleimp_emg::{Envelope, EnvelopeConfig, OperatorFile, N_EMG};
use teleimp_runtime::config;
use teleimp_sim::operator::{EmgGenerator, Operator};

const COMMITTED: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/configs/operator/sim_operator_1.toml"
);

fn load(path: &Path) -> OperatorFile {
    let f: OperatorFile = config::load(path).unwrap();
    f.validate().unwrap();
    f
}

fn calibrate(args: &[&str]) -> (bool, String, String) {
    let out = run_teleimp(&[&["calibrate"], args].concat());
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Largest difference of the parts of two models that do not depend on the choice of the
/// null-space basis (T_F, M_sigma Q, sigma_0, V, MVC), relative to each part's size.
fn model_difference(a: &OperatorFile, b: &OperatorFile) -> f64 {
    let (ma, mb) = (a.model(), b.model());
    let rel = |x: f64, scale: f64| x / scale.max(1e-12);
    [
        rel((ma.t_f - mb.t_f).amax(), ma.t_f.amax()),
        rel(
            (ma.m_sigma * ma.q - mb.m_sigma * mb.q).amax(),
            (ma.m_sigma * ma.q).amax(),
        ),
        rel((ma.sigma_0 - mb.sigma_0).amax(), ma.sigma_0.amax()),
        (ma.v - mb.v).amax(),
        rel(
            SVector::<f64, N_EMG>::from(a.mvc)
                .zip_map(&SVector::from(b.mvc), |x, y| (x - y).abs())
                .max(),
            SVector::<f64, N_EMG>::from(a.mvc).max(),
        ),
    ]
    .into_iter()
    .fold(0.0, f64::max)
}

/// The printed "held-out ... force X % RMS, sigma Y % RMS" figures.
fn printed_held_out(stdout: &str) -> (f64, f64) {
    let line = stdout
        .lines()
        .find(|l| l.contains("held-out"))
        .expect("a held-out line");
    let after = |key: &str| -> f64 {
        let rest = &line[line.find(key).unwrap() + key.len()..];
        rest.split_whitespace().next().unwrap().parse().unwrap()
    };
    (after("force "), after("sigma "))
}

#[test]
fn simulated_calibration_predicts_the_task_within_5_percent_and_is_the_committed_file() {
    let tmp = TempDir::new(&format!("calibrate-sim-{}", std::process::id()));
    let out = tmp.0.join("operator").join("sim_operator_1.toml");
    let (ok, stdout, stderr) = calibrate(&[
        "sim_operator_1",
        "--simulate",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(!stderr.contains("panicked"));
    let file = load(&out);
    assert_eq!(file.name, "sim_operator_1");
    assert_eq!(file.fit.stiffness_trials, 16);
    // The printed figures are the file's.
    let (force, sigma) = printed_held_out(&stdout);
    assert_eq!(
        format!("{force:.2} {sigma:.2}"),
        format!(
            "{:.2} {:.2}",
            file.fit.held_out_force_percent.unwrap(),
            file.fit.held_out_sigma_percent.unwrap()
        )
    );

    // The shipped file is this model (same code, same seed).
    let committed = load(Path::new(COMMITTED));
    let diff = model_difference(&committed, &file);
    assert!(diff < 1e-9, "committed file differs by {diff:e}");
    assert_eq!(committed.fit.force_samples, file.fit.force_samples);

    // Independently of the command's own held-out figures: two cycles of the operator's
    // peg-in-hole task, fresh raw EMG, one envelope chain feeding the calibrated model
    // (with its MVC) and the true one (with the true MVC). sigma on the file's axes.
    let op = Operator::new(1);
    let model = file.model();
    let mut gen = EmgGenerator::new(4242);
    let mut env = Envelope::new(EnvelopeConfig::default());
    let fs = EmgGenerator::RATE_HZ;
    let (mut ef, mut nf, mut es, mut ns) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..(20.0 * fs) as usize {
        let (c, f) = Operator::script(k as f64 / fs);
        let (e, _) = env.step(&gen.sample(&op.activations(c, f), &op.mvc));
        if k < fs as usize {
            continue;
        }
        let p_file = SVector::<f64, N_EMG>::from_fn(|i, _| e[i] / file.mvc[i]);
        let p_true = SVector::<f64, N_EMG>::from_fn(|i, _| e[i] / op.mvc[i]);
        let f_true = op.model.force(&p_true);
        let k_true =
            op.model.v * Matrix3::from_diagonal(&op.model.sigma(&p_true)) * op.model.v.transpose();
        let s_true: Vector3<f64> = (model.v.transpose() * k_true * model.v).diagonal();
        ef += (model.force(&p_file) - f_true).norm_squared();
        nf += f_true.norm_squared();
        es += (model.sigma(&p_file) - s_true).norm_squared();
        ns += s_true.norm_squared();
    }
    let (rf, rs) = (100.0 * (ef / nf).sqrt(), 100.0 * (es / ns).sqrt());
    println!(
        "peg-in-hole task, 19 s: force {rf:.2} % RMS, sigma {rs:.2} % RMS (command's held-out: \
         {force:.2} %, {sigma:.2} %)"
    );
    assert!(rf < 5.0 && rs < 5.0, "force {rf} %, sigma {rs} %");
    assert!(force < 5.0 && sigma < 5.0);
}

#[test]
fn csv_sessions_written_by_simulate_give_the_same_model() {
    let tmp = TempDir::new(&format!("calibrate-csv-{}", std::process::id()));
    let dir = tmp.0.join("sessions");
    let sim = tmp.0.join("sim.toml");
    let csv = tmp.0.join("csv.toml");
    let (ok, _, stderr) = calibrate(&[
        "op",
        "--simulate",
        "1",
        "--out",
        sim.to_str().unwrap(),
        "--write-sessions",
        dir.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let header = |name: &str| {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        text.lines().next().unwrap().to_string()
    };
    assert_eq!(
        header("mvc.csv"),
        "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8"
    );
    assert_eq!(
        header("pushes.csv"),
        "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8,fx,fy,fz"
    );
    assert_eq!(
        header("stiffness.csv"),
        "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8,trial,k11,k12,k13,k21,k22,k23,k31,k32,k33"
    );
    let s = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let (ok, stdout, stderr) = calibrate(&[
        "op",
        "--mvc",
        &s("mvc.csv"),
        "--pushes",
        &s("pushes.csv"),
        "--stiffness",
        &s("stiffness.csv"),
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        !stdout.contains("held-out"),
        "only simulated sessions have a truth"
    );
    let (a, b) = (load(&sim), load(&csv));
    // The CSV rounds EMG to 7 significant digits, forces to 10 uN, stiffness to 0.1 mN/m.
    let diff = model_difference(&a, &b);
    println!("CSV sessions vs simulated: largest relative difference {diff:e}");
    assert!(diff < 1e-5, "{diff:e}");
    assert!(diff > 0.0, "the CSV path did not read the rounded files?");
    assert_eq!(a.fit.force_samples, b.fit.force_samples);
    assert_eq!(a.fit.stiffness_trials, b.fit.stiffness_trials);
    assert!(b.fit.held_out_force_percent.is_none());
    assert_eq!(
        b.fit.sessions,
        ["mvc.csv", "pushes.csv", "stiffness.csv"].map(s).to_vec()
    );
}

/// `seconds` of raw EMG at 2 kHz in the --mvc layout: rest, then every channel bursting.
fn mvc_csv(seconds: f64) -> String {
    let mut text = String::from("time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n");
    let op = Operator::new(3);
    let mut gen = EmgGenerator::new(3);
    for k in 0..(seconds * 2000.0) as usize {
        let t = k as f64 / 2000.0;
        let a = SVector::repeat(if t > 1.0 { 1.0 } else { 0.05 });
        let raw: Vec<String> = gen
            .sample(&a, &op.mvc)
            .iter()
            .map(|v| format!("{v:.6e}"))
            .collect();
        text.push_str(&format!("{t},{}\n", raw.join(",")));
    }
    text
}

#[test]
fn bad_rows_and_bad_arguments_are_refused_with_their_reason() {
    let tmp = TempDir::new(&format!("calibrate-bad-{}", std::process::id()));
    let path = |name: &str| -> PathBuf { tmp.0.join(name) };
    let good_mvc = mvc_csv(2.5);
    std::fs::write(path("mvc.csv"), &good_mvc).unwrap();
    let row12 = "0.0005,1,2,3,4,5,6,7,8,1,2,3";
    let pushes_head = "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8,fx,fy,fz\n";
    let stiff_head = "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8,trial,k11,k12,k13,k21,k22,k23,k31,k32,k33\n";
    let k = "100,0,0,0,200,0,0,0,300";
    // (file name, content, --mvc/--pushes/--stiffness slot, expected message)
    let cases: Vec<(&str, String, usize, String)> = vec![
        (
            "m1.csv",
            good_mvc.replacen("\n0.0005,", "\n0.0005,oops,", 1),
            0,
            "m1.csv:3: expected 9 values, found 10".into(),
        ),
        (
            "m2.csv",
            {
                let mut lines: Vec<String> = good_mvc.lines().map(String::from).collect();
                lines[4] = "0.0015,1,2,3,x,5,6,7,8".into();
                lines.join("\n")
            },
            0,
            "m2.csv:5: column 5 (emg4): 'x' is not a number".into(),
        ),
        (
            "m3.csv",
            "time_s,emg1,emg2\n0,1,2\n".into(),
            0,
            "m3.csv:1: the header must be 'time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8'".into(),
        ),
        (
            "p1.csv",
            format!("{pushes_head}0,1,2,3,4,5,6,7,8,1,2,3\n{row12}\n0.0005,1,2,3,4,5,6,7,8,1,2,3\n"),
            1,
            "p1.csv:4: time_s 0.0005 does not increase (previous row: 0.0005)".into(),
        ),
        (
            "p2.csv",
            format!("{pushes_head}0,1,2,3,4,5,6,7,8,1,inf,3\n"),
            1,
            "p2.csv:2: column 11 (fy): inf is not finite".into(),
        ),
        (
            "p3.csv",
            format!("{pushes_head}0,1,2,3,4,5,6,7,8,1,2,3\n{row12}\n0.002,1,2,3,4,5,6,7,8,1,2,3\n"),
            1,
            "p3.csv: 3 rows over 0.002 s is 1000.0 Hz, not --rate 2000 Hz".into(),
        ),
        (
            "s1.csv",
            format!("{stiff_head}0,1,2,3,4,5,6,7,8,1,{k}\n0.0005,1,2,3,4,5,6,7,8,1,{k}\n0.001,1,2,3,4,5,6,7,8,1,{}\n", k.replace("300", "301")),
            2,
            "s1.csv:4: the stiffness of trial 1 differs from its first row's".into(),
        ),
        (
            "s2.csv",
            format!("{stiff_head}0,1,2,3,4,5,6,7,8,1,{k}\n0.0005,1,2,3,4,5,6,7,8,2,{k}\n0.001,1,2,3,4,5,6,7,8,1,{k}\n"),
            2,
            "s2.csv:4: trial 1 appears again after other rows".into(),
        ),
        (
            "s3.csv",
            format!("{stiff_head}0,1,2,3,4,5,6,7,8,1.5,{k}\n"),
            2,
            "s3.csv:2: trial '1.5' is not a whole number >= 0".into(),
        ),
    ];
    // A pushes file good enough to reach the stiffness file (too short to fit is fine:
    // rows are checked as they are read, the fit comes after).
    let mut pushes_ok = String::from(pushes_head);
    for n in 0..6000 {
        pushes_ok.push_str(&format!("{},1,2,3,4,5,6,7,8,1,2,3\n", n as f64 / 2000.0));
    }
    std::fs::write(path("pushes.csv"), &pushes_ok).unwrap();
    for (name, content, slot, expected) in &cases {
        std::fs::write(path(name), content).unwrap();
        let mut files = [path("mvc.csv"), path("pushes.csv"), path("s_unused.csv")];
        files[*slot] = path(name);
        let f: Vec<String> = files.iter().map(|p| p.display().to_string()).collect();
        let (ok, _, stderr) = calibrate(&[
            "op",
            "--mvc",
            &f[0],
            "--pushes",
            &f[1],
            "--stiffness",
            &f[2],
            "--out",
            path("op.toml").to_str().unwrap(),
        ]);
        assert!(!ok, "{name} was accepted");
        assert!(stderr.contains(expected.as_str()), "{name}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!path("op.toml").exists());
    }

    // Arguments.
    let out = path("op.toml");
    let o = out.to_str().unwrap();
    let mvc = path("mvc.csv");
    let m = mvc.to_str().unwrap();
    let refused = |args: &[&str], expected: &str| {
        let (ok, _, stderr) = calibrate(args);
        assert!(!ok, "{args:?} was accepted");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    };
    refused(&["op", "--out", o], "give either --simulate SEED or all of");
    refused(&["op", "--mvc", m, "--out", o], "--pushes");
    refused(
        &["op", "--simulate", "1", "--mvc", m],
        "cannot be used with",
    );
    refused(&["op", "--write-sessions", "d", "--mvc", m], "--simulate");
    refused(
        &["bad name", "--simulate", "1", "--out", o],
        "operator name 'bad name'",
    );
    refused(
        &["op", "--simulate", "1", "--rate", "500", "--out", o],
        "--rate must be within 900 (excluded)..=100000 Hz (got 500)",
    );
    refused(
        &["op", "--simulate", "1", "--rate", "1000", "--out", o],
        "--simulate generates EMG at 2000 Hz",
    );
    refused(
        &["op", "--simulate", "1", "--ridge=-1", "--out", o],
        "--ridge -1",
    );
    std::fs::write(&out, "keep me").unwrap();
    refused(
        &["op", "--simulate", "1", "--out", o],
        "exists: give --force",
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "keep me");
}
