//! `teleimp rerun`: a recorded session's solver inputs fed through the same shell and
//! solvers again, in process (teleimp_rerun), every recorded target compared to the bit.
//!
//! The solvers' configurations are the recording's (metadata `teleimp/config`: the files
//! the graph passed with --config, else the built-in defaults).

use std::path::{Path, PathBuf};

use ipc_types::services::{MOCAP, ROBOT_COMMAND, ROBOT_STATE, SOLVER_MIN_EFFORT_IDLE, STIFFNESS};
use ipc_types::services::{SOLVER_CMS_CDS, SOLVER_CMS_CDS_IDLE, SOLVER_MIN_EFFORT};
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
        }
        n += 1;
        if !args.json && n.is_multiple_of(100_000) {
            eprintln!("teleimp rerun: {n} messages read");
        }
    }
    let configs = teleimp_recording::metadata(&args.file)?
        .into_iter()
        .find(|(name, _)| name == "teleimp/config")
        .map(|(_, m)| m)
        .unwrap_or_default();
    let config = |process: &str| -> Result<Option<(String, String)>, Error> {
        let key = configs
            .keys()
            .find(|k| k.starts_with(&format!("{process} --config ")));
        Ok(key.map(|k| (k.clone(), configs[k].clone())))
    };
    let me_cfg: MinEffortConfig = parse(config("min-effort-solver")?, &args.file)?;
    let cms_cfg: CmsCdsConfig = parse(config("cms-cds-solver")?, &args.file)?;
    let reports = [
        teleimp_rerun::min_effort(SOLVER_MIN_EFFORT.name, &me_cfg, &inputs, &min_effort)?,
        teleimp_rerun::cms_cds(SOLVER_CMS_CDS.name, &cms_cfg, &inputs, &cms_cds)?,
    ];
    let compared: u64 = reports.iter().map(|r| r.compared).sum();
    let identical: u64 = reports.iter().map(|r| r.identical).sum();
    let first = reports.iter().find_map(|r| r.first_divergence.clone());
    if args.json {
        let out = serde_json::json!({
            "file": args.file.display().to_string(),
            "targets_compared": compared,
            "targets_identical": identical,
            "first_divergence": first,
            "solvers": reports,
        });
        println!("{out}");
    } else {
        print(&args.file, &reports);
    }
    if first.is_some() || compared == 0 {
        return Err(match first {
            Some(d) => format!(
                "the re-run differs from the recording: {} seq {} field {} (recorded {}, re-run {})",
                d.service, d.seq, d.field, d.recorded, d.rerun
            ),
            None => "no target to compare: the recording holds no engagement of the solvers (start \
                     the recorder before `teleimp engage`, or before the graph)"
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
