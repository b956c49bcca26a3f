//! `teleimp latency`: what the robot loop does to the robot, over one window.
//!
//! - The loop's hops from the stamps carried in trace/loop (and the solvers' targets):
//!   robot -> bridge woken -> targets read -> answer ready -> sent, and the solver chain of
//!   those targets (previous state published -> each solver woken -> computed); or, with
//!   the bridge's `targets = "this-tick"`, robot -> bridge woken -> state published -> each
//!   solver woken -> computed -> read by the bridge -> answer ready -> sent.
//! - robot-sim's own view from trace/robot: the answer round trip by kernel stamps, late and
//!   missing answers, its own overruns, quality changes and drops to monitor mode with their
//!   times.
//! - With `--baseline`, a plain iceoryx2 publish + notify -> WaitSet ping-pong between two
//!   helper processes (`teleimp ping-pong`) at 1 kHz in the same window, at the bridge's
//!   scheduling policy, and the loop's ratio to it.
//!
//! All readers poll (every 10 ms, the queues hold a second): measuring wakes nobody at 1 kHz.

use std::io::Write;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use clap::Args;
use iceoryx2::prelude::CallbackProgression;
use ipc_types::services::{
    HEARTBEAT, LINK_ARRIVALS, SOLVER_CMS_CDS, SOLVER_MIN_EFFORT, TRACE_LOOP, TRACE_ROBOT,
};
use ipc_types::{monotonic_ns, Heartbeat, JointTarget, LinkArrival, LoopTrace, RobotTrace};
use teleimp_latency::{summarize, Report, Stats, Window};
use teleimp_runtime::{shutdown, Context};

#[derive(Args, Debug, Clone)]
pub struct LatencyArgs {
    /// Length of the measurement window, s.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also run the raw iceoryx2 ping-pong baseline in the same window.
    #[arg(long)]
    pub baseline: bool,
}

pub fn latency(prefix: &str, args: &LatencyArgs) -> Result<(), Box<dyn std::error::Error>> {
    let (window, baseline) = crate::with_node("latency", prefix, |ctx| collect(ctx, prefix, args))?;
    if window.loops.is_empty() {
        return Err(format!(
            "no trace/loop sample of graph '{prefix}' in {} s: is fri-bridge running and a \
             robot sending?",
            args.seconds
        )
        .into());
    }
    let report = summarize(&window, baseline);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

fn collect(
    ctx: &Context,
    prefix: &str,
    args: &LatencyArgs,
) -> Result<(Window, Option<Stats>), Box<dyn std::error::Error>> {
    let loops = ctx.polled::<LoopTrace>(&TRACE_LOOP)?;
    let robot = ctx.polled::<RobotTrace>(&TRACE_ROBOT)?;
    let targets = [
        ctx.polled::<JointTarget>(&SOLVER_MIN_EFFORT)?,
        ctx.polled::<JointTarget>(&SOLVER_CMS_CDS)?,
    ];
    let heartbeats = ctx.polled::<Heartbeat>(&HEARTBEAT)?;
    let arrivals = ctx.polled::<LinkArrival>(&LINK_ARRIVALS)?;
    let waitset = ctx.waitset()?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(10))
        .map_err(|e| format!("cannot attach an interval to the WaitSet: {e:?}"))?;

    let mut w = Window {
        start_ns: monotonic_ns(),
        ..Default::default()
    };
    let mut helpers = if args.baseline {
        // The bridge's scheduling, so the baseline runs as the loop does.
        let mut bridge = None;
        let until = monotonic_ns() + 500_000_000;
        while bridge.is_none() && monotonic_ns() < until {
            std::thread::sleep(Duration::from_millis(20));
            heartbeats.receive_all(|h| {
                if h.name() == "fri-bridge" {
                    bridge = Some(h.pid);
                }
            })?;
        }
        Some(Baseline::start(prefix, args.seconds, bridge)?)
    } else {
        None
    };
    let end_ns = w.start_ns + (args.seconds * 1e9) as u64;
    let mut next_progress = w.start_ns + 1_000_000_000;
    if !args.json {
        eprint!("measuring the robot loop for {} s ", args.seconds);
    }
    let mut failure: Option<Box<dyn std::error::Error>> = None;
    let drain = |w: &mut Window| -> Result<(), teleimp_runtime::IceoryxError> {
        let start = w.start_ns;
        loops.receive_all(|t| {
            if t.recv_ns >= start {
                w.loops.push(*t)
            }
        })?;
        robot.receive_all(|t| {
            if t.send_ns >= start {
                w.robot.push(*t)
            } else {
                w.robot_before = Some(*t)
            }
        })?;
        for (sub, v) in targets.iter().zip(w.targets.iter_mut()) {
            sub.receive_all(|t| {
                if t.header.stamp_ns >= start {
                    v.push(*t)
                }
            })?;
        }
        arrivals.receive_all(|a| {
            if a.header.stamp_ns >= start {
                w.arrivals.push(*a)
            }
        })?;
        heartbeats.receive_all(|h| {
            if h.name() == "robot-sim" {
                w.sim_heartbeats
                    .entry(h.pid)
                    .and_modify(|e| e.1 = *h)
                    .or_insert((*h, *h));
            }
        })?;
        Ok(())
    };
    while monotonic_ns() < end_ns && !shutdown::requested() {
        waitset
            .wait_and_process_once(|_| CallbackProgression::Continue)
            .map_err(|e| format!("WaitSet failed: {e:?}"))?;
        if let Err(e) = drain(&mut w) {
            failure = Some(e.into());
            break;
        }
        if !args.json && monotonic_ns() >= next_progress {
            next_progress += 1_000_000_000;
            eprint!(".");
            let _ = std::io::stderr().flush();
        }
    }
    if !args.json {
        eprintln!();
    }
    let baseline = match helpers.as_mut() {
        Some(h) => Some(h.finish()?),
        None => None,
    };
    match failure {
        Some(e) => Err(e),
        None => Ok((w, baseline)),
    }
}

fn print_report(r: &Report) {
    let d = &r.control_delay;
    let what = match r.targets.as_str() {
        "previous-tick" => "previous-tick targets: one period plus the answer",
        "this-tick" => "this-tick targets: the answer itself",
        _ => "targets of both kinds",
    };
    println!(
        "control delay, a measurement's arrival -> the command computed from it sent ({what}):\n  \
         p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us over {} commands",
        d.p50_us, d.p99_us, d.p99_9_us, d.max_us, d.n
    );
    println!(
        "robot loop over {:.1} s: {} ticks ({:.0} Hz), all times in us",
        r.seconds,
        r.ticks,
        r.ticks.saturating_sub(1) as f64 / r.seconds.max(1e-9)
    );
    println!(
        "  {:<42} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "hop", "p50", "p99", "p99.9", "max", "ticks"
    );
    let row = |name: &str, s: &Stats| {
        println!(
            "  {:<42} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8}",
            name, s.p50_us, s.p99_us, s.p99_9_us, s.max_us, s.n
        )
    };
    for (name, s) in &r.hops {
        row(&name[3..], s);
    }
    for (name, s) in &r.solver_compute {
        row(&format!("{name} compute (JointTarget.compute_ns)"), s);
    }
    println!(
        "deadline misses (a solver's target not in time for the answer): {} of {} ticks; stale \
         measurements skipped: {}; trace samples lost: {}",
        r.deadline_misses, r.ticks, r.stale_skipped, r.trace_samples_lost
    );
    match &r.robot {
        Some(v) => {
            println!("robot-sim (its own view, trace/robot): {} cycles", v.cycles);
            row("answer round trip (kernel stamps)", &v.round_trip);
            println!(
                "  late answers {}, missing answers {}, robot-sim overruns {} (its own host \
                 stalling, not charged to the remote)",
                v.late, v.missing, v.overruns
            );
            let times: Vec<String> = v
                .drop_times_s
                .iter()
                .map(|t| format!("+{t:.3} s"))
                .collect();
            println!(
                "  quality changes {}, drops to monitor mode {}{}",
                v.quality_changes,
                v.drops_to_monitor,
                if times.is_empty() {
                    String::new()
                } else {
                    format!(" at {}", times.join(", "))
                }
            );
        }
        None => println!(
            "robot: no trace/robot (a real robot?): late {}, missing {} from robot-sim \
             heartbeats if any",
            r.late, r.missing
        ),
    }
    for (name, v) in r.link.iter().flatten() {
        println!(
            "link: {name} from the other site: {} samples ({} before the clocks were              synchronised); clock round trip {:.0} us, offset {:+.0} us",
            v.samples, v.unsynchronised, v.round_trip_us, v.offset_us
        );
        row("  published there -> arrived here", &v.transit);
        row(
            "  its origin there -> next command sent here",
            &v.origin_to_command,
        );
    }
    if let Some(b) = &r.baseline {
        row("baseline: iceoryx2 ping-pong round trip", b);
        if let (Some(a), Some(c)) = (r.ratio_p50, r.ratio_p99_9) {
            println!("  loop / baseline: p50 x{a:.2}, p99.9 x{c:.2}");
        }
    }
}

/// The two helper processes of `--baseline`, in a private iceoryx2 domain that is
/// released when they have ended.
struct Baseline {
    ping: Child,
    pong: Child,
    private: String,
}

impl Baseline {
    fn start(prefix: &str, seconds: f64, bridge: Option<u64>) -> Result<Self, String> {
        let own = format!(
            "{}bl{}",
            if prefix.is_empty() { "" } else { "-" },
            std::process::id()
        );
        let private = format!("{}{own}", &prefix[..prefix.len().min(32 - own.len())]);
        let exe = crate::sibling("ping-pong").map_err(|e| e.to_string())?;
        let priority = bridge.and_then(fifo_priority);
        let spawn = |role: &str, extra: f64| {
            let mut c = Command::new(&exe);
            c.args(["--role", role, "--prefix", &private])
                .arg("--seconds")
                .arg(format!("{}", seconds + extra))
                .stdin(Stdio::null())
                .stdout(Stdio::piped());
            if let Some(p) = priority {
                c.arg("--rt-priority").arg(p.to_string());
            }
            c.spawn()
                .map_err(|e| format!("cannot start {}: {e}", exe.display()))
        };
        let pong = spawn("pong", 1.0)?;
        std::thread::sleep(Duration::from_millis(100));
        let ping = spawn("ping", 0.0)?;
        Ok(Self {
            ping,
            pong,
            private,
        })
    }

    fn finish(&mut self) -> Result<Stats, Box<dyn std::error::Error>> {
        let mut out = String::new();
        if let Some(mut o) = self.ping.stdout.take() {
            std::io::Read::read_to_string(&mut o, &mut out)?;
        }
        let status = self.ping.wait()?;
        // SIGTERM: pong ends its node cleanly (SIGKILL would leave it for cleanup).
        // SAFETY: kill(2) on our own unreaped child.
        unsafe { libc::kill(self.pong.id() as libc::pid_t, libc::SIGTERM) };
        let _ = self.pong.wait();
        if !status.success() {
            return Err(format!("the baseline's ping helper failed ({status})").into());
        }
        Ok(teleimp_latency::baseline::Report::parse(&out)?.round_trip)
    }
}

impl Drop for Baseline {
    fn drop(&mut self) {
        for c in [&mut self.ping, &mut self.pong] {
            let _ = c.kill();
            let _ = c.wait();
        }
        if let Ok(config) = teleimp_runtime::iceoryx_config(&self.private) {
            if let Err(e) = teleimp_runtime::release_domain(&config) {
                eprintln!("teleimp latency: the baseline's iceoryx2 domain: {e}");
            }
        }
    }
}

/// SCHED_FIFO priority of `pid`, if it runs under SCHED_FIFO.
fn fifo_priority(pid: u64) -> Option<i32> {
    let pid = pid as libc::pid_t;
    // SAFETY: plain syscalls on another process, reading into a struct we own.
    unsafe {
        if libc::sched_getscheduler(pid) != libc::SCHED_FIFO {
            return None;
        }
        let mut p = libc::sched_param { sched_priority: 0 };
        (libc::sched_getparam(pid, &mut p) == 0).then_some(p.sched_priority)
    }
}
