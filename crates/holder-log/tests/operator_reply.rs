//! The controller's answers to operator requests (`/operator/reply`): pushed alone between
//! cycles, they come back from a real MCAP file field for field, decode as
//! `holder_msgs/msg/OperatorReply`, and are critical, so one the logger cannot take is an error
//! rather than a silent drop.

mod common;

use common::*;
use holder_log::*;

fn refused_tare(tick: u64) -> OperatorReplyRecord {
    OperatorReplyRecord {
        time_ns: tick * 1_000_000 + 17,
        tick,
        request_seq: 41,
        client_id: 0xDEAD_BEEF_0000_0001,
        action: 8,
        action_name: FixedText::new("Tare"),
        ok: false,
        text: FixedText::new("tare needs a still arm"),
    }
}

#[test]
fn operator_replies_pushed_alone_come_back_bit_exact() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "replies");
    c.chunk_max_bytes = 16 * 1024;
    let (logger, handle) = Logger::start(c, header(b"start")).expect("starts");
    let mut g = Gen::new(12);
    let mut replies = Vec::new();
    for tick in 1..=600u64 {
        let t = tick * 1_000_000;
        let cycle = cycle_at(&mut g, tick, t, tick % 2 == 0);
        while handle.push_cycle(cycle).is_err() {
            std::thread::yield_now();
        }
        // A reply every few steps, as an operator's requests come; one the extreme values.
        let reply = match tick {
            7 => Some(refused_tare(tick)),
            300 => Some(OperatorReplyRecord {
                time_ns: t,
                tick,
                request_seq: u64::MAX,
                client_id: u64::MAX,
                action: u32::MAX,
                action_name: FixedText::new(&"x".repeat(100)),
                ok: true,
                text: FixedText::new(&format!("{}é", "a".repeat(63))),
            }),
            _ if tick.is_multiple_of(23) => Some(operator_reply_at(&mut g, tick, t)),
            _ => None,
        };
        if let Some(reply) = reply {
            handle
                .push(Record::OperatorReply(reply))
                .expect("a reply finds room");
            replies.push(reply);
        }
    }
    let summary = logger.finish().expect("finishes");
    assert_eq!(summary.dropped, 0);
    assert_eq!(summary.refused, 0);

    let reader = LogReader::open(&summary.files[0]).expect("opens");
    assert!(reader.recovery().complete);
    reader.verify_schemas().expect("schemas match");
    let channel = reader
        .channels()
        .values()
        .find(|ch| ch.topic == msg::topic::OPERATOR_REPLY)
        .expect("the reply channel");
    assert_eq!(channel.schema_name, "holder_msgs/msg/OperatorReply");
    assert_eq!(channel.schema_encoding, "ros2msg");
    assert_eq!(channel.message_encoding, "cdr");
    assert_eq!(
        reader.topic_counts().get(msg::topic::OPERATOR_REPLY),
        Some(&(replies.len() as u64))
    );

    // As records: the same fields, bit for bit, at their own log times.
    let got: Vec<(u64, OperatorReplyRecord)> = reader
        .records()
        .filter_map(|item| match item.expect("decodes") {
            (m, Record::OperatorReply(r)) => Some((m.log_time, r)),
            _ => None,
        })
        .collect();
    assert_eq!(got.len(), replies.len());
    for (want, (log_time, have)) in replies.iter().zip(&got) {
        assert_eq!(*log_time, want.time_ns);
        assert_eq!(
            bits(&Record::OperatorReply(*have)),
            bits(&Record::OperatorReply(*want))
        );
        assert_eq!(have, want);
    }
    // The long texts were cut at a character boundary when the record was built, and stay so.
    let (_, long) = got.iter().find(|(_, r)| r.tick == 300).expect("step 300");
    assert_eq!(long.action_name.as_str(), "x".repeat(TEXT_BYTES));
    assert_eq!(long.text.as_str(), "a".repeat(63));

    // As the ROS 2 message: the header carries the time and no frame.
    let first = reader
        .messages_on(msg::topic::OPERATOR_REPLY)
        .next()
        .expect("one");
    match first.decode().expect("decodes") {
        msg::Decoded::OperatorReply(m) => {
            assert_eq!(m.header.stamp.to_ns(), 7_000_017);
            assert_eq!(m.header.frame_id, "");
            assert_eq!(m.tick, 7);
            assert_eq!(m.request_seq, 41);
            assert_eq!(m.client_id, 0xDEAD_BEEF_0000_0001);
            assert_eq!(m.action, 8);
            assert_eq!(m.action_name, "Tare");
            assert!(!m.ok);
            assert_eq!(m.text, "tare needs a still arm");
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn an_operator_reply_the_logger_cannot_take_is_refused_not_dropped() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), "closed"), header(b"")).expect("starts");
    handle
        .push(Record::OperatorReply(refused_tare(1)))
        .expect("accepted while running");
    let summary = logger.finish().expect("finishes");
    // The URDF, the snapshot and the reply.
    assert_eq!(summary.written, 3);
    assert_eq!(
        handle.push(Record::OperatorReply(refused_tare(2))),
        Err(PushError::Closed)
    );
    assert_eq!(
        handle.push_waiting(
            Record::OperatorReply(refused_tare(3)),
            std::time::Duration::from_millis(1)
        ),
        Err(PushError::Closed)
    );
    let health = handle.health();
    assert_eq!((health.refused, health.dropped), (2, 0));
}
