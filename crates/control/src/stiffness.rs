//! Stiffness matrices as vectors, and the error measures of the paper.

use nalgebra::{Matrix6, SVector};

/// The 21 independent entries of a symmetric 6x6 matrix.
pub type Vect = SVector<f64, 21>;

/// vect(A) (eq. 10): the upper triangle row by row. CHOICE: off-diagonal entries are
/// scaled by sqrt(2), so that |vect A| is the Frobenius norm of A.
pub fn vect(a: &Matrix6<f64>) -> Vect {
    let mut v = Vect::zeros();
    let mut k = 0;
    for r in 0..6 {
        for c in r..6 {
            v[k] = if r == c {
                a[(r, c)]
            } else {
                a[(r, c)] * std::f64::consts::SQRT_2
            };
            k += 1;
        }
    }
    v
}

/// The inverse of [`vect`].
pub fn unvect(v: &Vect) -> Matrix6<f64> {
    let mut a = Matrix6::zeros();
    let mut k = 0;
    for r in 0..6 {
        for c in r..6 {
            let x = if r == c {
                v[k]
            } else {
                v[k] / std::f64::consts::SQRT_2
            };
            a[(r, c)] = x;
            a[(c, r)] = x;
            k += 1;
        }
    }
    a
}

/// Block weights for vect(): CHOICE of the design, since N/m, N/rad and Nm/rad entries
/// differ by orders of magnitude. Each entry is divided by the nominal magnitude of its
/// block: translational (`lin`), coupling (`coupling`), rotational (`rot`).
pub fn block_weights(lin: f64, coupling: f64, rot: f64) -> Vect {
    let mut w = Vect::zeros();
    let mut k = 0;
    for r in 0..6 {
        for c in r..6 {
            w[k] = 1.0
                / match (r < 3, c < 3) {
                    (true, true) => lin,
                    (false, false) => rot,
                    _ => coupling,
                };
            k += 1;
        }
    }
    w
}

/// The human stiffness used while no estimator publishes (the solvers' and the Cartesian
/// baseline's default): translational 800 N/m, rotational 20 Nm/rad, no coupling (the
/// paper's orders of magnitude), rows of 6.
pub const DEFAULT_K_H: [[f64; 6]; 6] = diagonal_k_h(800.0, 20.0);

/// The safe stiffness CMS-CDS holds while the operator's site is silent (cms_cds.toml
/// hold_k_h): 3000 N/m translational, 60 Nm/rad rotational, a firm human grip, so that a
/// robot moving softly with a relaxed operator stops where it is.
pub const HOLD_K_H: [[f64; 6]; 6] = diagonal_k_h(3000.0, 60.0);

/// A diagonal 6x6 stiffness: `translational` N/m on x y z, `rotational` Nm/rad about them.
const fn diagonal_k_h(translational: f64, rotational: f64) -> [[f64; 6]; 6] {
    let mut k = [[0.0; 6]; 6];
    let mut i = 0;
    while i < 6 {
        k[i][i] = if i < 3 { translational } else { rotational };
        i += 1;
    }
    k
}

/// A 6x6 stiffness from outside (a sample, a file), row-major, if it is usable: finite,
/// symmetric and positive definite.
pub fn spd_6x6(k: &[f64; 36]) -> Option<Matrix6<f64>> {
    teleimp_config::Spd6::from_row_major(k)
        .ok()
        .map(|k| matrix(&k))
}

/// A checked 6x6 stiffness as a matrix.
pub fn matrix(k: &teleimp_config::Spd6) -> Matrix6<f64> {
    Matrix6::from_row_slice(k.row_major())
}

/// Frobenius norm of K_desired - K_realised after block weighting.
pub fn stiffness_error_norm(
    k_desired: &Matrix6<f64>,
    k_real: &Matrix6<f64>,
    weights: &Vect,
) -> f64 {
    (vect(&(k_desired - k_real))).component_mul(weights).norm()
}

/// The stiffness error index of eq. 18 over a run, per translational axis x, y, z:
/// SEI_a = 1/(K_max - K_min) * sum |K_real,aa - K_des,aa| / n_p, with K_max and K_min the
/// extremes of the desired K_aa (FIX: the paper writes K_c for the desired stiffness).
/// None for an axis whose desired profile is constant (the index is undefined there).
pub fn sei(desired: &[Matrix6<f64>], realised: &[Matrix6<f64>]) -> [Option<f64>; 3] {
    core::array::from_fn(|a| {
        let n = desired.len().min(realised.len());
        if n == 0 {
            return None;
        }
        let (lo, hi) = desired[..n]
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), k| {
                (lo.min(k[(a, a)]), hi.max(k[(a, a)]))
            });
        if hi - lo <= f64::EPSILON * hi.abs().max(1.0) {
            return None;
        }
        let sum: f64 = (0..n)
            .map(|i| (realised[i][(a, a)] - desired[i][(a, a)]).abs())
            .sum();
        Some(sum / n as f64 / (hi - lo))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vect_is_an_isometry_and_invertible() {
        let a = Matrix6::from_fn(|r, c| (r * 6 + c) as f64 + if r == c { 10.0 } else { 0.0 });
        let s = a + a.transpose();
        assert!((vect(&s).norm() - s.norm()).abs() < 1e-12);
        assert!((unvect(&vect(&s)) - s).amax() < 1e-12);
    }

    #[test]
    fn sei_of_a_known_profile() {
        let des: Vec<_> = (0..4)
            .map(|i| Matrix6::identity() * (100.0 + 100.0 * i as f64))
            .collect();
        let real: Vec<_> = des.iter().map(|k| k + Matrix6::identity() * 30.0).collect();
        let s = sei(&des, &real);
        // |error| 30 everywhere, range 300: SEI = 0.1 on every axis.
        for v in s {
            assert!((v.unwrap() - 0.1).abs() < 1e-12);
        }
        assert_eq!(sei(&des[..1], &real[..1]), [None, None, None]);
    }
}
