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

/// The columns of one stream's CSV files, after `time_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub stream: &'static str,
    pub columns: &'static [&'static str],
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
}

/// Raw EMG, 8 channels (sensor units, as acquired).
pub const EMG: Layout = Layout {
    stream: "sensors/emg",
    columns: &[
        "emg1", "emg2", "emg3", "emg4", "emg5", "emg6", "emg7", "emg8",
    ],
};

/// Motion capture, mocap world frame, metres: the wrist position and orientation (unit
/// quaternion w, x, y, z; normalised on reading), the elbow and shoulder markers, and
/// `valid`, the bit mask of markers seen (1 wrist, 2 elbow, 4 shoulder; values of a marker
/// not seen are ignored but must still be numbers).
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
};

/// Force/torque, sensor frame, N and N m, bias-free.
pub const FT: Layout = Layout {
    stream: "sensors/ft",
    columns: &["fx", "fy", "fz", "tx", "ty", "tz"],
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

/// A streaming reader of a file of one layout, for files too long to hold (offline tools):
/// the rows in order, each validated as in [`read`] (header, numbers, increasing time), the
/// first refusal ending the iteration. [`Rows::bytes_read`] is there for progress.
pub struct Rows<const N: usize, R> {
    lines: std::io::Lines<R>,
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
        Self {
            lines: reader.lines(),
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
            let Some(line) = self.lines.next() else {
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
                Err(e) => return self.refuse(line_no, format!("cannot read: {e}")),
            };
            self.bytes_read += line.len() as u64 + 1;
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
                Err(reason) => return self.refuse(line_no, reason),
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
fn parse_row<const N: usize>(text: &str, layout: &Layout) -> Result<(f64, [f64; N]), String> {
    let count = text.split(',').count();
    if count != N + 1 {
        return Err(format!("expected {} values, found {count}", N + 1));
    }
    let mut values = [0.0; N];
    let mut t = 0.0;
    for (i, field) in text.split(',').enumerate() {
        let name = if i == 0 {
            "time_s"
        } else {
            layout.columns[i - 1]
        };
        let field = field.trim();
        let v: f64 = field
            .parse()
            .map_err(|_| format!("column {} ({name}): '{field}' is not a number", i + 1))?;
        if !v.is_finite() {
            return Err(format!("column {} ({name}): {field} is not finite", i + 1));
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
        recorded::table(path, service, row)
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
