//! robot-sim's simulated Net F/T sensor and ft-acquisition as real processes exchanging real
//! RDT datagrams on loopback: wrenches at 200 Hz on sensors/ft equal to the sensor's known
//! reading within its noise, with and without software bias; malformed and foreign
//! datagrams refused and counted on both sides while both keep running; the stream asked
//! for again after robot-sim restarts, and stopped when ft-acquisition ends.

use crate::common;

use std::net::UdpSocket;
use std::process::{Command as Process, Stdio};
use std::time::{Duration, Instant};

use common::*;
use ipc_types::services::FT;
use ipc_types::Wrench;
use teleimp_netft::{Command, Record, Request};
use teleimp_runtime::{Context, Subscriber};

const FT_ACQUISITION: &str = env!("CARGO_BIN_EXE_ft-acquisition");

/// The simulated sensor of this test: no contact at the start posture (the peg 5 cm above
/// the hole), so it reads its bias plus noise.
const BIAS_FORCE: [f64; 3] = [2.5, -1.25, 4.0];
const BIAS_TORQUE: [f64; 3] = [0.06, -0.03, 0.02];
const NOISE_FORCE: f64 = 0.05;
const NOISE_TORQUE: f64 = 0.002;

fn spawn(binary: &str, name: &str, args: &[&str]) -> Guard {
    Guard {
        child: Process::new(binary)
            .args(args)
            .stdin(Stdio::null())
            .spawn()
            .unwrap(),
        name: name.into(),
    }
}

fn collect(sub: &Subscriber<Wrench>, duration: Duration) -> Vec<Wrench> {
    let mut out = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < duration {
        std::thread::sleep(Duration::from_millis(20));
        sub.receive_all(|w| out.push(*w)).unwrap();
    }
    out
}

/// Every sample within `tol` of (force, torque) per axis; the means within `mean_tol`.
fn assert_reads(
    samples: &[Wrench],
    force: [f64; 3],
    torque: [f64; 3],
    tol: (f64, f64),
    mean_tol: (f64, f64),
) {
    assert!(!samples.is_empty());
    let mut mean = [0.0; 6];
    for w in samples {
        for i in 0..3 {
            assert!(
                (w.force[i] - force[i]).abs() < tol.0,
                "force {:?}, expected {force:?}",
                w.force
            );
            assert!(
                (w.torque[i] - torque[i]).abs() < tol.1,
                "torque {:?}, expected {torque:?}",
                w.torque
            );
            mean[i] += w.force[i] / samples.len() as f64;
            mean[3 + i] += w.torque[i] / samples.len() as f64;
        }
    }
    println!("mean of {} samples: {mean:?}", samples.len());
    for i in 0..3 {
        assert!((mean[i] - force[i]).abs() < mean_tol.0, "mean {mean:?}");
        assert!(
            (mean[3 + i] - torque[i]).abs() < mean_tol.1,
            "mean {mean:?}"
        );
    }
}

#[test]
fn netft_rdt_between_robot_sim_and_ft_acquisition() {
    let prefix = unique_prefix("netft");
    let tmp = TempDir::new(&prefix);
    let config = tmp.0.join("robot-sim.toml");
    std::fs::write(
        &config,
        format!(
            "[netft]\nbias_force = {BIAS_FORCE:?}\nbias_torque = {BIAS_TORQUE:?}\n\
             noise_force = {NOISE_FORCE}\nnoise_torque = {NOISE_TORQUE}\nseed = 3\n"
        ),
    )
    .unwrap();
    // robot-sim's FRI measurements go to a socket that never answers: the robot stays in
    // monitor mode, held where it starts.
    let fri_sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let fri_remote = fri_sink.local_addr().unwrap().to_string();
    let rdt_port = free_udp_port();
    let rdt_addr = format!("127.0.0.1:{rdt_port}");
    let local_port = free_udp_port();
    let robot_args = [
        "--prefix",
        &prefix,
        "--remote",
        &fri_remote,
        "--config",
        config.to_str().unwrap(),
        "--netft-port",
        &rdt_port.to_string(),
    ]
    .map(str::to_string);
    let robot_args: Vec<&str> = robot_args.iter().map(String::as_str).collect();
    let local = local_port.to_string();
    let ft_args = [
        "--prefix",
        &prefix,
        "--netft-addr",
        &rdt_addr,
        "--local-port",
        &local,
    ];

    let mut obs = Observer::new(&prefix);
    let mut robot = spawn(ROBOT_SIM, "robot-sim", &robot_args);
    obs.wait_for("robot-sim", Duration::from_secs(15), |_| true);
    let mut ft = spawn(FT_ACQUISITION, "ft-acquisition", &ft_args);
    obs.wait_for("ft-acquisition", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::FtCounters>().samples > 20
    });
    let ctx =
        Context::without_signal_handler(&format!("test-netft-{}", std::process::id()), &prefix)
            .unwrap();
    let sub: Subscriber<Wrench> = ctx.subscriber(&FT).unwrap();

    // 1. Samples at 200 Hz reading the bias, within the noise of a mean of ~5 records.
    let h0 = obs.fresh("ft-acquisition");
    let samples = collect(&sub, Duration::from_secs(1));
    let h1 = obs.fresh("ft-acquisition");
    let rate = (h1.counters_as::<ipc_types::FtCounters>().samples
        - h0.counters_as::<ipc_types::FtCounters>().samples) as f64
        * 1e9
        / (h1.header.stamp_ns - h0.header.stamp_ns) as f64;
    println!(
        "{} samples collected; {rate:.1} Hz by the heartbeats; counters {:?}",
        samples.len(),
        h1.counters_as::<ipc_types::FtCounters>()
    );
    assert!(
        (100.0..=205.0).contains(&rate),
        "{rate} Hz is not about 200 Hz"
    );
    assert!(samples.len() >= 100, "{} samples", samples.len());
    assert_reads(
        &samples,
        BIAS_FORCE,
        BIAS_TORQUE,
        (0.25, 0.01),
        (0.02, 0.001),
    );
    for pair in samples.windows(2) {
        assert_eq!(pair[1].header.seq, pair[0].header.seq + 1);
        assert!(pair[1].header.origin_ns > pair[0].header.origin_ns);
    }
    for w in &samples {
        assert!(w.header.origin_ns <= w.header.stamp_ns);
    }
    assert_eq!(
        h1.counters_as::<ipc_types::FtCounters>().gaps,
        0,
        "records lost"
    );
    assert_eq!(h1.counters_as::<ipc_types::FtCounters>().bad, 0);
    assert_eq!(h1.counters_as::<ipc_types::FtCounters>().reordered, 0);
    assert!(
        h1.counters_as::<ipc_types::FtCounters>().records
            >= h1.counters_as::<ipc_types::FtCounters>().samples
    );

    // 2. Malformed requests to robot-sim's RDT port are counted and ignored.
    let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
    let before = obs.fresh("robot-sim");
    let mut bad_header = Request::new(Command::StartRealTime).encode();
    bad_header[0..2].copy_from_slice(&[0xab, 0xcd]);
    let mut unknown = Request::new(Command::StartRealTime).encode();
    unknown[2..4].copy_from_slice(&[0x00, 0x99]);
    let garbage: Vec<u8> = (0..100u32).map(|i| (i * 37 % 251) as u8).collect();
    let multi_unit = Request::new(Command::StartMultiUnit).encode();
    let malformed: [&[u8]; 5] = [
        &[0x12, 0x34, 0x00],
        &bad_header,
        &unknown,
        &garbage,
        &multi_unit,
    ];
    for d in malformed {
        probe.send_to(d, &rdt_addr).unwrap();
    }
    let after = obs.wait_for("robot-sim", Duration::from_secs(5), |h| {
        h.counters_as::<ipc_types::RobotSimCounters>()
            .netft_bad_requests
            >= before
                .counters_as::<ipc_types::RobotSimCounters>()
                .netft_bad_requests
                + 5
    });
    assert_eq!(
        after
            .counters_as::<ipc_types::RobotSimCounters>()
            .netft_bad_requests,
        before
            .counters_as::<ipc_types::RobotSimCounters>()
            .netft_bad_requests
            + 5
    );
    assert_eq!(
        after
            .counters_as::<ipc_types::RobotSimCounters>()
            .netft_requests,
        before
            .counters_as::<ipc_types::RobotSimCounters>()
            .netft_requests
    );
    let records = obs
        .fresh("ft-acquisition")
        .counters_as::<ipc_types::FtCounters>()
        .records;
    let h = obs.wait_for("ft-acquisition", Duration::from_secs(5), |h| {
        h.counters_as::<ipc_types::FtCounters>().records > records + 100
    });
    assert_eq!(
        h.counters_as::<ipc_types::FtCounters>().gaps,
        0,
        "the stream was disturbed"
    );
    assert!(alive(robot.pid() as u64) && alive(ft.pid() as u64));

    // 3. Datagrams from a foreign socket to ft-acquisition are refused, and not used: this
    // record would read 1000 N.
    let foreign = Record {
        rdt_sequence: 1 << 31,
        counts: [1_000_000_000; 6],
        ..Default::default()
    };
    let ft_local = format!("127.0.0.1:{local_port}");
    probe.send_to(&foreign.encode(), &ft_local).unwrap();
    probe.send_to(&[1, 2, 3, 4, 5], &ft_local).unwrap();
    let h = obs.wait_for("ft-acquisition", Duration::from_secs(5), |h| {
        h.counters_as::<ipc_types::FtCounters>().bad >= 2
    });
    assert_eq!(h.counters_as::<ipc_types::FtCounters>().bad, 2);
    let samples = collect(&sub, Duration::from_millis(300));
    assert_reads(
        &samples,
        BIAS_FORCE,
        BIAS_TORQUE,
        (0.25, 0.01),
        (0.1, 0.005),
    );
    let h = obs.fresh("ft-acquisition");
    assert_eq!(
        (
            h.counters_as::<ipc_types::FtCounters>().gaps,
            h.counters_as::<ipc_types::FtCounters>().reordered
        ),
        (0, 0),
        "the foreign record disturbed the sequence accounting"
    );

    // 4. robot-sim restarts: ft-acquisition publishes nothing meanwhile, asks for the
    // stream again, and the new stream (numbered from 1 again) is not a gap.
    let status = robot
        .stop(Duration::from_secs(10))
        .expect("robot-sim stopped");
    assert!(status.success(), "robot-sim ended with {status:?}");
    let silent = obs.wait_for("ft-acquisition", Duration::from_secs(5), |h| {
        h.counters_as::<ipc_types::FtCounters>().restarts >= 1
    });
    let robot = spawn(ROBOT_SIM, "robot-sim", &robot_args);
    let back = obs.wait_for("ft-acquisition", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::FtCounters>().records
            > silent.counters_as::<ipc_types::FtCounters>().records + 100
    });
    println!(
        "after the restart: counters {:?}",
        back.counters_as::<ipc_types::FtCounters>()
    );
    assert!(
        back.counters_as::<ipc_types::FtCounters>().stale
            > h1.counters_as::<ipc_types::FtCounters>().stale
    );
    assert_eq!(back.counters_as::<ipc_types::FtCounters>().gaps, 0);
    assert_eq!(back.counters_as::<ipc_types::FtCounters>().reordered, 0);
    drop(collect(&sub, Duration::from_millis(50)));

    // 5. ft-acquisition stops the stream when it ends.
    let status = ft
        .stop(Duration::from_secs(10))
        .expect("ft-acquisition stopped");
    assert!(status.success(), "ft-acquisition ended with {status:?}");
    obs.fresh("robot-sim");
    let a = obs.fresh("robot-sim");
    let b = obs.fresh("robot-sim");
    assert_eq!(
        a.counters_as::<ipc_types::RobotSimCounters>().netft_records,
        b.counters_as::<ipc_types::RobotSimCounters>().netft_records,
        "robot-sim still streams"
    );

    // 6. With --bias the reading is relative to the load at the request: about zero, off
    // by the noise of the one reading the bias was taken from.
    let mut ft_args = ft_args.to_vec();
    ft_args.push("--bias");
    let ft = spawn(FT_ACQUISITION, "ft-acquisition", &ft_args);
    obs.wait_for("ft-acquisition", Duration::from_secs(15), |h| {
        h.counters_as::<ipc_types::FtCounters>().samples > 20 && h.pid == ft.pid() as u64
    });
    sub.receive_all(|_| {}).unwrap();
    let samples = collect(&sub, Duration::from_millis(600));
    assert!(samples.len() >= 50, "{} samples", samples.len());
    assert_reads(
        &samples,
        [0.0; 3],
        [0.0; 3],
        (0.4, 0.015),
        (5.0 * NOISE_FORCE, 5.0 * NOISE_TORQUE),
    );
    let h = obs.fresh("ft-acquisition");
    assert_eq!(
        (
            h.counters_as::<ipc_types::FtCounters>().gaps,
            h.counters_as::<ipc_types::FtCounters>().bad
        ),
        (0, 0)
    );

    drop((sub, ctx));
    for mut g in [ft, robot] {
        let status = g.stop(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "{}: {status:?}",
            g.name
        );
    }
    drop(obs);
    assert_eq!(
        leftover_iceoryx_files(&prefix),
        Vec::<std::path::PathBuf>::new()
    );
}
