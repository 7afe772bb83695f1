//! Rotation: by log time and by size, each file self-contained (URDF, configuration, name
//! tables, a snapshot) and the files together hold every input exactly once.

mod common;

use common::*;
use holder_log::*;
use std::time::Duration;

fn snapshot_bytes(tick: u64) -> Vec<u8> {
    format!("state after step {tick}").into_bytes()
}

/// Writes `steps` steps with a snapshot after every `every`-th and returns the files.
fn write_rotating(config: LoggerConfig, steps: u64, every: u64) -> Vec<std::path::PathBuf> {
    let (logger, handle) = Logger::start(config, header(&snapshot_bytes(0))).expect("starts");
    let mut g = Gen::new(8);
    for tick in 1..=steps {
        for r in records_at(&mut g, tick, tick * 1_000_000) {
            while handle.push(r).is_err() {
                std::thread::yield_now();
            }
        }
        if tick % every == 0 {
            let snap =
                SnapshotRecord::new(tick * 1_000_000, tick, &snapshot_bytes(tick)).expect("fits");
            while handle.push(Record::Snapshot(snap)).is_err() {
                std::thread::yield_now();
            }
        }
    }
    logger.finish().expect("finishes").files
}

/// Checks that each file stands alone and that the inputs across files are 1..=steps.
fn check_parts(files: &[std::path::PathBuf], steps: u64) -> Vec<u64> {
    let h = header(b"");
    let mut all_ticks = Vec::new();
    let mut first_snapshot_ticks = Vec::new();
    for path in files {
        let reader = LogReader::open(path).expect("opens");
        assert!(reader.recovery().complete, "{}", path.display());
        assert_eq!(
            reader.urdf().expect("decodes").as_deref(),
            Some(h.urdf.as_str())
        );
        assert_eq!(reader.config_toml(), Some(h.config_toml.as_str()));
        assert_eq!(reader.joint_names(), h.joint_names);
        let snap = reader
            .snapshot()
            .expect("decodes")
            .expect("each file has a snapshot");
        assert_eq!(snap.data(), snapshot_bytes(snap.tick).as_slice());
        let ticks: Vec<u64> = reader
            .records()
            .filter_map(|r| match r {
                Ok((_, Record::ControllerInput(i))) => Some(i.tick),
                _ => None,
            })
            .collect();
        // The file's inputs start right after its snapshot: it replays on its own.
        assert_eq!(
            ticks.first().copied(),
            Some(snap.tick + 1),
            "{}",
            path.display()
        );
        first_snapshot_ticks.push(snap.tick);
        all_ticks.extend(ticks);
    }
    assert_eq!(all_ticks, (1..=steps).collect::<Vec<_>>());
    first_snapshot_ticks
}

#[test]
fn rotation_by_log_time_starts_each_file_at_a_snapshot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "timed");
    c.rotate_duration = Some(Duration::from_secs(1));
    let files = write_rotating(c, 3500, 100);
    assert_eq!(files.len(), 4, "{files:?}");
    assert!(files[1].ends_with("timed_0001.mcap"));
    // Steps are 1 ms apart: each part spans 1 s of log time.
    assert_eq!(check_parts(&files, 3500), vec![0, 1000, 2000, 3000]);
}

#[test]
fn rotation_by_size_keeps_files_near_the_limit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let limit = 256 * 1024;
    let mut c = config(dir.path(), "sized");
    c.rotate_bytes = Some(limit);
    c.chunk_max_bytes = 32 * 1024;
    let files = write_rotating(c, 4000, 20);
    assert!(files.len() >= 3, "{files:?}");
    check_parts(&files, 4000);
    for path in &files {
        let size = std::fs::metadata(path).expect("file").len();
        // Up to one chunk, the write buffer and the summary past the limit.
        assert!(
            size < limit + 400 * 1024,
            "{} is {size} bytes",
            path.display()
        );
    }
}
