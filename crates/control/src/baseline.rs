//! The original Tele-Impedance: the human's endpoint stiffness realised by Cartesian
//! stiffness control, run as joint impedance with zero joint stiffness and the additional
//! torque tau = J^T K_h e_x - J^T D_c J qd (the robot compensates gravity itself). The
//! realised endpoint stiffness is K_h exactly.

use nalgebra::{Isometry3, SMatrix, Vector6};
use teleimp_robot_model::{
    crba, forward_kinematics, frame_jacobian, frame_pose, pose_error, LwrData, LwrModel,
};

use crate::{M6, V7};

/// tau_add for the measured state (q, qd): stiffness K_h on the pose error to x_d, damping
/// D_c = 2 zeta sqrt(K_h,ii Lambda_ii) on the flange twist, clipped to the torque limits.
pub fn cartesian_stiffness_torque(
    model: &LwrModel,
    data: &mut LwrData,
    q: &V7,
    qd: &V7,
    x_d: &Isometry3<f64>,
    k_h: &M6,
    zeta: f64,
) -> V7 {
    forward_kinematics(model, data, q);
    let j = frame_jacobian(model, data, model.tip);
    let e_x = pose_error(x_d, &frame_pose(model, data, model.tip));
    let m = crba(model, data);
    let lambda = m
        .cholesky()
        .map(|c| j * c.solve(&j.transpose()))
        .and_then(|x| x.try_inverse())
        .unwrap_or_else(SMatrix::zeros);
    let twist = j * qd;
    let damping = Vector6::from_fn(|i, _| {
        2.0 * zeta * (k_h[(i, i)].max(0.0) * lambda[(i, i)].max(0.0)).sqrt() * twist[i]
    });
    let tau = j.transpose() * (k_h * e_x - damping);
    let effort = model.effort_limits();
    tau.zip_map(&effort, |t, l| t.clamp(-l, l))
}
