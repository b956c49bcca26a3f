//! Shared pieces of the integration tests: a unique graph prefix and FRI port per test, a
//! graph file using the freshly built binaries, the supervisor as a child process that is
//! stopped (and, failing that, killed) when the test ends however it ends, and an observer
//! that reads heartbeats on the test's prefix.
#![allow(dead_code)]

pub mod fri_peer;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ipc_types::services::HEARTBEAT;
use ipc_types::Heartbeat;
use teleimp_runtime::{release_domain, Context, Subscriber};

pub const TELEIMP: &str = env!("CARGO_BIN_EXE_teleimp");
pub const ROBOT_SIM: &str = env!("CARGO_BIN_EXE_robot-sim");
pub const FRI_BRIDGE: &str = env!("CARGO_BIN_EXE_fri-bridge");
pub const EMG_ACQUISITION: &str = env!("CARGO_BIN_EXE_emg-acquisition");
pub const MOCAP_ACQUISITION: &str = env!("CARGO_BIN_EXE_mocap-acquisition");
pub const ESTIMATOR: &str = env!("CARGO_BIN_EXE_stiffness-estimator");
pub const MIN_EFFORT: &str = env!("CARGO_BIN_EXE_min-effort-solver");
pub const CMS_CDS: &str = env!("CARGO_BIN_EXE_cms-cds-solver");
pub const FT_ACQUISITION: &str = env!("CARGO_BIN_EXE_ft-acquisition");
pub const RECORDER: &str = env!("CARGO_BIN_EXE_recorder");
pub const VIZ: &str = env!("CARGO_BIN_EXE_viz");
pub const SITE_LINK: &str = env!("CARGO_BIN_EXE_site-link");

/// A prefix no other test (or test run) uses.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}{}{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A scratch directory for one test, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(prefix: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("teleimp-test-{prefix}"));
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes the simulated graph (fri-bridge with `bridge_args`, robot-sim) on `port` into
/// `dir`.
pub fn write_sim_graph(dir: &Path, port: u16, bridge_args: &[&str]) -> PathBuf {
    let extra: String = bridge_args.iter().map(|a| format!(", \"{a}\"")).collect();
    let text = format!(
        r#"
[graph]
description = "test graph"
startup_timeout_s = 20.0

[[process]]
name = "fri-bridge"
binary = "{FRI_BRIDGE}"
args = ["--bind", "127.0.0.1:{port}"{extra}]

[[process]]
name = "robot-sim"
binary = "{ROBOT_SIM}"
args = ["--remote", "127.0.0.1:{port}", "--netft-port", "0"]
after = ["fri-bridge"]
"#
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Writes the whole simulated graph (acquisition, estimator, solvers, bridge, robot) on
/// `port` into `dir`, with the supervision keys of configs/graphs/sim.toml; `estimator`
/// is added to the estimator's keys (args, for instance). The robot loop has the default
/// graph's scheduling (robot-sim and bridge at SCHED_FIFO above the solvers, the two on
/// CPU 1), as on the real robot: restarts and swaps start processes, and on a shared 2-core
/// machine that CPU load must not delay the loop; on one CPU, a stall of the VM's vCPU
/// stops robot-sim with the bridge and counts as robot-sim's overrun, as the default
/// graph's does.
pub fn write_full_graph(dir: &Path, port: u16, estimator: &str) -> PathBuf {
    write_full_graph_with(dir, port, estimator, &[], &[])
}

/// As [`write_full_graph`], with extra arguments for fri-bridge and robot-sim.
pub fn write_full_graph_with(
    dir: &Path,
    port: u16,
    estimator: &str,
    bridge_args: &[&str],
    robot_args: &[&str],
) -> PathBuf {
    let extra = |args: &[&str]| -> String { args.iter().map(|a| format!(", \"{a}\"")).collect() };
    let (bridge_extra, robot_extra) = (extra(bridge_args), extra(robot_args));
    let text = format!(
        r#"
[graph]
description = "full test graph"
startup_timeout_s = 20.0

[[process]]
name = "emg-acquisition"
binary = "{EMG_ACQUISITION}"
restart = "on-failure"

[[process]]
name = "mocap-acquisition"
binary = "{MOCAP_ACQUISITION}"
restart = "never"

[[process]]
name = "stiffness-estimator"
binary = "{ESTIMATOR}"
restart = "on-failure"
hot_swap = true
{estimator}

[[process]]
name = "fri-bridge"
binary = "{FRI_BRIDGE}"
args = ["--bind", "127.0.0.1:{port}", "--control-mode", "joint-impedance"{bridge_extra}]
priority = 70
cpus = [1]
cpu_dma_latency_us = 0
critical = true
stop_last = true

[[process]]
name = "min-effort-solver"
binary = "{MIN_EFFORT}"
priority = 60
cpus = [1]
restart = "on-failure"

[[process]]
name = "cms-cds-solver"
binary = "{CMS_CDS}"
priority = 60
cpus = [1]
restart = "on-failure"

[[process]]
name = "robot-sim"
binary = "{ROBOT_SIM}"
args = ["--remote", "127.0.0.1:{port}", "--netft-port", "0"{robot_extra}]
priority = 80
cpus = [1]
cpu_dma_latency_us = 0
after = ["fri-bridge"]
critical = true
"#
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The README's example node (examples/hello.rs, built with the other examples).
pub fn hello_binary() -> PathBuf {
    let hello = Path::new(TELEIMP).parent().unwrap().join("examples/hello");
    assert!(hello.exists(), "{} not built", hello.display());
    hello
}

/// Writes a graph of one `hello` node into `dir`.
pub fn write_hello_graph(dir: &Path) -> PathBuf {
    let graph = dir.join("hello.toml");
    let text = format!(
        "[[process]]\nname = \"hello\"\nbinary = \"{}\"\n",
        hello_binary().display()
    );
    std::fs::write(&graph, text).unwrap();
    graph
}

/// The pids of every process started into graph `prefix` (its environment names it), the
/// test process itself left out.
pub fn graph_pids(prefix: &str) -> Vec<u64> {
    let me = std::process::id() as u64;
    let needle = format!("{}={prefix}\0", ipc_types::services::PREFIX_ENV);
    let mut pids: Vec<u64> = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u64>().ok())
        .filter(|&pid| pid != me && alive(pid))
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/environ"))
                .is_ok_and(|env| env.windows(needle.len()).any(|w| w == needle.as_bytes()))
        })
        .collect();
    pids.sort_unstable();
    pids
}

/// Sends `signal` to `pid`.
pub fn signal(pid: u64, signal: i32) {
    // SAFETY: a signal to a process of the test's own graph.
    assert_eq!(unsafe { libc::kill(pid as i32, signal) }, 0, "kill {pid}");
}

/// A child process that is sent SIGTERM, then SIGKILL, when dropped.
pub struct Guard {
    pub child: Child,
    pub name: String,
}

impl Guard {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGTERM, then wait up to `timeout`; SIGKILL if it is still running.
    pub fn stop(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        if let Ok(Some(s)) = self.child.try_wait() {
            return Some(s);
        }
        // SAFETY: signalling our own unreaped child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        eprintln!("{} did not stop within {timeout:?}: killing it", self.name);
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(10));
    }
}

/// Starts `binary ARGS` in the graph `prefix` with its output piped (for the test to read),
/// stopped when the guard is dropped.
pub fn spawn(binary: &str, prefix: &str, args: &[&str]) -> Guard {
    let child = Command::new(binary)
        .args(args)
        .env(ipc_types::services::PREFIX_ENV, prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    Guard {
        child,
        name: binary.rsplit('/').next().unwrap().to_string(),
    }
}

/// `teleimp up` running in the background, its stdout collected line by line.
pub struct Supervisor {
    pub guard: Guard,
    pub lines: Arc<Mutex<Vec<String>>>,
}

/// `program` run through `wrapper` (a program and its arguments that then runs it, e.g.
/// setpriv or `ip netns exec NS`); empty: `program` itself.
pub fn command_via(wrapper: &[&str], program: &str) -> Command {
    match wrapper.split_first() {
        Some((first, args)) => {
            let mut c = Command::new(first);
            c.args(args).arg(program);
            c
        }
        None => Command::new(program),
    }
}

impl Supervisor {
    pub fn start(graph: &Path, prefix: &str) -> Self {
        Self::start_via(&[], graph, prefix)
    }

    /// As [`Supervisor::start`], run through `wrapper` (a program and its arguments that
    /// then runs teleimp, e.g. setpriv); empty: teleimp itself.
    pub fn start_via(wrapper: &[&str], graph: &Path, prefix: &str) -> Self {
        Self::start_full(wrapper, graph, prefix, &[])
    }

    /// As [`Supervisor::start`], with more arguments of `teleimp up` (e.g. --port-offset).
    pub fn start_with(graph: &Path, prefix: &str, up_args: &[&str]) -> Self {
        Self::start_full(&[], graph, prefix, up_args)
    }

    /// As [`Supervisor::start_via`], with more arguments of `teleimp up`.
    pub fn start_full(wrapper: &[&str], graph: &Path, prefix: &str, up_args: &[&str]) -> Self {
        let mut child = command_via(wrapper, TELEIMP)
            .args(["up", "--prefix", prefix])
            .args(up_args)
            .arg(graph)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start teleimp up");
        let lines = Arc::new(Mutex::new(Vec::new()));
        let out = child.stdout.take().unwrap();
        let sink = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                println!("[teleimp up] {line}");
                sink.lock().unwrap().push(line);
            }
        });
        let sup = Self {
            guard: Guard {
                child,
                name: "teleimp up".into(),
            },
            lines,
        };
        sup.wait_for_line("graph up", Duration::from_secs(60));
        sup
    }

    pub fn wait_for_line(&self, needle: &str, timeout: Duration) -> String {
        let t0 = Instant::now();
        loop {
            if let Some(l) = self
                .lines
                .lock()
                .unwrap()
                .iter()
                .find(|l| l.contains(needle))
            {
                return l.clone();
            }
            assert!(
                t0.elapsed() < timeout,
                "no line containing '{needle}' from teleimp up within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Runs `teleimp ARGS --prefix PREFIX` to completion.
pub fn teleimp(prefix: &str, args: &[&str]) -> Output {
    let mut all = args.to_vec();
    all.extend(["--prefix", prefix]);
    run_teleimp(&all)
}

/// Runs `teleimp ARGS` to completion, echoing what it printed.
pub fn run_teleimp(args: &[&str]) -> Output {
    let out = Command::new(TELEIMP)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run teleimp");
    println!(
        "[teleimp {}] status {:?}\n{}{}",
        args.join(" "),
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Reads the heartbeats of a graph from the test process. On drop it releases the graph's
/// iceoryx2 domain if nothing else of the graph is alive, so tests leave no files behind.
pub struct Observer {
    // Field order: the subscriber must go before the node.
    ports: Option<(Subscriber<Heartbeat>, Context)>,
    prefix: String,
    site: String,
    pub latest: HashMap<String, Heartbeat>,
}

impl Observer {
    pub fn new(prefix: &str) -> Self {
        Self::in_site(prefix, "")
    }

    /// The observer of one site of a graph of two (its own iceoryx2 domain).
    pub fn in_site(prefix: &str, site: &str) -> Self {
        let config = teleimp_runtime::site_config(prefix, site).unwrap();
        let ctx = Context::in_domain(
            &format!("test-observer-{}", std::process::id()),
            prefix,
            &config,
        )
        .unwrap();
        let sub = ctx.subscriber(&HEARTBEAT).unwrap();
        Self {
            ports: Some((sub, ctx)),
            prefix: prefix.to_string(),
            site: site.to_string(),
            latest: HashMap::new(),
        }
    }

    /// The observer's node, to open more subscribers in its domain.
    pub fn context(&self) -> &Context {
        &self.ports.as_ref().unwrap().1
    }

    pub fn poll(&mut self) {
        let latest = &mut self.latest;
        let (sub, _) = self.ports.as_ref().unwrap();
        sub.receive_all(|h| {
            latest.insert(h.name(), *h);
        })
        .unwrap();
    }

    /// Waits until `name`'s heartbeat satisfies `pred`; returns that heartbeat.
    pub fn wait_for(
        &mut self,
        name: &str,
        timeout: Duration,
        pred: impl Fn(&Heartbeat) -> bool,
    ) -> Heartbeat {
        let t0 = Instant::now();
        loop {
            self.poll();
            if let Some(h) = self.latest.get(name).filter(|h| pred(h)) {
                return *h;
            }
            assert!(
                t0.elapsed() < timeout,
                "{name}: condition not met within {timeout:?}; last heartbeat {:?}",
                self.latest.get(name)
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The next heartbeat of `name` sent after now.
    pub fn fresh(&mut self, name: &str) -> Heartbeat {
        let now = ipc_types::monotonic_ns();
        self.wait_for(name, Duration::from_secs(5), |h| h.header.stamp_ns > now)
    }
}

impl Drop for Observer {
    fn drop(&mut self) {
        self.ports = None;
        if let Ok(config) = teleimp_runtime::site_config(&self.prefix, &self.site) {
            let _ = release_domain(&config);
        }
    }
}

/// True while `pid` exists and is not a zombie.
pub fn alive(pid: u64) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rsplit_once(')')
                .is_some_and(|(_, r)| !r.trim_start().starts_with('Z'))
        })
        .unwrap_or(false)
}

/// Asserts that none of `pids` runs any more and that the graph `prefix` left no iceoryx2
/// file behind.
pub fn assert_graph_gone(prefix: &str, pids: &[u64]) {
    for &pid in pids {
        assert!(!alive(pid), "pid {pid} still running after teleimp down");
    }
    assert_eq!(leftover_iceoryx_files(prefix), Vec::<PathBuf>::new());
}

/// Files iceoryx2 left for the graph `prefix` (shared memory and its root directory).
pub fn leftover_iceoryx_files(prefix: &str) -> Vec<PathBuf> {
    let needle = format!("iox2_{prefix}_");
    let mut found = Vec::new();
    let mut stack = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p.clone());
            }
            if e.file_name().to_string_lossy().contains(&needle) {
                found.push(p);
            }
        }
    }
    found
}

/// Held by a test while it runs a 1 kHz FRI loop whose timing it checks: the tests of one
/// binary run such graphs one at a time. Two of them at once on a 2-core machine (each
/// with 5-8 processes) make robot-sim see late answers, drop to monitor mode as a real
/// KUKA controller would, and fail tests about command-mode behaviour for a reason that
/// is not theirs. Poisoning is ignored: a failed test must not fail the next.
pub fn fri_loop_exclusive() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// robot-sim left command mode only as a KUKA controller does when answers are late or
/// missing on a stalled host, never for what the remote commanded: no limit stop, no fault,
/// and no more drops than the misses explain (a drop needs more than the default
/// `ok_max_misses`, 5, of 100 cycles; crates/fri QualityThresholds). A test about what
/// the commands do asserts this instead of no drop at all: on the shared 2-core CI machine
/// a VM stall dropped the robot once in a suite run (engage_live, a CI run of 1337 s),
/// which is the host's timing, measured by `teleimp latency`, not the behaviour under
/// test. Returns the drops, which the caller prints.
pub fn assert_drops_only_from_timing(robot: &ipc_types::RobotSimCounters) -> u64 {
    assert_eq!((robot.limit_stops, robot.sim_faults), (0, 0), "{robot:?}");
    let misses = robot.late + robot.missing;
    assert!(
        robot.drops_to_monitor * 6 <= misses,
        "{} drops to monitor mode on only {misses} late or missing answers: {robot:?}",
        robot.drops_to_monitor
    );
    if robot.drops_to_monitor > 0 {
        println!(
            "robot-sim dropped to monitor mode {} time(s) on {misses} late or missing              answers: the host's timing",
            robot.drops_to_monitor
        );
    }
    robot.drops_to_monitor
}

/// The simulated graph of one test, up and in command mode: its own prefix and FRI port,
/// the supervisor, and an observer of its heartbeats.
pub struct SimGraph {
    pub prefix: String,
    pub port: u16,
    /// Dropped explicitly (`take`) before checks that need the test's node gone.
    pub obs: Option<Observer>,
    pub sup: Supervisor,
    pub tmp: TempDir,
    /// Last: released after the graph is down.
    _exclusive: std::sync::MutexGuard<'static, ()>,
}

impl SimGraph {
    /// Starts it and waits until robot-sim is in command mode; returns that heartbeat too.
    pub fn start(tag: &str) -> (Self, Heartbeat) {
        Self::start_with(tag, &[])
    }

    /// As [`SimGraph::start`], with extra arguments for fri-bridge.
    pub fn start_with(tag: &str, bridge_args: &[&str]) -> (Self, Heartbeat) {
        Self::start_graph(tag, |dir, port| write_sim_graph(dir, port, bridge_args))
    }

    /// As [`SimGraph::start`], with the graph file that `write(dir, port)` writes.
    pub fn start_graph(tag: &str, write: impl FnOnce(&Path, u16) -> PathBuf) -> (Self, Heartbeat) {
        let exclusive = fri_loop_exclusive();
        let prefix = unique_prefix(tag);
        let tmp = TempDir::new(&prefix);
        let port = free_udp_port();
        let graph = write(&tmp.0, port);
        let sup = Supervisor::start(&graph, &prefix);
        let mut obs = Observer::new(&prefix);
        let commanding = obs.wait_for("robot-sim", Duration::from_secs(15), |h| {
            h.counters_as::<ipc_types::RobotSimCounters>().fri_state
                == ipc_types::fri_state::COMMAND
        });
        let g = Self {
            prefix,
            port,
            obs: Some(obs),
            sup,
            tmp,
            _exclusive: exclusive,
        };
        (g, commanding)
    }

    pub fn obs(&mut self) -> &mut Observer {
        self.obs.as_mut().expect("observer still open")
    }

    /// `teleimp down`, and the supervisor's clean exit; returns its output lines.
    pub fn down(mut self) -> Vec<String> {
        self.obs = None;
        assert!(teleimp(&self.prefix, &["down"]).status.success());
        let status = self
            .sup
            .guard
            .stop(Duration::from_secs(10))
            .expect("supervisor exited");
        assert!(status.success(), "teleimp up ended with {status:?}");
        let lines = self.sup.lines.lock().unwrap().clone();
        lines
    }
}

/// Waits for `g` to exit: (success, stdout, stderr).
pub fn finish(mut g: Guard, timeout: Duration) -> (bool, String, String) {
    use std::io::Read;
    let t0 = Instant::now();
    while g.child.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < timeout, "{} did not finish", g.name);
        std::thread::sleep(Duration::from_millis(20));
    }
    let (mut out, mut err) = (String::new(), String::new());
    g.child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    g.child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (g.child.wait().unwrap().success(), out, err)
}

/// The number printed just before `what` in a process's "stopped after" line.
pub fn count_before(out: &str, what: &str) -> u64 {
    let line = out
        .lines()
        .find(|l| l.contains("stopped after"))
        .expect("a 'stopped after' line");
    line.split(what)
        .next()
        .and_then(|head| head.rsplit([' ', '(', ',']).find(|s| !s.is_empty()))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count before '{what}' in '{line}'"))
}

/// `teleimp down`, then the supervisor's exit (it must succeed) and its output lines.
pub fn down(prefix: &str, mut sup: Supervisor) -> Vec<String> {
    assert!(teleimp(prefix, &["down"]).status.success());
    let status = sup
        .guard
        .stop(Duration::from_secs(15))
        .expect("supervisor exited");
    assert!(status.success(), "teleimp up ended with {status:?}");
    let lines = sup.lines.lock().unwrap().clone();
    lines
}
