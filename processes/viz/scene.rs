//! What viz draws: the arm's frames (/tf), the scene (the arm as a line, the human's and
//! the robot's stiffness ellipsoids at the flange, the force arrow) and the metrics, from
//! the newest samples; and the conversions to Foxglove's messages and clock.

use foxglove::messages::{
    ArrowPrimitive, Color, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use ipc_types::{monotonic_ns, JointCommand, RobotState, RobotTrace, StiffnessEstimate};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use teleimp_robot_model::{frame_jacobian, LwrData, LwrModel};

/// The newest samples the scene is drawn from.
#[derive(Default)]
pub struct Latest {
    pub state: Option<RobotState>,
    pub command: Option<JointCommand>,
    pub stiffness: Option<StiffnessEstimate>,
    pub trace: Option<RobotTrace>,
}

impl Latest {
    pub fn keep(&mut self, topic: &str, body: &[u8]) {
        match topic {
            "robot/state" => self.state = Some(bytemuck::pod_read_unaligned(body)),
            "robot/command" => self.command = Some(bytemuck::pod_read_unaligned(body)),
            "estimator/stiffness" => self.stiffness = Some(bytemuck::pod_read_unaligned(body)),
            "trace/robot" => self.trace = Some(bytemuck::pod_read_unaligned(body)),
            _ => {}
        }
    }
}

pub const METRICS_SCHEMA: &str = r#"{"type": "object", "properties": {"force_n": {"type": ["number", "null"], "description": "|F| of robot/state's external wrench, N"}, "round_trip_us": {"type": ["number", "null"], "description": "FRI round trip as the robot sees it (trace/robot), us"}}}"#;

/// CLOCK_REALTIME - CLOCK_MONOTONIC now: Foxglove's timeline is wall-clock time.
pub fn wall_minus_monotonic_ns() -> u64 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    wall.wrapping_sub(monotonic_ns())
}

pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// A std_msgs/String in CDR: encapsulation, length with the NUL, the bytes, the NUL.
pub fn cdr_string(text: &str) -> Vec<u8> {
    let mut out = vec![0, 1, 0, 0];
    out.extend_from_slice(&((text.len() + 1) as u32).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.push(0);
    out
}

fn vector(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quaternion(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose(p: &nalgebra::Vector3<f64>, q: &UnitQuaternion<f64>) -> Pose {
    Pose {
        position: Some(vector(p)),
        orientation: Some(quaternion(q)),
    }
}

/// world -> every link of the chain, as the URDF names them.
pub fn frames(model: &LwrModel, data: &LwrData, stamp: Timestamp) -> FrameTransforms {
    let transforms = model
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let pose = teleimp_robot_model::frame_pose(model, data, k);
            FrameTransform {
                timestamp: Some(stamp),
                parent_frame_id: "world".into(),
                child_frame_id: f.name.clone(),
                translation: Some(vector(&pose.translation.vector)),
                rotation: Some(quaternion(&pose.rotation)),
            }
        })
        .collect();
    FrameTransforms { transforms }
}

/// An ellipsoid of the symmetric stiffness `k` at `at`: axes along its eigenvectors,
/// lengths `scale` times its eigenvalues (none if it is not positive definite).
fn ellipsoid(
    k: &Matrix3<f64>,
    at: &nalgebra::Vector3<f64>,
    scale: f64,
    color: Color,
) -> Option<SpherePrimitive> {
    let sym = (k + k.transpose()) * 0.5;
    let e = sym.symmetric_eigen();
    if !e.eigenvalues.iter().all(|l| l.is_finite() && *l > 0.0) {
        return None;
    }
    let mut v = e.eigenvectors;
    if v.determinant() < 0.0 {
        v.set_column(2, &(-v.column(2)));
    }
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(v));
    let l = e.eigenvalues * scale;
    Some(SpherePrimitive {
        pose: Some(pose(at, &r)),
        size: Some(Vector3 {
            x: l[0],
            y: l[1],
            z: l[2],
        }),
        color: Some(color),
    })
}

pub fn scene_update(
    args: &crate::Args,
    model: &LwrModel,
    data: &LwrData,
    latest: &Latest,
    stamp: Timestamp,
) -> SceneUpdate {
    let flange = teleimp_robot_model::frame_pose(model, data, model.tip);
    let p = flange.translation.vector;
    let mut points: Vec<Point3> = data
        .origin
        .iter()
        .map(|o| Point3 {
            x: o.x,
            y: o.y,
            z: o.z,
        })
        .collect();
    points.push(Point3 {
        x: p.x,
        y: p.y,
        z: p.z,
    });
    let arm = LinePrimitive {
        thickness: 0.03,
        points,
        color: Some(Color {
            r: 1.0,
            g: 0.55,
            b: 0.0,
            a: 1.0,
        }),
        ..Default::default()
    };
    let mut spheres = Vec::new();
    if let Some(e) = &latest.stiffness {
        let k = Matrix3::from_fn(|r, c| e.k_h[r * 6 + c]);
        spheres.extend(ellipsoid(
            &k,
            &p,
            args.ellipsoid_scale,
            Color {
                r: 0.2,
                g: 0.4,
                b: 1.0,
                a: 0.35,
            },
        ));
    }
    if let Some(c) = &latest.command {
        let k_c = nalgebra::SVector::<f64, 7>::from(c.stiffness);
        if k_c.iter().all(|k| k.is_finite() && *k > 0.0) {
            let j = frame_jacobian(model, data, model.tip);
            if let Some(w) = teleimp_control::cms_cds::weighted(&j, &k_c) {
                let k = teleimp_control::cms_cds::realised_stiffness(&w, 1.0);
                let k3 = k.fixed_view::<3, 3>(0, 0).into_owned();
                spheres.extend(ellipsoid(
                    &k3,
                    &p,
                    args.ellipsoid_scale,
                    Color {
                        r: 1.0,
                        g: 0.2,
                        b: 0.2,
                        a: 0.35,
                    },
                ));
            }
        }
    }
    let mut arrows = Vec::new();
    if let Some(s) = &latest.state {
        let f = nalgebra::Vector3::new(s.ext_wrench[0], s.ext_wrench[1], s.ext_wrench[2]);
        let n = f.norm();
        if n.is_finite() && n > 0.1 {
            let dir = UnitQuaternion::rotation_between(&nalgebra::Vector3::x(), &f).unwrap_or_else(
                || {
                    UnitQuaternion::from_axis_angle(
                        &nalgebra::Vector3::z_axis(),
                        std::f64::consts::PI,
                    )
                },
            );
            arrows.push(ArrowPrimitive {
                pose: Some(pose(&p, &dir)),
                shaft_length: n * args.force_scale,
                shaft_diameter: 0.01,
                head_length: 0.03,
                head_diameter: 0.025,
                color: Some(Color {
                    r: 0.1,
                    g: 0.8,
                    b: 0.1,
                    a: 1.0,
                }),
            });
        }
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(stamp),
            frame_id: "world".into(),
            id: "teleimp".into(),
            lines: vec![arm],
            spheres,
            arrows,
            ..Default::default()
        }],
    }
}
