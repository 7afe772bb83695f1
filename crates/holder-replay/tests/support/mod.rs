//! Shared helpers of the replay tests: the shipped model, daemon-like session logs, and a
//! rewriter that copies a log record by record with a change.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use holder_log::{LogHeader, LogReader, Logger, LoggerConfig, Record, SnapshotRecord};
use holder_replay::synthetic::{Session, write_session};

/// The shipped RA605-710 model.
pub fn urdf() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/ra605_710.urdf");
    std::fs::read_to_string(path).expect("the shipped model is readable")
}

/// A co-working session of `cycles` cycles, logged into `dir`.
pub fn session_log(dir: &Path, name: &str, cycles: u64) -> PathBuf {
    write_session(dir, name, &Session::new(&urdf(), cycles)).expect("session logged")
}

/// Copies the log at `src` to `dir/name.mcap` with the same header, passing every record
/// through `edit` (return `None` to leave a record out) and optionally replacing the start
/// snapshot.
pub fn rewrite(
    src: &Path,
    dir: &Path,
    name: &str,
    snapshot: Option<SnapshotRecord>,
    mut edit: impl FnMut(Record) -> Option<Record>,
) -> PathBuf {
    let reader = LogReader::open(src).expect("source log");
    let header = LogHeader {
        urdf: reader.urdf().expect("urdf decodes").unwrap_or_default(),
        config_toml: reader.config_toml().unwrap_or_default().to_string(),
        joint_names: reader.joint_names(),
        frame_names: reader.frame_names(),
        metadata: reader
            .metadata("holder.run")
            .map(|m| vec![("holder.run".to_string(), m.clone())])
            .unwrap_or_default(),
        snapshot: snapshot
            .unwrap_or_else(|| reader.snapshot().expect("snapshot").expect("present")),
    };
    let mut config = LoggerConfig::new(dir, name);
    config.chunk_max_bytes = 64 * 1024;
    config.chunk_max_duration = std::time::Duration::from_secs(1);
    config.queue_capacity = 1 << 16;
    let (logger, handle) = Logger::start(config, header).expect("logger");
    for item in reader.records() {
        let (_, record) = item.expect("record decodes");
        if matches!(record, Record::Snapshot(_)) {
            continue;
        }
        if let Some(r) = edit(record) {
            handle.push(r).expect("pushed");
        }
    }
    drop(handle);
    logger.finish().expect("finished").files[0].clone()
}

/// The byte offsets of the top-level chunk records of an MCAP file.
pub fn chunk_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes")) as usize;
        if op == 0x06 {
            out.push(pos);
        }
        if op == 0x02 {
            break;
        }
        pos += 9 + len;
    }
    out
}

/// The position of the last occurrence of `needle` in `hay`.
pub fn rfind(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).rposition(|w| w == needle)
}

/// The position of the first occurrence of `needle` in `hay`.
pub fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}
