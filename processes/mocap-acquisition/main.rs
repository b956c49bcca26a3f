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
    self, Acquisition, Opened, Paced, Replay, SimOrReplay, Source, Sources, Stream,
};
use teleimp_replay::mocap;
use teleimp_runtime::config;
use teleimp_runtime::node::{self, Error};
use teleimp_sim::arm::{ArmConfig, ArmTask, MocapGenerator};
use teleimp_sim::Scenario;

#[derive(Debug, clap::Args)]
struct Args {
    #[command(flatten)]
    sources: Sources<NatnetArgs>,
    /// sim: the scenario (hole depth); the built-in peg-in-hole scenario without it.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// sim: height of the peg's tip above the hole where the robot starts, m (robot-sim's
    /// default start posture: 0.05).
    #[arg(long, default_value_t = 0.05)]
    start_height: f64,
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

struct Mocap;

impl Stream for Mocap {
    const NAME: &'static str = "mocap-acquisition";
    const SERVICE: &'static ServiceSpec = &MOCAP;
    const UNIT: &'static str = "frames";
    type Sample = MocapFrame;
    type Counters = MocapCounters;
    type Args = Args;
    /// A recording's wrist orientation by slerp (mocap::frame_at).
    type Clock = SimOrReplay<Simulated, Replay<14, MocapFrame>>;
    type Device = NatnetSource;

    fn open(args: Args) -> Result<Opened<Self::Clock, NatnetSource>, Error> {
        let seed = args.sources.seed;
        let (source, describe) = match args.sources.source {
            Source::Sim => {
                let scenario: Scenario = config::load_or_builtin(
                    args.scenario.as_deref(),
                    teleimp_sim::PEG_IN_HOLE_TOML,
                    "configs/scenarios/peg_in_hole.toml",
                )?;
                let h = args.start_height;
                config::Range::open(0.0, 0.5, "m").flag("start-height", h)?;
                let task = ArmTask::for_scenario(&scenario, h);
                let generator = MocapGenerator::new(seed, ArmConfig::default(), task);
                let sim = SimOrReplay::Sim(Simulated(Box::new(generator)));
                (Paced::Clock(sim), format!("simulated arm (seed {seed})"))
            }
            Source::Replay => {
                let file = args.sources.replay.file()?;
                let table =
                    teleimp_replay::open(file, &teleimp_replay::MOCAP, &MOCAP, mocap::row_of)?;
                mocap::check_table(&table)?;
                acquisition::replayed(table, mocap::frame_at)
            }
            Source::Device => {
                let client = NatnetSource::new(args.sources.device)?;
                (Paced::Device(client), "NatNet client".into())
            }
        };
        Ok(Opened::new(source, describe, &args.sources.replay))
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Acquisition<Mocap>>(
        "mocap-acquisition: the operator's wrist pose and arm markers at 200 Hz",
    )
}
