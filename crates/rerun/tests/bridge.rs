//! fri-bridge's answers made here as fri-bridge makes them (its Cycle, the targets of the
//! last state published, an engage request, estimates), recorded, re-run: identical to the
//! bit; one changed bit of a recorded measurement, or a target left out of the recording,
//! is the first divergence, named by its field.

use ipc_types::{BridgeCommand, FriBridgeCounters, FriReceived, JointTarget, StiffnessEstimate};
use teleimp_bridge::{Config, Cycle, Mode, Remote, Start};
use teleimp_fri::{ControlMode, Measurement, State, ALL_DRIVES, MSR_SIZE};
use teleimp_rerun::bridge::{bridge, Recorded};

const MS: u64 = 1_000_000;

fn remote() -> Remote {
    let cfg = Config {
        control_mode: Mode::JointImpedance,
        start: Start::Disengaged,
        ..Default::default()
    };
    Remote::new(cfg).unwrap()
}

/// 400 answers: monitor for 50, then command mode; disengaged until a request at 100;
/// both solvers' targets from each state published; an estimate every tick.
fn session() -> Recorded {
    let mut cycle = Cycle::new(remote());
    let mut counters = FriBridgeCounters::default();
    let mut rec = Recorded::default();
    let mut latest: [Option<JointTarget>; 2] = [None; 2];
    for k in 0..400u64 {
        let recv = (k + 1) * MS;
        let q = 0.3 + 1e-4 * k as f32;
        let mut msr = Measurement {
            state: if k < 50 {
                State::Monitor
            } else {
                State::Command
            },
            msr_jnt_pos: [q; 7],
            cmd_jnt_pos: [q; 7],
            desired_cmd_sample_time: 0.001,
            power: ALL_DRIVES,
            control: ControlMode::JntImp,
            ..Default::default()
        };
        msr.header.send_seq = k as u16;
        let (mut wait, mut stamps) = cycle.wait(&msr, recv - 1000, recv);
        wait.done(&latest);
        let (answer, _) = cycle.answer(&msr, &wait, &mut counters);
        stamps.sent_ns = recv + 30_000;
        let (mut command, _) = cycle.sent(&answer, &stamps, true, &mut counters);
        command.header.seq = k;
        rec.commands.push(command);
        let mut bytes = [0u8; MSR_SIZE];
        msr.encode(&mut bytes);
        let mut r = FriReceived::default();
        r.set_bytes(&bytes);
        (r.header.stamp_ns, r.kernel_ns) = (recv, recv - 1000);
        rec.received.push(r);
        let state = cycle.state_after(&msr, &answer, recv).unwrap();
        cycle.published(&state, recv + 40_000);
        // The solvers' targets from that state.
        latest = core::array::from_fn(|i| {
            let mut t = JointTarget {
                q: core::array::from_fn(|j| state.q_cmd[j] + 1e-4 * (i + j) as f64),
                joint_stiffness: [800.0; 7],
                ..Default::default()
            };
            (t.header.origin_ns, t.header.stamp_ns) = (recv, recv + 200_000 + i as u64);
            Some(t)
        });
        rec.targets[0].push(latest[0].unwrap());
        rec.targets[1].push(latest[1].unwrap());
        let mut e = StiffnessEstimate::default();
        for (i, v) in e.k_h.iter_mut().enumerate() {
            *v = if i % 7 == 0 { 500.0 + k as f64 } else { 0.0 };
        }
        e.header.stamp_ns = recv + 500_000;
        rec.estimates.push(e);
        cycle.next((None, false), Some(e), [true, true]);
        if k == 100 {
            let mut request = BridgeCommand {
                command: ipc_types::control::bridge_command::ENGAGE,
                ramp_s: 0.1,
                ..Default::default()
            };
            request.header.stamp_ns = recv + 600_000;
            rec.requests.push(request);
            cycle.control(&request, &mut counters);
        }
    }
    rec
}

#[test]
fn a_session_of_answers_reruns_identical_to_the_bit() {
    let rec = session();
    // The session commands: it engaged and followed min-effort's target (q_cmd + 6e-4 on
    // joint 7 each tick, beyond the measured 1e-4).
    assert!(rec.commands[399].q[6] > rec.commands[0].q[6] + 0.1);
    let r = bridge("robot/command", remote(), &rec);
    assert_eq!(
        (r.compared, r.identical),
        (400, 400),
        "{:?}",
        r.first_divergence
    );
}

#[test]
fn a_changed_measurement_or_a_missing_target_is_the_first_divergence() {
    let mut rec = session();
    // In monitor mode, where the answer mirrors cmdJntPos.
    let r = &mut rec.received[20];
    let mut changed = Measurement::decode(r.bytes()).unwrap();
    changed.cmd_jnt_pos[2] += 1e-3;
    let mut bytes = [0u8; MSR_SIZE];
    changed.encode(&mut bytes);
    r.set_bytes(&bytes);
    let d = bridge("robot/command", remote(), &rec)
        .first_divergence
        .unwrap();
    assert_eq!((d.seq, d.field.as_str()), (20, "q[2]"), "{d:?}");

    let mut rec = session();
    let gone = rec.commands[300].inputs.min_effort_stamp_ns;
    rec.targets[0].retain(|t| t.header.stamp_ns != gone);
    let d = bridge("robot/command", remote(), &rec)
        .first_divergence
        .unwrap();
    assert_eq!(d.seq, 300, "{d:?}");
}

#[test]
fn without_the_bridges_first_answer_nothing_is_compared() {
    let mut rec = session();
    rec.commands.remove(0);
    let r = bridge("robot/command", remote(), &rec);
    assert_eq!((r.compared, r.before_engagement), (0, 399));
}
