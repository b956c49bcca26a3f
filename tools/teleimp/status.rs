//! `teleimp status`: one line per process of the graph, from the supervisor's view (its
//! health, restarts and log) and each process's newest heartbeat.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use ipc_types::control::{command, health, text, ControlRequest, ProcessRecord};
use ipc_types::services::HEARTBEAT;
use ipc_types::{monotonic_ns, process_state, Heartbeat};
use teleimp_runtime::Context;
use teleimp_supervisor::alive;
use teleimp_supervisor::client::{request, SHORT_REQUEST};

pub fn status(prefix: &str) -> Result<(), Box<dyn std::error::Error>> {
    let req = ControlRequest {
        command: command::STATUS,
        ..Default::default()
    };
    let (answer, heard) = crate::with_node("status", prefix, |ctx| {
        match request(ctx, req, SHORT_REQUEST)? {
            Some(resp) => Ok((Some(resp), HashMap::new())),
            // Without a supervisor, whatever sends heartbeats: three periods, so every live
            // process is heard from at least twice.
            None => Ok((None, heartbeats_for(ctx, Duration::from_millis(300))?)),
        }
    })?;
    let records: Vec<ProcessRecord> = match &answer {
        Some(resp) => resp.processes[..resp.n_processes as usize].to_vec(),
        None if heard.is_empty() => {
            return Err(format!(
                "no supervisor of graph '{prefix}' answered and no process sent a heartbeat \
                 within 300 ms"
            )
            .into())
        }
        None => {
            println!("(no supervisor answered: processes heard on system/heartbeat)");
            let mut hbs: Vec<_> = heard.into_values().collect();
            hbs.sort_by_key(|h| (h.name(), h.pid));
            hbs.into_iter()
                .map(|hb| ProcessRecord {
                    name: hb.name,
                    pid: hb.pid,
                    health: health::ALIVE,
                    uptime_ns: hb.uptime_ns,
                    heartbeat_age_ns: monotonic_ns().saturating_sub(hb.header.stamp_ns),
                    heartbeat: hb,
                    ..Default::default()
                })
                .collect()
        }
    };
    println!(
        "{:<20} {:>8} {:<8} {:<9} {:>9} {:>8} {:>10} {:>8}  DETAILS",
        "PROCESS", "PID", "HEALTH", "STATE", "UPTIME", "RESTARTS", "RATE", "AGE"
    );
    for r in &records {
        let h = &r.heartbeat;
        let has_hb = r.heartbeat_age_ns != u64::MAX;
        println!(
            "{:<20} {:>8} {:<8} {:<9} {:>7.1} s {:>8} {:>7.1} Hz {:>8}  {}",
            text(&r.name),
            r.pid,
            health::name(r.health),
            if has_hb {
                process_state::name(h.state)
            } else {
                "-"
            },
            r.uptime_ns as f64 * 1e-9,
            r.restarts,
            h.rate_hz,
            if has_hb {
                format!("{} ms", r.heartbeat_age_ns / 1_000_000)
            } else {
                "-".into()
            },
            if has_hb { details(h) } else { String::new() },
        );
        let last = text(&r.last_error);
        if !last.is_empty() {
            println!("    last error: {last}");
        }
    }
    Ok(())
}

/// The heartbeat's counters by name, of the kind it says it carries.
fn details(h: &Heartbeat) -> String {
    h.named_counters()
        .map(|(name, v)| format!("{} {v}", name.replace('_', " ")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Newest heartbeat per pid seen within `window`, of processes still alive.
fn heartbeats_for(
    ctx: &Context,
    window: Duration,
) -> Result<HashMap<u64, Heartbeat>, Box<dyn std::error::Error>> {
    let sub = ctx.subscriber::<Heartbeat>(&HEARTBEAT)?;
    let waitset = ctx.waitset()?;
    let _g = waitset
        .attach_notification(&sub)
        .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?;
    let mut seen = HashMap::new();
    let end = Instant::now() + window;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, left)
            .map_err(|e| format!("WaitSet failed: {e:?}"))?;
        sub.receive_all(|hb| {
            seen.insert(hb.pid, *hb);
        })?;
    }
    // Heartbeats of processes that have exited since are not news.
    seen.retain(|pid, _| alive(*pid));
    Ok(seen)
}
