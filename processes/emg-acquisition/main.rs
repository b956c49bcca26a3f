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
    self, Acquisition, Opened, Paced, Replay, SimOrReplay, Source, Sources, Stream,
};
use teleimp_replay::Cursor;
use teleimp_runtime::node::{self, Error};
use teleimp_sim::operator::{EmgGenerator, Operator};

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

/// A recorded row as a sample.
fn emg_at(cursor: &mut Cursor<N_EMG>, t: f64) -> Option<(EmgSample, bool)> {
    let (raw, gap) = cursor.sample(t)?;
    let s = EmgSample {
        raw,
        ..Default::default()
    };
    Some((s, gap))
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
    type Args = Sources<LslArgs>;
    type Clock = SimOrReplay<Simulated, Replay<N_EMG, EmgSample>>;
    type Device = LslSource;

    fn open(args: Sources<LslArgs>) -> Result<Opened<Self::Clock, LslSource>, Error> {
        let seed = args.seed;
        let (source, describe) = match args.source {
            Source::Sim => {
                let sim = Simulated(Box::new((Operator::new(seed), EmgGenerator::new(seed))));
                let describe = format!("simulated operator (seed {seed})");
                (Paced::Clock(SimOrReplay::Sim(sim)), describe)
            }
            Source::Replay => {
                let file = args.replay.file()?;
                let table =
                    teleimp_replay::open(file, &teleimp_replay::EMG, &EMG, |s: &EmgSample| s.raw)?;
                acquisition::replayed(table, emg_at)
            }
            Source::Device => {
                let source = LslSource::open(&args.device)?;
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
        Ok(Opened::new(source, describe, &args.replay))
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Acquisition<Emg>>("emg-acquisition: raw EMG of 8 channels at 2 kHz")
}
