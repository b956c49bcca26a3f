//! emg-acquisition: 8 EMG channels at 2 kHz on sensors/emg, on its own absolute-time clock.
//!
//! Source `sim`: the simulated operator (teleimp_sim::operator) running the scripted
//! peg-in-hole task. (Replay from CSV and MCAP arrive with their issues.) Late samples
//! (the clock slipped by more than a period) are counted and shown in the heartbeat.

use clap::Parser;
use ipc_types::services::EMG;
use ipc_types::{clock::sleep_until_ns, monotonic_ns, process_state, EmgSample};
use teleimp_runtime::{shutdown, ProcessArgs};
use teleimp_sim::operator::{EmgGenerator, Operator};

/// emg-acquisition: raw EMG of 8 channels at 2 kHz (simulated operator).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Seed of the simulated operator (its parameters and its noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Heartbeat counters: samples published, late samples.
const SAMPLES: usize = 0;
const LATE: usize = 1;

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("emg-acquisition", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let (ctx, mut heartbeat) = args.common.start("emg-acquisition")?;
    let publisher = ctx.publisher::<EmgSample>(&EMG)?;
    let operator = Operator::new(args.seed);
    let mut generator = EmgGenerator::new(args.seed);
    let period_ns = (1e9 / EmgGenerator::RATE_HZ) as u64;
    let mut counters = [0u64; ipc_types::HEARTBEAT_COUNTERS];
    println!(
        "{}: simulated operator (seed {}) at {} Hz",
        ctx.name,
        args.seed,
        EmgGenerator::RATE_HZ
    );

    let start = monotonic_ns();
    let mut next = start;
    let mut k = 0u64;
    while !shutdown::requested() {
        sleep_until_ns(next);
        let t = k as f64 / EmgGenerator::RATE_HZ;
        let (c, f) = Operator::script(t);
        let raw = generator.sample(&operator.activations(c, f), &operator.mvc);
        let mut s = EmgSample {
            raw,
            ..Default::default()
        };
        s.header.stamp_ns = monotonic_ns();
        s.header.origin_ns = s.header.stamp_ns;
        publisher.send(s)?;
        counters[SAMPLES] += 1;
        k += 1;
        next += period_ns;
        let now = monotonic_ns();
        if now > next + period_ns {
            // Not scheduled for more than a period: count it and catch up in time, not in
            // samples (the stream's time base stays the script's).
            counters[LATE] += 1;
            next = now;
        }
        heartbeat.maybe_send(process_state::RUNNING, counters[SAMPLES], counters)?;
    }
    println!(
        "{}: stopped after {} samples ({} late)",
        ctx.name, counters[SAMPLES], counters[LATE]
    );
    Ok(())
}
