//! The live graph in lock-step: one call of [`LockStep::tick`] is one FRI cycle of the
//! default graph, every process's decision made in order in this thread by the code the
//! processes run, with simulated time only.
//!
//! - robot-sim: [`Kuka`] (the controller side of FRI, the LWR's dynamics, the peg in the
//!   hole) fills a measurement, which goes over the wire format (encoded, decoded) to
//! - fri-bridge: [`Cycle`], fri-bridge's cycle without its I/O (the targets of the last
//!   robot/state published, the soft switch on the robot's external force, the blend of
//!   q_e and q_c, K_c, the safety layer, the Cartesian baseline; `targets =
//!   "previous-tick"`), answers it and gives the robot/state it publishes;
//! - the command goes back encoded; the robot takes it and moves one period;
//! - min-effort-solver and cms-cds-solver: each its [`SolverShell`] (engage, anchor at the
//!   measured flange, the operator's reference, the hold and its brake, limits) around
//!   its solver, given that robot/state and the motion-capture frame of the cycle, give
//!   the next targets, stamped with the state's origin as the processes stamp them.
//!
//! One departure from the live graph, for the experiments: the Cartesian baseline is given
//! the operator's reference (the solvers'), where fri-bridge reads none and holds the
//! flange pose of command mode's start. No sockets, shared memory, waits or clocks: two
//! runs with the same inputs are identical to the bit.

use ipc_types::{FriBridgeCounters, JointTarget, StiffnessEstimate};
use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};
use teleimp_bridge::{Config, Controller, Cycle, Mode, Remote};
use teleimp_control::cms_cds::{CmsCdsParams, CmsCdsState};
use teleimp_control::min_effort::MinEffortParams;
use teleimp_control::reference::ReferenceConfig;
use teleimp_control::shell::{Outcome, ShellConfig, SolverShell, StateView, Target};
use teleimp_control::solver_config::{CmsCdsConfig, Variant};
use teleimp_control::solvers::{CmsCdsSolver, MinEffortSolver};
use teleimp_control::task::Task;
use teleimp_control::V7;
use teleimp_fri::{Measurement, MSR_SIZE};
use teleimp_robot_model::{LwrModel, PayloadConfig};
use teleimp_sim::kuka::{Event, KrlDefaults, Kuka};
use teleimp_sim::{Environment, PegInHole, RobotSim, SimConfig};

use crate::scene::Choices;
use crate::{robot, singular, Error};

/// What commands the robot: the configuration of fri-bridge and cms-cds-solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Commanded {
    /// Both solvers, blended by the soft switch (the default graph).
    CmsCds,
    /// min-effort and cms-cds-solver's `cms-only` variant (k_cms fitted, no null motion).
    CmsOnly,
    /// fri-bridge's Cartesian baseline (zero joint stiffness, J^T K_h e_x).
    Cartesian,
}

/// One cycle's record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// Seconds since the solvers began to run.
    pub t: f64,
    /// Measured and commanded joint positions.
    pub q: V7,
    pub q_cmd: V7,
    /// The robot's external force at the flange (base frame), N.
    pub force: Vector3<f64>,
    /// The soft switch's blend factor.
    pub xi: f64,
    /// The joint stiffness sent, Nm/rad.
    pub stiffness: V7,
    /// The baseline's additional torque, Nm.
    pub add_torque: V7,
    /// min-effort's C_g at q_cmd (its cost, eq. 3).
    pub c_g: f64,
    /// cms-cds-solver's k_cms and stiffness error at q_cmd (0 if it did not step).
    pub k_cms: f64,
    pub stiffness_error: f64,
    /// The reference the solvers tracked.
    pub x_d: Isometry3<f64>,
    /// The K_h the solvers and the baseline used.
    pub k_h: Matrix6<f64>,
}

/// The robot's surroundings: the peg in the hole, and a push the experiment applies at
/// the flange (base frame: fx fy fz tx ty tz) to probe the robot's stiffness.
pub struct World {
    pub peg: PegInHole,
    pub push: Vector6<f64>,
}

impl Environment for World {
    fn wrench(&self, flange: &Isometry3<f64>, twist: &Vector6<f64>) -> Vector6<f64> {
        self.peg.wrench(flange, twist) + self.push
    }
}

/// The graph and its robot.
pub struct LockStep {
    pub kuka: Kuka<World>,
    bridge: Cycle,
    bridge_counters: FriBridgeCounters,
    pub model: LwrModel,
    min_effort: SolverShell<MinEffortSolver>,
    cms_cds: SolverShell<CmsCdsSolver>,
    /// The minimum-effort controller's gradient gain while it is switched on.
    alpha: f64,
    pub min_effort_on: bool,
    /// Whether min-effort-solver is in the graph at all (false: fri-bridge follows q_c
    /// alone; min-effort still steps, for C_g, without sending).
    pub min_effort_running: bool,
    /// The estimate published for this cycle (the estimator's K_h and K_h_dot).
    pub k_h: Matrix6<f64>,
    pub k_h_dot: Matrix6<f64>,
    /// The latest targets of (min-effort, CMS-CDS), for the next answer.
    targets: [Option<JointTarget>; 2],
    /// Cycles since the solvers began to run (None: not yet).
    ticks: Option<u64>,
    cycles: u64,
}

/// A shell's target as the solver process publishes it, computed from the state of origin
/// `origin_ns`.
fn joint_target(t: &Target, origin_ns: u64) -> JointTarget {
    let mut target = JointTarget {
        q: t.q.into(),
        qdot: t.qdot.into(),
        cost: t.step.cost,
        k_cms: t.step.k_cms,
        joint_stiffness: t.step.joint_stiffness,
        stiffness_error: t.step.stiffness_error,
        ..Default::default()
    };
    target.header.origin_ns = origin_ns;
    target
}

impl LockStep {
    /// The graph at posture `q0` (the robot holds it), commanded by `commanded`, with the
    /// choices' W, payload, gains and switch.
    pub fn new(c: &Choices, q0: &V7, commanded: Commanded) -> Result<Self, Error> {
        let model = c.model();
        let sim = RobotSim::new(model.clone(), SimConfig::default(), *q0);
        let thresholds = teleimp_fri::robot::QualityThresholds::default();
        let kuka = Kuka::new(
            sim,
            World {
                peg: PegInHole::new(crate::scene::scenario()),
                push: Vector6::zeros(),
            },
            thresholds,
            KrlDefaults::default(),
            0.001,
        );
        let p = c.payload();
        let mut cfg = Config {
            control_mode: Mode::JointImpedance,
            joint_damping: [c.joint_damping; 7],
            controller: match commanded {
                Commanded::Cartesian => Controller::Cartesian,
                _ => Controller::CmsCds,
            },
            ..Config::default()
        };
        cfg.switch.f_0 = c.f_0;
        cfg.switch.f_c = c.f_c;
        cfg.cartesian.default_k_h = c.k_h;
        cfg.cartesian.payload = PayloadConfig {
            mass: p.mass,
            com: p.com.into(),
        };
        let remote = Remote::new(cfg).map_err(|e| Error::Choice {
            key: format!("fri-bridge {}", e.key),
            why: e.reason,
        })?;
        let shell =
            ShellConfig::new(&ReferenceConfig::default(), 0.001).map_err(|(key, why)| {
                Error::Choice {
                    key: key.into(),
                    why,
                }
            })?;
        let task = if c.relaxed {
            Task::AxisFree
        } else {
            Task::Full
        };
        let mut min_effort = MinEffortSolver {
            params: MinEffortParams::for_model(&model),
            task,
        };
        min_effort.params.w = c.w(&model);
        let mut cms_cds = CmsCdsSolver::new(&CmsCdsConfig::default());
        cms_cds.variant = match commanded {
            Commanded::CmsOnly => Variant::CmsOnly,
            _ => Variant::CmsCds,
        };
        cms_cds.task = task;
        cms_cds.params = CmsCdsParams {
            weights: c.norm_weights(),
            ..CmsCdsParams::default()
        };
        Ok(Self {
            kuka,
            bridge: Cycle::new(remote),
            bridge_counters: FriBridgeCounters::default(),
            min_effort: SolverShell::new(model.clone(), min_effort, shell),
            cms_cds: SolverShell::new(model.clone(), cms_cds, shell),
            alpha: c.alpha,
            min_effort_on: true,
            min_effort_running: true,
            k_h: c.k_h(),
            k_h_dot: Matrix6::zeros(),
            targets: [None; 2],
            ticks: None,
            cycles: 0,
            model,
        })
    }

    /// Runs cycles until the solvers run (the KUKA controller's quality ramp-up and the
    /// switch to joint impedance), at most `max` of them.
    pub fn enter_command_mode(&mut self, max: u64) -> Result<(), Error> {
        while self.ticks.is_none() {
            if self.cycles >= max {
                return Err(robot(format!("not in command mode after {max} cycles")));
            }
            self.tick(None)?;
        }
        Ok(())
    }

    /// The flange pose the solvers anchored at when they began to run.
    pub fn anchor(&self) -> Option<Isometry3<f64>> {
        self.cms_cds.anchor()
    }

    /// The CMS-CDS state (K_s, k_cms), once engaged.
    pub fn cms_state(&self) -> Option<&CmsCdsState> {
        self.cms_cds.solver().state()
    }

    /// One FRI cycle; `wrist` is a motion-capture frame (row-major 4x4 wrist pose, seen)
    /// arriving during it, for the solvers' reference. None before the solvers run.
    pub fn tick(&mut self, wrist: Option<(&[f64; 16], bool)>) -> Result<Option<Tick>, Error> {
        self.cycles += 1;
        let now_ns = self.cycles * 1_000_000;
        let t = self.ticks.map_or(0.0, |k| k as f64 * 0.001);
        let mut msr = Measurement::default();
        self.kuka.begin_cycle(&mut msr, self.cycles as f64 * 0.001);
        let mut bytes = [0u8; MSR_SIZE];
        msr.encode(&mut bytes);
        let msr = Measurement::decode(&bytes).map_err(|e| robot(format!("measurement: {e:?}")))?;

        // fri-bridge: the answer from the targets of the last state published.
        let (mut wait, mut stamps) = self.bridge.wait(&msr, now_ns, now_ns);
        wait.done(&self.targets);
        let (answer, out) = self.bridge.answer(&msr, &wait, &mut self.bridge_counters);
        match self.kuka.on_datagram(&out) {
            Event::Stopped(why) => {
                return Err(robot(format!("the robot stopped at t = {t:.3} s: {why}")))
            }
            Event::Invalid(e) => return Err(robot(format!("the robot refused a command: {e:?}"))),
            Event::Late => return Err(robot("an answer was late")),
            _ => {}
        }
        let end = self.kuka.end_cycle();
        if end.dropped_to_monitor || end.fault {
            return Err(robot(format!(
                "the robot left command mode at t = {t:.3} s"
            )));
        }
        stamps.sent_ns = now_ns;
        let (command, _) = self
            .bridge
            .sent(&answer, &stamps, true, &mut self.bridge_counters);
        let state = (self.bridge.state_after(&msr, &answer, now_ns)).ok_or_else(|| {
            robot("fri-bridge publishes robot/state before its answer (this-tick)")
        })?;
        self.bridge.published(&state, now_ns);

        // The solvers, woken by that state, with this cycle's estimate and frame.
        let view = StateView {
            run: state.solvers_run(),
            q: state.q,
            q_cmd: state.q_cmd,
        };
        let frame = |feed: &mut dyn FnMut(&[f64; 16], bool)| {
            if let Some((pose, seen)) = wrist {
                feed(pose, seen);
            }
            Ok::<_, Error>(wrist.is_some() as usize)
        };
        let estimate = Some((self.k_h, self.k_h_dot));
        let cms_cds = self.cms_cds.solver_mut();
        cms_cds.inputs(now_ns, estimate, Some(command.q_c_share));
        self.min_effort.solver_mut().params.alpha =
            if self.min_effort_on { self.alpha } else { 0.0 };
        let me = self.min_effort.on_state(now_ns, &view, frame)?;
        let cms = self.cms_cds.on_state(now_ns, &view, frame)?;
        let origin = state.header.origin_ns;
        let me = match me {
            Outcome::Idle => None,
            Outcome::Skipped => return Err(singular("min-effort: the task Jacobian is singular")),
            Outcome::Target(t) => Some(t),
        };
        let cms = match cms {
            Outcome::Target(t) => Some(t),
            _ => None,
        };
        self.targets = [
            me.filter(|_| self.min_effort_running)
                .map(|t| joint_target(&t, origin)),
            cms.map(|t| joint_target(&t, origin)),
        ];
        let mut k_h = StiffnessEstimate::default();
        for (i, v) in k_h.k_h.iter_mut().enumerate() {
            *v = self.k_h[(i / 6, i % 6)];
        }
        let running = [self.min_effort_running, true];
        self.bridge.next((None, false), Some(k_h), running);
        if let Controller::Cartesian = self.bridge.config().controller {
            self.bridge.reference(self.cms_cds.x_d());
        }
        let (Some(me), Some(x_d)) = (me, self.min_effort.x_d()) else {
            return Ok(None);
        };

        self.ticks = Some(self.ticks.map_or(1, |k| k + 1));
        let f = &msr.est_ext_tcp_ft;
        Ok(Some(Tick {
            t,
            q: V7::from(msr.msr_jnt_pos.map(f64::from)),
            q_cmd: V7::from(answer.q),
            force: Vector3::new(f[0] as f64, f[1] as f64, f[2] as f64),
            xi: answer.xi,
            stiffness: V7::from(answer.stiffness),
            add_torque: V7::from(answer.add_torque),
            c_g: me.step.cost,
            k_cms: cms.map_or(0.0, |t| t.step.k_cms),
            stiffness_error: cms.map_or(0.0, |t| t.step.stiffness_error),
            x_d,
            k_h: self.k_h,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{self, Choices};

    /// fri-bridge's Cartesian baseline on robot-sim's robot at posture A, K_h the
    /// solvers' default (800 N/m, 20 Nm/rad), no reference motion, nudged by 0.5 N and
    /// 0.05 Nm for 20 ms: the arm comes back to rest. With the velocity filter at 50 Hz it
    /// did not: joint 7 rang up to hundreds of rad/s.
    #[test]
    fn the_cartesian_baseline_holds_the_simulated_robot_still() {
        let c = Choices::default();
        let model = c.model();
        let q0 = scene::self_motion(&model, &V7::from(scene::Q_START), c.swivel_rad);
        let mut g = LockStep::new(&c, &q0, Commanded::Cartesian).unwrap();
        g.k_h = Matrix6::from_fn(|r, col| teleimp_control::stiffness::DEFAULT_K_H[r][col]);
        g.enter_command_mode(2000).unwrap();
        g.kuka.env.push = Vector6::new(0.5, 0.0, 0.0, 0.0, 0.0, 0.05);
        let mut fastest: f64 = 0.0;
        for k in 0..3000 {
            if k == 20 {
                g.kuka.env.push = Vector6::zeros();
            }
            g.tick(None).unwrap().expect("in command mode");
            if k > 1000 {
                fastest = fastest.max(g.kuka.sim.qd.amax());
            }
        }
        assert!(
            fastest < 0.05,
            "a joint still moved at {fastest} rad/s after 1 s"
        );
    }
}
