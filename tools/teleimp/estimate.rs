//! `teleimp estimate`: the stiffness estimator's exact pipeline (crates/emg) run offline on
//! a CSV of raw EMG, so recordings made elsewhere can be inspected with the same code.
//!
//! Input layout: teleimp_replay::EMG, as for emg-acquisition's replay: `#` comment lines,
//! a header line `time_s,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8`, then one row per sample
//! of 9 finite numbers (time in s, strictly increasing, then the 8 channels), at the rate
//! given by --rate. The file is streamed, not held.
//! Output: `time_s`, the 8 envelopes `env1..8`, the 8 activations `p1..8`, `sigma_x/y/z`
//! (N/m) and the 36 entries of K_h row-major `k11..k66`, one row per input sample.
//! The model: the operator file of `--calibration` (written by `teleimp calibrate`: its
//! stiffness model, MVC and rate), or without one the simulated operator's true parameters
//! (`--operator-seed`). The first line printed says which.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use clap::Args;
use nalgebra::SVector;
use teleimp_emg::{Envelope, EstimatorModel, N_EMG};
use teleimp_replay::{Row, Rows};

#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// Raw EMG, CSV: header `time_s,emg1,...,emg8`, then 9 numbers per row.
    #[arg(long)]
    emg: PathBuf,
    /// Sample rate of the file, Hz (above 900: the band-pass reaches 450 Hz).
    #[arg(long)]
    rate: f64,
    /// Where to write the envelopes, activations, sigma and K_h per sample (CSV).
    #[arg(long)]
    out: PathBuf,
    /// Operator file (configs/operator/NAME.toml) whose model, MVC and rate are used.
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Without --calibration: seed of the simulated operator whose true parameters are the
    /// model.
    #[arg(long, default_value_t = 1, conflicts_with = "calibration")]
    operator_seed: u64,
}

pub fn run(a: EstimateArgs) -> Result<(), Box<dyn std::error::Error>> {
    crate::calibrate::EMG_RATE.flag("rate", a.rate)?;
    let simulated = || teleimp_sim::operator::true_estimator_model(a.operator_seed, a.rate);
    let m = EstimatorModel::choose(a.calibration.as_deref(), a.rate, simulated)?;
    let (model, envelope_config, which) = (m.model, m.envelope, m.which);
    println!("model: {which}");
    let total = std::fs::metadata(&a.emg)
        .map(|m| m.len())
        .map_err(|e| format!("{}: {e}", a.emg.display()))?
        .max(1);
    let mut rows = Rows::<N_EMG, _>::open(&a.emg, &teleimp_replay::EMG)?;
    let mut envelope = Envelope::new(envelope_config);
    let out = std::fs::File::create(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let mut out = BufWriter::new(out);
    let names: Vec<String> = (1..=N_EMG)
        .map(|i| format!("env{i}"))
        .chain((1..=N_EMG).map(|i| format!("p{i}")))
        .chain(["sigma_x", "sigma_y", "sigma_z"].map(String::from))
        .chain((1..=6).flat_map(|r| (1..=6).map(move |c| format!("k{r}{c}"))))
        .collect();
    writeln!(out, "time_s,{}", names.join(","))?;
    let mut count = 0u64;
    let mut progress = teleimp_runtime::progress::Progress::new(total as f64, total > 1 << 20);
    while let Some(row) = rows.next() {
        let Row { t, values: raw, .. } = row?;
        let (env, p) = envelope.step(&raw);
        let sigma = model.sigma(&SVector::from(p));
        let k_h = model.k_h(&sigma);
        write!(out, "{t}")?;
        for v in env.iter().chain(&p).chain(sigma.iter()) {
            write!(out, ",{v}")?;
        }
        for r in 0..6 {
            for c in 0..6 {
                write!(out, ",{}", k_h[(r, c)])?;
            }
        }
        writeln!(out)?;
        count += 1;
        if count.is_multiple_of(2000) {
            progress.set(rows.bytes_read() as f64, "estimating");
        }
    }
    out.flush()?;
    progress.finish();
    println!("{count} samples at {} Hz -> {}", a.rate, a.out.display());
    Ok(())
}
