//! Recovery of a file whose writer died: the records are read linearly from the start
//! without expecting a summary or end magic; every record up to the first one that is
//! incomplete or damaged (a chunk is kept only if its CRC holds) is written into a new file
//! with its own indexes, summary and footer.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::Read;
use std::path::Path;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{explain, RecordingError};
use crate::writer::{recorded, Counting};

/// What `recover` kept.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RecoveryReport {
    /// Per topic: messages, first and last log time.
    pub channels: BTreeMap<String, (u64, u64, u64)>,
    pub messages: u64,
    pub metadata: u64,
    pub attachments: u64,
    pub input_bytes: u64,
    /// Input bytes read when reading stopped.
    pub read_bytes: u64,
    /// Why reading stopped before the data end record; `None` if the input was complete.
    pub stopped: Option<String>,
}

impl RecoveryReport {
    /// Seconds of data kept for `topic` (log time of its first to its last message).
    pub fn span_s(&self, topic: &str) -> f64 {
        self.channels
            .get(topic)
            .map_or(0.0, |&(_, a, b)| (b - a) as f64 * 1e-9)
    }
}

/// Recovers `input` into `output` (which must be another path). Fails if `input` is not
/// an MCAP file, nothing could be kept, or `output` cannot be written.
pub fn recover(input: &Path, output: &Path) -> Result<RecoveryReport, RecordingError> {
    let same = match (input.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(RecordingError::new(
            output,
            "the output must not be the input",
        ));
    }
    let result = copy_records(input, output);
    // A half-written output goes, if it is a plain file: never a device (/dev/full), a
    // pipe or what a symbolic link points to.
    let plain = std::fs::symlink_metadata(output).is_ok_and(|m| m.is_file());
    if result.is_err() && plain {
        let _ = std::fs::remove_file(output);
    }
    result
}

fn copy_records(input: &Path, output: &Path) -> Result<RecoveryReport, RecordingError> {
    let mut file =
        File::open(input).map_err(|e| RecordingError::new(input, format!("cannot open: {e}")))?;
    let meta = file
        .metadata()
        .map_err(|e| RecordingError::new(input, format!("cannot read: {e}")))?;
    if meta.is_dir() {
        return Err(RecordingError::is_a_directory(input, "not an MCAP file"));
    }
    if output.is_dir() {
        return Err(RecordingError::is_a_directory(
            output,
            "the output path names the recovered file",
        ));
    }
    let input_bytes = meta.len();
    let limit = usize::try_from(input_bytes)
        .unwrap_or(usize::MAX)
        .max(64 << 20);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
    let mut report = RecoveryReport {
        input_bytes,
        ..Default::default()
    };
    let mut out: Option<mcap::Writer<Counting>> = None;
    // The output sink's last OS error (a full disk is named, not taken for damaged input).
    let mut errno = None;
    let out_err = |what: &str, e: mcap::McapError, errno: &Option<std::sync::Arc<_>>| {
        let seen = errno.as_deref().and_then(recorded);
        RecordingError::mcap_after(output, what, &e, seen)
    };
    let mut complete = false;
    let mut topics: HashMap<u16, String> = HashMap::new();

    while let Some(event) = reader.next_event() {
        let (opcode, data) = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = file
                    .read(reader.insert(need))
                    .map_err(|e| RecordingError::io(input, "cannot read", &e))?;
                reader.notify_read(n);
                report.read_bytes += n as u64;
                continue;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => (opcode, data),
            Err(e) => {
                report.stopped = Some(explain(&e));
                break;
            }
        };
        let record = match mcap::parse_record(opcode, data) {
            Ok(r) => r,
            Err(e) => {
                report.stopped = Some(explain(&e));
                break;
            }
        };
        if let Record::Header(h) = &record {
            if out.is_none() {
                let f = File::create(output)
                    .map_err(|e| RecordingError::io(output, "cannot create", &e))?;
                let sink = Counting::new(f);
                errno = Some(sink.errno());
                out = Some(
                    mcap::WriteOptions::new()
                        .profile(h.profile.clone())
                        .library(format!(
                            "{} (recovered by teleimp-recording/{})",
                            h.library,
                            env!("CARGO_PKG_VERSION")
                        ))
                        .compression_threads(0)
                        .create(sink)
                        .map_err(|e| out_err("cannot start the file", e, &errno))?,
                );
            }
            continue;
        }
        let Some(w) = out.as_mut() else {
            report.stopped = Some("the file does not start with an MCAP header record".into());
            break;
        };
        let written = match record {
            Record::Schema { header, data } => w
                .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                .map(|_| ()),
            Record::Channel(c) => {
                topics.insert(c.id, c.topic.clone());
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )
                .map(|_| ())
            }
            Record::Message { header, data } => {
                let topic = topics
                    .get(&header.channel_id)
                    .cloned()
                    .unwrap_or_else(|| format!("channel {}", header.channel_id));
                let r = w.write_to_known_channel(&header, &data);
                if r.is_ok() {
                    report.messages += 1;
                    let entry = report.channels.entry(topic).or_insert((
                        0,
                        header.log_time,
                        header.log_time,
                    ));
                    entry.0 += 1;
                    entry.1 = entry.1.min(header.log_time);
                    entry.2 = entry.2.max(header.log_time);
                }
                r
            }
            Record::Metadata(m) => {
                report.metadata += 1;
                w.write_metadata(&m)
            }
            Record::Attachment { header, data, .. } => {
                report.attachments += 1;
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
            }
            Record::DataEnd(_) => {
                complete = true;
                break;
            }
            _ => Ok(()),
        };
        if let Err(e) = written {
            // Writing failed, not the input: the output's error.
            if matches!(e, mcap::McapError::Io(_)) || errno.as_deref().and_then(recorded).is_some()
            {
                return Err(out_err("cannot write a record", e, &errno));
            }
            report.stopped = Some(format!(
                "a record does not fit the ones before it: {}",
                explain(&e)
            ));
            break;
        }
    }
    if !complete && report.stopped.is_none() {
        report.stopped = Some("the file ends without a data end record".into());
    }
    let Some(mut w) = out else {
        return Err(RecordingError::new(
            input,
            format!(
                "nothing to recover: {}",
                report.stopped.as_deref().unwrap_or("no MCAP header")
            ),
        ));
    };
    if report.messages == 0 {
        if let Some(reason) = &report.stopped {
            return Err(RecordingError::new(
                input,
                format!("nothing to recover, not one complete message: {reason}"),
            ));
        }
    }
    w.finish()
        .map_err(|e| out_err("cannot finish the file", e, &errno))?;
    let mut sink = w.into_inner();
    std::io::Write::flush(&mut sink).map_err(|e| RecordingError::io(output, "cannot write", &e))?;
    Ok(report)
}
