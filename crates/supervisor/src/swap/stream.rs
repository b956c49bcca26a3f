//! What makes a process hot-swappable: [`HotSwapStream`]. The swap itself
//! ([`super`]) is the same for every such process; the stream, its samples and how two
//! samples compare are the process's own.

use teleimp_handover::Window;
use teleimp_runtime::{Context, Subscriber};

use crate::error::Error;

/// A sample of a hot-swappable stream. Its header's seq is its place in the stream (every
/// instance numbers the same input alike), and it names its producer.
pub trait SwapSample: ipc_types::Sample {
    /// The instance id of its producer (`--instance`).
    fn instance(&self) -> u64;
}

/// A swap's two subscriptions of one stream.
pub struct Taps<T: ipc_types::Sample> {
    /// What the consumers read: the running instance's samples, then the candidate's.
    pub main: Subscriber<T>,
    /// What standby instances publish.
    pub standby: Subscriber<T>,
}

/// A process's output stream that a swap hands over from the running instance to a
/// standby candidate without a gap: the running instance publishes on the main service,
/// a candidate started with `--standby` the same seqs on the standby service, and a
/// window ([`Window`]) sent to an instance says which seqs it publishes on the main one.
///
/// Opened once when the graph starts (the command port lives as long as the supervisor);
/// the streams are subscribed for each swap.
pub trait HotSwapStream {
    type Sample: SwapSample;
    /// What a sample is called in the swap's timeline ("estimate").
    const SAMPLE: &'static str;
    /// The process's flags for its configuration file, the first the one `swap --config`
    /// passes (the others are its aliases, replaced too).
    const CONFIG_FLAGS: &'static [&'static str];

    /// Subscribes to the main and the standby stream.
    fn subscribe(&self, ctx: &Context) -> Result<Taps<Self::Sample>, Error>;
    /// How far a candidate's sample is from the running one of the same seq, relative to
    /// the running one (0: the same); compared with the swap's tolerance.
    fn difference(&self, candidate: &Self::Sample, running: &Self::Sample) -> f64;
    /// Tells instance `instance` to publish the seqs of `window` on the main stream.
    fn send_window(&self, instance: u64, window: Window) -> Result<(), Error>;
}
