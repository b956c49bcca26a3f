//! The graph's start-up: every process started once the processes its `after` names are
//! up, and the start-up ended by the first process that fails or stays silent.

use std::time::{Duration, Instant};

use ipc_types::control::health;
use ipc_types::process_state;
use teleimp_runtime::shutdown;

use super::{Ports, Sup};
use crate::error::Error;
use crate::{child, logs, policy};

impl Sup {
    /// Starts the processes, each as soon as those its `after` names have sent their first
    /// heartbeat (in graph order among those ready), and returns when every one has sent
    /// its own; a process that ends or stays silent for `startup_timeout_s` before that
    /// stops the start-up.
    pub fn start_all(&mut self, ports: &Ports) -> Result<(), Error> {
        let startup = Duration::from_secs_f64(self.graph.settings.startup_timeout_s);
        let ws = self.ctx.waitset()?;
        let _guards = ports.attach(&ws)?;
        let n = self.slots.len();
        let after = self
            .slots
            .iter()
            .map(|s| s.spec.after.iter().map(|d| self.slot_index(d)).collect())
            .collect::<Result<Vec<Vec<usize>>, Error>>()?;
        let (mut started, mut up) = (vec![false; n], vec![false; n]);
        while up.iter().any(|u| !u) {
            for i in policy::ready_to_start(&after, &started, &up) {
                self.start_slot(i)?;
                started[i] = true;
            }
            let pending: Vec<usize> = (0..n).filter(|&i| started[i] && !up[i]).collect();
            // Until one of the pending processes is up or fails, or the first one's
            // start-up timeout.
            let deadline = pending
                .iter()
                .map(|&i| self.slots[i].started + startup)
                .min()
                .expect("a started process is pending while any is not up");
            let some_up = self.wait_for(
                ports,
                &ws,
                deadline.saturating_duration_since(Instant::now()),
                |sup| {
                    if let Some(r) = sup.stop_reason.take() {
                        return Err(r.into());
                    }
                    for &i in &pending {
                        let s = &sup.slots[i];
                        if s.child.is_none()
                            || s.health == health::BACKOFF
                            || s.health == health::DEAD
                        {
                            return Err(format!(
                                "{} {} before its first heartbeat; its log {}:\n    {}",
                                s.spec.name,
                                s.last_exit,
                                s.log.display(),
                                logs::tail(&s.log, 8)
                            )
                            .into());
                        }
                    }
                    Ok(pending.iter().any(|&i| sup.slots[i].heartbeat.is_some()))
                },
            )?;
            if !some_up {
                if shutdown::requested() {
                    return Err("interrupted during start-up".into());
                }
                let late = pending
                    .iter()
                    .map(|&i| &self.slots[i])
                    .find(|s| s.started.elapsed() >= startup)
                    .unwrap_or(&self.slots[pending[0]]);
                return Err(format!(
                    "{} sent no heartbeat within {:.1} s; its log {}:\n    {}",
                    late.spec.name,
                    startup.as_secs_f64(),
                    late.log.display(),
                    logs::tail(&late.log, 8)
                )
                .into());
            }
            for &i in &pending {
                let s = &self.slots[i];
                let Some((hb, _)) = s.heartbeat else { continue };
                up[i] = true;
                println!(
                    "  {:<20} pid {:<8} {:<9} first heartbeat after {:>4} ms  log {}",
                    s.spec.name,
                    s.pid(),
                    process_state::name(hb.state),
                    s.started.elapsed().as_millis(),
                    s.log.display()
                );
                if let Some(want) = s.spec.priority {
                    println!("  {:<20} {}", "", child::scheduling_note(s.pid(), want));
                }
            }
        }
        Ok(())
    }
}
