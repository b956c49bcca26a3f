//! Property tests: bit-exact round trips of arbitrary finite values, and
//! decode never panicking on arbitrary or mutated bytes.

use proptest::prelude::*;
use teleimp_fri::*;

/// Any finite f32, drawn from the full bit space (subnormals, -0.0, extremes).
fn finite_f32() -> impl Strategy<Value = f32> {
    any::<u32>().prop_filter_map("non-finite", |bits| {
        let x = f32::from_bits(bits);
        x.is_finite().then_some(x)
    })
}

/// Copies consecutive values out of a generated vector into fixed arrays.
struct Take<'a, T: Copy> {
    src: &'a [T],
    pos: usize,
}

impl<T: Copy + Default> Take<'_, T> {
    fn one(&mut self) -> T {
        let v = self.src[self.pos];
        self.pos += 1;
        v
    }
    fn arr<const N: usize>(&mut self) -> [T; N] {
        std::array::from_fn(|_| self.one())
    }
}

fn header() -> impl Strategy<Value = Header> {
    (any::<u16>(), any::<u16>()).prop_map(|(send_seq, refl_seq)| Header { send_seq, refl_seq })
}

fn krl() -> impl Strategy<Value = KrlData> {
    (
        prop::collection::vec(finite_f32(), 16),
        any::<[i32; 16]>(),
        any::<u16>(),
    )
        .prop_map(|(real, int, bools)| KrlData {
            real: real.try_into().unwrap(),
            int,
            bools,
        })
}

fn state() -> impl Strategy<Value = State> {
    prop_oneof![Just(State::Off), Just(State::Monitor), Just(State::Command)]
}

fn quality() -> impl Strategy<Value = Quality> {
    prop_oneof![
        Just(Quality::Unacceptable),
        Just(Quality::Bad),
        Just(Quality::Ok),
        Just(Quality::Perfect)
    ]
}

fn control() -> impl Strategy<Value = ControlMode> {
    prop_oneof![
        Just(ControlMode::Other),
        Just(ControlMode::Position),
        Just(ControlMode::CartImp),
        Just(ControlMode::JntImp)
    ]
}

/// Number of non-KRL f32 values in a measurement.
const MSR_F32S: usize = 1 + 3 + 4 + 7 + 7 + 12 + 7 + 7 + 12 + 12 + 7 + 7 + 6 + 42 + 49 + 7;

fn measurement() -> impl Strategy<Value = Measurement> {
    (
        header(),
        krl(),
        state(),
        quality(),
        control(),
        any::<(u32, u16, u16, u16)>(),
        prop::collection::vec(finite_f32(), MSR_F32S),
    )
        .prop_map(|(header, krl, state, quality, control, ints, floats)| {
            let (miss_counter, power, error, warning) = ints;
            let mut f = Take {
                src: &floats,
                pos: 0,
            };
            let m = Measurement {
                header,
                krl,
                timestamp: f.one(),
                state,
                quality,
                desired_msr_sample_time: f.one(),
                desired_cmd_sample_time: f.one(),
                safety_limits: f.one(),
                answer_rate: f.one(),
                latency: f.one(),
                jitter: f.one(),
                miss_rate: f.one(),
                miss_counter,
                power,
                control,
                error,
                warning,
                temperature: f.arr(),
                msr_jnt_pos: f.arr(),
                msr_cart_pos: f.arr(),
                cmd_jnt_pos: f.arr(),
                cmd_jnt_pos_fri_offset: f.arr(),
                cmd_cart_pos: f.arr(),
                cmd_cart_pos_fri_offset: f.arr(),
                msr_jnt_trq: f.arr(),
                est_ext_jnt_trq: f.arr(),
                est_ext_tcp_ft: f.arr(),
                jacobian: f.arr(),
                mass_matrix: f.arr(),
                gravity: f.arr(),
            };
            assert_eq!(f.pos, MSR_F32S);
            m
        })
}

/// Any combination of the supported flag bits.
fn supported_flags() -> impl Strategy<Value = u32> {
    any::<u32>().prop_map(|x| x & flags::SUPPORTED)
}

/// Number of non-KRL f32 values in a command.
const CMD_F32S: usize = 7 + 12 + 7 + 6 + 7 + 7 + 6 + 6;

fn command() -> impl Strategy<Value = Command> {
    (
        header(),
        krl(),
        supported_flags(),
        prop::collection::vec(finite_f32(), CMD_F32S),
    )
        .prop_map(|(header, krl, cmd_flags, floats)| {
            let mut f = Take {
                src: &floats,
                pos: 0,
            };
            let c = Command {
                header,
                krl,
                cmd_flags,
                jnt_pos: f.arr(),
                cart_pos: f.arr(),
                add_jnt_trq: f.arr(),
                add_tcp_ft: f.arr(),
                jnt_stiffness: f.arr(),
                jnt_damping: f.arr(),
                cart_stiffness: f.arr(),
                cart_damping: f.arr(),
            };
            assert_eq!(f.pos, CMD_F32S);
            c
        })
}

/// A valid encoded datagram of either kind.
fn valid_datagram() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        measurement().prop_map(|m| {
            let mut b = [0u8; MSR_SIZE];
            m.encode(&mut b);
            b.to_vec()
        }),
        command().prop_map(|c| {
            let mut b = [0u8; CMD_SIZE];
            c.encode(&mut b);
            b.to_vec()
        }),
    ]
}

/// Exercise every decoder; the only requirement is that none panics.
fn decode_all(bytes: &[u8]) {
    let m = Measurement::decode(bytes);
    let c = Command::decode(bytes);
    let _ = peek_header(bytes);
    // At most one decoder can accept a given byte string (sizes differ).
    assert!(m.is_err() || c.is_err());
    if let Err(e) = m {
        let _ = e.to_string();
    }
    if let Err(e) = c {
        let _ = e.to_string();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn measurement_round_trip(m in measurement()) {
        let mut buf = [0u8; MSR_SIZE];
        m.encode(&mut buf);
        let d = Measurement::decode(&buf).unwrap();
        prop_assert_eq!(d, m);
        // Bit-exact (PartialEq alone would equate 0.0 and -0.0).
        let mut again = [0u8; MSR_SIZE];
        d.encode(&mut again);
        prop_assert_eq!(&again[..], &buf[..]);
        prop_assert_eq!(d.msr_jnt_pos.map(f32::to_bits), m.msr_jnt_pos.map(f32::to_bits));
        prop_assert_eq!(d.mass_matrix.map(f32::to_bits), m.mass_matrix.map(f32::to_bits));
        prop_assert_eq!(d.timestamp.to_bits(), m.timestamp.to_bits());
    }

    #[test]
    fn command_round_trip(c in command()) {
        let mut buf = [0u8; CMD_SIZE];
        c.encode(&mut buf);
        let d = Command::decode(&buf).unwrap();
        prop_assert_eq!(d, c);
        let mut again = [0u8; CMD_SIZE];
        d.encode(&mut again);
        prop_assert_eq!(&again[..], &buf[..]);
        prop_assert_eq!(d.cart_damping.map(f32::to_bits), c.cart_damping.map(f32::to_bits));
        prop_assert_eq!(d.krl.real.map(f32::to_bits), c.krl.real.map(f32::to_bits));
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1200)) {
        decode_all(&bytes);
    }

    #[test]
    fn random_right_sized_bytes_never_panic(
        msr in prop::collection::vec(any::<u8>(), MSR_SIZE),
        cmd in prop::collection::vec(any::<u8>(), CMD_SIZE),
    ) {
        decode_all(&msr);
        decode_all(&cmd);
    }

    #[test]
    fn mutated_valid_datagrams_never_panic(
        mut bytes in valid_datagram(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..16),
        resize in prop::option::weighted(0.1, 0usize..1200),
    ) {
        for (at, v) in edits {
            let i = at.index(bytes.len());
            bytes[i] = v;
        }
        if let Some(len) = resize {
            bytes.resize(len, 0xA5);
        }
        decode_all(&bytes);
    }

    #[test]
    fn right_header_random_body_never_panics(
        mut msr in prop::collection::vec(any::<u8>(), MSR_SIZE),
        mut cmd in prop::collection::vec(any::<u8>(), CMD_SIZE),
    ) {
        // Fix the header, enums and flags so that decoding gets through to the
        // finiteness checks (and often succeeds).
        msr[4..6].copy_from_slice(&916u16.to_le_bytes());
        msr[6..8].copy_from_slice(&0x2006u16.to_le_bytes());
        for (off, n) in [(144usize, 3u16), (146, 4), (182, 4)] {
            let v = u16::from_le_bytes([msr[off], msr[off + 1]]) % n;
            msr[off..off + 2].copy_from_slice(&v.to_le_bytes());
        }
        cmd[4..6].copy_from_slice(&376u16.to_le_bytes());
        cmd[6..8].copy_from_slice(&0x1005u16.to_le_bytes());
        let f = u32::from_le_bytes([cmd[140], cmd[141], cmd[142], cmd[143]]) & flags::SUPPORTED;
        cmd[140..144].copy_from_slice(&f.to_le_bytes());
        decode_all(&msr);
        decode_all(&cmd);
        // Whatever decodes must re-encode to the same bytes, except the
        // ignored `fill` padding at 138.
        if let Ok(m) = Measurement::decode(&msr) {
            let mut out = [0u8; MSR_SIZE];
            m.encode(&mut out);
            msr[138] = 0;
            msr[139] = 0;
            prop_assert_eq!(&out[..], &msr[..]);
        }
        if let Ok(c) = Command::decode(&cmd) {
            let mut out = [0u8; CMD_SIZE];
            c.encode(&mut out);
            cmd[138] = 0;
            cmd[139] = 0;
            prop_assert_eq!(&out[..], &cmd[..]);
        }
    }

    #[test]
    fn seq_diff_inverts_wrapping_add(a in any::<u16>(), n in any::<u16>()) {
        prop_assert_eq!(seq_diff(a.wrapping_add(n), a), n);
        prop_assert_eq!(seq_diff(seq_next(a), a), 1);
    }
}
