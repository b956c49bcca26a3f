//! The two null-space solvers as the [`crate::shell::SolverShell`] drives them, with the
//! inputs each reads besides the robot state: min-effort-solver's q_e (eq. 3-5), and
//! cms-cds-solver's q_c and K_c (eq. 6-15) with the human stiffness through
//! [`crate::hold::KhHold`] and the share of q_c the robot executes. The solver processes,
//! the lock-step experiments and `teleimp rerun` build these and nothing else.

use nalgebra::Vector6;
use teleimp_robot_model::{LwrData, LwrModel};

use crate::cms_cds::{cms_cds_step, cms_only_step, CmsCdsParams, CmsCdsState, Desired};
use crate::hold::KhHold;
use crate::min_effort::{min_effort_step, MinEffortParams};
use crate::per_joint::{per_joint_step, PerJointParams, PerJointState};
use crate::shell::{At, Solver, Step};
use crate::solver_config::{CmsCdsConfig, MinEffortConfig, Variant};
use crate::stiffness::spd_6x6;
use crate::task::{cms_cds_task_step, min_effort_task_step, Task};
use crate::{M6, V7};

/// q_e: the flange on its reference, C_g descending in the null space (eq. 3-5).
#[derive(Debug, Clone)]
pub struct MinEffortSolver {
    pub params: MinEffortParams,
    /// The task (the paper's whole pose; the experiments may free the peg's axis).
    pub task: Task,
}

impl MinEffortSolver {
    /// From a validated configuration, for `model` (W from its torque limits).
    pub fn new(cfg: &MinEffortConfig, model: &LwrModel) -> Self {
        Self {
            params: cfg.params(model),
            task: Task::Full,
        }
    }
}

impl Solver for MinEffortSolver {
    fn engage(&mut self, _: &LwrModel, _: &mut LwrData, _: &V7) -> bool {
        true
    }

    fn step(&mut self, at: At<'_>) -> Option<Step> {
        let step = match self.task {
            Task::Full => min_effort_step(at, &Vector6::zeros(), &self.params),
            task => min_effort_task_step(at, task, &self.params)?,
        };
        Some(Step {
            q: step.q,
            qdot: step.qdot,
            cost: step.cost,
            ..Default::default()
        })
    }
}

/// An estimator/stiffness sample's K_h and K_h_dot (row-major), if K_h is symmetric
/// positive definite; a non-finite rate entry counts as 0.
pub fn estimate(k_h: &[f64; 36], k_h_dot: &[f64; 36]) -> Option<(M6, M6)> {
    let k_dot = M6::from_row_slice(k_h_dot).map(|v| if v.is_finite() { v } else { 0.0 });
    spd_6x6(k_h).map(|k| (k, k_dot))
}

/// q_c, k_cms and K_c = k_cms K_s tracking the human's K_h (eq. 6-15).
#[derive(Debug, Clone)]
pub struct CmsCdsSolver {
    pub variant: Variant,
    pub task: Task,
    pub params: CmsCdsParams,
    pub per_joint: PerJointParams,
    /// The share of q_c in the command the step starts from (eq. 17's xi as executed).
    q_c_share: f64,
    k_h: M6,
    k_h_dot: M6,
    /// K_h from the estimates, or the safe stiffness (hold_k_h) while they stop; the joint
    /// stiffness sent is blended by the same share toward hold_joint_stiffness.
    hold: KhHold,
    hold_joint_stiffness: [f64; 7],
    state: Option<CmsCdsState>,
    /// The per-joint variant's k, once engaged.
    per_joint_state: Option<PerJointState>,
}

impl CmsCdsSolver {
    /// From a configuration (its stiffnesses were checked when it was read).
    pub fn new(cfg: &CmsCdsConfig) -> Self {
        let (start, safe) = (cfg.k_h(), cfg.hold_stiffness());
        Self {
            variant: cfg.variant,
            task: Task::Full,
            params: cfg.params(),
            per_joint: cfg.per_joint_params(),
            // Until a command says otherwise, q_c commands alone (eq. 15 as printed).
            q_c_share: 1.0,
            k_h: start,
            k_h_dot: M6::zeros(),
            hold: KhHold::new(
                start,
                safe,
                (cfg.stiffness_hold_after_ms * 1e6) as u64,
                (cfg.hold_blend_s * 1e9) as u64,
                (cfg.resume_blend_s * 1e9) as u64,
            ),
            hold_joint_stiffness: cfg.hold_joint_stiffness.get(),
            state: None,
            per_joint_state: None,
        }
    }

    /// This state's other inputs, at `now_ns`: the estimate that came since the last (if
    /// usable: [`estimate`]), through the hold; the share of q_c of the newest command, if
    /// one came and it is a share (else the last is kept).
    pub fn inputs(&mut self, now_ns: u64, estimate: Option<(M6, M6)>, q_c_share: Option<f64>) {
        if let Some(share) = q_c_share.filter(|s| (0.0..=1.0).contains(s)) {
            self.q_c_share = share;
        }
        let tracked = self.hold.update(now_ns, estimate);
        (self.k_h, self.k_h_dot) = (tracked.k_h, tracked.k_h_dot);
    }

    /// Whether the safe stiffness is tracked because estimates stopped, and how many times
    /// that began.
    pub fn stiffness_hold(&self) -> (bool, u64) {
        (self.hold.holding(), self.hold.holds())
    }

    /// The K_h tracked now.
    pub fn k_h(&self) -> &M6 {
        &self.k_h
    }

    /// The controller's state (K_s, k_cms), once engaged.
    pub fn state(&self) -> Option<&CmsCdsState> {
        self.state.as_ref()
    }
}

impl Solver for CmsCdsSolver {
    /// K_s is computed once, when the solvers begin to run (eq. 6). The per-joint
    /// variant's fit starts from that K_c = k_cms K_s.
    fn engage(&mut self, model: &LwrModel, data: &mut LwrData, q: &V7) -> bool {
        self.state = CmsCdsState::engage(model, data, q, &self.k_h, &self.params);
        self.per_joint_state = match (self.variant, &self.state) {
            (Variant::PerJoint, Some(st)) => {
                let start = st.joint_stiffness();
                PerJointState::engage(model, data, q, &self.k_h, &start, &self.per_joint)
            }
            _ => None,
        };
        self.state.is_some()
            && (self.variant != Variant::PerJoint || self.per_joint_state.is_some())
    }

    fn disengage(&mut self) {
        (self.state, self.per_joint_state) = (None, None);
    }

    fn step(&mut self, at: At<'_>) -> Option<Step> {
        let w = self.hold.safe_share();
        let hold = |k: [f64; 7], hold: &[f64; 7]| -> [f64; 7] {
            core::array::from_fn(|i| (1.0 - w) * k[i] + w * hold[i])
        };
        if self.variant == Variant::PerJoint {
            // The whole flange pose: the per-joint law has no reduced task.
            let st = self.per_joint_state.as_mut()?;
            let step = per_joint_step(at, st, &self.k_h, &self.per_joint)?;
            return Some(Step {
                q: step.q,
                qdot: step.qdot,
                cost: step.stiffness_error,
                k_cms: step.k.mean(),
                joint_stiffness: hold(step.k.into(), &self.hold_joint_stiffness),
                stiffness_error: step.stiffness_error,
                relative_error: step.relative_error,
                frozen: step.frozen,
            });
        }
        let (st, p) = (self.state.as_mut()?, &self.params);
        let desired = Desired {
            k_h: &self.k_h,
            k_h_dot: &self.k_h_dot,
            xi: self.q_c_share,
        };
        let step = match (self.variant, self.task) {
            (Variant::CmsOnly, _) => cms_only_step(at, st, &self.k_h, p),
            (Variant::CmsCds, Task::Full) => cms_cds_step(at, st, &desired, p),
            (Variant::CmsCds, task) => cms_cds_task_step(at, st, task, &desired, p),
            // Stepped above.
            (Variant::PerJoint, _) => None,
        }?;
        Some(Step {
            q: step.q,
            qdot: step.qdot,
            cost: step.stiffness_error,
            k_cms: step.k_cms,
            joint_stiffness: hold(st.joint_stiffness().into(), &self.hold_joint_stiffness),
            stiffness_error: step.stiffness_error,
            relative_error: 0.0,
            frozen: step.frozen,
        })
    }
}
