//! The simulated operator's arm as motion capture sees it: the wrist pose and the elbow and
//! shoulder markers at 200 Hz, moving through the scripted peg-in-hole task of
//! [`Operator::script`](crate::operator::Operator::script), with marker noise and occasional
//! dropouts. Seeded and reproducible.
//!
//! The wrist's displacement from its home pose, in the mocap frame (axes aligned with the
//! robot base, as the default registration of teleimp_control::reference assumes):
//! 0-2 s reach down to just above the hole, 2-4 s insert, 4-5.5 s push past the hole's
//! bottom (the robot's compliance turns this into a contact force), 5.5-6 s release,
//! 6-8 s pull off back home, 8-10 s rest. Teleoperation anchors the robot at the wrist's
//! pose when it engages, so the robot starting above the hole with the wrist at home is
//! what puts the peg over the hole. The depths come from the scenario.
//!
//! The elbow follows from a two-link arm (upper arm, forearm) between the fixed shoulder
//! and the wrist, the elbow pointing down. A marker not seen in a frame is `None`.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};

use crate::operator::Rng;
use crate::Scenario;

/// Geometry and sensor model of the simulated arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmConfig {
    /// Wrist position at home, mocap frame, m.
    pub wrist_home: Vector3<f64>,
    /// Shoulder marker relative to the wrist's home, m.
    pub shoulder_offset: Vector3<f64>,
    pub upper_arm: f64,
    pub forearm: f64,
    /// Gaussian noise per marker coordinate, m, and of the wrist orientation, rad.
    pub position_noise: f64,
    pub orientation_noise: f64,
    /// Probability per frame that a marker drops out, and the longest dropout, frames.
    pub dropout_probability: f64,
    pub dropout_max_frames: u32,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            wrist_home: Vector3::new(0.40, 0.20, 1.05),
            shoulder_offset: Vector3::new(-0.20, 0.25, 0.20),
            upper_arm: 0.30,
            forearm: 0.27,
            position_noise: 3e-4,
            orientation_noise: 2e-3,
            dropout_probability: 0.003,
            dropout_max_frames: 20,
        }
    }
}

/// The scripted wrist motion: displacements (m, along z) at the task's phase times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmTask {
    /// Down to just above the hole (end of reach).
    pub reach: f64,
    /// Inserted (end of insert).
    pub insert: f64,
    /// Pushed past the hole's bottom (during push).
    pub push: f64,
}

impl ArmTask {
    /// For a scenario whose robot starts with the peg's tip `start_height` above the hole.
    pub fn for_scenario(scenario: &Scenario, start_height: f64) -> Self {
        let depth = scenario.hole.depth;
        Self {
            reach: -(start_height - 0.005),
            insert: -(start_height + 0.6 * depth),
            push: -(start_height + depth + 0.01),
        }
    }

    /// The wrist's displacement from home at script time t (s); the cycle repeats every 10 s.
    pub fn displacement(&self, t: f64) -> Vector3<f64> {
        let t = t.rem_euclid(10.0);
        // (time, z) keyframes joined by smoothstep.
        let keys = [
            (0.0, 0.0),
            (2.0, self.reach),
            (4.0, self.insert),
            (5.0, self.push),
            (5.5, self.push),
            (6.0, self.insert),
            (8.0, 0.0),
            (10.0, 0.0),
        ];
        let k = keys.windows(2).find(|w| t < w[1].0).unwrap_or(&keys[6..8]);
        let ((t0, z0), (t1, z1)) = (k[0], k[1]);
        let x = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        Vector3::new(0.0, 0.0, z0 + (z1 - z0) * x * x * (3.0 - 2.0 * x))
    }
}

/// Motion-capture frames of the simulated arm.
#[derive(Debug, Clone)]
pub struct MocapGenerator {
    pub config: ArmConfig,
    pub task: ArmTask,
    /// Wrist orientation at home (mocap frame).
    pub wrist_rotation: UnitQuaternion<f64>,
    rng: Rng,
    /// Frames left in each marker's current dropout (wrist, elbow, shoulder).
    dropout: [u32; 3],
}

impl MocapGenerator {
    pub const RATE_HZ: f64 = 200.0;

    pub fn new(seed: u64, config: ArmConfig, task: ArmTask) -> Self {
        Self {
            config,
            task,
            wrist_rotation: UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3),
            rng: Rng::new(seed ^ 0x000a_0ca9),
            dropout: [0; 3],
        }
    }

    /// The noise-free marker positions at script time t: (wrist, elbow, shoulder).
    pub fn markers(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let c = &self.config;
        let wrist = c.wrist_home + self.task.displacement(t);
        let shoulder = c.wrist_home + c.shoulder_offset;
        // Elbow: on the circle where spheres of the two link lengths around shoulder and
        // wrist meet, at the point lowest in z.
        let d = wrist - shoulder;
        let dist = d.norm().clamp(1e-6, c.upper_arm + c.forearm - 1e-6);
        let u = d / d.norm().max(1e-9);
        let a = (c.upper_arm.powi(2) - c.forearm.powi(2) + dist * dist) / (2.0 * dist);
        let r = (c.upper_arm.powi(2) - a * a).max(0.0).sqrt();
        let down = -Vector3::z();
        let n = down - u * u.dot(&down);
        let n = if n.norm() > 1e-9 {
            n.normalize()
        } else {
            Vector3::x()
        };
        (wrist, shoulder + u * a + n * r, shoulder)
    }

    /// The frame at script time t.
    pub fn frame(&mut self, t: f64) -> ArmFrame {
        let (wrist, elbow, shoulder) = self.markers(t);
        let mut seen = [true; 3];
        for (m, s) in self.dropout.iter_mut().zip(&mut seen) {
            if *m == 0 && self.rng.uniform() < self.config.dropout_probability {
                *m = 1 + (self.rng.uniform() * self.config.dropout_max_frames as f64) as u32;
            }
            if *m > 0 {
                *m -= 1;
                *s = false;
            }
        }
        let sn = self.config.position_noise;
        let mut noisy = |p: Vector3<f64>| p + Vector3::from_fn(|_, _| sn * self.rng.gaussian());
        let (wrist, elbow, shoulder) = (noisy(wrist), noisy(elbow), noisy(shoulder));
        let on = self.config.orientation_noise;
        let tremor = Vector3::from_fn(|_, _| on * self.rng.gaussian());
        let r = Rotation3::new(tremor) * self.wrist_rotation.to_rotation_matrix();
        let mut wrist_pose = [0.0; 16];
        for i in 0..3 {
            for j in 0..3 {
                wrist_pose[i * 4 + j] = r[(i, j)];
            }
            wrist_pose[i * 4 + 3] = wrist[i];
        }
        wrist_pose[15] = 1.0;
        ArmFrame {
            wrist_pose: seen[0].then_some(wrist_pose),
            elbow: seen[1].then_some(elbow.into()),
            shoulder: seen[2].then_some(shoulder.into()),
        }
    }
}

/// What motion capture saw of the arm in one frame: `None` for a marker not seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFrame {
    /// Homogeneous 4x4 wrist pose, row-major, mocap frame.
    pub wrist_pose: Option<[f64; 16]>,
    pub elbow: Option<[f64; 3]>,
    pub shoulder: Option<[f64; 3]>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PEG_IN_HOLE_TOML;

    fn generator(seed: u64) -> MocapGenerator {
        let scenario: Scenario = toml::from_str(PEG_IN_HOLE_TOML).unwrap();
        MocapGenerator::new(
            seed,
            ArmConfig::default(),
            ArmTask::for_scenario(&scenario, 0.05),
        )
    }

    #[test]
    fn the_script_is_continuous_and_goes_past_the_bottom() {
        let g = generator(1);
        let mut prev = g.task.displacement(0.0);
        assert_eq!(prev, Vector3::zeros());
        let mut lowest: f64 = 0.0;
        for k in 1..=4000 {
            let d = g.task.displacement(k as f64 * 0.005);
            assert!((d - prev).norm() < 2e-3, "jump at frame {k}");
            lowest = lowest.min(d.z);
            prev = d;
        }
        // 5 cm to the hole, 6 cm deep, 1 cm past the bottom.
        assert!((lowest + 0.12).abs() < 1e-12);
        assert_eq!(g.task.displacement(10.0), Vector3::zeros());
    }

    #[test]
    fn markers_keep_the_arm_lengths_and_drop_out_sometimes() {
        let mut g = generator(3);
        let c = g.config.clone();
        for k in 0..2000 {
            let t = k as f64 / MocapGenerator::RATE_HZ;
            let (w, e, s) = g.markers(t);
            assert!(((e - s).norm() - c.upper_arm).abs() < 1e-9);
            assert!(((w - e).norm() - c.forearm).abs() < 1e-9);
            assert!(e.z < w.z.max(s.z), "the elbow points down");
        }
        let (mut dropped, mut n) = ([0u32; 3], 0);
        let mut g2 = generator(3);
        for k in 0..20_000 {
            let t = k as f64 / MocapGenerator::RATE_HZ;
            let f = g.frame(t);
            assert_eq!(f, g2.frame(t), "reproducible");
            let seen = [
                f.wrist_pose.is_some(),
                f.elbow.is_some(),
                f.shoulder.is_some(),
            ];
            for (seen, d) in seen.iter().zip(&mut dropped) {
                if !seen {
                    *d += 1;
                }
            }
            if let Some(w) = f.wrist_pose {
                let p = Vector3::new(w[3], w[7], w[11]);
                assert!((p - g.markers(t).0).norm() < 10.0 * c.position_noise);
                n += 1;
            }
        }
        // About p * mean length = 0.003 * 10.5 = 3 % of frames per marker.
        for d in dropped {
            let share = d as f64 / 20_000.0;
            assert!(share > 0.01 && share < 0.06, "dropout share {share}");
        }
        assert!(n > 18_000);
    }
}
