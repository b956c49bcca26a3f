//! A subscriber of any sample type, for the commands that take every service of a graph
//! (`teleimp record`, `teleimp viz`, `teleimp link`): each drained sample as its publisher, its header and
//! its bytes, so that the command needs no code per sample type.

use ipc_types::services::ServiceSpec;
use ipc_types::{Header, Sample, SampleVisitor};
use teleimp_runtime::{Context, IceoryxError, Subscriber};

pub trait Tap {
    /// Every sample waiting, in order: (publisher id, header, the sample's bytes).
    fn drain(&mut self, out: &mut dyn FnMut(u128, &Header, &[u8])) -> Result<usize, IceoryxError>;
    /// The descriptor that is readable when a sample was announced.
    fn raw_fd(&self) -> std::os::fd::RawFd;
    /// Consumes the wake-ups left (see `Subscriber::settle_events`).
    fn settle(&self) -> Result<(), IceoryxError>;
}

struct TypedTap<T: Sample>(Subscriber<T>);

impl<T: Sample> Tap for TypedTap<T> {
    fn drain(&mut self, out: &mut dyn FnMut(u128, &Header, &[u8])) -> Result<usize, IceoryxError> {
        self.0
            .receive_all_from(|publisher, s| out(publisher, s.header(), bytemuck::bytes_of(s)))
    }

    fn raw_fd(&self) -> std::os::fd::RawFd {
        self.0.raw_fd()
    }

    fn settle(&self) -> Result<(), IceoryxError> {
        self.0.settle_events()
    }
}

struct Subscribe<'a> {
    ctx: &'a Context,
    spec: &'a ServiceSpec,
}

impl SampleVisitor for Subscribe<'_> {
    type Output = Result<Box<dyn Tap>, IceoryxError>;
    fn visit<T: Sample>(self) -> Self::Output {
        Ok(Box::new(TypedTap::<T>(
            self.ctx.subscriber::<T>(self.spec)?,
        )))
    }
}

/// A tap on `spec` (None: its sample type is not one of this build's).
pub fn subscribe(ctx: &Context, spec: &ServiceSpec) -> Option<Result<Box<dyn Tap>, IceoryxError>> {
    ipc_types::visit_sample_type(spec.sample.name, Subscribe { ctx, spec })
}
