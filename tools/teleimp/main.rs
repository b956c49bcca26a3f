//! teleimp: the one command-line tool of the Tele-Impedance stack.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};

mod calibrate;
mod control;
mod estimate;
mod experiment;
mod latency;
mod model;
mod record;
mod rerun;
mod status;

use teleimp_supervisor::graph;

/// Run, watch and measure the teleimp process graph.
///
/// Every command works on one graph, chosen by --prefix (or TELEIMP_PREFIX): several graphs
/// (or test runs) can share a machine without seeing each other.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// Graph prefix: service-name prefix and iceoryx2 file prefix of the graph.
    #[arg(long, global = true, env = ipc_types::services::PREFIX_ENV, default_value = "")]
    prefix: String,
    /// Site of a graph split over two sites ([graph] site: its own iceoryx2 domain), e.g.
    /// `--site robot status` for the robot site's graph; `up` takes it from the graph file.
    #[arg(long, global = true, env = ipc_types::services::SITE_ENV, default_value = "")]
    site: String,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Fit an operator's stiffness model (eq. 1-2) from calibration sessions and write
    /// configs/operator/NAME.toml.
    ///
    /// The sessions are raw EMG (CSV files, or simulated with --simulate SEED) run through
    /// the estimator's envelope chain. Prints the residuals of the fits and, for simulated
    /// sessions, the model's error on a fresh session against the simulated truth.
    Calibrate(calibrate::CalibrateArgs),
    /// Run the stiffness estimator's pipeline offline on a CSV of raw EMG.
    Estimate(estimate::EstimateArgs),
    /// The paper's experiments, in process and deterministic (no graph needed).
    #[command(subcommand)]
    Experiment(experiment::Experiment),
    /// Start the processes of a graph and supervise them until Ctrl-C or `teleimp down`.
    ///
    /// Without GRAPH, runs the embedded simulated graph (configs/graphs/sim.toml):
    /// robot-sim and fri-bridge exchanging FRI datagrams at 1 kHz on loopback. The graph is
    /// checked completely (keys, values, programs) before anything starts.
    Up {
        /// Graph file (TOML).
        graph: Option<PathBuf>,
        /// Only check the graph file and print what would start.
        #[arg(long)]
        check: bool,
        /// Add N to every port of the graph ([graph.ports]: FRI, robot, Net F/T), to run a
        /// second graph beside the first under another --prefix.
        #[arg(long, value_name = "N", default_value_t = 0)]
        port_offset: u16,
    },
    /// Stop the running graph: processes in reverse start order, then the supervisor.
    Down {
        /// Seconds to wait for the supervisor to finish.
        #[arg(long, default_value_t = 30)]
        timeout: u64,
        /// Also without a supervisor that answers: kill it if it does not stop in time,
        /// end every process still in the graph's iceoryx2 domain (SIGTERM, then SIGKILL),
        /// and remove the domain's files (what a `teleimp up` killed with SIGKILL leaves).
        #[arg(long)]
        force: bool,
    },
    /// Print a table of the graph's processes: pid, health, state, uptime, restarts, loop
    /// rate, heartbeat age, and the last error line of each log.
    Status,
    /// Stop a process of the running graph and start it again.
    Restart {
        /// The process's name in the graph.
        name: String,
    },
    /// Replace a process of the running graph (the stiffness estimator) by a new instance
    /// that takes over its stream without a gap; prints the swap's timeline.
    ///
    /// The candidate starts in standby, warms up on the EMG history and must agree with the
    /// running instance before the handover; if it fails, the running one stays.
    Swap {
        /// The process's name in the graph.
        name: String,
        /// The candidate's program (default: the running one's).
        #[arg(long)]
        binary: Option<PathBuf>,
        /// The candidate's configuration (operator) file, passed as --config.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Largest accepted relative difference of K_h between candidate and running
        /// instance.
        #[arg(long, default_value_t = teleimp_supervisor::DEFAULT_TOLERANCE)]
        tolerance: f64,
    },
    /// Blend fri-bridge from mirroring the robot to the solvers' targets, without a step.
    ///
    /// A real robot's graph (configs/graphs/lwr4.toml) starts the bridge disengaged: the
    /// KRC enters command mode with the bridge only mirroring. This ramps position and
    /// stiffness over --ramp-s (default the bridge's engage_ramp_s, 2 s) and waits until
    /// the bridge reports it engaged; the ramp advances only while the robot is in command
    /// mode with its drives on.
    Engage {
        /// The ramp, s (0.1..=60).
        #[arg(long, value_name = "S")]
        ramp_s: Option<f64>,
    },
    /// Blend fri-bridge back from the solvers' targets to mirroring the robot (the inverse
    /// of `engage`), and wait until it mirrors.
    Disengage {
        /// The ramp, s (0.1..=60).
        #[arg(long, value_name = "S")]
        ramp_s: Option<f64>,
    },
    /// Print the log (stdout and stderr) of a process of the running graph.
    Logs {
        /// The process's name in the graph.
        name: String,
    },
    /// Measure the robot loop over a window: each hop's latency, and what the robot saw.
    ///
    /// From the stamps in trace/loop: robot -> bridge woken -> state published -> each
    /// solver woken -> computed -> read by the bridge -> answer ready -> sent (p50, p99,
    /// p99.9, max), the solvers' compute time and the deadline misses. From robot-sim's
    /// trace/robot: the answer round trip by kernel stamps, late and missing answers,
    /// robot-sim's own overruns, quality changes and drops to monitor mode with their times.
    /// --baseline also runs a plain iceoryx2 ping-pong between two helper processes at 1 kHz
    /// in the same window and prints the loop's ratio to it. --json prints one object.
    Latency(latency::LatencyArgs),
    /// Print the robot model at one configuration: pose and Jacobian of a frame, gravity
    /// torques tau_g, their derivative H = d tau_g/dq and the mass matrix M.
    ///
    /// The same numbers the controllers compute (teleimp-robot-model), from the shipped
    /// LWR 4+ URDF or --urdf, all in the base frame. tau_g is the torque that holds the
    /// robot against gravity; Jacobian rows are vx vy vz wx wy wz. No graph is involved.
    Model(model::ModelArgs),
    /// Record every service of the graph into an MCAP file (ros2msg schemas, CDR messages)
    /// that Foxglove and the Python mcap-ros2-support packages decode.
    ///
    /// Runs the recorder (processes/recorder) in this terminal with these flags (`teleimp
    /// record --help` shows them) until Ctrl-C, SIGTERM or --seconds, then prints per
    /// service the messages, their rate and the losses. Offline, on recordings: --recover
    /// FILE [--out OUT] rebuilds a recording whose recorder died; --schemas prints the
    /// ros2msg schema of every sample type; --export-msgs DIR writes them as the ROS 2
    /// package teleimp_msgs.
    #[command(disable_help_flag = true)]
    Record(Forwarded),
    /// Publish a recording's samples on their services with the original pacing (or
    /// faster), e.g. recorded EMG into a fresh graph's stiffness-estimator: runs the replay
    /// process (processes/replay) in this terminal (`teleimp replay --help`).
    #[command(disable_help_flag = true)]
    Replay(Forwarded),
    /// Feed a recording's solver inputs through the solvers again, in process, and compare
    /// every recorded target to the bit.
    ///
    /// Each JointTarget (and each state a solver handled without one, solver/*/idle) names
    /// the inputs it used: the robot/state, the motion-capture frames, the stiffness
    /// estimate and the command it read. These go through the same shell and solvers the
    /// processes run (teleimp_control::shell), with the recording's configurations, at the
    /// times the process was woken. Targets are compared from the first engagement the
    /// recording holds (a solver's state begins there). Names the first divergence
    /// (service, seq, field); exits 1 if there is one. A hot swap of the estimator changes
    /// nothing: its estimates are inputs.
    Rerun(rerun::RerunArgs),
    /// Serve the running graph to Foxglove (or Lichtblick) over its WebSocket protocol on
    /// 127.0.0.1: runs the viz process (processes/viz) in this terminal (`teleimp viz
    /// --help`). Every service with the recorder's schemas, decimated (default 100 Hz),
    /// plus the arm's frames, the stiffness ellipsoids and the force arrow. Layout:
    /// tools/foxglove/teleimp-layout.json.
    #[command(disable_help_flag = true)]
    Viz(Forwarded),
    /// One site's end of the link between the two sites of a graph: runs site-link
    /// (processes/site-link) in this terminal (`teleimp link --help`). It relays the
    /// services of the link file ([graph] link) to and from the other site over zenoh,
    /// with iceoryx2's own tunnel, measures the other host's clock offset and the round
    /// trip (link/clock), and reports every sample that arrives with its delay
    /// (link/arrivals, shown by `teleimp latency`). In a graph, the process is site-link.
    #[command(disable_help_flag = true)]
    Link(Forwarded),
}

/// The flags of a graph process run from the CLI, passed on as they are.
#[derive(clap::Args, Debug)]
struct Forwarded {
    /// The program's flags (`--help` for its own).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    args: Vec<OsString>,
}

/// A program of the graph, found as the supervisor finds it (next to this executable,
/// then on PATH).
pub fn sibling(binary: &str) -> Result<PathBuf, Box<dyn std::error::Error>> {
    Ok(graph::resolve_binary(binary, Path::new("."))?)
}

/// Becomes the graph process `binary` with `args`, in the graph `prefix` (the site is in
/// the environment already): its output, signals and exit status are the command's.
fn exec_process(binary: &str, args: &[OsString], prefix: &str) -> Box<dyn std::error::Error> {
    use std::os::unix::process::CommandExt;
    let path = match sibling(binary) {
        Ok(p) => p,
        Err(e) => return e,
    };
    let e = std::process::Command::new(&path)
        .args(args)
        .env(ipc_types::services::PREFIX_ENV, prefix)
        .exec();
    format!("cannot run {}: {e}", path.display()).into()
}

/// Runs `f` with a short-lived node of the CLI in the graph `prefix`, then, with that node
/// gone, releases the graph's iceoryx2 domain if no process of it is left (so a `status` of
/// a stopped graph leaves nothing behind).
pub fn with_node<T>(
    what: &str,
    prefix: &str,
    f: impl FnOnce(&teleimp_runtime::Context) -> Result<T, Box<dyn std::error::Error>>,
) -> Result<T, Box<dyn std::error::Error>> {
    let result = {
        let ctx = teleimp_runtime::Context::new(
            &format!("teleimp-{what}-{}", std::process::id()),
            prefix,
        )?;
        f(&ctx)
    };
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(prefix)?)?;
    result
}

/// Makes `site` the process's site: every iceoryx2 domain it opens, and its children's, is
/// that site's (teleimp_runtime::iceoryx_config reads it from the environment).
fn enter_site(site: &str) -> Result<(), ipc_types::services::NameError> {
    ipc_types::services::validate_site(site)?;
    // Before any thread is started: nothing reads the environment concurrently.
    std::env::set_var(ipc_types::services::SITE_ENV, site);
    Ok(())
}

fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    ipc_types::services::validate_prefix(&cli.prefix)?;
    enter_site(&cli.site)?;
    match cli.command {
        Cmd::Up {
            graph,
            check,
            port_offset,
        } => {
            let g = graph::load(graph.as_deref(), port_offset)?;
            let site = &g.settings.site;
            if !cli.site.is_empty() && !site.is_empty() && cli.site != *site {
                return Err(format!(
                    "--site {}, but {} is the site '{site}'",
                    cli.site,
                    g.origin.display()
                )
                .into());
            }
            if !site.is_empty() {
                enter_site(site)?;
            }
            if check {
                println!("{}: ok", g.origin.display());
                for (p, bin) in &g.processes {
                    println!("  {:<20} {} {}", p.name, bin.display(), p.args.join(" "));
                }
                if let Some(link) = &g.link {
                    println!(
                        "  site '{site}' of {}, linked to '{}':",
                        link.origin.display(),
                        link.other(site)
                    );
                    for c in &link.services {
                        let way = if c.from == *site { "out" } else { "in " };
                        println!("    {way} {} (from {})", c.spec.name, c.from);
                    }
                }
                if !g.settings.checklist.is_empty() {
                    println!("bring-up checklist:");
                    for (i, step) in g.settings.checklist.iter().enumerate() {
                        println!("  {:>2}. {step}", i + 1);
                    }
                }
                return Ok(());
            }
            teleimp_supervisor::up(g, &cli.prefix)
        }
        Cmd::Down { timeout, force } => {
            let timeout = Duration::from_secs(timeout);
            if force {
                control::down_force(&cli.prefix, timeout)
            } else {
                control::down(&cli.prefix, timeout)
            }
        }
        Cmd::Status => status::status(&cli.prefix),
        Cmd::Restart { name } => control::restart(&cli.prefix, &name),
        Cmd::Swap {
            name,
            binary,
            config,
            tolerance,
        } => control::swap(&cli.prefix, &name, binary, config, tolerance),
        Cmd::Logs { name } => control::logs(&cli.prefix, &name),
        Cmd::Engage { ramp_s } => control::engage(&cli.prefix, true, ramp_s),
        Cmd::Disengage { ramp_s } => control::engage(&cli.prefix, false, ramp_s),
        Cmd::Experiment(e) => experiment::run(e),
        Cmd::Calibrate(a) => calibrate::run(a),
        Cmd::Estimate(a) => estimate::run(a),
        Cmd::Latency(args) => {
            teleimp_config::Range::above(0.0, 3600.0, "s").flag("seconds", args.seconds)?;
            latency::latency(&cli.prefix, &args)
        }
        Cmd::Model(args) => model::model(args),
        Cmd::Record(f) => match record::offline(&f.args) {
            Some(done) => done,
            None => Err(exec_process("recorder", &f.args, &cli.prefix)),
        },
        Cmd::Viz(f) => Err(exec_process("viz", &f.args, &cli.prefix)),
        Cmd::Link(f) => Err(exec_process("site-link", &f.args, &cli.prefix)),
        Cmd::Replay(f) => Err(exec_process("replay", &f.args, &cli.prefix)),
        Cmd::Rerun(args) => rerun::run(args),
    }
}

fn main() -> ExitCode {
    // Output piped into `head` ends the command quietly, as for any Unix tool, instead of
    // a panic on the first print after the pipe closed.
    // SAFETY: restores the default disposition of one signal before any thread starts.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("teleimp: {e}");
            ExitCode::FAILURE
        }
    }
}
