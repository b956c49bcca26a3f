//! Typed iceoryx2 ports. Every pub/sub service is paired with an event service of the same
//! name: iceoryx2 pub/sub alone wakes nobody, so [`Publisher::send`] also notifies, and a
//! [`Subscriber`] attaches to a WaitSet through its listener.

use core::time::Duration;
use std::cell::{Cell, RefCell};
use std::fmt;
use std::rc::{Rc, Weak};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeDetails, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

pub(crate) type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

pub(crate) fn listener(
    event: &EventFactory,
    full: &str,
) -> Result<Listener<ipc::Service>, IceoryxError> {
    event
        .listener_builder()
        .create()
        .map_err(err(format!("cannot create a listener on '{full}'")))
}

pub(crate) fn notifier(
    event: &EventFactory,
    full: &str,
) -> Result<Notifier<ipc::Service>, IceoryxError> {
    event
        .notifier_builder()
        .create()
        .map_err(err(format!("cannot create a notifier on '{full}'")))
}

/// The pub/sub service and its same-named event service.
struct Services<T: Sample> {
    full: String,
    pubsub: PubSubFactory<ipc::Service, T, ()>,
    event: EventFactory,
}
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::services::ServiceSpec;
use ipc_types::{monotonic_ns, Sample};

use crate::shutdown;

/// An iceoryx2 operation that failed, with what was being done.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IceoryxError(pub String);

impl fmt::Display for IceoryxError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for IceoryxError {}

pub(crate) fn err<E: fmt::Debug>(what: impl fmt::Display) -> impl FnOnce(E) -> IceoryxError {
    move |e| IceoryxError(format!("{what}: {e:?}"))
}

/// As [`err`], with the message built only on failure: for the per-sample paths, which
/// must not allocate.
fn lazy_err<E: fmt::Debug>(what: impl FnOnce() -> String) -> impl FnOnce(E) -> IceoryxError {
    move |e| IceoryxError(format!("{}: {e:?}", what()))
}

/// The iceoryx2 configuration of a graph: the global one with a file prefix derived from
/// the graph prefix, so every shared-memory segment and file of a graph carries its name
/// (`iox2_PREFIX_...`) and graphs never see each other's resources. The site of a graph
/// split over two sites ([`ipc_types::services::SITE_ENV`], see [`site_config`]) is part
/// of the domain.
pub fn iceoryx_config(prefix: &str) -> Result<Config, IceoryxError> {
    let site = std::env::var(ipc_types::services::SITE_ENV).unwrap_or_default();
    site_config(prefix, &site)
}

/// As [`iceoryx_config`], for the site `site` of the graph (empty: a graph on one site).
/// The two sites of one graph use the same service names in two domains
/// (`iox2_PREFIX.SITE_...`), which `teleimp link` joins; on two hosts the domains are
/// apart anyway, on one host the site keeps them apart.
pub fn site_config(prefix: &str, site: &str) -> Result<Config, IceoryxError> {
    let name = |e: ipc_types::services::NameError| IceoryxError(e.to_string());
    ipc_types::services::validate_prefix(prefix).map_err(name)?;
    ipc_types::services::validate_site(site).map_err(name)?;
    // iceoryx2 warns that no config file was loaded; the defaults are what we want.
    // IOX2_LOG_LEVEL still overrides.
    set_log_level_from_env_or(LogLevel::Error);
    let mut config = Config::global_config().clone();
    let file_prefix = match (prefix.is_empty(), site.is_empty()) {
        (true, true) => "iox2_".to_string(),
        (false, true) => format!("iox2_{prefix}_"),
        (_, false) => format!("iox2_{prefix}.{site}_"),
    };
    config.global.prefix = FileName::new(file_prefix.as_bytes())
        .map_err(err(format!("invalid iceoryx2 file prefix '{file_prefix}'")))?;
    Ok(config)
}

/// Removes the resources of nodes whose process died. Returns (the name and pid of each
/// node removed (pid 0 if unknown), how many could not be removed).
pub fn cleanup_dead_nodes(config: &Config) -> Result<(Vec<(String, u64)>, u64), IceoryxError> {
    let (mut removed, mut failed) = (Vec::new(), 0);
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let id = *view.id();
            let (name, pid) = node_name_pid(&id, view.details().as_ref());
            match view.blocking_remove_stale_resources(Duration::from_millis(500)) {
                Ok(()) => removed.push((name, pid)),
                Err(e) => {
                    eprintln!("cannot remove the resources of dead node {id:?}: {e:?}");
                    failed += 1;
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(err("cannot list the iceoryx2 nodes"))?;
    Ok((removed, failed))
}

/// The nodes of a domain whose process is alive: (name, pid) of each (pid 0 if unknown).
pub fn alive_nodes(config: &Config) -> Result<Vec<(String, u64)>, IceoryxError> {
    let mut alive = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Alive(view) = state {
            alive.push(node_name_pid(view.id(), view.details().as_ref()));
        }
        CallbackProgression::Continue
    })
    .map_err(err("cannot list the iceoryx2 nodes"))?;
    Ok(alive)
}

fn node_name_pid(id: &UniqueNodeId, details: Option<&NodeDetails>) -> (String, u64) {
    let name = details
        .map(|d| d.name().to_string())
        .unwrap_or_else(|| format!("{id:?}"));
    let pid = id
        .pid::<ipc::Service>()
        .map(|p| p.value() as u64)
        .unwrap_or(0);
    (name, pid)
}

/// What [`release_domain`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Released {
    /// Dead nodes whose resources were removed, and those that could not be.
    pub dead_removed: usize,
    pub dead_failed: u64,
    /// Nodes still alive (the domain is then kept).
    pub alive: usize,
    /// Whether a management segment was there and was removed.
    pub segment_removed: bool,
}

impl Released {
    /// True when a dead run left something: a dead node, or the management segment with no
    /// node alive. A node that is alive (a recorder, `teleimp status` polling the graph) is
    /// not a leftover.
    pub fn found_leftovers(&self) -> bool {
        self.dead_removed > 0 || self.dead_failed > 0 || self.segment_removed
    }
}

impl fmt::Display for Released {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} dead nodes cleaned up ({} failed)",
            self.dead_removed, self.dead_failed
        )?;
        match (self.alive, self.segment_removed) {
            (0, true) => write!(f, ", domain released"),
            (0, false) => write!(f, ", no domain left"),
            (n, _) => write!(f, ", {n} nodes still alive: domain kept"),
        }
    }
}

/// Releases a graph's iceoryx2 domain once its last node is gone: removes the resources of
/// dead nodes and, if no node is alive any more, the domain's persistent management segment
/// (iceoryx2 keeps it for the lifetime of the machine otherwise, world-accessible).
pub fn release_domain(config: &Config) -> Result<Released, IceoryxError> {
    let (removed, dead_failed) = cleanup_dead_nodes(config)?;
    let alive = alive_nodes(config)?.len();
    let mut segment_removed = false;
    if alive == 0 {
        // SAFETY: no node of this domain is alive (just listed), so no process uses the
        // management segment.
        segment_removed =
            unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(config) }
                .map_err(err("cannot remove the management segment"))?;
    }
    Ok(Released {
        dead_removed: removed.len(),
        dead_failed,
        alive,
        segment_removed,
    })
}

/// One process's handle on the graph: its iceoryx2 node under the graph prefix, and the
/// publishers made from it, which [`Context::maintain`] keeps connected (a node's loop
/// calls it on every pass).
pub struct Context {
    pub node: Node<ipc::Service>,
    pub prefix: String,
    pub name: String,
    publishers: RefCell<Vec<Weak<dyn Maintained>>>,
}

/// A port that looks for new peers now and then.
trait Maintained {
    fn maintain(&self) -> Result<(), IceoryxError>;
}

impl Context {
    /// Creates the node `name` in the graph `prefix`, and installs the SIGINT/SIGTERM
    /// handler (iceoryx2's own signal handling is disabled: [`shutdown`] owns the signals).
    pub fn new(name: &str, prefix: &str) -> Result<Self, IceoryxError> {
        shutdown::install()
            .map_err(|e| IceoryxError(format!("cannot install the SIGINT/SIGTERM handler: {e}")))?;
        Self::without_signal_handler(name, prefix)
    }

    /// As [`Context::new`], but leaves SIGINT/SIGTERM alone (for tests and embedders that
    /// own the process's signals).
    pub fn without_signal_handler(name: &str, prefix: &str) -> Result<Self, IceoryxError> {
        Self::in_domain(name, prefix, &iceoryx_config(prefix)?)
    }

    /// As [`Context::without_signal_handler`], in the domain `config` (e.g. one site's,
    /// [`site_config`]).
    pub fn in_domain(name: &str, prefix: &str, config: &Config) -> Result<Self, IceoryxError> {
        let node_name = NodeName::new(name).map_err(err(format!("invalid node name '{name}'")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(err(format!("cannot create the iceoryx2 node '{name}'")))?;
        Ok(Self {
            node,
            prefix: prefix.to_string(),
            name: name.to_string(),
            publishers: RefCell::new(Vec::new()),
        })
    }

    /// A WaitSet that leaves the signals to [`shutdown`].
    pub fn waitset(&self) -> Result<WaitSet<ipc::Service>, IceoryxError> {
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(err("cannot create a WaitSet"))
    }

    /// The event service `name` (printed as `full`) with room for these ports.
    pub(crate) fn event_service(
        &self,
        name: &ServiceName,
        full: &str,
        notifiers: usize,
        listeners: usize,
        nodes: usize,
    ) -> Result<EventFactory, IceoryxError> {
        self.node
            .service_builder(name)
            .event()
            .max_notifiers(notifiers)
            .max_listeners(listeners)
            .max_nodes(nodes)
            .open_or_create()
            .map_err(err(format!("cannot open the event service '{full}'")))
    }

    fn service_name(&self, spec: &ServiceSpec) -> Result<(String, ServiceName), IceoryxError> {
        let full = ipc_types::services::full_name(&self.prefix, spec);
        let name =
            ServiceName::new(&full).map_err(err(format!("invalid service name '{full}'")))?;
        Ok((full, name))
    }

    fn pubsub<T: Sample>(&self, spec: &ServiceSpec) -> Result<Services<T>, IceoryxError> {
        let (full, name) = self.service_name(spec)?;
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(spec.history)
            .subscriber_max_buffer_size(spec.buffer)
            .max_publishers(spec.max_publishers)
            .max_subscribers(spec.max_subscribers)
            .max_nodes(spec.max_nodes)
            .open_or_create()
            .map_err(err(format!("cannot open the service '{full}'")))?;
        let event = self.event_service(
            &name,
            &full,
            spec.max_publishers,
            spec.max_subscribers,
            spec.max_nodes,
        )?;
        Ok(Services {
            full,
            pubsub,
            event,
        })
    }

    pub fn publisher<T: Sample>(&self, spec: &ServiceSpec) -> Result<Publisher<T>, IceoryxError> {
        let Services {
            full,
            pubsub,
            event,
        } = self.pubsub::<T>(spec)?;
        let publisher = pubsub
            .publisher_builder()
            .create()
            .map_err(err(format!("cannot create a publisher on '{full}'")))?;
        let notifier = notifier(&event, &full)?;
        let port = Rc::new(PublisherPort {
            publisher,
            notifier,
            name: full,
            seq: Cell::new(0),
            last_update_ns: Cell::new(monotonic_ns()),
        });
        let weak: Weak<PublisherPort<T>> = Rc::downgrade(&port);
        self.publishers.borrow_mut().push(weak);
        Ok(Publisher { port })
    }

    /// Looks for new subscribers of every publisher of this context still alive, each at
    /// most every [`UPDATE_CONNECTIONS_NS`]: the loop of a node does it after every pass,
    /// outside the time-critical part.
    pub fn maintain(&self) -> Result<(), IceoryxError> {
        let mut publishers = self.publishers.borrow_mut();
        publishers.retain(|p| p.strong_count() > 0);
        for p in publishers.iter().filter_map(Weak::upgrade) {
            p.maintain()?;
        }
        Ok(())
    }

    /// A subscriber that can wake a WaitSet: the publishers notify its listener on every
    /// send. For the input that paces the process.
    pub fn subscriber<T: Sample>(&self, spec: &ServiceSpec) -> Result<Subscriber<T>, IceoryxError> {
        let (polled, event) = self.polled_parts::<T>(spec)?;
        let listener = listener(&event, &polled.name)?;
        Ok(Subscriber { polled, listener })
    }

    /// A subscriber without a listener, read as the latest sample when the process runs
    /// anyway: publishers do not notify it (no wake-up, no syscall on their side).
    pub fn polled<T: Sample>(&self, spec: &ServiceSpec) -> Result<Polled<T>, IceoryxError> {
        Ok(self.polled_parts::<T>(spec)?.0)
    }

    /// A subscription to `spec` that wakes the node (`woken`) or is only read.
    pub fn input<T: Sample>(
        &self,
        spec: &ServiceSpec,
        woken: bool,
    ) -> Result<Input<T>, IceoryxError> {
        Ok(if woken {
            Input::Woken(Box::new(self.subscriber(spec)?))
        } else {
            Input::Polled(self.polled(spec)?)
        })
    }

    fn polled_parts<T: Sample>(
        &self,
        spec: &ServiceSpec,
    ) -> Result<(Polled<T>, EventFactory), IceoryxError> {
        let Services {
            full,
            pubsub,
            event,
        } = self.pubsub::<T>(spec)?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(spec.buffer)
            .create()
            .map_err(err(format!("cannot create a subscriber on '{full}'")))?;
        Ok((
            Polled {
                subscriber,
                service: pubsub,
                name: full,
            },
            event,
        ))
    }
}

/// Publishes samples of `T` and wakes the subscribers. Numbers the samples: `header.seq`
/// is set here, +1 per sample. Its context keeps it connected to new subscribers
/// ([`Context::maintain`]).
pub struct Publisher<T: Sample> {
    port: Rc<PublisherPort<T>>,
}

struct PublisherPort<T: Sample> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    name: String,
    seq: Cell<u64>,
    last_update_ns: Cell<u64>,
}

/// How often a publisher looks for new subscribers by itself (upstream issue #1641: a
/// restarted subscriber is otherwise not always seen).
const UPDATE_CONNECTIONS_NS: u64 = 100_000_000;

impl<T: Sample> Publisher<T> {
    pub fn name(&self) -> &str {
        &self.port.name
    }

    /// Number of samples sent so far (the next sample's seq).
    pub fn sent(&self) -> u64 {
        self.port.seq.get()
    }

    /// Continues the numbering at `seq` (a replacement instance continuing a stream).
    pub fn set_next_seq(&self, seq: u64) {
        self.port.seq.set(seq);
    }

    /// Sends `value` as seq `seq` (a stream numbered by its input, such as a hot-swap
    /// instance's), as [`Publisher::send`] does.
    pub fn send_as(&self, seq: u64, value: T) -> Result<(), IceoryxError> {
        self.set_next_seq(seq);
        self.send(value)
    }

    /// Sends `value` with the next sequence number and notifies the listeners; looks for
    /// new subscribers now and then (see [`Publisher::maintain`]).
    pub fn send(&self, value: T) -> Result<(), IceoryxError> {
        self.publish(value)?;
        self.maintain()
    }

    /// Sends `value` with the next sequence number and notifies the listeners, and nothing
    /// else: no connection maintenance, for a loop's time-critical part, which calls
    /// [`Publisher::maintain`] when its cycle has time (a node's `after`).
    pub fn publish(&self, value: T) -> Result<(), IceoryxError> {
        self.publish_quiet(value)?;
        self.notify()
    }

    /// As [`Publisher::publish`] without notifying: nobody is woken, for streams that
    /// readers poll (traces) and for a frame of samples followed by one
    /// [`Publisher::notify`].
    pub fn publish_quiet(&self, mut value: T) -> Result<(), IceoryxError> {
        value.header_mut().seq = self.port.seq.get();
        let sample = self.port.publisher.loan_uninit().map_err(lazy_err(|| {
            format!("cannot loan a sample on '{}'", self.port.name)
        }))?;
        sample
            .write_payload(value)
            .send()
            .map_err(lazy_err(|| format!("cannot send on '{}'", self.port.name)))?;
        self.port.seq.set(self.port.seq.get() + 1);
        Ok(())
    }

    /// Wakes the listeners once, e.g. after a frame of samples sent with
    /// [`Publisher::publish_quiet`].
    pub fn notify(&self) -> Result<(), IceoryxError> {
        self.port
            .notifier
            .notify()
            .map(|_| ())
            .map_err(lazy_err(|| {
                format!("cannot notify on '{}'", self.port.name)
            }))
    }

    /// Looks for new subscribers now: before a rare sample (a request) that must reach a
    /// subscriber which may have appeared since the last look.
    pub fn connect_now(&self) -> Result<(), IceoryxError> {
        self.port.last_update_ns.set(monotonic_ns());
        self.port
            .publisher
            .update_connections()
            .map_err(lazy_err(|| {
                format!("cannot update connections on '{}'", self.port.name)
            }))
    }

    /// Looks for new subscribers if [`UPDATE_CONNECTIONS_NS`] passed since the last look
    /// (what [`Context::maintain`] does for every publisher).
    pub fn maintain(&self) -> Result<(), IceoryxError> {
        self.port.maintain()
    }
}

impl<T: Sample> Maintained for PublisherPort<T> {
    fn maintain(&self) -> Result<(), IceoryxError> {
        let now = monotonic_ns();
        if now.saturating_sub(self.last_update_ns.get()) > UPDATE_CONNECTIONS_NS {
            self.last_update_ns.set(now);
            self.publisher.update_connections().map_err(lazy_err(|| {
                format!("cannot update connections on '{}'", self.name)
            }))?;
        }
        Ok(())
    }
}

/// Receives samples of `T` without being woken: see [`Context::polled`].
pub struct Polled<T: Sample> {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    service: PubSubFactory<ipc::Service, T, ()>,
    name: String,
}

impl<T: Sample> fmt::Debug for Polled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Polled({})", self.name)
    }
}

impl<T: Sample> Polled<T> {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Calls `f` with every pending sample, oldest first; returns how many there were.
    pub fn receive_all(&self, mut f: impl FnMut(&T)) -> Result<usize, IceoryxError> {
        self.receive_all_from(|_, s| f(s))
    }

    /// As [`Polled::receive_all`] with an `f` that can fail: stops at its first error (the
    /// samples after it stay pending) and returns it.
    pub fn try_receive_all<E: From<IceoryxError>>(
        &self,
        mut f: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<usize, E> {
        let mut n = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(lazy_err(|| format!("cannot receive on '{}'", self.name)))?
        {
            f(sample.payload())?;
            n += 1;
        }
        Ok(n)
    }

    /// As [`Polled::receive_all`], with the id of the publisher that sent each sample
    /// (several publishers may share a service, each numbering its own samples).
    pub fn receive_all_from(&self, mut f: impl FnMut(u128, &T)) -> Result<usize, IceoryxError> {
        let mut n = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(lazy_err(|| format!("cannot receive on '{}'", self.name)))?
        {
            f(sample.header().publisher_id().value(), sample.payload());
            n += 1;
        }
        Ok(n)
    }

    /// The newest pending sample (greatest origin_ns, the last received of equals),
    /// dropping the others.
    ///
    /// Newest by origin, not by arrival: with several publishers on a service (a hot-swap,
    /// or a restarted publisher whose predecessor's samples are still queued) iceoryx2
    /// drains one publisher's queue after the other, not in time order.
    pub fn latest(&self) -> Result<Option<T>, IceoryxError> {
        let mut last: Option<T> = None;
        self.receive_all(|s| {
            if last.is_none_or(|l| s.header().origin_ns >= l.header().origin_ns) {
                last = Some(*s);
            }
        })?;
        Ok(last)
    }

    /// Number of publishers currently connected to the service.
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

/// Receives samples of `T`; attach it to a WaitSet to be woken by each send.
pub struct Subscriber<T: Sample> {
    polled: Polled<T>,
    listener: Listener<ipc::Service>,
}

impl<T: Sample> fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Subscriber({})", self.polled.name)
    }
}

impl<T: Sample> FileDescriptorBased for Subscriber<T> {
    fn file_descriptor(&self) -> &FileDescriptor {
        self.listener.file_descriptor()
    }
}

impl<T: Sample> SynchronousMultiplexing for Subscriber<T> {}

impl<T: Sample> Subscriber<T> {
    pub fn name(&self) -> &str {
        &self.polled.name
    }

    /// Consumes pending wake-ups, so a WaitSet does not fire again for samples that were
    /// already read. Every receive path calls it first.
    fn drain_events(&self) -> Result<(), IceoryxError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(lazy_err(|| {
                format!("cannot read events of '{}'", self.polled.name)
            }))
    }

    /// Consumes wake-ups until a look finds none. For a listener whose notifiers run
    /// while it drains (another thread, e.g. the link's): iceoryx2 0.10's listener can
    /// consume a concurrent notifier's wake-up byte while that notifier marks the event
    /// "notified", after which later notifiers write no byte and the descriptor stays
    /// unreadable until the next look. The racing notifier's event is always among those
    /// the look drains, so looking again until one drains nothing ends in a consistent
    /// state. (The 1 kHz loop's listeners have one notifier a tick and drain once.)
    pub fn settle_events(&self) -> Result<(), IceoryxError> {
        while self.listener.try_wait(|_| {}).map_err(lazy_err(|| {
            format!("cannot read events of '{}'", self.polled.name)
        }))? > 0
        {}
        Ok(())
    }

    /// Calls `f` with every pending sample, oldest first; returns how many there were.
    pub fn receive_all(&self, f: impl FnMut(&T)) -> Result<usize, IceoryxError> {
        self.drain_events()?;
        self.polled.receive_all(f)
    }

    /// As [`Polled::try_receive_all`].
    pub fn try_receive_all<E: From<IceoryxError>>(
        &self,
        f: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<usize, E> {
        self.drain_events()?;
        self.polled.try_receive_all(f)
    }

    /// As [`Subscriber::receive_all`], with the id of each sample's publisher.
    pub fn receive_all_from(&self, f: impl FnMut(u128, &T)) -> Result<usize, IceoryxError> {
        self.drain_events()?;
        self.polled.receive_all_from(f)
    }

    /// The newest pending sample, as [`Polled::latest`].
    pub fn latest(&self) -> Result<Option<T>, IceoryxError> {
        self.drain_events()?;
        self.polled.latest()
    }

    /// The listener's file descriptor, readable when a sample was announced: for
    /// `wait_any_readable` with sub-millisecond deadlines.
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        // SAFETY: only the number is read; the descriptor stays owned by the listener.
        unsafe { self.listener.file_descriptor().native_handle() }
    }

    /// Number of publishers currently connected to the service.
    pub fn publisher_count(&self) -> usize {
        self.polled.publisher_count()
    }
}

/// A subscription a node is either woken by ([`Subscriber`]) or only reads as the latest
/// sample when it runs for another reason ([`Polled`]); which one is chosen at start (e.g.
/// by the node's configuration), the reads are the same.
pub enum Input<T: Sample> {
    Woken(Box<Subscriber<T>>),
    Polled(Polled<T>),
}

impl<T: Sample> Input<T> {
    /// The newest pending sample, as [`Polled::latest`].
    pub fn latest(&self) -> Result<Option<T>, IceoryxError> {
        match self {
            Self::Woken(s) => s.latest(),
            Self::Polled(p) => p.latest(),
        }
    }

    /// Number of publishers currently connected to the service.
    pub fn publisher_count(&self) -> usize {
        match self {
            Self::Woken(s) => s.publisher_count(),
            Self::Polled(p) => p.publisher_count(),
        }
    }

    /// The descriptor to wait on ([`crate::wait_any_readable`]), for an input that wakes.
    pub fn raw_fd(&self) -> Option<std::os::fd::RawFd> {
        match self {
            Self::Woken(s) => Some(s.raw_fd()),
            Self::Polled(_) => None,
        }
    }
}

/// The newest sample of each of `N` inputs, kept between reads: what a node combines from
/// several publishers (the bridge's two solver targets), read at once or waited for.
pub struct Latest<T: Sample, const N: usize> {
    inputs: [Input<T>; N],
    fds: Vec<std::os::fd::RawFd>,
    /// The newest sample seen of each input (None before the first).
    pub newest: [Option<T>; N],
}

impl<T: Sample, const N: usize> Latest<T, N> {
    pub fn new(inputs: [Input<T>; N]) -> Self {
        Self {
            fds: inputs.iter().filter_map(Input::raw_fd).collect(),
            inputs,
            newest: [None; N],
        }
    }

    /// Reads every input, and while `done(&self.newest)` is false and `deadline_ns` is
    /// ahead, waits for the inputs that wake (with none, returns after the first read) and
    /// reads again. `arrived[i]` gets the time input i's newest sample was read when that
    /// sample is `wanted`. `done` sees the newest samples after every read, the last time
    /// before this returns.
    pub fn gather(
        &mut self,
        deadline_ns: u64,
        wanted: impl Fn(&T) -> bool,
        arrived: &mut [u64; N],
        mut done: impl FnMut(&[Option<T>; N]) -> bool,
    ) -> Result<(), IceoryxError> {
        loop {
            for (i, input) in self.inputs.iter().enumerate() {
                if let Some(new) = input.latest()? {
                    if wanted(&new) {
                        arrived[i] = ipc_types::monotonic_ns();
                    }
                    self.newest[i] = Some(new);
                }
            }
            let now = ipc_types::monotonic_ns();
            if done(&self.newest) || now >= deadline_ns || self.fds.is_empty() {
                return Ok(());
            }
            crate::wait_any_readable(&self.fds, Duration::from_nanos(deadline_ns - now))
                .map_err(|e| IceoryxError(format!("cannot wait for samples: {e}")))?;
        }
    }

    /// Whether each input has a publisher.
    pub fn publishing(&self) -> [bool; N] {
        core::array::from_fn(|i| self.inputs[i].publisher_count() > 0)
    }
}

/// Runs `on_event` for every WaitSet event until it returns Stop or SIGINT/SIGTERM
/// arrives. The WaitSet also wakes every `max_sleep`, so a shutdown request is seen even
/// when nothing happens: a process never blocks forever and never spins.
pub fn run_waitset(
    waitset: &WaitSet<ipc::Service>,
    max_sleep: Duration,
    mut on_event: impl FnMut(WaitSetAttachmentId<ipc::Service>) -> CallbackProgression,
) -> Result<(), IceoryxError> {
    while !shutdown::requested() {
        match waitset
            .wait_and_process_once_with_timeout(&mut on_event, max_sleep)
            .map_err(err("WaitSet failed"))?
        {
            WaitSetRunResult::StopRequest | WaitSetRunResult::TerminationRequest => break,
            WaitSetRunResult::Interrupt | WaitSetRunResult::AllEventsHandled => {}
        }
    }
    Ok(())
}

/// As [`run_waitset`], for a callback that can fail: the first error ends the loop and is
/// returned (after the WaitSet's own errors).
pub fn try_run_waitset(
    waitset: &WaitSet<ipc::Service>,
    max_sleep: Duration,
    mut on_event: impl FnMut(
        WaitSetAttachmentId<ipc::Service>,
    ) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), Box<dyn std::error::Error>> {
    let mut error = None;
    run_waitset(waitset, max_sleep, |id| match on_event(id) {
        Ok(()) => CallbackProgression::Continue,
        Err(e) => {
            error = Some(e);
            CallbackProgression::Stop
        }
    })?;
    error.map_or(Ok(()), Err)
}

#[cfg(test)]
mod tests {
    use super::Released;

    #[test]
    fn a_live_node_alone_is_not_a_leftover() {
        let nothing = Released {
            dead_removed: 0,
            dead_failed: 0,
            alive: 0,
            segment_removed: false,
        };
        assert!(!nothing.found_leftovers());
        assert!(!Released {
            alive: 1,
            ..nothing
        }
        .found_leftovers());
        assert!(Released {
            dead_removed: 2,
            alive: 1,
            ..nothing
        }
        .found_leftovers());
        assert!(Released {
            dead_failed: 1,
            ..nothing
        }
        .found_leftovers());
        assert!(Released {
            segment_removed: true,
            ..nothing
        }
        .found_leftovers());
    }
}
