//! What a stream's samples come from, by what paces them: a clock-paced source is asked for
//! the sample of each time the driver's sample clock says is due (a simulation, a replayed
//! file, a sensor read on the clock such as the Net F/T); a device-paced source delivers
//! what its device's own clock produced (an LSL outlet, a NatNet server), each sample
//! published once, in order, as it arrives, never resampled.

use std::convert::Infallible;
use std::marker::PhantomData;
use std::time::Duration;

use ipc_types::Sample;
use teleimp_replay::{Cursor, Table};
use teleimp_runtime::node::Error;
use teleimp_runtime::Context;

/// What a clock-paced source has for one sample time.
pub enum Next<T> {
    /// The sample (header left to the driver), when its measurement arrived (None: the
    /// stream's default, [`crate::acquisition::Stream::ORIGIN_AT_DUE`]), and whether it was
    /// interpolated across a gap in the source.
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

/// Where a clock-paced stream's clock starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockStart {
    /// On the graph's epoch, so that the simulated streams of one run are in step.
    GraphEpoch,
    /// Sample 0 now (a replayed file).
    Now,
    /// The first sample one period from now (a live sensor, whose readings are awaited).
    NextPeriod,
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

/// A source the driver's sample clock paces.
pub trait ClockPaced {
    type Sample: Sample;
    /// Where the clock starts.
    fn clock_start(&self) -> ClockStart;
    /// After joining the graph (a network sensor binds and asks for its stream here).
    fn start(&mut self, _ctx: &Context) -> Result<(), Error> {
        Ok(())
    }
    /// Waits, never spinning, until `due_ns` (default: sleeps; a network sensor waits on
    /// its socket and reads what arrives meanwhile).
    fn wait_until(&mut self, due_ns: u64) -> Result<(), Error> {
        ipc_types::clock::sleep_until_ns(due_ns);
        Ok(())
    }
    /// The sample `t` s into the stream, due at `due_ns`.
    fn sample(&mut self, t: f64, due_ns: u64) -> Next<Self::Sample>;
    /// Back to the start (a looped replay).
    fn rewind(&mut self) {}
    /// What the source counts on its side (nothing, but for a network sensor).
    fn stats(&self) -> SourceStats {
        SourceStats::default()
    }
}

/// A source whose device paces the stream with its own clock.
pub trait DevicePaced {
    type Sample: Sample;
    /// After joining the graph (a network sensor binds and asks for its stream here).
    fn start(&mut self, _ctx: &Context) -> Result<(), Error> {
        Ok(())
    }
    /// Waits at most `max` on the device (a blocking socket, never a spin) and appends
    /// what arrived meanwhile, in order, each sample with its origin (CLOCK_MONOTONIC ns
    /// of the measurement, if the device says).
    fn receive(
        &mut self,
        max: Duration,
        out: &mut Vec<(Self::Sample, Option<u64>)>,
    ) -> Result<(), Error>;
    /// What the source counts on its side.
    fn stats(&self) -> SourceStats;
}

/// A stream's source, by what paces it.
pub enum Paced<C, D> {
    Clock(C),
    Device(D),
}

/// The device source of a stream that has none (it cannot be made).
pub struct NoDevice<T>(Infallible, PhantomData<T>);

impl<T: Sample> DevicePaced for NoDevice<T> {
    type Sample = T;
    fn receive(&mut self, _: Duration, _: &mut Vec<(T, Option<u64>)>) -> Result<(), Error> {
        match self.0 {}
    }
    fn stats(&self) -> SourceStats {
        match self.0 {}
    }
}

/// A stream simulated as a function of its time (the simulated operator).
pub trait Simulated {
    type Sample: Sample;
    fn at(&mut self, t: f64) -> Self::Sample;
}

/// A stream replayed from a file: the sample at a time (interpolated, and whether across
/// a gap), None past the end.
pub trait Replayed {
    type Sample: Sample;
    fn at(&mut self, t: f64) -> Option<(Self::Sample, bool)>;
    fn rewind(&mut self);
}

/// A table replayed at the stream's rate: `row` makes the sample at a time from the
/// cursor (interpolated, and whether across a gap; None past the end).
pub struct Replay<const N: usize, T> {
    cursor: Cursor<N>,
    row: fn(&mut Cursor<N>, f64) -> Option<(T, bool)>,
}

impl<const N: usize, T> Replay<N, T> {
    pub fn new(table: Table<N>, row: fn(&mut Cursor<N>, f64) -> Option<(T, bool)>) -> Self {
        Self {
            cursor: Cursor::new(table),
            row,
        }
    }
}

impl<const N: usize, T: Sample> Replayed for Replay<N, T> {
    type Sample = T;
    fn at(&mut self, t: f64) -> Option<(T, bool)> {
        (self.row)(&mut self.cursor, t)
    }
    fn rewind(&mut self) {
        self.cursor.rewind();
    }
}

/// The clock-paced sources every sensing process has: `sim` (on the graph's epoch, in step
/// with the other simulated streams) and `replay` (from now, `--loop` starting over).
pub enum SimOrReplay<G, R> {
    Sim(G),
    Replay(R),
}

impl<G: Simulated, R: Replayed<Sample = G::Sample>> ClockPaced for SimOrReplay<G, R> {
    type Sample = G::Sample;

    fn clock_start(&self) -> ClockStart {
        match self {
            Self::Sim(_) => ClockStart::GraphEpoch,
            Self::Replay(_) => ClockStart::Now,
        }
    }

    fn sample(&mut self, t: f64, _: u64) -> Next<G::Sample> {
        let (value, gap) = match self {
            Self::Sim(g) => (g.at(t), false),
            Self::Replay(r) => match r.at(t) {
                Some(s) => s,
                None => return Next::End,
            },
        };
        Next::Sample {
            value,
            origin_ns: None,
            gap,
        }
    }

    fn rewind(&mut self) {
        if let Self::Replay(r) = self {
            r.rewind();
        }
    }
}
