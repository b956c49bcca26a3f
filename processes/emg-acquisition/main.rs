//! emg-acquisition: 8 EMG channels at 2 kHz on sensors/emg, on its own absolute-time clock
//! (teleimp_runtime::clock).
//!
//! Sources:
//! - `sim`: the simulated operator (teleimp_sim::operator) running the scripted peg-in-hole
//!   task, in step with mocap-acquisition's script through the graph's epoch;
//! - `replay`: a CSV file of raw EMG of the layout teleimp_replay::EMG, or the sensors/emg
//!   channel of an MCAP recording (`.mcap`, `teleimp record`), resampled to 2 kHz
//!   by linear interpolation (a file at another rate is converted, with no anti-alias
//!   filter: keep files at 2 kHz or more).
//!
//! Late, skipped and interpolated-over-a-gap samples are counted in the heartbeat
//! (ipc_types::AcquisitionCounters).

use clap::{Parser, ValueEnum};
use ipc_types::services::EMG;
use ipc_types::AcquisitionCounters;
use ipc_types::{monotonic_ns, process_state, EmgSample, N_EMG};
use teleimp_replay::Cursor;
use teleimp_runtime::clock::{graph_epoch_ns, SampleClock};
use teleimp_runtime::{shutdown, ProcessArgs, ReplayArgs};
use teleimp_sim::operator::{EmgGenerator, Operator};

/// emg-acquisition: raw EMG of 8 channels at 2 kHz.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Where the samples come from.
    #[arg(long, value_enum, default_value_t = Source::Sim)]
    source: Source,
    /// sim: seed of the simulated operator (its parameters and its noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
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

/// The samples' source.
enum Samples {
    Sim(Box<(Operator, EmgGenerator)>),
    Replay(Cursor<N_EMG>),
}

const RATE_HZ: f64 = EmgGenerator::RATE_HZ;
/// Samples per wake-up: 1 ms of the 2 kHz stream.
const FRAME: u64 = 2;

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("emg-acquisition", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    // The source first: a bad file is refused before anything starts.
    let mut samples = match args.source {
        Source::Sim => Samples::Sim(Box::new((
            Operator::new(args.seed),
            EmgGenerator::new(args.seed),
        ))),
        Source::Replay => {
            let file = args.replay.file()?;
            let table =
                teleimp_replay::open(file, &teleimp_replay::EMG, &EMG, |s: &EmgSample| s.raw)?;
            Samples::Replay(Cursor::new(table))
        }
    };

    let (ctx, mut heartbeat) = args.common.start("emg-acquisition")?;
    let publisher = ctx.publisher::<EmgSample>(&EMG)?;
    let now = monotonic_ns();
    let clock = match &samples {
        Samples::Sim(..) => {
            println!(
                "{}: simulated operator (seed {}) at {RATE_HZ} Hz",
                ctx.name, args.seed
            );
            SampleClock::new(RATE_HZ, graph_epoch_ns()).starting_at(now)
        }
        Samples::Replay(cursor) => {
            println!(
                "{}: replaying {} at {RATE_HZ} Hz",
                ctx.name,
                cursor.table.summary()
            );
            SampleClock::new(RATE_HZ, now)
        }
    };

    // One wake-up per 1 ms frame of the 2 kHz stream: the samples due by then are published
    // in order, each stamped with its own due time, and the estimator is woken once.
    let mut clock = clock.in_frames(FRAME);
    let mut counters = AcquisitionCounters::default();
    'run: while !shutdown::requested() {
        let now = clock.wait_frame();
        let mut published = 0;
        while clock.next_due_ns() <= now {
            let tick = clock.tick_at(now);
            counters.gaps += tick.skipped;
            let t = clock.time_s(tick.index);
            let raw = match &mut samples {
                Samples::Sim(sim) => {
                    let (operator, generator) = &mut **sim;
                    let (c, f) = Operator::script(t);
                    generator.sample(&operator.activations(c, f), &operator.mvc)
                }
                Samples::Replay(cursor) => match cursor.sample(t) {
                    Some((raw, gap)) => {
                        counters.gaps += gap as u64;
                        raw
                    }
                    None if args.replay.repeat => {
                        counters.loops += 1;
                        cursor.rewind();
                        clock = SampleClock::new(RATE_HZ, monotonic_ns()).in_frames(FRAME);
                        break;
                    }
                    None => break 'run,
                },
            };
            counters.late += tick.late as u64;
            let mut s = EmgSample {
                raw,
                ..Default::default()
            };
            s.header.stamp_ns = tick.due_ns;
            s.header.origin_ns = tick.due_ns;
            publisher.publish(s, false)?;
            published += 1;
            counters.samples += 1;
        }
        if published > 0 {
            publisher.notify()?;
        }
        publisher.maintain()?;
        heartbeat.maybe_send(process_state::RUNNING, counters.samples, counters)?;
    }
    println!(
        "{}: stopped after {} samples ({} late, {} gaps)",
        ctx.name, counters.samples, counters.late, counters.gaps
    );
    Ok(())
}
