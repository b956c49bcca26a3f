//! The offset between this host's CLOCK_MONOTONIC and another host's, from timestamped
//! message exchanges (the NTP on-wire scheme, RFC 5905 section 8): t1 sent here, t2
//! received there, t3 sent there, t4 received here give
//!
//!   offset     = ((t2 - t1) + (t3 - t4)) / 2      (there minus here)
//!   round trip = (t4 - t1) - (t3 - t2)
//!
//! and the offset is off by at most half the round trip (all of it one way). [`PeerClock`]
//! keeps the exchanges of a sliding window and answers with the one of the least round
//! trip (the least bound), as NTP's clock filter does. Pure: the caller brings the stamps.

use std::collections::VecDeque;

/// One exchange's four stamps, ns: t1 and t4 on this host's clock, t2 and t3 on the other's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exchange {
    pub t1: u64,
    pub t2: u64,
    pub t3: u64,
    pub t4: u64,
}

impl Exchange {
    /// The other clock minus this one, ns.
    pub fn offset_ns(&self) -> i64 {
        let there_minus_here = |there: u64, here: u64| there as i128 - here as i128;
        ((there_minus_here(self.t2, self.t1) + there_minus_here(self.t3, self.t4)) / 2) as i64
    }

    /// The time on the wire, both ways, ns; None for stamps that cannot be (a reply before
    /// its request on either host, or a negative round trip).
    pub fn round_trip_ns(&self) -> Option<u64> {
        let here = self.t4.checked_sub(self.t1)?;
        let there = self.t3.checked_sub(self.t2)?;
        here.checked_sub(there)
    }
}

/// An estimate: the offset (the other clock minus this one) and the round trip it came
/// from, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Estimate {
    pub offset_ns: i64,
    pub round_trip_ns: u64,
}

impl Estimate {
    /// A time `there_ns` of the other host on this host's clock (0 stays 0: not set).
    pub fn to_here(&self, there_ns: u64) -> u64 {
        if there_ns == 0 {
            return 0;
        }
        (there_ns as i128 - self.offset_ns as i128).max(0) as u64
    }
}

/// The exchanges of the last `window_ns` (by t4) and the best of them.
#[derive(Debug, Clone)]
pub struct PeerClock {
    window_ns: u64,
    exchanges: VecDeque<(Exchange, u64)>,
}

impl PeerClock {
    pub fn new(window_ns: u64) -> Self {
        Self {
            window_ns,
            exchanges: VecDeque::new(),
        }
    }

    /// Adds an exchange; false (and ignored) if its stamps cannot be.
    pub fn add(&mut self, e: Exchange) -> bool {
        let Some(rtt) = e.round_trip_ns() else {
            return false;
        };
        self.exchanges.push_back((e, rtt));
        self.expire(e.t4);
        true
    }

    fn expire(&mut self, now_ns: u64) {
        while let Some((old, _)) = self.exchanges.front() {
            if now_ns.saturating_sub(old.t4) > self.window_ns {
                self.exchanges.pop_front();
            } else {
                break;
            }
        }
    }

    /// The estimate of the least round trip among the exchanges of the window before
    /// `now_ns`; None without one (never synchronised, or the other host silent for the
    /// whole window).
    pub fn estimate(&mut self, now_ns: u64) -> Option<Estimate> {
        self.expire(now_ns);
        self.exchanges
            .iter()
            .min_by_key(|(_, rtt)| *rtt)
            .map(|(e, rtt)| Estimate {
                offset_ns: e.offset_ns(),
                round_trip_ns: *rtt,
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An exchange with the other clock `offset` ahead, `out` ns on the way there, `hold`
    /// ns there and `back` ns on the way back, starting at t1.
    fn exchange(t1: u64, offset: i64, out: u64, hold: u64, back: u64) -> Exchange {
        let there = |here: u64| (here as i64 + offset) as u64;
        Exchange {
            t1,
            t2: there(t1 + out),
            t3: there(t1 + out + hold),
            t4: t1 + out + hold + back,
        }
    }

    #[test]
    fn symmetric_delays_give_the_offset_exactly() {
        for offset in [0, 1_000_000_007, -3_000_000_001] {
            let e = exchange(10_000_000_000, offset, 20_000_000, 55_000_000, 20_000_000);
            assert_eq!(e.offset_ns(), offset);
            assert_eq!(e.round_trip_ns(), Some(40_000_000));
        }
    }

    #[test]
    fn the_error_is_at_most_half_the_round_trip_and_the_least_round_trip_wins() {
        let offset = 123_456_789;
        let mut clock = PeerClock::new(5_000_000_000);
        let mut x = 0x9e37_79b9_7f4a_7c15_u64;
        let mut rand = |n: u64| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x % n
        };
        let mut round_trips = Vec::new();
        for i in 0..50u64 {
            let (out, back) = (15_000_000 + rand(10_000_000), 15_000_000 + rand(10_000_000));
            let e = exchange(
                1_000_000_000 + i * 100_000_000,
                offset,
                out,
                rand(100_000_000),
                back,
            );
            let err = (e.offset_ns() - offset).unsigned_abs();
            assert!(err <= e.round_trip_ns().unwrap() / 2, "{err}");
            assert!(clock.add(e));
            round_trips.push(e.round_trip_ns().unwrap());
        }
        let best = clock.estimate(6_000_000_000).unwrap();
        // The window (5 s before t = 6 s) holds the exchanges from t1 = 1.0 s on: all 50.
        assert_eq!(best.round_trip_ns, *round_trips.iter().min().unwrap());
        assert!((best.offset_ns - offset).unsigned_abs() <= best.round_trip_ns / 2);
        // Times of the other host come back to this one's.
        assert_eq!(
            best.to_here((5_000_000_000i64 + best.offset_ns) as u64),
            5_000_000_000
        );
        assert_eq!(best.to_here(0), 0);
    }

    #[test]
    fn impossible_stamps_are_refused_and_old_ones_expire() {
        let mut clock = PeerClock::new(1_000_000_000);
        let mut e = exchange(1_000, 0, 10, 5, 10);
        e.t4 = 500;
        assert_eq!(e.round_trip_ns(), None);
        assert!(!clock.add(e));
        assert!(clock.estimate(1_000).is_none());
        assert!(clock.add(exchange(1_000, 0, 10, 5, 10)));
        assert!(clock.estimate(2_000).is_some());
        assert!(clock.estimate(2_000_000_000).is_none());
    }
}
