//! One process of the graph as the supervisor holds it ([`Slot`]), and a hot-swap
//! [`Candidate`] beside it. Read through the getters; changed only by [`super::Sup`].

use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use ipc_types::control::health;
use ipc_types::Heartbeat;

use crate::graph::ProcessSpec;

/// One process of the graph and what the supervisor knows about it.
pub struct Slot {
    pub(super) spec: ProcessSpec,
    pub(super) binary: PathBuf,
    /// The arguments it runs with (a swap with --config changes them).
    pub(super) args: Vec<String>,
    pub(super) child: Option<Child>,
    pub(super) instance: u64,
    pub(super) started: Instant,
    pub(super) health: u64,
    pub(super) restarts: u64,
    /// Restarts in a row, each after a short run (towards max_restarts).
    pub(super) streak: u32,
    pub(super) restart_at: Option<Instant>,
    /// Why the supervisor killed it (a stall), reported when it is reaped.
    pub(super) kill_reason: Option<String>,
    pub(super) last_error: String,
    /// How the last process of the slot ended ("exit 1", "killed by signal 9").
    pub(super) last_exit: String,
    /// Newest heartbeat of the running process and when it arrived.
    pub(super) heartbeat: Option<(Heartbeat, Instant)>,
    pub(super) log: PathBuf,
}

impl Slot {
    /// The slot of `spec` (running `binary`), nothing started yet; its log is `log`.
    pub(super) fn new(spec: &ProcessSpec, binary: &Path, log: PathBuf) -> Self {
        Self {
            spec: spec.clone(),
            binary: binary.to_path_buf(),
            args: spec.args.clone(),
            child: None,
            instance: 0,
            started: Instant::now(),
            health: health::DEAD,
            restarts: 0,
            streak: 0,
            restart_at: None,
            kill_reason: None,
            last_error: String::new(),
            last_exit: String::new(),
            heartbeat: None,
            log,
        }
    }

    pub fn spec(&self) -> &ProcessSpec {
        &self.spec
    }
    pub fn name(&self) -> &str {
        &self.spec.name
    }
    /// The running process's pid, 0 while none runs.
    pub fn pid(&self) -> u64 {
        self.child.as_ref().map(|c| c.id() as u64).unwrap_or(0)
    }
    pub fn running(&self) -> bool {
        self.child.is_some()
    }
    /// The running process's instance id (hot-swap processes; 0 for the others).
    pub fn instance(&self) -> u64 {
        self.instance
    }
    /// [`health`].
    pub fn health(&self) -> u64 {
        self.health
    }
    pub fn restarts(&self) -> u64 {
        self.restarts
    }
    /// How long the running process has run, if one runs.
    pub fn uptime(&self) -> Option<Duration> {
        self.child.as_ref().map(|_| self.started.elapsed())
    }
    pub fn heartbeat(&self) -> Option<(Heartbeat, Instant)> {
        self.heartbeat
    }
    pub fn binary(&self) -> &Path {
        &self.binary
    }
    pub fn args(&self) -> &[String] {
        &self.args
    }
    pub fn log(&self) -> &Path {
        &self.log
    }
    /// How the slot's last process ended ("exit 1", "killed by signal 9"), empty before.
    pub fn last_exit(&self) -> &str {
        &self.last_exit
    }
    /// The supervisor's own account of the last failure (the log may say more).
    pub fn last_error(&self) -> &str {
        &self.last_error
    }
}

/// A second instance of a slot's process, started in standby by a hot swap; it becomes
/// the slot's process by [`Sup::promote`] or is stopped by [`Sup::retire`].
pub struct Candidate {
    pub(super) child: Child,
    pub(super) instance: u64,
    pub(super) started: Instant,
    pub(super) binary: PathBuf,
    pub(super) args: Vec<String>,
}

impl Candidate {
    pub fn pid(&self) -> u64 {
        self.child.id() as u64
    }
    pub fn instance(&self) -> u64 {
        self.instance
    }
    /// Its exit status if it has ended (reaping it).
    pub fn try_wait(&mut self) -> std::io::Result<Option<ExitStatus>> {
        self.child.try_wait()
    }
    pub fn into_child(self) -> Child {
        self.child
    }
}
