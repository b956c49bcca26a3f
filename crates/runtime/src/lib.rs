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
//! - [`handover`]: the hot-swap handover of a stream between two instances: the windows,
//!   the order on the main service, an estimator instance's bookkeeping.
//! - [`log_limit`]: at most a few log lines of one kind per second.
//! - [`peer_clock`]: another host's clock offset from timestamped exchanges (`teleimp link`).
//!
//! It is not for algorithms (those live in the pure crates) nor for the layout of the
//! samples (that is `ipc-types`).

pub mod clock;
/// Configuration loading and validation (the `teleimp-config` crate).
pub use teleimp_config as config;
pub mod handover;
mod heartbeat;
mod ipc;
pub mod log_limit;
pub mod node;
pub mod peer_clock;
pub mod realtime;
mod request;
pub mod shutdown;
pub mod udp;

pub use heartbeat::{HeartbeatSender, PERIOD_NS as HEARTBEAT_PERIOD_NS};
pub use ipc::{
    alive_nodes, cleanup_dead_nodes, iceoryx_config, release_domain, run_waitset, site_config,
    try_run_waitset, Context, IceoryxError, Input, Latest, Polled, Publisher, Released, Subscriber,
};
pub use request::{Client, Message, Request, Server};

use clap::Args;

/// The flags every teleimp process accepts.
#[derive(Debug, Clone, Args)]
pub struct ProcessArgs {
    /// Service-name prefix of the graph this process belongs to; keeps several graphs (or
    /// tests) apart on one machine.
    #[arg(long, env = ipc_types::services::PREFIX_ENV, default_value = "")]
    pub prefix: String,
    /// Name this process publishes in its heartbeat (defaults to the binary's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Instance id, to tell two instances of the same process apart.
    #[arg(long, default_value_t = 0)]
    pub instance: u64,
    /// Run the main loop with SCHED_FIFO at this priority (1-99), if permitted.
    #[arg(long)]
    pub rt_priority: Option<i32>,
    /// Pin the process to these CPUs (comma separated), if permitted.
    #[arg(long, value_delimiter = ',')]
    pub cpus: Vec<usize>,
    /// Lock all memory (mlockall) to avoid page faults in the loop, if permitted.
    #[arg(long)]
    pub mlockall: bool,
    /// Keep every CPU out of idle states slower than this to wake up (microseconds; 0 =
    /// never halt), through /dev/cpu_dma_latency while the process runs, if permitted.
    #[arg(long)]
    pub cpu_dma_latency_us: Option<u32>,
}

/// The flags of an acquisition process's `replay` source (flattened next to its
/// `--source`).
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// replay: a CSV file of the stream's layout (see the process's --help) or an MCAP
    /// recording (.mcap) holding the stream's service.
    #[arg(long, required_if_eq("source", "replay"))]
    pub file: Option<std::path::PathBuf>,
    /// replay: start over at the end of the file instead of stopping.
    #[arg(long = "loop")]
    pub repeat: bool,
}

impl ReplayArgs {
    /// The file of `--source replay`.
    pub fn file(&self) -> Result<&std::path::Path, String> {
        self.file
            .as_deref()
            .ok_or_else(|| "--source replay needs --file".to_string())
    }
}

impl ProcessArgs {
    /// Joins the graph as `--name` (default `default_name`): creates the node and the
    /// heartbeat, applies the real-time settings and prints what became of each.
    pub fn start(&self, default_name: &str) -> Result<(Context, HeartbeatSender), IceoryxError> {
        let name = self.name.as_deref().unwrap_or(default_name);
        let ctx = Context::new(name, &self.prefix)?;
        let heartbeat = HeartbeatSender::new(&ctx, self.instance)?;
        for outcome in realtime::apply(&self.realtime()) {
            println!("{name}: real-time {outcome}");
        }
        Ok((ctx, heartbeat))
    }

    /// The real-time settings asked for on the command line.
    pub fn realtime(&self) -> realtime::Settings {
        realtime::Settings {
            priority: self.rt_priority,
            cpus: self.cpus.clone(),
            mlockall: self.mlockall,
            cpu_dma_latency_us: self.cpu_dma_latency_us,
        }
    }
}

/// Waits until `fd` is readable or `timeout` has passed; true if readable.
///
/// Uses ppoll, whose timeout is a high-resolution timer: a socket's SO_RCVTIMEO counts in
/// scheduler ticks (4 ms at HZ=250) and cannot time a 1 ms cycle.
pub fn wait_readable(
    fd: std::os::fd::BorrowedFd<'_>,
    timeout: core::time::Duration,
) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    wait_any_readable(&[fd.as_raw_fd()], timeout)
}

/// Waits until one of `fds` is readable or `timeout` has passed; true if one is.
///
/// For sub-millisecond deadlines on iceoryx2 listeners (see [`Subscriber::raw_fd`]): the
/// WaitSet rounds its timeouts up to whole milliseconds (epoll), too coarse inside a 1 ms
/// cycle.
pub fn wait_any_readable(
    fds: &[std::os::fd::RawFd],
    timeout: core::time::Duration,
) -> std::io::Result<bool> {
    let mut pfds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; 8];
    let n = fds.len().min(pfds.len());
    for (p, &fd) in pfds.iter_mut().zip(fds) {
        p.fd = fd;
    }
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: pollfds and a timespec we own, no signal mask change.
    let rc = unsafe { libc::ppoll(pfds.as_mut_ptr(), n as libc::nfds_t, &ts, core::ptr::null()) };
    match rc {
        -1 => {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                Ok(false)
            } else {
                Err(e)
            }
        }
        0 => Ok(false),
        _ => Ok(true),
    }
}

/// Runs a process's `main` body and turns an error into one line on stderr
/// ("NAME: reason") and exit status 1, instead of Rust's Debug dump.
pub fn run_main(
    name: &str,
    body: impl FnOnce() -> Result<(), Box<dyn std::error::Error>>,
) -> std::process::ExitCode {
    match body() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// True for socket errors that only mean "nothing to read now": a timeout, a signal, or an
/// ICMP port-unreachable left by a peer that is not (yet, or any more) listening.
pub fn is_transient(e: &std::io::Error) -> bool {
    use std::io::ErrorKind::*;
    matches!(
        e.kind(),
        WouldBlock | TimedOut | Interrupted | ConnectionRefused
    )
}
