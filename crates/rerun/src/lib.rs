//! A live session re-run bit for bit: the inputs each solver process recorded that it used
//! (`ipc_types::InputsUsed` on every JointTarget and SolverIdle) are fed through the same
//! shell and solvers again (`teleimp_control::shell`, `teleimp_control::solvers`), in the
//! order the process handled them and at the times it was woken, and every recorded
//! target is compared with the one computed, field by field, to the bit.
//!
//! What is compared from where: a solver's state (the anchor, the reference's filters,
//! CMS-CDS's k_cms) starts when the solvers begin to run, so targets are compared from the
//! first engagement the recording holds (a state the solver handled idle, then one with a
//! target); the targets before it are counted, not compared. The K_h hold and the q_c share
//! carry across: they are fed from the recording's first state on.
//!
//! [`bridge`] does the same for fri-bridge's answers: each recorded measurement through
//! fri-bridge's own cycle with the inputs robot/command says it used, every command
//! compared to the bit.
//!
//! Not for reading files (the CLI reads the MCAP).

pub mod bridge;

use std::collections::HashMap;

use ipc_types::{mocap_valid, RobotState, SolverIdle, StiffnessEstimate};
use ipc_types::{solver_outcome, InputsUsed, JointCommand, JointTarget, MocapFrame};
use serde::Serialize;
use teleimp_control::shell::{Outcome, ShellConfig, Solver, SolverShell, StateView};
use teleimp_control::solver_config::{CmsCdsConfig, MinEffortConfig};
use teleimp_control::solvers::{estimate, CmsCdsSolver, MinEffortSolver};

/// Why a re-run could not be made.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// The solver's configuration cannot build it (key, reason).
    Config(String, String),
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Config(key, reason) => write!(f, "configuration, {key}: {reason}"),
        }
    }
}

impl std::error::Error for Error {}

/// The recorded inputs, as the recording holds them (any order within a service).
#[derive(Debug, Default)]
pub struct Inputs {
    pub states: Vec<RobotState>,
    pub mocap: Vec<MocapFrame>,
    pub estimates: Vec<StiffnessEstimate>,
    pub commands: Vec<JointCommand>,
}

/// What one solver process recorded: its targets and the states it handled without one.
#[derive(Debug, Default)]
pub struct Recorded {
    pub targets: Vec<JointTarget>,
    pub idle: Vec<SolverIdle>,
}

/// The first place a re-run differs from the recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Divergence {
    pub service: String,
    /// The recorded sample's seq (of the target, or of the idle record).
    pub seq: u64,
    pub field: String,
    pub recorded: String,
    pub rerun: String,
}

/// One solver's re-run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub service: String,
    /// Targets compared, and how many were identical to the bit.
    pub compared: u64,
    pub identical: u64,
    /// Targets before the first engagement in the recording (not compared); for the
    /// bridge, every command if the recording lacks its first answer.
    pub before_engagement: u64,
    pub first_divergence: Option<Divergence>,
}

impl Report {
    /// Nothing compared yet.
    pub fn new(service: &str) -> Self {
        Self {
            service: service.to_string(),
            compared: 0,
            identical: 0,
            before_engagement: 0,
            first_divergence: None,
        }
    }
}

/// Looks recorded samples up by their stamp.
struct Index<'a> {
    states: HashMap<u64, &'a RobotState>,
    estimates: HashMap<u64, &'a StiffnessEstimate>,
    commands: HashMap<u64, &'a JointCommand>,
    /// Frames in publish order, and each one's place by stamp.
    mocap: Vec<&'a MocapFrame>,
    mocap_at: HashMap<u64, usize>,
}

impl<'a> Index<'a> {
    fn new(inputs: &'a Inputs) -> Self {
        let mut mocap: Vec<&MocapFrame> = inputs.mocap.iter().collect();
        mocap.sort_by_key(|f| f.header.stamp_ns);
        Self {
            states: inputs
                .states
                .iter()
                .map(|s| (s.header.stamp_ns, s))
                .collect(),
            estimates: (inputs.estimates.iter())
                .map(|e| (e.header.stamp_ns, e))
                .collect(),
            commands: (inputs.commands.iter())
                .map(|c| (c.header.stamp_ns, c))
                .collect(),
            mocap_at: mocap
                .iter()
                .enumerate()
                .map(|(i, f)| (f.header.stamp_ns, i))
                .collect(),
            mocap,
        }
    }
}

/// One state the process handled: its target, or its idle record.
#[derive(Clone, Copy)]
enum Handled<'a> {
    Target(&'a JointTarget),
    Idle(&'a SolverIdle),
}

impl Handled<'_> {
    fn woken_ns(&self) -> u64 {
        match self {
            Handled::Target(t) => t.woken_ns,
            Handled::Idle(i) => i.woken_ns,
        }
    }
    fn inputs(&self) -> &InputsUsed {
        match self {
            Handled::Target(t) => &t.inputs,
            Handled::Idle(i) => &i.inputs,
        }
    }
    fn seq(&self) -> u64 {
        match self {
            Handled::Target(t) => t.header.seq,
            Handled::Idle(i) => i.header.seq,
        }
    }
}

/// Re-runs min-effort-solver with its configuration.
pub fn min_effort(
    service: &str,
    cfg: &MinEffortConfig,
    inputs: &Inputs,
    rec: &Recorded,
) -> Result<Report, Error> {
    let model = model(&cfg.payload)?;
    let solver = MinEffortSolver::new(cfg, &model);
    let shell = SolverShell::new(model, solver, shell_config(&cfg.reference, cfg.dt)?);
    Ok(rerun(service, shell, inputs, rec, |_, _, _, _| {}))
}

/// Re-runs cms-cds-solver with its configuration.
pub fn cms_cds(
    service: &str,
    cfg: &CmsCdsConfig,
    inputs: &Inputs,
    rec: &Recorded,
) -> Result<Report, Error> {
    let model = model(&cfg.payload)?;
    let solver = CmsCdsSolver::new(cfg);
    let shell = SolverShell::new(model, solver, shell_config(&cfg.reference, cfg.dt)?);
    let feed = |s: &mut CmsCdsSolver, now: u64, used: &InputsUsed, ix: &Index| {
        let e = ix.estimates.get(&used.estimate_stamp_ns);
        let c = ix.commands.get(&used.command_stamp_ns);
        let k_h = e.and_then(|e| estimate(&e.k_h, &e.k_h_dot));
        s.inputs(now, k_h, c.map(|c| c.q_c_share));
    };
    Ok(rerun(service, shell, inputs, rec, feed))
}

fn model(
    payload: &teleimp_robot_model::PayloadConfig,
) -> Result<teleimp_robot_model::LwrModel, Error> {
    let p = payload
        .payload()
        .map_err(|e| Error::Config("payload".into(), e.to_string()))?;
    Ok(teleimp_robot_model::lwr4plus_with(p))
}

fn shell_config(
    reference: &teleimp_control::reference::ReferenceConfig,
    dt: f64,
) -> Result<ShellConfig, Error> {
    ShellConfig::new(reference, dt).map_err(|(key, why)| Error::Config(key.into(), why))
}

/// Feeds every handled state through `shell` in the order the process handled them
/// (`feed` gives the solver its other inputs), comparing each target.
fn rerun<S: Solver>(
    service: &str,
    mut shell: SolverShell<S>,
    inputs: &Inputs,
    rec: &Recorded,
    mut feed: impl FnMut(&mut S, u64, &InputsUsed, &Index),
) -> Report {
    let ix = Index::new(inputs);
    let mut handled: Vec<Handled> = (rec.targets.iter().map(Handled::Target))
        .chain(rec.idle.iter().map(Handled::Idle))
        .collect();
    handled.sort_by_key(|h| h.woken_ns());
    let mut report = Report::new(service);
    let mut seen_idle = false;
    for h in handled {
        let (now, used) = (h.woken_ns(), *h.inputs());
        feed(shell.solver_mut(), now, &used, &ix);
        let Some(state) = ix.states.get(&used.state_stamp_ns) else {
            diverge(
                &mut report,
                service,
                h.seq(),
                "inputs.state_stamp_ns",
                "recorded",
                "missing",
            );
            continue;
        };
        let view = StateView {
            run: state.solvers_run(),
            q: state.q,
            q_cmd: state.q_cmd,
        };
        let frames = frames(&ix, &used);
        let outcome = shell.on_state(now, &view, |f| {
            for m in &frames {
                f(&m.wrist_pose, m.valid_mask & mocap_valid::WRIST != 0);
            }
            Ok::<_, std::convert::Infallible>(frames.len())
        });
        let Ok(outcome) = outcome;
        match h {
            Handled::Idle(i) => {
                seen_idle = true;
                let got = match outcome {
                    Outcome::Idle => Some(solver_outcome::IDLE),
                    Outcome::Skipped => Some(solver_outcome::SKIPPED),
                    Outcome::Target(_) => None,
                };
                if got != Some(i.outcome) {
                    let rerun = got.map_or("a target".to_string(), |o| o.to_string());
                    diverge(
                        &mut report,
                        service,
                        i.header.seq,
                        "outcome",
                        &i.outcome.to_string(),
                        &rerun,
                    );
                }
            }
            Handled::Target(_) if !seen_idle => report.before_engagement += 1,
            Handled::Target(t) => {
                report.compared += 1;
                let Outcome::Target(got) = outcome else {
                    diverge(
                        &mut report,
                        service,
                        t.header.seq,
                        "outcome",
                        "a target",
                        &format!("{outcome:?}"),
                    );
                    continue;
                };
                let fields: [(&str, &[f64], &[f64]); 6] = [
                    ("q", &t.q, got.q.as_slice()),
                    ("qdot", &t.qdot, got.qdot.as_slice()),
                    ("cost", &[t.cost], &[got.step.cost]),
                    ("k_cms", &[t.k_cms], &[got.step.k_cms]),
                    (
                        "joint_stiffness",
                        &t.joint_stiffness,
                        &got.step.joint_stiffness,
                    ),
                    (
                        "stiffness_error",
                        &[t.stiffness_error],
                        &[got.step.stiffness_error],
                    ),
                ];
                let differs = fields.iter().find_map(|(name, a, b)| {
                    let i = (0..a.len()).find(|&i| a[i].to_bits() != b[i].to_bits())?;
                    let field = match a.len() {
                        1 => name.to_string(),
                        _ => format!("{name}[{i}]"),
                    };
                    Some((field, a[i], b[i]))
                });
                match differs {
                    None => report.identical += 1,
                    Some((field, a, b)) => {
                        diverge(
                            &mut report,
                            service,
                            t.header.seq,
                            &field,
                            &format!("{a:e}"),
                            &format!("{b:e}"),
                        );
                    }
                }
            }
        }
    }
    report
}

/// The frames a state fed: `mocap_frames` of them, ending at the newest it names.
fn frames<'a>(ix: &Index<'a>, used: &InputsUsed) -> Vec<&'a MocapFrame> {
    let n = used.mocap_frames as usize;
    match ix.mocap_at.get(&used.mocap_stamp_ns) {
        Some(&last) if n > 0 && last + 1 >= n => ix.mocap[last + 1 - n..=last].to_vec(),
        _ => Vec::new(),
    }
}

fn diverge(report: &mut Report, service: &str, seq: u64, field: &str, recorded: &str, rerun: &str) {
    if report.first_divergence.is_none() {
        report.first_divergence = Some(Divergence {
            service: service.to_string(),
            seq,
            field: field.to_string(),
            recorded: recorded.to_string(),
            rerun: rerun.to_string(),
        });
    }
}
