//! The least-squares calibration of the stiffness model (EQUATIONS.md):
//! T_F = F P^T (P P^T + eps I)^-1 from isometric pushes, and
//! [M_sigma sigma_0] = Sigma [Lambda; 1^T]^+ from co-contraction trials with measured
//! stiffness.

use nalgebra::{DMatrix, SMatrix, Vector3};

use crate::model::P;
use crate::N_EMG;

/// Why a fit could not be made.
#[derive(Debug, Clone, PartialEq)]
pub struct FitError(pub String);

impl std::fmt::Display for FitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for FitError {}

/// T_F from pairs (activation P_j, measured force F_j), ridge `eps`.
pub fn fit_t_f(
    samples: &[(P, Vector3<f64>)],
    eps: f64,
) -> Result<SMatrix<f64, 3, N_EMG>, FitError> {
    if samples.len() < N_EMG {
        return Err(FitError(format!(
            "{} force samples; at least {N_EMG} are needed",
            samples.len()
        )));
    }
    let mut fpt = SMatrix::<f64, 3, N_EMG>::zeros();
    let mut ppt = SMatrix::<f64, N_EMG, N_EMG>::identity() * eps;
    for (p, f) in samples {
        fpt += f * p.transpose();
        ppt += p * p.transpose();
    }
    let inv = ppt
        .cholesky()
        .ok_or_else(|| {
            FitError("the activations do not span all channels (P P^T singular)".into())
        })?
        .inverse();
    Ok(fpt * inv)
}

/// [M_sigma sigma_0] from trials (lambda_j = Q P_j, measured sigma_j); needs >= 6 trials.
pub fn fit_m_sigma(
    trials: &[(SMatrix<f64, 5, 1>, Vector3<f64>)],
) -> Result<(SMatrix<f64, 3, 5>, Vector3<f64>), FitError> {
    let j = trials.len();
    if j < 6 {
        return Err(FitError(format!(
            "{j} stiffness trials; at least 6 are needed"
        )));
    }
    // Sigma (3xJ) = [M s0] (3x6) * A (6xJ), A = [Lambda; 1]: least squares via A^+.
    let a = DMatrix::from_fn(6, j, |r, c| if r < 5 { trials[c].0[r] } else { 1.0 });
    let sigma = DMatrix::from_fn(3, j, |r, c| trials[c].1[r]);
    let pinv = a
        .clone()
        .pseudo_inverse(1e-12)
        .map_err(|e| FitError(format!("cannot invert the trial matrix: {e}")))?;
    let ms = sigma * pinv;
    if ms.iter().any(|v| !v.is_finite()) {
        return Err(FitError("the stiffness fit is not finite".into()));
    }
    Ok((
        SMatrix::from_fn(|r, c| ms[(r, c)]),
        Vector3::new(ms[(0, 5)], ms[(1, 5)], ms[(2, 5)]),
    ))
}
