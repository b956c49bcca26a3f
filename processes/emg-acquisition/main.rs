//! emg-acquisition: 8 EMG channels at 2 kHz on sensors/emg, in 1 ms frames (the samples
//! due, each stamped with its own due time, with one wake-up of the estimator), by the
//! sensing processes' shared driver (processes/common/src/acquisition.rs).
//!
//! Sources:
//! - `sim`: the simulated operator (teleimp_sim::operator) running the scripted peg-in-hole
//!   task, in step with mocap-acquisition's script through the graph's epoch;
//! - `replay`: a CSV file of raw EMG of the layout teleimp_replay::EMG, or the sensors/emg
//!   channel of an MCAP recording (`.mcap`, `teleimp record`), resampled to 2 kHz
//!   by linear interpolation (a file at another rate is converted, with no anti-alias
//!   filter: keep files at 2 kHz or more);
//! - `lsl`: an amplifier's Lab Streaming Layer outlet (lsl.rs), every sample published
//!   once, as it arrives; heartbeat counters ipc_types::EmgCounters.

mod lsl;

use ipc_types::services::{ServiceSpec, EMG};
use ipc_types::{EmgCounters, EmgSample, N_EMG};
use lsl::{LslArgs, LslSource};
use teleimp_nodes::acquisition::{
    self, Acquisition, Opened, Paced, SimAndReplay, SimOrReplay, Stream,
};
use teleimp_replay::Cursor;
use teleimp_runtime::node::{self, Error};
use teleimp_sim::operator::{EmgGenerator, Operator};

#[derive(Debug, clap::Args)]
struct Args {
    /// Where the samples come from.
    #[arg(long, value_enum, default_value_t = Kind::Sim)]
    source: Kind,
    #[command(flatten)]
    stream: SimAndReplay,
    #[command(flatten)]
    lsl: LslArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Kind {
    /// The simulated operator.
    Sim,
    /// A CSV file or an MCAP recording (--file).
    Replay,
    /// An amplifier's Lab Streaming Layer outlet.
    Lsl,
}

/// The simulated operator's EMG, on the scripted task.
struct Simulated(Box<(Operator, EmgGenerator)>);

impl acquisition::Simulated for Simulated {
    type Sample = EmgSample;
    fn at(&mut self, t: f64) -> EmgSample {
        let (operator, generator) = &mut *self.0;
        let (c, f) = Operator::script(t);
        let raw = generator.sample(&operator.activations(c, f), &operator.mvc);
        EmgSample {
            raw,
            ..Default::default()
        }
    }
}

/// A recorded stream, resampled to the stream's rate.
struct Replayed(Cursor<N_EMG>);

impl acquisition::Replayed for Replayed {
    type Sample = EmgSample;
    fn at(&mut self, t: f64) -> Option<(EmgSample, bool)> {
        let (raw, gap) = self.0.sample(t)?;
        let s = EmgSample {
            raw,
            ..Default::default()
        };
        Some((s, gap))
    }
    fn rewind(&mut self) {
        self.0.rewind();
    }
}

struct Emg;

impl Stream for Emg {
    const NAME: &'static str = "emg-acquisition";
    const SERVICE: &'static ServiceSpec = &EMG;
    /// 1 ms of the 2 kHz stream per wake-up.
    const FRAME: u64 = 2;
    const ORIGIN_AT_DUE: bool = true;
    const STAMP_AT_ORIGIN: bool = true;
    type Sample = EmgSample;
    type Counters = EmgCounters;
    type Args = Args;
    type Clock = SimOrReplay<Simulated, Replayed>;
    type Device = LslSource;

    fn open(args: Args) -> Result<Opened<Self::Clock, LslSource>, Error> {
        let seed = args.stream.seed;
        let (source, describe) = match args.source {
            Kind::Sim => {
                let sim = Simulated(Box::new((Operator::new(seed), EmgGenerator::new(seed))));
                let describe = format!("simulated operator (seed {seed})");
                (Paced::Clock(SimOrReplay::Sim(sim)), describe)
            }
            Kind::Replay => {
                let file = args.stream.replay.file()?;
                let table =
                    teleimp_replay::open(file, &teleimp_replay::EMG, &EMG, |s: &EmgSample| s.raw)?;
                let describe = format!("replaying {}", table.summary());
                let replay = SimOrReplay::Replay(Replayed(Cursor::new(table)));
                (Paced::Clock(replay), describe)
            }
            Kind::Lsl => {
                let source = LslSource::open(&args.lsl)?;
                if !source.clock_matches() {
                    eprintln!(
                        "emg-acquisition: liblsl's clock is not CLOCK_MONOTONIC here: origin_ns \
                         is off by the difference"
                    );
                }
                let describe = source.describe.clone();
                (Paced::Device(source), describe)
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
    node::run::<Acquisition<Emg>>("emg-acquisition: raw EMG of 8 channels at 2 kHz")
}
