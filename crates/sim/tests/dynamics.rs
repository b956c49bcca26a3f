//! The acceptance checks of the simulated robot: energy conservation without control and
//! gravity, posture holding in joint impedance, the static displacement of Cartesian
//! impedance, and the peg-in-hole contact.

use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3, Vector6};
use teleimp_config::Validate;
use teleimp_robot_model::{
    forward_kinematics, frame_pose, inverse_kinematics, lwr4plus, LwrData, Payload,
};
use teleimp_sim::*;

type V7 = SVector<f64, 7>;
const DT: f64 = 0.001;
/// A non-singular posture in the middle of the workspace.
const Q0: [f64; 7] = [0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0];

fn sim(model: teleimp_robot_model::LwrModel, q: V7) -> RobotSim {
    RobotSim::new(model, SimConfig::default(), q)
}

#[test]
fn kinetic_energy_is_conserved_without_gravity_damping_or_control() {
    let mut model = lwr4plus();
    model.gravity = Vector3::zeros();
    let mut s = sim(model, V7::from(Q0));
    s.qd = V7::from([0.08, -0.06, 0.1, 0.07, -0.12, 0.09, 0.15]);
    let e0 = s.kinetic_energy();
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        s.step(DT, &Control::Off, &Nothing);
        assert_eq!(
            s.report().stops,
            0,
            "a joint reached its stop at t = {}",
            s.t
        );
        worst = worst.max(((s.kinetic_energy() - e0) / e0).abs());
    }
    println!("kinetic energy {e0:.6} J, worst relative drift over 10 s: {worst:.2e}");
    assert!((s.t - 10.0).abs() < 1e-9);
    assert!(worst < 1e-3);
    // The robot really moved: the check is not about a robot at rest.
    assert!((s.q - V7::from(Q0)).amax() > 0.3);
}

#[test]
fn energy_with_gravity_is_conserved_too() {
    // Total mechanical energy, gravity on, motors off: a second independent check of RNEA's
    // gravity and CRBA's inertia against each other.
    let mut s = sim(lwr4plus(), V7::from(Q0));
    let e0 = s.kinetic_energy() + s.potential_energy();
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        s.step(DT, &Control::Off, &Nothing);
        if s.report().stops != 0 {
            break;
        }
        worst = worst.max((s.kinetic_energy() + s.potential_energy() - e0).abs());
    }
    assert!(s.kinetic_energy() > 1.0, "the arm should be falling");
    assert!(worst < 1e-3 * s.kinetic_energy(), "energy drift {worst} J");
}

#[test]
fn joint_impedance_with_gravity_compensation_holds_a_posture() {
    let q_d = V7::from(Q0);
    let mut s = sim(lwr4plus(), q_d + V7::repeat(0.02));
    let control = Control::JointImpedance {
        q_d,
        stiffness: V7::from([800.0, 800.0, 500.0, 500.0, 300.0, 100.0, 50.0]),
        damping: V7::repeat(0.7),
        tau_add: V7::zeros(),
    };
    let mut worst: f64 = 0.0;
    for k in 0..5000 {
        s.step(DT, &control, &Nothing);
        if k >= 2000 {
            worst = worst.max((s.q - q_d).amax());
        }
    }
    println!("joint impedance: worst posture error over 2..5 s: {worst:.2e} rad");
    assert!(worst < 1e-4);
}

#[test]
fn position_mode_follows_its_target() {
    let mut s = sim(lwr4plus(), V7::from(Q0));
    let q_d = V7::from(Q0) + V7::from([0.1, -0.1, 0.05, 0.1, -0.2, 0.1, 0.3]);
    for _ in 0..1000 {
        s.step(DT, &Control::Position { q_d }, &Nothing);
    }
    assert!((s.q - q_d).amax() < 1e-4, "{}", (s.q - q_d).amax());
}

#[test]
fn cartesian_impedance_gives_the_commanded_static_stiffness() {
    let mut s = sim(lwr4plus(), V7::from(Q0));
    let x_d = s.flange();
    let stiffness = Vector6::new(2000.0, 1500.0, 1000.0, 150.0, 150.0, 150.0);
    let force = Vector3::new(10.0, -8.0, 12.0);
    s.applied_wrench = Vector6::new(force.x, force.y, force.z, 0.0, 0.0, 0.0);
    let control = Control::CartesianImpedance {
        x_d,
        stiffness,
        damping: Vector6::repeat(0.7),
        f_add: Vector6::zeros(),
    };
    for _ in 0..4000 {
        s.step(DT, &control, &Nothing);
    }
    let dx = s.flange().translation.vector - x_d.translation.vector;
    for axis in 0..3 {
        let expected = force[axis] / stiffness[axis];
        let err = (dx[axis] - expected).abs() / expected.abs();
        println!(
            "axis {axis}: displacement {:.6} m, F/K {:.6} m, error {:.3} %",
            dx[axis],
            expected,
            err * 100.0
        );
        assert!(err < 0.02);
    }
    assert!((s.jacobian() * s.qd).norm() < 1e-4, "not at rest");
}

/// A posture with the flange pointing down and the peg tip at `tip` (world).
fn peg_posture(env: &PegInHole, tip: Vector3<f64>) -> (V7, Isometry3<f64>) {
    let model = lwr4plus();
    // Flange z down, reached in the arm's vertical plane (q1 = q3 = q5 = q7 = 0).
    let down = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
    let flange = Isometry3::from_parts(
        Translation3::from(tip + Vector3::z() * env.scenario.peg.length),
        down,
    );
    let mut d = LwrData::default();
    let q = inverse_kinematics(
        &model,
        &mut d,
        &V7::from([0.0, -0.5, 0.0, 1.5, 0.0, -1.1, 0.0]),
        model.tip,
        &flange,
        200,
    )
    .expect("IK for the peg posture");
    forward_kinematics(&model, &mut d, &q);
    assert!(
        (frame_pose(&model, &d, model.tip).translation.vector - flange.translation.vector).norm()
            < 1e-9
    );
    let margin = (model.upper_limits() - q.abs()).min();
    assert!(margin > 0.2, "peg posture {q:?} is near a joint limit");
    (q, flange)
}

fn scenario() -> PegInHole {
    let s: Scenario = toml::from_str(PEG_IN_HOLE_TOML).unwrap();
    s.validate().unwrap();
    PegInHole::new(s)
}

fn cartesian(x_d: Isometry3<f64>, k_lin: f64) -> Control {
    Control::CartesianImpedance {
        x_d,
        stiffness: Vector6::new(k_lin, k_lin, k_lin, 150.0, 150.0, 150.0),
        damping: Vector6::repeat(0.9),
        f_add: Vector6::zeros(),
    }
}

#[test]
fn pressing_on_the_bottom_gives_stiffness_times_penetration() {
    let env = scenario();
    let top = env.hole_top();
    // Peg inserted, tip 5 mm above the bottom; then pushed 10 mm below it.
    let (q, flange) = peg_posture(
        &env,
        Vector3::new(top.x, top.y, env.hole_bottom_z() + 0.005),
    );
    let mut s = sim(lwr4plus(), q);
    let target = flange * Translation3::new(0.0, 0.0, 0.015); // flange z points down
    for _ in 0..4000 {
        s.step(DT, &cartesian(target, 1000.0), &env);
    }
    let tip = env.tip(&s.flange());
    let penetration = env.hole_bottom_z() - tip.z;
    let f = s.report().f_ext;
    let expected = env.scenario.contact.stiffness * penetration;
    println!(
        "bottom: penetration {:.3} mm, F_z {:.4} N, k*delta {:.4} N",
        penetration * 1e3,
        f.z,
        expected
    );
    assert!(penetration > 0.0005);
    assert!((f.z - expected).abs() < 0.02 * expected);
    // What remains sideways is the bottom's regularised friction, not a wall.
    assert!(
        f.x.abs() < 0.01 * f.z && f.y.abs() < 0.01 * f.z,
        "the peg touched a wall: {f}"
    );
}

#[test]
fn an_inserted_peg_moved_sideways_meets_the_wall() {
    let env = scenario();
    let top = env.hole_top();
    let (q, flange) = peg_posture(&env, Vector3::new(top.x, top.y, env.hole_bottom_z() + 0.02));
    let mut s = sim(lwr4plus(), q);
    let target = Translation3::new(0.01, 0.0, 0.0) * flange; // 1 cm in +x, world frame
    for _ in 0..4000 {
        s.step(DT, &cartesian(target, 1000.0), &env);
    }
    let tip = env.tip(&s.flange());
    let moved = tip.x - top.x;
    let f = s.report().f_ext;
    println!(
        "wall: tip moved {:.3} mm towards a wall {:.3} mm away, F_x {:.3} N",
        moved * 1e3,
        env.scenario.hole.clearance * 1e3,
        f.x
    );
    // The tip went as far as the clearance plus what the wall springs gave way.
    let k = env.scenario.contact.stiffness;
    assert!(moved > env.scenario.hole.clearance, "tip moved {moved} m");
    assert!(
        moved < env.scenario.hole.clearance + f.x.abs() / k + 1e-5,
        "tip moved {moved} m"
    );
    assert!(f.x < -1.0, "no wall force: {f}");
    // Without the hole the same command would have moved it the full centimetre.
    let mut free = sim(lwr4plus(), q);
    for _ in 0..4000 {
        free.step(DT, &cartesian(target, 1000.0), &Nothing);
    }
    assert!((env.tip(&free.flange()).x - top.x - 0.01).abs() < 1e-4);
}

#[test]
fn payload_changes_gravity_compensation_consistently() {
    // The robot compensates its own model: with the payload in the model, it holds.
    let mut model = lwr4plus();
    model.set_payload(Payload {
        mass: 2.0,
        com: Vector3::new(0.0, 0.0, 0.1),
    });
    let mut s = sim(model, V7::from(Q0));
    for _ in 0..1000 {
        s.step(DT, &Control::Position { q_d: V7::from(Q0) }, &Nothing);
    }
    assert!((s.q - V7::from(Q0)).amax() < 1e-9);
}

#[test]
fn joint_stops_hold_a_falling_arm_and_torques_stay_limited() {
    // Motors off, gravity on: the arm falls until its joints rest in their stops.
    let model = lwr4plus();
    let upper = model.upper_limits();
    let lower = model.lower_limits();
    let mut s = sim(model, V7::from(Q0));
    let mut stopped = 0u8;
    for _ in 0..3000 {
        s.step(DT, &Control::Off, &Nothing);
        stopped |= s.report().stops;
        for i in 0..7 {
            // A stiff stop: a few degrees of overshoot at most.
            assert!(
                s.q[i] < upper[i] + 0.1 && s.q[i] > lower[i] - 0.1,
                "joint {i} went through its stop: {}",
                s.q[i]
            );
        }
    }
    assert_ne!(stopped, 0, "no joint reached a stop");
    // A far position target: the servo saturates at the torque limits.
    let mut s = sim(lwr4plus(), V7::from(Q0));
    let far = V7::from(Q0) + V7::repeat(1.0);
    let effort = s.model.effort_limits();
    let mut limited = 0u8;
    for _ in 0..50 {
        s.step(DT, &Control::Position { q_d: far }, &Nothing);
        let r = s.report();
        limited |= r.torque_limited;
        assert!((0..7).all(|i| r.tau_motor[i].abs() <= effort[i] + 1e-9));
    }
    assert_ne!(limited, 0, "no torque limit was reached");
}
