//! Which services to record or replay: name patterns where `*` stands for any text.

use crate::FormatError;

/// A set of service-name patterns; empty selects every service.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Selection {
    pub patterns: Vec<String>,
}

impl Selection {
    pub fn new(patterns: &[String]) -> Result<Self, FormatError> {
        for p in patterns {
            if p.is_empty() {
                return Err(FormatError::EmptyPattern);
            }
            if let Some(c) = p
                .chars()
                .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '/' | '_' | '-' | '*')))
            {
                let pattern = p.clone();
                return Err(FormatError::PatternChar { pattern, c });
            }
        }
        Ok(Self {
            patterns: patterns.to_vec(),
        })
    }

    /// True if `service` (a name without the graph prefix) is selected.
    pub fn matches(&self, service: &str) -> bool {
        self.patterns.is_empty() || self.patterns.iter().any(|p| glob(p, service))
    }
}

/// `*` matches any run of characters (also '/'); everything else matches itself.
fn glob(pattern: &str, name: &str) -> bool {
    let Some((head, rest)) = pattern.split_once('*') else {
        return pattern == name;
    };
    let Some(mut tail) = name.strip_prefix(head) else {
        return false;
    };
    let parts: Vec<&str> = rest.split('*').collect();
    let (last, middle) = parts.split_last().expect("split yields at least one part");
    for part in middle {
        match tail.find(part) {
            Some(i) => tail = &tail[i + part.len()..],
            None => return false,
        }
    }
    tail.len() >= last.len() && tail.ends_with(last)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sel(p: &[&str]) -> Selection {
        Selection::new(&p.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn patterns_match_like_globs() {
        assert!(sel(&[]).matches("anything"));
        let s = sel(&["sensors/*", "robot/state"]);
        assert!(s.matches("sensors/emg") && s.matches("sensors/ft") && s.matches("robot/state"));
        assert!(!s.matches("robot/command") && !s.matches("xsensors/emg"));
        assert!(sel(&["*"]).matches("system/heartbeat"));
        assert!(sel(&["*/state"]).matches("robot/state"));
        assert!(!sel(&["*/state"]).matches("robot/state2"));
        assert!(sel(&["s*r*/*"]).matches("solver/min_effort"));
        assert!(!sel(&["a*a"]).matches("a"));
        assert!(sel(&["a*a"]).matches("aa"));
    }

    #[test]
    fn bad_patterns_are_refused() {
        assert!(Selection::new(&["".into()]).is_err());
        let e = Selection::new(&["sensors/emg?".into()]).unwrap_err();
        assert!(e.to_string().contains("'?'"), "{e}");
    }
}
