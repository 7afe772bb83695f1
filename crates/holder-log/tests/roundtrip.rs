//! Round trip: records of every kind written with each compression come back bit for bit, with
//! the preamble (URDF, configuration, name tables, snapshot) intact.

mod common;

use common::*;
use holder_log::*;
use std::collections::BTreeMap;

fn round_trip(compression: Compression) {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut config = config(dir.path(), "run");
    config.compression = compression;
    // Small chunks, so the file holds many of them.
    config.chunk_max_bytes = 64 * 1024;
    let (pushed, summary) = write_log(config, 3000, 7);
    assert_eq!(summary.files.len(), 1);
    assert_eq!(summary.dropped, 0);
    // Every record, plus the URDF and the snapshot of the preamble.
    assert_eq!(summary.written, pushed.len() as u64 + 2);

    let reader = LogReader::open(&summary.files[0]).expect("opens");
    let recovery = reader.recovery();
    assert!(recovery.complete, "{recovery:?}");
    assert!(reader.warnings().is_empty(), "{:?}", reader.warnings());
    assert_eq!(recovery.messages_recovered, pushed.len() as u64 + 2);

    // Per topic, the records come back in push order with identical bits.
    let mut expected: BTreeMap<&str, Vec<Vec<u64>>> = BTreeMap::new();
    for r in &pushed {
        expected
            .entry(codec::topic_of(r))
            .or_default()
            .push(bits(r));
    }
    let mut got: BTreeMap<&str, Vec<Vec<u64>>> = BTreeMap::new();
    let mut last_time = 0;
    for item in reader.records() {
        let (m, r) = item.expect("decodes");
        assert!(m.log_time >= last_time, "messages out of log-time order");
        last_time = m.log_time;
        assert_eq!(m.log_time, r.time_ns());
        if m.topic == msg::topic::CONTROLLER_SNAPSHOT {
            continue;
        }
        got.entry(codec::topic_of(&r)).or_default().push(bits(&r));
    }
    assert_eq!(
        expected.keys().collect::<Vec<_>>(),
        got.keys().collect::<Vec<_>>()
    );
    for (topic, want) in &expected {
        let have = &got[topic];
        assert_eq!(want.len(), have.len(), "{topic}");
        for (i, (w, h)) in want.iter().zip(have).enumerate() {
            assert_eq!(w, h, "{topic} message {i} differs");
        }
    }

    // The preamble.
    let h = header(b"initial state");
    assert_eq!(
        reader.urdf().expect("decodes").as_deref(),
        Some(h.urdf.as_str())
    );
    assert_eq!(reader.config_toml(), Some(h.config_toml.as_str()));
    assert_eq!(reader.joint_names(), h.joint_names);
    assert_eq!(reader.frame_names(), h.frame_names);
    assert_eq!(
        reader
            .metadata("holder.run")
            .and_then(|m| m.get("scenario"))
            .map(String::as_str),
        Some("push-x")
    );
    let snapshot = reader.snapshot().expect("decodes").expect("present");
    assert_eq!(snapshot.data(), b"initial state");

    // Schemas as ROS tools expect them.
    let joint_states = reader
        .channels()
        .values()
        .find(|c| c.topic == "/joint_states")
        .expect("channel");
    assert_eq!(joint_states.schema_name, "sensor_msgs/msg/JointState");
    assert_eq!(joint_states.schema_encoding, "ros2msg");
    assert_eq!(joint_states.message_encoding, "cdr");
    reader.verify_schemas().expect("schemas match");

    // Joint names are resolved on the logging thread.
    let first = reader.messages_on("/joint_states").next().expect("one");
    match first.decode().expect("decodes") {
        msg::Decoded::JointState(js) => assert_eq!(js.name, h.joint_names),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn zstd_round_trip_is_bit_exact() {
    round_trip(Compression::Zstd);
}

#[test]
fn lz4_round_trip_is_bit_exact() {
    round_trip(Compression::Lz4);
}

#[test]
fn uncompressed_round_trip_is_bit_exact() {
    round_trip(Compression::None);
}

#[test]
fn compression_shrinks_the_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let size = |compression| {
        let mut c = config(dir.path(), &format!("{compression:?}"));
        c.compression = compression;
        let (_, s) = write_log(c, 500, 1);
        std::fs::metadata(&s.files[0]).expect("file").len()
    };
    let none = size(Compression::None);
    let zstd = size(Compression::Zstd);
    // The generator's random bit patterns do not compress much; names and headers do.
    assert!(zstd < none, "zstd {zstd} bytes, uncompressed {none} bytes");
}

#[test]
fn bad_configuration_is_refused_before_starting() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "x");
    c.chunk_max_duration = std::time::Duration::from_secs(2);
    assert!(matches!(
        Logger::start(c, header(b"")),
        Err(LogError::Config(_))
    ));
    let missing = LoggerConfig::new(dir.path().join("no/such/folder"), "x");
    assert!(matches!(
        Logger::start(missing, header(b"")),
        Err(LogError::Io { .. })
    ));
}

#[test]
fn a_foreign_schema_on_a_known_topic_is_reported() {
    // A file written with mcap directly, with another type on /joint_states.
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("foreign.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&path).expect("create"),
    ))
    .expect("writer");
    let schema = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        .expect("schema");
    let channel = w
        .add_channel(schema, "/joint_states", "cdr", &Default::default())
        .expect("channel");
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 1,
            log_time: 1,
            publish_time: 1,
        },
        &[0, 1, 0, 0, 1, 0, 0, 0, 0],
    )
    .expect("message");
    w.finish().expect("finish");
    drop(w);
    let reader = LogReader::open(&path).expect("opens");
    assert!(reader.recovery().complete);
    let err = reader.verify_schemas().expect_err("mismatch");
    assert!(
        matches!(err, LogError::SchemaMismatch { ref topic, .. } if topic == "/joint_states"),
        "{err}"
    );
}

#[test]
fn pushes_after_finish_are_refused_not_queued() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), "closed"), header(b"")).expect("starts");
    let mut g = Gen::new(1);
    let recs = records_at(&mut g, 1, 1_000_000);
    handle.push(recs[0]).expect("accepted while running");
    let summary = logger.finish().expect("finishes");
    assert_eq!(summary.written, 3);
    assert_eq!(handle.push(recs[0]), Err(PushError::Closed));
    assert_eq!(handle.push(recs[1]), Ok(()));
    assert_eq!(handle.health().refused, 1);
    assert_eq!(handle.health().dropped, 1);
}
