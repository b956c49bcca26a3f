//! `teleimp up`: the supervisor's whole run. Starts the graph, then one WaitSet loop wakes
//! on heartbeats, child exits, control requests and a 100 ms tick, and runs a supervision
//! round and the pending requests; Ctrl-C, SIGTERM, `teleimp down` or a critical process's
//! end stops the graph in order, and the graph's iceoryx2 resources are released.

use std::io::Write;
use std::time::{Duration, Instant};

use teleimp_runtime::{alive_nodes, iceoryx_config, release_domain, shutdown, Context};

use crate::child::block_sigchld;
use crate::control::ControlServer;
use crate::error::Error;
use crate::graph::Graph;
use crate::lock;
use crate::logs;
use crate::supervise::{Ports, Sup};

/// Heartbeat (and iceoryx2 node) name of the supervisor.
pub const SUPERVISOR_NAME: &str = "supervisor";

/// How long a start waits for the processes of a killed supervisor to end (they get
/// SIGTERM from PR_SET_PDEATHSIG and stop within their shutdown time).
const LEFTOVER_WAIT: Duration = Duration::from_secs(3);

/// Runs `graph` under the prefix `prefix` until it is stopped; an error when it did not
/// start or a critical process stopped it. Nothing starts unless this is the prefix's only
/// supervisor ([`lock`]) and no process of an earlier run of it is still alive.
pub fn up(graph: Graph, prefix: &str) -> Result<(), Error> {
    // Before any thread exists (the signal handler's included), so that SIGCHLD reaches
    // only the signalfd.
    block_sigchld()?;
    let _lock = lock::acquire(prefix)?;
    clean_leftovers(&graph, prefix)?;
    let result = supervise(graph, prefix);
    // The supervisor's own node is gone now; the domain is released only if no node of the
    // graph is left.
    match release_domain(&iceoryx_config(prefix)?) {
        Ok(report) => println!("teleimp up: iceoryx2: {report}"),
        Err(e) => eprintln!("teleimp up: {e}"),
    }
    if result.is_ok() {
        println!("graph down");
    }
    result
}

/// Removes what a dead run of the graph left (a `teleimp up` killed with SIGKILL): its dead
/// nodes' resources and, with no node alive, the management segment. A live node named
/// like a process of this graph (or like the supervisor) would publish into it a second
/// time: the start is refused once [`LEFTOVER_WAIT`] has passed without it ending. Other
/// live nodes (a recorder, `teleimp status`) are left alone.
fn clean_leftovers(graph: &Graph, prefix: &str) -> Result<(), Error> {
    let config = iceoryx_config(prefix)?;
    let t0 = Instant::now();
    loop {
        let report = release_domain(&config)?;
        let clashing: Vec<_> = alive_nodes(&config)?
            .into_iter()
            .filter(|(name, _)| {
                name == SUPERVISOR_NAME || graph.processes.iter().any(|(p, _)| p.name == *name)
            })
            .collect();
        if clashing.is_empty() {
            if report.found_leftovers() {
                println!("teleimp up: leftovers of an earlier run of '{prefix}': {report}");
            }
            return Ok(());
        }
        if t0.elapsed() > LEFTOVER_WAIT {
            let list: Vec<_> = clashing
                .iter()
                .map(|(name, pid)| format!("{name} (pid {pid})"))
                .collect();
            return Err(format!(
                "graph '{prefix}' has no supervisor, but processes of it still run: {}; \
                 nothing was started: end them with `teleimp --prefix {prefix} down --force`",
                list.join(", ")
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn supervise(graph: Graph, prefix: &str) -> Result<(), Error> {
    let ctx = Context::new(SUPERVISOR_NAME, prefix)?;
    let ports = Ports::open(&ctx)?;
    let logs = logs::run_dir(prefix)?;
    println!(
        "teleimp up: graph {} ({} processes), prefix '{}', logs in {}",
        graph.origin.display(),
        graph.processes.len(),
        prefix,
        logs.display()
    );
    let mut sup = Sup::new(graph, &logs, ctx)?;
    let control = ControlServer::open(&sup)?;
    if let Err(e) = sup.start_all(&ports) {
        eprintln!("teleimp up: {e}");
        let n = sup.slots().iter().filter(|s| s.running()).count();
        eprintln!("teleimp up: stopping the {n} processes started so far");
        sup.request_stop("start-up failed");
        sup.stop_all();
        return Err("the graph did not start".into());
    }
    println!("graph up: stop it with Ctrl-C or `teleimp down`");
    std::io::stdout().flush()?;

    let supervised = {
        let ws = sup.context().waitset()?;
        let _guards = ports.attach(&ws)?;
        let _server = control.attach(&ws)?;
        let _tick = ws
            .attach_interval(Duration::from_millis(100))
            .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?;
        // An iceoryx2 failure ends supervision, but the graph is still stopped in order.
        teleimp_runtime::try_run_waitset(&ws, Duration::from_millis(100), |_| {
            sup.poll(&ports)?;
            control.serve(&mut sup, &ports)?;
            if sup.stop_reason().is_some() {
                shutdown::request();
            }
            Ok(())
        })
    };
    if let Err(e) = supervised {
        eprintln!("teleimp up: {e}");
    }
    let why = sup.stop_reason().unwrap_or("SIGINT/SIGTERM").to_string();
    sup.request_stop(&why);
    println!("teleimp up: stopping the graph ({why})");
    sup.send_stopping()?;
    sup.stop_all();
    if why.starts_with("critical") {
        return Err(format!("the graph was stopped: {why}").into());
    }
    Ok(())
}
