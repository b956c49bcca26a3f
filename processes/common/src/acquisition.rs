//! The acquisition driver the sensing processes share: one sensor stream at its own rate on an absolute-time sample clock
//! (teleimp_runtime::clock), from any [`Source`].
//!
//! Each wake-up takes the samples due by then (a frame of them for a fast stream: 2 kHz EMG
//! in 1 ms frames), asks the source for the sample at each one's stream time, publishes
//! them in order and wakes the subscribers once. Late and skipped samples, samples
//! interpolated across a gap of a replayed file, periods in which the sensor delivered
//! nothing new, and replays started over (`--loop`) are counted in the heartbeat. A new
//! device is one [`Source`].

use std::time::Duration;

use ipc_types::services::ServiceSpec;
use ipc_types::{
    monotonic_ns, AcquisitionCounters, EmgCounters, FtCounters, HeartbeatCounters, MocapCounters,
    Sample,
};
use teleimp_runtime::clock::{graph_epoch_ns, SampleClock};
use teleimp_runtime::node::{Error, Node};
use teleimp_runtime::{Context, ProcessArgs, Publisher, ReplayArgs};

/// The flags every sensing process has for its simulated and replayed sources (each
/// process has its own `--source`, with its device).
#[derive(Debug, clap::Args)]
pub struct SimAndReplay {
    /// sim: seed of the simulated operator (the same for every sensing process of a graph).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub replay: ReplayArgs,
}

/// What a source has for one sample time.
pub enum Next<T> {
    /// The sample (header left to the driver), when its measurement arrived (None: now),
    /// and whether it was interpolated across a gap in the source.
    Sample {
        value: T,
        origin_ns: Option<u64>,
        gap: bool,
    },
    /// Nothing new from the sensor for this period: nothing is published.
    Stale,
    /// The source ended (a replayed file).
    End,
}

/// Where the stream's clock starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockStart {
    /// On the graph's epoch, so that the simulated streams of one run are in step.
    GraphEpoch,
    /// Sample 0 now (a replayed file).
    Now,
    /// The first sample one period from now (a live sensor, whose readings are awaited).
    NextPeriod,
    /// The device paces the stream with its own clock (an LSL outlet, a NatNet server):
    /// every sample it delivers is published once, in order, as it arrives, never
    /// resampled; the stream clock is not used.
    Device,
}

/// What a network sensor counts on its side (sequence gaps, refused datagrams, ...).
#[derive(Debug, Default, Clone, Copy)]
pub struct SourceStats {
    pub gaps: u64,
    pub bad: u64,
    pub records: u64,
    pub reordered: u64,
    pub flagged: u64,
    pub restarts: u64,
    /// Frames without the tracked body the stream is about (not published).
    pub dropouts: u64,
    /// Frames published with a part missing (an untracked marker).
    pub partial: u64,
    /// Chunks that arrived later than the device's own timestamps allow.
    pub late_chunks: u64,
}

/// Heartbeat counters the driver fills from its own counts and the source's.
pub trait StreamCounters: HeartbeatCounters {
    fn from_parts(base: AcquisitionCounters, source: SourceStats) -> Self;
    /// Appended to the exit summary (what the source counted on its side).
    fn summary(&self) -> String {
        String::new()
    }
}

impl StreamCounters for AcquisitionCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        AcquisitionCounters {
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            ..b
        }
    }
}

impl StreamCounters for FtCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        FtCounters {
            samples: b.samples,
            late: b.late,
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            stale: b.stale,
            loops: b.loops,
            records: s.records,
            reordered: s.reordered,
            flagged: s.flagged,
            restarts: s.restarts,
        }
    }

    fn summary(&self) -> String {
        format!(
            "; {} records, {} reordered, {} refused, {} restarts",
            self.records, self.reordered, self.bad, self.restarts
        )
    }
}

impl StreamCounters for MocapCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        MocapCounters {
            samples: b.samples,
            late: b.late,
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            stale: b.stale,
            loops: b.loops,
            records: s.records,
            reordered: s.reordered,
            dropouts: s.dropouts,
            partial: s.partial,
            restarts: s.restarts,
        }
    }

    fn summary(&self) -> String {
        format!(
            "; {} frames received, {} dropouts (wrist untracked), {} partial, {} reordered, \
             {} refused, {} restarts",
            self.records, self.dropouts, self.partial, self.reordered, self.bad, self.restarts
        )
    }
}

impl StreamCounters for EmgCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        EmgCounters {
            samples: b.samples,
            late: b.late,
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            stale: b.stale,
            loops: b.loops,
            records: s.records,
            reordered: s.reordered,
            late_chunks: s.late_chunks,
        }
    }

    fn summary(&self) -> String {
        format!(
            "; {} chunks, {} late chunks, {} reordered, {} refused",
            self.records, self.late_chunks, self.reordered, self.bad
        )
    }
}

/// One sensor stream's source.
pub trait Source {
    type Sample: Sample;
    type Counters: StreamCounters;
    /// The service the stream goes to.
    const SERVICE: &'static ServiceSpec;
    /// What the summary counts ("samples", "frames").
    const UNIT: &'static str = "samples";
    /// Samples per wake-up.
    const FRAME: u64 = 1;
    /// The sample is stamped with its origin (its due time) instead of its publication.
    const STAMP_AT_ORIGIN: bool = false;

    /// Where the clock starts.
    fn clock_start(&self) -> ClockStart;
    /// Waits, never spinning, until `due_ns` (default: sleeps; a network sensor waits on
    /// its socket and reads what arrives meanwhile).
    fn wait_until(&mut self, due_ns: u64) -> Result<(), Error> {
        ipc_types::clock::sleep_until_ns(due_ns);
        Ok(())
    }
    /// The sample `t` s into the stream, due at `due_ns` (clock-paced sources).
    fn sample(&mut self, t: f64, due_ns: u64) -> Next<Self::Sample>;
    /// Device-paced sources ([`ClockStart::Device`]): waits at most `max` on the device (a
    /// blocking socket, never a spin) and appends what arrived meanwhile, in order, each
    /// sample with its origin (CLOCK_MONOTONIC ns of the measurement, if the device says).
    fn receive(
        &mut self,
        max: Duration,
        _out: &mut Vec<(Self::Sample, Option<u64>)>,
    ) -> Result<(), Error> {
        std::thread::sleep(max);
        Ok(())
    }
    /// Back to the start (a looped replay).
    fn rewind(&mut self) {}
    /// What the source counts on its side (nothing, but for a network sensor).
    fn stats(&self) -> SourceStats {
        SourceStats::default()
    }
}

/// [`Node`] of a stream from source `S`; `S::prepare` parses its flags.
pub struct Acquisition<S: Source> {
    source: S,
    publisher: Publisher<S::Sample>,
    clock: SampleClock,
    /// Start over at the end of a replayed file.
    repeat: bool,
    counters: AcquisitionCounters,
    done: bool,
    /// The device paces the stream ([`ClockStart::Device`]); what it delivered last.
    device: bool,
    arrived: Vec<(S::Sample, Option<u64>)>,
}

/// A source made from the command line: the source, a line saying what it is, and whether
/// a replayed file starts over (`--loop`).
pub struct Opened<S> {
    pub source: S,
    pub describe: String,
    pub repeat: bool,
}

/// How a process turns its flags into a source, before it joins the graph (a bad file or
/// address starts nothing).
pub trait OpenSource: Source + Sized {
    const NAME: &'static str;
    type Args: clap::Args;
    fn open(args: Self::Args) -> Result<Opened<Self>, Error>;
    /// After joining the graph (a network sensor binds and asks for its stream here).
    fn start(&mut self, _ctx: &Context) -> Result<(), Error> {
        Ok(())
    }
}

fn clock(rate_hz: f64, start: ClockStart, frame: u64) -> SampleClock {
    let now = monotonic_ns();
    let c = match start {
        ClockStart::GraphEpoch => SampleClock::new(rate_hz, graph_epoch_ns()).starting_at(now),
        ClockStart::Now => SampleClock::new(rate_hz, now),
        ClockStart::NextPeriod | ClockStart::Device => {
            SampleClock::new(rate_hz, now).starting_at(now + 1)
        }
    };
    c.in_frames(frame)
}

impl<S: OpenSource> Acquisition<S> {
    /// Publishes what a device-paced source delivered, in order, and wakes the
    /// subscribers once.
    fn publish_arrived(&mut self) -> Result<(), Error> {
        for (mut value, origin_ns) in self.arrived.drain(..) {
            let at = monotonic_ns();
            let origin = origin_ns.unwrap_or(at);
            let h = value.header_mut();
            h.origin_ns = origin;
            h.stamp_ns = if S::STAMP_AT_ORIGIN { origin } else { at };
            self.publisher.publish_quiet(value)?;
            self.counters.samples += 1;
        }
        Ok(self.publisher.notify()?)
    }
}

impl<S: OpenSource> Node for Acquisition<S> {
    const NAME: &'static str = S::NAME;
    type Args = S::Args;
    type Counters = S::Counters;
    type Prepared = Opened<S>;

    fn prepare(args: S::Args) -> Result<Opened<S>, Error> {
        S::open(args)
    }

    fn open(ctx: &Context, _: &ProcessArgs, opened: Opened<S>) -> Result<Self, Error> {
        let mut source = opened.source;
        source.start(ctx)?;
        let rate_hz = S::SERVICE.rate_hz as f64;
        println!("{}: {} at {rate_hz} Hz", ctx.name, opened.describe);
        Ok(Self {
            publisher: ctx.publisher(S::SERVICE)?,
            clock: clock(rate_hz, source.clock_start(), S::FRAME),
            device: source.clock_start() == ClockStart::Device,
            arrived: Vec::with_capacity(64),
            source,
            repeat: opened.repeat,
            counters: AcquisitionCounters::default(),
            done: false,
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        if self.device {
            self.arrived.clear();
            self.source.receive(max, &mut self.arrived)?;
            return Ok(!self.arrived.is_empty());
        }
        // The clock paces the stream (at most a frame, 5 ms at 200 Hz, well inside the
        // heartbeat period).
        self.source.wait_until(self.clock.frame_due_ns())?;
        Ok(true)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        if self.device {
            return self.publish_arrived();
        }
        let now = monotonic_ns();
        let mut published = 0;
        while self.clock.next_due_ns() <= now {
            let tick = self.clock.tick_at(now);
            let c = &mut self.counters;
            c.gaps += tick.skipped;
            c.late += tick.late as u64;
            match self
                .source
                .sample(self.clock.time_s(tick.index), tick.due_ns)
            {
                Next::Sample {
                    mut value,
                    origin_ns,
                    gap,
                } => {
                    c.gaps += gap as u64;
                    let at = monotonic_ns();
                    let origin = origin_ns.unwrap_or(at);
                    let h = value.header_mut();
                    h.origin_ns = origin;
                    h.stamp_ns = if S::STAMP_AT_ORIGIN { origin } else { at };
                    self.publisher.publish_quiet(value)?;
                    published += 1;
                    c.samples += 1;
                }
                Next::Stale => c.stale += 1,
                Next::End if self.repeat => {
                    c.loops += 1;
                    self.source.rewind();
                    self.clock = clock(self.clock.rate_hz(), ClockStart::Now, S::FRAME);
                    break;
                }
                Next::End => {
                    self.done = true;
                    break;
                }
            }
        }
        if published > 0 {
            self.publisher.notify()?;
        }
        Ok(())
    }

    fn after(&mut self, _ctx: &Context) -> Result<(), Error> {
        Ok(self.publisher.maintain()?)
    }

    fn ticks(&self) -> u64 {
        self.counters.samples
    }

    fn counters(&self) -> S::Counters {
        S::Counters::from_parts(self.counters, self.source.stats())
    }

    fn finished(&self) -> bool {
        self.done
    }

    fn summary(&self) -> String {
        let c = &self.counters;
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
