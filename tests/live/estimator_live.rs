//! emg-acquisition and stiffness-estimator as real processes: EMG at 2 kHz, every sample
//! processed in order, estimates at 1 kHz carrying the EMG sample's origin_ns.

use crate::common;

use std::collections::HashSet;
use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::{EMG, STIFFNESS};
use ipc_types::{EmgSample, StiffnessEstimate};
use teleimp_runtime::{Context, Subscriber};

#[test]
fn the_estimator_runs_at_1_khz_on_every_emg_sample() {
    let prefix = unique_prefix("est");
    let tmp = TempDir::new(&prefix);
    let graph = tmp.0.join("graph.toml");
    std::fs::write(
        &graph,
        format!(
            "[[process]]\nname = \"emg-acquisition\"\nbinary = \"{}\"\n\n[[process]]\nname = \
             \"stiffness-estimator\"\nbinary = \"{}\"\nargs = [\"--instance\", \"7\"]\n",
            env!("CARGO_BIN_EXE_emg-acquisition"),
            env!("CARGO_BIN_EXE_stiffness-estimator")
        ),
    )
    .unwrap();
    let mut sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    obs.wait_for("stiffness-estimator", Duration::from_secs(10), |h| {
        h.counters_as::<ipc_types::EstimatorCounters>().estimates > 100
    });
    let ctx = Context::without_signal_handler(&format!("test-est-{}", std::process::id()), &prefix)
        .unwrap();
    let emg: Subscriber<EmgSample> = ctx.subscriber(&EMG).unwrap();
    let est: Subscriber<StiffnessEstimate> = ctx.subscriber(&STIFFNESS).unwrap();
    let mut stamps = HashSet::new();
    let (mut n_emg, mut n_est, mut matched, mut spd) = (0u64, 0u64, 0u64, 0u64);
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(20));
        emg.receive_all(|s| {
            n_emg += 1;
            stamps.insert(s.header.origin_ns);
        })
        .unwrap();
        est.receive_all(|e| {
            n_est += 1;
            matched += stamps.contains(&e.header.origin_ns) as u64;
            let k = nalgebra::Matrix6::from_row_slice(&e.k_h);
            spd += (e.instance == 7 && k.cholesky().is_some()) as u64;
        })
        .unwrap();
    }
    let h = obs.fresh("stiffness-estimator");
    let a = obs.fresh("emg-acquisition");
    println!(
        "2 s: {n_emg} EMG samples, {n_est} estimates ({matched} with a known EMG origin), \
         estimator rate {:.0} Hz, gaps {}, acquisition late {}",
        h.rate_hz,
        h.counters_as::<ipc_types::EstimatorCounters>().gaps,
        a.counters_as::<ipc_types::AcquisitionCounters>().late
    );
    assert!(n_emg >= 3800, "{n_emg}");
    assert!(
        n_est >= 1900 && n_est * 2 <= n_emg + 4,
        "{n_est} estimates for {n_emg} samples"
    );
    assert!(matched as f64 >= 0.99 * n_est as f64);
    assert_eq!(spd, n_est, "an estimate was not SPD or not from instance 7");
    assert_eq!(
        h.counters_as::<ipc_types::EstimatorCounters>().gaps,
        0,
        "the estimator skipped EMG samples"
    );
    drop((emg, est, ctx, obs));
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}

/// The live estimate follows the simulated operator's true stiffness through the scripted
/// task: emg-acquisition and the estimator started 3.5 s into the script (through the
/// graph epoch, as the supervisor gives it), so the 3 s observed hold the insertion and the
/// push, where the stiffness changes most. The truth for an estimate is the operator's
/// sigma at its EMG sample's script time, less the envelope's group delay (45 ms).
#[test]
fn the_live_estimate_tracks_the_operators_true_stiffness() {
    use std::process::{Command, Stdio};
    use teleimp_sim::operator::Operator;
    let prefix = unique_prefix("esttrk");
    let epoch = ipc_types::monotonic_ns() - 3_500_000_000;
    let ctx = Context::without_signal_handler(&format!("test-trk-{}", std::process::id()), &prefix)
        .unwrap();
    let est: Subscriber<StiffnessEstimate> = ctx.subscriber(&STIFFNESS).unwrap();
    let spawn = |binary: &str, name: &str| Guard {
        child: Command::new(binary)
            .env(ipc_types::services::PREFIX_ENV, &prefix)
            .env(teleimp_runtime::clock::EPOCH_ENV, epoch.to_string())
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
        name: name.into(),
    };
    let mut acq = spawn(env!("CARGO_BIN_EXE_emg-acquisition"), "emg-acquisition");
    let mut estimator = spawn(
        env!("CARGO_BIN_EXE_stiffness-estimator"),
        "stiffness-estimator",
    );
    let mut estimates = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20)
        && estimates
            .last()
            .is_none_or(|e: &StiffnessEstimate| e.header.origin_ns < epoch + 6_500_000_000)
    {
        std::thread::sleep(Duration::from_millis(20));
        est.receive_all(|e| estimates.push(*e)).unwrap();
    }
    assert!(estimator.stop(Duration::from_secs(5)).is_some());
    assert!(acq.stop(Duration::from_secs(5)).is_some());
    let operator = Operator::new(1);
    let delay_s = 0.045;
    let (mut e_sigma, mut n_sigma, mut e_k, mut n_k, mut used) = (0.0, 0.0, 0.0, 0.0, 0);
    for e in &estimates {
        // The EMG sample k is published just after its due time epoch + k / 2 kHz.
        let k = ((e.header.origin_ns - epoch) as f64 * 2000e-9).floor();
        let t = k / 2000.0 - delay_s;
        if t < 4.0 {
            // Before 4 s of script: the estimator's first 0.5 s and the quiet reach.
            continue;
        }
        let (c, f) = Operator::script(t);
        let sigma = operator.model.sigma(&operator.activations(c, f));
        let k_true = operator.model.k_h(&sigma);
        e_sigma += (nalgebra::Vector3::from(e.sigma) - sigma).norm_squared();
        n_sigma += sigma.norm_squared();
        e_k += (nalgebra::Matrix6::from_row_slice(&e.k_h) - k_true).norm_squared();
        n_k += k_true.norm_squared();
        used += 1;
    }
    let (rms_sigma, rms_k) = ((e_sigma / n_sigma).sqrt(), (e_k / n_k).sqrt());
    println!(
        "live estimate vs truth over {used} estimates (script 4.0-6.5 s): sigma {:.2} % RMS, \
         K_h {:.2} % RMS",
        rms_sigma * 100.0,
        rms_k * 100.0
    );
    assert!(used > 1500, "{used} estimates compared");
    // The estimator's pipeline in process over the same window of the script gives 5.9 %
    // (the push's fast changes against the 5 Hz envelope; 3.4 % over the whole task, see
    // crates/sim/tests/operator.rs): the live process must do as well, with a margin for
    // the noise of another stretch of EMG.
    assert!(rms_sigma < 0.08, "sigma {rms_sigma}");
    assert!(rms_k < 0.08, "K_h {rms_k}");
    drop((est, ctx));
    teleimp_runtime::release_domain(&teleimp_runtime::iceoryx_config(&prefix).unwrap()).unwrap();
    assert!(leftover_iceoryx_files(&prefix).is_empty());
}
