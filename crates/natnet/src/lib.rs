//! OptiTrack NatNet (Motive's streaming protocol) over UDP, client side, as pure functions:
//! the requests a unicast client sends, and the decoding of what the server answers.
//!
//! What this crate is for:
//! - the client's requests: [`connect`], [`keep_alive`], [`request_model_def`],
//!   [`disconnect`];
//! - splitting a datagram into message id and payload ([`split`]);
//! - decoding [`ServerInfo`] (the NatNet version the stream uses and the server's clock),
//!   the model definitions ([`Description`]: rigid bodies and marker sets by name) and the
//!   frames of data ([`Frame`]: rigid bodies, labelled markers, the timestamps), for
//!   bitstream versions 3.0 to 4.x; skeletons, assets, force plates and devices are
//!   stepped over (by their 4.1 byte counts, or by their layout before 4.1);
//! - mapping the server's high-resolution clock to this host's ([`ClockMap`]);
//! - the order of the frames ([`FrameOrder`]): gaps, repeats, a server that started over.
//!
//! Every problem is a typed [`NatnetError`], never a panic, whatever the bytes; a count
//! cannot make the decoder allocate more than the datagram could hold. Frames decode into
//! a [`Frame`] the caller keeps, so a stream allocates nothing once it runs.
//!
//! What it is not for: no sockets, no clocks, no threads, no multicast, no commands beyond
//! connect / keep-alive / model definitions, no registration of the mocap frame (the
//! caller's). The crate `natnet` (crates.io) covers more of the protocol; this one is the
//! part the graph needs, at the project's MSRV, with the no-panic and no-allocation
//! guarantees above.
//!
//! # The protocol, and where it is described
//!
//! No vendor document describes the wire format in prose; the layouts here follow the
//! NatNet SDK's own depacketization samples (NatNet SDK 4.1 `PacketClient.cpp` and
//! `NatNetTypes.h`, and the SDK's Python `NatNetClient.py`):
//! - every datagram is `{u16 message id, u16 payload bytes}` then the payload, little
//!   endian, packed;
//! - in unicast the client sends NAT_CONNECT from one socket to the server's command port
//!   (1510, [`COMMAND_PORT`]); the server answers NAT_SERVERINFO to that socket and streams
//!   NAT_FRAMEOFDATA to it (from its data port) for as long as keep-alives come from it;
//! - a frame is: frame number; marker sets; "other" markers; rigid bodies (id, position,
//!   orientation qx qy qz qw, mean marker error, params with 0x01 = tracked); skeletons;
//!   assets (4.1+); labelled markers (id = model << 16 | marker, position, size, params
//!   with 0x01 = occluded, residual); force plates; devices; the suffix (timecode, software
//!   timestamp, the camera mid-exposure, data-received and transmit ticks, 4.1's precision
//!   timestamp, frame params, a 0 end tag). From 4.1 each section's count is followed by
//!   the byte count of its entries.
//! - positions are metres in Motive's right-handed, Y-up frame (unless its streaming
//!   settings say otherwise: nothing on the wire tells).

use std::fmt;

/// The server's command port (Motive's default).
pub const COMMAND_PORT: u16 = 1510;
/// The largest datagram the protocol uses (65535 minus the IP, UDP and NatNet headers).
pub const MAX_PACKET: usize = 65503;

/// Message ids.
pub mod id {
    pub const CONNECT: u16 = 0;
    pub const SERVER_INFO: u16 = 1;
    pub const REQUEST: u16 = 2;
    pub const RESPONSE: u16 = 3;
    pub const REQUEST_MODEL_DEF: u16 = 4;
    pub const MODEL_DEF: u16 = 5;
    pub const REQUEST_FRAME_OF_DATA: u16 = 6;
    pub const FRAME_OF_DATA: u16 = 7;
    pub const MESSAGE_STRING: u16 = 8;
    pub const DISCONNECT: u16 = 9;
    pub const KEEP_ALIVE: u16 = 10;
    pub const UNRECOGNIZED_REQUEST: u16 = 100;
}

/// Why bytes from a server were refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NatnetError {
    /// The datagram or payload ends `need` bytes short, reading `what` at byte `at`.
    Truncated {
        what: &'static str,
        at: usize,
        need: usize,
    },
    /// The header says more payload than the datagram has.
    Length { declared: usize, actual: usize },
    /// A bitstream version this decoder does not know the layout of.
    UnsupportedVersion { major: u8, minor: u8 },
    /// A negative count, or more entries than the rest of the payload could hold.
    Count { what: &'static str, count: i64 },
    /// A string without its terminating NUL, or not UTF-8.
    BadString { what: &'static str, at: usize },
    /// A 4.1 section byte count that disagrees with its entries.
    SectionSize {
        what: &'static str,
        declared: i64,
        actual: usize,
    },
    /// The frame's end tag is not 0, or bytes follow it.
    End { at: usize },
    /// A message of another id than the one being decoded.
    UnexpectedMessage { expected: u16, got: u16 },
}

impl fmt::Display for NatnetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated { what, at, need } => {
                write!(f, "cut short: {what} at byte {at} needs {need} more bytes")
            }
            Self::Length { declared, actual } => write!(
                f,
                "the header declares {declared} payload bytes, the datagram has {actual}"
            ),
            Self::UnsupportedVersion { major, minor } => write!(
                f,
                "NatNet {major}.{minor} is not a bitstream version this client decodes \
                 (3.0 to 4.x)"
            ),
            Self::Count { what, count } => write!(f, "impossible count of {what}: {count}"),
            Self::BadString { what, at } => {
                write!(
                    f,
                    "{what} at byte {at} is not a NUL-terminated UTF-8 string"
                )
            }
            Self::SectionSize {
                what,
                declared,
                actual,
            } => write!(
                f,
                "section {what} declares {declared} bytes, its entries take {actual}"
            ),
            Self::End { at } => write!(f, "the frame does not end with its 0 tag at byte {at}"),
            Self::UnexpectedMessage { expected, got } => {
                write!(f, "message {got} where message {expected} was expected")
            }
        }
    }
}

impl std::error::Error for NatnetError {}

type Result<T> = std::result::Result<T, NatnetError>;

/// A bitstream version (major.minor); the layout of frames and descriptions depends on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Version {
    pub major: u8,
    pub minor: u8,
}

impl Version {
    /// The version this client asks for.
    pub const V4_1: Version = Version { major: 4, minor: 1 };

    /// The version, if this decoder knows its layout (3.0 to 4.x).
    pub fn supported(major: u8, minor: u8) -> Result<Self> {
        if major == 3 || major == 4 {
            Ok(Self { major, minor })
        } else {
            Err(NatnetError::UnsupportedVersion { major, minor })
        }
    }

    fn at_least(self, major: u8, minor: u8) -> bool {
        (self.major, self.minor) >= (major, minor)
    }

    /// Each section's count is followed by its entries' byte count (4.1+).
    fn sizes(self) -> bool {
        self.at_least(4, 1)
    }
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

fn packet(message: u16, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(4 + payload.len());
    out.extend_from_slice(&message.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// NAT_CONNECT as the SDK's 4.1 client sends it: the client name in a 256-byte field, two
/// zero versions, no subscription filter, the bitstream version asked for, padding.
pub fn connect(client_name: &str, version: Version) -> Vec<u8> {
    let mut payload = [0u8; 271];
    let name = client_name.as_bytes();
    let n = name.len().min(255);
    payload[..n].copy_from_slice(&name[..n]);
    payload[265] = version.major;
    payload[266] = version.minor;
    packet(id::CONNECT, &payload)
}

/// NAT_KEEPALIVE: keeps a unicast stream coming.
pub fn keep_alive() -> Vec<u8> {
    packet(id::KEEP_ALIVE, &[])
}

/// NAT_DISCONNECT: ends a unicast stream.
pub fn disconnect() -> Vec<u8> {
    packet(id::DISCONNECT, &[])
}

/// NAT_REQUEST_MODELDEF: asks for the data descriptions.
pub fn request_model_def() -> Vec<u8> {
    packet(id::REQUEST_MODEL_DEF, &[])
}

/// The message id and payload of a datagram (bytes after the declared payload, which some
/// clients append, are ignored).
pub fn split(datagram: &[u8]) -> Result<(u16, &[u8])> {
    let mut r = Reader::new(datagram);
    let message = r.u16("message id")?;
    let declared = r.u16("payload size")? as usize;
    let actual = datagram.len() - 4;
    if declared > actual {
        return Err(NatnetError::Length { declared, actual });
    }
    Ok((message, &datagram[4..4 + declared]))
}

/// A little-endian cursor that refuses to read past the end.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, at: 0 }
    }

    fn remaining(&self) -> usize {
        self.bytes.len() - self.at
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8]> {
        if self.remaining() < n {
            return Err(NatnetError::Truncated {
                what,
                at: self.at,
                need: n - self.remaining(),
            });
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    fn u16(&mut self, what: &'static str) -> Result<u16> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    fn i16(&mut self, what: &'static str) -> Result<i16> {
        Ok(i16::from_le_bytes(self.array(what)?))
    }
    fn i32(&mut self, what: &'static str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    fn u32(&mut self, what: &'static str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn f32(&mut self, what: &'static str) -> Result<f32> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    fn vec3(&mut self, what: &'static str) -> Result<[f32; 3]> {
        Ok([self.f32(what)?, self.f32(what)?, self.f32(what)?])
    }

    fn cstr(&mut self, what: &'static str) -> Result<String> {
        let start = self.at;
        let rest = &self.bytes[start..];
        let end = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or(NatnetError::BadString { what, at: start })?;
        let s = std::str::from_utf8(&rest[..end])
            .map_err(|_| NatnetError::BadString { what, at: start })?;
        self.at += end + 1;
        Ok(s.to_string())
    }

    /// A count of entries of at least `min_entry` bytes each: refused if negative or more
    /// than the rest could hold.
    fn count(&mut self, what: &'static str, min_entry: usize) -> Result<usize> {
        let n = self.i32(what)?;
        if n < 0 || (n as usize).saturating_mul(min_entry.max(1)) > self.remaining() {
            return Err(NatnetError::Count {
                what,
                count: n as i64,
            });
        }
        Ok(n as usize)
    }

    /// The 4.1 byte count of a section's entries (None before 4.1).
    fn section_size(&mut self, version: Version, what: &'static str) -> Result<Option<usize>> {
        if !version.sizes() {
            return Ok(None);
        }
        let n = self.i32(what)?;
        if n < 0 || n as usize > self.remaining() {
            return Err(NatnetError::SectionSize {
                what,
                declared: n as i64,
                actual: self.remaining(),
            });
        }
        Ok(Some(n as usize))
    }

    /// Checks a 4.1 section's byte count against where its entries ended.
    fn check_size(&self, what: &'static str, size: Option<usize>, start: usize) -> Result<()> {
        match size {
            Some(declared) if declared != self.at - start => Err(NatnetError::SectionSize {
                what,
                declared: declared as i64,
                actual: self.at - start,
            }),
            _ => Ok(()),
        }
    }
}

/// NAT_SERVERINFO: who serves, in which bitstream version, on which clock.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerInfo {
    pub app_name: String,
    pub app_version: [u8; 4],
    /// The bitstream version of the frames (what the decoder must use).
    pub natnet_version: [u8; 4],
    /// Ticks per second of the server's timestamps (NatNet 3.0+ servers).
    pub clock_hz: Option<u64>,
    pub data_port: Option<u16>,
    pub multicast: Option<bool>,
}

impl ServerInfo {
    pub fn decode(payload: &[u8]) -> Result<Self> {
        let mut r = Reader::new(payload);
        let name = r.take(256, "application name")?;
        let end = name.iter().position(|&b| b == 0).unwrap_or(name.len());
        let app_name = String::from_utf8_lossy(&name[..end]).into_owned();
        let app_version = r.array("application version")?;
        let natnet_version = r.array("NatNet version")?;
        let (clock_hz, data_port, multicast) = if r.remaining() >= 11 {
            let hz = r.u64("clock frequency")?;
            let port = r.u16("data port")?;
            let multicast = r.array::<1>("multicast flag")?[0] != 0;
            (Some(hz).filter(|&hz| hz > 0), Some(port), Some(multicast))
        } else {
            (None, None, None)
        };
        Ok(Self {
            app_name,
            app_version,
            natnet_version,
            clock_hz,
            data_port,
            multicast,
        })
    }

    /// The stream's bitstream version, if this decoder knows its layout.
    pub fn version(&self) -> Result<Version> {
        Version::supported(self.natnet_version[0], self.natnet_version[1])
    }
}

/// One data description of NAT_MODELDEF (the kinds the graph uses; others are skipped).
#[derive(Debug, Clone, PartialEq)]
pub enum Description {
    MarkerSet {
        name: String,
        markers: Vec<String>,
    },
    RigidBody {
        name: String,
        /// The streaming id frames carry.
        id: i32,
        parent: i32,
        offset: [f32; 3],
        /// Marker names (4.0+; empty before).
        markers: Vec<String>,
    },
    /// A skeleton, force plate, device, camera or asset (type id).
    Other(i32),
}

/// The data descriptions of a NAT_MODELDEF payload.
pub fn decode_model_def(payload: &[u8], version: Version) -> Result<Vec<Description>> {
    let mut r = Reader::new(payload);
    let n = r.count("data descriptions", 4)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let kind = r.i32("description type")?;
        let size = r.section_size(version, "description size")?;
        let start = r.at;
        let d = match (kind, size) {
            (0, _) => {
                let name = r.cstr("marker set name")?;
                let m = r.count("marker set markers", 1)?;
                let markers = (0..m)
                    .map(|_| r.cstr("marker name"))
                    .collect::<Result<_>>()?;
                Description::MarkerSet { name, markers }
            }
            (1, _) => rigid_body_description(&mut r, version)?,
            (_, Some(size)) => {
                r.take(size, "description")?;
                Description::Other(kind)
            }
            (2, None) => {
                r.cstr("skeleton name")?;
                r.i32("skeleton id")?;
                let bodies = r.count("skeleton bones", 20)?;
                for _ in 0..bodies {
                    rigid_body_description(&mut r, version)?;
                }
                Description::Other(kind)
            }
            (3, None) => {
                r.i32("force plate id")?;
                r.cstr("force plate serial")?;
                r.take(4 * (2 + 3 + 144 + 12) + 8, "force plate geometry")?;
                skip_channel_names(&mut r)?;
                Description::Other(kind)
            }
            (4, None) => {
                r.i32("device id")?;
                r.cstr("device name")?;
                r.cstr("device serial")?;
                r.take(8, "device type")?;
                skip_channel_names(&mut r)?;
                Description::Other(kind)
            }
            (5, None) => {
                r.cstr("camera name")?;
                r.take(28, "camera pose")?;
                Description::Other(kind)
            }
            (_, None) => {
                return Err(NatnetError::Count {
                    what: "description type (unknown before 4.1, cannot be skipped)",
                    count: kind as i64,
                })
            }
        };
        r.check_size("description", size, start)?;
        out.push(d);
    }
    Ok(out)
}

fn skip_channel_names(r: &mut Reader) -> Result<()> {
    let n = r.count("channels", 1)?;
    for _ in 0..n {
        r.cstr("channel name")?;
    }
    Ok(())
}

fn rigid_body_description(r: &mut Reader, version: Version) -> Result<Description> {
    let name = r.cstr("rigid body name")?;
    let id = r.i32("rigid body id")?;
    let parent = r.i32("rigid body parent")?;
    let offset = r.vec3("rigid body offset")?;
    if version.at_least(4, 2) {
        r.take(16, "rigid body rotation offset")?;
    }
    let m = r.count("rigid body markers", 16)?;
    r.take(16 * m, "rigid body marker positions and labels")?;
    let markers = if version.at_least(4, 0) {
        (0..m)
            .map(|_| r.cstr("rigid body marker name"))
            .collect::<Result<_>>()?
    } else {
        Vec::new()
    };
    Ok(Description::RigidBody {
        name,
        id,
        parent,
        offset,
        markers,
    })
}

/// A rigid body of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidBody {
    pub id: i32,
    /// Metres, in the server's frame.
    pub position: [f32; 3],
    /// Unit quaternion qx, qy, qz, qw.
    pub orientation: [f32; 4],
    /// Mean marker error, m.
    pub error: f32,
    /// Tracked in this frame (params bit 0x01).
    pub tracked: bool,
}

/// A labelled marker of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabeledMarker {
    /// `model << 16 | marker`.
    pub id: i32,
    pub position: [f32; 3],
    pub size: f32,
    /// Occluded in this frame (params bit 0x01): its position is not a measurement.
    pub occluded: bool,
    pub residual: f32,
}

impl LabeledMarker {
    /// The marker's model and member ids.
    pub fn model_marker(&self) -> (u16, u16) {
        ((self.id as u32 >> 16) as u16, self.id as u16)
    }
}

/// Frame params bit: the tracked models changed (ask for the model definitions again).
pub const MODELS_CHANGED: i16 = 0x02;

/// NAT_FRAMEOFDATA: the parts of a frame the graph uses.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    pub frame_number: i32,
    pub rigid_bodies: Vec<RigidBody>,
    pub labeled_markers: Vec<LabeledMarker>,
    pub timecode: (u32, u32),
    /// Motive's software timestamp, s since it started.
    pub timestamp_s: f64,
    /// Server clock ticks (see [`ServerInfo::clock_hz`]; 0 where unknown): the cameras'
    /// mid-exposure, the data's arrival at the server, the frame's transmission.
    pub mid_exposure: u64,
    pub data_received: u64,
    pub transmit: u64,
    pub params: i16,
}

const RIGID_BODY_BYTES: usize = 38;
const MARKER_BYTES: usize = 26;

impl Frame {
    /// Decodes a NAT_FRAMEOFDATA payload of bitstream `version` into `self` (its vectors
    /// reused: no allocation once they have grown to the scene).
    pub fn decode_into(&mut self, payload: &[u8], version: Version) -> Result<()> {
        self.rigid_bodies.clear();
        self.labeled_markers.clear();
        let mut r = Reader::new(payload);
        self.frame_number = r.i32("frame number")?;

        // Marker sets: named marker positions (the labelled markers carry the same).
        let n = r.count("marker sets", 5)?;
        skip_section(&mut r, version, "marker sets", |r| {
            for _ in 0..n {
                r.cstr("marker set name")?;
                let m = r.count("marker set markers", 12)?;
                r.take(12 * m, "marker positions")?;
            }
            Ok(())
        })?;
        let n = r.count("other markers", 12)?;
        skip_section(&mut r, version, "other markers", |r| {
            r.take(12 * n, "other markers").map(|_| ())
        })?;

        let n = r.count("rigid bodies", RIGID_BODY_BYTES)?;
        let size = r.section_size(version, "rigid bodies")?;
        let start = r.at;
        for _ in 0..n {
            let rb = rigid_body(&mut r)?;
            self.rigid_bodies.push(rb);
        }
        r.check_size("rigid bodies", size, start)?;

        let n = r.count("skeletons", 8)?;
        skip_section(&mut r, version, "skeletons", |r| {
            for _ in 0..n {
                r.i32("skeleton id")?;
                let bones = r.count("skeleton bones", RIGID_BODY_BYTES)?;
                r.take(RIGID_BODY_BYTES * bones, "skeleton bones")?;
            }
            Ok(())
        })?;
        if version.sizes() {
            let n = r.count("assets", 12)?;
            skip_section(&mut r, version, "assets", |r| {
                for _ in 0..n {
                    r.i32("asset id")?;
                    let bodies = r.count("asset rigid bodies", RIGID_BODY_BYTES)?;
                    r.take(RIGID_BODY_BYTES * bodies, "asset rigid bodies")?;
                    let markers = r.count("asset markers", MARKER_BYTES)?;
                    r.take(MARKER_BYTES * markers, "asset markers")?;
                }
                Ok(())
            })?;
        }

        let n = r.count("labelled markers", MARKER_BYTES)?;
        let size = r.section_size(version, "labelled markers")?;
        let start = r.at;
        for _ in 0..n {
            let id = r.i32("marker id")?;
            let position = r.vec3("marker position")?;
            let size = r.f32("marker size")?;
            let params = r.i16("marker params")?;
            let residual = r.f32("marker residual")?;
            self.labeled_markers.push(LabeledMarker {
                id,
                position,
                size,
                occluded: params & 0x01 != 0,
                residual,
            });
        }
        r.check_size("labelled markers", size, start)?;

        for what in ["force plates", "devices"] {
            let n = r.count(what, 8)?;
            skip_section(&mut r, version, what, |r| {
                for _ in 0..n {
                    r.i32("id")?;
                    let channels = r.count("channels", 4)?;
                    for _ in 0..channels {
                        let frames = r.count("channel frames", 4)?;
                        r.take(4 * frames, "channel values")?;
                    }
                }
                Ok(())
            })?;
        }

        self.timecode = (r.u32("timecode")?, r.u32("timecode subframe")?);
        self.timestamp_s = r.f64("timestamp")?;
        self.mid_exposure = r.u64("mid-exposure timestamp")?;
        self.data_received = r.u64("data-received timestamp")?;
        self.transmit = r.u64("transmit timestamp")?;
        if version.sizes() {
            r.take(8, "precision timestamp")?;
        }
        self.params = r.i16("frame params")?;
        let end = r.at;
        if r.i32("end tag")? != 0 || r.remaining() != 0 {
            return Err(NatnetError::End { at: end });
        }
        Ok(())
    }
}

fn rigid_body(r: &mut Reader) -> Result<RigidBody> {
    let id = r.i32("rigid body id")?;
    let position = r.vec3("rigid body position")?;
    let orientation = [
        r.f32("rigid body orientation")?,
        r.f32("rigid body orientation")?,
        r.f32("rigid body orientation")?,
        r.f32("rigid body orientation")?,
    ];
    let error = r.f32("rigid body error")?;
    let params = r.i16("rigid body params")?;
    Ok(RigidBody {
        id,
        position,
        orientation,
        error,
        tracked: params & 0x01 != 0,
    })
}

/// Steps over a section: by its 4.1 byte count, or by walking its layout (checked against
/// the count when there is one).
fn skip_section(
    r: &mut Reader,
    version: Version,
    what: &'static str,
    walk: impl FnOnce(&mut Reader) -> Result<()>,
) -> Result<()> {
    let size = r.section_size(version, what)?;
    let start = r.at;
    walk(r)?;
    r.check_size(what, size, start)
}

/// Maps the server's clock ticks to this host's CLOCK_MONOTONIC: the offset is the least
/// (arrival - transmit) over the last two windows, the frame that waited least on its way
/// (Cristian's bound without an echo exchange: it includes the smallest one-way delay, so
/// it under-reports latency by that much), renewed every window so that drift between the
/// two clocks does not accumulate.
#[derive(Debug, Clone)]
pub struct ClockMap {
    clock_hz: u64,
    window_ns: u64,
    window_start: Option<u64>,
    current: Option<i128>,
    previous: Option<i128>,
}

impl ClockMap {
    pub fn new(clock_hz: u64, window_ns: u64) -> Self {
        Self {
            clock_hz: clock_hz.max(1),
            window_ns,
            window_start: None,
            current: None,
            previous: None,
        }
    }

    fn ticks_ns(&self, ticks: u64) -> i128 {
        ticks as i128 * 1_000_000_000 / self.clock_hz as i128
    }

    /// A frame transmitted at `transmit` ticks arrived at `arrival_ns` here.
    pub fn observe(&mut self, transmit: u64, arrival_ns: u64) {
        let start = *self.window_start.get_or_insert(arrival_ns);
        if arrival_ns.saturating_sub(start) >= self.window_ns {
            self.previous = self.current.take();
            self.window_start = Some(arrival_ns);
        }
        let offset = arrival_ns as i128 - self.ticks_ns(transmit);
        self.current = Some(self.current.map_or(offset, |o| o.min(offset)));
    }

    /// The host time of server tick `ticks`, once a frame was observed.
    pub fn to_local(&self, ticks: u64) -> Option<u64> {
        let offset = match (self.current, self.previous) {
            (Some(a), Some(b)) => a.min(b),
            (a, b) => a.or(b)?,
        };
        u64::try_from(self.ticks_ns(ticks) + offset).ok()
    }
}

/// What a frame number says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// The next frame, after `missing` frames that never came.
    Next { missing: u64 },
    /// A repeated or late frame: drop it.
    Old,
    /// Far behind the newest: the server started over (Motive restarted, a take replayed
    /// from its start); the stream goes on from this frame.
    Restarted,
}

/// Frame-number bookkeeping of one stream: the newest number seen, and how far back a
/// number must be to mean a new stream rather than a late frame.
#[derive(Debug, Clone)]
pub struct FrameOrder {
    newest: Option<i32>,
    restart_after: i64,
}

impl FrameOrder {
    /// `restart_after`: frames behind the newest beyond which the stream is new (e.g. one
    /// second of frames; UDP reorders by a few at most).
    pub fn new(restart_after: u32) -> Self {
        Self {
            newest: None,
            restart_after: restart_after as i64,
        }
    }

    pub fn accept(&mut self, number: i32) -> Order {
        let Some(newest) = self.newest else {
            self.newest = Some(number);
            return Order::Next { missing: 0 };
        };
        let step = number as i64 - newest as i64;
        if step > 0 {
            self.newest = Some(number);
            Order::Next {
                missing: (step - 1) as u64,
            }
        } else if -step > self.restart_after {
            self.newest = Some(number);
            Order::Restarted
        } else {
            Order::Old
        }
    }

    /// Forget the stream (a new connection).
    pub fn reset(&mut self) {
        self.newest = None;
    }
}
