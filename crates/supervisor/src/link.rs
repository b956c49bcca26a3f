//! Link files: which services of a graph split over two sites cross between them, and
//! which site publishes each. Both sites' graph files name the same link file (`[graph]
//! link`), so what crosses is declared once; `teleimp up --check` checks it with the
//! graph, and `teleimp link` relays exactly these services.

use std::path::{Path, PathBuf};

use ipc_types::services::{validate_site, ServiceSpec, ALL, HEARTBEAT, LINK_ARRIVALS, LINK_CLOCK};
use serde::Deserialize;
use teleimp_config::{self as config, ConfigError};

/// The largest link file read (the shipped one is under 2 kB).
pub const LINK_CAP: config::SizeCap = config::SizeCap {
    bytes: 64 << 10,
    what: "a link file",
};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkFile {
    sites: Vec<String>,
    service: Vec<ServiceEntry>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct ServiceEntry {
    name: String,
    from: String,
}

/// One service that crosses: its spec (name, type, QoS) and the site that publishes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Crossing {
    pub spec: ServiceSpec,
    pub from: String,
}

/// A checked link file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Link {
    pub origin: PathBuf,
    /// The two sites.
    pub sites: [String; 2],
    pub services: Vec<Crossing>,
}

impl Link {
    /// The other site than `site` (which must be one of the two).
    pub fn other(&self, site: &str) -> &str {
        if self.sites[0] == site {
            &self.sites[1]
        } else {
            &self.sites[0]
        }
    }

    /// The services `site` publishes to the other site.
    pub fn exported_by<'a>(&'a self, site: &'a str) -> impl Iterator<Item = &'a ServiceSpec> {
        self.services
            .iter()
            .filter(move |c| c.from == site)
            .map(|c| &c.spec)
    }
}

/// Loads and checks the link file `path`.
pub fn load(path: &Path) -> Result<Link, ConfigError> {
    let file: LinkFile = config::load_capped(path, LINK_CAP)?;
    check(file, path)
}

/// Services that never cross: each site has its own heartbeats (its supervisor watches
/// them), and the link's own services are the link's business.
const LOCAL_ONLY: [&ServiceSpec; 3] = [&HEARTBEAT, &LINK_CLOCK, &LINK_ARRIVALS];

fn check(file: LinkFile, origin: &Path) -> Result<Link, ConfigError> {
    let bad = |key: String, reason: String| config::invalid(origin, key, reason);
    let sites: [String; 2] = file.sites.clone().try_into().map_err(|_| {
        bad(
            "sites".into(),
            format!("a link joins two sites, not {}", file.sites.len()),
        )
    })?;
    for (i, s) in sites.iter().enumerate() {
        if s.is_empty() {
            return Err(bad(format!("sites[{i}]"), "a site needs a name".into()));
        }
        validate_site(s).map_err(|r| bad(format!("sites[{i}]"), r.to_string()))?;
    }
    if sites[0] == sites[1] {
        return Err(bad("sites".into(), format!("'{}' twice", sites[0])));
    }
    if file.service.is_empty() {
        return Err(bad(
            "service".into(),
            "the link has no [[service]]: nothing would cross".into(),
        ));
    }
    let mut services = Vec::new();
    for (i, e) in file.service.iter().enumerate() {
        let Some(spec) = ALL.iter().find(|s| s.name == e.name) else {
            let known: Vec<&str> = ALL
                .iter()
                .filter(|s| !LOCAL_ONLY.iter().any(|l| l.name == s.name))
                .map(|s| s.name)
                .collect();
            return Err(bad(
                format!("service[{i}].name"),
                format!(
                    "'{}' is not a service of the graph (it has: {})",
                    e.name,
                    known.join(", ")
                ),
            ));
        };
        if LOCAL_ONLY.iter().any(|l| l.name == spec.name) {
            return Err(bad(
                format!("service[{i}].name"),
                format!("'{}' stays on its site", e.name),
            ));
        }
        if services.iter().any(|c: &Crossing| c.spec.name == spec.name) {
            return Err(bad(
                format!("service[{i}].name"),
                format!("'{}' is listed twice", e.name),
            ));
        }
        if !sites.contains(&e.from) {
            return Err(bad(
                format!("service[{i}].from"),
                format!(
                    "'{}' is not one of the sites ({}, {})",
                    e.from, sites[0], sites[1]
                ),
            ));
        }
        services.push(Crossing {
            spec: *spec,
            from: e.from.clone(),
        });
    }
    Ok(Link {
        origin: origin.to_path_buf(),
        sites,
        services,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Link, ConfigError> {
        let origin = Path::new("t.link.toml");
        check(config::parse(text, origin)?, origin)
    }

    #[test]
    fn the_shipped_link_file_is_valid() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/graphs/two_sites.link.toml");
        let link = load(&path).unwrap();
        assert_eq!(link.sites, ["operator".to_string(), "robot".to_string()]);
        let names: Vec<_> = link.exported_by("operator").map(|s| s.name).collect();
        assert!(names.contains(&"sensors/mocap") && names.contains(&"estimator/stiffness"));
        assert_eq!(link.other("robot"), "operator");
    }

    #[test]
    fn every_mistake_names_its_key() {
        let ok = "sites = [\"a\", \"b\"]\n[[service]]\nname = \"sensors/mocap\"\nfrom = \"a\"\n";
        assert!(parse(ok).is_ok());
        for (text, key, says) in [
            (ok.replace("\"a\", \"b\"", "\"a\""), "sites", "two sites"),
            (ok.replace("\"a\", \"b\"", "\"a\", \"a\""), "sites", "twice"),
            (ok.replace("\"b\"", "\"b/c\""), "sites[1]", "contains '/'"),
            (
                ok.replace("sensors/mocap", "sensors/imu"),
                "service[0].name",
                "not a service",
            ),
            (
                ok.replace("sensors/mocap", "system/heartbeat"),
                "service[0].name",
                "stays",
            ),
            (
                ok.replace("from = \"a\"", "from = \"c\""),
                "service[0].from",
                "not one of",
            ),
            (
                format!("{ok}[[service]]\nname = \"sensors/mocap\"\nfrom = \"b\"\n"),
                "service[1].name",
                "twice",
            ),
            (
                "sites = [\"a\", \"b\"]\nservice = []\n".to_string(),
                "service",
                "nothing",
            ),
        ] {
            let e = parse(&text).unwrap_err();
            assert_eq!(e.key, key, "{text}");
            assert!(e.reason.contains(says), "{text}: {}", e.reason);
        }
    }
}
