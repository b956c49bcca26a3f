//! The recorder's flags, checked before it joins the graph, and what follows from them:
//! the output file and the writer's options.

use std::path::PathBuf;

use teleimp_recording::WriterOptions;
use teleimp_runtime::config::Range;

use crate::Error;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output file; default recording-UNIXSECONDS.mcap in the working directory. With
    /// rotation the files are numbered: NAME-0000.mcap, NAME-0001.mcap, ...
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Services to record, names without the graph prefix; '*' stands for any text
    /// (e.g. 'sensors/*'). Default: every service.
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    pub services: Vec<String>,
    /// Start a new file once the current one holds this many bytes.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub rotate_size: Option<u64>,
    /// Start a new file once the current one spans this many seconds (0..=1e6).
    #[arg(long)]
    pub rotate_seconds: Option<f64>,
    /// Close the chunk and hand the data to the OS this often, s (0..=3600): a killed
    /// recorder loses at most this much.
    #[arg(long, default_value_t = 1.0)]
    pub flush_seconds: f64,
    /// Stop after this many seconds (0..=1e6; default: at SIGINT/SIGTERM, e.g.
    /// `teleimp down`).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// How often the subscribers are drained, ms (1..=200: the queues hold 1 s). A
    /// sample's log_time, when the recorder took it, is at most this much after its
    /// publish time.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=200))]
    pub drain_ms: u64,
    /// Write the chunks uncompressed (default zstd).
    #[arg(long)]
    pub no_compression: bool,
    /// The graph file to store in the metadata; the supervisor sets TELEIMP_GRAPH for the
    /// processes it starts.
    #[arg(long, env = teleimp_supervisor::graph::GRAPH_ENV)]
    pub graph: Option<PathBuf>,
}

impl Args {
    /// Refuses a value out of its range, naming the flag.
    pub fn check(&self) -> Result<(), Error> {
        let long = Range::above(0.0, 1e6, "s");
        for (name, v) in [
            ("rotate-seconds", self.rotate_seconds),
            ("seconds", self.seconds),
        ] {
            v.map_or(Ok(()), |v| long.flag(name, v))?;
        }
        Ok(Range::above(0.0, 3600.0, "s").flag("flush-seconds", self.flush_seconds)?)
    }

    /// --out, or recording-UNIXSECONDS.mcap.
    pub fn out(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            PathBuf::from(format!("recording-{secs}.mcap"))
        })
    }

    pub fn writer_options(&self) -> WriterOptions {
        WriterOptions {
            compression: !self.no_compression,
            flush_interval_ns: (self.flush_seconds * 1e9) as u64,
            rotate_size: self.rotate_size,
            rotate_ns: self.rotate_seconds.map(|s| (s * 1e9) as u64),
            ..Default::default()
        }
    }
}
