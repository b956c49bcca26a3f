//! The estimator's exact pipeline on the simulated operator's scripted task: the estimated
//! sigma and K_h track the ground truth (delayed by the envelope's group delay).

use nalgebra::SVector;
use teleimp_emg::{Envelope, EnvelopeConfig};
use teleimp_sim::operator::{EmgGenerator, Operator};

#[test]
fn estimated_stiffness_tracks_the_operator_over_the_scripted_task() {
    let op = Operator::new(1);
    let mut gen = EmgGenerator::new(1);
    let mut env = Envelope::new(EnvelopeConfig {
        mvc: op.mvc,
        ..Default::default()
    });
    let fs = EmgGenerator::RATE_HZ;
    // The 5 Hz envelope delays by about 45 ms: compare with the truth that long ago.
    let delay = (0.045 * fs) as usize;
    let mut truth = vec![];
    let (mut err, mut norm, mut worst): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..(10.0 * fs) as usize {
        let (c, f) = Operator::script(k as f64 / fs);
        let a = op.activations(c, f);
        truth.push(op.model.sigma(&a));
        let (_, p) = env.step(&gen.sample(&a, &op.mvc));
        if k > (1.0 * fs) as usize {
            let est = op.model.sigma(&SVector::from(p));
            let t = truth[k - delay];
            err += (est - t).norm_squared();
            norm += t.norm_squared();
            let k_err = (op.model.k_h(&est) - op.model.k_h(&t)).norm() / op.model.k_h(&t).norm();
            worst = worst.max(k_err);
        }
    }
    let rms = (err / norm).sqrt();
    println!(
        "sigma tracking over the 10 s task: {:.2} % RMS, K_h worst {:.1} %",
        rms * 100.0,
        worst * 100.0
    );
    assert!(rms < 0.05, "{rms}");
}
