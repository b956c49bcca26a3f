//! The peg-in-hole environment: a table top (the plane z = hole top) with a vertical round
//! hole, and a cylindrical peg along the flange z axis. Contact forces act at the peg's
//! tip and where the peg crosses the table plane:
//! - table: normal force up where the tip is below the table outside the hole;
//! - bottom: normal force up where the tip is below the hole's bottom;
//! - wall: radial force where the peg (radius r_p = radius - clearance) overlaps the wall.
//!
//! Each normal force is k delta - d delta_dot (never pulling), with Coulomb friction
//! mu |F_n| opposing the sliding velocity (regularised below the slip speed).

use core::ops::AddAssign;

use nalgebra::{Isometry3, Point3, Vector3, Vector6};
use serde::Deserialize;
use teleimp_config::{Invalid, Range, Validate};

use crate::robot::Environment;

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoleConfig {
    pub position: [f64; 3],
    pub radius: f64,
    pub clearance: f64,
    pub depth: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PegConfig {
    pub length: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactConfig {
    pub stiffness: f64,
    pub damping: f64,
    pub friction: f64,
    pub slip_speed: f64,
}

/// A scenario file (configs/scenarios/*.toml).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub hole: HoleConfig,
    pub peg: PegConfig,
    pub contact: ContactConfig,
}

impl Validate for Scenario {
    fn validate(&self) -> Result<(), Invalid> {
        let bad = |k: &str, r: &str| Err(Invalid::new(k, r));
        let h = &self.hole;
        if !h.position.iter().all(|v| v.is_finite()) {
            return bad("hole.position", "must be finite");
        }
        Range::open(0.0, 0.5, "m").check("hole.radius", h.radius)?;
        Range::below(0.0, h.radius, "m (the radius)").check("hole.clearance", h.clearance)?;
        Range::open(0.0, 1.0, "m").check("hole.depth", h.depth)?;
        Range::open(0.0, 1.0, "m").check("peg.length", self.peg.length)?;
        let c = &self.contact;
        Range::above(0.0, 1e6, "N/m").check("contact.stiffness", c.stiffness)?;
        if !(c.damping >= 0.0 && c.damping.is_finite()) {
            return bad("contact.damping", "must be >= 0");
        }
        Range::closed(0.0, 2.0, "").check("contact.friction", c.friction)?;
        if !(c.slip_speed > 0.0 && c.slip_speed.is_finite()) {
            return bad("contact.slip_speed", "must be > 0");
        }
        Ok(())
    }
}

/// The environment of a [`Scenario`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PegInHole {
    pub scenario: Scenario,
}

/// One contact: the force the environment applies, and where.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    pub point: Vector3<f64>,
    pub force: Vector3<f64>,
}

impl PegInHole {
    pub fn new(scenario: Scenario) -> Self {
        Self { scenario }
    }

    pub fn peg_radius(&self) -> f64 {
        self.scenario.hole.radius - self.scenario.hole.clearance
    }
    pub fn hole_top(&self) -> Vector3<f64> {
        Vector3::from(self.scenario.hole.position)
    }
    pub fn hole_bottom_z(&self) -> f64 {
        self.scenario.hole.position[2] - self.scenario.hole.depth
    }

    /// World position of the peg tip for a flange pose.
    pub fn tip(&self, flange: &Isometry3<f64>) -> Vector3<f64> {
        (flange * Point3::new(0.0, 0.0, self.scenario.peg.length)).coords
    }

    /// A normal force magnitude k delta - d delta_dot, never pulling.
    fn normal(&self, depth: f64, depth_rate: f64) -> f64 {
        let c = &self.scenario.contact;
        (c.stiffness * depth + c.damping * depth_rate).max(0.0)
    }

    /// Coulomb friction opposing `v_slide` (the sliding velocity, tangential).
    fn friction(&self, f_n: f64, v_slide: &Vector3<f64>) -> Vector3<f64> {
        let c = &self.scenario.contact;
        let speed = v_slide.norm();
        if speed == 0.0 {
            return Vector3::zeros();
        }
        -v_slide / speed * (c.friction * f_n * (speed / c.slip_speed).min(1.0))
    }

    /// Contact points (at most 3: tip on the table or bottom, tip on the wall, entry on the
    /// wall) for a flange pose and twist; empty in free space.
    pub fn contacts(
        &self,
        flange: &Isometry3<f64>,
        twist: &Vector6<f64>,
    ) -> [Option<ContactPoint>; 3] {
        let mut out = [None; 3];
        let v = twist.fixed_rows::<3>(0).into_owned();
        let w = twist.fixed_rows::<3>(3).into_owned();
        let origin = flange.translation.vector;
        let vel = |p: &Vector3<f64>| v + w.cross(&(p - origin));
        let top = self.hole_top();
        let z_top = top.z;
        let r_hole = self.scenario.hole.radius;
        let r_peg = self.peg_radius();
        let radial = |p: &Vector3<f64>| Vector3::new(p.x - top.x, p.y - top.y, 0.0);

        let tip = self.tip(flange);
        let tip_v = vel(&tip);
        let tip_r = radial(&tip);
        if tip.z < z_top {
            if tip_r.norm() > r_hole {
                // On the table, beside the hole.
                let f_n = self.normal(z_top - tip.z, -tip_v.z);
                let slide = Vector3::new(tip_v.x, tip_v.y, 0.0);
                out[0] = Some(ContactPoint {
                    point: tip,
                    force: Vector3::z() * f_n + self.friction(f_n, &slide),
                });
            } else {
                if tip.z < self.hole_bottom_z() {
                    let f_n = self.normal(self.hole_bottom_z() - tip.z, -tip_v.z);
                    let slide = Vector3::new(tip_v.x, tip_v.y, 0.0);
                    out[0] = Some(ContactPoint {
                        point: tip,
                        force: Vector3::z() * f_n + self.friction(f_n, &slide),
                    });
                }
                out[1] = self.wall(&tip, &tip_v, &tip_r, r_hole, r_peg);
                // Where the peg's axis crosses the table plane, if the peg is inside.
                let axis = flange.rotation * Vector3::z();
                if axis.z.abs() > 1e-9 {
                    let s = (z_top - origin.z) / axis.z;
                    if s > 0.0 && s < self.scenario.peg.length {
                        let entry = origin + axis * s;
                        out[2] = self.wall(&entry, &vel(&entry), &radial(&entry), r_hole, r_peg);
                    }
                }
            }
        }
        out
    }

    fn wall(
        &self,
        p: &Vector3<f64>,
        p_v: &Vector3<f64>,
        radial: &Vector3<f64>,
        r_hole: f64,
        r_peg: f64,
    ) -> Option<ContactPoint> {
        let r = radial.norm();
        let depth = r + r_peg - r_hole;
        if depth <= 0.0 || r == 0.0 {
            return None;
        }
        let outward = radial / r;
        let f_n = self.normal(depth, p_v.dot(&outward));
        // Friction along the wall: opposes the velocity's component along the hole axis.
        let slide = Vector3::new(0.0, 0.0, p_v.z);
        Some(ContactPoint {
            point: *p,
            force: -outward * f_n + self.friction(f_n, &slide),
        })
    }
}

impl Environment for PegInHole {
    /// The total contact wrench at the flange origin, base frame: what an F/T sensor at the
    /// flange measures (force and torque the environment applies to the peg).
    fn wrench(&self, flange: &Isometry3<f64>, twist: &Vector6<f64>) -> Vector6<f64> {
        let origin = flange.translation.vector;
        let mut w = Vector6::zeros();
        for c in self.contacts(flange, twist).into_iter().flatten() {
            let torque = (c.point - origin).cross(&c.force);
            w.fixed_rows_mut::<3>(0).add_assign(&c.force);
            w.fixed_rows_mut::<3>(3).add_assign(&torque);
        }
        w
    }
}
