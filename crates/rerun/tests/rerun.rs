//! A session made here as the solver process makes it (the shell around the solver, each
//! state with its inputs noted), re-run: identical to the bit; a target changed by one ulp,
//! or a state handled idle left out, is the first divergence, named.

use ipc_types::{fri_state, solver_outcome, InputsUsed, JointTarget, MocapFrame, RobotState};
use ipc_types::{mocap_valid, SolverIdle};
use teleimp_control::shell::{Outcome, ShellConfig, SolverShell, StateView};
use teleimp_control::solver_config::MinEffortConfig;
use teleimp_control::solvers::MinEffortSolver;
use teleimp_rerun::{Inputs, Recorded};

const MS: u64 = 1_000_000;
const Q: [f64; 7] = [0.1, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0];

/// 600 states: monitor mode for 100, then command mode with a wrist frame every 5th, a
/// second monitor phase at 400..450; as min-effort-solver would record them.
fn session() -> (Inputs, Recorded) {
    let cfg = MinEffortConfig::default();
    let model = teleimp_robot_model::lwr4plus();
    let solver = MinEffortSolver::new(&cfg, &model);
    let shell_cfg = ShellConfig::new(&cfg.reference, cfg.dt).unwrap();
    let mut shell = SolverShell::new(model, solver, shell_cfg);
    let (mut inputs, mut rec) = (Inputs::default(), Recorded::default());
    let mut q_cmd = Q;
    for k in 0..600u64 {
        let now = (k + 1) * MS;
        let mut s = RobotState {
            fri_state: if k < 100 || (400..450).contains(&k) {
                fri_state::MONITOR
            } else {
                fri_state::COMMAND
            },
            q: q_cmd,
            q_cmd,
            ..Default::default()
        };
        (s.header.seq, s.header.stamp_ns) = (k, now - MS / 2);
        s.header.origin_ns = s.header.stamp_ns;
        inputs.states.push(s);
        let frame = (k % 5 == 0).then(|| {
            let mut f = MocapFrame {
                valid_mask: mocap_valid::WRIST,
                ..Default::default()
            };
            f.wrist_pose = [
                1.0,
                0.0,
                0.0,
                1e-4 * k as f64,
                0.0,
                1.0,
                0.0,
                0.0,
                0.0,
                0.0,
                1.0,
                0.0,
                0.0,
                0.0,
                0.0,
                1.0,
            ];
            (f.header.seq, f.header.stamp_ns) = (k / 5, now - MS / 4);
            f
        });
        inputs.mocap.extend(frame);
        let mut used = InputsUsed {
            state_seq: k,
            state_stamp_ns: s.header.stamp_ns,
            ..Default::default()
        };
        if let Some(f) = &frame {
            (used.mocap_frames, used.mocap_seq) = (1, f.header.seq);
            used.mocap_stamp_ns = f.header.stamp_ns;
        }
        let view = StateView {
            run: s.solvers_run(),
            q: s.q,
            q_cmd: s.q_cmd,
        };
        let out = shell.on_state(now, &view, |feed| {
            if let Some(f) = &frame {
                feed(&f.wrist_pose, true);
            }
            Ok::<_, ()>(frame.is_some() as usize)
        });
        match out.unwrap() {
            Outcome::Target(t) => {
                let mut target = JointTarget {
                    q: t.q.into(),
                    qdot: t.qdot.into(),
                    cost: t.step.cost,
                    woken_ns: now,
                    inputs: used,
                    ..Default::default()
                };
                target.header.seq = rec.targets.len() as u64;
                rec.targets.push(target);
                q_cmd = t.q.into();
            }
            other => {
                let mut idle = SolverIdle {
                    woken_ns: now,
                    outcome: match other {
                        Outcome::Idle => solver_outcome::IDLE,
                        _ => solver_outcome::SKIPPED,
                    },
                    inputs: used,
                    ..Default::default()
                };
                idle.header.seq = rec.idle.len() as u64;
                rec.idle.push(idle);
            }
        }
    }
    (inputs, rec)
}

fn rerun(inputs: &Inputs, rec: &Recorded) -> teleimp_rerun::Report {
    teleimp_rerun::min_effort(
        "solver/min_effort",
        &MinEffortConfig::default(),
        inputs,
        rec,
    )
    .unwrap()
}

#[test]
fn a_session_reruns_identical_to_the_bit() {
    let (inputs, rec) = session();
    let r = rerun(&inputs, &rec);
    assert_eq!(
        (r.compared, r.identical, r.before_engagement),
        (450, 450, 0)
    );
    assert_eq!(r.first_divergence, None);
}

#[test]
fn one_ulp_in_one_target_is_the_first_divergence() {
    let (inputs, mut rec) = session();
    let t = &mut rec.targets[321];
    t.q[3] = f64::from_bits(t.q[3].to_bits() + 1);
    let r = rerun(&inputs, &rec);
    assert_eq!(r.identical, r.compared - 1);
    let d = r.first_divergence.expect("a divergence");
    assert_eq!((d.seq, d.field.as_str()), (321, "q[3]"));
}

#[test]
fn a_state_handled_idle_left_out_diverges_at_the_next_engagement() {
    let (inputs, mut rec) = session();
    // The second monitor phase's idle records (100..150) left out: the re-run's shell is
    // not disengaged there, so it does not anchor anew when command mode comes back.
    rec.idle.retain(|i| i.header.seq < 100);
    let r = rerun(&inputs, &rec);
    let d = r.first_divergence.expect("a divergence");
    assert_eq!(
        d.seq, 300,
        "the first target after the second monitor phase: {d:?}"
    );
}
