//! The node API: a teleimp process is a type implementing [`Node`], and [`run`] is its
//! whole `main`.
//!
//! A node says how it opens its ports, how it sleeps until its next input (a subscription,
//! its sample clock or a socket, each with a timeout so the heartbeat keeps going), what
//! one wake-up does, and what it counts. [`run`] owns everything around that, the same for
//! every process: the command line (the shared [`ProcessArgs`] next to the node's own
//! flags), joining the graph, the real-time settings, the 10 Hz heartbeat with the node's
//! typed counters, SIGINT/SIGTERM, the STOPPING heartbeat, the exit summary, and one line
//! on stderr with exit status 1 for an error.

use std::time::Duration;

use clap::{Args, CommandFactory, FromArgMatches, Parser};
use ipc_types::{process_state, HeartbeatCounters};

use crate::{shutdown, Context, HeartbeatSender, ProcessArgs};

/// The error of a node: one line for stderr.
pub type Error = Box<dyn std::error::Error>;

/// The longest a node sleeps: the heartbeat period, so that a node without input still
/// sends its heartbeat and sees a shutdown request.
pub const MAX_SLEEP: Duration = Duration::from_millis(100);

/// One teleimp process.
pub trait Node: Sized {
    /// The program's name: its heartbeat name unless `--name` says otherwise.
    const NAME: &'static str;
    /// The process's own flags (its --config, its sources, ...), next to [`ProcessArgs`].
    type Args: Args;
    /// What its heartbeat counts.
    type Counters: HeartbeatCounters;

    /// Checks what can be checked before the process joins the graph (its configuration,
    /// its files): a refusal here starts nothing.
    fn prepare(args: Self::Args) -> Result<Self::Prepared, Error>;
    /// What [`Node::prepare`] hands to [`Node::open`].
    type Prepared;

    /// Opens the node's ports on `ctx` (the graph joined, real-time settings applied).
    fn open(ctx: &Context, common: &ProcessArgs, prepared: Self::Prepared) -> Result<Self, Error>;

    /// Sleeps until the node's next input or at most `max`: true if there is input to
    /// handle. Never spins: a blocking socket, the sample clock or the subscribers'
    /// listeners ([`crate::wait_any_readable`]).
    fn wait(&mut self, max: Duration) -> Result<bool, Error>;

    /// Handles the input that woke the node.
    fn on_wake(&mut self) -> Result<(), Error>;

    /// Called on every pass of the loop after the wake-up (or the timeout), with the
    /// node's context: the place for work that must go on without input (ports for
    /// services that appeared later). The publishers' connection updates are the loop's
    /// own, after this ([`Context::maintain`]).
    fn after(&mut self, _ctx: &Context) -> Result<(), Error> {
        Ok(())
    }

    /// The heartbeat's state (RUNNING unless the node says otherwise, e.g. STANDBY).
    fn state(&self) -> u64 {
        process_state::RUNNING
    }

    /// The heartbeat's progress count (its rate is derived from it).
    fn ticks(&self) -> u64;

    fn counters(&self) -> Self::Counters;

    /// Whether the heartbeat should go out at once (a state change) rather than on its
    /// period.
    fn heartbeat_due(&mut self) -> bool {
        false
    }

    /// True once the node has nothing more to do (a replayed file ended): the process then
    /// stops as on SIGTERM.
    fn finished(&self) -> bool {
        false
    }

    /// Called once when the loop has ended (shutdown or [`Node::finished`]), before the
    /// STOPPING heartbeat: the place to drain the last input and close files and servers.
    /// An error here is the process's error.
    fn close(&mut self) -> Result<(), Error> {
        Ok(())
    }

    /// The exit summary, printed as "NAME: SUMMARY".
    fn summary(&self) -> String;
}

/// The command line of node `N`: the shared flags and the node's own.
#[derive(Parser)]
struct Cli<A: Args> {
    #[command(flatten)]
    common: ProcessArgs,
    #[command(flatten)]
    node: A,
}

/// The `main` of node `N`, with `about` as the first line of its `--help`.
pub fn run<N: Node>(about: &'static str) -> std::process::ExitCode {
    run_main(N::NAME, || {
        let matches = Cli::<N::Args>::command()
            .name(N::NAME)
            .about(about)
            .version(env!("CARGO_PKG_VERSION"))
            .get_matches();
        let cli = Cli::<N::Args>::from_arg_matches(&matches)?;
        let prepared = N::prepare(cli.node)?;
        let (ctx, mut heartbeat) = cli.common.start(N::NAME)?;
        let mut node = N::open(&ctx, &cli.common, prepared)?;
        drive(&ctx, &mut heartbeat, &mut node)
    })
}

/// The loop of every node: wait, handle, maintain, heartbeat; until shutdown or the node is
/// finished; then the STOPPING heartbeat and the summary.
fn drive<N: Node>(
    ctx: &Context,
    heartbeat: &mut HeartbeatSender,
    node: &mut N,
) -> Result<(), Error> {
    let ran = (|| {
        while !shutdown::requested() && !node.finished() {
            if node.wait(MAX_SLEEP)? {
                node.on_wake()?;
            }
            node.after(ctx)?;
            ctx.maintain()?;
            if node.heartbeat_due() {
                heartbeat.send_now(node.state(), node.ticks(), node.counters())?;
            } else {
                heartbeat.maybe_send(node.state(), node.ticks(), node.counters())?;
            }
        }
        Ok::<(), Error>(())
    })();
    // Closed also after a failed pass: a recorder's file gets its footer either way.
    let closed = node.close();
    heartbeat.send_now(process_state::STOPPING, node.ticks(), node.counters())?;
    ran?;
    closed?;
    println!("{}: {}", ctx.name, node.summary());
    Ok(())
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
