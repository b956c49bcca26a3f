//! Experiment 1 of the paper (section IV-A): posture A; the minimum-effort controller
//! switched on at `min_effort_on_s` drives the self-motion to posture B; the operator
//! presses the peg into the hole from `press_start_s`, the soft switch hands over to
//! CMS-CDS with the fixed K_h, which drives the arm to posture C.
//!
//! The reductions: C_g(B) against C_g(A); the stiffness error of CMS-CDS at C against CMS
//! alone at A (the robot left at A without redundancy control, the dashed lines of the
//! paper's figure 2) and at B.

use nalgebra::{Matrix3, Matrix6, Translation3, Vector3};
use serde::Serialize;
use teleimp_control::cms_cds::{fit_k_cms, realised_stiffness, weighted};
use teleimp_control::min_effort::effort_cost;
use teleimp_control::stiffness::stiffness_error_norm;
use teleimp_control::V7;
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, gravity_torque, pose_error, LwrData, LwrModel,
};

use crate::lockstep::{Commanded, LockStep};
use crate::scene::{self, inside_limits, Choices, Norm};
use crate::{robot, singular, Error};

/// One sample of the run's time series (every 10 ms).
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    pub t: f64,
    /// C_g at q_cmd, and normalised by C_g(A).
    pub c_g: f64,
    /// The stiffness error of CMS-CDS (the chosen norm) at q_cmd.
    pub stiffness_error: f64,
    /// |F| at the flange, N, and the switch's xi.
    pub force: f64,
    pub xi: f64,
    pub k_cms: f64,
    pub q: [f64; 7],
    /// The same without redundancy control (the robot left at A, CMS alone).
    pub c_g_without: f64,
    pub stiffness_error_without: f64,
    pub force_without: f64,
}

/// Static quantities at a posture for CMS alone: K_s from A (as engaged), k_cms fitted.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CmsOnlyAt {
    pub k_cms: f64,
    pub printed: f64,
    pub weighted: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub posture_a: [f64; 7],
    pub posture_b: [f64; 7],
    pub posture_c: [f64; 7],
    /// K_s (eq. 6) as CMS-CDS engaged it at A.
    pub k_s: [f64; 7],
    pub c_g_a: f64,
    pub c_g_b: f64,
    pub c_g_reduction_percent: f64,
    /// When the switch began to hand over (xi left 0 for the last time before it reached
    /// 1) and when it was complete (xi = 1), s.
    pub switch_start_s: f64,
    pub switch_done_s: f64,
    /// First time |F| exceeded 0.5 N, s.
    pub contact_s: f64,
    pub peak_force_n: f64,
    /// CMS alone at the end without redundancy control ("a": the robot left at A), CMS
    /// alone at B (static, K_s of A), CMS-CDS at C (its k_cms), in both norms.
    pub cms_only_a: CmsOnlyAt,
    pub cms_only_b: CmsOnlyAt,
    pub cms_cds_c: CmsOnlyAt,
    /// In the run's norm: CMS-CDS at C against CMS alone at A, and at B, %.
    pub stiffness_error_reduction_percent: f64,
    pub stiffness_error_reduction_vs_b_percent: f64,
    /// The largest rise of the stiffness error from one cycle to the next once xi = 1.
    pub stiffness_error_max_rise_after_switch: f64,
    /// How much the stiffness error still fell over the last 5 s of the run, % of its end
    /// value (near 0: CMS-CDS has settled at C).
    pub stiffness_error_last_5s_drop_percent: f64,
    /// Translational stiffness (N/m, base frame): desired, CMS-CDS at C, CMS alone at A.
    pub k_desired_xyz: [[f64; 3]; 3],
    pub k_cms_cds_xyz: [[f64; 3]; 3],
    pub k_cms_only_xyz: [[f64; 3]; 3],
    /// The flange's largest distance from the reference before the press (m, rad).
    pub flange_drift_m: f64,
    pub flange_drift_rad: f64,
    /// Whether every commanded posture stayed inside the joint limits.
    pub inside_limits: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Paper1 {
    pub summary: Summary,
    pub series: Vec<Sample>,
}

/// CMS alone's k_cms at q with K_s engaged at A: the least-squares fit in `norm`.
pub fn k_cms_fit(model: &LwrModel, k_s: &V7, q: &V7, k_h: &Matrix6<f64>, norm: Norm) -> f64 {
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    let j = frame_jacobian(model, &d, model.tip);
    let w = weighted(&j, k_s).expect("J K_s^-1 J^T is regular on the experiment's path");
    fit_k_cms(k_h, &w, &scene::norm_weights(norm))
}

/// CMS alone at q with K_s engaged at A: the fitted k_cms and its errors.
pub fn cms_only_at(
    model: &LwrModel,
    k_s: &V7,
    q: &V7,
    k_h: &Matrix6<f64>,
    norm: Norm,
) -> CmsOnlyAt {
    error_at(model, k_s, q, k_h, k_cms_fit(model, k_s, q, k_h, norm))
}

/// The errors of K_real = k (J K_s^-1 J^T)^-1 at q against k_h.
pub fn error_at(model: &LwrModel, k_s: &V7, q: &V7, k_h: &Matrix6<f64>, k: f64) -> CmsOnlyAt {
    let k_real = realised(model, k_s, q, k);
    CmsOnlyAt {
        k_cms: k,
        printed: stiffness_error_norm(k_h, &k_real, &scene::norm_weights(Norm::Printed)),
        weighted: stiffness_error_norm(k_h, &k_real, &scene::norm_weights(Norm::Weighted)),
    }
}

/// K_real = k (J K_s^-1 J^T)^-1 at q (eq. 7).
pub fn realised(model: &LwrModel, k_s: &V7, q: &V7, k: f64) -> Matrix6<f64> {
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    let j = frame_jacobian(model, &d, model.tip);
    let w = weighted(&j, k_s).expect("J K_s^-1 J^T is regular on the experiment's path");
    realised_stiffness(&w, k)
}

fn xyz(k: &Matrix6<f64>) -> [[f64; 3]; 3] {
    let t: Matrix3<f64> = k.fixed_view::<3, 3>(0, 0).into_owned();
    core::array::from_fn(|r| core::array::from_fn(|c| t[(r, c)]))
}

fn pick(e: &CmsOnlyAt, norm: Norm) -> f64 {
    match norm {
        Norm::Printed => e.printed,
        Norm::Weighted => e.weighted,
    }
}

/// Posture A of the choices: `swivel_rad` of self-motion from robot-sim's start posture.
pub fn posture_a(c: &Choices, model: &LwrModel) -> Result<V7, Error> {
    let q_a = scene::self_motion(model, &V7::from(scene::Q_START), c.swivel_rad);
    if !inside_limits(model, &q_a) {
        return Err(Error::Choice {
            key: "swivel_rad".into(),
            why: format!("{}: posture A leaves the joint limits", c.swivel_rad),
        });
    }
    Ok(q_a)
}

/// How far the operator's wrist moves down, m: to `approach_clearance_m` above the hole,
/// then to the hole's bottom and `press_past_bottom_m` more.
fn press_moves(c: &Choices, model: &LwrModel, q_a: &V7) -> (f64, f64) {
    let s = scene::scenario();
    let tip = (scene::flange(model, q_a) * nalgebra::Point3::new(0.0, 0.0, s.peg.length)).z;
    let approach = tip - s.hole.position[2] - c.approach_clearance_m;
    (
        approach,
        c.approach_clearance_m + s.hole.depth + c.press_past_bottom_m,
    )
}

/// The operator's wrist, home pose plus the press's moves down (the reference is
/// incremental: only the motion counts).
fn wrist(c: &Choices, (approach, press): (f64, f64), t: f64) -> [f64; 16] {
    let smooth = |t0: f64, d: f64| {
        let x = ((t - t0) / d).clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    };
    let t_press = c.press_start_s + c.approach_s + c.settle_s;
    let z = -approach * smooth(c.press_start_s, c.approach_s)
        - press * smooth(t_press, c.press_duration_s);
    let home = Translation3::new(0.4, 0.2, 1.05);
    let mut m = [0.0; 16];
    m[0] = 1.0;
    m[5] = 1.0;
    m[10] = 1.0;
    m[15] = 1.0;
    m[3] = home.x;
    m[7] = home.y;
    m[11] = home.z + z;
    m
}

/// One sample of one run: t, C_g, stiffness error, |F|, xi, k_cms, q.
type Point = (f64, f64, f64, f64, f64, f64, [f64; 7]);

/// One run of the timeline, every 10 ms, and its events.
struct Timeline {
    series: Vec<Point>,
    q_b: V7,
    q_c: V7,
    k_s: V7,
    k_end: f64,
    switch_start: Option<f64>,
    switch_done: Option<f64>,
    contact: Option<f64>,
    peak: f64,
    max_rise: f64,
    drift: (f64, f64),
    inside_limits: bool,
}

/// The timeline from A commanded by `commanded`; with `redundancy` false the
/// minimum-effort controller is never switched on (the robot is left at A).
fn timeline(
    c: &Choices,
    model: &LwrModel,
    q_a: &V7,
    commanded: Commanded,
    redundancy: bool,
    progress: &mut dyn FnMut(f64),
) -> Result<Timeline, Error> {
    let mut g = LockStep::new(c, q_a, commanded)?;
    g.min_effort_on = false;
    g.enter_command_mode(2000)?;
    let k_s = (g
        .cms_state()
        .ok_or_else(|| singular("CMS-CDS did not engage at A"))?)
    .k_s;
    let anchor = g
        .anchor()
        .ok_or_else(|| robot("the solvers took no anchor"))?;
    let moves = press_moves(c, model, q_a);
    let n = (c.seconds * 1000.0).round() as u64;
    let mut out = Timeline {
        series: Vec::with_capacity(n as usize / 10 + 1),
        q_b: *q_a,
        q_c: *q_a,
        k_s,
        k_end: 0.0,
        switch_start: None,
        switch_done: None,
        contact: None,
        peak: 0.0,
        max_rise: 0.0,
        drift: (0.0, 0.0),
        inside_limits: true,
    };
    let mut d = LwrData::default();
    let mut last_e = None::<f64>;
    for k in 0..n {
        let t = k as f64 * 0.001;
        g.min_effort_on = redundancy && t >= c.min_effort_on_s;
        // Motion capture at 200 Hz.
        let frame = (k % 5 == 0).then(|| wrist(c, moves, t));
        let tick = g
            .tick(frame.as_ref().map(|f| (f, true)))?
            .ok_or_else(|| robot("the robot left command mode"))?;
        let f = tick.force.norm();
        out.peak = out.peak.max(f);
        if out.contact.is_none() && f > 0.5 {
            out.contact = Some(t);
        }
        // The handover: the last time xi left 0 before it reached 1.
        if out.switch_done.is_none() && tick.xi == 0.0 {
            out.switch_start = None;
        } else if out.switch_start.is_none() && tick.xi > 0.0 {
            out.switch_start = Some(t);
        }
        if out.switch_done.is_none() && tick.xi >= 1.0 {
            out.switch_done = Some(t);
        }
        if out.switch_done.is_some() {
            if let Some(prev) = last_e {
                out.max_rise = out.max_rise.max(tick.stiffness_error - prev);
            }
            last_e = Some(tick.stiffness_error);
        }
        if t < c.press_start_s {
            out.q_b = tick.q_cmd;
            forward_kinematics(model, &mut d, &tick.q);
            let e = pose_error(&anchor, &frame_pose(model, &d, model.tip));
            out.drift.0 = out.drift.0.max(e.fixed_rows::<3>(0).norm());
            out.drift.1 = out.drift.1.max(e.fixed_rows::<3>(3).norm());
        }
        out.inside_limits &= inside_limits(model, &tick.q_cmd);
        out.q_c = tick.q_cmd;
        out.k_end = tick.k_cms;
        if k % 10 == 0 {
            out.series.push((
                t,
                tick.c_g,
                tick.stiffness_error,
                f,
                tick.xi,
                tick.k_cms,
                tick.q.into(),
            ));
        }
        if k % 500 == 0 {
            progress(k as f64 / n as f64);
        }
    }
    progress(1.0);
    Ok(out)
}

/// The fall of the stiffness error over the last 5 s of `series`, % of its end value.
fn last_5s_drop(series: &[Point]) -> f64 {
    let Some(end) = series.last() else {
        return 0.0;
    };
    let before = series
        .iter()
        .rev()
        .find(|p| p.0 <= end.0 - 5.0)
        .unwrap_or(&series[0]);
    100.0 * (before.2 - end.2) / end.2.max(1e-12)
}

/// Runs experiment 1 in lock-step: the timeline with redundancy control (min-effort, then
/// CMS-CDS) and without (the robot left at A, CMS alone); `progress` is called with the
/// fraction done.
pub fn run(c: &Choices, mut progress: impl FnMut(f64)) -> Result<Paper1, Error> {
    c.check()?;
    let model = c.model();
    let q_a = posture_a(c, &model)?;
    let k_h = c.k_h();
    let w = c.w(&model);
    let with = timeline(c, &model, &q_a, Commanded::CmsCds, true, &mut |f| {
        progress(f * 0.5)
    })?;
    let without = timeline(c, &model, &q_a, Commanded::CmsOnly, false, &mut |f| {
        progress(0.5 + f * 0.5)
    })?;
    if with.switch_start.is_none() || with.switch_done.is_none() {
        return Err(Error::Outcome(
            "the switch never reached xi = 1: the press stayed below f_0 + f_c".into(),
        ));
    }
    let mut d = LwrData::default();
    let mut c_g_of = |q: &V7| {
        forward_kinematics(&model, &mut d, q);
        effort_cost(&gravity_torque(&model, &d), &w)
    };
    let (c_g_a, c_g_b) = (c_g_of(&q_a), c_g_of(&with.q_b));
    let k_s = with.k_s;
    let cms_only_a = error_at(&model, &k_s, &without.q_c, &k_h, without.k_end);
    let cms_only_b = cms_only_at(&model, &k_s, &with.q_b, &k_h, c.norm);
    let cms_cds_c = error_at(&model, &k_s, &with.q_c, &k_h, with.k_end);
    let reduction =
        |base: &CmsOnlyAt| 100.0 * (1.0 - pick(&cms_cds_c, c.norm) / pick(base, c.norm));
    let series = with
        .series
        .iter()
        .zip(&without.series)
        .map(|(a, b)| Sample {
            t: a.0,
            c_g: a.1,
            stiffness_error: a.2,
            force: a.3,
            xi: a.4,
            k_cms: a.5,
            q: a.6,
            c_g_without: b.1,
            stiffness_error_without: b.2,
            force_without: b.3,
        })
        .collect();
    Ok(Paper1 {
        summary: Summary {
            posture_a: q_a.into(),
            posture_b: with.q_b.into(),
            posture_c: with.q_c.into(),
            k_s: k_s.into(),
            c_g_a,
            c_g_b,
            c_g_reduction_percent: 100.0 * (1.0 - c_g_b / c_g_a),
            switch_start_s: with.switch_start.unwrap_or_default(),
            switch_done_s: with.switch_done.unwrap_or_default(),
            contact_s: with.contact.unwrap_or(f64::NAN),
            peak_force_n: with.peak,
            stiffness_error_reduction_percent: reduction(&cms_only_a),
            stiffness_error_reduction_vs_b_percent: reduction(&cms_only_b),
            cms_only_a,
            cms_only_b,
            cms_cds_c,
            stiffness_error_max_rise_after_switch: with.max_rise,
            stiffness_error_last_5s_drop_percent: last_5s_drop(&with.series),
            k_desired_xyz: xyz(&k_h),
            k_cms_cds_xyz: xyz(&realised(&model, &k_s, &with.q_c, with.k_end)),
            k_cms_only_xyz: xyz(&realised(&model, &k_s, &without.q_c, without.k_end)),
            flange_drift_m: with.drift.0,
            flange_drift_rad: with.drift.1,
            inside_limits: with.inside_limits && without.inside_limits,
        },
        series,
    })
}

/// The translational stiffness ellipse of `k` (3x3) projected on the plane of axes
/// (a, b): points of the ellipse {x : x^T K_ab^-1 x = 1} scaled to N/m (the force for a
/// unit displacement direction), `n` of them.
pub fn ellipse(k: &[[f64; 3]; 3], a: usize, b: usize, n: usize) -> Vec<(f64, f64)> {
    let kk = Matrix3::from_fn(|r, c| k[r][c]);
    (0..=n)
        .map(|i| {
            let th = i as f64 / n as f64 * std::f64::consts::TAU;
            let mut u = Vector3::zeros();
            u[a] = th.cos();
            u[b] = th.sin();
            let f = kk * u;
            (f[a], f[b])
        })
        .collect()
}
