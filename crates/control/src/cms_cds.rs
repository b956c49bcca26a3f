//! The CMS-CDS controller (eq. 6-15): one common-mode joint stiffness k_cms on fixed joint
//! scales K_s, plus the null space of the task, track the human's endpoint stiffness K_h.
//!
//! With K_c = k_cms K_s and the pseudo-inverse weighted by D = K_c, the realised endpoint
//! stiffness (J#)^T K_c J# (eq. 7) equals (J K_c^-1 J^T)^-1 and J# does not depend on
//! k_cms: K_real(q, k) = k M^-1 with M = J K_s^-1 J^T.

use nalgebra::{Matrix6, SMatrix, Vector2, Vector6};
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, jacobian_derivatives, pose_error, Jacobian,
    LwrData, LwrModel,
};

use crate::limits::null_space_share;
use crate::stiffness::{stiffness_error_norm, vect, Vect};
use crate::{At, M6, M7, V7};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CmsCdsParams {
    /// CLIK gain on the pose error, 1/s.
    pub k_p: f64,
    /// Gain K_ps on the stiffness error e_s, 1/s (eq. 15).
    pub k_ps: f64,
    /// Block weights of vect() entries (CHOICE: nominal magnitudes of N/m, N/rad, Nm/rad).
    pub weights: Vect,
    /// Column scale of k_cms in J_y (CHOICE), Nm/rad: makes lambda and k_cms comparable.
    pub k_nominal: f64,
    /// k_cms is kept within these bounds (safeguard), Nm/rad.
    pub k_min: f64,
    pub k_max: f64,
    /// CDS freezes (no null-space motion) when sigma_min(J K_s^-1/2) falls below this.
    pub sigma_min: f64,
    /// Cap of the null-space speed |lambda_dot|, rad/s.
    pub lambda_dot_max: f64,
    /// CHOICE of eq. 6: K_s normalised by its largest entry.
    pub normalise_k_s: bool,
}

impl Default for CmsCdsParams {
    fn default() -> Self {
        Self {
            k_p: 100.0,
            k_ps: 20.0,
            weights: crate::stiffness::block_weights(1000.0, 100.0, 20.0),
            k_nominal: 1000.0,
            k_min: 10.0,
            k_max: JOINT_STIFFNESS_MAX,
            sigma_min: 0.01,
            lambda_dot_max: 0.5,
            normalise_k_s: true,
        }
    }
}

/// The robot's highest joint stiffness, Nm/rad (KUKA LWR 4+: 5000).
const JOINT_STIFFNESS_MAX: f64 = teleimp_config::JointStiffness::MAX;

/// What the controller keeps between steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CmsCdsState {
    /// Diagonal of K_s (eq. 6), fixed at engagement.
    pub k_s: V7,
    pub k_cms: f64,
    /// Last null-space direction, to keep its sign continuous.
    pub n: V7,
}

/// diag(J^T K_h J), normalised (eq. 6); entries are kept positive (a joint whose scale
/// would be 0 gets a small floor so that K_s^-1 exists).
pub fn joint_scales(j: &Jacobian<7>, k_h: &M6, normalise: bool) -> V7 {
    let d = (j.transpose() * k_h * j).diagonal();
    let max = d.max();
    let scaled = if normalise && max > 0.0 { d / max } else { d };
    let floor = if normalise { 1e-3 } else { 1e-3 * max.max(1.0) };
    scaled.map(|v| v.max(floor))
}

/// M = J K_s^-1 J^T, its inverse and the weighted pseudo-inverse J# = K_s^-1 J^T M^-1.
pub struct Weighted {
    pub m_inv: M6,
    pub j_sharp: SMatrix<f64, 7, 6>,
    /// sigma_min(J K_s^-1/2) = sqrt(lambda_min(M)).
    pub sigma_min: f64,
}

pub fn weighted(j: &Jacobian<7>, k_s: &V7) -> Option<Weighted> {
    let w_inv = k_s.map(|v| 1.0 / v);
    let jw = SMatrix::<f64, 6, 7>::from_fn(|r, c| j[(r, c)] * w_inv[c]);
    let m = jw * j.transpose();
    let sigma_min = m.symmetric_eigenvalues().min().max(0.0).sqrt();
    let m_inv = m.cholesky()?.inverse();
    Some(Weighted {
        m_inv,
        j_sharp: jw.transpose() * m_inv,
        sigma_min,
    })
}

/// K_real = k M^-1 (eq. 7).
pub fn realised_stiffness(w: &Weighted, k_cms: f64) -> M6 {
    w.m_inv * k_cms
}

/// dJ#/dq_i, eq. 9 in its weighted form (Golub-Pereyra):
/// dJ# = -J# dJ J# + (I - J# J) K_s^-1 dJ^T M^-1.
pub fn pinv_derivative(
    j: &Jacobian<7>,
    dj: &Jacobian<7>,
    k_s: &V7,
    w: &Weighted,
) -> SMatrix<f64, 7, 6> {
    let ks_inv_djt = SMatrix::<f64, 7, 6>::from_fn(|r, c| dj[(c, r)] / k_s[r]);
    -w.j_sharp * dj * w.j_sharp + (M7::identity() - w.j_sharp * j) * ks_inv_djt * w.m_inv
}

/// J_qc (eq. 10-11): column i = vect(-k [M^-1 dJ_i J# + (M^-1 dJ_i J#)^T]), the change of
/// vect(K_real) per unit q_i. (In eq. 10 the null-space term of eq. 9 cancels.)
pub fn j_qc(dj: &[Jacobian<7>; 7], w: &Weighted, k_cms: f64) -> SMatrix<f64, 21, 7> {
    let mut out = SMatrix::<f64, 21, 7>::zeros();
    for (i, dji) in dj.iter().enumerate() {
        let x = w.m_inv * dji * w.j_sharp;
        out.set_column(i, &vect(&(-(x + x.transpose()) * k_cms)));
    }
    out
}

/// The unit vector spanning ker J for a full-rank 6x7 J: the generalised cross product,
/// n_i = (-1)^i det(J without column i), normalised.
pub fn null_vector(j: &Jacobian<7>) -> V7 {
    let n = V7::from_fn(|i, _| {
        let minor = Matrix6::from_fn(|r, c| j[(r, if c < i { c } else { c + 1 })]);
        if i % 2 == 0 {
            minor.determinant()
        } else {
            -minor.determinant()
        }
    });
    let norm = n.norm();
    if norm > 0.0 {
        n / norm
    } else {
        n
    }
}

/// The least-squares rate of k_cms for the weighted right-hand side `rhs` of eq. 15 with
/// J_k = vect(M^-1): <J_k, rhs>_W / <J_k, J_k>_W.
pub fn k_rate(j_k: &Vect, rhs: &Vect, weights: &Vect) -> f64 {
    let b = j_k.component_mul(weights);
    b.dot(&rhs.component_mul(weights)) / b.dot(&b)
}

/// One step's least squares of eq. 15, as [`limit_self_motion`] needs it: the right-hand
/// side K_h_dot' + K_ps e_s, J_k = vect(M^-1), the change of vect(K_real) that the
/// null-space step makes (J_qc times it), the k_dot fitted with it, and the share of the
/// step the robot executes (`xi`, see [`cms_cds_step`]).
pub struct SelfMotionFit {
    pub rhs: Vect,
    pub j_k: Vect,
    pub moved: Vect,
    pub k_dot: f64,
    pub xi: f64,
}

/// Near a joint limit the self-motion `null_step` is shortened ([`null_space_share`]).
/// The limit holds back the posture, not k_cms: k_dot is fitted again to what the
/// shortened step leaves of eq. 15 (scaling it with the share froze k_cms while the
/// self-motion stood at a limit). So is it where the soft switch passes on only the share
/// xi of q_c's self-motion: with the rest fitted as if it happened, k_cms settled where
/// the unexecuted lambda_dot would have made the error zero, not at the posture the robot
/// is in. Returns the share of `null_step` kept and k_dot.
pub fn limit_self_motion(
    model: &LwrModel,
    q: &V7,
    motion: &V7,
    null_step: &V7,
    fit: &SelfMotionFit,
    weights: &Vect,
    dt: f64,
) -> (f64, f64) {
    let share = null_space_share(
        q,
        motion,
        null_step,
        &model.lower_limits(),
        &model.upper_limits(),
        dt,
    );
    let executed = share * fit.xi.clamp(0.0, 1.0);
    if executed < 1.0 {
        let left = fit.rhs - fit.moved * executed;
        (share, k_rate(&fit.j_k, &left, weights))
    } else {
        (share, fit.k_dot)
    }
}

/// The CMS-only least-squares fit: k = <vect K_h, b>_W / <b, b>_W with b = vect(M^-1).
pub fn fit_k_cms(k_h: &M6, w: &Weighted, weights: &Vect) -> f64 {
    let b = vect(&w.m_inv).component_mul(weights);
    let a = vect(k_h).component_mul(weights);
    a.dot(&b) / b.dot(&b)
}

impl CmsCdsState {
    /// Engages the controller at q (eq. 6): K_s once, and the least-squares k_cms.
    pub fn engage(
        model: &LwrModel,
        data: &mut LwrData,
        q: &V7,
        k_h: &M6,
        p: &CmsCdsParams,
    ) -> Option<Self> {
        forward_kinematics(model, data, q);
        let j = frame_jacobian(model, data, model.tip);
        let k_s = joint_scales(&j, k_h, p.normalise_k_s);
        let w = weighted(&j, &k_s)?;
        Some(Self {
            k_s,
            k_cms: fit_k_cms(k_h, &w, &p.weights).clamp(p.k_min, p.k_max),
            n: null_vector(&j),
        })
    }

    /// The joint stiffness sent to the robot, K_c = k_cms K_s.
    pub fn joint_stiffness(&self) -> V7 {
        self.k_s * self.k_cms
    }
}

/// The stiffness a CMS-CDS step tracks: the human's K_h, its rate K_h_dot, and xi, the
/// share of q_c in the command the step starts from (eq. 17 as executed: 1 where q_c
/// commands alone).
#[derive(Debug, Clone, Copy)]
pub struct Desired<'a> {
    pub k_h: &'a M6,
    pub k_h_dot: &'a M6,
    pub xi: f64,
}

/// What one step gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CmsCdsStep {
    /// The next joint command q_c.
    pub q: V7,
    pub qdot: V7,
    pub k_cms: f64,
    pub lambda_dot: f64,
    pub k_dot: f64,
    /// Weighted |vect(K_h - K_real)| at the step's start.
    pub stiffness_error: f64,
    pub pose_error: Vector6<f64>,
    /// CDS was frozen (near a singularity of J K_s^-1/2).
    pub frozen: bool,
}

/// One step of eq. 12-15 from q with the desired K_h and its rate K_h_dot:
/// qdot_c = J# K_p e_p + n lambda_dot (eq. 12, FIX: n spans ker J);
/// K_h_dot' = vect(K_h_dot) - J_qc J# K_p e_p (eq. 13-14);
/// J_y = [J_qc n, J_k], ydot = J_y^+ (K_h_dot' + K_ps e_s) (eq. 15),
/// weighted and column-scaled (CHOICE), then the safeguards: k_cms bounds, a cap on
/// lambda_dot that scales the whole ydot, a joint limit that shortens lambda_dot
/// ([`crate::limits`]) with k_dot fitted again to what is left, and CDS frozen near
/// singularities (CMS alone then).
/// `xi` is the share of q_c in the command q starts from (eq. 17: the bridge sends
/// (1 - xi) q_e + xi q_c; 1 where q_c commands alone): k_dot is fitted to the self-motion
/// the robot executes, so with xi = 0 k_cms tracks K_h at the posture min-effort chooses
/// (CMS alone) and the null-space step is only proposed.
/// None if J K_s^-1 J^T is singular (the arm is stretched): hold still.
pub fn cms_cds_step(
    at: At<'_>,
    state: &mut CmsCdsState,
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
    let e_p = pose_error(x_d, &flange);
    let motion = w.j_sharp * (e_p * p.k_p);

    let s = &p.weights;
    let e_s = vect(&(k_h - realised_stiffness(&w, state.k_cms)));
    let j_k = vect(&w.m_inv);
    let frozen = w.sigma_min < p.sigma_min;
    // ydot of eq. 15, with what is left to fit once lambda_dot is known: the right-hand
    // side and the column of lambda in J_y (zero when frozen).
    let (lambda_dot, k_dot, rhs, j_lambda) = if frozen {
        // CMS alone: the least-squares rate of k_cms.
        let rhs = vect(k_h_dot) + e_s * p.k_ps;
        (0.0, k_rate(&j_k, &rhs, s), rhs, Vect::zeros())
    } else {
        let dj = jacobian_derivatives(data, 6, &flange.translation.vector);
        let jqc = j_qc(&dj, &w, state.k_cms);
        let mut n = null_vector(&j);
        if n.dot(&state.n) < 0.0 {
            n = -n;
        }
        state.n = n;
        let k_h_dot_prime = vect(k_h_dot) - jqc * motion;
        let j_lambda = jqc * n;
        // Weighted rows, scaled columns: A z = b with y_dot = diag(1, k_nominal) z.
        let a = SMatrix::<f64, 21, 2>::from_columns(&[
            j_lambda.component_mul(s),
            j_k.component_mul(s) * p.k_nominal,
        ]);
        let rhs = k_h_dot_prime + e_s * p.k_ps;
        let b = rhs.component_mul(s);
        let ata = a.transpose() * a + nalgebra::Matrix2::identity() * 1e-12;
        let z: Vector2<f64> = ata.try_inverse()? * (a.transpose() * b);
        // The cap on |lambda_dot| scales the whole ydot, keeping its direction: clipping
        // lambda_dot alone leaves k_dot sized for the unclipped lambda_dot, and the error
        // rises before it falls.
        let scale = (p.lambda_dot_max / z[0].abs()).min(1.0);
        (z[0] * scale, z[1] * p.k_nominal * scale, rhs, j_lambda)
    };
    let (share, k_dot) = limit_self_motion(
        model,
        q,
        &motion,
        &(state.n * lambda_dot),
        &SelfMotionFit {
            rhs,
            j_k,
            moved: j_lambda * lambda_dot,
            k_dot,
            xi,
        },
        s,
        dt,
    );
    let lambda_dot = lambda_dot * share;
    let qdot = motion + state.n * lambda_dot;
    let stiffness_error = stiffness_error_norm(k_h, &realised_stiffness(&w, state.k_cms), s);
    state.k_cms = (state.k_cms + k_dot * dt).clamp(p.k_min, p.k_max);
    Some(CmsCdsStep {
        q: q + qdot * dt,
        qdot,
        k_cms: state.k_cms,
        lambda_dot,
        k_dot,
        stiffness_error,
        pose_error: e_p,
        frozen,
    })
}

/// The CMS-only variant: k_cms fitted by least squares at every step, no null-space
/// motion (qdot = J# K_p e_p).
pub fn cms_only_step(
    at: At<'_>,
    state: &mut CmsCdsState,
    k_h: &M6,
    p: &CmsCdsParams,
) -> Option<CmsCdsStep> {
    let At {
        model,
        data,
        q,
        x_d,
        dt,
    } = at;
    forward_kinematics(model, data, q);
    let j = frame_jacobian(model, data, model.tip);
    let w = weighted(&j, &state.k_s)?;
    let e_p = pose_error(x_d, &frame_pose(model, data, model.tip));
    let qdot = w.j_sharp * (e_p * p.k_p);
    let k = fit_k_cms(k_h, &w, &p.weights).clamp(p.k_min, p.k_max);
    let k_dot = (k - state.k_cms) / dt;
    state.k_cms = k;
    Some(CmsCdsStep {
        q: q + qdot * dt,
        qdot,
        k_cms: k,
        lambda_dot: 0.0,
        k_dot,
        stiffness_error: stiffness_error_norm(k_h, &realised_stiffness(&w, k), &p.weights),
        pose_error: e_p,
        frozen: false,
    })
}
