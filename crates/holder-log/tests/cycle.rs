//! A control cycle's records handed over as one queue entry (`LoggerHandle::push_cycle`): every
//! record comes back bit for bit in push order, and a cycle the logger cannot take is refused
//! whole, its input and command counted as refused and the rest as dropped.

mod common;

use common::*;
use holder_log::*;
use std::io::{self, Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

#[test]
fn cycles_and_lone_records_come_back_in_push_order() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut c = config(dir.path(), "cycles");
    c.chunk_max_bytes = 32 * 1024;
    let (logger, handle) = Logger::start(c, header(b"start")).expect("starts");
    let mut g = Gen::new(9);
    let mut pushed: Vec<Record> = Vec::new();
    for tick in 1..=2000u64 {
        let t = tick * 1_000_000;
        let cycle = cycle_at(&mut g, tick, t, tick % 3 != 0);
        assert_eq!(cycle.len(), if tick % 3 != 0 { 8 } else { 7 });
        while handle.push_cycle(cycle).is_err() {
            std::thread::yield_now();
        }
        pushed.extend(cycle.records());
        if tick % 250 == 0 {
            let snapshot = SnapshotRecord::new(t, tick, &tick.to_le_bytes()).expect("fits");
            handle.push(Record::Snapshot(snapshot)).expect("room");
            pushed.push(Record::Snapshot(snapshot));
        }
    }
    let summary = logger.finish().expect("finishes");
    assert_eq!(summary.dropped, 0);
    assert_eq!(summary.refused, 0);
    // The URDF and the preamble's snapshot besides what was pushed.
    assert_eq!(summary.written, pushed.len() as u64 + 2);

    let reader = LogReader::open(&summary.files[0]).expect("opens");
    assert!(reader.recovery().complete);
    let got: Vec<Vec<u64>> = reader
        .records()
        .map(|item| item.expect("decodes").1)
        .skip(1) // the preamble's snapshot
        .map(|r| bits(&r))
        .collect();
    let want: Vec<Vec<u64>> = pushed.iter().map(bits).collect();
    assert_eq!(got.len(), want.len());
    for (i, (w, h)) in want.iter().zip(&got).enumerate() {
        assert_eq!(w, h, "record {i} differs");
    }
    // The cycle's order: input, command, joint state, the two wrenches, pose, state, truth.
    let topics: Vec<&str> = pushed[..8].iter().map(codec::topic_of).collect();
    assert_eq!(
        topics,
        [
            msg::topic::CONTROLLER_INPUT,
            msg::topic::JOINT_COMMAND,
            msg::topic::JOINT_STATES,
            msg::topic::WRENCH_SENSOR,
            msg::topic::WRENCH_WORLD,
            msg::topic::TOOL_POSE,
            msg::topic::CONTROLLER_STATE,
            msg::topic::SIM_TRUTH,
        ]
    );
}

#[test]
fn a_cycle_after_finish_is_refused_whole() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), "closed"), header(b"")).expect("starts");
    let mut g = Gen::new(2);
    handle
        .push_cycle(cycle_at(&mut g, 1, 1_000_000, true))
        .expect("accepted while running");
    let summary = logger.finish().expect("finishes");
    assert_eq!(summary.written, 2 + 8);
    let with_truth = cycle_at(&mut g, 2, 2_000_000, true);
    assert_eq!(handle.push_cycle(with_truth), Err(PushError::Closed));
    let without = cycle_at(&mut g, 3, 3_000_000, false);
    assert_eq!(
        handle.push_cycle_waiting(without, Duration::from_secs(1)),
        Err(PushError::Closed)
    );
    let health = handle.health();
    assert_eq!(health.refused, 4);
    assert_eq!(health.dropped, 6 + 5);
}

/// A file that, once armed, holds every write until released, and says when a write arrives.
struct HeldFile {
    file: std::fs::File,
    gate: Arc<Gate>,
}

#[derive(Default)]
struct Gate {
    armed: AtomicBool,
    open: Mutex<bool>,
    opened: Condvar,
    entered: Mutex<Option<mpsc::Sender<()>>>,
}

impl Write for HeldFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.gate.armed.load(Ordering::Acquire) {
            if let Some(tx) = self.gate.entered.lock().unwrap().take() {
                let _ = tx.send(());
            }
            let mut open = self.gate.open.lock().unwrap();
            while !*open {
                open = self.gate.opened.wait(open).unwrap();
            }
        }
        self.file.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for HeldFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.file.seek(pos)
    }
}

#[test]
fn a_full_queue_refuses_a_cycle_whole_and_nothing_queued_is_lost() {
    let dir = tempfile::tempdir().expect("temp dir");
    let gate = Arc::new(Gate::default());
    let (entered_tx, entered_rx) = mpsc::channel();
    *gate.entered.lock().unwrap() = Some(entered_tx);
    let mut c = config(dir.path(), "held");
    c.queue_capacity = 4;
    c.chunk_max_bytes = 1024;
    let sink_gate = gate.clone();
    c.sink = Some(SinkFactory(Arc::new(move |path| {
        Ok(Box::new(HeldFile {
            file: std::fs::File::create(path)?,
            gate: sink_gate.clone(),
        }) as Box<dyn LogSink>)
    })));
    let (logger, handle) = Logger::start(c, header(b"held")).expect("starts");
    gate.armed.store(true, Ordering::Release);
    let mut g = Gen::new(3);
    // The first cycle fills a chunk; the logging thread blocks writing it.
    handle
        .push_cycle(cycle_at(&mut g, 1, 1_000_000, true))
        .expect("room");
    entered_rx
        .recv_timeout(Duration::from_secs(10))
        .expect("the logging thread writes a chunk");
    for tick in 2..=5 {
        handle
            .push_cycle(cycle_at(&mut g, tick, tick * 1_000_000, true))
            .expect("four entries fit");
    }
    let full = cycle_at(&mut g, 6, 6_000_000, false);
    assert_eq!(handle.push_cycle(full), Err(PushError::Full));
    let health = handle.health();
    assert_eq!((health.refused, health.dropped), (2, 5));
    *gate.open.lock().unwrap() = true;
    gate.opened.notify_all();
    let summary = logger.finish().expect("finishes");
    // The five cycles taken, whole, besides the preamble's two records.
    assert_eq!(summary.written, 2 + 5 * 8);
    let reader = LogReader::open(&summary.files[0]).expect("opens");
    let ticks: Vec<u64> = reader
        .records()
        .filter_map(|item| match item.expect("decodes").1 {
            Record::JointCommand(c) => Some(c.tick),
            _ => None,
        })
        .collect();
    assert_eq!(ticks, [1, 2, 3, 4, 5]);
}
