//! mocap-acquisition's `natnet` source: an OptiTrack Motive (or any NatNet 3.0-4.x server)
//! in unicast, decoded by teleimp_natnet.
//!
//! One UDP socket sends NAT_CONNECT to the server's command port and receives everything
//! on it: the server info (the bitstream version and clock of the frames), the model
//! definitions (the wrist's rigid body by name) and the frames, which Motive streams to
//! that socket for as long as keep-alives (every 250 ms) come from it. The stream is
//! paced by the server: every frame is published once, as it arrives ([`ClockStart::Device`]
//! in the driver), never resampled.
//!
//! A frame becomes a MocapFrame only if the wrist's body is tracked in it; otherwise it is
//! a dropout, counted and not published (a pose held from an older frame would look like a
//! still operator). Elbow and shoulder are labelled markers (MODEL:MARKER ids, as Motive
//! lists them); an occluded or missing one clears its bit of valid_mask and counts as
//! partial. Every position and the wrist's orientation are mapped from Motive's frame
//! (Y up) to the robot base by the registration (configs/mocap/natnet.toml).
//!
//! origin_ns is the cameras' mid-exposure on this host's clock (teleimp_natnet::ClockMap
//! over the frames' transmit stamps), else the frame's arrival. Frames from another host,
//! malformed datagrams and a server of an unknown bitstream version are refused and
//! counted (the first of each printed); old or repeated frame numbers are dropped
//! (reordered), skipped ones counted as gaps, numbers far behind the newest are a server
//! that started over (a restart, teleimp_natnet::FrameOrder); a server silent for 1 s is
//! asked again.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::Duration;

use clap::Args as ClapArgs;
use ipc_types::{monotonic_ns, MocapFrame};
use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};
use teleimp_config::{Invalid, Validate};
use teleimp_natnet::{
    self as natnet, id, ClockMap, Description, Frame, FrameOrder, Order, ServerInfo, Version,
};
use teleimp_replay::mocap;
use teleimp_runtime::config;

use teleimp_nodes::acquisition::{DevicePaced, SourceStats};
use teleimp_runtime::Context;

const REGISTRATION_TOML: &str = include_str!("../../configs/mocap/natnet.toml");

/// The flags of source `natnet`.
#[derive(ClapArgs, Debug)]
pub struct NatnetArgs {
    /// natnet: the NatNet server (the Motive PC).
    #[arg(long, default_value = "127.0.0.1")]
    pub server: IpAddr,
    /// natnet: the server's command port (Motive: Data Streaming, Command Port).
    #[arg(long, default_value_t = natnet::COMMAND_PORT)]
    pub command_port: u16,
    /// natnet: allow a --server that is not a loopback address (a Motive PC on the network).
    #[arg(long)]
    pub allow_remote: bool,
    /// natnet: the rigid body that is the operator's wrist, by its name in Motive.
    #[arg(long, default_value = "wrist")]
    pub rigid_body: String,
    /// natnet: the labelled marker on the elbow, MODEL:MARKER (e.g. 2:1); none: not sent.
    #[arg(long, value_parser = marker_id)]
    pub elbow_marker: Option<i32>,
    /// natnet: the labelled marker on the shoulder, MODEL:MARKER.
    #[arg(long, value_parser = marker_id)]
    pub shoulder_marker: Option<i32>,
    /// natnet: the registration of Motive's frame to the robot base (TOML, see
    /// configs/mocap/natnet.toml, the default: Y up turned into Z up).
    #[arg(long)]
    pub registration: Option<PathBuf>,
}

impl teleimp_nodes::acquisition::Device for NatnetArgs {
    const NAME: &'static str = "natnet";
    const HELP: &'static str = "OptiTrack Motive (NatNet 3.0-4.x, unicast)";
}

/// A labelled marker id from MODEL:MARKER (each 0..=65535).
fn marker_id(s: &str) -> Result<i32, String> {
    let (m, k) = s
        .split_once(':')
        .ok_or_else(|| format!("'{s}': expected MODEL:MARKER, e.g. 2:1"))?;
    let m: u16 = m
        .trim()
        .parse()
        .map_err(|e| format!("'{s}': model id: {e}"))?;
    let k: u16 = k
        .trim()
        .parse()
        .map_err(|e| format!("'{s}': marker id: {e}"))?;
    Ok(((m as u32) << 16 | k as u32) as i32)
}

#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RegistrationFile {
    registration: Registration,
}

/// Motive's frame -> robot base.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Registration {
    rotation_rpy: [f64; 3],
    translation: [f64; 3],
}

impl Validate for RegistrationFile {
    fn validate(&self) -> Result<(), Invalid> {
        let r = &self.registration;
        if !r
            .rotation_rpy
            .iter()
            .chain(&r.translation)
            .all(|v| v.is_finite())
        {
            return Err(Invalid::new(
                "registration",
                "rotation_rpy and translation must be finite",
            ));
        }
        if r.translation.iter().any(|v| v.abs() > 100.0) {
            return Err(Invalid::new(
                "registration.translation",
                "must be within 100 m",
            ));
        }
        Ok(())
    }
}

/// No datagram from the server for this long: connect again.
const SILENCE_NS: u64 = 1_000_000_000;
const KEEP_ALIVE_NS: u64 = 250_000_000;
/// Window of the clock map's least-delay offset.
const CLOCK_WINDOW_NS: u64 = 2_000_000_000;

/// The NatNet client: the socket, what the server said, the counts.
pub struct Natnet {
    name: String,
    socket: UdpSocket,
    server: SocketAddr,
    rigid_body: String,
    elbow: Option<i32>,
    shoulder: Option<i32>,
    rotation: Rotation3<f64>,
    translation: Vector3<f64>,
    /// From the server info: the frames' version and the clock map.
    version: Option<Version>,
    clock: Option<ClockMap>,
    /// The wrist body's streaming id, once the model definitions named it.
    wrist_id: Option<i32>,
    frame: Frame,
    order: FrameOrder,
    last_heard_ns: u64,
    last_connect_ns: u64,
    last_keep_alive_ns: u64,
    stats: SourceStats,
    rx: Vec<u8>,
    /// First of each refusal printed: foreign, malformed, version, unknown body.
    reported: [bool; 4],
}

impl Natnet {
    /// Checks the flags and the registration before the graph is joined.
    pub fn check(args: &NatnetArgs) -> Result<(), Box<dyn std::error::Error>> {
        if !args.server.is_loopback() && !args.allow_remote {
            return Err(format!(
                "--server {} is not a loopback address (add --allow-remote for a Motive PC on \
                 the network)",
                args.server
            )
            .into());
        }
        if args.rigid_body.is_empty() {
            return Err("--rigid-body: the wrist's rigid body needs a name".into());
        }
        Self::registration(args)?;
        Ok(())
    }

    fn registration(args: &NatnetArgs) -> Result<Registration, Box<dyn std::error::Error>> {
        let file: RegistrationFile = config::load_or_builtin(
            args.registration.as_deref(),
            REGISTRATION_TOML,
            "configs/mocap/natnet.toml",
        )?;
        Ok(file.registration)
    }

    /// Binds the socket and connects to the server.
    pub fn open(args: &NatnetArgs, name: &str) -> Result<Self, Box<dyn std::error::Error>> {
        Self::check(args)?;
        let reg = Self::registration(args)?;
        let server = SocketAddr::new(args.server, args.command_port);
        let local_ip = match (args.server.is_loopback(), args.server) {
            (true, IpAddr::V4(_)) => IpAddr::V4(Ipv4Addr::LOCALHOST),
            (true, IpAddr::V6(_)) => IpAddr::V6(Ipv6Addr::LOCALHOST),
            (false, IpAddr::V4(_)) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            (false, IpAddr::V6(_)) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        let local = SocketAddr::new(local_ip, 0);
        let socket = UdpSocket::bind(local).map_err(|e| format!("cannot bind {local}: {e}"))?;
        teleimp_runtime::udp::enable_rx_timestamps(&socket)?;
        let [r, p, y] = reg.rotation_rpy;
        println!(
            "{name}: NatNet server {server}, wrist body '{}', frames to {}",
            args.rigid_body,
            socket.local_addr()?
        );
        let now = monotonic_ns();
        let n = Self {
            name: name.to_string(),
            socket,
            server,
            rigid_body: args.rigid_body.clone(),
            elbow: args.elbow_marker,
            shoulder: args.shoulder_marker,
            rotation: Rotation3::from_euler_angles(r, p, y),
            translation: Vector3::from(reg.translation),
            version: None,
            clock: None,
            wrist_id: None,
            frame: Frame::default(),
            // One second of frames at the stream's rate: further back is a new stream.
            order: FrameOrder::new(200),
            last_heard_ns: now,
            last_connect_ns: now,
            last_keep_alive_ns: now,
            stats: SourceStats::default(),
            rx: vec![0u8; natnet::MAX_PACKET + 4],
            reported: [false; 4],
        };
        n.send(&natnet::connect("teleimp", Version::V4_1), "connect");
        Ok(n)
    }

    fn send(&self, bytes: &[u8], what: &str) {
        match self.socket.send_to(bytes, self.server) {
            Ok(_) => {}
            // Nobody listening yet: the silence watchdog connects again.
            Err(e) if teleimp_runtime::is_transient(&e) => {}
            Err(e) => eprintln!("{}: cannot send {what} to {}: {e}", self.name, self.server),
        }
    }

    fn refuse(&mut self, kind: usize, text: impl FnOnce() -> String) {
        self.stats.bad += 1;
        if !std::mem::replace(&mut self.reported[kind], true) {
            eprintln!(
                "{}: {} (further ones are counted, not shown)",
                self.name,
                text()
            );
        }
    }

    /// Waits at most `max` for datagrams, handles every one that came, and appends the
    /// frames to publish.
    pub fn receive(
        &mut self,
        max: Duration,
        out: &mut Vec<(MocapFrame, Option<u64>)>,
    ) -> std::io::Result<()> {
        let now = monotonic_ns();
        let next_keep_alive = self.last_keep_alive_ns + KEEP_ALIVE_NS;
        let wait = Duration::from_nanos(next_keep_alive.saturating_sub(now)).min(max);
        self.socket
            .set_read_timeout(Some(wait.max(Duration::from_micros(100))))?;
        let mut rx = std::mem::take(&mut self.rx);
        let result = self.read(&mut rx, out);
        self.rx = rx;
        self.housekeeping(monotonic_ns());
        result
    }

    /// One blocking read (until the socket's timeout), then whatever else is waiting.
    fn read(
        &mut self,
        rx: &mut [u8],
        out: &mut Vec<(MocapFrame, Option<u64>)>,
    ) -> std::io::Result<()> {
        match teleimp_runtime::udp::recv_stamped(&self.socket, rx, false) {
            Ok(r) => self.handle(&rx[..r.len], r.from, r.kernel_ns, out),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) || teleimp_runtime::is_transient(&e) =>
            {
                return Ok(())
            }
            Err(e) => return Err(e),
        }
        while let Some(r) = teleimp_runtime::udp::next_pending(&self.socket, rx)? {
            self.handle(&rx[..r.len], r.from, r.kernel_ns, out);
        }
        Ok(())
    }

    /// Keep-alives while connected; a new connection after a silence.
    fn housekeeping(&mut self, now: u64) {
        if now.saturating_sub(self.last_heard_ns.max(self.last_connect_ns)) >= SILENCE_NS {
            if self.version.is_some() {
                println!(
                    "{}: nothing from {} for {} ms: connecting again",
                    self.name,
                    self.server,
                    SILENCE_NS / 1_000_000
                );
            }
            self.version = None;
            self.order.reset();
            self.send(&natnet::connect("teleimp", Version::V4_1), "connect");
            self.last_connect_ns = now;
            self.stats.restarts += 1;
        }
        if self.version.is_some() && now >= self.last_keep_alive_ns + KEEP_ALIVE_NS {
            self.send(&natnet::keep_alive(), "keep-alive");
            self.last_keep_alive_ns = now;
        }
    }

    fn handle(
        &mut self,
        datagram: &[u8],
        from: SocketAddr,
        arrival_ns: u64,
        out: &mut Vec<(MocapFrame, Option<u64>)>,
    ) {
        if from.ip() != self.server.ip() {
            return self.refuse(0, || {
                format!("refused a datagram from {from}: not the server")
            });
        }
        let (message, payload) = match natnet::split(datagram) {
            Ok(m) => m,
            Err(e) => {
                let n = datagram.len();
                return self.refuse(1, || format!("refused a {n}-byte datagram: {e}"));
            }
        };
        self.last_heard_ns = arrival_ns;
        match message {
            id::SERVER_INFO => self.server_info(payload),
            id::MODEL_DEF => self.model_def(payload),
            id::FRAME_OF_DATA => self.frame(payload, arrival_ns, out),
            _ => {}
        }
    }

    fn server_info(&mut self, payload: &[u8]) {
        let info = match ServerInfo::decode(payload) {
            Ok(i) => i,
            Err(e) => return self.refuse(1, || format!("refused the server info: {e}")),
        };
        match info.version() {
            Ok(v) => {
                if self.version != Some(v) {
                    let [a, b, c, d] = info.app_version;
                    println!(
                        "{}: {} {a}.{b}.{c}.{d} streams NatNet {v}{}",
                        self.name,
                        info.app_name,
                        info.clock_hz
                            .map(|hz| format!(", clock {hz} Hz"))
                            .unwrap_or_default()
                    );
                }
                self.version = Some(v);
                self.clock = info.clock_hz.map(|hz| ClockMap::new(hz, CLOCK_WINDOW_NS));
                self.send(
                    &natnet::request_model_def(),
                    "the model definitions request",
                );
            }
            Err(e) => {
                self.version = None;
                let server = self.server;
                self.refuse(2, || format!("{} at {server}: {e}", info.app_name));
            }
        }
    }

    fn model_def(&mut self, payload: &[u8]) {
        let Some(version) = self.version else { return };
        let descriptions = match natnet::decode_model_def(payload, version) {
            Ok(d) => d,
            Err(e) => return self.refuse(1, || format!("refused the model definitions: {e}")),
        };
        let bodies: Vec<(&str, i32)> = descriptions
            .iter()
            .filter_map(|d| match d {
                Description::RigidBody { name, id, .. } => Some((name.as_str(), *id)),
                _ => None,
            })
            .collect();
        let found = bodies
            .iter()
            .find(|(n, _)| *n == self.rigid_body)
            .map(|b| b.1);
        if found.is_none() && !std::mem::replace(&mut self.reported[3], true) {
            let names: Vec<&str> = bodies.iter().map(|b| b.0).collect();
            eprintln!(
                "{}: the server has no rigid body '{}' (it has: {}); nothing is published until \
                 it does",
                self.name,
                self.rigid_body,
                if names.is_empty() {
                    "none".into()
                } else {
                    names.join(", ")
                }
            );
        }
        if let (Some(id), false) = (found, self.wrist_id == found) {
            println!(
                "{}: rigid body '{}' is streaming id {id}",
                self.name, self.rigid_body
            );
        }
        self.wrist_id = found;
    }

    fn frame(&mut self, payload: &[u8], arrival_ns: u64, out: &mut Vec<(MocapFrame, Option<u64>)>) {
        let Some(version) = self.version else { return };
        if let Err(e) = self.frame.decode_into(payload, version) {
            return self.refuse(1, || format!("refused a frame: {e}"));
        }
        let f = &self.frame;
        self.stats.records += 1;
        match self.order.accept(f.frame_number) {
            Order::Next { missing } => self.stats.gaps += missing,
            Order::Old => {
                self.stats.reordered += 1;
                return;
            }
            Order::Restarted => {
                self.stats.restarts += 1;
                println!(
                    "{}: frame numbers started over at {}: a new stream",
                    self.name, f.frame_number
                );
            }
        }
        if f.params & natnet::MODELS_CHANGED != 0 {
            self.send(
                &natnet::request_model_def(),
                "the model definitions request",
            );
        }
        let origin = self.clock.as_mut().and_then(|c| {
            if f.transmit == 0 {
                return None;
            }
            c.observe(f.transmit, arrival_ns);
            let taken = if f.mid_exposure != 0 {
                f.mid_exposure
            } else {
                f.transmit
            };
            c.to_local(taken).map(|t| t.min(arrival_ns))
        });
        // Before the model definitions named the wrist, no body is the wrist: a dropout.
        let body = self
            .wrist_id
            .and_then(|id| f.rigid_bodies.iter().find(|b| b.id == id));
        let Some(body) = body.filter(|b| b.tracked) else {
            self.stats.dropouts += 1;
            return;
        };
        let marker = |id: Option<i32>| {
            let id = id?;
            let m = f
                .labeled_markers
                .iter()
                .find(|m| m.id == id && !m.occluded)?;
            Some(self.to_base(m.position))
        };
        let (elbow, shoulder) = (marker(self.elbow), marker(self.shoulder));
        if (self.elbow.is_some() && elbow.is_none())
            || (self.shoulder.is_some() && shoulder.is_none())
        {
            self.stats.partial += 1;
        }
        let [qx, qy, qz, qw] = body.orientation.map(f64::from);
        let q = UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz));
        let r = self.rotation * q.to_rotation_matrix();
        let p = self.to_base(body.position);
        let mut pose = [0.0; 16];
        for i in 0..3 {
            for j in 0..3 {
                pose[i * 4 + j] = r[(i, j)];
            }
            pose[i * 4 + 3] = p[i];
        }
        pose[15] = 1.0;
        let frame = mocap::frame_of(Some(pose), elbow, shoulder);
        out.push((frame, Some(origin.unwrap_or(arrival_ns))));
    }

    fn to_base(&self, p: [f32; 3]) -> [f64; 3] {
        let v = self.rotation * Vector3::from(p.map(f64::from)) + self.translation;
        [v.x, v.y, v.z]
    }
}

impl Drop for Natnet {
    fn drop(&mut self) {
        self.send(&natnet::disconnect(), "disconnect");
    }
}

/// The NatNet client as the stream's source: its flags, checked before the process joins
/// the graph, and the client, opened once it has.
pub struct NatnetSource {
    args: NatnetArgs,
    client: Option<Natnet>,
}

impl NatnetSource {
    pub fn new(args: NatnetArgs) -> Result<Self, Box<dyn std::error::Error>> {
        Natnet::check(&args)?;
        Ok(Self { args, client: None })
    }
}

impl DevicePaced for NatnetSource {
    type Sample = MocapFrame;

    fn start(&mut self, ctx: &Context) -> Result<(), Box<dyn std::error::Error>> {
        self.client = Some(Natnet::open(&self.args, &ctx.name)?);
        Ok(())
    }

    fn receive(
        &mut self,
        max: Duration,
        out: &mut Vec<(MocapFrame, Option<u64>)>,
    ) -> Result<(), Box<dyn std::error::Error>> {
        match &mut self.client {
            Some(n) => n.receive(max, out)?,
            None => std::thread::sleep(max),
        }
        Ok(())
    }

    fn stats(&self) -> SourceStats {
        self.client.as_ref().map(|n| n.stats).unwrap_or_default()
    }
}
