//! TOML configuration of teleimp: loading and checking, with one error type.
//!
//! Every configuration struct uses `#[serde(deny_unknown_fields)]` and implements
//! [`Validate`] for what its types cannot say (ranges, matrices that must be positive
//! definite). [`load_validated`] reads a file, or takes the built-in defaults, and runs the
//! same validation on both; any refusal becomes one [`ConfigError`] that names the file, the
//! line, the key and the reason, before anything starts.
//!
//! Not for where files live or which process reads which: the processes and the CLI decide.
//! Depends on serde and toml only, so the pure crates can validate their own parameters.

mod peer;

pub use peer::Peer;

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

/// Reads and parses `path`.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: String::new(),
        reason: format!("cannot read the file: {e}"),
    })?;
    parse(&text, path)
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
    let (value, origin) = match path {
        Some(p) => (load::<T>(p)?, p.to_path_buf()),
        None => {
            let origin = PathBuf::from(format!("<built-in {builtin_name}>"));
            (parse::<T>(text, &origin)?, origin)
        }
    };
    value.validate().map_err(|e| e.at(&origin))?;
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
    let (value, origin) = match path {
        Some(p) => (load::<T>(p)?, p.to_path_buf()),
        None => (
            T::default(),
            PathBuf::from(format!("<built-in defaults of {name}>")),
        ),
    };
    value.validate().map_err(|e| e.at(&origin))?;
    Ok(value)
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
            format!("{}: key 'rate': must be positive", bad.display())
        );
        // The built-in defaults are refused the same way: no value escapes validation.
        let e = load_validated::<Ranged>(None, "x").unwrap_err();
        assert_eq!(
            e.to_string(),
            "<built-in defaults of x>: key 'rate': must be positive"
        );
        assert_eq!(Invalid::new("f_0", "r").within("switch").key, "switch.f_0");
        let e = load_or_builtin::<Ranged>(None, "rate = -1.0\n", "r.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "<built-in r.toml>: key 'rate': must be positive"
        );
        let r = load_or_builtin::<Ranged>(Some(&good), "rate = -1.0\n", "r.toml");
        assert_eq!(r.unwrap(), Ranged { rate: 2.0 });
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
