//! The algorithms, each one pass over the chain, named after the textbook algorithm.
//! All run on a [`Data`] filled by [`forward_kinematics`] for the same configuration.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
    Vector6,
};

use crate::model::{Data, FrameId, Model};

/// A 6xN Jacobian, rows (vx vy vz wx wy wz).
pub type Jacobian<const N: usize> = SMatrix<f64, 6, N>;

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Forward kinematics: world frames, axes, joint origins and centres of mass of every body
/// for the configuration `q`, and the subtree masses and first moments gravity needs.
pub fn forward_kinematics<const N: usize>(
    model: &Model<N>,
    data: &mut Data<N>,
    q: &SVector<f64, N>,
) {
    data.q = *q;
    let mut parent = Isometry3::identity();
    for i in 0..N {
        let joint = &model.joints[i];
        let frame = parent * joint.placement;
        data.origin[i] = frame.translation.vector;
        data.axis[i] = frame.rotation * joint.axis.into_inner();
        let rotation = UnitQuaternion::from_axis_angle(&joint.axis, q[i]);
        let body = frame * Isometry3::from_parts(Translation3::identity(), rotation);
        data.body_pose[i] = body;
        data.com[i] = (body * Point3::from(model.bodies[i].com)).coords;
        parent = body;
    }
    let (mut mass, mut moment) = (0.0, Vector3::zeros());
    for i in (0..N).rev() {
        mass += model.bodies[i].mass;
        moment += model.bodies[i].mass * data.com[i];
        data.subtree_mass[i] = mass;
        data.subtree_moment[i] = moment;
    }
}

/// World pose of a named frame.
pub fn frame_pose<const N: usize>(
    model: &Model<N>,
    data: &Data<N>,
    frame: FrameId,
) -> Isometry3<f64> {
    let f = &model.frames[frame];
    match f.parent {
        Some(j) => data.body_pose[j] * f.placement,
        None => f.placement,
    }
}

/// Geometric Jacobian of a point `p` (world coordinates) attached to the body of joint
/// `link`: column j <= link is [z_j x (p - o_j); z_j], the others are zero.
pub fn jacobian<const N: usize>(
    data: &Data<N>,
    link: Option<usize>,
    p: &Vector3<f64>,
) -> Jacobian<N> {
    let mut j = Jacobian::<N>::zeros();
    if let Some(link) = link {
        for c in 0..=link {
            let z = data.axis[c];
            j.fixed_view_mut::<3, 1>(0, c)
                .copy_from(&z.cross(&(p - data.origin[c])));
            j.fixed_view_mut::<3, 1>(3, c).copy_from(&z);
        }
    }
    j
}

/// Jacobian of a named frame at its origin (the flange Jacobian for `model.tip`).
pub fn frame_jacobian<const N: usize>(
    model: &Model<N>,
    data: &Data<N>,
    frame: FrameId,
) -> Jacobian<N> {
    let p = frame_pose(model, data, frame).translation.vector;
    jacobian(data, model.frames[frame].parent, &p)
}

/// Linear Jacobian of body `k`'s centre of mass: J_com,k of eq. 4.
pub fn com_jacobian<const N: usize>(data: &Data<N>, k: usize) -> SMatrix<f64, 3, N> {
    jacobian(data, Some(k), &data.com[k])
        .fixed_rows::<3>(0)
        .into_owned()
}

/// dJ/dq_i for every i, of the Jacobian of point `p` attached to the body of `link`.
///
/// Rotating joint i turns everything downstream about z_i:
/// for i <= j: d col_j = [z_i x (z_j x (p - o_j)); z_i x z_j];
/// for j < i <= link: only p moves, d col_j = [z_j x (z_i x (p - o_i)); 0];
/// for i > link: zero.
pub fn jacobian_derivatives<const N: usize>(
    data: &Data<N>,
    link: usize,
    p: &Vector3<f64>,
) -> [Jacobian<N>; N] {
    let mut d = [Jacobian::<N>::zeros(); N];
    for (i, di) in d.iter_mut().enumerate().take(link + 1) {
        let zi = data.axis[i];
        for c in 0..=link {
            let zc = data.axis[c];
            let (lin, ang) = if i <= c {
                (zi.cross(&zc.cross(&(p - data.origin[c]))), zi.cross(&zc))
            } else {
                (zc.cross(&zi.cross(&(p - data.origin[i]))), Vector3::zeros())
            };
            di.fixed_view_mut::<3, 1>(0, c).copy_from(&lin);
            di.fixed_view_mut::<3, 1>(3, c).copy_from(&ang);
        }
    }
    d
}

/// s_i = sum_{k >= i} m_k (c_k - o_i): the subtree's first moment about joint i.
fn subtree_lever<const N: usize>(data: &Data<N>, i: usize) -> Vector3<f64> {
    data.subtree_moment[i] - data.subtree_mass[i] * data.origin[i]
}

/// Generalized gravity tau_g (eq. 4, tau_g = sum_k J_com,k^T m_k g0 with g0 = -gravity):
/// tau_g,i = -g . (z_i x s_i). The torque that holds the robot still.
pub fn gravity_torque<const N: usize>(model: &Model<N>, data: &Data<N>) -> SVector<f64, N> {
    SVector::from_fn(|i, _| {
        -model
            .gravity
            .dot(&data.axis[i].cross(&subtree_lever(data, i)))
    })
}

/// H = d tau_g / dq, analytically (symmetric: the Hessian of the potential energy).
/// For j <= i, rotating joint j turns z_i and s_i: H_ij = -g . (z_j x (z_i x s_i)).
/// For j > i, it turns only the part of s_i beyond j: H_ij = -g . (z_i x (z_j x s_j)).
pub fn gravity_derivative<const N: usize>(model: &Model<N>, data: &Data<N>) -> SMatrix<f64, N, N> {
    let g = model.gravity;
    let mut h = SMatrix::zeros();
    for i in 0..N {
        let zi_si = data.axis[i].cross(&subtree_lever(data, i));
        for j in 0..=i {
            let v = -g.dot(&data.axis[j].cross(&zi_si));
            h[(i, j)] = v;
            h[(j, i)] = v;
        }
    }
    h
}

/// World-frame spatial inertia of body `k` about the world origin, for twists (w, v_O).
fn spatial_inertia<const N: usize>(model: &Model<N>, data: &Data<N>, k: usize) -> Matrix6<f64> {
    let b = &model.bodies[k];
    let r = data.body_pose[k].rotation.to_rotation_matrix();
    let ic = r.matrix() * b.inertia * r.matrix().transpose();
    let cx = skew(&data.com[k]);
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(ic - b.mass * cx * cx));
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(b.mass * cx));
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-b.mass * cx));
    m.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * b.mass));
    m
}

/// Composite Rigid Body Algorithm: the joint-space mass matrix M(q).
/// M_ij = S_i^T I^c_max(i,j) S_j with S_j = [z_j; o_j x z_j] the joint's world twist and
/// I^c_j the composite inertia of the bodies from j to the tip.
pub fn crba<const N: usize>(model: &Model<N>, data: &Data<N>) -> SMatrix<f64, N, N> {
    let s: [Vector6<f64>; N] = core::array::from_fn(|j| {
        let z = data.axis[j];
        let mut v = Vector6::zeros();
        v.fixed_rows_mut::<3>(0).copy_from(&z);
        v.fixed_rows_mut::<3>(3)
            .copy_from(&data.origin[j].cross(&z));
        v
    });
    let mut m = SMatrix::zeros();
    let mut composite = Matrix6::zeros();
    for j in (0..N).rev() {
        composite += spatial_inertia(model, data, j);
        let f = composite * s[j];
        for i in 0..=j {
            let v = s[i].dot(&f);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    m
}

/// Recursive Newton-Euler Algorithm in the world frame: the torques that give `qdd` at
/// velocity `qd`, gravity included (tau = M qdd + c(q, qd) + tau_g).
pub fn rnea<const N: usize>(
    model: &Model<N>,
    data: &Data<N>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
) -> SVector<f64, N> {
    // Forward pass: angular velocity and acceleration of each body, acceleration of its
    // centre of mass. Gravity enters as an upward acceleration of the base.
    let mut w = [Vector3::zeros(); N];
    let mut dw = [Vector3::zeros(); N];
    let mut ac = [Vector3::zeros(); N];
    let (mut w_p, mut dw_p, mut a_p, mut r_p) = (
        Vector3::zeros(),
        Vector3::zeros(),
        -model.gravity,
        Vector3::zeros(),
    );
    for i in 0..N {
        let z = data.axis[i];
        let o = data.origin[i];
        let d = o - r_p;
        let a_o = a_p + dw_p.cross(&d) + w_p.cross(&w_p.cross(&d));
        w[i] = w_p + z * qd[i];
        dw[i] = dw_p + z * qdd[i] + w_p.cross(&(z * qd[i]));
        let rc = data.com[i] - o;
        ac[i] = a_o + dw[i].cross(&rc) + w[i].cross(&w[i].cross(&rc));
        (w_p, dw_p, a_p, r_p) = (w[i], dw[i], a_o, o);
    }
    // Backward pass: force and moment (about o_i) each joint transmits.
    let mut tau = SVector::zeros();
    let (mut f_next, mut n_next, mut o_next) =
        (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
    for i in (0..N).rev() {
        let b = &model.bodies[i];
        let r = data.body_pose[i].rotation.to_rotation_matrix();
        let inertia = r.matrix() * b.inertia * r.matrix().transpose();
        let o = data.origin[i];
        let f_body = b.mass * ac[i];
        let f = f_body + f_next;
        let n = inertia * dw[i]
            + w[i].cross(&(inertia * w[i]))
            + (data.com[i] - o).cross(&f_body)
            + n_next
            + (o_next - o).cross(&f_next);
        tau[i] = data.axis[i].dot(&n);
        (f_next, n_next, o_next) = (f, n, o);
    }
    tau
}

/// Coriolis, centrifugal and gravity torques c(q, qd) + tau_g: RNEA at zero acceleration.
pub fn bias_forces<const N: usize>(
    model: &Model<N>,
    data: &Data<N>,
    qd: &SVector<f64, N>,
) -> SVector<f64, N> {
    rnea(model, data, qd, &SVector::zeros())
}

/// Mass and world centre of mass of the whole robot (fixed base and payload included).
pub fn center_of_mass<const N: usize>(model: &Model<N>, data: &Data<N>) -> (f64, Vector3<f64>) {
    let mass = model.base_body.mass + data.subtree_mass[0];
    let moment = model.base_body.mass * model.base_body.com + data.subtree_moment[0];
    (
        mass,
        if mass > 0.0 {
            moment / mass
        } else {
            Vector3::zeros()
        },
    )
}

/// Weighted pseudo-inverse J# = W^-1 J^T (J W^-1 J^T)^-1 for a diagonal weight W, given as
/// the diagonal of W^-1. None when J W^-1 J^T is not positive definite (a singularity).
pub fn weighted_pseudo_inverse<const N: usize>(
    j: &Jacobian<N>,
    w_inv: &SVector<f64, N>,
) -> Option<SMatrix<f64, N, 6>> {
    let jw = SMatrix::<f64, 6, N>::from_fn(|r, c| j[(r, c)] * w_inv[c]);
    let a = jw * j.transpose();
    let chol = a.cholesky()?;
    // (A^-1 J W^-1)^T = W^-1 J^T A^-1, since A is symmetric.
    Some(chol.solve(&jw).transpose())
}

/// The 6-D pose error of `x` with respect to `x_d`: position difference and the rotation
/// vector of R_d R^T, both in the base frame.
pub fn pose_error(x_d: &Isometry3<f64>, x: &Isometry3<f64>) -> Vector6<f64> {
    let mut e = Vector6::zeros();
    e.fixed_rows_mut::<3>(0)
        .copy_from(&(x_d.translation.vector - x.translation.vector));
    e.fixed_rows_mut::<3>(3)
        .copy_from(&(x_d.rotation * x.rotation.inverse()).scaled_axis());
    e
}

/// Closed-loop inverse kinematics with damped least squares: from `q0`, moves until
/// `frame`'s pose is `target` (error norm below 1e-10) or `iterations` are spent. Each
/// iteration's error is capped (5 cm, 0.2 rad) and the configuration is kept inside the
/// joint limits, so the solution stays near `q0` on the same branch. Returns the
/// configuration, or the residual error norm if it did not converge.
pub fn inverse_kinematics<const N: usize>(
    model: &Model<N>,
    data: &mut Data<N>,
    q0: &SVector<f64, N>,
    frame: FrameId,
    target: &Isometry3<f64>,
    iterations: usize,
) -> Result<SVector<f64, N>, f64> {
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let mut q = *q0;
    let mut err = f64::INFINITY;
    for _ in 0..iterations {
        forward_kinematics(model, data, &q);
        let mut e = pose_error(target, &frame_pose(model, data, frame));
        err = e.norm();
        if err < 1e-10 {
            return Ok(q);
        }
        let (p, r) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
        if p > 0.05 {
            e.fixed_rows_mut::<3>(0).scale_mut(0.05 / p);
        }
        if r > 0.2 {
            e.fixed_rows_mut::<3>(3).scale_mut(0.2 / r);
        }
        let j = frame_jacobian(model, data, frame);
        let damped = j * j.transpose() + Matrix6::identity() * 1e-6;
        let Some(chol) = damped.cholesky() else { break };
        q += j.transpose() * chol.solve(&e);
        q = q.zip_zip_map(&lower, &upper, |v, lo, hi| v.clamp(lo, hi));
    }
    Err(err)
}
