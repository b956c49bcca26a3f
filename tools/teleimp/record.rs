//! `teleimp record`: every service of the graph into MCAP (RECORDING.md).
//!
//! The main thread subscribes to every service of `ipc_types::services::ALL` that the
//! patterns select (creating it if no process has yet, so no publisher's first samples are
//! missed), and once a second lists the graph's services to pick up others of a known
//! sample type that appeared later. It drains the subscribers on a WaitSet interval
//! (default 5 ms; each subscriber queue holds one second, see services.rs), stamps each
//! sample with the time it took it (log_time, never before the publisher's own stamp on
//! this machine's clock) and hands batches to the writer thread, which
//! owns the file: chunk closes, compression, flushes and rotations never delay the
//! draining. Losses are counted two ways: gaps in each publisher's seq (samples that were
//! overwritten before the recorder read them) and batches refused because the writer
//! thread fell behind (never blocks the drain).
//!
//! `--recover FILE` rebuilds a file whose recorder died; `--schemas` prints the ros2msg
//! schema of every sample type; `--export-msgs DIR` writes them as the ROS 2 package
//! teleimp_msgs.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use ipc_types::schema::StructDesc;
use ipc_types::services::{ServiceSpec, ALL};
use ipc_types::{monotonic_ns, process_state, RecorderCounters};
use teleimp_recording::schema::{self, ros2msg, schema_name};
use teleimp_recording::{cdr, recover, RecordingWriter, Selection, WriterOptions};
use teleimp_runtime::{config, iceoryx_config, shutdown, Context, HeartbeatSender, IceoryxError};

use crate::tap::{self, Tap};

use teleimp_supervisor::graph;

type Error = Box<dyn std::error::Error>;

#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// Output file; default recording-UNIXSECONDS.mcap in the working directory. With
    /// rotation the files are numbered: NAME-0000.mcap, NAME-0001.mcap, ...
    #[arg(long)]
    out: Option<PathBuf>,
    /// Services to record, names without the graph prefix; '*' stands for any text
    /// (e.g. 'sensors/*'). Default: every service.
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    services: Vec<String>,
    /// Start a new file once the current one holds this many bytes.
    #[arg(long)]
    rotate_size: Option<u64>,
    /// Start a new file once the current one spans this many seconds.
    #[arg(long)]
    rotate_seconds: Option<f64>,
    /// Close the chunk and hand the data to the OS this often, s: a killed recorder loses
    /// at most this much.
    #[arg(long, default_value_t = 1.0)]
    flush_seconds: f64,
    /// Stop after this many seconds (default: at SIGINT/SIGTERM, e.g. `teleimp down`).
    #[arg(long)]
    seconds: Option<f64>,
    /// How often the subscribers are drained, ms (a sample's log_time, when the recorder
    /// took it, is at most this much after its publish time).
    #[arg(long, default_value_t = 5)]
    drain_ms: u64,
    /// Write the chunks uncompressed (default zstd).
    #[arg(long)]
    no_compression: bool,
    /// The graph file to store in the metadata; the supervisor sets TELEIMP_GRAPH for the
    /// processes it starts.
    #[arg(long, env = graph::GRAPH_ENV)]
    graph: Option<PathBuf>,
    /// Heartbeat name (the supervisor passes the graph's process name).
    #[arg(long, default_value = "recorder")]
    name: String,
    /// Rebuild FILE, a recording without footer (its recorder died), into --out (default
    /// FILE-recovered.mcap) and say how much of it was kept.
    #[arg(long, value_name = "FILE")]
    recover: Option<PathBuf>,
    /// Print the ros2msg schema of every sample type (JSON) and exit.
    #[arg(long)]
    schemas: bool,
    /// Write the sample types as the ROS 2 interface package DIR/teleimp_msgs
    /// (package.xml, CMakeLists.txt, msg/*.msg) and exit. Built with colcon, it lets ROS 2
    /// nodes and `ros2 bag play` use the recordings (their schema names are
    /// teleimp_msgs/msg/NAME).
    #[arg(long, value_name = "DIR")]
    export_msgs: Option<PathBuf>,
}

pub fn run(args: RecordArgs, prefix: &str) -> Result<(), Error> {
    if args.schemas {
        return print_schemas();
    }
    if let Some(dir) = &args.export_msgs {
        return export_msgs(dir);
    }
    if let Some(input) = &args.recover {
        return recover_file(input, args.out.as_deref());
    }
    record(args, prefix)
}

fn print_schemas() -> Result<(), Error> {
    let types: Vec<_> = ipc_types::SAMPLE_TYPES
        .iter()
        .map(|d| {
            let services: Vec<_> = ALL
                .iter()
                .filter(|s| s.sample.name == d.name)
                .map(|s| s.name)
                .collect();
            serde_json::json!({
                "type": d.name,
                "schema_name": schema_name(d),
                "size": d.size,
                "schema": ros2msg(d),
                "services": services,
            })
        })
        .collect();
    println!("{}", serde_json::to_string_pretty(&types)?);
    Ok(())
}

fn export_msgs(dir: &Path) -> Result<(), Error> {
    let package = dir.join(schema::PACKAGE);
    let files = schema::package_files(env!("CARGO_PKG_VERSION"));
    for (relative, text) in &files {
        let path = package.join(relative);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("{}: cannot create the directory: {e}", parent.display()))?;
        }
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    println!(
        "teleimp record --export-msgs: wrote {} files of the ROS 2 package {} in {}",
        files.len(),
        schema::PACKAGE,
        package.display()
    );
    Ok(())
}

fn recover_file(input: &Path, out: Option<&Path>) -> Result<(), Error> {
    let output = match out {
        Some(o) => o.to_path_buf(),
        None => {
            let stem = input
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "recording".into());
            input.with_file_name(format!("{stem}-recovered.mcap"))
        }
    };
    let r = recover(input, &output)?;
    println!(
        "teleimp record --recover: {} ({} bytes) -> {}",
        input.display(),
        r.input_bytes,
        output.display()
    );
    match &r.stopped {
        None => println!("  the file was complete: everything copied"),
        Some(reason) => println!(
            "  read {} of {} bytes, stopped: {reason}",
            r.read_bytes, r.input_bytes
        ),
    }
    println!(
        "  kept {} messages, {} metadata records, {} attachments:",
        r.messages, r.metadata, r.attachments
    );
    println!("  {:<22} {:>9} {:>9}", "SERVICE", "MESSAGES", "SECONDS");
    for (topic, (n, _, _)) in &r.channels {
        println!("  {topic:<22} {n:>9} {:>9.3}", r.span_s(topic));
    }
    Ok(())
}

/// One sample handed to the writer thread; its message is `bytes[start..start + len]` of
/// the batch.
struct Entry {
    tap: u32,
    log_time: u64,
    publish_time: u64,
    seq: u64,
    start: usize,
    len: usize,
}

#[derive(Default)]
struct Batch {
    entries: Vec<Entry>,
    bytes: Vec<u8>,
}

enum ToWriter {
    Service {
        topic: String,
        sample: &'static StructDesc,
        metadata: BTreeMap<String, String>,
    },
    Batch(Batch),
    /// The recorder's closing metadata (losses), written just before the footer.
    Finish(BTreeMap<String, String>),
}

/// A service's tap, draining into a batch, with the gaps in each publisher's seq.
struct SeqTap {
    tap: Box<dyn Tap>,
    seq: tap::SeqGaps,
}

impl SeqTap {
    fn drain(&mut self, tap: u32, batch: &mut Batch) -> Result<usize, IceoryxError> {
        let seq = &mut self.seq;
        self.tap.drain(&mut |publisher, h, bytes| {
            // Each sample's own receive time: one stamp per drain came before the samples
            // published during the drain (MCAP doctor: publish_time after log_time).
            let log_time = monotonic_ns();
            seq.check(publisher, h.seq);
            let start = batch.bytes.len();
            cdr::frame_into(bytes, &mut batch.bytes);
            batch.entries.push(Entry {
                tap,
                log_time,
                publish_time: h.stamp_ns,
                seq: h.seq,
                start,
                len: batch.bytes.len() - start,
            });
        })
    }

    /// Samples missing from the publishers' sequences so far.
    fn gaps(&self) -> u64 {
        self.seq.missing
    }
}

/// What the writer thread reports to the main thread while it runs.
#[derive(Default)]
struct WriterProgress {
    written: AtomicU64,
    bytes: AtomicU64,
    files: AtomicU64,
    flushes: AtomicU64,
    failed: AtomicBool,
}

struct Tapped {
    topic: String,
    tap: SeqTap,
    received: u64,
}

fn writer_thread(
    mut writer: RecordingWriter,
    rx: mpsc::Receiver<ToWriter>,
    progress: Arc<WriterProgress>,
) -> Result<RecordingWriter, teleimp_recording::RecordingError> {
    let mut ids = Vec::new();
    let mut closing = None;
    let result = (|| {
        loop {
            let msg = match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => {
                    writer.tick(monotonic_ns())?;
                    progress.flushes.store(writer.flushes(), Ordering::Relaxed);
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => break,
            };
            match msg {
                ToWriter::Service {
                    topic,
                    sample,
                    metadata,
                } => ids.push(writer.add_service(&topic, sample, metadata)),
                ToWriter::Batch(b) => {
                    for e in &b.entries {
                        writer.write(
                            ids[e.tap as usize],
                            e.log_time,
                            e.publish_time,
                            e.seq as u32,
                            &b.bytes[e.start..e.start + e.len],
                        )?;
                    }
                    progress
                        .written
                        .fetch_add(b.entries.len() as u64, Ordering::Relaxed);
                    writer.tick(monotonic_ns())?;
                }
                ToWriter::Finish(m) => closing = Some(m),
            }
            progress.bytes.store(writer.bytes(), Ordering::Relaxed);
            progress
                .files
                .store(writer.files().len() as u64, Ordering::Relaxed);
            progress.flushes.store(writer.flushes(), Ordering::Relaxed);
        }
        if let Some(m) = closing {
            writer.write_metadata("teleimp/recorder", m)?;
        }
        Ok(())
    })();
    if result.is_err() {
        progress.failed.store(true, Ordering::Relaxed);
    }
    result.map(|()| writer)
}

fn check_args(a: &RecordArgs) -> Result<(), Error> {
    let positive = |v: Option<f64>, name: &str, max: f64| -> Result<(), Error> {
        match v {
            Some(x) if !(x > 0.0 && x <= max) => {
                Err(format!("--{name} must be within 0..={max} (got {x})").into())
            }
            _ => Ok(()),
        }
    };
    positive(a.rotate_seconds, "rotate-seconds", 1e6)?;
    positive(a.seconds, "seconds", 1e6)?;
    positive(Some(a.flush_seconds), "flush-seconds", 3600.0)?;
    if a.rotate_size == Some(0) {
        return Err("--rotate-size must be > 0".into());
    }
    if !(1..=200).contains(&a.drain_ms) {
        return Err("--drain-ms must be within 1..=200 (the subscriber queues hold 1 s)".into());
    }
    Ok(())
}

fn record(args: RecordArgs, prefix: &str) -> Result<(), Error> {
    check_args(&args)?;
    let selection = Selection::new(&args.services)?;
    let out = args.out.clone().unwrap_or_else(|| {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        PathBuf::from(format!("recording-{secs}.mcap"))
    });
    let metadata = metadata_records(prefix, args.graph.as_deref())?;
    let options = WriterOptions {
        compression: !args.no_compression,
        flush_interval_ns: (args.flush_seconds * 1e9) as u64,
        rotate_size: args.rotate_size,
        rotate_ns: args.rotate_seconds.map(|s| (s * 1e9) as u64),
        ..Default::default()
    };
    let writer = RecordingWriter::create(&out, options, metadata, monotonic_ns())?;

    let ctx = Context::new(&args.name, prefix)?;
    let mut heartbeat = HeartbeatSender::new(&ctx, 0)?;
    let config = iceoryx_config(prefix)?;
    // Ten seconds of batches (one per drain) before the drain starts refusing them.
    let capacity = (10_000 / args.drain_ms) as usize;
    let (tx, rx) = mpsc::sync_channel::<ToWriter>(capacity);
    let progress = Arc::new(WriterProgress::default());
    let thread_progress = progress.clone();
    let writer_handle = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || writer_thread(writer, rx, thread_progress))?;

    let mut taps: Vec<Tapped> = Vec::new();
    let mut known: HashSet<String> = HashSet::new();
    let result = (|| -> Result<(), Error> {
        for spec in ALL.iter().filter(|s| selection.matches(s.name)) {
            add_tap(&ctx, spec, prefix, &tx, &mut taps, &mut known)?;
        }
        if !args.services.is_empty() && taps.is_empty() {
            println!(
                "{}: no service of ipc_types::services::ALL matches {:?}; waiting for others",
                args.name, args.services
            );
        }
        println!(
            "{}: recording {} services of graph '{prefix}' into {} (flush every {} s, drain \
             every {} ms)",
            args.name,
            taps.len(),
            out.display(),
            args.flush_seconds,
            args.drain_ms
        );
        let graph = Watched {
            ctx: &ctx,
            config: &config,
            prefix,
            selection: &selection,
        };
        drain_loop(
            &args,
            &graph,
            &tx,
            &mut taps,
            &mut known,
            &mut heartbeat,
            &progress,
        )
    })();

    // The last samples, then the losses, then the footer.
    let mut dropped = 0;
    let mut batch = Batch::default();
    for (i, t) in taps.iter_mut().enumerate() {
        t.received += t.tap.drain(i as u32, &mut batch).unwrap_or(0) as u64;
    }
    if !batch.entries.is_empty() {
        let n = batch.entries.len() as u64;
        if tx.send(ToWriter::Batch(batch)).is_err() {
            dropped += n;
        }
    }
    let mut closing = BTreeMap::new();
    for t in &taps {
        closing.insert(format!("{} seq_gaps", t.topic), t.tap.gaps().to_string());
        closing.insert(format!("{} received", t.topic), t.received.to_string());
    }
    let _ = tx.send(ToWriter::Finish(closing));
    drop(tx);
    let writer = writer_handle
        .join()
        .map_err(|_| "the writer thread panicked")??;
    let stats = writer.stats().to_vec();
    let files = writer.finish()?;
    heartbeat.send_now(process_state::STOPPING, 0, ipc_types::NoCounters)?;
    result?;

    dropped += DROPPED.load(Ordering::Relaxed);
    let total: u64 = stats.iter().map(|s| s.messages).sum();
    let gaps: u64 = taps.iter().map(|t| t.tap.gaps()).sum();
    let bytes: u64 = files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum();
    println!(
        "{}: {total} messages, {bytes} bytes in {}",
        args.name,
        files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "  {:<22} {:<18} {:>9} {:>10} {:>9}",
        "SERVICE", "TYPE", "MESSAGES", "RATE Hz", "SEQ GAPS"
    );
    for (s, t) in stats.iter().zip(&taps) {
        let rate = s.rate_hz();
        println!(
            "  {:<22} {:<18} {:>9} {:>10.1} {:>9}",
            s.topic,
            s.sample.name,
            s.messages,
            rate,
            t.tap.gaps()
        );
    }
    println!(
        "  losses: {} ({gaps} seq gaps, {dropped} dropped by a full writer queue)",
        gaps + dropped
    );
    Ok(())
}

/// Messages refused because the writer thread's queue was full.
static DROPPED: AtomicU64 = AtomicU64::new(0);

fn add_tap(
    ctx: &Context,
    spec: &ServiceSpec,
    prefix: &str,
    tx: &SyncSender<ToWriter>,
    taps: &mut Vec<Tapped>,
    known: &mut HashSet<String>,
) -> Result<(), Error> {
    let tap = SeqTap {
        tap: tap::subscribe(ctx, spec)
            .ok_or_else(|| format!("{}: no sample type {}", spec.name, spec.sample.name))??,
        seq: tap::SeqGaps::default(),
    };
    let mut metadata = BTreeMap::new();
    let full = ipc_types::services::full_name(prefix, spec);
    metadata.insert("service".to_string(), full.clone());
    metadata.insert("prefix".to_string(), prefix.to_string());
    metadata.insert("type".to_string(), format!("teleimp::{}", spec.sample.name));
    if spec.rate_hz > 0 {
        metadata.insert("rate_hz".to_string(), spec.rate_hz.to_string());
    }
    tx.send(ToWriter::Service {
        topic: spec.name.to_string(),
        sample: ipc_types::SAMPLE_TYPES
            .iter()
            .find(|d| d.name == spec.sample.name)
            .expect("a visited type is in SAMPLE_TYPES"),
        metadata,
    })
    .map_err(|_| "the writer thread stopped")?;
    known.insert(full);
    taps.push(Tapped {
        topic: spec.name.to_string(),
        tap,
        received: 0,
    });
    Ok(())
}

/// Pub/sub services of the graph that are not recorded yet, carry a known sample type and
/// are selected: a spec built from the service's own QoS (so opening it asks for nothing
/// more than it has).
fn discover(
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

/// The graph the recorder watches: its node, the iceoryx2 configuration, the prefix and
/// which services to record.
struct Watched<'a> {
    ctx: &'a Context,
    config: &'a iceoryx2::config::Config,
    prefix: &'a str,
    selection: &'a Selection,
}

fn drain_loop(
    args: &RecordArgs,
    graph: &Watched,
    tx: &SyncSender<ToWriter>,
    taps: &mut Vec<Tapped>,
    known: &mut HashSet<String>,
    heartbeat: &mut HeartbeatSender,
    progress: &WriterProgress,
) -> Result<(), Error> {
    let Watched {
        ctx,
        config,
        prefix,
        selection,
    } = *graph;
    let waitset = ctx.waitset()?;
    let _drain = waitset
        .attach_interval(Duration::from_millis(args.drain_ms))
        .map_err(|e| format!("cannot attach an interval to the WaitSet: {e:?}"))?;
    let started = monotonic_ns();
    let stop_at = args.seconds.map(|s| started + (s * 1e9) as u64);
    let mut last_discovery = started;
    let mut refused_services: HashSet<String> = HashSet::new();
    let mut counters = RecorderCounters::default();
    let mut drains = 0u64;
    let mut gaps_reported = 0u64;
    teleimp_runtime::try_run_waitset(&waitset, Duration::from_millis(100), |_| {
        drains += 1;
        let mut batch = Batch::default();
        for (i, t) in taps.iter_mut().enumerate() {
            t.received += t.tap.drain(i as u32, &mut batch)? as u64;
        }
        let n = batch.entries.len() as u64;
        counters.received += n;
        if n > 0 {
            match tx.try_send(ToWriter::Batch(batch)) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    DROPPED.fetch_add(n, Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => {
                    return Err("the writer thread stopped (see its error below)".into())
                }
            }
        }
        if progress.failed.load(Ordering::Relaxed) {
            return Err("the writer thread failed".into());
        }
        let now = monotonic_ns();
        if now.saturating_sub(last_discovery) >= 1_000_000_000 {
            last_discovery = now;
            for spec in discover(config, prefix, selection, known)? {
                let full = ipc_types::services::full_name(prefix, &spec);
                match add_tap(ctx, &spec, prefix, tx, taps, known) {
                    Ok(()) => {
                        println!("{}: recording {full} too ({})", args.name, spec.sample.name)
                    }
                    Err(e) => {
                        if refused_services.insert(full.clone()) {
                            eprintln!("{}: cannot record {full}: {e}", args.name);
                        }
                        known.insert(full);
                    }
                }
            }
        }
        let gaps: u64 = taps.iter().map(|t| t.tap.gaps()).sum();
        if gaps > gaps_reported {
            eprintln!(
                "{}: {} samples lost before the recorder read them ({gaps} so far)",
                args.name,
                gaps - gaps_reported
            );
            gaps_reported = gaps;
        }
        counters.written = progress.written.load(Ordering::Relaxed);
        counters.seq_gaps = gaps;
        counters.dropped = DROPPED.load(Ordering::Relaxed);
        counters.services = taps.len() as u64;
        counters.bytes = progress.bytes.load(Ordering::Relaxed);
        counters.files = progress.files.load(Ordering::Relaxed);
        counters.flushes = progress.flushes.load(Ordering::Relaxed);
        heartbeat.maybe_send(process_state::RUNNING, drains, counters)?;
        if stop_at.is_some_and(|t| now >= t) {
            shutdown::request();
        }
        Ok(())
    })
}

/// Built-in defaults of the processes (what they run without --config).
const DEFAULT_CONFIGS: [(&str, &str); 4] = [
    (
        "configs/fri-bridge/default.toml",
        include_str!("../../configs/fri-bridge/default.toml"),
    ),
    (
        "configs/robot-sim/default.toml",
        include_str!("../../configs/robot-sim/default.toml"),
    ),
    (
        "configs/solvers/min_effort.toml",
        include_str!("../../configs/solvers/min_effort.toml"),
    ),
    (
        "configs/solvers/cms_cds.toml",
        include_str!("../../configs/solvers/cms_cds.toml"),
    ),
];

/// Where configs/operator/*.toml (the operator calibration) may be: next to the graph's
/// configs/graphs directory, under the working directory, or in the tree of the binary.
fn calibration_files(graph_dir: Option<&Path>) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = graph_dir.and_then(Path::parent) {
        dirs.push(d.join("operator"));
    }
    if let Ok(cwd) = std::env::current_dir() {
        dirs.push(cwd.join("configs/operator"));
    }
    if let Some(root) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent()?.parent()?.parent().map(Path::to_path_buf))
    {
        dirs.push(root.join("configs/operator"));
    }
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut files: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        if !files.is_empty() {
            files.sort();
            return files;
        }
    }
    Vec::new()
}

fn map(entries: &[(&str, String)]) -> BTreeMap<String, String> {
    entries
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

/// The metadata records of a recording (RECORDING.md): the run, the graph file, the
/// controller configurations, the robot URDF and the operator calibration.
fn metadata_records(
    prefix: &str,
    graph_file: Option<&Path>,
) -> Result<Vec<teleimp_recording::MetadataRecord>, Error> {
    let unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let run = map(&[
        ("prefix", prefix.to_string()),
        ("git_revision", env!("TELEIMP_GIT_REVISION").to_string()),
        ("teleimp_version", env!("CARGO_PKG_VERSION").to_string()),
        ("command", std::env::args().collect::<Vec<_>>().join(" ")),
        ("pid", std::process::id().to_string()),
        ("started_monotonic_ns", monotonic_ns().to_string()),
        ("started_unix_ns", unix_ns.to_string()),
        (
            "clock",
            "CLOCK_MONOTONIC ns; log_time = receive time at the recorder, publish_time = the \
             sample's stamp_ns"
                .into(),
        ),
    ]);

    let mut graph = BTreeMap::new();
    let mut configs: BTreeMap<String, String> = DEFAULT_CONFIGS
        .iter()
        .map(|(k, v)| (format!("{k} (built-in defaults)"), v.to_string()))
        .collect();
    let mut graph_dir = None;
    if let Some(path) = graph_file {
        let (text, dir) = if path == Path::new(graph::DEFAULT_GRAPH_NAME) {
            (graph::DEFAULT_GRAPH.to_string(), None)
        } else {
            let text =
                config::read_text(path, graph::GRAPH_CAP).map_err(|e| format!("--graph {e}"))?;
            (text, path.parent().map(Path::to_path_buf))
        };
        graph.insert("origin".to_string(), path.display().to_string());
        graph.insert("text".to_string(), text.clone());
        match config::parse::<graph::GraphFile>(&text, path) {
            Ok(g) => {
                for p in &g.process {
                    for w in p.args.windows(2).filter(|w| w[0] == "--config") {
                        let file = dir.as_deref().unwrap_or(Path::new(".")).join(&w[1]);
                        let text = config::read_text(&file, config::CONFIG_CAP)
                            .unwrap_or_else(|e| format!("not stored: {e}"));
                        configs.insert(format!("{} --config {}", p.name, w[1]), text);
                    }
                }
            }
            Err(e) => {
                graph.insert("parse_error".to_string(), e.to_string());
            }
        }
        graph_dir = dir;
    } else {
        graph.insert(
            "origin".to_string(),
            "none (start the recorder with --graph or from a graph file)".into(),
        );
    }

    let robot = map(&[
        (
            "source",
            "configs/robot/kuka_lwr4plus.urdf (built in)".into(),
        ),
        ("urdf", teleimp_robot_model::LWR_URDF.to_string()),
    ]);
    let mut calibration = BTreeMap::new();
    let files = calibration_files(graph_dir.as_deref());
    if files.is_empty() {
        calibration.insert(
            "none".to_string(),
            "no configs/operator/*.toml: the estimator uses the simulated operator's parameters"
                .to_string(),
        );
    }
    for f in files {
        let text = config::read_text(&f, teleimp_emg::OPERATOR_FILE_CAP)
            .unwrap_or_else(|e| format!("not stored: {e}"));
        calibration.insert(f.display().to_string(), text);
    }
    Ok(vec![
        ("teleimp/run".into(), run),
        ("teleimp/graph".into(), graph),
        ("teleimp/config".into(), configs),
        ("teleimp/robot".into(), robot),
        ("teleimp/calibration".into(), calibration),
    ])
}
