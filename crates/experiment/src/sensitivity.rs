//! How much the paper's numbers depend on what it does not give: the C_g reduction over
//! many start postures for W and the payload, C_g along the self-motion at the task pose,
//! the CMS-CDS reduction over many K_h in both norms, and experiment 2's SEI over many
//! simulated operators.
//!
//! The first three are kinematic descents (the robot follows the command exactly, the
//! flange held), the solvers' own steps (`min_effort_step`, `cms_cds_step`) at 1 kHz,
//! seeded and deterministic: the distribution, not one run of the dynamics. The SEI sweep
//! is experiment 2's lock-step replay itself, once per operator.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use serde::Serialize;
use teleimp_control::cms_cds::{cms_cds_step, CmsCdsParams, CmsCdsState, Desired};
use teleimp_control::min_effort::{effort_cost, min_effort_step, motion_inverse, MinEffortParams};
use teleimp_control::{At, V7};
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, gravity_torque, LwrData, LwrModel,
};
use teleimp_sim::operator::Rng;

use crate::paper1::cms_only_at;
use crate::scene::{self, Choices, Norm, Weight};
use crate::{singular, Error};

/// Runs min-effort from q with the flange held until C_g changes by less than 1e-7 of
/// itself over 1 s, or `max_s`; the end posture and its C_g.
pub fn descend_c_g(model: &LwrModel, p: &MinEffortParams, q: &V7, max_s: f64) -> (V7, f64) {
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    let x_d = frame_pose(model, &d, model.tip);
    let mut q = *q;
    let mut last = f64::INFINITY;
    for k in 0..(max_s * 1000.0) as usize {
        let s = min_effort_step(
            At::new(model, &mut d, &q, &x_d, 0.001),
            &Vector6::zeros(),
            p,
        );
        q = s.q;
        if k % 1000 == 999 {
            if (last - s.cost).abs() <= 1e-7 * s.cost {
                break;
            }
            last = s.cost;
        }
    }
    forward_kinematics(model, &mut d, &q);
    (q, effort_cost(&gravity_torque(model, &d), &p.w))
}

/// The C_g reductions from random start postures for one W and payload.
#[derive(Debug, Clone, Serialize)]
pub struct Starts {
    pub w: Weight,
    pub payload_kg: f64,
    pub reductions_percent: Vec<f64>,
    pub median_percent: f64,
    pub p90_percent: f64,
    pub share_at_least_22_percent: f64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

/// `n` start postures drawn from `seed`, uniform inside the joint limits (0.2 rad off
/// them), away from singularities (sigma_min(J) > 0.1): the same postures for every W
/// and payload.
pub fn start_postures(model: &LwrModel, n: usize, seed: u64) -> Vec<V7> {
    let mut rng = Rng::new(seed);
    let (lo, hi) = (model.lower_limits(), model.upper_limits());
    let mut d = LwrData::default();
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let q = V7::from_fn(|i, _| lo[i] + 0.2 + rng.uniform() * (hi[i] - lo[i] - 0.4));
        forward_kinematics(model, &mut d, &q);
        let j = frame_jacobian(model, &d, model.tip);
        let (_, _, damped) = motion_inverse(&j, 0.1, 0.0);
        if !damped {
            out.push(q);
        }
    }
    out
}

/// C_g reductions by min-effort from each of `starts` for W `w` and `payload_kg`.
pub fn c_g_over_starts(
    c: &Choices,
    w: Weight,
    payload_kg: f64,
    starts: &[V7],
    progress: &mut dyn FnMut(f64),
) -> Starts {
    let choice = Choices {
        w,
        payload_kg,
        ..c.clone()
    };
    let model = choice.model();
    let mut p = MinEffortParams::for_model(&model);
    p.w = choice.w(&model);
    p.alpha = w.default_alpha();
    let mut d = LwrData::default();
    let mut reductions = Vec::with_capacity(starts.len());
    for (i, q) in starts.iter().enumerate() {
        forward_kinematics(&model, &mut d, q);
        let c0 = effort_cost(&gravity_torque(&model, &d), &p.w);
        let (_, c1) = descend_c_g(&model, &p, q, 30.0);
        reductions.push(100.0 * (1.0 - c1 / c0));
        progress((i + 1) as f64 / starts.len() as f64);
    }
    let mut sorted = reductions.clone();
    sorted.sort_by(f64::total_cmp);
    Starts {
        w,
        payload_kg,
        median_percent: percentile(&sorted, 0.5),
        p90_percent: percentile(&sorted, 0.9),
        share_at_least_22_percent: sorted.iter().filter(|r| **r >= 22.0).count() as f64
            / sorted.len().max(1) as f64,
        reductions_percent: reductions,
    }
}

/// C_g along the self-motion at the task pose of robot-sim's start posture, sampled every
/// `step` rad of arc (in q) both ways from it up to `reach` rad: the self-motion is a closed
/// curve 11.45 rad long there (Pinocchio's trace), so a reach of 5.75 covers all of it.
#[derive(Debug, Clone, Serialize)]
pub struct Profile {
    pub w: Weight,
    pub payload_kg: f64,
    pub swivel_rad: Vec<f64>,
    pub c_g: Vec<f64>,
    pub inside_limits: Vec<bool>,
}

pub fn c_g_against_swivel(
    c: &Choices,
    w: Weight,
    payload_kg: f64,
    step: f64,
    reach: f64,
) -> Profile {
    let choice = Choices {
        w,
        payload_kg,
        ..c.clone()
    };
    let model = choice.model();
    let weights = choice.w(&model);
    let mut d = LwrData::default();
    let mut out = Profile {
        w,
        payload_kg,
        swivel_rad: vec![],
        c_g: vec![],
        inside_limits: vec![],
    };
    let n = (reach / step).round() as i64;
    let start = V7::from(scene::Q_START);
    let (mut up, mut down) = (start, start);
    let mut samples = vec![(0.0, start)];
    for k in 1..=n {
        up = scene::self_motion(&model, &up, step);
        down = scene::self_motion(&model, &down, -step);
        samples.push((k as f64 * step, up));
        samples.push((-(k as f64) * step, down));
    }
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (s, q) in samples {
        forward_kinematics(&model, &mut d, &q);
        out.swivel_rad.push(s);
        out.c_g
            .push(effort_cost(&gravity_torque(&model, &d), &weights));
        out.inside_limits.push(scene::inside_limits(&model, &q));
    }
    out
}

/// A random translational stiffness: eigenvalues in 200..1500 N/m along random axes;
/// rotational block 20 I Nm/rad as the paper's.
pub fn random_k_h(rng: &mut Rng) -> Matrix6<f64> {
    let r = Rotation3::from_euler_angles(
        (rng.uniform() * 2.0 - 1.0) * std::f64::consts::PI,
        (rng.uniform() * 2.0 - 1.0) * std::f64::consts::FRAC_PI_2,
        (rng.uniform() * 2.0 - 1.0) * std::f64::consts::PI,
    );
    let e = Vector3::from_fn(|_, _| 200.0 + 1300.0 * rng.uniform());
    let t = r.matrix() * Matrix3::from_diagonal(&e) * r.matrix().transpose();
    let mut k = Matrix6::identity() * 20.0;
    k.fixed_view_mut::<3, 3>(0, 0).copy_from(&t);
    k
}

/// One K_h: the CMS-CDS reduction from A (kinematic, 20 s, flange held) against CMS alone
/// at A and at B, in one norm.
#[derive(Debug, Clone, Serialize)]
pub struct KhCase {
    pub against_a_percent: f64,
    pub against_b_percent: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct KhSweep {
    pub norm: Norm,
    pub cases: Vec<KhCase>,
    pub median_against_a_percent: f64,
    pub median_against_b_percent: f64,
    pub share_at_least_11_2_against_a: f64,
}

/// CMS-CDS from A for `n` random K_h (seeded) in `norm`, compared with CMS alone at A and
/// at B (K_s engaged at A in each case).
pub fn cms_cds_over_k_h(
    c: &Choices,
    q_a: &V7,
    q_b: &V7,
    norm: Norm,
    n: usize,
    seed: u64,
    progress: &mut dyn FnMut(f64),
) -> Result<KhSweep, Error> {
    let model = c.model();
    let p = CmsCdsParams {
        weights: scene::norm_weights(norm),
        ..CmsCdsParams::default()
    };
    let mut rng = Rng::new(seed);
    let mut d = LwrData::default();
    forward_kinematics(&model, &mut d, q_a);
    let x_d = frame_pose(&model, &d, model.tip);
    let pick = |e: &crate::paper1::CmsOnlyAt| match norm {
        Norm::Printed => e.printed,
        Norm::Weighted => e.weighted,
    };
    let mut cases = Vec::with_capacity(n);
    for i in 0..n {
        let k_h = random_k_h(&mut rng);
        let mut st = CmsCdsState::engage(&model, &mut d, q_a, &k_h, &p)
            .ok_or_else(|| singular("J K_s^-1 J^T is singular at A"))?;
        let mut q = *q_a;
        for _ in 0..20_000 {
            let s = cms_cds_step(
                At::new(&model, &mut d, &q, &x_d, 0.001),
                &mut st,
                &Desired {
                    k_h: &k_h,
                    k_h_dot: &Matrix6::zeros(),
                    xi: 1.0,
                },
                &p,
            )
            .ok_or_else(|| singular("singular on the way"))?;
            q = s.q;
        }
        let e_c = pick(&crate::paper1::error_at(
            &model, &st.k_s, &q, &k_h, st.k_cms,
        ));
        let e_a = pick(&cms_only_at(&model, &st.k_s, q_a, &k_h, norm));
        let e_b = pick(&cms_only_at(&model, &st.k_s, q_b, &k_h, norm));
        cases.push(KhCase {
            against_a_percent: 100.0 * (1.0 - e_c / e_a),
            against_b_percent: 100.0 * (1.0 - e_c / e_b),
        });
        progress((i + 1) as f64 / n as f64);
    }
    let sorted = |f: fn(&KhCase) -> f64| {
        let mut v: Vec<f64> = cases.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let a = sorted(|k| k.against_a_percent);
    let b = sorted(|k| k.against_b_percent);
    Ok(KhSweep {
        norm,
        median_against_a_percent: percentile(&a, 0.5),
        median_against_b_percent: percentile(&b, 0.5),
        share_at_least_11_2_against_a: a.iter().filter(|r| **r >= 11.2).count() as f64
            / a.len().max(1) as f64,
        cases,
    })
}

/// Experiment 2's SEI (eq. 18: x, y, z, mean) of CMS-CDS and CMS alone for one simulated
/// operator.
#[derive(Debug, Clone, Serialize)]
pub struct SeiCase {
    pub operator_seed: u64,
    pub cms_cds: [f64; 4],
    pub cms_only: [f64; 4],
}

#[derive(Debug, Clone, Serialize)]
pub struct SeiSweep {
    pub cases: Vec<SeiCase>,
    /// Per x, y, z, mean: the share of operators for whom CMS-CDS's SEI is below CMS
    /// alone's, and the median of SEI_cms_cds / SEI_cms_only.
    pub share_cms_cds_lower: [f64; 4],
    pub median_ratio: [f64; 4],
    /// The share of operators for whom CMS-CDS is lower on x, y and z at once.
    pub share_lower_on_every_axis: f64,
}

/// Experiment 2 (CMS-CDS alone and CMS alone from A, the same recorded operator each) for
/// the operators `first_seed`, `first_seed + 1`, ... (`n` of them).
pub fn sei_over_operators(
    c: &Choices,
    q_a: &V7,
    n: usize,
    first_seed: u64,
    progress: &mut dyn FnMut(f64),
) -> Result<SeiSweep, Error> {
    use crate::lockstep::Commanded;
    use crate::paper2::{record_for, replay};
    let mut cases = Vec::with_capacity(n);
    for i in 0..n {
        let c = Choices {
            operator_seed: first_seed + i as u64,
            ..c.clone()
        };
        let rec = record_for(&c, q_a);
        let at = |k: f64| (i as f64 + k) / n as f64;
        let cds = replay(&c, q_a, &rec, Commanded::CmsCds, false, &mut |f| {
            progress(at(0.5 * f))
        })?;
        let only = replay(&c, q_a, &rec, Commanded::CmsOnly, false, &mut |f| {
            progress(at(0.5 + 0.5 * f))
        })?;
        cases.push(SeiCase {
            operator_seed: c.operator_seed,
            cms_cds: cds.sei,
            cms_only: only.sei,
        });
    }
    let share = |f: &dyn Fn(&SeiCase) -> bool| {
        cases.iter().filter(|k| f(k)).count() as f64 / cases.len().max(1) as f64
    };
    let median_ratio = core::array::from_fn(|a| {
        let mut v: Vec<f64> = cases.iter().map(|k| k.cms_cds[a] / k.cms_only[a]).collect();
        v.sort_by(f64::total_cmp);
        percentile(&v, 0.5)
    });
    Ok(SeiSweep {
        share_cms_cds_lower: core::array::from_fn(|a| share(&|k| k.cms_cds[a] < k.cms_only[a])),
        median_ratio,
        share_lower_on_every_axis: share(&|k| (0..3).all(|a| k.cms_cds[a] < k.cms_only[a])),
        cases,
    })
}
