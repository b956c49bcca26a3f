//! The controllers against finite differences and against their promises: min-effort
//! descends C_g with the flange held, CMS-CDS beats the CMS-only optimum, the safeguards
//! engage near singularities.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, Vector3, Vector6};
use teleimp_control::cms_cds::*;
use teleimp_control::min_effort::*;
use teleimp_control::stiffness::{vect, Vect};
use teleimp_control::{At, V7};
use teleimp_robot_model::*;

const EPS: f64 = 1e-6;
/// Flange down above the hole, with the elbow swung out of the vertical plane.
const Q_A: [f64; 7] = [0.35, -0.55, -0.5, 1.35, 0.3, -1.15, 0.2];

fn configs() -> Vec<V7> {
    (0..8)
        .map(|k| {
            let t = k as f64;
            V7::from([
                0.3 * t.sin(),
                -0.4 + 0.1 * t.cos(),
                0.5 * (1.3 * t).sin(),
                1.2 + 0.2 * t.sin(),
                0.4 * t.cos(),
                -1.0 + 0.1 * t,
                0.2 * t.sin(),
            ])
        })
        .collect()
}

fn fk(model: &LwrModel, q: &V7) -> LwrData {
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    d
}

fn k_h() -> Matrix6<f64> {
    // A full SPD target: rotated translational block, 20 Nm/rad rotational (the paper's).
    let r = Rotation3::from_euler_angles(0.3, -0.4, 0.7);
    let t = r.matrix()
        * Matrix3::from_diagonal(&Vector3::new(900.0, 500.0, 1400.0))
        * r.matrix().transpose();
    let mut k = Matrix6::identity() * 20.0;
    k.fixed_view_mut::<3, 3>(0, 0).copy_from(&t);
    k
}

#[test]
fn gradient_of_the_effort_cost_matches_central_differences() {
    let model = lwr4plus();
    let w = MinEffortParams::for_model(&model).w;
    for q in configs() {
        let d = fk(&model, &q);
        let g = effort_gradient(
            &gravity_derivative(&model, &d),
            &gravity_torque(&model, &d),
            &w,
        );
        for i in 0..7 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += EPS;
            qm[i] -= EPS;
            let c = |q: &V7| effort_cost(&gravity_torque(&model, &fk(&model, q)), &w);
            let fd = (c(&qp) - c(&qm)) / (2.0 * EPS);
            assert!(
                (g[i] - fd).abs() < 1e-7 * (1.0 + fd.abs()),
                "joint {i}: {} vs {fd}",
                g[i]
            );
        }
    }
}

#[test]
fn weighted_pinv_derivative_and_j_qc_match_central_differences() {
    let model = lwr4plus();
    let k = 1800.0;
    for q in configs() {
        let d = fk(&model, &q);
        let j = frame_jacobian(&model, &d, model.tip);
        let k_s = joint_scales(&j, &k_h(), true);
        let w = weighted(&j, &k_s).unwrap();
        let p = frame_pose(&model, &d, model.tip).translation.vector;
        let dj = jacobian_derivatives(&d, 6, &p);
        let jqc = j_qc(&dj, &w, k);
        for i in 0..7 {
            let at = |dq: f64| {
                let mut q2 = q;
                q2[i] += dq;
                let d2 = fk(&model, &q2);
                weighted(&frame_jacobian(&model, &d2, model.tip), &k_s).unwrap()
            };
            let (wp, wm) = (at(EPS), at(-EPS));
            let fd_pinv = (wp.j_sharp - wm.j_sharp) / (2.0 * EPS);
            let an = pinv_derivative(&j, &dj[i], &k_s, &w);
            assert!(
                (an - fd_pinv).amax() < 1e-6 * (1.0 + fd_pinv.amax()),
                "dJ#/dq{i}"
            );
            let fd_k: Vect = (vect(&realised_stiffness(&wp, k))
                - vect(&realised_stiffness(&wm, k)))
                / (2.0 * EPS);
            let col = jqc.column(i).into_owned();
            assert!(
                (col - fd_k).amax() < 1e-6 * (1.0 + fd_k.amax()),
                "J_qc column {i}"
            );
        }
        // The identity behind eq. 7: (J#)^T K_c J# = (J K_c^-1 J^T)^-1 = k M^-1.
        let k_c = SMatrix::<f64, 7, 7>::from_diagonal(&(k_s * k));
        let lhs = w.j_sharp.transpose() * k_c * w.j_sharp;
        assert!((lhs - realised_stiffness(&w, k)).amax() < 1e-6 * lhs.amax());
        // ker J.
        let n = null_vector(&j);
        assert!((j * n).amax() < 1e-12 && (n.norm() - 1.0).abs() < 1e-12);
    }
}

/// Runs `steps` of min-effort from Q_A with the flange held; returns the costs and the
/// worst position and orientation drift.
fn min_effort_run(steps: usize) -> (Vec<f64>, f64, f64, V7) {
    let model = lwr4plus();
    let mut d = LwrData::default();
    let p = MinEffortParams::for_model(&model);
    let mut q = V7::from(Q_A);
    let x_d = frame_pose(&model, &fk(&model, &q), model.tip);
    let (mut costs, mut dp, mut dr) = (vec![], 0.0f64, 0.0f64);
    for _ in 0..steps {
        let s = min_effort_step(
            At::new(&model, &mut d, &q, &x_d, 0.001),
            &Vector6::zeros(),
            &p,
        );
        costs.push(s.cost);
        dp = dp.max(s.pose_error.fixed_rows::<3>(0).norm());
        dr = dr.max(s.pose_error.fixed_rows::<3>(3).norm());
        q = s.q;
    }
    (costs, dp, dr, q)
}

#[test]
fn min_effort_descends_monotonically_to_a_stationary_point_with_the_flange_held() {
    let (costs, dp, dr, q) = min_effort_run(20_000);
    for w in costs.windows(2) {
        assert!(w[1] <= w[0] + 1e-12, "C_g rose: {} -> {}", w[0], w[1]);
    }
    let (first, last) = (costs[0], *costs.last().unwrap());
    println!(
        "C_g {first:.5} -> {last:.5} ({:.1} % less), drift {dp:.2e} m, {dr:.2e} rad",
        100.0 * (1.0 - last / first)
    );
    assert!(last < first * 0.99, "no reduction");
    assert!(dp < 1e-4 && dr < 1e-3);
    // Stationary: the projected gradient has vanished.
    let model = lwr4plus();
    let d = fk(&model, &q);
    let p = MinEffortParams::for_model(&model);
    let g = effort_gradient(
        &gravity_derivative(&model, &d),
        &gravity_torque(&model, &d),
        &p.w,
    );
    let (_, null, _) = motion_inverse(
        &frame_jacobian(&model, &d, model.tip),
        p.sigma_min,
        p.dls_lambda,
    );
    assert!(
        (null * g).norm() < 1e-3 * g.norm().max(1e-9),
        "not stationary: {}",
        (null * g).norm()
    );
}

/// One 1 ms step of CMS-CDS towards a constant K_h (K_h_dot = 0).
fn fixed_k_h_step(
    model: &LwrModel,
    d: &mut LwrData,
    state: &mut CmsCdsState,
    q: &V7,
    x_d: &Isometry3<f64>,
    k_h: &Matrix6<f64>,
    p: &CmsCdsParams,
) -> Option<CmsCdsStep> {
    cms_cds_step(
        At::new(model, d, q, x_d, 0.001),
        state,
        &Desired {
            k_h,
            k_h_dot: &Matrix6::zeros(),
            xi: 1.0,
        },
        p,
    )
}

#[test]
fn cms_cds_beats_the_cms_only_optimum_for_a_reachable_target() {
    let model = lwr4plus();
    let mut d = LwrData::default();
    let p = CmsCdsParams::default();
    let q0 = V7::from(Q_A);
    let x_d = frame_pose(&model, &fk(&model, &q0), model.tip);
    // A target realisable at another posture of the same flange pose: k* M^-1(q*).
    let mut q_star = q0;
    for _ in 0..400 {
        let j = frame_jacobian(&model, &fk(&model, &q_star), model.tip);
        q_star += null_vector(&j) * 0.001;
    }
    let j0 = frame_jacobian(&model, &fk(&model, &q0), model.tip);
    let k_s = joint_scales(&j0, &k_h(), true);
    let j_star = frame_jacobian(&model, &fk(&model, &q_star), model.tip);
    let target = realised_stiffness(&weighted(&j_star, &k_s).unwrap(), 2000.0);

    let mut state = CmsCdsState::engage(&model, &mut d, &q0, &target, &p).unwrap();
    state.k_s = k_s;
    let mut cms = state;
    let cms_only = cms_only_step(
        At::new(&model, &mut d, &q0, &x_d, 0.001),
        &mut cms,
        &target,
        &p,
    )
    .unwrap();
    let mut q = q0;
    let mut last = None;
    for _ in 0..5000 {
        let s = fixed_k_h_step(&model, &mut d, &mut state, &q, &x_d, &target, &p).unwrap();
        assert!(s.k_cms > 0.0);
        assert!(!s.frozen);
        q = s.q;
        last = Some(s);
    }
    let s = last.unwrap();
    println!(
        "CMS-only optimum {:.4}, CMS-CDS {:.4}, k_cms {:.1}, pose drift {:.2e} m",
        cms_only.stiffness_error,
        s.stiffness_error,
        s.k_cms,
        s.pose_error.fixed_rows::<3>(0).norm()
    );
    assert!(s.stiffness_error < 0.5 * cms_only.stiffness_error);
    assert!(s.pose_error.norm() < 1e-4);
}

#[test]
fn safeguards_engage_near_singularities() {
    let model = lwr4plus();
    let mut d = LwrData::default();
    let p = CmsCdsParams::default();
    // Elbow almost straight (q4 ~ 0) and wrist straight: J K_s^-1/2 loses rank.
    let q = V7::from([0.0, 0.3, 0.0, 0.002, 0.0, 0.001, 0.0]);
    let x_d: Isometry3<f64> = frame_pose(&model, &fk(&model, &q), model.tip);
    let mut state = CmsCdsState {
        k_s: V7::repeat(1.0),
        k_cms: 500.0,
        n: V7::zeros(),
    };
    // None: stretched exactly, the caller holds still.
    if let Some(s) = fixed_k_h_step(&model, &mut d, &mut state, &q, &x_d, &k_h(), &p) {
        assert!(s.frozen, "CDS not frozen near the singularity");
        assert!(s.q.iter().all(|v| v.is_finite()) && s.k_cms >= p.k_min);
    }
    let me = MinEffortParams::for_model(&model);
    let s = min_effort_step(
        At::new(&model, &mut d, &q, &x_d, 0.001),
        &Vector6::zeros(),
        &me,
    );
    assert!(
        s.damped,
        "min-effort did not switch to damped least squares"
    );
    let vmax = model.velocity_limits() * me.speed_fraction;
    assert!((0..7).all(|i| s.qdot[i].abs() <= vmax[i] + 1e-12));
}

/// The cap on lambda_dot scales the whole ydot = (lambda_dot, k_dot) of eq. 15, so the step
/// keeps the Gauss-Newton direction, which never raises the stiffness error (J_y J_y^+ is a
/// projector). Clipping lambda_dot alone left k_dot sized for the unclipped lambda_dot: from
/// the CMS-only optimum the error first rose by a few per cent.
#[test]
fn a_capped_null_space_speed_never_raises_the_stiffness_error() {
    let model = lwr4plus();
    let mut d = LwrData::default();
    let p = CmsCdsParams::default();
    let q0 = V7::from(Q_A);
    let x_d = frame_pose(&model, &fk(&model, &q0), model.tip);
    let mut state = CmsCdsState::engage(&model, &mut d, &q0, &k_h(), &p).unwrap();
    let mut q = q0;
    let (mut capped, mut worst_rise) = (0, 0.0f64);
    let mut previous: Option<f64> = None;
    for _ in 0..1000 {
        let s = fixed_k_h_step(&model, &mut d, &mut state, &q, &x_d, &k_h(), &p).unwrap();
        assert!(!s.frozen);
        capped += (s.lambda_dot.abs() >= p.lambda_dot_max * (1.0 - 1e-12)) as usize;
        if let Some(e) = previous {
            worst_rise = worst_rise.max((s.stiffness_error - e) / e);
        }
        previous = Some(s.stiffness_error);
        q = s.q;
    }
    println!("capped steps {capped} of 1000, worst rise of the error in one step {worst_rise:.2e}");
    assert!(
        capped > 0,
        "the cap was never reached: the test shows nothing"
    );
    assert!(
        worst_rise < 1e-9,
        "the error rose by {worst_rise:.2e} in one step"
    );
}

/// Starts whose unconstrained descent of C_g ran a joint past its limit (by up to 0.78
/// rad, joints 3, 5 and 6): with the null-space share of `limits` every joint stays inside
/// its limits, the self-motion stops at the margin, and the flange stays on its pose.
#[test]
fn both_solvers_keep_every_joint_inside_its_limits() {
    let model = lwr4plus();
    let (lo, hi) = (model.lower_limits(), model.upper_limits());
    let p = MinEffortParams::for_model(&model);
    let pc = CmsCdsParams::default();
    let start = |k: usize| {
        let t = k as f64 * 0.7;
        V7::from_fn(|i, _| 0.85 * hi[i] * ((i as f64 + 1.3) * t).sin())
    };
    let inside = |q: &V7| (0..7).all(|i| q[i] > lo[i] && q[i] < hi[i]);
    let mut at_margin = 0;
    for k in [9, 13, 17, 19, 32, 36] {
        let mut d = LwrData::default();
        let mut q = start(k);
        let x_d = frame_pose(&model, &fk(&model, &q), model.tip);
        let mut drift = 0.0f64;
        for _ in 0..20000 {
            let s = min_effort_step(
                At::new(&model, &mut d, &q, &x_d, 0.001),
                &Vector6::zeros(),
                &p,
            );
            q = s.q;
            drift = drift.max(s.pose_error.fixed_rows::<3>(0).norm());
            assert!(
                inside(&q),
                "min-effort from start {k} left the limits at {q:?}"
            );
        }
        let nearest = (0..7)
            .map(|i| (hi[i] - q[i]).min(q[i] - lo[i]))
            .fold(f64::INFINITY, f64::min);
        at_margin += (nearest < 1.5 * teleimp_control::limits::LIMIT_MARGIN) as usize;
        assert!(drift < 1e-3, "start {k}: the flange drifted {drift} m");
        // CMS-CDS from where min-effort stopped, next to the limit.
        let x_d = frame_pose(&model, &fk(&model, &q), model.tip);
        let Some(mut state) = CmsCdsState::engage(&model, &mut d, &q, &k_h(), &pc) else {
            continue;
        };
        for _ in 0..5000 {
            let Some(s) = fixed_k_h_step(&model, &mut d, &mut state, &q, &x_d, &k_h(), &pc) else {
                break;
            };
            q = s.q;
            assert!(
                inside(&q),
                "CMS-CDS from start {k} left the limits at {q:?}"
            );
        }
    }
    // Without the share these starts leave the limits; with it most end at the margin.
    assert!(
        at_margin >= 3,
        "only {at_margin} of 6 runs reached a limit's margin"
    );
}

/// A joint limit holds the self-motion back, not k_cms: where CMS-CDS's self-motion stands
/// at a limit's margin and K_h then rises by half, k_cms still follows to the CMS fit at
/// that posture. (When the share of the limit scaled k_dot as well, k_cms stayed where it
/// was: 33 % off.)
#[test]
fn k_cms_keeps_tracking_while_the_self_motion_stands_at_a_limit() {
    let model = lwr4plus();
    let (hi, pc) = (model.upper_limits(), CmsCdsParams::default());
    let p = MinEffortParams::for_model(&model);
    let start = |k: usize| {
        let t = k as f64 * 0.7;
        V7::from_fn(|i, _| 0.85 * hi[i] * ((i as f64 + 1.3) * t).sin())
    };
    let mut tested = 0;
    for k in [9, 13, 17, 19, 32, 36] {
        let mut d = LwrData::default();
        let mut q = start(k);
        let x_d = frame_pose(&model, &fk(&model, &q), model.tip);
        for _ in 0..20000 {
            q = min_effort_step(
                At::new(&model, &mut d, &q, &x_d, 0.001),
                &Vector6::zeros(),
                &p,
            )
            .q;
        }
        let x_d = frame_pose(&model, &fk(&model, &q), model.tip);
        let Some(mut state) = CmsCdsState::engage(&model, &mut d, &q, &k_h(), &pc) else {
            continue;
        };
        for _ in 0..5000 {
            q = fixed_k_h_step(&model, &mut d, &mut state, &q, &x_d, &k_h(), &pc)
                .unwrap()
                .q;
        }
        let k_up = k_h() * 1.5;
        let mut blocked = 0;
        for _ in 0..3000 {
            let s = fixed_k_h_step(&model, &mut d, &mut state, &q, &x_d, &k_up, &pc).unwrap();
            blocked += (s.lambda_dot == 0.0 && !s.frozen) as usize;
            q = s.q;
        }
        if blocked < 2000 {
            continue;
        }
        tested += 1;
        let j = frame_jacobian(&model, &fk(&model, &q), model.tip);
        let fit = fit_k_cms(&k_up, &weighted(&j, &state.k_s).unwrap(), &pc.weights);
        assert!(
            (state.k_cms - fit).abs() < 0.02 * fit,
            "start {k}: k_cms {} against the fit {fit} at a limit",
            state.k_cms
        );
    }
    assert!(tested >= 1, "no start held the self-motion at a limit");
}

/// In free motion fri-bridge sends min-effort's q_e (xi = 0): q_c's self-motion never
/// reaches the robot, and every step starts again from the posture min-effort holds. With
/// the executed share passed, k_cms settles on the CMS fit at that posture; fitted as if
/// the self-motion happened (xi = 1), it settled elsewhere (k_cms 30 against a fit of 19
/// at rest in experiment 2's whole graph).
#[test]
fn k_cms_tracks_the_posture_the_robot_is_in_when_the_switch_holds_back_the_self_motion() {
    let model = lwr4plus();
    let pc = CmsCdsParams::default();
    let q = V7::from(Q_A);
    let x_d = frame_pose(&model, &fk(&model, &q), model.tip);
    let settle = |xi: f64| {
        let mut d = LwrData::default();
        let mut state = CmsCdsState::engage(&model, &mut d, &q, &k_h(), &pc).unwrap();
        let k_up = k_h() * 1.5;
        let mut proposed: f64 = 0.0;
        for _ in 0..1000 {
            let s = cms_cds_step(
                At::new(&model, &mut d, &q, &x_d, 0.001),
                &mut state,
                &Desired {
                    k_h: &k_up,
                    k_h_dot: &Matrix6::zeros(),
                    xi,
                },
                &pc,
            )
            .unwrap();
            proposed = proposed.max(s.lambda_dot.abs());
        }
        (state.k_cms, proposed)
    };
    let j = frame_jacobian(&model, &fk(&model, &q), model.tip);
    let fit = fit_k_cms(
        &(k_h() * 1.5),
        &weighted(&j, &joint_scales(&j, &k_h(), true)).unwrap(),
        &pc.weights,
    );
    let (held_back, proposed) = settle(0.0);
    assert!(
        (held_back - fit).abs() < 0.01 * fit,
        "xi = 0: k_cms {held_back} against the fit {fit}"
    );
    assert!(
        proposed > 1e-3,
        "xi = 0 still proposes a self-motion: {proposed}"
    );
    let (assumed, _) = settle(1.0);
    assert!(
        (assumed - fit).abs() > 0.05 * fit,
        "the unexecuted self-motion fitted as executed: k_cms {assumed}, fit {fit}"
    );
}
