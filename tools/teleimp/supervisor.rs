//! `teleimp up`: the supervisor of a process graph, and the CLI's side of its control
//! channel (`status`, `restart`, `swap`, `down`, `logs`).
//!
//! The supervisor starts the processes of a graph in order, each in its own process group
//! (so a Ctrl-C in the terminal reaches only the supervisor, which then stops them in
//! order) and with PR_SET_PDEATHSIG (so none outlives a killed supervisor). Each process's
//! stdout and stderr go to one log file per process and run, in which the supervisor also
//! notes starts, exits and stalls.
//!
//! Health: a process is alive while its heartbeat arrives and its pid lives; stalled when
//! its heartbeat is late by `graph.stall_factor` periods; dead when it exits (SIGCHLD wakes
//! the supervisor, which reaps every child) or when iceoryx2 finds its node dead. Dead
//! nodes' resources are removed at once, so a restarted process finds clean services.
//! Restart policies (`never | on-failure | always`) restart with exponential backoff up to
//! `max_restarts` in a row; a `critical` process that ends for good stops the graph.
//! Stopping goes in reverse start order with the `stop_last` processes (the FRI bridge,
//! which holds the robot) last.
//!
//! The control channel is iceoryx2 request-response on system/control; hot-swap is in
//! [`crate::swap`].

use std::collections::HashMap;
use std::fs::OpenOptions;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{
    ipc, CallbackProgression, FileDescriptor, FileDescriptorBased, SynchronousMultiplexing,
    WaitSet, WaitSetGuard,
};
use ipc_types::control::{
    command, health, put_text, text, ControlRequest, ControlResponse, ProcessRecord, MAX_RECORDS,
};
use ipc_types::services::{CONTROL, ESTIMATOR_CONTROL, HEARTBEAT, PREFIX_ENV};
use ipc_types::{process_state, EstimatorCommand, Heartbeat};
use teleimp_runtime::clock::{graph_epoch_ns, EPOCH_ENV};
use teleimp_runtime::{
    cleanup_dead_nodes, iceoryx_config, release_domain, shutdown, Context, HeartbeatSender,
    Publisher, Server, Subscriber,
};

use teleimp_supervisor::graph::{Graph, GraphSettings, ProcessSpec};
use teleimp_supervisor::policy;

/// Heartbeat name of the supervisor.
pub const SUPERVISOR_NAME: &str = "supervisor";

pub type Error = Box<dyn std::error::Error>;

/// How often dead iceoryx2 nodes are looked for when no child exited.
const CLEANUP_PERIOD: Duration = Duration::from_secs(1);

/// SIGCHLD as a readable file descriptor (signalfd), so a child's exit wakes the WaitSet.
/// SIGCHLD must be blocked in every thread: [`up`] blocks it before any thread starts.
pub struct ChildSignals {
    fd: FileDescriptor,
}

impl std::fmt::Debug for ChildSignals {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ChildSignals")
    }
}

fn sigchld_set() -> libc::sigset_t {
    // SAFETY: sigset_t is plain data; sigemptyset/sigaddset only write into it.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGCHLD);
        set
    }
}

impl ChildSignals {
    fn new() -> Result<Self, Error> {
        let set = sigchld_set();
        // SAFETY: a signal set we own; the new descriptor is owned by FileDescriptor.
        let raw = unsafe { libc::signalfd(-1, &set, libc::SFD_NONBLOCK | libc::SFD_CLOEXEC) };
        let fd = FileDescriptor::new(raw).ok_or_else(|| {
            format!(
                "cannot create a signalfd for SIGCHLD: {}",
                std::io::Error::last_os_error()
            )
        })?;
        Ok(Self { fd })
    }

    /// Consumes the pending SIGCHLDs (the children themselves are reaped by pid).
    fn drain(&self) {
        let mut buf = [0u8; 128 * 8];
        // SAFETY: reading into a buffer we own from our non-blocking descriptor.
        while unsafe { libc::read(self.fd.native_handle(), buf.as_mut_ptr().cast(), buf.len()) } > 0
        {
        }
    }
}

impl FileDescriptorBased for ChildSignals {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for ChildSignals {}

/// Blocks SIGCHLD in the calling thread and every thread it starts later.
fn block_sigchld() -> Result<(), Error> {
    let set = sigchld_set();
    // SAFETY: changes this thread's signal mask only.
    let rc = unsafe { libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) };
    if rc != 0 {
        return Err(format!("cannot block SIGCHLD: error {rc}").into());
    }
    Ok(())
}

/// Where this run's logs go: $TMPDIR/teleimp/PREFIX/RUN/NAME.log.
fn log_dir(prefix: &str) -> Result<PathBuf, Error> {
    let graph = if prefix.is_empty() { "default" } else { prefix };
    let run = format!("{}-{}", unix_seconds(), std::process::id());
    let dir = std::env::temp_dir().join("teleimp").join(graph).join(run);
    std::fs::create_dir_all(&dir)
        .map_err(|e| format!("cannot create the log directory {}: {e}", dir.display()))?;
    Ok(dir)
}

/// Seconds since the epoch: sortable, no extra dependency.
fn unix_seconds() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// The graph's time origin, the same for every process (simulated sources run one script
/// in step from it).
fn graph_epoch() -> u64 {
    static EPOCH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *EPOCH.get_or_init(graph_epoch_ns)
}

/// Appends a line of the supervisor's own to a process's log.
pub fn note(log: &Path, line: &str) {
    if let Ok(mut f) = OpenOptions::new().create(true).append(true).open(log) {
        let _ = writeln!(f, "== teleimp: {line} ==");
    }
}

/// Last lines of a log, for error messages.
pub fn log_tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n    ")
}

/// The last line of a log that reports an error (the processes' own error lines and the
/// supervisor's notes of failures), if any.
pub fn last_error_line(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    const WORDS: [&str; 7] = [
        "error", "panick", "cannot", "fail", "refused", "invalid", "stalled",
    ];
    text.lines()
        .rev()
        .find(|l| {
            let l = l.to_ascii_lowercase();
            WORDS.iter().any(|w| l.contains(w))
        })
        .map(str::to_string)
}

pub fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => "exit 0".into(),
        (Some(c), _) => format!("exit {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "ended".into(),
    }
}

/// One process of the graph and what the supervisor knows about it.
pub struct Slot {
    pub spec: ProcessSpec,
    pub binary: PathBuf,
    /// The arguments it runs with (a swap with --config changes them).
    pub args: Vec<String>,
    pub child: Option<Child>,
    pub instance: u64,
    pub started: Instant,
    pub health: u64,
    pub restarts: u64,
    /// Restarts in a row, each after a short run (towards max_restarts).
    streak: u32,
    restart_at: Option<Instant>,
    /// Why the supervisor killed it (a stall), reported when it is reaped.
    kill_reason: Option<String>,
    pub last_error: String,
    /// How the last process of the slot ended ("exit 1", "killed by signal 9").
    pub last_exit: String,
    /// Newest heartbeat of the running process and when it arrived.
    pub heartbeat: Option<(Heartbeat, Instant)>,
    pub log: PathBuf,
}

impl Slot {
    pub fn pid(&self) -> u64 {
        self.child.as_ref().map(|c| c.id() as u64).unwrap_or(0)
    }
}

/// The supervisor's iceoryx2 attachments (kept apart from [`Sup`] so that WaitSets can
/// borrow them while the state changes).
pub struct Ports {
    pub heartbeats: Subscriber<Heartbeat>,
    pub server: Server<ControlRequest, ControlResponse>,
    pub signals: ChildSignals,
}

/// The supervisor's state.
pub struct Sup {
    pub graph: Graph,
    pub prefix: String,
    pub logs: PathBuf,
    pub slots: Vec<Slot>,
    /// Newest heartbeat per pid (the graph's processes, candidates, tools).
    pub seen: HashMap<u64, (Heartbeat, Instant)>,
    next_instance: u64,
    /// Set when the graph must stop: why.
    pub stop_reason: Option<String>,
    cleanup_due: bool,
    last_cleanup: Instant,
    ticks: u64,
    pub estimator_control: Publisher<EstimatorCommand>,
    heartbeat: HeartbeatSender,
    // Last: the ports above belong to this node.
    pub ctx: Context,
}

impl Sup {
    /// Starts a process of `slot`'s kind: `standby` for a hot-swap candidate. Returns the
    /// child and its instance id.
    pub fn spawn(
        &mut self,
        spec: &ProcessSpec,
        binary: &Path,
        args: &[String],
        standby: bool,
    ) -> Result<(Child, u64), Error> {
        let log = self.logs.join(format!("{}.log", spec.name));
        let out = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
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
        cmd.env(PREFIX_ENV, &self.prefix)
            .env(
                teleimp_supervisor::graph::GRAPH_ENV,
                origin.as_ref().unwrap_or(&self.graph.origin),
            )
            .env(EPOCH_ENV, graph_epoch().to_string())
            .current_dir(&self.graph.dir)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err);
        // SAFETY: only async-signal-safe calls between fork and exec. (std resets the
        // signal mask of the child, so the blocked SIGCHLD is not inherited.)
        unsafe {
            cmd.pre_exec(|| {
                libc::setpgid(0, 0);
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        note(
            &log,
            &format!(
                "starting {} {}{} (instance {instance}) at {} s",
                binary.display(),
                args.join(" "),
                if standby { " --standby" } else { "" },
                unix_seconds()
            ),
        );
        let child = cmd
            .spawn()
            .map_err(|e| format!("cannot start {} ({}): {e}", spec.name, binary.display()))?;
        Ok((child, instance))
    }

    fn start_slot(&mut self, i: usize) -> Result<(), Error> {
        let (spec, binary, args) = {
            let s = &self.slots[i];
            (s.spec.clone(), s.binary.clone(), s.args.clone())
        };
        let (child, instance) = self.spawn(&spec, &binary, &args, false)?;
        let s = &mut self.slots[i];
        s.child = Some(child);
        s.instance = instance;
        s.started = Instant::now();
        s.health = health::STARTING;
        s.heartbeat = None;
        s.restart_at = None;
        Ok(())
    }

    fn stall_limit(&self) -> Duration {
        Duration::from_nanos(
            (self.graph.settings.stall_factor * teleimp_runtime::HEARTBEAT_PERIOD_NS as f64) as u64,
        )
    }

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
            stall_limit: self.stall_limit(),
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
                    // SAFETY: SIGKILL to our own unreaped child (it works on a stopped one).
                    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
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
            None => describe(&status),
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
        s.last_error = last_error_line(&s.log).unwrap_or_else(|| how.clone());
        s.last_exit = how.clone();
        println!(
            "  {} (pid {pid}) {how} after {:.1} s; its log {}:\n    {}",
            s.spec.name,
            ran.as_secs_f64(),
            s.log.display(),
            log_tail(&s.log, 4)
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
        // Heartbeats of processes gone for a while are not kept (restarts and swaps add pids).
        self.seen
            .retain(|_, (_, at)| at.elapsed() < Duration::from_secs(10));
        let (removed, failed) = cleanup_dead_nodes(&iceoryx_config(&self.prefix)?)?;
        for (name, pid) in &removed {
            println!("  iceoryx2: removed the resources of dead node {name} (pid {pid})");
            if let Some(s) = self.slots.iter_mut().find(|s| *pid != 0 && s.pid() == *pid) {
                s.kill_reason = Some("iceoryx2 found its node dead".into());
                // SAFETY: SIGKILL to our own unreaped child; reaping reports it.
                unsafe { libc::kill(*pid as i32, libc::SIGKILL) };
            }
        }
        if failed > 0 {
            eprintln!("teleimp up: {failed} dead nodes could not be cleaned up");
        }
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

    /// SIGTERM, wait up to the stop timeout (reaping), SIGKILL. Returns how it ended.
    pub fn stop_child(&self, name: &str, child: &mut Child) -> String {
        let timeout = Duration::from_secs_f64(self.graph.settings.stop_timeout_s);
        let t0 = Instant::now();
        // SAFETY: signalling our own child, which we have not reaped yet.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let status = loop {
            match child.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(2)),
                _ => break None,
            }
        };
        let how = match status {
            Some(s) => describe(&s),
            None => {
                let _ = child.kill();
                match child.wait() {
                    Ok(s) => format!("{} (after SIGKILL)", describe(&s)),
                    Err(e) => format!("cannot be reaped: {e}"),
                }
            }
        };
        println!(
            "  stopped {name:<20} {how} after {} ms",
            t0.elapsed().as_millis()
        );
        how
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

    fn record(&self, s: &Slot) -> ProcessRecord {
        let mut r = ProcessRecord::default();
        put_text(&mut r.name, &s.spec.name);
        r.pid = s.pid();
        r.health = s.health;
        r.restarts = s.restarts;
        if s.child.is_some() {
            r.uptime_ns = s.started.elapsed().as_nanos() as u64;
        }
        r.heartbeat_age_ns = u64::MAX;
        if let Some((hb, at)) = s.heartbeat {
            r.heartbeat = hb;
            r.heartbeat_age_ns = at.elapsed().as_nanos() as u64;
        }
        r.heartbeat.instance = s.instance.max(r.heartbeat.instance);
        put_text(&mut r.log, &s.log.display().to_string());
        let last = last_error_line(&s.log).unwrap_or_else(|| s.last_error.clone());
        put_text(&mut r.last_error, &last);
        r
    }

    /// STATUS: the graph's processes, then other heartbeat senders heard within a second
    /// (the supervisor itself, tools).
    fn status(&self) -> ControlResponse {
        let mut resp = ControlResponse {
            ok: 1,
            supervisor_pid: std::process::id() as u64,
            ..Default::default()
        };
        let mut records: Vec<ProcessRecord> = self.slots.iter().map(|s| self.record(s)).collect();
        let own: Vec<u64> = self.slots.iter().map(Slot::pid).collect();
        let mut others: Vec<_> = self
            .seen
            .values()
            .filter(|(hb, at)| {
                !own.contains(&hb.pid) && at.elapsed() < Duration::from_secs(1) && alive(hb.pid)
            })
            .collect();
        others.sort_by_key(|(hb, _)| (hb.name(), hb.pid));
        for (hb, at) in others {
            let mut r = ProcessRecord {
                pid: hb.pid,
                health: health::ALIVE,
                uptime_ns: hb.uptime_ns,
                heartbeat: *hb,
                heartbeat_age_ns: at.elapsed().as_nanos() as u64,
                ..Default::default()
            };
            r.name = hb.name;
            records.push(r);
        }
        records.truncate(MAX_RECORDS);
        resp.n_processes = records.len() as u64;
        resp.processes[..records.len()].copy_from_slice(&records);
        resp
    }

    /// RESTART NAME: stop the process and start it again at once.
    fn restart_now(&mut self, name: &str) -> Result<String, Error> {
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

    /// Answers every pending control request.
    fn serve(&mut self, ports: &Ports) -> Result<(), Error> {
        while let Some(request) = ports.server.receive()? {
            let req = *request.payload();
            let name = text(&req.name);
            println!("  control: {} {name}", command::name(req.command));
            let result = match req.command {
                command::STATUS => Ok(self.status()),
                command::RESTART => self.restart_now(&name).map(|m| reply(true, &m)),
                command::SWAP => Ok(crate::swap::swap(self, ports, &req)),
                command::DOWN => {
                    self.stop_reason = Some("teleimp down".into());
                    Ok(reply(true, "stopping the graph"))
                }
                c => Err(format!("unknown command {c}").into()),
            };
            let resp = result.unwrap_or_else(|e| reply(false, &e.to_string()));
            ports.server.respond(request, resp)?;
        }
        Ok(())
    }
}

/// Attaches the heartbeats and the child exits to `ws`.
pub fn attach_common<'w, 'p>(
    ws: &'w WaitSet<ipc::Service>,
    ports: &'p Ports,
) -> Result<Vec<WaitSetGuard<'w, 'p, ipc::Service>>, Error> {
    let attach = |e| format!("cannot attach to the WaitSet: {e:?}");
    Ok(vec![
        ws.attach_notification(&ports.heartbeats).map_err(attach)?,
        ws.attach_notification(&ports.signals).map_err(attach)?,
    ])
}

/// A response with a message only.
pub fn reply(ok: bool, message: &str) -> ControlResponse {
    let mut r = ControlResponse {
        ok: ok as u64,
        supervisor_pid: std::process::id() as u64,
        ..Default::default()
    };
    put_text(&mut r.message, message);
    r
}

/// `teleimp up`: start, watch, stop, then release the graph's iceoryx2 resources.
pub fn up(graph: Graph, prefix: &str) -> Result<(), Error> {
    // Before any thread exists (the signal handler's included), so that SIGCHLD reaches
    // only the signalfd.
    block_sigchld()?;
    let result = supervise(graph, prefix);
    // The supervisor's own node is gone now; the domain is released only if no node of the
    // graph is left.
    match release_domain(&iceoryx_config(prefix)?) {
        Ok(report) => println!("teleimp up: iceoryx2: {report}"),
        Err(e) => eprintln!("teleimp up: {e}"),
    }
    if result.is_ok() {
        println!("graph down");
    }
    result
}

fn supervise(graph: Graph, prefix: &str) -> Result<(), Error> {
    let ctx = Context::new(SUPERVISOR_NAME, prefix)?;
    let ports = Ports {
        heartbeats: ctx.subscriber::<Heartbeat>(&HEARTBEAT)?,
        server: ctx.server::<ControlRequest, ControlResponse>(&CONTROL)?,
        signals: ChildSignals::new()?,
    };
    let logs = log_dir(prefix)?;
    println!(
        "teleimp up: graph {} ({} processes), prefix '{}', logs in {}",
        graph.origin.display(),
        graph.processes.len(),
        prefix,
        logs.display()
    );
    let slots = graph
        .processes
        .iter()
        .map(|(spec, binary)| Slot {
            spec: spec.clone(),
            binary: binary.clone(),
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
            log: logs.join(format!("{}.log", spec.name)),
        })
        .collect();
    let mut sup = Sup {
        prefix: prefix.to_string(),
        logs,
        slots,
        seen: HashMap::new(),
        next_instance: 0,
        stop_reason: None,
        cleanup_due: false,
        last_cleanup: Instant::now(),
        ticks: 0,
        estimator_control: ctx.publisher::<EstimatorCommand>(&ESTIMATOR_CONTROL)?,
        heartbeat: HeartbeatSender::new(&ctx, 0)?,
        graph,
        ctx,
    };
    let started = start_all(&mut sup, &ports);
    if let Err(e) = started {
        eprintln!("teleimp up: {e}");
        let n = sup.slots.iter().filter(|s| s.child.is_some()).count();
        eprintln!("teleimp up: stopping the {n} processes started so far");
        sup.stop_reason = Some("start-up failed".into());
        sup.stop_all();
        return Err("the graph did not start".into());
    }
    println!("graph up: stop it with Ctrl-C or `teleimp down`");
    std::io::stdout().flush()?;

    let supervised = {
        let ws = sup.ctx.waitset()?;
        let _guards = attach_common(&ws, &ports)?;
        let _server = ws
            .attach_notification(&ports.server)
            .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?;
        let _tick = ws
            .attach_interval(Duration::from_millis(100))
            .map_err(|e| format!("cannot attach to the WaitSet: {e:?}"))?;
        // An iceoryx2 failure ends supervision, but the graph is still stopped in order.
        teleimp_runtime::try_run_waitset(&ws, Duration::from_millis(100), |_| {
            sup.poll(&ports)?;
            sup.serve(&ports)?;
            if sup.stop_reason.is_some() {
                shutdown::request();
            }
            Ok(())
        })
    };
    if let Err(e) = supervised {
        eprintln!("teleimp up: {e}");
    }
    let why = sup
        .stop_reason
        .clone()
        .unwrap_or_else(|| "SIGINT/SIGTERM".into());
    sup.stop_reason = Some(why.clone());
    println!("teleimp up: stopping the graph ({why})");
    sup.heartbeat
        .send_now(process_state::STOPPING, sup.ticks, ipc_types::NoCounters)?;
    sup.stop_all();
    if why.starts_with("critical") {
        return Err(format!("the graph was stopped: {why}").into());
    }
    Ok(())
}

/// Starts the processes, each as soon as those its `after` names have sent their first
/// heartbeat (in graph order among those ready), and returns when every one has sent its
/// own; a process that ends or stays silent for `startup_timeout_s` before that stops the
/// start-up.
fn start_all(sup: &mut Sup, ports: &Ports) -> Result<(), Error> {
    let startup = Duration::from_secs_f64(sup.graph.settings.startup_timeout_s);
    let ws = sup.ctx.waitset()?;
    let _guards = attach_common(&ws, ports)?;
    let n = sup.slots.len();
    let after = sup
        .slots
        .iter()
        .map(|s| s.spec.after.iter().map(|d| sup.slot_index(d)).collect())
        .collect::<Result<Vec<Vec<usize>>, Error>>()?;
    let (mut started, mut up) = (vec![false; n], vec![false; n]);
    while up.iter().any(|u| !u) {
        for i in policy::ready_to_start(&after, &started, &up) {
            sup.start_slot(i)?;
            started[i] = true;
        }
        let pending: Vec<usize> = (0..n).filter(|&i| started[i] && !up[i]).collect();
        // Until one of the pending processes is up or fails, or the first one's start-up
        // timeout.
        let deadline = pending
            .iter()
            .map(|&i| sup.slots[i].started + startup)
            .min()
            .expect("a started process is pending while any is not up");
        let some_up = sup.wait_for(
            ports,
            &ws,
            deadline.saturating_duration_since(Instant::now()),
            |sup| {
                if let Some(r) = sup.stop_reason.take() {
                    return Err(r.into());
                }
                for &i in &pending {
                    let s = &sup.slots[i];
                    if s.child.is_none() || s.health == health::BACKOFF || s.health == health::DEAD
                    {
                        return Err(format!(
                            "{} {} before its first heartbeat; its log {}:\n    {}",
                            s.spec.name,
                            s.last_exit,
                            s.log.display(),
                            log_tail(&s.log, 8)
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
                .map(|&i| &sup.slots[i])
                .find(|s| s.started.elapsed() >= startup)
                .unwrap_or(&sup.slots[pending[0]]);
            return Err(format!(
                "{} sent no heartbeat within {:.1} s; its log {}:\n    {}",
                late.spec.name,
                startup.as_secs_f64(),
                late.log.display(),
                log_tail(&late.log, 8)
            )
            .into());
        }
        for &i in &pending {
            let s = &sup.slots[i];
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
            if let Some(note) = scheduling_note(s.pid(), &s.spec) {
                println!("  {:<20} {note}", "");
            }
        }
    }
    Ok(())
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

/// What became of a process's SCHED_FIFO priority, once, where one was asked for: applied,
/// or refused (the process runs at SCHED_OTHER; its log says why).
fn scheduling_note(pid: u64, spec: &ProcessSpec) -> Option<String> {
    let want = spec.priority?;
    // SAFETY: plain syscalls on a child process, reading into a struct we own.
    let (policy, prio) = unsafe {
        let mut p = libc::sched_param { sched_priority: 0 };
        let policy = libc::sched_getscheduler(pid as libc::pid_t);
        libc::sched_getparam(pid as libc::pid_t, &mut p);
        (policy, p.sched_priority)
    };
    Some(if policy == libc::SCHED_FIFO && prio == want {
        format!("SCHED_FIFO priority {want}")
    } else {
        format!("SCHED_FIFO priority {want} refused: runs at SCHED_OTHER (its log says why)")
    })
}

/// True while `pid` exists and is not a zombie.
pub fn alive(pid: u64) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .map(|(_, rest)| !rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
        Err(_) => false,
    }
}

/// Newest heartbeat per pid seen within `window`.
pub fn heartbeats_for(ctx: &Context, window: Duration) -> Result<HashMap<u64, Heartbeat>, Error> {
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

/// How long a short request (status, logs, down) waits: the supervisor answers between
/// two of its rounds, or after a swap in progress (at most `graph.swap_timeout_s` plus the
/// handover).
pub const SHORT_REQUEST: Duration = Duration::from_secs(15);

/// Sends `req` to the supervisor of graph `prefix` and returns its answer (None if no
/// supervisor runs).
pub fn request(
    ctx: &Context,
    req: ControlRequest,
    timeout: Duration,
) -> Result<Option<ControlResponse>, Error> {
    let client = ctx.client::<ControlRequest, ControlResponse>(&CONTROL)?;
    if client.servers() == 0 {
        return Ok(None);
    }
    Ok(Some(client.request(req, timeout)?))
}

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
    let resp = control(prefix, req, Duration::from_secs(30))?;
    println!("teleimp restart: {}", text(&resp.message));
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
    let body = std::fs::read_to_string(&path).map_err(|e| format!("cannot read {path}: {e}"))?;
    println!("==> {path} <==");
    print!("{body}");
    Ok(())
}
