//! The live graph in lock-step: one call of [`LockStep::tick`] is one FRI cycle of the
//! default graph, every process's decision made in order in this thread, with simulated
//! time only.
//!
//! - robot-sim: [`Kuka`] (the controller side of FRI, the LWR's dynamics, the peg in the
//!   hole) fills a measurement, which goes over the wire format (encoded, decoded) to
//! - fri-bridge: [`Remote::tick`] answers it (the soft switch on the robot's external
//!   force, the blend of q_e and q_c, K_c, the safety layer, the Cartesian baseline) with
//!   the targets computed from the previous state (`targets = "previous-tick"`);
//! - the command goes back encoded; the robot takes it and moves one period;
//! - the solvers (min-effort-solver, cms-cds-solver) step from the state published for the
//!   measurement, whose q_cmd is the command just sent, toward the operator's reference
//!   (the same [`TeleopReference`] filter as the live shell), giving the next targets.
//!
//! Not a copy of the live processes' loops: no sockets, shared memory, waits or clocks, so
//! two runs with the same inputs are identical to the bit.

use ipc_types::JointTarget;
use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};
use teleimp_bridge::{Config, Controller, Inputs, Mode, Remote};
use teleimp_control::cms_cds::{cms_cds_step, cms_only_step, CmsCdsParams, CmsCdsState};
use teleimp_control::min_effort::{min_effort_step, MinEffortParams};
use teleimp_control::reference::{Registration, SolverReference};
use teleimp_control::task::{cms_cds_task_step, min_effort_task_step, Task};
use teleimp_control::V7;
use teleimp_fri::{Command, Measurement, State, CMD_SIZE, MSR_SIZE};
use teleimp_robot_model::{forward_kinematics, frame_pose, LwrData, LwrModel, PayloadConfig};
use teleimp_sim::kuka::{Event, KrlDefaults, Kuka};
use teleimp_sim::{Environment, PegInHole, RobotSim, SimConfig};

use crate::scene::Choices;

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
    /// Seconds since command mode began.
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
    remote: Remote,
    pub model: LwrModel,
    data: LwrData,
    pub min_effort: MinEffortParams,
    /// The minimum-effort controller's gradient gain while it is switched on.
    alpha: f64,
    pub min_effort_on: bool,
    /// Whether min-effort-solver is in the graph at all (false: fri-bridge follows q_c
    /// alone).
    pub min_effort_running: bool,
    pub cms: CmsCdsParams,
    /// The solvers' task (the whole flange pose, or the peg's axis free).
    pub task: Task,
    commanded: Commanded,
    cms_state: Option<CmsCdsState>,
    pub k_h: Matrix6<f64>,
    pub k_h_dot: Matrix6<f64>,
    /// The solvers' anchor and the operator's reference (their shell's).
    reference: SolverReference,
    targets: [Option<JointTarget>; 2],
    /// Cycles since command mode began (None: not yet).
    ticks: Option<u64>,
    cycles: u64,
}

impl LockStep {
    /// The graph at posture `q0` (the robot holds it), commanded by `commanded`, with the
    /// choices' W, payload, gains and switch.
    pub fn new(c: &Choices, q0: &V7, commanded: Commanded) -> Result<Self, String> {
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
        let remote = Remote::new(cfg).map_err(|e| format!("fri-bridge configuration: {e:?}"))?;
        let mut min_effort = MinEffortParams::for_model(&model);
        min_effort.w = c.w(&model);
        let cms = CmsCdsParams {
            weights: c.norm_weights(),
            ..CmsCdsParams::default()
        };
        Ok(Self {
            kuka,
            remote,
            data: LwrData::default(),
            min_effort,
            alpha: c.alpha,
            min_effort_on: true,
            min_effort_running: true,
            cms,
            task: if c.relaxed {
                Task::AxisFree
            } else {
                Task::Full
            },
            commanded,
            cms_state: None,
            k_h: c.k_h(),
            k_h_dot: Matrix6::zeros(),
            reference: SolverReference::new(Registration::default()),
            targets: [None; 2],
            ticks: None,
            cycles: 0,
            model,
        })
    }

    /// Runs cycles until the robot is in command mode (the KUKA controller's
    /// quality ramp-up and the switch to joint impedance), at most `max` of them.
    pub fn enter_command_mode(&mut self, max: u64) -> Result<(), String> {
        while self.ticks.is_none() {
            if self.cycles >= max {
                return Err(format!("not in command mode after {max} cycles"));
            }
            self.tick(None)?;
        }
        Ok(())
    }

    /// The flange pose the solvers anchored at when command mode began.
    pub fn anchor(&self) -> Option<Isometry3<f64>> {
        self.reference.anchored()
    }

    /// The CMS-CDS state (K_s, k_cms), once engaged.
    pub fn cms_state(&self) -> Option<&CmsCdsState> {
        self.cms_state.as_ref()
    }

    /// One FRI cycle; `wrist` is a motion-capture frame (row-major 4x4 wrist pose, seen)
    /// arriving during it, for the solvers' reference. None before command mode.
    pub fn tick(&mut self, wrist: Option<(&[f64; 16], bool)>) -> Result<Option<Tick>, String> {
        self.cycles += 1;
        let t = self.ticks.map_or(0.0, |k| k as f64 * 0.001);
        let mut msr = Measurement::default();
        self.kuka.begin_cycle(&mut msr, self.cycles as f64 * 0.001);
        let mut bytes = [0u8; MSR_SIZE];
        msr.encode(&mut bytes);
        let msr = Measurement::decode(&bytes).map_err(|e| format!("measurement: {e:?}"))?;

        let inputs = Inputs {
            targets: self.targets,
            k_h: Some(core::array::from_fn(|i| self.k_h[(i / 6, i % 6)])),
            x_d: match self.commanded {
                Commanded::Cartesian => self.reference.x_d(),
                _ => None,
            },
            ..Inputs::default()
        };
        let answer = self.remote.tick(&msr, &inputs);
        let mut out = [0u8; CMD_SIZE];
        answer.command.encode(&mut out);
        debug_assert!(Command::decode(&out).is_ok());
        match self.kuka.on_datagram(&out) {
            Event::Stopped(why) => return Err(format!("the robot stopped at t = {t:.3} s: {why}")),
            Event::Invalid(e) => return Err(format!("the robot refused a command: {e:?}")),
            Event::Late => return Err("an answer was late".into()),
            _ => {}
        }
        let end = self.kuka.end_cycle();
        if end.dropped_to_monitor || end.fault {
            return Err(format!("the robot left command mode at t = {t:.3} s"));
        }

        // The solvers' steps from the state published for this measurement: in command
        // mode, from its q_cmd, the command just sent (previous-tick). The targets go to
        // Remote::tick directly, so they carry no origin stamps.
        if msr.state != State::Command {
            self.targets = [None; 2];
            self.cms_state = None;
            self.reference.disengage();
            return Ok(None);
        }
        let q_cmd = V7::from(answer.q);
        let (model, data) = (&self.model, &mut self.data);
        // Both solvers engage at the first command: min-effort always, CMS-CDS where
        // J K_s^-1 J^T is regular (else it sends nothing, as cms-cds-solver would).
        let (cms_state, ticks) = (&mut self.cms_state, &mut self.ticks);
        let (k_h, cms) = (&self.k_h, &self.cms);
        self.reference.anchor(|| {
            *cms_state = CmsCdsState::engage(model, data, &q_cmd, k_h, cms);
            *ticks = Some(0);
            forward_kinematics(model, data, &q_cmd);
            Some(frame_pose(model, data, model.tip))
        });
        if let Some((pose, seen)) = wrist {
            self.reference.feed(pose, seen);
        }
        let x_d = self.reference.x_d().ok_or("the solvers have no anchor")?;

        self.min_effort.alpha = if self.min_effort_on { self.alpha } else { 0.0 };
        let me = match self.task {
            Task::Full => Some(min_effort_step(
                model,
                data,
                &q_cmd,
                &x_d,
                &Vector6::zeros(),
                &self.min_effort,
                0.001,
            )),
            task => min_effort_task_step(model, data, &q_cmd, &x_d, task, &self.min_effort, 0.001),
        }
        .ok_or("min-effort: the task Jacobian is singular")?;
        let q_e = JointTarget {
            q: me.q.into(),
            cost: me.cost,
            ..Default::default()
        };
        let cms = self.cms_state.as_mut().and_then(|st| {
            let step = match self.commanded {
                Commanded::CmsOnly => {
                    cms_only_step(model, data, st, &q_cmd, &x_d, &self.k_h, &self.cms, 0.001)
                }
                _ if self.task != Task::Full => cms_cds_task_step(
                    model,
                    data,
                    st,
                    &q_cmd,
                    &x_d,
                    self.task,
                    &self.k_h,
                    &self.k_h_dot,
                    answer.q_c_share,
                    &self.cms,
                    0.001,
                ),
                _ => cms_cds_step(
                    model,
                    data,
                    st,
                    &q_cmd,
                    &x_d,
                    &self.k_h,
                    &self.k_h_dot,
                    answer.q_c_share,
                    &self.cms,
                    0.001,
                ),
            }?;
            Some(JointTarget {
                q: step.q.into(),
                k_cms: step.k_cms,
                joint_stiffness: st.joint_stiffness().into(),
                stiffness_error: step.stiffness_error,
                ..Default::default()
            })
        });
        self.targets = [self.min_effort_running.then_some(q_e), cms];

        let f = &msr.est_ext_tcp_ft;
        let tick = Tick {
            t,
            q: V7::from(msr.msr_jnt_pos.map(f64::from)),
            q_cmd,
            force: Vector3::new(f[0] as f64, f[1] as f64, f[2] as f64),
            xi: answer.xi,
            stiffness: V7::from(answer.stiffness),
            add_torque: V7::from(answer.add_torque),
            c_g: me.cost,
            k_cms: cms.map_or(0.0, |t| t.k_cms),
            stiffness_error: cms.map_or(0.0, |t| t.stiffness_error),
            x_d,
            k_h: self.k_h,
        };
        self.ticks = self.ticks.map(|k| k + 1);
        Ok(Some(tick))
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
