//! Force/torque rows ([`FT`](crate::FT) layout) to sensors/ft wrenches and back.

use std::path::Path;

use ipc_types::Wrench;

use crate::Table;

/// One row of the FT layout: fx fy fz (N), tx ty tz (N m).
pub type Row = [f64; 6];

/// A recorded wrench as a row.
pub fn row_of(w: &Wrench) -> Row {
    let (f, t) = (w.force, w.torque);
    [f[0], f[1], f[2], t[0], t[1], t[2]]
}

/// A row as a wrench (header left zero).
pub fn wrench_of(row: Row) -> Wrench {
    Wrench {
        force: [row[0], row[1], row[2]],
        torque: [row[3], row[4], row[5]],
        ..Default::default()
    }
}

/// A force/torque file for replay: the sensors/ft channel of an MCAP recording (`.mcap`)
/// or else a CSV file of the FT layout.
pub fn open(path: &Path) -> Result<Table<6>, Box<dyn std::error::Error>> {
    crate::open(path, &crate::FT, &ipc_types::services::FT, row_of)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_and_wrenches_map_column_for_column() {
        let row = [1.0, -2.0, 3.5, 0.01, -0.02, 0.03];
        let w = wrench_of(row);
        assert_eq!((w.force, w.torque), ([1.0, -2.0, 3.5], [0.01, -0.02, 0.03]));
        assert_eq!(w.header, Wrench::default().header);
        assert_eq!(row_of(&w), row);
    }
}
