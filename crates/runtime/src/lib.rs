//! The process runtime of teleimp: everything a teleimp process needs around its
//! algorithm, and nothing else.
//!
//! - [`Context`]: the iceoryx2 node of one process, under the graph prefix, with typed
//!   [`Publisher`]s and [`Subscriber`]s that pair every pub/sub service with an event service
//!   of the same name, so a send wakes the subscribers' WaitSets;
//! - [`run_waitset`]: the event loop over an iceoryx2 WaitSet (notifications, deadlines,
//!   intervals) that ends cleanly on SIGINT/SIGTERM ([`shutdown`]);
//! - [`HeartbeatSender`]: the 10 Hz heartbeat every process sends;
//! - [`Server`] and [`Client`]: typed request-response with wake-ups (the CLI's control
//!   channel to the supervisor);
//! - [`config`]: TOML loading and validation that names the file, the key and the reason
//!   (re-exported from `teleimp-config`);
//! - [`realtime`]: optional SCHED_FIFO / affinity / mlockall, applied when permitted;
//! - [`ProcessArgs`]: the command-line flags every process shares;
//! - [`clock::SampleClock`]: the absolute-time sample clock of the acquisition processes;
//! - [`log_limit`]: at most a few log lines of one kind per second;
//! - [`progress`]: one style of progress bar on stderr, drawn only on a terminal.
//! - [`peer_clock`]: another host's clock offset from timestamped exchanges (`teleimp link`).
//!
//! It is not for algorithms (those live in the pure crates) nor for the layout of the
//! samples (that is `ipc-types`).

mod args;
pub mod clock;
/// Configuration loading and validation (the `teleimp-config` crate).
pub use teleimp_config as config;
mod heartbeat;
mod ipc;
pub mod log_limit;
pub mod node;
pub mod peer_clock;
pub mod progress;
pub mod realtime;
mod request;
pub mod shutdown;
pub mod udp;
mod wait;

pub use args::{NoReplayFile, ProcessArgs, ReplayArgs};
pub use heartbeat::{HeartbeatSender, PERIOD_NS as HEARTBEAT_PERIOD_NS};
pub use ipc::{
    alive_nodes, cleanup_dead_nodes, iceoryx_config, release_domain, run_waitset, site_config,
    try_run_waitset, Context, IceoryxError, Input, Latest, Polled, Publisher, Released, Subscriber,
};
pub use node::run_main;
pub use request::{Client, Message, Request, Server};
pub use wait::{is_transient, wait_any_readable, wait_readable, MAX_FDS};
