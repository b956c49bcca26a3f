//! stiffness-estimator: every EMG sample, in order, through the envelope chain and the
//! stiffness model (eq. 1-2); a StiffnessEstimate at 1 kHz (every second EMG sample) with
//! that sample's origin_ns and this instance's id.
//!
//! The model: the operator file of `--calibration` (configs/operator/NAME.toml, written by
//! `teleimp calibrate`), checked completely before the process joins the graph; without
//! one, the simulated operator's true parameters for `--operator-seed` (the same seed as
//! emg-acquisition's). It prints which. A new instance warms its filters from the EMG
//! service's one-second history.
//!
//! Hot-swap (teleimp_runtime::handover): the estimate that ends on EMG sample n (n odd) has
//! seq n / 2, so every instance numbers the same input the same way. An instance publishes on
//! estimator/stiffness only the seqs of its window (all of them, or none with --standby);
//! the others go to estimator/standby, where the supervisor compares a candidate with the
//! running instance. The supervisor moves the windows (estimator/control) so that the old
//! instance ends at a seq S and the new one starts at S + 1.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use ipc_types::services::{EMG, ESTIMATOR_CONTROL, STIFFNESS, STIFFNESS_STANDBY};
use ipc_types::{
    monotonic_ns, process_state, EmgSample, EstimatorCommand, EstimatorCounters, StiffnessEstimate,
};
use nalgebra::SVector;
use teleimp_emg::{Envelope, OperatorFile};
use teleimp_runtime::handover::{self, Arrival, Window};
use teleimp_runtime::{config, try_run_waitset, ProcessArgs};

/// stiffness-estimator: the operator's endpoint stiffness K_h from 8 EMG channels.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Operator file (configs/operator/NAME.toml) whose model and MVC are used.
    #[arg(long, visible_alias = "config", value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Without --calibration: seed of the simulated operator whose true parameters are the
    /// model.
    #[arg(long, default_value_t = 1, conflicts_with = "calibration")]
    operator_seed: u64,
    /// Start in standby: compute every estimate but publish them on estimator/standby
    /// until the supervisor hands estimator/stiffness over (a hot-swap candidate).
    #[arg(long)]
    standby: bool,
}

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("stiffness-estimator", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    // The model first: a bad operator file stops the process before it joins the graph.
    let file = match &args.calibration {
        Some(path) => {
            let file: OperatorFile = config::load(path)?;
            file.validate()
                .map_err(|(key, reason)| config::invalid(path, key, reason))?;
            if file.rate_hz != EMG.rate_hz as f64 {
                return Err(config::invalid(
                    path,
                    "rate_hz",
                    format!(
                        "{} Hz, but {} carries EMG at {} Hz",
                        file.rate_hz, EMG.name, EMG.rate_hz
                    ),
                )
                .into());
            }
            Some((path.as_path(), file))
        }
        None => None,
    };
    let (model, envelope_config, which) = teleimp_sim::operator::estimator_model(
        file.as_ref().map(|(path, f)| (*path, f)),
        args.operator_seed,
        EMG.rate_hz as f64,
    );
    let (ctx, mut heartbeat) = args.common.start("stiffness-estimator")?;
    let instance = args.common.instance;
    let emg = ctx.subscriber::<EmgSample>(&EMG)?;
    let control = ctx.subscriber::<EstimatorCommand>(&ESTIMATOR_CONTROL)?;
    let estimates = ctx.publisher::<StiffnessEstimate>(&STIFFNESS)?;
    let standby = ctx.publisher::<StiffnessEstimate>(&STIFFNESS_STANDBY)?;
    let waitset = ctx.waitset()?;
    let _guard = waitset
        .attach_notification(&emg)
        .map_err(|e| format!("cannot attach sensors/emg to the WaitSet: {e:?}"))?;
    let _control_guard = waitset
        .attach_notification(&control)
        .map_err(|e| format!("cannot attach estimator/control to the WaitSet: {e:?}"))?;
    let _tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| format!("cannot attach an interval to the WaitSet: {e:?}"))?;

    let mut envelope = Envelope::new(envelope_config);
    let dt = 2.0 / envelope.config.rate_hz;
    let mut counters = EstimatorCounters::default();
    // seq and origin_ns of the newest EMG sample processed.
    let mut last: Option<(u64, u64)> = None;
    let mut last_estimate: Option<u64> = None;
    let mut last_k_h: Option<nalgebra::Matrix6<f64>> = None;
    let mut window = if args.standby {
        Window::NONE
    } else {
        Window::ALL
    };
    let mut reported = process_state::STARTING;
    println!(
        "{}: instance {instance}{}, model: {which}",
        ctx.name,
        if args.standby { " (standby)" } else { "" }
    );

    try_run_waitset(&waitset, Duration::from_millis(100), |_| {
        // Commands first: a window that moves applies to the samples of this wake-up.
        let before = window;
        control.receive_all(|c| {
            if c.instance != instance {
                return;
            }
            let next = Window {
                from: c.publish_from,
                until: c.publish_until,
            };
            if window.too_late(&next, last_estimate) {
                counters.late_commands += 1;
            }
            window = next;
        })?;
        let mut result = Ok(());
        emg.receive_all(|s| {
            match handover::arrival(last, s.header.seq, s.header.origin_ns) {
                Arrival::Next { gaps } => counters.gaps += gaps,
                Arrival::SourceRestart => counters.source_restarts += 1,
                Arrival::AlreadySeen => return,
            }
            last = Some((s.header.seq, s.header.origin_ns));
            let (_, p) = envelope.step(&s.raw);
            counters.samples += 1;
            let Some(seq) = handover::estimate_seq(s.header.seq) else {
                return;
            };
            let sigma = model.sigma(&SVector::from(p));
            let k_h = model.k_h(&sigma);
            let k_h_dot = last_k_h
                .map(|prev| (k_h - prev) / dt)
                .unwrap_or_else(nalgebra::Matrix6::zeros);
            last_k_h = Some(k_h);
            let mut e = StiffnessEstimate {
                activation: p,
                sigma: sigma.into(),
                instance,
                ..Default::default()
            };
            e.k_h.copy_from_slice(k_h.transpose().as_slice()); // row-major
            e.k_h_dot.copy_from_slice(k_h_dot.transpose().as_slice());
            e.header.stamp_ns = monotonic_ns();
            e.header.origin_ns = s.header.origin_ns;
            let (port, count) = if window.contains(seq) {
                (&estimates, &mut counters.estimates)
            } else {
                (&standby, &mut counters.standby_estimates)
            };
            port.set_next_seq(seq);
            if let Err(err) = port.send(e) {
                result = Err(err);
            }
            *count += 1;
            last_estimate = Some(seq);
        })?;
        result?;
        counters.last_seq = last_estimate.unwrap_or(0);
        counters.publish_from = window.from;
        counters.publish_until = window.until;
        // Before the first estimate: running unless started in standby.
        let active = last_estimate.map_or(window.from == 0, |s| window.contains(s));
        let state = if active {
            process_state::RUNNING
        } else {
            process_state::STANDBY
        };
        // A moved window or a new state (standby -> running at the handover) is reported
        // at once.
        let changed =
            state != reported || before.from != window.from || before.until != window.until;
        reported = state;
        if changed {
            heartbeat.send_now(state, counters.samples, counters)?;
        } else {
            heartbeat.maybe_send(state, counters.samples, counters)?;
        }
        Ok(())
    })?;
    println!(
        "{}: stopped after {} samples, {} estimates, {} gaps",
        ctx.name, counters.samples, counters.estimates, counters.gaps
    );
    Ok(())
}
