//! Reading a recording back: every message in file order as its service, log_time,
//! publish_time and sample bytes, each checked against this build's type (schema name and
//! text, message encoding, length, encapsulation header). Replay and acquisition from MCAP
//! read through here; nothing in it knows about IPC.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ipc_types::schema::StructDesc;
use ipc_types::Sample;
use mcap::sans_io::LinearReaderOptions;

use crate::cdr;
use crate::error::{explain, FormatError, RecordingError};
use crate::schema::{is_recorded_definition, sample_type, MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::select::Selection;

/// One recorded message.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// The service name without the graph prefix (the channel's topic).
    pub service: Arc<str>,
    pub sample: &'static StructDesc,
    /// Receive time at the recorder, CLOCK_MONOTONIC ns.
    pub log_time: u64,
    /// The sample's stamp_ns.
    pub publish_time: u64,
    /// The whole CDR message (encapsulation header + sample bytes).
    message: Vec<u8>,
}

impl RecordedMessage {
    /// The sample's bytes (its `#[repr(C)]` layout).
    pub fn bytes(&self) -> &[u8] {
        &self.message[cdr::ENCAPSULATION.len()..]
    }

    /// The CDR message as stored in the file.
    pub fn message(&self) -> &[u8] {
        &self.message
    }

    /// The sample as `T`, if it is of that type.
    pub fn decode<T: Sample>(&self) -> Result<T, FormatError> {
        if self.sample.name != T::DESC.name {
            let (service, carries) = (self.service.to_string(), self.sample.name);
            let asked = T::DESC.name;
            return Err(FormatError::WrongType {
                service,
                carries,
                asked,
            });
        }
        Ok(bytemuck::pod_read_unaligned(self.bytes()))
    }
}

/// A channel as checked when its first message arrives.
#[derive(Clone)]
enum ChannelCheck {
    Ok(Arc<str>, &'static StructDesc),
    Skipped,
}

/// Streams the messages of one file in file order (the recorder's receive order).
pub struct Reader {
    path: PathBuf,
    inner: mcap::io::MessageReader<BufReader<File>>,
    selection: Selection,
    channels: HashMap<u16, ChannelCheck>,
    read: u64,
    failed: bool,
}

/// `path` opened for reading, and its length; a directory is refused by name.
fn open_file(path: &Path) -> Result<(File, u64), RecordingError> {
    let file =
        File::open(path).map_err(|e| RecordingError::new(path, format!("cannot open: {e}")))?;
    let meta = file
        .metadata()
        .map_err(|e| RecordingError::new(path, format!("cannot read: {e}")))?;
    if meta.is_dir() {
        return Err(RecordingError::is_a_directory(path, "not an MCAP file"));
    }
    Ok((file, meta.len()))
}

/// Options that make the reader check everything it can and bound what it allocates by
/// what a file of `len` bytes can hold.
fn options(len: u64) -> LinearReaderOptions {
    let limit = usize::try_from(len).unwrap_or(usize::MAX).max(64 << 20);
    LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_record_length_limit(limit)
}

fn check_channel(
    channel: &mcap::Channel,
    selection: &Selection,
) -> Result<ChannelCheck, FormatError> {
    if !selection.matches(&channel.topic) {
        return Ok(ChannelCheck::Skipped);
    }
    let topic = &channel.topic;
    let Some(schema) = &channel.schema else {
        return Err(FormatError::NoSchema {
            topic: topic.clone(),
        });
    };
    if schema.encoding != SCHEMA_ENCODING || channel.message_encoding != MESSAGE_ENCODING {
        let (schema, message) = (schema.encoding.clone(), channel.message_encoding.clone());
        let topic = topic.clone();
        return Err(FormatError::Encoding {
            topic,
            schema,
            message,
        });
    }
    let (t, name) = (topic.clone(), schema.name.clone());
    let Some(desc) = sample_type(&schema.name) else {
        return Err(FormatError::UnknownSchema {
            topic: t,
            schema: name,
        });
    };
    if !is_recorded_definition(desc, &schema.name, &schema.data) {
        return Err(FormatError::OtherLayout {
            topic: t,
            schema: name,
        });
    }
    Ok(ChannelCheck::Ok(topic.as_str().into(), desc))
}

impl Reader {
    /// Opens `path` for reading every service.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        Self::open_selected(path, Selection::default())
    }

    /// Opens `path`; messages of services outside `selection` are skipped unchecked.
    pub fn open_selected(path: &Path, selection: Selection) -> Result<Self, RecordingError> {
        let (file, len) = open_file(path)?;
        Ok(Self {
            path: path.to_path_buf(),
            inner: mcap::io::MessageReader::new_with_options(BufReader::new(file), options(len)),
            selection,
            channels: HashMap::new(),
            read: 0,
            failed: false,
        })
    }

    fn fail(&mut self, reason: String) -> Option<Result<RecordedMessage, RecordingError>> {
        self.failed = true;
        Some(Err(RecordingError::new(
            &self.path,
            format!("after {} messages: {reason}", self.read),
        )))
    }
}

impl Iterator for Reader {
    type Item = Result<RecordedMessage, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            let m = match self.inner.next()? {
                Ok(m) => m,
                Err(e) => return self.fail(explain(&e)),
            };
            let check = match self.channels.get(&m.channel.id) {
                Some(c) => c.clone(),
                None => match check_channel(&m.channel, &self.selection) {
                    Ok(c) => {
                        self.channels.insert(m.channel.id, c.clone());
                        c
                    }
                    Err(reason) => return self.fail(reason.to_string()),
                },
            };
            let ChannelCheck::Ok(service, desc) = check else {
                continue;
            };
            if let Err(reason) = cdr::unframe(desc, &m.data) {
                return self.fail(format!("channel '{service}': {reason}"));
            }
            self.read += 1;
            return Some(Ok(RecordedMessage {
                service,
                sample: desc,
                log_time: m.log_time,
                publish_time: m.publish_time,
                message: m.data.into_owned(),
            }));
        }
    }
}

/// What a file holds per service.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelScan {
    pub sample: &'static StructDesc,
    pub messages: u64,
    pub first_log_time: u64,
    pub last_log_time: u64,
    pub first_publish_time: u64,
    pub last_publish_time: u64,
}

impl ChannelScan {
    /// Seconds between the first and the last message (log time).
    pub fn span_s(&self) -> f64 {
        (self.last_log_time - self.first_log_time) as f64 * 1e-9
    }

    /// Mean rate over the span, Hz (messages - 1 intervals).
    pub fn rate_hz(&self) -> f64 {
        if self.messages < 2 || self.last_log_time == self.first_log_time {
            return 0.0;
        }
        (self.messages - 1) as f64 / self.span_s()
    }
}

/// The result of reading a whole file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scan {
    pub channels: BTreeMap<String, ChannelScan>,
    pub messages: u64,
}

/// Reads every selected message of `path` once, checking it; per-service counts and times.
pub fn scan(path: &Path, selection: &Selection) -> Result<Scan, RecordingError> {
    let mut out = Scan::default();
    for m in Reader::open_selected(path, selection.clone())? {
        let m = m?;
        out.messages += 1;
        out.channels
            .entry(m.service.to_string())
            .and_modify(|c| {
                c.messages += 1;
                c.last_log_time = m.log_time;
                c.last_publish_time = m.publish_time;
            })
            .or_insert(ChannelScan {
                sample: m.sample,
                messages: 1,
                first_log_time: m.log_time,
                last_log_time: m.log_time,
                first_publish_time: m.publish_time,
                last_publish_time: m.publish_time,
            });
    }
    Ok(out)
}

/// The metadata records of `path` (name and entries), in file order, with the checks of
/// a full read of the data section (streamed: the file is never held whole).
pub fn metadata(path: &Path) -> Result<Vec<crate::MetadataRecord>, RecordingError> {
    use mcap::sans_io::{LinearReadEvent, LinearReader};
    use std::io::Read;
    let (mut file, len) = open_file(path)?;
    let mut reader = LinearReader::new_with_options(options(len));
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| RecordingError::mcap(path, "cannot read", &e))? {
            LinearReadEvent::ReadRequest(need) => {
                let n = file
                    .read(reader.insert(need))
                    .map_err(|e| RecordingError::io(path, "cannot read", &e))?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                match mcap::parse_record(opcode, data)
                    .map_err(|e| RecordingError::mcap(path, "cannot read", &e))?
                {
                    mcap::records::Record::Metadata(m) => out.push((m.name, m.metadata)),
                    mcap::records::Record::DataEnd(_) => break,
                    _ => {}
                }
            }
        }
    }
    Ok(out)
}

/// The samples of one service of `path` as `T`, in log order (the recorder's receive
/// order), each with its log_time (ns): the source of an acquisition process that replays
/// a recording. The whole file is read and checked first, so a damaged file is refused
/// rather than half used. Fails with the recorded services named if `service` is not
/// among them, and if it carries another type than `T`.
pub fn read_samples<T: Sample>(
    path: &Path,
    service: &str,
) -> Result<Vec<(u64, T)>, RecordingError> {
    let mut seen: BTreeMap<String, &'static StructDesc> = BTreeMap::new();
    let mut out = Vec::new();
    for m in Reader::open(path)? {
        let m = m?;
        if !seen.contains_key(&*m.service) {
            seen.insert(m.service.to_string(), m.sample);
        }
        if &*m.service == service {
            let sample = m
                .decode::<T>()
                .map_err(|reason| RecordingError::new(path, reason.to_string()))?;
            out.push((m.log_time, sample));
        }
    }
    if !seen.contains_key(service) {
        let recorded: Vec<_> = seen.keys().map(String::as_str).collect();
        return Err(RecordingError::new(
            path,
            format!(
                "no message of service '{service}' (recorded: {})",
                if recorded.is_empty() {
                    "none".to_string()
                } else {
                    recorded.join(", ")
                }
            ),
        ));
    }
    // Stable: samples received in the same drain keep their order.
    out.sort_by_key(|(t, _)| *t);
    Ok(out)
}
