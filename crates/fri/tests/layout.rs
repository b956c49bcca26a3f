//! Sizes, header fields and byte offsets, pinned against hand-built buffers
//! (offsets are written here as literals from the spec, not taken from the
//! crate).

mod common;
use common::*;
use teleimp_fri::*;

#[test]
fn constants() {
    assert_eq!(MSR_SIZE, 916);
    assert_eq!(CMD_SIZE, 376);
    assert_eq!(MSR_DATAGRAM_ID, 0x2006);
    assert_eq!(CMD_DATAGRAM_ID, 0x1005);
    assert_eq!(flags::JNTPOS, 0x0001);
    assert_eq!(flags::JNTTRQ, 0x0004);
    assert_eq!(flags::JNTSTIFF, 0x0010);
    assert_eq!(flags::JNTDAMP, 0x0020);
    assert_eq!(flags::CARTPOS, 0x0100);
    assert_eq!(flags::TCPFT, 0x0400);
    assert_eq!(flags::CARTSTIFF, 0x1000);
    assert_eq!(flags::CARTDAMP, 0x2000);
    assert_eq!(flags::SUPPORTED, 0x3535);
}

#[test]
fn measurement_encode_writes_header() {
    let m = Measurement {
        header: Header {
            send_seq: 0x1234,
            refl_seq: 0xABCD,
        },
        ..Measurement::default()
    };
    let mut out = [0xEEu8; MSR_SIZE];
    m.encode(&mut out);
    assert_eq!(out.len(), 916);
    assert_eq!(get_u16(&out, 0), 0x1234);
    assert_eq!(get_u16(&out, 2), 0xABCD);
    assert_eq!(get_u16(&out, 4), 916);
    assert_eq!(get_u16(&out, 6), 0x2006);
    // fill after boolData is zeroed
    assert_eq!(get_u16(&out, 138), 0);
    assert_eq!(
        peek_header(&out),
        Some((
            Header {
                send_seq: 0x1234,
                refl_seq: 0xABCD
            },
            916,
            0x2006
        ))
    );
}

#[test]
fn command_encode_writes_header() {
    let c = Command {
        header: Header {
            send_seq: 7,
            refl_seq: 0xFFFF,
        },
        ..Command::default()
    };
    let mut out = [0xEEu8; CMD_SIZE];
    c.encode(&mut out);
    assert_eq!(out.len(), 376);
    assert_eq!(get_u16(&out, 0), 7);
    assert_eq!(get_u16(&out, 2), 0xFFFF);
    assert_eq!(get_u16(&out, 4), 376);
    assert_eq!(get_u16(&out, 6), 0x1005);
    assert_eq!(get_u16(&out, 138), 0);
}

#[test]
fn encode_overwrites_every_byte() {
    // Encoding into buffers prefilled with two different patterns must give
    // identical output: no byte is left untouched (no hidden gaps).
    let m = Measurement::default();
    let (mut a, mut b) = ([0x00u8; MSR_SIZE], [0xFFu8; MSR_SIZE]);
    m.encode(&mut a);
    m.encode(&mut b);
    assert_eq!(a, b);
    let c = Command::default();
    let (mut a, mut b) = ([0x00u8; CMD_SIZE], [0xFFu8; CMD_SIZE]);
    c.encode(&mut a);
    c.encode(&mut b);
    assert_eq!(a, b);
}

#[test]
fn hand_built_measurement_decodes_at_spec_offsets() {
    let mut b = zero_msr();
    put_u16(&mut b, 0, 42); // sendSeqCount
    put_u16(&mut b, 2, 41); // reflSeqCount
    put_f32(&mut b, 8 + 4 * 15, -1.5); // krl.realData[15]
    put_i32(&mut b, 72, -7); // krl.intData[0]
    put_u16(&mut b, 136, 0b1010); // krl.boolData
    put_f32(&mut b, 140, 12.25); // intf.timestamp
    put_u16(&mut b, 144, 2); // intf.state = CMD
    put_u16(&mut b, 146, 3); // intf.quality = PERFECT
    put_f32(&mut b, 148, 0.001); // desiredMsrSampleTime
    put_f32(&mut b, 152, 0.002); // desiredCmdSampleTime
    put_f32(&mut b, 156, 0.5); // safetyLimits
    put_f32(&mut b, 160, 0.99); // stat.answerRate
    put_f32(&mut b, 164, 0.003); // stat.latency
    put_f32(&mut b, 168, 0.0001); // stat.jitter
    put_f32(&mut b, 172, 0.01); // stat.missRate
    put_u32(&mut b, 176, 123_456); // missCounter
    put_u16(&mut b, 180, 0x7F); // robot.power
    put_u16(&mut b, 182, 3); // robot.control = JNT_IMP
    put_u16(&mut b, 184, 5); // robot.error
    put_u16(&mut b, 186, 6); // robot.warning
    put_f32(&mut b, 188 + 4 * 6, 40.0); // temperature[6]
    put_f32(&mut b, 216 + 12, 0.75); // msrJntPos[3]
    put_f32(&mut b, 244 + 4 * 11, 0.9); // msrCartPos[11] (z)
    put_f32(&mut b, 292, -0.1); // cmdJntPos[0]
    put_f32(&mut b, 320 + 4 * 6, 0.2); // cmdJntPosFriOffset[6]
    put_f32(&mut b, 348 + 4 * 3, 0.3); // cmdCartPos[3] (x)
    put_f32(&mut b, 396, 1.0); // cmdCartPosFriOffset[0]
    put_f32(&mut b, 444 + 4, -3.0); // msrJntTrq[1]
    put_f32(&mut b, 472 + 4 * 6, 4.0); // estExtJntTrq[6]
    put_f32(&mut b, 500 + 4 * 5, -0.25); // estExtTcpFT[5] (Tx)
    put_f32(&mut b, 524 + 4 * 41, 8.0); // jacobian[5][6]
    put_f32(&mut b, 692 + 4 * 48, 9.5); // massMatrix[6][6]
    put_f32(&mut b, 888 + 24, -9.81); // gravity[6]

    let m = Measurement::decode(&b).expect("valid");
    assert_eq!(
        m.header,
        Header {
            send_seq: 42,
            refl_seq: 41
        }
    );
    assert_eq!(m.krl.real[15], -1.5);
    assert_eq!(m.krl.int[0], -7);
    assert_eq!(m.krl.bools, 0b1010);
    assert_eq!(m.timestamp, 12.25);
    assert_eq!(m.state, State::Command);
    assert_eq!(m.quality, Quality::Perfect);
    assert_eq!(m.desired_msr_sample_time, 0.001);
    assert_eq!(m.desired_cmd_sample_time, 0.002);
    assert_eq!(m.safety_limits, 0.5);
    assert_eq!(m.answer_rate, 0.99);
    assert_eq!(m.latency, 0.003);
    assert_eq!(m.jitter, 0.0001);
    assert_eq!(m.miss_rate, 0.01);
    assert_eq!(m.miss_counter, 123_456);
    assert_eq!(m.power, 0x7F);
    assert_eq!(m.control, ControlMode::JntImp);
    assert_eq!(m.error, 5);
    assert_eq!(m.warning, 6);
    assert_eq!(m.temperature[6], 40.0);
    assert_eq!(m.msr_jnt_pos, [0.0, 0.0, 0.0, 0.75, 0.0, 0.0, 0.0]);
    assert_eq!(m.msr_cart_pos[11], 0.9);
    assert_eq!(m.cmd_jnt_pos[0], -0.1);
    assert_eq!(m.cmd_jnt_pos_fri_offset[6], 0.2);
    assert_eq!(m.cmd_cart_pos[3], 0.3);
    assert_eq!(m.cmd_cart_pos_fri_offset[0], 1.0);
    assert_eq!(m.msr_jnt_trq[1], -3.0);
    assert_eq!(m.est_ext_jnt_trq[6], 4.0);
    assert_eq!(m.est_ext_tcp_ft[5], -0.25);
    assert_eq!(m.jacobian[41], 8.0);
    assert_eq!(m.mass_matrix[48], 9.5);
    assert_eq!(m.gravity, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81]);

    // And the encoder reproduces the hand-built bytes exactly.
    let mut out = [0u8; MSR_SIZE];
    m.encode(&mut out);
    assert_eq!(&out[..], &b[..]);
}

#[test]
fn hand_built_command_decodes_at_spec_offsets() {
    let mut b = zero_cmd();
    put_u16(&mut b, 0, 9);
    put_u16(&mut b, 2, 8);
    put_f32(&mut b, 8, 2.5); // krl.realData[0]
    put_i32(&mut b, 72 + 4 * 15, i32::MIN); // krl.intData[15]
    put_u16(&mut b, 136, 0xFFFF); // krl.boolData
    put_u32(&mut b, 140, 0x0001 | 0x0010 | 0x0020); // cmdFlags
    put_f32(&mut b, 144 + 4 * 6, 1.25); // jntPos[6]
    put_f32(&mut b, 172 + 4 * 7, -0.5); // cartPos[7] (y)
    put_f32(&mut b, 220 + 4 * 2, 3.0); // addJntTrq[2]
    put_f32(&mut b, 248 + 4 * 2, -10.0); // addTcpFT[2] (Fz)
    put_f32(&mut b, 272, 1000.0); // jntStiffness[0]
    put_f32(&mut b, 300 + 4 * 6, 0.7); // jntDamping[6]
    put_f32(&mut b, 328 + 4 * 5, 150.0); // cartStiffness[5]
    put_f32(&mut b, 352 + 20, 0.3); // cartDamping[5]

    let c = Command::decode(&b).expect("valid");
    assert_eq!(
        c.header,
        Header {
            send_seq: 9,
            refl_seq: 8
        }
    );
    assert_eq!(c.krl.real[0], 2.5);
    assert_eq!(c.krl.int[15], i32::MIN);
    assert_eq!(c.krl.bools, 0xFFFF);
    assert_eq!(
        c.cmd_flags,
        flags::JNTPOS | flags::JNTSTIFF | flags::JNTDAMP
    );
    assert_eq!(c.jnt_pos[6], 1.25);
    assert_eq!(c.cart_pos[7], -0.5);
    assert_eq!(c.add_jnt_trq[2], 3.0);
    assert_eq!(c.add_tcp_ft[2], -10.0);
    assert_eq!(c.jnt_stiffness[0], 1000.0);
    assert_eq!(c.jnt_damping[6], 0.7);
    assert_eq!(c.cart_stiffness[5], 150.0);
    assert_eq!(c.cart_damping, [0.0, 0.0, 0.0, 0.0, 0.0, 0.3]);

    let mut out = [0u8; CMD_SIZE];
    c.encode(&mut out);
    assert_eq!(&out[..], &b[..]);
}

#[test]
fn encoder_writes_fields_at_spec_offsets() {
    let mut m = Measurement {
        state: State::Command,
        ..Measurement::default()
    };
    m.msr_jnt_pos[3] = 0.125;
    m.gravity[6] = 2.0;
    m.est_ext_tcp_ft[3] = -4.0; // Tz
    let mut out = [0u8; MSR_SIZE];
    m.encode(&mut out);
    assert_eq!(get_u16(&out, 144), 2);
    assert_eq!(get_u16(&out, 146), 0); // Unacceptable
    assert_eq!(get_u16(&out, 182), 1); // Position
    assert_eq!(get_f32(&out, 216 + 12), 0.125);
    assert_eq!(get_f32(&out, 888 + 24), 2.0);
    assert_eq!(get_f32(&out, 500 + 12), -4.0);

    let mut c = Command {
        cmd_flags: flags::CARTPOS | flags::CARTDAMP,
        ..Command::default()
    };
    c.cart_damping[5] = 0.7;
    c.jnt_pos[0] = 0.5;
    let mut out = [0u8; CMD_SIZE];
    c.encode(&mut out);
    assert_eq!(get_u32(&out, 140), 0x2100);
    assert_eq!(get_f32(&out, 144), 0.5);
    assert_eq!(get_f32(&out, 352 + 20), 0.7);
}

#[test]
fn measurement_default() {
    let m = Measurement::default();
    let id = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    assert_eq!(m.state, State::Monitor);
    assert_eq!(m.quality, Quality::Unacceptable);
    assert_eq!(m.control, ControlMode::Position);
    assert_eq!(m.msr_cart_pos, id);
    assert_eq!(m.cmd_cart_pos, id);
    assert_eq!(m.cmd_cart_pos_fri_offset, id);
    assert_eq!(m.header, Header::default());
    assert_eq!(m.msr_jnt_pos, [0.0; 7]);
    assert_eq!(m.jacobian, [0.0; 42]);
    assert_eq!(m.mass_matrix, [0.0; 49]);
    assert_eq!(m.miss_counter, 0);
    // The default decodes back to itself.
    let mut out = [0u8; MSR_SIZE];
    m.encode(&mut out);
    assert_eq!(Measurement::decode(&out), Ok(m));
}

#[test]
fn enums_try_from_and_order() {
    assert_eq!(State::try_from(0), Ok(State::Off));
    assert_eq!(State::try_from(1), Ok(State::Monitor));
    assert_eq!(State::try_from(2), Ok(State::Command));
    assert!(State::try_from(3).is_err());
    assert_eq!(Quality::try_from(0), Ok(Quality::Unacceptable));
    assert_eq!(Quality::try_from(3), Ok(Quality::Perfect));
    assert!(Quality::try_from(4).is_err());
    assert_eq!(ControlMode::try_from(0), Ok(ControlMode::Other));
    assert_eq!(ControlMode::try_from(2), Ok(ControlMode::CartImp));
    assert_eq!(ControlMode::try_from(3), Ok(ControlMode::JntImp));
    assert_eq!(
        ControlMode::try_from(0xFFFF),
        Err(FriError::BadEnum {
            field: "robot.control",
            value: 0xFFFF
        })
    );
    assert!(Quality::Unacceptable < Quality::Bad);
    assert!(Quality::Bad < Quality::Ok);
    assert!(Quality::Ok < Quality::Perfect);
    assert!(Quality::Perfect >= Quality::Ok);
    assert_eq!(u16::from(State::Command), 2);
    assert_eq!(u16::from(Quality::Ok), 2);
    assert_eq!(u16::from(ControlMode::CartImp), 2);
}

#[test]
fn peek_header_short_and_foreign() {
    assert_eq!(peek_header(&[]), None);
    assert_eq!(peek_header(&[1, 2, 3, 4, 5, 6, 7]), None);
    let (h, size, id) = peek_header(&[1, 0, 2, 0, 0x78, 0x01, 0x05, 0x10]).unwrap();
    assert_eq!(
        h,
        Header {
            send_seq: 1,
            refl_seq: 2
        }
    );
    assert_eq!(size, 376);
    assert_eq!(id, 0x1005);
}

#[test]
fn seq_wrap() {
    assert_eq!(seq_next(0), 1);
    assert_eq!(seq_next(0xFFFF), 0);
    assert_eq!(seq_diff(1, 0xFFFF), 2);
    assert_eq!(seq_diff(5, 5), 0);
    assert_eq!(seq_diff(0, 1), 0xFFFF);
    assert_eq!(seq_diff(seq_next(0xFFFF), 0xFFFF), 1);
}
