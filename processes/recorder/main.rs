//! recorder: every service of the graph into MCAP (RECORDING.md), as ros2msg schemas and
//! CDR messages that Foxglove and the Python mcap-ros2-support packages decode.
//!
//! On its drain clock (default every 5 ms; each subscriber queue holds one second, see
//! services.rs) it takes every waiting sample of the services it records (taps.rs), stamps
//! each with the time it took it (log_time, never before the publisher's own stamp on this
//! machine's clock) and hands the batch to the writer thread (writer.rs), which owns the
//! file. Once a second it looks for services that appeared later. Losses are counted two
//! ways: gaps in each publisher's seq (samples overwritten before the recorder read them)
//! and batches refused because the writer thread fell behind (the drain never blocks). The
//! file's metadata holds the run, the graph and its configurations (metadata.rs). The
//! offline tools on recordings (--recover, --schemas, --export-msgs) are `teleimp record`'s.

mod args;
mod metadata;
mod taps;
mod writer;

use std::path::PathBuf;
use std::time::Duration;

use ipc_types::services::ALL;
use ipc_types::{monotonic_ns, RecorderCounters};
use teleimp_recording::{RecordingWriter, Selection};
use teleimp_runtime::clock::SampleClock;
use teleimp_runtime::node::{self, Node};
use teleimp_runtime::{Context, ProcessArgs};

use args::Args;
use taps::Taps;
use writer::{Batch, Closed, Writer};

type Error = Box<dyn std::error::Error>;

struct Recorder {
    args: Args,
    out: PathBuf,
    selection: Selection,
    config: iceoryx2::config::Config,
    writer: Writer,
    taps: Taps,
    drain: SampleClock,
    started: u64,
    drains: u64,
    last_discovery: u64,
    gaps_reported: u64,
    counters: RecorderCounters,
    closed: Option<Closed>,
}

impl Node for Recorder {
    const NAME: &'static str = "recorder";
    type Args = Args;
    type Counters = RecorderCounters;
    type Prepared = (Args, Selection);

    fn prepare(args: Args) -> Result<Self::Prepared, Error> {
        args.check()?;
        let selection = Selection::new(&args.services)?;
        Ok((args, selection))
    }

    fn open(
        ctx: &Context,
        _: &ProcessArgs,
        (args, selection): Self::Prepared,
    ) -> Result<Self, Error> {
        let (out, options) = (args.out(), args.writer_options());
        let records = metadata::metadata_records(&ctx.prefix, args.graph.as_deref())?;
        let file = RecordingWriter::create(&out, options, records, monotonic_ns())?;
        // Ten seconds of batches (one per drain) before the drain starts refusing them.
        let writer = Writer::start(file, (10_000 / args.drain_ms) as usize)?;
        let mut taps = Taps::default();
        for spec in ALL.iter().filter(|s| selection.matches(s.name)) {
            taps.add(ctx, spec, &writer)?;
        }
        if !args.services.is_empty() && taps.list.is_empty() {
            let (name, services) = (&ctx.name, &args.services);
            println!("{name}: no service of ALL matches {services:?}; waiting for others");
        }
        println!(
            "{}: recording {} services of graph '{}' into {} (flush every {} s, drain every \
             {} ms)",
            ctx.name,
            taps.list.len(),
            ctx.prefix,
            out.display(),
            args.flush_seconds,
            args.drain_ms
        );
        let now = monotonic_ns();
        Ok(Self {
            drain: SampleClock::new(1000.0 / args.drain_ms as f64, now).starting_at(now),
            config: teleimp_runtime::iceoryx_config(&ctx.prefix)?,
            args,
            out,
            selection,
            writer,
            taps,
            started: now,
            drains: 0,
            last_discovery: now,
            gaps_reported: 0,
            counters: RecorderCounters::default(),
            closed: None,
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        Ok(self.drain.wait_at_most(max).is_some())
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        self.drains += 1;
        let mut batch = Batch::default();
        self.counters.received += self.taps.drain(&mut batch)?;
        if !batch.entries.is_empty() {
            self.writer.batch(batch)?;
        }
        Ok(())
    }

    fn after(&mut self, ctx: &Context) -> Result<(), Error> {
        let now = monotonic_ns();
        if now.saturating_sub(self.last_discovery) >= 1_000_000_000 {
            self.last_discovery = now;
            (self.taps).discover(ctx, &self.config, &self.selection, &self.writer)?;
        }
        let gaps = self.taps.gaps();
        if gaps > self.gaps_reported {
            let new = gaps - self.gaps_reported;
            eprintln!(
                "{}: {new} samples lost before the recorder read them ({gaps} so far)",
                ctx.name
            );
            self.gaps_reported = gaps;
        }
        let c = &mut self.counters;
        self.writer.progress.count(c);
        (c.seq_gaps, c.dropped, c.services) =
            (gaps, self.writer.dropped, self.taps.list.len() as u64);
        Ok(())
    }

    fn finished(&self) -> bool {
        let ran_s = monotonic_ns().saturating_sub(self.started) as f64 * 1e-9;
        self.args.seconds.is_some_and(|s| ran_s >= s)
    }

    /// The last samples, then the losses, then the footer.
    fn close(&mut self) -> Result<(), Error> {
        let mut last = Batch::default();
        self.taps.drain(&mut last).unwrap_or(0);
        self.closed = Some(self.writer.close(last, self.taps.closing())?);
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.drains
    }

    fn counters(&self) -> RecorderCounters {
        self.counters
    }

    /// Per service the messages, their rate and the losses.
    fn summary(&self) -> String {
        match &self.closed {
            Some(closed) => self.taps.table(closed, self.writer.dropped),
            None => format!("{} not closed", self.out.display()),
        }
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Recorder>(
        "recorder: every service of the graph into an MCAP file (tools on recordings: teleimp \
         record --recover FILE, --schemas, --export-msgs DIR)",
    )
}
