//! Loading a serial chain from URDF: revolute (and continuous) joints move, fixed joints are
//! merged into the body before them, inertials are moved into the body frames.

use std::fmt;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::model::{Body, Frame, Joint, Model, Payload};

/// Why a URDF could not become a model.
#[derive(Debug, Clone, PartialEq)]
pub enum UrdfError {
    /// The file could not be read or parsed as URDF.
    Parse(String),
    /// The URDF is well-formed but not a chain this crate models.
    Unsupported(String),
}

impl fmt::Display for UrdfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            UrdfError::Parse(s) => write!(f, "cannot read the URDF: {s}"),
            UrdfError::Unsupported(s) => write!(f, "unsupported URDF: {s}"),
        }
    }
}

impl std::error::Error for UrdfError {}

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    // URDF's rpy is R = Rz(yaw) Ry(pitch) Rx(roll), nalgebra's from_euler_angles too.
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

fn body(link: &urdf_rs::Link) -> Body {
    let i = &link.inertial.inertia;
    let inertia = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    Body {
        mass: link.inertial.mass.value,
        com: Vector3::zeros(),
        inertia,
    }
    .transformed(&pose(&link.inertial.origin))
}

/// The largest URDF read: 1 MiB. configs/robot/kuka_lwr4plus.urdf is 5 kB; a URDF holds
/// its links' numbers and names only (meshes are separate files), so even a generated one of
/// a whole robot with many links and comments stays well below it, and anything larger is
/// refused unread ([`teleimp_config::read_text`]).
pub const URDF_CAP: teleimp_config::SizeCap = teleimp_config::SizeCap {
    bytes: 1 << 20,
    what: "a URDF",
};

impl<const N: usize> Model<N> {
    /// Loads the chain from the root link to `tip` (default: the chain's only leaf). A file
    /// larger than [`URDF_CAP`] is refused unread.
    pub fn from_urdf_file(path: &std::path::Path, tip: Option<&str>) -> Result<Self, UrdfError> {
        let text = teleimp_config::read_text(path, URDF_CAP)
            .map_err(|e| UrdfError::Parse(e.to_string()))?;
        Self::from_urdf_str(&text, tip).map_err(|e| match e {
            UrdfError::Parse(s) => UrdfError::Parse(format!("{}: {s}", path.display())),
            UrdfError::Unsupported(s) => UrdfError::Unsupported(format!("{}: {s}", path.display())),
        })
    }

    pub fn from_urdf_str(text: &str, tip: Option<&str>) -> Result<Self, UrdfError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse(e.to_string()))?;
        let unsupported = |s: String| UrdfError::Unsupported(s);
        let link =
            |name: &str| {
                robot.links.iter().find(|l| l.name == name).ok_or_else(|| {
                    unsupported(format!("joint refers to the missing link '{name}'"))
                })
            };
        // The root is the link that is nobody's child.
        let roots: Vec<_> = robot
            .links
            .iter()
            .filter(|l| !robot.joints.iter().any(|j| j.child.link == l.name))
            .collect();
        let [root] = roots.as_slice() else {
            return Err(unsupported(format!(
                "expected one root link, found {}",
                roots.len()
            )));
        };
        // Walk from the tip up to the root, then reverse: a path in a tree.
        let tip_name = match tip {
            Some(t) => {
                link(t)?;
                t.to_string()
            }
            None => {
                let leaves: Vec<_> = robot
                    .links
                    .iter()
                    .filter(|l| !robot.joints.iter().any(|j| j.parent.link == l.name))
                    .collect();
                let [leaf] = leaves.as_slice() else {
                    return Err(unsupported(format!(
                        "the tree has {} leaves: name the tip link",
                        leaves.len()
                    )));
                };
                leaf.name.clone()
            }
        };
        let mut path = Vec::new();
        let mut at = tip_name.clone();
        while at != root.name {
            let j = robot
                .joints
                .iter()
                .find(|j| j.child.link == at)
                .ok_or_else(|| unsupported(format!("link '{at}' has no parent joint")))?;
            path.push(j);
            at = j.parent.link.clone();
            if path.len() > robot.joints.len() {
                return Err(unsupported("the joints form a cycle".into()));
            }
        }
        path.reverse();

        let mut frames = vec![Frame {
            name: root.name.clone(),
            parent: None,
            placement: Isometry3::identity(),
        }];
        let mut base_body = body(root);
        let mut joints: Vec<Joint> = Vec::with_capacity(N);
        // Placement of the current link in the frame of the last moving body (or base).
        let mut offset = Isometry3::identity();
        for j in path {
            let child = link(&j.child.link)?;
            match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    let axis = Vector3::from(j.axis.xyz.0);
                    let axis = Unit::try_new(axis, 1e-9).ok_or_else(|| {
                        unsupported(format!("joint '{}' has a zero axis", j.name))
                    })?;
                    let (lower, upper) = if j.joint_type == urdf_rs::JointType::Continuous {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    } else {
                        (j.limit.lower, j.limit.upper)
                    };
                    if lower.is_nan() || upper.is_nan() || lower >= upper {
                        return Err(unsupported(format!(
                            "joint '{}' has limits lower {lower} >= upper {upper}",
                            j.name
                        )));
                    }
                    joints.push(Joint {
                        name: j.name.clone(),
                        placement: offset * pose(&j.origin),
                        axis,
                        lower,
                        upper,
                        velocity: if j.limit.velocity > 0.0 {
                            j.limit.velocity
                        } else {
                            f64::INFINITY
                        },
                        effort: if j.limit.effort > 0.0 {
                            j.limit.effort
                        } else {
                            f64::INFINITY
                        },
                        body: body(child),
                    });
                    offset = Isometry3::identity();
                }
                urdf_rs::JointType::Fixed => {
                    offset *= pose(&j.origin);
                    let merged = body(child).transformed(&offset);
                    match joints.last_mut() {
                        Some(last) => last.body = last.body.combined(&merged),
                        None => base_body = base_body.combined(&merged),
                    }
                }
                ref other => {
                    return Err(unsupported(format!(
                        "joint '{}' is {other:?}; only revolute, continuous and fixed joints \
                         are modelled",
                        j.name
                    )))
                }
            }
            frames.push(Frame {
                name: child.name.clone(),
                parent: joints.len().checked_sub(1),
                placement: offset,
            });
        }
        let count = joints.len();
        let joints: [Joint; N] = joints.try_into().map_err(|_| {
            unsupported(format!(
                "the chain to '{tip_name}' has {count} moving joints, this model needs {N}"
            ))
        })?;
        let tip = frames.len() - 1;
        let mut model = Model {
            name: robot.name.clone(),
            bodies: core::array::from_fn(|i| joints[i].body),
            joints,
            frames,
            tip,
            base_body,
            gravity: Vector3::new(0.0, 0.0, -9.81),
            payload: Payload::NONE,
        };
        model.set_payload(Payload::NONE);
        Ok(model)
    }
}
