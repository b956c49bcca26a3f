//! Every derivative of the model against central differences, and the algorithms against
//! each other where an identity ties them (CRBA columns = RNEA differences).

use nalgebra::{SMatrix, SVector, Vector3};
use teleimp_robot_model::*;

type Q = SVector<f64, 7>;

/// Deterministic configurations inside the limits.
fn configurations() -> Vec<Q> {
    let mut s = 0x2545f4914f6cdd1du64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..20)
        .map(|_| Q::from_fn(|i, _| next() * [2.9, 2.0, 2.9, 2.0, 2.9, 2.0, 2.9][i]))
        .collect()
}

fn fk(model: &LwrModel, q: &Q) -> LwrData {
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    d
}

const EPS: f64 = 1e-6;

fn central<const R: usize, const C: usize>(
    q: &Q,
    i: usize,
    f: impl Fn(&Q) -> SMatrix<f64, R, C>,
) -> SMatrix<f64, R, C> {
    let mut qp = *q;
    let mut qm = *q;
    qp[i] += EPS;
    qm[i] -= EPS;
    (f(&qp) - f(&qm)) / (2.0 * EPS)
}

#[test]
fn gravity_derivative_matches_central_differences_and_is_symmetric() {
    let model = lwr4plus();
    for q in configurations() {
        let h = gravity_derivative(&model, &fk(&model, &q));
        for i in 0..7 {
            let fd = central(&q, i, |q| gravity_torque(&model, &fk(&model, q)));
            let col = h.column(i).into_owned();
            assert!(
                (col - fd).amax() < 1e-6,
                "column {i} at {q:?}: {col:?} vs {fd:?}"
            );
        }
        assert!((h - h.transpose()).amax() < 1e-12);
    }
}

#[test]
fn gravity_torque_is_the_gradient_of_potential_energy() {
    let model = lwr4plus();
    let potential = |q: &Q| {
        let d = fk(&model, q);
        let (m, c) = center_of_mass(&model, &d);
        SMatrix::<f64, 1, 1>::new(-m * model.gravity.dot(&c))
    };
    for q in configurations() {
        let tau = gravity_torque(&model, &fk(&model, &q));
        for i in 0..7 {
            let fd = central(&q, i, potential)[(0, 0)];
            assert!((tau[i] - fd).abs() < 1e-6, "joint {i}: {} vs {fd}", tau[i]);
        }
    }
}

#[test]
fn jacobian_derivatives_match_central_differences() {
    let model = lwr4plus();
    let tip = model.tip;
    // Of the flange Jacobian, and of a Jacobian at a point attached to link 4.
    let offset = Vector3::new(0.03, -0.02, 0.05);
    for q in configurations() {
        let d = fk(&model, &q);
        let p = frame_pose(&model, &d, tip).translation.vector;
        let dj = jacobian_derivatives(&d, 6, &p);
        let p4 = d.body_pose[3] * nalgebra::Point3::from(offset);
        let dj4 = jacobian_derivatives(&d, 3, &p4.coords);
        for i in 0..7 {
            let fd = central(&q, i, |q| frame_jacobian(&model, &fk(&model, q), tip));
            assert!((dj[i] - fd).amax() < 1e-7, "flange dJ/dq{i}");
            let fd4 = central(&q, i, |q| {
                let d = fk(&model, q);
                jacobian(
                    &d,
                    Some(3),
                    &(d.body_pose[3] * nalgebra::Point3::from(offset)).coords,
                )
            });
            assert!((dj4[i] - fd4).amax() < 1e-7, "link-4 dJ/dq{i}");
        }
    }
}

#[test]
fn jacobian_matches_differences_of_the_pose() {
    let model = lwr4plus();
    for q in configurations() {
        let d = fk(&model, &q);
        let j = frame_jacobian(&model, &d, model.tip);
        for i in 0..7 {
            let mut qp = q;
            qp[i] += EPS;
            let mut qm = q;
            qm[i] -= EPS;
            let pp = frame_pose(&model, &fk(&model, &qp), model.tip);
            let pm = frame_pose(&model, &fk(&model, &qm), model.tip);
            let v = (pp.translation.vector - pm.translation.vector) / (2.0 * EPS);
            // Angular velocity from the rotation difference: log(R+ R-^T) / 2 eps.
            let w = (pp.rotation * pm.rotation.inverse()).scaled_axis() / (2.0 * EPS);
            assert!((j.fixed_view::<3, 1>(0, i) - v).amax() < 1e-7);
            assert!((j.fixed_view::<3, 1>(3, i) - w).amax() < 1e-7);
        }
        // CoM Jacobians: the derivative of each body's centre of mass.
        for k in 0..7 {
            let jc = com_jacobian(&d, k);
            for i in 0..7 {
                let fd = central(&q, i, |q| {
                    let c = fk(&model, q).com[k];
                    SMatrix::<f64, 3, 1>::new(c.x, c.y, c.z)
                });
                assert!((jc.column(i) - fd).amax() < 1e-7);
            }
        }
    }
}

#[test]
fn crba_columns_equal_rnea_differences_and_bias_is_consistent() {
    let model = lwr4plus();
    for q in configurations() {
        let d = fk(&model, &q);
        let m = crba(&model, &d);
        let g = rnea(&model, &d, &Q::zeros(), &Q::zeros());
        assert!((g - gravity_torque(&model, &d)).amax() < 1e-10);
        for j in 0..7 {
            let col = rnea(
                &model,
                &d,
                &Q::zeros(),
                &Q::from_fn(|i, _| (i == j) as u8 as f64),
            ) - g;
            assert!((col - m.column(j)).amax() < 1e-10);
        }
        assert!(m.cholesky().is_some(), "M not positive definite");
        // Kinetic energy rate: d/dt (1/2 qd^T M qd) = qd^T (tau - c - g) with tau = rnea.
        let qd = Q::from_fn(|i, _| 0.3 - 0.1 * i as f64);
        let c = bias_forces(&model, &d, &qd) - g;
        // Power of the Coriolis/centrifugal torques equals 1/2 qd^T Mdot qd.
        let dt = 1e-6;
        let m_next = crba(&model, &fk(&model, &(q + qd * dt)));
        let m_prev = crba(&model, &fk(&model, &(q - qd * dt)));
        let mdot = (m_next - m_prev) / (2.0 * dt);
        let lhs = qd.dot(&c);
        let rhs = 0.5 * qd.dot(&(mdot * qd));
        assert!(
            (lhs - rhs).abs() < 1e-6 * (1.0 + rhs.abs()),
            "{lhs} vs {rhs}"
        );
    }
}

#[test]
fn weighted_pseudo_inverse_is_a_right_inverse_and_minimises_the_weighted_norm() {
    let model = lwr4plus();
    let w_inv = Q::from_fn(|i, _| 0.5 + 0.25 * i as f64);
    for q in configurations() {
        let j = frame_jacobian(&model, &fk(&model, &q), model.tip);
        let Some(jp) = weighted_pseudo_inverse(&j, &w_inv) else {
            continue;
        };
        assert!((j * jp - SMatrix::<f64, 6, 6>::identity()).amax() < 1e-9);
        // Any null-space move adds weighted norm: x = J# y is the W-minimum-norm solution.
        let y = nalgebra::Vector6::new(0.1, -0.2, 0.05, 0.3, 0.0, -0.1);
        let x = jp * y;
        let n = Q::identity_proj(&j, &jp);
        let wn = |v: &Q| v.component_div(&w_inv).dot(v);
        assert!(wn(&(x + n * 0.01)) >= wn(&x) - 1e-15);
    }
    // At q = 0 the arm is stretched: J W^-1 J^T is singular.
    let j0 = frame_jacobian(&model, &fk(&model, &Q::zeros()), model.tip);
    assert!(weighted_pseudo_inverse(&j0, &w_inv).is_none());
}

trait NullMove {
    fn identity_proj(j: &Jacobian<7>, jp: &SMatrix<f64, 7, 6>) -> Q;
}

impl NullMove for Q {
    /// A vector in the null space of J: (I - J# J) applied to a fixed direction.
    fn identity_proj(j: &Jacobian<7>, jp: &SMatrix<f64, 7, 6>) -> Q {
        (SMatrix::<f64, 7, 7>::identity() - jp * j) * Q::from_fn(|i, _| 1.0 + i as f64)
    }
}
