//! The live node both null-space solvers share:
//! woken by each robot/state, it reads the inputs that arrived (the motion-capture frames,
//! and what the solver reads besides: [`Inputs`]), hands them to the solvers' shell
//! (`teleimp_control::shell`: engage, anchor, hold, brake, limits, the step; the same shell
//! the experiments run) and publishes the target with the state's origin_ns, when it was
//! woken, how long the shell took and which inputs it used; a state without a target goes
//! to the solver's idle service with its inputs, so a recording holds every state the
//! solver handled and what it read (`teleimp rerun`).

use std::path::PathBuf;
use std::time::Duration;

use ipc_types::services::{ServiceSpec, MOCAP, ROBOT_STATE};
use ipc_types::SolverCounters;
use ipc_types::{mocap_valid, monotonic_ns, InputsUsed, JointTarget, MocapFrame, RobotState};
use ipc_types::{solver_outcome, SolverIdle};
use serde::de::DeserializeOwned;
use teleimp_control::reference::ReferenceConfig;
use teleimp_control::shell::{self, Outcome, ShellConfig, SolverShell, StateView};
use teleimp_robot_model::{LwrModel, PayloadConfig};
use teleimp_runtime::config::{self, Validate};
use teleimp_runtime::node::{Error, Node};
use teleimp_runtime::{Context, Polled, ProcessArgs, Publisher, Subscriber};

/// The flags of a solver process.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// TOML configuration (configs/solvers/NAME.toml); built-in defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// What the node needs from a solver's configuration.
pub trait SolverConfig: DeserializeOwned + Default + Validate {
    fn payload(&self) -> &PayloadConfig;
    fn reference(&self) -> &ReferenceConfig;
    /// The control period, s.
    fn dt(&self) -> f64;
}

/// Both solvers' configurations, for any solver binary that includes this node.
macro_rules! solver_config {
    ($($t:ty),*) => {$(
        impl SolverConfig for $t {
            fn payload(&self) -> &PayloadConfig {
                &self.payload
            }
            fn reference(&self) -> &ReferenceConfig {
                &self.reference
            }
            fn dt(&self) -> f64 {
                self.dt
            }
        }
    )*};
}

solver_config!(
    teleimp_control::solver_config::MinEffortConfig,
    teleimp_control::solver_config::CmsCdsConfig
);

/// What a solver process reads besides robot/state and sensors/mocap, and hands to its
/// solver before each state.
pub trait Inputs: Sized {
    const NAME: &'static str;
    /// Where its targets go, and the states without one.
    const OUTPUT: &'static ServiceSpec;
    const IDLE: &'static ServiceSpec;
    type Config: SolverConfig;
    type Solver: shell::Solver;

    /// The readers opened on `ctx`, and the solver for `model`.
    fn open(
        ctx: &Context,
        cfg: &Self::Config,
        model: &LwrModel,
    ) -> Result<(Self, Self::Solver), Error>;
    /// Called on every robot/state, woken at `now_ns`, before the shell; notes in `used`
    /// which samples it read.
    fn update(
        &mut self,
        _now_ns: u64,
        _solver: &mut Self::Solver,
        _used: &mut InputsUsed,
    ) -> Result<(), Error> {
        Ok(())
    }
    /// A line for the start-up message, after the name.
    fn describe(_solver: &Self::Solver) -> String {
        String::new()
    }
    /// Whether the solver tracks its safe stiffness because estimates stopped, and how many
    /// times that began; None for a solver without stiffness input.
    fn stiffness_hold(_solver: &Self::Solver) -> Option<(bool, u64)> {
        None
    }
}

/// [`Node`] of any solver.
pub struct SolverNode<I: Inputs> {
    inputs: I,
    shell: SolverShell<I::Solver>,
    states: Subscriber<RobotState>,
    targets: Publisher<JointTarget>,
    idle: Publisher<SolverIdle>,
    mocap: Polled<MocapFrame>,
    woken_ns: u64,
    ticks: u64,
    counters: SolverCounters,
}

impl<I: Inputs> Node for SolverNode<I> {
    const NAME: &'static str = I::NAME;
    type Args = Args;
    type Counters = SolverCounters;
    type Prepared = I::Config;

    fn prepare(args: Args) -> Result<I::Config, Error> {
        Ok(config::load_validated(args.config.as_deref(), I::NAME)?)
    }

    fn open(ctx: &Context, _: &ProcessArgs, cfg: I::Config) -> Result<Self, Error> {
        let model = teleimp_robot_model::lwr4plus_with(cfg.payload().payload()?);
        let (inputs, solver) = I::open(ctx, &cfg, &model)?;
        println!(
            "{}: {}waiting for robot/state",
            ctx.name,
            I::describe(&solver)
        );
        let shell_cfg = ShellConfig::new(cfg.reference(), cfg.dt()).map_err(|(_, r)| r)?;
        Ok(Self {
            inputs,
            shell: SolverShell::new(model, solver, shell_cfg),
            states: ctx.subscriber(&ROBOT_STATE)?,
            targets: ctx.publisher(I::OUTPUT)?,
            idle: ctx.publisher(I::IDLE)?,
            mocap: ctx.polled(&MOCAP)?,
            woken_ns: 0,
            ticks: 0,
            counters: SolverCounters::default(),
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        let woke = teleimp_runtime::wait_any_readable(&[self.states.raw_fd()], max)?;
        self.woken_ns = monotonic_ns();
        Ok(woke)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        let Some(s) = self.states.latest()? else {
            return Ok(());
        };
        self.ticks += 1;
        let mut used = InputsUsed {
            state_seq: s.header.seq,
            state_stamp_ns: s.header.stamp_ns,
            ..Default::default()
        };
        (self.inputs).update(self.woken_ns, self.shell.solver_mut(), &mut used)?;
        let view = StateView {
            run: s.solvers_run(),
            q: s.q,
            q_cmd: s.q_cmd,
        };
        let (t0, mocap, u) = (monotonic_ns(), &mut self.mocap, &mut used);
        let outcome = self.shell.on_state(self.woken_ns, &view, |feed| {
            mocap.receive_all(|f| {
                (u.mocap_frames, u.mocap_seq) = (u.mocap_frames + 1, f.header.seq);
                u.mocap_stamp_ns = f.header.stamp_ns;
                feed(&f.wrist_pose, f.valid_mask & mocap_valid::WRIST != 0)
            })
        })?;
        let now = monotonic_ns();
        self.count(now - t0);
        let target = match outcome {
            Outcome::Target(target) => target,
            Outcome::Idle | Outcome::Skipped => {
                let mut idle = SolverIdle {
                    woken_ns: self.woken_ns,
                    outcome: match outcome {
                        Outcome::Idle => solver_outcome::IDLE,
                        _ => solver_outcome::SKIPPED,
                    },
                    inputs: used,
                    ..Default::default()
                };
                (idle.header.stamp_ns, idle.header.origin_ns) = (now, s.header.origin_ns);
                return Ok(self.idle.send(idle)?);
            }
        };
        let step = &target.step;
        self.counters.realised_error_permille = (step.relative_error * 1000.0).round() as u64;
        let mut t = JointTarget {
            q: target.q.into(),
            qdot: target.qdot.into(),
            cost: step.cost,
            compute_ns: now - t0,
            k_cms: step.k_cms,
            joint_stiffness: step.joint_stiffness,
            stiffness_error: step.stiffness_error,
            woken_ns: self.woken_ns,
            inputs: used,
            ..Default::default()
        };
        t.header.stamp_ns = now;
        t.header.origin_ns = s.header.origin_ns;
        self.targets.publish(t)?;
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.ticks
    }

    fn counters(&self) -> SolverCounters {
        self.counters
    }

    fn summary(&self) -> String {
        format!("stopped after {} targets", self.counters.steps)
    }
}

impl<I: Inputs> SolverNode<I> {
    /// The shell's counts into the process's counters; `compute_ns` the shell's last call.
    fn count(&mut self, compute_ns: u64) {
        let (n, c) = (self.shell.counts(), &mut self.counters);
        let stepped = n.steps > c.steps;
        (c.steps, c.skipped, c.frozen) = (n.steps, n.skipped, n.frozen);
        (c.holds, c.holding, c.held_ticks) = (n.holds, n.holding as u64, n.held_ticks);
        if stepped {
            c.compute_ns_last = compute_ns;
            c.compute_ns_max = c.compute_ns_max.max(compute_ns);
        }
        if let Some((holding, holds)) = I::stiffness_hold(self.shell.solver()) {
            (c.stiffness_holding, c.stiffness_holds) = (holding as u64, holds);
        }
    }
}
