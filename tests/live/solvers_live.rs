//! Both solvers on the live graph: robot-sim in joint impedance mode, every tick blended from
//! this tick's targets, the joint stiffness K_c = k_cms K_s sent to the robot, the
//! minimum-effort cost falling while the robot holds its flange, and k_cms tracking K_h at
//! the posture min-effort chooses.

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::{ROBOT_COMMAND, SOLVER_CMS_CDS, SOLVER_MIN_EFFORT, TRACE_LOOP};
use ipc_types::{command_flags as cf, fri_state, JointCommand, JointTarget, LoopTrace};
use teleimp_runtime::{Context, Subscriber};

/// The seqs of one publisher seen by a reader: how many it published over the span seen,
/// and how many of them arrived here.
#[derive(Default)]
struct SeqSpan {
    first: Option<u64>,
    last: u64,
    received: u64,
}

impl SeqSpan {
    fn add(&mut self, seq: u64) {
        self.first.get_or_insert(seq);
        self.last = seq;
        self.received += 1;
    }

    fn published(&self) -> u64 {
        self.first.map_or(0, |f| self.last.saturating_sub(f) + 1)
    }
}

/// Command n carries the K_c of the target whose origin is command n-1's measurement (the
/// bridge's default `targets = "previous-tick"`): the commands this reader can check (it
/// has both commands and that target) and those that carry it.
#[derive(Default)]
struct Carried {
    previous: Option<ipc_types::Header>,
    checked: u64,
    matches: u64,
}

impl Carried {
    fn add(&mut self, c: &JointCommand, targets: &std::collections::HashMap<u64, [f64; 7]>) {
        if let Some(p) = self.previous.filter(|p| p.seq + 1 == c.header.seq) {
            if let Some(k) = targets.get(&p.origin_ns) {
                self.checked += 1;
                self.matches += (*k == c.stiffness) as u64;
            }
        }
        self.previous = Some(c.header);
    }
}

fn write_graph(dir: &std::path::Path, port: u16) -> std::path::PathBuf {
    write_graph_with(dir, port, "")
}

/// The graph, cms-cds-solver with `cms_args` (a TOML array's entries).
fn write_graph_with(dir: &std::path::Path, port: u16, cms_args: &str) -> std::path::PathBuf {
    let text = format!(
        r#"
[graph]
startup_timeout_s = 20.0
[[process]]
name = "fri-bridge"
binary = "{FRI_BRIDGE}"
args = ["--bind", "127.0.0.1:{port}", "--control-mode", "joint-impedance"]
[[process]]
name = "min-effort-solver"
binary = "{}"
[[process]]
name = "cms-cds-solver"
binary = "{}"
args = [{cms_args}]
[[process]]
name = "robot-sim"
binary = "{ROBOT_SIM}"
args = ["--remote", "127.0.0.1:{port}", "--netft-port", "0"]
after = ["fri-bridge"]
"#,
        env!("CARGO_BIN_EXE_min-effort-solver"),
        env!("CARGO_BIN_EXE_cms-cds-solver"),
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn solvers_run_every_tick_and_the_bridge_blends_them() {
    let _exclusive = fri_loop_exclusive();
    let prefix = unique_prefix("solv");
    let tmp = TempDir::new(&prefix);
    let port = free_udp_port();
    let mut sup = Supervisor::start(&write_graph(&tmp.0, port), &prefix);
    let mut obs = Observer::new(&prefix);
    obs.wait_for("robot-sim", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::RobotSimCounters>().fri_state == fri_state::COMMAND
            && h.counters_as::<ipc_types::RobotSimCounters>().control_mode == 3
    });
    let ctx =
        Context::without_signal_handler(&format!("test-solvers-{}", std::process::id()), &prefix)
            .unwrap();
    let traces: Subscriber<LoopTrace> = ctx.subscriber(&TRACE_LOOP).unwrap();
    let commands: Subscriber<JointCommand> = ctx.subscriber(&ROBOT_COMMAND).unwrap();
    let effort: Subscriber<JointTarget> = ctx.subscriber(&SOLVER_MIN_EFFORT).unwrap();
    let cms: Subscriber<JointTarget> = ctx.subscriber(&SOLVER_CMS_CDS).unwrap();
    let sim0 = obs.fresh("robot-sim");
    // What the bridge published is counted by its seqs, what this reader caught by its
    // samples: a reader descheduled for longer than a service's one-second buffer (a loaded
    // 2-core CI machine) loses samples the bridge did send.
    let mut trace_seqs = SeqSpan::default();
    let mut missed = 0u64;
    let mut costs = vec![];
    let mut last_cms: Option<JointTarget> = None;
    let mut carried = Carried::default();
    let mut cms_targets = std::collections::HashMap::new();
    let mut cms_steps = vec![];
    let mut commanded = std::collections::HashMap::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
        traces
            .receive_all(|t| {
                if t.flags & cf::MIRRORED == 0 {
                    trace_seqs.add(t.header.seq);
                    missed += (t.flags & (cf::MISSED_MIN_EFFORT | cf::MISSED_CMS_CDS) != 0) as u64;
                }
            })
            .unwrap();
        effort.receive_all(|t| costs.push(t.cost)).unwrap();
        cms.receive_all(|t| {
            cms_targets.insert(t.header.origin_ns, t.joint_stiffness);
            cms_steps.push((t.header.origin_ns, t.k_cms, t.joint_stiffness));
            last_cms = Some(*t);
        })
        .unwrap();
        commands
            .receive_all(|c| {
                carried.add(c, &cms_targets);
                commanded.insert(c.header.origin_ns, (c.q, c.q_c_share, c.xi));
            })
            .unwrap();
    }
    let sim = obs.fresh("robot-sim");
    let ticks = trace_seqs.published();
    // Free motion (xi = 0, both targets: the command is q_e): each CMS-CDS step starts
    // from the command of its measurement and fits k_dot to none of its self-motion, so
    // k_cms is CMS alone's fit at that posture (K_s = K_c / k_cms, the default K_h), but
    // for the lag of its feedback K_ps behind min-effort's motion (1.6 % here; fitted as if
    // the self-motion were executed, 38 %).
    let cfg = teleimp_control::solver_config::CmsCdsConfig::default();
    let (k_h, weights) = (cfg.k_h(), cfg.params().weights);
    let model = teleimp_robot_model::lwr4plus();
    let mut off_fit: Vec<f64> = vec![];
    for (origin, k_cms, k_c) in &cms_steps {
        let Some((q, share, xi)) = commanded.get(origin) else {
            continue;
        };
        let mut d = teleimp_robot_model::LwrData::default();
        teleimp_robot_model::forward_kinematics(&model, &mut d, &(*q).into());
        let j = teleimp_robot_model::frame_jacobian(&model, &d, model.tip);
        let k_s = teleimp_control::V7::from(*k_c) / *k_cms;
        let w = teleimp_control::cms_cds::weighted(&j, &k_s).unwrap();
        let fit = teleimp_control::cms_cds::fit_k_cms(&k_h, &w, &weights);
        if (*share, *xi) == (0.0, 0.0) {
            off_fit.push((k_cms - fit).abs() / fit);
        }
    }
    let worst = off_fit.iter().skip(200).fold(0.0f64, |a, b| a.max(*b));
    println!(
        "{ticks} ticks traced ({} of them received here), {missed} with a solver late; \
         C_g {:.5} -> {:.5}; k_cms {:.1}, at most {:.2} % off the CMS fit over {} steps \
         in free motion; K_c carried by {} of {} commands checked",
        trace_seqs.received,
        costs.first().unwrap(),
        costs.last().unwrap(),
        last_cms.unwrap().k_cms,
        100.0 * worst,
        off_fit.len(),
        carried.matches,
        carried.checked
    );
    // A trace per tick the robot was answered: compared with robot-sim's own count over
    // about the same 3 s (heartbeats at 10 Hz blur the ends), not with the wall clock.
    let answered = sim.counters_as::<ipc_types::RobotSimCounters>().answers_ok
        - sim0.counters_as::<ipc_types::RobotSimCounters>().answers_ok;
    assert!(
        ticks > 1000 && ticks as f64 >= 0.9 * answered as f64,
        "{ticks} traces for {answered} answers"
    );
    assert!(
        trace_seqs.received > 500,
        "only {} traces received",
        trace_seqs.received
    );
    assert!(
        (missed as f64) < 0.05 * trace_seqs.received as f64,
        "{missed} of {} ticks missed a solver",
        trace_seqs.received
    );
    // A target per tick: what this reader caught of both, over the same reads (a stall
    // costs both streams alike; their seq spans can differ by where it falls).
    assert!(
        costs.len() as u64 >= trace_seqs.received * 9 / 10,
        "{} min-effort targets for {} traces received",
        costs.len(),
        trace_seqs.received
    );
    assert!(
        costs.last().unwrap() < costs.first().unwrap(),
        "min-effort did not lower C_g"
    );
    assert!(last_cms.unwrap().k_cms > 0.0);
    assert!(
        off_fit.len() > 500 && worst < 0.05,
        "k_cms {:.2} % off the CMS fit in free motion ({} steps)",
        100.0 * worst,
        off_fit.len()
    );
    let Carried {
        checked, matches, ..
    } = carried;
    assert!(
        checked > 500 && matches as f64 > 0.9 * checked as f64,
        "K_c not sent: {matches} of {checked}"
    );
    assert_eq!(
        sim.counters_as::<ipc_types::RobotSimCounters>().fri_state,
        fri_state::COMMAND
    );
    assert_eq!(
        sim.counters_as::<ipc_types::RobotSimCounters>().limit_stops,
        0
    );
    drop((traces, commands, effort, cms, ctx, obs));
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    sup.wait_for_line("domain released", Duration::from_secs(5));
}

#[test]
fn the_flange_follows_the_operators_wrist() {
    let _exclusive = fri_loop_exclusive();
    use ipc_types::services::{MOCAP, ROBOT_STATE};
    use ipc_types::{mocap_valid, MocapFrame, RobotState};

    let prefix = unique_prefix("teleop");
    let tmp = TempDir::new(&prefix);
    let port = free_udp_port();
    let mut sup = Supervisor::start(&write_graph(&tmp.0, port), &prefix);
    let mut obs = Observer::new(&prefix);
    obs.wait_for("robot-sim", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::RobotSimCounters>().fri_state == fri_state::COMMAND
    });
    let ctx =
        Context::without_signal_handler(&format!("test-mocap-{}", std::process::id()), &prefix)
            .unwrap();
    let mocap = ctx.publisher::<MocapFrame>(&MOCAP).unwrap();
    let states: Subscriber<RobotState> = ctx.subscriber(&ROBOT_STATE).unwrap();
    let wrist = |x: f64| {
        let mut f = MocapFrame {
            valid_mask: mocap_valid::WRIST,
            ..Default::default()
        };
        f.wrist_pose = [
            1.0,
            0.0,
            0.0,
            0.3 + x,
            0.0,
            1.0,
            0.0,
            0.1,
            0.0,
            0.0,
            1.0,
            1.2,
            0.0,
            0.0,
            0.0,
            1.0,
        ];
        f.header.stamp_ns = ipc_types::monotonic_ns();
        f
    };
    let flange_x = || {
        let mut x = None;
        states.receive_all(|s| x = Some(s.pose[3])).unwrap();
        x
    };
    // Engage with the wrist at rest, then move it 2 cm along x over one second (200 Hz).
    for _ in 0..40 {
        mocap.send(wrist(0.0)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let x0 = loop {
        if let Some(x) = flange_x() {
            break x;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    for k in 0..=200 {
        mocap.send(wrist(0.02 * k as f64 / 200.0)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    for _ in 0..300 {
        mocap.send(wrist(0.02)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let x1 = flange_x().unwrap();
    println!("flange x {x0:.4} -> {x1:.4} m for a 0.0200 m wrist motion");
    assert!((x1 - x0 - 0.02).abs() < 0.002, "flange moved {} m", x1 - x0);
    let sim = obs.fresh("robot-sim");
    assert_eq!(
        sim.counters_as::<ipc_types::RobotSimCounters>().fri_state,
        fri_state::COMMAND
    );
    drop((mocap, states, ctx, obs));
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}

#[test]
fn the_cartesian_baseline_holds_the_robot_over_the_additional_torque() {
    let (mut g, _) = SimGraph::start_with(
        "cart",
        &[
            "--control-mode",
            "joint-impedance",
            "--controller",
            "cartesian",
        ],
    );
    let ctx =
        Context::without_signal_handler(&format!("test-cart-{}", std::process::id()), &g.prefix)
            .unwrap();
    let commands: Subscriber<JointCommand> = ctx.subscriber(&ROBOT_COMMAND).unwrap();
    let states: Subscriber<ipc_types::RobotState> =
        ctx.subscriber(&ipc_types::services::ROBOT_STATE).unwrap();
    let (mut n, mut with_torque, mut zero_stiffness) = (0u64, 0u64, 0u64);
    let (mut p_first, mut p_last) = (None, None);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(20));
        commands
            .receive_all(|c| {
                if c.safety & cf::MIRRORED == 0 {
                    n += 1;
                    // FRI's JNTTRQ flag: the additional torque is commanded (it is ~0 while the
                    // flange sits at its reference; the stiffness it realises is tested in
                    // crates/control/tests/baseline.rs).
                    with_torque += (c.flags & 0x0004 != 0
                        && c.add_torque.iter().all(|t| t.is_finite()))
                        as u64;
                    zero_stiffness += (c.stiffness == [0.0; 7]) as u64;
                }
            })
            .unwrap();
        states
            .receive_all(|s| {
                let p = [s.pose[3], s.pose[7], s.pose[11]];
                p_first.get_or_insert(p);
                p_last = Some(p);
            })
            .unwrap();
    }
    let sim = g.obs().fresh("robot-sim");
    let drift = p_first
        .zip(p_last)
        .map(|(a, b)| (0..3).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
        .unwrap();
    println!(
        "cartesian: {n} commands, {with_torque} with additional torque, flange drift {drift:.2e} m"
    );
    assert!(n >= 1500 && zero_stiffness == n);
    assert!(with_torque as f64 > 0.9 * n as f64);
    assert!(drift < 2e-3, "the flange drifted {drift} m");
    assert_eq!(
        sim.counters_as::<ipc_types::RobotSimCounters>().fri_state,
        fri_state::COMMAND
    );
    assert_eq!(
        sim.counters_as::<ipc_types::RobotSimCounters>()
            .control_mode,
        3
    );
    assert_eq!(
        sim.counters_as::<ipc_types::RobotSimCounters>().limit_stops,
        0
    );
    drop((commands, states, ctx));
    g.down();
}

/// cms-cds-solver's per-joint variant (configs/solvers/cms_cds_per_joint.toml) on the live
/// loop: the robot stays in command mode, every joint gets its own stiffness within the
/// bounds, fri-bridge sends the seven the solver gives, and the solver's heartbeat carries
/// the realised error that `teleimp status` shows.
#[test]
fn the_per_joint_variant_sends_seven_stiffnesses_and_the_robot_stays_in_command_mode() {
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs/solvers/cms_cds_per_joint.toml");
    let cms_args = format!("\"--config\", \"{}\"", config.display());
    let (mut g, _) = SimGraph::start_graph("perjoint", |dir, port| {
        write_graph_with(dir, port, &cms_args)
    });
    let prefix = g.prefix.clone();
    let ctx =
        Context::without_signal_handler(&format!("test-perjoint-{}", std::process::id()), &prefix)
            .unwrap();
    let commands: Subscriber<JointCommand> = ctx.subscriber(&ROBOT_COMMAND).unwrap();
    let cms: Subscriber<JointTarget> = ctx.subscriber(&SOLVER_CMS_CDS).unwrap();
    let mut targets = std::collections::HashMap::new();
    let (mut carried, mut in_bounds, mut n) = (Carried::default(), true, 0u64);
    let mut spread = 0.0f64;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
        cms.receive_all(|t| {
            let k = t.joint_stiffness;
            in_bounds &= k.iter().all(|k| (10.0..=5000.0).contains(k));
            let (lo, hi) = k
                .iter()
                .fold((f64::MAX, 0.0f64), |(l, h), k| (l.min(*k), h.max(*k)));
            spread = spread.max(hi / lo);
            targets.insert(t.header.origin_ns, k);
            n += 1;
        })
        .unwrap();
        commands.receive_all(|c| carried.add(c, &targets)).unwrap();
    }
    let Carried {
        checked, matches, ..
    } = carried;
    let sim = g
        .obs()
        .fresh("robot-sim")
        .counters_as::<ipc_types::RobotSimCounters>();
    let solver = g
        .obs()
        .fresh("cms-cds-solver")
        .counters_as::<ipc_types::SolverCounters>();
    println!(
        "{n} per-joint targets, largest ratio of two joints' stiffness {spread:.1}; K_c \
         carried by {matches} of {checked} commands checked; realised error {} permille; \
         robot-sim {sim:?}",
        solver.realised_error_permille
    );
    assert!(n > 1000, "{n} targets");
    assert!(in_bounds, "a joint stiffness outside 10..=5000 Nm/rad");
    assert!(
        checked > 500 && matches as f64 > 0.9 * checked as f64,
        "K_c not sent: {matches} of {checked}"
    );
    assert!(
        (1..1000).contains(&solver.realised_error_permille),
        "realised error {} permille",
        solver.realised_error_permille
    );
    assert_eq!(sim.fri_state, fri_state::COMMAND);
    assert_drops_only_from_timing(&sim);
    drop((commands, cms, ctx, g.obs.take()));
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(g
        .sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
    g.sup
        .wait_for_line("domain released", Duration::from_secs(5));
}
