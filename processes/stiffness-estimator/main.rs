//! stiffness-estimator: every EMG sample, in order, through the envelope chain and the
//! stiffness model (eq. 1-2); a StiffnessEstimate at 1 kHz (every second EMG sample) with
//! that sample's origin_ns and this instance's id.
//!
//! The model (teleimp_emg::EstimatorModel::choose): the operator file of `--calibration`
//! (written by `teleimp calibrate`), checked before the process joins the graph, or the
//! simulated operator's true parameters for `--operator-seed` (emg-acquisition's seed). It
//! prints which. A new instance warms its filters from the EMG service's one-second history.
//!
//! Hot-swap (teleimp_handover): the estimate that ends on EMG sample n (n odd) has
//! seq n / 2 in every instance. An instance publishes on estimator/stiffness the seqs of its
//! window (all, or none with --standby), the others on estimator/standby, where the
//! supervisor compares a candidate with the running instance. The supervisor moves the
//! windows (estimator/control): the old instance ends at S, the new one starts at S + 1 but
//! holds it back until S is out on estimator/stiffness (at most 100 ms): the stream's order.

use std::path::PathBuf;
use std::time::Duration;

use ipc_types::services::{EMG, ESTIMATOR_CONTROL, STIFFNESS, STIFFNESS_STANDBY};
use ipc_types::{monotonic_ns, EmgSample, EstimatorCommand, EstimatorCounters, StiffnessEstimate};
use teleimp_emg::{Estimator, EstimatorModel};
use teleimp_handover::Bookkeeping;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, Polled, ProcessArgs, Publisher, Subscriber};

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
    published: Polled<StiffnessEstimate>,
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
            published: ctx.polled(&STIFFNESS)?,
            core,
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        let fds = [self.emg.raw_fd(), self.control.raw_fd()];
        let (max, anyway) = self.core.books.sleep(max);
        Ok(teleimp_runtime::wait_any_readable(&fds, max)? || anyway)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        // Commands first: a window that moves applies to the samples of this wake-up.
        let Core { ports, books, .. } = &mut self.core;
        self.control.receive_all(|c| books.command(c))?;
        self.published.receive_all(|e| books.seen(e))?;
        books.release(|r, seq, e| ports[r as usize].send_as(seq, e))?;
        self.emg.try_receive_all(|s| self.core.estimate(s))?;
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
        let (ports, books, estimator) = (&self.ports, &mut self.books, &mut self.estimator);
        let Some(at) = books.accept(s.header.seq, s.header.origin_ns) else {
            return Ok(());
        };
        let p = estimator.sample(&s.raw);
        let Some(seq) = at else { return Ok(()) };
        let e = estimator.estimate(&p);
        let e = e.sample(books.id, s.header.origin_ns, monotonic_ns());
        Ok(books.publish(seq, e, |r, seq, e| ports[r as usize].send_as(seq, e))?)
    }
}

fn main() -> std::process::ExitCode {
    node::run::<EstimatorNode>(
        "stiffness-estimator: the operator's endpoint stiffness K_h from 8 EMG channels",
    )
}
