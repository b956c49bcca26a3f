//! fri-bridge: the FRI remote, the 1 kHz loop to the robot. This file is its I/O: the
//! socket, the waits, the samples; what it answers is decided by `teleimp_bridge`.
//!
//! Woken by each measurement datagram (a blocking socket), it answers the robot with the
//! command built from the solver targets, checks it (finite, joint position and velocity
//! limits), and publishes robot/state, robot/command and trace/loop. It answers every valid
//! measurement, whatever the other processes do: a late or absent solver is replaced by the
//! last command (held position), and in monitor mode the answer mirrors the robot, as FRI
//! requires.
//!
//! Which targets answer a measurement (`targets` in the configuration):
//! - `previous-tick` (default): those computed from the previous measurement. The answer
//!   goes out at once and robot/state after it, so the solvers have the whole period to
//!   compute and none of their wake-ups is on the robot's path: the loop is as fast as the
//!   bridge alone, at the price of a fixed one-cycle (1 ms) delay of the targets.
//! - `this-tick`: robot/state goes out first and the bridge waits for the targets computed
//!   from this very measurement, within `deadline_budget_us`. No extra delay, but two
//!   process wake-ups more on the robot's path (see README, "Real time").

use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use ipc_types::services::{
    FT, ROBOT_COMMAND, ROBOT_STATE, SOLVER_CMS_CDS, SOLVER_MIN_EFFORT, STIFFNESS, TRACE_LOOP,
};
use ipc_types::{
    command_flags as cf, monotonic_ns, process_state, FriBridgeCounters, JointCommand, JointTarget,
    LoopTrace, RobotState, StiffnessEstimate, Wrench,
};
use teleimp_bridge::{
    robot_state, select_targets, Config, Controller, Inputs, Mode, Remote, Targets,
};
use teleimp_fri::{Measurement, State, CMD_SIZE};
use teleimp_runtime::log_limit::LogLimit;
use teleimp_runtime::{config, shutdown, Polled, ProcessArgs, Subscriber};

/// fri-bridge: the FRI remote between the robot (or robot-sim) and the solvers.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// TOML configuration (see configs/fri-bridge/default.toml); built-in defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// UDP address to receive measurements on; overrides the configuration.
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// Robot control mode to ask for (in monitor mode); overrides the configuration.
    #[arg(long, value_enum)]
    control_mode: Option<Mode>,
    /// Which controller commands the robot; overrides the configuration.
    #[arg(long, value_enum)]
    controller: Option<Controller>,
}

/// The solver target inputs: waited on (`this-tick`) or read as the latest sample
/// (`previous-tick`, where no solver wakes the bridge). Made once at start.
enum TargetInputs {
    Waited(Box<[Subscriber<JointTarget>; 2]>),
    Polled([Polled<JointTarget>; 2]),
}

impl TargetInputs {
    fn latest(&self, i: usize) -> Result<Option<JointTarget>, teleimp_runtime::IceoryxError> {
        match self {
            Self::Waited(s) => s[i].latest(),
            Self::Polled(s) => s[i].latest(),
        }
    }

    fn publisher_count(&self, i: usize) -> usize {
        match self {
            Self::Waited(s) => s[i].publisher_count(),
            Self::Polled(s) => s[i].publisher_count(),
        }
    }
}

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("fri-bridge", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let mut cfg: Config = config::load_validated(args.config.as_deref(), "fri-bridge")?;
    if let Some(bind) = args.bind {
        cfg.bind = bind;
    }
    if let Some(mode) = args.control_mode {
        cfg.control_mode = mode;
    }
    if let Some(c) = args.controller {
        cfg.controller = c;
    }
    let (bind, this_tick) = (cfg.bind, cfg.targets == Targets::ThisTick);
    let (budget_ns, mode, damping) = (
        cfg.deadline_budget_us * 1000,
        cfg.control_mode.fri(),
        cfg.joint_damping,
    );
    // The configuration again, with the command line's overrides.
    let mut remote = Remote::new(cfg)
        .map_err(|e| format!("configuration and options: key '{}': {}", e.key, e.reason))?;
    let (ctx, mut heartbeat) = args.common.start("fri-bridge")?;
    let name = ctx.name.clone();
    let state_pub = ctx.publisher::<RobotState>(&ROBOT_STATE)?;
    let command_pub = ctx.publisher::<JointCommand>(&ROBOT_COMMAND)?;
    let trace_pub = ctx.publisher::<LoopTrace>(&TRACE_LOOP)?;
    let solvers = if this_tick {
        TargetInputs::Waited(Box::new([
            ctx.subscriber(&SOLVER_MIN_EFFORT)?,
            ctx.subscriber(&SOLVER_CMS_CDS)?,
        ]))
    } else {
        TargetInputs::Polled([
            ctx.polled(&SOLVER_MIN_EFFORT)?,
            ctx.polled(&SOLVER_CMS_CDS)?,
        ])
    };
    let solver_fds = match &solvers {
        TargetInputs::Waited(s) => s.iter().map(Subscriber::raw_fd).collect(),
        TargetInputs::Polled(_) => Vec::new(),
    };
    // Read as the latest sample each tick: only robot-sim's measurements wake the bridge.
    let ft = ctx.polled::<Wrench>(&FT)?;
    let estimates = ctx.polled::<StiffnessEstimate>(&STIFFNESS)?;

    let socket = UdpSocket::bind(bind).map_err(|e| format!("cannot bind {bind}: {e}"))?;
    teleimp_runtime::udp::enable_rx_timestamps(&socket)?;
    // The timeout only bounds how long a shutdown request or a heartbeat waits when no
    // robot is sending; measurements wake the loop at once.
    socket.set_read_timeout(Some(Duration::from_millis(100)))?;
    println!("{name}: FRI remote listening on {}", socket.local_addr()?);

    let mut rx = [0u8; 2048];
    let mut tx = [0u8; CMD_SIZE];
    let mut counters = FriBridgeCounters::default();
    let mut targets: [Option<JointTarget>; 2] = [None; 2];
    // One line a second about ignored datagrams, with the total so far.
    let mut bad_log = LogLimit::new(1);
    // previous-tick: the last robot/state published (its origin, when, in command mode).
    let mut previous_state: Option<(u64, u64, bool)> = None;
    // Read after each answer for the next one (see below).
    let mut inputs = Inputs::default();
    let mut solvers_running = [false; 2];

    while !shutdown::requested() {
        let first = match teleimp_runtime::udp::recv_stamped(&socket, &mut rx, false) {
            Ok(r) => r,
            Err(e) if teleimp_runtime::is_transient(&e) => {
                heartbeat.maybe_send(process_state::RUNNING, counters.answered, counters)?;
                continue;
            }
            Err(e) => return Err(format!("receiving on {bind}: {e}").into()),
        };
        // After a stall several measurements may be queued: answer the newest only (the
        // robot counts the older ones as missed whatever the bridge does). Every datagram
        // that is not a measurement is counted and ignored.
        let mut newest: Option<(Measurement, teleimp_runtime::udp::Received)> = None;
        let mut next = Some(first);
        while let Some(r) = next {
            match Measurement::decode(&rx[..r.len]) {
                Ok(m) => {
                    if newest.is_some() {
                        counters.stale_skipped += 1;
                    }
                    newest = Some((m, r));
                }
                Err(e) => {
                    counters.bad_datagrams += 1;
                    if bad_log.allow(r.read_ns).is_some() {
                        eprintln!(
                            "{name}: ignored datagram from {}: {e} ({} ignored so far)",
                            r.from, counters.bad_datagrams
                        );
                    }
                }
            }
            next = teleimp_runtime::udp::next_pending(&socket, &mut rx)
                .map_err(|e| format!("receiving on {bind}: {e}"))?;
        }
        let Some((msr, got)) = newest else {
            continue;
        };
        let (robot, recv_ns) = (got.from, got.read_ns);

        // The time-critical part first: the answer (this-tick: state out and the targets
        // waited for before it). Connection maintenance, observers and the heartbeat come
        // after the answer.
        let commanding = msr.state == State::Command;
        // The state the targets must have been computed from: its origin, when it was
        // published, and whether the solvers were asked for targets (they publish only in
        // command mode; in monitor mode the answer mirrors anyway).
        let (wanted, state_published_ns, asked) = if this_tick {
            state_pub.publish(robot_state(&msr, recv_ns), true)?;
            (recv_ns, monotonic_ns(), commanding)
        } else {
            previous_state.map_or((0, 0, false), |(origin, at, command)| {
                (origin, at, command && commanding)
            })
        };
        let mut target_rx_ns = [0u64; 2];
        // this-tick waits for the targets within the budget; previous-tick reads them once.
        let deadline = if this_tick { recv_ns + budget_ns } else { 0 };
        let running: [bool; 2] = core::array::from_fn(|i| asked && solvers_running[i]);
        let (used, missed) = loop {
            for (i, (t, rx_ns)) in targets.iter_mut().zip(&mut target_rx_ns).enumerate() {
                if let Some(new) = solvers.latest(i)? {
                    if teleimp_bridge::computed_from(&new, wanted) {
                        *rx_ns = monotonic_ns();
                    }
                    *t = Some(new);
                }
            }
            let selected = select_targets(&targets, wanted, running);
            let now = monotonic_ns();
            if selected.1 == 0 || now >= deadline {
                break selected;
            }
            teleimp_runtime::wait_any_readable(&solver_fds, Duration::from_nanos(deadline - now))?;
        };
        if missed != 0 {
            counters.deadline_misses += 1;
        }
        let targets_ns = monotonic_ns();
        inputs.targets = used;
        let answer = remote.tick(&msr, &inputs);
        if answer.safety & (cf::NON_FINITE | cf::POSITION_CLAMPED | cf::VELOCITY_CLAMPED) != 0 {
            counters.safety_interventions += 1;
        }
        answer.command.encode(&mut tx);
        let answer_ready_ns = monotonic_ns();
        if let Err(e) = socket.send_to(&tx, robot) {
            counters.send_errors += 1;
            eprintln!("{name}: cannot answer {robot}: {e}");
        } else {
            counters.answered += 1;
        }
        let sent_ns = monotonic_ns();
        counters.fri_state = msr.state as u64;
        if !this_tick {
            // The solvers compute the next answer's targets from this measurement, stepping
            // from the command just sent (the measurement still reports the one before).
            let mut state = robot_state(&msr, recv_ns);
            state.q_cmd = answer.q;
            state_pub.publish(state, true)?;
            previous_state = Some((recv_ns, monotonic_ns(), commanding));
        }

        let mut command = answer.joint_command(mode, &damping);
        command.header.stamp_ns = sent_ns;
        command.header.origin_ns = recv_ns;
        command_pub.send(command)?;
        let fresh_stamp = |i: usize, f: fn(&JointTarget) -> u64| used[i].map_or(0, |t| f(&t));
        let previous = if this_tick {
            0
        } else {
            cf::TARGETS_OF_PREVIOUS_TICK
        };
        let mut trace = LoopTrace {
            fri_seq: msr.header.send_seq as u64,
            recv_ns,
            state_published_ns,
            targets_ns,
            sent_ns,
            latency_ns: sent_ns - recv_ns,
            flags: previous | missed | answer.safety,
            deadline_misses: counters.deadline_misses,
            kernel_rx_ns: got.kernel_ns,
            solver_woken_ns: [0, 1].map(|i| fresh_stamp(i, |t| t.woken_ns)),
            solver_done_ns: [0, 1].map(|i| fresh_stamp(i, |t| t.header.stamp_ns)),
            target_rx_ns,
            answer_ready_ns,
            stale_skipped: counters.stale_skipped,
            ..Default::default()
        };
        trace.header.stamp_ns = sent_ns;
        trace.header.origin_ns = recv_ns;
        trace_pub.send(trace)?;
        // The inputs read as the latest sample, for the next answer: off the answer's path
        // (the F/T force comes at 200 Hz, K_h at 1 kHz; one cycle later changes nothing).
        inputs = Inputs {
            ft_force: ft.latest()?.map(|w| w.force),
            ft_publishing: ft.publisher_count() > 0,
            k_h: estimates.latest()?.map(|e| e.k_h),
            ..Inputs::default()
        };
        solvers_running = [0, 1].map(|i| solvers.publisher_count(i) > 0);
        state_pub.maintain()?;
        heartbeat.maybe_send(process_state::RUNNING, counters.answered, counters)?;
    }
    println!(
        "{name}: stopped after {} answers, {} bad datagrams ignored, {} deadline misses",
        counters.answered, counters.bad_datagrams, counters.deadline_misses
    );
    Ok(())
}
