//! MCAP recordings of teleimp's samples that standard tools decode (RECORDING.md):
//!
//! - [`schema`]: the ros2msg schema of every sample type, generated from the type's own
//!   definition (`ipc_types::schema`);
//! - [`cdr`]: the CDR framing of a message: the 4-byte little-endian encapsulation header
//!   followed by the sample's bytes, which are its plain-CDR encoding;
//! - [`RecordingWriter`]: one channel per service, metadata records, flush on a timer,
//!   rotation by size or duration, on top of the `mcap` crate's writer;
//! - [`Reader`]: the messages of a file in order as (service, log_time, publish_time,
//!   sample bytes), each validated against its type; the source of replay;
//! - [`read_samples`]: one service's samples as their type, in log order (acquisition
//!   processes replaying a recording);
//! - [`recover`]: a file whose writer died (no footer) rebuilt into a valid indexed file;
//! - [`Selection`]: service-name patterns (`sensors/*`).
//!
//! Not for IPC or clocks: the recorder and replay processes (tools/teleimp) own the
//! subscribers, publishers and time; this crate sees only bytes, files and the times it is
//! given.

pub mod cdr;
mod error;
mod reader;
mod recover;
pub mod schema;
mod select;
mod writer;

pub use error::{FormatError, RecordingError};

/// A metadata record: its name and its entries.
pub type MetadataRecord = (String, std::collections::BTreeMap<String, String>);
pub use reader::{metadata, read_samples, scan, ChannelScan, Reader, RecordedMessage, Scan};
pub use recover::{recover, RecoveryReport};
pub use select::Selection;
pub use writer::{rotated_path, ChannelStats, RecordingWriter, ServiceId, WriterOptions};
