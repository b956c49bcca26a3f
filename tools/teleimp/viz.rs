//! `teleimp viz`: the running graph, live, in Foxglove (or Lichtblick): a Foxglove
//! WebSocket server (the foxglove crate, websocket only) on 127.0.0.1.
//!
//! It offers every service of `ipc_types::services::ALL` as a channel of the same name,
//! with the recorder's ros2msg schema and CDR bytes (RECORDING.md), decimated per channel
//! to at most `--rate` samples a second (the first sample of each 1/rate slot of the
//! sample's own stamp, so a 200 Hz stream at 100 Hz is every second sample). The graph's
//! processes never do this work: viz is one more iceoryx2 subscriber, drained every 5 ms
//! on a WaitSet interval, and a subscriber never holds a publisher back. A slow WebSocket
//! client loses its oldest queued messages (the server's backlog); a dead one is dropped.
//!
//! Derived channels, at the decimated robot/state rate:
//! - `/tf` (foxglove.FrameTransforms): world -> lwr_base_link .. lwr_7_link and
//!   lwr_flange_link from the measured joints (teleimp-robot-model's forward kinematics);
//!   `/robot_description` (std_msgs/String, the shipped URDF, every second) for a URDF
//!   layer;
//! - `/teleimp/scene` (foxglove.SceneUpdate): the arm as a line through its joints, the
//!   human's (estimator/stiffness) and the robot's (robot/command's joint stiffness through
//!   the Jacobian, eq. 7) translational stiffness ellipsoids at the flange (axes along the
//!   eigenvectors, lengths proportional to the eigenvalues: the paper's Fig. 3, live), and
//!   the interaction force (robot/state's external wrench) as an arrow.
//!
//! - `/teleimp/metrics` (JSON): |F| of the interaction force and the FRI round trip as the
//!   robot sees it (trace/robot), for plots.
//!
//! tools/foxglove/teleimp-layout.json is a layout with the 3D panel and plots of C_g,
//! k_cms, xi, |F| and the loop's round trip.

use std::net::IpAddr;
use std::sync::Arc;
use std::time::Duration;

use foxglove::messages::{
    ArrowPrimitive, Color, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::{
    Channel, ChannelBuilder, Context as FoxgloveContext, PartialMetadata, RawChannel, Schema,
};
use ipc_types::services::{ServiceSpec, ALL};
use ipc_types::{
    monotonic_ns, process_state, JointCommand, RobotState, RobotTrace, StiffnessEstimate,
    VizCounters,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use teleimp_recording::cdr;
use teleimp_recording::schema::{ros2msg, schema_name};
use teleimp_robot_model::{forward_kinematics, frame_jacobian, lwr4plus, LwrData, LWR_URDF};
use teleimp_runtime::{shutdown, Context, HeartbeatSender};

use crate::tap;

type Error = Box<dyn std::error::Error>;

#[derive(clap::Args, Debug)]
pub struct VizArgs {
    /// WebSocket port (Foxglove: Open connection, Foxglove WebSocket, ws://127.0.0.1:PORT).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Address to listen on; anything but loopback needs --allow-remote.
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// Listen on a non-loopback --host (the graph's data to anyone who can reach it).
    #[arg(long)]
    allow_remote: bool,
    /// At most this many samples a second per channel, Hz.
    #[arg(long, default_value_t = 100.0)]
    rate: f64,
    /// Ellipsoid axis length per unit of stiffness, m per (N/m).
    #[arg(long, default_value_t = 2e-4)]
    ellipsoid_scale: f64,
    /// Arrow length per newton of interaction force, m/N.
    #[arg(long, default_value_t = 0.01)]
    force_scale: f64,
    /// Stop after this many seconds (default: at SIGINT/SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// Heartbeat name (the supervisor passes the graph's process name).
    #[arg(long, default_value = "viz")]
    name: String,
}

/// One service: its tap, its channel, and the decimation slot of the last forwarded sample.
struct Forward {
    spec: &'static ServiceSpec,
    tap: Box<dyn tap::Tap>,
    channel: Arc<RawChannel>,
    last_slot: Option<u64>,
}

/// The newest samples the scene is drawn from.
#[derive(Default)]
struct Latest {
    state: Option<RobotState>,
    command: Option<JointCommand>,
    stiffness: Option<StiffnessEstimate>,
    trace: Option<RobotTrace>,
}

impl Latest {
    fn keep(&mut self, topic: &str, body: &[u8]) {
        match topic {
            "robot/state" => self.state = Some(bytemuck::pod_read_unaligned(body)),
            "robot/command" => self.command = Some(bytemuck::pod_read_unaligned(body)),
            "estimator/stiffness" => self.stiffness = Some(bytemuck::pod_read_unaligned(body)),
            "trace/robot" => self.trace = Some(bytemuck::pod_read_unaligned(body)),
            _ => {}
        }
    }
}

pub fn run(args: VizArgs, prefix: &str) -> Result<(), Error> {
    if !(args.rate > 0.0 && args.rate <= 10_000.0) {
        return Err(format!("--rate {}: must be within 0..10000 Hz", args.rate).into());
    }
    if !(args.ellipsoid_scale > 0.0 && args.force_scale > 0.0) {
        return Err("--ellipsoid-scale and --force-scale must be positive".into());
    }
    if !args.host.is_loopback() && !args.allow_remote {
        return Err(format!(
            "--host {}: not a loopback address (add --allow-remote)",
            args.host
        )
        .into());
    }
    let ctx = Context::new(&args.name, prefix)?;
    let mut heartbeat = HeartbeatSender::new(&ctx, 0)?;
    let fox = FoxgloveContext::new();
    let server = foxglove::WebSocketServer::new()
        .name(format!("teleimp graph '{prefix}'"))
        .bind(args.host.to_string(), args.port)
        .context(&fox)
        .start_blocking()
        .map_err(|e| format!("cannot serve on {}:{}: {e}", args.host, args.port))?;

    let mut forwards = Vec::new();
    for spec in ALL.iter() {
        let desc = ipc_types::SAMPLE_TYPES
            .iter()
            .find(|d| d.name == spec.sample.name)
            .expect("every service's type is a sample type");
        let tap = tap::subscribe(&ctx, spec).expect("a known sample type")?;
        let channel = ChannelBuilder::new(spec.name)
            .context(&fox)
            .message_encoding("cdr")
            .schema(Schema::new(
                schema_name(desc),
                "ros2msg",
                ros2msg(desc).into_bytes(),
            ))
            .build_raw()?;
        forwards.push(Forward {
            spec,
            tap,
            channel,
            last_slot: None,
        });
    }
    let tf: Channel<FrameTransforms> = ChannelBuilder::new("/tf").context(&fox).build();
    let scene: Channel<SceneUpdate> = ChannelBuilder::new("/teleimp/scene").context(&fox).build();
    let description = ChannelBuilder::new("/robot_description")
        .context(&fox)
        .message_encoding("cdr")
        .schema(Schema::new(
            "std_msgs/msg/String",
            "ros2msg",
            &b"string data\n"[..],
        ))
        .build_raw()?;
    let urdf = cdr_string(LWR_URDF);
    let metrics = ChannelBuilder::new("/teleimp/metrics")
        .context(&fox)
        .message_encoding("json")
        .schema(Schema::new(
            "teleimp.Metrics",
            "jsonschema",
            METRICS_SCHEMA.as_bytes(),
        ))
        .build_raw()?;

    println!(
        "{}: Foxglove WebSocket on ws://{}:{} ({} services at most {} Hz each, /tf, \
         /teleimp/scene, /teleimp/metrics, /robot_description)",
        args.name,
        args.host,
        server.port(),
        forwards.len(),
        args.rate
    );
    let model = lwr4plus();
    let mut data = LwrData::default();
    let wall_offset = wall_minus_monotonic_ns();
    let slot_ns = (1e9 / args.rate) as u64;
    let started = monotonic_ns();
    let stop_at = args.seconds.map(|s| started + (s * 1e9) as u64);
    let mut counters = VizCounters::default();
    let mut latest = Latest::default();
    let mut last_description = 0;
    let mut drains = 0u64;
    let mut frame = Vec::new();
    let waitset = ctx.waitset()?;
    let _drain = waitset
        .attach_interval(Duration::from_millis(5))
        .map_err(|e| format!("cannot attach an interval to the WaitSet: {e:?}"))?;
    let result = teleimp_runtime::try_run_waitset(&waitset, Duration::from_millis(100), |_| {
        drains += 1;
        let mut new_state = false;
        for f in &mut forwards {
            let (channel, last_slot, topic) = (&f.channel, &mut f.last_slot, f.spec.name);
            let mut forwarded = 0;
            let received = f.tap.drain(&mut |_, h, bytes| {
                let stamp_ns = h.stamp_ns;
                let slot = stamp_ns / slot_ns;
                if last_slot.is_some_and(|s| s >= slot) {
                    return;
                }
                *last_slot = Some(slot);
                // Framed as CDR only once forwarded: most samples are decimated away.
                frame.clear();
                cdr::frame_into(bytes, &mut frame);
                channel.log_with_meta(
                    &frame,
                    PartialMetadata::with_log_time(stamp_ns.wrapping_add(wall_offset)),
                );
                latest.keep(topic, bytes);
                new_state |= topic == "robot/state";
                forwarded += 1;
            })?;
            counters.received += received as u64;
            counters.forwarded += forwarded;
        }
        let now = monotonic_ns();
        if new_state {
            if let Some(s) = &latest.state {
                let stamp = timestamp(s.header.stamp_ns.wrapping_add(wall_offset));
                let q = nalgebra::SVector::<f64, 7>::from(s.q);
                if q.iter().all(|v| v.is_finite()) {
                    forward_kinematics(&model, &mut data, &q);
                    tf.log(&frames(&model, &data, stamp));
                    scene.log(&scene_update(&args, &model, &data, &latest, stamp));
                    let force = nalgebra::Vector3::from_row_slice(&s.ext_wrench[..3]).norm();
                    let round_trip = latest.trace.map(|t| t.round_trip_ns as f64 / 1e3);
                    let m = serde_json::json!({
                        "force_n": force.is_finite().then_some(force),
                        "round_trip_us": round_trip,
                    });
                    metrics.log_with_meta(
                        m.to_string().as_bytes(),
                        PartialMetadata::with_log_time(s.header.stamp_ns.wrapping_add(wall_offset)),
                    );
                    counters.scenes += 1;
                }
            }
        }
        if now.saturating_sub(last_description) >= 1_000_000_000 {
            description.log(&urdf);
            last_description = now;
        }
        counters.clients = server.client_count() as u64;
        heartbeat.maybe_send(process_state::RUNNING, drains, counters)?;
        if stop_at.is_some_and(|t| now >= t) {
            shutdown::request();
        }
        Ok(())
    });
    heartbeat.send_now(process_state::STOPPING, drains, counters)?;
    server.stop().wait_blocking();
    result?;
    println!(
        "{}: stopped: {} samples taken, {} forwarded, {} scenes",
        args.name, counters.received, counters.forwarded, counters.scenes
    );
    Ok(())
}

const METRICS_SCHEMA: &str = r#"{"type": "object", "properties": {"force_n": {"type": ["number", "null"], "description": "|F| of robot/state's external wrench, N"}, "round_trip_us": {"type": ["number", "null"], "description": "FRI round trip as the robot sees it (trace/robot), us"}}}"#;

/// CLOCK_REALTIME - CLOCK_MONOTONIC now: Foxglove's timeline is wall-clock time.
fn wall_minus_monotonic_ns() -> u64 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    wall.wrapping_sub(monotonic_ns())
}

fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// A std_msgs/String in CDR: encapsulation, length with the NUL, the bytes, the NUL.
fn cdr_string(text: &str) -> Vec<u8> {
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
fn frames(
    model: &teleimp_robot_model::LwrModel,
    data: &LwrData,
    stamp: Timestamp,
) -> FrameTransforms {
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

fn scene_update(
    args: &VizArgs,
    model: &teleimp_robot_model::LwrModel,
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
