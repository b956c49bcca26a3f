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

use ipc_types::services::{ServiceSpec, MOCAP};
use ipc_types::{MocapCounters, MocapFrame};
use natnet::{NatnetArgs, NatnetSource};
use teleimp_nodes::acquisition::{
    self, Acquisition, Opened, Paced, SimAndReplay, SimOrReplay, Stream,
};
use teleimp_replay::{mocap, Cursor};
use teleimp_runtime::config;
use teleimp_runtime::node::{self, Error};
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

/// The simulated operator's arm.
struct Simulated(Box<MocapGenerator>);

impl acquisition::Simulated for Simulated {
    type Sample = MocapFrame;
    fn at(&mut self, t: f64) -> MocapFrame {
        let a = self.0.frame(t);
        mocap::frame_of(a.wrist_pose, a.elbow, a.shoulder)
    }
}

/// A recorded stream, the wrist's orientation by slerp.
struct Replayed(Cursor<14>);

impl acquisition::Replayed for Replayed {
    type Sample = MocapFrame;
    fn at(&mut self, t: f64) -> Option<(MocapFrame, bool)> {
        mocap::frame_at(&mut self.0, t)
    }
    fn rewind(&mut self) {
        self.0.rewind();
    }
}

struct Mocap;

impl Stream for Mocap {
    const NAME: &'static str = "mocap-acquisition";
    const SERVICE: &'static ServiceSpec = &MOCAP;
    const UNIT: &'static str = "frames";
    type Sample = MocapFrame;
    type Counters = MocapCounters;
    type Args = Args;
    type Clock = SimOrReplay<Simulated, Replayed>;
    type Device = NatnetSource;

    fn open(args: Args) -> Result<Opened<Self::Clock, NatnetSource>, Error> {
        let seed = args.stream.seed;
        let (source, describe) = match args.source {
            Kind::Sim => {
                let scenario: Scenario = config::load_or_builtin(
                    args.scenario.as_deref(),
                    teleimp_sim::PEG_IN_HOLE_TOML,
                    "configs/scenarios/peg_in_hole.toml",
                )?;
                let h = args.start_height;
                if !(h > 0.0 && h < 0.5) {
                    return Err(format!("--start-height {h} m: must be within 0..0.5").into());
                }
                let task = ArmTask::for_scenario(&scenario, h);
                let generator = MocapGenerator::new(seed, ArmConfig::default(), task);
                let sim = SimOrReplay::Sim(Simulated(Box::new(generator)));
                (Paced::Clock(sim), format!("simulated arm (seed {seed})"))
            }
            Kind::Replay => {
                let file = args.stream.replay.file()?;
                let table =
                    teleimp_replay::open(file, &teleimp_replay::MOCAP, &MOCAP, mocap::row_of)?;
                mocap::check_table(&table)?;
                let describe = format!("replaying {}", table.summary());
                let replay = SimOrReplay::Replay(Replayed(Cursor::new(table)));
                (Paced::Clock(replay), describe)
            }
            Kind::Natnet => {
                let client = NatnetSource::new(args.natnet)?;
                (Paced::Device(client), "NatNet client".into())
            }
        };
        Ok(Opened {
            source,
            describe,
            repeat: args.stream.replay.repeat,
        })
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Acquisition<Mocap>>(
        "mocap-acquisition: the operator's wrist pose and arm markers at 200 Hz",
    )
}
