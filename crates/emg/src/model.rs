//! Eq. 1-2: activations -> endpoint force and translational stiffness, and K_h.

use ipc_types::{Header, StiffnessEstimate};
use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, Vector3};

use crate::N_EMG;

pub type P = SVector<f64, N_EMG>;

/// Q = N_F^T, with N_F an orthonormal basis (8x5) of ker T_F (CHOICE: the Moore-Penrose
/// right inverse, for which Q = N_F^+ (I - T_F^R T_F) reduces to N_F^T). From the
/// eigenvectors of T_F^T T_F with the five smallest eigenvalues.
pub fn null_space_projector(t_f: &SMatrix<f64, 3, N_EMG>) -> SMatrix<f64, 5, N_EMG> {
    let eig = (t_f.transpose() * t_f).symmetric_eigen();
    let mut order: [usize; N_EMG] = core::array::from_fn(|i| i);
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    SMatrix::from_fn(|r, c| eig.eigenvectors[(c, order[r])])
}

/// The calibrated stiffness model of one operator.
#[derive(Debug, Clone, PartialEq)]
pub struct StiffnessModel {
    pub t_f: SMatrix<f64, 3, N_EMG>,
    pub q: SMatrix<f64, 5, N_EMG>,
    pub m_sigma: SMatrix<f64, 3, 5>,
    pub sigma_0: Vector3<f64>,
    /// Principal stiffness axes at the reference posture (columns).
    pub v: Matrix3<f64>,
    /// sigma_i is clamped to at least this, N/m.
    pub sigma_min: f64,
    /// Rotational stiffness (CHOICE: 20 Nm/rad, the paper's).
    pub k_rot: f64,
}

impl StiffnessModel {
    /// F = T_F P (eq. 1).
    pub fn force(&self, p: &P) -> Vector3<f64> {
        self.t_f * p
    }

    /// sigma = M_sigma Q P + sigma_0 (eq. 2), clamped to sigma_min.
    pub fn sigma(&self, p: &P) -> Vector3<f64> {
        (self.m_sigma * (self.q * p) + self.sigma_0).map(|s| s.max(self.sigma_min))
    }

    /// K_h = blkdiag(V diag(sigma) V^T, k_rot I).
    pub fn k_h(&self, sigma: &Vector3<f64>) -> Matrix6<f64> {
        let mut k = Matrix6::identity() * self.k_rot;
        k.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(self.v * Matrix3::from_diagonal(sigma) * self.v.transpose()));
        k
    }
}

/// One estimate of the operator's stiffness (eq. 1-2) from the activations `activation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub activation: [f64; N_EMG],
    pub sigma: Vector3<f64>,
    pub k_h: Matrix6<f64>,
    /// dK_h/dt since the previous estimate (zero for the first).
    pub k_h_dot: Matrix6<f64>,
}

impl Estimate {
    /// The estimate as the sample estimator/stiffness carries, from instance `instance`:
    /// K_h and its rate row-major, computed at `stamp_ns` from the measurement of
    /// `origin_ns` (the seq is the publisher's).
    pub fn sample(&self, instance: u64, origin_ns: u64, stamp_ns: u64) -> StiffnessEstimate {
        StiffnessEstimate {
            header: Header {
                seq: 0,
                stamp_ns,
                origin_ns,
            },
            activation: self.activation,
            sigma: self.sigma.into(),
            k_h: row_major(&self.k_h),
            k_h_dot: row_major(&self.k_h_dot),
            instance,
        }
    }
}

/// The 36 entries of `m` row by row (nalgebra stores columns).
fn row_major(m: &Matrix6<f64>) -> [f64; 36] {
    core::array::from_fn(|i| m[(i / 6, i % 6)])
}

/// A stiffness estimator over a stream of raw EMG: every sample through the envelope
/// chain, an estimate wherever the caller asks for one (eq. 1-2), with K_h's rate of
/// change over the interval between estimates.
#[derive(Debug, Clone)]
pub struct Estimator {
    pub envelope: crate::Envelope,
    pub model: StiffnessModel,
    /// The time between two estimates, s.
    dt: f64,
    last_k_h: Option<Matrix6<f64>>,
}

impl Estimator {
    /// Estimates every `every` samples of the model's envelope rate.
    pub fn new(m: crate::EstimatorModel, every: u32) -> Self {
        Self {
            dt: every as f64 / m.envelope.rate_hz,
            envelope: crate::Envelope::new(m.envelope),
            model: m.model,
            last_k_h: None,
        }
    }

    /// One raw sample through the envelope chain: the activations P.
    pub fn sample(&mut self, raw: &[f64; N_EMG]) -> [f64; N_EMG] {
        self.envelope.step(raw).1
    }

    /// The estimate from the activations `p` of the latest sample.
    pub fn estimate(&mut self, p: &[f64; N_EMG]) -> Estimate {
        let sigma = self.model.sigma(&P::from(*p));
        let k_h = self.model.k_h(&sigma);
        let k_h_dot = self
            .last_k_h
            .map_or_else(Matrix6::zeros, |prev| (k_h - prev) / self.dt);
        self.last_k_h = Some(k_h);
        Estimate {
            activation: *p,
            sigma,
            k_h,
            k_h_dot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvelopeConfig, EstimatorModel};

    #[test]
    fn the_estimators_k_h_rate_is_the_difference_over_the_interval() {
        let t_f = SMatrix::<f64, 3, N_EMG>::from_fn(|r, c| ((r * 8 + c) as f64 * 0.7).sin());
        let model = StiffnessModel {
            t_f,
            q: null_space_projector(&t_f),
            m_sigma: SMatrix::from_fn(|r, c| 100.0 * (1 + r + c) as f64),
            sigma_0: Vector3::new(200.0, 300.0, 400.0),
            v: Matrix3::identity(),
            sigma_min: 50.0,
            k_rot: 20.0,
        };
        let envelope = EnvelopeConfig {
            rate_hz: 2000.0,
            ..Default::default()
        };
        let m = EstimatorModel {
            model: model.clone(),
            envelope,
            which: "test".into(),
        };
        let mut est = Estimator::new(m, 2);
        let (p1, p2) = ([0.1; N_EMG], [0.3; N_EMG]);
        let first = est.estimate(&p1);
        assert_eq!(first.k_h_dot, Matrix6::zeros());
        assert_eq!(first.k_h, model.k_h(&model.sigma(&P::from(p1))));
        let second = est.estimate(&p2);
        // Two samples at 2 kHz apart: 1 ms.
        let want = (second.k_h - first.k_h) / 1e-3;
        assert!((second.k_h_dot - want).norm() < 1e-9 * want.norm().max(1.0));
        assert!(want.norm() > 0.0);
    }

    #[test]
    fn an_estimate_is_carried_row_major() {
        let k_h = Matrix6::from_fn(|r, c| (10 * r + c) as f64);
        let e = Estimate {
            activation: [0.5; N_EMG],
            sigma: Vector3::new(1.0, 2.0, 3.0),
            k_h,
            k_h_dot: k_h.transpose(),
        };
        let s = e.sample(7, 100, 150);
        assert_eq!(s.k_h[..8], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 10.0, 11.0]);
        assert_eq!(s.k_h[6 * 5 + 4], 54.0);
        assert_eq!(s.k_h_dot[1], 10.0);
        let copied: Vec<f64> = k_h.transpose().as_slice().to_vec();
        assert_eq!(s.k_h.to_vec(), copied);
        assert_eq!(
            (s.instance, s.header.origin_ns, s.header.stamp_ns),
            (7, 100, 150)
        );
        assert_eq!((s.activation, s.sigma), ([0.5; N_EMG], [1.0, 2.0, 3.0]));
    }
}
