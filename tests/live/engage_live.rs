//! The bring-up path on the live graph: a bridge that starts disengaged mirrors until
//! `teleimp engage`, ramps to the solvers' targets and back on `teleimp disengage`, with no
//! step; and robot-sim's drives going off in command mode: every answer mirrors, nothing
//! steps when they return, the robot stays in command mode.

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use ipc_types::command_flags as cf;
use ipc_types::services::{ROBOT_COMMAND, ROBOT_STATE};
use ipc_types::{fri_state, FriBridgeCounters, JointCommand, RobotSimCounters, RobotState};
use teleimp_runtime::{Context, Subscriber};

/// What the test reads of the loop: every robot/command, and the engagement of every
/// robot/state by its FRI sequence counter, with whether the bridge could command it
/// (command mode, drives on, its mode, measured). The services keep a second of history,
/// so the first commands read may answer monitor mode.
struct Tap {
    _ctx: Context,
    commands: Subscriber<JointCommand>,
    states: Subscriber<RobotState>,
    seen: Vec<JointCommand>,
    engaged: std::collections::HashMap<u64, (f64, bool)>,
}

impl Tap {
    fn new(prefix: &str) -> Self {
        let ctx = Context::without_signal_handler(&format!("test-tap-{prefix}"), prefix).unwrap();
        Self {
            commands: ctx.subscriber(&ROBOT_COMMAND).unwrap(),
            states: ctx.subscriber(&ROBOT_STATE).unwrap(),
            _ctx: ctx,
            seen: vec![],
            engaged: Default::default(),
        }
    }

    /// Reads what came (the buffers hold a second: call it more often than that).
    fn drain(&mut self) {
        self.commands.receive_all(|c| self.seen.push(*c)).unwrap();
        let engaged = &mut self.engaged;
        (self.states)
            .receive_all(|s| {
                let held = ipc_types::remote_flags::DRIVES_OFF
                    | ipc_types::remote_flags::MODE_MISMATCH
                    | ipc_types::remote_flags::INVALID;
                let commandable = s.fri_state == fri_state::COMMAND && s.remote_flags & held == 0;
                engaged.insert(s.fri_seq, (s.engaged, commandable));
            })
            .unwrap();
    }

    /// Drains for `d`.
    fn watch(&mut self, d: Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < d {
            std::thread::sleep(Duration::from_millis(20));
            self.drain();
        }
    }

    /// Drains while `f` runs on another thread; returns its result.
    fn during<T: Send + 'static>(&mut self, f: impl FnOnce() -> T + Send + 'static) -> T {
        let job = std::thread::spawn(f);
        while !job.is_finished() {
            std::thread::sleep(Duration::from_millis(20));
            self.drain();
        }
        self.drain();
        job.join().unwrap()
    }

    /// The tick-to-tick steps of the commands seen (consecutive seqs only), each with the
    /// engagement of the state its command answered (-1: a state this reader missed), its
    /// safety flags and whether that state was commandable.
    fn steps(&self) -> Vec<(f64, f64, u64, bool)> {
        self.seen
            .windows(2)
            .filter(|w| w[1].header.seq == w[0].header.seq + 1)
            .map(|w| {
                let step = (0..7)
                    .map(|i| (w[1].q[i] - w[0].q[i]).abs())
                    .fold(0.0, f64::max);
                let (share, commandable) =
                    (self.engaged.get(&w[1].fri_seq).copied()).unwrap_or((-1.0, false));
                (step, share, w[1].safety, commandable)
            })
            .collect()
    }
}

fn max_of(steps: impl Iterator<Item = f64>) -> f64 {
    steps.fold(0.0, f64::max)
}

fn engage(prefix: &str, what: &str) -> impl FnOnce() -> std::process::Output + Send + 'static {
    let (prefix, what) = (prefix.to_string(), what.to_string());
    move || teleimp(&prefix, &[&what, "--ramp-s", "1"])
}

#[test]
fn engage_and_disengage_ramp_between_the_mirror_and_the_solvers_without_a_step() {
    let (mut g, _) = SimGraph::start_graph("engage", |dir, port| {
        write_full_graph_with(dir, port, "", &["--start", "disengaged"], &[])
    });
    let mut tap = Tap::new(&g.prefix);
    tap.watch(Duration::from_secs(1));
    let up = tap.during(engage(&g.prefix, "engage"));
    let up_text = String::from_utf8_lossy(&up.stdout).to_string();
    assert!(
        up.status.success(),
        "{up_text}{}",
        String::from_utf8_lossy(&up.stderr)
    );
    tap.watch(Duration::from_secs(3));
    let down_ramp = tap.during(engage(&g.prefix, "disengage"));
    let down_text = String::from_utf8_lossy(&down_ramp.stdout).to_string();
    assert!(down_ramp.status.success(), "{down_text}");
    tap.watch(Duration::from_millis(500));
    let robot = g.obs().fresh("robot-sim").counters_as::<RobotSimCounters>();
    let bridge = g
        .obs()
        .fresh("fri-bridge")
        .counters_as::<FriBridgeCounters>();
    g.down();

    let steps = tap.steps();
    let shares: Vec<f64> = steps.iter().map(|s| s.1).collect();
    // The phases by the engagement of each answer: 0 before and after, 1 between, the
    // two ramps in between (a tick of neither, -1, is a state this reader missed).
    let first_full = shares.iter().position(|&s| s == 1.0).expect("engaged");
    let last_full = shares.iter().rposition(|&s| s == 1.0).unwrap();
    let ramp = |range: std::ops::Range<usize>| {
        range
            .filter(|&i| shares[i] > 0.0 && shares[i] < 1.0)
            .collect::<Vec<_>>()
    };
    let (up, down) = (ramp(0..first_full), ramp(last_full..shares.len()));
    let mirrored_before = (0..first_full).filter(|&i| shares[i] == 0.0);
    let disengaged_steps = max_of(mirrored_before.map(|i| steps[i].0));
    let normal = max_of(
        (first_full..=last_full)
            .filter(|&i| shares[i] == 1.0)
            .map(|i| steps[i].0),
    );
    let (up_max, down_max) = (
        max_of(up.iter().map(|&i| steps[i].0)),
        max_of(down.iter().map(|&i| steps[i].0)),
    );
    let every = |v: &[usize]| -> String {
        v.iter()
            .step_by(100)
            .map(|&i| format!("{:.3}", shares[i]))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!(
        "{} commands; disengaged: largest step {disengaged_steps:.2e} rad; ramp up over {} \
         ticks (share every 100: {}), largest step {up_max:.2e}; engaged: largest step \
         {normal:.2e}; ramp down over {} ticks ({}), largest step {down_max:.2e}\n{up_text}\
         {down_text}robot-sim {robot:?}\nbridge {bridge:?}",
        tap.seen.len(),
        up.len(),
        every(&up),
        down.len(),
        every(&down)
    );
    // Disengaged: the mirror, flagged, and it does not move; in command mode flagged as
    // disengaged (the history's monitor-mode answers only as mirrored).
    let before = &steps[..up[0]];
    let commandable = before.iter().filter(|s| s.3).count();
    assert!(
        commandable > 500,
        "{commandable} disengaged ticks in command mode"
    );
    assert!(before.iter().all(|s| s.2 & cf::MIRRORED != 0 || s.1 > 0.0));
    assert!(before
        .iter()
        .filter(|s| s.3)
        .all(|s| s.2 & cf::DISENGAGED != 0 || s.1 > 0.0));
    assert!(disengaged_steps < 1e-6, "{disengaged_steps}");
    // Both ramps take about their second, the share rising and falling monotonically.
    assert!((800..=1100).contains(&up.len()), "{}", up.len());
    assert!((800..=1100).contains(&down.len()), "{}", down.len());
    assert!(up.windows(2).all(|w| shares[w[1]] >= shares[w[0]]));
    assert!(down.windows(2).all(|w| shares[w[1]] <= shares[w[0]]));
    // No step: nothing in either ramp larger than the engaged loop's own steps.
    assert!(normal > 1e-6, "the solvers did not move the robot");
    assert!(up_max <= normal + 1e-9, "ramp up {up_max} > {normal}");
    assert!(down_max <= normal + 1e-9, "ramp down {down_max} > {normal}");
    assert!(shares.last() == Some(&0.0), "disengaged at the end");
    assert_eq!(robot.fri_state, fri_state::COMMAND);
    assert_drops_only_from_timing(&robot);
    assert_eq!(bridge.engage_requests, 2);
    assert!(up_text.contains("at 100.0 %"), "{up_text}");
}

#[test]
fn with_robot_sims_drives_off_in_command_mode_the_bridge_mirrors_and_nothing_steps() {
    let _exclusive = fri_loop_exclusive();
    let prefix = unique_prefix("drivesoff");
    let tmp = TempDir::new(&prefix);
    let drives = tmp.0.join("robot-sim.toml");
    // robot-sim's clock: the graph is in command mode well before 6 s.
    std::fs::write(&drives, "[[drives.off]]\nat_s = 6.0\nfor_s = 0.5\n").unwrap();
    let port = free_udp_port();
    let config = drives.to_str().unwrap();
    let graph = write_full_graph_with(&tmp.0, port, "", &[], &["--config", config]);
    let sup = Supervisor::start(&graph, &prefix);
    let mut tap = Tap::new(&prefix);
    let mut obs = Observer::new(&prefix);
    tap.watch(Duration::from_secs(9));
    let robot = obs.fresh("robot-sim").counters_as::<RobotSimCounters>();
    let bridge = obs.fresh("fri-bridge").counters_as::<FriBridgeCounters>();
    drop(obs);
    down(&prefix, sup);

    let steps = tap.steps();
    let off = |s: &(f64, f64, u64, bool)| s.2 & cf::DRIVES_OFF != 0;
    let first_off = steps.iter().position(off).expect("the drives went off");
    let last_off = steps.iter().rposition(off).unwrap();
    let engaged_before = steps[..first_off]
        .iter()
        .filter(|s| s.2 & cf::MIRRORED == 0);
    let normal = max_of(engaged_before.map(|s| s.0));
    let during = max_of(steps[first_off..=last_off].iter().map(|s| s.0));
    let back = max_of(
        steps[last_off + 1..(last_off + 501).min(steps.len())]
            .iter()
            .map(|s| s.0),
    );
    println!(
        "drives off for {} answers: largest step {during:.2e}; before {normal:.2e}, after \
         {back:.2e}\nrobot-sim {robot:?}\nbridge {bridge:?}",
        last_off + 1 - first_off
    );
    // robot-sim saw every command of the phase mirror its set-point: the set-point the arm
    // resumed with is the one it had when the brakes caught it (power_return_step_micro
    // is the arm's tracking lag at that moment, which it closes as a spring would, not a
    // step of the command).
    assert_eq!(robot.drives_off_cycles, 500);
    assert_eq!(robot.power_returns, 1);
    assert_eq!(robot.unmirrored_while_off, 0);
    assert_eq!(robot.fri_state, fri_state::COMMAND);
    assert_drops_only_from_timing(&robot);
    assert!(bridge.drives_off >= 495, "{bridge:?}");
    assert!(during < 1e-6, "the mirror moved: {during}");
    assert!(normal > 1e-6, "the solvers did not move the robot");
    assert!(
        back <= normal + 1e-6,
        "{back} after the drives returned, {normal} before"
    );
}
