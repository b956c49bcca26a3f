//! ping-pong: one side of `teleimp latency --baseline`, the bare loop the graph's loop is
//! compared with: a plain iceoryx2 round trip at 1 kHz between two processes (started by
//! `teleimp latency` in a private domain). The ping side publishes a sample every
//! millisecond on an absolute schedule and waits up to 0.9 ms for the pong side's answer;
//! its exit summary is the round trips' statistics as JSON (teleimp_latency::baseline).

use std::time::Duration;

use clap::ValueEnum;
use ipc_types::{monotonic_ns, JointTarget, NoCounters};
use teleimp_latency::baseline::{Report, PING, PONG};
use teleimp_latency::Stats;
use teleimp_runtime::clock::SampleClock;
use teleimp_runtime::config::Range;
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, ProcessArgs, Publisher, Subscriber};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    Ping,
    Pong,
}

#[derive(clap::Args, Debug)]
struct Args {
    #[arg(long, value_enum)]
    role: Role,
    /// How long this side runs, s (0..=3600).
    #[arg(long)]
    seconds: f64,
}

struct PingPong {
    role: Role,
    rx: Subscriber<JointTarget>,
    tx: Publisher<JointTarget>,
    clock: SampleClock,
    end: u64,
    trips: Vec<u64>,
    missing: u64,
    answered: u64,
}

impl Node for PingPong {
    const NAME: &'static str = "ping-pong";
    type Args = Args;
    type Counters = NoCounters;
    type Prepared = Args;

    fn prepare(args: Args) -> Result<Args, Error> {
        Range::above(0.0, 3600.0, "s").flag("seconds", args.seconds)?;
        Ok(args)
    }

    fn open(ctx: &Context, _: &ProcessArgs, args: Args) -> Result<Self, Error> {
        let (rx, tx) = match args.role {
            Role::Ping => (&PONG, &PING),
            Role::Pong => (&PING, &PONG),
        };
        let now = monotonic_ns();
        let mut clock = SampleClock::new(1000.0, now + 1_000_000);
        // A ping that could not go out in its millisecond is skipped, not sent late.
        clock.max_backlog_ns = 0;
        Ok(Self {
            role: args.role,
            rx: ctx.subscriber(rx)?,
            tx: ctx.publisher(tx)?,
            clock,
            end: now + (args.seconds * 1e9) as u64,
            trips: Vec::with_capacity((args.seconds * 1000.0) as usize + 1),
            missing: 0,
            answered: 0,
        })
    }

    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        Ok(match self.role {
            Role::Ping => self.clock.wait_at_most(max).is_some(),
            Role::Pong => teleimp_runtime::wait_any_readable(&[self.rx.raw_fd()], max)?,
        })
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        if self.role == Role::Pong {
            if let Some(s) = self.rx.latest()? {
                self.tx.publish(s)?;
                self.answered += 1;
            }
            return Ok(());
        }
        let t0 = monotonic_ns();
        let mut s = JointTarget::default();
        s.header.origin_ns = t0;
        self.tx.publish(s)?;
        let deadline = t0 + 900_000;
        loop {
            let now = monotonic_ns();
            if now >= deadline {
                self.missing += 1;
                break;
            }
            let fd = [self.rx.raw_fd()];
            teleimp_runtime::wait_any_readable(&fd, Duration::from_nanos(deadline - now))?;
            if self.rx.latest()?.is_some_and(|r| r.header.origin_ns == t0) {
                self.trips.push(monotonic_ns() - t0);
                break;
            }
        }
        Ok(())
    }

    fn finished(&self) -> bool {
        monotonic_ns() >= self.end
    }

    fn ticks(&self) -> u64 {
        self.trips.len() as u64 + self.missing + self.answered
    }

    fn counters(&self) -> NoCounters {
        NoCounters
    }

    fn summary(&self) -> String {
        if self.role == Role::Pong {
            return format!("answered {} pings", self.answered);
        }
        let report = Report {
            round_trip: Stats::of(self.trips.clone()),
            missing: self.missing,
        };
        serde_json::to_string(&report).unwrap_or_else(|e| format!("no report: {e}"))
    }
}

fn main() -> std::process::ExitCode {
    node::run::<PingPong>("ping-pong: one side of teleimp latency's bare iceoryx2 baseline")
}
