//! min-effort-solver: the minimum-effort null-space controller (eq. 3-5) on the live loop.
//!
//! Woken by each robot/state, it steps from the last commanded joint vector (the robot's
//! q_cmd, so both solvers propose next commands around the same point) and publishes q_e on
//! solver/min_effort with the state's origin_ns and its compute time. The flange reference
//! is the operator's wrist from sensors/mocap (teleimp_control::reference, incremental from
//! the moment command mode began) while motion capture runs, else the pose held since then.
//! Nothing is published in monitor mode.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use ipc_types::services::{MOCAP, ROBOT_STATE, SOLVER_MIN_EFFORT};
use ipc_types::{
    fri_state, mocap_valid, monotonic_ns, process_state, solver_counters as sc, JointTarget,
    MocapFrame, RobotState,
};
use nalgebra::{Isometry3, Vector6};
use serde::Deserialize;
use teleimp_control::min_effort::{min_effort_step, MinEffortParams};
use teleimp_control::reference::{ReferenceConfig, TeleopReference};
use teleimp_control::V7;
use teleimp_robot_model::PayloadConfig;
use teleimp_robot_model::{forward_kinematics, frame_pose, LwrData};
use teleimp_runtime::{config, try_run_waitset, ProcessArgs};

/// min-effort-solver: minimum gravity effort in the null space of the flange task.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// TOML configuration (see configs/solvers/min_effort.toml); built-in defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Config {
    /// CLIK gain on the pose error, 1/s.
    k_p: f64,
    /// Gradient gain of the null-space descent.
    alpha: f64,
    /// Joint speed cap, fraction of the velocity limits.
    speed_fraction: f64,
    /// What is on the flange (as robot-sim's).
    payload: PayloadConfig,
    /// Control period, s (the FRI cycle).
    dt: f64,
    /// The operator's wrist (sensors/mocap) -> desired flange pose.
    reference: ReferenceConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            k_p: 100.0,
            alpha: 100.0,
            speed_fraction: 0.3,
            payload: PayloadConfig::default(),
            dt: 0.001,
            reference: ReferenceConfig::default(),
        }
    }
}

impl Config {
    fn load(path: Option<&PathBuf>) -> Result<Self, config::ConfigError> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let c: Config = config::load(path)?;
        if !(c.k_p > 0.0 && c.k_p * c.dt < 2.0) {
            return Err(config::invalid(
                path,
                "k_p",
                "need 0 < k_p dt < 2 for a stable step",
            ));
        }
        if !(c.alpha >= 0.0 && c.alpha.is_finite()) {
            return Err(config::invalid(path, "alpha", "must be >= 0"));
        }
        if !(c.speed_fraction > 0.0 && c.speed_fraction <= 1.0) {
            return Err(config::invalid(
                path,
                "speed_fraction",
                "must be within 0..=1",
            ));
        }
        c.payload
            .payload()
            .map_err(|e| config::invalid(path, "payload", e))?;
        c.reference
            .registration()
            .map_err(|(key, reason)| config::invalid(path, key, reason))?;
        if !(c.dt > 0.0 && c.dt <= 0.01) {
            return Err(config::invalid(path, "dt", "must be within 0..=0.01 s"));
        }
        Ok(c)
    }
}

fn main() -> std::process::ExitCode {
    teleimp_runtime::run_main("min-effort-solver", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let cfg = Config::load(args.config.as_ref())?;
    let (ctx, mut heartbeat) = args.common.start("min-effort-solver")?;
    let states = ctx.subscriber::<RobotState>(&ROBOT_STATE)?;
    let targets = ctx.publisher::<JointTarget>(&SOLVER_MIN_EFFORT)?;
    let mocap = ctx.polled::<MocapFrame>(&MOCAP)?;
    let mut reference = TeleopReference::new(cfg.reference.registration().map_err(|(_, r)| r)?);
    let waitset = ctx.waitset()?;
    let _guard = waitset
        .attach_notification(&states)
        .map_err(|e| format!("cannot attach robot/state to the WaitSet: {e:?}"))?;
    // Wakes the loop for the heartbeat while no robot/state arrives.
    let _tick = waitset
        .attach_interval(Duration::from_millis(100))
        .map_err(|e| format!("cannot attach an interval to the WaitSet: {e:?}"))?;

    let model = teleimp_robot_model::lwr4plus_with(cfg.payload.payload()?);
    let mut params = MinEffortParams::for_model(&model);
    params.k_p = cfg.k_p;
    params.alpha = cfg.alpha;
    params.speed_fraction = cfg.speed_fraction;
    let mut data = LwrData::default();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let mut x_hold: Option<Isometry3<f64>> = None;
    let mut counters = [0u64; ipc_types::HEARTBEAT_COUNTERS];
    let mut ticks = 0u64;
    println!("{}: waiting for robot/state", ctx.name);

    try_run_waitset(&waitset, Duration::from_millis(100), |_| {
        let woken_ns = monotonic_ns();
        if let Some(s) = states.latest()? {
            ticks += 1;
            if s.fri_state != fri_state::COMMAND {
                x_hold = None;
                reference.disengage();
                mocap.receive_all(|_| {})?;
            } else {
                let q = V7::from(s.q_cmd);
                if !(0..7).all(|i| q[i].is_finite() && q[i] >= lower[i] && q[i] <= upper[i]) {
                    counters[sc::SKIPPED] += 1;
                } else {
                    let anchor = *x_hold.get_or_insert_with(|| {
                        forward_kinematics(&model, &mut data, &q);
                        frame_pose(&model, &data, model.tip)
                    });
                    // The operator's reference while motion capture runs, else hold.
                    mocap.receive_all(|f| {
                        reference.feed(
                            &f.wrist_pose,
                            f.valid_mask & mocap_valid::WRIST != 0,
                            &anchor,
                        );
                    })?;
                    let x_d = reference.current().unwrap_or(anchor);
                    let t0 = monotonic_ns();
                    let step = min_effort_step(
                        &model,
                        &mut data,
                        &q,
                        &x_d,
                        &Vector6::zeros(),
                        &params,
                        cfg.dt,
                    );
                    let now = monotonic_ns();
                    let mut t = JointTarget {
                        q: step.q.into(),
                        qdot: step.qdot.into(),
                        cost: step.cost,
                        compute_ns: now - t0,
                        ..Default::default()
                    };
                    t.header.stamp_ns = now;
                    t.header.origin_ns = s.header.origin_ns;
                    t.woken_ns = woken_ns;
                    targets.publish(t, true)?;
                    counters[sc::STEPS] += 1;
                    counters[sc::COMPUTE_NS_LAST] = now - t0;
                    counters[sc::COMPUTE_NS_MAX] = counters[sc::COMPUTE_NS_MAX].max(now - t0);
                }
            }
        }
        targets.maintain()?;
        heartbeat.maybe_send(process_state::RUNNING, ticks, counters)?;
        Ok(())
    })?;
    println!(
        "{}: stopped after {} targets",
        ctx.name,
        counters[sc::STEPS]
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_equals_defaults_and_bad_gain_is_named() {
        let path = PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/solvers/min_effort.toml"
        ));
        assert_eq!(Config::load(Some(&path)).unwrap(), Config::default());
        let bad = std::env::temp_dir().join(format!("min-effort-{}.toml", std::process::id()));
        std::fs::write(&bad, "k_p = 5000.0\n").unwrap();
        assert_eq!(Config::load(Some(&bad)).unwrap_err().key, "k_p");
        std::fs::remove_file(&bad).unwrap();
    }
}
