//! cms-cds-solver: the CMS-CDS controller (eq. 6-15) on the live loop.
//!
//! At each robot/state it reads the newest human stiffness estimate (estimator/stiffness;
//! without an estimator, the fixed K_h of its configuration, default_k_h; when estimates stop for
//! stiffness_hold_after_ms, the safe hold_k_h, blended) and publishes q_c, k_cms, the
//! joint stiffness K_c = k_cms K_s and the stiffness error on solver/cms_cds. The loop
//! around the step (woken by robot/state, the flange reference from sensors/mocap, nothing
//! in monitor mode) is the solvers' shared shell, processes/common/solver.rs.
//! K_s is computed once, when the robot enters command mode (eq. 6). `variant = "cms-only"`
//! fits k_cms by least squares without null-space motion. k_dot is fitted to the share of
//! q_c's self-motion the robot executes, read from the newest robot/command (fri-bridge
//! publishes it before the robot/state that wakes this solver): in free motion, where
//! min-effort's q_e is sent, k_cms tracks K_h at the posture the robot is in.

#[path = "../common/solver.rs"]
mod solver;

use ipc_types::services::{ROBOT_COMMAND, SOLVER_CMS_CDS, STIFFNESS};
use ipc_types::{JointCommand, StiffnessEstimate};
use nalgebra::Matrix6;
use solver::{At, Solver, SolverNode, Step};
use teleimp_control::cms_cds::{cms_cds_step, cms_only_step, CmsCdsParams, CmsCdsState};
use teleimp_control::hold::KhHold;
use teleimp_control::solver_config::{CmsCdsConfig, Variant};
use teleimp_control::stiffness::spd_6x6 as spd;
use teleimp_control::V7;
use teleimp_robot_model::{LwrData, LwrModel};
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::{Context, Polled};

/// q_c, k_cms and K_c = k_cms K_s tracking the human's K_h (eq. 6-15).
struct CmsCds {
    /// Read as the latest sample: only robot/state wakes the solver.
    estimates: Polled<StiffnessEstimate>,
    /// fri-bridge's commands, for the share of q_c in the one just sent.
    commands: Polled<JointCommand>,
    q_c_share: f64,
    variant: Variant,
    params: CmsCdsParams,
    k_h: Matrix6<f64>,
    k_h_dot: Matrix6<f64>,
    /// K_h from the estimates, or the safe stiffness (hold_k_h) while they stop; the joint
    /// stiffness sent is blended by the same share toward hold_joint_stiffness.
    hold: KhHold,
    hold_joint_stiffness: [f64; 7],
    state: Option<CmsCdsState>,
}

impl Solver for CmsCds {
    const NAME: &'static str = "cms-cds-solver";
    const OUTPUT: &'static ipc_types::services::ServiceSpec = &SOLVER_CMS_CDS;
    type Config = CmsCdsConfig;

    fn new(ctx: &Context, cfg: &CmsCdsConfig, _: &LwrModel) -> Result<Self, Error> {
        let start = cfg
            .k_h()
            .ok_or("default_k_h is not symmetric positive definite")?;
        Ok(Self {
            estimates: ctx.polled(&STIFFNESS)?,
            commands: ctx.polled(&ROBOT_COMMAND)?,
            // Until a command says otherwise, q_c commands alone (eq. 15 as printed).
            q_c_share: 1.0,
            variant: cfg.variant,
            params: cfg.params(),
            k_h: start,
            k_h_dot: Matrix6::zeros(),
            hold: KhHold::new(
                start,
                cfg.hold_stiffness()
                    .ok_or("hold_k_h is not symmetric positive definite")?,
                (cfg.stiffness_hold_after_ms * 1e6) as u64,
                (cfg.hold_blend_s * 1e9) as u64,
                (cfg.resume_blend_s * 1e9) as u64,
            ),
            hold_joint_stiffness: cfg.hold_joint_stiffness,
            state: None,
        })
    }

    /// The newest estimate, if it is usable (else none came this tick), through the hold;
    /// the newest command's share of q_c, if it is one (else the last).
    fn update_inputs(&mut self) -> Result<(), Error> {
        if let Some(c) = self.commands.latest()? {
            if (0.0..=1.0).contains(&c.q_c_share) {
                self.q_c_share = c.q_c_share;
            }
        }
        let estimate = self.estimates.latest()?.and_then(|e| {
            let k_dot = Matrix6::from_row_slice(&e.k_h_dot);
            spd(&e.k_h).map(|k| (k, k_dot.map(|v| if v.is_finite() { v } else { 0.0 })))
        });
        let tracked = self.hold.update(ipc_types::monotonic_ns(), estimate);
        (self.k_h, self.k_h_dot) = (tracked.k_h, tracked.k_h_dot);
        Ok(())
    }

    fn stiffness_hold(&self) -> Option<(bool, u64)> {
        Some((self.hold.holding(), self.hold.holds()))
    }

    /// K_s is computed once, when the robot enters command mode (eq. 6).
    fn engage(&mut self, model: &LwrModel, data: &mut LwrData, q: &V7) -> bool {
        self.state = CmsCdsState::engage(model, data, q, &self.k_h, &self.params);
        self.state.is_some()
    }

    fn disengage(&mut self) {
        self.state = None;
    }

    fn step(&mut self, at: At<'_>) -> Option<Step> {
        let (st, p) = (self.state.as_mut()?, &self.params);
        let At {
            model,
            data,
            q,
            x_d,
            dt,
        } = at;
        let step = match self.variant {
            Variant::CmsCds => {
                let (k_h, k_h_dot, xi) = (&self.k_h, &self.k_h_dot, self.q_c_share);
                cms_cds_step(model, data, st, q, x_d, k_h, k_h_dot, xi, p, dt)
            }
            Variant::CmsOnly => cms_only_step(model, data, st, q, x_d, &self.k_h, p, dt),
        }?;
        let w = self.hold.safe_share();
        let k_c: [f64; 7] = st.joint_stiffness().into();
        Some(Step {
            q: step.q,
            qdot: step.qdot,
            cost: step.stiffness_error,
            k_cms: step.k_cms,
            joint_stiffness: core::array::from_fn(|i| {
                (1.0 - w) * k_c[i] + w * self.hold_joint_stiffness[i]
            }),
            stiffness_error: step.stiffness_error,
            frozen: step.frozen,
        })
    }

    fn describe(&self) -> String {
        format!("{:?}, ", self.variant)
    }
}

fn main() -> std::process::ExitCode {
    node::run::<SolverNode<CmsCds>>(
        "cms-cds-solver: replicate the human's endpoint stiffness with k_cms and the null space",
    )
}
