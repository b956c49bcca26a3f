//! TOML configuration of teleimp: loading and checking, with one error type.
//!
//! Every configuration struct uses `#[serde(deny_unknown_fields)]` and implements
//! [`Validate`] for what its types cannot say (ranges, matrices that must be positive
//! definite). [`load_validated`] reads a file, or takes the built-in defaults, and runs the
//! same validation on both; any refusal becomes one [`ConfigError`] that names the file, the
//! line, the key and the reason, before anything starts. Files are read through
//! [`read_text`], which refuses a file larger than the cap of its kind ([`CONFIG_CAP`])
//! unread.
//!
//! Values that are checked the same wherever they appear are types ([`Spd6`],
//! [`JointStiffness`]): checked when read, never again. A bound on a number is a [`Range`]
//! with its unit ([`RATIO`] for 0..=1): its check and its message come from the same
//! bounds.
//!
//! Not for where files live or which process reads which: the processes and the CLI decide.
//! Depends on serde and toml only, so the pure crates can validate their own parameters.

mod peer;
mod range;
mod types;

pub use peer::{Peer, PeerError};
pub use range::{FlagError, Range, RATIO};
pub use types::{JointStiffness, OutOfRange, Spd6, SpdError};

use serde::de::DeserializeOwned;
use std::fmt;
use std::path::{Path, PathBuf};

/// A configuration that could not be loaded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// The file (or "<embedded NAME>" for built-in defaults).
    pub file: PathBuf,
    /// 1-based line, when the parser knows it.
    pub line: Option<usize>,
    /// Dotted path of the key, e.g. `process[1].binary` ("" for the whole file).
    pub key: String,
    pub reason: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": key '{}'", self.key)?;
        }
        write!(f, ": {}", self.reason)
    }
}

impl std::error::Error for ConfigError {}

/// The most a file that is read whole may hold, and what such a file is (for the refusal).
///
/// Every text file taken from outside (configuration, graph, operator calibration, URDF) is
/// read through [`read_text`] with the cap of its kind, so a wrong path (a recording, a log,
/// a device, a 1 GB sparse file) is refused at once by its size instead of being held whole
/// in memory and parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SizeCap {
    pub bytes: u64,
    /// What a file of this kind is, with its article: "a configuration file".
    pub what: &'static str,
}

/// Process, solver, simulator and scenario configuration files: 1 MiB. The largest
/// shipped is 2.9 kB (configs/fri-bridge/default.toml) and every value of such a file is a
/// few numbers; a cap some 350 times that leaves room for comments and hand-made files and
/// still refuses anything that is not a configuration before it is read.
pub const CONFIG_CAP: SizeCap = SizeCap {
    bytes: 1 << 20,
    what: "a configuration file",
};

/// A byte count for a person: `1073741824 bytes (1.0 GiB)`.
pub fn bytes_text(n: u64) -> String {
    const UNITS: [&str; 4] = ["KiB", "MiB", "GiB", "TiB"];
    let mut v = n as f64;
    let mut unit = None;
    for u in UNITS {
        if v < 1024.0 {
            break;
        }
        v /= 1024.0;
        unit = Some(u);
    }
    match unit {
        Some(u) => format!("{n} bytes ({v:.1} {u})"),
        None => format!("{n} bytes"),
    }
}

/// Reads the text file `path` whole, refusing it unread when it holds more than `cap`, and
/// refusing it as soon as more than `cap` bytes came from it (a file that grows while it is
/// read, a pipe, a device such as /dev/zero). A directory is refused by name. The error
/// names the file, its size and the cap.
pub fn read_text(path: &Path, cap: SizeCap) -> Result<String, ConfigError> {
    use std::io::Read;
    let refuse = |reason: String| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: String::new(),
        reason,
    };
    let file =
        std::fs::File::open(path).map_err(|e| refuse(format!("cannot read the file: {e}")))?;
    let meta = file
        .metadata()
        .map_err(|e| refuse(format!("cannot read the file: {e}")))?;
    if meta.is_dir() {
        return Err(refuse(format!("is a directory, not {}", cap.what)));
    }
    let limit = || {
        format!(
            "{} may hold at most {}; refused unread",
            cap.what,
            bytes_text(cap.bytes)
        )
    };
    if meta.len() > cap.bytes {
        return Err(refuse(format!(
            "the file holds {}: {}",
            bytes_text(meta.len()),
            limit()
        )));
    }
    let mut text = String::new();
    file.take(cap.bytes + 1)
        .read_to_string(&mut text)
        .map_err(|e| refuse(format!("cannot read the file: {e}")))?;
    if text.len() as u64 > cap.bytes {
        return Err(refuse(format!(
            "more than {} came from it (it grew while read, or is not a regular file): {} \
             may hold at most that",
            bytes_text(cap.bytes),
            cap.what
        )));
    }
    Ok(text)
}

/// Reads and parses `path`, a configuration file ([`CONFIG_CAP`]).
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    load_capped(path, CONFIG_CAP)
}

/// Reads and parses `path`, a file of the kind of `cap`.
pub fn load_capped<T: DeserializeOwned>(path: &Path, cap: SizeCap) -> Result<T, ConfigError> {
    parse(&read_text(path, cap)?, path)
}

/// The 1-based line of the dotted `key` (`process[1].binary`, `t_f[1][2]`) in the TOML
/// `text`: where its value is written, or where the deepest table or array on its path
/// is when the key itself is not in the file. None when not even its first part is (a
/// default value), or when `text` is not TOML.
pub fn line_of_key(text: &str, key: &str) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    enum Part<'a> {
        Key(&'a str),
        Index(usize),
    }
    let mut parts = Vec::new();
    for dotted in key.split('.') {
        let (name, mut rest) = match dotted.find('[') {
            Some(i) => dotted.split_at(i),
            None => (dotted, ""),
        };
        if !name.is_empty() {
            parts.push(Part::Key(name));
        }
        while let Some(r) = rest.strip_prefix('[') {
            let (index, after) = r.split_once(']')?;
            parts.push(Part::Index(index.parse().ok()?));
            rest = after;
        }
    }
    let line = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
    let doc = DeTable::parse(text).ok()?;
    let mut at: Option<usize> = None;
    let mut table = Some(doc.get_ref());
    let mut value: Option<&DeValue> = None;
    for part in parts {
        let next = match (part, table, value) {
            (Part::Key(name), Some(t), _) => t
                .iter()
                .find(|(k, _)| k.get_ref().as_ref() == name)
                .map(|(k, v)| (k.span().start, v)),
            (Part::Index(i), _, Some(DeValue::Array(a))) => a.get(i).map(|v| (v.span().start, v)),
            _ => None,
        };
        let Some((offset, v)) = next else {
            break;
        };
        at = Some(line(offset));
        value = Some(v.get_ref());
        table = match v.get_ref() {
            DeValue::Table(t) => Some(t),
            _ => None,
        };
    }
    at
}

/// Loads and validates `path`, or without one the built-in `text` of the file
/// `builtin_name` (shipped in configs/), which passes the same validation.
pub fn load_or_builtin<T>(
    path: Option<&Path>,
    text: &str,
    builtin_name: &str,
) -> Result<T, ConfigError>
where
    T: DeserializeOwned + Validate,
{
    match path {
        Some(p) => load_and_validate(p),
        None => {
            let origin = PathBuf::from(format!("<built-in {builtin_name}>"));
            let value: T = parse(text, &origin)?;
            value.validate().map_err(|e| e.located(&origin, text))?;
            Ok(value)
        }
    }
}

/// Reads, parses and validates the configuration file `path`; a refused value is named
/// with its line.
fn load_and_validate<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = read_text(path, CONFIG_CAP)?;
    let value: T = parse(&text, path)?;
    value.validate().map_err(|e| e.located(path, &text))?;
    Ok(value)
}

/// Parses `text` as if read from `origin` (used for messages only).
pub fn parse<T: DeserializeOwned>(text: &str, origin: &Path) -> Result<T, ConfigError> {
    let line_of = |span: Option<std::ops::Range<usize>>| {
        span.map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1)
    };
    // Not TOML at all: the parser's error, at its line.
    let deserializer = toml::Deserializer::parse(text).map_err(|e| ConfigError {
        file: origin.to_path_buf(),
        line: line_of(e.span()),
        key: String::new(),
        reason: e.message().trim().to_string(),
    })?;
    serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let mut key = e.path().to_string();
        if key == "." {
            key.clear();
        }
        let inner = e.inner();
        let reason = inner.message().trim().to_string();
        // serde names an unknown field in the message, the path stops at its parent...
        if let Some(field) = reason
            .strip_prefix("unknown field `")
            .and_then(|r| r.split('`').next())
        {
            // ... except sometimes at the top level, where it already ends with the field.
            if key.is_empty() {
                key = field.to_string();
            } else if key != field && !key.ends_with(&format!(".{field}")) {
                key = format!("{key}.{field}");
            }
        }
        let line = line_of(inner.span());
        ConfigError {
            file: origin.to_path_buf(),
            line,
            key,
            reason,
        }
    })
}

/// A value that must be checked beyond its type (a range, a file that must exist): the
/// error is reported like a parse error.
pub fn invalid(origin: &Path, key: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        file: origin.to_path_buf(),
        line: None,
        key: key.into(),
        reason: reason.into(),
    }
}

/// What a value is refused for: the dotted key below the value's own table and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    pub key: String,
    pub reason: String,
}

impl Invalid {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// The same refusal for the table `parent` this value sits in (`switch` + `f_0` ->
    /// `switch.f_0`).
    pub fn within(self, parent: &str) -> Self {
        let key = if self.key.is_empty() {
            parent.to_string()
        } else {
            format!("{parent}.{}", self.key)
        };
        Self { key, ..self }
    }

    /// The refusal as a [`ConfigError`] of the file (or built-in defaults) `origin`.
    pub fn at(self, origin: &Path) -> ConfigError {
        invalid(origin, self.key, self.reason)
    }

    /// The refusal as a [`ConfigError`] of the file `origin` whose text is `text`, with the
    /// line of the key ([`line_of_key`]).
    pub fn located(self, origin: &Path, text: &str) -> ConfigError {
        let line = line_of_key(text, &self.key);
        ConfigError {
            line,
            ..self.at(origin)
        }
    }
}

/// A configuration that checks its own values beyond their types.
pub trait Validate {
    fn validate(&self) -> Result<(), Invalid>;
}

/// Loads and validates `path`, or without one the built-in defaults (`T::default()`),
/// which pass the same validation (named `<built-in defaults of NAME>` in the error).
pub fn load_validated<T>(path: Option<&Path>, name: &str) -> Result<T, ConfigError>
where
    T: DeserializeOwned + Default + Validate,
{
    match path {
        Some(p) => load_and_validate(p),
        None => {
            let value = T::default();
            let origin = PathBuf::from(format!("<built-in defaults of {name}>"));
            value.validate().map_err(|e| e.at(&origin))?;
            Ok(value)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        rate: f64,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        name: String,
        #[serde(default)]
        item: Vec<Inner>,
    }

    #[test]
    fn good_file_parses() {
        let v: Outer = parse("name = 'a'\n[[item]]\nrate = 2.0\n", Path::new("x.toml")).unwrap();
        assert_eq!(v.item, vec![Inner { rate: 2.0 }]);
    }

    #[test]
    fn unknown_key_names_file_line_and_key() {
        let text = "name = 'a'\n[[item]]\nrate = 1.0\n[[item]]\nrate = 2.0\nrat = 3\n";
        let e = parse::<Outer>(text, Path::new("g.toml")).unwrap_err();
        assert_eq!(e.key, "item[1].rat");
        assert_eq!(e.line, Some(6));
        let msg = e.to_string();
        assert!(
            msg.starts_with("g.toml:6: key 'item[1].rat': unknown field `rat`"),
            "{msg}"
        );
    }

    #[test]
    fn unknown_top_level_key() {
        let e = parse::<Outer>("name = 'a'\nnmae = 'b'\n", Path::new("g.toml")).unwrap_err();
        assert_eq!(e.key, "nmae");
        #[derive(Debug, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        #[allow(dead_code)]
        struct WithDefaults {
            rate: f64,
        }
        impl Default for WithDefaults {
            fn default() -> Self {
                Self { rate: 1.0 }
            }
        }
        let e = parse::<WithDefaults>("rat = 2.0\n", Path::new("g.toml")).unwrap_err();
        assert_eq!(e.key, "rat");
    }

    #[test]
    fn wrong_type_names_the_key() {
        let e = parse::<Outer>("name = 'a'\n[[item]]\nrate = 'fast'\n", Path::new("g.toml"))
            .unwrap_err();
        assert_eq!(e.key, "item[0].rate");
        assert_eq!(e.line, Some(3));
        assert!(e.reason.contains("invalid type"), "{}", e.reason);
    }

    #[test]
    fn missing_key_and_missing_file() {
        let e = parse::<Outer>("", Path::new("g.toml")).unwrap_err();
        assert!(e.reason.contains("missing field `name`"), "{e}");
        let e = load::<Outer>(Path::new("/nonexistent/teleimp.toml")).unwrap_err();
        assert!(
            e.to_string()
                .contains("/nonexistent/teleimp.toml: cannot read"),
            "{e}"
        );
    }

    #[test]
    fn syntax_error_has_a_line() {
        let e = parse::<Outer>("name = 'a'\n[[item]\n", Path::new("g.toml")).unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields, default)]
    struct Ranged {
        rate: f64,
    }

    impl Default for Ranged {
        fn default() -> Self {
            Self { rate: -1.0 }
        }
    }

    impl Validate for Ranged {
        fn validate(&self) -> Result<(), Invalid> {
            if self.rate > 0.0 {
                Ok(())
            } else {
                Err(Invalid::new("rate", "must be positive"))
            }
        }
    }

    #[test]
    fn load_validated_checks_files_and_defaults_alike() {
        let dir = std::env::temp_dir().join(format!("teleimp-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.toml");
        std::fs::write(&good, "rate = 2.0\n").unwrap();
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "rate = -2.0\n").unwrap();
        assert_eq!(
            load_validated::<Ranged>(Some(&good), "x").unwrap(),
            Ranged { rate: 2.0 }
        );
        let e = load_validated::<Ranged>(Some(&bad), "x").unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{}:1: key 'rate': must be positive", bad.display())
        );
        // The built-in defaults are refused the same way: no value escapes validation.
        let e = load_validated::<Ranged>(None, "x").unwrap_err();
        assert_eq!(
            e.to_string(),
            "<built-in defaults of x>: key 'rate': must be positive"
        );
        assert_eq!(Invalid::new("f_0", "r").within("switch").key, "switch.f_0");
        let e = load_or_builtin::<Ranged>(None, "\nrate = -1.0\n", "r.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "<built-in r.toml>:2: key 'rate': must be positive"
        );
        let r = load_or_builtin::<Ranged>(Some(&good), "rate = -1.0\n", "r.toml");
        assert_eq!(r.unwrap(), Ranged { rate: 2.0 });
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("teleimp-config-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_file_over_the_cap_is_refused_unread() {
        let dir = scratch("cap");
        // 1 GiB of nothing (sparse): refused by its size, before a byte is read.
        let big = dir.join("big.toml");
        std::fs::File::create(&big)
            .unwrap()
            .set_len(1 << 30)
            .unwrap();
        let e = load::<Outer>(&big).unwrap_err();
        assert_eq!(
            (e.file.as_path(), e.line, e.key.as_str()),
            (big.as_path(), None, "")
        );
        assert_eq!(
            e.to_string(),
            format!(
                "{}: the file holds 1073741824 bytes (1.0 GiB): a configuration file may hold \
                 at most 1048576 bytes (1.0 MiB); refused unread",
                big.display()
            )
        );
        // One byte over the cap is over; exactly the cap is not.
        let cap = SizeCap {
            bytes: 16,
            what: "a test file",
        };
        let f = dir.join("f.toml");
        std::fs::write(&f, "name = 'abcdefg'\n").unwrap();
        let e = read_text(&f, SizeCap { bytes: 15, ..cap }).unwrap_err();
        assert!(
            e.reason
                .starts_with("the file holds 17 bytes: a test file may hold at most 15 bytes"),
            "{e}"
        );
        std::fs::write(&f, "name = 'abcdef'\n").unwrap();
        assert_eq!(read_text(&f, cap).unwrap(), "name = 'abcdef'\n");
        // A directory is named as one.
        let e = load::<Outer>(&dir).unwrap_err();
        assert_eq!(e.reason, "is a directory, not a configuration file", "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_device_or_growing_file_stops_at_the_cap() {
        // /dev/zero has no size and never ends: reading stops one byte past the cap.
        let e = read_text(Path::new("/dev/zero"), CONFIG_CAP).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/dev/zero: more than 1048576 bytes (1.0 MiB) came from it (it grew while read, or \
             is not a regular file): a configuration file may hold at most that"
        );
    }

    #[test]
    fn keys_are_found_at_their_lines() {
        let text = "# c\nname = 'a'\n[[item]]\nrate = 1.0\n[[item]]\n\nrate = [1.0,\n 2.0]\n\
                    [t]\nm = [[1, 2],\n [3, 4]]\n[t.u]\nv = 1\n";
        assert_eq!(line_of_key(text, "name"), Some(2));
        assert_eq!(line_of_key(text, "item[0].rate"), Some(4));
        assert_eq!(line_of_key(text, "item[1].rate"), Some(7));
        assert_eq!(line_of_key(text, "item[1].rate[1]"), Some(8));
        assert_eq!(line_of_key(text, "t.m[1][0]"), Some(11));
        assert_eq!(line_of_key(text, "t.u.v"), Some(13));
        // Not in the file: the deepest part that is, or nothing.
        assert_eq!(line_of_key(text, "t.m[7]"), Some(10));
        assert_eq!(line_of_key(text, "missing"), None);
        assert_eq!(line_of_key("not toml [", "name"), None);
    }
}
