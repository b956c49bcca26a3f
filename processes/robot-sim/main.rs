//! robot-sim: a simulated KUKA LWR 4+ controller that speaks FRI v1 over UDP.
//!
//! On its own 1 kHz clock (absolute deadlines, no drift) it sends a measurement to the
//! remote and expects the answer within one period, like the real controller. It wakes once
//! per cycle, at the tick: the answer waited in the socket and is judged by its arrival in
//! the kernel against one period from the moment the measurement was actually sent, so
//! robot-sim's own late wake-ups are its overruns (trace/robot), not the remote's late
//! answers. Answers in time raise FRI quality; when quality is PERFECT long enough
//! the simulated KRL program starts command mode, and poor quality or a limit violation
//! drops it back to monitor mode (teleimp_fri::robot). The robot is the rigid-body model
//! of the LWR 4+ under KUKA's control laws (position, joint impedance, Cartesian impedance,
//! teleimp_sim::kuka) in the peg-in-hole scenario; control modes are asked for over the KRL
//! exchange block (intData[0]) and change only in monitor mode.
//!
//! It also serves the simulated wrist force/torque sensor as an ATI Net F/T does, over RDT
//! on UDP (teleimp_netft), on a loopback port (default 49152): the wrench the peg's contacts
//! apply on the tool, in the flange frame, with bias and noise (teleimp_sim::ft_sensor).
//! While a client streams, every cycle sends it one record; requests are drained once per
//! cycle from a non-blocking socket, so the RDT side never delays the FRI loop. Malformed
//! requests are counted and ignored, with a rate-limited line saying what was wrong.

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use ipc_types::services::TRACE_ROBOT;
use ipc_types::{
    monotonic_ns, process_state, robot_trace_flags as tf, RobotSimCounters, RobotTrace,
};
use serde::Deserialize;
use teleimp_fri::robot::{QualityThresholds, Transition};
use teleimp_fri::{Measurement, Quality, State, MSR_SIZE};
use teleimp_netft::{Command, Scale, Server};
use teleimp_robot_model::PayloadConfig;
use teleimp_runtime::{config, shutdown, ProcessArgs};
use teleimp_sim::ft_sensor::{FtSensor, FtSensorConfig};
use teleimp_sim::kuka::{Event, KrlDefaults, Kuka};
use teleimp_sim::{PegInHole, RobotSim, Scenario, SimConfig};

/// robot-sim: a simulated KUKA LWR 4+ speaking FRI v1 on loopback.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// TOML configuration (see configs/robot-sim/default.toml); built-in defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Address of the FRI remote (fri-bridge); overrides the configuration.
    #[arg(long)]
    remote: Option<SocketAddr>,
    /// UDP port of the simulated Net F/T sensor's RDT server (on the configuration's
    /// loopback address, 127.0.0.1 by default); 0 disables it. Overrides netft.port of the
    /// configuration (default 49152, the Net F/T's port).
    #[arg(long, value_name = "PORT")]
    netft_port: Option<u16>,
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Config {
    /// Where measurements go.
    remote: SocketAddr,
    /// Local address to send from.
    bind: SocketAddr,
    /// Measurement period, s (FRI's desiredMsrSampleTime).
    period_s: f64,
    /// Initial joint positions, rad.
    initial_q: [f64; 7],
    /// Scenario file (relative to the working directory); the built-in peg-in-hole
    /// scenario (configs/scenarios/peg_in_hole.toml) when absent.
    scenario: Option<PathBuf>,
    /// RK4 substeps per cycle.
    substeps: u32,
    /// What is on the flange (as robot-sim's).
    payload: PayloadConfig,
    quality: QualityConfig,
    krl: KrlConfig,
    netft: NetftConfig,
}

/// The simulated wrist F/T sensor and its Net F/T RDT server.
#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct NetftConfig {
    /// Loopback address the RDT server listens on.
    address: IpAddr,
    /// UDP port; 0: no server.
    port: u16,
    /// The sensor's calibration: counts per N and per N·m.
    counts_per_force: f64,
    counts_per_torque: f64,
    /// Constant offsets of the reading, N and N·m, sensor frame.
    bias_force: [f64; 3],
    bias_torque: [f64; 3],
    /// Standard deviation of the white noise of each axis, N and N·m.
    noise_force: f64,
    noise_torque: f64,
    /// Seed of the noise.
    seed: u64,
}

impl Default for NetftConfig {
    fn default() -> Self {
        let s = FtSensorConfig::default();
        Self {
            address: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: teleimp_netft::PORT,
            counts_per_force: teleimp_netft::DEFAULT_COUNTS_PER_UNIT,
            counts_per_torque: teleimp_netft::DEFAULT_COUNTS_PER_UNIT,
            bias_force: [s.bias[0], s.bias[1], s.bias[2]],
            bias_torque: [s.bias[3], s.bias[4], s.bias[5]],
            noise_force: s.noise_force,
            noise_torque: s.noise_torque,
            seed: s.seed,
        }
    }
}

impl NetftConfig {
    /// Checks the values beyond their types; Err names the key.
    fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        if !self.address.is_loopback() {
            return Err((
                "netft.address",
                "must be a loopback address (127.0.0.1 or ::1)",
            ));
        }
        let per_unit = 1.0..=Scale::MAX_COUNTS_PER_UNIT;
        if !per_unit.contains(&self.counts_per_force) {
            return Err(("netft.counts_per_force", "must be within 1..=1e9"));
        }
        if !per_unit.contains(&self.counts_per_torque) {
            return Err(("netft.counts_per_torque", "must be within 1..=1e9"));
        }
        if !self
            .bias_force
            .iter()
            .all(|b| b.is_finite() && b.abs() <= 1000.0)
        {
            return Err(("netft.bias_force", "must be within -1000..=1000 N"));
        }
        if !self
            .bias_torque
            .iter()
            .all(|b| b.is_finite() && b.abs() <= 100.0)
        {
            return Err(("netft.bias_torque", "must be within -100..=100 Nm"));
        }
        if !(0.0..=10.0).contains(&self.noise_force) {
            return Err(("netft.noise_force", "must be within 0..=10 N"));
        }
        if !(0.0..=1.0).contains(&self.noise_torque) {
            return Err(("netft.noise_torque", "must be within 0..=1 Nm"));
        }
        Ok(())
    }

    fn sensor(&self) -> FtSensorConfig {
        let (f, t) = (self.bias_force, self.bias_torque);
        FtSensorConfig {
            bias: [f[0], f[1], f[2], t[0], t[1], t[2]],
            noise_force: self.noise_force,
            noise_torque: self.noise_torque,
            seed: self.seed,
        }
    }
}

/// The gains the simulated KRL program holds the robot with in monitor mode.
#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct KrlConfig {
    joint_stiffness: [f64; 7],
    joint_damping: [f64; 7],
    cart_stiffness: [f64; 6],
    cart_damping: [f64; 6],
}

impl Default for KrlConfig {
    fn default() -> Self {
        let d = KrlDefaults::default();
        Self {
            joint_stiffness: d.joint_stiffness.into(),
            joint_damping: d.joint_damping.into(),
            cart_stiffness: d.cart_stiffness.into(),
            cart_damping: d.cart_damping.into(),
        }
    }
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct QualityConfig {
    window: usize,
    perfect_max_misses: usize,
    ok_max_misses: usize,
    bad_max_misses: usize,
    command_after_perfect_cycles: u32,
    /// "ok" or "perfect": command mode ends below this quality.
    min_command_quality: String,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            remote: teleimp_fri::DEFAULT_REMOTE,
            bind: "127.0.0.1:0".parse().unwrap(),
            period_s: 0.001,
            // Flange pointing down, the peg's tip 5 cm above the hole, the elbow swung out:
            // posture A of `teleimp experiment` (its --swivel 2.6).
            initial_q: [0.7734, -1.1717, -1.6937, 1.4496, 1.1844, -1.7306, -0.7324],
            scenario: None,
            substeps: SimConfig::default().substeps,
            payload: PayloadConfig::default(),
            quality: QualityConfig::default(),
            krl: KrlConfig::default(),
            netft: NetftConfig::default(),
        }
    }
}

impl Default for QualityConfig {
    fn default() -> Self {
        let d = QualityThresholds::default();
        Self {
            window: d.window,
            perfect_max_misses: d.perfect_max_misses,
            ok_max_misses: d.ok_max_misses,
            bad_max_misses: d.bad_max_misses,
            command_after_perfect_cycles: d.command_after_perfect_cycles,
            min_command_quality: "ok".into(),
        }
    }
}

impl Config {
    fn load(path: Option<&PathBuf>) -> Result<Self, config::ConfigError> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let c: Config = config::load(path)?;
        if !(c.period_s >= 0.0005 && c.period_s <= 0.1) {
            return Err(config::invalid(
                path,
                "period_s",
                "must be within 0.0005..=0.1 s",
            ));
        }
        if let Some(i) = (0..7).find(|&i| !teleimp_fri::limits::within_position(i, c.initial_q[i]))
        {
            return Err(config::invalid(
                path,
                format!("initial_q[{i}]"),
                "outside the joint's position limits",
            ));
        }
        c.thresholds()
            .and_then(|t| t.validate())
            .map_err(|e| config::invalid(path, "quality", e))?;
        if !(1..=64).contains(&c.substeps) {
            return Err(config::invalid(path, "substeps", "must be within 1..=64"));
        }
        c.payload
            .payload()
            .map_err(|e| config::invalid(path, "payload", e))?;
        let k = &c.krl;
        if !k.joint_stiffness.iter().all(|v| (0.0..=5000.0).contains(v)) {
            return Err(config::invalid(
                path,
                "krl.joint_stiffness",
                "must be within 0..=5000 Nm/rad",
            ));
        }
        if !k
            .joint_damping
            .iter()
            .chain(&k.cart_damping)
            .all(|v| (0.0..=1.0).contains(v))
        {
            return Err(config::invalid(
                path,
                "krl",
                "damping ratios must be within 0..=1",
            ));
        }
        if !k.cart_stiffness.iter().all(|v| (0.0..=5000.0).contains(v)) {
            return Err(config::invalid(
                path,
                "krl.cart_stiffness",
                "must be within 0..=5000",
            ));
        }
        c.netft
            .validate()
            .map_err(|(key, reason)| config::invalid(path, key, reason))?;
        Ok(c)
    }

    /// The scenario: the file named in the configuration, or the built-in one.
    fn scenario(&self) -> Result<Scenario, config::ConfigError> {
        let (s, file): (Scenario, PathBuf) = config::load_or_builtin(
            self.scenario.as_deref(),
            teleimp_sim::PEG_IN_HOLE_TOML,
            "configs/scenarios/peg_in_hole.toml",
        )?;
        s.validate()
            .map_err(|(key, reason)| config::invalid(&file, key, reason))?;
        Ok(s)
    }

    fn thresholds(&self) -> Result<QualityThresholds, String> {
        let q = &self.quality;
        let min_command_quality = match q.min_command_quality.as_str() {
            "ok" => Quality::Ok,
            "perfect" => Quality::Perfect,
            other => {
                return Err(format!(
                    "min_command_quality '{other}' is not 'ok' or 'perfect'"
                ))
            }
        };
        Ok(QualityThresholds {
            window: q.window,
            perfect_max_misses: q.perfect_max_misses,
            ok_max_misses: q.ok_max_misses,
            bad_max_misses: q.bad_max_misses,
            command_after_perfect_cycles: q.command_after_perfect_cycles,
            min_command_quality,
        })
    }
}

/// At most a few lines per second of one kind, and how many were held back.
struct LogLimit {
    window_ns: u64,
    lines: u32,
    suppressed: u64,
}

impl LogLimit {
    const LINES_PER_S: u32 = 5;

    fn new() -> Self {
        Self {
            window_ns: 0,
            lines: 0,
            suppressed: 0,
        }
    }

    /// Some(lines held back since the last one printed) if a line may be printed now.
    fn allow(&mut self, now_ns: u64) -> Option<u64> {
        if now_ns.saturating_sub(self.window_ns) >= 1_000_000_000 {
            self.window_ns = now_ns;
            self.lines = 0;
        }
        if self.lines < Self::LINES_PER_S {
            self.lines += 1;
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

fn held_back(n: u64) -> String {
    if n == 0 {
        String::new()
    } else {
        format!(" ({n} more since the last such line)")
    }
}

/// The simulated wrist F/T sensor and its RDT server on a non-blocking loopback socket.
struct NetftEndpoint {
    socket: UdpSocket,
    sensor: FtSensor,
    server: Server<SocketAddr>,
    records: u64,
    requests: u64,
    refused: u64,
    unsent: u64,
    refusal_log: LogLimit,
    event_log: LogLimit,
}

impl NetftEndpoint {
    fn bind(cfg: &NetftConfig, port: u16) -> Result<Self, Box<dyn std::error::Error>> {
        let addr = SocketAddr::new(cfg.address, port);
        let socket = UdpSocket::bind(addr).map_err(|e| {
            format!(
                "cannot serve the Net F/T sensor on {addr}: {e} (--netft-port chooses another \
                 port, 0 disables it)"
            )
        })?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            sensor: FtSensor::new(cfg.sensor()),
            server: Server::new(Scale::new(cfg.counts_per_force, cfg.counts_per_torque)?),
            records: 0,
            requests: 0,
            refused: 0,
            unsent: 0,
            refusal_log: LogLimit::new(),
            event_log: LogLimit::new(),
        })
    }

    /// One sample of the sensor, after the simulation step: reads it, handles the requests
    /// that arrived during the cycle, sends the cycle's record to the streaming client.
    /// Never blocks.
    fn cycle(&mut self, name: &str, sim: &RobotSim) {
        let reading = self.sensor.read(&sim.flange(), &sim.report().f_ext);
        let mut rx = [0u8; 2048];
        loop {
            let (n, from) = match self.socket.recv_from(&mut rx) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                // An ICMP error left by a client that went away, or a signal.
                Err(e) if teleimp_runtime::is_transient(&e) => continue,
                Err(e) => {
                    if let Some(n) = self.refusal_log.allow(monotonic_ns()) {
                        eprintln!("{name}: Net F/T: cannot receive: {e}{}", held_back(n));
                    }
                    break;
                }
            };
            let before = self.server.client();
            match self.server.on_datagram(from, &rx[..n], &reading) {
                Ok(request) => {
                    self.requests += 1;
                    let line = match request.command {
                        Command::StartRealTime | Command::StartBuffered if before != Some(from) => {
                            Some(format!("streaming to {from}"))
                        }
                        Command::Stop if before.is_some() => {
                            Some(format!("stopped streaming (asked by {from})"))
                        }
                        Command::SetSoftwareBias => Some(format!("software bias set by {from}")),
                        _ => None,
                    };
                    if let Some(line) = line {
                        if let Some(n) = self.event_log.allow(monotonic_ns()) {
                            println!("{name}: Net F/T: {line}{}", held_back(n));
                        }
                    }
                }
                Err(e) => {
                    self.refused += 1;
                    if let Some(held) = self.refusal_log.allow(monotonic_ns()) {
                        eprintln!(
                            "{name}: Net F/T: ignored a {n}-byte datagram from {from}: {e}{}",
                            held_back(held)
                        );
                    }
                }
            }
        }
        if let Some((to, record)) = self.server.sample(&reading) {
            match self.socket.send_to(&record.encode(), to) {
                Ok(_) => self.records += 1,
                Err(e) if teleimp_runtime::is_transient(&e) => self.unsent += 1,
                Err(e) => {
                    self.unsent += 1;
                    if let Some(n) = self.refusal_log.allow(monotonic_ns()) {
                        eprintln!("{name}: Net F/T: cannot send to {to}: {e}{}", held_back(n));
                    }
                }
            }
        }
    }
}

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("robot-sim", run)
}

/// robot-sim's own totals since start; the FRI session counts answers, late and missing.
#[derive(Debug, Default)]
struct Totals {
    overruns: u64,
    drops_to_monitor: u64,
    quality_changes: u64,
    sim_faults: u64,
}

/// Closes the open cycle (a miss if it went unanswered), steps the robot, and completes
/// the cycle's trace with what happened and the totals.
fn close_cycle(
    name: &str,
    robot: &mut Kuka<PegInHole>,
    trace: &mut RobotTrace,
    before: (State, Quality),
    totals: &mut Totals,
) {
    let (transition, fault) = robot.end_cycle();
    let session = robot.session();
    let c = session.counters();
    match transition {
        Transition::EnteredCommand => {
            trace.flags |= tf::ENTERED_COMMAND;
            println!(
                "{name}: command mode, {:?} control (quality {:?})",
                session.control_mode(),
                session.quality()
            )
        }
        Transition::DroppedToMonitor(quality) => println!(
            "{name}: quality {quality:?}, robot stopped, monitor mode ({} missing, {} late \
             answers so far)",
            c.missing(),
            c.late
        ),
        Transition::None => {}
    }
    if before.0 == State::Command && session.state() != State::Command {
        trace.flags |= tf::DROPPED_TO_MONITOR;
        totals.drops_to_monitor += 1;
    }
    if before.1 != session.quality() {
        trace.flags |= tf::QUALITY_CHANGED;
        totals.quality_changes += 1;
    }
    if fault {
        totals.sim_faults += 1;
        eprintln!("{name}: the simulation became non-finite: state reset, robot stopped");
    }
    trace.flags |= if trace.answer_ns != 0 {
        tf::ANSWERED
    } else {
        tf::MISSED
    };
    trace.header.stamp_ns = trace.send_ns;
    trace.header.origin_ns = trace.send_ns;
    trace.fri_state = session.state() as u64;
    trace.fri_quality = session.quality() as u64;
    trace.cycles = c.measurements;
    trace.late = c.late;
    trace.missing = c.missing();
    trace.overruns = totals.overruns;
    trace.drops_to_monitor = totals.drops_to_monitor;
    trace.quality_changes = totals.quality_changes;
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let mut cfg = Config::load(args.config.as_ref())?;
    if let Some(remote) = args.remote {
        cfg.remote = remote;
    }
    if let Some(port) = args.netft_port {
        cfg.netft.port = port;
    }
    let (ctx, mut heartbeat) = args.common.start("robot-sim")?;
    let name = ctx.name.clone();

    let scenario = cfg.scenario()?;
    let model = teleimp_robot_model::lwr4plus_with(cfg.payload.payload()?);
    let sim = RobotSim::new(
        model,
        SimConfig {
            substeps: cfg.substeps,
            ..Default::default()
        },
        cfg.initial_q.into(),
    );
    let k = &cfg.krl;
    let krl = KrlDefaults {
        joint_stiffness: k.joint_stiffness.into(),
        joint_damping: k.joint_damping.into(),
        cart_stiffness: k.cart_stiffness.into(),
        cart_damping: k.cart_damping.into(),
    };
    let mut robot = Kuka::new(
        sim,
        PegInHole::new(scenario),
        cfg.thresholds()?,
        krl,
        cfg.period_s,
    );

    let socket = UdpSocket::bind(cfg.bind)?;
    socket.set_nonblocking(true)?;
    let period_ns = (cfg.period_s * 1e9).round() as u64;
    println!(
        "{name}: FRI measurements every {:.1} ms from {} to {}",
        cfg.period_s * 1e3,
        socket.local_addr()?,
        cfg.remote
    );
    let mut netft = match cfg.netft.port {
        0 => None,
        port => Some(NetftEndpoint::bind(&cfg.netft, port)?),
    };
    match &netft {
        Some(ft) => println!(
            "{name}: Net F/T RDT server (simulated wrist sensor) on {}",
            ft.socket.local_addr()?
        ),
        None => println!("{name}: no Net F/T RDT server (port 0)"),
    }

    let mut msr = Measurement {
        desired_msr_sample_time: cfg.period_s as f32,
        desired_cmd_sample_time: cfg.period_s as f32,
        power: 0x7f,
        ..Default::default()
    };
    let traces = ctx.publisher::<RobotTrace>(&TRACE_ROBOT)?;
    teleimp_runtime::udp::enable_rx_timestamps(&socket)?;
    let mut tx = [0u8; MSR_SIZE];
    let mut rx = [0u8; 2048];
    let started = monotonic_ns();
    // A measurement sent later than this after it was due is robot-sim's own overrun (its
    // host stalled): the remote is still judged from the moment it was actually sent.
    let overrun_ns = period_ns / 4;
    let mut due = started + period_ns;
    let mut totals = Totals::default();
    let on_datagram = |robot: &mut Kuka<PegInHole>, bytes: &[u8], in_window: bool| match robot
        .on_datagram_at(bytes, in_window)
    {
        Event::ModeChanged(mode) => println!("{name}: control mode {mode:?}"),
        Event::ModeRefused(mode) => {
            println!("{name}: refused a change to {mode:?}: only in monitor mode")
        }
        Event::Stopped(why) => println!("{name}: {why}: robot stopped, monitor mode"),
        Event::Invalid(e) if robot.session().counters().bad_answers <= 5 => {
            eprintln!("{name}: ignored answer: {e}")
        }
        _ => {}
    };

    // One wake-up per cycle, at the tick: the answer to the last measurement is read then,
    // judged by its arrival in the kernel (it waited in the socket), the cycle is closed and
    // the robot stepped, and the next measurement goes out.
    let mut open: Option<(RobotTrace, (State, Quality))> = None;
    while !shutdown::requested() {
        ipc_types::clock::sleep_until_ns(due);
        let woke_ns = monotonic_ns();

        if let Some((mut trace, before)) = open.take() {
            // The answer window: one period from the moment the measurement went out.
            let window_end = trace.send_ns + period_ns;
            loop {
                while let Some(r) = teleimp_runtime::udp::next_pending(&socket, &mut rx)? {
                    let was_answered = robot.session().answered();
                    on_datagram(&mut robot, &rx[..r.len], r.kernel_ns <= window_end);
                    if !was_answered && robot.session().answered() {
                        trace.answer_ns = r.kernel_ns;
                        trace.round_trip_ns = r.kernel_ns.saturating_sub(trace.send_ns);
                    }
                }
                let now = monotonic_ns();
                if robot.session().answered() || now >= window_end {
                    break;
                }
                teleimp_runtime::wait_readable(
                    socket.as_fd(),
                    Duration::from_nanos(window_end - now),
                )?;
            }
            close_cycle(&name, &mut robot, &mut trace, before, &mut totals);
            if let Some(ft) = netft.as_mut() {
                ft.cycle(&name, &robot.sim);
            }
            traces.publish(trace, false)?;
        }

        let before = (robot.session().state(), robot.session().quality());
        robot.begin_cycle(&mut msr, (monotonic_ns() - started) as f64 * 1e-9);
        msr.encode(&mut tx);
        if let Err(e) = socket.send_to(&tx, cfg.remote) {
            eprintln!("{name}: cannot send the measurement: {e}");
        }
        let send_ns = monotonic_ns();
        let mut trace = RobotTrace {
            fri_seq: msr.header.send_seq as u64,
            due_ns: due,
            send_ns,
            ..Default::default()
        };
        let overran = woke_ns > due + overrun_ns;
        if overran {
            trace.flags |= tf::OVERRUN;
            totals.overruns += 1;
        }
        open = Some((trace, before));

        traces.maintain()?;
        let session = robot.session();
        let c = session.counters();
        let (netft_records, netft_requests, netft_bad_requests) = netft
            .as_ref()
            .map_or((0, 0, 0), |ft| (ft.records, ft.requests, ft.refused));
        let counters = RobotSimCounters {
            measurements: c.measurements,
            answers_ok: c.answers_ok,
            late: c.late,
            missing: c.missing(),
            bad_answers: c.bad_answers,
            fri_state: session.state() as u64,
            fri_quality: session.quality() as u64,
            limit_stops: c.limit_stops,
            control_mode: session.control_mode() as u64,
            mode_refusals: session.mode_refusals(),
            sim_faults: totals.sim_faults,
            netft_records,
            netft_requests,
            netft_bad_requests,
            overruns: totals.overruns,
            drops_to_monitor: totals.drops_to_monitor,
        };
        heartbeat.maybe_send(process_state::RUNNING, c.measurements, counters)?;

        // A controller that never stalls keeps its period: after robot-sim's own overrun
        // its clock re-phases, the next measurement going out a full period after the late
        // one, instead of early (or as a burst of catch-up ones), so the remote never gets
        // a cycle much shorter than the period. Otherwise the clock stays on its ticks.
        due = if overran {
            send_ns + period_ns
        } else {
            due + period_ns
        };
    }
    let c = robot.session().counters();
    println!(
        "{name}: stopped after {} measurements: {} answered in time, {} late, {} missing, {} \
         bad, {} overruns, {} drops to monitor mode",
        c.measurements,
        c.answers_ok,
        c.late,
        c.missing(),
        c.bad_answers,
        totals.overruns,
        totals.drops_to_monitor
    );
    if let Some(ft) = &netft {
        println!(
            "{name}: Net F/T: {} records sent ({} not sent), {} requests served, {} refused",
            ft.records, ft.unsent, ft.requests, ft.refused
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT_FILE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/robot-sim/default.toml"
    );

    #[test]
    fn shipped_default_file_equals_built_in_defaults() {
        let c = Config::load(Some(&PathBuf::from(DEFAULT_FILE))).unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.thresholds().unwrap(), QualityThresholds::default());
    }

    #[test]
    fn bad_values_name_the_key() {
        let dir = std::env::temp_dir().join(format!("robot-sim-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cases = [
            ("period_s = 0.0\n", "period_s"),
            (
                "initial_q = [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
                "initial_q[1]",
            ),
            ("[quality]\nmin_command_quality = \"great\"\n", "quality"),
            ("[quality]\nwindow = 0\n", "quality"),
            ("perod_s = 0.001\n", "perod_s"),
            ("[netft]\naddress = \"192.168.1.2\"\n", "netft.address"),
            ("[netft]\naddress = \"0.0.0.0\"\n", "netft.address"),
            (
                "[netft]\ncounts_per_force = 0.0\n",
                "netft.counts_per_force",
            ),
            ("[netft]\nnoise_force = -1.0\n", "netft.noise_force"),
            (
                "[netft]\nbias_torque = [0.0, 1e9, 0.0]\n",
                "netft.bias_torque",
            ),
            ("[netft]\nport = 70000\n", "netft.port"),
        ];
        for (i, (text, key)) in cases.iter().enumerate() {
            let path = dir.join(format!("{i}.toml"));
            std::fs::write(&path, text).unwrap();
            let e = Config::load(Some(&path)).unwrap_err();
            assert_eq!(e.key, *key, "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
