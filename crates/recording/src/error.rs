//! The one error type of the crate: the file and what went wrong with it.

use std::fmt;
use std::path::{Path, PathBuf};

/// A recording that could not be written, read or recovered.
#[derive(Debug)]
pub struct RecordingError {
    pub path: PathBuf,
    pub reason: String,
    /// The reason names the path itself ("disk full (ENOSPC) writing PATH"): it is shown
    /// alone.
    names_path: bool,
}

impl RecordingError {
    pub fn new(path: &Path, reason: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            reason: reason.into(),
            names_path: false,
        }
    }

    /// `path` is a directory where a recording's file belongs.
    pub fn is_a_directory(path: &Path, what: &str) -> Self {
        Self {
            path: path.to_path_buf(),
            reason: format!("{} is a directory ({what})", path.display()),
            names_path: true,
        }
    }

    /// An OS error of `context` (e.g. "cannot create the file") on `path`, by its name
    /// where it has one ([`os_error_name`]).
    pub fn io(path: &Path, context: &str, e: &std::io::Error) -> Self {
        Self::os(path, context, e.raw_os_error(), &e.to_string())
    }

    /// An error of the `mcap` crate, explained for a person.
    pub fn mcap(path: &Path, context: &str, e: &mcap::McapError) -> Self {
        Self::mcap_after(path, context, e, None)
    }

    /// An error of the `mcap` crate while it wrote to a sink that saw the OS error
    /// `sink_errno` (the crate wraps some write errors where their io::Error cannot be
    /// reached: those of the records it encodes with binrw).
    pub(crate) fn mcap_after(
        path: &Path,
        context: &str,
        e: &mcap::McapError,
        sink_errno: Option<i32>,
    ) -> Self {
        let errno = match e {
            mcap::McapError::Io(io) => io.raw_os_error(),
            _ => None,
        }
        .or(sink_errno);
        Self::os(path, context, errno, &explain(e))
    }

    fn os(path: &Path, context: &str, errno: Option<i32>, message: &str) -> Self {
        match errno.and_then(|n| os_error_name(path, n)) {
            Some(named) => Self {
                path: path.to_path_buf(),
                reason: format!("{named} ({context})"),
                names_path: true,
            },
            None => Self::new(path, format!("{context}: {message}")),
        }
    }
}

/// What the OS error `errno` means for the file `path`, where its own message would not
/// say it plainly: a full disk or quota, a file too large for its file system, a directory
/// where the file belongs. None for every other error.
pub fn os_error_name(path: &Path, errno: i32) -> Option<String> {
    let p = path.display();
    Some(match errno {
        libc::ENOSPC => format!("disk full (ENOSPC) writing {p}"),
        libc::EDQUOT => format!("disk quota exceeded (EDQUOT) writing {p}"),
        libc::EFBIG => format!("file too large for its file system (EFBIG) writing {p}"),
        libc::EISDIR => format!("{p} is a directory"),
        _ => return None,
    })
}

impl fmt::Display for RecordingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.names_path {
            write!(f, "{}", self.reason)
        } else {
            write!(f, "{}: {}", self.path.display(), self.reason)
        }
    }
}

impl std::error::Error for RecordingError {}

/// The `mcap` crate's message, with what it most likely means for a teleimp recording.
pub(crate) fn explain(e: &mcap::McapError) -> String {
    use mcap::McapError as E;
    match e {
        E::UnexpectedEof => "the file ends in the middle of a record: it was not closed \
             (a killed recorder?); `teleimp record --recover FILE` rebuilds it"
            .into(),
        E::UnexpectedEoc => "a chunk ends in the middle of a record: the file was not closed \
             (a killed recorder?); `teleimp record --recover FILE` rebuilds it"
            .into(),
        E::BadMagic => "not an MCAP file (its first or last 8 bytes are not the MCAP magic); \
             if the recorder died, `teleimp record --recover FILE` rebuilds it"
            .into(),
        E::BadFooter => "the footer is missing or damaged; `teleimp record --recover FILE` \
             rebuilds the file"
            .into(),
        E::Parse(p) => format!("a record could not be parsed (corrupt file): {p}"),
        // The crate's own words ("I/O error from writing, or reading a compression stream")
        // hide the OS error: say it.
        E::Io(io) => match io.raw_os_error() {
            Some(libc::EISDIR) => "the path is a directory, not a file".into(),
            _ => format!("I/O error: {io}"),
        },
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io;

    #[test]
    fn os_errors_are_named_with_the_path() {
        let p = Path::new("/data/run.mcap");
        let enospc = io::Error::from_raw_os_error(libc::ENOSPC);
        let e = RecordingError::io(p, "cannot write", &enospc);
        assert_eq!(
            e.to_string(),
            "disk full (ENOSPC) writing /data/run.mcap (cannot write)"
        );
        assert_eq!(e.path, p);
        // Through the mcap crate's wrapper, and from the sink when the wrapper hides it.
        let wrapped = mcap::McapError::Io(io::Error::from_raw_os_error(libc::ENOSPC));
        let e = RecordingError::mcap(p, "cannot write a message", &wrapped);
        assert_eq!(
            e.to_string(),
            "disk full (ENOSPC) writing /data/run.mcap (cannot write a message)"
        );
        let hidden = mcap::McapError::UnexpectedEof;
        let e = RecordingError::mcap_after(p, "cannot flush", &hidden, Some(libc::EDQUOT));
        assert_eq!(
            e.to_string(),
            "disk quota exceeded (EDQUOT) writing /data/run.mcap (cannot flush)"
        );
        let e = RecordingError::io(
            p,
            "cannot create the file",
            &io::Error::from_raw_os_error(libc::EISDIR),
        );
        assert_eq!(
            e.to_string(),
            "/data/run.mcap is a directory (cannot create the file)"
        );
        // Others keep their own message, and the crate's wrapper no longer hides it.
        let eio = mcap::McapError::Io(io::Error::from_raw_os_error(libc::EIO));
        let e = RecordingError::mcap(p, "cannot write", &eio);
        assert_eq!(
            e.to_string(),
            "/data/run.mcap: cannot write: I/O error: Input/output error (os error 5)"
        );
        assert_eq!(os_error_name(p, libc::EACCES), None);
    }
}

/// What is wrong with a pattern, a channel or a message, before a file is named (a
/// [`RecordingError`] adds the file and where in it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FormatError {
    EmptyPattern,
    PatternChar {
        pattern: String,
        c: char,
    },
    /// A message decoded as another type than the one it carries.
    WrongType {
        service: String,
        carries: &'static str,
        asked: &'static str,
    },
    MessageLength {
        name: &'static str,
        size: usize,
        len: usize,
    },
    Encapsulation([u8; 4]),
    NoSchema {
        topic: String,
    },
    Encoding {
        topic: String,
        schema: String,
        message: String,
    },
    UnknownSchema {
        topic: String,
        schema: String,
    },
    OtherLayout {
        topic: String,
        schema: String,
    },
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use crate::schema::{MESSAGE_ENCODING, SCHEMA_ENCODING};
        match self {
            Self::EmptyPattern => write!(f, "an empty service pattern selects nothing"),
            Self::PatternChar { pattern, c } => write!(
                f,
                "service pattern '{pattern}' contains '{c}'; use letters, digits, '/', '_', '-' \
                 and '*'"
            ),
            Self::WrongType {
                service,
                carries,
                asked,
            } => {
                write!(f, "'{service}' carries {carries}, not {asked}")
            }
            Self::MessageLength { name, size, len } => write!(
                f,
                "a {name} message must be {} bytes (4 + {size}), this one is {len}",
                size + 4
            ),
            Self::Encapsulation(h) => write!(
                f,
                "encapsulation header {h:02x?} is not CDR little-endian {:02x?}",
                crate::cdr::ENCAPSULATION
            ),
            Self::NoSchema { topic } => write!(f, "channel '{topic}' has no schema"),
            Self::Encoding {
                topic,
                schema,
                message,
            } => write!(
                f,
                "channel '{topic}' is {schema}/{message}, not {SCHEMA_ENCODING}/{MESSAGE_ENCODING}"
            ),
            Self::UnknownSchema { topic, schema } => {
                write!(
                    f,
                    "channel '{topic}': schema '{schema}' is not a teleimp sample type"
                )
            }
            Self::OtherLayout { topic, schema } => write!(
                f,
                "channel '{topic}': the recorded definition of {schema} differs from this \
                 build's (recorded with another layout)"
            ),
        }
    }
}

impl std::error::Error for FormatError {}
