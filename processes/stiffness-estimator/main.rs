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

use ipc_types::services::{EMG, ESTIMATOR_CONTROL, STIFFNESS, STIFFNESS_STANDBY};
use ipc_types::{
    monotonic_ns, process_state, EmgSample, EstimatorCommand, EstimatorCounters, StiffnessEstimate,
};
use teleimp_emg::{Estimator, EstimatorModel};
use teleimp_runtime::handover::{self, Arrival, Instance, Window};
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, ProcessArgs, Publisher, Subscriber};

#[derive(Debug, clap::Args)]
struct Args {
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

/// The model, chosen and checked before the process joins the graph.
struct Prepared {
    model: EstimatorModel,
    standby: bool,
}

struct EstimatorNode {
    emg: Subscriber<EmgSample>,
    control: Subscriber<EstimatorCommand>,
    core: Core,
}

/// Everything but the inputs, so that a sample can be handled while the input is read.
struct Core {
    estimates: Publisher<StiffnessEstimate>,
    standby: Publisher<StiffnessEstimate>,
    id: u64,
    estimator: Estimator,
    counters: EstimatorCounters,
    /// seq and origin_ns of the newest EMG sample processed.
    last: Option<(u64, u64)>,
    instance: Instance,
    /// The state last reported, and whether the next heartbeat must go out at once.
    reported: u64,
    changed: bool,
}

impl Node for EstimatorNode {
    const NAME: &'static str = "stiffness-estimator";
    type Args = Args;
    type Counters = EstimatorCounters;
    type Prepared = Prepared;

    fn prepare(args: Args) -> Result<Prepared, Error> {
        // A bad operator file stops the process before it joins the graph.
        let rate_hz = EMG.rate_hz as f64;
        let model = match &args.calibration {
            Some(path) => EstimatorModel::from_file(path, rate_hz)?,
            None => teleimp_sim::operator::true_estimator_model(args.operator_seed, rate_hz),
        };
        Ok(Prepared {
            model,
            standby: args.standby,
        })
    }

    fn open(ctx: &Context, common: &ProcessArgs, p: Prepared) -> Result<Self, Error> {
        let instance = common.instance;
        println!(
            "{}: instance {instance}{}, model: {}",
            ctx.name,
            if p.standby { " (standby)" } else { "" },
            p.model.which
        );
        let core = Core {
            estimates: ctx.publisher(&STIFFNESS)?,
            standby: ctx.publisher(&STIFFNESS_STANDBY)?,
            id: instance,
            // One estimate per two EMG samples.
            estimator: Estimator::new(p.model, 2),
            counters: EstimatorCounters::default(),
            last: None,
            instance: Instance::new(p.standby),
            reported: process_state::STARTING,
            changed: false,
        };
        Ok(Self {
            emg: ctx.subscriber(&EMG)?,
            control: ctx.subscriber(&ESTIMATOR_CONTROL)?,
            core,
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        let fds = [self.emg.raw_fd(), self.control.raw_fd()];
        Ok(teleimp_runtime::wait_any_readable(&fds, max)?)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        // Commands first: a window that moves applies to the samples of this wake-up.
        let core = &mut self.core;
        let before = core.instance.window;
        self.control.receive_all(|c| {
            if c.instance == core.id {
                let (from, until) = (c.publish_from, c.publish_until);
                core.instance.command(Window { from, until });
            }
        })?;
        let mut result = Ok(());
        self.emg.receive_all(|s| {
            if let Err(e) = core.estimate(s) {
                result = Err(e);
            }
        })?;
        core.changed |= before != core.instance.window;
        result
    }

    fn state(&self) -> u64 {
        self.core.state()
    }

    /// A moved window or a new state (standby -> running at the handover) is reported at
    /// once.
    fn heartbeat_due(&mut self) -> bool {
        let c = &mut self.core;
        let state = c.state();
        let due = c.changed || state != c.reported;
        (c.reported, c.changed) = (state, false);
        due
    }

    fn ticks(&self) -> u64 {
        self.core.counters.samples
    }

    fn counters(&self) -> EstimatorCounters {
        let core = &self.core;
        let i = &core.instance;
        EstimatorCounters {
            last_seq: i.last.unwrap_or(0),
            publish_from: i.window.from,
            publish_until: i.window.until,
            late_commands: i.late_commands,
            ..core.counters
        }
    }

    fn summary(&self) -> String {
        let c = &self.core.counters;
        format!(
            "stopped after {} samples, {} estimates, {} gaps",
            c.samples, c.estimates, c.gaps
        )
    }
}

impl Core {
    fn state(&self) -> u64 {
        if self.instance.active() {
            process_state::RUNNING
        } else {
            process_state::STANDBY
        }
    }

    /// One EMG sample through the envelope chain; at an odd seq, the estimate (eq. 1-2)
    /// on the service its window says.
    fn estimate(&mut self, s: &EmgSample) -> Result<(), Error> {
        let c = &mut self.counters;
        match handover::arrival(self.last, s.header.seq, s.header.origin_ns) {
            Arrival::Next { gaps } => c.gaps += gaps,
            Arrival::SourceRestart => c.source_restarts += 1,
            Arrival::AlreadySeen => return Ok(()),
        }
        self.last = Some((s.header.seq, s.header.origin_ns));
        let p = self.estimator.sample(&s.raw);
        c.samples += 1;
        let Some(seq) = handover::estimate_seq(s.header.seq) else {
            return Ok(());
        };
        let k = self.estimator.estimate(&p);
        let mut e = StiffnessEstimate {
            activation: k.activation,
            sigma: k.sigma.into(),
            instance: self.id,
            ..Default::default()
        };
        e.k_h.copy_from_slice(k.k_h.transpose().as_slice()); // row-major
        e.k_h_dot.copy_from_slice(k.k_h_dot.transpose().as_slice());
        e.header.stamp_ns = monotonic_ns();
        e.header.origin_ns = s.header.origin_ns;
        let (port, count) = if self.instance.computed(seq) {
            (&self.estimates, &mut c.estimates)
        } else {
            (&self.standby, &mut c.standby_estimates)
        };
        port.set_next_seq(seq);
        port.send(e)?;
        *count += 1;
        Ok(())
    }
}

fn main() -> std::process::ExitCode {
    node::run::<EstimatorNode>(
        "stiffness-estimator: the operator's endpoint stiffness K_h from 8 EMG channels",
    )
}
