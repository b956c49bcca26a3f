//! fri-bridge: the FRI remote, the 1 kHz loop to the robot.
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
    command_flags as cf, fri_bridge_counters as bc, monotonic_ns, process_state, JointCommand,
    JointTarget, LoopTrace, RobotState, StiffnessEstimate, Wrench,
};
use nalgebra::Vector3;
use serde::Deserialize;
use teleimp_control::baseline::cartesian_stiffness_torque;
use teleimp_control::stiffness::spd_6x6;
use teleimp_control::switch::{blend, SoftSwitch, SwitchParams};
use teleimp_control::V7;
use teleimp_dsp::Biquad;
use teleimp_fri::robot::required_flags;
use teleimp_fri::{flags, Command, ControlMode, Header, Measurement, State, CMD_SIZE};
use teleimp_robot_model::PayloadConfig;
use teleimp_runtime::{config, shutdown, Polled, ProcessArgs, Subscriber};

use ipc_types::limits;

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

/// What commands the robot in command mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
enum Controller {
    /// The solvers' targets, blended by the soft switch (cms-cds-solver may run its
    /// cms-only variant), with K_c = k_cms K_s as joint stiffness.
    CmsCds,
    /// The original Tele-Impedance baseline: joint impedance with zero joint stiffness and
    /// the additional torque J^T K_h e_x - J^T D_c xd (needs joint-impedance mode).
    Cartesian,
}

/// The robot's control mode, as the bridge asks for it over the KRL exchange block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
enum Mode {
    Position,
    JointImpedance,
    CartesianImpedance,
}

impl Mode {
    fn fri(self) -> ControlMode {
        match self {
            Mode::Position => ControlMode::Position,
            Mode::JointImpedance => ControlMode::JntImp,
            Mode::CartesianImpedance => ControlMode::CartImp,
        }
    }
}

/// Which solver targets answer a measurement (module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum Targets {
    PreviousTick,
    ThisTick,
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Config {
    bind: SocketAddr,
    targets: Targets,
    /// `this-tick` only: how long to wait for this tick's solver targets, us.
    deadline_budget_us: u64,
    /// Commands are kept this far inside the position limits, rad.
    position_margin_rad: f64,
    control_mode: Mode,
    /// Joint impedance: stiffness (Nm/rad) and damping ratios sent with every command.
    joint_stiffness: [f64; 7],
    joint_damping: [f64; 7],
    /// Cartesian impedance: stiffness (N/m x3, Nm/rad x3) and damping ratios.
    cart_stiffness: [f64; 6],
    cart_damping: [f64; 6],
    /// The soft switch between the solvers (eq. 16-17).
    switch: SwitchConfig,
    controller: Controller,
    cartesian: CartesianConfig,
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct CartesianConfig {
    /// K_h while no estimator publishes: 6x6 rows, symmetric positive definite.
    default_k_h: [[f64; 6]; 6],
    /// Damping ratio of the Cartesian damping.
    damping_ratio: f64,
    /// What is on the flange (as robot-sim's).
    payload: PayloadConfig,
}

impl Default for CartesianConfig {
    fn default() -> Self {
        Self {
            default_k_h: core::array::from_fn(|r| {
                core::array::from_fn(|c| {
                    if r != c {
                        0.0
                    } else if r < 3 {
                        800.0
                    } else {
                        20.0
                    }
                })
            }),
            damping_ratio: 0.7,
            payload: PayloadConfig::default(),
        }
    }
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct SwitchConfig {
    /// Below f_0 the command is q_e exactly, above f_0 + f_c it is q_c exactly, N.
    f_0: f64,
    f_c: f64,
    /// Hysteresis of xi, as a fraction of its range.
    hysteresis: f64,
    /// Low-pass cutoff on the force, Hz.
    cutoff_hz: f64,
    /// "fri": the robot's estimated external force (estExtTcpFT); "ft": sensors/ft when an
    /// F/T process publishes, else the robot's.
    force_source: ForceSource,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum ForceSource {
    Fri,
    Ft,
}

impl Default for SwitchConfig {
    fn default() -> Self {
        let d = SwitchParams::default();
        Self {
            f_0: d.f_0,
            f_c: d.f_c,
            hysteresis: d.hysteresis,
            cutoff_hz: d.cutoff_hz,
            force_source: ForceSource::Fri,
        }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1:49938".parse().unwrap(),
            targets: Targets::PreviousTick,
            deadline_budget_us: 400,
            position_margin_rad: 0.01,
            control_mode: Mode::Position,
            joint_stiffness: [1000.0; 7],
            joint_damping: [0.7; 7],
            cart_stiffness: [2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0],
            cart_damping: [0.7; 6],
            switch: SwitchConfig::default(),
            controller: Controller::CmsCds,
            cartesian: CartesianConfig::default(),
        }
    }
}

impl Config {
    fn load(path: Option<&PathBuf>) -> Result<Self, config::ConfigError> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let c: Config = config::load(path)?;
        if c.deadline_budget_us > 900 {
            return Err(config::invalid(
                path,
                "deadline_budget_us",
                "must leave time to answer within the 1 ms cycle (at most 900)",
            ));
        }
        if !(0.0..0.5).contains(&c.position_margin_rad) {
            return Err(config::invalid(
                path,
                "position_margin_rad",
                "must be within 0..0.5 rad",
            ));
        }
        if let Some(i) =
            (0..7).find(|&i| !(0.0..=limits::JOINT_STIFFNESS).contains(&c.joint_stiffness[i]))
        {
            return Err(config::invalid(
                path,
                format!("joint_stiffness[{i}]"),
                format!("must be within 0..={} Nm/rad", limits::JOINT_STIFFNESS),
            ));
        }
        if let Some(i) = (0..6).find(|&i| {
            let max = if i < 3 {
                limits::CART_STIFFNESS_LIN
            } else {
                limits::CART_STIFFNESS_ROT
            };
            !(0.0..=max).contains(&c.cart_stiffness[i])
        }) {
            return Err(config::invalid(
                path,
                format!("cart_stiffness[{i}]"),
                "out of the robot's range",
            ));
        }
        let damping_ok = |v: &f64| (0.0..=limits::DAMPING).contains(v);
        if !c.joint_damping.iter().all(damping_ok) {
            return Err(config::invalid(
                path,
                "joint_damping",
                "ratios must be within 0..=1",
            ));
        }
        if !c.cart_damping.iter().all(damping_ok) {
            return Err(config::invalid(
                path,
                "cart_damping",
                "ratios must be within 0..=1",
            ));
        }
        Ok(c)
    }
}

/// Flags of a solver that missed this tick, in the order of the solver subscribers.
const MISSED: [u64; 2] = [cf::MISSED_MIN_EFFORT, cf::MISSED_CMS_CDS];

/// Whether `target` was computed from the robot/state of origin `origin_ns` (0: none yet).
fn computed_from(target: &JointTarget, origin_ns: u64) -> bool {
    origin_ns != 0 && target.header.origin_ns == origin_ns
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
    let mut cfg = Config::load(args.config.as_ref())?;
    if let Some(bind) = args.bind {
        cfg.bind = bind;
    }
    if let Some(mode) = args.control_mode {
        cfg.control_mode = mode;
    }
    if let Some(c) = args.controller {
        cfg.controller = c;
        if c == Controller::Cartesian && cfg.control_mode != Mode::JointImpedance {
            return Err("--controller cartesian runs in joint impedance mode: add --control-mode joint-impedance".into());
        }
    }
    let cartesian = cfg.controller == Controller::Cartesian;
    let mode = cfg.control_mode.fri();
    let (ctx, mut heartbeat) = args.common.start("fri-bridge")?;
    let name = ctx.name.clone();
    let state_pub = ctx.publisher::<RobotState>(&ROBOT_STATE)?;
    let command_pub = ctx.publisher::<JointCommand>(&ROBOT_COMMAND)?;
    let trace_pub = ctx.publisher::<LoopTrace>(&TRACE_LOOP)?;
    let this_tick = cfg.targets == Targets::ThisTick;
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
    let mut targets: [Option<JointTarget>; 2] = [None; 2];
    // Read as the latest sample each tick: only robot-sim's measurements wake the bridge.
    let ft = ctx.polled::<Wrench>(&FT)?;
    let mut last_ft: Option<Wrench> = None;
    let mut switch = SoftSwitch::new(SwitchParams {
        f_0: cfg.switch.f_0,
        f_c: cfg.switch.f_c,
        hysteresis: cfg.switch.hysteresis,
        cutoff_hz: cfg.switch.cutoff_hz,
        rate_hz: 1000.0,
    });
    let solver_fds = match &solvers {
        TargetInputs::Waited(s) => s.iter().map(Subscriber::raw_fd).collect(),
        TargetInputs::Polled(_) => Vec::new(),
    };
    // The Cartesian baseline's robot model, stiffness source and joint-velocity estimate.
    let model = teleimp_robot_model::lwr4plus_with(cfg.cartesian.payload.payload()?);
    let mut model_data = teleimp_robot_model::LwrData::default();
    let estimates = ctx.polled::<StiffnessEstimate>(&STIFFNESS)?;
    let default_k_h = spd_6x6(
        cfg.cartesian
            .default_k_h
            .as_flattened()
            .try_into()
            .expect("6x6"),
    )
    .ok_or("cartesian.default_k_h is not symmetric positive definite")?;
    let mut k_h = default_k_h;
    let mut qd_filters = [Biquad::butterworth_lowpass(50.0, 1000.0); 7];
    let mut last_msr_q: Option<V7> = None;
    let mut x_hold: Option<nalgebra::Isometry3<f64>> = None;

    let socket = UdpSocket::bind(cfg.bind).map_err(|e| format!("cannot bind {}: {e}", cfg.bind))?;
    teleimp_runtime::udp::enable_rx_timestamps(&socket)?;
    // The timeout only bounds how long a shutdown request or a heartbeat waits when no
    // robot is sending; measurements wake the loop at once.
    socket.set_read_timeout(Some(Duration::from_millis(100)))?;
    println!("{name}: FRI remote listening on {}", socket.local_addr()?);

    let budget_ns = cfg.deadline_budget_us * 1000;
    let mut rx = [0u8; 2048];
    let mut tx = [0u8; CMD_SIZE];
    let mut counters = [0u64; ipc_types::HEARTBEAT_COUNTERS];
    let mut last_q: Option<[f64; 7]> = None;
    let mut last_cart: Option<[f32; 12]> = None;
    let mut last_error_report = 0u64;
    // previous-tick: the last robot/state published (its origin, when, in command mode).
    let mut previous_state: Option<(u64, u64, bool)> = None;

    while !shutdown::requested() {
        let first = match teleimp_runtime::udp::recv_stamped(&socket, &mut rx, false) {
            Ok(r) => r,
            Err(e) if teleimp_runtime::is_transient(&e) => {
                heartbeat.maybe_send(process_state::RUNNING, counters[bc::ANSWERED], counters)?;
                continue;
            }
            Err(e) => return Err(format!("receiving on {}: {e}", cfg.bind).into()),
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
                        counters[bc::STALE_SKIPPED] += 1;
                    }
                    newest = Some((m, r));
                }
                Err(e) => {
                    counters[bc::BAD_DATAGRAMS] += 1;
                    if r.read_ns.saturating_sub(last_error_report) > 1_000_000_000 {
                        last_error_report = r.read_ns;
                        eprintln!(
                            "{name}: ignored datagram from {}: {e} ({} ignored so far)",
                            r.from,
                            counters[bc::BAD_DATAGRAMS]
                        );
                    }
                }
            }
            next = teleimp_runtime::udp::next_pending(&socket, &mut rx)
                .map_err(|e| format!("receiving on {}: {e}", cfg.bind))?;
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
        let mut flags_out = if this_tick {
            0
        } else {
            cf::TARGETS_OF_PREVIOUS_TICK
        };
        let running: [bool; 2] = core::array::from_fn(|i| asked && solvers.publisher_count(i) > 0);
        loop {
            for (i, (t, rx_ns)) in targets.iter_mut().zip(&mut target_rx_ns).enumerate() {
                if let Some(new) = solvers.latest(i)? {
                    if computed_from(&new, wanted) {
                        *rx_ns = monotonic_ns();
                    }
                    *t = Some(new);
                }
            }
            let pending = (0..2)
                .any(|i| running[i] && !targets[i].is_some_and(|t| computed_from(&t, wanted)));
            let now = monotonic_ns();
            if !pending || now >= deadline {
                break;
            }
            teleimp_runtime::wait_any_readable(&solver_fds, Duration::from_nanos(deadline - now))?;
        }
        // The targets this answer uses: those computed from the wanted state.
        let used: [Option<JointTarget>; 2] =
            core::array::from_fn(|i| targets[i].filter(|t| computed_from(t, wanted)));
        let mut missed = 0;
        for i in 0..2 {
            if running[i] && used[i].is_none() {
                missed |= MISSED[i];
            }
        }
        if missed != 0 {
            counters[bc::DEADLINE_MISSES] += 1;
        }
        flags_out |= missed;
        let targets_ns = monotonic_ns();

        // The interaction force for the soft switch (eq. 16-17), filtered every tick.
        if let Some(w) = ft.latest()? {
            last_ft = Some(w);
        }
        let force = match (cfg.switch.force_source, last_ft) {
            (ForceSource::Ft, Some(w)) if ft.publisher_count() > 0 => Vector3::from(w.force),
            _ => {
                let f = &msr.est_ext_tcp_ft;
                Vector3::new(f[0] as f64, f[1] as f64, f[2] as f64)
            }
        };
        let xi = switch.update(&force.map(|v| if v.is_finite() { v } else { 0.0 }));

        // The command: mirror in monitor mode; else q = (1 - xi) q_e + xi q_c from the
        // wanted targets (one alone if only one came); else hold.
        let mirrored: [f64; 7] =
            core::array::from_fn(|i| (msr.cmd_jnt_pos[i] + msr.cmd_jnt_pos_fri_offset[i]) as f64);
        let fresh_q = |i: usize| used[i].map(|t| V7::from(t.q));
        let (desired, mode_flags) = if msr.state != State::Command {
            (mirrored, cf::MIRRORED)
        } else {
            let q = match (fresh_q(0), fresh_q(1)) {
                (Some(q_e), Some(q_c)) => Some(blend(&q_e, &q_c, xi)),
                (Some(q), None) | (None, Some(q)) => Some(q),
                (None, None) => None,
            };
            (q.map(Into::into).unwrap_or(last_q.unwrap_or(mirrored)), 0)
        };
        // Joint stiffness: K_c = k_cms K_s from the wanted CMS-CDS target, else configured.
        let stiffness: [f64; 7] = match used[1] {
            Some(t) => core::array::from_fn(|i| {
                let k = t.joint_stiffness[i];
                if k.is_finite() {
                    k.clamp(0.0, limits::JOINT_STIFFNESS)
                } else {
                    cfg.joint_stiffness[i]
                }
            }),
            None => cfg.joint_stiffness,
        };
        let dt = if msr.desired_cmd_sample_time.is_finite() && msr.desired_cmd_sample_time > 0.0 {
            msr.desired_cmd_sample_time as f64
        } else {
            0.001
        };
        let reference = last_q.unwrap_or(mirrored);
        let (q_cmd, safety) = if msr.state == State::Command {
            check_command(&desired, &reference, dt, cfg.position_margin_rad)
        } else {
            (desired, 0)
        };
        if safety != 0 {
            counters[bc::SAFETY_INTERVENTIONS] += 1;
        }
        last_q = Some(q_cmd);

        // Cartesian set-point: the mirrored frame in monitor mode, then held.
        let mirrored_cart = compose_3x4(&msr.cmd_cart_pos, &msr.cmd_cart_pos_fri_offset);
        let cart = if msr.state == State::Command {
            *last_cart.get_or_insert(mirrored_cart)
        } else {
            mirrored_cart
        };
        last_cart = (msr.state == State::Command).then_some(cart);

        // The Cartesian baseline: tau = J^T K_h e_x - J^T D_c J qd, zero joint stiffness.
        let q_msr = V7::from(msr.msr_jnt_pos.map(f64::from));
        let qd = match last_msr_q {
            Some(prev) => V7::from_fn(|i, _| qd_filters[i].step((q_msr[i] - prev[i]) / dt)),
            None => V7::zeros(),
        };
        last_msr_q = Some(q_msr);
        if let Some(e) = estimates.latest()? {
            k_h = spd_6x6(&e.k_h).unwrap_or(k_h);
        }
        let add_torque: [f64; 7] =
            if cartesian && msr.state == State::Command && q_msr.iter().all(|v| v.is_finite()) {
                let x_d = *x_hold.get_or_insert_with(|| {
                    teleimp_robot_model::forward_kinematics(&model, &mut model_data, &q_msr);
                    teleimp_robot_model::frame_pose(&model, &model_data, model.tip)
                });
                let tau = cartesian_stiffness_torque(
                    &model,
                    &mut model_data,
                    &q_msr,
                    &qd,
                    &x_d,
                    &k_h,
                    cfg.cartesian.damping_ratio,
                );
                core::array::from_fn(|i| if tau[i].is_finite() { tau[i] } else { 0.0 })
            } else {
                if msr.state != State::Command {
                    x_hold = None;
                }
                [0.0; 7]
            };
        let stiffness = if cartesian { [0.0; 7] } else { stiffness };

        let mut cmd = Command {
            header: Header {
                send_seq: msr.header.send_seq,
                refl_seq: msr.header.send_seq,
            },
            cmd_flags: required_flags(mode) | if cartesian { flags::JNTTRQ } else { 0 },
            add_jnt_trq: add_torque.map(|v| v as f32),
            jnt_pos: q_cmd.map(|v| v as f32),
            cart_pos: cart,
            jnt_stiffness: stiffness.map(|v| v as f32),
            jnt_damping: cfg.joint_damping.map(|v| v as f32),
            cart_stiffness: cfg.cart_stiffness.map(|v| v as f32),
            cart_damping: cfg.cart_damping.map(|v| v as f32),
            ..Default::default()
        };
        // Ask the KRL program for the configured mode (it changes only in monitor mode).
        cmd.krl.int[0] = mode as i32;
        cmd.encode(&mut tx);
        let answer_ready_ns = monotonic_ns();
        if let Err(e) = socket.send_to(&tx, robot) {
            counters[bc::SEND_ERRORS] += 1;
            eprintln!("{name}: cannot answer {robot}: {e}");
        } else {
            counters[bc::ANSWERED] += 1;
        }
        let sent_ns = monotonic_ns();
        counters[bc::FRI_STATE] = msr.state as u64;
        if !this_tick {
            // The solvers compute the next answer's targets from this measurement, stepping
            // from the command just sent (the measurement still reports the one before).
            let mut state = robot_state(&msr, recv_ns);
            state.q_cmd = q_cmd;
            state_pub.publish(state, true)?;
            previous_state = Some((recv_ns, monotonic_ns(), commanding));
        }

        let mut command = JointCommand {
            fri_seq: msr.header.send_seq as u64,
            flags: cmd.cmd_flags as u64,
            mode: mode as u64,
            q: q_cmd,
            stiffness: if mode == ControlMode::JntImp {
                stiffness
            } else {
                [0.0; 7]
            },
            xi,
            add_torque,
            damping: if mode == ControlMode::JntImp {
                cfg.joint_damping
            } else {
                [0.0; 7]
            },
            safety: safety | mode_flags,
            ..Default::default()
        };
        command.header.stamp_ns = sent_ns;
        command.header.origin_ns = recv_ns;
        command_pub.send(command)?;
        let fresh_stamp = |i: usize, f: fn(&JointTarget) -> u64| used[i].map_or(0, |t| f(&t));
        let mut trace = LoopTrace {
            fri_seq: msr.header.send_seq as u64,
            recv_ns,
            state_published_ns,
            targets_ns,
            sent_ns,
            latency_ns: sent_ns - recv_ns,
            flags: flags_out | safety | mode_flags,
            deadline_misses: counters[bc::DEADLINE_MISSES],
            kernel_rx_ns: got.kernel_ns,
            solver_woken_ns: [0, 1].map(|i| fresh_stamp(i, |t| t.woken_ns)),
            solver_done_ns: [0, 1].map(|i| fresh_stamp(i, |t| t.header.stamp_ns)),
            target_rx_ns,
            answer_ready_ns,
            stale_skipped: counters[bc::STALE_SKIPPED],
            ..Default::default()
        };
        trace.header.stamp_ns = sent_ns;
        trace.header.origin_ns = recv_ns;
        trace_pub.send(trace)?;
        state_pub.maintain()?;
        heartbeat.maybe_send(process_state::RUNNING, counters[bc::ANSWERED], counters)?;
    }
    println!(
        "{name}: stopped after {} answers, {} bad datagrams ignored, {} deadline misses",
        counters[bc::ANSWERED],
        counters[bc::BAD_DATAGRAMS],
        counters[bc::DEADLINE_MISSES]
    );
    Ok(())
}

/// Makes `desired` safe to send: non-finite entries keep the previous command, positions
/// stay `margin` inside the limits, and each step stays within the velocity limit over
/// `dt`. Returns the command and the `command_flags` of what was changed.
fn check_command(desired: &[f64; 7], previous: &[f64; 7], dt: f64, margin: f64) -> ([f64; 7], u64) {
    let mut q = *desired;
    let mut safety = 0;
    for i in 0..7 {
        if !q[i].is_finite() {
            q[i] = previous[i];
            safety |= cf::NON_FINITE;
        }
        let limit = limits::POSITION[i] - margin;
        if q[i].abs() > limit {
            q[i] = q[i].clamp(-limit, limit);
            safety |= cf::POSITION_CLAMPED;
        }
        let max_step = limits::VELOCITY[i] * dt;
        let step = q[i] - previous[i];
        if step.abs() > max_step {
            q[i] = previous[i] + step.clamp(-max_step, max_step);
            safety |= cf::VELOCITY_CLAMPED;
        }
    }
    (q, safety)
}

/// a * b of two 3x4 row-major frames (FRI's cmdCartPos and its FRI offset).
fn compose_3x4(a: &[f32; 12], b: &[f32; 12]) -> [f32; 12] {
    core::array::from_fn(|i| {
        let (r, c) = (i / 4, i % 4);
        let mut v: f32 = (0..3).map(|k| a[r * 4 + k] * b[k * 4 + c]).sum();
        if c == 3 {
            v += a[r * 4 + 3];
        }
        v
    })
}

/// The measurement in teleimp's conventions (wrench and Jacobian rows x y z rx ry rz).
fn robot_state(m: &Measurement, recv_ns: u64) -> RobotState {
    let mut s = RobotState {
        fri_seq: m.header.send_seq as u64,
        fri_state: m.state as u64,
        fri_quality: m.quality as u64,
        control_mode: m.control as u64,
        power: m.power as u64,
        fri_time: m.timestamp as f64,
        fri_stats: [m.answer_rate, m.latency, m.jitter, m.miss_rate].map(f64::from),
        fri_miss_counter: m.miss_counter as u64,
        ..Default::default()
    };
    s.header.stamp_ns = recv_ns;
    s.header.origin_ns = recv_ns;
    for i in 0..7 {
        s.q[i] = m.msr_jnt_pos[i] as f64;
        s.q_cmd[i] = (m.cmd_jnt_pos[i] + m.cmd_jnt_pos_fri_offset[i]) as f64;
        s.tau[i] = m.msr_jnt_trq[i] as f64;
        s.tau_ext[i] = m.est_ext_jnt_trq[i] as f64;
        s.gravity[i] = m.gravity[i] as f64;
    }
    for (r, &fri_r) in teleimp_fri::CART_ROWS.iter().enumerate() {
        s.ext_wrench[r] = m.est_ext_tcp_ft[fri_r] as f64;
        for c in 0..7 {
            s.jacobian[r * 7 + c] = m.jacobian[fri_r * 7 + c] as f64;
        }
    }
    for (i, v) in m.msr_cart_pos.iter().enumerate() {
        s.pose[i] = *v as f64;
    }
    s.pose[15] = 1.0;
    for (d, v) in s.mass_matrix.iter_mut().zip(m.mass_matrix.iter()) {
        *d = *v as f64;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_default_file_equals_built_in_defaults() {
        let path = PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/fri-bridge/default.toml"
        ));
        assert_eq!(Config::load(Some(&path)).unwrap(), Config::default());
    }

    #[test]
    fn check_command_replaces_nan_and_clamps() {
        let prev = [0.0; 7];
        let mut want = [0.0001; 7];
        want[0] = f64::NAN;
        want[1] = 10.0;
        let (q, safety) = check_command(&want, &prev, 0.001, 0.01);
        assert_eq!(q[0], 0.0);
        assert!((q[1] - limits::VELOCITY[1] * 0.001).abs() < 1e-15);
        assert_eq!(q[2], 0.0001);
        assert_eq!(
            safety,
            cf::NON_FINITE | cf::POSITION_CLAMPED | cf::VELOCITY_CLAMPED
        );
        // Inside the limits but not the margin: the command moves inward, at most one
        // velocity-limited step per cycle, and never outside the limits.
        let near: [f64; 7] = core::array::from_fn(|i| limits::POSITION[i] - 0.0001);
        let (q, safety) = check_command(&near, &near, 0.001, 0.01);
        for i in 0..7 {
            assert!(q[i].abs() < limits::POSITION[i]);
            assert!((near[i] - q[i] - limits::VELOCITY[i] * 0.001).abs() < 1e-12);
        }
        assert_ne!(safety & cf::POSITION_CLAMPED, 0);
    }

    #[test]
    fn frames_compose() {
        let id = teleimp_fri::IDENTITY_FRAME;
        let shift = [1.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, -0.25, 0.0, 0.0, 1.0, 2.0];
        // 90 degrees about z.
        let turn = [0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        assert_eq!(compose_3x4(&id, &shift), shift);
        assert_eq!(compose_3x4(&shift, &id), shift);
        let ts = compose_3x4(&turn, &shift);
        assert_eq!([ts[3], ts[7], ts[11]], [0.25, 0.5, 2.0]);
        assert_eq!(&ts[..3], &[0.0, -1.0, 0.0]);
    }

    #[test]
    fn robot_state_reorders_fri_rotations() {
        let mut m = Measurement {
            est_ext_tcp_ft: [1.0, 2.0, 3.0, 30.0, 20.0, 10.0],
            ..Default::default()
        };
        m.jacobian[3 * 7] = 7.0; // FRI row RZ, column 0
        let s = robot_state(&m, 5);
        assert_eq!(s.ext_wrench, [1.0, 2.0, 3.0, 10.0, 20.0, 30.0]);
        assert_eq!(s.jacobian[5 * 7], 7.0); // teleimp row wz
        assert_eq!(s.header.origin_ns, 5);
    }
}
