//! The supervision loop's state: one [`Slot`] per process of the graph, and [`Sup`], which
//! starts them (in `after` order), watches them (heartbeats, SIGCHLD, iceoryx2's dead
//! nodes), acts on the decisions of [`crate::policy`] (restart with backoff, replace a
//! stalled process, stop the graph when a critical one ends) and stops them in order.
//!
//! Every process runs in its own process group with PR_SET_PDEATHSIG ([`crate::child`]);
//! its stdout and stderr go to its log file ([`crate::logs`]), in which the supervisor also
//! notes starts, exits and stalls. Dead nodes' resources are removed at once, so a
//! restarted process finds clean services.
//!
//! Other modules change a slot only through [`Sup`]'s methods: the control server asks
//! for a restart or a stop, a hot swap starts a [`Candidate`] and promotes it.

use std::collections::HashMap;
use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{ipc, CallbackProgression, WaitSet, WaitSetGuard};
use ipc_types::control::health;
use ipc_types::services::{HEARTBEAT, PREFIX_ENV, SITE_ENV};
use ipc_types::{process_state, Heartbeat};
use teleimp_runtime::clock::{graph_epoch_ns, EPOCH_ENV};
use teleimp_runtime::{shutdown, Context, HeartbeatSender, Subscriber};

use crate::child::{self, ChildSignals};
use crate::error::Error;
use crate::graph::{Graph, GraphSettings, GRAPH_ENV};
use crate::logs::{self, note};

mod slot;
mod start;
mod watch;

pub use slot::{Candidate, Slot};

/// The graph's time origin, the same for every process (simulated sources run one script
/// in step from it).
fn graph_epoch() -> u64 {
    static EPOCH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *EPOCH.get_or_init(graph_epoch_ns)
}

/// The supervisor's wake sources besides the control channel (kept apart from [`Sup`] so
/// that WaitSets can borrow them while the state changes).
pub struct Ports {
    heartbeats: Subscriber<Heartbeat>,
    signals: ChildSignals,
}

impl Ports {
    pub fn open(ctx: &Context) -> Result<Self, Error> {
        Ok(Self {
            heartbeats: ctx.subscriber::<Heartbeat>(&HEARTBEAT)?,
            signals: ChildSignals::new()?,
        })
    }

    /// Attaches the heartbeats and the child exits to `ws`.
    pub fn attach<'w, 'p>(
        &'p self,
        ws: &'w WaitSet<ipc::Service>,
    ) -> Result<Vec<WaitSetGuard<'w, 'p, ipc::Service>>, Error> {
        let attach = |e| format!("cannot attach to the WaitSet: {e:?}");
        Ok(vec![
            ws.attach_notification(&self.heartbeats).map_err(attach)?,
            ws.attach_notification(&self.signals).map_err(attach)?,
        ])
    }
}

/// The supervisor's state.
pub struct Sup {
    graph: Graph,
    prefix: String,
    slots: Vec<Slot>,
    /// Newest heartbeat per pid (the graph's processes, candidates, tools).
    seen: HashMap<u64, (Heartbeat, Instant)>,
    next_instance: u64,
    /// Set when the graph must stop: why.
    stop_reason: Option<String>,
    cleanup_due: bool,
    last_cleanup: Instant,
    ticks: u64,
    heartbeat: HeartbeatSender,
    // Last: the ports above belong to this node.
    ctx: Context,
}

impl Sup {
    /// The supervisor of `graph` on node `ctx`, nothing started yet; logs go to `logs`.
    pub fn new(graph: Graph, logs: &Path, ctx: Context) -> Result<Self, Error> {
        let slots = graph
            .processes
            .iter()
            .map(|(spec, binary)| Slot::new(spec, binary, logs.join(format!("{}.log", spec.name))))
            .collect();
        Ok(Self {
            prefix: ctx.prefix.clone(),
            slots,
            seen: HashMap::new(),
            next_instance: 0,
            stop_reason: None,
            cleanup_due: false,
            last_cleanup: Instant::now(),
            ticks: 0,
            heartbeat: HeartbeatSender::new(&ctx, 0)?,
            graph,
            ctx,
        })
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }

    pub fn settings(&self) -> &GraphSettings {
        &self.graph.settings
    }

    pub fn slots(&self) -> &[Slot] {
        &self.slots
    }

    pub fn slot(&self, i: usize) -> &Slot {
        &self.slots[i]
    }

    pub fn slot_index(&self, name: &str) -> Result<usize, Error> {
        self.slots
            .iter()
            .position(|s| s.spec.name == name)
            .ok_or_else(|| {
                let names: Vec<_> = self.slots.iter().map(|s| s.spec.name.as_str()).collect();
                format!(
                    "no process '{name}' in the graph (it has {})",
                    names.join(", ")
                )
                .into()
            })
    }

    /// The newest heartbeat of every pid heard lately, and when it arrived.
    pub fn heard(&self) -> impl Iterator<Item = &(Heartbeat, Instant)> {
        self.seen.values()
    }

    /// The newest heartbeat of `pid`, if heard lately.
    pub fn heard_from(&self, pid: u64) -> Option<(Heartbeat, Instant)> {
        self.seen.get(&pid).copied()
    }

    /// Why the graph is stopping, once it is.
    pub fn stop_reason(&self) -> Option<&str> {
        self.stop_reason.as_deref()
    }

    /// Stops the graph (after the current round): `why` is reported.
    pub fn request_stop(&mut self, why: &str) {
        self.stop_reason = Some(why.to_string());
    }

    /// Starts a process of slot `i`: `standby` for a hot-swap candidate. Returns the child
    /// and its instance id.
    fn spawn(
        &mut self,
        i: usize,
        binary: &Path,
        args: &[String],
        standby: bool,
    ) -> Result<(Child, u64), Error> {
        let spec = &self.slots[i].spec;
        let log = &self.slots[i].log;
        let out = OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .map_err(|e| format!("cannot open {}: {e}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(binary);
        cmd.args(args)
            .args(spec.realtime_args())
            .arg("--name")
            .arg(&spec.name);
        let instance = if spec.hot_swap {
            self.next_instance += 1;
            cmd.arg("--instance").arg(self.next_instance.to_string());
            self.next_instance
        } else {
            0
        };
        if standby {
            cmd.arg("--standby");
        }
        // The graph file, for processes that record it (teleimp record's metadata).
        let origin = self.graph.origin.canonicalize();
        if !self.graph.settings.site.is_empty() {
            cmd.env(SITE_ENV, &self.graph.settings.site);
        }
        cmd.env(PREFIX_ENV, &self.prefix)
            .env(GRAPH_ENV, origin.as_ref().unwrap_or(&self.graph.origin))
            .env(EPOCH_ENV, graph_epoch().to_string())
            .current_dir(&self.graph.dir)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err);
        child::own_group_and_parent_death(&mut cmd);
        note(
            log,
            &format!(
                "starting {} {}{} (instance {instance}) at {} s",
                binary.display(),
                args.join(" "),
                if standby { " --standby" } else { "" },
                logs::unix_seconds()
            ),
        );
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start {} ({}): {e}", spec.name, binary.display()))?;
        Ok((child, instance))
    }

    fn start_slot(&mut self, i: usize) -> Result<(), Error> {
        let (binary, args) = (self.slots[i].binary.clone(), self.slots[i].args.clone());
        let (child, instance) = self.spawn(i, &binary, &args, false)?;
        let s = &mut self.slots[i];
        s.child = Some(child);
        s.instance = instance;
        s.started = Instant::now();
        s.health = health::STARTING;
        s.heartbeat = None;
        s.restart_at = None;
        Ok(())
    }

    /// Starts a standby instance of slot `i` running `binary` with `args`, beside the
    /// running one.
    pub fn spawn_candidate(
        &mut self,
        i: usize,
        binary: PathBuf,
        args: Vec<String>,
    ) -> Result<Candidate, Error> {
        let (child, instance) = self.spawn(i, &binary, &args, true)?;
        Ok(Candidate {
            child,
            instance,
            started: Instant::now(),
            binary,
            args,
        })
    }

    /// Makes `candidate` the process of slot `i` (with its program and arguments, alive);
    /// returns the process the slot held until now, if any, for the caller to
    /// [`Sup::retire`]. A restart pending for the slot is cancelled.
    pub fn promote(&mut self, i: usize, candidate: Candidate) -> Option<Child> {
        let heartbeat = self.heard_from(candidate.pid());
        let s = &mut self.slots[i];
        s.instance = candidate.instance;
        s.started = candidate.started;
        s.health = health::ALIVE;
        s.heartbeat = heartbeat;
        s.binary = candidate.binary;
        s.args = candidate.args;
        s.restart_at = None;
        s.kill_reason = None;
        s.child.replace(candidate.child)
    }

    /// Stops a process the slots no longer hold (SIGTERM, the stop timeout, SIGKILL) and
    /// prints it as `what`. Returns how it ended.
    pub fn retire(&self, what: &str, mut child: Child) -> String {
        self.stop_child(what, &mut child)
    }

    fn stop_child(&self, name: &str, child: &mut Child) -> String {
        let t0 = Instant::now();
        let timeout = Duration::from_secs_f64(self.graph.settings.stop_timeout_s);
        let how = child::terminate(child, timeout);
        println!(
            "  stopped {name:<20} {how} after {} ms",
            t0.elapsed().as_millis()
        );
        how
    }

    /// The supervisor's STOPPING heartbeat, once the graph is being stopped.
    pub fn send_stopping(&mut self) -> Result<(), Error> {
        self.heartbeat
            .send_now(process_state::STOPPING, self.ticks, ipc_types::NoCounters)?;
        Ok(())
    }

    /// Supervises (poll) while waiting up to `timeout` for `done`; true if it came.
    pub fn wait_for(
        &mut self,
        ports: &Ports,
        ws: &WaitSet<ipc::Service>,
        timeout: Duration,
        mut done: impl FnMut(&mut Self) -> Result<bool, Error>,
    ) -> Result<bool, Error> {
        let t0 = Instant::now();
        loop {
            self.poll(ports)?;
            if done(self)? {
                return Ok(true);
            }
            if t0.elapsed() >= timeout || shutdown::requested() || self.stop_reason.is_some() {
                return Ok(false);
            }
            ws.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(10),
            )
            .map_err(|e| format!("WaitSet failed: {e:?}"))?;
        }
    }

    /// Stops every process: reverse start order, the `stop_last` ones (the FRI bridge)
    /// after all others, so the robot is held until the rest is down.
    pub fn stop_all(&mut self) {
        let mut order: Vec<usize> = (0..self.slots.len()).rev().collect();
        order.sort_by_key(|&i| self.slots[i].spec.stop_last);
        for i in order {
            let Some(mut child) = self.slots[i].child.take() else {
                continue;
            };
            self.slots[i].health = health::STOPPING;
            let name = self.slots[i].spec.name.clone();
            let how = self.stop_child(&name, &mut child);
            note(&self.slots[i].log, &format!("stopped: {how}"));
            self.slots[i].health = health::DEAD;
            self.slots[i].restart_at = None;
        }
    }

    /// Stops the process `name` and starts it again at once; returns the line reporting it.
    pub fn restart_now(&mut self, name: &str) -> Result<String, Error> {
        let i = self.slot_index(name)?;
        let t0 = Instant::now();
        let old = self.slots[i].pid();
        if let Some(mut child) = self.slots[i].child.take() {
            self.slots[i].health = health::STOPPING;
            let how = self.stop_child(name, &mut child);
            note(&self.slots[i].log, &format!("stopped for a restart: {how}"));
        }
        self.start_slot(i)?;
        self.slots[i].restarts += 1;
        self.slots[i].streak = 0;
        let new = self.slots[i].pid();
        let line = format!(
            "restarted {name}: pid {old} -> {new} in {} ms (restart {})",
            t0.elapsed().as_millis(),
            self.slots[i].restarts
        );
        println!("  {line}");
        Ok(line)
    }
}
