//! `teleimp rerun`: a recorded session's solver inputs fed through the same shell and
//! solvers again, in process (teleimp_rerun), every recorded target compared to the bit.
//!
//! The solvers' configurations are the recording's (metadata `teleimp/config`: the files
//! the graph passed with --config, else the built-in defaults).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ipc_types::services::{BRIDGE_CONTROL, FRI_RECEIVED, FT, TRACE_LOOP};
use ipc_types::services::{MOCAP, ROBOT_COMMAND, ROBOT_STATE, SOLVER_MIN_EFFORT_IDLE, STIFFNESS};
use ipc_types::services::{SOLVER_CMS_CDS, SOLVER_CMS_CDS_IDLE, SOLVER_MIN_EFFORT};
use ipc_types::{command_flags, LoopTrace};
use serde::de::DeserializeOwned;
use teleimp_config::Validate;
use teleimp_control::solver_config::{CmsCdsConfig, MinEffortConfig};
use teleimp_recording::Reader;
use teleimp_rerun::{Inputs, Recorded, Report};

type Error = Box<dyn std::error::Error>;

#[derive(clap::Args, Debug)]
pub struct RerunArgs {
    /// The recording (MCAP, written by `teleimp record`).
    file: PathBuf,
    /// Print one JSON object: targets_compared, targets_identical, first_divergence (null
    /// when none) and each solver's report.
    #[arg(long)]
    json: bool,
}

pub fn run(args: RerunArgs) -> Result<(), Error> {
    let (mut inputs, mut min_effort, mut cms_cds) =
        (Inputs::default(), Recorded::default(), Recorded::default());
    let mut bridge = teleimp_rerun::bridge::Recorded::default();
    // Whether the bridge answered with the targets of the previous tick (trace/loop says).
    let mut previous_tick = None;
    let mut n = 0u64;
    for m in Reader::open(&args.file)? {
        let m = m?;
        let decode = |spec: &ipc_types::services::ServiceSpec| &*m.service == spec.name;
        if decode(&ROBOT_STATE) {
            inputs.states.push(m.decode()?);
        } else if decode(&MOCAP) {
            inputs.mocap.push(m.decode()?);
        } else if decode(&STIFFNESS) {
            inputs.estimates.push(m.decode()?);
        } else if decode(&ROBOT_COMMAND) {
            inputs.commands.push(m.decode()?);
        } else if decode(&SOLVER_MIN_EFFORT) {
            min_effort.targets.push(m.decode()?);
        } else if decode(&SOLVER_MIN_EFFORT_IDLE) {
            min_effort.idle.push(m.decode()?);
        } else if decode(&SOLVER_CMS_CDS) {
            cms_cds.targets.push(m.decode()?);
        } else if decode(&SOLVER_CMS_CDS_IDLE) {
            cms_cds.idle.push(m.decode()?);
        } else if decode(&FRI_RECEIVED) {
            bridge.received.push(m.decode()?);
        } else if decode(&FT) {
            bridge.ft.push(m.decode()?);
        } else if decode(&BRIDGE_CONTROL) {
            bridge.requests.push(m.decode()?);
        } else if decode(&TRACE_LOOP) && previous_tick.is_none() {
            let t: LoopTrace = m.decode()?;
            previous_tick = Some(t.flags & command_flags::TARGETS_OF_PREVIOUS_TICK != 0);
        }
        n += 1;
        if !args.json && n.is_multiple_of(100_000) {
            eprintln!("teleimp rerun: {n} messages read");
        }
    }
    // One read of the metadata: the configurations and the graph file.
    let metadata = teleimp_recording::metadata(&args.file)?;
    let record = |name: &str| metadata.iter().find(|(n, _)| n == name).map(|(_, m)| m);
    let no_configs = Default::default();
    let configs = record("teleimp/config").unwrap_or(&no_configs);
    let graph = record("teleimp/graph").and_then(|g| g.get("text").cloned());
    let me_cfg: MinEffortConfig = parse(recorded_config(configs, "min-effort-solver"), &args.file)?;
    let cms_cfg: CmsCdsConfig = parse(recorded_config(configs, "cms-cds-solver"), &args.file)?;
    let reports = [
        teleimp_rerun::min_effort(SOLVER_MIN_EFFORT.name, &me_cfg, &inputs, &min_effort)?,
        teleimp_rerun::cms_cds(SOLVER_CMS_CDS.name, &cms_cfg, &inputs, &cms_cds)?,
    ];
    let remote = bridge_remote(configs, &graph, previous_tick, &args.file)?;
    (bridge.commands, bridge.estimates) = (inputs.commands, inputs.estimates);
    bridge.targets = [min_effort.targets, cms_cds.targets];
    let commands = teleimp_rerun::bridge::bridge(ROBOT_COMMAND.name, remote, &bridge);
    let compared: u64 = reports.iter().map(|r| r.compared).sum();
    let identical: u64 = reports.iter().map(|r| r.identical).sum();
    let first = (reports.iter().chain([&commands])).find_map(|r| r.first_divergence.clone());
    if args.json {
        let out = serde_json::json!({
            "file": args.file.display().to_string(),
            "targets_compared": compared,
            "targets_identical": identical,
            "commands_compared": commands.compared,
            "commands_identical": commands.identical,
            "first_divergence": first,
            "solvers": reports,
            "bridge": commands,
        });
        println!("{out}");
    } else {
        print(&args.file, &reports);
        print_bridge(&commands);
    }
    if first.is_some() || compared == 0 || commands.compared == 0 {
        return Err(match first {
            Some(d) => format!(
                "the re-run differs from the recording: {} seq {} field {} (recorded {}, re-run {})",
                d.service, d.seq, d.field, d.recorded, d.rerun
            ),
            None if compared == 0 => "no target to compare: the recording holds no engagement of \
                                      the solvers (start the recorder before `teleimp engage`, or \
                                      before the graph)"
                .to_string(),
            None => "no command to compare: the recording does not hold fri-bridge's first \
                     answer (start the recorder before the graph)"
                .to_string(),
        }
        .into());
    }
    Ok(())
}

/// The recorded configuration (its key and text) validated, or the built-in defaults.
fn parse<T: DeserializeOwned + Default + Validate>(
    recorded: Option<(String, String)>,
    file: &Path,
) -> Result<T, Error> {
    let Some((key, text)) = recorded else {
        return Ok(T::default());
    };
    let origin = PathBuf::from(format!(
        "{} metadata teleimp/config '{key}'",
        file.display()
    ));
    let cfg: T = teleimp_config::parse(&text, &origin)?;
    cfg.validate().map_err(|e| e.at(&origin))?;
    Ok(cfg)
}

/// The --config file `process` was started with, as the recording stores it (metadata
/// `teleimp/config`: its key and text); None: it ran on its built-in defaults.
fn recorded_config(configs: &BTreeMap<String, String>, process: &str) -> Option<(String, String)> {
    let prefix = format!("{process} --config ");
    let key = configs.keys().find(|k| k.starts_with(&prefix))?;
    Some((key.clone(), configs[key].clone()))
}

/// fri-bridge as the recorded graph ran it: its configuration (the recorded --config file,
/// else the built-in defaults) with the graph's flags applied (addresses do not change an
/// answer: `${...}` placeholders stand for any port), and the targets trace/loop reports.
fn bridge_remote(
    configs: &BTreeMap<String, String>,
    graph: &Option<String>,
    previous_tick: Option<bool>,
    file: &Path,
) -> Result<teleimp_bridge::Remote, Error> {
    #[derive(clap::Parser)]
    struct Flags {
        #[command(flatten)]
        o: teleimp_bridge::Overrides,
    }
    let mut args = vec!["fri-bridge".to_string()];
    if let Some(text) = graph {
        let origin = PathBuf::from(format!("{} metadata teleimp/graph", file.display()));
        let g: teleimp_supervisor::graph::GraphFile = teleimp_config::parse(text, &origin)?;
        if let Some(p) = g.process.iter().find(|p| p.name == "fri-bridge") {
            args.extend(p.args.iter().map(|a| placeholders_to_ports(a)));
        }
    }
    let mut flags = <Flags as clap::Parser>::try_parse_from(&args)
        .map_err(|e| format!("fri-bridge's recorded flags {args:?}: {e}"))?
        .o;
    flags.allow_remote = true;
    if let Some(previous) = previous_tick {
        flags.targets = Some(if previous {
            teleimp_bridge::Targets::PreviousTick
        } else {
            teleimp_bridge::Targets::ThisTick
        });
    }
    let cfg: teleimp_bridge::Config = parse(recorded_config(configs, "fri-bridge"), file)?;
    Ok(flags.apply(cfg)?)
}

/// `${...}` placeholders of a graph's args replaced by a port (1).
fn placeholders_to_ports(arg: &str) -> String {
    let mut out = String::new();
    let mut rest = arg;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        match rest[i..].find('}') {
            Some(j) => {
                out.push('1');
                rest = &rest[i + j + 1..];
            }
            None => {
                out.push_str(&rest[i..]);
                rest = "";
            }
        }
    }
    out.push_str(rest);
    out
}

fn print_bridge(r: &Report) {
    let verdict = match &r.first_divergence {
        None if r.compared == 0 => {
            "not compared: the recording does not hold the bridge's first answer".to_string()
        }
        None => "identical to the bit".to_string(),
        Some(d) => format!(
            "first divergence: seq {} {} (recorded {}, re-run {})",
            d.seq, d.field, d.recorded, d.rerun
        ),
    };
    println!(
        "  {:<18} {} of {} commands identical: {verdict}",
        r.service, r.identical, r.compared
    );
}

fn print(file: &Path, reports: &[Report]) {
    println!("teleimp rerun {}:", file.display());
    for r in reports {
        let verdict = match &r.first_divergence {
            None => "identical to the bit".to_string(),
            Some(d) => format!(
                "first divergence: seq {} {} (recorded {}, re-run {})",
                d.seq, d.field, d.recorded, d.rerun
            ),
        };
        println!(
            "  {:<18} {} of {} targets identical ({} before the first engagement, not compared): {verdict}",
            r.service, r.identical, r.compared, r.before_engagement
        );
    }
}
