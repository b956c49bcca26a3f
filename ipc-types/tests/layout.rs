//! Pins the size and every field offset of every sample type. These layouts are the wire
//! format between processes and the CDR encoding of recordings: a change here must be
//! deliberate, and must come with a change of the numbers below.

use core::mem::{align_of, offset_of, size_of};
use ipc_types::*;

macro_rules! assert_layout {
    ($t:ty, $size:expr, { $($field:ident : $off:expr),* $(,)? }) => {{
        assert_eq!(size_of::<$t>(), $size, "size of {}", stringify!($t));
        assert_eq!(align_of::<$t>(), 8, "alignment of {}", stringify!($t));
        $(assert_eq!(offset_of!($t, $field), $off, "{}::{}", stringify!($t), stringify!($field));)*
    }};
}

#[test]
fn header() {
    assert_layout!(Header, 24, { seq: 0, stamp_ns: 8, origin_ns: 16 });
}

#[test]
fn sensor_samples() {
    assert_layout!(EmgSample, 88, { header: 0, raw: 24 });
    assert_layout!(Wrench, 72, { header: 0, force: 24, torque: 48 });
    assert_layout!(MocapFrame, 208, {
        header: 0, wrist_pose: 24, elbow: 152, shoulder: 176, valid_mask: 200,
    });
}

#[test]
fn stiffness_estimate() {
    assert_layout!(StiffnessEstimate, 696, {
        header: 0, activation: 24, sigma: 88, k_h: 112, k_h_dot: 400, instance: 688,
    });
}

#[test]
fn robot_state() {
    assert_layout!(RobotState, 1296, {
        header: 0, fri_seq: 24, fri_state: 32, fri_quality: 40, control_mode: 48, power: 56,
        fri_time: 64, q: 72, q_cmd: 128, tau: 184, tau_ext: 240, ext_wrench: 296, pose: 344,
        jacobian: 472, mass_matrix: 808, gravity: 1200, fri_stats: 1256,
        fri_miss_counter: 1288,
    });
}

#[test]
fn solver_and_command() {
    assert_layout!(JointTarget, 224, {
        header: 0, q: 24, qdot: 80, cost: 136, compute_ns: 144, k_cms: 152,
        joint_stiffness: 160, stiffness_error: 216,
    });
    assert_layout!(JointCommand, 288, {
        header: 0, fri_seq: 24, flags: 32, mode: 40, q: 48, stiffness: 104, damping: 160,
        add_torque: 216, xi: 272, safety: 280,
    });
}

#[test]
fn trace_and_heartbeat() {
    assert_layout!(LoopTrace, 88, {
        header: 0, fri_seq: 24, recv_ns: 32, state_published_ns: 40, targets_ns: 48,
        sent_ns: 56, latency_ns: 64, flags: 72, deadline_misses: 80,
    });
    assert_layout!(Heartbeat, 232, {
        header: 0, name: 24, pid: 56, state: 64, instance: 72, uptime_ns: 80, ticks: 88,
        rate_hz: 96, counters: 104,
    });
}

#[test]
fn type_names_are_explicit_and_crate_independent() {
    use iceoryx2::prelude::ZeroCopySend;
    // SAFETY: type_name only returns the static string set by #[type_name].
    let names = unsafe {
        [
            Header::type_name(),
            EmgSample::type_name(),
            Wrench::type_name(),
            MocapFrame::type_name(),
            StiffnessEstimate::type_name(),
            RobotState::type_name(),
            JointTarget::type_name(),
            JointCommand::type_name(),
            LoopTrace::type_name(),
            Heartbeat::type_name(),
        ]
    };
    for name in names {
        assert!(name.starts_with("teleimp::"), "{name}");
        assert!(!name.contains("ipc_types"), "{name}");
    }
}
