//! Both solvers for a task of fewer than 6 DoF: beyond the paper, which holds the whole
//! flange pose (1 DoF of redundancy). The peg is symmetric about its axis (the flange z),
//! so [`Task::AxisFree`] holds the flange position and the direction of that axis only: a
//! task of 5 DoF, 2 of redundancy, and the null space of both solvers is 2-D.
//!
//! The same equations as [`crate::min_effort`] and [`crate::cms_cds`], written for any task
//! Jacobian J_t (m x 7) and null-space basis N (7 x (7 - m)): with [`Task::Full`] they give
//! the same steps as those (a test), which is their check. The realised stiffness stays the
//! full 6x6 (J K_c^-1 J^T)^-1 of the flange: the robot's joints do not know the task.
//!
//! Dynamic matrices, and not folded into the fixed-size solvers with a const-generic task
//! dimension M, for two reasons. The sizes that follow from M (N has 7 - M columns, J_y
//! 8 - M) cannot be written from M on stable Rust (generic_const_exprs), so each would be
//! a const parameter of its own tied to M by an assertion, and nalgebra's SVD and symmetric
//! eigen-decomposition at generic sizes need their dimension arithmetic (DimMin, DimSub)
//! proven in every signature. And the paper's task (M = 6) has closed forms the general
//! one lacks, which the live loop relies on: the null vector as a generalised cross
//! product whose sign is kept continuous, the 2-column normal equations, CDS frozen near
//! singularities, damped least squares for min-effort. So the fixed-size solvers stay what
//! the robot runs (allocation-free), and this module is their generalisation, checked
//! against them (Task::Full gives their steps to 1e-9) and run only by the experiments
//! (`teleimp experiment relaxed`), where an allocation per step costs nothing.

use nalgebra::{DMatrix, DVector, Isometry3, SymmetricEigen, Vector3};
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, gravity_derivative, gravity_torque,
    jacobian_derivatives, pose_error, Jacobian,
};

use crate::cms_cds::{
    j_qc, limit_self_motion, realised_stiffness, weighted, CmsCdsParams, CmsCdsState, CmsCdsStep,
    Desired, SelfMotionFit,
};
use crate::min_effort::{
    effort_cost, effort_gradient, limited_qdot, MinEffortParams, MinEffortStep,
};
use crate::stiffness::{stiffness_error_norm, vect, Vect};
use crate::{At, V7};

/// Which part of the flange pose the task holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// The whole pose (the paper's task, 6 DoF).
    Full,
    /// Position and the direction of the flange z axis (the peg's): rotation about it is
    /// free (5 DoF).
    AxisFree,
}

/// J_t and the task error e_t at the flange pose `x` for the reference `x_d`. AxisFree:
/// rows vx vy vz, then the angular velocity about the flange's x and y axes; the axis
/// error is z x z_d (the rotation that turns the axis onto the desired one) on those axes.
pub fn task(
    task: Task,
    j: &Jacobian<7>,
    x: &Isometry3<f64>,
    x_d: &Isometry3<f64>,
) -> (DMatrix<f64>, DVector<f64>) {
    let e = pose_error(x_d, x);
    match task {
        Task::Full => (
            DMatrix::from_fn(6, 7, |r, c| j[(r, c)]),
            DVector::from_fn(6, |r, _| e[r]),
        ),
        Task::AxisFree => {
            let r = x.rotation.to_rotation_matrix();
            let (ax, ay) = (
                r.matrix().column(0).into_owned(),
                r.matrix().column(1).into_owned(),
            );
            let z = r.matrix().column(2).into_owned();
            let z_d: Vector3<f64> = x_d.rotation * Vector3::z();
            let e_axis = z.cross(&z_d);
            let jw = j.fixed_rows::<3>(3);
            let mut jt = DMatrix::zeros(5, 7);
            for c in 0..7 {
                for row in 0..3 {
                    jt[(row, c)] = j[(row, c)];
                }
                jt[(3, c)] = ax.dot(&jw.column(c));
                jt[(4, c)] = ay.dot(&jw.column(c));
            }
            let et = DVector::from_vec(vec![e[0], e[1], e[2], ax.dot(&e_axis), ay.dot(&e_axis)]);
            (jt, et)
        }
    }
}

/// A^T (A W^-1 A^T)^-1 weighted: the pseudo-inverse W^-1 A^T (A W^-1 A^T)^-1 for the
/// diagonal weights `w` (None if A W^-1 A^T is singular).
fn weighted_pinv(a: &DMatrix<f64>, w: &V7) -> Option<DMatrix<f64>> {
    let w_inv = DMatrix::from_fn(7, 7, |r, c| if r == c { 1.0 / w[r] } else { 0.0 });
    let m = a * &w_inv * a.transpose();
    let m_inv = m.cholesky()?.inverse();
    Some(w_inv * a.transpose() * m_inv)
}

/// An orthonormal basis (7 x (7 - m)) of ker J_t: the eigenvectors of I - J_t^+ J_t with
/// eigenvalue 1, in a fixed order.
pub fn null_basis(jt: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let pinv = weighted_pinv(jt, &V7::repeat(1.0))?;
    let p = DMatrix::identity(7, 7) - &pinv * jt;
    let eig = SymmetricEigen::new((&p + p.transpose()) * 0.5);
    let cols: Vec<DVector<f64>> = (0..7)
        .filter(|&i| eig.eigenvalues[i] > 0.5)
        .map(|i| eig.eigenvectors.column(i).into_owned())
        .collect();
    (cols.len() == 7 - jt.nrows()).then(|| DMatrix::from_columns(&cols))
}

fn v7(v: &DVector<f64>) -> V7 {
    V7::from_fn(|i, _| v[i])
}

/// [`crate::min_effort::min_effort_step`] for `task`: qdot_e = J_t^+ K_p e_t -
/// alpha (I - J_t^+ J_t) grad C_g, the null-space part shortened near a joint limit, capped
/// to the joint speed limit. None if J_t is singular.
pub fn min_effort_task_step(
    at: At<'_>,
    task_dofs: Task,
    p: &MinEffortParams,
) -> Option<MinEffortStep> {
    let At {
        model,
        data,
        q,
        x_d,
        dt,
    } = at;
    forward_kinematics(model, data, q);
    let j = frame_jacobian(model, data, model.tip);
    let flange = frame_pose(model, data, model.tip);
    let tau_g = gravity_torque(model, data);
    let h = gravity_derivative(model, data);
    let cost = effort_cost(&tau_g, &p.w);
    let gradient = effort_gradient(&h, &tau_g, &p.w);
    let (jt, et) = task(task_dofs, &j, &flange, x_d);
    let pinv = weighted_pinv(&jt, &V7::repeat(1.0))?;
    let motion = v7(&(&pinv * &et * p.k_p));
    let null = DMatrix::identity(7, 7) - &pinv * &jt;
    let g = DVector::from_fn(7, |i, _| gradient[i]);
    let null_step = -v7(&(null * g * p.alpha));
    let qdot = limited_qdot(model, q, &motion, &null_step, p, dt);
    Some(MinEffortStep {
        q: q + qdot * dt,
        qdot,
        cost,
        gradient,
        pose_error: pose_error(x_d, &flange),
        damped: false,
    })
}

/// [`crate::cms_cds::cms_cds_step`] for `task`: qdot_c = J_t# K_p e_t + N lambda_dot with
/// J_t# weighted by K_s and N a basis of ker J_t; J_y = [J_qc N, J_k] (21 x (8 - m)) and
/// ydot from eq. 15 weighted and column-scaled; the cap on |lambda_dot| scales the whole
/// ydot, a joint limit shortens lambda_dot and k_dot is fitted again, as it is to the
/// share `xi` of the self-motion the robot executes. None if J K_s^-1 J^T or J_t is
/// singular.
pub fn cms_cds_task_step(
    at: At<'_>,
    state: &mut CmsCdsState,
    task_dofs: Task,
    desired: &Desired<'_>,
    p: &CmsCdsParams,
) -> Option<CmsCdsStep> {
    let At {
        model,
        data,
        q,
        x_d,
        dt,
    } = at;
    let Desired { k_h, k_h_dot, xi } = *desired;
    forward_kinematics(model, data, q);
    let j = frame_jacobian(model, data, model.tip);
    let flange = frame_pose(model, data, model.tip);
    let w = weighted(&j, &state.k_s)?;
    let (jt, et) = task(task_dofs, &j, &flange, x_d);
    let motion = v7(&(weighted_pinv(&jt, &state.k_s)? * &et * p.k_p));
    let n = null_basis(&jt)?;
    let r = n.ncols();

    let s = &p.weights;
    let e_s = vect(&(k_h - realised_stiffness(&w, state.k_cms)));
    let j_k = vect(&w.m_inv);
    let dj = jacobian_derivatives(data, 6, &flange.translation.vector);
    let jqc = j_qc(&dj, &w, state.k_cms);
    let jqc_d = DMatrix::from_fn(21, 7, |row, c| jqc[(row, c)]);
    let k_h_dot_prime = vect(k_h_dot) - jqc * motion;
    let j_lambda = &jqc_d * &n;
    let mut a = DMatrix::zeros(21, r + 1);
    for row in 0..21 {
        for c in 0..r {
            a[(row, c)] = j_lambda[(row, c)] * s[row];
        }
        a[(row, r)] = j_k[row] * s[row] * p.k_nominal;
    }
    let rhs = k_h_dot_prime + e_s * p.k_ps;
    let b = DVector::from_fn(21, |row, _| rhs[row] * s[row]);
    // The minimum-norm least squares: a self-motion that leaves K_real as it is gets no
    // share of ydot. With the peg's axis free one such direction always exists (joint 7
    // alone turns the flange about its axis, and J at the flange does not depend on q_7);
    // through the normal equations it took an arbitrary, huge lambda, and the cap on
    // |lambda_dot| then scaled the whole ydot down to almost nothing.
    let svd = a.svd(true, true);
    let tol = 1e-9 * svd.singular_values.max();
    let z = svd.solve(&b, tol).ok()?;
    let lambda = z.rows(0, r).into_owned();
    let scale = (p.lambda_dot_max / lambda.norm().max(1e-300)).min(1.0);
    let null_step = v7(&(&n * &lambda * scale));
    let moved = &j_lambda * &lambda * scale;
    let (share, k_dot) = limit_self_motion(
        model,
        q,
        &motion,
        &null_step,
        &SelfMotionFit {
            rhs,
            j_k,
            moved: Vect::from_fn(|row, _| moved[row]),
            k_dot: z[r] * p.k_nominal * scale,
            xi,
        },
        s,
        dt,
    );
    let null_step = null_step * share;
    let qdot = motion + null_step;
    let stiffness_error = stiffness_error_norm(k_h, &realised_stiffness(&w, state.k_cms), s);
    state.k_cms = (state.k_cms + k_dot * dt).clamp(p.k_min, p.k_max);
    Some(CmsCdsStep {
        q: q + qdot * dt,
        qdot,
        k_cms: state.k_cms,
        lambda_dot: lambda.norm() * scale * share,
        k_dot,
        stiffness_error,
        pose_error: pose_error(x_d, &flange),
        frozen: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cms_cds::cms_cds_step;
    use crate::min_effort::min_effort_step;
    use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector6};
    use teleimp_robot_model::{LwrData, LwrModel};

    const Q: [f64; 7] = [0.3, -0.9, -0.6, 1.4, 0.5, -1.1, 0.2];

    fn k_h() -> Matrix6<f64> {
        let mut k = Matrix6::identity() * 20.0;
        k[(0, 0)] = 900.0;
        k[(1, 1)] = 600.0;
        k[(2, 2)] = 1300.0;
        k[(0, 1)] = 150.0;
        k[(1, 0)] = 150.0;
        k
    }

    fn reference(model: &LwrModel, q: &V7) -> Isometry3<f64> {
        let mut d = LwrData::default();
        forward_kinematics(model, &mut d, q);
        let x = frame_pose(model, &d, model.tip);
        Isometry3::from_parts(
            Translation3::from(x.translation.vector + Vector3::new(0.002, -0.001, 0.003)),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.02, 0.015)) * x.rotation,
        )
    }

    /// With the peg's axis free, turning joint 7 alone leaves K_real as it is (J at the
    /// flange does not depend on q_7): that self-motion gets no share of ydot, and the
    /// stiffness error falls at least as the paper's task makes it fall. Through the normal
    /// equations it took a huge arbitrary lambda, and the cap stalled the descent (the
    /// error fell by 0.4 % where the paper's task took 1.9 %).
    #[test]
    fn a_self_motion_that_leaves_k_real_as_it_is_does_not_stall_cms_cds() {
        let model = teleimp_robot_model::lwr4plus();
        let q0 = V7::from(Q);
        let mut d = LwrData::default();
        forward_kinematics(&model, &mut d, &q0);
        let x_d = frame_pose(&model, &d, model.tip);
        // The norm as the paper prints it (unweighted), as experiment 1 runs it.
        let cp = CmsCdsParams {
            weights: crate::stiffness::Vect::repeat(1.0),
            ..CmsCdsParams::default()
        };
        let start = CmsCdsState::engage(&model, &mut d, &q0, &k_h(), &cp).unwrap();
        // Task::Full is the paper's task (the solver's own step, the test below).
        let run = |task: Task| {
            let (mut d, mut st, mut q) = (LwrData::default(), start, q0);
            let mut errors = vec![];
            for _ in 0..2000 {
                let kd = Matrix6::zeros();
                let s = cms_cds_task_step(
                    At::new(&model, &mut d, &q, &x_d, 0.001),
                    &mut st,
                    task,
                    &Desired {
                        k_h: &k_h(),
                        k_h_dot: &kd,
                        xi: 1.0,
                    },
                    &cp,
                )
                .unwrap();
                errors.push(s.stiffness_error);
                q = s.q;
            }
            1.0 - errors.last().unwrap() / errors[0]
        };
        let (full, axis_free) = (run(Task::Full), run(Task::AxisFree));
        assert!(full > 0.01, "the paper's task lowered the error by {full}");
        assert!(
            axis_free >= 0.99 * full,
            "axis free lowered the error by {axis_free}, the paper's task by {full}"
        );
    }

    /// With the whole pose as the task, both task steps are the solvers' own steps.
    #[test]
    fn the_full_task_gives_the_solvers_own_steps() {
        let model = teleimp_robot_model::lwr4plus();
        let q = V7::from(Q);
        let x_d = reference(&model, &q);
        let mut d = LwrData::default();
        let p = MinEffortParams::for_model(&model);
        let a = min_effort_step(
            At::new(&model, &mut d, &q, &x_d, 0.001),
            &Vector6::zeros(),
            &p,
        );
        let b =
            min_effort_task_step(At::new(&model, &mut d, &q, &x_d, 0.001), Task::Full, &p).unwrap();
        assert!((a.qdot - b.qdot).amax() < 1e-9, "{} vs {}", a.qdot, b.qdot);

        let cp = CmsCdsParams::default();
        let mut s1 = CmsCdsState::engage(&model, &mut d, &q, &k_h(), &cp).unwrap();
        let mut s2 = s1;
        let kd = Matrix6::identity() * 3.0;
        let a = cms_cds_step(
            At::new(&model, &mut d, &q, &x_d, 0.001),
            &mut s1,
            &Desired {
                k_h: &k_h(),
                k_h_dot: &kd,
                xi: 1.0,
            },
            &cp,
        )
        .unwrap();
        let b = cms_cds_task_step(
            At::new(&model, &mut d, &q, &x_d, 0.001),
            &mut s2,
            Task::Full,
            &Desired {
                k_h: &k_h(),
                k_h_dot: &kd,
                xi: 1.0,
            },
            &cp,
        )
        .unwrap();
        assert!((a.qdot - b.qdot).amax() < 1e-9, "{} vs {}", a.qdot, b.qdot);
        assert!((a.k_dot - b.k_dot).abs() < 1e-6 * a.k_dot.abs().max(1.0));
        assert!((s1.k_cms - s2.k_cms).abs() < 1e-9);
    }

    /// AxisFree: J_t is J with the rotation about the flange z left out, its null space is
    /// 2-D and orthonormal, the axis error matches the rotation error off the axis, and a
    /// spin about the flange axis is in the null space.
    #[test]
    fn the_axis_free_task_leaves_the_spin_about_the_peg_free() {
        let model = teleimp_robot_model::lwr4plus();
        let q = V7::from(Q);
        let mut d = LwrData::default();
        forward_kinematics(&model, &mut d, &q);
        let j = frame_jacobian(&model, &d, model.tip);
        let x = frame_pose(&model, &d, model.tip);
        let x_d = reference(&model, &q);
        let (jt, et) = task(Task::AxisFree, &j, &x, &x_d);
        assert_eq!((jt.nrows(), jt.ncols(), et.len()), (5, 7, 5));
        let n = null_basis(&jt).unwrap();
        assert_eq!(n.ncols(), 2);
        assert!((n.transpose() * &n - DMatrix::identity(2, 2)).amax() < 1e-9);
        assert!((&jt * &n).amax() < 1e-9);
        // A joint velocity spinning the flange about its own z axis only: J qdot = (0, w z).
        let z = x.rotation * Vector3::z();
        let twist = Vector6::new(0.0, 0.0, 0.0, z.x, z.y, z.z);
        let jf = DMatrix::from_fn(6, 7, |r, c| j[(r, c)]);
        let spin = jf.clone().pseudo_inverse(1e-12).unwrap()
            * DVector::from_column_slice(twist.as_slice());
        assert!(
            (&jt * &spin).amax() < 1e-9,
            "a spin about the axis moves the task"
        );
        // The small rotation error of the reference, off the axis, by both measures.
        let e = pose_error(&x_d, &x);
        let off_axis = e.fixed_rows::<3>(3) - z * z.dot(&e.fixed_rows::<3>(3));
        let r = x.rotation.to_rotation_matrix();
        for (i, axis) in [0usize, 1].iter().enumerate() {
            let a: Vector3<f64> = r.matrix().column(*axis).into_owned();
            assert!(
                (et[3 + i] - a.dot(&off_axis)).abs() < 2e-4,
                "{} vs {}",
                et[3 + i],
                a.dot(&off_axis)
            );
        }
    }
}
