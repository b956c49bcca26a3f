//! The minimum-effort null-space controller (eq. 3-5): keep the flange on its reference
//! while the redundancy descends the gravity-torque cost C_g.

use nalgebra::{Matrix6, Vector6};
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, gravity_derivative, gravity_torque, pose_error,
    Jacobian, LwrModel,
};

use crate::limits::null_space_share;
use crate::{At, M7, V7};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinEffortParams {
    /// W = diag(w) of eq. 3. CHOICE default: 1 / tau_max,i^2.
    pub w: V7,
    /// CLIK gain on the pose error, 1/s (stable Euler step needs 0 < k_p dt < 2).
    pub k_p: f64,
    /// Gradient gain alpha of the null-space descent.
    pub alpha: f64,
    /// Joint speed cap, as a fraction of each joint's velocity limit.
    pub speed_fraction: f64,
    /// Below this smallest singular value of J the motion part uses damped least squares.
    pub sigma_min: f64,
    /// Damping of those least squares.
    pub dls_lambda: f64,
}

impl MinEffortParams {
    pub fn for_model(model: &LwrModel) -> Self {
        Self {
            w: model.effort_limits().map(|t| 1.0 / (t * t)),
            k_p: 100.0,
            alpha: 100.0,
            speed_fraction: 0.3,
            sigma_min: 0.05,
            dls_lambda: 0.05,
        }
    }
}

/// C_g = tau_g^T W tau_g (eq. 3).
pub fn effort_cost(tau_g: &V7, w: &V7) -> f64 {
    tau_g.component_mul(w).dot(tau_g)
}

/// grad C_g = 2 H^T W tau_g, H = d tau_g / dq.
pub fn effort_gradient(h: &M7, tau_g: &V7, w: &V7) -> V7 {
    h.transpose() * tau_g.component_mul(w) * 2.0
}

/// What one step gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinEffortStep {
    /// The next joint command q_e.
    pub q: V7,
    pub qdot: V7,
    /// C_g and its gradient at the step's start.
    pub cost: f64,
    pub gradient: V7,
    /// The pose error (position, rotation vector) at the step's start.
    pub pose_error: Vector6<f64>,
    /// Damped least squares were used (near a singularity).
    pub damped: bool,
}

/// J^+ for the motion part: the Moore-Penrose pseudo-inverse (D = I), or damped least
/// squares when the smallest singular value of J is below `sigma_min`. Returns it with the
/// null-space projector I - J^+ J and whether it was damped.
pub fn motion_inverse(
    j: &Jacobian<7>,
    sigma_min: f64,
    lambda: f64,
) -> (nalgebra::SMatrix<f64, 7, 6>, M7, bool) {
    let jjt = j * j.transpose();
    let s_min = jjt.symmetric_eigenvalues().min().max(0.0).sqrt();
    let damped = s_min < sigma_min;
    let reg = if damped { lambda * lambda } else { 0.0 };
    let inv = (jjt + Matrix6::identity() * reg)
        .cholesky()
        .map(|c| c.inverse())
        .unwrap_or_else(Matrix6::zeros);
    let j_pinv = j.transpose() * inv;
    (j_pinv, M7::identity() - j_pinv * j, damped)
}

/// qdot = motion + the share of `null_step` that keeps every joint inside its limits
/// ([`crate::limits`]; the task's motion is left whole), capped uniformly to
/// `speed_fraction` of each joint's velocity limit.
pub fn limited_qdot(
    model: &LwrModel,
    q: &V7,
    motion: &V7,
    null_step: &V7,
    p: &MinEffortParams,
    dt: f64,
) -> V7 {
    let share = null_space_share(
        q,
        motion,
        null_step,
        &model.lower_limits(),
        &model.upper_limits(),
        dt,
    );
    let mut qdot = motion + null_step * share;
    let vmax = model.velocity_limits() * p.speed_fraction;
    let over = (0..7).map(|i| qdot[i].abs() / vmax[i]).fold(0.0, f64::max);
    if over > 1.0 {
        qdot /= over;
    }
    qdot
}

/// One step of eq. 5, FIX (the printed "+ grad" climbs the cost):
/// qdot_e = J^+ (xdot_d + K_p e_p) - alpha (I - J^+ J) grad C_g,
/// its null-space part shortened near a joint limit ([`crate::limits`]), capped uniformly to
/// the joint speed limit, then q_e = q + qdot_e dt.
pub fn min_effort_step(at: At<'_>, xdot_d: &Vector6<f64>, p: &MinEffortParams) -> MinEffortStep {
    let At {
        model,
        data,
        q,
        x_d,
        dt,
    } = at;
    forward_kinematics(model, data, q);
    let j = frame_jacobian(model, data, model.tip);
    let tau_g = gravity_torque(model, data);
    let h = gravity_derivative(model, data);
    let cost = effort_cost(&tau_g, &p.w);
    let gradient = effort_gradient(&h, &tau_g, &p.w);
    let e_p = pose_error(x_d, &frame_pose(model, data, model.tip));
    let (j_pinv, null, damped) = motion_inverse(&j, p.sigma_min, p.dls_lambda);
    let motion = j_pinv * (xdot_d + e_p * p.k_p);
    let null_step = -(null * gradient * p.alpha);
    let qdot = limited_qdot(model, q, &motion, &null_step, p, dt);
    MinEffortStep {
        q: q + qdot * dt,
        qdot,
        cost,
        gradient,
        pose_error: e_p,
        damped,
    }
}
