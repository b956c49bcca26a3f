//! mocap-acquisition: the operator's arm (wrist pose, elbow and shoulder markers) at 200 Hz
//! on sensors/mocap, by the sensing processes' shared driver
//! (processes/common/src/acquisition.rs).
//!
//! Sources:
//! - `sim`: the simulated operator's arm (teleimp_sim::arm) in the scenario's peg-in-hole
//!   task, in step with emg-acquisition's script through the graph's epoch;
//! - `replay`: a CSV file of the layout teleimp_replay::MOCAP or the sensors/mocap channel
//!   of an MCAP recording (`.mcap`), resampled to 200 Hz (teleimp_replay::mocap: positions
//!   linearly, the wrist orientation by slerp; between two rows, a marker counts as seen
//!   only when it was seen in both);
//! - `natnet`: OptiTrack Motive over NatNet (unicast), every frame published as it arrives
//!   (natnet.rs); heartbeat counters ipc_types::MocapCounters.

mod natnet;

use std::path::PathBuf;

use std::time::Duration;

use ipc_types::services::{ServiceSpec, MOCAP};
use ipc_types::{MocapCounters, MocapFrame};
use natnet::{Natnet, NatnetArgs};
use teleimp_nodes::acquisition::{
    Acquisition, ClockStart, Next, OpenSource, Opened, SimAndReplay, Source, SourceStats,
};
use teleimp_replay::{mocap, Cursor};
use teleimp_runtime::config;
use teleimp_runtime::node::{self, Error};
use teleimp_runtime::Context;
use teleimp_sim::arm::{ArmConfig, ArmTask, MocapGenerator};
use teleimp_sim::Scenario;

#[derive(Debug, clap::Args)]
struct Args {
    /// Where the frames come from.
    #[arg(long, value_enum, default_value_t = Kind::Sim)]
    source: Kind,
    #[command(flatten)]
    stream: SimAndReplay,
    #[command(flatten)]
    natnet: NatnetArgs,
    /// sim: the scenario (hole depth); the built-in peg-in-hole scenario without it.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// sim: height of the peg's tip above the hole where the robot starts, m (robot-sim's
    /// default start posture: 0.05).
    #[arg(long, default_value_t = 0.05)]
    start_height: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Kind {
    /// The simulated operator's arm.
    Sim,
    /// A CSV file or an MCAP recording (--file).
    Replay,
    /// OptiTrack Motive (NatNet 3.0-4.x, unicast).
    Natnet,
}

/// The frames' source.
enum Mocap {
    Sim(Box<MocapGenerator>),
    Replay(Cursor<14>),
    /// The server's flags, and its client once the graph is joined.
    Natnet(Box<NatnetArgs>, Option<Box<Natnet>>),
}

impl Source for Mocap {
    type Sample = MocapFrame;
    type Counters = MocapCounters;
    const SERVICE: &'static ServiceSpec = &MOCAP;
    const UNIT: &'static str = "frames";

    fn clock_start(&self) -> ClockStart {
        match self {
            Mocap::Sim(_) => ClockStart::GraphEpoch,
            Mocap::Replay(_) => ClockStart::Now,
            Mocap::Natnet(..) => ClockStart::Device,
        }
    }

    fn receive(
        &mut self,
        max: Duration,
        out: &mut Vec<(MocapFrame, Option<u64>)>,
    ) -> Result<(), Error> {
        match self {
            Mocap::Natnet(_, Some(n)) => n.receive(max, out)?,
            _ => std::thread::sleep(max),
        }
        Ok(())
    }

    fn stats(&self) -> SourceStats {
        match self {
            Mocap::Natnet(_, Some(n)) => n.stats(),
            _ => SourceStats::default(),
        }
    }

    fn sample(&mut self, t: f64, _: u64) -> Next<MocapFrame> {
        let (value, gap) = match self {
            Mocap::Sim(g) => {
                let a = g.frame(t);
                (mocap::frame_of(a.wrist_pose, a.elbow, a.shoulder), false)
            }
            Mocap::Replay(cursor) => match mocap::frame_at(cursor, t) {
                Some(f) => f,
                None => return Next::End,
            },
            Mocap::Natnet(..) => return Next::Stale,
        };
        Next::Sample {
            value,
            origin_ns: None,
            gap,
        }
    }

    fn rewind(&mut self) {
        if let Mocap::Replay(cursor) = self {
            cursor.rewind();
        }
    }
}

impl OpenSource for Mocap {
    const NAME: &'static str = "mocap-acquisition";
    type Args = Args;

    fn open(args: Args) -> Result<Opened<Self>, Error> {
        let (source, describe) = match args.source {
            Kind::Sim => {
                let scenario: Scenario = config::load_or_builtin(
                    args.scenario.as_deref(),
                    teleimp_sim::PEG_IN_HOLE_TOML,
                    "configs/scenarios/peg_in_hole.toml",
                )?;
                if !(args.start_height > 0.0 && args.start_height < 0.5) {
                    return Err(format!(
                        "--start-height {} m: must be within 0..0.5",
                        args.start_height
                    )
                    .into());
                }
                let task = ArmTask::for_scenario(&scenario, args.start_height);
                let generator = MocapGenerator::new(args.stream.seed, ArmConfig::default(), task);
                (
                    Mocap::Sim(Box::new(generator)),
                    format!("simulated arm (seed {})", args.stream.seed),
                )
            }
            Kind::Replay => {
                let file = args.stream.replay.file()?;
                let table =
                    teleimp_replay::open(file, &teleimp_replay::MOCAP, &MOCAP, mocap::row_of)?;
                mocap::check_table(&table)?;
                let describe = format!("replaying {}", table.summary());
                (Mocap::Replay(Cursor::new(table)), describe)
            }
            Kind::Natnet => {
                Natnet::check(&args.natnet)?;
                let client = Mocap::Natnet(Box::new(args.natnet), None);
                (client, "NatNet client".into())
            }
        };
        Ok(Opened {
            source,
            describe,
            repeat: args.stream.replay.repeat,
        })
    }

    fn start(&mut self, ctx: &Context) -> Result<(), Error> {
        if let Mocap::Natnet(args, client @ None) = self {
            *client = Some(Box::new(Natnet::open(args, &ctx.name)?));
        }
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Acquisition<Mocap>>(
        "mocap-acquisition: the operator's wrist pose and arm markers at 200 Hz",
    )
}
