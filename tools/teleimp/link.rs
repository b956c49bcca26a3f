//! `teleimp link`: one site's end of the link between the two sites of a graph (the
//! operator's and the robot's). It relays the services of the link file between this
//! site's iceoryx2 domain and the other site over zenoh, with iceoryx2's own tunnel
//! (iceoryx2-link + iceoryx2-link-tunnel over the zenoh carrier): no protocol of ours is
//! on the wire.
//!
//! - QoS: the tunnel carries a service's name and types, not its settings; a site that
//!   does not hold a service would get a mirror with iceoryx2's defaults (a buffer of 2:
//!   bursts lost). So this process holds every crossing service with its ipc-types QoS
//!   (a second node: the tunnel exports only services other nodes hold) before the tunnel
//!   looks, and both ends bridge the same settings.
//! - Wake-ups: the tunnel wakes on what arrives from zenoh but not on local publications,
//!   so the process also waits on its own subscribers of this site's crossing services
//!   (their publishers notify them): a sample crosses when it is published, nothing polls.
//! - Time: link/clock crosses both ways at 10 Hz; each message echoes the last one
//!   received, so each end gets the round trip and the other host's clock offset
//!   (teleimp_runtime::peer_clock). Every sample that arrives is reported on link/arrivals
//!   with its stamps moved to this host's clock: the operator-to-robot delay per sample.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use ipc_types::services::{full_name, ALL, LINK_ARRIVALS, LINK_CLOCK, SITE_ENV};
use ipc_types::{monotonic_ns, process_state, LinkArrival, LinkClock, LinkCounters};
use teleimp_runtime::peer_clock::{Exchange, PeerClock};
use teleimp_runtime::{iceoryx_config, shutdown, Context, HeartbeatSender};
use teleimp_supervisor::graph::GRAPH_ENV;

use crate::tap;

type Error = Box<dyn std::error::Error>;

#[derive(Args, Debug)]
pub struct LinkArgs {
    /// zenoh endpoint to listen on for the other site (repeatable), e.g.
    /// tcp/127.0.0.1:7447.
    #[arg(long)]
    listen: Vec<String>,
    /// zenoh endpoint of the other site's link to connect to (repeatable); retried until
    /// it answers, and again whenever the connection drops.
    #[arg(long)]
    connect: Vec<String>,
    /// Endpoints on addresses other than loopback (the graph's samples to anyone who can
    /// reach them; zenoh's TLS or a VPN is then the user's business).
    #[arg(long)]
    allow_remote: bool,
    /// The link file (default: the [graph] link of the graph file `teleimp up` started
    /// this process from, $TELEIMP_GRAPH).
    #[arg(long)]
    link: Option<PathBuf>,
    /// Stop after this many seconds (default: at SIGINT/SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// Heartbeat name (the supervisor passes the graph's process name).
    #[arg(long, default_value = "link")]
    name: String,
}

/// How often the tunnel compares the two sites' services (a new publisher, a restarted
/// site), and how often the clocks are compared.
const DISCOVER_PERIOD_NS: u64 = 500_000_000;
const CLOCK_PERIOD_NS: u64 = 100_000_000;
/// The clock estimate is the best exchange of this window; without one in it, the sites
/// are not synchronised.
const CLOCK_WINDOW_NS: u64 = 5_000_000_000;

pub fn run(args: LinkArgs, prefix: &str) -> Result<(), Error> {
    let site = std::env::var(SITE_ENV).unwrap_or_default();
    let link_file = match &args.link {
        Some(p) => p.clone(),
        None => link_of_graph()?,
    };
    let plan = teleimp_supervisor::link::load(&link_file)?;
    if !plan.sites.contains(&site) {
        return Err(format!(
            "this process's site is '{site}' ({SITE_ENV} or --site), not one of {}'s: {}, {}",
            link_file.display(),
            plan.sites[0],
            plan.sites[1]
        )
        .into());
    }
    if args.listen.is_empty() && args.connect.is_empty() {
        return Err("give --listen or --connect (or both): where the other site is".into());
    }
    for e in args.listen.iter().chain(&args.connect) {
        check_endpoint(e, args.allow_remote)?;
    }
    let end_ns = match args.seconds {
        Some(s) if s > 0.0 && s <= 1e6 => Some(monotonic_ns() + (s * 1e9) as u64),
        Some(s) => return Err(format!("--seconds {s}: must be within 0..1e6").into()),
        None => None,
    };

    let ctx = Context::new(&args.name, prefix)?;
    let mut heartbeat = HeartbeatSender::new(&ctx, 0)?;
    // Hold every crossing service with its own QoS before the tunnel looks.
    let (mut exported, mut imported) = (Vec::new(), Vec::new());
    for c in &plan.services {
        let t = tap::subscribe(&ctx, &c.spec).ok_or("a crossing service of unknown type")??;
        let index = ALL.iter().position(|s| s.name == c.spec.name).unwrap_or(0) as u64;
        if c.from == site {
            exported.push(t);
        } else {
            imported.push((index, t, tap::SeqGaps::default()));
        }
    }
    let clock_out = ctx.publisher::<LinkClock>(&LINK_CLOCK)?;
    let clock_in = ctx.subscriber::<LinkClock>(&LINK_CLOCK)?;
    let arrivals = ctx.publisher::<ipc_types::LinkArrival>(&LINK_ARRIVALS)?;

    let config = iceoryx_config(prefix)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(&format!("{}-tunnel", args.name))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("cannot create the tunnel's node: {e:?}"))?;
    let carrier = ZenohCarrier::create(zenoh_config(&args.listen, &args.connect)?)
        .map_err(|e| format!("cannot open the zenoh session: {e:?}"))?;
    let mut crossing: Vec<String> = plan
        .services
        .iter()
        .map(|c| full_name(prefix, &c.spec))
        .collect();
    crossing.push(full_name(prefix, &LINK_CLOCK));
    let mut link = Link::new(node, Tunnel::new(carrier, &config))
        .with_filter(move |n: &ServiceName| crossing.iter().any(|c| c == n.as_str()));
    let wake = link
        .listener()
        .map_err(|e| format!("cannot create the tunnel's wake-up: {e:?}"))?;

    // SAFETY (both): only the numbers are read; the descriptors stay owned by their ports.
    let mut fds = vec![
        unsafe { wake.file_descriptor().native_handle() },
        clock_in.raw_fd(),
    ];
    fds.extend(exported.iter().map(|t| t.raw_fd()));
    if fds.len() > 8 {
        return Err(format!(
            "{}: at most 6 services may cross from one site",
            link_file.display()
        )
        .into());
    }
    println!(
        "{}: site '{site}' of {}, {} -> {}; out: {}; in: {}",
        args.name,
        link_file.display(),
        args.listen.join(" "),
        args.connect.join(" "),
        plan.exported_by(&site)
            .map(|s| s.name)
            .collect::<Vec<_>>()
            .join(", "),
        plan.exported_by(plan.other(&site))
            .map(|s| s.name)
            .collect::<Vec<_>>()
            .join(", "),
    );

    let sender = monotonic_ns() ^ ((std::process::id() as u64) << 40) | 1;
    let mut clock = PeerClock::new(CLOCK_WINDOW_NS);
    let mut last_in: Option<(LinkClock, u64)> = None;
    let mut c = LinkCounters::default();
    let (mut next_discover, mut next_clock) = (0, 0);
    while !shutdown::requested() && end_ns.is_none_or(|e| monotonic_ns() < e) {
        let now = monotonic_ns();
        let due = next_discover.min(next_clock).min(now + 100_000_000);
        teleimp_runtime::wait_any_readable(&fds, Duration::from_nanos(due.saturating_sub(now)))?;
        c.wakes += 1;
        // Until a look finds nothing: see Subscriber::settle_events (the zenoh threads
        // notify while this drains).
        while wake
            .try_wait(|_| {})
            .map_err(|e| format!("cannot read the tunnel's wake-up: {e:?}"))?
            > 0
        {}
        for t in exported.iter_mut() {
            t.settle()?;
            c.exported += t.drain(&mut |_, _, _| {})? as u64;
        }
        let now = monotonic_ns();
        if now >= next_discover {
            next_discover = now + DISCOVER_PERIOD_NS;
            link.discover()
                .map_err(|e| format!("the tunnel's discovery failed: {e:?}"))?;
            c.bridged = !link.bridges().empty() as u64;
        }
        if now >= next_clock {
            next_clock = now + CLOCK_PERIOD_NS;
            let estimate = clock.estimate(now);
            let mut m = LinkClock {
                sender,
                offset_ns: estimate.map_or(0, |e| e.offset_ns),
                round_trip_ns: estimate.map_or(0, |e| e.round_trip_ns),
                ..Default::default()
            };
            if let Some((peer, received)) = last_in {
                (m.echo_sender, m.echo_sent_ns, m.echo_received_ns) =
                    (peer.sender, peer.header.stamp_ns, received);
            }
            m.header.stamp_ns = monotonic_ns();
            m.header.origin_ns = m.header.stamp_ns;
            clock_out.publish(m)?;
            c.clock_sent += 1;
        }
        link.propagate()
            .map_err(|e| format!("the tunnel failed to move samples: {e:?}"))?;

        let now = monotonic_ns();
        clock_in.receive_all(|m| {
            if m.sender == sender {
                return;
            }
            c.clock_received += 1;
            last_in = Some((*m, now));
            // The other end echoes one of ours: one full exchange.
            if m.echo_sender == sender {
                clock.add(Exchange {
                    t1: m.echo_sent_ns,
                    t2: m.echo_received_ns,
                    t3: m.header.stamp_ns,
                    t4: now,
                });
            }
        })?;
        let estimate = clock.estimate(now);
        for (index, t, seq) in imported.iter_mut() {
            let mut failed = None;
            c.imported += t.drain(&mut |publisher, h, _| {
                seq.check(publisher, h.seq);
                let mut a = LinkArrival {
                    service: *index,
                    sample_seq: h.seq,
                    sample_stamp_ns: h.stamp_ns,
                    sample_origin_ns: h.origin_ns,
                    offset_ns: estimate.map_or(0, |e| e.offset_ns),
                    round_trip_ns: estimate.map_or(0, |e| e.round_trip_ns),
                    ..Default::default()
                };
                a.header.stamp_ns = now;
                a.header.origin_ns = estimate.map_or(0, |e| e.to_here(h.origin_ns));
                if let Err(e) = arrivals.publish(a) {
                    failed = Some(e);
                }
            })? as u64;
            if let Some(e) = failed {
                return Err(e.into());
            }
        }
        (c.gaps, c.reordered) = imported
            .iter()
            .fold((0, 0), |(m, o), (_, _, s)| (m + s.missing, o + s.older));
        c.synchronised = estimate.is_some() as u64;
        if let Some(e) = estimate {
            c.round_trip_us = e.round_trip_ns / 1000;
            c.offset_ahead_us = e.offset_ns.max(0) as u64 / 1000;
            c.offset_behind_us = (-e.offset_ns).max(0) as u64 / 1000;
        }
        heartbeat.maybe_send(process_state::RUNNING, c.wakes, c)?;
    }
    heartbeat.send_now(process_state::STOPPING, c.wakes, c)?;
    println!(
        "{}: stopped: {} samples out, {} in ({} missing, {} reordered), clock {} sent {} \
         received",
        args.name, c.exported, c.imported, c.gaps, c.reordered, c.clock_sent, c.clock_received
    );
    Ok(())
}

/// The link file of the graph this process was started from.
fn link_of_graph() -> Result<PathBuf, Error> {
    let graph = std::env::var_os(GRAPH_ENV).ok_or(
        "no --link, and not started by `teleimp up` ($TELEIMP_GRAPH unset): which link file?",
    )?;
    let graph = PathBuf::from(graph);
    let g = teleimp_supervisor::graph::load(Some(&graph), 0)?;
    let link = g
        .link
        .ok_or_else(|| format!("{}: no [graph] link", graph.display()))?;
    Ok(link.origin)
}

/// A zenoh endpoint `proto/address[#config]`: its address must be loopback unless
/// `allow_remote`.
fn check_endpoint(endpoint: &str, allow_remote: bool) -> Result<(), String> {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return Err(format!(
            "endpoint '{endpoint}': not PROTOCOL/ADDRESS (e.g. tcp/127.0.0.1:7447)"
        ));
    };
    if !["tcp", "udp", "tls", "quic", "unixsock-stream"].contains(&proto) {
        return Err(format!(
            "endpoint '{endpoint}': protocol '{proto}' is not one of tcp, udp, tls, quic, \
             unixsock-stream"
        ));
    }
    if proto == "unixsock-stream" || allow_remote {
        return Ok(());
    }
    let address = rest.split('#').next().unwrap_or(rest);
    match address.parse::<std::net::SocketAddr>() {
        Ok(a) if a.ip().is_loopback() => Ok(()),
        Ok(a) => Err(format!(
            "endpoint '{endpoint}': {} is not a loopback address (add --allow-remote)",
            a.ip()
        )),
        Err(_) => Err(format!(
            "endpoint '{endpoint}': '{address}' is not IP:PORT (a host name needs \
             --allow-remote)"
        )),
    }
}

/// A zenoh peer that talks only to the endpoints given: no multicast scouting, no gossip
/// (nothing leaves loopback unless an endpoint says so), connections retried within a
/// second after a drop.
fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, Error> {
    let mut z = zenoh::Config::default();
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_default();
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        // Any timeout but 0 makes a peer connect in the background, retrying until the
        // other site answers (0 would try once).
        ("connect/timeout_ms", "-1".into()),
        ("connect/exit_on_failure", "false".into()),
        (
            "connect/retry",
            "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}".into(),
        ),
    ] {
        z.insert_json5(key, &value)
            .map_err(|e| format!("zenoh configuration {key} = {value}: {e}"))?;
    }
    Ok(z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_loopback_unless_allowed() {
        assert!(check_endpoint("tcp/127.0.0.1:7447", false).is_ok());
        assert!(check_endpoint("tcp/[::1]:7447", false).is_ok());
        assert!(check_endpoint("tcp/10.0.0.2:7447", false)
            .unwrap_err()
            .contains("--allow-remote"));
        assert!(check_endpoint("tcp/10.0.0.2:7447", true).is_ok());
        assert!(check_endpoint("tcp/robot.lab:7447", false).is_err());
        assert!(check_endpoint("carrier-pigeon/127.0.0.1:1", false).is_err());
        assert!(check_endpoint("127.0.0.1:7447", false).is_err());
    }

    #[test]
    fn the_zenoh_configuration_is_accepted() {
        let z = zenoh_config(&["tcp/127.0.0.1:7447".into()], &[]).unwrap();
        assert!(format!("{z:?}").contains("127.0.0.1:7447"));
    }
}
