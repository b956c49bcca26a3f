//! Rate-limited log lines: a process that logs what it refuses (malformed datagrams, a
//! failing socket) prints at most a few lines of one kind per second, and says how many it
//! held back, so a flood of bad input cannot flood its log or slow its loop.

/// At most `lines_per_s` lines of one kind per second, and how many were held back.
#[derive(Debug, Clone)]
pub struct LogLimit {
    lines_per_s: u32,
    window_ns: u64,
    lines: u32,
    suppressed: u64,
}

impl LogLimit {
    pub const fn new(lines_per_s: u32) -> Self {
        Self {
            lines_per_s,
            window_ns: 0,
            lines: 0,
            suppressed: 0,
        }
    }

    /// Some(lines held back since the last one printed) if a line may be printed at
    /// `now_ns`; None if it is to be held back.
    pub fn allow(&mut self, now_ns: u64) -> Option<u64> {
        if now_ns.saturating_sub(self.window_ns) >= 1_000_000_000 {
            self.window_ns = now_ns;
            self.lines = 0;
        }
        if self.lines < self.lines_per_s {
            self.lines += 1;
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

/// What to append to a line after `n` were held back: nothing, or how many.
pub fn held_back(n: u64) -> String {
    if n == 0 {
        String::new()
    } else {
        format!(" ({n} more since the last such line)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_few_lines_per_second_then_the_count_of_those_held_back() {
        let s = 1_000_000_000;
        let mut limit = LogLimit::new(2);
        assert_eq!(limit.allow(s), Some(0));
        assert_eq!(limit.allow(s + 1), Some(0));
        assert_eq!(limit.allow(s + 2), None);
        assert_eq!(limit.allow(s + 3), None);
        // The next second: the first line says how many were held back.
        assert_eq!(limit.allow(2 * s), Some(2));
        assert_eq!(limit.allow(2 * s + 1), Some(0));
        assert_eq!(held_back(0), "");
        assert_eq!(held_back(2), " (2 more since the last such line)");
    }
}
