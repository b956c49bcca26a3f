//! stiffness-estimator: every EMG sample, in order, through the envelope chain and the
//! stiffness model (eq. 1-2); a StiffnessEstimate at 1 kHz (every second EMG sample) with
//! that sample's origin_ns and this instance's id.
//!
//! The model (teleimp_emg::EstimatorModel::choose): the operator file of `--calibration`
//! (configs/operator/NAME.toml, written by `teleimp calibrate`), checked completely before
//! the process joins the graph; without one, the simulated operator's true parameters for
//! `--operator-seed` (the same seed as emg-acquisition's). It prints which. A new instance
//! warms its filters from the EMG service's one-second history.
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
use ipc_types::{monotonic_ns, EmgSample, EstimatorCommand, EstimatorCounters, StiffnessEstimate};
use teleimp_emg::{Estimator, EstimatorModel};
use teleimp_runtime::handover::Bookkeeping;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, ProcessArgs, Publisher, Subscriber};

#[derive(Debug, clap::Args)]
struct Args {
    /// Operator file (configs/operator/NAME.toml) whose model and MVC are used.
    #[arg(long, visible_alias = "config", value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Without --calibration: the simulated operator whose true parameters are the model.
    #[arg(long, default_value_t = 1, conflicts_with = "calibration")]
    operator_seed: u64,
    /// Start in standby: compute every estimate but publish them on estimator/standby
    /// until the supervisor hands estimator/stiffness over (a hot-swap candidate).
    #[arg(long)]
    standby: bool,
}

struct EstimatorNode {
    emg: Subscriber<EmgSample>,
    control: Subscriber<EstimatorCommand>,
    core: Core,
}

/// Everything but the inputs, so that a sample can be handled while the input is read.
struct Core {
    /// estimator/stiffness and estimator/standby, indexed by handover::Route.
    ports: [Publisher<StiffnessEstimate>; 2],
    estimator: Estimator,
    books: Bookkeeping,
}

impl Node for EstimatorNode {
    const NAME: &'static str = "stiffness-estimator";
    type Args = Args;
    type Counters = EstimatorCounters;
    /// The model, chosen and checked before the process joins the graph, and --standby.
    type Prepared = (EstimatorModel, bool);

    fn prepare(args: Args) -> Result<Self::Prepared, Error> {
        let (rate_hz, seed) = (EMG.rate_hz as f64, args.operator_seed);
        let simulated = || teleimp_sim::operator::true_estimator_model(seed, rate_hz);
        let model = EstimatorModel::choose(args.calibration.as_deref(), rate_hz, simulated)?;
        Ok((model, args.standby))
    }

    fn open(ctx: &Context, common: &ProcessArgs, p: Self::Prepared) -> Result<Self, Error> {
        let ((model, standby), id) = (p, common.instance);
        let mode = if standby { " (standby)" } else { "" };
        println!("{}: instance {id}{mode}, model: {}", ctx.name, model.which);
        let core = Core {
            ports: [
                ctx.publisher(&STIFFNESS)?,
                ctx.publisher(&STIFFNESS_STANDBY)?,
            ],
            // One estimate per two EMG samples.
            estimator: Estimator::new(model, 2),
            books: Bookkeeping::new(id, standby),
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
        self.control.receive_all(|c| core.books.command(c))?;
        self.emg.try_receive_all(|s| core.estimate(s))?;
        Ok(())
    }

    fn state(&self) -> u64 {
        self.core.books.state()
    }

    fn heartbeat_due(&mut self) -> bool {
        self.core.books.heartbeat_due()
    }

    fn ticks(&self) -> u64 {
        self.core.books.counts.samples
    }

    fn counters(&self) -> EstimatorCounters {
        self.core.books.counters()
    }

    fn summary(&self) -> String {
        self.core.books.summary()
    }
}

impl Core {
    /// One EMG sample through the envelope chain; at an odd seq, the estimate (eq. 1-2)
    /// on the service its window says.
    fn estimate(&mut self, s: &EmgSample) -> Result<(), Error> {
        let Some(at) = self.books.accept(s.header.seq, s.header.origin_ns) else {
            return Ok(());
        };
        let p = self.estimator.sample(&s.raw);
        let Some(seq) = at else { return Ok(()) };
        let e = self.estimator.estimate(&p);
        let e = e.sample(self.books.id, s.header.origin_ns, monotonic_ns());
        let port = &self.ports[self.books.route(seq) as usize];
        port.set_next_seq(seq);
        Ok(port.send(e)?)
    }
}

fn main() -> std::process::ExitCode {
    node::run::<EstimatorNode>(
        "stiffness-estimator: the operator's endpoint stiffness K_h from 8 EMG channels",
    )
}
