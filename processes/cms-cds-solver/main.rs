//! cms-cds-solver: the CMS-CDS controller (eq. 6-15) on the live loop.
//!
//! At each robot/state it reads the newest human stiffness estimate (estimator/stiffness;
//! without an estimator, the fixed K_h of its configuration, default_k_h; when estimates
//! stop for stiffness_hold_after_ms, the safe hold_k_h, blended) and publishes q_c, k_cms,
//! the joint stiffness K_c = k_cms K_s and the stiffness error on solver/cms_cds. The loop
//! around the step (woken by robot/state, the flange reference from sensors/mocap, nothing
//! unless the solvers run) is the solvers' shared node, teleimp_nodes::solver (processes/common), around
//! `teleimp_control::shell`; the solver is `teleimp_control::solvers::CmsCdsSolver`.
//! K_s is computed once, when the solvers begin to run (eq. 6). `variant = "cms-only"`
//! fits k_cms by least squares without null-space motion; `variant = "per-joint"` fits
//! every joint's stiffness (teleimp_control::per_joint, docs/PER_JOINT.md). k_dot is fitted to the share of
//! q_c's self-motion the robot executes, read from the newest robot/command (fri-bridge
//! publishes it before the robot/state that wakes this solver): in free motion, where
//! min-effort's q_e is sent, k_cms tracks K_h at the posture the robot is in.

use ipc_types::services::{ROBOT_COMMAND, SOLVER_CMS_CDS, SOLVER_CMS_CDS_IDLE, STIFFNESS};
use ipc_types::{InputsUsed, JointCommand, StiffnessEstimate};
use teleimp_control::solver_config::CmsCdsConfig;
use teleimp_control::solvers::{estimate, CmsCdsSolver};
use teleimp_nodes::solver::{Inputs, SolverNode};
use teleimp_robot_model::LwrModel;
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::{Context, Polled};

/// Read as the latest samples: only robot/state wakes the solver.
struct CmsCds {
    estimates: Polled<StiffnessEstimate>,
    /// fri-bridge's commands, for the share of q_c in the one just sent.
    commands: Polled<JointCommand>,
}

impl Inputs for CmsCds {
    const NAME: &'static str = "cms-cds-solver";
    const OUTPUT: &'static ipc_types::services::ServiceSpec = &SOLVER_CMS_CDS;
    const IDLE: &'static ipc_types::services::ServiceSpec = &SOLVER_CMS_CDS_IDLE;
    type Config = CmsCdsConfig;
    type Solver = CmsCdsSolver;

    fn open(
        ctx: &Context,
        cfg: &CmsCdsConfig,
        _: &LwrModel,
    ) -> Result<(Self, CmsCdsSolver), Error> {
        let inputs = Self {
            estimates: ctx.polled(&STIFFNESS)?,
            commands: ctx.polled(&ROBOT_COMMAND)?,
        };
        Ok((inputs, CmsCdsSolver::new(cfg)))
    }

    /// The newest estimate, if it is usable (else none came this tick), through the hold;
    /// the newest command's share of q_c, if it is one (else the last).
    fn update(
        &mut self,
        now_ns: u64,
        solver: &mut CmsCdsSolver,
        used: &mut InputsUsed,
    ) -> Result<(), Error> {
        let command = self.commands.latest()?;
        if let Some(c) = &command {
            (used.command_seq, used.command_stamp_ns) = (c.header.seq, c.header.stamp_ns);
        }
        let e = self.estimates.latest()?;
        if let Some(e) = &e {
            (used.estimate_seq, used.estimate_stamp_ns) = (e.header.seq, e.header.stamp_ns);
        }
        let k_h = e.and_then(|e| estimate(&e.k_h, &e.k_h_dot));
        solver.inputs(now_ns, k_h, command.map(|c| c.q_c_share));
        Ok(())
    }

    fn stiffness_hold(solver: &CmsCdsSolver) -> Option<(bool, u64)> {
        Some(solver.stiffness_hold())
    }

    fn describe(solver: &CmsCdsSolver) -> String {
        format!("{:?}, ", solver.variant)
    }
}

fn main() -> std::process::ExitCode {
    node::run::<SolverNode<CmsCds>>(
        "cms-cds-solver: replicate the human's endpoint stiffness with k_cms and the null space",
    )
}
