//! A value's allowed interval with its unit, written once: the check and the refusal's text
//! come from the same bounds, so a message cannot say `0..=10` where the check refuses 0.

use std::fmt;

use crate::Invalid;

/// An interval of a finite value, each end included or not, with the value's unit ("" for
/// a number without one).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub lo: f64,
    pub hi: f64,
    lo_open: bool,
    hi_open: bool,
    pub unit: &'static str,
}

/// A ratio: 0..=1, without a unit (damping ratios, shares).
pub const RATIO: Range = Range::closed(0.0, 1.0, "");

impl Range {
    /// lo..=hi.
    pub const fn closed(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self::new(lo, hi, false, false, unit)
    }

    /// lo..hi: hi excluded.
    pub const fn below(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self::new(lo, hi, false, true, unit)
    }

    /// lo excluded, ..=hi: a positive value up to hi, for lo = 0.
    pub const fn above(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self::new(lo, hi, true, false, unit)
    }

    /// Both ends excluded.
    pub const fn open(lo: f64, hi: f64, unit: &'static str) -> Self {
        Self::new(lo, hi, true, true, unit)
    }

    const fn new(lo: f64, hi: f64, lo_open: bool, hi_open: bool, unit: &'static str) -> Self {
        Self {
            lo,
            hi,
            lo_open,
            hi_open,
            unit,
        }
    }

    /// `v` is finite and inside (NaN and infinities never are).
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.lo_open {
            v > self.lo
        } else {
            v >= self.lo
        };
        let below = if self.hi_open {
            v < self.hi
        } else {
            v <= self.hi
        };
        v.is_finite() && above && below
    }

    /// Why `v` is refused ("must be within 0 (excluded)..=0.01 s (got 0)"), None if inside.
    pub fn refusal(&self, v: f64) -> Option<String> {
        (!self.contains(v)).then(|| format!("must be within {self} (got {v})"))
    }

    /// `v` as the value of `key`.
    pub fn check(&self, key: impl Into<String>, v: f64) -> Result<(), Invalid> {
        match self.refusal(v) {
            Some(reason) => Err(Invalid::new(key, reason)),
            None => Ok(()),
        }
    }

    /// `v` as the value of the command-line flag `--name` ("--speed must be within ...").
    pub fn flag(&self, name: &str, v: f64) -> Result<(), FlagError> {
        match self.refusal(v) {
            Some(reason) => Err(FlagError {
                flag: name.into(),
                reason,
            }),
            None => Ok(()),
        }
    }

    /// Each entry of the list `key`, the first refused named as `key[i]`.
    pub fn check_each(&self, key: &str, values: &[f64]) -> Result<(), Invalid> {
        values
            .iter()
            .enumerate()
            .try_for_each(|(i, &v)| self.check(format!("{key}[{i}]"), v))
    }
}

/// A command-line flag's value outside its [`Range`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FlagError {
    /// Without its dashes.
    pub flag: String,
    pub reason: String,
}

impl fmt::Display for FlagError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "--{} {}", self.flag, self.reason)
    }
}

impl std::error::Error for FlagError {}

/// `0..=10 kg`, `0..0.5 rad`, `0 (excluded)..=0.01 s`.
impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let lo = if self.lo_open { " (excluded)" } else { "" };
        let dots = if self.hi_open { ".." } else { "..=" };
        let unit = if self.unit.is_empty() { "" } else { " " };
        write!(f, "{}{lo}{dots}{}{unit}{}", self.lo, self.hi, self.unit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_end_is_included_or_not_as_its_text_says() {
        let cases = [
            (Range::closed(0.0, 10.0, "kg"), "0..=10 kg", [true, true]),
            (Range::below(0.0, 0.5, "rad"), "0..0.5 rad", [true, false]),
            (
                Range::above(0.0, 0.01, "s"),
                "0 (excluded)..=0.01 s",
                [false, true],
            ),
            (Range::open(0.0, 1.0, ""), "0 (excluded)..1", [false, false]),
        ];
        for (r, text, [lo, hi]) in cases {
            assert_eq!(r.to_string(), text);
            assert_eq!((r.contains(r.lo), r.contains(r.hi)), (lo, hi), "{text}");
            assert!(r.contains((r.lo + r.hi) / 2.0), "{text}");
            assert!(!r.contains(r.lo - 1.0) && !r.contains(r.hi + 1.0), "{text}");
        }
    }

    #[test]
    fn non_finite_values_are_refused_and_the_refusal_names_the_value() {
        let r = Range::closed(f64::NEG_INFINITY, f64::INFINITY, "N");
        assert!(!r.contains(f64::NAN) && !r.contains(f64::INFINITY));
        assert!(r.contains(1e300));
        let r = Range::above(0.0, 0.01, "s");
        assert_eq!(
            r.refusal(0.0).unwrap(),
            "must be within 0 (excluded)..=0.01 s (got 0)"
        );
        assert_eq!(r.refusal(0.005), None);
        let e = RATIO
            .check_each("joint_damping", &[0.7, 0.7, 1.2])
            .unwrap_err();
        assert_eq!(e.key, "joint_damping[2]");
        assert_eq!(e.reason, "must be within 0..=1 (got 1.2)");
        assert!(RATIO.check("xi", f64::NAN).is_err());
        assert_eq!(
            Range::above(0.0, 1e6, "")
                .flag("speed", 0.0)
                .unwrap_err()
                .to_string(),
            "--speed must be within 0 (excluded)..=1000000 (got 0)"
        );
    }
}
