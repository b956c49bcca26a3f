//! The sensing processes' heartbeat counters: the driver's own counts and what the source
//! counted on its side.

use ipc_types::{AcquisitionCounters, EmgCounters, FtCounters, HeartbeatCounters, MocapCounters};

use super::SourceStats;

/// Heartbeat counters the driver fills from its own counts and the source's.
pub trait StreamCounters: HeartbeatCounters {
    fn from_parts(base: AcquisitionCounters, source: SourceStats) -> Self;
    /// Appended to the exit summary (what the source counted on its side).
    fn summary(&self) -> String {
        String::new()
    }
}

impl StreamCounters for AcquisitionCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        AcquisitionCounters {
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            ..b
        }
    }
}

impl StreamCounters for FtCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        FtCounters {
            samples: b.samples,
            late: b.late,
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            stale: b.stale,
            loops: b.loops,
            records: s.records,
            reordered: s.reordered,
            flagged: s.flagged,
            restarts: s.restarts,
        }
    }

    fn summary(&self) -> String {
        format!(
            "; {} records, {} reordered, {} refused, {} restarts",
            self.records, self.reordered, self.bad, self.restarts
        )
    }
}

impl StreamCounters for MocapCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        MocapCounters {
            samples: b.samples,
            late: b.late,
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            stale: b.stale,
            loops: b.loops,
            records: s.records,
            reordered: s.reordered,
            dropouts: s.dropouts,
            partial: s.partial,
            restarts: s.restarts,
        }
    }

    fn summary(&self) -> String {
        format!(
            "; {} frames received, {} dropouts (wrist untracked), {} partial, {} reordered, \
             {} refused, {} restarts",
            self.records, self.dropouts, self.partial, self.reordered, self.bad, self.restarts
        )
    }
}

impl StreamCounters for EmgCounters {
    fn from_parts(b: AcquisitionCounters, s: SourceStats) -> Self {
        EmgCounters {
            samples: b.samples,
            late: b.late,
            gaps: b.gaps + s.gaps,
            bad: b.bad + s.bad,
            stale: b.stale,
            loops: b.loops,
            records: s.records,
            reordered: s.reordered,
            late_chunks: s.late_chunks,
        }
    }

    fn summary(&self) -> String {
        format!(
            "; {} chunks, {} late chunks, {} reordered, {} refused",
            self.records, self.late_chunks, self.reordered, self.bad
        )
    }
}
