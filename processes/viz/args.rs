//! viz's flags, checked before it joins the graph.

use std::net::IpAddr;

use teleimp_runtime::config::Range;
use teleimp_runtime::node::Error;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// WebSocket port (Foxglove: Open connection, Foxglove WebSocket, ws://127.0.0.1:PORT).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Address to listen on; anything but loopback needs --allow-remote.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: IpAddr,
    /// Listen on a non-loopback --host (the graph's data to anyone who can reach it).
    #[arg(long)]
    pub allow_remote: bool,
    /// At most this many samples a second per channel, Hz (0..10000).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Ellipsoid axis length per unit of stiffness, m per (N/m).
    #[arg(long, default_value_t = 2e-4)]
    pub ellipsoid_scale: f64,
    /// Arrow length per newton of interaction force, m/N.
    #[arg(long, default_value_t = 0.01)]
    pub force_scale: f64,
    /// Stop after this many seconds (default: at SIGINT/SIGTERM).
    #[arg(long)]
    pub seconds: Option<f64>,
}

impl Args {
    pub fn check(&self) -> Result<(), Error> {
        Range::above(0.0, 10_000.0, "Hz").flag("rate", self.rate)?;
        if !(self.ellipsoid_scale > 0.0 && self.force_scale > 0.0) {
            return Err("--ellipsoid-scale and --force-scale must be positive".into());
        }
        if let Some(s) = self.seconds {
            Range::above(0.0, 1e6, "s").flag("seconds", s)?;
        }
        if !self.host.is_loopback() && !self.allow_remote {
            let host = self.host;
            return Err(
                format!("--host {host}: not a loopback address (add --allow-remote)").into(),
            );
        }
        Ok(())
    }
}
