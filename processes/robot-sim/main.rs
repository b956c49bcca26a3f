//! robot-sim: a simulated KUKA LWR 4+ controller that speaks FRI v1 over UDP. This file and
//! its two endpoints are its I/O; the controller is teleimp_sim::kuka.
//!
//! On its own 1 kHz clock it sends a measurement to the remote and expects the answer
//! within one period, like the real controller (fri.rs). Answers in time raise FRI quality;
//! when quality is PERFECT long enough the simulated KRL program starts command mode, and
//! poor quality or a limit violation drops it back to monitor mode (teleimp_fri::robot).
//! The robot is the LWR 4+'s rigid-body model under KUKA's control laws in the peg-in-hole
//! scenario; control modes are asked for over the KRL exchange block (intData[0]) and
//! change only in monitor mode. It also serves the simulated wrist force/torque sensor as
//! an ATI Net F/T does, over RDT on a loopback UDP port, default 49152 (netft.rs).

mod fri;
mod netft;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use fri::Fri;
use ipc_types::RobotSimCounters;
use netft::NetftEndpoint;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{config, Context, ProcessArgs};
use teleimp_sim::config::RobotSimConfig;
use teleimp_sim::kuka::Kuka;
use teleimp_sim::{PegInHole, Scenario};

/// robot-sim's own flags.
#[derive(clap::Args, Debug)]
struct Args {
    /// TOML configuration (see configs/robot-sim/default.toml); built-in defaults otherwise.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Address of the FRI remote (fri-bridge); overrides the configuration. Answers from
    /// anyone else are ignored (counted as fri_foreign).
    #[arg(long)]
    remote: Option<SocketAddr>,
    /// Address the measurements are sent from (the controller's own); overrides the
    /// configuration.
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// UDP port of the simulated Net F/T sensor's RDT server (on the configuration's
    /// loopback address, 127.0.0.1 by default); 0 disables it. Overrides netft.port of the
    /// configuration (default 49152, the Net F/T's port).
    #[arg(long, value_name = "PORT")]
    netft_port: Option<u16>,
}

/// The controller and its two endpoints.
struct RobotSim {
    robot: Kuka<PegInHole>,
    fri: Fri,
    netft: Option<NetftEndpoint>,
}

impl Node for RobotSim {
    const NAME: &'static str = "robot-sim";
    type Args = Args;
    type Counters = RobotSimCounters;
    type Prepared = (RobotSimConfig, Kuka<PegInHole>);

    fn prepare(args: Args) -> Result<Self::Prepared, Error> {
        let mut cfg: RobotSimConfig = config::load_validated(args.config.as_deref(), Self::NAME)?;
        cfg.remote = args.remote.unwrap_or(cfg.remote);
        cfg.bind = args.bind.unwrap_or(cfg.bind);
        cfg.netft.port = args.netft_port.unwrap_or(cfg.netft.port);
        let scenario: Scenario = config::load_or_builtin(
            cfg.scenario.as_deref(),
            teleimp_sim::PEG_IN_HOLE_TOML,
            "configs/scenarios/peg_in_hole.toml",
        )?;
        let robot = cfg.kuka(scenario)?;
        Ok((cfg, robot))
    }

    fn open(ctx: &Context, _: &ProcessArgs, (cfg, robot): Self::Prepared) -> Result<Self, Error> {
        let mut fri = Fri::open(ctx, &cfg)?;
        let netft = NetftEndpoint::open(&ctx.name, &cfg.netft)?;
        fri.start();
        Ok(Self { robot, fri, netft })
    }

    /// Until the next measurement is due.
    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        Ok(self.fri.wait(max))
    }

    /// One wake-up per cycle, at the tick: the answer to the last measurement is read, the
    /// cycle closed and the robot stepped, the F/T sensor sampled, and the next measurement
    /// goes out.
    fn on_wake(&mut self) -> Result<(), Error> {
        if let Some((trace, end)) = self.fri.close(&mut self.robot)? {
            if let Some(ft) = self.netft.as_mut() {
                ft.cycle(&self.robot.sim);
            }
            self.fri.publish(trace, &end, &self.robot)?;
        }
        self.fri.send(&mut self.robot);
        Ok(())
    }

    fn ticks(&self) -> u64 {
        self.robot.session().counters().measurements
    }

    /// The KRL program ended (the remote asked for a clean stop): FRI is closed.
    fn finished(&self) -> bool {
        self.robot.program().ended()
    }

    fn counters(&self) -> RobotSimCounters {
        self.fri.counters(&self.robot, self.netft.as_ref())
    }

    fn summary(&self) -> String {
        let c = self.counters();
        let netft = self.netft.as_ref().map(|ft| format!("\n{}", ft.summary()));
        format!(
            "stopped after {} measurements: {} answered in time, {} late, {} missing, {} bad, {} \
             overruns, {} drops to monitor mode{}",
            c.measurements,
            c.answers_ok,
            c.late,
            c.missing,
            c.bad_answers,
            c.overruns,
            c.drops_to_monitor,
            netft.unwrap_or_default()
        )
    }
}

fn main() -> std::process::ExitCode {
    node::run::<RobotSim>("robot-sim: a simulated KUKA LWR 4+ speaking FRI v1 on loopback")
}
