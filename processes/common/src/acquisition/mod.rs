//! The acquisition driver the sensing processes share: one sensor stream at its own rate,
//! from a clock-paced source on an absolute-time sample clock (teleimp_runtime::clock) or
//! from a device-paced source as it delivers (source.rs).
//!
//! Each wake-up of a clock-paced stream takes the samples due by then (a frame of them for
//! a fast stream: 2 kHz EMG in 1 ms frames), asks the source for the sample at each one's
//! stream time, publishes them in order and wakes the subscribers once. Late and skipped
//! samples, samples interpolated across a gap of a replayed file, periods in which the
//! sensor delivered nothing new, and replays started over (`--loop`) are counted in the
//! heartbeat. A new device is one [`ClockPaced`] or [`DevicePaced`] source.

mod counters;
mod source;

use std::time::Duration;

use ipc_types::services::ServiceSpec;
use ipc_types::{monotonic_ns, AcquisitionCounters, Sample};
use teleimp_runtime::clock::{graph_epoch_ns, SampleClock};
use teleimp_runtime::node::{Error, Node};
use teleimp_runtime::{Context, ProcessArgs, Publisher, ReplayArgs};

pub use counters::StreamCounters;
pub use source::{
    ClockPaced, ClockStart, DevicePaced, Next, NoDevice, Paced, Replay, Replayed, SimOrReplay,
    Simulated, SourceStats,
};

/// Where a sensing process's samples come from (`--source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The simulated operator, on the graph's epoch.
    Sim,
    /// A CSV file or an MCAP recording (`--file`).
    Replay,
    /// The process's device ([`Device::NAME`]).
    Device,
}

/// A sensing process's device: its `--source` value and its own flags.
pub trait Device: clap::Args + Send + Sync + 'static {
    /// The `--source` value (lsl, natnet, netft).
    const NAME: &'static str;
    /// Its line in `--help`.
    const HELP: &'static str;
    /// `--source` when none is given.
    const DEFAULT: &'static str = "sim";
}

/// `--source`'s values: sim, replay and the device's name.
fn source_values<D: Device>() -> impl clap::builder::TypedValueParser<Value = Source> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new([
        PossibleValue::new("sim").help("The simulated operator"),
        PossibleValue::new("replay").help("A CSV file or an MCAP recording (--file)"),
        PossibleValue::new(D::NAME).help(D::HELP),
    ])
    .map(|v| match v.as_str() {
        "sim" => Source::Sim,
        "replay" => Source::Replay,
        _ => Source::Device,
    })
}

/// The flags every sensing process has: `--source`, the simulated operator's seed, the
/// replayed file, and the device's own.
#[derive(Debug, clap::Args)]
pub struct Sources<D: Device> {
    /// Where the samples come from.
    #[arg(long, default_value = D::DEFAULT, value_parser = source_values::<D>())]
    pub source: Source,
    /// sim: seed of the simulated operator (the same for every sensing process of a graph).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub replay: ReplayArgs,
    #[command(flatten)]
    pub device: D,
}

/// `--source replay`: the `table` read from `--file`, replayed by `row`, and the line that
/// says what it is.
pub fn replayed<G, D, const N: usize, T>(
    table: teleimp_replay::Table<N>,
    row: fn(&mut teleimp_replay::Cursor<N>, f64) -> Option<(T, bool)>,
) -> (Paced<SimOrReplay<G, Replay<N, T>>, D>, String) {
    let describe = format!("replaying {}", table.summary());
    let source = Paced::Clock(SimOrReplay::Replay(Replay::new(table, row)));
    (source, describe)
}

/// One sensing process: its stream, and how its flags make the source, before it joins the
/// graph (a bad file or address starts nothing).
pub trait Stream {
    const NAME: &'static str;
    /// The service the stream goes to.
    const SERVICE: &'static ServiceSpec;
    /// What the summary counts ("samples", "frames").
    const UNIT: &'static str = "samples";
    /// Samples per wake-up of a clock-paced source.
    const FRAME: u64 = 1;
    /// A clock-paced sample without its own origin has its due time as origin (else the
    /// time it is published).
    const ORIGIN_AT_DUE: bool = false;
    /// The sample is stamped with its origin instead of its publication.
    const STAMP_AT_ORIGIN: bool = false;
    type Sample: Sample;
    type Counters: StreamCounters;
    type Args: clap::Args;
    type Clock: ClockPaced<Sample = Self::Sample>;
    type Device: DevicePaced<Sample = Self::Sample>;
    fn open(args: Self::Args) -> Result<Opened<Self::Clock, Self::Device>, Error>;
}

/// A source made from the command line: the source, a line saying what it is, and whether
/// a replayed file starts over (`--loop`).
pub struct Opened<C, D> {
    pub source: Paced<C, D>,
    pub describe: String,
    pub repeat: bool,
}

impl<C, D> Opened<C, D> {
    /// The source a process opened, with `--loop` of its `replay` flags.
    pub fn new(source: Paced<C, D>, describe: String, replay: &ReplayArgs) -> Self {
        Self {
            source,
            describe,
            repeat: replay.repeat,
        }
    }
}

/// [`Node`] of the stream `S`.
pub struct Acquisition<S: Stream> {
    source: Paced<S::Clock, S::Device>,
    books: Books<S::Sample>,
    /// What a device-paced source delivered last.
    arrived: Vec<(S::Sample, Option<u64>)>,
}

/// The driver's side: the port, the sample clock and the counts.
struct Books<T: Sample> {
    publisher: Publisher<T>,
    clock: SampleClock,
    /// Start over at the end of a replayed file.
    repeat: bool,
    counters: AcquisitionCounters,
    done: bool,
}

fn clock(rate_hz: f64, start: ClockStart, frame: u64) -> SampleClock {
    let now = monotonic_ns();
    let c = match start {
        ClockStart::GraphEpoch => SampleClock::new(rate_hz, graph_epoch_ns()).starting_at(now),
        ClockStart::Now => SampleClock::new(rate_hz, now),
        ClockStart::NextPeriod => SampleClock::new(rate_hz, now).starting_at(now + 1),
    };
    c.in_frames(frame)
}

impl<T: Sample> Books<T> {
    /// Stamps and publishes one sample (origin None: now), without waking the subscribers.
    fn publish(
        &mut self,
        mut value: T,
        origin_ns: Option<u64>,
        at_origin: bool,
    ) -> Result<(), Error> {
        let at = monotonic_ns();
        let origin = origin_ns.unwrap_or(at);
        let h = value.header_mut();
        h.origin_ns = origin;
        h.stamp_ns = if at_origin { origin } else { at };
        self.publisher.publish_quiet(value)?;
        self.counters.samples += 1;
        Ok(())
    }

    /// The samples of the clock-paced `source` of stream `S` due by now; how many went out.
    fn take_due<S: Stream<Sample = T>>(&mut self, source: &mut S::Clock) -> Result<u64, Error> {
        let now = monotonic_ns();
        let mut published = 0;
        while self.clock.next_due_ns() <= now {
            let tick = self.clock.tick_at(now);
            self.counters.gaps += tick.skipped;
            self.counters.late += tick.late as u64;
            match source.sample(self.clock.time_s(tick.index), tick.due_ns) {
                Next::Sample {
                    value,
                    origin_ns,
                    gap,
                } => {
                    self.counters.gaps += gap as u64;
                    let origin = origin_ns.or(S::ORIGIN_AT_DUE.then_some(tick.due_ns));
                    self.publish(value, origin, S::STAMP_AT_ORIGIN)?;
                    published += 1;
                }
                Next::Stale => self.counters.stale += 1,
                Next::End if self.repeat => {
                    self.counters.loops += 1;
                    source.rewind();
                    self.clock = clock(self.clock.rate_hz(), ClockStart::Now, S::FRAME);
                    break;
                }
                Next::End => {
                    self.done = true;
                    break;
                }
            }
        }
        Ok(published)
    }
}

impl<S: Stream> Node for Acquisition<S> {
    const NAME: &'static str = S::NAME;
    type Args = S::Args;
    type Counters = S::Counters;
    type Prepared = Opened<S::Clock, S::Device>;

    fn prepare(args: S::Args) -> Result<Self::Prepared, Error> {
        S::open(args)
    }

    fn open(ctx: &Context, _: &ProcessArgs, opened: Self::Prepared) -> Result<Self, Error> {
        let mut source = opened.source;
        let start = match &mut source {
            Paced::Clock(c) => c.start(ctx).map(|()| c.clock_start())?,
            Paced::Device(d) => d.start(ctx).map(|()| ClockStart::NextPeriod)?,
        };
        let rate_hz = S::SERVICE.rate_hz as f64;
        println!("{}: {} at {rate_hz} Hz", ctx.name, opened.describe);
        let books = Books {
            publisher: ctx.publisher(S::SERVICE)?,
            clock: clock(rate_hz, start, S::FRAME),
            repeat: opened.repeat,
            counters: AcquisitionCounters::default(),
            done: false,
        };
        Ok(Self {
            source,
            books,
            arrived: Vec::with_capacity(64),
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        match &mut self.source {
            Paced::Device(d) => {
                self.arrived.clear();
                d.receive(max, &mut self.arrived)?;
                Ok(!self.arrived.is_empty())
            }
            // The clock paces the stream (at most a frame, 5 ms at 200 Hz, well inside the
            // heartbeat period).
            Paced::Clock(c) => c.wait_until(self.books.clock.frame_due_ns()).map(|()| true),
        }
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        let books = &mut self.books;
        let published = match &mut self.source {
            Paced::Clock(source) => books.take_due::<S>(source)?,
            Paced::Device(_) => {
                let n = self.arrived.len() as u64;
                for (value, origin) in self.arrived.drain(..) {
                    books.publish(value, origin, S::STAMP_AT_ORIGIN)?;
                }
                n
            }
        };
        if published > 0 {
            books.publisher.notify()?;
        }
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.books.counters.samples
    }

    fn counters(&self) -> S::Counters {
        let stats = match &self.source {
            Paced::Clock(c) => c.stats(),
            Paced::Device(d) => d.stats(),
        };
        S::Counters::from_parts(self.books.counters, stats)
    }

    fn finished(&self) -> bool {
        self.books.done
    }

    fn summary(&self) -> String {
        let c = &self.books.counters;
        format!(
            "stopped after {} {} ({} late, {} stale periods, {} gaps){}",
            c.samples,
            S::UNIT,
            c.late,
            c.stale,
            c.gaps,
            self.counters().summary()
        )
    }
}
