//! [`Peer`]: whom a UDP endpoint takes datagrams from, as a configuration value.

use std::fmt;
use std::net::{IpAddr, SocketAddr};
use std::str::FromStr;

use serde::{Deserialize, Deserializer};

/// One address and port (`"127.0.0.1:49939"`, `"[::1]:49939"`), or every port of one
/// address (`"192.168.0.20"`: a KUKA controller or a Net F/T client configured by its IP,
/// whose source port is its own business). A datagram from anyone else is foreign.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Peer {
    pub ip: IpAddr,
    pub port: Option<u16>,
}

impl Peer {
    /// Every port of `ip`.
    pub const fn ip(ip: IpAddr) -> Self {
        Self { ip, port: None }
    }

    /// Whether a datagram from `from` is this peer's. An IPv4 peer also matches its
    /// IPv4-mapped IPv6 form (a dual-stack socket reports that).
    pub fn accepts(&self, from: SocketAddr) -> bool {
        let ip = match from.ip() {
            IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(IpAddr::V6(v6), IpAddr::V4),
            v4 => v4,
        };
        ip == self.ip && self.port.is_none_or(|p| p == from.port())
    }
}

impl From<SocketAddr> for Peer {
    fn from(a: SocketAddr) -> Self {
        Self {
            ip: a.ip(),
            port: Some(a.port()),
        }
    }
}

/// Text that is neither ADDR:PORT nor ADDR.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PeerError(pub String);

impl fmt::Display for PeerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.0;
        write!(
            f,
            "'{s}' is neither ADDR:PORT nor ADDR (e.g. 127.0.0.1:49939 or 127.0.0.1)"
        )
    }
}

impl std::error::Error for PeerError {}

impl FromStr for Peer {
    type Err = PeerError;

    fn from_str(s: &str) -> Result<Self, PeerError> {
        if let Ok(a) = s.parse::<SocketAddr>() {
            return Ok(a.into());
        }
        let bare = s.trim_start_matches('[').trim_end_matches(']');
        (bare.parse::<IpAddr>())
            .map(Self::ip)
            .map_err(|_| PeerError(s.to_string()))
    }
}

impl fmt::Display for Peer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.port {
            Some(p) => write!(f, "{}", SocketAddr::new(self.ip, p)),
            None => write!(f, "{} (any port)", self.ip),
        }
    }
}

impl<'de> Deserialize<'de> for Peer {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn an_address_and_port_accepts_only_that_sender() {
        let p: Peer = "127.0.0.1:49939".parse().unwrap();
        assert!(p.accepts(addr("127.0.0.1:49939")));
        assert!(!p.accepts(addr("127.0.0.1:49940")));
        assert!(!p.accepts(addr("127.0.0.2:49939")));
        assert!(p.accepts(addr("[::ffff:127.0.0.1]:49939")));
    }

    #[test]
    fn an_address_alone_accepts_any_port_of_it() {
        let p: Peer = "127.0.0.1".parse().unwrap();
        assert!(p.accepts(addr("127.0.0.1:1")));
        assert!(!p.accepts(addr("127.0.0.3:1")));
        let v6: Peer = "[::1]".parse().unwrap();
        assert!(v6.accepts(addr("[::1]:5")));
        assert!(!v6.accepts(addr("127.0.0.1:5")));
    }

    #[test]
    fn bad_text_is_refused_with_the_forms_it_takes() {
        let e = "localhost:1".parse::<Peer>().unwrap_err();
        assert!(e.to_string().contains("ADDR:PORT nor ADDR"), "{e}");
        assert!("127.0.0.1:99999".parse::<Peer>().is_err());
    }
}
