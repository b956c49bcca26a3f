//! `teleimp status`: one line per process of the graph, from the heartbeats.

use std::time::Duration;

use ipc_types::{monotonic_ns, process_state};

use crate::supervisor::heartbeats_for;

pub fn status(prefix: &str) -> Result<(), Box<dyn std::error::Error>> {
    // Three heartbeat periods: every live process is heard from at least twice.
    let seen = crate::with_node("status", prefix, |ctx| {
        heartbeats_for(ctx, Duration::from_millis(300))
    })?;
    if seen.is_empty() {
        return Err(
            format!("no process of graph '{prefix}' sent a heartbeat within 300 ms").into(),
        );
    }
    let mut rows: Vec<_> = seen.values().collect();
    rows.sort_by_key(|h| (h.name(), h.pid));
    let now = monotonic_ns();
    println!(
        "{:<20} {:>8} {:<9} {:>10} {:>9} {:>10}",
        "PROCESS", "PID", "STATE", "RATE", "AGE", "UPTIME"
    );
    for h in rows {
        println!(
            "{:<20} {:>8} {:<9} {:>7.1} Hz {:>6} ms {:>8.1} s",
            h.name(),
            h.pid,
            process_state::name(h.state),
            h.rate_hz,
            now.saturating_sub(h.header.stamp_ns) / 1_000_000,
            h.uptime_ns as f64 * 1e-9,
        );
    }
    Ok(())
}
