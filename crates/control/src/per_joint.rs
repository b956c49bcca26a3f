//! Beyond the paper: every joint its own stiffness. K_c = diag(k_1..k_7) instead of eq. 6's
//! k_cms K_s, fitted every step to the human's K_h, while the null space descends the error
//! of that fit (docs/PER_JOINT.md).
//!
//! With K_c diagonal the realised endpoint stiffness is still eq. 7's
//! K_real(q, k) = (J K_c^-1 J^T)^-1 = M^-1, M = sum_i J_i J_i^T / k_i (J_i column i of J),
//! and the error is eq. 15's, weighted as CMS-CDS weights it (printed: all weights 1):
//! E(q, k) = |S vect(K_h - K_real(q, k))|^2.
//!
//! - **The fit** (eq. P1): min over k of E(q, k) with each k_i in [k_min, k_max] and within
//!   k_dot_max dt of the previous step's (the rate limit): a projected Gauss-Newton solve
//!   of [`ITERATIONS`] iterations, warm-started from the previous k. Its Jacobian is exact:
//!   dK_real/dk_i = u_i u_i^T with u_i = K_real J_i / k_i (from dM^-1 = -M^-1 dM M^-1). A
//!   bound is held when the step would leave the box through it; each iteration is damped
//!   (Levenberg-Marquardt) and halved until E does not rise, so the fit never ends worse
//!   than it began.
//! - **The null space** (eq. P2): qdot = J# K_p e_p + n lambda_dot, J# weighted by K_c
//!   as in CMS-CDS (eq. 7's J#, so the motion does not change K_real's weighting), n the
//!   unit vector of ker J, and lambda_dot = -k_ns <n, dE*/dq> / E*, the descent of ln E*
//!   (so that k_ns does not depend on the norm's scale), capped to lambda_dot_max and
//!   shortened near a joint limit ([`crate::limits`]). E*(q) = min_k E(q, k) is the
//!   fitted error; by the envelope theorem its gradient is the partial one at the fit,
//!   dE*/dq = dE/dq (q, k*) (the bounds do not depend on q), with
//!   dK_real/dq_j = -(X_j + X_j^T), X_j = K_real dJ_j K_c^-1 J^T K_real (eq. P3).
//!
//! What this is not: the paper's controller ([`crate::cms_cds`] is), nor the live
//! solver's shell (it is driven through [`crate::solvers`]).

use nalgebra::{Cholesky, SMatrix, Vector6};
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, jacobian_derivatives, pose_error, Jacobian, LwrData,
    LwrModel,
};

use crate::cms_cds::null_vector;
use crate::limits::null_space_share;
use crate::stiffness::{vect, Vect};
use crate::{At, M6, V7};

/// Gauss-Newton iterations of the fit per step (CHOICE: warm-started from the previous
/// step, whose K_h and q differ little, a few iterations track it; the count is fixed so
/// that the step's time is).
pub const ITERATIONS: usize = 4;

/// Halvings of a fit iteration's step that raised E before it is given up (CHOICE).
const HALVINGS: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJointParams {
    /// CLIK gain on the pose error, 1/s.
    pub k_p: f64,
    /// Block weights S of vect() entries, as CMS-CDS's.
    pub weights: Vect,
    /// Bounds of every k_i, Nm/rad (CHOICE k_min = 10; k_max the LWR's 5000).
    pub k_min: f64,
    pub k_max: f64,
    /// Rate limit of every k_i, Nm/rad/s (CHOICE: 5000, the whole range in about 1 s,
    /// the time an operator takes to co-contract).
    pub k_dot_max: f64,
    /// Gain of the null-space descent of ln E*, rad/s per unit of dln E*/dlambda (per rad).
    pub k_ns: f64,
    /// Cap of |lambda_dot|, rad/s.
    pub lambda_dot_max: f64,
    /// The null space freezes when sigma_min(J K_c^-1/2) falls below this.
    pub sigma_min: f64,
}

impl Default for PerJointParams {
    fn default() -> Self {
        let cms = crate::cms_cds::CmsCdsParams::default();
        Self {
            k_p: cms.k_p,
            weights: cms.weights,
            k_min: cms.k_min,
            k_max: cms.k_max,
            k_dot_max: 5000.0,
            k_ns: 10.0,
            lambda_dot_max: cms.lambda_dot_max,
            sigma_min: cms.sigma_min,
        }
    }
}

/// K_real = (J K_c^-1 J^T)^-1 for K_c = diag(k) (eq. 7), None if singular.
pub fn realised(j: &Jacobian<7>, k: &V7) -> Option<M6> {
    let jw = SMatrix::<f64, 6, 7>::from_fn(|r, c| j[(r, c)] / k[c]);
    Cholesky::new(jw * j.transpose()).map(|c| c.inverse())
}

/// E(q, k) = |S vect(K_h - K_real)|^2 for a K_real.
pub fn fit_error(k_h: &M6, k_real: &M6, weights: &Vect) -> f64 {
    vect(&(k_h - k_real)).component_mul(weights).norm_squared()
}

/// ||K_h - K_real||_F / ||K_h||_F: the relative error a lab reads (unweighted).
pub fn relative_error(k_h: &M6, k_real: &M6) -> f64 {
    (k_h - k_real).norm() / k_h.norm()
}

/// The fit of eq. P1 at J from `k` (the warm start) within [lo, hi] per joint: `iterations`
/// projected, damped Gauss-Newton steps. Returns k and its K_real, or None if K_real does
/// not exist at the start.
pub fn fit(
    j: &Jacobian<7>,
    k_h: &M6,
    weights: &Vect,
    k: &V7,
    (lo, hi): (&V7, &V7),
    iterations: usize,
) -> Option<(V7, M6)> {
    let mut k = k.zip_zip_map(lo, hi, |k, l, h| k.clamp(l, h));
    let mut k_real = realised(j, &k)?;
    let mut e = fit_error(k_h, &k_real, weights);
    for _ in 0..iterations {
        let r = vect(&(k_h - k_real)).component_mul(weights);
        // Column i: S vect(dK_real/dk_i) = S vect(u_i u_i^T), u_i = K_real J_i / k_i.
        let mut a = SMatrix::<f64, 21, 7>::zeros();
        for i in 0..7 {
            let u = k_real * j.column(i) / k[i];
            a.set_column(i, &vect(&(u * u.transpose())).component_mul(weights));
        }
        // E falls along +A^T r; a joint at a bound that this direction would push out of
        // the box is held there.
        let g = a.transpose() * r;
        let held = |i: usize| (k[i] <= lo[i] && g[i] < 0.0) || (k[i] >= hi[i] && g[i] > 0.0);
        let mut n = a.transpose() * a;
        let damping = 1e-9 * n.diagonal().max();
        let mut rhs = g;
        for i in 0..7 {
            if held(i) {
                n.fill_row(i, 0.0);
                n.fill_column(i, 0.0);
                n[(i, i)] = 1.0;
                rhs[i] = 0.0;
            } else {
                n[(i, i)] += damping;
            }
        }
        let Some(delta) = Cholesky::new(n).map(|c| c.solve(&rhs)) else {
            break;
        };
        let mut step = 1.0;
        let mut improved = false;
        for _ in 0..=HALVINGS {
            let next = (k + delta * step).zip_zip_map(lo, hi, |k, l, h| k.clamp(l, h));
            if let Some(next_real) = realised(j, &next) {
                let next_e = fit_error(k_h, &next_real, weights);
                if next_e <= e {
                    (k, k_real, e, improved) = (next, next_real, next_e, true);
                    break;
                }
            }
            step *= 0.5;
        }
        if !improved {
            break;
        }
    }
    Some((k, k_real))
}

/// dE/dq_j at fixed k (eq. P3): -2 <S r, S vect(dK_real/dq_j)>, r = vect(K_h - K_real),
/// dK_real/dq_j = -(X_j + X_j^T), X_j = K_real dJ_j K_c^-1 J^T K_real. At the fit this is
/// dE*/dq (the envelope theorem).
pub fn error_gradient(
    j: &Jacobian<7>,
    dj: &[Jacobian<7>; 7],
    k: &V7,
    k_h: &M6,
    k_real: &M6,
    weights: &Vect,
) -> V7 {
    let r = vect(&(k_h - k_real)).component_mul(weights);
    let kc_inv_jt = SMatrix::<f64, 7, 6>::from_fn(|r, c| j[(c, r)] / k[r]);
    V7::from_fn(|q_j, _| {
        let x = k_real * dj[q_j] * kc_inv_jt * k_real;
        let dk_real = -(x + x.transpose());
        -2.0 * r.dot(&vect(&dk_real).component_mul(weights))
    })
}

/// What the controller keeps between steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJointState {
    /// The joint stiffnesses k_1..k_7, Nm/rad.
    pub k: V7,
    /// Last null-space direction, to keep its sign continuous.
    pub n: V7,
}

impl PerJointState {
    /// Engages at q: the fit from k_start (e.g. the robot's joint stiffness now) within
    /// the bounds only, run to convergence (`iterations`).
    pub fn engage(
        model: &LwrModel,
        data: &mut LwrData,
        q: &V7,
        k_h: &M6,
        k_start: &V7,
        p: &PerJointParams,
    ) -> Option<Self> {
        forward_kinematics(model, data, q);
        let j = frame_jacobian(model, data, model.tip);
        let bounds = (V7::repeat(p.k_min), V7::repeat(p.k_max));
        let (k, _) = fit(&j, k_h, &p.weights, k_start, (&bounds.0, &bounds.1), 50)?;
        Some(Self {
            k,
            n: null_vector(&j),
        })
    }
}

/// What one step gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerJointStep {
    /// The next joint command.
    pub q: V7,
    pub qdot: V7,
    /// The fitted joint stiffnesses, Nm/rad: the command's.
    pub k: V7,
    pub lambda_dot: f64,
    /// dln E*/dlambda: the slope of the fitted error along the self-motion, per rad (0 at
    /// a stationary posture; 0 when frozen).
    pub slope: f64,
    /// |S vect(K_h - K_real)| at the fit (the weighted error, as CMS-CDS reports it).
    pub stiffness_error: f64,
    /// ||K_h - K_real||_F / ||K_h||_F at the fit.
    pub relative_error: f64,
    pub pose_error: Vector6<f64>,
    /// The null space was frozen (near a singularity of J K_c^-1/2).
    pub frozen: bool,
}

/// One step of eq. P1-P3 from q towards x_d with the desired K_h: the fit of k (rate
/// limited from `state.k`), then the flange's motion and the null-space descent of the
/// fitted error. None if J K_c^-1 J^T is singular (the arm is stretched): hold still.
pub fn per_joint_step(
    mut at: At<'_>,
    state: &mut PerJointState,
    k_h: &M6,
    p: &PerJointParams,
) -> Option<PerJointStep> {
    let (j, flange) = at.flange();
    let (model, q, dt) = (at.model, at.q, at.dt);
    let rate = p.k_dot_max * dt;
    let lo = state.k.map(|k| (k - rate).max(p.k_min));
    let hi = state.k.map(|k| (k + rate).min(p.k_max));
    let (k, k_real) = fit(&j, k_h, &p.weights, &state.k, (&lo, &hi), ITERATIONS)?;
    state.k = k;

    // J# weighted by K_c (eq. 7): J# = K_c^-1 J^T M^-1, M^-1 = K_real.
    let kc_inv_jt = SMatrix::<f64, 7, 6>::from_fn(|r, c| j[(c, r)] / k[r]);
    let j_sharp = kc_inv_jt * k_real;
    let e_p = pose_error(at.x_d, &flange);
    let motion = j_sharp * (e_p * p.k_p);
    let m = SMatrix::<f64, 6, 7>::from_fn(|r, c| j[(r, c)] / k[c].sqrt());
    let sigma_min = (m * m.transpose())
        .symmetric_eigenvalues()
        .min()
        .max(0.0)
        .sqrt();
    let frozen = sigma_min < p.sigma_min;
    let e = fit_error(k_h, &k_real, &p.weights);
    let slope = if frozen || e <= 0.0 {
        0.0
    } else {
        let mut n = null_vector(&j);
        if n.dot(&state.n) < 0.0 {
            n = -n;
        }
        state.n = n;
        let dj = jacobian_derivatives(at.data, 6, &flange.translation.vector);
        let grad = error_gradient(&j, &dj, &k, k_h, &k_real, &p.weights);
        n.dot(&grad) / e
    };
    let lambda_dot = (-p.k_ns * slope).clamp(-p.lambda_dot_max, p.lambda_dot_max);
    let null_step = state.n * lambda_dot;
    let share = null_space_share(
        q,
        &motion,
        &null_step,
        &model.lower_limits(),
        &model.upper_limits(),
        dt,
    );
    let qdot = motion + null_step * share;
    Some(PerJointStep {
        q: q + qdot * dt,
        qdot,
        k,
        lambda_dot: lambda_dot * share,
        slope,
        stiffness_error: e.sqrt(),
        relative_error: relative_error(k_h, &k_real),
        pose_error: e_p,
        frozen,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cms_cds::{fit_k_cms, joint_scales, weighted};
    use nalgebra::{Matrix3, Rotation3, Vector3};
    use teleimp_robot_model::frame_pose;

    const Q: [f64; 7] = [0.57, -0.62, -0.87, 1.45, 0.48, -1.29, -0.34];

    /// Experiment 1's K_h: R diag(900, 500, 1400) R^T N/m, 20 Nm/rad.
    fn k_h() -> M6 {
        let r = Rotation3::from_euler_angles(0.3, -0.4, 0.7);
        let mut k = M6::identity() * 20.0;
        k.fixed_view_mut::<3, 3>(0, 0).copy_from(
            &(r.matrix()
                * Matrix3::from_diagonal(&Vector3::new(900.0, 500.0, 1400.0))
                * r.matrix().transpose()),
        );
        k
    }

    fn jacobians(q: &V7) -> (Jacobian<7>, [Jacobian<7>; 7]) {
        let model = teleimp_robot_model::lwr4plus();
        let mut d = LwrData::default();
        forward_kinematics(&model, &mut d, q);
        let j = frame_jacobian(&model, &d, model.tip);
        let x = frame_pose(&model, &d, model.tip);
        (j, jacobian_derivatives(&d, 6, &x.translation.vector))
    }

    fn error_at(q: &V7, k: &V7, w: &Vect) -> f64 {
        let (j, _) = jacobians(q);
        fit_error(&k_h(), &realised(&j, k).unwrap(), w)
    }

    fn converged(q: &V7, w: &Vect) -> (V7, M6) {
        let (j, _) = jacobians(q);
        let (lo, hi) = (V7::repeat(10.0), V7::repeat(5000.0));
        fit(&j, &k_h(), w, &V7::repeat(500.0), (&lo, &hi), 300).unwrap()
    }

    fn relative(a: &V7, b: &V7) -> f64 {
        (a - b).norm() / a.norm().max(b.norm())
    }

    /// eq. P3 at fixed k against central differences of E in q.
    #[test]
    fn the_error_gradient_in_q_matches_finite_differences() {
        let w = PerJointParams::default().weights;
        let q = V7::from(Q);
        let k = V7::from([800.0, 2500.0, 300.0, 1200.0, 90.0, 400.0, 40.0]);
        let (j, dj) = jacobians(&q);
        let g = error_gradient(&j, &dj, &k, &k_h(), &realised(&j, &k).unwrap(), &w);
        let h = 1e-6;
        let fd = V7::from_fn(|i, _| {
            let (mut a, mut b) = (q, q);
            a[i] += h;
            b[i] -= h;
            (error_at(&a, &k, &w) - error_at(&b, &k, &w)) / (2.0 * h)
        });
        println!("relative difference at fixed k {:.1e}", relative(&g, &fd));
        assert!(relative(&g, &fd) < 1e-6, "{g} vs {fd}");
    }

    /// The envelope theorem: the gradient of the fitted error E*(q) = min_k E(q, k) is the
    /// partial one at the fit, bounds active or not.
    #[test]
    fn the_fitted_errors_gradient_matches_finite_differences_through_the_fit() {
        for w in [Vect::repeat(1.0), PerJointParams::default().weights] {
            let q = V7::from(Q);
            let (k, k_real) = converged(&q, &w);
            let (j, dj) = jacobians(&q);
            let g = error_gradient(&j, &dj, &k, &k_h(), &k_real, &w);
            let h = 1e-5;
            let fd = V7::from_fn(|i, _| {
                let (mut a, mut b) = (q, q);
                a[i] += h;
                b[i] -= h;
                let e = |q: &V7| fit_error(&k_h(), &converged(q, &w).1, &w);
                (e(&a) - e(&b)) / (2.0 * h)
            });
            println!(
                "through the fit: relative difference {:.1e}",
                relative(&g, &fd)
            );
            assert!(relative(&g, &fd) < 1e-6, "{g} vs {fd}");
        }
    }

    /// The fit beats one common mode at the same posture, stays within its bounds and
    /// never ends above where it started; from a warm start a step's few iterations
    /// reach what a converged fit reaches.
    #[test]
    fn the_fit_beats_the_common_mode_within_its_bounds() {
        let p = PerJointParams {
            weights: Vect::repeat(1.0),
            ..Default::default()
        };
        let q = V7::from(Q);
        let (j, _) = jacobians(&q);
        let k_s = joint_scales(&j, &k_h(), true);
        let wt = weighted(&j, &k_s).unwrap();
        let k_cms = fit_k_cms(&k_h(), &wt, &p.weights);
        let cms = relative_error(&k_h(), &(wt.m_inv * k_cms));
        let (k, k_real) = converged(&q, &p.weights);
        let per_joint = relative_error(&k_h(), &k_real);
        println!("relative error: CMS {cms:.3}, per joint {per_joint:.3}, k {k}");
        assert!(per_joint < 0.8 * cms, "{per_joint} vs {cms}");
        assert!(k.iter().all(|k| (10.0..=5000.0).contains(k)), "{k}");
        let (lo, hi) = (V7::repeat(10.0), V7::repeat(5000.0));
        let start = V7::repeat(500.0);
        let before = fit_error(&k_h(), &realised(&j, &start).unwrap(), &p.weights);
        let (_, one) = fit(&j, &k_h(), &p.weights, &start, (&lo, &hi), 1).unwrap();
        assert!(fit_error(&k_h(), &one, &p.weights) <= before);
        let warm = k.map(|k| (k * 1.05).clamp(10.0, 5000.0));
        let (_, few) = fit(&j, &k_h(), &p.weights, &warm, (&lo, &hi), ITERATIONS).unwrap();
        assert!(relative_error(&k_h(), &few) < per_joint * 1.01 + 1e-6);
    }

    /// Every k_i moves at most k_dot_max dt a step and stays within its bounds, the flange
    /// is held, and the null space lowers the fitted error below what the posture alone
    /// gives (the same run without it).
    #[test]
    fn steps_are_rate_limited_and_the_null_space_lowers_the_fitted_error() {
        let model = teleimp_robot_model::lwr4plus();
        let run = |k_ns: f64, k_h: &M6| {
            let p = PerJointParams {
                weights: Vect::repeat(1.0),
                k_ns,
                ..Default::default()
            };
            let mut d = LwrData::default();
            let mut q = V7::from(Q);
            forward_kinematics(&model, &mut d, &q);
            let x_d = frame_pose(&model, &d, model.tip);
            let start = V7::repeat(500.0);
            let mut st =
                PerJointState::engage(&model, &mut d, &q, &self::k_h(), &start, &p).unwrap();
            let (mut last, mut slopes) = (f64::NAN, vec![]);
            for _ in 0..2000 {
                let before = st.k;
                let at = At::new(&model, &mut d, &q, &x_d, 0.001);
                let s = per_joint_step(at, &mut st, k_h, &p).unwrap();
                let moved = (s.k - before).amax();
                assert!(moved <= p.k_dot_max * 0.001 + 1e-9, "{moved}");
                assert!(s.k.iter().all(|k| (p.k_min..=p.k_max).contains(k)));
                assert!(s.pose_error.norm() < 1e-3, "{}", s.pose_error.norm());
                (last, q) = (s.relative_error, s.q);
                slopes.push(s.slope.abs());
            }
            let (lower, upper) = (model.lower_limits(), model.upper_limits());
            assert!((0..7).all(|i| q[i] > lower[i] && q[i] < upper[i]));
            (last, slopes[0], *slopes.last().unwrap())
        };
        // A step to twice K_h: the stiffnesses follow at their rate.
        run(PerJointParams::default().k_ns, &(k_h() * 2.0));
        // The same K_h: without the null space the posture and its error stay; with it the
        // error falls to a posture where its slope along the self-motion is (almost) 0.
        let k_ns = PerJointParams::default().k_ns;
        let ((still, ..), (moving, first, end)) = (run(0.0, &k_h()), run(k_ns, &k_h()));
        println!(
            "relative error after 2 s: posture held {still:.4}, null space {moving:.4}; slope \
             of ln E* along the self-motion {first:.3} -> {end:.2e} per rad"
        );
        assert!(moving < still - 1e-3, "{moving} vs {still}");
        assert!(end < 0.1 * first, "{first} -> {end}");
    }
}
