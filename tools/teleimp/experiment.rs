//! `teleimp experiment`: the paper's first experiment, in process and deterministic, on the
//! same crates as the live graph. The robot is assumed to follow the commanded joint
//! positions exactly (a kinematic run at 1 kHz); the flange pose is held throughout, so the
//! full 6-D task leaves 1 redundant degree of freedom, as in the paper.
//!
//! Posture A: the flange pointing down 5 cm above the hole (robot-sim's start posture), the
//! elbow swivelled out of the vertical plane by `--swivel` rad of self-motion.
//! K_h (CMS-CDS): translational block R diag(900, 500, 1400) N/m R^T with R the rotation of
//! roll 0.3, pitch -0.4, yaw 0.7 rad; rotational block 20 I Nm/rad (the paper's); no
//! coupling.

use clap::{Args, Subcommand, ValueEnum};
use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use serde::Serialize;
use teleimp_control::cms_cds::{
    cms_cds_step, cms_only_step, null_vector, CmsCdsParams, CmsCdsState,
};
use teleimp_control::min_effort::{effort_cost, min_effort_step, MinEffortParams};
use teleimp_control::V7;
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, gravity_torque, lwr4plus, pose_error, LwrData,
    LwrModel,
};

/// robot-sim's start posture: flange down, peg tip 5 cm above the hole.
const Q_START: [f64; 7] = [0.0, -0.4806, 0.0, 1.4496, 0.0, -1.2113, 0.0];
const DT: f64 = 0.001;

#[derive(Subcommand, Debug)]
pub enum Experiment {
    /// From posture A, the minimum-effort controller drives the self-motion to posture B
    /// (flange held) and reports C_g(A), C_g(B) and the reduction.
    MinEffort(Common),
    /// Min-effort to B, then CMS-CDS engaged with a fixed SPD K_h: reports the stiffness error
    /// norm of CMS only versus CMS + CDS at the end (posture C), and the reduction.
    CmsCds(Common),
}

#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Self-motion (rad along the unit null-space direction) from robot-sim's start posture
    /// to posture A.
    #[arg(long, default_value_t = 2.6, allow_negative_numbers = true)]
    swivel: f64,
    /// Simulated seconds for each controller.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Gradient gain alpha of the minimum-effort controller.
    #[arg(long, default_value_t = 100.0)]
    alpha: f64,
    /// The stiffness error norm CMS-CDS descends and reports: `weighted` (vect() blocks
    /// weighted 1/1000 m/N, 1/100, 1/20 rad/Nm, the shipped solver's CHOICE) or `printed`
    /// (eq. 15's plain norm of vect(K_h - K_real), as the paper prints it).
    #[arg(long, value_enum, default_value_t = Norm::Weighted)]
    norm: Norm,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Norm {
    Weighted,
    Printed,
}

fn fk(model: &LwrModel, data: &mut LwrData, q: &V7) {
    forward_kinematics(model, data, q);
}

/// Moves along the null space of the flange Jacobian by `s` rad (a self-motion).
fn self_motion(model: &LwrModel, q: &V7, s: f64) -> V7 {
    let mut d = LwrData::default();
    let mut q = *q;
    let x = {
        fk(model, &mut d, &q);
        frame_pose(model, &d, model.tip)
    };
    let n_steps = (s.abs() / 0.001).ceil() as usize;
    let mut prev = V7::zeros();
    for _ in 0..n_steps {
        fk(model, &mut d, &q);
        let j = frame_jacobian(model, &d, model.tip);
        let mut n = null_vector(&j);
        if n.dot(&prev) < 0.0 {
            n = -n;
        }
        prev = n;
        // Null-space step, then a Newton correction of the pose.
        q += n * (s / n_steps as f64);
        fk(model, &mut d, &q);
        let e = pose_error(&x, &frame_pose(model, &d, model.tip));
        let j = frame_jacobian(model, &d, model.tip);
        if let Some(jp) = teleimp_robot_model::weighted_pseudo_inverse(&j, &V7::repeat(1.0)) {
            q += jp * e;
        }
    }
    q
}

fn k_h() -> Matrix6<f64> {
    let r = Rotation3::from_euler_angles(0.3, -0.4, 0.7);
    let t = r.matrix()
        * Matrix3::from_diagonal(&Vector3::new(900.0, 500.0, 1400.0))
        * r.matrix().transpose();
    let mut k = Matrix6::identity() * 20.0;
    k.fixed_view_mut::<3, 3>(0, 0).copy_from(&t);
    k
}

#[derive(Serialize)]
struct MinEffortReport {
    posture_a: [f64; 7],
    posture_b: [f64; 7],
    c_g_a: f64,
    c_g_b: f64,
    reduction_percent: f64,
    flange_drift_m: f64,
    flange_drift_rad: f64,
    seconds: f64,
    alpha: f64,
}

#[derive(Serialize)]
struct CmsCdsReport {
    min_effort: MinEffortReport,
    posture_c: [f64; 7],
    k_h: [[f64; 6]; 6],
    k_cms_only: f64,
    k_cms_cds: f64,
    error_cms_only: f64,
    error_cms_cds: f64,
    reduction_percent: f64,
    flange_drift_m: f64,
    flange_drift_rad: f64,
    frozen_steps: usize,
    norm: Norm,
}

fn run_min_effort(model: &LwrModel, c: &Common) -> Result<MinEffortReport, String> {
    let q_a = self_motion(model, &V7::from(Q_START), c.swivel);
    let limits_ok =
        (0..7).all(|i| q_a[i] > model.joints[i].lower && q_a[i] < model.joints[i].upper);
    if !limits_ok {
        return Err(format!("--swivel {} leaves the joint limits", c.swivel));
    }
    let mut d = LwrData::default();
    fk(model, &mut d, &q_a);
    let x_d = frame_pose(model, &d, model.tip);
    let mut p = MinEffortParams::for_model(model);
    p.alpha = c.alpha;
    let c_g_a = effort_cost(&gravity_torque(model, &d), &p.w);
    let mut q = q_a;
    let (mut dp, mut dr) = (0.0f64, 0.0f64);
    for _ in 0..(c.seconds / DT).round() as usize {
        let s = min_effort_step(model, &mut d, &q, &x_d, &Vector6::zeros(), &p, DT);
        dp = dp.max(s.pose_error.fixed_rows::<3>(0).norm());
        dr = dr.max(s.pose_error.fixed_rows::<3>(3).norm());
        q = s.q;
    }
    fk(model, &mut d, &q);
    let c_g_b = effort_cost(&gravity_torque(model, &d), &p.w);
    Ok(MinEffortReport {
        posture_a: q_a.into(),
        posture_b: q.into(),
        c_g_a,
        c_g_b,
        reduction_percent: 100.0 * (1.0 - c_g_b / c_g_a),
        flange_drift_m: dp,
        flange_drift_rad: dr,
        seconds: c.seconds,
        alpha: c.alpha,
    })
}

fn run_cms_cds(model: &LwrModel, c: &Common) -> Result<CmsCdsReport, String> {
    let me = run_min_effort(model, c)?;
    let q_b = V7::from(me.posture_b);
    let mut d = LwrData::default();
    fk(model, &mut d, &q_b);
    let x_d = frame_pose(model, &d, model.tip);
    let k_h = k_h();
    let mut p = CmsCdsParams::default();
    if c.norm == Norm::Printed {
        p.weights = teleimp_control::stiffness::Vect::repeat(1.0);
    }
    let mut state = CmsCdsState::engage(model, &mut d, &q_b, &k_h, &p)
        .ok_or("J K_s^-1 J^T is singular at B")?;
    let mut cms = state;
    let only =
        cms_only_step(model, &mut d, &mut cms, &q_b, &x_d, &k_h, &p, DT).ok_or("singular at B")?;
    let mut q = q_b;
    let (mut dp, mut dr, mut frozen) = (0.0f64, 0.0f64, 0);
    let mut last = None;
    for _ in 0..(c.seconds / DT).round() as usize {
        let s = cms_cds_step(
            model,
            &mut d,
            &mut state,
            &q,
            &x_d,
            &k_h,
            &Matrix6::zeros(),
            &p,
            DT,
        )
        .ok_or("singular on the way")?;
        dp = dp.max(s.pose_error.fixed_rows::<3>(0).norm());
        dr = dr.max(s.pose_error.fixed_rows::<3>(3).norm());
        frozen += s.frozen as usize;
        q = s.q;
        last = Some(s);
    }
    let s = last.ok_or("--seconds is too short")?;
    Ok(CmsCdsReport {
        min_effort: me,
        posture_c: q.into(),
        k_h: core::array::from_fn(|r| core::array::from_fn(|col| k_h[(r, col)])),
        k_cms_only: only.k_cms,
        k_cms_cds: s.k_cms,
        error_cms_only: only.stiffness_error,
        error_cms_cds: s.stiffness_error,
        reduction_percent: 100.0 * (1.0 - s.stiffness_error / only.stiffness_error),
        flange_drift_m: dp,
        flange_drift_rad: dr,
        frozen_steps: frozen,
        norm: c.norm,
    })
}

fn print_min_effort(r: &MinEffortReport) {
    println!(
        "minimum-effort, flange held, {} s at 1 kHz, alpha {}:",
        r.seconds, r.alpha
    );
    println!(
        "  posture A  {:?}",
        r.posture_a.map(|v| (v * 1e4).round() / 1e4)
    );
    println!(
        "  posture B  {:?}",
        r.posture_b.map(|v| (v * 1e4).round() / 1e4)
    );
    println!(
        "  C_g(A) = {:.6}, C_g(B) = {:.6}: {:.1} % less (paper: about 22 %)",
        r.c_g_a, r.c_g_b, r.reduction_percent
    );
    println!(
        "  flange drift at most {:.2e} m, {:.2e} rad",
        r.flange_drift_m, r.flange_drift_rad
    );
}

pub fn run(e: Experiment) -> Result<(), Box<dyn std::error::Error>> {
    let model = lwr4plus();
    match e {
        Experiment::MinEffort(c) => {
            check(&c)?;
            let r = run_min_effort(&model, &c)?;
            if c.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print_min_effort(&r);
            }
        }
        Experiment::CmsCds(c) => {
            check(&c)?;
            let r = run_cms_cds(&model, &c)?;
            if c.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                print_min_effort(&r.min_effort);
                println!(
                    "CMS-CDS from B with the fixed K_h, flange held, {} s:",
                    c.seconds
                );
                println!(
                    "  posture C  {:?}",
                    r.posture_c.map(|v| (v * 1e4).round() / 1e4)
                );
                println!(
                    "  stiffness error norm: CMS only {:.4} (k_cms {:.1} Nm/rad), CMS + CDS \
                     {:.4} (k_cms {:.1}): {:.1} % less (paper: 11.2 %)",
                    r.error_cms_only,
                    r.k_cms_only,
                    r.error_cms_cds,
                    r.k_cms_cds,
                    r.reduction_percent
                );
                println!(
                    "  ({})",
                    match r.norm {
                        Norm::Weighted =>
                            "norm of vect(K_h - K_real) with blocks weighted \
                                           1/1000 m/N, 1/100, 1/20 rad/Nm",
                        Norm::Printed => "eq. 15's plain norm of vect(K_h - K_real), as printed",
                    }
                );
                println!(
                    "  flange drift at most {:.2e} m, {:.2e} rad; CDS frozen in {} steps",
                    r.flange_drift_m, r.flange_drift_rad, r.frozen_steps
                );
            }
        }
    }
    Ok(())
}

fn check(c: &Common) -> Result<(), String> {
    if !(c.seconds > 0.0 && c.seconds <= 600.0) {
        return Err("--seconds must be within 0..=600".into());
    }
    if !(c.alpha > 0.0 && c.alpha.is_finite()) {
        return Err("--alpha must be positive".into());
    }
    if !c.swivel.is_finite() || c.swivel.abs() > 3.0 {
        return Err("--swivel must be within -3..=3 rad".into());
    }
    Ok(())
}
