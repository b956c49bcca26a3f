//! One round of supervision ([`Sup::poll`]): heartbeats in, children reaped, stalls
//! found, restarts due started, dead iceoryx2 nodes removed, each as [`crate::policy`]
//! decides.

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use ipc_types::control::health;
use ipc_types::process_state;
use teleimp_runtime::{cleanup_dead_nodes, iceoryx_config};

use super::{Ports, Sup};
use crate::error::Error;
use crate::graph::{GraphSettings, ProcessSpec};
use crate::logs::{self, note};
use crate::{child, policy};

/// How often dead iceoryx2 nodes are looked for when no child exited.
const CLEANUP_PERIOD: Duration = Duration::from_secs(1);

impl Sup {
    /// One round of supervision: heartbeats, reaping, stalls, restarts due, dead nodes,
    /// the supervisor's own heartbeat. Never blocks for long.
    pub fn poll(&mut self, ports: &Ports) -> Result<(), Error> {
        self.ticks += 1;
        ports.signals.drain();
        let now = Instant::now();
        let mut fresh = Vec::new();
        ports.heartbeats.receive_all(|hb| fresh.push(*hb))?;
        for hb in fresh {
            self.seen.insert(hb.pid, (hb, now));
            if let Some(s) = self.slots.iter_mut().find(|s| s.pid() == hb.pid) {
                s.heartbeat = Some((hb, now));
                if s.health == health::STALLED {
                    println!("  {} (pid {}) heartbeat again", s.spec.name, hb.pid);
                }
                if s.health == health::STARTING || s.health == health::STALLED {
                    s.health = health::ALIVE;
                }
            }
        }
        for i in 0..self.slots.len() {
            let exited = match self.slots[i].child.as_mut().map(Child::try_wait) {
                Some(Ok(Some(status))) => Some(status),
                Some(Err(e)) => {
                    eprintln!("teleimp up: cannot check {}: {e}", self.slots[i].spec.name);
                    None
                }
                _ => None,
            };
            if let Some(status) = exited {
                self.on_exit(i, status);
            }
        }
        self.check_stalls(now);
        for i in 0..self.slots.len() {
            if self.slots[i].restart_at.is_some_and(|t| t <= now) && self.stop_reason.is_none() {
                self.restart_due(i);
            }
        }
        if self.cleanup_due || self.last_cleanup.elapsed() >= CLEANUP_PERIOD {
            self.cleanup()?;
        }
        let running = self.slots.iter().filter(|s| s.child.is_some()).count() as u64;
        let counters = ipc_types::SupervisorCounters {
            running,
            not_running: self.slots.len() as u64 - running,
            restarts: self.slots.iter().map(|s| s.restarts).sum(),
        };
        self.heartbeat
            .maybe_send(process_state::RUNNING, self.ticks, counters)?;
        Ok(())
    }

    fn restart_due(&mut self, i: usize) {
        let name = self.slots[i].spec.name.clone();
        let old = self.slots[i].heartbeat.map(|(h, _)| h.pid).unwrap_or(0);
        match self.start_slot(i) {
            Ok(()) => {
                let s = &mut self.slots[i];
                s.restarts += 1;
                println!(
                    "  restarted {name}: pid {}, restart {} (previous pid {old})",
                    s.pid(),
                    s.restarts
                );
            }
            Err(e) => {
                let s = &mut self.slots[i];
                s.health = health::DEAD;
                s.restart_at = None;
                s.last_error = e.to_string();
                println!("  cannot restart {name}: {e}");
                if s.spec.critical {
                    self.stop_reason = Some(format!("critical process {name} cannot restart"));
                }
            }
        }
    }

    fn check_stalls(&mut self, now: Instant) {
        let silence = policy::Silence {
            stall_limit: Duration::from_nanos(
                (self.graph.settings.stall_factor * teleimp_runtime::HEARTBEAT_PERIOD_NS as f64)
                    as u64,
            ),
            startup_timeout: Duration::from_secs_f64(self.graph.settings.startup_timeout_s),
        };
        for s in &mut self.slots {
            let Some(child) = &s.child else { continue };
            if s.health == health::STALLED || s.health == health::STOPPING {
                continue;
            }
            let silent = match s.heartbeat {
                Some((_, at)) => now.duration_since(at),
                None => now.duration_since(s.started),
            };
            let r = restarts(&s.spec, &self.graph.settings);
            let Some((allowed, action)) =
                policy::stalled(&silence, silent, s.heartbeat.is_some(), &r)
            else {
                continue;
            };
            let pid = child.id();
            s.health = health::STALLED;
            let what = format!(
                "stalled: no heartbeat for {} ms (limit {} ms)",
                silent.as_millis(),
                allowed.as_millis()
            );
            note(&s.log, &format!("{what}, pid {pid}"));
            s.last_error = what.clone();
            match action {
                policy::OnStall::Replace => {
                    println!(
                        "  {} (pid {pid}) {what}: replacing it (restart {})",
                        s.spec.name,
                        s.spec.restart.name()
                    );
                    s.kill_reason = Some(what);
                    child::kill(pid as u64);
                }
                policy::OnStall::Report { stop_graph } => {
                    println!("  {} (pid {pid}) {what} (restart never)", s.spec.name);
                    if stop_graph {
                        self.stop_reason = Some(format!("critical process {} {what}", s.spec.name));
                    }
                }
            }
        }
    }

    /// A child of slot `i` has exited: report it, then restart it by policy or give up.
    fn on_exit(&mut self, i: usize, status: ExitStatus) {
        let settings = self.graph.settings.clone();
        let stopping = self.stop_reason.is_some();
        let s = &mut self.slots[i];
        let pid = s.pid();
        s.child = None;
        self.cleanup_due = true;
        let ran = s.started.elapsed();
        let stalled = s.kill_reason.take();
        let how = match &stalled {
            Some(reason) => format!("{reason}; killed"),
            None => child::describe(&status),
        };
        let failed = stalled.is_some() || !status.success();
        note(
            &s.log,
            &format!(
                "{}pid {pid} {how} after {:.1} s",
                if failed { "failed: " } else { "" },
                ran.as_secs_f64()
            ),
        );
        s.last_error = logs::last_error_line(&s.log).unwrap_or_else(|| how.clone());
        s.last_exit = how.clone();
        println!(
            "  {} (pid {pid}) {how} after {:.1} s; its log {}:\n    {}",
            s.spec.name,
            ran.as_secs_f64(),
            s.log.display(),
            logs::tail(&s.log, 4)
        );
        if stopping {
            s.health = health::DEAD;
            return;
        }
        let ended = policy::Ended { failed, ran };
        match policy::after_exit(&restarts(&s.spec, &settings), s.streak, ended) {
            policy::AfterExit::Restart { delay, in_a_row } => {
                s.streak = in_a_row;
                s.restart_at = Some(Instant::now() + delay);
                s.health = health::BACKOFF;
                println!(
                    "  {}: restart in {} ms (policy {}, {} of {} in a row)",
                    s.spec.name,
                    delay.as_millis(),
                    s.spec.restart.name(),
                    s.streak,
                    s.spec.max_restarts
                );
            }
            policy::AfterExit::GiveUp {
                exhausted,
                stop_graph,
            } => {
                s.health = health::DEAD;
                if exhausted {
                    println!(
                        "  {}: {} restarts in a row exhausted: not restarted",
                        s.spec.name, s.spec.max_restarts
                    );
                }
                if stop_graph {
                    self.stop_reason = Some(format!("critical process {} {how}", s.spec.name));
                }
            }
        }
    }

    /// Removes the resources of dead iceoryx2 nodes; a node found dead whose process the
    /// supervisor still counts as running is treated as failed.
    fn cleanup(&mut self) -> Result<(), Error> {
        self.cleanup_due = false;
        self.last_cleanup = Instant::now();
        // Heartbeats of processes gone for a while are not kept (restarts and swaps add
        // pids).
        self.seen
            .retain(|_, (_, at)| at.elapsed() < Duration::from_secs(10));
        let (removed, failed) = cleanup_dead_nodes(&iceoryx_config(&self.prefix)?)?;
        for (name, pid) in &removed {
            println!("  iceoryx2: removed the resources of dead node {name} (pid {pid})");
            if let Some(s) = self.slots.iter_mut().find(|s| *pid != 0 && s.pid() == *pid) {
                s.kill_reason = Some("iceoryx2 found its node dead".into());
                // Reaping reports it.
                child::kill(*pid);
            }
        }
        if failed > 0 {
            eprintln!("teleimp up: {failed} dead nodes could not be cleaned up");
        }
        Ok(())
    }
}

/// The restart limits of `spec` in a graph with `settings`, for [`policy`].
fn restarts(spec: &ProcessSpec, settings: &GraphSettings) -> policy::Restarts {
    policy::Restarts {
        policy: spec.restart,
        max_in_a_row: spec.max_restarts,
        backoff_initial: Duration::from_millis(settings.backoff_initial_ms),
        backoff_max: Duration::from_millis(settings.backoff_max_ms),
        stable_after: Duration::from_secs_f64(settings.stable_after_s),
        critical: spec.critical,
    }
}
