//! Validated values for configuration structs: each is checked once, when the file is read
//! (serde calls the check through `try_from`), so that whatever holds one needs no check
//! again, its constructors after validation cannot fail, and each refusal is written here
//! once. The loader names the file, the line and the key of a refusal.

use serde::{Deserialize, Serialize};

/// A 6x6 stiffness as rows (N/m, Nm/rad and the couplings): finite, symmetric to 1e-6 of
/// its largest entry (at least 1e-6) and positive definite (its Cholesky factor exists).
/// Written as its rows.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "[[f64; 6]; 6]")]
pub struct Spd6([[f64; 6]; 6]);

/// Why a 6x6 matrix is not an [`Spd6`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpdError {
    NotFinite,
    NotSymmetric,
    NotPositiveDefinite,
}

impl std::fmt::Display for SpdError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::NotFinite => "must be finite (a 6x6 stiffness, rows)",
            Self::NotSymmetric => "must be symmetric (a 6x6 stiffness, rows)",
            Self::NotPositiveDefinite => "must be positive definite (a 6x6 stiffness, rows)",
        })
    }
}

impl std::error::Error for SpdError {}

impl Spd6 {
    pub fn new(rows: [[f64; 6]; 6]) -> Result<Self, SpdError> {
        let entries = rows.as_flattened();
        if !entries.iter().all(|v| v.is_finite()) {
            return Err(SpdError::NotFinite);
        }
        let largest = entries.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let tolerance = 1e-6 * largest.max(1.0);
        let asymmetric =
            (0..6).any(|i| (0..6).any(|j| (rows[i][j] - rows[j][i]).abs() > tolerance));
        if asymmetric {
            return Err(SpdError::NotSymmetric);
        }
        // Cholesky, column by column: a pivot that is not positive (or not a number) means
        // the matrix is not positive definite.
        let mut l = [[0.0_f64; 6]; 6];
        for j in 0..6 {
            let pivot = rows[j][j] - (0..j).map(|k| l[j][k] * l[j][k]).sum::<f64>();
            if pivot.is_nan() || pivot <= 0.0 {
                return Err(SpdError::NotPositiveDefinite);
            }
            l[j][j] = pivot.sqrt();
            for i in j + 1..6 {
                let s = rows[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
                l[i][j] = s / l[j][j];
            }
        }
        Ok(Self(rows))
    }

    /// From 36 entries, row-major (a sample's layout).
    pub fn from_row_major(k: &[f64; 36]) -> Result<Self, SpdError> {
        Self::new(std::array::from_fn(|i| {
            std::array::from_fn(|j| k[6 * i + j])
        }))
    }

    pub fn rows(&self) -> &[[f64; 6]; 6] {
        &self.0
    }

    pub fn row_major(&self) -> &[f64; 36] {
        self.0.as_flattened().try_into().expect("6 x 6 entries")
    }
}

impl TryFrom<[[f64; 6]; 6]> for Spd6 {
    type Error = SpdError;
    fn try_from(rows: [[f64; 6]; 6]) -> Result<Self, SpdError> {
        Self::new(rows)
    }
}

/// Seven joint stiffnesses, Nm/rad, each within 0..=[`JointStiffness::MAX`].
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(try_from = "[f64; 7]")]
pub struct JointStiffness([f64; 7]);

/// A joint stiffness out of the LWR's range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutOfRange {
    pub joint: usize,
    pub value: f64,
}

impl std::fmt::Display for OutOfRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (joint, value, max) = (self.joint + 1, self.value, JointStiffness::MAX);
        write!(
            f,
            "joint {joint}: {value} Nm/rad; each must be within 0..={max} Nm/rad"
        )
    }
}

impl std::error::Error for OutOfRange {}

impl JointStiffness {
    /// The largest joint stiffness the LWR 4+ takes, Nm/rad (KUKA's limit; the FRI
    /// crate's `limits::JOINT_STIFFNESS` is this constant).
    pub const MAX: f64 = 5000.0;

    pub fn new(k: [f64; 7]) -> Result<Self, OutOfRange> {
        match k.iter().position(|v| !(0.0..=Self::MAX).contains(v)) {
            Some(joint) => Err(OutOfRange {
                joint,
                value: k[joint],
            }),
            None => Ok(Self(k)),
        }
    }

    pub fn get(&self) -> [f64; 7] {
        self.0
    }
}

impl TryFrom<[f64; 7]> for JointStiffness {
    type Error = OutOfRange;
    fn try_from(k: [f64; 7]) -> Result<Self, OutOfRange> {
        Self::new(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn diag(d: [f64; 6]) -> [[f64; 6]; 6] {
        std::array::from_fn(|i| std::array::from_fn(|j| if i == j { d[i] } else { 0.0 }))
    }

    #[test]
    fn a_6x6_stiffness_must_be_finite_symmetric_and_positive_definite() {
        assert!(Spd6::new(diag([500.0, 500.0, 500.0, 10.0, 10.0, 10.0])).is_ok());
        let mut coupled = diag([500.0; 6]);
        (coupled[0][1], coupled[1][0]) = (400.0, 400.0);
        assert!(Spd6::new(coupled).is_ok());
        // Indefinite: a coupling larger than the diagonal.
        (coupled[0][1], coupled[1][0]) = (600.0, 600.0);
        assert_eq!(Spd6::new(coupled), Err(SpdError::NotPositiveDefinite));
        coupled[1][0] = 0.0;
        assert_eq!(Spd6::new(coupled), Err(SpdError::NotSymmetric));
        let mut nan = diag([500.0; 6]);
        nan[3][3] = f64::NAN;
        assert_eq!(Spd6::new(nan), Err(SpdError::NotFinite));
        assert_eq!(
            Spd6::new(diag([0.0; 6])),
            Err(SpdError::NotPositiveDefinite)
        );
        assert_eq!(
            Spd6::new(diag([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])),
            Err(SpdError::NotPositiveDefinite)
        );
        let k = Spd6::new(diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])).unwrap();
        assert_eq!(Spd6::from_row_major(k.row_major()), Ok(k));
    }

    #[test]
    fn joint_stiffness_is_within_the_lwrs_range() {
        assert!(JointStiffness::new([0.0, 10.0, 100.0, 1000.0, 2000.0, 3000.0, 5000.0]).is_ok());
        let e = JointStiffness::new([1.0, 1.0, 5000.5, 1.0, 1.0, 1.0, 1.0]).unwrap_err();
        assert_eq!(e.joint, 2);
        assert!(e.to_string().contains("0..=5000 Nm/rad"), "{e}");
        assert!(JointStiffness::new([-1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]).is_err());
        assert!(JointStiffness::new([f64::NAN, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]).is_err());
    }

    #[test]
    fn a_refusal_when_read_names_the_key_and_the_reason() {
        #[derive(Debug, Deserialize)]
        #[allow(dead_code)]
        struct C {
            k_h: Spd6,
            k: JointStiffness,
        }
        let rows = |x: f64| {
            format!("[{x}, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]")
        };
        let ok_k = "k = [1, 1, 1, 1, 1, 1, 1]";
        let text = format!("k_h = [{}]\n{ok_k}\n", rows(-3.0));
        let e = crate::parse::<C>(&text, std::path::Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("k_h") && e.contains("positive definite"), "{e}");
        let text = format!("k_h = [{}]\nk = [1, 1, 1, 1, 1, 1, 9000]\n", rows(3.0));
        let e = crate::parse::<C>(&text, std::path::Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("k") && e.contains("joint 7") && e.contains("5000 Nm/rad"),
            "{e}"
        );
        let text = format!("k_h = [{}]\n{ok_k}\n", rows(3.0));
        assert!(crate::parse::<C>(&text, std::path::Path::new("x.toml")).is_ok());
    }
}
