//! `teleimp replay`: publishes the samples of a recording on their services, in file order
//! (the recorder's receive order), each at its original time relative to the first
//! (publish_time, the sample's stamp) divided by --speed, so the estimator and the solvers
//! run on recorded input.
//!
//! The file is read once completely before anything is published: a truncated or damaged
//! file is refused with its reason, not half replayed. The samples go out as recorded
//! except for header.seq, which the replay's publisher numbers itself (like any publisher;
//! the recorded numbering is in the file), so --loop keeps seq increasing. Heartbeats are
//! not replayed unless selected explicitly: they would announce processes that are not
//! running.

use std::collections::HashMap;
use std::path::PathBuf;

use ipc_types::clock::sleep_until_ns;
use ipc_types::services::{ServiceSpec, ALL, HEARTBEAT};
use ipc_types::{monotonic_ns, process_state, ReplayCounters, Sample, SampleVisitor};
use teleimp_recording::{scan, Reader, Selection};
use teleimp_runtime::{shutdown, Context, HeartbeatSender, IceoryxError, Publisher};

type Error = Box<dyn std::error::Error>;

#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The recording (MCAP, written by `teleimp record`).
    file: PathBuf,
    /// Time scale: 2 replays twice as fast as recorded.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Services to replay, names without the graph prefix; '*' stands for any text.
    /// Default: every recorded service except system/heartbeat.
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    services: Vec<String>,
    /// Start again at the end, until SIGINT/SIGTERM.
    #[arg(long = "loop")]
    repeat: bool,
    /// Heartbeat name (the supervisor passes the graph's process name).
    #[arg(long, default_value = "replay")]
    name: String,
}

/// A publisher of any sample type, fed with sample bytes.
trait Sink {
    fn send(&self, sample: &[u8]) -> Result<(), IceoryxError>;
}

struct TypedSink<T: Sample>(Publisher<T>);

impl<T: Sample> Sink for TypedSink<T> {
    fn send(&self, sample: &[u8]) -> Result<(), IceoryxError> {
        self.0.send(bytemuck::pod_read_unaligned(sample))
    }
}

struct Publish<'a> {
    ctx: &'a Context,
    spec: &'a ServiceSpec,
}

impl SampleVisitor for Publish<'_> {
    type Output = Result<Box<dyn Sink>, IceoryxError>;

    fn visit<T: Sample>(self) -> Self::Output {
        Ok(Box::new(TypedSink::<T>(
            self.ctx.publisher::<T>(self.spec)?,
        )))
    }
}

/// The service a recorded topic is published on: its entry in `ALL`, or for a service
/// outside it (recorded after it appeared) the QoS of `ALL`'s services at 1 kHz.
fn spec_for(
    topic: &str,
    sample: &'static ipc_types::schema::StructDesc,
) -> Result<ServiceSpec, Error> {
    if let Some(spec) = ALL.iter().find(|s| s.name == topic) {
        if spec.sample.name != sample.name {
            return Err(format!(
                "'{topic}' was recorded with {} samples, but the service carries {}",
                sample.name, spec.sample.name
            )
            .into());
        }
        return Ok(*spec);
    }
    Ok(ServiceSpec {
        // Bounded: one per recorded topic.
        name: Box::leak(topic.to_string().into_boxed_str()),
        sample: *sample,
        rate_hz: 1000,
        history: 1,
        buffer: 1000,
        ..ipc_types::services::ROBOT_STATE
    })
}

pub fn run(args: ReplayArgs, prefix: &str) -> Result<(), Error> {
    if !(args.speed > 0.0 && args.speed <= 1e6) {
        return Err(format!("--speed must be within 0..=1e6 (got {})", args.speed).into());
    }
    let selection = Selection::new(&args.services)?;
    let selected = |topic: &str| {
        if args.services.is_empty() {
            topic != HEARTBEAT.name
        } else {
            selection.matches(topic)
        }
    };
    let plan = scan(&args.file, &selection)?;
    let channels: Vec<_> = plan.channels.iter().filter(|(t, _)| selected(t)).collect();
    if channels.is_empty() {
        return Err(format!(
            "{}: no recorded service is selected (recorded: {})",
            args.file.display(),
            plan.channels.keys().cloned().collect::<Vec<_>>().join(", ")
        )
        .into());
    }
    let p0 = channels
        .iter()
        .map(|(_, c)| c.first_publish_time)
        .min()
        .unwrap_or(0);
    let p1 = channels
        .iter()
        .map(|(_, c)| c.last_publish_time)
        .max()
        .unwrap_or(0);
    let total: u64 = channels.iter().map(|(_, c)| c.messages).sum();

    let ctx = Context::new(&args.name, prefix)?;
    let mut heartbeat = HeartbeatSender::new(&ctx, 0)?;
    let mut sinks: HashMap<String, Box<dyn Sink>> = HashMap::new();
    println!(
        "{}: {} into graph '{prefix}', {total} messages over {:.3} s at speed {}{}:",
        args.name,
        args.file.display(),
        p1.saturating_sub(p0) as f64 * 1e-9,
        args.speed,
        if args.repeat { ", looping" } else { "" }
    );
    for (topic, c) in &channels {
        let spec = spec_for(topic, c.sample)?;
        let sink = ipc_types::visit_sample_type(
            c.sample.name,
            Publish {
                ctx: &ctx,
                spec: &spec,
            },
        )
        .ok_or_else(|| format!("'{topic}': no sample type {}", c.sample.name))??;
        sinks.insert(topic.to_string(), sink);
        println!(
            "  {topic:<22} {:<18} {:>9} messages",
            c.sample.name, c.messages
        );
    }

    let mut counters = ReplayCounters::default();
    let mut ticks = 0u64;
    // A bar for one pass (a looping replay has no end to show).
    let mut progress = crate::progress::Progress::new(total as f64, !args.repeat && total > 1000);
    'passes: loop {
        counters.passes += 1;
        let start = monotonic_ns();
        for m in Reader::open_selected(&args.file, selection.clone())? {
            let m = m?;
            let Some(sink) = sinks.get(&*m.service) else {
                continue;
            };
            let due = start + (m.publish_time.saturating_sub(p0) as f64 / args.speed) as u64;
            // Sleep in slices: heartbeats go on and a stop request is seen within 50 ms.
            loop {
                if shutdown::requested() {
                    break 'passes;
                }
                heartbeat.maybe_send(process_state::RUNNING, ticks, counters)?;
                let now = monotonic_ns();
                if now >= due {
                    break;
                }
                sleep_until_ns(due.min(now + 50_000_000));
            }
            sink.send(m.bytes())?;
            progress.advance(1.0, "replaying");
            ticks += 1;
            counters.published += 1;
        }
        if !args.repeat {
            break;
        }
    }
    progress.finish();
    heartbeat.send_now(process_state::STOPPING, ticks, counters)?;
    println!(
        "{}: published {} messages in {} pass(es)",
        args.name, counters.published, counters.passes
    );
    Ok(())
}
