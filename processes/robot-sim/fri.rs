//! robot-sim's FRI side: the cycle clock, the UDP socket to the remote, and trace/robot.
//!
//! Each cycle's measurement goes out at its tick and its answer is awaited until the next
//! tick, in the socket: read then, it is judged by its arrival in the kernel against one
//! period from the moment the measurement was actually sent (a sub-millisecond ppoll waits
//! out the rest of that window if the answer is not there yet). robot-sim's own late
//! wake-ups are its overruns, not the remote's late answers (teleimp_sim::kuka::CycleClock).

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::time::Duration;

use ipc_types::services::TRACE_ROBOT;
use ipc_types::{monotonic_ns, robot_trace_flags as tf, RobotSimCounters, RobotTrace};
use teleimp_fri::robot::Transition;
use teleimp_fri::{Measurement, MSR_SIZE};
use teleimp_runtime::log_limit::{held_back, LogLimit};
use teleimp_runtime::node::Error;
use teleimp_runtime::{udp, Context, Publisher};
use teleimp_sim::config::RobotSimConfig;
use teleimp_sim::kuka::{CycleClock, CycleEnd, Event, Kuka};
use teleimp_sim::PegInHole;

use crate::netft::NetftEndpoint;

/// The FRI link of the simulated controller.
pub struct Fri {
    name: String,
    socket: UdpSocket,
    remote: SocketAddr,
    traces: Publisher<RobotTrace>,
    msr: Measurement,
    tx: [u8; MSR_SIZE],
    rx: [u8; 2048],
    clock: CycleClock,
    started_ns: u64,
    woke_ns: u64,
    /// The trace of the cycle whose measurement went out and whose answer is awaited.
    open: Option<RobotTrace>,
    /// Datagrams from anyone but the remote, ignored, so far.
    foreign: u64,
    foreign_log: LogLimit,
    /// Whether the drives were powered at the last cycle's end (for the log).
    powered: bool,
}

impl Fri {
    /// Binds the socket; [`Fri::start`] starts the clock.
    pub fn open(ctx: &Context, cfg: &RobotSimConfig) -> Result<Self, Error> {
        let socket = UdpSocket::bind(cfg.bind)?;
        socket.set_nonblocking(true)?;
        udp::enable_rx_timestamps(&socket)?;
        println!(
            "{}: FRI measurements every {:.1} ms from {} to {}",
            ctx.name,
            cfg.period_s * 1e3,
            socket.local_addr()?,
            cfg.remote
        );
        Ok(Self {
            name: ctx.name.clone(),
            socket,
            remote: cfg.remote,
            traces: ctx.publisher(&TRACE_ROBOT)?,
            msr: Measurement {
                desired_msr_sample_time: cfg.period_s as f32,
                desired_cmd_sample_time: cfg.period_s as f32,
                power: 0x7f,
                ..Default::default()
            },
            tx: [0; MSR_SIZE],
            rx: [0; 2048],
            clock: CycleClock::new(0, cfg.period_ns()),
            started_ns: 0,
            woke_ns: 0,
            open: None,
            foreign: 0,
            foreign_log: LogLimit::new(1),
            powered: true,
        })
    }

    /// Starts the clock: the first measurement is due one period from now.
    pub fn start(&mut self) {
        self.started_ns = monotonic_ns();
        self.clock = CycleClock::new(self.started_ns, self.clock.period_ns());
    }

    /// The heartbeat's counters of the robot, this link and the wrist sensor.
    pub fn counters(
        &self,
        robot: &Kuka<PegInHole>,
        ft: Option<&NetftEndpoint>,
    ) -> RobotSimCounters {
        let (session, totals) = (robot.session(), robot.totals());
        let c = session.counters();
        RobotSimCounters {
            measurements: c.measurements,
            answers_ok: c.answers_ok,
            late: c.late,
            missing: c.missing(),
            bad_answers: c.bad_answers,
            fri_state: session.state() as u64,
            fri_quality: session.quality() as u64,
            limit_stops: c.limit_stops,
            control_mode: session.control_mode() as u64,
            mode_refusals: robot.program().refusals(),
            sim_faults: totals.sim_faults,
            netft_records: ft.map_or(0, |ft| ft.records),
            netft_requests: ft.map_or(0, |ft| ft.requests),
            netft_bad_requests: ft.map_or(0, |ft| ft.refused),
            overruns: self.clock.overruns(),
            drops_to_monitor: totals.drops_to_monitor,
            fri_foreign: self.foreign,
            netft_foreign: ft.map_or(0, |ft| ft.foreign),
            drives_off_cycles: totals.drives_off_cycles,
            unmirrored_while_off: totals.unmirrored_while_off,
            power_returns: totals.power_returns,
            power_return_step_micro: totals.power_return_step_micro,
            fri_held: robot.program().held() as u64,
        }
    }

    /// Sleeps until the next measurement is due, or at most `max`: true if it is due.
    pub fn wait(&mut self, max: Duration) -> bool {
        let due = self.clock.due_ns();
        ipc_types::clock::sleep_until_ns(due.min(monotonic_ns() + max.as_nanos() as u64));
        self.woke_ns = monotonic_ns();
        self.woke_ns >= due
    }

    /// Reads the answers to the open cycle until one came in time or its window closed,
    /// and closes it (the robot steps): its trace and how it ended, None before the first.
    pub fn close(
        &mut self,
        robot: &mut Kuka<PegInHole>,
    ) -> Result<Option<(RobotTrace, CycleEnd)>, Error> {
        let Some(mut trace) = self.open.take() else {
            return Ok(None);
        };
        let window_end = trace.send_ns + self.clock.period_ns();
        loop {
            // Every datagram that arrived is read (a burst cannot hide the answer); one
            // from anyone but the remote is dropped unread.
            while let Some(r) = udp::next_pending(&self.socket, &mut self.rx)? {
                if r.from != self.remote {
                    self.foreign += 1;
                    if let Some(n) = self.foreign_log.allow(r.read_ns) {
                        eprintln!(
                            "{}: ignored a datagram from {}, not the remote {}{}",
                            self.name,
                            r.from,
                            self.remote,
                            held_back(n)
                        );
                    }
                    continue;
                }
                let was_answered = robot.session().answered();
                let in_window = r.kernel_ns <= window_end;
                on_datagram(&self.name, robot, &self.rx[..r.len], in_window);
                if !was_answered && robot.session().answered() {
                    trace.answer_ns = r.kernel_ns;
                    trace.round_trip_ns = r.kernel_ns.saturating_sub(trace.send_ns);
                }
            }
            let now = monotonic_ns();
            if robot.session().answered() || now >= window_end {
                break;
            }
            let left = Duration::from_nanos(window_end - now);
            teleimp_runtime::wait_readable(self.socket.as_fd(), left)?;
        }
        let end = robot.end_cycle();
        self.log(robot, &end);
        Ok(Some((trace, end)))
    }

    /// Publishes the trace of a closed cycle, with what happened and the totals after it.
    pub fn publish(
        &self,
        trace: RobotTrace,
        end: &CycleEnd,
        robot: &Kuka<PegInHole>,
    ) -> Result<(), Error> {
        let entered = end.transition == Transition::EnteredCommand;
        let flags = [
            (entered, tf::ENTERED_COMMAND),
            (end.dropped_to_monitor, tf::DROPPED_TO_MONITOR),
            (end.quality_changed, tf::QUALITY_CHANGED),
            (end.answered, tf::ANSWERED),
            (!end.answered, tf::MISSED),
        ];
        let flags = flags
            .iter()
            .filter(|(on, _)| *on)
            .fold(trace.flags, |all, (_, bit)| all | bit);
        let (session, totals) = (robot.session(), robot.totals());
        let c = session.counters();
        let mut trace = RobotTrace {
            flags,
            fri_state: session.state() as u64,
            fri_quality: session.quality() as u64,
            cycles: c.measurements,
            late: c.late,
            missing: c.missing(),
            overruns: self.clock.overruns(),
            drops_to_monitor: totals.drops_to_monitor,
            quality_changes: totals.quality_changes,
            joint_stiffness: robot.joint_stiffness(),
            ..trace
        };
        trace.header.stamp_ns = trace.send_ns;
        trace.header.origin_ns = trace.send_ns;
        Ok(self.traces.publish_quiet(trace)?)
    }

    /// Opens the next cycle: its measurement goes out, the clock moves on.
    pub fn send(&mut self, robot: &mut Kuka<PegInHole>) {
        let timestamp = (monotonic_ns() - self.started_ns) as f64 * 1e-9;
        robot.begin_cycle(&mut self.msr, timestamp);
        self.msr.encode(&mut self.tx);
        if let Err(e) = self.socket.send_to(&self.tx, self.remote) {
            eprintln!("{}: cannot send the measurement: {e}", self.name);
        }
        let (due_ns, send_ns) = (self.clock.due_ns(), monotonic_ns());
        let overran = self.clock.sent(self.woke_ns, send_ns);
        self.open = Some(RobotTrace {
            fri_seq: self.msr.header.send_seq as u64,
            power: self.msr.power as u64,
            due_ns,
            send_ns,
            flags: if overran { tf::OVERRUN } else { 0 },
            ..Default::default()
        });
    }

    /// Says what the end of a cycle changed.
    fn log(&mut self, robot: &Kuka<PegInHole>, end: &CycleEnd) {
        if robot.powered() != self.powered {
            self.powered = robot.powered();
            let how = if self.powered {
                "powered again"
            } else {
                "off (the brakes hold the arm)"
            };
            println!("{}: drives {how}", self.name);
        }
        let (name, session) = (&self.name, robot.session());
        let c = session.counters();
        match end.transition {
            Transition::EnteredCommand => println!(
                "{name}: command mode, {:?} control (quality {:?})",
                session.control_mode(),
                session.quality()
            ),
            Transition::DroppedToMonitor(quality) => println!(
                "{name}: quality {quality:?}, robot stopped, monitor mode ({} missing, {} late \
                 answers so far)",
                c.missing(),
                c.late
            ),
            Transition::None => {}
        }
        if end.fault {
            eprintln!("{name}: the simulation became non-finite: state reset, robot stopped");
        }
    }
}

/// Hands a datagram to the robot and says what it did.
fn on_datagram(name: &str, robot: &mut Kuka<PegInHole>, bytes: &[u8], in_window: bool) {
    match robot.on_datagram_at(bytes, in_window) {
        Event::ModeChanged(mode) => println!("{name}: control mode {mode:?}"),
        Event::ModeRefused(code) => println!(
            "{name}: the KRL program refused the mode request {code}: a mode changes only in \
             monitor mode (1 position, 2 Cartesian impedance, 3 joint impedance)"
        ),
        Event::Held(true) => println!("{name}: the remote holds the KRL program in monitor mode"),
        Event::Held(false) => println!("{name}: the remote lets the KRL program start again"),
        Event::Ending => println!("{name}: the remote asks for a clean stop: friStop, friClose"),
        Event::Stopped(why) => println!("{name}: {why}: robot stopped, monitor mode"),
        Event::Invalid(e) if robot.session().counters().bad_answers <= 5 => {
            eprintln!("{name}: ignored answer: {e}")
        }
        _ => {}
    }
}
