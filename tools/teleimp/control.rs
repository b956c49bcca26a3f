//! The CLI's side of the control channel of a running `teleimp up`: `down`, `restart`,
//! `swap` and `logs` send their request ([`teleimp_supervisor::client`]) and print the
//! answer.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ipc_types::control::{command, put_text, text, ControlRequest, ControlResponse};
use teleimp_runtime::{iceoryx_config, release_domain};
use teleimp_supervisor::alive;
use teleimp_supervisor::client::{request, RESTART_REQUEST, SHORT_REQUEST, SWAP_REQUEST};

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
    if !(tolerance > 0.0 && tolerance < 1.0) {
        return Err("--tolerance must be within 0..1".into());
    }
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
