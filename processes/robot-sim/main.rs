//! robot-sim: a simulated KUKA LWR 4+ controller that speaks FRI v1 over UDP.
//!
//! On its own 1 kHz clock (absolute deadlines, no drift) it sends a measurement to the
//! remote and waits for the answer until the next measurement is due, exactly like the
//! real controller. Answers in time raise FRI quality; when quality is PERFECT long enough
//! the simulated KRL program starts command mode, and poor quality or a limit violation
//! drops it back to monitor mode (teleimp_fri::robot). For now the robot is a joint
//! position servo: it follows jntPos within its velocity limits.

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use ipc_types::{monotonic_ns, process_state, robot_sim_counters as rc};
use serde::Deserialize;
use teleimp_fri::robot::{Answer, QualityThresholds, RobotSession, Transition};
use teleimp_fri::{flags, ControlMode, Measurement, Quality, State, MSR_SIZE};
use teleimp_runtime::{config, shutdown, ProcessArgs};

use ipc_types::limits;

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
    quality: QualityConfig,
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
            remote: "127.0.0.1:49938".parse().unwrap(),
            bind: "127.0.0.1:0".parse().unwrap(),
            period_s: 0.001,
            initial_q: [0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0],
            quality: QualityConfig::default(),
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
        if let Some(i) = (0..7).find(|&i| !limits::within_position(i, c.initial_q[i])) {
            return Err(config::invalid(
                path,
                format!("initial_q[{i}]"),
                "outside the joint's position limits",
            ));
        }
        c.thresholds()
            .and_then(|t| t.validate())
            .map_err(|e| config::invalid(path, "quality", e))?;
        Ok(c)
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

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("robot-sim", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let mut cfg = Config::load(args.config.as_ref())?;
    if let Some(remote) = args.remote {
        cfg.remote = remote;
    }
    let (ctx, mut heartbeat) = args.common.start("robot-sim")?;
    let name = ctx.name.clone();

    let socket = UdpSocket::bind(cfg.bind)?;
    socket.set_nonblocking(true)?;
    let mut session = RobotSession::new(cfg.thresholds()?);
    let period_ns = (cfg.period_s * 1e9).round() as u64;
    println!(
        "{name}: FRI measurements every {:.1} ms from {} to {}",
        cfg.period_s * 1e3,
        socket.local_addr()?,
        cfg.remote
    );

    let mut q = cfg.initial_q;
    // KRL-side commanded position (cmdJntPos) and the FRI target on top of it.
    let mut q_krl = q;
    let mut q_target = q;
    let mut msr = Measurement {
        desired_msr_sample_time: cfg.period_s as f32,
        desired_cmd_sample_time: cfg.period_s as f32,
        power: 0x7f,
        control: ControlMode::Position,
        ..Default::default()
    };
    let mut tx = [0u8; MSR_SIZE];
    let mut rx = [0u8; 2048];
    let started = monotonic_ns();
    let mut deadline = started + period_ns;
    let mut overruns = 0u64;

    while !shutdown::requested() {
        let send_ns = monotonic_ns();
        msr.header.send_seq = session.begin_cycle();
        msr.header.refl_seq = 0;
        msr.timestamp = ((send_ns - started) as f64 * 1e-9) as f32;
        msr.state = session.state();
        msr.quality = session.quality();
        msr.miss_rate = session.miss_rate();
        msr.answer_rate = 1.0 - msr.miss_rate;
        msr.miss_counter = session.counters().misses as u32;
        for i in 0..7 {
            msr.msr_jnt_pos[i] = q[i] as f32;
            msr.cmd_jnt_pos[i] = q_krl[i] as f32;
            msr.cmd_jnt_pos_fri_offset[i] = (q_target[i] - q_krl[i]) as f32;
        }
        msr.encode(&mut tx);
        if let Err(e) = socket.send_to(&tx, cfg.remote) {
            eprintln!("{name}: cannot send the measurement: {e}");
        }

        // Wait for the answer until the next measurement is due.
        loop {
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            if !teleimp_runtime::wait_readable(
                socket.as_fd(),
                Duration::from_nanos(deadline - now),
            )? {
                continue;
            }
            let n = match socket.recv_from(&mut rx) {
                Ok((n, _)) => n,
                Err(e) if teleimp_runtime::is_transient(&e) => continue,
                Err(e) => return Err(e.into()),
            };
            match session.on_datagram(&rx[..n]) {
                Answer::InTime(cmd) if session.state() == State::Command => {
                    let dt = cfg.period_s;
                    let step_ok = (0..7).all(|i| {
                        let p = cmd.jnt_pos[i] as f64;
                        limits::within_position(i, p)
                            && (p - q_target[i]).abs() <= limits::VELOCITY[i] * dt * 1.05
                    });
                    if cmd.cmd_flags & flags::JNTPOS == 0 || !step_ok {
                        session.limit_stop();
                        q_target = q;
                        q_krl = q;
                        println!("{name}: limit violation or missing JNTPOS, robot stopped, monitor mode");
                    } else {
                        q_target = cmd.jnt_pos.map(f64::from);
                    }
                }
                Answer::Invalid(e) if session.counters().bad_answers <= 5 => {
                    eprintln!("{name}: ignored answer: {e}");
                }
                _ => {}
            }
        }

        match session.end_cycle() {
            Transition::EnteredCommand => {
                q_krl = q;
                q_target = q;
                println!("{name}: command mode (quality {:?})", session.quality());
            }
            Transition::DroppedToMonitor(quality) => {
                q_target = q;
                q_krl = q;
                let c = session.counters();
                println!(
                    "{name}: quality {quality:?}, robot stopped, monitor mode ({} missing, {} late answers so far)",
                    c.missing(),
                    c.late
                );
            }
            Transition::None => {}
        }
        if session.state() != State::Command {
            q_target = q;
            q_krl = q;
        }
        // Position servo: follow the target within the velocity limits.
        for i in 0..7 {
            let max_step = limits::VELOCITY[i] * cfg.period_s;
            q[i] += (q_target[i] - q[i]).clamp(-max_step, max_step);
        }

        let c = session.counters();
        let mut counters = [0u64; ipc_types::HEARTBEAT_COUNTERS];
        counters[rc::MEASUREMENTS] = c.measurements;
        counters[rc::ANSWERS_OK] = c.answers_ok;
        counters[rc::LATE] = c.late;
        counters[rc::MISSING] = c.missing();
        counters[rc::BAD_ANSWERS] = c.bad_answers;
        counters[rc::FRI_STATE] = session.state() as u64;
        counters[rc::FRI_QUALITY] = session.quality() as u64;
        counters[rc::LIMIT_STOPS] = c.limit_stops;
        heartbeat.maybe_send(process_state::RUNNING, c.measurements, counters)?;

        deadline += period_ns;
        let now = monotonic_ns();
        if now > deadline + period_ns {
            // The process was not scheduled for more than a cycle: resynchronise instead of
            // sending a burst of catch-up measurements.
            overruns += 1;
            deadline = now + period_ns;
        }
    }
    let c = session.counters();
    println!(
        "{name}: stopped after {} measurements: {} answered in time, {} late, {} missing, {} bad, {} overruns",
        c.measurements, c.answers_ok, c.late, c.missing(), c.bad_answers, overruns
    );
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
