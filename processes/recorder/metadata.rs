//! The recorder's metadata records (RECORDING.md): the run, the graph file, the
//! controller configurations, the robot URDF and the operator calibration, so a recording
//! is re-run (`teleimp rerun`) with what produced it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ipc_types::monotonic_ns;
use teleimp_runtime::config;
use teleimp_supervisor::graph;

use crate::Error;

/// Built-in defaults of the processes (what they run without --config).
const DEFAULT_CONFIGS: [(&str, &str); 4] = [
    (
        "configs/fri-bridge/default.toml",
        include_str!("../../configs/fri-bridge/default.toml"),
    ),
    (
        "configs/robot-sim/default.toml",
        include_str!("../../configs/robot-sim/default.toml"),
    ),
    (
        "configs/solvers/min_effort.toml",
        include_str!("../../configs/solvers/min_effort.toml"),
    ),
    (
        "configs/solvers/cms_cds.toml",
        include_str!("../../configs/solvers/cms_cds.toml"),
    ),
];

/// Where configs/operator/*.toml (the operator calibration) may be: next to the graph's
/// configs/graphs directory, under the working directory, or in the tree of the binary.
fn calibration_files(graph_dir: Option<&Path>) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = graph_dir.and_then(Path::parent) {
        dirs.push(d.join("operator"));
    }
    if let Ok(cwd) = std::env::current_dir() {
        dirs.push(cwd.join("configs/operator"));
    }
    if let Some(root) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent()?.parent()?.parent().map(Path::to_path_buf))
    {
        dirs.push(root.join("configs/operator"));
    }
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut files: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        if !files.is_empty() {
            files.sort();
            return files;
        }
    }
    Vec::new()
}

fn map(entries: &[(&str, String)]) -> BTreeMap<String, String> {
    entries
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

/// The metadata records of a recording (RECORDING.md): the run, the graph file, the
/// controller configurations, the robot URDF and the operator calibration.
pub fn metadata_records(
    prefix: &str,
    graph_file: Option<&Path>,
) -> Result<Vec<teleimp_recording::MetadataRecord>, Error> {
    let unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let run = map(&[
        ("prefix", prefix.to_string()),
        ("git_revision", env!("TELEIMP_GIT_REVISION").to_string()),
        ("teleimp_version", env!("CARGO_PKG_VERSION").to_string()),
        ("command", std::env::args().collect::<Vec<_>>().join(" ")),
        ("pid", std::process::id().to_string()),
        ("started_monotonic_ns", monotonic_ns().to_string()),
        ("started_unix_ns", unix_ns.to_string()),
        (
            "clock",
            "CLOCK_MONOTONIC ns; log_time = receive time at the recorder, publish_time = the \
             sample's stamp_ns"
                .into(),
        ),
    ]);

    let mut graph = BTreeMap::new();
    let mut configs: BTreeMap<String, String> = DEFAULT_CONFIGS
        .iter()
        .map(|(k, v)| (format!("{k} (built-in defaults)"), v.to_string()))
        .collect();
    let mut graph_dir = None;
    if let Some(path) = graph_file {
        let (text, dir) = if path == Path::new(graph::DEFAULT_GRAPH_NAME) {
            (graph::DEFAULT_GRAPH.to_string(), None)
        } else {
            let text =
                config::read_text(path, graph::GRAPH_CAP).map_err(|e| format!("--graph {e}"))?;
            (text, path.parent().map(Path::to_path_buf))
        };
        graph.insert("origin".to_string(), path.display().to_string());
        graph.insert("text".to_string(), text.clone());
        match config::parse::<graph::GraphFile>(&text, path) {
            Ok(g) => {
                for p in &g.process {
                    for w in p.args.windows(2).filter(|w| w[0] == "--config") {
                        let file = dir.as_deref().unwrap_or(Path::new(".")).join(&w[1]);
                        let text = config::read_text(&file, config::CONFIG_CAP)
                            .unwrap_or_else(|e| format!("not stored: {e}"));
                        configs.insert(format!("{} --config {}", p.name, w[1]), text);
                    }
                }
            }
            Err(e) => {
                graph.insert("parse_error".to_string(), e.to_string());
            }
        }
        graph_dir = dir;
    } else {
        graph.insert(
            "origin".to_string(),
            "none (start the recorder with --graph or from a graph file)".into(),
        );
    }

    let robot = map(&[
        (
            "source",
            "configs/robot/kuka_lwr4plus.urdf (built in)".into(),
        ),
        ("urdf", teleimp_robot_model::LWR_URDF.to_string()),
    ]);
    let mut calibration = BTreeMap::new();
    let files = calibration_files(graph_dir.as_deref());
    if files.is_empty() {
        calibration.insert(
            "none".to_string(),
            "no configs/operator/*.toml: the estimator uses the simulated operator's parameters"
                .to_string(),
        );
    }
    for f in files {
        let text = config::read_text(&f, teleimp_emg::OPERATOR_FILE_CAP)
            .unwrap_or_else(|e| format!("not stored: {e}"));
        calibration.insert(f.display().to_string(), text);
    }
    Ok(vec![
        ("teleimp/run".into(), run),
        ("teleimp/graph".into(), graph),
        ("teleimp/config".into(), configs),
        ("teleimp/robot".into(), robot),
        ("teleimp/calibration".into(), calibration),
    ])
}
