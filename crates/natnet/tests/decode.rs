//! The decoder against frames laid out by hand from the SDK's packet description (sizes
//! from its worked examples), cut short, corrupted and random: every refusal typed, never
//! a panic.

use proptest::prelude::*;
use teleimp_natnet::*;

/// A little-endian byte builder for the test frames.
#[derive(Default)]
struct Bytes(Vec<u8>);

impl Bytes {
    fn i16(mut self, v: i16) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn i32(mut self, v: i32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32(mut self, v: u32) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(mut self, v: u64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn f32s(mut self, v: &[f32]) -> Self {
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
        self
    }
    fn f64(mut self, v: f64) -> Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn cstr(mut self, s: &str) -> Self {
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
        self
    }
    fn raw(mut self, b: &[u8]) -> Self {
        self.0.extend_from_slice(b);
        self
    }
    /// A section: count, the 4.1 byte count (if `sized`), the entries.
    fn section(self, count: i32, entries: Bytes, sized: bool) -> Self {
        let s = self.i32(count);
        let s = if sized {
            s.i32(entries.0.len() as i32)
        } else {
            s
        };
        s.raw(&entries.0)
    }
}

fn rigid_body(id: i32, p: [f32; 3], q: [f32; 4], tracked: bool) -> Bytes {
    Bytes::default()
        .i32(id)
        .f32s(&p)
        .f32s(&q)
        .f32s(&[0.0005])
        .i16(tracked as i16)
}

fn marker(id: i32, p: [f32; 3], occluded: bool) -> Bytes {
    Bytes::default()
        .i32(id)
        .f32s(&p)
        .f32s(&[0.014])
        .i16(if occluded { 0x01 } else { 0x04 })
        .f32s(&[0.0002])
}

/// A frame of `version` with the given rigid bodies and labelled markers, and a marker
/// set, a skeleton, an asset (4.1) and a device to be stepped over.
fn frame(version: Version, bodies: &[Bytes], markers: &[Bytes], empty: bool) -> Vec<u8> {
    let sized = version >= Version::V4_1;
    let join = |parts: &[Bytes]| Bytes(parts.iter().flat_map(|b| b.0.clone()).collect());
    let mut f = Bytes::default().i32(4711);
    if empty {
        f = f
            .section(0, Bytes::default(), sized)
            .section(0, Bytes::default(), sized);
    } else {
        let set = Bytes::default().cstr("all").i32(2).f32s(&[1.0; 6]);
        f = f
            .section(1, set, sized)
            .section(1, Bytes::default().f32s(&[2.0; 3]), sized);
    }
    f = f.section(bodies.len() as i32, join(bodies), sized);
    if empty {
        f = f.section(0, Bytes::default(), sized);
    } else {
        let bone = rigid_body(0x0001_0002, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true);
        f = f.section(1, Bytes::default().i32(1).i32(1).raw(&bone.0), sized);
    }
    if sized {
        let asset = if empty {
            Bytes::default()
        } else {
            let m = marker(7, [0.0; 3], false);
            Bytes::default().i32(3).i32(0).i32(1).raw(&m.0)
        };
        f = f.section(if empty { 0 } else { 1 }, asset, sized);
    }
    f = f.section(markers.len() as i32, join(markers), sized);
    f = f.section(0, Bytes::default(), sized);
    if empty {
        f = f.section(0, Bytes::default(), sized);
    } else {
        let device = Bytes::default()
            .i32(9)
            .i32(2)
            .i32(1)
            .f32s(&[0.5])
            .i32(2)
            .f32s(&[1.0, 2.0]);
        f = f.section(1, device, sized);
    }
    f = f
        .u32(0x0102_0304)
        .u32(5)
        .f64(12.5)
        .u64(1000)
        .u64(2000)
        .u64(3000);
    if sized {
        f = f.u32(0).u32(0);
    }
    f.i16(0).i32(0).0
}

fn datagram(id: u16, payload: &[u8]) -> Vec<u8> {
    Bytes::default()
        .raw(&id.to_le_bytes())
        .raw(&(payload.len() as u16).to_le_bytes())
        .raw(payload)
        .0
}

const V4_0: Version = Version { major: 4, minor: 0 };

#[test]
fn empty_frames_have_the_sizes_of_the_sdk_description() {
    assert_eq!(frame(Version::V4_1, &[], &[], true).len(), 122);
    assert_eq!(frame(V4_0, &[], &[], true).len(), 78);
    let one = [rigid_body(1, [0.0; 3], [0.0, 0.0, 0.0, 1.0], true)];
    assert_eq!(frame(Version::V4_1, &one, &[], true).len(), 160);
    for v in [Version::V4_1, V4_0] {
        let mut f = Frame::default();
        f.decode_into(&frame(v, &[], &[], true), v).unwrap();
        assert_eq!(f.frame_number, 4711);
        assert!(f.rigid_bodies.is_empty());
    }
}

#[test]
fn a_frame_gives_its_rigid_bodies_markers_and_timestamps() {
    for v in [Version::V4_1, V4_0, Version { major: 3, minor: 1 }] {
        let bodies = [
            rigid_body(3, [0.1, 1.2, -0.3], [0.0, 0.6, 0.0, 0.8], true),
            rigid_body(4, [9.0; 3], [0.0, 0.0, 0.0, 1.0], false),
        ];
        let markers = [
            marker(3 << 16 | 1, [0.5, 1.5, 0.25], false),
            marker(3 << 16 | 2, [0.0; 3], true),
        ];
        let payload = frame(v, &bodies, &markers, false);
        let mut f = Frame::default();
        f.decode_into(&payload, v).unwrap();
        assert_eq!(f.frame_number, 4711, "{v}");
        assert_eq!(f.rigid_bodies.len(), 2);
        let rb = f.rigid_bodies[0];
        assert_eq!(rb.id, 3);
        assert_eq!(rb.position, [0.1, 1.2, -0.3]);
        assert_eq!(rb.orientation, [0.0, 0.6, 0.0, 0.8]);
        assert!(rb.tracked && !f.rigid_bodies[1].tracked);
        assert_eq!(f.labeled_markers.len(), 2);
        assert_eq!(f.labeled_markers[0].model_marker(), (3, 1));
        assert_eq!(f.labeled_markers[0].position, [0.5, 1.5, 0.25]);
        assert!(!f.labeled_markers[0].occluded && f.labeled_markers[1].occluded);
        assert_eq!(f.timecode, (0x0102_0304, 5));
        assert_eq!(f.timestamp_s, 12.5);
        assert_eq!(
            (f.mid_exposure, f.data_received, f.transmit),
            (1000, 2000, 3000)
        );
        // Decoding again reuses the vectors: the same frame, nothing appended.
        f.decode_into(&payload, v).unwrap();
        assert_eq!(f.rigid_bodies.len(), 2);
    }
}

#[test]
fn every_cut_of_a_frame_is_refused() {
    for v in [Version::V4_1, V4_0] {
        let bodies = [rigid_body(3, [0.1; 3], [0.0, 0.0, 0.0, 1.0], true)];
        let markers = [marker(1, [0.0; 3], false)];
        let payload = frame(v, &bodies, &markers, false);
        let mut f = Frame::default();
        for n in 0..payload.len() {
            assert!(f.decode_into(&payload[..n], v).is_err(), "{v}: {n} bytes");
        }
        // One byte too many, or decoded as the other version.
        let mut long = payload.clone();
        long.push(0);
        assert!(matches!(
            f.decode_into(&long, v),
            Err(NatnetError::End { .. })
        ));
        let other = if v == V4_0 { Version::V4_1 } else { V4_0 };
        assert!(
            f.decode_into(&payload, other).is_err(),
            "{v} read as {other}"
        );
    }
}

#[test]
fn a_wrong_section_size_or_count_is_refused() {
    let bodies = [rigid_body(3, [0.1; 3], [0.0, 0.0, 0.0, 1.0], true)];
    let mut payload = frame(Version::V4_1, &bodies, &[], true);
    let mut f = Frame::default();
    // The rigid body section's byte count (after frame number and two empty sections).
    let at = 4 + 8 + 8 + 4;
    assert_eq!(&payload[at..at + 4], &38i32.to_le_bytes());
    payload[at..at + 4].copy_from_slice(&37i32.to_le_bytes());
    assert!(matches!(
        f.decode_into(&payload, Version::V4_1),
        Err(NatnetError::SectionSize {
            declared: 37,
            actual: 38,
            ..
        })
    ));
    // A count of a billion rigid bodies: refused before anything is allocated.
    payload[at - 4..at].copy_from_slice(&1_000_000_000i32.to_le_bytes());
    assert!(matches!(
        f.decode_into(&payload, Version::V4_1),
        Err(NatnetError::Count { .. })
    ));
    payload[at - 4..at].copy_from_slice(&(-1i32).to_le_bytes());
    assert!(matches!(
        f.decode_into(&payload, Version::V4_1),
        Err(NatnetError::Count { count: -1, .. })
    ));
}

#[test]
fn the_header_is_checked_against_the_datagram() {
    let d = datagram(id::FRAME_OF_DATA, &[1, 2, 3]);
    assert_eq!(split(&d).unwrap(), (id::FRAME_OF_DATA, &[1u8, 2, 3][..]));
    // A client's trailing NUL after the declared payload is ignored.
    let mut k = keep_alive();
    assert_eq!(k.len(), 4);
    k.push(0);
    assert_eq!(split(&k).unwrap(), (id::KEEP_ALIVE, &[][..]));
    assert!(matches!(
        split(&d[..6]),
        Err(NatnetError::Length {
            declared: 3,
            actual: 2
        })
    ));
    assert!(matches!(split(&d[..3]), Err(NatnetError::Truncated { .. })));
}

#[test]
fn connect_asks_for_4_1_in_the_sdk_layout() {
    let c = connect("teleimp", Version::V4_1);
    assert_eq!(c.len(), 275);
    let (message, payload) = split(&c).unwrap();
    assert_eq!(message, id::CONNECT);
    assert_eq!(&payload[..8], b"teleimp\0");
    assert_eq!(&payload[265..269], &[4, 1, 0, 0]);
    assert_eq!(request_model_def(), vec![4, 0, 0, 0]);
}

#[test]
fn server_info_gives_the_version_and_the_clock() {
    let mut name = [0u8; 256];
    name[..6].copy_from_slice(b"Motive");
    let payload = Bytes::default()
        .raw(&name)
        .raw(&[3, 1, 2, 1])
        .raw(&[4, 1, 0, 0])
        .u64(10_000_000)
        .raw(&1511u16.to_le_bytes())
        .raw(&[0, 239, 255, 42, 99])
        .0;
    assert_eq!(payload.len(), 279);
    let info = ServerInfo::decode(&payload).unwrap();
    assert_eq!(info.app_name, "Motive");
    assert_eq!(info.version().unwrap(), Version::V4_1);
    assert_eq!(info.clock_hz, Some(10_000_000));
    assert_eq!(info.data_port, Some(1511));
    assert_eq!(info.multicast, Some(false));
    // A 2.x server's short reply: no clock; its version is not decoded.
    let old = ServerInfo::decode(&payload[..264]).unwrap();
    assert_eq!(old.clock_hz, None);
    let mut v5 = payload.clone();
    v5[260] = 5;
    assert!(matches!(
        ServerInfo::decode(&v5).unwrap().version(),
        Err(NatnetError::UnsupportedVersion { major: 5, minor: 1 })
    ));
    assert!(ServerInfo::decode(&payload[..200]).is_err());
}

fn rigid_body_description(v: Version, name: &str, id: i32) -> Bytes {
    let mut b = Bytes::default().cstr(name).i32(id).i32(-1).f32s(&[0.0; 3]);
    if v >= (Version { major: 4, minor: 2 }) {
        b = b.f32s(&[0.0, 0.0, 0.0, 1.0]);
    }
    b = b.i32(2).f32s(&[0.0; 6]).i32(0).i32(0);
    if v >= V4_0 {
        b = b.cstr("m1").cstr("m2");
    }
    b
}

#[test]
fn model_definitions_name_the_rigid_bodies_and_step_over_the_rest() {
    for v in [Version::V4_1, Version { major: 4, minor: 2 }, V4_0] {
        let sized = v >= Version::V4_1;
        let describe = |kind: i32, body: Bytes| {
            let b = Bytes::default().i32(kind);
            let b = if sized { b.i32(body.0.len() as i32) } else { b };
            b.raw(&body.0)
        };
        let set = Bytes::default()
            .cstr("arm")
            .i32(2)
            .cstr("elbow")
            .cstr("shoulder");
        let skeleton = Bytes::default()
            .cstr("skel")
            .i32(1)
            .i32(1)
            .raw(&rigid_body_description(v, "bone", 65537).0);
        let device = Bytes::default()
            .i32(2)
            .cstr("emg")
            .cstr("SN1")
            .i32(0)
            .i32(0)
            .i32(1)
            .cstr("ch1");
        let payload = Bytes::default()
            .i32(4)
            .raw(&describe(0, set).0)
            .raw(&describe(1, rigid_body_description(v, "wrist", 3)).0)
            .raw(&describe(2, skeleton).0)
            .raw(&describe(4, device).0)
            .0;
        let d = decode_model_def(&payload, v).unwrap();
        assert_eq!(d.len(), 4, "{v}");
        assert_eq!(
            d[0],
            Description::MarkerSet {
                name: "arm".into(),
                markers: vec!["elbow".into(), "shoulder".into()]
            }
        );
        match &d[1] {
            Description::RigidBody {
                name, id, markers, ..
            } => {
                assert_eq!((name.as_str(), *id), ("wrist", 3));
                assert_eq!(markers.len(), if v >= V4_0 { 2 } else { 0 });
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            (d[2].clone(), d[3].clone()),
            (Description::Other(2), Description::Other(4))
        );
        for n in 0..payload.len() {
            assert!(decode_model_def(&payload[..n], v).is_err(), "{v}: {n}");
        }
    }
}

#[test]
fn the_clock_map_takes_the_least_delayed_frame() {
    // 10 MHz ticks; the server's clock reads 1 s when this host's reads 5 s; frames take
    // 1..3 ms on their way.
    let mut m = ClockMap::new(10_000_000, 2_000_000_000);
    assert_eq!(m.to_local(0), None);
    for (i, delay_us) in [3000u64, 1000, 2500, 1800].iter().enumerate() {
        let server_ns = 1_000_000_000 + i as u64 * 5_000_000;
        m.observe(server_ns / 100, 4_000_000_000 + server_ns + delay_us * 1000);
    }
    // The offset includes the least delay seen (1 ms).
    assert_eq!(m.to_local(10_000_000), Some(5_001_000_000));
    // Windows later, a slower path alone no longer counts the old minimum.
    for k in 0..3u64 {
        let server_ns = 10_000_000_000 + k * 2_100_000_000;
        m.observe(server_ns / 100, 4_000_000_000 + server_ns + 2_000_000);
    }
    assert_eq!(m.to_local(10_000_000), Some(5_002_000_000));
}

#[test]
fn frame_numbers_give_gaps_repeats_and_restarts() {
    let mut o = FrameOrder::new(200);
    assert_eq!(o.accept(1000), Order::Next { missing: 0 });
    assert_eq!(o.accept(1001), Order::Next { missing: 0 });
    assert_eq!(o.accept(1005), Order::Next { missing: 3 });
    // Late or repeated: dropped, the newest stays.
    assert_eq!(o.accept(1003), Order::Old);
    assert_eq!(o.accept(1005), Order::Old);
    assert_eq!(o.accept(1006), Order::Next { missing: 0 });
    // Motive restarted: numbers from 1 again are a new stream, not 1000 late frames.
    assert_eq!(o.accept(1), Order::Restarted);
    assert_eq!(o.accept(2), Order::Next { missing: 0 });
    // The whole i32 range: no overflow either way.
    assert_eq!(
        o.accept(i32::MAX),
        Order::Next {
            missing: i32::MAX as u64 - 3
        }
    );
    assert_eq!(o.accept(i32::MIN), Order::Restarted);
    o.reset();
    assert_eq!(o.accept(7), Order::Next { missing: 0 });
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    /// Whatever the bytes, each decoder answers without panicking.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400),
                                minor in 0u8..4) {
        let v = Version { major: 4, minor };
        let mut f = Frame::default();
        let _ = f.decode_into(&bytes, v);
        let _ = decode_model_def(&bytes, v);
        let _ = ServerInfo::decode(&bytes);
        let _ = split(&bytes);
    }

    /// A valid frame with one byte changed: refused or decoded, never a panic.
    #[test]
    fn corrupted_frames_never_panic(at in 0usize..200, value in any::<u8>()) {
        let bodies = [rigid_body(3, [0.1; 3], [0.0, 0.0, 0.0, 1.0], true)];
        let markers = [marker(1, [0.0; 3], false)];
        let mut payload = frame(Version::V4_1, &bodies, &markers, false);
        let at = at % payload.len();
        payload[at] = value;
        let mut f = Frame::default();
        let _ = f.decode_into(&payload, Version::V4_1);
    }
}
