//! The operator calibration file (configs/operator/NAME.toml), written by `teleimp
//! calibrate` and read by `teleimp estimate` and stiffness-estimator.
//!
//! Matrices are nested arrays, one inner array per row (row-major): `t_f` 3x8, `n_f` 8x5,
//! `q` 5x8, `m_sigma` 3x5, `v` 3x3 whose COLUMNS are the principal stiffness axes. The
//! top-level keys come first, then the `[fit]` table with the residuals of the fit.
//! [`EstimatorModel::from_file`] reads a file (refused unread above [`OPERATOR_FILE_CAP`]),
//! parses it with teleimp_config's file:line messages, and [`OperatorFile::validate`]
//! checks every value against its physical range ([`limits`]) and the matrices' consistency,
//! naming the key (and line) of the first one it refuses.

use nalgebra::{Matrix3, SMatrix, Vector3};
use serde::{Deserialize, Deserializer, Serialize};
use teleimp_config::ConfigError;

use crate::{EnvelopeConfig, StiffnessModel, N_EMG};

/// The largest operator file read: 1 MiB. `teleimp calibrate` writes some 4 kB
/// (configs/operator/sim_operator_1.toml is 3.7 kB: five small matrices, a few numbers and
/// the list of sessions); anything near the cap is not an operator file, and is refused
/// unread ([`teleimp_config::read_text`]).
pub const OPERATOR_FILE_CAP: teleimp_config::SizeCap = teleimp_config::SizeCap {
    bytes: 1 << 20,
    what: "an operator file",
};

/// The physical ranges of an operator file's values: a human operator's arm, as EMG,
/// force and stiffness, driving a KUKA LWR 4+. Generous (well beyond any real operator's
/// calibration) but physical, so that a value such as sigma_0 = 1e308 N/m is refused by
/// name before it reaches the estimator and the robot.
pub mod limits {
    /// |t_f| entries, N per unit activation: 10 kN, the bound replay puts on a measured
    /// force (a human arm pushes with some hundreds of N).
    pub const T_F_N: f64 = 1e4;
    /// Translational stiffness, N/m: |sigma_0|, sigma_min and |m_sigma| entries (N/m per
    /// unit of Q P, whose components stay within a few units): 10 kN/m. A human arm
    /// reaches some 2-4 kN/m at full co-contraction; the LWR 4+ renders at most 5 kN/m.
    pub const STIFFNESS_N_PER_M: f64 = 1e4;
    /// k_rot, Nm/rad: 1 kNm/rad (the LWR 4+ renders at most 300 Nm/rad, a human wrist some
    /// tens).
    pub const K_ROT_NM_PER_RAD: f64 = 1e3;
    /// mvc, the envelope of EMG in volts at the electrode: 10 V, the bound replay puts on
    /// raw EMG (surface EMG is of the order of millivolts).
    pub const MVC_V: f64 = 10.0;
    /// ridge_eps, in units of P P^T (a sum of squared activations over the pushes, 1e4 to
    /// 1e6 for real sessions): 1e3 at most, beyond which the ridge, not the data, makes T_F.
    pub const RIDGE_EPS: f64 = 1e3;
    /// Entries of n_f, q and v, components of unit vectors: 1 (plus the consistency
    /// tolerance).
    pub const UNIT: f64 = 1.0 + super::CONSISTENCY_TOL;
    /// fit residuals: force_rms_n, N (the force bound).
    pub const FORCE_RMS_N: f64 = T_F_N;
    /// fit residuals: sigma_rms_n_per_m, N/m (the stiffness bound).
    pub const SIGMA_RMS_N_PER_M: f64 = STIFFNESS_N_PER_M;
    /// fit residuals in % of the signal: 1000 % (a fit ten times worse than predicting zero
    /// is no fit).
    pub const PERCENT: f64 = 1e3;
    /// name: at most 128 characters (the file's stem by convention), no control characters.
    pub const NAME_CHARS: usize = 128;
    /// fit.sessions: at most 64 entries (calibrate writes 3 file names or one line), each
    /// at most 4096 characters (a path), no control characters.
    pub const SESSIONS: usize = 64;
    pub const SESSION_CHARS: usize = 4096;
    /// fit.stiffness_trials: at least 6, the fewest the M_sigma, sigma_0 fit takes.
    pub const MIN_STIFFNESS_TRIALS: u64 = 6;
}

/// Tolerance of the consistency checks (orthonormality, Q = N_F^T, T_F Q^T = 0): loose
/// enough for a hand-edited file with a few digits less, tight enough for a wrong one.
pub const CONSISTENCY_TOL: f64 = 1e-6;

/// One operator's calibrated model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorFile {
    /// The operator's name (the file's stem by convention).
    pub name: String,
    /// Sample rate of the raw EMG the envelope chain ran at, Hz.
    pub rate_hz: f64,
    /// Ridge eps of the T_F fit.
    pub ridge_eps: f64,
    /// Maximum voluntary contraction of each channel, envelope units.
    #[serde(deserialize_with = "exact")]
    pub mvc: [f64; N_EMG],
    /// F = T_F P (eq. 1), N per unit activation.
    #[serde(deserialize_with = "exact_rows")]
    pub t_f: [[f64; N_EMG]; 3],
    /// Orthonormal basis of ker T_F (columns).
    #[serde(deserialize_with = "exact_rows")]
    pub n_f: [[f64; 5]; N_EMG],
    /// Q = N_F^T.
    #[serde(deserialize_with = "exact_rows")]
    pub q: [[f64; N_EMG]; 5],
    /// sigma - sigma_0 = M_sigma Q P (eq. 2), N/m.
    #[serde(deserialize_with = "exact_rows")]
    pub m_sigma: [[f64; 5]; 3],
    /// N/m.
    #[serde(deserialize_with = "exact")]
    pub sigma_0: [f64; 3],
    /// Principal stiffness axes at the reference posture: the columns.
    #[serde(deserialize_with = "exact_rows")]
    pub v: [[f64; 3]; 3],
    /// sigma_i >= sigma_min, N/m.
    pub sigma_min: f64,
    /// Rotational stiffness, Nm/rad.
    pub k_rot: f64,
    pub fit: FitReport,
}

/// How the model was fitted: the sessions and the residuals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitReport {
    /// The sessions used (file names, or the simulated operator).
    pub sessions: Vec<String>,
    /// Push samples in the T_F fit.
    pub force_samples: u64,
    /// RMS of |F - T_F P|, N, and as % of the RMS of |F|.
    pub force_rms_n: f64,
    pub force_rms_percent: f64,
    /// Condition number of P P^T.
    pub ppt_condition: f64,
    /// Co-contraction trials in the M_sigma, sigma_0 fit.
    pub stiffness_trials: u64,
    /// RMS of |sigma - M_sigma lambda - sigma_0|, N/m, and as % of the RMS of |sigma|.
    pub sigma_rms_n_per_m: f64,
    pub sigma_rms_percent: f64,
    /// Simulated sessions only: the model against the simulated operator's truth on a
    /// fresh session, % RMS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_force_percent: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_sigma_percent: Option<f64>,
}

/// A list of exactly N numbers (a fixed-size array would silently drop extra ones).
fn exact<'de, D: Deserializer<'de>, const N: usize>(d: D) -> Result<[f64; N], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    let n = v.len();
    v.try_into()
        .map_err(|_| serde::de::Error::custom(format!("expected {N} numbers, found {n}")))
}

/// R rows of exactly C numbers each.
fn exact_rows<'de, D: Deserializer<'de>, const R: usize, const C: usize>(
    d: D,
) -> Result<[[f64; C]; R], D::Error> {
    let v = Vec::<Vec<f64>>::deserialize(d)?;
    if v.len() != R {
        return Err(serde::de::Error::custom(format!(
            "expected {R} rows of {C} numbers, found {} rows",
            v.len()
        )));
    }
    let mut out = [[0.0; C]; R];
    for (r, row) in v.iter().enumerate() {
        if row.len() != C {
            return Err(serde::de::Error::custom(format!(
                "row {r}: expected {C} numbers, found {}",
                row.len()
            )));
        }
        out[r].copy_from_slice(row);
    }
    Ok(out)
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> [[f64; C]; R] {
    core::array::from_fn(|r| core::array::from_fn(|c| m[(r, c)]))
}

fn matrix<const R: usize, const C: usize>(a: &[[f64; C]; R]) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|r, c| a[r][c])
}

/// (key, reason) of the first non-finite entry of a nested array.
fn finite_rows<const R: usize, const C: usize>(
    key: &str,
    a: &[[f64; C]; R],
) -> Result<(), (String, String)> {
    for (r, row) in a.iter().enumerate() {
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err((
                format!("{key}[{r}][{c}]"),
                format!("{} is not finite", row[c]),
            ));
        }
    }
    Ok(())
}

fn finite_list(key: &str, a: &[f64]) -> Result<(), (String, String)> {
    match a.iter().position(|v| !v.is_finite()) {
        Some(i) => Err((format!("{key}[{i}]"), format!("{} is not finite", a[i]))),
        None => Ok(()),
    }
}

/// (key, reason) when |v| exceeds `max` (in `unit`).
fn within(key: &str, v: f64, max: f64, unit: &str) -> Result<(), (String, String)> {
    if v.abs() <= max {
        return Ok(());
    }
    let (v, max) = (number(v), number(max));
    Err((
        key.to_string(),
        format!("{v} {unit} is outside the physical range -{max}..={max}"),
    ))
}

/// A number for a person: plain where short (`11`, `0.25`), else in exponent form
/// (`1e308`, not 309 digits).
fn number(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-3..1e6).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn within_list(key: &str, a: &[f64], max: f64, unit: &str) -> Result<(), (String, String)> {
    for (i, &v) in a.iter().enumerate() {
        within(&format!("{key}[{i}]"), v, max, unit)?;
    }
    Ok(())
}

fn within_rows<const R: usize, const C: usize>(
    key: &str,
    a: &[[f64; C]; R],
    max: f64,
    unit: &str,
) -> Result<(), (String, String)> {
    for (r, row) in a.iter().enumerate() {
        within_list(&format!("{key}[{r}]"), row, max, unit)?;
    }
    Ok(())
}

/// (key, reason) when `text` is longer than `max` characters or holds a control character
/// (it is printed in messages and start-up lines).
fn text_ok(key: &str, text: &str, max: usize) -> Result<(), (String, String)> {
    let n = text.chars().count();
    if n > max {
        return Err((key.to_string(), format!("{n} characters: at most {max}")));
    }
    if let Some(c) = text.chars().find(|c| c.is_control()) {
        return Err((
            key.to_string(),
            format!("holds the control character {c:?}"),
        ));
    }
    Ok(())
}

/// The model a stiffness estimator runs with, and what it is (for its start-up line).
#[derive(Debug, Clone)]
pub struct EstimatorModel {
    pub model: StiffnessModel,
    pub envelope: EnvelopeConfig,
    pub which: String,
}

impl EstimatorModel {
    /// The model an estimator runs with: the operator file `calibration` if one is given
    /// ([`EstimatorModel::from_file`]), else `fallback()` (the programs' documented
    /// fallback: the simulated operator's true parameters, which this crate does not know).
    pub fn choose(
        calibration: Option<&std::path::Path>,
        rate_hz: f64,
        fallback: impl FnOnce() -> Self,
    ) -> Result<Self, ConfigError> {
        match calibration {
            Some(path) => Self::from_file(path, rate_hz),
            None => Ok(fallback()),
        }
    }

    /// The calibration of the operator file at `path`, read and checked completely before
    /// anything runs, for EMG at `rate_hz` (the rate it was calibrated at).
    /// The file is refused unread above [`OPERATOR_FILE_CAP`]; a refused value is named
    /// with its line.
    pub fn from_file(path: &std::path::Path, rate_hz: f64) -> Result<Self, ConfigError> {
        let text = teleimp_config::read_text(path, OPERATOR_FILE_CAP)?;
        let file: OperatorFile = teleimp_config::parse(&text, path)?;
        let refuse = |key: String, reason: String| {
            teleimp_config::Invalid::new(key, reason).located(path, &text)
        };
        file.validate()
            .map_err(|(key, reason)| refuse(key, reason))?;
        if file.rate_hz != rate_hz {
            let reason = format!(
                "{} Hz, but the EMG comes at {rate_hz} Hz (calibrate at that rate)",
                file.rate_hz
            );
            return Err(refuse("rate_hz".into(), reason));
        }
        Ok(Self {
            model: file.model(),
            envelope: file.envelope_config(),
            which: format!("operator file {} ('{}')", path.display(), file.name),
        })
    }
}

impl OperatorFile {
    /// The file of a fitted model.
    pub fn new(
        name: &str,
        model: &StiffnessModel,
        envelope: &EnvelopeConfig,
        ridge_eps: f64,
        fit: FitReport,
    ) -> Self {
        Self {
            name: name.to_string(),
            rate_hz: envelope.rate_hz,
            ridge_eps,
            mvc: envelope.mvc,
            t_f: rows(&model.t_f),
            n_f: rows(&model.q.transpose()),
            q: rows(&model.q),
            m_sigma: rows(&model.m_sigma),
            sigma_0: model.sigma_0.into(),
            v: rows(&model.v),
            sigma_min: model.sigma_min,
            k_rot: model.k_rot,
            fit,
        }
    }

    /// The stiffness model (eq. 1-2 and K_h).
    pub fn model(&self) -> StiffnessModel {
        StiffnessModel {
            t_f: matrix(&self.t_f),
            q: matrix(&self.q),
            m_sigma: matrix(&self.m_sigma),
            sigma_0: Vector3::from(self.sigma_0),
            v: matrix(&self.v),
            sigma_min: self.sigma_min,
            k_rot: self.k_rot,
        }
    }

    /// The envelope chain the model was calibrated with: its rate and MVC, the default
    /// filters.
    pub fn envelope_config(&self) -> EnvelopeConfig {
        EnvelopeConfig {
            rate_hz: self.rate_hz,
            mvc: self.mvc,
            ..Default::default()
        }
    }

    /// The file's text: a comment saying what it is, then the TOML.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        Ok(format!(
            "# Operator calibration of teleimp (written by `teleimp calibrate`).\n\
             # Matrices row-major, one inner array per row: t_f 3x8, n_f 8x5, q 5x8 (= n_f^T),\n\
             # m_sigma 3x5; v 3x3 with the principal stiffness axes as its COLUMNS.\n\
             # F = t_f P, sigma = m_sigma q P + sigma_0 (eq. 1-2), P = envelope / mvc.\n\n{}",
            toml::to_string(self)?
        ))
    }

    /// Checks every value, each against its physical range ([`limits`]); the error is
    /// (key, reason) of the first refused one.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let bad = |key: &str, reason: String| Err((key.to_string(), reason));
        if self.name.trim().is_empty() {
            return bad("name", "must not be empty".into());
        }
        text_ok("name", &self.name, limits::NAME_CHARS)?;
        for (key, v) in [
            ("rate_hz", self.rate_hz),
            ("ridge_eps", self.ridge_eps),
            ("sigma_min", self.sigma_min),
            ("k_rot", self.k_rot),
        ] {
            if !v.is_finite() {
                return bad(key, format!("{v} is not finite"));
            }
        }
        finite_list("mvc", &self.mvc)?;
        finite_rows("t_f", &self.t_f)?;
        finite_rows("n_f", &self.n_f)?;
        finite_rows("q", &self.q)?;
        finite_rows("m_sigma", &self.m_sigma)?;
        finite_list("sigma_0", &self.sigma_0)?;
        finite_rows("v", &self.v)?;
        use limits::*;
        within_list("mvc", &self.mvc, MVC_V, "V")?;
        within_rows("t_f", &self.t_f, T_F_N, "N per unit activation")?;
        within_rows("n_f", &self.n_f, UNIT, "(a unit vector's component)")?;
        within_rows("q", &self.q, UNIT, "(a unit vector's component)")?;
        within_rows("m_sigma", &self.m_sigma, STIFFNESS_N_PER_M, "N/m")?;
        within_list("sigma_0", &self.sigma_0, STIFFNESS_N_PER_M, "N/m")?;
        within_rows("v", &self.v, UNIT, "(a unit vector's component)")?;
        if !(self.rate_hz > 900.0 && self.rate_hz <= 100_000.0) {
            return bad(
                "rate_hz",
                format!(
                    "{} Hz: must be within 900..=100000 (the band-pass reaches 450 Hz)",
                    self.rate_hz
                ),
            );
        }
        if self.ridge_eps < 0.0 {
            return bad("ridge_eps", format!("{} must be >= 0", self.ridge_eps));
        }
        if self.ridge_eps > RIDGE_EPS {
            return bad(
                "ridge_eps",
                format!(
                    "{} is above {}: the ridge, not the pushes, would make t_f",
                    number(self.ridge_eps),
                    number(RIDGE_EPS)
                ),
            );
        }
        if let Some(i) = self.mvc.iter().position(|&m| m <= 0.0) {
            return Err((format!("mvc[{i}]"), format!("{} must be > 0", self.mvc[i])));
        }
        if self.sigma_min <= 0.0 {
            return bad("sigma_min", format!("{} must be > 0", self.sigma_min));
        }
        within("sigma_min", self.sigma_min, STIFFNESS_N_PER_M, "N/m")?;
        if self.k_rot <= 0.0 {
            return bad("k_rot", format!("{} must be > 0", self.k_rot));
        }
        within("k_rot", self.k_rot, K_ROT_NM_PER_RAD, "Nm/rad")?;
        let v: Matrix3<f64> = matrix(&self.v);
        let off = (v.transpose() * v - Matrix3::identity()).amax();
        if off > CONSISTENCY_TOL {
            return bad(
                "v",
                format!("the columns are not orthonormal (|V^T V - I| = {off:.2e})"),
            );
        }
        if v.determinant() < 0.0 {
            return bad(
                "v",
                "det V = -1: the axes must be right-handed (det +1)".into(),
            );
        }
        let (t_f, q, n_f) = (matrix(&self.t_f), matrix(&self.q), matrix(&self.n_f));
        let sv = t_f.singular_values();
        if sv.min() <= 1e-9 * sv.max() {
            return bad(
                "t_f",
                format!(
                    "rank below 3 (singular values {:.3e}..{:.3e})",
                    sv.min(),
                    sv.max()
                ),
            );
        }
        let diff = (q - n_f.transpose()).amax();
        if diff > CONSISTENCY_TOL {
            return bad("q", format!("q differs from n_f^T by {diff:.2e}"));
        }
        let off = (q * q.transpose() - SMatrix::<f64, 5, 5>::identity()).amax();
        if off > CONSISTENCY_TOL {
            return bad(
                "q",
                format!("the rows are not orthonormal (|Q Q^T - I| = {off:.2e})"),
            );
        }
        let leak = (t_f * q.transpose()).amax() / t_f.amax();
        if leak > CONSISTENCY_TOL {
            return bad(
                "q",
                format!("q is not in the null space of t_f (|T_F Q^T| / |T_F| = {leak:.2e})"),
            );
        }
        let f = &self.fit;
        for (key, v) in [
            ("fit.force_rms_n", Some(f.force_rms_n)),
            ("fit.force_rms_percent", Some(f.force_rms_percent)),
            ("fit.ppt_condition", Some(f.ppt_condition)),
            ("fit.sigma_rms_n_per_m", Some(f.sigma_rms_n_per_m)),
            ("fit.sigma_rms_percent", Some(f.sigma_rms_percent)),
            ("fit.held_out_force_percent", f.held_out_force_percent),
            ("fit.held_out_sigma_percent", f.held_out_sigma_percent),
        ] {
            if let Some(v) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
                return bad(key, format!("{v} must be finite and >= 0"));
            }
        }
        within("fit.force_rms_n", f.force_rms_n, FORCE_RMS_N, "N")?;
        within(
            "fit.sigma_rms_n_per_m",
            f.sigma_rms_n_per_m,
            SIGMA_RMS_N_PER_M,
            "N/m",
        )?;
        for (key, v) in [
            ("fit.force_rms_percent", Some(f.force_rms_percent)),
            ("fit.sigma_rms_percent", Some(f.sigma_rms_percent)),
            ("fit.held_out_force_percent", f.held_out_force_percent),
            ("fit.held_out_sigma_percent", f.held_out_sigma_percent),
        ] {
            if let Some(v) = v {
                within(key, v, PERCENT, "%")?;
            }
        }
        // A condition number (largest over smallest eigenvalue) is at least 1; it has no
        // upper bound of its own (finite is checked above).
        if f.ppt_condition < 1.0 {
            return bad(
                "fit.ppt_condition",
                format!("{} must be >= 1 (a condition number)", f.ppt_condition),
            );
        }
        if f.stiffness_trials < MIN_STIFFNESS_TRIALS {
            return bad(
                "fit.stiffness_trials",
                format!(
                    "{} trials: the fit of m_sigma and sigma_0 takes at least \
                     {MIN_STIFFNESS_TRIALS}",
                    f.stiffness_trials
                ),
            );
        }
        if f.force_samples == 0 {
            return bad(
                "fit.force_samples",
                "0: the fit of t_f takes push samples".into(),
            );
        }
        if f.sessions.len() > SESSIONS {
            return bad(
                "fit.sessions",
                format!("{} entries: at most {SESSIONS}", f.sessions.len()),
            );
        }
        for (i, session) in f.sessions.iter().enumerate() {
            text_ok(&format!("fit.sessions[{i}]"), session, SESSION_CHARS)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::null_space_projector;
    use nalgebra::Rotation3;

    fn sample() -> OperatorFile {
        let t_f = SMatrix::<f64, 3, N_EMG>::from_fn(|r, c| {
            ((r * 8 + c) as f64 * 0.7).sin() * 20.0 + if r == c { 15.0 } else { 0.0 }
        });
        let model = StiffnessModel {
            q: null_space_projector(&t_f),
            t_f,
            m_sigma: SMatrix::from_fn(|r, c| (r as f64 - c as f64) * 37.5 + 0.1),
            sigma_0: Vector3::new(250.5, 200.25, 1.0 / 3.0),
            v: *Rotation3::from_euler_angles(0.1, -0.2, 0.3).matrix(),
            sigma_min: 50.0,
            k_rot: 20.0,
        };
        let env = EnvelopeConfig {
            mvc: core::array::from_fn(|i| 0.2 + 0.01 * i as f64),
            ..Default::default()
        };
        let fit = FitReport {
            sessions: vec![
                "mvc.csv".into(),
                "pushes.csv".into(),
                "stiffness.csv".into(),
            ],
            force_samples: 12345,
            force_rms_n: 0.25,
            force_rms_percent: 1.5,
            ppt_condition: 123.0,
            stiffness_trials: 12,
            sigma_rms_n_per_m: 3.0,
            sigma_rms_percent: 0.8,
            held_out_force_percent: Some(1.0),
            held_out_sigma_percent: None,
        };
        OperatorFile::new("test_op", &model, &env, 1e-6, fit)
    }

    fn parse(text: &str) -> OperatorFile {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn write_then_load_is_the_same_file_and_model() {
        let f = sample();
        f.validate().unwrap();
        let text = f.to_toml().unwrap();
        // Top-level keys before the table, matrices as nested arrays.
        assert!(text.find("k_rot =").unwrap() < text.find("[fit]").unwrap());
        assert!(text.contains("t_f = [["), "{text}");
        let back = parse(&text);
        assert_eq!(back, f);
        back.validate().unwrap();
        let m = back.model();
        assert_eq!(m.t_f[(2, 7)], f.t_f[2][7]);
        assert_eq!(m.v.column(0), Matrix3::from_fn(|r, c| f.v[r][c]).column(0));
        assert_eq!(m.q, null_space_projector(&m.t_f));
        assert_eq!(back.envelope_config().mvc, f.mvc);
        assert_eq!(back.envelope_config().rate_hz, 2000.0);
    }

    /// Writes the edited sample, reads it back and returns the validation's (key, reason).
    fn refused(edit: impl Fn(&mut OperatorFile)) -> (String, String) {
        let mut f = sample();
        edit(&mut f);
        let text = f.to_toml().unwrap();
        parse(&text).validate().unwrap_err()
    }

    #[test]
    fn each_bad_value_is_refused_with_its_key() {
        type Edit = Box<dyn Fn(&mut OperatorFile)>;
        let cases: Vec<(Edit, &str, &str)> = vec![
            (Box::new(|f| f.name = " ".into()), "name", "empty"),
            (
                Box::new(|f| f.t_f[1][2] = f64::NAN),
                "t_f[1][2]",
                "not finite",
            ),
            (
                Box::new(|f| f.m_sigma[2][4] = f64::INFINITY),
                "m_sigma[2][4]",
                "not finite",
            ),
            (
                Box::new(|f| f.sigma_0[1] = f64::NAN),
                "sigma_0[1]",
                "not finite",
            ),
            (Box::new(|f| f.rate_hz = 500.0), "rate_hz", "900"),
            (Box::new(|f| f.ridge_eps = -1.0), "ridge_eps", ">= 0"),
            (Box::new(|f| f.mvc[3] = 0.0), "mvc[3]", "> 0"),
            (Box::new(|f| f.sigma_min = 0.0), "sigma_min", "> 0"),
            (Box::new(|f| f.k_rot = -20.0), "k_rot", "> 0"),
            (Box::new(|f| f.v[0][0] *= 1.01), "v", "orthonormal"),
            (
                Box::new(|f| {
                    for row in &mut f.v {
                        row[2] = -row[2];
                    }
                }),
                "v",
                "right-handed",
            ),
            (Box::new(|f| f.q[0][0] += 1e-3), "q", "differs from n_f^T"),
            (
                Box::new(|f| {
                    // Q = N_F^T, but not orthonormal.
                    for r in 0..5 {
                        f.q[r][0] *= 2.0;
                    }
                    for r in 0..5 {
                        f.n_f[0][r] *= 2.0;
                    }
                }),
                "q",
                "not orthonormal",
            ),
            (
                Box::new(|f| {
                    // Orthonormal and = N_F^T, but of another T_F.
                    f.t_f[0][0] += 5.0;
                }),
                "q",
                "null space of t_f",
            ),
            (
                Box::new(|f| {
                    f.t_f[2] = f.t_f[1];
                }),
                "t_f",
                "rank",
            ),
            (
                Box::new(|f| f.fit.held_out_force_percent = Some(f64::NAN)),
                "fit.held_out_force_percent",
                "finite",
            ),
            // Finite, but not physical.
            (
                Box::new(|f| f.sigma_0[0] = 1e308),
                "sigma_0[0]",
                "1e308 N/m is outside the physical range -10000..=10000",
            ),
            (
                Box::new(|f| f.sigma_0[2] = -2e4),
                "sigma_0[2]",
                "physical range",
            ),
            (Box::new(|f| f.t_f[0][1] = 2e4), "t_f[0][1]", "N per unit"),
            (
                Box::new(|f| f.m_sigma[1][1] = -1e6),
                "m_sigma[1][1]",
                "-1e6 N/m",
            ),
            (
                Box::new(|f| f.mvc[2] = 11.0),
                "mvc[2]",
                "11 V is outside the physical range -10..=10",
            ),
            (Box::new(|f| f.n_f[0][0] = 2.0), "n_f[0][0]", "unit vector"),
            (Box::new(|f| f.q[4][7] = -1.5), "q[4][7]", "unit vector"),
            (Box::new(|f| f.v[1][1] = 1e3), "v[1][1]", "unit vector"),
            (
                Box::new(|f| f.sigma_min = 1e5),
                "sigma_min",
                "physical range",
            ),
            (Box::new(|f| f.k_rot = 1e4), "k_rot", "10000 Nm/rad"),
            (
                Box::new(|f| f.ridge_eps = 1e4),
                "ridge_eps",
                "10000 is above 1000",
            ),
            (
                Box::new(|f| f.fit.force_rms_n = 1e5),
                "fit.force_rms_n",
                "physical range",
            ),
            (
                Box::new(|f| f.fit.sigma_rms_n_per_m = 1e300),
                "fit.sigma_rms_n_per_m",
                "physical range",
            ),
            (
                Box::new(|f| f.fit.sigma_rms_percent = 1e4),
                "fit.sigma_rms_percent",
                "10000 %",
            ),
            (
                Box::new(|f| f.fit.held_out_sigma_percent = Some(5e3)),
                "fit.held_out_sigma_percent",
                "%",
            ),
            (
                Box::new(|f| f.fit.ppt_condition = 0.5),
                "fit.ppt_condition",
                ">= 1",
            ),
            (
                Box::new(|f| f.fit.stiffness_trials = 5),
                "fit.stiffness_trials",
                "at least 6",
            ),
            (
                Box::new(|f| f.fit.force_samples = 0),
                "fit.force_samples",
                "push samples",
            ),
            (
                Box::new(|f| f.name = "op\u{1b}[2J".into()),
                "name",
                "control character",
            ),
            (
                Box::new(|f| f.name = "x".repeat(129)),
                "name",
                "129 characters",
            ),
            (
                Box::new(|f| f.fit.sessions = vec!["s".into(); 65]),
                "fit.sessions",
                "65 entries",
            ),
            (
                Box::new(|f| f.fit.sessions[1] = "a\nb".into()),
                "fit.sessions[1]",
                "control character",
            ),
        ];
        for (edit, key, reason) in cases {
            let (k, r) = refused(edit);
            assert_eq!(k, key, "{r}");
            assert!(r.contains(reason), "{key}: {r}");
        }
    }

    #[test]
    fn the_model_is_the_operator_file_if_given_else_the_fallback() {
        let fallback = || EstimatorModel {
            model: sample().model(),
            envelope: EnvelopeConfig::default(),
            which: "fallback".into(),
        };
        assert_eq!(
            EstimatorModel::choose(None, 2000.0, fallback)
                .unwrap()
                .which,
            "fallback"
        );
        let path = std::env::temp_dir().join(format!("choose_{}.toml", std::process::id()));
        std::fs::write(&path, sample().to_toml().unwrap()).unwrap();
        let m = EstimatorModel::choose(Some(&path), 2000.0, || unreachable!()).unwrap();
        assert!(m.which.contains("('test_op')"), "{}", m.which);
        assert_eq!(m.envelope.mvc, sample().mvc);
        // The file is checked against the EMG's rate; the fallback is not used for a bad file.
        let e = EstimatorModel::choose(Some(&path), 1000.0, fallback).unwrap_err();
        assert!(e.to_string().contains("rate_hz"), "{e}");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn unknown_keys_and_wrong_shapes_do_not_parse() {
        let text = sample().to_toml().unwrap();
        let extra = text.replace("k_rot =", "k_rott = 1.0\nk_rot =");
        let e = toml::from_str::<OperatorFile>(&extra).unwrap_err();
        assert!(e.message().contains("unknown field `k_rott`"), "{e}");
        let long = text.replace("sigma_0 = [", "sigma_0 = [1.0, ");
        let e = toml::from_str::<OperatorFile>(&long).unwrap_err();
        assert!(e.message().contains("expected 3 numbers, found 4"), "{e}");
        let short = text.replace("mvc = [", "mvc = [[1.0], ");
        assert!(toml::from_str::<OperatorFile>(&short).is_err());
        let row = text.replace("t_f = [[", "t_f = [[1.0, ");
        let e = toml::from_str::<OperatorFile>(&row).unwrap_err();
        assert!(
            e.message().contains("row 0: expected 8 numbers, found 9"),
            "{e}"
        );
        let rows = text.replace("v = [[", "v = [[1.0, 0.0, 0.0], [");
        let e = toml::from_str::<OperatorFile>(&rows).unwrap_err();
        assert!(
            e.message()
                .contains("expected 3 rows of 3 numbers, found 4"),
            "{e}"
        );
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("teleimp-operator-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn from_file_names_the_line_of_a_refused_value() {
        let dir = scratch("line");
        let path = dir.join("op.toml");
        let mut f = sample();
        f.sigma_0[1] = 1e308;
        let text = f.to_toml().unwrap();
        std::fs::write(&path, &text).unwrap();
        let line = 1 + text[..text.find("sigma_0 =").unwrap()]
            .matches('\n')
            .count();
        let e = EstimatorModel::from_file(&path, 2000.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}:{line}: key 'sigma_0[1]': 1e308 N/m is outside the physical range \
                 -10000..=10000",
                path.display()
            )
        );
        // The good file loads; the rate mismatch is named at its line too.
        std::fs::write(&path, sample().to_toml().unwrap()).unwrap();
        let m = EstimatorModel::from_file(&path, 2000.0).unwrap();
        assert_eq!(m.model, sample().model());
        let e = EstimatorModel::from_file(&path, 1000.0).unwrap_err();
        assert_eq!((e.key.as_str(), e.line.is_some()), ("rate_hz", true), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_1_gb_sparse_operator_file_is_refused_unread() {
        let dir = scratch("big");
        let path = dir.join("huge.toml");
        std::fs::File::create(&path)
            .unwrap()
            .set_len(1 << 30)
            .unwrap();
        let e = EstimatorModel::from_file(&path, 2000.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}: the file holds 1073741824 bytes (1.0 GiB): an operator file may hold at \
                 most 1048576 bytes (1.0 MiB); refused unread",
                path.display()
            )
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
