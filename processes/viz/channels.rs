//! viz's Foxglove channels: one per service of `ipc_types::services::ALL` (the recorder's
//! ros2msg schema, CDR bytes, decimated per channel), and the derived ones.

use std::sync::Arc;

use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{
    Channel, ChannelBuilder, Context as FoxgloveContext, PartialMetadata, RawChannel, Schema,
};
use ipc_types::services::{ServiceSpec, ALL};
use teleimp_nodes::tap::{self, Tap};
use teleimp_recording::cdr;
use teleimp_recording::schema::{ros2msg, schema_name};
use teleimp_runtime::{Context, IceoryxError};

use teleimp_robot_model::{forward_kinematics, LwrData, LwrModel};

use crate::scene::{self, Latest, METRICS_SCHEMA};

/// One service: its tap, its channel, and the decimation slot of the last forwarded sample.
pub struct Forward {
    spec: &'static ServiceSpec,
    tap: Box<dyn Tap>,
    channel: Arc<RawChannel>,
    last_slot: Option<u64>,
}

/// What one drain of a service did.
#[derive(Default)]
pub struct Drained {
    pub received: u64,
    pub forwarded: u64,
    pub new_state: bool,
}

impl Forward {
    /// Forwards the first sample of each `slot_ns` slot of the samples' own stamps (on
    /// Foxglove's wall clock, `wall_offset` ahead), keeps the newest in `latest`.
    pub fn drain(
        &mut self,
        slot_ns: u64,
        wall_offset: u64,
        frame: &mut Vec<u8>,
        latest: &mut Latest,
    ) -> Result<Drained, IceoryxError> {
        let (channel, last_slot, topic) = (&self.channel, &mut self.last_slot, self.spec.name);
        let mut d = Drained::default();
        d.received = self.tap.drain(&mut |_, h, bytes| {
            let slot = h.stamp_ns / slot_ns;
            if last_slot.is_some_and(|s| s >= slot) {
                return;
            }
            *last_slot = Some(slot);
            // Framed as CDR only once forwarded: most samples are decimated away.
            frame.clear();
            cdr::frame_into(bytes, frame);
            let meta = PartialMetadata::with_log_time(h.stamp_ns.wrapping_add(wall_offset));
            channel.log_with_meta(frame, meta);
            latest.keep(topic, bytes);
            d.new_state |= topic == "robot/state";
            d.forwarded += 1;
        })? as u64;
        Ok(d)
    }
}

/// Every channel viz offers.
pub struct Channels {
    pub forwards: Vec<Forward>,
    pub tf: Channel<FrameTransforms>,
    pub scene: Channel<SceneUpdate>,
    pub description: Arc<RawChannel>,
    pub metrics: Arc<RawChannel>,
}

type Error = Box<dyn std::error::Error>;

impl Channels {
    pub fn open(ctx: &Context, fox: &Arc<FoxgloveContext>) -> Result<Self, Error> {
        let mut forwards = Vec::new();
        for spec in ALL.iter() {
            let desc = ipc_types::SAMPLE_TYPES
                .iter()
                .find(|d| d.name == spec.sample.name)
                .expect("every service's type is a sample type");
            let schema = Schema::new(schema_name(desc), "ros2msg", ros2msg(desc).into_bytes());
            let channel = ChannelBuilder::new(spec.name)
                .context(fox)
                .message_encoding("cdr")
                .schema(schema)
                .build_raw()?;
            let tap = tap::subscribe(ctx, spec).expect("a known sample type")?;
            forwards.push(Forward {
                spec,
                tap,
                channel,
                last_slot: None,
            });
        }
        let string = Schema::new("std_msgs/msg/String", "ros2msg", &b"string data\n"[..]);
        let metrics = Schema::new("teleimp.Metrics", "jsonschema", METRICS_SCHEMA.as_bytes());
        Ok(Self {
            forwards,
            tf: ChannelBuilder::new("/tf").context(fox).build(),
            scene: ChannelBuilder::new("/teleimp/scene").context(fox).build(),
            description: (ChannelBuilder::new("/robot_description").context(fox))
                .message_encoding("cdr")
                .schema(string)
                .build_raw()?,
            metrics: (ChannelBuilder::new("/teleimp/metrics").context(fox))
                .message_encoding("json")
                .schema(metrics)
                .build_raw()?,
        })
    }
}

/// Draws the newest robot/state of `latest`: /tf, the scene and the metrics; false if it
/// has no finite joints (nothing drawn).
pub fn draw(
    c: &Channels,
    args: &crate::Args,
    model: &LwrModel,
    data: &mut LwrData,
    latest: &Latest,
    wall_offset: u64,
) -> bool {
    let Some(s) = latest.state else {
        return false;
    };
    let q = nalgebra::SVector::<f64, 7>::from(s.q);
    if !q.iter().all(|v| v.is_finite()) {
        return false;
    }
    let wall_ns = s.header.stamp_ns.wrapping_add(wall_offset);
    let stamp = scene::timestamp(wall_ns);
    forward_kinematics(model, data, &q);
    c.tf.log(&scene::frames(model, data, stamp));
    c.scene
        .log(&scene::scene_update(args, model, data, latest, stamp));
    let force = nalgebra::Vector3::from_row_slice(&s.ext_wrench[..3]).norm();
    let round_trip = latest.trace.map(|t| t.round_trip_ns as f64 / 1e3);
    let m = serde_json::json!({
        "force_n": force.is_finite().then_some(force),
        "round_trip_us": round_trip,
    });
    let meta = PartialMetadata::with_log_time(wall_ns);
    c.metrics.log_with_meta(m.to_string().as_bytes(), meta);
    true
}
