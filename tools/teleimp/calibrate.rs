//! `teleimp calibrate NAME`: an operator's stiffness model (eq. 1-2) from calibration
//! sessions, written as configs/operator/NAME.toml (teleimp_emg::OperatorFile).
//!
//! The sessions are raw EMG run through the estimator's own envelope chain
//! (teleimp_emg::Envelope), either from CSV files or simulated here (`--simulate SEED`,
//! teleimp_sim::operator::CalibrationSession). The first [`WARMUP_S`] of every session is
//! the filters' warm-up and is not used: a session starts at rest.
//!
//! CSV layouts (a header line exactly as below, then one row per sample at --rate, time
//! strictly increasing, every value a finite number):
//! - `--mvc FILE`: `time_s,emg1,...,emg8`, a maximum contraction of every channel (together
//!   or one after the other). MVC_i = the 99th percentile of channel i's envelope.
//! - `--pushes FILE`: `time_s,emg1,...,emg8,fx,fy,fz`, isometric pushes in +-x, +-y, +-z at
//!   several levels, with the bias-free F/T reading in N. T_F = F P^T (P P^T + eps I)^-1
//!   over every sample after warm-up, with (CHOICE) the force passed through the envelope's
//!   5 Hz low-pass, so that both sides of eq. 1 carry the same filter delay, and then both P
//!   and F through a [`FIT_LOWPASS_HZ`] low-pass: the envelope's noise is in the
//!   regressors P, where it biases least squares towards zero; the same linear filter on
//!   both sides keeps F = T_F P exact and removes most of that noise.
//! - `--stiffness FILE`: `time_s,emg1,...,emg8,trial,k11,k12,k13,k21,k22,k23,k31,k32,k33`,
//!   co-contraction trials: `trial` is 1, 2, ... on the rows of a trial (each trial one
//!   contiguous block, its measured 3x3 Cartesian stiffness K_j in N/m on every row of it,
//!   row-major) and 0 between trials (k ignored). V = eigenvectors of the mean K_j (sorted
//!   by decreasing stiffness, right-handed); sigma_j = diag(V^T K_j V); per trial the mean
//!   activation after the trial's first [`TRIAL_SETTLE_S`]; then
//!   [M_sigma sigma_0] = Sigma [Lambda; 1]^+ with lambda_j = Q P_j (at least 6 trials).
//!
//! `--simulate SEED` also evaluates the model on a fresh simulated session against the
//! simulated operator's truth: both models fed the same envelopes of the fresh raw EMG
//! (the calibrated file as the estimator would use it, against the true parameters).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use clap::Args;
use nalgebra::{Matrix3, SVector, Vector3};
use teleimp_dsp::Biquad;
use teleimp_emg::calibration::{
    fit_m_sigma, fit_t_f, force_residual, mvc_from_envelopes, ppt_condition, principal_axes,
    sigma_residual,
};
use teleimp_emg::{
    null_space_projector, Envelope, EnvelopeConfig, FitReport, OperatorFile, StiffnessModel, N_EMG,
};
use teleimp_replay::{Layout, Row, Rows};
use teleimp_sim::operator::{CalibrationSession, EmgGenerator, Operator, SessionKind};

use teleimp_runtime::progress::Progress;

/// The EMG rates `calibrate` and `estimate` take: the band-pass reaches 450 Hz.
pub const EMG_RATE: teleimp_config::Range = teleimp_config::Range::above(900.0, 100_000.0, "Hz");

/// Seconds at the start of every session left to the filters.
pub const WARMUP_S: f64 = 1.0;
/// Seconds at the start of every stiffness trial not averaged (the envelope settling).
pub const TRIAL_SETTLE_S: f64 = 0.5;
/// Cutoff of the low-pass applied to both P and F of the pushes before the T_F fit, Hz.
pub const FIT_LOWPASS_HZ: f64 = 1.0;
/// sigma_min and k_rot of the written model (CHOICE, the paper's 20 Nm/rad).
const SIGMA_MIN: f64 = 50.0;
const K_ROT: f64 = 20.0;
/// The fresh session of `--simulate SEED` uses seed SEED + this.
const HELD_OUT_SEED: u64 = 1_000_000;

/// The sessions' CSV layouts (read by teleimp_replay's validating reader).
const MVC: Layout = teleimp_replay::EMG;
const PUSHES: Layout = Layout {
    stream: "calibration pushes",
    columns: &[
        "emg1", "emg2", "emg3", "emg4", "emg5", "emg6", "emg7", "emg8", "fx", "fy", "fz",
    ],
    limits: {
        use teleimp_replay::limits::{EMG_V as E, FORCE_N as F};
        &[E, E, E, E, E, E, E, E, F, F, F]
    },
};
const STIFFNESS: Layout = Layout {
    stream: "calibration stiffness trials",
    columns: &[
        "emg1", "emg2", "emg3", "emg4", "emg5", "emg6", "emg7", "emg8", "trial", "k11", "k12",
        "k13", "k21", "k22", "k23", "k31", "k32", "k33",
    ],
    limits: {
        use teleimp_replay::limits::{COUNT as C, EMG_V as E, STIFFNESS_N_PER_M as K};
        &[E, E, E, E, E, E, E, E, C, K, K, K, K, K, K, K, K, K]
    },
};

#[derive(Args, Debug)]
#[command(
    after_long_help = "CSV layouts (header line exactly as shown, one row per sample):\n  \
    --mvc:       time_s,emg1,...,emg8\n  \
    --pushes:    time_s,emg1,...,emg8,fx,fy,fz            (bias-free F/T, N)\n  \
    --stiffness: time_s,emg1,...,emg8,trial,k11,k12,k13,k21,k22,k23,k31,k32,k33\n               \
    (trial 1, 2, ... on the rows of each trial, 0 between trials; k row-major, N/m,\n               \
    the trial's measured stiffness on each of its rows)\n\
    Every session starts at rest: its first second is the filters' warm-up.\n\
    Each stiffness trial is averaged after its first 0.5 s; at least 6 trials."
)]
pub struct CalibrateArgs {
    /// Operator name (letters, digits, '_' and '-'): the file's name and its `name` key.
    name: String,
    /// Where to write the operator file [default: configs/operator/NAME.toml].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Sample rate of the raw EMG, Hz (the simulated sessions run at 2000).
    #[arg(long, default_value_t = 2000.0)]
    rate: f64,
    /// Ridge eps of the T_F fit: T_F = F P^T (P P^T + eps I)^-1.
    #[arg(long, default_value_t = 1e-6)]
    ridge: f64,
    /// Run simulated sessions of the simulated operator SEED instead of reading CSV files.
    #[arg(long, conflicts_with_all = ["mvc", "pushes", "stiffness"])]
    simulate: Option<u64>,
    /// With --simulate: also write the sessions as DIR/{mvc,pushes,stiffness}.csv.
    #[arg(long, requires = "simulate", value_name = "DIR")]
    write_sessions: Option<PathBuf>,
    /// Maximum-contraction session (CSV, see below).
    #[arg(long, requires_all = ["pushes", "stiffness"])]
    mvc: Option<PathBuf>,
    /// Isometric pushes with F/T readings (CSV).
    #[arg(long, requires_all = ["mvc", "stiffness"])]
    pushes: Option<PathBuf>,
    /// Co-contraction trials with measured stiffness (CSV).
    #[arg(long, requires_all = ["mvc", "pushes"])]
    stiffness: Option<PathBuf>,
    /// Overwrite the operator file if it exists.
    #[arg(long)]
    force: bool,
}

/// What the rows of one session feed: the envelope chain after warm-up, and per kind the
/// samples of its fit.
struct Session {
    kind: SessionKind,
    envelope: Envelope,
    force_lp: [Biquad; 3],
    fit_lp_p: [Biquad; N_EMG],
    fit_lp_f: [Biquad; 3],
    t_first: Option<f64>,
    rows: u64,
    t_last: f64,
    /// Mvc: the envelopes.
    envelopes: Vec<[f64; N_EMG]>,
    /// Pushes: (P, F), both low-passed for the fit.
    pushes: Vec<(SVector<f64, N_EMG>, Vector3<f64>)>,
    /// Stiffness: the finished trials (sum of P, samples, K) and the one under way.
    trials: Vec<Trial>,
}

struct Trial {
    id: u32,
    t_start: f64,
    k: Matrix3<f64>,
    p_sum: SVector<f64, N_EMG>,
    n: u64,
}

impl Session {
    fn new(kind: SessionKind, config: EnvelopeConfig) -> Self {
        let lp = Biquad::butterworth_lowpass(config.envelope_hz, config.rate_hz);
        let fit_lp = Biquad::butterworth_lowpass(FIT_LOWPASS_HZ, config.rate_hz);
        Self {
            kind,
            envelope: Envelope::new(config),
            force_lp: [lp; 3],
            fit_lp_p: [fit_lp; N_EMG],
            fit_lp_f: [fit_lp; 3],
            t_first: None,
            rows: 0,
            t_last: f64::NEG_INFINITY,
            envelopes: vec![],
            pushes: vec![],
            trials: vec![],
        }
    }

    /// One sample; `force` for pushes, `trial` and `k` for stiffness trials.
    fn row(
        &mut self,
        t: f64,
        raw: &[f64; N_EMG],
        force: &Vector3<f64>,
        trial: u32,
        k: &Matrix3<f64>,
    ) -> Result<(), String> {
        let t0 = *self.t_first.get_or_insert(t);
        self.rows += 1;
        self.t_last = t;
        let (env, p) = self.envelope.step(raw);
        let f = Vector3::from_fn(|i, _| self.fit_lp_f[i].step(self.force_lp[i].step(force[i])));
        let p_fit = SVector::from_fn(|i, _| self.fit_lp_p[i].step(p[i]));
        if self.kind == SessionKind::Stiffness && trial > 0 {
            match self.trials.last_mut() {
                Some(cur) if cur.id == trial => {
                    if cur.k != *k {
                        return Err(format!(
                            "the stiffness of trial {trial} differs from its first row's"
                        ));
                    }
                }
                _ => {
                    if self.trials.iter().any(|tr| tr.id == trial) {
                        return Err(format!(
                            "trial {trial} appears again after other rows (a trial is one block)"
                        ));
                    }
                    self.trials.push(Trial {
                        id: trial,
                        t_start: t,
                        k: *k,
                        p_sum: SVector::zeros(),
                        n: 0,
                    });
                }
            }
        }
        if t - t0 < WARMUP_S {
            return Ok(());
        }
        let p = SVector::from(p);
        match self.kind {
            SessionKind::Mvc => self.envelopes.push(env),
            SessionKind::Pushes => self.pushes.push((p_fit, f)),
            SessionKind::Stiffness => {
                if let Some(cur) = self.trials.last_mut().filter(|c| c.id == trial) {
                    if t - cur.t_start >= TRIAL_SETTLE_S {
                        cur.p_sum += p;
                        cur.n += 1;
                    }
                }
            }
        }
        Ok(())
    }

    /// The session's duration and its rate as read, for the check against --rate.
    fn check_rate(&self, rate: f64, origin: &str) -> Result<(), String> {
        let Some(t0) = self.t_first.filter(|_| self.rows > 1) else {
            return Err(format!("{origin}: no data rows"));
        };
        let measured = (self.rows - 1) as f64 / (self.t_last - t0);
        if (measured - rate).abs() > 0.02 * rate {
            return Err(format!(
                "{origin}: {} rows over {:.3} s is {measured:.1} Hz, not --rate {rate} Hz",
                self.rows,
                self.t_last - t0
            ));
        }
        if self.t_last - t0 <= WARMUP_S {
            return Err(format!(
                "{origin}: {:.3} s of data, not more than the {WARMUP_S} s warm-up",
                self.t_last - t0
            ));
        }
        Ok(())
    }
}

/// Reads one CSV session into `session`, validating every row (messages file:line: reason).
fn read_csv(
    path: &Path,
    session: &mut Session,
    rate: f64,
    progress: &mut Progress,
) -> Result<(), String> {
    match session.kind {
        SessionKind::Mvc => read_rows::<N_EMG>(path, &MVC, session, progress)?,
        SessionKind::Pushes => read_rows::<{ N_EMG + 3 }>(path, &PUSHES, session, progress)?,
        SessionKind::Stiffness => read_rows::<{ N_EMG + 10 }>(path, &STIFFNESS, session, progress)?,
    }
    session.check_rate(rate, &path.display().to_string())
}

/// The rows of a session's file of `N` columns after time_s, into `session`.
fn read_rows<const N: usize>(
    path: &Path,
    layout: &Layout,
    session: &mut Session,
    progress: &mut Progress,
) -> Result<(), String> {
    let origin = path.display().to_string();
    let label = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut rows = Rows::<N, _>::open(path, layout).map_err(|e| e.to_string())?;
    let mut read = 0;
    while let Some(row) = rows.next() {
        let Row { t, values: v, line } = row.map_err(|e| e.to_string())?;
        progress.advance((rows.bytes_read() - read) as f64, &label);
        read = rows.bytes_read();
        let raw: [f64; N_EMG] = core::array::from_fn(|i| v[i]);
        let (mut force, mut trial, mut k) = (Vector3::zeros(), 0, Matrix3::zeros());
        match session.kind {
            SessionKind::Mvc => {}
            SessionKind::Pushes => force = Vector3::new(v[8], v[9], v[10]),
            SessionKind::Stiffness => {
                let id = v[8];
                if !(id >= 0.0 && id <= u32::MAX as f64 && id.fract() == 0.0) {
                    return Err(format!(
                        "{origin}:{line}: trial '{id}' is not a whole number >= 0"
                    ));
                }
                trial = id as u32;
                k = Matrix3::from_row_slice(&v[9..18]);
            }
        }
        session
            .row(t, &raw, &force, trial, &k)
            .map_err(|e| format!("{origin}:{line}: {e}"))?;
    }
    Ok(())
}

/// The CSV row of a simulated sample in the layout of its session.
fn write_row(
    out: &mut impl Write,
    kind: SessionKind,
    s: &teleimp_sim::operator::SessionSample,
) -> std::io::Result<()> {
    write!(out, "{:.6}", s.t)?;
    for v in s.raw {
        write!(out, ",{v:.6e}")?;
    }
    match kind {
        SessionKind::Mvc => {}
        SessionKind::Pushes => {
            for v in s.force.iter() {
                write!(out, ",{v:.5}")?;
            }
        }
        SessionKind::Stiffness => {
            write!(out, ",{}", s.trial)?;
            for r in 0..3 {
                for c in 0..3 {
                    write!(out, ",{:.4}", s.stiffness[(r, c)])?;
                }
            }
        }
    }
    writeln!(out)
}

fn header(kind: SessionKind) -> String {
    match kind {
        SessionKind::Mvc => MVC.header(),
        SessionKind::Pushes => PUSHES.header(),
        SessionKind::Stiffness => STIFFNESS.header(),
    }
}

fn file_name(kind: SessionKind) -> &'static str {
    match kind {
        SessionKind::Mvc => "mvc.csv",
        SessionKind::Pushes => "pushes.csv",
        SessionKind::Stiffness => "stiffness.csv",
    }
}

/// Runs one simulated session through `session` (and into DIR/<kind>.csv if asked).
fn simulate(
    op: &Operator,
    seed: u64,
    session: &mut Session,
    write_to: Option<&Path>,
    progress: &mut Progress,
) -> Result<(), Box<dyn std::error::Error>> {
    let kind = session.kind;
    let sim = CalibrationSession::new(kind, op, seed);
    let mut out = match write_to {
        Some(dir) => {
            let path = dir.join(file_name(kind));
            let f = File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "{}", header(kind))?;
            Some(w)
        }
        None => None,
    };
    let mut result: Result<(), Box<dyn std::error::Error>> = Ok(());
    let dt = 1.0 / EmgGenerator::RATE_HZ;
    sim.run(op, |s| {
        if result.is_err() {
            return;
        }
        if let Some(w) = out.as_mut() {
            if let Err(e) = write_row(w, kind, s) {
                result = Err(e.into());
            }
        }
        if let Err(e) = session.row(s.t, &s.raw, &s.force, s.trial, &s.stiffness) {
            result = Err(e.into());
        }
        progress.advance(dt, file_name(kind));
    });
    result?;
    if let Some(mut w) = out {
        w.flush()?;
    }
    Ok(())
}

/// The fitted model and its residuals.
struct Fit {
    model: StiffnessModel,
    mvc: [f64; N_EMG],
    report: FitReport,
    rms_force_n: f64,
    rms_sigma: f64,
}

fn fit(
    mvc: [f64; N_EMG],
    pushes: &Session,
    stiffness: &Session,
    ridge: f64,
    origins: [&str; 2],
) -> Result<Fit, String> {
    let t_f = fit_t_f(&pushes.pushes, ridge).map_err(|e| format!("{}: {e}", origins[0]))?;
    let q = null_space_projector(&t_f);
    let (e_f, rms_f) = force_residual(&t_f, &pushes.pushes);
    let measured: Vec<Matrix3<f64>> = stiffness.trials.iter().map(|t| t.k).collect();
    if let Some(tr) = stiffness.trials.iter().find(|t| t.n == 0) {
        return Err(format!(
            "{}: trial {} has no samples after the warm-up and its first {TRIAL_SETTLE_S} s",
            origins[1], tr.id
        ));
    }
    let (v, sigmas) = principal_axes(&measured).map_err(|e| format!("{}: {e}", origins[1]))?;
    let trials: Vec<_> = stiffness
        .trials
        .iter()
        .zip(&sigmas)
        .map(|(t, s)| (q * (t.p_sum / t.n as f64), *s))
        .collect();
    let (m_sigma, sigma_0) = fit_m_sigma(&trials).map_err(|e| format!("{}: {e}", origins[1]))?;
    let (e_s, rms_s) = sigma_residual(&m_sigma, &sigma_0, &trials);
    Ok(Fit {
        model: StiffnessModel {
            t_f,
            q,
            m_sigma,
            sigma_0,
            v,
            sigma_min: SIGMA_MIN,
            k_rot: K_ROT,
        },
        mvc,
        report: FitReport {
            sessions: vec![],
            force_samples: pushes.pushes.len() as u64,
            force_rms_n: e_f,
            force_rms_percent: 100.0 * e_f / rms_f,
            ppt_condition: ppt_condition(&pushes.pushes),
            stiffness_trials: trials.len() as u64,
            sigma_rms_n_per_m: e_s,
            sigma_rms_percent: 100.0 * e_s / rms_s,
            held_out_force_percent: None,
            held_out_sigma_percent: None,
        },
        rms_force_n: rms_f,
        rms_sigma: rms_s,
    })
}

/// Errors of the fitted model and of the chain itself on fresh sessions, % RMS:
/// (fit vs truth on the same envelopes: force, sigma; truth on the envelopes vs truth on
/// the true activations: force, sigma). sigma is compared on the fitted axes:
/// diag(V_fit^T K_true V_fit).
fn held_out(op: &Operator, seed: u64, fit: &Fit, progress: &mut Progress) -> [f64; 4] {
    let mut sums = [0.0; 6];
    for kind in [SessionKind::Pushes, SessionKind::Stiffness] {
        let sim = CalibrationSession::new(kind, op, seed);
        let mut envelope = Envelope::new(EnvelopeConfig::default());
        let on_fit_axes = |sigma: &Vector3<f64>| {
            let k = op.model.v * Matrix3::from_diagonal(sigma) * op.model.v.transpose();
            (fit.model.v.transpose() * k * fit.model.v).diagonal()
        };
        sim.run(op, |s| {
            let (env, _) = envelope.step(&s.raw);
            progress.advance(1.0 / EmgGenerator::RATE_HZ, "held-out session");
            if s.t < WARMUP_S {
                return;
            }
            let p_fit = SVector::from_fn(|i, _| env[i] / fit.mvc[i]);
            let p_true = SVector::from_fn(|i, _| env[i] / op.mvc[i]);
            let f_true = op.model.force(&p_true);
            let s_true = on_fit_axes(&op.model.sigma(&p_true));
            sums[0] += (fit.model.force(&p_fit) - f_true).norm_squared();
            sums[1] += f_true.norm_squared();
            sums[2] += (fit.model.sigma(&p_fit) - s_true).norm_squared();
            sums[3] += s_true.norm_squared();
            sums[4] += (f_true - op.model.force(&s.activation)).norm_squared();
            sums[5] += (s_true - on_fit_axes(&op.model.sigma(&s.activation))).norm_squared();
        });
    }
    let pct = |e: f64, n: f64| 100.0 * (e / n).sqrt();
    [
        pct(sums[0], sums[1]),
        pct(sums[2], sums[3]),
        pct(sums[4], sums[1]),
        pct(sums[5], sums[3]),
    ]
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// The three sessions as read, the fit, and for simulated sessions the held-out errors.
struct Calibration {
    sessions: [Session; 3],
    fit: Fit,
    held_out: Option<(u64, [f64; 4])>,
}

fn envelope_config(rate_hz: f64, mvc: [f64; N_EMG]) -> EnvelopeConfig {
    EnvelopeConfig {
        rate_hz,
        mvc,
        ..Default::default()
    }
}

/// Simulated sessions of operator `seed` (written to `dir` if given), the fit, and its
/// errors on fresh sessions.
fn from_simulation(
    seed: u64,
    ridge: f64,
    dir: Option<&Path>,
) -> Result<Calibration, Box<dyn std::error::Error>> {
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let op = Operator::new(seed);
    let rate = EmgGenerator::RATE_HZ;
    let duration = |kinds: &[SessionKind], seed| {
        kinds
            .iter()
            .map(|&k| CalibrationSession::new(k, &op, seed).duration_s())
            .sum::<f64>()
    };
    let evaluated = [SessionKind::Pushes, SessionKind::Stiffness];
    let total = duration(&[SessionKind::Mvc], seed)
        + duration(&evaluated, seed)
        + duration(&evaluated, seed + HELD_OUT_SEED);
    let mut progress = Progress::new(total, true);
    let mut mvc_session = Session::new(SessionKind::Mvc, envelope_config(rate, [1.0; N_EMG]));
    simulate(&op, seed, &mut mvc_session, dir, &mut progress)?;
    let mvc = mvc_from_envelopes(&mvc_session.envelopes)?;
    let mut pushes = Session::new(SessionKind::Pushes, envelope_config(rate, mvc));
    simulate(&op, seed, &mut pushes, dir, &mut progress)?;
    let mut stiffness = Session::new(SessionKind::Stiffness, envelope_config(rate, mvc));
    simulate(&op, seed, &mut stiffness, dir, &mut progress)?;
    let origin = format!("simulated operator {seed}");
    let mut fitted = fit(mvc, &pushes, &stiffness, ridge, [&origin, &origin])?;
    let errors = held_out(&op, seed + HELD_OUT_SEED, &fitted, &mut progress);
    progress.finish();
    fitted.report.held_out_force_percent = Some(errors[0]);
    fitted.report.held_out_sigma_percent = Some(errors[1]);
    fitted.report.sessions = vec![format!(
        "simulated operator {seed}: mvc, pushes, stiffness (teleimp_sim CalibrationSession)"
    )];
    Ok(Calibration {
        sessions: [mvc_session, pushes, stiffness],
        fit: fitted,
        held_out: Some((seed + HELD_OUT_SEED, errors)),
    })
}

/// The sessions of the CSV files `[mvc, pushes, stiffness]` at `rate`, and the fit.
fn from_csv(files: [&Path; 3], rate: f64, ridge: f64) -> Result<Calibration, String> {
    let total: f64 = files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len() as f64).unwrap_or(0.0))
        .sum();
    let mut progress = Progress::new(total, total > 4e6);
    let read = |progress: &mut Progress| {
        let mut mvc_session = Session::new(SessionKind::Mvc, envelope_config(rate, [1.0; N_EMG]));
        read_csv(files[0], &mut mvc_session, rate, progress)?;
        let mvc = mvc_from_envelopes(&mvc_session.envelopes)
            .map_err(|e| format!("{}: {e}", files[0].display()))?;
        let mut pushes = Session::new(SessionKind::Pushes, envelope_config(rate, mvc));
        read_csv(files[1], &mut pushes, rate, progress)?;
        let mut stiffness = Session::new(SessionKind::Stiffness, envelope_config(rate, mvc));
        read_csv(files[2], &mut stiffness, rate, progress)?;
        Ok::<_, String>((mvc, [mvc_session, pushes, stiffness]))
    };
    let result = read(&mut progress);
    progress.finish();
    let (mvc, sessions) = result?;
    let names = files.map(|f| f.display().to_string());
    let mut fitted = fit(
        mvc,
        &sessions[1],
        &sessions[2],
        ridge,
        [&names[1], &names[2]],
    )?;
    fitted.report.sessions = names.to_vec();
    Ok(Calibration {
        sessions,
        fit: fitted,
        held_out: None,
    })
}

pub fn run(a: CalibrateArgs) -> Result<(), Box<dyn std::error::Error>> {
    if !valid_name(&a.name) {
        return Err(format!(
            "operator name '{}': use letters, digits, '_' and '-' only",
            a.name
        )
        .into());
    }
    EMG_RATE.flag("rate", a.rate)?;
    if !(a.ridge >= 0.0 && a.ridge.is_finite()) {
        return Err(format!("--ridge {}: must be finite and >= 0", a.ridge).into());
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("configs/operator/{}.toml", a.name)));
    if out.exists() && !a.force {
        return Err(format!(
            "{} exists: give --force to overwrite it, or another --out",
            out.display()
        )
        .into());
    }
    let calibration = match (a.simulate, &a.mvc, &a.pushes, &a.stiffness) {
        (Some(seed), ..) => {
            if a.rate != EmgGenerator::RATE_HZ {
                return Err(format!(
                    "--simulate generates EMG at {} Hz: --rate must be that or absent",
                    EmgGenerator::RATE_HZ
                )
                .into());
            }
            from_simulation(seed, a.ridge, a.write_sessions.as_deref())?
        }
        (None, Some(mvc), Some(pushes), Some(stiffness)) => {
            from_csv([mvc, pushes, stiffness], a.rate, a.ridge)?
        }
        _ => return Err(
            "give either --simulate SEED or all of --mvc FILE, --pushes FILE and --stiffness FILE"
                .into(),
        ),
    };
    print_report(&a, &calibration);
    write(&a, &out, &calibration.fit)
}

fn print_report(a: &CalibrateArgs, c: &Calibration) {
    let (sessions, fit) = (&c.sessions, &c.fit);
    let r = &fit.report;
    println!("operator '{}': sessions {}", a.name, r.sessions.join(", "));
    let span = |s: &Session| s.t_last - s.t_first.unwrap_or(s.t_last);
    println!(
        "  {:.1} s maximum contraction, {:.1} s pushes, {:.1} s co-contraction trials at {} Hz \
         (first {WARMUP_S} s of each is warm-up)",
        span(&sessions[0]),
        span(&sessions[1]),
        span(&sessions[2]),
        a.rate
    );
    let mvc: Vec<String> = fit.mvc.iter().map(|m| format!("{m:.4}")).collect();
    println!("  MVC (envelope units): {}", mvc.join(" "));
    println!(
        "  T_F fit: {} samples, RMS residual {:.3} N = {:.2} % of the RMS force {:.2} N; cond(P \
         P^T) = {:.3e} (ridge {:e})",
        r.force_samples,
        r.force_rms_n,
        r.force_rms_percent,
        fit.rms_force_n,
        r.ppt_condition,
        a.ridge
    );
    println!(
        "  sigma fit: {} trials, RMS residual {:.2} N/m = {:.2} % of the RMS sigma {:.1} N/m",
        r.stiffness_trials, r.sigma_rms_n_per_m, r.sigma_rms_percent, fit.rms_sigma
    );
    if let Some((seed, e)) = c.held_out {
        println!(
            "  held-out (fresh simulated session, seed {seed}), model vs the operator's truth \
             on the same envelopes: force {:.2} % RMS, sigma {:.2} % RMS",
            e[0], e[1]
        );
        println!(
            "  for scale, the envelope chain itself (truth on the envelopes vs on the true \
             activations): force {:.2} % RMS, sigma {:.2} % RMS",
            e[2], e[3]
        );
    }
}

fn write(a: &CalibrateArgs, out: &Path, fit: &Fit) -> Result<(), Box<dyn std::error::Error>> {
    let file = OperatorFile::new(
        &a.name,
        &fit.model,
        &envelope_config(a.rate, fit.mvc),
        a.ridge,
        fit.report.clone(),
    );
    file.validate()
        .map_err(|(key, reason)| format!("the fitted model is unusable: {key}: {reason}"))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(out, file.to_toml()?).map_err(|e| format!("{}: {e}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}
