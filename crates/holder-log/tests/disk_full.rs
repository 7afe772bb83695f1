//! A full disk (a file size limit): the logger reports the failure, `push` keeps returning at
//! once without panicking, and the part already written stays readable.

mod common;

use common::*;
use holder_log::*;
use std::time::{Duration, Instant};

#[test]
fn disk_full_is_reported_push_stays_fast_and_the_log_stays_readable() {
    let dir = tempfile::tempdir().expect("temp dir");
    let limit = 96 * 1024;
    let mut c = config(dir.path(), "full");
    c.file_size_limit = Some(limit);
    c.chunk_max_bytes = 8 * 1024;
    let (logger, handle) = Logger::start(c, header(b"before the disk filled")).expect("starts");
    let mut g = Gen::new(21);
    let mut tick = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while !handle.health().failed {
        assert!(Instant::now() < deadline, "the limit was never hit");
        tick += 1;
        for r in records_at(&mut g, tick, tick * 1_000_000) {
            let _ = handle.push(r);
        }
        if tick % 50 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let status = handle.status();
    let failure = status.failed.clone().expect("failure text");
    assert!(failure.contains("file size limit"), "{failure}");

    // After the failure, critical records are refused at once and droppable ones counted.
    let mut times = Vec::with_capacity(10_000);
    let dropped_before = handle.health().dropped;
    for i in 0..10_000u64 {
        let recs = records_at(&mut g, tick + i, (tick + i) * 1_000_000);
        let t0 = Instant::now();
        let input = handle.push(recs[0]);
        let state = handle.push(recs[1]);
        times.push(t0.elapsed());
        assert_eq!(input, Err(PushError::Failed));
        assert_eq!(state, Ok(()));
    }
    // A push pair is two atomic loads and two counter increments; the slowest one only
    // measures how long the scheduler preempted this thread, so it gets a wide bound that
    // still catches any wait on the disk.
    times.sort_unstable();
    let median = times[times.len() / 2];
    let worst = times[times.len() - 1];
    assert!(
        median < Duration::from_micros(10),
        "median push pair took {median:?}"
    );
    assert!(
        worst < Duration::from_millis(100),
        "slowest push pair took {worst:?}"
    );
    assert!(handle.health().dropped >= dropped_before + 10_000);

    let err = logger.finish().expect_err("a failed logger says so");
    assert!(matches!(err, LogError::Failed(_)));

    let path = &status.files[0];
    let size = std::fs::metadata(path).expect("file").len();
    assert!(size <= limit, "{size} bytes past the {limit}-byte limit");
    let reader = LogReader::open(path).expect("the written part opens");
    assert!(!reader.recovery().complete);
    assert!(
        reader.recovery().messages_recovered > 100,
        "{:?}",
        reader.recovery()
    );
    assert_eq!(
        reader.snapshot().expect("decodes").expect("present").data(),
        b"before the disk filled"
    );
    assert!(reader.records().all(|r| r.is_ok()));
    // The recovered inputs are a gap-free run from the first step.
    let ticks: Vec<u64> = reader
        .records()
        .filter_map(|r| match r {
            Ok((_, Record::ControllerInput(i))) => Some(i.tick),
            _ => None,
        })
        .collect();
    assert!(!ticks.is_empty());
    assert!(ticks.iter().enumerate().all(|(i, &t)| t == i as u64 + 1));
}

#[test]
fn a_removed_log_folder_fails_the_next_rotation_without_crashing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let folder = dir.path().join("logs");
    std::fs::create_dir(&folder).expect("mkdir");
    let mut c = config(&folder, "gone");
    c.rotate_duration = Some(Duration::from_millis(100));
    let (logger, handle) = Logger::start(c, header(b"x")).expect("starts");
    let mut g = Gen::new(2);
    for tick in 1..=50 {
        for r in records_at(&mut g, tick, tick * 1_000_000) {
            handle.push(r).expect("room");
        }
    }
    // Wait until the first part is on disk, then remove the folder under the logger.
    std::thread::sleep(Duration::from_millis(100));
    std::fs::remove_dir_all(&folder).expect("rm");
    for tick in 51..=400 {
        for r in records_at(&mut g, tick, tick * 1_000_000) {
            let _ = handle.push(r);
        }
        if tick % 100 == 0 {
            let snap = SnapshotRecord::new(tick * 1_000_000, tick, b"y").expect("fits");
            let _ = handle.push(Record::Snapshot(snap));
        }
    }
    let t0 = Instant::now();
    while !handle.health().failed {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the removed folder went unnoticed"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(handle.status().failed.expect("text").contains("gone_0001"));
    assert!(logger.finish().is_err());
}

/// A sink that accepts `budget` bytes, then fails every write as a vanished device would.
struct FailingSink {
    inner: std::io::Cursor<Vec<u8>>,
    budget: usize,
    seen: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
}

impl std::io::Write for FailingSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.budget == 0 {
            return Err(std::io::Error::other("device removed"));
        }
        let n = buf.len().min(self.budget);
        self.budget -= n;
        self.seen.lock().unwrap().extend_from_slice(&buf[..n]);
        self.inner.write(&buf[..n])
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl std::io::Seek for FailingSink {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(pos)
    }
}

#[test]
fn an_injected_failing_writer_is_reported_and_what_it_took_reads() {
    let dir = tempfile::tempdir().expect("temp dir");
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let seen_by_sink = seen.clone();
    let mut c = config(dir.path(), "injected");
    c.chunk_max_bytes = 4096;
    c.sink = Some(SinkFactory(std::sync::Arc::new(
        move |_path: &std::path::Path| {
            Ok(Box::new(FailingSink {
                inner: std::io::Cursor::new(Vec::new()),
                budget: 40_000,
                seen: seen_by_sink.clone(),
            }) as Box<dyn LogSink>)
        },
    )));
    let (logger, handle) = Logger::start(c, header(b"i")).expect("starts");
    let mut g = Gen::new(3);
    let mut tick = 0;
    let t0 = Instant::now();
    while !handle.health().failed {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the failure went unnoticed"
        );
        tick += 1;
        for r in records_at(&mut g, tick, tick * 1_000_000) {
            let _ = handle.push(r);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    assert!(
        handle
            .status()
            .failed
            .expect("text")
            .contains("device removed")
    );
    assert!(logger.finish().is_err());
    let bytes = seen.lock().unwrap().clone();
    assert_eq!(bytes.len(), 40_000);
    let reader = LogReader::from_bytes(&bytes, "injected.mcap").expect("readable");
    assert!(reader.recovery().messages_recovered > 0);
    assert!(reader.urdf().expect("decodes").is_some());
}
