use super::*;
use ipc_types::{remote_flags, FriBridgeCounters};
use teleimp_config::load_validated;

const SHIPPED: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../configs/fri-bridge/default.toml"
);

/// A measurement of a robot in joint impedance with every drive powered.
fn measurement(state: State, q: [f32; 7]) -> Measurement {
    Measurement {
        state,
        msr_jnt_pos: q,
        cmd_jnt_pos: q,
        desired_cmd_sample_time: 0.001,
        power: teleimp_fri::ALL_DRIVES,
        control: ControlMode::JntImp,
        ..Default::default()
    }
}

fn target(origin_ns: u64, q: [f64; 7], k: f64) -> JointTarget {
    let mut t = JointTarget {
        q,
        joint_stiffness: [k; 7],
        ..Default::default()
    };
    t.header.origin_ns = origin_ns;
    t
}

fn joint_impedance() -> Config {
    Config {
        control_mode: Mode::JointImpedance,
        ..Default::default()
    }
}

fn with_targets(q_e: Option<[f64; 7]>, q_c: Option<([f64; 7], f64)>) -> Inputs {
    Inputs {
        targets: [
            q_e.map(|q| target(1, q, 0.0)),
            q_c.map(|(q, k)| target(1, q, k)),
        ],
        ..Default::default()
    }
}

#[test]
fn shipped_default_file_equals_built_in_defaults_and_both_validate() {
    let path = std::path::Path::new(SHIPPED);
    assert_eq!(
        load_validated::<Config>(Some(path), "fri-bridge").unwrap(),
        Config::default()
    );
    load_validated::<Config>(None, "fri-bridge").unwrap();
}

#[test]
fn validation_names_the_key() {
    let refused = |c: Config| c.validate().unwrap_err().key;
    let mut c = Config::default();
    c.switch.cutoff_hz = 600.0;
    assert_eq!(refused(c), "switch.cutoff_hz");
    let mut c = Config::default();
    c.cartesian.payload.mass = 20.0;
    assert_eq!(refused(c), "cartesian.payload");
    // Refused when read, by their types: an asymmetric K_h, a negative joint stiffness.
    let read = |text: &str| {
        let origin = std::path::Path::new("fri-bridge.toml");
        let e = teleimp_config::parse::<Config>(text, origin).unwrap_err();
        e.to_string()
    };
    let e = read("joint_stiffness = [1000, 1000, 1000, -1, 1000, 1000, 1000]\n");
    assert!(
        e.contains("joint_stiffness") && e.contains("joint 4"),
        "{e}"
    );
    let rows = "[[500, 5, 0, 0, 0, 0], [0, 500, 0, 0, 0, 0], [0, 0, 500, 0, 0, 0], \
                [0, 0, 0, 20, 0, 0], [0, 0, 0, 0, 20, 0], [0, 0, 0, 0, 0, 20]]";
    let e = read(&format!("[cartesian]\ndefault_k_h = {rows}\n"));
    assert!(e.contains("default_k_h") && e.contains("symmetric"), "{e}");
    let c = Config {
        controller: Controller::Cartesian,
        ..Default::default()
    };
    assert_eq!(refused(c), "controller");
    let c = Config {
        controller: Controller::Cartesian,
        ..joint_impedance()
    };
    c.validate().unwrap();
}

#[test]
fn select_targets_keeps_only_those_of_the_wanted_state() {
    let latest = [
        Some(target(7, [0.1; 7], 0.0)),
        Some(target(6, [0.2; 7], 0.0)),
    ];
    let (used, missed) = select_targets(&latest, 7, [true, true]);
    assert!(used[0].is_some() && used[1].is_none());
    assert_eq!(missed, cf::MISSED_CMS_CDS);
    // A solver that is not running cannot miss; no state yet means nothing is used.
    let (_, missed) = select_targets(&latest, 7, [true, false]);
    assert_eq!(missed, 0);
    let (used, missed) = select_targets(&latest, 0, [true, true]);
    assert_eq!(used, [None, None]);
    assert_eq!(missed, cf::MISSED_MIN_EFFORT | cf::MISSED_CMS_CDS);
}

#[test]
fn monitor_mode_mirrors_the_robot() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let mut m = measurement(State::Monitor, [0.3; 7]);
    m.cmd_jnt_pos_fri_offset = [0.01; 7];
    m.header.send_seq = 42;
    let a = remote.tick(&m, &with_targets(Some([1.0; 7]), None));
    for i in 0..7 {
        assert!((a.q[i] - 0.31).abs() < 1e-6, "{:?}", a.q);
    }
    assert_eq!(a.safety, cf::MIRRORED);
    assert_eq!(a.command.header.refl_seq, 42);
    assert_eq!(a.command.krl.int[0], ControlMode::JntImp as i32);
    assert_eq!(a.stiffness, [1000.0; 7]);
}

#[test]
fn command_mode_blends_by_the_interaction_force() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let q0 = [0.2f32; 7];
    let (q_e, q_c) = ([0.2001; 7], [0.1999; 7]);
    let inputs = with_targets(Some(q_e), Some((q_c, 700.0)));
    // No force: xi = 0 and the command is q_e exactly.
    let a = remote.tick(&measurement(State::Command, q0), &inputs);
    assert_eq!(a.xi, 0.0);
    assert_eq!(a.q, q_e);
    assert_eq!((a.q_c_share, remote.published(&a).q_c_share), (0.0, 0.0));
    assert_eq!(a.stiffness, [700.0; 7]);
    // A steady 20 N push (above f_0 + f_c): once the filter has settled, q_c exactly.
    let mut pushed = measurement(State::Command, q0);
    pushed.est_ext_tcp_ft = [0.0, 0.0, 20.0, 0.0, 0.0, 0.0];
    let mut a = remote.tick(&pushed, &inputs);
    let first_xi = a.xi;
    // While it blends, the share of q_c is xi.
    while a.xi == 0.0 {
        a = remote.tick(&pushed, &inputs);
    }
    assert!(a.xi < 1.0 && a.q_c_share == a.xi, "{a:?}");
    for _ in 0..2000 {
        a = remote.tick(&pushed, &inputs);
    }
    assert!(first_xi < 1.0, "the force is low-passed");
    assert_eq!(a.q_c_share, 1.0);
    assert_eq!(a.xi, 1.0);
    assert_eq!(a.q, q_c);
}

#[test]
fn one_solver_alone_is_followed_and_none_holds_the_last_command() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let q0 = [0.2f32; 7];
    let a = remote.tick(
        &measurement(State::Command, q0),
        &with_targets(None, Some(([0.2001; 7], 500.0))),
    );
    assert_eq!(a.q, [0.2001; 7]);
    // q_c alone is q_c's whole self-motion, whatever xi.
    assert_eq!((a.xi, a.q_c_share), (0.0, 1.0));
    let alone = remote.tick(
        &measurement(State::Command, q0),
        &with_targets(Some([0.2001; 7]), None),
    );
    assert_eq!(alone.q_c_share, 0.0);
    let held = remote.tick(&measurement(State::Command, q0), &Inputs::default());
    assert_eq!(held.q, [0.2001; 7]);
    assert_eq!(held.q_c_share, 0.0);
    // Without a CMS-CDS target the configured stiffness is sent.
    assert_eq!(held.stiffness, [1000.0; 7]);
    // The first tick of command mode with nothing at all holds the mirrored command.
    let mut fresh = Remote::new(joint_impedance()).unwrap();
    let a = fresh.tick(&measurement(State::Command, q0), &Inputs::default());
    assert_eq!(a.q, [0.2f32 as f64; 7]);
}

#[test]
fn k_c_is_clamped_to_the_robots_range_and_nan_falls_back() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let q = [0.2f32; 7];
    let mut t = target(1, [0.2f32 as f64; 7], 1e9);
    t.joint_stiffness[2] = f64::NAN;
    t.joint_stiffness[4] = -3.0;
    let a = remote.tick(
        &measurement(State::Command, q),
        &Inputs {
            targets: [None, Some(t)],
            ..Default::default()
        },
    );
    assert_eq!(a.stiffness[0], limits::JOINT_STIFFNESS);
    assert_eq!(a.stiffness[2], 1000.0);
    assert_eq!(a.stiffness[4], 0.0);
}

#[test]
fn the_safety_layer_acts_on_solver_targets() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let q = [0.0f32; 7];
    let mut wild = [0.0; 7];
    wild[0] = f64::NAN;
    wild[1] = 3.0;
    let a = remote.tick(
        &measurement(State::Command, q),
        &with_targets(Some(wild), None),
    );
    assert_eq!(a.q[0], 0.0);
    // dt is the measurement's f32 sample time.
    let max_step = limits::VELOCITY[1] * f64::from(0.001f32);
    assert!((a.q[1] - max_step).abs() < 1e-15, "{:?}", a.q);
    assert_eq!(
        a.safety,
        cf::NON_FINITE | cf::POSITION_CLAMPED | cf::VELOCITY_CLAMPED
    );
    assert!(a.command.jnt_pos.iter().all(|v| v.is_finite()));
}

#[test]
fn the_ft_force_drives_the_switch_only_while_an_ft_process_publishes() {
    let cfg = Config {
        switch: SwitchConfig {
            force_source: ForceSource::Ft,
            ..Default::default()
        },
        ..joint_impedance()
    };
    let mut remote = Remote::new(cfg).unwrap();
    let m = measurement(State::Command, [0.2; 7]);
    let mut inputs = with_targets(Some([0.2f32 as f64; 7]), Some(([0.2f32 as f64; 7], 500.0)));
    inputs.ft_force = Some([0.0, 30.0, 0.0]);
    inputs.ft_publishing = true;
    let mut a = remote.tick(&m, &inputs);
    inputs.ft_force = None; // no new sample: the last one still counts
    for _ in 0..500 {
        a = remote.tick(&m, &inputs);
    }
    assert_eq!(a.xi, 1.0);
    // The F/T process is gone: the robot reports no force, so xi falls back to 0.
    inputs.ft_publishing = false;
    for _ in 0..2000 {
        a = remote.tick(&m, &inputs);
    }
    assert_eq!(a.xi, 0.0);
}

#[test]
fn cartesian_baseline_pulls_back_to_the_held_pose_with_zero_joint_stiffness() {
    let cfg = Config {
        controller: Controller::Cartesian,
        ..joint_impedance()
    };
    let mut remote = Remote::new(cfg).unwrap();
    let q0 = [0.1f32, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0];
    let a = remote.tick(&measurement(State::Command, q0), &Inputs::default());
    assert_eq!(a.stiffness, [0.0; 7]);
    assert_ne!(a.command.cmd_flags & flags::JNTTRQ, 0);
    // At the held pose, at rest: no torque.
    assert!(
        a.add_torque.iter().all(|t| t.abs() < 1e-9),
        "{:?}",
        a.add_torque
    );
    // Pushed away in joint 1 (slowly, so damping is small): the torque pulls it back.
    let mut moved = q0;
    for step in 1..=100 {
        moved[1] = q0[1] + 0.0005 * step as f32;
        remote.tick(&measurement(State::Command, moved), &Inputs::default());
    }
    let a = remote.tick(&measurement(State::Command, moved), &Inputs::default());
    assert!(a.add_torque[1] < -1.0, "{:?}", a.add_torque);
    // Back in monitor mode the set-point is released and the torque is zero.
    let a = remote.tick(&measurement(State::Monitor, moved), &Inputs::default());
    assert_eq!(a.add_torque, [0.0; 7]);
}

#[test]
fn cartesian_baseline_follows_a_given_set_point() {
    let cfg = Config {
        controller: Controller::Cartesian,
        ..joint_impedance()
    };
    let mut remote = Remote::new(cfg).unwrap();
    let q0 = [0.1f32, 0.5, 0.0, -1.2, 0.0, 0.6, 0.0];
    let model = teleimp_robot_model::lwr4plus();
    let mut data = LwrData::default();
    let q = V7::from(q0.map(f64::from));
    teleimp_robot_model::forward_kinematics(&model, &mut data, &q);
    let x = teleimp_robot_model::frame_pose(&model, &data, model.tip);
    let j = teleimp_robot_model::frame_jacobian(&model, &data, model.tip);
    // A set-point 1 cm below the flange: the torque is J^T K_h (0, 0, -0.01, 0, 0, 0), a
    // 8 N push down (DEFAULT_K_H); the held pose (no set-point) gives none.
    let below = Isometry3::from_parts(
        (x.translation.vector - Vector3::z() * 0.01).into(),
        x.rotation,
    );
    let inputs = Inputs {
        x_d: Some(below),
        ..Default::default()
    };
    let a = remote.tick(&measurement(State::Command, q0), &inputs);
    let want = j.transpose() * nalgebra::Vector6::new(0.0, 0.0, -8.0, 0.0, 0.0, 0.0);
    for i in 0..7 {
        assert!(
            (a.add_torque[i] - want[i]).abs() < 1e-3,
            "{:?} vs {want}",
            a.add_torque
        );
    }
    let a = remote.tick(&measurement(State::Command, q0), &Inputs::default());
    assert!(
        a.add_torque.iter().all(|t| t.abs() < 1e-3),
        "{:?}",
        a.add_torque
    );
}

#[test]
fn joint_command_reports_what_was_sent() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let mut m = measurement(State::Command, [0.2; 7]);
    m.header.send_seq = 9;
    let a = remote.tick(&m, &with_targets(None, Some(([0.2f32 as f64; 7], 800.0))));
    let c = a.joint_command(ControlMode::JntImp, &[0.7; 7]);
    assert_eq!(
        (c.fri_seq, c.q, c.stiffness, c.damping),
        (9, a.q, [800.0; 7], [0.7; 7])
    );
    let c = a.joint_command(ControlMode::Position, &[0.7; 7]);
    assert_eq!((c.stiffness, c.damping), ([0.0; 7], [0.0; 7]));
    // The remote's own mode and damping: joint impedance, 0.7 configured.
    assert_eq!(
        remote.published(&a),
        a.joint_command(ControlMode::JntImp, &[0.7; 7])
    );
    assert!(!a.intervened());
}

#[test]
fn a_clamped_command_counts_as_an_intervention_a_mirror_does_not() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let a = remote.tick(&measurement(State::Monitor, [0.2; 7]), &Inputs::default());
    assert!(a.safety & cf::MIRRORED != 0 && !a.intervened(), "{a:?}");
    remote.tick(&measurement(State::Command, [0.2; 7]), &Inputs::default());
    // A target 1 rad away in one tick: the velocity limit clamps it.
    let far = with_targets(Some([1.2; 7]), None);
    let a = remote.tick(&measurement(State::Command, [0.2; 7]), &far);
    assert!(
        a.safety & cf::VELOCITY_CLAMPED != 0 && a.intervened(),
        "{a:?}"
    );
}

#[test]
fn the_loop_trace_carries_the_stamps_of_the_answer_and_of_its_targets() {
    let mut t = target(5, [0.0; 7], 100.0);
    t.woken_ns = 7;
    t.header.stamp_ns = 9;
    let s = Stamps {
        kernel_rx_ns: 90,
        recv_ns: 100,
        targets_ns: 110,
        answer_ready_ns: 120,
        sent_ns: 130,
        target_rx_ns: [0, 105],
        ..Default::default()
    };
    let totals = FriBridgeCounters {
        deadline_misses: 3,
        stale_skipped: 2,
        ..Default::default()
    };
    let tr = loop_trace(4, &s, &[None, Some(t)], cf::MISSED_MIN_EFFORT, &totals);
    assert_eq!(
        (tr.fri_seq, tr.latency_ns, tr.flags),
        (4, 30, cf::MISSED_MIN_EFFORT)
    );
    assert_eq!((tr.solver_woken_ns, tr.solver_done_ns), ([0, 7], [0, 9]));
    assert_eq!(
        (tr.target_rx_ns, tr.deadline_misses, tr.stale_skipped),
        ([0, 105], 3, 2)
    );
    assert_eq!((tr.header.stamp_ns, tr.header.origin_ns), (130, 100));
}

#[test]
fn check_command_replaces_nan_and_clamps() {
    let prev = [0.0; 7];
    let mut want = [0.0001; 7];
    want[0] = f64::NAN;
    want[1] = 10.0;
    let (q, safety) = check_command(&want, &prev, 0.001, 0.01);
    assert_eq!(q[0], 0.0);
    assert!((q[1] - limits::VELOCITY[1] * 0.001).abs() < 1e-15);
    assert_eq!(q[2], 0.0001);
    assert_eq!(
        safety,
        cf::NON_FINITE | cf::POSITION_CLAMPED | cf::VELOCITY_CLAMPED
    );
    // Inside the limits but not the margin: the command moves inward, at most one
    // velocity-limited step per cycle, and never outside the limits.
    let near: [f64; 7] = core::array::from_fn(|i| limits::POSITION[i] - 0.0001);
    let (q, safety) = check_command(&near, &near, 0.001, 0.01);
    for i in 0..7 {
        assert!(q[i].abs() < limits::POSITION[i]);
        assert!((near[i] - q[i] - limits::VELOCITY[i] * 0.001).abs() < 1e-12);
    }
    assert_ne!(safety & cf::POSITION_CLAMPED, 0);
}

#[test]
fn frames_compose() {
    let id = teleimp_fri::IDENTITY_FRAME;
    let shift = [1.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0, -0.25, 0.0, 0.0, 1.0, 2.0];
    // 90 degrees about z.
    let turn = [0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    assert_eq!(compose_3x4(&id, &shift), shift);
    assert_eq!(compose_3x4(&shift, &id), shift);
    let ts = compose_3x4(&turn, &shift);
    assert_eq!([ts[3], ts[7], ts[11]], [0.25, 0.5, 2.0]);
    assert_eq!(&ts[..3], &[0.0, -1.0, 0.0]);
}

#[test]
fn robot_state_reorders_fri_rotations() {
    let mut m = Measurement {
        est_ext_tcp_ft: [1.0, 2.0, 3.0, 30.0, 20.0, 10.0],
        ..Default::default()
    };
    m.jacobian[3 * 7] = 7.0; // FRI row RZ, column 0
    let s = robot_state(&m, 5);
    assert_eq!(s.ext_wrench, [1.0, 2.0, 3.0, 10.0, 20.0, 30.0]);
    assert_eq!(s.jacobian[5 * 7], 7.0); // teleimp row wz
    assert_eq!(s.header.origin_ns, 5);
}

#[test]
fn with_a_drive_unpowered_the_answer_mirrors_in_command_mode() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let inputs = with_targets(Some([0.2001; 7]), Some(([0.2001; 7], 700.0)));
    let engaged = remote.tick(&measurement(State::Command, [0.2; 7]), &inputs);
    assert_eq!((engaged.q, engaged.safety), ([0.2001; 7], 0));
    // Drive 4 off: KUKA's isPowerOn() is false, the command is cmdJntPos + offset.
    let mut off = measurement(State::Command, [0.3; 7]);
    off.power = 0x77;
    off.cmd_jnt_pos_fri_offset = [0.001; 7];
    let a = remote.tick(&off, &inputs);
    assert!(a.q.iter().all(|q| (q - 0.301).abs() < 1e-6), "{:?}", a.q);
    assert_eq!(a.safety, cf::MIRRORED | cf::DRIVES_OFF);
    assert_eq!(a.q_c_share, 0.0);
    // The stiffness is held at the last one sent: nothing steps when the drives return.
    assert_eq!(a.stiffness, [700.0; 7]);
    assert!(!remote.commanding(&off));
    let state = remote.state(&off, 5);
    assert_eq!(state.remote_flags, remote_flags::DRIVES_OFF);
    assert!(!state.solvers_run());
}

#[test]
fn the_answer_mirrors_when_the_robot_is_not_in_the_mode_asked_for() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let mut m = measurement(State::Command, [0.3; 7]);
    m.control = ControlMode::Position;
    let a = remote.tick(&m, &with_targets(Some([0.3001; 7]), None));
    assert_eq!(a.q, [0.3f32 as f64; 7]);
    assert_eq!(a.safety, cf::MIRRORED | cf::MODE_MISMATCH);
    // The request for joint impedance still goes to the KRL program, with the flags of
    // that mode (cmdFlags change only in monitor mode).
    assert_eq!(a.command.krl.int[0], 3);
    assert_eq!(a.command.cmd_flags, 0x31);
    assert_eq!(remote.state_flags(&m), remote_flags::MODE_MISMATCH);
    let mut counters = FriBridgeCounters::default();
    let mut c = Cycle::new(Remote::new(joint_impedance()).unwrap());
    c.answer(&m, &c.wait(&m, 0, 1).0, &mut counters);
    assert_eq!(counters.mode_mismatches, 1);
}

#[test]
fn the_remote_counts_its_own_datagrams_and_reflects_the_robots() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let mut seqs = vec![];
    for robot_seq in [700u16, 701, 705, 0xFFFF, 0] {
        let mut m = measurement(State::Monitor, [0.1; 7]);
        m.header.send_seq = robot_seq;
        let h = remote.tick(&m, &Inputs::default()).command.header;
        assert_eq!(h.refl_seq, robot_seq);
        seqs.push(h.send_seq);
    }
    assert_eq!(seqs, [1, 2, 3, 4, 5]);
}

#[test]
fn invalid_state_or_quality_is_answered_with_the_mirror() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    for (state, quality) in [
        (State::Invalid, Quality::Ok),
        (State::Monitor, Quality::Invalid),
        (State::Command, Quality::Invalid),
        (State::Off, Quality::Unacceptable),
    ] {
        let mut m = measurement(state, [0.4; 7]);
        m.quality = quality;
        let a = remote.tick(&m, &with_targets(Some([0.41; 7]), None));
        assert_eq!(a.q, [0.4f32 as f64; 7], "{state:?} {quality:?}");
        assert_eq!(a.safety, cf::MIRRORED);
        let invalid = remote.state_flags(&m) & remote_flags::INVALID != 0;
        assert_eq!(
            invalid,
            state == State::Invalid || quality == Quality::Invalid
        );
    }
}

#[test]
fn a_non_finite_optional_field_is_flagged_and_kept_out_of_robot_state() {
    let mut remote = Remote::new(joint_impedance()).unwrap();
    let mut m = measurement(State::Command, [0.2; 7]);
    m.temperature[3] = f32::NAN;
    m.jacobian[10] = f32::INFINITY;
    m.gravity[0] = f32::NAN;
    m.est_ext_tcp_ft[2] = f32::NAN;
    m.msr_cart_pos[3] = f32::NAN;
    let a = remote.tick(&m, &with_targets(Some([0.2001; 7]), None));
    assert_eq!(a.q, [0.2001; 7], "answered as any other measurement");
    let s = remote.state(&m, 1);
    use teleimp_fri::optional as o;
    let groups = o::TEMPERATURE | o::JACOBIAN | o::GRAVITY | o::EXT_TCP_FT | o::CART_POS;
    assert_eq!(s.remote_flags, groups as u64);
    assert!(s.solvers_run(), "optional fields do not stop the solvers");
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    assert!(finite(&s.jacobian) && finite(&s.gravity) && finite(&s.ext_wrench));
    assert!(finite(&s.pose) && s.pose[0] == 1.0);
    let mut counters = FriBridgeCounters::default();
    let mut c = Cycle::new(Remote::new(joint_impedance()).unwrap());
    c.answer(&m, &c.wait(&m, 0, 1).0, &mut counters);
    assert_eq!(counters.nonfinite_optional, 1);
}

#[test]
fn a_disengaged_remote_mirrors_then_ramps_to_the_solvers_without_a_step() {
    let cfg = Config {
        start: Start::Disengaged,
        joint_stiffness: teleimp_config::JointStiffness::new([1000.0; 7]).unwrap(),
        ..joint_impedance()
    };
    let mut remote = Remote::new(cfg).unwrap();
    // A robot that follows its command exactly; the solvers step 0.1 mrad per tick.
    let mut q = 0.5f64;
    let mut run = |remote: &mut Remote, ticks: usize| -> Vec<Answer> {
        (0..ticks)
            .map(|_| {
                let m = measurement(State::Command, [q as f32; 7]);
                let mirrored = remote.state(&m, 1).remote_flags & remote_flags::DISENGAGED != 0;
                let inputs = if mirrored {
                    Inputs::default() // disengaged: the solvers idle
                } else {
                    with_targets(Some([q + 1e-4; 7]), Some(([q + 1e-4; 7], 600.0)))
                };
                let a = remote.tick(&m, &inputs);
                q = a.q[0] as f32 as f64;
                a
            })
            .collect()
    };
    let held = run(&mut remote, 100);
    assert!(held.iter().all(|a| a.q[0] == 0.5f32 as f64));
    assert!(held
        .iter()
        .all(|a| a.safety == cf::MIRRORED | cf::DISENGAGED));
    assert!(held.iter().all(|a| a.stiffness == [1000.0; 7]));
    remote.request_engagement(true, Some(1.0));
    let ramp = run(&mut remote, 1200);
    let steps: Vec<f64> = ramp.windows(2).map(|w| w[1].q[0] - w[0].q[0]).collect();
    // No step larger than the solvers' own, every one forward, the last ones theirs.
    assert!(
        steps.iter().all(|&d| (-1e-7..=1e-4 + 1e-7).contains(&d)),
        "{steps:?}"
    );
    assert!((steps[steps.len() - 1] - 1e-4).abs() < 1e-6);
    assert!(steps[0] < 1e-6, "the ramp starts gently: {}", steps[0]);
    // The stiffness blends from the configured 1000 to the solvers' 600, monotonically.
    let k: Vec<f64> = ramp.iter().map(|a| a.stiffness[0]).collect();
    assert!(k.windows(2).all(|w| w[1] <= w[0] + 1e-9));
    assert_eq!((k[0] > 999.0, *k.last().unwrap()), (true, 600.0));
    assert_eq!(remote.engagement().share(), 1.0);
    // Back: disengaged again, mirroring.
    remote.request_engagement(false, Some(0.5));
    let back = run(&mut remote, 600);
    assert!(back
        .windows(2)
        .all(|w| (w[1].q[0] - w[0].q[0]).abs() <= 1e-4 + 1e-7));
    assert!(remote.engagement().disengaged());
    assert_eq!(back.last().unwrap().safety, cf::MIRRORED | cf::DISENGAGED);
    assert_eq!(back.last().unwrap().stiffness, [1000.0; 7]);
}

#[test]
fn a_non_loopback_address_needs_allow_remote() {
    let over = |bind: &str, robot: &str, allow_remote: bool| Overrides {
        config: None,
        bind: Some(bind.parse().unwrap()),
        robot: Some(robot.parse().unwrap()),
        control_mode: None,
        controller: None,
        targets: None,
        start: None,
        allow_remote,
    };
    let e = over("192.168.0.100:49938", "192.168.0.20", false)
        .remote()
        .err()
        .unwrap();
    assert_eq!(e.key, "bind");
    assert!(e.reason.contains("--allow-remote"), "{e}");
    let e = over("127.0.0.1:49938", "192.168.0.20", false)
        .remote()
        .err()
        .unwrap();
    assert_eq!(e.key, "robot");
    assert!(over("192.168.0.100:49938", "192.168.0.20", true)
        .remote()
        .is_ok());
    assert!(over("127.0.0.1:49938", "127.0.0.1", false).remote().is_ok());
}
