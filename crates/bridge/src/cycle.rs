//! fri-bridge's bookkeeping from one answer to the next, without its I/O.
//!
//! Which targets answer (`targets` in the configuration): `previous-tick` (default) those
//! computed from the previous measurement, so no solver wake-up is on the robot's path (a
//! fixed 1 ms delay of the targets): robot/state goes out after the answer, its command the
//! one just sent; `this-tick` robot/state goes out first and the bridge waits for the
//! targets of this very measurement within `deadline_budget_us` (README, "Real time").
//!
//! [`Cycle`] says which robot/state goes out when, makes each answer's [`TargetWait`] (the
//! targets it takes, until when), answers with what was read after the last answer, counts,
//! and builds robot/command and trace/loop. processes/fri-bridge receives, publishes, waits
//! for the solvers (`Latest::gather`, given [`TargetWait::fresh`] and [`TargetWait::done`]),
//! reads the clock and sends.

use ipc_types::control::{bridge_command, BridgeCommand};
use ipc_types::RobotState;
use ipc_types::{CommandInputs, FriBridgeCounters, JointCommand, JointTarget, LoopTrace};
use ipc_types::{StiffnessEstimate, Wrench};
use teleimp_fri::{Measurement, Quality, State, CMD_SIZE};

use crate::{computed_from, loop_trace, select_targets};
use crate::{Answer, Config, Inputs, Remote, Stamps, Targets};

/// A robot/state fri-bridge published: the state the solvers compute their next targets
/// from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Published {
    /// Its origin (the read of its measurement), ns.
    pub origin_ns: u64,
    /// When it went out, CLOCK_MONOTONIC ns.
    pub at_ns: u64,
    /// Whether the solvers were asked for targets ([`RobotState::solvers_run`]: command
    /// mode, drives powered, the mode asked for, engaged); else they are silent.
    pub commanding: bool,
}

/// One answer's wait for its targets: those computed from the last robot/state published,
/// from the solvers that run and were asked for them, until a deadline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetWait {
    /// Until when, CLOCK_MONOTONIC ns (the measurement's read with previous-tick: no wait).
    pub deadline_ns: u64,
    /// The origin of the state the targets must be computed from (0: none published).
    wanted: u64,
    /// The solvers whose target is waited for (min-effort, CMS-CDS).
    running: [bool; 2],
    /// The selection of the last read ([`select_targets`]).
    targets: [Option<JointTarget>; 2],
    missed: u64,
}

impl TargetWait {
    /// The wait for the targets computed from `last`, until `deadline_ns`: from the solvers
    /// `running` if they were asked for them (`last.commanding`) and this answer may use
    /// them (`commanding`: [`crate::Remote::commanding`]); from none otherwise. Nothing is read yet: every solver
    /// waited for misses.
    pub fn new(
        last: Option<Published>,
        running: [bool; 2],
        commanding: bool,
        deadline_ns: u64,
    ) -> Self {
        let last = last.unwrap_or_default();
        let mut wait = Self {
            deadline_ns,
            wanted: last.origin_ns,
            running: running.map(|r| r && last.commanding && commanding),
            targets: [None; 2],
            missed: 0,
        };
        wait.done(&[None; 2]);
        wait
    }

    /// Whether a target is one of those waited for (`Latest::gather` stamps its arrival).
    pub fn fresh(&self) -> impl Fn(&JointTarget) -> bool {
        let wanted = self.wanted;
        move |t| computed_from(t, wanted)
    }

    /// Selects from the latest (min-effort, CMS-CDS) read, the answer's unless another
    /// read follows: true when no solver waited for misses.
    pub fn done(&mut self, latest: &[Option<JointTarget>; 2]) -> bool {
        (self.targets, self.missed) = select_targets(latest, self.wanted, self.running);
        self.missed == 0
    }

    /// The targets selected by the last [`TargetWait::done`].
    pub fn targets(&self) -> [Option<JointTarget>; 2] {
        self.targets
    }

    /// The [`crate::MISSED`] flags of the solvers waited for whose target is not selected.
    pub fn missed(&self) -> u64 {
        self.missed
    }
}

/// What fri-bridge carries from one answer to the next besides its I/O: the remote, the
/// last robot/state published, what the answer reads besides the measurement (the inputs
/// read after the last answer, which solvers run, the targets chosen).
pub struct Cycle {
    remote: Remote,
    /// How long an answer waits for its targets (0 with previous-tick), ns.
    budget_ns: u64,
    last: Option<Published>,
    inputs: Inputs,
    /// The [`crate::MISSED`] flags of the targets in `inputs`.
    missed: u64,
    running: [bool; 2],
    /// Which samples the next answer uses (robot/command carries it).
    used: CommandInputs,
}

impl Cycle {
    /// Before the first measurement: nothing published, read or running.
    pub fn new(remote: Remote) -> Self {
        let cfg = remote.config();
        let budget_ns = (cfg.targets == Targets::ThisTick) as u64 * cfg.deadline_budget_us * 1000;
        Self {
            remote,
            budget_ns,
            last: None,
            inputs: Inputs::default(),
            missed: 0,
            running: [false; 2],
            used: CommandInputs::default(),
        }
    }

    pub fn config(&self) -> &Config {
        self.remote.config()
    }

    /// Whether an answer waits for the targets of its own measurement (`this-tick`).
    pub fn this_tick(&self) -> bool {
        self.remote.config().targets == Targets::ThisTick
    }

    /// The robot/state that goes out before the answer to `msr` (read at `recv_ns`): with
    /// this-tick, the measurement's, which its targets are computed from.
    pub fn state_before(&self, msr: &Measurement, recv_ns: u64) -> Option<RobotState> {
        self.this_tick().then(|| self.remote.state(msr, recv_ns))
    }

    /// The robot/state that goes out after `answer`: with previous-tick, the measurement's
    /// with the command just sent (the measurement still reports the one before), which the
    /// next answer's targets step from.
    pub fn state_after(
        &self,
        msr: &Measurement,
        answer: &Answer,
        recv_ns: u64,
    ) -> Option<RobotState> {
        let state = || RobotState {
            q_cmd: answer.q,
            ..self.remote.state(msr, recv_ns)
        };
        (!self.this_tick()).then(state)
    }

    /// `state` went out at `at_ns`.
    pub fn published(&mut self, state: &RobotState, at_ns: u64) {
        self.last = Some(Published {
            origin_ns: state.header.origin_ns,
            at_ns,
            commanding: state.solvers_run(),
        });
    }

    /// The last robot/state published.
    pub fn last_published(&self) -> Option<Published> {
        self.last
    }

    /// The wait of the answer to `msr` (in the kernel at `kernel_rx_ns`, read at `recv_ns`)
    /// for the targets of the last robot/state published (this measurement's with
    /// this-tick), and the answer's stamps so far: the read, and when that state went out.
    pub fn wait(&self, msr: &Measurement, kernel_rx_ns: u64, recv_ns: u64) -> (TargetWait, Stamps) {
        let s = Stamps {
            kernel_rx_ns,
            recv_ns,
            state_published_ns: self.last.unwrap_or_default().at_ns,
            ..Stamps::default()
        };
        let wait = TargetWait::new(
            self.last,
            self.running,
            self.remote.commanding(msr),
            recv_ns + self.budget_ns,
        );
        (wait, s)
    }

    /// The answer to `msr` and its datagram, with the targets `wait` selected and the inputs
    /// read after the last answer; counts a deadline miss, a safety intervention and the
    /// robot's FRI state.
    pub fn answer(
        &mut self,
        msr: &Measurement,
        wait: &TargetWait,
        counters: &mut FriBridgeCounters,
    ) -> (Answer, [u8; CMD_SIZE]) {
        (self.inputs.targets, self.missed) = (wait.targets(), wait.missed());
        let stamp = |t: Option<JointTarget>| t.map_or(0, |t| t.header.stamp_ns);
        self.used.min_effort_stamp_ns = stamp(self.inputs.targets[0]);
        self.used.cms_cds_stamp_ns = stamp(self.inputs.targets[1]);
        counters.deadline_misses += (self.missed != 0) as u64;
        let answer = self.remote.tick(msr, &self.inputs);
        counters.safety_interventions += answer.intervened() as u64;
        counters.fri_state = msr.state as u64;
        let in_command = msr.state == State::Command;
        counters.drives_off += (!msr.drives_powered()) as u64;
        counters.mode_mismatches += (in_command && msr.control != self.remote.mode) as u64;
        counters.nonfinite_optional += (msr.nonfinite_optional() != 0) as u64;
        counters.invalid_state +=
            (msr.state == State::Invalid || msr.quality == Quality::Invalid) as u64;
        counters.engaged_permille = (self.remote.engagement().share() * 1000.0).round() as u64;
        let mut tx = [0; CMD_SIZE];
        answer.command.encode(&mut tx);
        (answer, tx)
    }

    /// `answer`, stamped `s`, went out (`sent`) or the kernel refused it: counts which, and
    /// returns what it publishes, robot/command and trace/loop (with the totals so far).
    pub fn sent(
        &self,
        answer: &Answer,
        s: &Stamps,
        sent: bool,
        totals: &mut FriBridgeCounters,
    ) -> (JointCommand, LoopTrace) {
        if sent {
            totals.answered += 1;
        } else {
            totals.send_errors += 1;
        }
        let mut command = self.remote.published(answer);
        (command.header.stamp_ns, command.header.origin_ns) = (s.sent_ns, s.recv_ns);
        command.inputs = self.used;
        let (seq, used) = (answer.command.header.refl_seq, &self.inputs.targets);
        let flags = self.missed | answer.safety | self.remote.config().targets.flag();
        (command, loop_trace(seq, s, used, flags, totals))
    }

    /// A request of the supervisor (`teleimp engage` / `disengage`), read after an answer:
    /// the next answers ramp; counted in `counters`. Unknown commands are ignored.
    pub fn control(&mut self, request: &BridgeCommand, counters: &mut FriBridgeCounters) {
        let engage = match request.command {
            bridge_command::ENGAGE => true,
            bridge_command::DISENGAGE => false,
            _ => return,
        };
        let ramp = (request.ramp_s > 0.0).then_some(request.ramp_s);
        self.remote.request_engagement(engage, ramp);
        counters.engage_requests += 1;
        self.used.request_stamp_ns = request.header.stamp_ns;
    }

    /// What the next answer reads besides its targets, read after this one: the newest
    /// sensors/ft sample and whether an F/T process publishes (`ft`), the newest
    /// estimator/stiffness `estimate`, and which solvers are `running` (publish).
    pub fn next(
        &mut self,
        ft: (Option<Wrench>, bool),
        estimate: Option<StiffnessEstimate>,
        running: [bool; 2],
    ) {
        self.inputs = Inputs {
            ft_force: ft.0.map(|w| w.force),
            ft_publishing: ft.1,
            k_h: estimate.map(|e| e.k_h),
            ..Inputs::default()
        };
        (self.missed, self.running) = (0, running);
        self.used = CommandInputs {
            ft_stamp_ns: ft.0.map_or(0, |w| w.header.stamp_ns),
            ft_publishing: ft.1 as u64,
            estimate_stamp_ns: estimate.map_or(0, |e| e.header.stamp_ns),
            running: running[0] as u64 | (running[1] as u64) << 1,
            ..CommandInputs::default()
        };
    }

    /// The Cartesian baseline's set-point for the next answer, after [`Cycle::next`]:
    /// fri-bridge reads no reference (the flange pose of command mode's start is held);
    /// the lock-step experiments give it the operator's, as the solvers track it.
    pub fn reference(&mut self, x_d: Option<nalgebra::Isometry3<f64>>) {
        self.inputs.x_d = x_d;
    }
}

/// fri-bridge's exit summary.
pub fn summary(c: &FriBridgeCounters) -> String {
    format!(
        "stopped after {} answers, {} bad datagrams ignored, {} deadline misses",
        c.answered, c.bad_datagrams, c.deadline_misses
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{robot_state, Controller, ForceSource, Mode, SwitchConfig, MISSED};
    use ipc_types::command_flags as cf;
    use teleimp_fri::Command;

    fn measurement(state: State, q: f32, send_seq: u16) -> Measurement {
        let mut m = Measurement {
            state,
            msr_jnt_pos: [q; 7],
            cmd_jnt_pos: [q; 7],
            desired_cmd_sample_time: 0.001,
            power: teleimp_fri::ALL_DRIVES,
            control: teleimp_fri::ControlMode::JntImp,
            ..Default::default()
        };
        m.header.send_seq = send_seq;
        m
    }

    fn target(origin_ns: u64, q: f64) -> JointTarget {
        let mut t = JointTarget {
            q: [q; 7],
            joint_stiffness: [500.0; 7],
            woken_ns: origin_ns + 10,
            ..Default::default()
        };
        (t.header.origin_ns, t.header.stamp_ns) = (origin_ns, origin_ns + 20);
        t
    }

    fn cycle(targets: Targets) -> Cycle {
        let cfg = Config {
            targets,
            control_mode: Mode::JointImpedance,
            ..Default::default()
        };
        Cycle::new(Remote::new(cfg).unwrap())
    }

    const COMMANDING: Published = Published {
        origin_ns: 1000,
        at_ns: 1005,
        commanding: true,
    };

    #[test]
    fn a_wait_wants_the_targets_of_the_last_state_and_selects_on_every_read() {
        let mut wait = TargetWait::new(Some(COMMANDING), [true, true], true, 1400);
        // Nothing read yet: both solvers miss.
        assert_eq!(wait.targets(), [None, None]);
        assert_eq!(wait.missed(), MISSED[0] | MISSED[1]);
        let fresh = wait.fresh();
        assert!(fresh(&target(1000, 0.1)) && !fresh(&target(999, 0.1)));
        // An older target of CMS-CDS is not this answer's: it still misses.
        assert!(!wait.done(&[Some(target(1000, 0.1)), Some(target(999, 0.2))]));
        assert_eq!(wait.targets(), [Some(target(1000, 0.1)), None]);
        assert_eq!(wait.missed(), cf::MISSED_CMS_CDS);
        // The last read is the answer's.
        assert!(wait.done(&[Some(target(1000, 0.1)), Some(target(1000, 0.2))]));
        assert_eq!(wait.missed(), 0);
        assert_eq!(wait.targets()[1], Some(target(1000, 0.2)));
        assert_eq!(wait.deadline_ns, 1400);
    }

    #[test]
    fn a_wait_waits_only_for_running_solvers_that_were_asked_and_still_command() {
        let none = [None; 2];
        // A solver that does not run cannot miss.
        let mut wait = TargetWait::new(Some(COMMANDING), [false, true], true, 0);
        assert!(!wait.done(&none));
        assert_eq!(wait.missed(), cf::MISSED_CMS_CDS);
        // A state in monitor mode: the solvers were not asked (they are silent).
        let monitor = Published {
            commanding: false,
            ..COMMANDING
        };
        assert!(TargetWait::new(Some(monitor), [true; 2], true, 0).done(&none));
        // The robot left command mode: its answer mirrors and needs no target.
        assert!(TargetWait::new(Some(COMMANDING), [true; 2], false, 0).done(&none));
        // Nothing published yet: no target is wanted, none is used.
        let mut wait = TargetWait::new(None, [true; 2], true, 0);
        assert!(!wait.fresh()(&target(0, 0.1)));
        assert!(wait.done(&[Some(target(0, 0.1)), None]));
        assert_eq!(wait.targets(), [None, None]);
    }

    #[test]
    fn previous_tick_publishes_the_state_after_the_answer_and_does_not_wait() {
        let mut c = cycle(Targets::PreviousTick);
        assert!(!c.this_tick());
        let m = measurement(State::Command, 0.2, 7);
        assert_eq!(c.state_before(&m, 1000), None);
        let (wait, s) = c.wait(&m, 990, 1000);
        assert_eq!(
            (s.kernel_rx_ns, s.recv_ns, s.state_published_ns),
            (990, 1000, 0)
        );
        assert_eq!(wait.deadline_ns, 1000);
        let mut totals = FriBridgeCounters::default();
        let (answer, tx) = c.answer(&m, &wait, &mut totals);
        assert_eq!(Command::decode(&tx).unwrap(), answer.command);
        // The state reports the command just sent, which the next targets step from.
        let state = c.state_after(&m, &answer, 1000).unwrap();
        let expected = RobotState {
            q_cmd: answer.q,
            engaged: 1.0,
            ..robot_state(&m, 1000)
        };
        assert_eq!(state, expected);
        c.published(&state, 1100);
        let published = Published {
            origin_ns: 1000,
            at_ns: 1100,
            commanding: true,
        };
        assert_eq!(c.last_published(), Some(published));
        let (_, s) = c.wait(&measurement(State::Command, 0.2, 8), 1990, 2000);
        assert_eq!(s.state_published_ns, 1100);
    }

    #[test]
    fn this_tick_publishes_the_state_first_and_waits_within_the_budget() {
        let c = cycle(Targets::ThisTick);
        assert!(c.this_tick());
        let m = measurement(State::Monitor, 0.2, 7);
        let state = RobotState {
            engaged: 1.0,
            ..robot_state(&m, 1000)
        };
        assert_eq!(c.state_before(&m, 1000), Some(state));
        let (wait, _) = c.wait(&m, 990, 1000);
        assert_eq!(wait.deadline_ns, 1000 + 400_000);
        let mut c = c;
        let answer = c.answer(&m, &wait, &mut FriBridgeCounters::default()).0;
        assert_eq!(c.state_after(&m, &answer, 1000), None);
        // The state's mode says whether the solvers were asked.
        c.published(&robot_state(&m, 1000), 1005);
        assert!(!c.last_published().unwrap().commanding);
    }

    #[test]
    fn a_cycle_counts_and_reports_each_answer_without_sockets() {
        let mut c = cycle(Targets::PreviousTick);
        let mut totals = FriBridgeCounters::default();
        // First answer, command mode: no state published yet, nothing waited for.
        let m1 = measurement(State::Command, 0.2, 41);
        let (wait, mut s) = c.wait(&m1, 990, 1000);
        let answer = c.answer(&m1, &wait, &mut totals).0;
        s.sent_ns = 1030;
        let (command, trace) = c.sent(&answer, &s, true, &mut totals);
        assert_eq!((totals.answered, totals.deadline_misses), (1, 0));
        assert_eq!(totals.fri_state, State::Command as u64);
        assert_eq!(
            (command.header.stamp_ns, command.header.origin_ns),
            (1030, 1000)
        );
        assert_eq!(command, {
            let mut expected = c.remote.published(&answer);
            (expected.header.stamp_ns, expected.header.origin_ns) = (1030, 1000);
            expected
        });
        assert_eq!((trace.fri_seq, trace.latency_ns), (41, 30));
        assert_eq!(trace.flags, cf::TARGETS_OF_PREVIOUS_TICK);
        c.published(&c.state_after(&m1, &answer, 1000).unwrap(), 1040);
        c.next((None, false), None, [true, true]);

        // Second answer: min-effort's target of the state published came, CMS-CDS's not.
        let m2 = measurement(State::Command, 0.2, 42);
        let (mut wait, mut s) = c.wait(&m2, 1990, 2000);
        assert!(!wait.done(&[Some(target(1000, 0.2001)), None]));
        let answer = c.answer(&m2, &wait, &mut totals).0;
        assert!((answer.q[0] - 0.2001).abs() < 1e-9, "{:?}", answer.q);
        s.sent_ns = 2050;
        let (_, trace) = c.sent(&answer, &s, false, &mut totals);
        assert_eq!((totals.answered, totals.send_errors), (1, 1));
        assert_eq!(totals.deadline_misses, 1);
        let flags = cf::MISSED_CMS_CDS | cf::TARGETS_OF_PREVIOUS_TICK;
        assert_eq!((trace.flags, trace.deadline_misses), (flags, 1));
        assert_eq!(trace.state_published_ns, 1040);
        assert_eq!(
            (trace.solver_woken_ns, trace.solver_done_ns),
            ([1010, 0], [1020, 0])
        );
        c.published(&c.state_after(&m2, &answer, 2000).unwrap(), 2060);
        c.next((None, false), None, [true, true]);

        // Third: the robot dropped to monitor mode; the answer mirrors, nobody misses.
        let m3 = measurement(State::Monitor, 0.3, 43);
        let (mut wait, s) = c.wait(&m3, 2990, 3000);
        assert!(wait.done(&[None, None]));
        let answer = c.answer(&m3, &wait, &mut totals).0;
        let (_, trace) = c.sent(&answer, &s, true, &mut totals);
        assert_eq!(trace.flags, cf::MIRRORED | cf::TARGETS_OF_PREVIOUS_TICK);
        assert_eq!(
            (totals.deadline_misses, totals.safety_interventions),
            (1, 0)
        );
        assert_eq!(totals.fri_state, State::Monitor as u64);
    }

    #[test]
    fn an_answer_clamped_by_the_safety_layer_counts_as_an_intervention() {
        let mut c = cycle(Targets::PreviousTick);
        let mut totals = FriBridgeCounters::default();
        let m = measurement(State::Command, 0.2, 1);
        let answer = c.answer(&m, &c.wait(&m, 0, 1000).0, &mut totals).0;
        c.published(&c.state_after(&m, &answer, 1000).unwrap(), 1010);
        c.next((None, false), None, [true, false]);
        // A target 1 rad away: the velocity limit clamps it.
        let (mut wait, _) = c.wait(&m, 0, 2000);
        assert!(wait.done(&[Some(target(1000, 1.2)), None]));
        let answer = c.answer(&m, &wait, &mut totals).0;
        assert!(answer.safety & cf::VELOCITY_CLAMPED != 0);
        assert_eq!(totals.safety_interventions, 1);
    }

    #[test]
    fn the_next_answer_reads_the_samples_read_after_this_one() {
        let cfg = Config {
            switch: SwitchConfig {
                force_source: ForceSource::Ft,
                ..Default::default()
            },
            control_mode: Mode::JointImpedance,
            ..Default::default()
        };
        let mut c = Cycle::new(Remote::new(cfg).unwrap());
        let m = measurement(State::Command, 0.2, 1);
        let mut totals = FriBridgeCounters::default();
        let mut xi = |c: &mut Cycle| c.answer(&m, &c.wait(&m, 0, 1).0, &mut totals).0.xi;
        assert_eq!(xi(&mut c), 0.0);
        let push = Wrench {
            force: [0.0, 30.0, 0.0],
            ..Default::default()
        };
        // Well above f_0 + f_c on sensors/ft: the switch goes to CMS-CDS.
        c.next((Some(push), true), None, [false; 2]);
        for _ in 0..500 {
            xi(&mut c);
            c.next((None, true), None, [false; 2]); // no new sample: the last one counts
        }
        assert_eq!(xi(&mut c), 1.0);
        // The F/T process is gone: the robot reports no force, xi falls back to 0.
        for _ in 0..2000 {
            c.next((None, false), None, [false; 2]);
            xi(&mut c);
        }
        assert_eq!(xi(&mut c), 0.0);
    }

    #[test]
    fn the_next_answer_takes_the_estimated_stiffness() {
        let cfg = Config {
            controller: Controller::Cartesian,
            control_mode: Mode::JointImpedance,
            ..Default::default()
        };
        let estimate = StiffnessEstimate {
            k_h: core::array::from_fn(|i| 2.0 * cfg.cartesian.default_k_h.row_major()[i]),
            ..Default::default()
        };
        // The baseline's pull back to the held pose, with the default K_h and twice it.
        let torque = |estimate: Option<StiffnessEstimate>| {
            let mut c = Cycle::new(Remote::new(cfg.clone()).unwrap());
            let mut totals = FriBridgeCounters::default();
            let mut answer = |q: f32, c: &mut Cycle| {
                let m = measurement(State::Command, q, 1);
                c.answer(&m, &c.wait(&m, 0, 1).0, &mut totals).0
            };
            answer(0.3, &mut c);
            for step in 1..=100 {
                c.next((None, false), estimate, [false; 2]);
                answer(0.3 + 0.0005 * step as f32, &mut c);
            }
            answer(0.35, &mut c).add_torque
        };
        let (default, doubled) = (torque(None), torque(Some(estimate)));
        assert!(default[1] < -1.0, "{default:?}");
        // (Not quite twice the torque: the damping grows less.)
        assert!(doubled[1] < 1.5 * default[1], "{doubled:?} {default:?}");
    }

    #[test]
    fn the_summary_names_the_totals() {
        let c = FriBridgeCounters {
            answered: 5,
            bad_datagrams: 2,
            deadline_misses: 1,
            ..Default::default()
        };
        assert_eq!(
            summary(&c),
            "stopped after 5 answers, 2 bad datagrams ignored, 1 deadline misses"
        );
    }
}
