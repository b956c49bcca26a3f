//! A subscriber of any sample type, for the processes that take every service of a graph
//! (recorder, viz, site-link): each drained sample as its publisher, its header and its
//! bytes, so that the process needs no code per sample type.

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

/// Per publisher, the samples missing from its sequence and the samples not newer than the
/// newest seen (duplicates, reordering): the recorder's seq gaps, site-link's
/// arrivals.
#[derive(Debug, Default)]
pub struct SeqGaps {
    /// The next seq expected of each publisher.
    next: Vec<(u128, u64)>,
    pub missing: u64,
    pub older: u64,
}

impl SeqGaps {
    pub fn check(&mut self, publisher: u128, seq: u64) {
        match self.next.iter_mut().find(|(p, _)| *p == publisher) {
            Some((_, next)) if seq < *next => self.older += 1,
            Some((_, next)) => {
                self.missing += seq - *next;
                *next = seq + 1;
            }
            None => self.next.push((publisher, seq + 1)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_and_older_samples_are_counted_per_publisher() {
        let mut s = SeqGaps::default();
        for seq in [0, 1, 2, 5, 4, 6, 6] {
            s.check(7, seq);
        }
        s.check(8, 100);
        s.check(8, 101);
        assert_eq!((s.missing, s.older), (2, 2));
    }
}
