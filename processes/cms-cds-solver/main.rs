//! cms-cds-solver: the CMS-CDS controller (eq. 6-15) on the live loop.
//!
//! Woken by each robot/state, it reads the newest human stiffness estimate
//! (estimator/stiffness; without an estimator, the fixed K_h of its configuration), steps
//! from the robot's last commanded joint vector with the flange held, and publishes q_c,
//! k_cms, the joint stiffness K_c = k_cms K_s and the stiffness error on solver/cms_cds.
//! The flange reference is the operator's wrist (sensors/mocap) while motion capture runs,
//! else the pose held since command mode began.
//! K_s is computed once, when the robot enters command mode (eq. 6). `variant = "cms-only"`
//! fits k_cms by least squares without null-space motion.

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use ipc_types::services::{MOCAP, ROBOT_STATE, SOLVER_CMS_CDS, STIFFNESS};
use ipc_types::{
    fri_state, mocap_valid, monotonic_ns, process_state, solver_counters as sc, JointTarget,
    MocapFrame, RobotState, StiffnessEstimate,
};
use nalgebra::{Isometry3, Matrix6};
use serde::Deserialize;
use teleimp_control::cms_cds::{cms_cds_step, cms_only_step, CmsCdsParams, CmsCdsState};
use teleimp_control::reference::{ReferenceConfig, TeleopReference};
use teleimp_control::stiffness::spd_6x6 as spd;
use teleimp_control::V7;
use teleimp_robot_model::PayloadConfig;
use teleimp_robot_model::{forward_kinematics, frame_pose, LwrData};
use teleimp_runtime::{config, try_run_waitset, ProcessArgs};

/// cms-cds-solver: replicate the human's endpoint stiffness with k_cms and the null space.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// TOML configuration (see configs/solvers/cms_cds.toml); built-in defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
enum Variant {
    CmsCds,
    CmsOnly,
}

#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Config {
    variant: Variant,
    /// CLIK gain on the pose error and the stiffness-error gain K_ps, 1/s.
    k_p: f64,
    k_ps: f64,
    /// Bounds of k_cms, Nm/rad.
    k_min: f64,
    k_max: f64,
    /// The human stiffness used while no estimator publishes: 6x6 rows, SPD.
    default_k_h: [[f64; 6]; 6],
    payload: PayloadConfig,
    dt: f64,
    /// The operator's wrist (sensors/mocap) -> desired flange pose.
    reference: ReferenceConfig,
}

impl Default for Config {
    fn default() -> Self {
        // Translational 800 N/m, rotational 20 Nm/rad (the paper's), no coupling.
        let k = core::array::from_fn(|r| {
            core::array::from_fn(|c| {
                if r != c {
                    0.0
                } else if r < 3 {
                    800.0
                } else {
                    20.0
                }
            })
        });
        Self {
            variant: Variant::CmsCds,
            k_p: 100.0,
            k_ps: 20.0,
            k_min: 10.0,
            k_max: ipc_types::limits::JOINT_STIFFNESS,
            default_k_h: k,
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
            return Err(config::invalid(path, "k_p", "need 0 < k_p dt < 2"));
        }
        if !(c.k_ps >= 0.0 && c.k_ps * c.dt < 2.0) {
            return Err(config::invalid(path, "k_ps", "need 0 <= k_ps dt < 2"));
        }
        if !(c.k_min > 0.0 && c.k_min < c.k_max && c.k_max <= ipc_types::limits::JOINT_STIFFNESS) {
            return Err(config::invalid(
                path,
                "k_min",
                "need 0 < k_min < k_max <= 5000 Nm/rad",
            ));
        }
        if spd(c.default_k_h.as_flattened().try_into().expect("6x6")).is_none() {
            return Err(config::invalid(
                path,
                "default_k_h",
                "must be symmetric positive definite",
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
    teleimp_runtime::run_main("cms-cds-solver", run)
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let cfg = Config::load(args.config.as_ref())?;
    let (ctx, mut heartbeat) = args.common.start("cms-cds-solver")?;
    let states = ctx.subscriber::<RobotState>(&ROBOT_STATE)?;
    // Read as the latest samples: only robot/state wakes the solver.
    let estimates = ctx.polled::<StiffnessEstimate>(&STIFFNESS)?;
    let targets = ctx.publisher::<JointTarget>(&SOLVER_CMS_CDS)?;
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
    let params = CmsCdsParams {
        k_p: cfg.k_p,
        k_ps: cfg.k_ps,
        k_min: cfg.k_min,
        k_max: cfg.k_max,
        ..Default::default()
    };
    let default_k_h = spd(cfg.default_k_h.as_flattened().try_into().expect("6x6"))
        .ok_or("default_k_h is not symmetric positive definite")?;
    let (mut k_h, mut k_h_dot) = (default_k_h, Matrix6::zeros());
    let mut data = LwrData::default();
    let (lower, upper) = (model.lower_limits(), model.upper_limits());
    let mut engaged: Option<(CmsCdsState, Isometry3<f64>)> = None;
    let mut counters = [0u64; ipc_types::HEARTBEAT_COUNTERS];
    let mut ticks = 0u64;
    println!("{}: {:?}, waiting for robot/state", ctx.name, cfg.variant);

    try_run_waitset(&waitset, Duration::from_millis(100), |_| {
        let woken_ns = monotonic_ns();
        // The newest estimate, if it is usable; else keep the last one.
        if let Some(e) = estimates.latest()? {
            if let Some(k) = spd(&e.k_h) {
                k_h = k;
                k_h_dot =
                    Matrix6::from_row_slice(&e.k_h_dot).map(
                        |v| {
                            if v.is_finite() {
                                v
                            } else {
                                0.0
                            }
                        },
                    );
            }
        }
        if let Some(s) = states.latest()? {
            ticks += 1;
            let q = V7::from(s.q_cmd);
            if s.fri_state != fri_state::COMMAND {
                engaged = None;
                reference.disengage();
                mocap.receive_all(|_| {})?;
            } else if !(0..7).all(|i| q[i].is_finite() && q[i] >= lower[i] && q[i] <= upper[i]) {
                counters[sc::SKIPPED] += 1;
            } else {
                if engaged.is_none() {
                    forward_kinematics(&model, &mut data, &q);
                    let x = frame_pose(&model, &data, model.tip);
                    engaged =
                        CmsCdsState::engage(&model, &mut data, &q, &k_h, &params).map(|st| (st, x));
                }
                // The operator's reference while motion capture runs, else hold.
                if let Some((_, anchor)) = &engaged {
                    mocap.receive_all(|f| {
                        reference.feed(
                            &f.wrist_pose,
                            f.valid_mask & mocap_valid::WRIST != 0,
                            anchor,
                        );
                    })?;
                }
                let t0 = monotonic_ns();
                let step = engaged.as_mut().and_then(|(st, anchor)| {
                    let x_d = &reference.current().unwrap_or(*anchor);
                    match cfg.variant {
                        Variant::CmsCds => cms_cds_step(
                            &model, &mut data, st, &q, x_d, &k_h, &k_h_dot, &params, cfg.dt,
                        ),
                        Variant::CmsOnly => {
                            cms_only_step(&model, &mut data, st, &q, x_d, &k_h, &params, cfg.dt)
                        }
                    }
                });
                let now = monotonic_ns();
                match (step, &engaged) {
                    (Some(step), Some((st, _))) => {
                        let mut t = JointTarget {
                            q: step.q.into(),
                            qdot: step.qdot.into(),
                            cost: step.stiffness_error,
                            compute_ns: now - t0,
                            k_cms: step.k_cms,
                            joint_stiffness: st.joint_stiffness().into(),
                            stiffness_error: step.stiffness_error,
                            ..Default::default()
                        };
                        t.header.stamp_ns = now;
                        t.header.origin_ns = s.header.origin_ns;
                        t.woken_ns = woken_ns;
                        targets.publish(t, true)?;
                        counters[sc::STEPS] += 1;
                        counters[sc::FROZEN] += step.frozen as u64;
                        counters[sc::COMPUTE_NS_LAST] = now - t0;
                        counters[sc::COMPUTE_NS_MAX] = counters[sc::COMPUTE_NS_MAX].max(now - t0);
                    }
                    _ => counters[sc::SKIPPED] += 1,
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
    fn shipped_config_equals_defaults_and_bad_k_h_is_named() {
        let path = PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/solvers/cms_cds.toml"
        ));
        assert_eq!(Config::load(Some(&path)).unwrap(), Config::default());
        let bad = std::env::temp_dir().join(format!("cms-cds-{}.toml", std::process::id()));
        let row = |i: usize| {
            let mut r = ["1.0"; 6].map(String::from);
            r[(i + 1) % 6] = "9.0".into();
            format!("[{}]", r.join(", "))
        };
        let rows: Vec<_> = (0..6).map(row).collect();
        std::fs::write(&bad, format!("default_k_h = [{}]\n", rows.join(", "))).unwrap();
        assert_eq!(Config::load(Some(&bad)).unwrap_err().key, "default_k_h");
        std::fs::remove_file(&bad).unwrap();
        assert!(spd(&[f64::NAN; 36]).is_none());
    }
}
