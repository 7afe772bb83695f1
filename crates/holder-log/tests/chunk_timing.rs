//! Chunks close on time: a log written slowly and read while its writer is still open (a copy of
//! the bytes so far, as after a SIGKILL) holds everything but the last `chunk_max_duration`.

mod common;

use common::*;
use holder_log::*;
use std::time::{Duration, Instant};

#[test]
fn a_slowly_written_log_read_while_open_has_all_but_the_open_chunk() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "slow");
    c.chunk_max_duration = Duration::from_millis(250);
    let (logger, handle) = Logger::start(c, header(b"s")).expect("starts");
    let path = handle.status().files[0].clone();
    let start = Instant::now();
    let mut g = Gen::new(5);
    let mut tick = 0u64;
    let mut copy = None;
    let mut pushed_before_copy = 0;
    let period = Duration::from_millis(10);
    while start.elapsed() < Duration::from_secs(2) {
        tick += 1;
        let t_ns = start.elapsed().as_nanos() as u64 + 1;
        let Record::ControllerInput(mut input) = records_at(&mut g, tick, t_ns)[0] else {
            unreachable!("the first record is the controller input")
        };
        input.time_ns = t_ns;
        handle
            .push(Record::ControllerInput(input))
            .expect("room in the queue");
        if copy.is_none() && start.elapsed() >= Duration::from_millis(1500) {
            copy = Some((
                std::fs::read(&path).expect("read while open"),
                start.elapsed(),
            ));
            pushed_before_copy = tick;
        }
        let next = start + period * tick as u32;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    let (bytes, copied_at) = copy.expect("copied");

    let reader = LogReader::from_bytes(&bytes, "copy.mcap").expect("recovers");
    assert!(!reader.recovery().complete);
    let inputs: Vec<u64> = reader
        .messages_on(msg::topic::CONTROLLER_INPUT)
        .map(|m| m.log_time)
        .collect();
    // Everything older than the chunk duration plus the logger's poll and a scheduling margin
    // must be on disk: 250 ms + 250 ms margin for a loaded machine.
    let newest = *inputs.last().expect("some inputs recovered") as f64 * 1e-9;
    let lag = copied_at.as_secs_f64() - newest;
    assert!(
        lag < 0.5,
        "newest recovered input is {lag:.3} s older than the copy"
    );
    assert!(
        inputs.len() as u64 + 50 >= pushed_before_copy,
        "{} of {pushed_before_copy}",
        inputs.len()
    );
    // Ticks are contiguous from the first: no chunk in the middle went missing.
    let ticks: Vec<u64> = reader
        .records()
        .filter_map(|r| match r {
            Ok((_, Record::ControllerInput(i))) => Some(i.tick),
            _ => None,
        })
        .collect();
    assert!(ticks.iter().enumerate().all(|(i, &t)| t == i as u64 + 1));
    assert!(reader.urdf().expect("decodes").is_some());

    let summary = logger.finish().expect("finishes");
    let whole = LogReader::open(&summary.files[0]).expect("opens");
    assert!(whole.recovery().complete);
    assert_eq!(
        whole.messages_on(msg::topic::CONTROLLER_INPUT).count() as u64,
        tick
    );
}
