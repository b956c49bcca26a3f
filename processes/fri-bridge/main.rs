//! fri-bridge: the FRI remote, the 1 kHz loop to the robot. This file is its I/O: the
//! socket, the waits, the samples; what it answers is decided by `teleimp_bridge`.
//!
//! Woken by each measurement datagram (a blocking socket), it answers the newest with the
//! command built from the solver targets and checked by the safety layer, and publishes
//! robot/state, robot/command and trace/loop. It answers every valid measurement whatever
//! the other processes do; in monitor mode the answer mirrors the robot, as FRI requires.
//! Which targets answer (`targets` in the configuration): `previous-tick` (default) those
//! computed from the previous measurement, so no solver wake-up is on the robot's path (a
//! fixed 1 ms delay of the targets); `this-tick` robot/state goes out first and the bridge
//! waits for the targets of this very measurement within `deadline_budget_us` (README,
//! "Real time").

use std::time::Duration;

use ipc_types::services::{
    FT, ROBOT_COMMAND, ROBOT_STATE, SOLVER_CMS_CDS, SOLVER_MIN_EFFORT, STIFFNESS, TRACE_LOOP,
};
use ipc_types::{monotonic_ns, FriBridgeCounters, JointTarget, RobotState};
use ipc_types::{JointCommand, LoopTrace, StiffnessEstimate, Wrench};
use teleimp_bridge::{robot_state, select_targets, Inputs, Overrides, Remote, Stamps, Targets};
use teleimp_fri::{Measurement, State, CMD_SIZE};
use teleimp_runtime::node::{self, Error, Node, MAX_SLEEP};
use teleimp_runtime::udp::{Endpoint, Received};
use teleimp_runtime::{Context, Latest, Polled, ProcessArgs, Publisher};

struct Bridge {
    name: String,
    remote: Remote,
    this_tick: bool,
    socket: Endpoint,
    state_pub: Publisher<RobotState>,
    command_pub: Publisher<JointCommand>,
    trace_pub: Publisher<LoopTrace>,
    /// (min-effort, CMS-CDS): waited for with `this-tick`, else only read.
    solvers: Latest<JointTarget, 2>,
    ft: Polled<Wrench>,
    estimates: Polled<StiffnessEstimate>,
    /// The newest measurement of this wake-up.
    got: Option<(Measurement, Received)>,
    /// The last robot/state published: its origin, when, whether in command mode.
    last_state: Option<(u64, u64, bool)>,
    /// How long an answer waits for its targets (0 with previous-tick).
    budget_ns: u64,
    /// What is read as the latest sample, read after each answer for the next one.
    inputs: Inputs,
    solvers_running: [bool; 2],
    counters: FriBridgeCounters,
}

fn main() -> std::process::ExitCode {
    node::run::<Bridge>("The FRI remote between the robot (or robot-sim) and the solvers")
}

impl Node for Bridge {
    const NAME: &'static str = "fri-bridge";
    type Args = Overrides;
    type Counters = FriBridgeCounters;
    type Prepared = Remote;

    fn prepare(args: Overrides) -> Result<Remote, Error> {
        Ok(args.remote()?)
    }

    fn open(ctx: &Context, _: &ProcessArgs, remote: Remote) -> Result<Self, Error> {
        let (bind, this_tick) = (
            remote.config().bind,
            remote.config().targets == Targets::ThisTick,
        );
        let budget_ns = this_tick as u64 * remote.config().deadline_budget_us * 1000;
        let solvers = Latest::new([
            ctx.input(&SOLVER_MIN_EFFORT, this_tick)?,
            ctx.input(&SOLVER_CMS_CDS, this_tick)?,
        ]);
        // The timeout bounds only how long a shutdown request or a heartbeat waits while
        // no robot sends.
        let robot = remote.config().robot;
        let socket = Endpoint::bind(bind, MAX_SLEEP)
            .map_err(|e| format!("cannot bind {bind}: {e}"))?
            .only_from(robot);
        let at = socket.socket().local_addr()?;
        println!("{}: FRI remote listening on {at} for {robot}", ctx.name);
        Ok(Self {
            name: ctx.name.clone(),
            remote,
            this_tick,
            socket,
            state_pub: ctx.publisher(&ROBOT_STATE)?,
            command_pub: ctx.publisher(&ROBOT_COMMAND)?,
            trace_pub: ctx.publisher(&TRACE_LOOP)?,
            solvers,
            // Read as the latest sample: only the robot's measurements wake the bridge.
            ft: ctx.polled(&FT)?,
            estimates: ctx.polled(&STIFFNESS)?,
            got: None,
            last_state: None,
            budget_ns,
            inputs: Inputs::default(),
            solvers_running: [false; 2],
            counters: FriBridgeCounters::default(),
        })
    }

    /// Sleeps in the blocking socket (MAX_SLEEP at most) for the newest measurement of what
    /// arrived: after a stall the robot counts the older ones as missed anyway.
    fn wait(&mut self, _: Duration) -> Result<bool, Error> {
        let at = self.remote.config().bind;
        self.got = (self.socket.wait_newest(&self.name, Measurement::decode))
            .map_err(|e| format!("receiving on {at}: {e}"))?;
        let c = &mut self.counters;
        (c.bad_datagrams, c.stale_skipped, c.foreign) = (
            self.socket.refused,
            self.socket.replaced,
            self.socket.foreign,
        );
        Ok(self.got.is_some())
    }

    /// The time-critical part first (this-tick: state out, targets waited for), the answer
    /// out; then what only the solvers and observers need.
    fn on_wake(&mut self) -> Result<(), Error> {
        let Some((msr, got)) = self.got.take() else {
            return Ok(());
        };
        let commanding = msr.state == State::Command;
        let mut s = Stamps {
            kernel_rx_ns: got.kernel_ns,
            recv_ns: got.read_ns,
            ..Stamps::default()
        };
        if self.this_tick {
            self.publish_state(robot_state(&msr, s.recv_ns), commanding)?;
        }
        // The targets come from the last robot/state published (this one with this-tick);
        // the solvers were asked for them if it was in command mode (else they are silent).
        let (wanted, published_ns, asked) = self.last_state.unwrap_or_default();
        s.state_published_ns = published_ns;
        let running = self.solvers_running.map(|r| r && asked && commanding);
        let fresh = |t: &JointTarget| teleimp_bridge::computed_from(t, wanted);
        let deadline = s.recv_ns + self.budget_ns;
        // The selection of the last read is the answer's: made once per read.
        let mut selected = ([None; 2], 0);
        let done = |n: &[_; 2]| {
            selected = select_targets(n, wanted, running);
            selected.1 == 0
        };
        (self.solvers).gather(deadline, fresh, &mut s.target_rx_ns, done)?;
        let (used, missed) = selected;
        self.counters.deadline_misses += (missed != 0) as u64;
        s.targets_ns = monotonic_ns();
        self.inputs.targets = used;
        let answer = self.remote.tick(&msr, &self.inputs);
        self.counters.safety_interventions += answer.intervened() as u64;
        let mut tx = [0u8; CMD_SIZE];
        answer.command.encode(&mut tx);
        s.answer_ready_ns = monotonic_ns();
        match self.socket.socket().send_to(&tx, got.from) {
            Ok(_) => self.counters.answered += 1,
            Err(e) => {
                self.counters.send_errors += 1;
                eprintln!("{}: cannot answer {}: {e}", self.name, got.from);
            }
        }
        s.sent_ns = monotonic_ns();
        self.counters.fri_state = msr.state as u64;
        if !self.this_tick {
            // The next answer's targets step from the command just sent (the measurement
            // still reports the one before).
            let mut state = robot_state(&msr, s.recv_ns);
            state.q_cmd = answer.q;
            self.publish_state(state, commanding)?;
        }
        let mut command = self.remote.published(&answer);
        (command.header.stamp_ns, command.header.origin_ns) = (s.sent_ns, s.recv_ns);
        self.command_pub.send(command)?;
        let flags = missed | answer.safety | self.remote.config().targets.flag();
        let seq = msr.header.send_seq;
        let trace = teleimp_bridge::loop_trace(seq, &s, &used, flags, &self.counters);
        self.trace_pub.send(trace)?;
        // F/T at 200 Hz, K_h at 1 kHz: one cycle later changes nothing.
        self.inputs = Inputs {
            ft_force: self.ft.latest()?.map(|w| w.force),
            ft_publishing: self.ft.publisher_count() > 0,
            k_h: self.estimates.latest()?.map(|e| e.k_h),
            ..Inputs::default()
        };
        self.solvers_running = self.solvers.publishing();
        Ok(())
    }

    fn after(&mut self) -> Result<(), Error> {
        Ok(self.state_pub.maintain()?)
    }

    fn ticks(&self) -> u64 {
        self.counters.answered
    }

    fn counters(&self) -> FriBridgeCounters {
        self.counters
    }

    fn summary(&self) -> String {
        let c = &self.counters;
        format!(
            "stopped after {} answers, {} bad datagrams ignored, {} deadline misses",
            c.answered, c.bad_datagrams, c.deadline_misses
        )
    }
}

impl Bridge {
    fn publish_state(&mut self, state: RobotState, commanding: bool) -> Result<(), Error> {
        self.state_pub.publish(state, true)?;
        self.last_state = Some((state.header.origin_ns, monotonic_ns(), commanding));
        Ok(())
    }
}
