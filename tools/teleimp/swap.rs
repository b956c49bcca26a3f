//! `teleimp swap NAME`: replaces a `hot_swap` process (the stiffness estimator) under the
//! running graph without a gap in its stream.
//!
//! 1. standby start: the candidate starts with `--standby`; it warms its filters from the
//!    EMG history and computes every estimate, publishing on estimator/standby only;
//! 2. warm-up: the supervisor compares the candidate's estimates with the running ones of
//!    the same seq (every instance numbers the estimate ending on EMG sample n as n / 2)
//!    until [`WARM_MATCHES`] in a row agree within the tolerance;
//! 3. handover at a sample boundary S a little ahead of both: the old instance publishes
//!    up to S, the candidate from S + 1 (estimator/control), so the consumers see one
//!    stream without a gap or a repeat, each sample carrying its producer's instance id;
//! 4. the old instance is stopped.
//!
//! A candidate that exits, stays silent or does not agree is stopped and the old instance
//! keeps publishing. Every step is timed and reported.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Child;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{ipc, WaitSet};
use ipc_types::control::{health, text, ControlRequest, ControlResponse};
use ipc_types::services::{STIFFNESS, STIFFNESS_STANDBY};
use ipc_types::{process_state, EstimatorCommand, StiffnessEstimate};
use teleimp_runtime::handover::Window;
use teleimp_runtime::Subscriber;

use crate::supervisor::{attach_common, describe, log_tail, reply, Error, Ports, Sup};

/// Estimates in a row that must agree before the handover (100 ms of the 1 kHz stream).
pub const WARM_MATCHES: u64 = 100;
/// Default largest relative difference ||K_candidate - K_running||_F / ||K_running||_F.
pub const DEFAULT_TOLERANCE: f64 = 1e-3;
/// How far ahead of the newest estimate the boundary is set, in estimates (ms): long
/// enough for the command to reach both instances before either gets there.
pub const HANDOVER_MARGIN: u64 = 50;
/// Estimates kept for matching (two seconds).
const KEEP: u64 = 2000;

/// The swap's events with their time since the standby start.
struct Timeline {
    t0: Instant,
    lines: Vec<String>,
}

impl Timeline {
    fn at(&mut self, what: &str) {
        let line = format!("+{:>6.1} ms  {what}", self.t0.elapsed().as_secs_f64() * 1e3);
        println!("  swap {line}");
        self.lines.push(line);
    }
}

/// Runs a SWAP request; the answer carries the timeline (also when it failed).
pub fn swap(sup: &mut Sup, ports: &Ports, req: &ControlRequest) -> ControlResponse {
    let mut tl = Timeline {
        t0: Instant::now(),
        lines: Vec::new(),
    };
    match run(sup, ports, req, &mut tl) {
        Ok(()) => reply(true, &tl.lines.join("\n")),
        Err(e) => {
            tl.at(&format!("swap failed: {e}"));
            reply(false, &tl.lines.join("\n"))
        }
    }
}

/// `args` with its configuration file replaced by `config` (`--config` and the
/// estimator's `--calibration` are the same flag).
pub fn with_config(args: &[String], config: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--config" || a == "--calibration" {
            it.next();
        } else if !(a.starts_with("--config=") || a.starts_with("--calibration=")) {
            out.push(a.clone());
        }
    }
    out.extend(["--config".to_string(), config.to_string()]);
    out
}

/// Relative Frobenius difference of two K_h.
pub fn relative_difference(a: &StiffnessEstimate, b: &StiffnessEstimate) -> f64 {
    let (mut d, mut n) = (0.0, 0.0);
    for (x, y) in a.k_h.iter().zip(&b.k_h) {
        d += (x - y) * (x - y);
        n += y * y;
    }
    (d / n.max(f64::MIN_POSITIVE)).sqrt()
}

/// The two streams as the supervisor sees them during a swap.
struct Streams {
    main: Subscriber<StiffnessEstimate>,
    side: Subscriber<StiffnessEstimate>,
    /// estimator/stiffness by seq, newest [`KEEP`].
    seen: BTreeMap<u64, StiffnessEstimate>,
    /// The candidate's estimator/standby estimates not matched yet.
    pending: BTreeMap<u64, StiffnessEstimate>,
    newest_side: u64,
}

impl Streams {
    fn drain(&mut self, candidate: u64) -> Result<(), Error> {
        let seen = &mut self.seen;
        self.main.receive_all(|e| {
            seen.insert(e.header.seq, *e);
        })?;
        let (pending, newest) = (&mut self.pending, &mut self.newest_side);
        self.side.receive_all(|e| {
            if e.instance == candidate {
                *newest = (*newest).max(e.header.seq);
                pending.insert(e.header.seq, *e);
            }
        })?;
        let newest_main = self.newest_main();
        self.seen = self.seen.split_off(&newest_main.saturating_sub(KEEP));
        Ok(())
    }

    fn newest_main(&self) -> u64 {
        self.seen.keys().next_back().copied().unwrap_or(0)
    }

    /// Relative differences of the candidate's estimates that now have a running
    /// counterpart, in seq order; forgets those that never will.
    fn matches(&mut self) -> Vec<f64> {
        let mut out = Vec::new();
        let seen = &self.seen;
        self.pending.retain(|seq, e| match seen.get(seq) {
            Some(m) => {
                out.push(relative_difference(e, m));
                false
            }
            None => seq + KEEP > seen.keys().next_back().copied().unwrap_or(0),
        });
        out
    }
}

fn run(sup: &mut Sup, ports: &Ports, req: &ControlRequest, tl: &mut Timeline) -> Result<(), Error> {
    let name = text(&req.name);
    let i = sup.slot_index(&name)?;
    let slot = &sup.slots[i];
    if !slot.spec.hot_swap {
        return Err(format!(
            "{name} does not support a hot swap (hot_swap = true in the graph); \
             `teleimp restart {name}` restarts it"
        )
        .into());
    }
    if slot.child.is_none() || slot.health != health::ALIVE {
        return Err(format!(
            "{name} is not running (health {})",
            health::name(slot.health)
        )
        .into());
    }
    let (old_pid, old_instance) = (slot.pid(), slot.instance);
    let binary = match text(&req.binary) {
        b if b.is_empty() => slot.binary.clone(),
        b => PathBuf::from(b),
    };
    let args = match text(&req.config) {
        c if c.is_empty() => slot.args.clone(),
        c => with_config(&slot.args, &c),
    };
    let tolerance = if req.tolerance > 0.0 {
        req.tolerance
    } else {
        DEFAULT_TOLERANCE
    };
    if !(tolerance.is_finite() && tolerance < 1.0) {
        return Err(format!("tolerance {tolerance} must be within 0..1").into());
    }
    let spec = slot.spec.clone();
    let log = slot.log.clone();
    let timeout = Duration::from_secs_f64(sup.graph.settings.swap_timeout_s);

    // Listening before the candidate starts, so none of its estimates is missed.
    let mut streams = Streams {
        main: sup.ctx.subscriber(&STIFFNESS)?,
        side: sup.ctx.subscriber(&STIFFNESS_STANDBY)?,
        seen: BTreeMap::new(),
        pending: BTreeMap::new(),
        newest_side: 0,
    };
    let ws = sup.ctx.waitset()?;
    let _guards = attach_common(&ws, ports)?;
    tl.t0 = Instant::now();
    let (mut candidate, instance) = sup.spawn(&spec, &binary, &args, true)?;
    let pid = candidate.id() as u64;
    let started = Instant::now();
    tl.at(&format!(
        "standby start: {name} instance {instance}, pid {pid} ({} {}); running: instance \
             {old_instance}, pid {old_pid}",
        binary.display(),
        args.join(" ")
    ));

    let mut attempt = Attempt {
        ports,
        ws: &ws,
        tl: &mut *tl,
        streams: &mut streams,
        candidate: &mut candidate,
        slot: i,
        old_pid,
        old_instance,
        new: instance,
    };
    let outcome = attempt
        .warm_up(sup, tolerance, timeout)
        .and_then(|()| attempt.hand_over(sup));
    if let Err(e) = outcome {
        let how = sup.stop_child(&format!("{name} (candidate)"), &mut candidate);
        tl.at(&format!(
            "candidate stopped ({how}); instance {old_instance} (pid {old_pid}) keeps running"
        ));
        return Err(e);
    }

    // The candidate is the process of the slot now; the old one is stopped.
    let hb = sup.seen.get(&pid).copied();
    let s = &mut sup.slots[i];
    let mut old = s.child.replace(candidate).expect("checked running");
    s.instance = instance;
    s.started = started;
    s.health = health::ALIVE;
    s.heartbeat = hb;
    s.binary = binary;
    s.args = args;
    let t_stop = Instant::now();
    let how = sup.stop_child(&format!("{name} (instance {old_instance})"), &mut old);
    tl.at(&format!(
        "old stop: instance {old_instance} (pid {old_pid}) {how} after {:.1} ms",
        t_stop.elapsed().as_secs_f64() * 1e3
    ));
    crate::supervisor::note(
        &log,
        &format!(
            "swap: instance {old_instance} (pid {old_pid}) replaced by instance {instance} \
             (pid {pid})"
        ),
    );
    tl.at(&format!(
        "swap done: {name} is instance {instance} (pid {pid})"
    ));
    Ok(())
}

/// One candidate's way from standby to taking over, with what it needs on the way.
struct Attempt<'a> {
    ports: &'a Ports,
    ws: &'a WaitSet<ipc::Service>,
    tl: &'a mut Timeline,
    streams: &'a mut Streams,
    candidate: &'a mut Child,
    /// The running instance: its slot, pid and id.
    slot: usize,
    old_pid: u64,
    old_instance: u64,
    /// The candidate's instance id.
    new: u64,
}

impl Attempt<'_> {
    /// Waits until the candidate agrees with the running instance.
    fn warm_up(&mut self, sup: &mut Sup, tolerance: f64, timeout: Duration) -> Result<(), Error> {
        let Attempt {
            ports,
            ws,
            tl,
            streams,
            candidate,
            slot,
            old_pid,
            new: instance,
            ..
        } = self;
        let (slot, old_pid, instance) = (*slot, *old_pid, *instance);
        let pid = candidate.id() as u64;
        let (mut in_a_row, mut worst_in_run, mut last_rel) = (0u64, 0.0f64, f64::NAN);
        let (mut heard, mut matched) = (false, false);
        let mut failure: Option<String> = None;
        let ready = sup.wait_for(ports, ws, timeout, |sup| {
            if let Some(status) = candidate.try_wait()? {
                let log = &sup.slots[slot].log;
                failure = Some(format!(
                    "the candidate {} during warm-up; its log {}:\n    {}",
                    describe(&status),
                    log.display(),
                    log_tail(log, 4)
                ));
                return Ok(true);
            }
            if sup.slots[slot].pid() != old_pid {
                failure = Some("the running instance ended during the swap".into());
                return Ok(true);
            }
            if !heard {
                if let Some((hb, _)) = sup.seen.get(&pid) {
                    heard = true;
                    tl.at(&format!(
                        "first heartbeat of the candidate ({})",
                        process_state::name(hb.state)
                    ));
                }
            }
            streams.drain(instance)?;
            for rel in streams.matches() {
                if !matched {
                    matched = true;
                    tl.at(&format!(
                        "warm-up: first estimate matched with the running one (rel. difference \
                     {rel:.2e})"
                    ));
                }
                last_rel = rel;
                if rel <= tolerance {
                    in_a_row += 1;
                    worst_in_run = worst_in_run.max(rel);
                } else {
                    in_a_row = 0;
                    worst_in_run = 0.0;
                }
            }
            Ok(in_a_row >= WARM_MATCHES)
        })?;
        if let Some(f) = failure {
            return Err(f.into());
        }
        if let Some(why) = &sup.stop_reason {
            return Err(format!("the graph is stopping ({why})").into());
        }
        if !ready {
            return Err(format!(
                "the candidate did not agree with the running instance within {:.1} s \
             ({}; last relative difference {last_rel:.2e}, tolerance {tolerance:.1e})",
                timeout.as_secs_f64(),
                if heard {
                    "heartbeat seen"
                } else {
                    "no heartbeat"
                }
            )
            .into());
        }
        tl.at(&format!(
            "warm-up done: {WARM_MATCHES} estimates in a row within {tolerance:.1e} (worst \
             {worst_in_run:.2e})"
        ));
        Ok(())
    }

    /// Moves estimator/stiffness from the old instance to the new one at a boundary ahead of
    /// both.
    fn hand_over(&mut self, sup: &mut Sup) -> Result<(), Error> {
        let Attempt {
            ports,
            ws,
            tl,
            streams,
            candidate,
            old_instance,
            new,
            ..
        } = self;
        let (old, new) = (*old_instance, *new);
        streams.drain(new)?;
        let boundary = streams.newest_main().max(streams.newest_side) + HANDOVER_MARGIN;
        let command = |instance, w: Window| EstimatorCommand {
            instance,
            publish_from: w.from,
            publish_until: w.until,
            ..Default::default()
        };
        let (old_window, new_window) = Window::handover(boundary);
        sup.estimator_control.send(command(old, old_window))?;
        sup.estimator_control.send(command(new, new_window))?;
        tl.at(&format!(
            "handover: instance {old} publishes up to seq {boundary}, instance {new} from {}",
            boundary + 1
        ));
        let mut exited = None;
        let done = sup.wait_for(ports, ws, Duration::from_secs(2), |_| {
            if let Some(status) = candidate.try_wait()? {
                exited = Some(describe(&status));
                return Ok(true);
            }
            streams.drain(new)?;
            Ok(streams.newest_main() > boundary)
        })?;
        let taken = streams.seen.range(boundary + 1..).next().map(|(_, e)| *e);
        let last_old = streams.seen.get(&boundary).copied();
        let failed = match (&exited, done, taken, last_old) {
            (Some(how), _, _, _) => Some(format!("the candidate {how} during the handover")),
            (_, false, _, _) => Some("no estimate after the boundary within 2 s".into()),
            (_, _, Some(t), _) if t.instance != new => Some(format!(
                "seq {} came from instance {} (the old instance missed the boundary)",
                t.header.seq, t.instance
            )),
            _ => None,
        };
        if let Some(f) = failed {
            // Back to the old instance: a gap is possible, a repeat is not.
            sup.estimator_control.send(command(old, Window::ALL))?;
            sup.estimator_control.send(command(new, Window::NONE))?;
            return Err(f.into());
        }
        let taken = taken.expect("checked above");
        let detail = match last_old {
            Some(o) if taken.header.seq == boundary + 1 => format!(
                "seq {} from instance {}, seq {} from instance {new}: {:.3} ms apart, \
             relative difference {:.2e}",
                o.header.seq,
                o.instance,
                taken.header.seq,
                taken.header.stamp_ns.saturating_sub(o.header.stamp_ns) as f64 * 1e-6,
                relative_difference(&taken, &o)
            ),
            _ => format!(
                "first estimate of instance {new} is seq {} (seq {boundary} not seen)",
                taken.header.seq
            ),
        };
        tl.at(&format!("handover done: {detail}"));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_flags_are_replaced() {
        let args: Vec<String> = ["--calibration", "a.toml", "--x", "--config=b.toml"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(with_config(&args, "c.toml"), ["--x", "--config", "c.toml"]);
    }

    #[test]
    fn relative_difference_of_k_h() {
        let mut a = StiffnessEstimate::default();
        a.k_h[0] = 100.0;
        let mut b = a;
        assert_eq!(relative_difference(&a, &b), 0.0);
        b.k_h[0] = 101.0;
        assert!((relative_difference(&a, &b) - 1.0 / 101.0).abs() < 1e-12);
    }
}
