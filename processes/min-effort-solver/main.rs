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

use ipc_types::services::{MOCAP, ROBOT_STATE, SOLVER_MIN_EFFORT};
use ipc_types::{
    fri_state, mocap_valid, monotonic_ns, JointTarget, MocapFrame, RobotState, SolverCounters,
};
use nalgebra::{Isometry3, Vector6};
use serde::Deserialize;
use teleimp_control::min_effort::{min_effort_step, MinEffortParams};
use teleimp_control::reference::{ReferenceConfig, TeleopReference};
use teleimp_control::V7;
use teleimp_robot_model::{forward_kinematics, frame_pose, LwrData, LwrModel, PayloadConfig};
use teleimp_runtime::config::{self, Invalid, Validate};
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, Polled, ProcessArgs, Publisher, Subscriber};

#[derive(Debug, clap::Args)]
struct Args {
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

impl Validate for Config {
    fn validate(&self) -> Result<(), Invalid> {
        if !(self.k_p > 0.0 && self.k_p * self.dt < 2.0) {
            return Err(Invalid::new("k_p", "need 0 < k_p dt < 2 for a stable step"));
        }
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return Err(Invalid::new("alpha", "must be >= 0"));
        }
        if !(self.speed_fraction > 0.0 && self.speed_fraction <= 1.0) {
            return Err(Invalid::new("speed_fraction", "must be within 0..=1"));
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

struct MinEffortSolver {
    states: Subscriber<RobotState>,
    targets: Publisher<JointTarget>,
    mocap: Polled<MocapFrame>,
    reference: TeleopReference,
    model: LwrModel,
    data: LwrData,
    params: MinEffortParams,
    dt: f64,
    /// The flange pose held since command mode began (the reference's anchor).
    x_hold: Option<Isometry3<f64>>,
    woken_ns: u64,
    ticks: u64,
    counters: SolverCounters,
}

impl Node for MinEffortSolver {
    const NAME: &'static str = "min-effort-solver";
    type Args = Args;
    type Counters = SolverCounters;
    type Prepared = Config;

    fn prepare(args: Args) -> Result<Config, Error> {
        Ok(config::load_validated(args.config.as_deref(), Self::NAME)?)
    }

    fn open(ctx: &Context, _: &ProcessArgs, cfg: Config) -> Result<Self, Error> {
        let model = teleimp_robot_model::lwr4plus_with(cfg.payload.payload()?);
        let mut params = MinEffortParams::for_model(&model);
        params.k_p = cfg.k_p;
        params.alpha = cfg.alpha;
        params.speed_fraction = cfg.speed_fraction;
        println!("{}: waiting for robot/state", ctx.name);
        Ok(Self {
            states: ctx.subscriber(&ROBOT_STATE)?,
            targets: ctx.publisher(&SOLVER_MIN_EFFORT)?,
            mocap: ctx.polled(&MOCAP)?,
            reference: TeleopReference::new(cfg.reference.registration().map_err(|(_, r)| r)?),
            model,
            data: LwrData::default(),
            params,
            dt: cfg.dt,
            x_hold: None,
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
        let Some(s) = self.states.latest()? else {
            return Ok(());
        };
        self.ticks += 1;
        if s.fri_state != fri_state::COMMAND {
            self.x_hold = None;
            self.reference.disengage();
            self.mocap.receive_all(|_| {})?;
            return Ok(());
        }
        let q = V7::from(s.q_cmd);
        let (lower, upper) = (self.model.lower_limits(), self.model.upper_limits());
        if !(0..7).all(|i| q[i].is_finite() && q[i] >= lower[i] && q[i] <= upper[i]) {
            self.counters.skipped += 1;
            return Ok(());
        }
        let (model, data) = (&self.model, &mut self.data);
        let anchor = *self.x_hold.get_or_insert_with(|| {
            forward_kinematics(model, data, &q);
            frame_pose(model, data, model.tip)
        });
        // The operator's reference while motion capture runs, else hold.
        let reference = &mut self.reference;
        self.mocap.receive_all(|f| {
            reference.feed(
                &f.wrist_pose,
                f.valid_mask & mocap_valid::WRIST != 0,
                &anchor,
            );
        })?;
        let x_d = reference.current().unwrap_or(anchor);
        let t0 = monotonic_ns();
        let step = min_effort_step(
            model,
            data,
            &q,
            &x_d,
            &Vector6::zeros(),
            &self.params,
            self.dt,
        );
        let now = monotonic_ns();
        let mut t = JointTarget {
            q: step.q.into(),
            qdot: step.qdot.into(),
            cost: step.cost,
            compute_ns: now - t0,
            woken_ns: self.woken_ns,
            ..Default::default()
        };
        t.header.stamp_ns = now;
        t.header.origin_ns = s.header.origin_ns;
        self.targets.publish(t, true)?;
        let c = &mut self.counters;
        c.steps += 1;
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
    node::run::<MinEffortSolver>(
        "min-effort-solver: minimum gravity effort in the null space of the flange task",
    )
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
        let load = |p: &std::path::Path| config::load_validated::<Config>(Some(p), "x");
        assert_eq!(load(&path).unwrap(), Config::default());
        Config::default().validate().unwrap();
        let bad = std::env::temp_dir().join(format!("min-effort-{}.toml", std::process::id()));
        std::fs::write(&bad, "k_p = 5000.0\n").unwrap();
        assert_eq!(load(&bad).unwrap_err().key, "k_p");
        std::fs::remove_file(&bad).unwrap();
    }
}
