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

use std::time::Duration;

use ipc_types::services::{ServiceSpec, EMG};
use ipc_types::{EmgCounters, EmgSample, N_EMG};
use lsl::{LslArgs, LslSource};
use teleimp_nodes::acquisition::{
    Acquisition, ClockStart, Next, OpenSource, Opened, SimAndReplay, Source, SourceStats,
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

/// The samples' source.
enum Emg {
    Sim(Box<(Operator, EmgGenerator)>),
    Replay(Cursor<N_EMG>),
    Lsl(Box<LslSource>),
}

impl Source for Emg {
    type Sample = EmgSample;
    type Counters = EmgCounters;
    const SERVICE: &'static ServiceSpec = &EMG;
    /// 1 ms of the 2 kHz stream per wake-up.
    const FRAME: u64 = 2;
    const STAMP_AT_ORIGIN: bool = true;

    fn clock_start(&self) -> ClockStart {
        match self {
            Emg::Sim(_) => ClockStart::GraphEpoch,
            Emg::Replay(_) => ClockStart::Now,
            Emg::Lsl(_) => ClockStart::Device,
        }
    }

    fn receive(
        &mut self,
        max: Duration,
        out: &mut Vec<(EmgSample, Option<u64>)>,
    ) -> Result<(), Error> {
        match self {
            Emg::Lsl(l) => l.receive(max, out),
            _ => {
                std::thread::sleep(max);
                Ok(())
            }
        }
    }

    fn stats(&self) -> SourceStats {
        match self {
            Emg::Lsl(l) => l.stats(),
            _ => SourceStats::default(),
        }
    }

    fn sample(&mut self, t: f64, due_ns: u64) -> Next<EmgSample> {
        let (raw, gap) = match self {
            Emg::Sim(sim) => {
                let (operator, generator) = &mut **sim;
                let (c, f) = Operator::script(t);
                (
                    generator.sample(&operator.activations(c, f), &operator.mvc),
                    false,
                )
            }
            Emg::Replay(cursor) => match cursor.sample(t) {
                Some(s) => s,
                None => return Next::End,
            },
            Emg::Lsl(_) => return Next::Stale,
        };
        Next::Sample {
            value: EmgSample {
                raw,
                ..Default::default()
            },
            origin_ns: Some(due_ns),
            gap,
        }
    }

    fn rewind(&mut self) {
        if let Emg::Replay(cursor) = self {
            cursor.rewind();
        }
    }
}

impl OpenSource for Emg {
    const NAME: &'static str = "emg-acquisition";
    type Args = Args;

    fn open(args: Args) -> Result<Opened<Self>, Error> {
        let (source, describe) = match args.source {
            Kind::Sim => (
                Emg::Sim(Box::new((
                    Operator::new(args.stream.seed),
                    EmgGenerator::new(args.stream.seed),
                ))),
                format!("simulated operator (seed {})", args.stream.seed),
            ),
            Kind::Replay => {
                let file = args.stream.replay.file()?;
                let table =
                    teleimp_replay::open(file, &teleimp_replay::EMG, &EMG, |s: &EmgSample| s.raw)?;
                let describe = format!("replaying {}", table.summary());
                (Emg::Replay(Cursor::new(table)), describe)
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
                (Emg::Lsl(Box::new(source)), describe)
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
