//! ft-acquisition: the wrist force/torque sensor at 200 Hz on sensors/ft, on its own
//! absolute-time clock (teleimp_runtime::clock).
//!
//! Sources (`--source`) sit behind one small trait, [`Source`]: "wait until this period's
//! sample is due, then give me the sample at stream time t":
//! - `netft`: an ATI Net F/T over RDT on UDP (teleimp_netft), or robot-sim's simulated one
//!   on loopback. It asks for high-speed real-time streaming (0x0002, unlimited), waits on
//!   the socket with ppoll until the period's deadline (never spinning), and publishes the
//!   mean of the records that arrived in the period. The mean, not the latest record: the
//!   sensor streams faster than 200 Hz (1 kHz from robot-sim, up to 7 kHz from a Net F/T),
//!   and the mean uses every record, lowers the white noise by sqrt(n) and does not alias
//!   it, for half a period of delay (2.5 ms). origin_ns is the arrival time of the newest
//!   record in the mean. A period without a new record publishes nothing and is counted
//!   (STALE); no record for 100 ms (robot-sim restarted, a cable pulled) re-sends the start
//!   request; on shutdown the stream is stopped (0x0000).
//! - `sim`: the simulated operator's (teleimp_sim::operator, `--seed`) bias-free hand force
//!   in the scripted task, F = T_F a(t) of eq. 1 plus the sensor noise of a calibration
//!   session, torque noise only; in step with emg-acquisition through the graph's epoch, so
//!   the force and the EMG of one run belong together (a calibration recording).
//! - `replay`: a CSV file of the layout teleimp_replay::FT (`time_s,fx,fy,fz,tx,ty,tz`) or
//!   the sensors/ft channel of an MCAP recording (`.mcap`), resampled to 200 Hz by linear
//!   interpolation.
//!
//! Sequence gaps, reordered records, malformed datagrams and datagrams from another
//! address, late and skipped periods and interpolation across missing rows are counted in
//! the heartbeat (ipc_types::FtCounters), the first of each kind also printed.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};

use clap::{Args as ClapArgs, Parser, ValueEnum};
use ipc_types::services::FT;
use ipc_types::{monotonic_ns, process_state, FtCounters, Wrench};
use teleimp_netft::{Client, Command, Ft, Mean, Refusal, Request, Scale};
use teleimp_replay::Cursor;
use teleimp_runtime::clock::{graph_epoch_ns, SampleClock};
use teleimp_runtime::{shutdown, ProcessArgs, ReplayArgs};
use teleimp_sim::operator::{CalibrationSession, Operator, Rng};

/// ft-acquisition: force/torque of the wrist sensor at 200 Hz on sensors/ft.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Where the readings come from.
    #[arg(long, value_enum, default_value_t = SourceKind::Netft)]
    source: SourceKind,
    #[command(flatten)]
    netft: NetftArgs,
    /// sim: seed of the simulated operator (the same as emg-acquisition's).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    replay: ReplayArgs,
}

/// The flags of source `netft`.
#[derive(ClapArgs, Debug)]
struct NetftArgs {
    /// netft: address of the Net F/T's RDT server (robot-sim serves one on 127.0.0.1:49152).
    #[arg(long, default_value = "127.0.0.1:49152")]
    netft_addr: SocketAddr,
    /// netft: allow a --netft-addr that is not a loopback address (a real sensor on the
    /// network).
    #[arg(long)]
    allow_remote: bool,
    /// netft: local UDP port to receive the records on (0: any free port; it is printed).
    #[arg(long, default_value_t = 0)]
    local_port: u16,
    /// netft: the sensor's counts per N (its calibration; robot-sim's netft.counts_per_force).
    #[arg(long, default_value_t = teleimp_netft::DEFAULT_COUNTS_PER_UNIT)]
    counts_per_force: f64,
    /// netft: the sensor's counts per N·m (robot-sim's netft.counts_per_torque).
    #[arg(long, default_value_t = teleimp_netft::DEFAULT_COUNTS_PER_UNIT)]
    counts_per_torque: f64,
    /// netft: send "set software bias" (0x0042) at start: later readings are relative to
    /// the load at that moment. Sent once; a restarted sensor forgets it.
    #[arg(long)]
    bias: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SourceKind {
    /// ATI Net F/T RDT over UDP.
    Netft,
    /// The simulated operator's hand force.
    Sim,
    /// A CSV file (time_s,fx,fy,fz,tx,ty,tz).
    Replay,
}

/// One period's reading.
struct Sample {
    ft: Ft,
    /// When the newest measurement in it arrived (now, for sources without a wire).
    origin_ns: u64,
}

/// What a source has for a period.
enum Next {
    Sample(Sample),
    /// Nothing new arrived in the period.
    Stale,
    /// A replayed file ended.
    End,
}

/// Where the readings come from.
trait Source {
    /// Waits (never spinning) until `due_ns`, when the period's sample is due.
    fn wait_until(&mut self, due_ns: u64) -> std::io::Result<()> {
        ipc_types::clock::sleep_until_ns(due_ns);
        Ok(())
    }
    /// The sample of the period ending now, `t` s of stream time after the start.
    fn sample(&mut self, t: f64) -> Next;
    /// The source's own heartbeat counters (gaps, bad, records, ...).
    fn counters(&self, _counters: &mut FtCounters) {}
    /// Ends the acquisition (stops a stream).
    fn finish(&mut self) {}
    /// Back to the start (a looped replay).
    fn rewind(&mut self) {}
}

/// The simulated operator's hand force.
struct Sim {
    operator: Operator,
    noise: Rng,
}

impl Source for Sim {
    fn sample(&mut self, t: f64) -> Next {
        let (c, f) = Operator::script(t);
        let force = self.operator.model.t_f * self.operator.activations(c, f);
        let n = CalibrationSession::FORCE_NOISE_N;
        let ft = core::array::from_fn(|i| {
            let noise = self.noise.gaussian() * if i < 3 { n } else { n * 0.01 };
            if i < 3 {
                force[i] + noise
            } else {
                noise
            }
        });
        Next::Sample(Sample {
            ft,
            origin_ns: monotonic_ns(),
        })
    }
}

/// A replayed CSV file.
struct Replay {
    cursor: Cursor<6>,
    gaps: u64,
}

impl Source for Replay {
    fn sample(&mut self, t: f64) -> Next {
        match self.cursor.sample(t) {
            Some((ft, gap)) => {
                self.gaps += gap as u64;
                Next::Sample(Sample {
                    ft,
                    origin_ns: monotonic_ns(),
                })
            }
            None => Next::End,
        }
    }

    fn counters(&self, c: &mut FtCounters) {
        c.gaps += self.gaps;
    }

    fn rewind(&mut self) {
        self.cursor.rewind();
    }
}

/// No record for this long: ask for the stream again.
const SILENCE_NS: u64 = 100_000_000;

/// The Net F/T client: one UDP socket, the RDT client state, the mean of the period.
struct Netft {
    name: String,
    socket: UdpSocket,
    client: Client<SocketAddr>,
    mean: Mean,
    newest_ns: u64,
    last_record_ns: u64,
    last_start_ns: u64,
    silent: bool,
    records: u64,
    flagged: u64,
    bad: u64,
    restarts: u64,
    /// First refusal of each kind printed: foreign, malformed, duplicate, out of order;
    /// then a flagged status.
    reported: [bool; 5],
}

impl Netft {
    fn open(args: &NetftArgs, name: &str) -> Result<Self, Box<dyn std::error::Error>> {
        let sensor = args.netft_addr;
        if !sensor.ip().is_loopback() && !args.allow_remote {
            return Err(format!(
                "--netft-addr {sensor} is not a loopback address (add --allow-remote for a sensor on the network)"
            )
            .into());
        }
        let local_ip = match (sensor.ip().is_loopback(), sensor) {
            (true, SocketAddr::V4(_)) => IpAddr::V4(Ipv4Addr::LOCALHOST),
            (true, SocketAddr::V6(_)) => IpAddr::V6(Ipv6Addr::LOCALHOST),
            (false, SocketAddr::V4(_)) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            (false, SocketAddr::V6(_)) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        let local = SocketAddr::new(local_ip, args.local_port);
        let socket = UdpSocket::bind(local).map_err(|e| format!("cannot bind {local}: {e}"))?;
        socket.set_nonblocking(true)?;
        teleimp_runtime::udp::enable_rx_timestamps(&socket)?;
        let scale = Scale::new(args.counts_per_force, args.counts_per_torque)
            .map_err(|e| format!("--counts-per-force / --counts-per-torque: {e}"))?;
        println!(
            "{name}: Net F/T at {sensor} ({} counts/N, {} counts/Nm), records to {}",
            scale.counts_per_force(),
            scale.counts_per_torque(),
            socket.local_addr()?
        );
        let now = monotonic_ns();
        let n = Self {
            name: name.to_string(),
            socket,
            client: Client::new(sensor, scale),
            mean: Mean::default(),
            newest_ns: 0,
            last_record_ns: now,
            last_start_ns: now,
            silent: false,
            records: 0,
            flagged: 0,
            bad: 0,
            restarts: 0,
            reported: [false; 5],
        };
        if args.bias {
            n.send(Command::SetSoftwareBias);
            println!("{name}: software bias requested");
        }
        n.send(Command::StartRealTime);
        Ok(n)
    }

    fn send(&self, command: Command) {
        let bytes = Request::new(command).encode();
        match self.socket.send_to(&bytes, self.client.sensor()) {
            Ok(_) => {}
            // Nobody listening yet: the silence watchdog asks again.
            Err(e) if teleimp_runtime::is_transient(&e) => {}
            Err(e) => eprintln!(
                "{}: cannot send '{}' to {}: {e}",
                self.name,
                command.name(),
                self.client.sensor()
            ),
        }
    }

    /// Re-sends the start request after a silence.
    fn watchdog(&mut self, now: u64) {
        if now.saturating_sub(self.last_record_ns.max(self.last_start_ns)) < SILENCE_NS {
            return;
        }
        if !self.silent {
            println!(
                "{}: no record from {} for {} ms: asking for the stream again",
                self.name,
                self.client.sensor(),
                SILENCE_NS / 1_000_000
            );
            self.silent = true;
        }
        self.client.restart();
        self.send(Command::StartRealTime);
        self.last_start_ns = now;
        self.restarts += 1;
    }

    /// Takes every datagram waiting on the socket.
    fn drain(&mut self) -> std::io::Result<()> {
        let mut rx = [0u8; 2048];
        while let Some(r) = teleimp_runtime::udp::next_pending(&self.socket, &mut rx)? {
            // The record's arrival in the kernel: it waited in the socket until the sample
            // was due.
            let (n, from, now) = (r.len, r.from, r.kernel_ns);
            match self.client.accept(&from, &rx[..n]) {
                Ok(r) => {
                    self.mean.add(&r.ft);
                    self.newest_ns = now;
                    self.last_record_ns = now;
                    self.records += 1;
                    if self.silent {
                        println!("{}: records from {from} again", self.name);
                        self.silent = false;
                    }
                    if r.record.status != 0 {
                        self.flagged += 1;
                        if !std::mem::replace(&mut self.reported[4], true) {
                            println!(
                                "{}: record {} has status 0x{:08x} (such records are used and counted)",
                                self.name, r.record.rdt_sequence, r.record.status
                            );
                        }
                    }
                }
                Err(refusal) => {
                    let kind = match refusal {
                        Refusal::Foreign => 0,
                        Refusal::Malformed(_) => 1,
                        Refusal::Duplicate => 2,
                        Refusal::OutOfOrder => 3,
                    };
                    if kind <= 1 {
                        self.bad += 1;
                    }
                    if !std::mem::replace(&mut self.reported[kind], true) {
                        eprintln!(
                            "{}: refused a {n}-byte datagram from {from}: {refusal} (further ones are counted, not shown)",
                            self.name
                        );
                    }
                }
            }
        }
        Ok(())
    }
}

impl Source for Netft {
    /// Sleeps until the sample is due, then takes the records that arrived meanwhile (the
    /// sensor streams at 1 kHz; waking for each record would cost five wake-ups a sample).
    fn wait_until(&mut self, due_ns: u64) -> std::io::Result<()> {
        ipc_types::clock::sleep_until_ns(due_ns);
        self.drain()?;
        self.watchdog(monotonic_ns());
        Ok(())
    }

    fn sample(&mut self, _t: f64) -> Next {
        match self.mean.take() {
            Some(ft) => Next::Sample(Sample {
                ft,
                origin_ns: self.newest_ns,
            }),
            None => Next::Stale,
        }
    }

    fn counters(&self, c: &mut FtCounters) {
        let s = self.client.stats();
        c.gaps += s.missing;
        c.bad = self.bad;
        c.records = self.records;
        c.reordered = s.duplicates + s.out_of_order;
        c.flagged = self.flagged;
        c.restarts = self.restarts;
    }

    fn finish(&mut self) {
        self.send(Command::Stop);
    }
}

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("ft-acquisition", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    // A bad file is refused before anything starts.
    let replay = match args.source {
        SourceKind::Replay => Some(teleimp_replay::open(
            args.replay.file()?,
            &teleimp_replay::FT,
            &FT,
            |w: &Wrench| {
                let (f, t) = (w.force, w.torque);
                [f[0], f[1], f[2], t[0], t[1], t[2]]
            },
        )?),
        _ => None,
    };
    let (ctx, mut heartbeat) = args.common.start("ft-acquisition")?;
    let publisher = ctx.publisher::<Wrench>(&FT)?;
    let rate_hz = FT.rate_hz as f64;
    let now = monotonic_ns();
    let (mut source, mut clock): (Box<dyn Source>, _) = match (args.source, replay) {
        (SourceKind::Replay, Some(table)) => {
            println!(
                "{}: replaying {} at {rate_hz} Hz",
                ctx.name,
                table.summary()
            );
            let replay = Replay {
                cursor: Cursor::new(table),
                gaps: 0,
            };
            (Box::new(replay), SampleClock::new(rate_hz, now))
        }
        (SourceKind::Sim, _) => {
            println!(
                "{}: simulated operator's hand force (seed {}) at {rate_hz} Hz",
                ctx.name, args.seed
            );
            let sim = Sim {
                operator: Operator::new(args.seed),
                noise: Rng::new(args.seed ^ 0xf7),
            };
            let clock = SampleClock::new(rate_hz, graph_epoch_ns()).starting_at(now);
            (Box::new(sim), clock)
        }
        _ => {
            let netft = Netft::open(&args.netft, &ctx.name)?;
            (
                Box::new(netft),
                SampleClock::new(rate_hz, now).starting_at(now + 1),
            )
        }
    };

    let mut counters = FtCounters::default();
    let mut skipped = 0;
    while !shutdown::requested() {
        source.wait_until(clock.next_due_ns())?;
        let tick = clock.tick_at(monotonic_ns());
        skipped += tick.skipped;
        counters.late += tick.late as u64;
        match source.sample(clock.time_s(tick.index)) {
            Next::Sample(sample) => {
                let mut w = Wrench {
                    force: [sample.ft[0], sample.ft[1], sample.ft[2]],
                    torque: [sample.ft[3], sample.ft[4], sample.ft[5]],
                    ..Default::default()
                };
                w.header.stamp_ns = monotonic_ns();
                w.header.origin_ns = sample.origin_ns;
                publisher.send(w)?;
                counters.samples += 1;
            }
            Next::Stale => counters.stale += 1,
            Next::End if args.replay.repeat => {
                counters.loops += 1;
                source.rewind();
                clock = SampleClock::new(rate_hz, monotonic_ns());
            }
            Next::End => break,
        }
        counters.gaps = skipped;
        source.counters(&mut counters);
        heartbeat.maybe_send(process_state::RUNNING, counters.samples, counters)?;
    }
    source.finish();
    counters.gaps = skipped;
    source.counters(&mut counters);
    heartbeat.send_now(process_state::STOPPING, counters.samples, counters)?;
    println!(
        "{}: stopped after {} samples ({} late, {} stale periods, {} gaps); {} records, {} reordered, {} refused, {} restarts",
        ctx.name,
        counters.samples,
        counters.late,
        counters.stale,
        counters.gaps,
        counters.records,
        counters.reordered,
        counters.bad,
        counters.restarts,
    );
    Ok(())
}
