//! site-link: one site's end of the link between the two sites of a graph (the operator's
//! and the robot's). It relays the services of the link file between this site's iceoryx2
//! domain and the other site over zenoh, with iceoryx2's own tunnel (iceoryx2-link +
//! iceoryx2-link-tunnel over the zenoh carrier): no protocol of ours is on the wire.
//!
//! - QoS: the tunnel carries a service's name and types, not its settings; a site that
//!   does not hold a service would get a mirror with iceoryx2's defaults (a buffer of 2:
//!   bursts lost). So this process holds every crossing service with its ipc-types QoS
//!   (a second node: the tunnel exports only services other nodes hold) before the tunnel
//!   looks, and both ends bridge the same settings.
//! - Wake-ups: the tunnel wakes on what arrives from zenoh but not on local publications,
//!   so the process also waits on its own subscribers of this site's crossing services
//!   (their publishers notify them): a sample crosses when it is published, nothing polls.
//! - Time: link/clock crosses both ways at 10 Hz (clock.rs). Every sample that arrives is
//!   reported on link/arrivals with its stamps moved to this host's clock: the
//!   operator-to-robot delay per sample.

mod args;
mod arrivals;
mod clock;
mod zenoh;

use std::time::Duration;

use iceoryx2::prelude::FileDescriptorBased;

use ipc_types::services::{LINK_ARRIVALS, LINK_CLOCK};
use ipc_types::{monotonic_ns, LinkArrival, LinkCounters};
use teleimp_nodes::tap::{self, Tap};
use teleimp_runtime::node::{self, Error, Node};
use teleimp_runtime::{Context, ProcessArgs, Publisher};

use args::Args;
use arrivals::Imported;
use clock::Clock;

/// How often the tunnel compares the two sites' services (a new publisher, a restarted
/// site), and how often the clocks are compared.
const DISCOVER_PERIOD_NS: u64 = 500_000_000;
const CLOCK_PERIOD_NS: u64 = 100_000_000;

struct SiteLink {
    link: zenoh::Tunnelled,
    wake: zenoh::Wake,
    exported: Vec<Box<dyn Tap>>,
    imported: Vec<Imported>,
    clock: Clock,
    arrivals: Publisher<LinkArrival>,
    end_ns: Option<u64>,
    next_discover: u64,
    next_clock: u64,
    c: LinkCounters,
}

impl Node for SiteLink {
    const NAME: &'static str = "link";
    type Args = Args;
    type Counters = LinkCounters;
    type Prepared = args::Prepared;

    fn prepare(args: Args) -> Result<Self::Prepared, Error> {
        args::prepare(args)
    }

    fn open(
        ctx: &Context,
        _: &ProcessArgs,
        (args, plan, site, file): Self::Prepared,
    ) -> Result<Self, Error> {
        // Hold every crossing service with its own QoS before the tunnel looks.
        let (mut exported, mut imported) = (Vec::new(), Vec::new());
        for c in &plan.services {
            if c.from == site {
                exported.push(
                    tap::subscribe(ctx, &c.spec).ok_or("a crossing service of unknown type")??,
                );
            } else {
                imported.push(Imported::open(ctx, &c.spec)?);
            }
        }
        let clock = Clock::new(ctx.publisher(&LINK_CLOCK)?, ctx.subscriber(&LINK_CLOCK)?);
        let (link, wake) = zenoh::tunnel(ctx, &plan, &args.listen, &args.connect)?;
        let names = |from: &str| {
            plan.exported_by(from)
                .map(|s| s.name)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let (out, inn) = (names(&site), names(plan.other(&site)));
        let (name, f, l, k) = (
            &ctx.name,
            file.display(),
            args.listen.join(" "),
            args.connect.join(" "),
        );
        println!("{name}: site '{site}' of {f}, {l} -> {k}; out: {out}; in: {inn}");
        Ok(Self {
            link,
            wake,
            exported,
            imported,
            clock,
            arrivals: ctx.publisher(&LINK_ARRIVALS)?,
            end_ns: args.seconds.map(|s| monotonic_ns() + (s * 1e9) as u64),
            next_discover: 0,
            next_clock: 0,
            c: LinkCounters::default(),
        })
    }

    /// Until the tunnel's wake-up, a local sample to export, a link/clock message, or the
    /// next discovery or clock message is due. Every pass handles all of them.
    fn wait(&mut self, max: Duration) -> Result<bool, Error> {
        // SAFETY: only the number is read; the descriptor stays owned by its listener.
        let mut fds = vec![unsafe { self.wake.file_descriptor().native_handle() }];
        fds.push(self.clock.input.raw_fd());
        fds.extend(self.exported.iter().map(|t| t.raw_fd()));
        let now = monotonic_ns();
        let due = self.next_discover.min(self.next_clock).saturating_sub(now);
        teleimp_runtime::wait_any_readable(&fds, max.min(Duration::from_nanos(due)))?;
        Ok(true)
    }

    fn on_wake(&mut self) -> Result<(), Error> {
        let c = &mut self.c;
        c.wakes += 1;
        // Until a look finds nothing: see Subscriber::settle_events (the zenoh threads
        // notify while this drains).
        let read = |_| {};
        while (self.wake.try_wait(read))
            .map_err(|e| format!("cannot read the tunnel's wake-up: {e:?}"))?
            > 0
        {}
        for t in self.exported.iter_mut() {
            t.settle()?;
            c.exported += t.drain(&mut |_, _, _| {})? as u64;
        }
        let now = monotonic_ns();
        if now >= self.next_discover {
            self.next_discover = now + DISCOVER_PERIOD_NS;
            (self.link.discover()).map_err(|e| format!("the tunnel's discovery failed: {e:?}"))?;
            c.bridged = !self.link.bridges().empty() as u64;
        }
        if now >= self.next_clock {
            self.next_clock = now + CLOCK_PERIOD_NS;
            self.clock.send(now, c)?;
        }
        (self.link.propagate()).map_err(|e| format!("the tunnel failed to move samples: {e:?}"))?;
        let now = monotonic_ns();
        self.clock.receive(now, c)?;
        let estimate = self.clock.estimate(now);
        arrivals::report(&mut self.imported, &self.arrivals, now, estimate, c)?;
        c.synchronised = estimate.is_some() as u64;
        if let Some(e) = estimate {
            c.round_trip_us = e.round_trip_ns / 1000;
            c.offset_ahead_us = e.offset_ns.max(0) as u64 / 1000;
            c.offset_behind_us = (-e.offset_ns).max(0) as u64 / 1000;
        }
        Ok(())
    }

    fn finished(&self) -> bool {
        self.end_ns.is_some_and(|e| monotonic_ns() >= e)
    }

    fn ticks(&self) -> u64 {
        self.c.wakes
    }

    fn counters(&self) -> LinkCounters {
        self.c
    }

    fn summary(&self) -> String {
        let c = &self.c;
        format!(
            "stopped: {} samples out, {} in ({} missing, {} reordered), clock {} sent {} \
             received",
            c.exported, c.imported, c.gaps, c.reordered, c.clock_sent, c.clock_received
        )
    }
}

fn main() -> std::process::ExitCode {
    node::run::<SiteLink>("site-link: one site's end of the link between a graph's two sites")
}
