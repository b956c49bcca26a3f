//! Encode/decode throughput of the FRI v1 datagrams (teleimp-fri).
//!
//! A 1 kHz FRI loop decodes one measurement and encodes one command per
//! millisecond; these numbers show how much of that budget the codec takes.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use teleimp_fri::*;

fn sample_measurement() -> Measurement {
    let mut m = Measurement {
        header: Header {
            send_seq: 1000,
            refl_seq: 999,
        },
        timestamp: 12.345,
        state: State::Command,
        quality: Quality::Perfect,
        desired_msr_sample_time: 0.001,
        desired_cmd_sample_time: 0.001,
        control: ControlMode::JntImp,
        power: 0x7F,
        ..Measurement::default()
    };
    for i in 0..7 {
        let x = i as f32;
        m.msr_jnt_pos[i] = 0.1 * x;
        m.cmd_jnt_pos[i] = 0.1 * x + 0.001;
        m.msr_jnt_trq[i] = -2.0 * x;
        m.est_ext_jnt_trq[i] = 0.05 * x;
        m.gravity[i] = -9.81 * x;
        m.temperature[i] = 35.0 + x;
    }
    for (i, v) in m.jacobian.iter_mut().enumerate() {
        *v = (i as f32).sin();
    }
    for (i, v) in m.mass_matrix.iter_mut().enumerate() {
        *v = (i as f32).cos();
    }
    m
}

fn sample_command() -> Command {
    Command {
        header: Header {
            send_seq: 999,
            refl_seq: 1000,
        },
        cmd_flags: flags::JNTPOS | flags::JNTSTIFF | flags::JNTDAMP | flags::JNTTRQ,
        jnt_pos: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
        jnt_stiffness: [1000.0; 7],
        jnt_damping: [0.7; 7],
        add_jnt_trq: [0.5; 7],
        ..Command::default()
    }
}

fn bench_measurement(c: &mut Criterion) {
    let m = sample_measurement();
    let mut buf = [0u8; MSR_SIZE];
    m.encode(&mut buf);

    let mut g = c.benchmark_group("fri_measurement");
    g.throughput(Throughput::Bytes(MSR_SIZE as u64));
    g.bench_function("encode", |b| {
        let mut out = [0u8; MSR_SIZE];
        b.iter(|| {
            black_box(&m).encode(&mut out);
            black_box(&out);
        })
    });
    g.bench_function("decode", |b| {
        b.iter(|| Measurement::decode(black_box(&buf[..])))
    });
    g.finish();
}

fn bench_command(c: &mut Criterion) {
    let cmd = sample_command();
    let mut buf = [0u8; CMD_SIZE];
    cmd.encode(&mut buf);

    let mut g = c.benchmark_group("fri_command");
    g.throughput(Throughput::Bytes(CMD_SIZE as u64));
    g.bench_function("encode", |b| {
        let mut out = [0u8; CMD_SIZE];
        b.iter(|| {
            black_box(&cmd).encode(&mut out);
            black_box(&out);
        })
    });
    g.bench_function("decode", |b| {
        b.iter(|| Command::decode(black_box(&buf[..])))
    });
    g.finish();
}

criterion_group!(benches, bench_measurement, bench_command);
criterion_main!(benches);
