//! `teleimp estimate`: the estimator's pipeline offline, on a CSV written from the
//! simulated operator; the same numbers as the in-process pipeline; bad rows refused with
//! their line number.

use crate::common;

use common::{run_teleimp, TempDir};
use nalgebra::SVector;
use teleimp_emg::{Envelope, EnvelopeConfig, N_EMG};
use teleimp_sim::operator::{EmgGenerator, Operator};

#[test]
fn offline_estimates_equal_the_pipeline_and_bad_rows_are_named() {
    let tmp = TempDir::new(&format!("estimate-{}", std::process::id()));
    let op = Operator::new(1);
    let mut gen = EmgGenerator::new(3);
    let mut csv = String::from("time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n");
    let mut raws = vec![];
    for k in 0..4000 {
        let (c, f) = Operator::script(3.0 + k as f64 / 2000.0);
        let raw = gen.sample(&op.activations(c, f), &op.mvc);
        let cols: Vec<String> = raw.iter().map(|v| format!("{v:e}")).collect();
        csv.push_str(&format!("{},{}\n", k as f64 / 2000.0, cols.join(",")));
        raws.push(raw.map(|v| format!("{v:e}").parse::<f64>().unwrap()));
    }
    let input = tmp.0.join("emg.csv");
    let output = tmp.0.join("out.csv");
    std::fs::write(&input, &csv).unwrap();
    let out = run_teleimp(&[
        "estimate",
        "--emg",
        input.to_str().unwrap(),
        "--rate",
        "2000",
        "--out",
        output.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&output).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 4000);
    assert_eq!(rows[0].len(), 1 + 2 * N_EMG + 3 + 36);
    // The same pipeline in process gives the same sigma.
    let mut env = Envelope::new(EnvelopeConfig {
        mvc: op.mvc,
        ..Default::default()
    });
    for (k, raw) in raws.iter().enumerate() {
        let (_, p) = env.step(raw);
        if k % 500 == 499 {
            let sigma = op.model.sigma(&SVector::from(p));
            for a in 0..3 {
                let got = rows[k][1 + 2 * N_EMG + a];
                assert!(
                    (got - sigma[a]).abs() <= 1e-9 * sigma[a].abs(),
                    "row {k}: {got} vs {}",
                    sigma[a]
                );
            }
        }
    }
    // A bad row: refused with its line number, nothing panics.
    let bad = tmp.0.join("bad.csv");
    std::fs::write(&bad, "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n0,1,2,3,4,5,6,7,8\n0.1,1,2,oops,4,5,6,7,8\n").unwrap();
    let out = run_teleimp(&[
        "estimate",
        "--emg",
        bad.to_str().unwrap(),
        "--rate",
        "2000",
        "--out",
        output.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.csv:3: column 4 (emg3): 'oops' is not a number"),
        "{err}"
    );
    let out = run_teleimp(&[
        "estimate",
        "--emg",
        bad.to_str().unwrap(),
        "--rate",
        "500",
        "--out",
        output.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("--rate must be within 900 (excluded)..=100000 Hz (got 500)"));
}

#[test]
fn absurd_operator_files_and_values_are_refused_by_name() {
    let tmp = TempDir::new(&format!("estimate-bounds-{}", std::process::id()));
    let emg = tmp.0.join("emg.csv");
    std::fs::write(
        &emg,
        "time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n0,0,0,0,0,0,0,0,0\n0.0005,0,0,0,1e308,0,0,0,0\n",
    )
    .unwrap();
    let out = tmp.0.join("out.csv");
    let estimate = |calibration: Option<&std::path::Path>| {
        let mut args = vec![
            "estimate",
            "--emg",
            emg.to_str().unwrap(),
            "--rate",
            "2000",
            "--out",
            out.to_str().unwrap(),
        ];
        if let Some(c) = calibration {
            args.extend(["--calibration", c.to_str().unwrap()]);
        }
        let o = run_teleimp(&args);
        assert_eq!(o.status.code(), Some(1));
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(!err.contains("panicked"), "{err}");
        err
    };
    // A 1 GiB sparse operator file: refused by its size, unread.
    let huge = tmp.0.join("huge.toml");
    std::fs::File::create(&huge)
        .unwrap()
        .set_len(1 << 30)
        .unwrap();
    let err = estimate(Some(&huge));
    assert!(
        err.contains(&format!(
            "{}: the file holds 1073741824 bytes (1.0 GiB): an operator file may hold at most \
             1048576 bytes (1.0 MiB); refused unread",
            huge.display()
        )),
        "{err}"
    );
    // sigma_0 = 1e308 N/m: finite, but not a stiffness; named with its line.
    let shipped = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/operator/sim_operator_1.toml"
    ))
    .unwrap();
    let line = 1 + shipped[..shipped.find("sigma_0 = [").unwrap()]
        .matches('\n')
        .count();
    let absurd = tmp.0.join("absurd.toml");
    std::fs::write(
        &absurd,
        shipped
            .replace("sigma_0 = [", "sigma_0 = [1e308, ")
            .replacen(", 201.4560211123715", "", 1),
    )
    .unwrap();
    let err = estimate(Some(&absurd));
    assert!(
        err.contains(&format!(
            "{}:{line}: key 'sigma_0[0]': 1e308 N/m is outside the physical range -10000..=10000",
            absurd.display()
        )),
        "{err}"
    );
    // An EMG value of 1e308 V: named with its file, line, column and value.
    let err = estimate(None);
    assert!(
        err.contains(&format!(
            "{}:3: column 5 (emg4): 1e308 V is outside the physical range -10..=10 V",
            emg.display()
        )),
        "{err}"
    );
}
