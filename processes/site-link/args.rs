//! site-link's flags and what is checked before it joins the graph: this process's site
//! in the link file, the endpoints, the number of services that cross.

use std::path::PathBuf;

use ipc_types::services::SITE_ENV;
use teleimp_runtime::config::Range;
use teleimp_runtime::node::Error;
use teleimp_supervisor::link::Link as Plan;

use crate::zenoh;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// zenoh endpoint to listen on for the other site (repeatable), e.g.
    /// tcp/127.0.0.1:7447.
    #[arg(long)]
    pub listen: Vec<String>,
    /// zenoh endpoint of the other site's link to connect to (repeatable); retried until
    /// it answers, and again whenever the connection drops.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoints on addresses other than loopback (the graph's samples to anyone who can
    /// reach them; zenoh's TLS or a VPN is then the user's business).
    #[arg(long)]
    pub allow_remote: bool,
    /// The link file (default: the [graph] link of the graph file `teleimp up` started
    /// this process from, $TELEIMP_GRAPH).
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Stop after this many seconds (0..1e6; default: at SIGINT/SIGTERM).
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// The checked flags, the link file's plan, this site and the link file's path.
pub type Prepared = (Args, Plan, String, PathBuf);

pub fn prepare(args: Args) -> Result<Prepared, Error> {
    let site = std::env::var(SITE_ENV).unwrap_or_default();
    let file = match &args.link {
        Some(p) => p.clone(),
        None => zenoh::link_of_graph()?,
    };
    let plan = teleimp_supervisor::link::load(&file)?;
    if !plan.sites.contains(&site) {
        let (f, a, b) = (file.display(), &plan.sites[0], &plan.sites[1]);
        return Err(format!(
            "this process's site is '{site}' ({SITE_ENV} or --site), not one of {f}'s: {a}, {b}"
        )
        .into());
    }
    if args.listen.is_empty() && args.connect.is_empty() {
        return Err("give --listen or --connect (or both): where the other site is".into());
    }
    for e in args.listen.iter().chain(&args.connect) {
        zenoh::check_endpoint(e, args.allow_remote)?;
    }
    if let Some(s) = args.seconds {
        Range::above(0.0, 1e6, "s").flag("seconds", s)?;
    }
    // Two descriptors (the tunnel's wake-up, link/clock) besides the exported services.
    if plan.exported_by(&site).count() + 2 > teleimp_runtime::MAX_FDS {
        let most = teleimp_runtime::MAX_FDS - 2;
        return Err(format!(
            "{}: at most {most} services may cross from one site",
            file.display()
        )
        .into());
    }
    Ok((args, plan, site, file))
}
