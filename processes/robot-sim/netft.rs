//! robot-sim's simulated wrist F/T sensor (teleimp_sim::ft_sensor), served as an ATI Net
//! F/T does, over RDT on UDP (teleimp_netft), from a non-blocking loopback socket.
//!
//! While a client streams, every cycle sends it one record; requests are drained once per
//! cycle, so the RDT side never delays the FRI loop. Only the configured client is served
//! and obeyed: anyone else's datagrams are counted as foreign and ignored. Malformed
//! requests are counted and ignored, with a rate-limited line saying what was wrong.

use std::net::{SocketAddr, UdpSocket};

use ipc_types::monotonic_ns;
use teleimp_netft::{Command, Server};
use teleimp_runtime::log_limit::{held_back, LogLimit};
use teleimp_runtime::node::Error;
use teleimp_runtime::udp::Peer;
use teleimp_sim::ft_sensor::{FtSensor, FtSensorConfig};
use teleimp_sim::RobotSim;

/// Lines a second of one kind (refusals, events).
const LINES_PER_S: u32 = 5;

/// The simulated wrist F/T sensor and its RDT server.
pub struct NetftEndpoint {
    name: String,
    socket: UdpSocket,
    sensor: FtSensor,
    server: Server<SocketAddr>,
    client: Peer,
    pub records: u64,
    /// Datagrams from anyone but the client.
    pub foreign: u64,
    pub requests: u64,
    pub refused: u64,
    unsent: u64,
    refusal_log: LogLimit,
    event_log: LogLimit,
}

impl NetftEndpoint {
    /// The sensor of `cfg` on its port, or None for port 0; says which.
    pub fn open(name: &str, cfg: &FtSensorConfig) -> Result<Option<Self>, Error> {
        if cfg.port == 0 {
            println!("{name}: no Net F/T RDT server (port 0)");
            return Ok(None);
        }
        let addr = SocketAddr::new(cfg.address, cfg.port);
        let socket = UdpSocket::bind(addr).map_err(|e| {
            format!(
                "cannot serve the Net F/T sensor on {addr}: {e} (--netft-port chooses another \
                 port, 0 disables it)"
            )
        })?;
        socket.set_nonblocking(true)?;
        println!(
            "{name}: Net F/T RDT server (simulated wrist sensor) on {} for {}",
            socket.local_addr()?,
            cfg.client
        );
        Ok(Some(Self {
            name: name.to_string(),
            socket,
            sensor: FtSensor::new(*cfg),
            server: Server::new(cfg.scale()?),
            client: cfg.client,
            records: 0,
            foreign: 0,
            requests: 0,
            refused: 0,
            unsent: 0,
            refusal_log: LogLimit::new(LINES_PER_S),
            event_log: LogLimit::new(LINES_PER_S),
        }))
    }

    /// One sample of the sensor, after the simulation step: reads it, handles the requests
    /// that arrived during the cycle, sends the cycle's record to the streaming client.
    /// Never blocks.
    pub fn cycle(&mut self, sim: &RobotSim) {
        let name = &self.name;
        let reading = self.sensor.read(&sim.flange(), &sim.report().f_ext);
        let mut rx = [0u8; 2048];
        loop {
            let (n, from) = match self.socket.recv_from(&mut rx) {
                Ok(r) => r,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                // An ICMP error left by a client that went away, or a signal.
                Err(e) if teleimp_runtime::is_transient(&e) => continue,
                Err(e) => {
                    if let Some(n) = self.refusal_log.allow(monotonic_ns()) {
                        eprintln!("{name}: Net F/T: cannot receive: {e}{}", held_back(n));
                    }
                    break;
                }
            };
            if !self.client.accepts(from) {
                self.foreign += 1;
                if let Some(held) = self.refusal_log.allow(monotonic_ns()) {
                    eprintln!(
                        "{name}: Net F/T: ignored a datagram from {from}, not the client {}{}",
                        self.client,
                        held_back(held)
                    );
                }
                continue;
            }
            let before = self.server.client();
            match self.server.on_datagram(from, &rx[..n], &reading) {
                Ok(request) => {
                    self.requests += 1;
                    let line = match request.command {
                        Command::StartRealTime | Command::StartBuffered if before != Some(from) => {
                            Some(format!("streaming to {from}"))
                        }
                        Command::Stop if before.is_some() => {
                            Some(format!("stopped streaming (asked by {from})"))
                        }
                        Command::SetSoftwareBias => Some(format!("software bias set by {from}")),
                        _ => None,
                    };
                    if let Some(line) = line {
                        if let Some(n) = self.event_log.allow(monotonic_ns()) {
                            println!("{name}: Net F/T: {line}{}", held_back(n));
                        }
                    }
                }
                Err(e) => {
                    self.refused += 1;
                    if let Some(held) = self.refusal_log.allow(monotonic_ns()) {
                        eprintln!(
                            "{name}: Net F/T: ignored a {n}-byte datagram from {from}: {e}{}",
                            held_back(held)
                        );
                    }
                }
            }
        }
        if let Some((to, record)) = self.server.sample(&reading) {
            match self.socket.send_to(&record.encode(), to) {
                Ok(_) => self.records += 1,
                Err(e) if teleimp_runtime::is_transient(&e) => self.unsent += 1,
                Err(e) => {
                    self.unsent += 1;
                    if let Some(n) = self.refusal_log.allow(monotonic_ns()) {
                        eprintln!("{name}: Net F/T: cannot send to {to}: {e}{}", held_back(n));
                    }
                }
            }
        }
    }

    /// The exit summary's line about the sensor.
    pub fn summary(&self) -> String {
        format!(
            "{}: Net F/T: {} records sent ({} not sent), {} requests served, {} refused, {} \
             foreign",
            self.name, self.records, self.unsent, self.requests, self.refused, self.foreign
        )
    }
}
