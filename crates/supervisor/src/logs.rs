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

/// How much of the end of a log the supervisor reads for its messages: a log grows for as
/// long as its process runs, and what a message quotes is in its last lines.
pub const TAIL_BYTES: u64 = 64 << 10;

/// The last [`TAIL_BYTES`] of a log as text (a line cut at the start is dropped; bytes
/// that are not UTF-8 are replaced), empty if it cannot be read.
fn end_of(path: &Path) -> String {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = std::fs::File::open(path) else {
        return String::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let start = len.saturating_sub(TAIL_BYTES);
    if f.seek(SeekFrom::Start(start)).is_err() {
        return String::new();
    }
    let mut bytes = Vec::new();
    if f.take(TAIL_BYTES).read_to_end(&mut bytes).is_err() {
        return String::new();
    }
    let text = String::from_utf8_lossy(&bytes);
    match (start > 0, text.find('\n')) {
        (true, Some(i)) => text[i + 1..].to_string(),
        _ => text.into_owned(),
    }
}

/// Last lines of a log, for error messages.
pub fn tail(path: &Path, lines: usize) -> String {
    let text = end_of(path);
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n    ")
}

/// The last line of a log that reports an error (the processes' own error lines and the
/// supervisor's notes of failures), if any, among its last [`TAIL_BYTES`].
pub fn last_error_line(path: &Path) -> Option<String> {
    let text = end_of(path);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_end_of_a_long_log_is_read() {
        let dir = std::env::temp_dir().join(format!("teleimp-logs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("p.log");
        // A 1 GiB log (sparse: NUL bytes) ending in a few lines.
        let f = std::fs::File::create(&log).unwrap();
        f.set_len(1 << 30).unwrap();
        drop(f);
        let mut f = OpenOptions::new().append(true).open(&log).unwrap();
        writeln!(f, "\nstarted\nerror: cannot bind\nbye").unwrap();
        assert_eq!(tail(&log, 2), "error: cannot bind\n    bye");
        assert_eq!(last_error_line(&log).as_deref(), Some("error: cannot bind"));
        // A short log is read whole.
        std::fs::write(&log, "a\nfailed: x\nb\n").unwrap();
        assert_eq!(tail(&log, 5), "a\n    failed: x\n    b");
        assert_eq!(last_error_line(&log).as_deref(), Some("failed: x"));
        assert_eq!(tail(&dir.join("none.log"), 3), "");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
