//! Where site-link's other end is: the endpoints (loopback unless --allow-remote), the
//! zenoh configuration that talks to them alone, the tunnel, and the link file of the
//! graph.

use std::path::PathBuf;

use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_backend::WakeService;
use iceoryx2_link_tunnel::Tunnel;
use ipc_types::services::{full_name, LINK_CLOCK};
use teleimp_runtime::{iceoryx_config, Context};
use teleimp_supervisor::graph::GRAPH_ENV;
use teleimp_supervisor::link::Link as Plan;

/// iceoryx2's tunnel over zenoh, and its wake-up on what arrives.
pub type Tunnelled = Link<ipc::Service, Tunnel<ZenohCarrier>>;
pub type Wake = iceoryx2::port::listener::Listener<WakeService>;

/// The tunnel between this site's domain and the other site: its own node (the tunnel
/// exports only what other nodes hold), the services of `plan` and link/clock alone.
pub fn tunnel(
    ctx: &Context,
    plan: &Plan,
    listen: &[String],
    connect: &[String],
) -> Result<(Tunnelled, Wake), Error> {
    let config = iceoryx_config(&ctx.prefix)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(&format!("{}-tunnel", ctx.name))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| format!("cannot create the tunnel's node: {e:?}"))?;
    let carrier = ZenohCarrier::create(zenoh_config(listen, connect)?)
        .map_err(|e| format!("cannot open the zenoh session: {e:?}"))?;
    let mut crossing: Vec<String> = (plan.services.iter())
        .map(|c| full_name(&ctx.prefix, &c.spec))
        .collect();
    crossing.push(full_name(&ctx.prefix, &LINK_CLOCK));
    let mut link = Link::new(node, Tunnel::new(carrier, &config))
        .with_filter(move |n: &ServiceName| crossing.iter().any(|c| c == n.as_str()));
    let wake =
        (link.listener()).map_err(|e| format!("cannot create the tunnel's wake-up: {e:?}"))?;
    Ok((link, wake))
}

type Error = Box<dyn std::error::Error>;

/// The link file of the graph this process was started from.
pub fn link_of_graph() -> Result<PathBuf, Error> {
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
pub fn check_endpoint(endpoint: &str, allow_remote: bool) -> Result<(), String> {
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
pub fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, Error> {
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
