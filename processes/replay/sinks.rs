//! A publisher of any sample type, fed with sample bytes, on the service a recorded topic
//! names.

use ipc_types::schema::StructDesc;
use ipc_types::services::{ServiceSpec, ALL};
use ipc_types::{Sample, SampleVisitor};
use teleimp_runtime::{Context, IceoryxError, Publisher};

type Error = Box<dyn std::error::Error>;

pub trait Sink {
    fn send(&self, sample: &[u8]) -> Result<(), IceoryxError>;
}

struct TypedSink<T: Sample>(Publisher<T>);

impl<T: Sample> Sink for TypedSink<T> {
    fn send(&self, sample: &[u8]) -> Result<(), IceoryxError> {
        self.0.send(bytemuck::pod_read_unaligned(sample))
    }
}

struct Publish<'a> {
    ctx: &'a Context,
    spec: &'a ServiceSpec,
}

impl SampleVisitor for Publish<'_> {
    type Output = Result<Box<dyn Sink>, IceoryxError>;

    fn visit<T: Sample>(self) -> Self::Output {
        Ok(Box::new(TypedSink::<T>(
            self.ctx.publisher::<T>(self.spec)?,
        )))
    }
}

/// The sink of `topic`, recorded with `sample`s.
pub fn open(
    ctx: &Context,
    topic: &str,
    sample: &'static StructDesc,
) -> Result<Box<dyn Sink>, Error> {
    let spec = spec_for(topic, sample)?;
    let sink = ipc_types::visit_sample_type(sample.name, Publish { ctx, spec: &spec })
        .ok_or_else(|| format!("'{topic}': no sample type {}", sample.name))??;
    Ok(sink)
}

/// The service a recorded topic is published on: its entry in `ALL`, or for a service
/// outside it (recorded after it appeared) the QoS of `ALL`'s services at 1 kHz.
fn spec_for(topic: &str, sample: &'static StructDesc) -> Result<ServiceSpec, Error> {
    if let Some(spec) = ALL.iter().find(|s| s.name == topic) {
        if spec.sample.name != sample.name {
            return Err(format!(
                "'{topic}' was recorded with {} samples, but the service carries {}",
                sample.name, spec.sample.name
            )
            .into());
        }
        return Ok(*spec);
    }
    Ok(ServiceSpec {
        // Bounded: one per recorded topic.
        name: Box::leak(topic.to_string().into_boxed_str()),
        sample: *sample,
        rate_hz: 1000,
        history: 1,
        buffer: 1000,
        ..ipc_types::services::ROBOT_STATE
    })
}
