//! The remote's tick, in every mode the robot loop runs, never touches the heap.

use ipc_types::JointTarget;
use teleimp_bridge::*;
use teleimp_fri::{Measurement, State};
use teleimp_testing::{allocations_in, Counting};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn measurement(state: State, k: usize) -> Measurement {
    let q = [0.1, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0].map(|v: f32| v + 0.0001 * k as f32);
    Measurement {
        state,
        msr_jnt_pos: q,
        cmd_jnt_pos: q,
        desired_cmd_sample_time: 0.001,
        est_ext_tcp_ft: [0.0, 0.0, (k % 20) as f32, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

#[test]
fn a_tick_is_allocation_free() {
    for controller in [Controller::CmsCds, Controller::Cartesian] {
        let mut remote = Remote::new(Config {
            control_mode: Mode::JointImpedance,
            controller,
            ..Default::default()
        })
        .unwrap();
        let mut target = JointTarget {
            q: [0.1, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0],
            joint_stiffness: [500.0; 7],
            ..Default::default()
        };
        target.header.origin_ns = 1;
        let latest = [Some(target), Some(target)];
        let n = allocations_in(|| {
            for k in 0..200 {
                let state = if k < 50 {
                    State::Monitor
                } else {
                    State::Command
                };
                let m = measurement(state, k);
                let (used, _) = select_targets(&latest, 1, [true, true]);
                let inputs = Inputs {
                    targets: used,
                    k_h: (k % 7 == 0).then_some([0.0; 36]),
                    ..Default::default()
                };
                let a = remote.tick(&m, &inputs);
                let _ = a.joint_command(remote.config().control_mode.fri(), &[0.7; 7]);
                let _ = robot_state(&m, k as u64);
            }
        });
        assert_eq!(n, 0, "{controller:?}: the tick allocated on the heap");
    }
}

#[test]
fn a_cycle_is_allocation_free() {
    for targets in [Targets::PreviousTick, Targets::ThisTick] {
        let mut cycle = Cycle::new(
            Remote::new(Config {
                control_mode: Mode::JointImpedance,
                targets,
                ..Default::default()
            })
            .unwrap(),
        );
        let mut totals = ipc_types::FriBridgeCounters::default();
        let n = allocations_in(|| {
            for k in 0..200u64 {
                let state = if k < 50 {
                    State::Monitor
                } else {
                    State::Command
                };
                let m = measurement(state, k as usize);
                let recv_ns = 1000 * (k + 1);
                if let Some(s) = cycle.state_before(&m, recv_ns) {
                    cycle.published(&s, recv_ns + 1);
                }
                let (mut wait, mut s) = cycle.wait(&m, recv_ns, recv_ns);
                let mut target = JointTarget {
                    q: [0.1, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0],
                    ..Default::default()
                };
                target.header.origin_ns = cycle.last_published().map_or(0, |p| p.origin_ns);
                let fresh = wait.fresh();
                let _ = fresh(&target);
                wait.done(&[Some(target), None]);
                let (answer, _tx) = cycle.answer(&m, &wait, &mut totals);
                s.sent_ns = recv_ns + 100;
                if let Some(s) = cycle.state_after(&m, &answer, recv_ns) {
                    cycle.published(&s, recv_ns + 101);
                }
                let _ = cycle.sent(&answer, &s, true, &mut totals);
                cycle.next((None, false), None, [true, true]);
            }
        });
        assert_eq!(n, 0, "{targets:?}: the cycle allocated on the heap");
    }
}
