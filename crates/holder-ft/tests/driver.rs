//! The driver against a sensor played by [`RdtServer`] on loopback, publishing through real
//! iceoryx2 in an isolated instance.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use holder_ft::driver::DropReason;
use holder_ft::{
    Calibration, DriverConfig, FtDriver, PollOutcome, RdtCommand, RdtRecord, RdtServer, ServerEvent,
};
use holder_msgs::{Ipc, IpcConfig, Subscriber, WrenchSample, wrench_flags};

/// Fields drop in order: the iceoryx2 ports and nodes before their root directory.
struct Rig {
    server: RdtServer,
    driver: FtDriver,
    wrench: Subscriber<WrenchSample>,
    _ipc: Ipc,
    // Dropped after the handles above and before the folder (fields drop in order).
    _cleanup: holder_msgs::InstanceCleanup,
    _root: tempfile::TempDir,
}

fn rig(silence: Duration) -> Rig {
    let root = tempfile::tempdir().unwrap();
    let server = RdtServer::bind("127.0.0.1:0").unwrap();
    let ipc = Ipc::open(IpcConfig::isolated(root.path(), "ft", "controller")).unwrap();
    let wrench = ipc
        .subscriber::<WrenchSample>(&ipc.names().wrench())
        .unwrap();
    let mut config = DriverConfig::new(
        server.local_addr().unwrap(),
        Calibration::new(1.0e6, 5.0e5).unwrap(),
        IpcConfig::isolated(root.path(), "ft", "holder-ft"),
    );
    config.silence_timeout = silence;
    config.restart_interval = silence;
    config.saturation_counts = [100_000_000; 6];
    let driver = FtDriver::new(config).unwrap();
    let mut rig = Rig {
        server,
        driver,
        wrench,
        _ipc: ipc,
        _cleanup: holder_msgs::InstanceCleanup::new(root.path()),
        _root: root,
    };
    let events = server_events(&mut rig.server, 1);
    assert_eq!(
        events,
        vec![ServerEvent::StartStreaming {
            client: rig.driver.local_addr().unwrap(),
            command: RdtCommand::Realtime,
            sample_count: 0
        }]
    );
    rig
}

fn server_events(server: &mut RdtServer, n: usize) -> Vec<ServerEvent> {
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut events = Vec::new();
    while events.len() < n && Instant::now() < deadline {
        events.extend(server.poll().unwrap());
        std::thread::sleep(Duration::from_millis(1));
    }
    events
}

/// Polls the driver until something other than `Idle` happens.
fn next(driver: &mut FtDriver) -> PollOutcome {
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        match driver.poll_once().unwrap() {
            PollOutcome::Idle if Instant::now() < deadline => continue,
            other => return other,
        }
    }
}

fn record(seq: u32, counts: [i32; 6]) -> RdtRecord {
    RdtRecord {
        rdt_sequence: seq,
        ft_sequence: seq * 7,
        status: 0,
        counts,
    }
}

fn publish(rig: &mut Rig, rec: RdtRecord) -> WrenchSample {
    assert!(rig.server.send_record(&rec).unwrap());
    match next(&mut rig.driver) {
        PollOutcome::Published(s) => s,
        other => panic!("expected a published sample, got {other:?}"),
    }
}

#[test]
fn counts_arrive_as_si_values_on_the_wrench_service() {
    let mut rig = rig(Duration::from_secs(10));
    // 1e6 counts per N and 5e5 counts per N m.
    let rec = record(
        1,
        [1_500_000, -2_000_000, 9_810_000, 100_000, -250_000, 50_000],
    );
    publish(&mut rig, rec);
    let got = rig.wrench.recv().unwrap().expect("no wrench sample");
    assert_eq!(got.force, [1.5, -2.0, 9.81]);
    assert_eq!(got.torque, [0.2, -0.5, 0.1]);
    assert_eq!(got.counts, rec.counts);
    assert_eq!((got.rdt_sequence, got.ft_sequence, got.flags), (1, 7, 0));
    assert_eq!(got.header.seq, 1);
    let now = holder_msgs::monotonic_ns();
    assert!(got.header.stamp_ns <= now && now - got.header.stamp_ns < 1_000_000_000);

    publish(&mut rig, record(2, [0; 6]));
    let got = rig.wrench.recv().unwrap().unwrap();
    assert_eq!((got.header.seq, got.rdt_sequence), (2, 2));
    assert_eq!(rig.driver.stats().published, 2);
}

#[test]
fn gaps_duplicates_and_reordering_are_flagged_and_counted() {
    let mut rig = rig(Duration::from_secs(10));
    publish(&mut rig, record(1, [0; 6]));
    publish(&mut rig, record(2, [0; 6]));
    // 3 and 4 are lost.
    let s = publish(&mut rig, record(5, [0; 6]));
    assert!(s.has(wrench_flags::GAP));
    assert_eq!(s.lost_total, 2);

    // 5 again is a duplicate: dropped, and the next sample says so.
    assert!(rig.server.send_record(&record(5, [1; 6])).unwrap());
    assert_eq!(
        next(&mut rig.driver),
        PollOutcome::Dropped {
            rdt_sequence: 5,
            reason: DropReason::Duplicate
        }
    );
    let s = publish(&mut rig, record(6, [0; 6]));
    assert_eq!(s.flags, wrench_flags::DUPLICATE_DROPPED);
    assert_eq!(s.duplicates_total, 1);

    // 8 overtakes 7: 8 shows a gap of one, 7 is dropped as older.
    let s = publish(&mut rig, record(8, [0; 6]));
    assert_eq!((s.flags, s.lost_total), (wrench_flags::GAP, 3));
    assert!(rig.server.send_record(&record(7, [0; 6])).unwrap());
    assert_eq!(
        next(&mut rig.driver),
        PollOutcome::Dropped {
            rdt_sequence: 7,
            reason: DropReason::Older
        }
    );
    let s = publish(&mut rig, record(9, [0; 6]));
    assert_eq!(s.flags, wrench_flags::REORDERED_DROPPED);
    assert_eq!((s.reordered_total, s.lost_total), (1, 3));

    let st = rig.driver.stats();
    assert_eq!((st.received, st.published), (8, 6));
    assert_eq!((st.lost, st.duplicates, st.reordered), (3, 1, 1));
    // Only published samples reach the subscriber: the newest of them is 9.
    let latest = rig.wrench.drain_latest().unwrap().unwrap();
    assert_eq!(latest.rdt_sequence, 9);
}

#[test]
fn bad_status_and_saturation_are_flagged() {
    let mut rig = rig(Duration::from_secs(10));
    let mut rec = record(1, [0; 6]);
    rec.status = 0x8000_0000;
    let s = publish(&mut rig, rec);
    assert_eq!(s.flags, wrench_flags::BAD_STATUS);
    assert_eq!(s.status_word, 0x8000_0000);
    // The limit is 100,000,000 counts: one count below is fine, the limit itself saturates.
    let s = publish(&mut rig, record(2, [0, 0, -99_999_999, 0, 0, 0]));
    assert_eq!(s.flags, 0);
    let s = publish(&mut rig, record(3, [0, 0, 0, 0, -100_000_000, 0]));
    assert_eq!(s.flags, wrench_flags::SATURATED);
    let s = publish(&mut rig, record(4, [i32::MIN, 0, 0, 0, 0, 0]));
    assert_eq!(s.flags, wrench_flags::SATURATED);
}

#[test]
fn packets_from_another_port_or_malformed_are_refused() {
    let mut rig = rig(Duration::from_secs(10));
    let intruder = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = rig.driver.local_addr().unwrap();
    intruder
        .send_to(&record(1, [5_000_000; 6]).encode(), target)
        .unwrap();
    assert_eq!(
        next(&mut rig.driver),
        PollOutcome::Foreign {
            from: intruder.local_addr().unwrap()
        }
    );
    for len in [0usize, 35, 37, 100] {
        assert!(rig.server.send_raw(&vec![0xEE; len]).unwrap());
        assert_eq!(next(&mut rig.driver), PollOutcome::Malformed { len });
    }
    let st = rig.driver.stats();
    assert_eq!((st.foreign, st.malformed, st.published), (1, 4, 0));
    assert!(rig.wrench.recv().unwrap().is_none());
    // The genuine sensor is still accepted, with no gap counted from the intruder's numbers.
    let s = publish(&mut rig, record(1, [1_000_000, 0, 0, 0, 0, 0]));
    assert_eq!((s.force[0], s.flags), (1.0, 0));
}

#[test]
fn silence_is_detected_and_streaming_re_requested() {
    let silence = Duration::from_millis(30);
    let mut rig = rig(silence);
    publish(&mut rig, record(41, [0; 6]));
    let t0 = Instant::now();
    let outcome = next(&mut rig.driver);
    let detected_after = t0.elapsed();
    assert!(
        matches!(
            outcome,
            PollOutcome::Silent {
                requested: true,
                ..
            }
        ),
        "{outcome:?}"
    );
    assert!(detected_after >= silence, "{detected_after:?}");
    assert!(detected_after < silence * 4, "{detected_after:?}");
    assert!(rig.driver.is_silent());
    assert_eq!(rig.driver.stats().silences, 1);
    // The sensor sees a new start request.
    let events = server_events(&mut rig.server, 1);
    assert!(
        matches!(
            events[..],
            [ServerEvent::StartStreaming {
                sample_count: 0,
                ..
            }]
        ),
        "{events:?}"
    );
    // It keeps re-requesting while silent.
    let deadline = Instant::now() + Duration::from_secs(2);
    while rig.driver.stats().start_requests < 3 {
        assert!(Instant::now() < deadline);
        rig.driver.poll_once().unwrap();
    }
    // A restarted sensor numbers from 1 again; that is accepted and flagged.
    let s = publish(&mut rig, record(1, [0; 6]));
    assert_eq!(s.flags, wrench_flags::STALE_RESTART);
    assert!(!rig.driver.is_silent());
    let s = publish(&mut rig, record(2, [0; 6]));
    assert_eq!(s.flags, 0);
}

#[test]
fn a_frozen_sensor_is_handled_as_silent() {
    let silence = Duration::from_millis(30);
    let mut rig = rig(silence);
    publish(&mut rig, record(3, [7; 6]));
    let t0 = Instant::now();
    let mut silent = false;
    while t0.elapsed() < Duration::from_secs(2) {
        rig.server.send_record(&record(3, [7; 6])).unwrap();
        if let PollOutcome::Silent { .. } = rig.driver.poll_once().unwrap() {
            silent = true;
            break;
        }
    }
    assert!(silent, "a frozen stream was never reported");
    assert!(rig.driver.stats().duplicates > 0);
    assert_eq!(rig.driver.stats().published, 1);
}

#[test]
fn shutdown_sends_stop() {
    let mut rig = rig(Duration::from_secs(10));
    rig.driver.shutdown().unwrap();
    let events = server_events(&mut rig.server, 1);
    assert!(
        matches!(events[..], [ServerEvent::Stop { .. }]),
        "{events:?}"
    );
    assert!(!rig.server.is_streaming());
}
