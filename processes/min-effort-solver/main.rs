//! min-effort-solver: the minimum-effort null-space controller (eq. 3-5) on the live loop.
//!
//! It publishes q_e on solver/min_effort; the loop around the step (woken by robot/state,
//! the flange reference from sensors/mocap, nothing in monitor mode) is the solvers' shared
//! shell, processes/common/solver.rs.

#[path = "../common/solver.rs"]
mod solver;

use ipc_types::services::SOLVER_MIN_EFFORT;
use nalgebra::Vector6;
use solver::{At, Solver, SolverNode, Step};
use teleimp_control::min_effort::{min_effort_step, MinEffortParams};
use teleimp_control::solver_config::MinEffortConfig;
use teleimp_control::V7;
use teleimp_robot_model::{LwrData, LwrModel};
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::Context;

/// q_e: the flange on its reference, C_g descending in the null space (eq. 3-5).
struct MinEffort {
    params: MinEffortParams,
}

impl Solver for MinEffort {
    const NAME: &'static str = "min-effort-solver";
    const OUTPUT: &'static ipc_types::services::ServiceSpec = &SOLVER_MIN_EFFORT;
    type Config = MinEffortConfig;

    fn new(_: &Context, cfg: &MinEffortConfig, model: &LwrModel) -> Result<Self, Error> {
        Ok(Self {
            params: cfg.params(model),
        })
    }

    fn engage(&mut self, _: &LwrModel, _: &mut LwrData, _: &V7) -> bool {
        true
    }

    fn step(&mut self, at: At<'_>) -> Option<Step> {
        let no_twist = Vector6::zeros();
        let step = min_effort_step(
            at.model,
            at.data,
            at.q,
            at.x_d,
            &no_twist,
            &self.params,
            at.dt,
        );
        Some(Step {
            q: step.q,
            qdot: step.qdot,
            cost: step.cost,
            ..Default::default()
        })
    }
}

fn main() -> std::process::ExitCode {
    node::run::<SolverNode<MinEffort>>(
        "min-effort-solver: minimum gravity effort in the null space of the flange task",
    )
}
