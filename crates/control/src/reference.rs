//! The teleoperation reference: the operator's wrist pose (motion capture) mapped to the
//! robot's desired flange pose.
//!
//! Registration: a rotation R (mocap frame -> robot base), a scale s and an offset o. The
//! incremental scheme of Tele-Impedance (default): when teleoperation engages, the wrist
//! pose W0 and the flange pose F0 are taken as anchors, and afterwards
//! p_d = p_F0 + s R (p_w - p_w0),  R_d = R (R_w R_w0^T) R^T R_F0,
//! so only the operator's motion since engagement moves the robot. The absolute scheme maps
//! p_d = s R p_w + o and R_d = R R_w. Positions are low-passed (2nd-order Butterworth,
//! 15 Hz at the mocap rate); frames without a valid wrist marker hold the last reference.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use teleimp_config::Range;
use teleimp_dsp::Biquad;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    pub rotation: UnitQuaternion<f64>,
    pub scale: f64,
    pub offset: Vector3<f64>,
    /// true: the incremental scheme; false: absolute.
    pub incremental: bool,
    pub cutoff_hz: f64,
    pub rate_hz: f64,
}

impl Default for Registration {
    fn default() -> Self {
        Self {
            rotation: UnitQuaternion::identity(),
            scale: 1.0,
            offset: Vector3::zeros(),
            incremental: true,
            cutoff_hz: 15.0,
            rate_hz: 200.0,
        }
    }
}

/// The reference's state: anchors and filters.
#[derive(Debug, Clone)]
pub struct TeleopReference {
    pub registration: Registration,
    anchor: Option<(Isometry3<f64>, Isometry3<f64>)>,
    filters: [Biquad; 3],
    last: Option<Isometry3<f64>>,
}

/// A wrist pose from a row-major 4x4 (MocapFrame::wrist_pose); None if it is not a finite
/// rigid transform.
pub fn wrist_pose(m: &[f64; 16]) -> Option<Isometry3<f64>> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let r = Matrix3::from_fn(|i, j| m[i * 4 + j]);
    if (r.transpose() * r - Matrix3::identity()).amax() > 1e-3 || r.determinant() <= 0.0 {
        return None;
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Some(Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        q,
    ))
}

impl TeleopReference {
    pub fn new(registration: Registration) -> Self {
        let lp = Biquad::butterworth_lowpass(registration.cutoff_hz, registration.rate_hz);
        Self {
            registration,
            anchor: None,
            filters: [lp; 3],
            last: None,
        }
    }

    /// Forgets the anchors (teleoperation disengaged).
    pub fn disengage(&mut self) {
        self.anchor = None;
        self.last = None;
    }

    pub fn engaged(&self) -> bool {
        self.anchor.is_some()
    }

    /// The last desired flange pose, if a frame has come since engaging.
    pub fn current(&self) -> Option<Isometry3<f64>> {
        self.last
    }

    /// Feeds a mocap frame (its wrist pose as row-major 4x4, and whether the wrist marker
    /// was seen); `anchor` is the flange pose teleoperation engaged at.
    pub fn feed(
        &mut self,
        wrist_4x4: &[f64; 16],
        wrist_seen: bool,
        anchor: &Isometry3<f64>,
    ) -> Isometry3<f64> {
        let w = if wrist_seen {
            wrist_pose(wrist_4x4)
        } else {
            None
        };
        self.update(w.as_ref(), anchor)
    }

    /// The desired flange pose for a new mocap frame (`wrist` None: marker lost), given the
    /// robot's current flange pose (used as the anchor when engaging).
    pub fn update(
        &mut self,
        wrist: Option<&Isometry3<f64>>,
        flange: &Isometry3<f64>,
    ) -> Isometry3<f64> {
        let Some(w) = wrist else {
            return self.last.unwrap_or(*flange);
        };
        let reg = self.registration;
        let raw = if reg.incremental {
            let (w0, f0) = *self.anchor.get_or_insert((*w, *flange));
            let dp = reg.rotation * (w.translation.vector - w0.translation.vector) * reg.scale;
            let dr = reg.rotation * (w.rotation * w0.rotation.inverse()) * reg.rotation.inverse();
            Isometry3::from_parts(
                Translation3::from(f0.translation.vector + dp),
                dr * f0.rotation,
            )
        } else {
            if self.anchor.is_none() {
                self.anchor = Some((*w, *flange));
            }
            Isometry3::from_parts(
                Translation3::from(reg.rotation * w.translation.vector * reg.scale + reg.offset),
                reg.rotation * w.rotation,
            )
        };
        let first = self.last.is_none();
        let p = Vector3::from_fn(|i, _| {
            if first {
                self.filters[i].reset(raw.translation.vector[i]);
            }
            self.filters[i].step(raw.translation.vector[i])
        });
        let out = Isometry3::from_parts(Translation3::from(p), raw.rotation);
        self.last = Some(out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    #[test]
    fn incremental_scheme_moves_the_flange_by_the_registered_increment() {
        let reg = Registration {
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            scale: 0.5,
            ..Default::default()
        };
        let mut r = TeleopReference::new(reg);
        let flange = pose(0.5, 0.0, 0.4, 0.0);
        let first = r.update(Some(&pose(1.0, 2.0, 1.0, 0.0)), &flange);
        assert!((first.translation.vector - flange.translation.vector).norm() < 1e-12);
        // The wrist moves 0.2 m along mocap x: the flange 0.1 m along robot y (rotated 90 deg).
        let mut last = first;
        for _ in 0..400 {
            last = r.update(Some(&pose(1.2, 2.0, 1.0, 0.1)), &flange);
        }
        assert!((last.translation.vector - Vector3::new(0.5, 0.1, 0.4)).norm() < 1e-6);
        assert!((last.rotation.angle() - 0.1).abs() < 1e-9);
        // A lost marker holds the reference.
        assert_eq!(r.update(None, &pose(9.0, 9.0, 9.0, 1.0)), last);
    }

    #[test]
    fn positions_are_low_passed_at_15_hz() {
        let mut r = TeleopReference::new(Registration::default());
        let flange = pose(0.0, 0.0, 0.0, 0.0);
        r.update(Some(&pose(0.0, 0.0, 0.0, 0.0)), &flange);
        // A step of the wrist: the reference follows smoothly, not at once.
        let y1 = r
            .update(Some(&pose(0.1, 0.0, 0.0, 0.0)), &flange)
            .translation
            .x;
        assert!(y1 > 0.0 && y1 < 0.05, "{y1}");
        let mut y = y1;
        for _ in 0..200 {
            y = r
                .update(Some(&pose(0.1, 0.0, 0.0, 0.0)), &flange)
                .translation
                .x;
        }
        assert!((y - 0.1).abs() < 1e-6);
    }

    #[test]
    fn bad_wrist_matrices_are_refused() {
        let mut m = [0.0; 16];
        m[0] = 1.0;
        m[5] = 1.0;
        m[10] = 1.0;
        m[15] = 1.0;
        assert!(wrist_pose(&m).is_some());
        m[3] = f64::NAN;
        assert!(wrist_pose(&m).is_none());
        m[3] = 0.0;
        m[0] = 2.0;
        assert!(wrist_pose(&m).is_none());
    }
}

/// The `[reference]` table of the solvers' configurations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceConfig {
    /// Mocap frame -> robot base rotation, roll pitch yaw (rad, URDF convention).
    pub rotation_rpy: [f64; 3],
    pub scale: f64,
    /// Offset of the absolute scheme, m.
    pub offset: [f64; 3],
    pub incremental: bool,
    pub cutoff_hz: f64,
    /// Rate of the mocap stream, Hz.
    pub rate_hz: f64,
    /// With no motion-capture frame for this long (the operator's site silent), the
    /// flange is held where it is until frames come again, ms.
    pub hold_after_ms: f64,
    /// For this long from the hold's start the joint target is the measured q of that
    /// moment, so that a robot moving softly brakes at once (CLIK would bring the command
    /// back over tens of ticks, pulling it on meanwhile); then CLIK holds the flange there
    /// with the null space free again, ms.
    pub hold_brake_ms: f64,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        let r = Registration::default();
        Self {
            rotation_rpy: [0.0; 3],
            scale: r.scale,
            offset: [0.0; 3],
            incremental: r.incremental,
            cutoff_hz: r.cutoff_hz,
            rate_hz: r.rate_hz,
            hold_after_ms: 100.0,
            hold_brake_ms: 100.0,
        }
    }
}

impl ReferenceConfig {
    /// The registration, or why the values are unusable (key, reason).
    pub fn registration(&self) -> Result<Registration, (&'static str, String)> {
        if !self
            .rotation_rpy
            .iter()
            .chain(&self.offset)
            .all(|v| v.is_finite())
        {
            return Err(("reference", "rotation_rpy and offset must be finite".into()));
        }
        if let Some(reason) = Range::above(0.0, 10.0, "").refusal(self.scale) {
            return Err(("reference.scale", reason));
        }
        if !(self.rate_hz > 0.0 && self.cutoff_hz > 0.0 && self.cutoff_hz < self.rate_hz / 2.0) {
            return Err((
                "reference.cutoff_hz",
                "need 0 < cutoff_hz < rate_hz / 2".into(),
            ));
        }
        // From one mocap period.
        let hold_after = Range::closed(1000.0 / self.rate_hz, 60_000.0, "ms");
        if let Some(reason) = hold_after.refusal(self.hold_after_ms) {
            return Err(("reference.hold_after_ms", reason));
        }
        if let Some(reason) = Range::closed(0.0, 10_000.0, "ms").refusal(self.hold_brake_ms) {
            return Err(("reference.hold_brake_ms", reason));
        }
        let [r, p, y] = self.rotation_rpy;
        Ok(Registration {
            rotation: UnitQuaternion::from_euler_angles(r, p, y),
            scale: self.scale,
            offset: Vector3::from(self.offset),
            incremental: self.incremental,
            cutoff_hz: self.cutoff_hz,
            rate_hz: self.rate_hz,
        })
    }
}

/// The solvers' shell decisions about the reference, shared by the solver processes and
/// the lock-step experiments: the anchor taken when the solver engages in command mode,
/// the operator's wrist through [`TeleopReference`], and the desired flange pose (the
/// reference, or the anchor while no wrist frame has come).
#[derive(Debug, Clone)]
pub struct SolverReference {
    reference: TeleopReference,
    anchor: Option<Isometry3<f64>>,
    /// The pose held while the operator's site is silent ([`SolverReference::hold`]).
    held: Option<Isometry3<f64>>,
}

impl SolverReference {
    pub fn new(registration: Registration) -> Self {
        Self {
            reference: TeleopReference::new(registration),
            anchor: None,
            held: None,
        }
    }

    /// Monitor mode: the anchor and the reference's anchors are forgotten.
    pub fn disengage(&mut self) {
        self.anchor = None;
        self.held = None;
        self.reference.disengage();
    }

    /// The operator's site went silent (no motion-capture frame for a while: the link
    /// between the sites lost, motion capture stopped): x_d is `flange` (where the robot
    /// is) until a frame with the wrist seen comes. That frame re-anchors the incremental
    /// scheme at `flange`, so the operator's motion during the silence never reaches the
    /// robot as a step (the absolute scheme goes back to the wrist's pose: a step).
    /// Ignored before the anchor is taken.
    pub fn hold(&mut self, flange: Isometry3<f64>) {
        if self.anchor.is_some() && self.held.is_none() {
            self.held = Some(flange);
        }
    }

    /// Whether x_d is held ([`SolverReference::hold`]).
    pub fn holding(&self) -> bool {
        self.held.is_some()
    }

    /// The anchor, taken from `engage` (the solver engages and gives the flange pose it
    /// engaged at, or None) until it gives one.
    pub fn anchor(
        &mut self,
        engage: impl FnOnce() -> Option<Isometry3<f64>>,
    ) -> Option<Isometry3<f64>> {
        if self.anchor.is_none() {
            self.anchor = engage();
        }
        self.anchor
    }

    /// The anchor, if taken.
    pub fn anchored(&self) -> Option<Isometry3<f64>> {
        self.anchor
    }

    /// A motion-capture frame (wrist pose row-major, whether the wrist was seen); ignored
    /// before the anchor is taken.
    pub fn feed(&mut self, wrist_4x4: &[f64; 16], seen: bool) {
        if let Some(held) = self.held {
            if !(seen && wrist_pose(wrist_4x4).is_some()) {
                return;
            }
            // Resume from the held pose: a new anchor, the filters restarted there.
            self.held = None;
            self.anchor = Some(held);
            self.reference.disengage();
        }
        if let Some(anchor) = self.anchor {
            self.reference.feed(wrist_4x4, seen, &anchor);
        }
    }

    /// The desired flange pose: the held pose, else the reference, else the anchor; None
    /// before the anchor.
    pub fn x_d(&self) -> Option<Isometry3<f64>> {
        self.held
            .or_else(|| self.anchor.map(|a| self.reference.current().unwrap_or(a)))
    }
}

#[cfg(test)]
mod hold_tests {
    use super::*;

    fn wrist(x: f64) -> [f64; 16] {
        [
            1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ]
    }

    #[test]
    fn a_hold_keeps_the_flange_and_resumes_from_it_without_a_step() {
        let mut r = SolverReference::new(Registration::default());
        let flange = Isometry3::translation(0.5, 0.0, 0.4);
        r.anchor(|| Some(flange));
        for i in 0..200 {
            r.feed(&wrist(i as f64 * 1e-4), true);
        }
        let before = r.x_d().unwrap();
        assert!(before.translation.x > 0.51);
        // Silent: held where the robot is (here 1 mm behind the reference).
        let here = Isometry3::translation(before.translation.x - 1e-3, 0.0, 0.4);
        r.hold(here);
        assert!(r.holding());
        assert_eq!(r.x_d(), Some(here));
        // A frame without the wrist does not end the hold.
        r.feed(&wrist(0.3), false);
        assert_eq!(r.x_d(), Some(here));
        // The operator moved 0.28 m meanwhile: the first frame resumes at `here`, and the
        // reference moves only with the motion after it.
        r.feed(&wrist(0.3), true);
        assert!(!r.holding());
        assert!((r.x_d().unwrap().translation.vector - here.translation.vector).norm() < 1e-12);
        for _ in 0..400 {
            r.feed(&wrist(0.31), true);
        }
        let moved = r.x_d().unwrap().translation.x - here.translation.x;
        assert!((moved - 0.01).abs() < 1e-6, "{moved}");
    }

    #[test]
    fn no_hold_before_the_anchor_and_none_after_disengaging() {
        let mut r = SolverReference::new(Registration::default());
        r.hold(Isometry3::identity());
        assert!(!r.holding() && r.x_d().is_none());
        r.anchor(|| Some(Isometry3::identity()));
        r.hold(Isometry3::translation(1.0, 0.0, 0.0));
        r.disengage();
        assert!(!r.holding());
    }
}
