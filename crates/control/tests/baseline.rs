//! The Cartesian baseline realises K_h at the flange: on the simulated robot in joint
//! impedance with zero joint stiffness, a known force displaces the flange by K_h^-1 F.

use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use teleimp_control::baseline::cartesian_stiffness_torque;
use teleimp_control::V7;
use teleimp_robot_model::{lwr4plus, LwrData};
use teleimp_sim::{Control, Nothing, RobotSim, SimConfig};

#[test]
fn a_known_force_gives_the_displacement_of_k_h() {
    let model = lwr4plus();
    let q0 = V7::from([0.57, -0.62, -0.87, 1.45, 0.48, -1.29, -0.34]);
    let mut sim = RobotSim::new(lwr4plus(), SimConfig::default(), q0);
    let x_d = sim.flange();
    let r = Rotation3::from_euler_angles(0.3, -0.4, 0.7);
    let mut k_h = Matrix6::identity() * 20.0;
    k_h.fixed_view_mut::<3, 3>(0, 0).copy_from(
        &(r.matrix()
            * Matrix3::from_diagonal(&Vector3::new(900.0, 500.0, 1400.0))
            * r.matrix().transpose()),
    );
    let force = Vector3::new(6.0, -4.0, 8.0);
    sim.applied_wrench = Vector6::new(force.x, force.y, force.z, 0.0, 0.0, 0.0);
    let mut data = LwrData::default();
    for _ in 0..5000 {
        // Computed once per 1 ms cycle from the measured state, as over FRI.
        let tau_add =
            cartesian_stiffness_torque(&model, &mut data, &sim.q, &sim.qd, &x_d, &k_h, 0.7);
        let control = Control::JointImpedance {
            q_d: sim.q,
            stiffness: V7::zeros(),
            damping: V7::zeros(),
            tau_add,
        };
        sim.step(0.001, &control, &Nothing);
    }
    // Statics: K_h e = F for the full wrench (no torque applied).
    let mut f = Vector6::zeros();
    f.fixed_rows_mut::<3>(0).copy_from(&force);
    let expected = k_h.try_inverse().unwrap() * f;
    let e = teleimp_robot_model::pose_error(&sim.flange(), &x_d);
    for i in 0..3 {
        println!(
            "axis {i}: displacement {:.6} m, K_h^-1 F {:.6} m",
            e[i], expected[i]
        );
        assert!((e[i] - expected[i]).abs() < 0.02 * expected.fixed_rows::<3>(0).norm());
    }
}
