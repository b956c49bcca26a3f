//! The services the recorder takes: a tap per service with the gaps in each publisher's
//! seq, opened for every service of `ipc_types::services::ALL` the selection names (created
//! if no process has yet, so no publisher's first samples are missed) and, once a second,
//! for the graph's other services of a known sample type that appeared later.

use std::collections::{BTreeMap, HashSet};

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use ipc_types::monotonic_ns;
use ipc_types::services::{full_name, ServiceSpec};
use teleimp_nodes::tap::{self, SeqGaps, Tap};
use teleimp_recording::{cdr, Selection};
use teleimp_runtime::{Context, IceoryxError};

use crate::writer::{Batch, Closed, Entry, Writer};
use crate::Error;

/// One recorded service.
pub struct Tapped {
    pub topic: String,
    tap: Box<dyn Tap>,
    pub seq: SeqGaps,
    pub received: u64,
}

/// Every recorded service, and the ones seen and not recorded.
#[derive(Default)]
pub struct Taps {
    pub list: Vec<Tapped>,
    known: HashSet<String>,
    refused: HashSet<String>,
}

impl Taps {
    /// Records `spec` from now on: its channel to the writer, then its tap.
    pub fn add(&mut self, ctx: &Context, spec: &ServiceSpec, w: &Writer) -> Result<(), Error> {
        let tap = tap::subscribe(ctx, spec)
            .ok_or_else(|| format!("{}: no sample type {}", spec.name, spec.sample.name))??;
        let full = full_name(&ctx.prefix, spec);
        let mut metadata = BTreeMap::new();
        metadata.insert("service".to_string(), full.clone());
        metadata.insert("prefix".to_string(), ctx.prefix.clone());
        metadata.insert("type".to_string(), format!("teleimp::{}", spec.sample.name));
        if spec.rate_hz > 0 {
            metadata.insert("rate_hz".to_string(), spec.rate_hz.to_string());
        }
        let sample = ipc_types::SAMPLE_TYPES
            .iter()
            .find(|d| d.name == spec.sample.name)
            .expect("a visited type is in SAMPLE_TYPES");
        w.add_service(spec.name, sample, metadata)?;
        self.known.insert(full);
        self.list.push(Tapped {
            topic: spec.name.to_string(),
            tap,
            seq: SeqGaps::default(),
            received: 0,
        });
        Ok(())
    }

    /// Every sample waiting, stamped with the time it was taken (log_time), into `batch`.
    pub fn drain(&mut self, batch: &mut Batch) -> Result<u64, IceoryxError> {
        let mut n = 0;
        for (i, t) in self.list.iter_mut().enumerate() {
            let seq = &mut t.seq;
            let taken = t.tap.drain(&mut |publisher, h, bytes| {
                // Each sample's own receive time: one stamp per drain came before the
                // samples published during the drain (MCAP doctor: publish_time after
                // log_time).
                let log_time = monotonic_ns();
                seq.check(publisher, h.seq);
                let start = batch.bytes.len();
                cdr::frame_into(bytes, &mut batch.bytes);
                batch.entries.push(Entry {
                    tap: i as u32,
                    log_time,
                    publish_time: h.stamp_ns,
                    seq: h.seq,
                    start,
                    len: batch.bytes.len() - start,
                });
            })? as u64;
            t.received += taken;
            n += taken;
        }
        Ok(n)
    }

    /// The closing record's table: each topic's seq gaps and samples received.
    pub fn closing(&self) -> BTreeMap<String, String> {
        let mut closing = BTreeMap::new();
        for t in &self.list {
            closing.insert(format!("{} seq_gaps", t.topic), t.seq.missing.to_string());
            closing.insert(format!("{} received", t.topic), t.received.to_string());
        }
        closing
    }

    /// Samples missing from the publishers' sequences so far.
    pub fn gaps(&self) -> u64 {
        self.list.iter().map(|t| t.seq.missing).sum()
    }

    /// Opens the selected services of the graph that appeared since the last look; says
    /// which (and once, which it cannot record).
    pub fn discover(
        &mut self,
        ctx: &Context,
        config: &iceoryx2::config::Config,
        selection: &Selection,
        w: &Writer,
    ) -> Result<(), Error> {
        for spec in unrecorded(config, &ctx.prefix, selection, &self.known)? {
            let full = full_name(&ctx.prefix, &spec);
            match self.add(ctx, &spec, w) {
                Ok(()) => println!("{}: recording {full} too ({})", ctx.name, spec.sample.name),
                Err(e) => {
                    if self.refused.insert(full.clone()) {
                        eprintln!("{}: cannot record {full}: {e}", ctx.name);
                    }
                    self.known.insert(full);
                }
            }
        }
        Ok(())
    }

    /// The closed recording's files, then per service the messages, their rate and the seq gaps,
    /// then the losses.
    pub fn table(&self, closed: &Closed, dropped: u64) -> String {
        let total: u64 = closed.stats.iter().map(|s| s.messages).sum();
        let bytes: u64 = (closed.files.iter())
            .filter_map(|f| std::fs::metadata(f).ok())
            .map(|m| m.len())
            .sum();
        let names: Vec<_> = closed
            .files
            .iter()
            .map(|f| f.display().to_string())
            .collect();
        let mut text = format!("{total} messages, {bytes} bytes in {}\n", names.join(", "));
        let head = ("SERVICE", "TYPE", "MESSAGES", "RATE Hz", "SEQ GAPS");
        text += &format!(
            "  {:<22} {:<18} {:>9} {:>10} {:>9}\n",
            head.0, head.1, head.2, head.3, head.4
        );
        for (s, t) in closed.stats.iter().zip(&self.list) {
            let (topic, sample, n, rate) = (&s.topic, s.sample.name, s.messages, s.rate_hz());
            let gaps = t.seq.missing;
            text += &format!("  {topic:<22} {sample:<18} {n:>9} {rate:>10.1} {gaps:>9}\n");
        }
        let gaps = self.gaps();
        let losses = gaps + dropped;
        text + &format!(
            "  losses: {losses} ({gaps} seq gaps, {dropped} dropped by a full writer queue)"
        )
    }
}

/// Pub/sub services of the graph that are not recorded yet, carry a known sample type and
/// are selected: a spec built from the service's own QoS (so opening it asks for nothing
/// more than it has).
fn unrecorded(
    config: &iceoryx2::config::Config,
    prefix: &str,
    selection: &Selection,
    known: &HashSet<String>,
) -> Result<Vec<ServiceSpec>, Error> {
    let mut found = Vec::new();
    ipc::Service::list(config, |details| {
        let s = &details.static_details;
        let full = s.name().as_str().to_string();
        if known.contains(&full) {
            return CallbackProgression::Continue;
        }
        let topic = if prefix.is_empty() {
            Some(full.as_str())
        } else {
            full.strip_prefix(prefix).and_then(|t| t.strip_prefix('/'))
        };
        let (Some(topic), MessagingPattern::PublishSubscribe(ps)) = (topic, s.messaging_pattern())
        else {
            return CallbackProgression::Continue;
        };
        if !selection.matches(topic) {
            return CallbackProgression::Continue;
        }
        let payload = &ps.message_type_details().payload;
        let type_name = payload.type_name().to_string();
        let desc = type_name
            .strip_prefix("teleimp::")
            .and_then(|n| ipc_types::SAMPLE_TYPES.iter().find(|d| d.name == n));
        if let Some(desc) = desc.filter(|d| d.size == payload.size()) {
            found.push(ServiceSpec {
                // Bounded: each service is discovered once per recorder.
                name: Box::leak(topic.to_string().into_boxed_str()),
                sample: *desc,
                rate_hz: 0,
                history: ps.history_size(),
                buffer: ps.subscriber_max_buffer_size(),
                max_publishers: ps.max_publishers(),
                max_subscribers: ps.max_subscribers(),
                max_nodes: ps.max_nodes(),
            });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("cannot list the services of graph '{prefix}': {e:?}"))?;
    Ok(found)
}
