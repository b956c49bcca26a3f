//! min-effort-solver: the minimum-effort null-space controller (eq. 3-5) on the live loop.
//!
//! It publishes q_e on solver/min_effort. The loop around the step (woken by robot/state,
//! the flange reference from sensors/mocap, nothing unless the solvers run) is the
//! solvers' shared node, teleimp_nodes::solver (processes/common), around `teleimp_control::shell`.

use ipc_types::services::{SOLVER_MIN_EFFORT, SOLVER_MIN_EFFORT_IDLE};
use teleimp_control::solver_config::MinEffortConfig;
use teleimp_control::solvers::MinEffortSolver;
use teleimp_nodes::solver::{Inputs, SolverNode};
use teleimp_robot_model::LwrModel;
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::Context;

/// min-effort reads nothing besides the robot's state and the operator's wrist.
struct MinEffort;

impl Inputs for MinEffort {
    const NAME: &'static str = "min-effort-solver";
    const OUTPUT: &'static ipc_types::services::ServiceSpec = &SOLVER_MIN_EFFORT;
    const IDLE: &'static ipc_types::services::ServiceSpec = &SOLVER_MIN_EFFORT_IDLE;
    type Config = MinEffortConfig;
    type Solver = MinEffortSolver;

    fn open(
        _: &Context,
        cfg: &MinEffortConfig,
        model: &LwrModel,
    ) -> Result<(Self, MinEffortSolver), Error> {
        Ok((MinEffort, MinEffortSolver::new(cfg, model)))
    }
}

fn main() -> std::process::ExitCode {
    node::run::<SolverNode<MinEffort>>(
        "min-effort-solver: minimum gravity effort in the null space of the flange task",
    )
}
