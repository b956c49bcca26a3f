//! fri-bridge: the FRI remote, the 1 kHz loop to the robot. This file is its I/O: the
//! socket, the waits, the samples; what it answers is decided by `teleimp_bridge`.
//!
//! Woken by each measurement datagram (a blocking socket), it answers the newest with the
//! command built from the solver targets and checked by the safety layer, and publishes
//! robot/state, robot/command and trace/loop. It answers every valid measurement whatever
//! the other processes do; in monitor mode the answer mirrors the robot, as FRI requires.
//! Which targets answer (`targets`: previous-tick or this-tick), and when robot/state goes
//! out: `teleimp_bridge::Cycle`.

use std::time::Duration;

use ipc_types::services::{BRIDGE_CONTROL, FRI_RECEIVED, FT, ROBOT_COMMAND, ROBOT_STATE};
use ipc_types::services::{SOLVER_CMS_CDS, SOLVER_MIN_EFFORT, STIFFNESS, TRACE_LOOP};
use ipc_types::{monotonic_ns, FriBridgeCounters, JointTarget, RobotState};
use ipc_types::{BridgeCommand, FriReceived, JointCommand, LoopTrace, StiffnessEstimate, Wrench};
use teleimp_bridge::{Cycle, Overrides};
use teleimp_fri::{Measurement, MSR_SIZE};
use teleimp_runtime::node::{self, Error, Node, MAX_SLEEP};
use teleimp_runtime::udp::{Endpoint, Received};
use teleimp_runtime::{Context, Latest, Polled, ProcessArgs, Publisher};

struct Bridge {
    name: String,
    /// The remote and what it carries from one answer to the next.
    remote: Cycle,
    socket: Endpoint,
    state_pub: Publisher<RobotState>,
    command_pub: Publisher<JointCommand>,
    trace_pub: Publisher<LoopTrace>,
    /// Each measurement answered, for a re-run of the answers.
    received_pub: Publisher<FriReceived>,
    /// (min-effort, CMS-CDS): waited for with `this-tick`, else only read.
    solvers: Latest<JointTarget, 2>,
    ft: Polled<Wrench>,
    estimates: Polled<StiffnessEstimate>,
    /// `teleimp engage` / `disengage`, from the supervisor.
    requests: Polled<BridgeCommand>,
    /// The newest measurement of this wake-up.
    got: Option<(Measurement, Received)>,
    counters: FriBridgeCounters,
}

fn main() -> std::process::ExitCode {
    node::run::<Bridge>("The FRI remote between the robot (or robot-sim) and the solvers")
}

impl Node for Bridge {
    const NAME: &'static str = "fri-bridge";
    type Args = Overrides;
    type Counters = FriBridgeCounters;
    type Prepared = Cycle;

    fn prepare(args: Overrides) -> Result<Cycle, Error> {
        Ok(Cycle::new(args.remote()?))
    }

    fn open(ctx: &Context, _: &ProcessArgs, remote: Cycle) -> Result<Self, Error> {
        let (bind, this_tick) = (remote.config().bind, remote.this_tick());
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
            socket,
            state_pub: ctx.publisher(&ROBOT_STATE)?,
            command_pub: ctx.publisher(&ROBOT_COMMAND)?,
            trace_pub: ctx.publisher(&TRACE_LOOP)?,
            received_pub: ctx.publisher(&FRI_RECEIVED)?,
            solvers,
            // Read as the latest sample: only the robot's measurements wake the bridge.
            ft: ctx.polled(&FT)?,
            estimates: ctx.polled(&STIFFNESS)?,
            requests: ctx.polled(&BRIDGE_CONTROL)?,
            got: None,
            counters: FriBridgeCounters::default(),
        })
    }

    /// Sleeps in the blocking socket (MAX_SLEEP at most) for the newest measurement of what
    /// arrived: after a stall the robot counts the older ones as missed anyway.
    fn wait(&mut self, _: Duration) -> Result<bool, Error> {
        let at = self.remote.config().bind;
        self.got = (self.socket.wait_newest(&self.name, Measurement::decode))
            .map_err(|e| format!("receiving on {at}: {e}"))?;
        let (c, s) = (&mut self.counters, &self.socket);
        (c.bad_datagrams, c.stale_skipped, c.foreign) = (s.refused, s.replaced, s.foreign);
        Ok(self.got.is_some())
    }

    /// The time-critical part first (this-tick: state out, targets waited for), the answer
    /// out; then what only the solvers and observers need.
    fn on_wake(&mut self) -> Result<(), Error> {
        let Some((msr, got)) = self.got.take() else {
            return Ok(());
        };
        self.publish_state(self.remote.state_before(&msr, got.read_ns))?;
        // The targets of the last robot/state published (this one with this-tick).
        let (mut wait, mut s) = self.remote.wait(&msr, got.kernel_ns, got.read_ns);
        let (deadline, fresh) = (wait.deadline_ns, wait.fresh());
        (self.solvers).gather(deadline, fresh, &mut s.target_rx_ns, |n| wait.done(n))?;
        s.targets_ns = monotonic_ns();
        let (answer, tx) = self.remote.answer(&msr, &wait, &mut self.counters);
        s.answer_ready_ns = monotonic_ns();
        let sent = (self.socket.socket().send_to(&tx, got.from))
            .inspect_err(|e| eprintln!("{}: cannot answer {}: {e}", self.name, got.from));
        s.sent_ns = monotonic_ns();
        let (command, trace) = (self.remote).sent(&answer, &s, sent.is_ok(), &mut self.counters);
        // robot/command before robot/state: cms-cds-solver, woken by the state, reads the
        // q_c share of the command its q_cmd is.
        self.command_pub.send(command)?;
        self.publish_state(self.remote.state_after(&msr, &answer, s.recv_ns))?;
        self.trace_pub.send(trace)?;
        self.publish_received(&msr, &got)?;
        // F/T at 200 Hz, K_h at 1 kHz: one cycle later changes nothing.
        let ft = (self.ft.latest()?, self.ft.publisher_count() > 0);
        (self.remote).next(ft, self.estimates.latest()?, self.solvers.publishing());
        if let Some(request) = self.requests.latest()? {
            self.remote.control(&request, &mut self.counters);
        }
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.counters.answered
    }

    fn counters(&self) -> FriBridgeCounters {
        self.counters
    }

    fn summary(&self) -> String {
        teleimp_bridge::summary(&self.counters)
    }
}

impl Bridge {
    /// Publishes the measurement as received (its wire bytes), stamped with its read.
    fn publish_received(&mut self, msr: &Measurement, got: &Received) -> Result<(), Error> {
        let (mut bytes, mut r) = ([0u8; MSR_SIZE], FriReceived::default());
        msr.encode(&mut bytes);
        r.set_bytes(&bytes);
        (r.header.stamp_ns, r.header.origin_ns, r.kernel_ns) =
            (got.read_ns, got.read_ns, got.kernel_ns);
        Ok(self.received_pub.publish_quiet(r)?)
    }

    /// Publishes robot/state, if there is one to publish.
    fn publish_state(&mut self, state: Option<RobotState>) -> Result<(), Error> {
        let Some(state) = state else { return Ok(()) };
        self.state_pub.publish(state)?;
        self.remote.published(&state, monotonic_ns());
        Ok(())
    }
}
