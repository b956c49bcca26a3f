//! One 1 ms step of the simulated LWR 4+ (4 RK4 substeps) in each control mode, free and
//! in contact with the peg-in-hole scenario: the cost robot-sim pays every FRI cycle.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{SVector, Vector6};
use std::hint::black_box;
use teleimp_robot_model::lwr4plus;
use teleimp_sim::{Control, Nothing, PegInHole, RobotSim, Scenario, SimConfig, PEG_IN_HOLE_TOML};

const Q0: [f64; 7] = [0.0, -0.4806, 0.0, 1.4496, 0.0, -1.2113, 0.0];

fn bench(c: &mut Criterion) {
    let q0 = SVector::<f64, 7>::from(Q0);
    let mut sim = RobotSim::new(lwr4plus(), SimConfig::default(), q0);
    let x_d = sim.flange();
    let modes = [
        ("position", Control::Position { q_d: q0 }),
        (
            "joint_impedance",
            Control::JointImpedance {
                q_d: q0,
                stiffness: SVector::repeat(1000.0),
                damping: SVector::repeat(0.7),
                tau_add: SVector::zeros(),
            },
        ),
        (
            "cartesian_impedance",
            Control::CartesianImpedance {
                x_d,
                stiffness: Vector6::new(2000.0, 2000.0, 2000.0, 200.0, 200.0, 200.0),
                damping: Vector6::repeat(0.7),
                f_add: Vector6::zeros(),
            },
        ),
    ];
    for (name, control) in modes {
        c.bench_function(&format!("sim step 1 ms, {name}, free space"), |b| {
            b.iter(|| sim.step(black_box(0.001), &control, &Nothing))
        });
    }
    let scenario: Scenario = toml::from_str(PEG_IN_HOLE_TOML).unwrap();
    let env = PegInHole::new(scenario);
    let control = modes[2].1;
    c.bench_function("sim step 1 ms, cartesian_impedance, peg-in-hole", |b| {
        b.iter(|| sim.step(black_box(0.001), &control, &env))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
