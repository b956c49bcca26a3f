//! Experiment 2 of the paper (section IV-B): a teleoperated peg-in-hole. A simulated
//! operator run is recorded once (raw EMG at 2 kHz through the stiffness estimator to a
//! time-varying K_h at 1 kHz; the wrist as motion capture sees it at 200 Hz), then replayed
//! through the Cartesian Tele-Impedance baseline, CMS-CDS and CMS alone (each commanding
//! the robot by itself), on the same equilibrium path (the reference of the same wrist
//! frames) and the same K_h; and through the whole graph (min-effort in free motion, the
//! soft switch, CMS-CDS in contact) for C_g with and without minimum effort.
//!
//! Each controller's realised endpoint stiffness is computed from what it commands: the
//! Cartesian law's K_h; (J K_c^-1 J^T)^-1 at the measured posture for the joint stiffness
//! K_c sent. [`probe`] checks it once by pushing the simulated robot with small forces.

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use serde::Serialize;
use teleimp_control::cms_cds::{realised_stiffness, weighted};
use teleimp_control::stiffness::sei;
use teleimp_control::V7;
use teleimp_emg::Estimator;
use teleimp_robot_model::{forward_kinematics, frame_jacobian, LwrData, LwrModel};
use teleimp_sim::arm::{ArmConfig, ArmTask, MocapGenerator};
use teleimp_sim::operator::{true_estimator_model, EmgGenerator, Operator};

use crate::lockstep::{Commanded, LockStep};
use crate::scene::{self, Choices};
use crate::{robot, singular, Error};

/// The recorded operator run, one entry per 1 ms.
#[derive(Debug, Clone)]
pub struct OperatorRun {
    /// The EMG envelopes (MVC units) and activations at each ms.
    pub envelopes: Vec<[f64; 8]>,
    pub k_h: Vec<Matrix6<f64>>,
    pub k_h_dot: Vec<Matrix6<f64>>,
    /// A motion-capture frame (wrist pose row-major, seen) every 5 ms, else None.
    pub wrist: Vec<Option<([f64; 16], bool)>>,
}

/// The script of one peg-in-hole cycle (reach, insert, push, pull off, rest), s.
pub const SECONDS: f64 = 10.0;

/// Records the simulated operator `seed` for one cycle of its script: EMG through the
/// estimator's pipeline (estimate every second 2 kHz sample), the arm through motion
/// capture.
pub fn record_operator(seed: u64, start_height: f64) -> OperatorRun {
    let op = Operator::new(seed);
    let mut emg = EmgGenerator::new(seed);
    let mut estimator = Estimator::new(true_estimator_model(seed, EmgGenerator::RATE_HZ), 2);
    let task = ArmTask::for_scenario(&scene::scenario(), start_height);
    let mut mocap = MocapGenerator::new(seed, ArmConfig::default(), task);
    let n = (SECONDS * 1000.0) as usize;
    let mut run = OperatorRun {
        envelopes: Vec::with_capacity(n),
        k_h: Vec::with_capacity(n),
        k_h_dot: Vec::with_capacity(n),
        wrist: Vec::with_capacity(n),
    };
    for k in 0..n {
        let t = k as f64 * 0.001;
        let mut p = [0.0; 8];
        let mut env = [0.0; 8];
        for half in 0..2 {
            let (c, f) = Operator::script(t + half as f64 * 0.0005);
            let raw = emg.sample(&op.activations(c, f), &op.mvc);
            (env, p) = estimator.envelope.step(&raw);
        }
        let e = estimator.estimate(&p);
        run.envelopes.push(env);
        run.k_h.push(e.k_h);
        run.k_h_dot.push(e.k_h_dot);
        run.wrist.push((k % 5 == 0).then(|| {
            let f = mocap.frame(t);
            (
                f.wrist_pose.unwrap_or([f64::NAN; 16]),
                f.wrist_pose.is_some(),
            )
        }));
    }
    run
}

/// One replay's record every 10 ms, and its realised stiffness every ms.
#[derive(Debug, Clone, Serialize)]
pub struct Replay {
    pub t: Vec<f64>,
    /// The force at the flange, N.
    pub force: Vec<[f64; 3]>,
    pub c_g: Vec<f64>,
    pub k_cms: Vec<f64>,
    /// CMS alone's k_cms (the least-squares fit) at the posture commanded, K_s as engaged.
    pub k_cms_fit: Vec<f64>,
    pub xi: Vec<f64>,
    /// Realised and desired translational diagonal (N/m) every 10 ms.
    pub k_real_diag: Vec<[f64; 3]>,
    pub k_des_diag: Vec<[f64; 3]>,
    /// SEI (eq. 18) per axis x, y, z and their mean, over every ms.
    pub sei: [f64; 4],
}

/// The realised endpoint stiffness (J K_c^-1 J^T)^-1 of joint stiffness `k_c` at q (eq. 7
/// with k_cms = 1: teleimp_control's weighted J K_c^-1 J^T).
pub fn joint_stiffness_realised(model: &LwrModel, q: &V7, k_c: &V7) -> Option<Matrix6<f64>> {
    if !k_c.iter().all(|k| *k > 0.0) {
        return None;
    }
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    let j = frame_jacobian(model, &d, model.tip);
    Some(realised_stiffness(&weighted(&j, k_c)?, 1.0))
}

fn diag3(k: &Matrix6<f64>) -> [f64; 3] {
    [k[(0, 0)], k[(1, 1)], k[(2, 2)]]
}

/// Replays the operator run through `commanded` from posture `q0`; `min_effort`: with
/// min-effort-solver in the graph (blended by the soft switch), else the controller
/// commands alone.
pub fn replay(
    c: &Choices,
    q0: &V7,
    run: &OperatorRun,
    commanded: Commanded,
    min_effort: bool,
    progress: &mut dyn FnMut(f64),
) -> Result<Replay, Error> {
    let mut g = LockStep::new(c, q0, commanded)?;
    g.min_effort_on = min_effort;
    g.min_effort_running = min_effort;
    g.k_h = run.k_h[0];
    g.enter_command_mode(2000)?;
    let model = g.model.clone();
    let n = run.k_h.len();
    let mut out = Replay {
        t: vec![],
        force: vec![],
        c_g: vec![],
        k_cms: vec![],
        k_cms_fit: vec![],
        xi: vec![],
        k_real_diag: vec![],
        k_des_diag: vec![],
        sei: [0.0; 4],
    };
    let (mut desired, mut realised) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for k in 0..n {
        // The estimate of the previous ms is the newest the solvers and the bridge have
        // (the estimator publishes it; they read it on their next wake-up).
        let prev = k.saturating_sub(1);
        g.k_h = run.k_h[prev];
        g.k_h_dot = run.k_h_dot[prev];
        let frame = run.wrist[k].as_ref().map(|(m, seen)| (m, *seen));
        let tick = g
            .tick(frame)?
            .ok_or_else(|| robot("the robot left command mode"))?;
        let k_real = match commanded {
            Commanded::Cartesian => tick.k_h,
            _ => joint_stiffness_realised(&model, &tick.q, &tick.stiffness)
                .ok_or_else(|| singular("the joint stiffness sent is not positive"))?,
        };
        desired.push(run.k_h[k]);
        realised.push(k_real);
        if k % 10 == 0 {
            out.t.push(tick.t);
            out.force.push(tick.force.into());
            out.c_g.push(tick.c_g);
            out.k_cms.push(tick.k_cms);
            out.k_cms_fit.push(g.cms_state().map_or(0.0, |st| {
                crate::paper1::k_cms_fit(&model, &st.k_s, &tick.q_cmd, &tick.k_h, c.norm)
            }));
            out.xi.push(tick.xi);
            out.k_real_diag.push(diag3(&k_real));
            out.k_des_diag.push(diag3(&run.k_h[k]));
        }
        if k % 500 == 0 {
            progress(k as f64 / n as f64);
        }
    }
    progress(1.0);
    let s = sei(&desired, &realised);
    let axes: Vec<f64> = s.iter().map(|v| v.unwrap_or(f64::NAN)).collect();
    out.sei = [
        axes[0],
        axes[1],
        axes[2],
        (axes[0] + axes[1] + axes[2]) / 3.0,
    ];
    Ok(out)
}

/// What a probe measured: the translational stiffness from pushes along x, y, z against
/// the one computed from the command.
#[derive(Debug, Clone, Serialize)]
pub struct Probe {
    pub posture: [f64; 7],
    pub measured_xyz: [[f64; 3]; 3],
    pub computed_xyz: [[f64; 3]; 3],
    /// |measured - computed|_F / |computed|_F.
    pub relative_difference: f64,
    pub push_n: f64,
}

/// Probes `commanded` at posture `q0` with K_h `k_h` held: the robot settles, then a push
/// of `push` N along each axis in turn moves the flange; the compliance from the
/// displacements, inverted, is the measured translational stiffness. The computed one is
/// the translational block of K_real^-1, inverted (a force with no torque).
pub fn probe(
    c: &Choices,
    q0: &V7,
    k_h: &Matrix6<f64>,
    commanded: Commanded,
    push: f64,
) -> Result<Probe, Error> {
    let mut g = LockStep::new(c, q0, commanded)?;
    g.min_effort_on = false;
    g.min_effort_running = false;
    g.k_h = *k_h;
    g.enter_command_mode(2000)?;
    let model = g.model.clone();
    let settle = |g: &mut LockStep, ms: usize| -> Result<crate::lockstep::Tick, Error> {
        let mut last = None;
        for _ in 0..ms {
            last = g.tick(None)?;
        }
        last.ok_or_else(|| robot("the robot left command mode"))
    };
    let rest = settle(&mut g, 1500)?;
    let x0 = scene::flange(&model, &rest.q).translation.vector;
    let mut compliance = Matrix3::zeros();
    for axis in 0..3 {
        let mut w = Vector6::zeros();
        w[axis] = push;
        g.kuka.env.push = w;
        let pushed = settle(&mut g, 2500)?;
        let dx = scene::flange(&model, &pushed.q).translation.vector - x0;
        compliance.set_column(axis, &(dx / push));
        g.kuka.env.push = Vector6::zeros();
        settle(&mut g, 1500)?;
    }
    let measured = compliance
        .try_inverse()
        .ok_or_else(|| singular("the probe's compliance is singular"))?;
    let k_real = match commanded {
        Commanded::Cartesian => rest.k_h,
        _ => joint_stiffness_realised(&model, &rest.q, &rest.stiffness)
            .ok_or_else(|| singular("the joint stiffness sent is not positive"))?,
    };
    let c_real = k_real
        .try_inverse()
        .ok_or_else(|| singular("K_real is singular"))?;
    let computed = c_real
        .fixed_view::<3, 3>(0, 0)
        .into_owned()
        .try_inverse()
        .ok_or_else(|| singular("the translational compliance is singular"))?;
    let m3 = |m: &Matrix3<f64>| core::array::from_fn(|r| core::array::from_fn(|c| m[(r, c)]));
    Ok(Probe {
        posture: rest.q.into(),
        measured_xyz: m3(&measured),
        computed_xyz: m3(&computed),
        relative_difference: (measured - computed).norm() / computed.norm(),
        push_n: push,
    })
}

/// Experiment 2's results.
#[derive(Debug, Clone, Serialize)]
pub struct Paper2 {
    pub cartesian: Replay,
    pub cms_cds: Replay,
    pub cms_only: Replay,
    /// The whole graph: min-effort, the soft switch, CMS-CDS.
    pub graph: Replay,
    /// RMS of |F_cartesian - F_cms_cds| over the run, % of the Cartesian run's peak |F|.
    pub force_rms_difference_percent_of_peak: f64,
    /// The same over the samples in contact only (|F| above 0.5 N in either run).
    pub force_rms_difference_in_contact_percent_of_peak: f64,
    /// The whole graph in free motion (xi = 0, min-effort's q_e sent): the largest
    /// |k_cms - k_fit| / k_fit, %, with k_fit CMS alone's fit at the posture commanded.
    pub graph_free_motion_k_cms_off_fit_percent: f64,
    pub peak_force_cartesian_n: f64,
    /// The realised stiffness checked by pushing the robot (at the start posture, K_h of
    /// mid-run held): (J K_c^-1 J^T)^-1, the formula of CMS-CDS and CMS alone, probed with
    /// the cms-only variant (no null-space motion while it is pushed); the Cartesian law.
    pub probe_joint_stiffness: Probe,
    pub probe_cartesian: Probe,
    /// EMG envelopes every 10 ms (MVC units). The reference profile of k_cms is the CMS
    /// alone replay's k_cms (its least-squares fit at every step).
    pub envelopes: Vec<[f64; 8]>,
}

/// Records the choices' simulated operator for a robot starting at `q0` (the script's
/// heights are the peg tip's above the hole there).
pub fn record_for(c: &Choices, q0: &V7) -> OperatorRun {
    let s = scene::scenario();
    let tip = scene::flange(&c.model(), q0) * nalgebra::Point3::new(0.0, 0.0, s.peg.length);
    record_operator(c.operator_seed, tip.z - s.hole.position[2])
}

/// Runs experiment 2 from posture `q0`; `progress` is called with the fraction done.
pub fn run(c: &Choices, q0: &V7, mut progress: impl FnMut(f64)) -> Result<Paper2, Error> {
    c.check()?;
    let rec = record_for(c, q0);
    progress(0.05);
    let mut replay_as = |commanded, min_effort, at: f64| {
        replay(c, q0, &rec, commanded, min_effort, &mut |f| {
            progress(at + 0.2 * f)
        })
    };
    let cartesian = replay_as(Commanded::Cartesian, false, 0.05)?;
    let cms_cds = replay_as(Commanded::CmsCds, false, 0.25)?;
    let cms_only = replay_as(Commanded::CmsOnly, false, 0.45)?;
    let graph = replay_as(Commanded::CmsCds, true, 0.65)?;
    let k_mid = rec.k_h[rec.k_h.len() / 2];
    let probe_joint_stiffness = probe(c, q0, &k_mid, Commanded::CmsOnly, 1.0)?;
    progress(0.92);
    let probe_cartesian = probe(c, q0, &k_mid, Commanded::Cartesian, 1.0)?;
    progress(1.0);
    let diff: Vec<f64> = cartesian
        .force
        .iter()
        .zip(&cms_cds.force)
        .map(|(a, b)| (Vector3::from(*a) - Vector3::from(*b)).norm_squared())
        .collect();
    let rms = (diff.iter().sum::<f64>() / diff.len().max(1) as f64).sqrt();
    let touching: Vec<f64> = cartesian
        .force
        .iter()
        .zip(&cms_cds.force)
        .zip(&diff)
        .filter(|((a, b), _)| Vector3::from(**a).norm() > 0.5 || Vector3::from(**b).norm() > 0.5)
        .map(|(_, d)| *d)
        .collect();
    let rms_contact = (touching.iter().sum::<f64>() / touching.len().max(1) as f64).sqrt();
    let peak = cartesian
        .force
        .iter()
        .map(|f| Vector3::from(*f).norm())
        .fold(0.0, f64::max);
    let off_fit = (0..graph.t.len())
        .filter(|&i| graph.xi[i] == 0.0 && graph.k_cms_fit[i] > 0.0)
        .map(|i| 100.0 * (graph.k_cms[i] - graph.k_cms_fit[i]).abs() / graph.k_cms_fit[i])
        .fold(0.0, f64::max);
    Ok(Paper2 {
        graph_free_motion_k_cms_off_fit_percent: off_fit,
        force_rms_difference_percent_of_peak: 100.0 * rms / peak.max(1e-9),
        force_rms_difference_in_contact_percent_of_peak: 100.0 * rms_contact / peak.max(1e-9),
        peak_force_cartesian_n: peak,
        envelopes: rec.envelopes.iter().step_by(10).copied().collect(),
        cartesian,
        cms_cds,
        cms_only,
        graph,
        probe_joint_stiffness,
        probe_cartesian,
    })
}
