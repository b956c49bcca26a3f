//! emg-acquisition and stiffness-estimator as real processes: EMG at 2 kHz, every sample
//! processed in order, estimates at 1 kHz carrying the EMG sample's origin_ns.

mod common;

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
            "[[process]]\nname = \"emg-acquisition\"\nbinary = \"{}\"\n\n[[process]]\nname = \"stiffness-estimator\"\nbinary = \"{}\"\nargs = [\"--instance\", \"7\"]\n",
            env!("CARGO_BIN_EXE_emg-acquisition"),
            env!("CARGO_BIN_EXE_stiffness-estimator")
        ),
    )
    .unwrap();
    let mut sup = Supervisor::start(&graph, &prefix);
    let mut obs = Observer::new(&prefix);
    obs.wait_for("stiffness-estimator", Duration::from_secs(10), |h| {
        h.counters[1] > 100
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
        "2 s: {n_emg} EMG samples, {n_est} estimates ({matched} with a known EMG origin), estimator rate {:.0} Hz, gaps {}, acquisition late {}",
        h.rate_hz, h.counters[2], a.counters[1]
    );
    assert!(n_emg >= 3800, "{n_emg}");
    assert!(
        n_est >= 1900 && n_est * 2 <= n_emg + 4,
        "{n_est} estimates for {n_emg} samples"
    );
    assert!(matched as f64 >= 0.99 * n_est as f64);
    assert_eq!(spd, n_est, "an estimate was not SPD or not from instance 7");
    assert_eq!(h.counters[2], 0, "the estimator skipped EMG samples");
    drop((emg, est, ctx, obs));
    assert!(teleimp(&prefix, &["down"]).status.success());
    assert!(sup
        .guard
        .stop(Duration::from_secs(10))
        .is_some_and(|s| s.success()));
}
