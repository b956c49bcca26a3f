//! Eq. 1-2: activations -> endpoint force and translational stiffness, and K_h.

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
