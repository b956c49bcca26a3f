//! ft-acquisition's `netft` source: an ATI Net F/T over RDT on UDP (teleimp_netft), or
//! robot-sim's simulated one on loopback.
//!
//! It asks for high-speed real-time streaming (0x0002, unlimited), sleeps until each
//! period is due (never spinning, one wake-up per period, not one per record), takes the
//! records that arrived meanwhile and publishes their mean. The mean, not the latest
//! record: the sensor streams faster than 200 Hz (1 kHz from robot-sim, up to 7 kHz from a
//! Net F/T), and the mean uses every record, lowers the white noise by sqrt(n) and does not
//! alias it, for half a period of delay (2.5 ms). origin_ns is the arrival time of the
//! newest record in the mean. A period without a new record publishes nothing and is
//! counted (stale); no record for 100 ms (robot-sim restarted, a cable pulled) re-sends the
//! start request; on shutdown the stream is stopped (0x0000). Sequence gaps, reordered and
//! flagged records, malformed datagrams and datagrams from another address are counted
//! (ipc_types::FtCounters), the first of each kind also printed.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};

use clap::Args as ClapArgs;
use ipc_types::monotonic_ns;
use teleimp_netft::{Client, Command, Mean, Refusal, Request, Scale};

use teleimp_nodes::acquisition::SourceStats;

/// The flags of source `netft`.
#[derive(ClapArgs, Debug)]
pub struct NetftArgs {
    /// netft: address of the Net F/T's RDT server (robot-sim serves one on 127.0.0.1:49152).
    #[arg(long, default_value = "127.0.0.1:49152")]
    pub netft_addr: SocketAddr,
    /// netft: allow a --netft-addr that is not a loopback address (a real sensor on the
    /// network).
    #[arg(long)]
    pub allow_remote: bool,
    /// netft: local UDP port to receive the records on (0: any free port; it is printed).
    #[arg(long, default_value_t = 0)]
    pub local_port: u16,
    /// netft: the sensor's counts per N (its calibration; robot-sim's netft.counts_per_force).
    #[arg(long, default_value_t = teleimp_netft::DEFAULT_COUNTS_PER_UNIT)]
    pub counts_per_force: f64,
    /// netft: the sensor's counts per N·m (robot-sim's netft.counts_per_torque).
    #[arg(long, default_value_t = teleimp_netft::DEFAULT_COUNTS_PER_UNIT)]
    pub counts_per_torque: f64,
    /// netft: send "set software bias" (0x0042) at start: later readings are relative to
    /// the load at that moment. Sent once; a restarted sensor forgets it.
    #[arg(long)]
    pub bias: bool,
}

impl teleimp_nodes::acquisition::Device for NetftArgs {
    const NAME: &'static str = "netft";
    const HELP: &'static str = "ATI Net F/T RDT over UDP";
    const DEFAULT: &'static str = "netft";
}

/// No record for this long: ask for the stream again.
const SILENCE_NS: u64 = 100_000_000;

/// The Net F/T client: one UDP socket, the RDT client state, the mean of the period. It
/// stops the stream when dropped (the acquisition ends).
pub struct Netft {
    name: String,
    socket: UdpSocket,
    client: Client<SocketAddr>,
    mean: Mean,
    newest_ns: u64,
    last_record_ns: u64,
    last_start_ns: u64,
    silent: bool,
    records: u64,
    flagged: u64,
    bad: u64,
    restarts: u64,
    /// First refusal of each kind printed: foreign, malformed, duplicate, out of order;
    /// then a flagged status.
    reported: [bool; 5],
}

impl Netft {
    /// Checks the flags (a loopback sensor unless --allow-remote, a valid scale).
    pub fn check(args: &NetftArgs) -> Result<(), Box<dyn std::error::Error>> {
        if !args.netft_addr.ip().is_loopback() && !args.allow_remote {
            return Err(format!(
                "--netft-addr {} is not a loopback address (add --allow-remote for a sensor on \
                 the network)",
                args.netft_addr
            )
            .into());
        }
        Scale::new(args.counts_per_force, args.counts_per_torque)
            .map_err(|e| format!("--counts-per-force / --counts-per-torque: {e}"))?;
        Ok(())
    }

    /// Binds the socket and asks the sensor for its stream (and the bias, if asked).
    pub fn open(args: &NetftArgs, name: &str) -> Result<Self, Box<dyn std::error::Error>> {
        Self::check(args)?;
        let sensor = args.netft_addr;
        let local_ip = match (sensor.ip().is_loopback(), sensor) {
            (true, SocketAddr::V4(_)) => IpAddr::V4(Ipv4Addr::LOCALHOST),
            (true, SocketAddr::V6(_)) => IpAddr::V6(Ipv6Addr::LOCALHOST),
            (false, SocketAddr::V4(_)) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            (false, SocketAddr::V6(_)) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        let local = SocketAddr::new(local_ip, args.local_port);
        let socket = UdpSocket::bind(local).map_err(|e| format!("cannot bind {local}: {e}"))?;
        socket.set_nonblocking(true)?;
        teleimp_runtime::udp::enable_rx_timestamps(&socket)?;
        let scale = Scale::new(args.counts_per_force, args.counts_per_torque)
            .map_err(|e| format!("--counts-per-force / --counts-per-torque: {e}"))?;
        println!(
            "{name}: Net F/T at {sensor} ({} counts/N, {} counts/Nm), records to {}",
            scale.counts_per_force(),
            scale.counts_per_torque(),
            socket.local_addr()?
        );
        let now = monotonic_ns();
        let n = Self {
            name: name.to_string(),
            socket,
            client: Client::new(sensor, scale),
            mean: Mean::default(),
            newest_ns: 0,
            last_record_ns: now,
            last_start_ns: now,
            silent: false,
            records: 0,
            flagged: 0,
            bad: 0,
            restarts: 0,
            reported: [false; 5],
        };
        if args.bias {
            n.send(Command::SetSoftwareBias);
            println!("{name}: software bias requested");
        }
        n.send(Command::StartRealTime);
        Ok(n)
    }

    pub fn send(&self, command: Command) {
        let bytes = Request::new(command).encode();
        match self.socket.send_to(&bytes, self.client.sensor()) {
            Ok(_) => {}
            // Nobody listening yet: the silence watchdog asks again.
            Err(e) if teleimp_runtime::is_transient(&e) => {}
            Err(e) => eprintln!(
                "{}: cannot send '{}' to {}: {e}",
                self.name,
                command.name(),
                self.client.sensor()
            ),
        }
    }

    /// Re-sends the start request after a silence.
    pub fn watchdog(&mut self, now: u64) {
        if now.saturating_sub(self.last_record_ns.max(self.last_start_ns)) < SILENCE_NS {
            return;
        }
        if !self.silent {
            println!(
                "{}: no record from {} for {} ms: asking for the stream again",
                self.name,
                self.client.sensor(),
                SILENCE_NS / 1_000_000
            );
            self.silent = true;
        }
        self.client.restart();
        self.send(Command::StartRealTime);
        self.last_start_ns = now;
        self.restarts += 1;
    }

    /// Takes every datagram waiting on the socket.
    pub fn drain(&mut self) -> std::io::Result<()> {
        let mut rx = [0u8; 2048];
        while let Some(r) = teleimp_runtime::udp::next_pending(&self.socket, &mut rx)? {
            // The record's arrival in the kernel: it waited in the socket until the sample
            // was due.
            let (n, from, now) = (r.len, r.from, r.kernel_ns);
            match self.client.accept(&from, &rx[..n]) {
                Ok(r) => {
                    self.mean.add(&r.ft);
                    self.newest_ns = now;
                    self.last_record_ns = now;
                    self.records += 1;
                    if self.silent {
                        println!("{}: records from {from} again", self.name);
                        self.silent = false;
                    }
                    if r.record.status != 0 {
                        self.flagged += 1;
                        if !std::mem::replace(&mut self.reported[4], true) {
                            println!(
                                "{}: record {} has status 0x{:08x} (such records are used and \
                                 counted)",
                                self.name, r.record.rdt_sequence, r.record.status
                            );
                        }
                    }
                }
                Err(refusal) => {
                    let kind = match refusal {
                        Refusal::Foreign => 0,
                        Refusal::Malformed(_) => 1,
                        Refusal::Duplicate => 2,
                        Refusal::OutOfOrder => 3,
                    };
                    if kind <= 1 {
                        self.bad += 1;
                    }
                    if !std::mem::replace(&mut self.reported[kind], true) {
                        eprintln!(
                            "{}: refused a {n}-byte datagram from {from}: {refusal} (further \
                             ones are counted, not shown)",
                            self.name
                        );
                    }
                }
            }
        }
        Ok(())
    }
}

impl Netft {
    /// Sleeps until the sample is due, then takes the records that arrived meanwhile (the
    /// sensor streams at 1 kHz; waking for each record would cost five wake-ups a sample).
    pub fn wait_until(&mut self, due_ns: u64) -> std::io::Result<()> {
        ipc_types::clock::sleep_until_ns(due_ns);
        self.drain()?;
        self.watchdog(monotonic_ns());
        Ok(())
    }

    /// The mean of the period's records and the arrival of the newest, if any came.
    pub fn take(&mut self) -> Option<([f64; 6], u64)> {
        self.mean.take().map(|ft| (ft, self.newest_ns))
    }

    /// What the client counted: sequence gaps, refused datagrams, records used, reordered
    /// records, flagged records, restarts of the stream.
    pub fn stats(&self) -> SourceStats {
        let s = self.client.stats();
        SourceStats {
            gaps: s.missing,
            bad: self.bad,
            records: self.records,
            reordered: s.duplicates + s.out_of_order,
            flagged: self.flagged,
            restarts: self.restarts,
            ..SourceStats::default()
        }
    }
}

impl Drop for Netft {
    fn drop(&mut self) {
        self.send(Command::Stop);
    }
}
