//! The real `holder-ft` process: streams from a sensor played by [`RdtServer`], publishes on an
//! isolated iceoryx2 instance, stops the sensor and exits 0 on SIGTERM; bad arguments give a
//! one-line error and a non-zero exit code.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use holder_ft::{RdtRecord, RdtServer, ServerEvent};
use holder_msgs::{Ipc, IpcConfig, WrenchSample};

const BIN: &str = env!("CARGO_BIN_EXE_holder-ft");

#[test]
fn streams_publishes_and_stops_cleanly_on_sigterm() {
    let root = tempfile::tempdir().unwrap();
    let _cleanup = holder_msgs::InstanceCleanup::new(root.path());
    let mut server = RdtServer::bind("127.0.0.1:0").unwrap();
    let ipc = Ipc::open(IpcConfig::isolated(root.path(), "bin", "controller")).unwrap();
    let mut wrench = ipc
        .subscriber::<WrenchSample>(&ipc.names().wrench())
        .unwrap();

    let mut child = Command::new(BIN)
        .args(["--sensor", &server.local_addr().unwrap().to_string()])
        .args(["--counts-per-force", "1000", "--counts-per-torque", "2000"])
        .args(["--prefix", "bin", "--silence-ms", "5000"])
        .arg("--iceoryx-root")
        .arg(root.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    let deadline = Instant::now() + Duration::from_secs(10);
    while !server.is_streaming() {
        assert!(Instant::now() < deadline, "no start request from holder-ft");
        server.poll().unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    // Send until the subscriber sees a sample (the driver's publisher may connect after the
    // first records went out).
    let mut got = None;
    let mut seq = 0;
    while got.is_none() {
        assert!(Instant::now() < deadline, "no wrench sample from holder-ft");
        seq += 1;
        let record = RdtRecord {
            rdt_sequence: seq,
            ft_sequence: seq,
            status: 0,
            counts: [9_810, -500, 0, 100, 0, -3_000],
        };
        server.send_record(&record).unwrap();
        got = wrench.wait(Duration::from_millis(20)).unwrap();
    }
    let got = got.unwrap();
    assert_eq!(got.force, [9.81, -0.5, 0.0]);
    assert_eq!(got.torque, [0.05, 0.0, -1.5]);

    // SAFETY: plain kill(2) on the child's pid.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "holder-ft did not exit on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    assert!(status.success(), "exit {status:?}; stdout: {stdout}");
    assert!(stdout.contains("listening on udp 127.0.0.1:"), "{stdout}");
    assert!(stdout.contains("publishing on bin/wrench"), "{stdout}");
    assert!(stdout.contains("stopped; published"), "{stdout}");

    let mut events = Vec::new();
    while !events.iter().any(|e| matches!(e, ServerEvent::Stop { .. })) {
        assert!(Instant::now() < deadline, "no stop request: {events:?}");
        events.extend(server.poll().unwrap());
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn bad_arguments_give_one_line_and_a_non_zero_exit() {
    for args in [
        vec!["--sensor", "not-an-address"],
        vec!["--counts-per-force", "-3"],
        vec!["--silence-ms", "0"],
        vec!["--prefix", "two words"],
        vec!["--force-range", "290,290"],
        vec!["--no-such-flag"],
    ] {
        let out = Command::new(BIN).args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("holder-ft: "), "{args:?}: {stderr}");
    }
}

/// Measures the latency from a record leaving the sensor's socket to the wrench sample reaching
/// a subscriber, through the real process (UDP, driver wake-up, iceoryx2 publish and event).
#[test]
fn record_to_sample_latency_through_the_process() {
    let root = tempfile::tempdir().unwrap();
    let _cleanup = holder_msgs::InstanceCleanup::new(root.path());
    let mut server = RdtServer::bind("127.0.0.1:0").unwrap();
    let ipc = Ipc::open(IpcConfig::isolated(root.path(), "lat", "controller")).unwrap();
    let mut wrench = ipc
        .subscriber::<WrenchSample>(&ipc.names().wrench())
        .unwrap();
    let mut child = Command::new(BIN)
        .args(["--sensor", &server.local_addr().unwrap().to_string()])
        .args(["--prefix", "lat", "--silence-ms", "5000"])
        .arg("--iceoryx-root")
        .arg(root.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !server.is_streaming() {
        assert!(Instant::now() < deadline);
        server.poll().unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    // Warm up until samples flow.
    let mut seq = 0u32;
    loop {
        assert!(Instant::now() < deadline, "no samples");
        seq += 1;
        server
            .send_record(&RdtRecord {
                rdt_sequence: seq,
                ..RdtRecord::default()
            })
            .unwrap();
        if wrench.wait(Duration::from_millis(20)).unwrap().is_some() {
            break;
        }
    }
    while wrench.recv().unwrap().is_some() {}

    const N: usize = 1000;
    let mut latencies_us = Vec::with_capacity(N);
    for _ in 0..N {
        seq += 1;
        let sent = Instant::now();
        server
            .send_record(&RdtRecord {
                rdt_sequence: seq,
                ..RdtRecord::default()
            })
            .unwrap();
        let got = wrench
            .wait(Duration::from_secs(1))
            .unwrap()
            .expect("sample lost");
        latencies_us.push(sent.elapsed().as_secs_f64() * 1e6);
        assert_eq!(got.rdt_sequence, seq);
        assert_eq!(got.flags, 0);
        // Pace at about 1 kHz, the simulator's default rate.
        while sent.elapsed() < Duration::from_millis(1) {
            std::hint::spin_loop();
        }
    }
    // SAFETY: plain kill(2) on the child's pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert!(child.wait().unwrap().success());

    latencies_us.sort_by(f64::total_cmp);
    let p = |q: f64| latencies_us[((N - 1) as f64 * q) as usize];
    println!(
        "record-to-sample latency over {N} samples: p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        p(0.5),
        p(0.99),
        latencies_us[N - 1]
    );
    // A loose bound for a shared two-core test machine; the figure itself is the report.
    assert!(p(0.5) < 2_000.0, "median {} us", p(0.5));
}
