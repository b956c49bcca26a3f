//! Process graph files: which processes `teleimp up` starts, in which order, with which
//! arguments. Everything is checked before the first process starts.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use teleimp_config::{self as config, ConfigError, Range};

pub use crate::policy::RestartPolicy;

/// The graph `teleimp up` runs without an argument.
pub const DEFAULT_GRAPH: &str = include_str!("../../../configs/graphs/sim.toml");
pub const DEFAULT_GRAPH_NAME: &str = "<embedded configs/graphs/sim.toml>";
/// Environment variable that tells every process of a graph which graph file it belongs
/// to (an absolute path, or [`DEFAULT_GRAPH_NAME`]); the recorder stores that file.
pub const GRAPH_ENV: &str = "TELEIMP_GRAPH";
/// The largest graph file read: 1 MiB. The shipped graphs are at most 3.4 kB
/// (configs/graphs/sim.toml, nine processes); a graph of a hundred processes with long
/// argument lists stays far below it, and anything larger is refused unread
/// ([`config::read_text`]).
pub const GRAPH_CAP: config::SizeCap = config::SizeCap {
    bytes: 1 << 20,
    what: "a graph file",
};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphFile {
    #[serde(default)]
    pub graph: GraphSettings,
    pub process: Vec<ProcessSpec>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphSettings {
    pub description: String,
    /// How long a process may take to send its first heartbeat.
    pub startup_timeout_s: f64,
    /// How long a process may take to exit after SIGTERM before it is killed.
    pub stop_timeout_s: f64,
    /// A process is stalled when its heartbeat is late by this many heartbeat periods.
    pub stall_factor: f64,
    /// Delay before the first restart of a failed process; doubled for each further one.
    pub backoff_initial_ms: u64,
    pub backoff_max_ms: u64,
    /// A process that ran this long before it failed starts its backoff (and its count
    /// towards `max_restarts`) over.
    pub stable_after_s: f64,
    /// How long a hot-swap candidate may take to become healthy and close to the running
    /// instance.
    pub swap_timeout_s: f64,
    /// The graph's UDP ports by name (`[graph.ports]`), written `${ports.NAME}` in the
    /// processes' `args`; `teleimp up --port-offset N` moves them all, so that a second
    /// graph runs beside the first.
    pub ports: BTreeMap<String, u16>,
    /// The site this graph is, when the graph is split over two sites (an operator's and a
    /// robot's) linked by `teleimp link`: its own iceoryx2 domain. Empty: one site.
    pub site: String,
    /// The link file (relative to this file's directory) naming the services that cross
    /// between the two sites; both sites' graph files name the same one.
    pub link: Option<PathBuf>,
    /// Steps `teleimp up --check` prints after the check, numbered: a real robot's
    /// bring-up (configs/graphs/lwr4.toml).
    pub checklist: Vec<String>,
}

impl Default for GraphSettings {
    fn default() -> Self {
        Self {
            description: String::new(),
            startup_timeout_s: 10.0,
            stop_timeout_s: 3.0,
            stall_factor: 5.0,
            backoff_initial_ms: 20,
            backoff_max_ms: 2000,
            stable_after_s: 10.0,
            swap_timeout_s: 5.0,
            ports: BTreeMap::new(),
            site: String::new(),
            link: None,
            checklist: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Name of the process in the graph; also its heartbeat name (passed as --name).
    pub name: String,
    /// A program next to the teleimp binary or on PATH, or a path (relative to the graph
    /// file's directory).
    pub binary: String,
    #[serde(default)]
    pub args: Vec<String>,
    /// Processes whose heartbeat must be seen before this one starts.
    #[serde(default)]
    pub after: Vec<String>,
    /// What the supervisor does when the process ends or stalls.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Restarts in a row (each after less than `graph.stable_after_s` of running) before
    /// the supervisor gives up on the process.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// The graph cannot run without it: when it ends for good, the graph is stopped.
    #[serde(default)]
    pub critical: bool,
    /// Stopped after all the others (the FRI bridge: it holds the robot until the rest is
    /// down).
    #[serde(default)]
    pub stop_last: bool,
    /// Supports `teleimp swap`: a standby instance that takes over without a gap (the
    /// stiffness estimator). The supervisor gives each instance its `--instance` id.
    #[serde(default)]
    pub hot_swap: bool,
    /// SCHED_FIFO priority 1..=99 (passed as --rt-priority); the process applies it when
    /// permitted and reports a refusal, and runs at SCHED_OTHER then.
    #[serde(default)]
    pub priority: Option<i32>,
    /// CPUs to pin the process to (--cpus).
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// Lock the process's memory (--mlockall).
    #[serde(default)]
    pub mlockall: bool,
    /// Hold the CPUs' wake-up latency at most this many microseconds while the process
    /// runs (--cpu-dma-latency-us; 0: CPUs poll instead of halting when idle).
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
}

impl ProcessSpec {
    /// The real-time flags of the process's command line.
    pub fn realtime_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(p) = self.priority {
            a.extend(["--rt-priority".to_string(), p.to_string()]);
        }
        if !self.cpus.is_empty() {
            let cpus: Vec<String> = self.cpus.iter().map(|c| c.to_string()).collect();
            a.extend(["--cpus".to_string(), cpus.join(",")]);
        }
        if self.mlockall {
            a.push("--mlockall".to_string());
        }
        if let Some(us) = self.cpu_dma_latency_us {
            a.extend(["--cpu-dma-latency-us".to_string(), us.to_string()]);
        }
        a
    }
}

fn default_max_restarts() -> u32 {
    5
}

/// The ports moved by `offset`; each must stay a port (1..=65535) and differ from the
/// others. An error names the port.
fn offset_ports(
    ports: &BTreeMap<String, u16>,
    offset: u16,
) -> Result<BTreeMap<String, u16>, (String, String)> {
    let mut moved = BTreeMap::new();
    for (name, &port) in ports {
        let fail = |reason: String| Err((name.clone(), reason));
        if port == 0 {
            return fail("0 is not a port: give the port the process is to use".into());
        }
        let Some(p) = port.checked_add(offset) else {
            return fail(format!("{port} + --port-offset {offset} is beyond 65535"));
        };
        if let Some((other, _)) = moved.iter().find(|(_, &q)| q == p) {
            return fail(format!("port {p} is also graph.ports.{other}"));
        }
        moved.insert(name.clone(), p);
    }
    Ok(moved)
}

/// Why an argument's `${...}` cannot be replaced.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ArgError {
    Unclosed(String),
    NotPorts {
        arg: String,
        key: String,
    },
    NoPort {
        arg: String,
        name: String,
        known: Vec<String>,
    },
}

impl fmt::Display for ArgError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unclosed(arg) => write!(f, "'{arg}': '${{' without its '}}'"),
            Self::NotPorts { arg, key } => {
                write!(
                    f,
                    "'{arg}': only ${{ports.NAME}} is replaced, not ${{{key}}}"
                )
            }
            Self::NoPort { arg, name, known } => write!(
                f,
                "'{arg}': no port '{name}' in [graph.ports] (it has: {})",
                known.join(", ")
            ),
        }
    }
}

impl std::error::Error for ArgError {}

/// `arg` with every `${ports.NAME}` replaced by the graph's port NAME.
fn expand_ports(arg: &str, ports: &BTreeMap<String, u16>) -> Result<String, ArgError> {
    let (mut out, mut rest) = (String::new(), arg);
    while let Some(at) = rest.find("${") {
        out.push_str(&rest[..at]);
        let tail = &rest[at + 2..];
        let end = tail
            .find('}')
            .ok_or_else(|| ArgError::Unclosed(arg.into()))?;
        let key = &tail[..end];
        let name = key
            .strip_prefix("ports.")
            .ok_or_else(|| ArgError::NotPorts {
                arg: arg.into(),
                key: key.into(),
            })?;
        let port = ports.get(name).ok_or_else(|| ArgError::NoPort {
            arg: arg.into(),
            name: name.into(),
            known: ports.keys().cloned().collect(),
        })?;
        out.push_str(&port.to_string());
        rest = &tail[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The program of a site's end of the link (processes/site-link).
pub const LINK_BINARY: &str = "site-link";

/// A checked graph, ready to start.
#[derive(Debug, Clone)]
pub struct Graph {
    pub origin: PathBuf,
    /// Working directory of the processes (the graph file's directory).
    pub dir: PathBuf,
    pub settings: GraphSettings,
    pub processes: Vec<(ProcessSpec, PathBuf)>,
    /// The checked link file, for a graph of two sites.
    pub link: Option<crate::link::Link>,
}

impl ProcessSpec {
    /// Whether the process is site-link, a site's end of the link.
    pub fn is_link(&self) -> bool {
        Path::new(&self.binary).file_name() == Some(LINK_BINARY.as_ref())
    }
}

/// Loads `path`, or the embedded default graph when `None`, and checks it; its ports are
/// moved by `port_offset`.
pub fn load(path: Option<&Path>, port_offset: u16) -> Result<Graph, ConfigError> {
    let (file, origin, dir) = match path {
        Some(p) => {
            let file: GraphFile = config::load_capped(p, GRAPH_CAP)?;
            let dir = p
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .map(Path::to_path_buf)
                .unwrap_or_else(|| PathBuf::from("."));
            (file, p.to_path_buf(), dir)
        }
        None => {
            let origin = PathBuf::from(DEFAULT_GRAPH_NAME);
            let file: GraphFile = config::parse(DEFAULT_GRAPH, &origin)?;
            (file, origin, PathBuf::from("."))
        }
    };
    check(file, origin, dir, port_offset)
}

fn check(
    mut file: GraphFile,
    origin: PathBuf,
    dir: PathBuf,
    port_offset: u16,
) -> Result<Graph, ConfigError> {
    let bad = |key: String, reason: String| config::invalid(&origin, key, reason);
    file.graph.ports = offset_ports(&file.graph.ports, port_offset)
        .map_err(|(name, reason)| bad(format!("graph.ports.{name}"), reason))?;
    for (i, p) in file.process.iter_mut().enumerate() {
        for (j, arg) in p.args.iter_mut().enumerate() {
            *arg = expand_ports(arg, &file.graph.ports)
                .map_err(|reason| bad(format!("process[{i}].args[{j}]"), reason.to_string()))?;
        }
    }
    let s = &file.graph;
    let within = |key: &str, v: f64, range: Range| {
        range
            .check(format!("graph.{key}"), v)
            .map_err(|e| e.at(&origin))
    };
    let (minutes_10, hour) = (
        Range::above(0.0, 600.0, "s"),
        Range::above(0.0, 3600.0, "s"),
    );
    within("startup_timeout_s", s.startup_timeout_s, minutes_10)?;
    within("stop_timeout_s", s.stop_timeout_s, minutes_10)?;
    let periods = Range::closed(1.5, 600.0, "heartbeat periods");
    within("stall_factor", s.stall_factor, periods)?;
    let initial = s.backoff_initial_ms as f64;
    let ms = Range::closed(1.0, 60_000.0, "ms");
    within("backoff_initial_ms", initial, ms)?;
    // From backoff_initial_ms.
    let max = Range::closed(initial, 600_000.0, "ms");
    within("backoff_max_ms", s.backoff_max_ms as f64, max)?;
    within("stable_after_s", s.stable_after_s, hour)?;
    within("swap_timeout_s", s.swap_timeout_s, hour)?;
    if file.process.is_empty() {
        return Err(bad("process".into(), "the graph has no [[process]]".into()));
    }
    let mut processes = Vec::new();
    for (i, p) in file.process.iter().enumerate() {
        if p.name.is_empty() || p.name.len() > ipc_types::Heartbeat::NAME_LEN {
            return Err(bad(
                format!("process[{i}].name"),
                format!("must be 1 to {} bytes", ipc_types::Heartbeat::NAME_LEN),
            ));
        }
        if !p
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(bad(
                format!("process[{i}].name"),
                format!("'{}' may contain only letters, digits, '-' and '_'", p.name),
            ));
        }
        if file.process[..i].iter().any(|q| q.name == p.name) {
            return Err(bad(
                format!("process[{i}].name"),
                format!("'{}' is used twice", p.name),
            ));
        }
        for (j, dep) in p.after.iter().enumerate() {
            if !file.process[..i].iter().any(|q| &q.name == dep) {
                return Err(bad(
                    format!("process[{i}].after[{j}]"),
                    format!("'{dep}' is not a process listed before '{}'", p.name),
                ));
            }
        }
        if let Some(prio) = p.priority {
            if !(1..=99).contains(&prio) {
                return Err(bad(
                    format!("process[{i}].priority"),
                    format!("{prio}: a SCHED_FIFO priority is 1..=99"),
                ));
            }
        }
        if let Some(c) = p.cpus.iter().find(|&&c| c >= 1024) {
            return Err(bad(
                format!("process[{i}].cpus"),
                format!("CPU {c}: at most 1023"),
            ));
        }
        for flag in [
            "--rt-priority",
            "--cpus",
            "--mlockall",
            "--cpu-dma-latency-us",
        ] {
            if p.args
                .iter()
                .any(|a| a == flag || a.starts_with(&format!("{flag}=")))
            {
                return Err(bad(
                    format!("process[{i}].args"),
                    format!(
                        "{flag}: use the process's priority, cpus, mlockall and \
                         cpu_dma_latency_us keys"
                    ),
                ));
            }
        }
        if p.max_restarts > 1000 {
            return Err(bad(
                format!("process[{i}].max_restarts"),
                "must be at most 1000".into(),
            ));
        }
        if p.hot_swap
            && p.args
                .iter()
                .any(|a| a == "--instance" || a.starts_with("--instance="))
        {
            return Err(bad(
                format!("process[{i}].args"),
                "a hot_swap process gets its --instance from the supervisor".into(),
            ));
        }
        let path = resolve_binary(&p.binary, &dir)
            .map_err(|reason| bad(format!("process[{i}].binary"), reason.to_string()))?;
        processes.push((p.clone(), path));
    }
    let link = check_link(&file, &dir).map_err(|(key, reason)| bad(key, reason))?;
    Ok(Graph {
        origin,
        dir,
        settings: file.graph,
        processes,
        link,
    })
}

/// The site and the link of a graph of two sites: the site is named, it is one of the link
/// file's, and exactly one process is `teleimp link` (and none without a link file).
fn check_link(file: &GraphFile, dir: &Path) -> Result<Option<crate::link::Link>, (String, String)> {
    let s = &file.graph;
    ipc_types::services::validate_site(&s.site)
        .map_err(|r| ("graph.site".to_string(), r.to_string()))?;
    let links: Vec<usize> = (0..file.process.len())
        .filter(|&i| file.process[i].is_link())
        .collect();
    let Some(path) = &s.link else {
        return match links.first() {
            Some(i) => Err((
                format!("process[{i}]"),
                format!("{LINK_BINARY} needs [graph] link, the file of the services that cross"),
            )),
            None => Ok(None),
        };
    };
    let link = crate::link::load(&dir.join(path)).map_err(|e| {
        (
            "graph.link".to_string(),
            format!("{}: {}: {}", e.file.display(), e.key, e.reason),
        )
    })?;
    if s.site.is_empty() {
        return Err((
            "graph.site".into(),
            format!(
                "a graph with a link is one of its sites: {} or {}",
                link.sites[0], link.sites[1]
            ),
        ));
    }
    if !link.sites.contains(&s.site) {
        return Err((
            "graph.site".into(),
            format!(
                "'{}' is not a site of {} ({}, {})",
                s.site,
                link.origin.display(),
                link.sites[0],
                link.sites[1]
            ),
        ));
    }
    match links.as_slice() {
        [_] => Ok(Some(link)),
        [] => Err((
            "process".into(),
            format!("the graph has a link but no process runs {LINK_BINARY}"),
        )),
        [_, second, ..] => Err((
            format!("process[{second}]"),
            format!("a second {LINK_BINARY}: one per site"),
        )),
    }
}

/// A program that cannot be run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BinaryError {
    NotExecutable(PathBuf),
    /// Not next to teleimp nor on PATH; the first directory looked in.
    NotFound {
        binary: String,
        searched: Option<String>,
    },
}

impl fmt::Display for BinaryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotExecutable(p) => write!(f, "'{}' is not an executable file", p.display()),
            Self::NotFound { binary, searched } => write!(
                f,
                "program '{binary}' not found next to teleimp or on PATH (build it with `cargo \
                 build --release`); searched {}",
                searched.as_deref().unwrap_or("nothing")
            ),
        }
    }
}

impl std::error::Error for BinaryError {}

/// Finds a program: a path (with a '/') relative to `dir`; else next to this executable
/// (where cargo puts every binary of the workspace); else on PATH.
pub fn resolve_binary(binary: &str, dir: &Path) -> Result<PathBuf, BinaryError> {
    let is_executable = |p: &Path| {
        use std::os::unix::fs::PermissionsExt;
        p.metadata()
            .map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
            .unwrap_or(false)
    };
    if binary.contains('/') {
        let p = dir.join(binary);
        // Absolute: the processes run in the graph's directory, so a path relative to the
        // current directory would no longer name the program there.
        return if is_executable(&p) {
            Ok(std::path::absolute(&p).unwrap_or(p))
        } else {
            Err(BinaryError::NotExecutable(p))
        };
    }
    let own_dir = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf));
    let mut searched = Vec::new();
    for d in own_dir.into_iter().chain(
        std::env::var_os("PATH")
            .iter()
            .flat_map(std::env::split_paths),
    ) {
        let p = d.join(binary);
        if is_executable(&p) {
            return Ok(p);
        }
        searched.push(d.display().to_string());
    }
    Err(BinaryError::NotFound {
        binary: binary.to_string(),
        searched: searched.into_iter().next(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_are_moved_and_written_into_the_args() {
        let text = "[graph.ports]\nfri = 50000\nnetft = 50010\n[[process]]\nname = 'a'\n\
                    binary = '/bin/true'\nargs = ['--bind', '127.0.0.1:${ports.fri}', \
                    '${ports.netft}${ports.fri}']\n";
        let file: GraphFile = config::parse(text, Path::new("t.toml")).unwrap();
        let g = check(file.clone(), "t.toml".into(), ".".into(), 0).unwrap();
        assert_eq!(
            g.processes[0].0.args[1..],
            ["127.0.0.1:50000", "5001050000"]
        );
        let g = check(file, "t.toml".into(), ".".into(), 7).unwrap();
        assert_eq!(g.settings.ports["fri"], 50007);
        assert_eq!(g.processes[0].0.args[1], "127.0.0.1:50007");
    }

    #[test]
    fn bad_ports_and_placeholders_are_named() {
        let ports = BTreeMap::from([("fri".to_string(), 65530), ("robot".to_string(), 65531)]);
        let e = offset_ports(&ports, 10).unwrap_err();
        assert_eq!(e.0, "fri");
        assert!(e.1.contains("beyond 65535"), "{e:?}");
        let e = offset_ports(&BTreeMap::from([("x".to_string(), 0)]), 0).unwrap_err();
        assert!(e.1.contains("0 is not a port"), "{e:?}");
        let same = BTreeMap::from([("a".to_string(), 5), ("b".to_string(), 5)]);
        assert!(offset_ports(&same, 0)
            .unwrap_err()
            .1
            .contains("also graph.ports.a"));
        let e = expand_ports("x${ports.nope}", &ports)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no port 'nope'") && e.contains("fri, robot"),
            "{e}"
        );
        assert!(expand_ports("${HOME}", &ports)
            .unwrap_err()
            .to_string()
            .contains("only ${ports.NAME}"));
        assert!(expand_ports("${ports.fri", &ports)
            .unwrap_err()
            .to_string()
            .contains("without"));
        let text = "[[process]]\nname = 'a'\nbinary = '/bin/true'\nargs = ['${ports.fri}']\n";
        let e = parse(text).unwrap_err();
        assert_eq!(e.key, "process[0].args[0]");
    }

    fn parse(text: &str) -> Result<Graph, ConfigError> {
        let origin = PathBuf::from("g.toml");
        let file: GraphFile = config::parse(text, &origin)?;
        check(file, origin, PathBuf::from("."), 0)
    }

    #[test]
    fn a_graph_file_over_the_cap_is_refused_unread() {
        let dir = std::env::temp_dir().join(format!("teleimp-graph-cap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.toml");
        std::fs::File::create(&big)
            .unwrap()
            .set_len(GRAPH_CAP.bytes + 1)
            .unwrap();
        let e = load(Some(&big), 0).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}: the file holds 1048577 bytes (1.0 MiB): a graph file may hold at most \
                 1048576 bytes (1.0 MiB); refused unread",
                big.display()
            )
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn default_graph_parses() {
        let file: GraphFile = config::parse(DEFAULT_GRAPH, Path::new("x")).unwrap();
        let names: Vec<_> = file.process.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "emg-acquisition",
                "mocap-acquisition",
                "stiffness-estimator",
                "fri-bridge",
                "min-effort-solver",
                "cms-cds-solver",
                "robot-sim",
                "ft-acquisition"
            ]
        );
        // The robot side is critical and the bridge stops last; the rest restarts.
        for p in &file.process {
            let robot = p.name == "fri-bridge" || p.name == "robot-sim";
            assert_eq!(p.critical, robot, "{}", p.name);
            assert_eq!(p.stop_last, p.name == "fri-bridge", "{}", p.name);
            assert_eq!(p.hot_swap, p.name == "stiffness-estimator", "{}", p.name);
            if !robot {
                assert_eq!(p.restart, RestartPolicy::OnFailure, "{}", p.name);
            }
            // The loop's two ends keep the CPUs from halting while they run.
            let dma = p
                .realtime_args()
                .contains(&"--cpu-dma-latency-us".to_string());
            assert_eq!(dma, robot, "{}", p.name);
        }
    }

    #[test]
    fn realtime_keys_become_flags_and_are_not_given_twice() {
        let spec =
            |extra: &str| format!("[[process]]\nname = \"a\"\nbinary = \"/bin/true\"\n{extra}\n");
        let g = parse(&spec("priority = 70\ncpus = [1]\ncpu_dma_latency_us = 0")).unwrap();
        assert_eq!(
            g.processes[0].0.realtime_args(),
            [
                "--rt-priority",
                "70",
                "--cpus",
                "1",
                "--cpu-dma-latency-us",
                "0"
            ]
        );
        let e = parse(&spec("args = [\"--cpu-dma-latency-us=5\"]")).unwrap_err();
        assert!(e.to_string().contains("cpu_dma_latency_us"), "{e}");
    }

    #[test]
    fn references_and_names_are_checked() {
        let e = parse("[[process]]\nname='a'\nbinary='/bin/true'\nafter=['b']\n").unwrap_err();
        assert_eq!(e.key, "process[0].after[0]");
        let e = parse("[[process]]\nname='a'\nbinary='/bin/true'\n[[process]]\nname='a'\nbinary='/bin/true'\n")
            .unwrap_err();
        assert_eq!(e.key, "process[1].name");
        let e = parse("[[process]]\nname='a b'\nbinary='/bin/true'\n").unwrap_err();
        assert_eq!(e.key, "process[0].name");
        let e = parse("process = []\n").unwrap_err();
        assert_eq!(e.key, "process");
    }

    #[test]
    fn missing_binary_names_the_key() {
        let e = parse("[[process]]\nname='a'\nbinary='/bin/true'\n[[process]]\nname='b'\nbinary='no-such-teleimp-program'\n")
            .unwrap_err();
        assert_eq!(e.key, "process[1].binary");
        assert!(e.reason.contains("no-such-teleimp-program"), "{e}");
        let e = parse("[[process]]\nname='a'\nbinary='./no/such/file'\n").unwrap_err();
        assert_eq!(e.key, "process[0].binary");
    }

    #[test]
    fn paths_resolve_relative_to_the_graph() {
        let g = parse("[[process]]\nname='a'\nbinary='/bin/true'\n").unwrap();
        assert_eq!(g.processes[0].1, PathBuf::from("/bin/true"));
        // A path relative to the graph's directory (here ".") becomes absolute.
        let g = parse("[[process]]\nname='a'\nbinary='../../../../../../bin/true'\n").unwrap();
        assert!(g.processes[0].1.is_absolute(), "{:?}", g.processes[0].1);
        assert_eq!(g.settings.stop_timeout_s, 3.0);
        assert_eq!(g.processes[0].0.restart, RestartPolicy::Never);
    }

    #[test]
    fn restart_policies_and_limits_are_checked() {
        let g = parse("[[process]]\nname='a'\nbinary='/bin/true'\nrestart='on-failure'\nmax_restarts=3\ncritical=true\n").unwrap();
        let p = &g.processes[0].0;
        assert_eq!(
            (p.restart, p.max_restarts, p.critical),
            (RestartPolicy::OnFailure, 3, true)
        );
        let e =
            parse("[[process]]\nname='a'\nbinary='/bin/true'\nrestart='sometimes'\n").unwrap_err();
        assert_eq!(e.key, "process[0].restart");
        let e = parse("[graph]\nstall_factor=1.0\n[[process]]\nname='a'\nbinary='/bin/true'\n")
            .unwrap_err();
        assert_eq!(e.key, "graph.stall_factor");
        let e = parse("[graph]\nbackoff_initial_ms=100\nbackoff_max_ms=50\n[[process]]\nname='a'\nbinary='/bin/true'\n").unwrap_err();
        assert_eq!(e.key, "graph.backoff_max_ms");
        let e = parse(
            "[[process]]\nname='a'\nbinary='/bin/true'\nhot_swap=true\nargs=['--instance','3']\n",
        )
        .unwrap_err();
        assert_eq!(e.key, "process[0].args");
    }
}
