//! From raw EMG to the operator's endpoint stiffness (eq. 1-2 of the paper, EQUATIONS.md):
//!
//! - [`Envelope`]: the causal chain per channel at 2 kHz: band-pass 20-450 Hz (2nd-order
//!   Butterworth per edge), full-wave rectification, 5 Hz 2nd-order Butterworth envelope,
//!   normalisation by the channel's MVC -> activation P_i;
//! - [`StiffnessModel`]: F = T_F P and sigma = M_sigma Q P + sigma_0 (eq. 1-2), with
//!   Q = N_F^T from the null space of T_F, and K_h = blkdiag(V diag(sigma) V^T, k_rot I);
//!   [`Estimator`]: the envelope and the model over a stream, with dK_h/dt;
//! - [`calibration`]: the least-squares fits of T_F, M_sigma and sigma_0, the MVC and the
//!   principal axes V, and the residuals of the fits;
//! - [`OperatorFile`]: one operator's calibration as a TOML file (configs/operator/), and
//!   [`EstimatorModel::from_file`], the model an estimator reads from one
//!   ([`EstimatorModel::choose`]: that, or the caller's fallback without a file).
//!
//! Pure and allocation-free per sample. Not for acquisition, timing or processes; the only
//! file it reads is an operator file, with teleimp_config. An [`Estimate`] knows the layout
//! of the sample that carries it (ipc_types::StiffnessEstimate), not how it is sent.

pub mod calibration;
mod envelope;
mod model;
mod operator_file;

pub use envelope::{Envelope, EnvelopeConfig};
pub use model::{null_space_projector, Estimate, Estimator, StiffnessModel};
pub use operator_file::{
    limits as operator_limits, EstimatorModel, FitReport, OperatorFile, CONSISTENCY_TOL,
    OPERATOR_FILE_CAP,
};

/// Number of EMG channels.
pub const N_EMG: usize = 8;
