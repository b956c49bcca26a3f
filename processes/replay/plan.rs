//! replay's flags and the file read once completely before anything is published: the
//! selected channels and the time of their first sample.

use std::path::PathBuf;

use ipc_types::services::HEARTBEAT;
use teleimp_recording::{scan, ChannelScan, Selection};
use teleimp_runtime::config::Range;
use teleimp_runtime::node::Error;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The recording (MCAP, written by the recorder).
    pub file: PathBuf,
    /// Time scale: 2 replays twice as fast as recorded (0..=1e6).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Services to replay, names without the graph prefix; '*' stands for any text.
    /// Default: every recorded service except system/heartbeat.
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    pub services: Vec<String>,
    /// Start again at the end, until SIGINT/SIGTERM.
    #[arg(long = "loop")]
    pub repeat: bool,
}

/// The checked file: the selected channels and the time of the first sample.
pub struct Plan {
    pub args: Args,
    pub selection: Selection,
    pub channels: Vec<(String, ChannelScan)>,
    pub p0: u64,
}

impl Plan {
    pub fn read(args: Args) -> Result<Self, Error> {
        Range::above(0.0, 1e6, "").flag("speed", args.speed)?;
        let selection = Selection::new(&args.services)?;
        let all = scan(&args.file, &selection)?;
        let selected = |topic: &str| match args.services.is_empty() {
            true => topic != HEARTBEAT.name,
            false => selection.matches(topic),
        };
        let channels: Vec<_> = (all.channels.iter())
            .filter(|(t, _)| selected(t))
            .map(|(t, c)| (t.clone(), c.clone()))
            .collect();
        if channels.is_empty() {
            let recorded: Vec<_> = all.channels.keys().cloned().collect();
            let (file, recorded) = (args.file.display(), recorded.join(", "));
            return Err(
                format!("{file}: no recorded service is selected (recorded: {recorded})").into(),
            );
        }
        let p0 = channels
            .iter()
            .map(|(_, c)| c.first_publish_time)
            .min()
            .unwrap_or(0);
        Ok(Plan {
            args,
            selection,
            channels,
            p0,
        })
    }
}
