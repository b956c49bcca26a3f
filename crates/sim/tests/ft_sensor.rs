//! The simulated wrist F/T sensor: frame and sign of its reading (against hand-computed
//! rotations and against the peg-in-hole contact), and the statistics of its bias and noise.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use teleimp_sim::ft_sensor::{FtSensor, FtSensorConfig};
use teleimp_sim::{Environment, PegInHole, Scenario};

fn close(a: &[f64; 6], b: &[f64; 6], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn the_reading_is_the_wrench_in_the_flange_frame() {
    // Flange turned 90 degrees about the base z axis: its x axis is the base y axis.
    let flange = Isometry3::from_parts(
        Translation3::new(0.3, -0.2, 0.5),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    let f_ext = Vector6::new(1.0, 0.0, 0.0, 0.0, 2.0, 3.0);
    // Base x is flange -y; base y is flange x; z stays.
    let expected = [0.0, -1.0, 0.0, 2.0, 0.0, 3.0];
    assert!(close(&FtSensor::ideal(&flange, &f_ext), &expected, 1e-12));
    // Translation does not matter (the wrench is already about the flange origin).
    let moved = Isometry3::from_parts(Translation3::new(5.0, 5.0, 5.0), flange.rotation);
    assert!(close(&FtSensor::ideal(&moved, &f_ext), &expected, 1e-12));
}

#[test]
fn a_peg_pressed_on_the_table_reads_minus_z_towards_the_flange() {
    let scenario: Scenario = toml::from_str(teleimp_sim::PEG_IN_HOLE_TOML).unwrap();
    let env = PegInHole::new(scenario);
    let top = env.hole_top();
    let depth = 0.001;
    // Flange pointing down (z along base -z), tip beside the hole, 1 mm into the table.
    let tip = Vector3::new(top.x + 3.0 * scenario.hole.radius, top.y, top.z - depth);
    let flange = Isometry3::from_parts(
        Translation3::from(tip + Vector3::z() * scenario.peg.length),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let f_ext = env.wrench(&flange, &Vector6::zeros());
    let f_n = scenario.contact.stiffness * depth;
    assert!((f_ext[2] - f_n).abs() < 1e-9, "table pushes up: {f_ext:?}");
    let reading = FtSensor::ideal(&flange, &f_ext);
    assert!(
        close(&reading, &[0.0, 0.0, -f_n, 0.0, 0.0, 0.0], 1e-9),
        "{reading:?}"
    );
}

#[test]
fn bias_and_noise_have_the_configured_statistics() {
    let config = FtSensorConfig {
        bias_force: [1.0, -2.0, 3.0],
        bias_torque: [0.1, -0.2, 0.3],
        noise_force: 0.05,
        noise_torque: 0.002,
        seed: 42,
        ..Default::default()
    };
    let mut s = FtSensor::new(config);
    let n = 20_000;
    let mut sum = [0.0; 6];
    let mut sq = [0.0; 6];
    for _ in 0..n {
        let r = s.read(&Isometry3::identity(), &Vector6::zeros());
        for i in 0..6 {
            sum[i] += r[i];
            sq[i] += r[i] * r[i];
        }
    }
    for i in 0..6 {
        let sigma = if i < 3 { 0.05 } else { 0.002 };
        let mean = sum[i] / n as f64;
        let std = (sq[i] / n as f64 - mean * mean).sqrt();
        assert!(
            (mean - config.bias()[i]).abs() < 5.0 * sigma / (n as f64).sqrt(),
            "axis {i}: mean {mean}"
        );
        assert!((std / sigma - 1.0).abs() < 0.05, "axis {i}: std {std}");
    }
}

#[test]
fn the_noise_is_reproducible_from_its_seed() {
    let read = |seed| {
        let mut s = FtSensor::new(FtSensorConfig {
            seed,
            ..Default::default()
        });
        (0..10)
            .map(|_| s.read(&Isometry3::identity(), &Vector6::zeros()))
            .collect::<Vec<_>>()
    };
    assert_eq!(read(7), read(7));
    assert_ne!(read(7), read(8));
}
