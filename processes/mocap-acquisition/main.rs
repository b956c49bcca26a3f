//! mocap-acquisition: the operator's arm (wrist pose, elbow and shoulder markers) at 200 Hz
//! on sensors/mocap, on its own absolute-time clock (teleimp_runtime::clock).
//!
//! Sources:
//! - `sim`: the simulated operator's arm (teleimp_sim::arm) in the scenario's peg-in-hole
//!   task, in step with emg-acquisition's script through the graph's epoch;
//! - `replay`: a CSV file of the layout teleimp_replay::MOCAP or the sensors/mocap channel
//!   of an MCAP recording (`.mcap`), resampled to 200 Hz
//!   (positions linearly, the wrist orientation by slerp; between two rows, a marker counts
//!   as seen only when it was seen in both).
//!
//! Late, skipped and interpolated-over-a-gap samples are counted in the heartbeat
//! (ipc_types::AcquisitionCounters).

use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use ipc_types::services::MOCAP;
use ipc_types::AcquisitionCounters;
use ipc_types::{mocap_valid, monotonic_ns, process_state, MocapFrame};
use teleimp_replay::{mocap, Cursor};
use teleimp_runtime::clock::{graph_epoch_ns, SampleClock};
use teleimp_runtime::{config, shutdown, ProcessArgs, ReplayArgs};
use teleimp_sim::arm::{ArmConfig, ArmFrame, ArmTask, MocapGenerator};
use teleimp_sim::Scenario;

/// mocap-acquisition: the operator's wrist pose and arm markers at 200 Hz.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Where the frames come from.
    #[arg(long, value_enum, default_value_t = Source::Sim)]
    source: Source,
    /// sim: seed of the simulated operator's marker noise and dropouts.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// sim: the scenario (hole depth); the built-in peg-in-hole scenario without it.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// sim: height of the peg's tip above the hole where the robot starts, m (robot-sim's
    /// default start posture: 0.05).
    #[arg(long, default_value_t = 0.05)]
    start_height: f64,
    #[command(flatten)]
    replay: ReplayArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Source {
    /// The simulated operator.
    Sim,
    /// A CSV file.
    Replay,
}

const RATE_HZ: f64 = MocapGenerator::RATE_HZ;

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("mocap-acquisition", run)
}

/// The frames' source.
enum Frames {
    Sim(MocapGenerator),
    Replay(Replay),
}

/// A replayed file: positions, orientation and valid mask per row.
struct Replay {
    cursor: Cursor<14>,
}

impl Replay {
    fn open(path: &std::path::Path) -> Result<Self, Box<dyn std::error::Error>> {
        let table = teleimp_replay::open(path, &teleimp_replay::MOCAP, &MOCAP, mocap::row_of)?;
        mocap::check_table(&table)?;
        Ok(Self {
            cursor: Cursor::new(table),
        })
    }

    /// The frame `t` s into the file and whether it lies in a gap; None past the end.
    fn frame(&mut self, t: f64) -> Option<(MocapFrame, bool)> {
        mocap::frame_at(&mut self.cursor, t)
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    // The source first: a bad file or scenario is refused before anything starts.
    let mut frames = match args.source {
        Source::Sim => {
            let (scenario, origin): (Scenario, _) = config::load_or_builtin(
                args.scenario.as_deref(),
                teleimp_sim::PEG_IN_HOLE_TOML,
                "configs/scenarios/peg_in_hole.toml",
            )?;
            scenario
                .validate()
                .map_err(|(key, reason)| config::invalid(&origin, key, reason))?;
            if !(args.start_height > 0.0 && args.start_height < 0.5) {
                return Err(format!(
                    "--start-height {} m: must be within 0..0.5",
                    args.start_height
                )
                .into());
            }
            let task = ArmTask::for_scenario(&scenario, args.start_height);
            Frames::Sim(MocapGenerator::new(args.seed, ArmConfig::default(), task))
        }
        Source::Replay => {
            let file = args.replay.file()?;
            Frames::Replay(Replay::open(file)?)
        }
    };

    let (ctx, mut heartbeat) = args.common.start("mocap-acquisition")?;
    let publisher = ctx.publisher::<MocapFrame>(&MOCAP)?;
    let now = monotonic_ns();
    let mut clock = match &frames {
        Frames::Sim(_) => {
            println!(
                "{}: simulated arm (seed {}) at {RATE_HZ} Hz",
                ctx.name, args.seed
            );
            SampleClock::new(RATE_HZ, graph_epoch_ns()).starting_at(now)
        }
        Frames::Replay(r) => {
            println!(
                "{}: replaying {} at {RATE_HZ} Hz",
                ctx.name,
                r.cursor.table.summary()
            );
            SampleClock::new(RATE_HZ, now)
        }
    };

    let mut counters = AcquisitionCounters::default();
    while !shutdown::requested() {
        let tick = clock.wait();
        counters.gaps += tick.skipped;
        let t = clock.time_s(tick.index);
        let (mut frame, gap) = match &mut frames {
            Frames::Sim(g) => (mocap_frame(&g.frame(t)), false),
            Frames::Replay(r) => match r.frame(t) {
                Some(f) => f,
                None if args.replay.repeat => {
                    counters.loops += 1;
                    r.cursor.rewind();
                    clock = SampleClock::new(RATE_HZ, monotonic_ns());
                    continue;
                }
                None => break,
            },
        };
        counters.gaps += gap as u64;
        counters.late += tick.late as u64;
        frame.header.stamp_ns = monotonic_ns();
        frame.header.origin_ns = frame.header.stamp_ns;
        publisher.send(frame)?;
        counters.samples += 1;
        heartbeat.maybe_send(process_state::RUNNING, counters.samples, counters)?;
    }
    println!(
        "{}: stopped after {} frames ({} late, {} gaps)",
        ctx.name, counters.samples, counters.late, counters.gaps
    );
    Ok(())
}

/// The simulated arm's frame as sensors/mocap carries it: a marker not seen has its valid
/// bit cleared and its values zero.
fn mocap_frame(a: &ArmFrame) -> MocapFrame {
    let mut f = MocapFrame::default();
    if let Some(w) = a.wrist_pose {
        f.wrist_pose = w;
        f.valid_mask |= mocap_valid::WRIST;
    }
    if let Some(e) = a.elbow {
        f.elbow = e;
        f.valid_mask |= mocap_valid::ELBOW;
    }
    if let Some(sh) = a.shoulder {
        f.shoulder = sh;
        f.valid_mask |= mocap_valid::SHOULDER;
    }
    f
}
