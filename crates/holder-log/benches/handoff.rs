//! The logging hand-off: what one control cycle pays to hand its records to the logger while the
//! logging thread compresses and writes chunks, and how many records per second the logging
//! thread sustains.
//!
//! Besides criterion's figures, paced runs (1 kHz and 4 kHz loops handing eight records per
//! cycle to the logger while it compresses and writes chunks) print the hand-off's percentiles
//! from an HDR histogram (p50, p99, p99.9, max): a cycle as one entry (what the daemon does),
//! the same records one by one, one push, and an empty window of the same length.
//! Run with `cargo bench -p holder-log --bench handoff`.

use criterion::{BatchSize, Criterion, Throughput};
use hdrhistogram::Histogram;
use holder_log::*;
use std::hint::black_box;
use std::time::{Duration, Instant};

fn header() -> LogHeader {
    LogHeader {
        urdf: "<robot name=\"bench\"/>".into(),
        config_toml: "[bench]\n".into(),
        joint_names: (1..=6).map(|i| format!("joint_{i}")).collect(),
        frame_names: vec!["world".into(), "tool".into()],
        metadata: Vec::new(),
        snapshot: SnapshotRecord::new(0, 0, &[0; 256]).expect("fits"),
    }
}

/// One control cycle's records as the daemon hands them over: input, command, joint state, two
/// wrenches, pose, state and the simulator's truth (eight records, one queue entry).
fn cycle(tick: u64) -> CycleRecords {
    cycle_at(tick, 1_000_000)
}

/// The same, for a loop whose period is `period_ns` (the records' log time advances by it).
fn cycle_at(tick: u64, period_ns: u64) -> CycleRecords {
    let t = tick * period_ns;
    let x = tick as f64 * 1e-3;
    let joints = JointArray::from_slice(&[x.sin(), x.cos(), 0.3 * x, -x, 0.5, x * x]);
    let wrench = |frame| WrenchRecord {
        time_ns: t,
        frame,
        force: [x, -x, 1.0],
        torque: [0.0, x, 0.0],
    };
    CycleRecords {
        input: ControllerInputRecord {
            time_ns: t,
            tick,
            joint_state_sequence: tick,
            joint_state_stamp_ns: t,
            position: joints,
            velocity: joints,
            effort: joints,
            wrench_sequence: tick,
            wrench_stamp_ns: t,
            force: [x, 2.0 * x, -x],
            torque: [0.1 * x, 0.0, 0.2],
            ..Default::default()
        },
        command: JointCommandRecord {
            time_ns: t,
            tick,
            mode: CommandMode::Position,
            values: joints,
        },
        joint_state: JointStateRecord {
            time_ns: t,
            position: joints,
            velocity: joints,
            effort: joints,
        },
        wrench_sensor: wrench(WrenchFrame::Sensor),
        wrench_world: wrench(WrenchFrame::World),
        tool_pose: PoseRecord {
            time_ns: t,
            position: [x, 0.4, 0.7],
            orientation: [0.0, 0.0, 0.0, 1.0],
        },
        state: ControllerStateRecord {
            time_ns: t,
            tick,
            rcm_error: 1e-4 * x,
            ..Default::default()
        },
        truth: Some(SimTruthRecord {
            time_ns: t,
            ..Default::default()
        }),
    }
}

/// Records per cycle.
const PER_CYCLE: u64 = 8;

fn config(dir: &std::path::Path, compression: Compression, capacity: usize) -> LoggerConfig {
    let mut c = LoggerConfig::new(dir, format!("bench_{compression:?}"));
    c.compression = compression;
    c.queue_capacity = capacity;
    c
}

fn push_cost(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), Compression::Zstd, 1 << 12), header()).expect("starts");
    let mut tick = 0u64;
    let mut g = c.benchmark_group("hand-off while writing zstd");
    // Keep the queue from filling (outside the timed region), as a real loop would.
    let keep_pace = |handle: &LoggerHandle, tick: u64| {
        while handle.health().written + PER_CYCLE * 1024 < tick * PER_CYCLE {
            std::thread::yield_now();
        }
    };
    g.bench_function("one cycle, one entry (push_cycle, 8 records)", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                keep_pace(&handle, tick);
                tick += 1;
                let records = cycle(tick);
                let t0 = Instant::now();
                let _ = black_box(handle.push_cycle(records));
                total += t0.elapsed();
            }
            total
        });
    });
    g.bench_function("one cycle, record by record (8 x push)", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                keep_pace(&handle, tick);
                tick += 1;
                let records = cycle(tick);
                let t0 = Instant::now();
                for r in records.records() {
                    let _ = black_box(handle.push(r));
                }
                total += t0.elapsed();
            }
            total
        });
    });
    g.finish();
    drop(logger);
}

fn throughput(c: &mut Criterion) {
    let mut group = c.benchmark_group("logger throughput");
    group.sample_size(10);
    let cycles = 4000u64;
    group.throughput(Throughput::Elements(cycles * PER_CYCLE));
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        group.bench_function(format!("{compression:?}"), |b| {
            b.iter_batched(
                || tempfile::tempdir().expect("temp dir"),
                |dir| {
                    let (logger, handle) =
                        Logger::start(config(dir.path(), compression, cycles as usize), header())
                            .expect("starts");
                    for tick in 1..=cycles {
                        handle
                            .push_cycle(cycle(tick))
                            .expect("queue holds the whole run");
                    }
                    logger.finish().expect("finishes")
                },
                BatchSize::PerIteration,
            );
        });
    }
    group.finish();
}

/// The hand-off of a paced control loop: at `rate_hz`, each cycle hands its eight records to
/// the logger, as the daemon does, as one entry (`push_cycle`), while the logging thread
/// compresses and writes a chunk every 500 ms of log time (the daemon's default `log.chunk_ms`).
/// The cycles take turns: one in three times `push_cycle`, one the same records pushed one by
/// one (`push`, timed as a whole), one each of those pushes alone; and an empty window of the
/// `push_cycle`'s median length is timed the same way, which is what the machine's own
/// interruptions (preemption, interrupts) give a window that long. All go to HDR histograms.
/// `HOLDER_HANDOFF_SECONDS` sets the run's length (default 4 s per rate).
fn paced_handoff(rate_hz: u64, seconds: u64) {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), Compression::Zstd, 1 << 12), header()).expect("starts");
    let period = Duration::from_nanos(1_000_000_000 / rate_hz);
    let mut entry = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("bounds");
    let mut one_by_one = entry.clone();
    let mut per_record = entry.clone();
    let mut empty = entry.clone();
    let cycles = rate_hz * seconds;
    let mut window = Duration::from_nanos(300);
    let start = Instant::now();
    for tick in 1..=cycles {
        let records = cycle_at(tick, period.as_nanos() as u64);
        match tick % 3 {
            0 => {
                let t0 = Instant::now();
                let _ = black_box(handle.push_cycle(records));
                let _ = entry.record((t0.elapsed().as_nanos() as u64).max(1));
            }
            1 => {
                let t0 = Instant::now();
                for r in records.records() {
                    let _ = black_box(handle.push(r));
                }
                let _ = one_by_one.record((t0.elapsed().as_nanos() as u64).max(1));
            }
            _ => {
                for r in records.records() {
                    let r0 = Instant::now();
                    let _ = black_box(handle.push(r));
                    let _ = per_record.record((r0.elapsed().as_nanos() as u64).max(1));
                }
            }
        }
        // The reference: an empty window as long as the entry's median, every tenth cycle.
        if tick % 10 == 5 {
            if entry.len() > 100 {
                window = Duration::from_nanos(entry.value_at_quantile(0.5));
            }
            let t0 = Instant::now();
            while t0.elapsed() < window {
                std::hint::spin_loop();
            }
            let _ = empty.record((t0.elapsed().as_nanos() as u64).max(1));
        }
        let next = start + period * tick as u32;
        while Instant::now() < next {
            std::hint::spin_loop();
        }
    }
    let health = handle.health();
    let summary = logger.finish().expect("finishes");
    let chunks = (cycles * period.as_nanos() as u64).div_ceil(500_000_000);
    let row = |what: &str, h: &Histogram<u64>| {
        println!(
            "  {what:<34} p50 {:>6} ns, p99 {:>6} ns, p99.9 {:>6} ns, max {:>8} ns ({} values)",
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            h.len()
        );
    };
    println!(
        "paced hand-off, {rate_hz} Hz x {PER_CYCLE} records for {seconds} s, zstd, {chunks} chunks \
         of 500 ms compressed and written meanwhile; dropped {}, refused {}, written {}:",
        health.dropped, health.refused, summary.written
    );
    row("one cycle, one entry (push_cycle)", &entry);
    row("one cycle, record by record", &one_by_one);
    row("one push", &per_record);
    row("empty window of the entry's p50", &empty);
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    push_cost(&mut c);
    throughput(&mut c);
    c.final_summary();
    let seconds = std::env::var("HOLDER_HANDOFF_SECONDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&s| s > 0)
        .unwrap_or(4);
    for rate in [1000, 4000] {
        paced_handoff(rate, seconds);
    }
}
