//! ft-acquisition: the wrist force/torque sensor at 200 Hz on sensors/ft, by the sensing
//! processes' shared driver (processes/common/acquisition.rs).
//!
//! Sources (`--source`):
//! - `netft`: an ATI Net F/T over RDT on UDP (teleimp_netft), or robot-sim's simulated one
//!   on loopback. It asks for high-speed real-time streaming (0x0002, unlimited), waits on
//!   the socket with ppoll until the period's deadline (never spinning), and publishes the
//!   mean of the records that arrived in the period. The mean, not the latest record: the
//!   sensor streams faster than 200 Hz (1 kHz from robot-sim, up to 7 kHz from a Net F/T),
//!   and the mean uses every record, lowers the white noise by sqrt(n) and does not alias
//!   it, for half a period of delay (2.5 ms). origin_ns is the arrival time of the newest
//!   record in the mean. A period without a new record publishes nothing and is counted
//!   (stale); no record for 100 ms (robot-sim restarted, a cable pulled) re-sends the start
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

// The driver serves all three sensing processes; this one has its own --source (with
// netft) and leaves the simulated-or-replayed flags unused.
#[allow(dead_code)]
#[path = "../common/acquisition.rs"]
mod acquisition;
mod netft;

use acquisition::{Acquisition, ClockStart, Next, OpenSource, Opened, Source, SourceStats};
use clap::ValueEnum;
use ipc_types::services::{ServiceSpec, FT};
use ipc_types::{FtCounters, Wrench};
use netft::{Netft, NetftArgs};
use teleimp_replay::Cursor;
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::{Context, ReplayArgs};
use teleimp_sim::operator::{CalibrationSession, Operator, Rng};

#[derive(Debug, clap::Args)]
struct Args {
    /// Where the readings come from.
    #[arg(long, value_enum, default_value_t = Kind::Netft)]
    source: Kind,
    #[command(flatten)]
    netft: NetftArgs,
    /// sim: seed of the simulated operator (the same as emg-acquisition's).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    replay: ReplayArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Kind {
    /// ATI Net F/T RDT over UDP.
    Netft,
    /// The simulated operator's hand force.
    Sim,
    /// A CSV file (time_s,fx,fy,fz,tx,ty,tz).
    Replay,
}

/// The readings' source.
enum Ft {
    /// The simulated operator's hand force and the sensor's noise.
    Sim(Box<Operator>, Rng),
    Replay(Cursor<6>),
    /// The sensor's flags until the graph is joined, then the client.
    NetftToOpen(NetftArgs),
    Netft(Box<Netft>),
}

fn wrench(ft: [f64; 6]) -> Wrench {
    Wrench {
        force: [ft[0], ft[1], ft[2]],
        torque: [ft[3], ft[4], ft[5]],
        ..Default::default()
    }
}

impl Source for Ft {
    type Sample = Wrench;
    type Counters = FtCounters;
    const SERVICE: &'static ServiceSpec = &FT;

    fn clock_start(&self) -> ClockStart {
        match self {
            Ft::Sim(..) => ClockStart::GraphEpoch,
            Ft::Replay(_) => ClockStart::Now,
            Ft::NetftToOpen(_) | Ft::Netft(_) => ClockStart::NextPeriod,
        }
    }

    fn wait_until(&mut self, due_ns: u64) -> Result<(), Error> {
        match self {
            Ft::Netft(n) => n.wait_until(due_ns)?,
            _ => ipc_types::clock::sleep_until_ns(due_ns),
        }
        Ok(())
    }

    fn sample(&mut self, t: f64, _: u64) -> Next<Wrench> {
        let (ft, origin_ns, gap) = match self {
            Ft::Sim(operator, noise) => {
                let (c, f) = Operator::script(t);
                let force = operator.model.t_f * operator.activations(c, f);
                let n = CalibrationSession::FORCE_NOISE_N;
                let ft = core::array::from_fn(|i| match i < 3 {
                    true => force[i] + noise.gaussian() * n,
                    false => noise.gaussian() * n * 0.01,
                });
                (ft, None, false)
            }
            Ft::Replay(cursor) => match cursor.sample(t) {
                Some((ft, gap)) => (ft, None, gap),
                None => return Next::End,
            },
            Ft::Netft(n) => match n.take() {
                Some((ft, newest_ns)) => (ft, Some(newest_ns), false),
                None => return Next::Stale,
            },
            Ft::NetftToOpen(_) => return Next::Stale,
        };
        Next::Sample {
            value: wrench(ft),
            origin_ns,
            gap,
        }
    }

    fn rewind(&mut self) {
        if let Ft::Replay(cursor) = self {
            cursor.rewind();
        }
    }

    fn finish(&mut self) {
        if let Ft::Netft(n) = self {
            n.send(teleimp_netft::Command::Stop);
        }
    }

    fn stats(&self) -> SourceStats {
        match self {
            Ft::Netft(n) => n.stats(),
            _ => SourceStats::default(),
        }
    }

    fn summary(&self, c: &FtCounters) -> String {
        format!(
            "; {} records, {} reordered, {} refused, {} restarts",
            c.records, c.reordered, c.bad, c.restarts
        )
    }
}

impl OpenSource for Ft {
    const NAME: &'static str = "ft-acquisition";
    type Args = Args;

    fn open(args: Args) -> Result<Opened<Self>, Error> {
        let (source, describe) = match args.source {
            Kind::Sim => (
                Ft::Sim(
                    Box::new(Operator::new(args.seed)),
                    Rng::new(args.seed ^ 0xf7),
                ),
                format!("simulated operator's hand force (seed {})", args.seed),
            ),
            Kind::Replay => {
                let to_row = |w: &Wrench| {
                    let (f, t) = (w.force, w.torque);
                    [f[0], f[1], f[2], t[0], t[1], t[2]]
                };
                let table =
                    teleimp_replay::open(args.replay.file()?, &teleimp_replay::FT, &FT, to_row)?;
                let describe = format!("replaying {}", table.summary());
                (Ft::Replay(Cursor::new(table)), describe)
            }
            Kind::Netft => {
                Netft::check(&args.netft)?;
                (Ft::NetftToOpen(args.netft), "Net F/T client".into())
            }
        };
        Ok(Opened {
            source,
            describe,
            repeat: args.replay.repeat,
        })
    }

    fn start(&mut self, ctx: &Context) -> Result<(), Error> {
        if let Ft::NetftToOpen(args) = self {
            *self = Ft::Netft(Box::new(Netft::open(args, &ctx.name)?));
        }
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Acquisition<Ft>>(
        "ft-acquisition: force/torque of the wrist sensor at 200 Hz on sensors/ft",
    )
}
