//! The CLI's side of the control channel of a running `teleimp up`: `down`, `restart`,
//! `swap`, `engage`, `disengage` and `logs` send their request
//! ([`teleimp_supervisor::client`]) and print the answer.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ipc_types::control::{command, put_text, text, ControlRequest, ControlResponse};
use ipc_types::{fri_state, FriBridgeCounters};
use teleimp_runtime::{alive_nodes, iceoryx_config, release_domain};
use teleimp_supervisor::client::{request, RESTART_REQUEST, SHORT_REQUEST, SWAP_REQUEST};
use teleimp_supervisor::{alive, lock};

pub type Error = Box<dyn std::error::Error>;

/// Runs `req` against the running supervisor; an error if none runs or it refused.
pub fn control(
    prefix: &str,
    req: ControlRequest,
    timeout: Duration,
) -> Result<ControlResponse, Error> {
    let what = command::name(req.command);
    let resp = crate::with_node(what, prefix, |ctx| request(ctx, req, timeout))?
        .ok_or_else(|| format!("no supervisor of graph '{prefix}' is running"))?;
    if resp.ok != 1 {
        return Err(format!("{what} refused: {}", text(&resp.message)).into());
    }
    Ok(resp)
}

/// `teleimp down`: asks the graph's supervisor to stop and waits until it has.
pub fn down(prefix: &str, timeout: Duration) -> Result<(), Error> {
    let req = ControlRequest {
        command: command::DOWN,
        ..Default::default()
    };
    let resp = control(prefix, req, SHORT_REQUEST)?;
    let pid = resp.supervisor_pid;
    println!("teleimp down: the supervisor of graph '{prefix}' (pid {pid}) is stopping the graph");
    let t0 = Instant::now();
    while alive(pid) {
        if t0.elapsed() > timeout {
            return Err(format!(
                "the supervisor (pid {pid}) did not stop within {} s",
                timeout.as_secs()
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The supervisor released the domain; this catches what a crash would have left.
    let report = release_domain(&iceoryx_config(prefix)?)?;
    println!(
        "teleimp down: graph '{prefix}' stopped in {} ms; iceoryx2: {report}",
        t0.elapsed().as_millis()
    );
    Ok(())
}

/// How long `down --force` gives a process after SIGTERM before SIGKILL.
const TERM_GRACE: Duration = Duration::from_secs(3);

/// `teleimp down --force`: ends graph `prefix` whether or not a supervisor answers. A
/// supervisor that holds the graph's lock is asked as by `down`, and killed (SIGKILL; its
/// processes then get SIGTERM by PR_SET_PDEATHSIG) if it does not stop within `timeout`;
/// every process still alive with a node in the graph's iceoryx2 domain (a process that
/// outlived its supervisor, a recorder) gets SIGTERM, then SIGKILL after [`TERM_GRACE`];
/// last the domain's files are removed.
pub fn down_force(prefix: &str, timeout: Duration) -> Result<(), Error> {
    let t0 = Instant::now();
    if let Some(pid) = lock::holder(prefix)? {
        match down(prefix, timeout) {
            Ok(()) => return Ok(()),
            Err(e) => eprintln!("teleimp down: {e}; forcing"),
        }
        if let Some(pid) = lock::holder(prefix)?.filter(|p| *p != 0).or(Some(pid)) {
            let pid = pid as u64;
            println!("teleimp down: SIGKILL to the supervisor (pid {pid})");
            signal(pid, libc::SIGKILL);
            wait_ended(&[pid], TERM_GRACE);
        }
    }
    let config = iceoryx_config(prefix)?;
    let me = std::process::id() as u64;
    let pids: Vec<u64> = alive_nodes(&config)?
        .into_iter()
        .filter(|(_, pid)| *pid != 0 && *pid != me)
        .map(|(name, pid)| {
            println!("teleimp down: SIGTERM to {name} (pid {pid})");
            pid
        })
        .collect();
    for &pid in &pids {
        signal(pid, libc::SIGTERM);
    }
    for pid in wait_ended(&pids, TERM_GRACE) {
        println!("teleimp down: SIGKILL to pid {pid} (still alive after SIGTERM)");
        signal(pid, libc::SIGKILL);
    }
    wait_ended(&pids, TERM_GRACE);
    let report = release_domain(&config)?;
    println!(
        "teleimp down: graph '{prefix}' cleaned in {} ms; iceoryx2: {report}",
        t0.elapsed().as_millis()
    );
    Ok(())
}

fn signal(pid: u64, sig: libc::c_int) {
    // SAFETY: kill(2) has no memory effects; a pid that is gone gives ESRCH, ignored.
    unsafe { libc::kill(pid as libc::pid_t, sig) };
}

/// Waits until every process of `pids` has ended or `within` passed; returns those alive.
fn wait_ended(pids: &[u64], within: Duration) -> Vec<u64> {
    let t0 = Instant::now();
    loop {
        let left: Vec<u64> = pids.iter().copied().filter(|&p| alive(p)).collect();
        if left.is_empty() || t0.elapsed() > within {
            return left;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `teleimp restart NAME`.
pub fn restart(prefix: &str, name: &str) -> Result<(), Error> {
    let mut req = ControlRequest {
        command: command::RESTART,
        ..Default::default()
    };
    put_text(&mut req.name, name);
    let resp = control(prefix, req, RESTART_REQUEST)?;
    println!("teleimp restart: {}", text(&resp.message));
    Ok(())
}

/// `teleimp swap NAME`: the paths are made absolute here (the supervisor runs elsewhere)
/// and checked before the request is sent; prints the swap's timeline.
pub fn swap(
    prefix: &str,
    name: &str,
    binary: Option<PathBuf>,
    config: Option<PathBuf>,
    tolerance: f64,
) -> Result<(), Error> {
    teleimp_config::Range::open(0.0, 1.0, "").flag("tolerance", tolerance)?;
    let absolute = |p: PathBuf, what: &str| -> Result<String, Error> {
        let p = std::fs::canonicalize(&p).map_err(|e| format!("--{what} {}: {e}", p.display()))?;
        Ok(p.display().to_string())
    };
    let mut req = ControlRequest {
        command: command::SWAP,
        tolerance,
        ..Default::default()
    };
    put_text(&mut req.name, name);
    if let Some(b) = binary {
        put_text(&mut req.binary, &absolute(b, "binary")?);
    }
    if let Some(c) = config {
        put_text(&mut req.config, &absolute(c, "config")?);
    }
    let t0 = Instant::now();
    let resp = control(prefix, req, SWAP_REQUEST)?;
    println!("teleimp swap {name}:\n{}", text(&resp.message));
    println!(
        "teleimp swap: done in {:.1} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}

/// `teleimp logs NAME`: prints the process's log of the running graph.
pub fn logs(prefix: &str, name: &str) -> Result<(), Error> {
    let req = ControlRequest {
        command: command::STATUS,
        ..Default::default()
    };
    let resp = control(prefix, req, SHORT_REQUEST)?;
    let records = &resp.processes[..resp.n_processes as usize];
    let r = records
        .iter()
        .find(|r| text(&r.name) == name)
        .ok_or_else(|| format!("no process '{name}' in graph '{prefix}'"))?;
    let path = text(&r.log);
    if path.is_empty() {
        return Err(format!("'{name}' is not started by the supervisor: it has no log").into());
    }
    // Copied through, not read whole: a log grows for as long as its process runs.
    let mut file = std::fs::File::open(&path).map_err(|e| format!("cannot read {path}: {e}"))?;
    println!("==> {path} <==");
    let mut out = std::io::stdout().lock();
    std::io::copy(&mut file, &mut out).map_err(|e| format!("cannot copy {path}: {e}"))?;
    Ok(())
}

/// The fri-bridge of the graph, from a STATUS answer: its name and counters.
fn bridge_counters(prefix: &str) -> Result<(String, FriBridgeCounters), Error> {
    let req = ControlRequest {
        command: command::STATUS,
        ..Default::default()
    };
    let resp = control(prefix, req, SHORT_REQUEST)?;
    resp.processes[..resp.n_processes as usize]
        .iter()
        .find(|r| r.heartbeat.kind == <FriBridgeCounters as ipc_types::HeartbeatCounters>::KIND)
        .map(|r| {
            (
                text(&r.name),
                r.heartbeat.counters_as::<FriBridgeCounters>(),
            )
        })
        .ok_or_else(|| format!("graph '{prefix}' has no fri-bridge that sends heartbeats").into())
}

/// `teleimp engage` / `teleimp disengage`: asks the graph's fri-bridge to ramp, then
/// follows its heartbeat until the engagement is there (or says why it is not moving).
pub fn engage(prefix: &str, engage: bool, ramp_s: Option<f64>) -> Result<(), Error> {
    if let Some(reason) = ramp_s.and_then(|r| teleimp_bridge::ENGAGE_RAMP_S.refusal(r)) {
        return Err(format!("--ramp-s {reason}").into());
    }
    let what = if engage { "engage" } else { "disengage" };
    let (_, before) = bridge_counters(prefix)?;
    let req = ControlRequest {
        command: if engage {
            command::ENGAGE
        } else {
            command::DISENGAGE
        },
        ramp_s: ramp_s.unwrap_or(0.0),
        ..Default::default()
    };
    let resp = control(prefix, req, SHORT_REQUEST)?;
    println!("teleimp {what}: {}", text(&resp.message));
    let goal = if engage { 1000 } else { 0 };
    let t0 = Instant::now();
    let limit = Duration::from_secs_f64(ramp_s.unwrap_or(teleimp_bridge::ENGAGE_RAMP_S.hi) + 5.0);
    let mut shown = u64::MAX;
    loop {
        std::thread::sleep(Duration::from_millis(100));
        let (name, c) = bridge_counters(prefix)?;
        let taken = c.engage_requests > before.engage_requests;
        if taken && c.engaged_permille != shown {
            shown = c.engaged_permille;
            let mode = if c.fri_state == fri_state::COMMAND {
                ""
            } else {
                " (the robot is not in command mode: the ramp waits)"
            };
            println!(
                "teleimp {what}: {name} at {:.1} % after {:.1} s{mode}",
                c.engaged_permille as f64 / 10.0,
                t0.elapsed().as_secs_f64()
            );
        }
        if taken && c.engaged_permille == goal {
            return Ok(());
        }
        if t0.elapsed() > limit {
            return Err(if taken {
                format!(
                    "{name} is at {:.1} % after {:.0} s: is the robot in command mode with its \
                     drives on? (teleimp status)",
                    c.engaged_permille as f64 / 10.0,
                    limit.as_secs_f64()
                )
            } else {
                format!(
                    "{name} did not take the request within {:.0} s",
                    limit.as_secs_f64()
                )
            }
            .into());
        }
    }
}
