//! What `teleimp up` knows and decides about a process graph, apart from doing it:
//!
//! - [`graph`]: graph files, checked completely before anything starts (every key, every
//!   binary found, `after` naming earlier processes);
//! - [`policy`]: the supervision decisions as pure functions (restart and backoff, stalls,
//!   start order by `after`), unit-tested without processes.
//!
//! Not for spawning, signals or iceoryx2: the supervision loop, the control channel and
//! hot-swap live in tools/teleimp, which acts on these decisions.

pub mod graph;
pub mod policy;
