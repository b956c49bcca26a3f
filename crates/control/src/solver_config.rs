//! The solvers' configurations (configs/solvers/*.toml), validated with their built-in
//! defaults alike: what the solver processes read, turned into [`MinEffortParams`] and
//! [`CmsCdsParams`] for a model.

use serde::Deserialize;
use teleimp_config::{Invalid, JointStiffness, Range, Spd6, Validate};
use teleimp_robot_model::PayloadConfig;

use crate::cms_cds::CmsCdsParams;
use crate::min_effort::MinEffortParams;
use crate::reference::ReferenceConfig;
use crate::M6;

/// The keys both solvers have: what is on the flange, the reference, the control period.
fn common(payload: &PayloadConfig, reference: &ReferenceConfig, dt: f64) -> Result<(), Invalid> {
    payload
        .payload()
        .map_err(|e| Invalid::new("payload", e.to_string()))?;
    reference
        .registration()
        .map_err(|(key, reason)| Invalid::new(key, reason))?;
    Range::above(0.0, 0.01, "s").check("dt", dt)
}

/// The minimum-effort solver's configuration (configs/solvers/min_effort.toml).
#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MinEffortConfig {
    /// CLIK gain on the pose error, 1/s.
    pub k_p: f64,
    /// Gradient gain of the null-space descent.
    pub alpha: f64,
    /// Joint speed cap, fraction of the velocity limits.
    pub speed_fraction: f64,
    /// What is on the flange (as robot-sim's).
    pub payload: PayloadConfig,
    /// Control period, s (the FRI cycle).
    pub dt: f64,
    /// The operator's wrist (sensors/mocap) -> desired flange pose.
    pub reference: ReferenceConfig,
}

impl Default for MinEffortConfig {
    fn default() -> Self {
        Self {
            k_p: 100.0,
            alpha: 100.0,
            speed_fraction: 0.3,
            payload: PayloadConfig::default(),
            dt: 0.001,
            reference: ReferenceConfig::default(),
        }
    }
}

impl Validate for MinEffortConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if !(self.k_p > 0.0 && self.k_p * self.dt < 2.0) {
            return Err(Invalid::new("k_p", "need 0 < k_p dt < 2 for a stable step"));
        }
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return Err(Invalid::new("alpha", "must be >= 0"));
        }
        Range::above(0.0, 1.0, "").check("speed_fraction", self.speed_fraction)?;
        common(&self.payload, &self.reference, self.dt)
    }
}

impl MinEffortConfig {
    /// The step's parameters for `model` (W from its torque limits).
    pub fn params(&self, model: &teleimp_robot_model::LwrModel) -> MinEffortParams {
        MinEffortParams {
            k_p: self.k_p,
            alpha: self.alpha,
            speed_fraction: self.speed_fraction,
            ..MinEffortParams::for_model(model)
        }
    }
}

/// Which controller cms-cds-solver runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    CmsCds,
    CmsOnly,
    /// Beyond the paper: every joint its own stiffness ([`crate::per_joint`]).
    PerJoint,
}

/// The CMS-CDS solver's configuration (configs/solvers/cms_cds.toml).
#[derive(Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CmsCdsConfig {
    pub variant: Variant,
    /// CLIK gain on the pose error and the stiffness-error gain K_ps, 1/s.
    pub k_p: f64,
    pub k_ps: f64,
    /// Bounds of k_cms, Nm/rad.
    pub k_min: f64,
    pub k_max: f64,
    /// The human stiffness used while no estimator publishes: 6x6 rows, SPD.
    pub default_k_h: Spd6,
    pub payload: PayloadConfig,
    pub dt: f64,
    /// The operator's wrist (sensors/mocap) -> desired flange pose.
    pub reference: ReferenceConfig,
    /// With no estimator/stiffness sample for this long (the operator's site silent), K_h
    /// goes to hold_k_h (the safe stiffness, 6x6 rows, SPD), blended over
    /// hold_blend_s, and back over resume_blend_s when estimates come again; ms and s.
    pub stiffness_hold_after_ms: f64,
    pub hold_k_h: Spd6,
    /// The joint stiffness sent while held (blended in and out with K_h), Nm/rad: k_cms
    /// follows K_h only as fast as CDS allows, too slowly to stop a robot that was moving
    /// softly within a millimetre. Stiffer on joints 1-4, which carry the flange's position.
    pub hold_joint_stiffness: JointStiffness,
    pub hold_blend_s: f64,
    pub resume_blend_s: f64,
}

impl Default for CmsCdsConfig {
    fn default() -> Self {
        Self {
            variant: Variant::CmsCds,
            k_p: 100.0,
            k_ps: 20.0,
            k_min: 10.0,
            k_max: teleimp_fri::limits::JOINT_STIFFNESS,
            default_k_h: Spd6::new(crate::stiffness::DEFAULT_K_H).expect("the built-in K_h is SPD"),
            payload: PayloadConfig::default(),
            dt: 0.001,
            reference: ReferenceConfig::default(),
            stiffness_hold_after_ms: 100.0,
            hold_k_h: Spd6::new(crate::stiffness::HOLD_K_H).expect("the built-in hold K_h is SPD"),
            hold_joint_stiffness: JointStiffness::new([
                3000.0, 3000.0, 3000.0, 3000.0, 1000.0, 1000.0, 1000.0,
            ])
            .expect("within the LWR's range"),
            hold_blend_s: 0.004,
            resume_blend_s: 0.5,
        }
    }
}

impl Validate for CmsCdsConfig {
    fn validate(&self) -> Result<(), Invalid> {
        if !(self.k_p > 0.0 && self.k_p * self.dt < 2.0) {
            return Err(Invalid::new("k_p", "need 0 < k_p dt < 2"));
        }
        if !(self.k_ps >= 0.0 && self.k_ps * self.dt < 2.0) {
            return Err(Invalid::new("k_ps", "need 0 <= k_ps dt < 2"));
        }
        let k_limit = teleimp_fri::limits::JOINT_STIFFNESS;
        if !(self.k_min > 0.0 && self.k_min < self.k_max && self.k_max <= k_limit) {
            let reason = format!("need 0 < k_min < k_max <= {k_limit} Nm/rad");
            return Err(Invalid::new("k_min", reason));
        }
        Range::closed(1.0, 60_000.0, "ms")
            .check("stiffness_hold_after_ms", self.stiffness_hold_after_ms)?;
        let blend = Range::closed(0.001, 10.0, "s");
        blend.check("hold_blend_s", self.hold_blend_s)?;
        blend.check("resume_blend_s", self.resume_blend_s)?;
        common(&self.payload, &self.reference, self.dt)
    }
}

impl CmsCdsConfig {
    /// The configured K_h.
    pub fn k_h(&self) -> M6 {
        crate::stiffness::matrix(&self.default_k_h)
    }

    /// The safe stiffness held while estimates stop.
    pub fn hold_stiffness(&self) -> M6 {
        crate::stiffness::matrix(&self.hold_k_h)
    }

    /// The per-joint variant's parameters: its bounds are k_min and k_max, the rest the
    /// law's documented choices (docs/PER_JOINT.md).
    pub fn per_joint_params(&self) -> crate::per_joint::PerJointParams {
        crate::per_joint::PerJointParams {
            k_p: self.k_p,
            k_min: self.k_min,
            k_max: self.k_max,
            ..Default::default()
        }
    }

    /// The step's parameters.
    pub fn params(&self) -> CmsCdsParams {
        CmsCdsParams {
            k_p: self.k_p,
            k_ps: self.k_ps,
            k_min: self.k_min,
            k_max: self.k_max,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use teleimp_config::load_validated;

    fn shipped(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs/solvers")
            .join(name)
    }

    fn bad_file(tag: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("teleimp-{tag}-{}.toml", std::process::id()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn shipped_files_equal_the_validated_defaults() {
        let me = load_validated::<MinEffortConfig>(Some(&shipped("min_effort.toml")), "x");
        assert_eq!(me.unwrap(), MinEffortConfig::default());
        let cc = load_validated::<CmsCdsConfig>(Some(&shipped("cms_cds.toml")), "x");
        assert_eq!(cc.unwrap(), CmsCdsConfig::default());
        MinEffortConfig::default().validate().unwrap();
        CmsCdsConfig::default().validate().unwrap();
    }

    #[test]
    fn bad_values_are_named() {
        let p = bad_file("min-effort", "k_p = 5000.0\n");
        let e = load_validated::<MinEffortConfig>(Some(&p), "x").unwrap_err();
        assert_eq!(e.key, "k_p");
        std::fs::remove_file(&p).unwrap();
        let row = |i: usize| {
            let mut r = ["1.0"; 6].map(String::from);
            r[(i + 1) % 6] = "9.0".into();
            format!("[{}]", r.join(", "))
        };
        let rows: Vec<_> = (0..6).map(row).collect();
        let p = bad_file("cms-cds", &format!("default_k_h = [{}]\n", rows.join(", ")));
        let e = load_validated::<CmsCdsConfig>(Some(&p), "x").unwrap_err();
        assert_eq!(e.key, "default_k_h");
        std::fs::remove_file(&p).unwrap();
        for (text, key) in [
            (
                "[reference]\nhold_brake_ms = -1.0\n",
                "reference.hold_brake_ms",
            ),
            (
                "[reference]\nhold_after_ms = 0.1\n",
                "reference.hold_after_ms",
            ),
            ("hold_blend_s = 0.0\n", "hold_blend_s"),
            (
                "hold_joint_stiffness = [6000.0, 0, 0, 0, 0, 0, 0]\n",
                "hold_joint_stiffness",
            ),
        ] {
            let p = bad_file("cms-cds-hold", text);
            let e = load_validated::<CmsCdsConfig>(Some(&p), "x").unwrap_err();
            assert_eq!(e.key, key, "{text}");
            std::fs::remove_file(&p).unwrap();
        }
        assert!(crate::stiffness::spd_6x6(&[f64::NAN; 36]).is_none());
    }
}
