//! The writer thread, which owns the file: chunk closes, compression, flushes and
//! rotations never delay the draining. The main thread hands it batches and never waits
//! for it: a batch it cannot take (ten seconds of them queued) is dropped and counted.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use ipc_types::schema::StructDesc;
use ipc_types::{monotonic_ns, RecorderCounters};
use teleimp_recording::{ChannelStats, RecordingError, RecordingWriter};

use crate::Error;

/// One sample for the writer; its message is `bytes[start..start + len]` of the batch.
pub struct Entry {
    pub tap: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub seq: u64,
    pub start: usize,
    pub len: usize,
}

/// The samples of one drain, CDR-framed back to back.
#[derive(Default)]
pub struct Batch {
    pub entries: Vec<Entry>,
    pub bytes: Vec<u8>,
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

/// What the writer thread reports while it runs.
#[derive(Default)]
pub struct Progress {
    pub written: AtomicU64,
    pub bytes: AtomicU64,
    pub files: AtomicU64,
    pub flushes: AtomicU64,
    failed: AtomicBool,
}

impl Progress {
    /// The writer's part of the recorder's counters.
    pub fn count(&self, c: &mut RecorderCounters) {
        c.written = self.written.load(Ordering::Relaxed);
        c.bytes = self.bytes.load(Ordering::Relaxed);
        c.files = self.files.load(Ordering::Relaxed);
        c.flushes = self.flushes.load(Ordering::Relaxed);
    }
}

/// The main thread's end of the writer thread.
pub struct Writer {
    tx: Option<SyncSender<ToWriter>>,
    thread: Option<JoinHandle<Result<RecordingWriter, RecordingError>>>,
    pub progress: Arc<Progress>,
    /// Samples of batches the full queue refused.
    pub dropped: u64,
}

/// What the recording holds once closed.
pub struct Closed {
    pub stats: Vec<ChannelStats>,
    pub files: Vec<PathBuf>,
}

impl Writer {
    /// Starts the thread on `writer` with room for `capacity` batches.
    pub fn start(writer: RecordingWriter, capacity: usize) -> std::io::Result<Self> {
        let (tx, rx) = mpsc::sync_channel::<ToWriter>(capacity);
        let progress = Arc::new(Progress::default());
        let thread_progress = progress.clone();
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || run(writer, rx, &thread_progress))?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            progress,
            dropped: 0,
        })
    }

    fn send(&self, m: ToWriter) -> Result<(), Error> {
        let tx = self.tx.as_ref().ok_or("the recording is closed")?;
        tx.send(m)
            .map_err(|_| "the writer thread stopped (see its error below)".into())
    }

    /// A new channel (blocks until queued: a service's samples must follow it).
    pub fn add_service(
        &self,
        topic: &str,
        sample: &'static StructDesc,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), Error> {
        let topic = topic.to_string();
        self.send(ToWriter::Service {
            topic,
            sample,
            metadata,
        })
    }

    /// Queues a batch without waiting; a full queue drops it (counted).
    pub fn batch(&mut self, batch: Batch) -> Result<(), Error> {
        if self.progress.failed.load(Ordering::Relaxed) {
            return Err("the writer thread failed".into());
        }
        let n = batch.entries.len() as u64;
        let tx = self.tx.as_ref().ok_or("the recording is closed")?;
        match tx.try_send(ToWriter::Batch(batch)) {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                self.dropped += n;
                Ok(())
            }
            Err(TrySendError::Disconnected(_)) => {
                Err("the writer thread stopped (see its error below)".into())
            }
        }
    }

    /// The last batch (waiting for room), the closing metadata, then the footer.
    pub fn close(
        &mut self,
        last: Batch,
        closing: BTreeMap<String, String>,
    ) -> Result<Closed, Error> {
        let n = last.entries.len() as u64;
        if n > 0 && self.send(ToWriter::Batch(last)).is_err() {
            self.dropped += n;
        }
        let _ = self.send(ToWriter::Finish(closing));
        self.tx = None;
        let thread = self.thread.take().ok_or("the recording is closed")?;
        let writer = thread.join().map_err(|_| "the writer thread panicked")??;
        let stats = writer.stats().to_vec();
        let files = writer.finish()?;
        Ok(Closed { stats, files })
    }
}

fn run(
    mut writer: RecordingWriter,
    rx: mpsc::Receiver<ToWriter>,
    progress: &Progress,
) -> Result<RecordingWriter, RecordingError> {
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
