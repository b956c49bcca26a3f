//! Cost of the rigid-body algorithms (teleimp-robot-model) on the shipped LWR 4+ with the
//! default payload, at one non-singular configuration.
//!
//! The controllers need, every 1 ms tick, forward kinematics, tau_g, the flange Jacobian
//! and H = d tau_g/dq ("fk + tau_g + J + H" below): that should take well under 5 us.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::SVector;
use std::hint::black_box;
use teleimp_robot_model::*;

const Q: [f64; LWR_DOF] = [0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0];

fn algorithms(c: &mut Criterion) {
    let model = lwr4plus();
    let q = SVector::<f64, LWR_DOF>::from(Q);
    let tip = model.tip;
    // A Data for the benchmarks that only read one.
    let mut filled = LwrData::default();
    forward_kinematics(&model, &mut filled, &q);
    let flange = frame_pose(&model, &filled, tip).translation.vector;
    let j = frame_jacobian(&model, &filled, tip);
    let link = model.frames[tip].parent.expect("the flange moves");
    // W^-1 = M^-1's diagonal approximation, as a minimum-effort weighting would use.
    let m = crba(&model, &filled);
    let w_inv = SVector::<f64, LWR_DOF>::from_fn(|i, _| 1.0 / m[(i, i)]);

    let mut g = c.benchmark_group("robot_model");
    let mut data = LwrData::default();
    g.bench_function("forward_kinematics", |b| {
        b.iter(|| {
            forward_kinematics(black_box(&model), &mut data, black_box(&q));
            black_box(&data);
        })
    });
    g.bench_function("forward_kinematics + frame_jacobian", |b| {
        b.iter(|| {
            forward_kinematics(black_box(&model), &mut data, black_box(&q));
            black_box(frame_jacobian(&model, &data, black_box(tip)))
        })
    });
    g.bench_function("gravity_torque (after fk)", |b| {
        b.iter(|| gravity_torque(black_box(&model), black_box(&filled)))
    });
    g.bench_function("gravity_derivative", |b| {
        b.iter(|| gravity_derivative(black_box(&model), black_box(&filled)))
    });
    g.bench_function("crba", |b| {
        b.iter(|| crba(black_box(&model), black_box(&filled)))
    });
    g.bench_function("fk + tau_g + J + H", |b| {
        b.iter(|| {
            forward_kinematics(black_box(&model), &mut data, black_box(&q));
            let tau_g = gravity_torque(&model, &data);
            let j = frame_jacobian(&model, &data, black_box(tip));
            let h = gravity_derivative(&model, &data);
            black_box((tau_g, j, h))
        })
    });
    g.bench_function("jacobian_derivatives (flange)", |b| {
        b.iter(|| jacobian_derivatives(black_box(&filled), black_box(link), black_box(&flange)))
    });
    g.bench_function("weighted_pseudo_inverse", |b| {
        b.iter(|| weighted_pseudo_inverse(black_box(&j), black_box(&w_inv)))
    });
    g.finish();
}

criterion_group!(benches, algorithms);
criterion_main!(benches);
