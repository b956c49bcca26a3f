//! Typed iceoryx2 request-response, paired (like pub/sub) with an event service of the same
//! name: a client's request wakes the server's WaitSet, the server's response wakes the
//! waiting client. Used by the `teleimp` CLI to talk to the running supervisor.

use core::fmt::Debug;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;
use ipc_types::services::ControlSpec;

use crate::ipc::{err, listener, notifier};
use crate::{Context, IceoryxError};

/// What request and response payloads must be: fixed-layout, copyable.
pub trait Message: Debug + ZeroCopySend + Copy + 'static {}
impl<T: Debug + ZeroCopySend + Copy + 'static> Message for T {}

/// A request received by a [`Server`], answered with [`Server::respond`] (now or later).
pub type Request<Req, Resp> = ActiveRequest<ipc::Service, Req, (), Resp, ()>;

/// The port factories and the wake-up ports shared by both ends.
struct Ends<Req: Message, Resp: Message> {
    full: String,
    service: RrFactory<ipc::Service, Req, (), Resp, ()>,
    listener: Listener<ipc::Service>,
    notifier: Notifier<ipc::Service>,
}

impl Context {
    fn request_response<Req: Message, Resp: Message>(
        &self,
        spec: &ControlSpec,
    ) -> Result<Ends<Req, Resp>, IceoryxError> {
        let full = ipc_types::services::prefixed(&self.prefix, spec.name);
        let name =
            ServiceName::new(&full).map_err(err(format!("invalid service name '{full}'")))?;
        let service = self
            .node
            .service_builder(&name)
            .request_response::<Req, Resp>()
            .max_clients(spec.max_clients)
            .max_servers(spec.max_servers)
            .max_nodes(spec.max_nodes)
            .max_active_requests_per_client(1)
            .open_or_create()
            .map_err(err(format!("cannot open the service '{full}'")))?;
        let ports = spec.max_clients + spec.max_servers;
        let event = self.event_service(&name, &full, ports, ports, spec.max_nodes)?;
        Ok(Ends {
            listener: listener(&event, &full)?,
            notifier: notifier(&event, &full)?,
            full,
            service,
        })
    }

    /// The server end of `spec`; attach it to a WaitSet to be woken by requests.
    pub fn server<Req: Message, Resp: Message>(
        &self,
        spec: &ControlSpec,
    ) -> Result<Server<Req, Resp>, IceoryxError> {
        let ends = self.request_response::<Req, Resp>(spec)?;
        let server = ends
            .service
            .server_builder()
            .create()
            .map_err(err(format!("cannot create a server on '{}'", ends.full)))?;
        Ok(Server { ends, server })
    }

    /// The client end of `spec`.
    pub fn client<Req: Message, Resp: Message>(
        &self,
        spec: &ControlSpec,
    ) -> Result<Client<Req, Resp>, IceoryxError> {
        let ends = self.request_response::<Req, Resp>(spec)?;
        let client = ends
            .service
            .client_builder()
            .create()
            .map_err(err(format!("cannot create a client on '{}'", ends.full)))?;
        Ok(Client { ends, client })
    }
}

pub struct Server<Req: Message, Resp: Message> {
    ends: Ends<Req, Resp>,
    server: iceoryx2::port::server::Server<ipc::Service, Req, (), Resp, ()>,
}

impl<Req: Message, Resp: Message> Debug for Server<Req, Resp> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Server({})", self.ends.full)
    }
}

impl<Req: Message, Resp: Message> FileDescriptorBased for Server<Req, Resp> {
    fn file_descriptor(&self) -> &FileDescriptor {
        self.ends.listener.file_descriptor()
    }
}

impl<Req: Message, Resp: Message> SynchronousMultiplexing for Server<Req, Resp> {}

impl<Req: Message, Resp: Message> Server<Req, Resp> {
    /// The next pending request, if any (consumes the wake-ups first).
    pub fn receive(&self) -> Result<Option<Request<Req, Resp>>, IceoryxError> {
        self.ends
            .listener
            .try_wait(|_| {})
            .map_err(err(format!("cannot read events of '{}'", self.ends.full)))?;
        self.server
            .receive()
            .map_err(err(format!("cannot receive on '{}'", self.ends.full)))
    }

    /// Answers `request` and wakes its client.
    pub fn respond(&self, request: Request<Req, Resp>, value: Resp) -> Result<(), IceoryxError> {
        request
            .send_copy(value)
            .map_err(err(format!("cannot respond on '{}'", self.ends.full)))?;
        drop(request);
        self.ends
            .notifier
            .notify()
            .map_err(err(format!("cannot notify on '{}'", self.ends.full)))?;
        Ok(())
    }
}

pub struct Client<Req: Message, Resp: Message> {
    ends: Ends<Req, Resp>,
    client: iceoryx2::port::client::Client<ipc::Service, Req, (), Resp, ()>,
}

impl<Req: Message, Resp: Message> Client<Req, Resp> {
    /// Number of servers on the service (0: nobody would answer).
    pub fn servers(&self) -> usize {
        self.ends.service.dynamic_config().number_of_servers()
    }

    /// Sends `value` and waits up to `timeout` for the answer. Sleeps on the event service
    /// between checks, never spins.
    pub fn request(&self, value: Req, timeout: Duration) -> Result<Resp, IceoryxError> {
        let full = &self.ends.full;
        if self.servers() == 0 {
            return Err(IceoryxError(format!("no server on '{full}'")));
        }
        let pending = self
            .client
            .send_copy(value)
            .map_err(err(format!("cannot send a request on '{full}'")))?;
        self.ends
            .notifier
            .notify()
            .map_err(err(format!("cannot notify on '{full}'")))?;
        let end = Instant::now() + timeout;
        loop {
            if let Some(response) = pending
                .receive()
                .map_err(err(format!("cannot receive a response on '{full}'")))?
            {
                return Ok(*response.payload());
            }
            if !pending.is_connected() {
                // The server answers and then drops the request: between the receive above
                // and this check it may have done both, so look once more for the answer.
                if let Some(response) = pending
                    .receive()
                    .map_err(err(format!("cannot receive a response on '{full}'")))?
                {
                    return Ok(*response.payload());
                }
                return Err(IceoryxError(format!(
                    "the server on '{full}' went away before it answered"
                )));
            }
            let Some(left) = end.checked_duration_since(Instant::now()) else {
                return Err(IceoryxError(format!(
                    "no answer on '{full}' within {:.1} s",
                    timeout.as_secs_f64()
                )));
            };
            // Woken by any response on the service (or a request of another client); the
            // loop checks whether it was ours. At most 100 ms, to notice a vanished server.
            self.ends
                .listener
                .timed_wait(|_| {}, left.min(Duration::from_millis(100)))
                .map_err(err(format!("cannot wait on '{full}'")))?;
        }
    }
}
