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
    assert_layout!(RobotState, 1312, {
        header: 0, fri_seq: 24, fri_state: 32, fri_quality: 40, control_mode: 48, power: 56,
        fri_time: 64, q: 72, q_cmd: 128, tau: 184, tau_ext: 240, ext_wrench: 296, pose: 344,
        jacobian: 472, mass_matrix: 808, gravity: 1200, fri_stats: 1256,
        fri_miss_counter: 1288, remote_flags: 1296, engaged: 1304,
    });
}

#[test]
fn solver_and_command() {
    assert_layout!(JointTarget, 304, {
        header: 0, q: 24, qdot: 80, cost: 136, compute_ns: 144, k_cms: 152,
        joint_stiffness: 160, stiffness_error: 216, woken_ns: 224, inputs: 232,
    });
    assert_layout!(InputsUsed, 72, {
        state_seq: 0, state_stamp_ns: 8, mocap_frames: 16, mocap_seq: 24, mocap_stamp_ns: 32,
        estimate_seq: 40, estimate_stamp_ns: 48, command_seq: 56, command_stamp_ns: 64,
    });
    assert_layout!(SolverIdle, 112, {
        header: 0, woken_ns: 24, outcome: 32, inputs: 40,
    });
    assert_layout!(JointCommand, 352, {
        header: 0, fri_seq: 24, flags: 32, mode: 40, q: 48, stiffness: 104, damping: 160,
        add_torque: 216, xi: 272, safety: 280, q_c_share: 288, inputs: 296,
    });
    assert_layout!(CommandInputs, 56, {
        min_effort_stamp_ns: 0, cms_cds_stamp_ns: 8, ft_stamp_ns: 16, ft_publishing: 24,
        estimate_stamp_ns: 32, request_stamp_ns: 40, running: 48,
    });
    assert_layout!(FriReceived, 960, {
        header: 0, kernel_ns: 24, len: 32, datagram: 40,
    });
}

#[test]
fn trace_and_heartbeat() {
    assert_layout!(LoopTrace, 160, {
        header: 0, fri_seq: 24, recv_ns: 32, state_published_ns: 40, targets_ns: 48,
        sent_ns: 56, latency_ns: 64, flags: 72, deadline_misses: 80, kernel_rx_ns: 88,
        solver_woken_ns: 96, solver_done_ns: 112, target_rx_ns: 128, answer_ready_ns: 144,
        stale_skipped: 152,
    });
    assert_layout!(RobotTrace, 200, {
        header: 0, fri_seq: 24, due_ns: 32, send_ns: 40, answer_ns: 48, round_trip_ns: 56,
        flags: 64, fri_state: 72, fri_quality: 80, late: 88, missing: 96, overruns: 104,
        drops_to_monitor: 112, quality_changes: 120, cycles: 128, power: 136,
        joint_stiffness: 144,
    });
    assert_layout!(Heartbeat, 304, {
        header: 0, name: 24, pid: 56, state: 64, instance: 72, uptime_ns: 80, ticks: 88,
        rate_hz: 96, counters: 104, kind: 296,
    });
}

#[test]
fn bridge_command() {
    assert_layout!(BridgeCommand, 40, { header: 0, command: 24, ramp_s: 32 });
}

#[test]
fn link_samples() {
    assert_layout!(LinkClock, 72, {
        header: 0, sender: 24, echo_sender: 32, echo_sent_ns: 40, echo_received_ns: 48,
        offset_ns: 56, round_trip_ns: 64,
    });
    assert_layout!(LinkArrival, 72, {
        header: 0, service: 24, sample_seq: 32, sample_stamp_ns: 40, sample_origin_ns: 48,
        offset_ns: 56, round_trip_ns: 64,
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
            SolverIdle::type_name(),
            JointCommand::type_name(),
            FriReceived::type_name(),
            LoopTrace::type_name(),
            RobotTrace::type_name(),
            Heartbeat::type_name(),
            EstimatorCommand::type_name(),
            BridgeCommand::type_name(),
            LinkClock::type_name(),
            LinkArrival::type_name(),
        ]
    };
    for name in names {
        assert!(name.starts_with("teleimp::"), "{name}");
        assert!(!name.contains("ipc_types"), "{name}");
    }
}

#[test]
fn descriptions_tile_every_sample_type() {
    use ipc_types::schema::{check_tiling, Described, FieldType, Scalar};
    assert_eq!(SAMPLE_TYPES.len(), 16);
    for desc in SAMPLE_TYPES {
        check_tiling(desc, 0).unwrap();
        assert_eq!(desc.fields[0].name, "header", "{}", desc.name);
        assert_eq!(desc.fields[0].ty, FieldType::Struct(&Header::DESC));
    }
    let d = EmgSample::DESC;
    assert_eq!(d.size, size_of::<EmgSample>());
    assert_eq!(d.fields[1].name, "raw");
    assert_eq!(d.fields[1].offset, offset_of!(EmgSample, raw));
    assert_eq!(d.fields[1].ty, FieldType::Array(Scalar::F64, N_EMG));
    let names: Vec<_> = Heartbeat::DESC.fields.iter().map(|f| f.name).collect();
    assert_eq!(
        names,
        [
            "header",
            "name",
            "pid",
            "state",
            "instance",
            "uptime_ns",
            "ticks",
            "rate_hz",
            "counters",
            "kind"
        ]
    );
    assert_eq!(Heartbeat::DESC.fields[7].ty, FieldType::Scalar(Scalar::F64));
    assert_eq!(
        Heartbeat::DESC.fields[8].ty,
        FieldType::Array(Scalar::U64, HEARTBEAT_COUNTERS)
    );
}

#[test]
fn a_misplaced_field_is_refused() {
    use ipc_types::schema::{check_tiling, Field, FieldType, Scalar, StructDesc};
    const FIELDS: [Field; 2] = [
        Field {
            name: "a",
            offset: 0,
            size: 8,
            ty: FieldType::Scalar(Scalar::U64),
        },
        Field {
            name: "b",
            offset: 16,
            size: 8,
            ty: FieldType::Scalar(Scalar::F64),
        },
    ];
    let gap = StructDesc {
        name: "Gap",
        size: 24,
        fields: &FIELDS,
    };
    assert!(check_tiling(&gap, 0)
        .unwrap_err()
        .to_string()
        .contains("Gap.b starts at byte 16"));
    let short = StructDesc {
        name: "Short",
        size: 32,
        fields: &FIELDS[..1],
    };
    assert!(check_tiling(&short, 0)
        .unwrap_err()
        .to_string()
        .contains("end at byte 8"));
    assert!(check_tiling(
        &StructDesc {
            name: "Odd",
            size: 8,
            fields: &FIELDS[..1]
        },
        4
    )
    .unwrap_err()
    .to_string()
    .contains("not aligned"));
}

#[test]
fn every_service_names_a_sample_type_and_visits_it() {
    use ipc_types::services::ALL;
    struct SizeOf;
    impl SampleVisitor for SizeOf {
        type Output = (usize, &'static str);
        fn visit<T: Sample>(self) -> Self::Output {
            // SAFETY: type_name only returns the static string set by #[type_name].
            (size_of::<T>(), unsafe {
                <T as iceoryx2::prelude::ZeroCopySend>::type_name()
            })
        }
    }
    for spec in ALL {
        assert!(SAMPLE_TYPES.contains(&spec.sample), "{}", spec.name);
        let (size, type_name) = visit_sample_type(spec.sample.name, SizeOf).unwrap();
        assert_eq!(size, spec.sample.size);
        assert_eq!(type_name, format!("teleimp::{}", spec.sample.name));
    }
    for desc in SAMPLE_TYPES {
        let (_, type_name) = visit_sample_type(desc.name, SizeOf).unwrap();
        assert_eq!(type_name, format!("teleimp::{}", desc.name));
    }
    assert_eq!(ipc_types::services::EMG.sample.name, "EmgSample");
    assert!(visit_sample_type("Header", SizeOf).is_none());
    assert!(visit_sample_type("NoSuchType", SizeOf).is_none());
}
