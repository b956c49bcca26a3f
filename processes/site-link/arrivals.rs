//! link/arrivals: every sample that arrives from the other site, with its stamps moved to
//! this host's clock (the operator-to-robot delay per sample), and the gaps and reordering
//! in each publisher's seq.

use ipc_types::services::{ServiceSpec, ALL};
use ipc_types::{LinkArrival, LinkCounters};
use teleimp_nodes::tap::{self, SeqGaps, Tap};
use teleimp_runtime::peer_clock::Estimate;
use teleimp_runtime::{Context, Publisher};

use teleimp_runtime::node::Error;

/// One service that crosses to this site.
pub struct Imported {
    /// Its index in ALL (link/arrivals' service).
    index: u64,
    tap: Box<dyn Tap>,
    seq: SeqGaps,
}

impl Imported {
    pub fn open(ctx: &Context, spec: &ServiceSpec) -> Result<Self, Error> {
        let tap = tap::subscribe(ctx, spec).ok_or("a crossing service of unknown type")??;
        let index = ALL.iter().position(|s| s.name == spec.name).unwrap_or(0) as u64;
        Ok(Self {
            index,
            tap,
            seq: SeqGaps::default(),
        })
    }
}

/// Reports what arrived on `imported` since the last call (at `now`, with the clock
/// `estimate`) on `arrivals`; counts it in `c`.
pub fn report(
    imported: &mut [Imported],
    arrivals: &Publisher<LinkArrival>,
    now: u64,
    estimate: Option<Estimate>,
    c: &mut LinkCounters,
) -> Result<(), Error> {
    for i in imported.iter_mut() {
        let (index, seq) = (i.index, &mut i.seq);
        let mut failed = None;
        c.imported += i.tap.drain(&mut |publisher, h, _| {
            seq.check(publisher, h.seq);
            let mut a = LinkArrival {
                service: index,
                sample_seq: h.seq,
                sample_stamp_ns: h.stamp_ns,
                sample_origin_ns: h.origin_ns,
                offset_ns: estimate.map_or(0, |e| e.offset_ns),
                round_trip_ns: estimate.map_or(0, |e| e.round_trip_ns),
                ..Default::default()
            };
            a.header.stamp_ns = now;
            a.header.origin_ns = estimate.map_or(0, |e| e.to_here(h.origin_ns));
            failed = arrivals.publish(a).err().or(failed.take());
        })? as u64;
        if let Some(e) = failed {
            return Err(e.into());
        }
    }
    (c.gaps, c.reordered) =
        (imported.iter()).fold((0, 0), |(m, o), i| (m + i.seq.missing, o + i.seq.older));
    Ok(())
}
