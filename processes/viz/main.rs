//! viz: the running graph, live, in Foxglove (or Lichtblick): a Foxglove WebSocket server
//! (the foxglove crate, websocket only) on 127.0.0.1.
//!
//! It offers every service of `ipc_types::services::ALL` as a channel of the same name,
//! with the recorder's ros2msg schema and CDR bytes (RECORDING.md), decimated per channel
//! to at most `--rate` samples a second (the first sample of each 1/rate slot of the
//! sample's own stamp, so a 200 Hz stream at 100 Hz is every second sample; channels.rs).
//! The graph's processes never do this work: viz is one more iceoryx2 subscriber, drained
//! every 5 ms on its own clock, and a subscriber never holds a publisher back. A slow
//! WebSocket client loses its oldest queued messages (the server's backlog); a dead one is
//! dropped.
//!
//! Derived channels, at the decimated robot/state rate (scene.rs):
//! - `/tf` (foxglove.FrameTransforms): world -> lwr_base_link .. lwr_7_link and
//!   lwr_flange_link from the measured joints (teleimp-robot-model's forward kinematics);
//!   `/robot_description` (std_msgs/String, the shipped URDF, every second) for a URDF
//!   layer;
//! - `/teleimp/scene` (foxglove.SceneUpdate): the arm as a line through its joints, the
//!   human's (estimator/stiffness) and the robot's (robot/command's joint stiffness through
//!   the Jacobian, eq. 7) translational stiffness ellipsoids at the flange (axes along the
//!   eigenvectors, lengths proportional to the eigenvalues: the paper's Fig. 3, live), and
//!   the interaction force (robot/state's external wrench) as an arrow;
//! - `/teleimp/metrics` (JSON): |F| of the interaction force and the FRI round trip as the
//!   robot sees it (trace/robot), for plots.
//!
//! tools/foxglove/teleimp-layout.json is a layout with the 3D panel and plots of C_g,
//! k_cms, xi, |F| and the loop's round trip.

mod args;
mod channels;
mod scene;

use std::time::Duration;

use foxglove::WebSocketServerHandle;
use ipc_types::{monotonic_ns, VizCounters};
use teleimp_robot_model::{lwr4plus, LwrData, LwrModel, LWR_URDF};
use teleimp_runtime::clock::SampleClock;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, ProcessArgs};

use args::Args;
use channels::Channels;
use scene::Latest;

struct Viz {
    args: Args,
    /// The channels' context: the server offers what is registered in it while it lives.
    _fox: std::sync::Arc<foxglove::Context>,
    server: Option<WebSocketServerHandle>,
    channels: Channels,
    model: LwrModel,
    data: LwrData,
    urdf: Vec<u8>,
    wall_offset: u64,
    drain: SampleClock,
    started: u64,
    last_description: u64,
    drains: u64,
    frame: Vec<u8>,
    latest: Latest,
    counters: VizCounters,
}

impl Node for Viz {
    const NAME: &'static str = "viz";
    type Args = Args;
    type Counters = VizCounters;
    type Prepared = Args;

    fn prepare(args: Args) -> Result<Args, Error> {
        args.check()?;
        Ok(args)
    }

    fn open(ctx: &Context, _: &ProcessArgs, args: Args) -> Result<Self, Error> {
        let fox = foxglove::Context::new();
        let server = foxglove::WebSocketServer::new()
            .name(format!("teleimp graph '{}'", ctx.prefix))
            .bind(args.host.to_string(), args.port)
            .context(&fox)
            .start_blocking()
            .map_err(|e| format!("cannot serve on {}:{}: {e}", args.host, args.port))?;
        let channels = Channels::open(ctx, &fox)?;
        println!(
            "{}: Foxglove WebSocket on ws://{}:{} ({} services at most {} Hz each, /tf, \
             /teleimp/scene, /teleimp/metrics, /robot_description)",
            ctx.name,
            args.host,
            server.port(),
            channels.forwards.len(),
            args.rate
        );
        let now = monotonic_ns();
        Ok(Self {
            _fox: fox,
            server: Some(server),
            channels,
            model: lwr4plus(),
            data: LwrData::default(),
            urdf: scene::cdr_string(LWR_URDF),
            wall_offset: scene::wall_minus_monotonic_ns(),
            drain: SampleClock::new(200.0, now).starting_at(now),
            started: now,
            last_description: 0,
            drains: 0,
            frame: Vec::new(),
            latest: Latest::default(),
            counters: VizCounters::default(),
            args,
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        Ok(self.drain.wait_at_most(max).is_some())
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        self.drains += 1;
        let slot_ns = (1e9 / self.args.rate) as u64;
        let mut new_state = false;
        for f in &mut self.channels.forwards {
            let d = f.drain(slot_ns, self.wall_offset, &mut self.frame, &mut self.latest)?;
            self.counters.received += d.received;
            self.counters.forwarded += d.forwarded;
            new_state |= d.new_state;
        }
        if new_state {
            let drawn = channels::draw(
                &self.channels,
                &self.args,
                &self.model,
                &mut self.data,
                &self.latest,
                self.wall_offset,
            );
            self.counters.scenes += drawn as u64;
        }
        Ok(())
    }

    fn after(&mut self, _: &Context) -> Result<(), Error> {
        let now = monotonic_ns();
        if now.saturating_sub(self.last_description) >= 1_000_000_000 {
            self.channels.description.log(&self.urdf);
            self.last_description = now;
        }
        self.counters.clients = self.server.as_ref().map_or(0, |s| s.client_count()) as u64;
        Ok(())
    }

    fn finished(&self) -> bool {
        let ran_s = monotonic_ns().saturating_sub(self.started) as f64 * 1e-9;
        self.args.seconds.is_some_and(|s| ran_s >= s)
    }

    fn close(&mut self) -> Result<(), Error> {
        if let Some(server) = self.server.take() {
            server.stop().wait_blocking();
        }
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.drains
    }

    fn counters(&self) -> VizCounters {
        self.counters
    }

    fn summary(&self) -> String {
        let c = &self.counters;
        let (received, forwarded, scenes) = (c.received, c.forwarded, c.scenes);
        format!("stopped: {received} samples taken, {forwarded} forwarded, {scenes} scenes")
    }
}

fn main() -> std::process::ExitCode {
    node::run::<Viz>("viz: the running graph, live, in Foxglove over its WebSocket protocol")
}
