//! The writer: one MCAP channel per service (added to a file with its first message), the
//! run's metadata records at the start of every file, a flush on a timer so that a killed
//! writer loses at most one interval, and rotation by size or duration.
//!
//! It is given every time it needs (log times, `now_ns` for the flush timer) and reads no
//! clock itself.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::sync::Arc;

use ipc_types::schema::StructDesc;
use mcap::records::{MessageHeader, Metadata};

use crate::cdr;
use crate::error::RecordingError;
use crate::schema::{ros2msg, schema_name, MESSAGE_ENCODING, PROFILE, SCHEMA_ENCODING};

/// How a recording is written.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// zstd-compress the chunks.
    pub compression: bool,
    /// Uncompressed bytes after which a chunk is closed.
    pub chunk_size: u64,
    /// Close the chunk and hand the data to the OS at least this often (0: only when a
    /// chunk is full). A killed writer loses at most this much.
    pub flush_interval_ns: u64,
    /// Start a new file once the current one holds this many bytes.
    pub rotate_size: Option<u64>,
    /// Start a new file once the current one spans this much log time.
    pub rotate_ns: Option<u64>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: true,
            chunk_size: 1 << 20,
            flush_interval_ns: 1_000_000_000,
            rotate_size: None,
            rotate_ns: None,
        }
    }
}

impl WriterOptions {
    fn rotates(&self) -> bool {
        self.rotate_size.is_some() || self.rotate_ns.is_some()
    }
}

/// The path of file `index` of a rotated recording: `run.mcap` -> `run-0003.mcap`.
pub fn rotated_path(base: &Path, index: u32) -> PathBuf {
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = base
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    base.with_file_name(format!("{stem}-{index:04}{ext}"))
}

/// Identifies a service added with [`RecordingWriter::add_service`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ServiceId(usize);

/// What was written for one service, over all files.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelStats {
    pub topic: String,
    pub sample: &'static StructDesc,
    pub messages: u64,
    pub first_log_time: Option<u64>,
    pub last_log_time: Option<u64>,
    /// Earliest and latest publish_time (sample stamp).
    pub publish_times: Option<(u64, u64)>,
}

impl ChannelStats {
    /// Mean rate of the samples by their own stamps, Hz.
    pub fn rate_hz(&self) -> f64 {
        match self.publish_times {
            Some((a, b)) if b > a && self.messages > 1 => {
                (self.messages - 1) as f64 * 1e9 / (b - a) as f64
            }
            _ => 0.0,
        }
    }
}

struct Service {
    schema: String,
    metadata: BTreeMap<String, String>,
}

/// Counts the bytes that reach the file (its length), for rotation by size, and keeps the
/// last OS error of a write: the `mcap` crate hands back some write errors without their
/// io::Error (those of records it encodes with binrw), and a full disk must still be named.
pub(crate) struct Counting {
    inner: BufWriter<File>,
    pos: u64,
    len: Arc<AtomicU64>,
    errno: Arc<AtomicI32>,
}

impl Counting {
    pub(crate) fn new(file: File) -> Self {
        Self {
            inner: BufWriter::with_capacity(1 << 16, file),
            pos: 0,
            len: Arc::new(AtomicU64::new(0)),
            errno: Arc::new(AtomicI32::new(0)),
        }
    }

    /// The last OS error seen (shared: the sink itself is inside the mcap writer).
    pub(crate) fn errno(&self) -> Arc<AtomicI32> {
        self.errno.clone()
    }

    fn seen<T>(&self, r: std::io::Result<T>) -> std::io::Result<T> {
        if let Err(e) = &r {
            if let Some(n) = e.raw_os_error() {
                self.errno.store(n, Ordering::Relaxed);
            }
        }
        r
    }
}

/// The OS error a sink recorded, if any.
pub(crate) fn recorded(errno: &AtomicI32) -> Option<i32> {
    Some(errno.load(Ordering::Relaxed)).filter(|&n| n != 0)
}

impl Write for Counting {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let r = self.inner.write(buf);
        let n = self.seen(r)?;
        self.pos += n as u64;
        if self.pos > self.len.load(Ordering::Relaxed) {
            self.len.store(self.pos, Ordering::Relaxed);
        }
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let r = self.inner.flush();
        self.seen(r)
    }
}

impl Seek for Counting {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let r = self.inner.seek(pos);
        self.pos = self.seen(r)?;
        Ok(self.pos)
    }
}

struct OpenFile {
    path: PathBuf,
    mcap: mcap::Writer<Counting>,
    len: Arc<AtomicU64>,
    /// The sink's last OS error.
    errno: Arc<AtomicI32>,
    /// MCAP channel id of each service, once it has one in this file.
    channels: Vec<Option<u16>>,
    first_log_time: Option<u64>,
}

impl OpenFile {
    /// An error of the mcap writer on this file, named by its OS error where it has one.
    fn failed(&self, context: &str, e: &mcap::McapError) -> RecordingError {
        RecordingError::mcap_after(&self.path, context, e, recorded(&self.errno))
    }
}

/// Writes teleimp samples into one MCAP file, or a rotated series of them.
pub struct RecordingWriter {
    base: PathBuf,
    options: WriterOptions,
    metadata: Vec<Metadata>,
    services: Vec<Service>,
    stats: Vec<ChannelStats>,
    file: Option<OpenFile>,
    files: Vec<PathBuf>,
    closed_bytes: u64,
    last_flush_ns: u64,
    flushes: u64,
    scratch: Vec<u8>,
}

impl RecordingWriter {
    /// Creates the first file (`path`, or `path` numbered when rotating) and writes the
    /// metadata records into it. `now_ns` starts the flush timer.
    pub fn create(
        path: &Path,
        options: WriterOptions,
        metadata: Vec<crate::MetadataRecord>,
        now_ns: u64,
    ) -> Result<Self, RecordingError> {
        if options.chunk_size == 0 {
            return Err(RecordingError::new(path, "the chunk size must be > 0"));
        }
        if options.rotate_size == Some(0) || options.rotate_ns == Some(0) {
            return Err(RecordingError::new(path, "a rotation limit must be > 0"));
        }
        // Refused before anything is recorded (with rotation too: the numbered files would
        // land beside the directory, not in it).
        if path.is_dir() {
            return Err(RecordingError::is_a_directory(
                path,
                "the recording's path names its file",
            ));
        }
        let mut w = Self {
            base: path.to_path_buf(),
            options,
            metadata: metadata
                .into_iter()
                .map(|(name, metadata)| Metadata { name, metadata })
                .collect(),
            services: Vec::new(),
            stats: Vec::new(),
            file: None,
            files: Vec::new(),
            closed_bytes: 0,
            last_flush_ns: now_ns,
            flushes: 0,
            scratch: Vec::new(),
        };
        w.open_next()?;
        Ok(w)
    }

    fn open_next(&mut self) -> Result<(), RecordingError> {
        let path = if self.options.rotates() {
            rotated_path(&self.base, self.files.len() as u32)
        } else {
            self.base.clone()
        };
        let file = File::create(&path)
            .map_err(|e| RecordingError::io(&path, "cannot create the file", &e))?;
        let sink = Counting::new(file);
        let (len, errno) = (sink.len.clone(), sink.errno());
        let failed = |what: &str, e: &mcap::McapError| {
            RecordingError::mcap_after(&path, what, e, recorded(&errno))
        };
        let mut opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!(
                "teleimp-recording/{} {}",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ))
            .chunk_size(Some(self.options.chunk_size))
            .compression_threads(0)
            // zstd level 1: half the writer's time of the default level 3 on sample data
            // (benches/recorder.rs), for a somewhat larger file.
            .compression_level(1);
        opts = opts.compression(if self.options.compression {
            Some(mcap::Compression::Zstd)
        } else {
            None
        });
        let mut mcap = opts
            .create(sink)
            .map_err(|e| failed("cannot start the file", &e))?;
        for m in &self.metadata {
            mcap.write_metadata(m)
                .map_err(|e| failed("cannot write the metadata", &e))?;
        }
        self.files.push(path.clone());
        self.file = Some(OpenFile {
            path,
            mcap,
            len,
            errno,
            channels: vec![None; self.services.len()],
            first_log_time: None,
        });
        Ok(())
    }

    /// Registers a service: `topic` is the service name without the graph prefix,
    /// `metadata` goes into its channel record.
    pub fn add_service(
        &mut self,
        topic: &str,
        sample: &'static StructDesc,
        metadata: BTreeMap<String, String>,
    ) -> ServiceId {
        self.services.push(Service {
            schema: ros2msg(sample),
            metadata,
        });
        self.stats.push(ChannelStats {
            topic: topic.to_string(),
            sample,
            messages: 0,
            first_log_time: None,
            last_log_time: None,
            publish_times: None,
        });
        if let Some(f) = &mut self.file {
            f.channels.push(None);
        }
        ServiceId(self.services.len() - 1)
    }

    fn channel(&mut self, id: ServiceId) -> Result<u16, RecordingError> {
        let f = self.file.as_mut().expect("a file is open between calls");
        if let Some(c) = f.channels[id.0] {
            return Ok(c);
        }
        let s = &self.services[id.0];
        let stats = &self.stats[id.0];
        let schema = f
            .mcap
            .add_schema(
                &schema_name(stats.sample),
                SCHEMA_ENCODING,
                s.schema.as_bytes(),
            )
            .map_err(|e| f.failed("cannot add a schema", &e))?;
        let c = f
            .mcap
            .add_channel(schema, &stats.topic, MESSAGE_ENCODING, &s.metadata)
            .map_err(|e| f.failed("cannot add a channel", &e))?;
        f.channels[id.0] = Some(c);
        Ok(c)
    }

    fn rotate_if_due(&mut self, log_time: u64) -> Result<(), RecordingError> {
        let f = self.file.as_ref().expect("a file is open between calls");
        let by_size = self
            .options
            .rotate_size
            .is_some_and(|max| f.len.load(Ordering::Relaxed) >= max);
        let by_time = match (self.options.rotate_ns, f.first_log_time) {
            (Some(span), Some(first)) => log_time.saturating_sub(first) >= span,
            _ => false,
        };
        if by_size || by_time {
            self.close_file()?;
            self.open_next()?;
        }
        Ok(())
    }

    /// Writes one message: `message` is the CDR framing of a sample of the service's type
    /// ([`cdr::frame_into`]).
    pub fn write(
        &mut self,
        id: ServiceId,
        log_time: u64,
        publish_time: u64,
        sequence: u32,
        message: &[u8],
    ) -> Result<(), RecordingError> {
        let sample = self.stats[id.0].sample;
        if let Err(reason) = cdr::unframe(sample, message) {
            return Err(RecordingError::new(
                &self.base,
                format!(
                    "refusing a message for '{}': {reason}",
                    self.stats[id.0].topic
                ),
            ));
        }
        self.rotate_if_due(log_time)?;
        let channel_id = self.channel(id)?;
        let f = self.file.as_mut().expect("a file is open between calls");
        f.first_log_time.get_or_insert(log_time);
        f.mcap
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time,
                },
                message,
            )
            .map_err(|e| f.failed("cannot write a message", &e))?;
        let st = &mut self.stats[id.0];
        st.messages += 1;
        st.first_log_time.get_or_insert(log_time);
        st.last_log_time = Some(log_time);
        st.publish_times = Some(match st.publish_times {
            None => (publish_time, publish_time),
            Some((a, b)) => (a.min(publish_time), b.max(publish_time)),
        });
        Ok(())
    }

    /// Frames the sample bytes `sample` and writes them ([`RecordingWriter::write`]).
    pub fn write_sample(
        &mut self,
        id: ServiceId,
        log_time: u64,
        publish_time: u64,
        sequence: u32,
        sample: &[u8],
    ) -> Result<(), RecordingError> {
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.clear();
        cdr::frame_into(sample, &mut scratch);
        let result = self.write(id, log_time, publish_time, sequence, &scratch);
        self.scratch = scratch;
        result
    }

    /// Flushes if the flush interval has passed since the last flush; true if it did.
    pub fn tick(&mut self, now_ns: u64) -> Result<bool, RecordingError> {
        let interval = self.options.flush_interval_ns;
        if interval == 0 || now_ns.saturating_sub(self.last_flush_ns) < interval {
            return Ok(false);
        }
        self.flush(now_ns)?;
        Ok(true)
    }

    /// Closes the open chunk and hands everything written so far to the OS: a reader, or
    /// `recover` after a crash, sees every message up to here.
    pub fn flush(&mut self, now_ns: u64) -> Result<(), RecordingError> {
        let f = self.file.as_mut().expect("a file is open between calls");
        f.mcap.flush().map_err(|e| f.failed("cannot flush", &e))?;
        self.last_flush_ns = now_ns;
        self.flushes += 1;
        Ok(())
    }

    /// Adds a metadata record to the current file (and to no later one).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecordingError> {
        let f = self.file.as_mut().expect("a file is open between calls");
        f.mcap
            .write_metadata(&Metadata {
                name: name.to_string(),
                metadata,
            })
            .map_err(|e| f.failed("cannot write the metadata", &e))
    }

    fn close_file(&mut self) -> Result<(), RecordingError> {
        let Some(mut f) = self.file.take() else {
            return Ok(());
        };
        f.mcap
            .finish()
            .map_err(|e| f.failed("cannot finish the file", &e))?;
        let mut sink = f.mcap.into_inner();
        sink.flush()
            .map_err(|e| RecordingError::io(&f.path, "cannot write", &e))?;
        self.closed_bytes += f.len.load(Ordering::Relaxed);
        Ok(())
    }

    /// Writes the summary and footer of the last file and closes it; returns every file
    /// written.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordingError> {
        self.close_file()?;
        Ok(std::mem::take(&mut self.files))
    }

    /// Bytes written so far, all files.
    pub fn bytes(&self) -> u64 {
        self.closed_bytes
            + self
                .file
                .as_ref()
                .map_or(0, |f| f.len.load(Ordering::Relaxed))
    }

    pub fn stats(&self) -> &[ChannelStats] {
        &self.stats
    }

    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    pub fn flushes(&self) -> u64 {
        self.flushes
    }
}
