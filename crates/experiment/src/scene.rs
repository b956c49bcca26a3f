//! The experiments' set-up: the CHOICES the paper leaves open (posture A, W, the payload,
//! K_h, the switch's F_0 and F_c, the gains), the postures derived from them, and the
//! self-motion that moves along the redundancy with the flange held.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, Translation3, Vector3};
use serde::Serialize;
use teleimp_config::{Range, Spd6};
use teleimp_control::cms_cds::null_vector;
use teleimp_control::V7;
use teleimp_robot_model::{
    forward_kinematics, frame_jacobian, frame_pose, inverse_kinematics, lwr4plus_with, pose_error,
    weighted_pseudo_inverse, LwrData, LwrModel, Payload,
};
use teleimp_sim::{Scenario, PEG_IN_HOLE_TOML};

/// robot-sim's start posture: flange pointing down, the peg's tip 5 cm above the hole.
pub const Q_START: [f64; 7] = [0.0, -0.4806, 0.0, 1.4496, 0.0, -1.2113, 0.0];

/// W of eq. 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Weight {
    /// W = I: C_g is the squared gravity torque, Nm^2.
    Identity,
    /// W = diag(1 / tau_max,i^2): each joint's torque against its limit (the solver's
    /// shipped default).
    InverseTorqueSquared,
}

impl Weight {
    /// The minimum-effort gradient gain alpha for this W (C_g with W = I is about 1e4
    /// times larger than with 1/tau_max^2).
    pub fn default_alpha(self) -> f64 {
        match self {
            Weight::Identity => 0.003,
            Weight::InverseTorqueSquared => 100.0,
        }
    }
}

/// The stiffness error norm CMS-CDS descends and reports (eq. 15).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Norm {
    /// The plain norm of vect(K_h - K_real), as the paper prints it.
    Printed,
    /// vect() blocks weighted 1/1000 m/N, 1/100, 1/20 rad/Nm (the shipped solver's CHOICE).
    Weighted,
}

/// Everything the paper does not give, as one value: the experiments' CHOICES. Each field
/// is written to report.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Choices {
    /// W of eq. 3.
    pub w: Weight,
    /// A point mass at 0.06 m along the flange z axis (peg and sensor), kg; the simulated
    /// robot carries it and the solvers' model knows it.
    pub payload_kg: f64,
    /// Posture A: rad of self-motion (flange held) from robot-sim's start posture (the
    /// peg's tip 5 cm above the hole).
    pub swivel_rad: f64,
    /// K_h of experiment 1 (fixed, full).
    pub k_h: Spd6,
    /// The soft switch (eq. 17): below f_0 exactly q_e, above f_0 + f_c exactly q_c, N.
    pub f_0: f64,
    pub f_c: f64,
    /// Gradient gain alpha of the minimum-effort controller.
    pub alpha: f64,
    /// The stiffness error norm CMS-CDS descends.
    pub norm: Norm,
    /// Experiment 1's timeline, s: min-effort switched on; from `press_start_s` the
    /// operator brings the peg to `approach_clearance_m` above the hole in `approach_s`,
    /// holds still for `settle_s`, then inserts it and presses the hole along it in
    /// `press_duration_s` (each move a smoothstep).
    pub min_effort_on_s: f64,
    pub press_start_s: f64,
    pub approach_s: f64,
    pub approach_clearance_m: f64,
    pub settle_s: f64,
    pub press_duration_s: f64,
    /// How far past the hole's bottom the operator's wrist goes, m: the robot's compliance
    /// turns it into the pressing force.
    pub press_past_bottom_m: f64,
    /// Length of experiment 1, s.
    pub seconds: f64,
    /// Joint damping ratios sent with every command (joint-impedance mode).
    pub joint_damping: f64,
    /// Seed of the simulated operator (experiment 2: EMG, wrist motion).
    pub operator_seed: u64,
    /// The solvers' task: false, the whole flange pose (the paper's, 1 DoF of redundancy);
    /// true, the peg's axis free (5 DoF, 2 of redundancy; `teleimp experiment relaxed`).
    pub relaxed: bool,
}

impl Default for Choices {
    fn default() -> Self {
        Self {
            w: Weight::Identity,
            payload_kg: 0.0,
            swivel_rad: 2.8,
            k_h: k_h_fixed(),
            f_0: 2.0,
            f_c: 5.0,
            alpha: Weight::Identity.default_alpha(),
            norm: Norm::Printed,
            min_effort_on_s: 1.0,
            press_start_s: 5.05,
            approach_s: 1.0,
            approach_clearance_m: 0.003,
            settle_s: 0.3,
            press_duration_s: 2.0,
            press_past_bottom_m: 0.04,
            seconds: 20.0,
            joint_damping: 0.7,
            operator_seed: 25,
            relaxed: false,
        }
    }
}

impl Choices {
    /// Why these choices cannot run, naming the option.
    pub fn check(&self) -> Result<(), crate::Error> {
        let bad = |k: &str, why: &str| {
            Err(crate::Error::Choice {
                key: k.into(),
                why: why.into(),
            })
        };
        let within = |key: &str, v: f64, range: Range| match range.refusal(v) {
            Some(why) => bad(key, &why),
            None => Ok(()),
        };
        within(
            "payload_kg",
            self.payload_kg,
            Range::closed(0.0, 10.0, "kg"),
        )?;
        within(
            "swivel_rad",
            self.swivel_rad,
            Range::closed(-3.0, 3.0, "rad"),
        )?;
        within("alpha", self.alpha, Range::above(0.0, 1e4, ""))?;
        within("f_0", self.f_0, Range::below(0.0, 100.0, "N"))?;
        within("f_c", self.f_c, Range::open(0.0, 100.0, "N"))?;
        within("seconds", self.seconds, Range::closed(2.0, 120.0, "s"))?;
        let (a_move, a_pause) = (Range::above(0.05, 10.0, "s"), Range::closed(0.0, 10.0, "s"));
        within("approach_s", self.approach_s, a_move)?;
        within("settle_s", self.settle_s, a_pause)?;
        within("press_duration_s", self.press_duration_s, a_move)?;
        let clearance = Range::below(0.0, 0.05, "m");
        within("approach_clearance_m", self.approach_clearance_m, clearance)?;
        within("press_past_bottom_m", self.press_past_bottom_m, clearance)?;
        within(
            "joint_damping",
            self.joint_damping,
            Range::closed(0.1, 1.0, ""),
        )?;
        if !(self.min_effort_on_s >= 0.0 && self.min_effort_on_s < self.press_start_s) {
            return bad("min_effort_on_s", "must be >= 0 and before press_start_s");
        }
        let moves = [self.approach_s, self.settle_s, self.press_duration_s];
        if self.press_start_s + moves.iter().sum::<f64>() > self.seconds - 1.0 {
            return bad(
                "press_start_s",
                "the press must end at least 1 s before the run does",
            );
        }
        Ok(())
    }

    pub fn payload(&self) -> Payload {
        Payload {
            mass: self.payload_kg,
            com: Vector3::new(0.0, 0.0, 0.06),
        }
    }

    pub fn model(&self) -> LwrModel {
        lwr4plus_with(self.payload())
    }

    /// diag(W) for `model`.
    pub fn w(&self, model: &LwrModel) -> V7 {
        match self.w {
            Weight::Identity => V7::repeat(1.0),
            Weight::InverseTorqueSquared => model.effort_limits().map(|t| 1.0 / (t * t)),
        }
    }

    /// The vect() weights of the chosen norm.
    pub fn norm_weights(&self) -> teleimp_control::stiffness::Vect {
        norm_weights(self.norm)
    }

    pub fn k_h(&self) -> Matrix6<f64> {
        Matrix6::from_fn(|r, c| self.k_h.rows()[r][c])
    }
}

/// The vect() weights of a norm.
pub fn norm_weights(norm: Norm) -> teleimp_control::stiffness::Vect {
    match norm {
        Norm::Printed => teleimp_control::stiffness::Vect::repeat(1.0),
        Norm::Weighted => teleimp_control::cms_cds::CmsCdsParams::default().weights,
    }
}

/// K_h of experiment 1 (CHOICE, full and SPD as the paper's): translational block
/// R diag(900, 500, 1400) N/m R^T with R of roll 0.3, pitch -0.4, yaw 0.7 rad; rotational
/// block 20 I Nm/rad (the paper's rotational stiffness); no coupling.
pub fn k_h_fixed() -> Spd6 {
    let r = Rotation3::from_euler_angles(0.3, -0.4, 0.7);
    let t = r.matrix()
        * Matrix3::from_diagonal(&Vector3::new(900.0, 500.0, 1400.0))
        * r.matrix().transpose();
    let rows = core::array::from_fn(|i| {
        core::array::from_fn(|j| match (i < 3, j < 3) {
            (true, true) => t[(i, j)],
            (false, false) if i == j => 20.0,
            _ => 0.0,
        })
    });
    Spd6::new(rows).expect("R diag(900, 500, 1400) R^T and 20 I are positive definite")
}

/// The peg-in-hole scenario robot-sim ships (configs/scenarios/peg_in_hole.toml).
pub fn scenario() -> Scenario {
    toml::from_str(PEG_IN_HOLE_TOML).expect("the shipped scenario parses")
}

pub fn flange(model: &LwrModel, q: &V7) -> Isometry3<f64> {
    let mut d = LwrData::default();
    forward_kinematics(model, &mut d, q);
    frame_pose(model, &d, model.tip)
}

/// The posture with the flange `down` m lower than at [`Q_START`] (same orientation), by
/// inverse kinematics from Q_START.
pub fn lowered(model: &LwrModel, down: f64) -> Result<V7, crate::Error> {
    let q0 = V7::from(Q_START);
    let x = flange(model, &q0);
    let target = Isometry3::from_parts(
        Translation3::from(x.translation.vector - Vector3::z() * down),
        x.rotation,
    );
    let mut d = LwrData::default();
    // Small steps keep the solution on Q_START's branch.
    let mut q = q0;
    let n = (down.abs() / 0.005).ceil().max(1.0) as usize;
    for k in 1..=n {
        let x_k = Isometry3::from_parts(
            Translation3::from(x.translation.vector - Vector3::z() * down * k as f64 / n as f64),
            x.rotation,
        );
        q = inverse_kinematics(model, &mut d, &q, model.tip, &x_k, 200).map_err(|e| {
            crate::singular(format!(
                "no posture {down} m below the start (error {e:.1e})"
            ))
        })?;
    }
    let e = pose_error(&target, &flange(model, &q)).norm();
    if e > 1e-8 {
        return Err(crate::singular(format!("lowered posture off by {e:.1e}")));
    }
    Ok(q)
}

/// Moves along the null space of the flange Jacobian by `s` rad (a self-motion), with a
/// Newton correction of the pose after every 1 mrad step.
pub fn self_motion(model: &LwrModel, q: &V7, s: f64) -> V7 {
    let mut d = LwrData::default();
    let mut q = *q;
    let x = flange(model, &q);
    let n_steps = (s.abs() / 0.001).ceil() as usize;
    let mut prev = V7::zeros();
    for _ in 0..n_steps {
        forward_kinematics(model, &mut d, &q);
        let j = frame_jacobian(model, &d, model.tip);
        let mut n = null_vector(&j);
        if n.dot(&prev) < 0.0 {
            n = -n;
        }
        prev = n;
        q += n * (s / n_steps as f64);
        forward_kinematics(model, &mut d, &q);
        let e = pose_error(&x, &frame_pose(model, &d, model.tip));
        let j = frame_jacobian(model, &d, model.tip);
        if let Some(jp) = weighted_pseudo_inverse(&j, &V7::repeat(1.0)) {
            q += jp * e;
        }
    }
    q
}

/// Whether every joint of q is inside the model's limits.
pub fn inside_limits(model: &LwrModel, q: &V7) -> bool {
    (0..7).all(|i| q[i] > model.joints[i].lower && q[i] < model.joints[i].upper)
}
