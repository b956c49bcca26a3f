//! The estimator's per-sample work: one 8-channel EMG sample through the filter chain, then
//! sigma and K_h (eq. 1-2). Target: under 2 us.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use std::hint::black_box;
use teleimp_emg::{null_space_projector, Envelope, EnvelopeConfig, StiffnessModel, N_EMG};

fn bench(c: &mut Criterion) {
    let t_f = SMatrix::<f64, 3, N_EMG>::from_fn(|r, c| ((r * 8 + c) as f64 * 0.7).sin() * 30.0);
    let model = StiffnessModel {
        q: null_space_projector(&t_f),
        t_f,
        m_sigma: SMatrix::from_fn(|r, c| ((r * 5 + c) as f64).cos() * 200.0),
        sigma_0: Vector3::new(300.0, 250.0, 400.0),
        v: Matrix3::identity(),
        sigma_min: 1.0,
        k_rot: 20.0,
    };
    let mut env = Envelope::new(EnvelopeConfig::default());
    let mut k = 0u64;
    c.bench_function("estimator per 8-channel sample", |b| {
        b.iter(|| {
            k += 1;
            let raw = [((k % 97) as f64 * 0.01).sin(); N_EMG];
            let (_, p) = env.step(black_box(&raw));
            let sigma = model.sigma(&SVector::from(p));
            black_box(model.k_h(&sigma))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
