//! The supervisor of a process graph, run by `teleimp up` (as dora's CLI runs its daemon):
//! it starts the graph's processes in order, watches them, restarts or replaces them by
//! policy, answers the CLI on the control channel, hot-swaps a process without a gap in
//! its stream, and stops the graph in order.
//!
//! - [`graph`]: graph files, checked completely before anything starts (every key, every
//!   binary found, `after` naming earlier processes);
//! - [`link`]: link files, the services that cross between the two sites of a graph;
//! - [`policy`]: the supervision decisions as pure functions (restart and backoff, stalls,
//!   start order by `after`), unit-tested without processes;
//! - `supervise`: the supervision state (`Sup`, one `Slot` per process), acting on the
//!   policy; `child` and `logs`: the children as OS processes (signalfd, start, stop) and
//!   their log files;
//! - `control`: the control channel's server; [`client`]: its client end, for the CLI;
//! - `swap`: hot swap, the same steps for every hot-swappable process, with what is the
//!   process's own (its streams, how two samples compare) behind a `HotSwapStream` (the
//!   stiffness estimator's in `swap/estimator.rs`) and its decisions pure in `swap/decide`;
//! - [`lock`]: one supervisor per graph (an flock per prefix, held while `up` runs);
//! - [`up()`]: the whole run, wiring these together.
//!
//! Imports go one way: up -> control -> swap -> supervise -> child, logs, policy, graph.
//!
//! Not for: the command line (argument parsing and what the CLI prints of an answer are
//! tools/teleimp's), the processes' own loops (crates/runtime), or any real-time work: the
//! supervisor is never in the robot loop.

pub mod client;
pub mod graph;
pub mod link;
pub mod policy;

mod child;
mod control;
mod error;
pub mod lock;
mod logs;
mod supervise;
mod swap;
mod up;

pub use child::alive;
pub use error::Error;
pub use swap::decide::DEFAULT_TOLERANCE;
pub use up::{up, SUPERVISOR_NAME};
