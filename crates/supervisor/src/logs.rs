//! The log files of a run: one per process, $TMPDIR/teleimp/PREFIX/RUN/NAME.log, holding
//! the process's stdout and stderr and the supervisor's own notes (starts, exits, stalls,
//! swaps); and what the supervisor reads back from them for its messages.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::Error;

/// Creates this run's log directory: $TMPDIR/teleimp/PREFIX/RUN (RUN: start time and pid).
pub fn run_dir(prefix: &str) -> Result<PathBuf, Error> {
    let graph = if prefix.is_empty() { "default" } else { prefix };
    let run = format!("{}-{}", unix_seconds(), std::process::id());
    let dir = std::env::temp_dir().join("teleimp").join(graph).join(run);
    std::fs::create_dir_all(&dir)
        .map_err(|e| format!("cannot create the log directory {}: {e}", dir.display()))?;
    Ok(dir)
}

/// Seconds since the epoch: sortable, no extra dependency.
pub fn unix_seconds() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Appends a line of the supervisor's own to a process's log.
pub fn note(log: &Path, line: &str) {
    if let Ok(mut f) = OpenOptions::new().create(true).append(true).open(log) {
        let _ = writeln!(f, "== teleimp: {line} ==");
    }
}

/// Last lines of a log, for error messages.
pub fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n    ")
}

/// The last line of a log that reports an error (the processes' own error lines and the
/// supervisor's notes of failures), if any.
pub fn last_error_line(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    const WORDS: [&str; 7] = [
        "error", "panick", "cannot", "fail", "refused", "invalid", "stalled",
    ];
    text.lines()
        .rev()
        .find(|l| {
            let l = l.to_ascii_lowercase();
            WORDS.iter().any(|w| l.contains(w))
        })
        .map(str::to_string)
}
