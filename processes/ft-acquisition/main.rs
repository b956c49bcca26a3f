//! ft-acquisition: the wrist force/torque sensor at 200 Hz on sensors/ft, by the sensing
//! processes' shared driver (processes/common/src/acquisition.rs); its heartbeat counters are
//! ipc_types::FtCounters. Sources (`--source`):
//! - `netft`: an ATI Net F/T over RDT on UDP (teleimp_netft), or robot-sim's simulated one
//!   on loopback: the mean of the records that arrived in each period (netft.rs);
//! - `sim`: the simulated operator's (`--seed`) hand force, in step with emg-acquisition's
//!   EMG through the graph's epoch (teleimp_sim::operator::HandForce);
//! - `replay`: a CSV file of the layout teleimp_replay::FT or the sensors/ft channel of an
//!   MCAP recording (`.mcap`), resampled to 200 Hz linearly (teleimp_replay::ft).

mod netft;

use ipc_types::services::{ServiceSpec, FT};
use ipc_types::{FtCounters, Wrench};
use netft::{Netft, NetftArgs};
use teleimp_nodes::acquisition::{
    Acquisition, ClockPaced, ClockStart, Next, NoDevice, Opened, Paced, Source, SourceStats,
    Sources, Stream,
};
use teleimp_replay::{ft, Cursor};
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::Context;
use teleimp_sim::operator::HandForce;

/// The readings' source.
enum Ft {
    Sim(Box<HandForce>),
    Replay(Cursor<6>),
    /// The sensor's flags, and its client once the graph is joined.
    Netft(NetftArgs, Option<Box<Netft>>),
}

impl ClockPaced for Ft {
    type Sample = Wrench;

    fn start(&mut self, ctx: &Context) -> Result<(), Error> {
        if let Ft::Netft(args, client @ None) = self {
            *client = Some(Box::new(Netft::open(args, &ctx.name)?));
        }
        Ok(())
    }

    fn clock_start(&self) -> ClockStart {
        match self {
            Ft::Sim(_) => ClockStart::GraphEpoch,
            Ft::Replay(_) => ClockStart::Now,
            Ft::Netft(..) => ClockStart::NextPeriod,
        }
    }

    fn wait_until(&mut self, due_ns: u64) -> Result<(), Error> {
        match self {
            Ft::Netft(_, Some(n)) => n.wait_until(due_ns)?,
            _ => ipc_types::clock::sleep_until_ns(due_ns),
        }
        Ok(())
    }

    fn sample(&mut self, t: f64, _: u64) -> Next<Wrench> {
        let (ft, origin_ns, gap) = match self {
            Ft::Sim(hand) => (hand.at(t), None, false),
            Ft::Replay(cursor) => match cursor.sample(t) {
                Some((ft, gap)) => (ft, None, gap),
                None => return Next::End,
            },
            Ft::Netft(_, n) => match n.as_mut().and_then(|n| n.take()) {
                Some((ft, newest_ns)) => (ft, Some(newest_ns), false),
                None => return Next::Stale,
            },
        };
        Next::Sample {
            value: ft::wrench_of(ft),
            origin_ns,
            gap,
        }
    }

    fn rewind(&mut self) {
        if let Ft::Replay(cursor) = self {
            cursor.rewind();
        }
    }

    fn stats(&self) -> SourceStats {
        match self {
            Ft::Netft(_, Some(n)) => n.stats(),
            _ => SourceStats::default(),
        }
    }
}

/// The wrist's force/torque readings at 200 Hz.
struct FtStream;

impl Stream for FtStream {
    const NAME: &'static str = "ft-acquisition";
    const SERVICE: &'static ServiceSpec = &FT;
    type Sample = Wrench;
    type Counters = FtCounters;
    type Args = Sources<NetftArgs>;
    type Clock = Ft;
    type Device = NoDevice<Wrench>;

    fn open(args: Sources<NetftArgs>) -> Result<Opened<Ft, NoDevice<Wrench>>, Error> {
        let (source, describe) = match args.source {
            Source::Sim => (
                Ft::Sim(Box::new(HandForce::new(args.seed))),
                format!("simulated operator's hand force (seed {})", args.seed),
            ),
            Source::Replay => {
                let table = ft::open(args.replay.file()?)?;
                let describe = format!("replaying {}", table.summary());
                (Ft::Replay(Cursor::new(table)), describe)
            }
            Source::Device => Netft::check(&args.device)
                .map(|()| (Ft::Netft(args.device, None), "Net F/T client".into()))?,
        };
        Ok(Opened::new(Paced::Clock(source), describe, &args.replay))
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Acquisition<FtStream>>(
        "ft-acquisition: force/torque of the wrist sensor at 200 Hz on sensors/ft",
    )
}
