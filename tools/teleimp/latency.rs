//! `teleimp latency`: the robot loop's latency (measurement received -> answer sent) from
//! trace/loop, with deadline misses and robot-sim's count of late and missing answers.

use std::collections::HashMap;
use std::io::Write;
use std::time::{Duration, Instant};

use ipc_types::services::{HEARTBEAT, TRACE_LOOP};
use ipc_types::{robot_sim_counters as rc, Heartbeat, LoopTrace};
use teleimp_runtime::{shutdown, Context};

/// Percentile of sorted `v` by the nearest-rank method.
pub fn percentile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    // The small epsilon keeps p * n exact where it is an integer (0.999 * 1000 is not, in f64).
    let rank = (p / 100.0 * sorted.len() as f64 - 1e-9).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

pub fn latency(prefix: &str, seconds: f64) -> Result<(), Box<dyn std::error::Error>> {
    crate::with_node("latency", prefix, |ctx| measure(ctx, prefix, seconds))
}

fn measure(ctx: &Context, prefix: &str, seconds: f64) -> Result<(), Box<dyn std::error::Error>> {
    let traces = ctx.subscriber::<LoopTrace>(&TRACE_LOOP)?;
    let heartbeats = ctx.subscriber::<Heartbeat>(&HEARTBEAT)?;
    let waitset = ctx.waitset()?;
    let _g1 = waitset
        .attach_notification(&traces)
        .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?;
    let _g2 = waitset
        .attach_notification(&heartbeats)
        .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?;

    let mut latencies: Vec<u64> = Vec::with_capacity((seconds * 1100.0) as usize);
    let mut first: Option<LoopTrace> = None;
    let mut last: Option<LoopTrace> = None;
    let mut lost_traces = 0u64;
    let mut sims: HashMap<u64, (Heartbeat, Heartbeat)> = HashMap::new();
    let t0 = Instant::now();
    let end = t0 + Duration::from_secs_f64(seconds);
    let mut next_progress = 1;
    eprint!("measuring the robot loop for {seconds} s ");
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        if shutdown::requested() {
            break;
        }
        waitset
            .wait_and_process_once_with_timeout(
                |_| iceoryx2::prelude::CallbackProgression::Continue,
                left.min(Duration::from_millis(100)),
            )
            .map_err(|e| format!("WaitSet failed: {e:?}"))?;
        traces.receive_all(|t| {
            if let Some(prev) = last {
                lost_traces += t.header.seq.saturating_sub(prev.header.seq + 1);
            }
            first.get_or_insert(*t);
            last = Some(*t);
            latencies.push(t.latency_ns);
        })?;
        heartbeats.receive_all(|h| {
            if h.name() == "robot-sim" {
                sims.entry(h.pid)
                    .and_modify(|e| e.1 = *h)
                    .or_insert((*h, *h));
            }
        })?;
        if t0.elapsed().as_secs() >= next_progress {
            next_progress += 1;
            eprint!(".");
            let _ = std::io::stderr().flush();
        }
    }
    eprintln!();
    let (Some(first), Some(last)) = (first, last) else {
        return Err(format!(
            "no trace/loop sample of graph '{prefix}' in {seconds} s: is fri-bridge running and a robot sending?"
        )
        .into());
    };
    latencies.sort_unstable();
    let us = |ns: u64| ns as f64 / 1000.0;
    let span = (last.recv_ns - first.recv_ns) as f64 * 1e-9;
    println!(
        "loop latency (measurement received -> answer sent), {} ticks over {:.1} s ({:.0} Hz):",
        latencies.len(),
        span,
        (latencies.len().saturating_sub(1)) as f64 / span.max(1e-9)
    );
    println!("  p50 {:>8.1} us", us(percentile(&latencies, 50.0)));
    println!("  p90 {:>8.1} us", us(percentile(&latencies, 90.0)));
    println!("  p99 {:>8.1} us", us(percentile(&latencies, 99.0)));
    println!("  p99.9 {:>6.1} us", us(percentile(&latencies, 99.9)));
    println!("  max {:>8.1} us", us(*latencies.last().unwrap_or(&0)));
    println!(
        "deadline misses (solver later than the budget): {}",
        last.deadline_misses - first.deadline_misses
    );
    println!("trace samples not seen by this reader: {lost_traces}");
    if sims.is_empty() {
        println!("robot-sim: no heartbeat seen (real robot?)");
    }
    for (pid, (a, b)) in sims {
        println!(
            "robot-sim (pid {pid}): {} late and {} missing answers during the window ({} late, {} missing since start)",
            b.counters[rc::LATE] - a.counters[rc::LATE],
            b.counters[rc::MISSING] - a.counters[rc::MISSING],
            b.counters[rc::LATE],
            b.counters[rc::MISSING],
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::percentile;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<u64> = (1..=1000).collect();
        assert_eq!(percentile(&v, 50.0), 500);
        assert_eq!(percentile(&v, 99.9), 999);
        assert_eq!(percentile(&v, 100.0), 1000);
        assert_eq!(percentile(&[7], 99.0), 7);
        assert_eq!(percentile(&[], 50.0), 0);
    }
}
