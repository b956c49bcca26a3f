//! link/clock: the exchange that gives each end the round trip and the other host's clock
//! offset (teleimp_runtime::peer_clock). Each message echoes the last one received.

use ipc_types::{monotonic_ns, LinkClock, LinkCounters};
use teleimp_runtime::peer_clock::{Estimate, Exchange, PeerClock};
use teleimp_runtime::{IceoryxError, Publisher, Subscriber};

/// The clock estimate is the best exchange of this window; without one in it, the sites
/// are not synchronised.
const WINDOW_NS: u64 = 5_000_000_000;

pub struct Clock {
    out: Publisher<LinkClock>,
    pub input: Subscriber<LinkClock>,
    /// This end's id: its own messages come back through the tunnel and are not echoed.
    sender: u64,
    peer: PeerClock,
    last_in: Option<(LinkClock, u64)>,
}

impl Clock {
    pub fn new(out: Publisher<LinkClock>, input: Subscriber<LinkClock>) -> Self {
        Self {
            out,
            input,
            sender: monotonic_ns() ^ ((std::process::id() as u64) << 40) | 1,
            peer: PeerClock::new(WINDOW_NS),
            last_in: None,
        }
    }

    pub fn estimate(&mut self, now: u64) -> Option<Estimate> {
        self.peer.estimate(now)
    }

    /// Publishes this end's message, echoing the last one received.
    pub fn send(&mut self, now: u64, c: &mut LinkCounters) -> Result<(), IceoryxError> {
        let estimate = self.peer.estimate(now);
        let mut m = LinkClock {
            sender: self.sender,
            offset_ns: estimate.map_or(0, |e| e.offset_ns),
            round_trip_ns: estimate.map_or(0, |e| e.round_trip_ns),
            ..Default::default()
        };
        if let Some((peer, received)) = self.last_in {
            (m.echo_sender, m.echo_sent_ns, m.echo_received_ns) =
                (peer.sender, peer.header.stamp_ns, received);
        }
        m.header.stamp_ns = monotonic_ns();
        m.header.origin_ns = m.header.stamp_ns;
        self.out.publish(m)?;
        c.clock_sent += 1;
        Ok(())
    }

    /// Takes the other end's messages; one that echoes ours is a full exchange.
    pub fn receive(&mut self, now: u64, c: &mut LinkCounters) -> Result<(), IceoryxError> {
        let (sender, peer, last_in) = (self.sender, &mut self.peer, &mut self.last_in);
        self.input.receive_all(|m| {
            if m.sender == sender {
                return;
            }
            c.clock_received += 1;
            *last_in = Some((*m, now));
            if m.echo_sender == sender {
                peer.add(Exchange {
                    t1: m.echo_sent_ns,
                    t2: m.echo_received_ns,
                    t3: m.header.stamp_ns,
                    t4: now,
                });
            }
        })?;
        Ok(())
    }
}
