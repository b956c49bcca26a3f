//! The model (what the URDF says) and the data (what a configuration gives).

use nalgebra::{Isometry3, Matrix3, SVector, Unit, Vector3};

/// Mass properties of one rigid body, in its own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: Vector3<f64>,
    /// Rotational inertia about the centre of mass, body-frame axes.
    pub inertia: Matrix3<f64>,
}

impl Body {
    pub const ZERO: Body = Body {
        mass: 0.0,
        com: Vector3::new(0.0, 0.0, 0.0),
        inertia: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// This body moved by `placement` (its frame expressed in another frame).
    pub fn transformed(&self, placement: &Isometry3<f64>) -> Body {
        let r = placement.rotation.to_rotation_matrix();
        Body {
            mass: self.mass,
            com: (placement * nalgebra::Point3::from(self.com)).coords,
            inertia: r.matrix() * self.inertia * r.matrix().transpose(),
        }
    }

    /// The rigid union of two bodies in the same frame (parallel-axis theorem).
    pub fn combined(&self, other: &Body) -> Body {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Body::ZERO;
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |b: &Body| {
            let d = b.com - com;
            b.inertia + b.mass * (Matrix3::identity() * d.norm_squared() - d * d.transpose())
        };
        Body {
            mass,
            com,
            inertia: shift(self) + shift(other),
        }
    }
}

/// One revolute joint and the body it moves.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    /// Joint frame in the parent body's frame (fixed joints before it merged in).
    pub placement: Isometry3<f64>,
    /// Rotation axis in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s.
    pub velocity: f64,
    /// Torque limit, Nm.
    pub effort: f64,
    /// The moved body (links attached by fixed joints merged in), without payload.
    pub body: Body,
}

/// A point mass rigidly attached to the flange (peg, F/T sensor, tool).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    pub mass: f64,
    /// Its position in the flange frame.
    pub com: Vector3<f64>,
}

impl Payload {
    pub const NONE: Payload = Payload {
        mass: 0.0,
        com: Vector3::new(0.0, 0.0, 0.0),
    };

    /// teleimp's default for the LWR (ROBOT.md): 1.0 kg at 0.06 m along the flange z axis.
    pub fn default_lwr() -> Payload {
        Payload {
            mass: 1.0,
            com: Vector3::new(0.0, 0.0, 0.06),
        }
    }
}

/// The `[payload]` table of the processes' configurations: what is on the flange.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PayloadConfig {
    /// kg.
    pub mass: f64,
    /// Its centre in the flange frame, m.
    pub com: [f64; 3],
}

impl Default for PayloadConfig {
    /// teleimp's default: 1.0 kg at 0.06 m along the flange z axis (ROBOT.md).
    fn default() -> Self {
        let p = Payload::default_lwr();
        Self {
            mass: p.mass,
            com: p.com.into(),
        }
    }
}

/// Why a [`PayloadConfig`] is not a payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PayloadError {
    /// Not within 0..=10 kg.
    Mass(f64),
    /// Not within 1 m of the flange (or not finite).
    Com([f64; 3]),
}

impl std::fmt::Display for PayloadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Mass(m) => write!(f, "mass {m} is not within 0..=10 kg"),
            Self::Com(c) => write!(f, "com {c:?} is not within 1 m of the flange"),
        }
    }
}

impl std::error::Error for PayloadError {}

impl PayloadConfig {
    /// The payload, or why these values are not one (0..=10 kg, within 1 m of the flange).
    pub fn payload(&self) -> Result<Payload, PayloadError> {
        if !(0.0..=10.0).contains(&self.mass) {
            return Err(PayloadError::Mass(self.mass));
        }
        if !self.com.iter().all(|v| v.is_finite() && v.abs() < 1.0) {
            return Err(PayloadError::Com(self.com));
        }
        Ok(Payload {
            mass: self.mass,
            com: Vector3::from(self.com),
        })
    }
}

/// A named frame: a link of the URDF, attached to a moving body (or the base).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub name: String,
    /// Index of the joint whose body carries it; None for the base.
    pub parent: Option<usize>,
    /// Its placement in that body's frame (or in the base frame).
    pub placement: Isometry3<f64>,
}

/// Index into [`Model::frames`].
pub type FrameId = usize;

/// A serial chain of N revolute joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Model<const N: usize> {
    pub name: String,
    pub joints: [Joint; N],
    /// Every link of the chain, by name.
    pub frames: Vec<Frame>,
    /// The frame the model ends at (the flange of the LWR).
    pub tip: FrameId,
    /// The fixed part before the first joint, in the base frame.
    pub base_body: Body,
    /// Gravity acceleration in the base frame, m/s^2.
    pub gravity: Vector3<f64>,
    pub payload: Payload,
    /// Bodies as the algorithms use them: the URDF bodies, the payload added to the last.
    pub(crate) bodies: [Body; N],
}

impl<const N: usize> Model<N> {
    /// Sets the payload at the tip frame and updates the last body.
    pub fn set_payload(&mut self, payload: Payload) {
        self.payload = payload;
        self.bodies = core::array::from_fn(|i| self.joints[i].body);
        let tip = &self.frames[self.tip];
        let at = match tip.parent {
            Some(j) => j,
            None => return,
        };
        let point = Body {
            mass: payload.mass,
            com: (tip.placement * nalgebra::Point3::from(payload.com)).coords,
            inertia: Matrix3::zeros(),
        };
        self.bodies[at] = self.bodies[at].combined(&point);
    }

    /// The bodies used by the dynamics (payload included).
    pub fn bodies(&self) -> &[Body; N] {
        &self.bodies
    }

    pub fn frame(&self, name: &str) -> Option<FrameId> {
        self.frames.iter().position(|f| f.name == name)
    }

    pub fn lower_limits(&self) -> SVector<f64, N> {
        SVector::from_fn(|i, _| self.joints[i].lower)
    }
    pub fn upper_limits(&self) -> SVector<f64, N> {
        SVector::from_fn(|i, _| self.joints[i].upper)
    }
    pub fn velocity_limits(&self) -> SVector<f64, N> {
        SVector::from_fn(|i, _| self.joints[i].velocity)
    }
    pub fn effort_limits(&self) -> SVector<f64, N> {
        SVector::from_fn(|i, _| self.joints[i].effort)
    }
}

/// What one configuration gives: filled by [`crate::forward_kinematics`].
#[derive(Debug, Clone, PartialEq)]
pub struct Data<const N: usize> {
    pub q: SVector<f64, N>,
    /// World pose of each joint's body frame (after the joint's rotation).
    pub body_pose: [Isometry3<f64>; N],
    /// World direction z_i of each joint axis.
    pub axis: [Vector3<f64>; N],
    /// World position o_i of each joint.
    pub origin: [Vector3<f64>; N],
    /// World centre of mass c_i of each body (payload included in the last).
    pub com: [Vector3<f64>; N],
    /// Mass of the subtree from body i to the tip.
    pub subtree_mass: [f64; N],
    /// First moment sum_{k >= i} m_k c_k of that subtree.
    pub subtree_moment: [Vector3<f64>; N],
}

impl<const N: usize> Default for Data<N> {
    fn default() -> Self {
        Self {
            q: SVector::zeros(),
            body_pose: [Isometry3::identity(); N],
            axis: [Vector3::zeros(); N],
            origin: [Vector3::zeros(); N],
            com: [Vector3::zeros(); N],
            subtree_mass: [0.0; N],
            subtree_moment: [Vector3::zeros(); N],
        }
    }
}
