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

use ipc_types::services::{MOCAP, ROBOT_STATE, SOLVER_CMS_CDS, STIFFNESS};
use ipc_types::{
    fri_state, mocap_valid, monotonic_ns, JointTarget, MocapFrame, RobotState, SolverCounters,
    StiffnessEstimate,
};
use nalgebra::{Isometry3, Matrix6};
use serde::Deserialize;
use teleimp_control::cms_cds::{cms_cds_step, cms_only_step, CmsCdsParams, CmsCdsState};
use teleimp_control::reference::{ReferenceConfig, TeleopReference};
use teleimp_control::stiffness::spd_6x6 as spd;
use teleimp_control::V7;
use teleimp_robot_model::{forward_kinematics, frame_pose, LwrData, LwrModel, PayloadConfig};
use teleimp_runtime::config::{self, Invalid, Validate};
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, Polled, ProcessArgs, Publisher, Subscriber};

#[derive(Debug, clap::Args)]
struct Args {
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
            k_max: teleimp_fri::limits::JOINT_STIFFNESS,
            default_k_h: k,
            payload: PayloadConfig::default(),
            dt: 0.001,
            reference: ReferenceConfig::default(),
        }
    }
}

impl Validate for Config {
    fn validate(&self) -> Result<(), Invalid> {
        if !(self.k_p > 0.0 && self.k_p * self.dt < 2.0) {
            return Err(Invalid::new("k_p", "need 0 < k_p dt < 2"));
        }
        if !(self.k_ps >= 0.0 && self.k_ps * self.dt < 2.0) {
            return Err(Invalid::new("k_ps", "need 0 <= k_ps dt < 2"));
        }
        let k_limit = teleimp_fri::limits::JOINT_STIFFNESS;
        if !(self.k_min > 0.0 && self.k_min < self.k_max && self.k_max <= k_limit) {
            return Err(Invalid::new(
                "k_min",
                "need 0 < k_min < k_max <= 5000 Nm/rad",
            ));
        }
        if self.k_h().is_none() {
            return Err(Invalid::new(
                "default_k_h",
                "must be symmetric positive definite",
            ));
        }
        self.payload
            .payload()
            .map_err(|e| Invalid::new("payload", e))?;
        self.reference
            .registration()
            .map_err(|(key, reason)| Invalid::new(key, reason))?;
        if !(self.dt > 0.0 && self.dt <= 0.01) {
            return Err(Invalid::new("dt", "must be within 0..=0.01 s"));
        }
        Ok(())
    }
}

impl Config {
    fn k_h(&self) -> Option<Matrix6<f64>> {
        spd(self.default_k_h.as_flattened().try_into().ok()?)
    }
}

struct CmsCdsSolver {
    states: Subscriber<RobotState>,
    /// Read as the latest samples: only robot/state wakes the solver.
    estimates: Polled<StiffnessEstimate>,
    mocap: Polled<MocapFrame>,
    targets: Publisher<JointTarget>,
    reference: TeleopReference,
    variant: Variant,
    model: LwrModel,
    data: LwrData,
    params: CmsCdsParams,
    dt: f64,
    k_h: Matrix6<f64>,
    k_h_dot: Matrix6<f64>,
    /// The controller's state and the flange pose held since command mode began.
    engaged: Option<(CmsCdsState, Isometry3<f64>)>,
    woken_ns: u64,
    ticks: u64,
    counters: SolverCounters,
}

impl Node for CmsCdsSolver {
    const NAME: &'static str = "cms-cds-solver";
    type Args = Args;
    type Counters = SolverCounters;
    type Prepared = Config;

    fn prepare(args: Args) -> Result<Config, Error> {
        Ok(config::load_validated(args.config.as_deref(), Self::NAME)?)
    }

    fn open(ctx: &Context, _: &ProcessArgs, cfg: Config) -> Result<Self, Error> {
        let k_h = cfg
            .k_h()
            .ok_or("default_k_h is not symmetric positive definite")?;
        println!("{}: {:?}, waiting for robot/state", ctx.name, cfg.variant);
        Ok(Self {
            states: ctx.subscriber(&ROBOT_STATE)?,
            estimates: ctx.polled(&STIFFNESS)?,
            mocap: ctx.polled(&MOCAP)?,
            targets: ctx.publisher(&SOLVER_CMS_CDS)?,
            reference: TeleopReference::new(cfg.reference.registration().map_err(|(_, r)| r)?),
            variant: cfg.variant,
            model: teleimp_robot_model::lwr4plus_with(cfg.payload.payload()?),
            data: LwrData::default(),
            params: CmsCdsParams {
                k_p: cfg.k_p,
                k_ps: cfg.k_ps,
                k_min: cfg.k_min,
                k_max: cfg.k_max,
                ..Default::default()
            },
            dt: cfg.dt,
            k_h,
            k_h_dot: Matrix6::zeros(),
            engaged: None,
            woken_ns: 0,
            ticks: 0,
            counters: SolverCounters::default(),
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        let woke = teleimp_runtime::wait_any_readable(&[self.states.raw_fd()], max)?;
        self.woken_ns = monotonic_ns();
        Ok(woke)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        // The newest estimate, if it is usable; else keep the last one.
        if let Some(e) = self.estimates.latest()? {
            if let Some(k) = spd(&e.k_h) {
                self.k_h = k;
                self.k_h_dot =
                    Matrix6::from_row_slice(&e.k_h_dot)
                        .map(|v| if v.is_finite() { v } else { 0.0 });
            }
        }
        let Some(s) = self.states.latest()? else {
            return Ok(());
        };
        self.ticks += 1;
        let q = V7::from(s.q_cmd);
        let (lower, upper) = (self.model.lower_limits(), self.model.upper_limits());
        if s.fri_state != fri_state::COMMAND {
            self.engaged = None;
            self.reference.disengage();
            self.mocap.receive_all(|_| {})?;
            return Ok(());
        }
        if !(0..7).all(|i| q[i].is_finite() && q[i] >= lower[i] && q[i] <= upper[i]) {
            self.counters.skipped += 1;
            return Ok(());
        }
        let (model, data) = (&self.model, &mut self.data);
        if self.engaged.is_none() {
            forward_kinematics(model, data, &q);
            let x = frame_pose(model, data, model.tip);
            self.engaged =
                CmsCdsState::engage(model, data, &q, &self.k_h, &self.params).map(|st| (st, x));
        }
        // The operator's reference while motion capture runs, else hold.
        let reference = &mut self.reference;
        if let Some((_, anchor)) = &self.engaged {
            self.mocap.receive_all(|f| {
                reference.feed(
                    &f.wrist_pose,
                    f.valid_mask & mocap_valid::WRIST != 0,
                    anchor,
                );
            })?;
        }
        let t0 = monotonic_ns();
        let (k_h, k_h_dot, params, dt) = (&self.k_h, &self.k_h_dot, &self.params, self.dt);
        let variant = self.variant;
        let step = self.engaged.as_mut().and_then(|(st, anchor)| {
            let x_d = &reference.current().unwrap_or(*anchor);
            match variant {
                Variant::CmsCds => cms_cds_step(model, data, st, &q, x_d, k_h, k_h_dot, params, dt),
                Variant::CmsOnly => cms_only_step(model, data, st, &q, x_d, k_h, params, dt),
            }
        });
        let now = monotonic_ns();
        let (Some(step), Some((st, _))) = (step, &self.engaged) else {
            self.counters.skipped += 1;
            return Ok(());
        };
        let mut t = JointTarget {
            q: step.q.into(),
            qdot: step.qdot.into(),
            cost: step.stiffness_error,
            compute_ns: now - t0,
            k_cms: step.k_cms,
            joint_stiffness: st.joint_stiffness().into(),
            stiffness_error: step.stiffness_error,
            woken_ns: self.woken_ns,
            ..Default::default()
        };
        t.header.stamp_ns = now;
        t.header.origin_ns = s.header.origin_ns;
        self.targets.publish(t, true)?;
        let c = &mut self.counters;
        c.steps += 1;
        c.frozen += step.frozen as u64;
        c.compute_ns_last = now - t0;
        c.compute_ns_max = c.compute_ns_max.max(now - t0);
        Ok(())
    }

    fn after(&mut self) -> Result<(), Error> {
        Ok(self.targets.maintain()?)
    }

    fn ticks(&self) -> u64 {
        self.ticks
    }

    fn counters(&self) -> SolverCounters {
        self.counters
    }

    fn summary(&self) -> String {
        format!("stopped after {} targets", self.counters.steps)
    }
}

fn main() -> std::process::ExitCode {
    node::run::<CmsCdsSolver>(
        "cms-cds-solver: replicate the human's endpoint stiffness with k_cms and the null space",
    )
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
        let load = |p: &std::path::Path| config::load_validated::<Config>(Some(p), "x");
        assert_eq!(load(&path).unwrap(), Config::default());
        Config::default().validate().unwrap();
        let bad = std::env::temp_dir().join(format!("cms-cds-{}.toml", std::process::id()));
        let row = |i: usize| {
            let mut r = ["1.0"; 6].map(String::from);
            r[(i + 1) % 6] = "9.0".into();
            format!("[{}]", r.join(", "))
        };
        let rows: Vec<_> = (0..6).map(row).collect();
        std::fs::write(&bad, format!("default_k_h = [{}]\n", rows.join(", "))).unwrap();
        assert_eq!(load(&bad).unwrap_err().key, "default_k_h");
        std::fs::remove_file(&bad).unwrap();
        assert!(spd(&[f64::NAN; 36]).is_none());
    }
}
