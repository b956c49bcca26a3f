//! Sensor streams replayed from CSV files: the documented column layouts of teleimp's three
//! sensor streams, row-by-row validation with line numbers, and resampling onto a stream's
//! own rate.
//!
//! File format (all three layouts): an optional number of comment lines starting with `#`,
//! then a header line naming the columns exactly (`time_s,...`), then one row per sample of
//! comma-separated finite numbers. `time_s` is the sample time in seconds and must strictly
//! increase; the rows need not be evenly spaced. Blank lines are ignored. See [`EMG`],
//! [`MOCAP`] and [`FT`] for the columns, [`mocap`] and [`ft`] for their rows as samples.
//!
//! Resampling: a stream at `rate_hz` takes the values at t_k = t_first + k / rate_hz by
//! linear interpolation between the two rows around t_k ([`Table::locate`], [`Table::lerp`];
//! [`mocap::frame_at`] interpolates the wrist orientation by slerp instead). Where the file
//! has the stream's rate and its times lie on the grid, the rows come out unchanged. An
//! interval between rows longer than 1.5 times the file's median interval is a gap (rows
//! missing in the file); samples taken across it are flagged.
//!
//! A stream recorded to MCAP is replayed the same way: [`recorded::table`] turns a
//! service's samples into a [`Table`] (reading the file is crates/recording's job).
//!
//! Not for live acquisition, clocks or IPC (the acquisition processes do that).

pub mod ft;
pub mod mocap;
pub mod recorded;

use std::io::BufRead;
use std::path::{Path, PathBuf};

/// The columns of one stream's CSV files, after `time_s`, and the physical range of each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub stream: &'static str,
    pub columns: &'static [&'static str],
    /// The range of each column (as many as `columns`).
    pub limits: &'static [Limit],
}

/// The physical range of a column: |value| <= `max_abs`, in `unit`. A value outside is
/// refused with its file, line, column and value, before it reaches a process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    pub max_abs: f64,
    pub unit: &'static str,
}

impl Limit {
    /// Why `v` is refused, if it is.
    pub fn refuse(&self, v: f64, written: &str) -> Option<String> {
        if v.abs() <= self.max_abs {
            return None;
        }
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", self.unit)
        };
        Some(format!(
            "{written}{unit} is outside the physical range -{max}..={max}{unit}",
            max = self.max_abs
        ))
    }
}

/// The ranges of teleimp's streams: generous (far beyond any real operator, sensor or
/// robot) but physical, so a value such as a wrist position of 1e308 m is refused.
pub mod limits {
    use super::Limit;

    /// time_s: 1e10 s (three centuries: room for Unix times, which are some 1.7e9 s).
    pub const TIME_S: Limit = Limit {
        max_abs: 1e10,
        unit: "s",
    };
    /// Positions in the mocap or robot frame: 10 m (a mocap volume is a few metres across,
    /// the LWR 4+ reaches 1.2 m).
    pub const POSITION_M: Limit = Limit {
        max_abs: 10.0,
        unit: "m",
    };
    /// Components of a unit quaternion: 1.1 (mocap::check_row wants the norm within 0.1 of
    /// 1).
    pub const QUATERNION: Limit = Limit {
        max_abs: 1.1,
        unit: "",
    };
    /// The mocap marker mask: 0..=7 (mocap::check_row checks it exactly).
    pub const MARKER_MASK: Limit = Limit {
        max_abs: 7.0,
        unit: "",
    };
    /// Forces: 10 kN (a human arm pushes with hundreds of N; the Net F/T sensors of an arm
    /// like this one saturate at some kN).
    pub const FORCE_N: Limit = Limit {
        max_abs: 1e4,
        unit: "N",
    };
    /// Torques: 1 kNm.
    pub const TORQUE_NM: Limit = Limit {
        max_abs: 1e3,
        unit: "Nm",
    };
    /// Raw EMG at the electrode: 10 V (surface EMG is of the order of millivolts, an
    /// amplifier's rails a few volts).
    pub const EMG_V: Limit = Limit {
        max_abs: 10.0,
        unit: "V",
    };
    /// Entries of a measured endpoint stiffness: 10 kN/m (a human arm reaches some 2-4 kN/m,
    /// the LWR 4+ renders at most 5 kN/m).
    pub const STIFFNESS_N_PER_M: Limit = Limit {
        max_abs: 1e4,
        unit: "N/m",
    };
    /// A count or an id (a trial number): the range of a u32.
    pub const COUNT: Limit = Limit {
        max_abs: u32::MAX as f64,
        unit: "",
    };
}

impl Layout {
    /// The header line files of this layout must start with.
    pub fn header(&self) -> String {
        let mut h = String::from("time_s");
        for c in self.columns {
            h.push(',');
            h.push_str(c);
        }
        h
    }

    /// The first value of `row` outside its column's range: (index in `row`, reason).
    pub fn refuse(&self, row: &[f64]) -> Option<(usize, String)> {
        row.iter()
            .zip(self.limits)
            .enumerate()
            .find_map(|(i, (&v, limit))| limit.refuse(v, &v.to_string()).map(|r| (i, r)))
    }
}

const E8: Limit = limits::EMG_V;

/// Raw EMG, 8 channels, volts at the electrode (as acquired).
pub const EMG: Layout = Layout {
    stream: "sensors/emg",
    columns: &[
        "emg1", "emg2", "emg3", "emg4", "emg5", "emg6", "emg7", "emg8",
    ],
    limits: &[E8, E8, E8, E8, E8, E8, E8, E8],
};

/// Motion capture, mocap world frame, metres: the wrist position and orientation (unit
/// quaternion w, x, y, z; normalised on reading), the elbow and shoulder markers, and
/// `valid`, the bit mask of markers seen (1 wrist, 2 elbow, 4 shoulder; values of a marker
/// not seen are ignored but must still be numbers within their ranges).
pub const MOCAP: Layout = Layout {
    stream: "sensors/mocap",
    columns: &[
        "wrist_x",
        "wrist_y",
        "wrist_z",
        "wrist_qw",
        "wrist_qx",
        "wrist_qy",
        "wrist_qz",
        "elbow_x",
        "elbow_y",
        "elbow_z",
        "shoulder_x",
        "shoulder_y",
        "shoulder_z",
        "valid",
    ],
    limits: {
        use limits::{MARKER_MASK as V, POSITION_M as P, QUATERNION as Q};
        &[P, P, P, Q, Q, Q, Q, P, P, P, P, P, P, V]
    },
};

/// Force/torque, sensor frame, N and N m, bias-free.
pub const FT: Layout = Layout {
    stream: "sensors/ft",
    columns: &["fx", "fy", "fz", "tx", "ty", "tz"],
    limits: {
        use limits::{FORCE_N as F, TORQUE_NM as T};
        &[F, F, F, T, T, T]
    },
};

/// Why a file was refused: where, and the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvError {
    pub file: PathBuf,
    /// 1-based line number; 0 when the error concerns the whole file.
    pub line: usize,
    pub reason: String,
}

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.line == 0 {
            write!(f, "{}: {}", self.file.display(), self.reason)
        } else {
            write!(f, "{}:{}: {}", self.file.display(), self.line, self.reason)
        }
    }
}

impl std::error::Error for CsvError {}

/// Why one line or row is refused ([`CsvError`] adds the file and the line).
#[derive(Debug, Clone, PartialEq)]
pub enum RowError {
    /// The file could not be read (the OS's reason).
    Read(String),
    TooLong,
    NotUtf8,
    Count {
        expected: usize,
        found: usize,
    },
    NotNumber {
        column: usize,
        name: &'static str,
        field: String,
    },
    NotFinite {
        column: usize,
        name: &'static str,
        field: String,
    },
    /// Outside the column's physical range ([`Limit::refuse`] says which).
    OutOfRange {
        column: usize,
        name: &'static str,
        reason: String,
    },
    /// The wrist quaternion of a mocap row is not (close to) unit.
    QuaternionNorm(f64),
    /// A mocap row's `valid` is not a marker mask.
    MarkerMask(f64),
}

impl std::fmt::Display for RowError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Read(e) => write!(f, "cannot read: {e}"),
            Self::TooLong => write!(
                f,
                "the line is longer than {MAX_LINE_BYTES} bytes: not a row of a CSV file"
            ),
            Self::NotUtf8 => write!(f, "not UTF-8 text"),
            Self::Count { expected, found } => {
                write!(f, "expected {expected} values, found {found}")
            }
            Self::NotNumber {
                column,
                name,
                field,
            } => {
                write!(f, "column {column} ({name}): '{field}' is not a number")
            }
            Self::NotFinite {
                column,
                name,
                field,
            } => {
                write!(f, "column {column} ({name}): {field} is not finite")
            }
            Self::OutOfRange {
                column,
                name,
                reason,
            } => write!(f, "column {column} ({name}): {reason}"),
            Self::QuaternionNorm(norm) => write!(
                f,
                "the wrist quaternion (wrist_qw..wrist_qz) has norm {norm:.3}; a unit quaternion \
                 is needed"
            ),
            Self::MarkerMask(v) => write!(f, "valid = {v} is not a marker mask 0..7"),
        }
    }
}

impl std::error::Error for RowError {}

/// A validated file: N value columns per row, times strictly increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct Table<const N: usize> {
    pub file: PathBuf,
    pub times: Vec<f64>,
    pub rows: Vec<[f64; N]>,
    /// The line of each row in the file (1-based), for messages about a row's values.
    pub lines: Vec<usize>,
    /// Median interval between rows, s.
    pub median_dt: f64,
}

/// Reads and validates a file of `layout` (N must be the layout's column count).
pub fn read<const N: usize>(path: &Path, layout: &Layout) -> Result<Table<N>, CsvError> {
    let file = std::fs::File::open(path).map_err(|e| CsvError {
        file: path.to_path_buf(),
        line: 0,
        reason: format!("cannot open: {e}"),
    })?;
    parse(std::io::BufReader::new(file), path, layout)
}

/// As [`read`], from any reader; `path` names the source in errors.
pub fn parse<const N: usize, R: BufRead>(
    reader: R,
    path: &Path,
    layout: &Layout,
) -> Result<Table<N>, CsvError> {
    let (mut times, mut rows, mut lines) = (Vec::new(), Vec::<[f64; N]>::new(), Vec::new());
    for row in Rows::<N, R>::new(reader, path, layout) {
        let row = row?;
        times.push(row.t);
        rows.push(row.values);
        lines.push(row.line);
    }
    Table::new(path, times, rows, lines)
}

/// One validated data row of a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<const N: usize> {
    pub t: f64,
    pub values: [f64; N],
    /// Its line number (1-based).
    pub line: usize,
}

/// The longest line a CSV file may have, 64 KiB: a row of the widest layout is some 500
/// bytes. A file is streamed, never held whole, and a "line" that does not end within this
/// (a binary file, a 1 GB sparse file of NUL bytes) is refused after that much.
pub const MAX_LINE_BYTES: u64 = 64 << 10;

/// A streaming reader of a file of one layout, for files too long to hold (offline tools):
/// the rows in order, each validated as in [`read`] (header, numbers, increasing time), the
/// first refusal ending the iteration. [`Rows::bytes_read`] is there for progress.
pub struct Rows<const N: usize, R> {
    reader: R,
    buf: Vec<u8>,
    file: PathBuf,
    header: String,
    layout: Layout,
    line: usize,
    seen_header: bool,
    last_t: Option<f64>,
    done: bool,
    bytes_read: u64,
}

impl<const N: usize> Rows<N, std::io::BufReader<std::fs::File>> {
    /// Opens `path`.
    pub fn open(path: &Path, layout: &Layout) -> Result<Self, CsvError> {
        let file = std::fs::File::open(path).map_err(|e| CsvError {
            file: path.to_path_buf(),
            line: 0,
            reason: format!("cannot open: {e}"),
        })?;
        Ok(Self::new(std::io::BufReader::new(file), path, layout))
    }
}

impl<const N: usize, R: BufRead> Rows<N, R> {
    /// Reads from `reader`; `path` names the source in errors.
    pub fn new(reader: R, path: &Path, layout: &Layout) -> Self {
        assert_eq!(layout.columns.len(), N, "layout and N disagree");
        assert_eq!(layout.limits.len(), N, "a limit for every column");
        Self {
            reader,
            buf: Vec::new(),
            file: path.to_path_buf(),
            header: layout.header(),
            layout: *layout,
            line: 0,
            seen_header: false,
            last_t: None,
            done: false,
            bytes_read: 0,
        }
    }

    /// The next line without its end (`\n` or `\r\n`), read through a bound of
    /// [`MAX_LINE_BYTES`]: None at the end of the file, else the line or why it is refused.
    fn next_line(&mut self) -> Option<Result<String, RowError>> {
        use std::io::Read;
        self.buf.clear();
        let n = match (&mut self.reader)
            .take(MAX_LINE_BYTES + 1)
            .read_until(b'\n', &mut self.buf)
        {
            Ok(0) => return None,
            Ok(n) => n,
            Err(e) => return Some(Err(RowError::Read(e.to_string()))),
        };
        self.bytes_read += n as u64;
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
            if self.buf.last() == Some(&b'\r') {
                self.buf.pop();
            }
        } else if n as u64 > MAX_LINE_BYTES {
            return Some(Err(RowError::TooLong));
        }
        Some(String::from_utf8(std::mem::take(&mut self.buf)).map_err(|_| RowError::NotUtf8))
    }

    /// Bytes of the file consumed so far.
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    fn refuse(&mut self, line: usize, reason: String) -> Option<Result<Row<N>, CsvError>> {
        self.done = true;
        Some(Err(CsvError {
            file: self.file.clone(),
            line,
            reason,
        }))
    }
}

impl<const N: usize, R: BufRead> Iterator for Rows<N, R> {
    type Item = Result<Row<N>, CsvError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        loop {
            let Some(line) = self.next_line() else {
                if !self.seen_header {
                    let reason = format!("empty: no header '{}'", self.header);
                    return self.refuse(0, reason);
                }
                self.done = true;
                return None;
            };
            self.line += 1;
            let line_no = self.line;
            let line = match line {
                Ok(l) => l,
                Err(reason) => return self.refuse(line_no, reason.to_string()),
            };
            let text = line.trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            if !self.seen_header {
                if text != self.header {
                    let reason = format!("the header must be '{}', found '{text}'", self.header);
                    return self.refuse(line_no, reason);
                }
                self.seen_header = true;
                continue;
            }
            let (t, values) = match parse_row::<N>(text, &self.layout) {
                Ok(r) => r,
                Err(reason) => return self.refuse(line_no, reason.to_string()),
            };
            if let Some(prev) = self.last_t.filter(|&prev| t <= prev) {
                let reason = format!("time_s {t} does not increase (previous row: {prev})");
                return self.refuse(line_no, reason);
            }
            self.last_t = Some(t);
            return Some(Ok(Row {
                t,
                values,
                line: line_no,
            }));
        }
    }
}

/// One data row: time and values, or why the row is refused.
fn parse_row<const N: usize>(text: &str, layout: &Layout) -> Result<(f64, [f64; N]), RowError> {
    let count = text.split(',').count();
    if count != N + 1 {
        return Err(RowError::Count {
            expected: N + 1,
            found: count,
        });
    }
    let mut values = [0.0; N];
    let mut t = 0.0;
    for (i, field) in text.split(',').enumerate() {
        let name = if i == 0 {
            "time_s"
        } else {
            layout.columns[i - 1]
        };
        let (field, column) = (field.trim(), i + 1);
        let v: f64 = field.parse().map_err(|_| RowError::NotNumber {
            column,
            name,
            field: field.to_string(),
        })?;
        if !v.is_finite() {
            let field = field.to_string();
            return Err(RowError::NotFinite {
                column,
                name,
                field,
            });
        }
        let limit = if i == 0 {
            limits::TIME_S
        } else {
            layout.limits[i - 1]
        };
        if let Some(reason) = limit.refuse(v, field) {
            return Err(RowError::OutOfRange {
                column,
                name,
                reason,
            });
        }
        if i == 0 {
            t = v;
        } else {
            values[i - 1] = v;
        }
    }
    Ok((t, values))
}

/// A stream's file for replay: an MCAP recording (`.mcap`: the samples of `service`, one
/// row each by `row`, see [`recorded`]) or else a CSV file of `layout`.
pub fn open<T: ipc_types::Sample, const N: usize>(
    path: &Path,
    layout: &Layout,
    service: &ipc_types::services::ServiceSpec,
    row: impl Fn(&T) -> [f64; N],
) -> Result<Table<N>, Box<dyn std::error::Error>> {
    if path.extension().is_some_and(|e| e == "mcap") {
        let table = recorded::table(path, service, row)?;
        // A recording is checked against the same ranges as a CSV file.
        for (values, message) in table.rows.iter().zip(&table.lines) {
            if let Some((i, reason)) = layout.refuse(values) {
                return Err(format!(
                    "{} (service {}, message {message}): {}: {reason}",
                    path.display(),
                    service.name,
                    layout.columns[i]
                )
                .into());
            }
        }
        Ok(table)
    } else {
        Ok(read(path, layout)?)
    }
}

/// Where a time falls in a table: the row before it and the weight of the row after.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Locus {
    pub index: usize,
    pub weight: f64,
    /// t lies inside a gap: an interval longer than 1.5 median intervals.
    pub gap: bool,
}

impl<const N: usize> Table<N> {
    /// A table of rows from elsewhere (a recording's samples): `times` in s, strictly
    /// increasing and finite, `lines` the rows' positions for messages (record numbers).
    pub fn new(
        file: &Path,
        times: Vec<f64>,
        rows: Vec<[f64; N]>,
        lines: Vec<usize>,
    ) -> Result<Self, CsvError> {
        let err = |line: usize, reason: String| CsvError {
            file: file.to_path_buf(),
            line,
            reason,
        };
        assert!(times.len() == rows.len() && rows.len() == lines.len());
        if rows.len() < 2 {
            return Err(err(
                0,
                format!("{} data rows; a stream needs at least 2", rows.len()),
            ));
        }
        for (k, (row, &line)) in rows.iter().zip(&lines).enumerate() {
            if !times[k].is_finite() || row.iter().any(|v| !v.is_finite()) {
                return Err(err(line, "a value is not finite".into()));
            }
            if k > 0 && times[k] <= times[k - 1] {
                return Err(err(
                    line,
                    format!(
                        "time_s {} does not increase (previous row: {})",
                        times[k],
                        times[k - 1]
                    ),
                ));
            }
        }
        let mut dts: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        dts.sort_by(f64::total_cmp);
        let median_dt = dts[dts.len() / 2];
        Ok(Table {
            file: file.to_path_buf(),
            times,
            rows,
            lines,
            median_dt,
        })
    }

    /// The file's nominal rate, 1 / median interval.
    pub fn rate_hz(&self) -> f64 {
        1.0 / self.median_dt
    }

    /// Seconds from the first to the last row.
    pub fn duration_s(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }

    /// Number of samples a stream at `rate_hz` takes from this file.
    pub fn samples_at(&self, rate_hz: f64) -> u64 {
        (self.duration_s() * rate_hz + 1e-9).floor() as u64 + 1
    }

    /// Intervals longer than 1.5 median intervals (missing rows).
    pub fn gaps(&self) -> usize {
        self.times
            .windows(2)
            .filter(|w| w[1] - w[0] > 1.5 * self.median_dt)
            .count()
    }

    /// The locus of `t` seconds after the first row; None outside the file. `hint` is the
    /// index found for the previous (earlier) time, which makes a forward pass O(1).
    pub fn locate(&self, t: f64, hint: usize) -> Option<Locus> {
        let t = self.times[0] + t;
        let last = self.times.len() - 1;
        if !(t >= self.times[0] && t <= self.times[last] + 1e-12) {
            return None;
        }
        let mut i = hint.min(last - 1);
        if self.times[i] > t {
            i = self.times.partition_point(|&x| x <= t).saturating_sub(1);
        }
        while i + 1 < last && self.times[i + 1] <= t {
            i += 1;
        }
        let i = i.min(last - 1);
        let dt = self.times[i + 1] - self.times[i];
        let weight = ((t - self.times[i]) / dt).clamp(0.0, 1.0);
        Some(Locus {
            index: i,
            weight,
            gap: weight > 0.0 && dt > 1.5 * self.median_dt,
        })
    }

    /// Linear interpolation of all columns at a locus.
    pub fn lerp(&self, at: Locus) -> [f64; N] {
        let (a, b) = (&self.rows[at.index], &self.rows[at.index + 1]);
        core::array::from_fn(|c| a[c] + at.weight * (b[c] - a[c]))
    }

    /// One line for a process's start-up message: the file, its rows, span, rate and gaps.
    pub fn summary(&self) -> String {
        format!(
            "{} ({} rows, {:.1} s at {:.1} Hz, {} gaps)",
            self.file.display(),
            self.rows.len(),
            self.duration_s(),
            self.rate_hz(),
            self.gaps()
        )
    }
}

/// A forward pass over a table at increasing times, as an acquisition process replays it:
/// [`Table::locate`] with the hint kept between calls.
#[derive(Debug, Clone)]
pub struct Cursor<const N: usize> {
    pub table: Table<N>,
    hint: usize,
}

impl<const N: usize> Cursor<N> {
    pub fn new(table: Table<N>) -> Self {
        Self { table, hint: 0 }
    }

    /// The locus of `t` s into the file; None past its end.
    pub fn locate(&mut self, t: f64) -> Option<Locus> {
        let at = self.table.locate(t, self.hint)?;
        self.hint = at.index;
        Some(at)
    }

    /// The interpolated row at `t` s and whether it lies in a gap; None past the end.
    pub fn sample(&mut self, t: f64) -> Option<([f64; N], bool)> {
        let at = self.locate(t)?;
        Some((self.table.lerp(at), at.gap))
    }

    /// Back to the start of the file (a looped replay).
    pub fn rewind(&mut self) {
        self.hint = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Table<6>, CsvError> {
        parse(text.as_bytes(), Path::new("ft.csv"), &FT)
    }

    #[test]
    fn rows_are_read_and_bad_rows_named_by_line() {
        let ok = "# a comment\ntime_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n\n0.005,2,2,3,4,5,6\n";
        let t = table(ok).unwrap();
        assert_eq!(t.rows.len(), 2);
        assert_eq!(t.rows[1][0], 2.0);
        assert_eq!(t.lines, [3, 5]);
        assert!((t.rate_hz() - 200.0).abs() < 1e-9);

        let e = table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n0.01,1,2,x,4,5,6\n").unwrap_err();
        assert_eq!(e.line, 3);
        assert!(
            e.to_string().starts_with("ft.csv:3: column 4 (fz): 'x'"),
            "{e}"
        );
        let e = table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n0.01,1,2\n").unwrap_err();
        assert_eq!(
            (e.line, e.reason.as_str()),
            (3, "expected 7 values, found 3")
        );
        let e = table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n0.01,1,2,3,4,5,6,7\n").unwrap_err();
        assert_eq!(e.reason, "expected 7 values, found 8");
        let e = table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n0.01,1,2,3,4,inf,6\n").unwrap_err();
        assert!(e.reason.contains("(ty): inf is not finite"), "{e}");
        let e = table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n0,1,2,3,4,5,6\n").unwrap_err();
        assert!(e.reason.contains("does not increase"), "{e}");
        let e = table("time,fx\n0,1\n").unwrap_err();
        assert_eq!(e.line, 1);
        assert!(e
            .reason
            .contains("the header must be 'time_s,fx,fy,fz,tx,ty,tz'"));
        assert_eq!(table("").unwrap_err().line, 0);
        assert!(table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n")
            .unwrap_err()
            .reason
            .contains("at least 2"));
    }

    #[test]
    fn values_outside_their_physical_range_are_named() {
        let ft = "time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,6\n0.01,1,2,1e308,4,5,6\n";
        assert_eq!(
            table(ft).unwrap_err().to_string(),
            "ft.csv:3: column 4 (fz): 1e308 N is outside the physical range -10000..=10000 N"
        );
        let e = table("time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,-1001\n").unwrap_err();
        assert_eq!(
            (e.line, e.reason.as_str()),
            (
                2,
                "column 7 (tz): -1001 Nm is outside the physical range -1000..=1000 Nm"
            )
        );
        // At the bound is inside.
        assert!(table("time_s,fx,fy,fz,tx,ty,tz\n0,1e4,2,3,4,5,1000\n1,1,2,3,4,5,6\n").is_ok());
        let e = table("time_s,fx,fy,fz,tx,ty,tz\n2e10,1,2,3,4,5,6\n").unwrap_err();
        assert!(
            e.reason.starts_with("column 1 (time_s): 2e10 s is outside"),
            "{e}"
        );

        let mocap = |row: &str| {
            let text = format!("{}\n{row}\n", MOCAP.header());
            parse::<14, _>(text.as_bytes(), Path::new("m.csv"), &MOCAP).unwrap_err()
        };
        assert_eq!(
            mocap("0,1e308,0,0,1,0,0,0,0,0,0,0,0,0,7").to_string(),
            "m.csv:2: column 2 (wrist_x): 1e308 m is outside the physical range -10..=10 m"
        );
        let e = mocap("0,0,0,0,2,0,0,0,0,0,0,0,0,0,7");
        assert!(
            e.reason.starts_with("column 5 (wrist_qw): 2 is outside"),
            "{e}"
        );
        let e = mocap("0,0,0,0,1,0,0,0,0,0,-11,0,0,0,7");
        assert!(e.reason.starts_with("column 11 (elbow_z): -11 m"), "{e}");

        let emg = format!("{}\n0,0.001,0,0,0,0,0,0,11\n", EMG.header());
        let e = parse::<8, _>(emg.as_bytes(), Path::new("e.csv"), &EMG).unwrap_err();
        assert_eq!(
            e.to_string(),
            "e.csv:2: column 9 (emg8): 11 V is outside the physical range -10..=10 V"
        );
        assert_eq!(
            FT.refuse(&[0.0, 0.0, 0.0, 0.0, 2e3, 0.0]),
            Some((
                4,
                "2000 Nm is outside the physical range -1000..=1000 Nm".into()
            ))
        );
    }

    #[test]
    fn a_line_without_end_is_refused_after_the_bound() {
        // 1 GiB of NUL bytes (sparse): not read whole, refused at line 1 after 64 KiB.
        let dir = std::env::temp_dir().join(format!("teleimp-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.csv");
        std::fs::File::create(&big)
            .unwrap()
            .set_len(1 << 30)
            .unwrap();
        let mut rows = Rows::<6, _>::open(&big, &FT).unwrap();
        let e = rows.next().unwrap().unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "{}:1: the line is longer than 65536 bytes: not a row of a CSV file",
                big.display()
            )
        );
        assert!(rows.next().is_none());
        assert!(rows.bytes_read() <= MAX_LINE_BYTES + 1);
        std::fs::remove_dir_all(&dir).unwrap();
        // A long comment within the bound is fine; CRLF ends are taken; not UTF-8 is named.
        let long = format!(
            "#{}\r\ntime_s,fx,fy,fz,tx,ty,tz\r\n0,1,2,3,4,5,6\r\n1,1,2,3,4,5,6\n",
            "c".repeat(60_000)
        );
        assert_eq!(table(&long).unwrap().lines, [3, 4]);
        let bad = b"time_s,fx,fy,fz,tx,ty,tz\n0,1,2,3,4,5,\xff\n";
        let e = parse::<6, _>(&bad[..], Path::new("ft.csv"), &FT).unwrap_err();
        assert_eq!((e.line, e.reason.as_str()), (2, "not UTF-8 text"));
    }

    #[test]
    fn resampling_interpolates_and_flags_gaps() {
        // 100 Hz rows of a ramp fx = 10 t, with the rows of 0.05..0.08 missing.
        let mut text = String::from("time_s,fx,fy,fz,tx,ty,tz\n");
        for k in (0..=20).filter(|k| !(5..8).contains(k)) {
            let t = k as f64 * 0.01;
            text.push_str(&format!("{t},{},0,0,0,0,0\n", 10.0 * t));
        }
        let t = table(&text).unwrap();
        assert!((t.rate_hz() - 100.0).abs() < 1e-6);
        assert_eq!(t.gaps(), 1);
        assert_eq!(t.samples_at(200.0), 41);
        let mut cursor = Cursor::new(t.clone());
        for pass in 0..2 {
            for k in 0..41 {
                let (v, gap) = cursor.sample(k as f64 / 200.0).unwrap();
                assert!((v[0] - 10.0 * k as f64 / 200.0).abs() < 1e-9, "sample {k}");
                let in_gap = k > 8 && k < 16;
                assert_eq!(gap, in_gap, "pass {pass} sample {k}");
            }
            assert!(cursor.sample(41.0 / 200.0).is_none());
            cursor.rewind();
        }
        assert!(t
            .summary()
            .ends_with("(18 rows, 0.2 s at 100.0 Hz, 1 gaps)"));
        assert!(t.locate(0.2001, 0).is_none());
        assert!(t.locate(-0.001, 0).is_none());
        // On the file's own grid: the rows themselves, bit for bit.
        let at = t.locate(0.1, 0).unwrap();
        assert_eq!((at.weight, t.lerp(at)), (0.0, t.rows[at.index]));
    }
}
