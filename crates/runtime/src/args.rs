//! The command-line flags every process shares ([`ProcessArgs`]) and an acquisition
//! process's replay source ([`ReplayArgs`]).

use crate::{realtime, Context, HeartbeatSender, IceoryxError};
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

/// `--source replay` without `--file`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NoReplayFile;

impl std::fmt::Display for NoReplayFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("--source replay needs --file")
    }
}

impl std::error::Error for NoReplayFile {}

impl ReplayArgs {
    /// The file of `--source replay`.
    pub fn file(&self) -> Result<&std::path::Path, NoReplayFile> {
        self.file.as_deref().ok_or(NoReplayFile)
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
