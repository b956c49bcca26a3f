//! Motion capture rows ([`MOCAP`](crate::MOCAP) layout) to sensors/mocap frames and back:
//! the checks a replayed row must pass, and resampling with the wrist orientation
//! interpolated by slerp (on the shorter arc) rather than componentwise.

use ipc_types::{mocap_valid, MocapFrame};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion};

use crate::{CsvError, Cursor, RowError, Table};

/// One row of the MOCAP layout: wrist x y z, qw qx qy qz, elbow x y z, shoulder x y z, valid.
pub type Row = [f64; 14];

/// Why a row cannot be a frame: its wrist quaternion is not (close to) unit, or `valid` is
/// not a marker mask.
pub fn check_row(row: &Row) -> Result<(), RowError> {
    let norm = quaternion(row).norm();
    if (norm - 1.0).abs() > 0.1 {
        return Err(RowError::QuaternionNorm(norm));
    }
    if row[13].fract() != 0.0 || !(0.0..=7.0).contains(&row[13]) {
        return Err(RowError::MarkerMask(row[13]));
    }
    Ok(())
}

/// Checks every row of `table`, naming the file and line of the first bad one.
pub fn check_table(table: &Table<14>) -> Result<(), CsvError> {
    for (row, &line) in table.rows.iter().zip(&table.lines) {
        check_row(row).map_err(|reason| CsvError {
            file: table.file.clone(),
            line,
            reason: reason.to_string(),
        })?;
    }
    Ok(())
}

fn quaternion(row: &Row) -> Quaternion<f64> {
    Quaternion::new(row[3], row[4], row[5], row[6])
}

/// A recorded frame as a row (an unseen wrist: identity orientation).
pub fn row_of(f: &MocapFrame) -> Row {
    let p = &f.wrist_pose;
    let q = if f.valid_mask & mocap_valid::WRIST != 0 {
        let r = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
        UnitQuaternion::from_matrix(&r)
    } else {
        UnitQuaternion::identity()
    };
    let (e, s) = (f.elbow, f.shoulder);
    [
        p[3],
        p[7],
        p[11],
        q.w,
        q.i,
        q.j,
        q.k,
        e[0],
        e[1],
        e[2],
        s[0],
        s[1],
        s[2],
        f.valid_mask as f64,
    ]
}

/// The frame `t` s into the file (header left zero) and whether it lies in a gap; None past
/// the end. Positions are interpolated linearly, the wrist orientation by slerp; on a row
/// its own markers count, between rows those seen in both.
pub fn frame_at(cursor: &mut Cursor<14>, t: f64) -> Option<(MocapFrame, bool)> {
    let at = cursor.locate(t)?;
    let table = &cursor.table;
    let (a, b) = (&table.rows[at.index], &table.rows[at.index + 1]);
    let v = table.lerp(at);
    let (qa, mut qb) = (
        UnitQuaternion::from_quaternion(quaternion(a)),
        UnitQuaternion::from_quaternion(quaternion(b)),
    );
    if qa.coords.dot(&qb.coords) < 0.0 {
        qb = UnitQuaternion::new_unchecked(-qb.into_inner());
    }
    let q = qa.try_slerp(&qb, at.weight, 1e-9).unwrap_or(qa);
    let mask = if at.weight == 0.0 {
        a[13] as u64
    } else {
        (a[13] as u64) & (b[13] as u64)
    };
    let r = q.to_rotation_matrix();
    let mut wrist = [0.0; 16];
    for i in 0..3 {
        for j in 0..3 {
            wrist[i * 4 + j] = r[(i, j)];
        }
        wrist[i * 4 + 3] = v[i];
    }
    wrist[15] = 1.0;
    let seen = |bit: u64| mask & bit != 0;
    let f = frame_of(
        seen(mocap_valid::WRIST).then_some(wrist),
        seen(mocap_valid::ELBOW).then_some([v[7], v[8], v[9]]),
        seen(mocap_valid::SHOULDER).then_some([v[10], v[11], v[12]]),
    );
    Some((f, at.gap))
}

/// A frame of the markers seen (header left zero): an unseen marker has its valid bit
/// cleared and its values zero.
pub fn frame_of(
    wrist_pose: Option<[f64; 16]>,
    elbow: Option<[f64; 3]>,
    shoulder: Option<[f64; 3]>,
) -> MocapFrame {
    let mut f = MocapFrame::default();
    if let Some(w) = wrist_pose {
        f.wrist_pose = w;
        f.valid_mask |= mocap_valid::WRIST;
    }
    if let Some(e) = elbow {
        f.elbow = e;
        f.valid_mask |= mocap_valid::ELBOW;
    }
    if let Some(s) = shoulder {
        f.shoulder = s;
        f.valid_mask |= mocap_valid::SHOULDER;
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use std::path::Path;

    fn row(t_x: f64, q: UnitQuaternion<f64>, valid: f64) -> Row {
        [
            t_x, 0.2, 0.3, q.w, q.i, q.j, q.k, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, valid,
        ]
    }

    fn cursor(rows: Vec<Row>) -> Cursor<14> {
        let n = rows.len();
        let times = (0..n).map(|k| k as f64 * 0.005).collect();
        let table = Table::new(Path::new("m.csv"), times, rows, (1..=n).collect()).unwrap();
        Cursor::new(table)
    }

    #[test]
    fn rows_are_checked() {
        let id = UnitQuaternion::identity();
        assert!(check_row(&row(0.0, id, 7.0)).is_ok());
        let mut long = row(0.0, id, 7.0);
        long[3] = 1.5;
        assert!(check_row(&long)
            .unwrap_err()
            .to_string()
            .contains("norm 1.500"));
        assert!(check_row(&row(0.0, id, 8.0)).is_err());
        assert!(check_row(&row(0.0, id, 2.5)).is_err());
        let c = cursor(vec![row(0.0, id, 7.0), row(0.0, id, 9.0)]);
        assert_eq!(
            check_table(&c.table).unwrap_err().to_string(),
            "m.csv:2: valid = 9 is not a marker mask 0..7"
        );
    }

    #[test]
    fn between_rows_the_orientation_is_slerped_on_the_shorter_arc() {
        let qa = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
        let qb = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.6);
        // The second row stores -qb: the same rotation, the other hemisphere.
        let mut far = row(1.0, qb, 7.0);
        for v in &mut far[3..7] {
            *v = -*v;
        }
        let mut c = cursor(vec![row(0.0, qa, 7.0), far, row(1.0, qb, 7.0)]);
        let (f, gap) = frame_at(&mut c, 0.0025).unwrap();
        assert!(!gap);
        let angle = f.wrist_pose[4].atan2(f.wrist_pose[0]);
        assert!((angle - 0.4).abs() < 1e-12, "{angle}");
        assert!((f.wrist_pose[3] - 0.5).abs() < 1e-12);
        assert_eq!(f.valid_mask, 7);
    }

    #[test]
    fn a_marker_counts_between_rows_only_where_both_saw_it() {
        let id = UnitQuaternion::identity();
        let mut c = cursor(vec![row(0.0, id, 7.0), row(0.0, id, 5.0)]);
        let (f, _) = frame_at(&mut c, 0.0).unwrap();
        assert_eq!(f.valid_mask, 7);
        let (f, _) = frame_at(&mut c, 0.0025).unwrap();
        assert_eq!(f.valid_mask, 5);
        assert_eq!(f.elbow, [0.0; 3]);
        assert_eq!(f.shoulder, [4.0, 5.0, 6.0]);
    }

    #[test]
    fn a_frame_turned_into_a_row_comes_back() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let mut c = cursor(vec![row(0.1, q, 7.0), row(0.1, q, 7.0)]);
        let (f, _) = frame_at(&mut c, 0.0).unwrap();
        let back = row_of(&f);
        let original = row(0.1, q, 7.0);
        for i in (0..3).chain(7..14) {
            assert!((back[i] - original[i]).abs() < 1e-12, "column {i}");
        }
        // The same rotation (q and -q are one).
        let dot: f64 = (3..7).map(|i| back[i] * original[i]).sum();
        assert!((dot.abs() - 1.0).abs() < 1e-12);
        let unseen = MocapFrame::default();
        assert_eq!(row_of(&unseen)[3..7], [1.0, 0.0, 0.0, 0.0]);
    }
}
