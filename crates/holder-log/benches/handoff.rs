//! The logging hand-off: what one control cycle pays to hand its records to the logger while the
//! logging thread compresses and writes chunks, and how many records per second the logging
//! thread sustains.
//!
//! Besides criterion's figures, paced runs (1 kHz and 4 kHz loops handing nine records per
//! cycle to the logger while it compresses and writes chunks) print the hand-off's percentiles
//! from an HDR histogram (p50, p99, p99.9, max), per cycle and per push.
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

/// One control cycle's records: input, joint state, two wrenches, pose, tf, command, state,
/// truth.
fn cycle(tick: u64) -> [Record; 9] {
    cycle_at(tick, 1_000_000)
}

/// The same, for a loop whose period is `period_ns` (the records' log time advances by it).
fn cycle_at(tick: u64, period_ns: u64) -> [Record; 9] {
    let t = tick * period_ns;
    let x = tick as f64 * 1e-3;
    let joints = JointArray::from_slice(&[x.sin(), x.cos(), 0.3 * x, -x, 0.5, x * x]);
    let input = ControllerInputRecord {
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
    };
    let wrench = |frame| {
        Record::Wrench(WrenchRecord {
            time_ns: t,
            frame,
            force: [x, -x, 1.0],
            torque: [0.0, x, 0.0],
        })
    };
    [
        Record::ControllerInput(input),
        Record::JointState(JointStateRecord {
            time_ns: t,
            position: joints,
            velocity: joints,
            effort: joints,
        }),
        wrench(WrenchFrame::Sensor),
        wrench(WrenchFrame::World),
        Record::ToolPose(PoseRecord {
            time_ns: t,
            position: [x, 0.4, 0.7],
            orientation: [0.0, 0.0, 0.0, 1.0],
        }),
        Record::Transform(TransformRecord {
            time_ns: t,
            parent: 0,
            child: 1,
            translation: [x, 0.4, 0.7],
            rotation: [0.0, 0.0, 0.0, 1.0],
        }),
        Record::JointCommand(JointCommandRecord {
            time_ns: t,
            tick,
            mode: CommandMode::Position,
            values: joints,
        }),
        Record::ControllerState(ControllerStateRecord {
            time_ns: t,
            tick,
            rcm_error: 1e-4 * x,
            ..Default::default()
        }),
        Record::SimTruth(SimTruthRecord {
            time_ns: t,
            ..Default::default()
        }),
    ]
}

fn config(dir: &std::path::Path, compression: Compression, capacity: usize) -> LoggerConfig {
    let mut c = LoggerConfig::new(dir, format!("bench_{compression:?}"));
    c.compression = compression;
    c.queue_capacity = capacity;
    c
}

fn push_cost(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let capacity = 1 << 16;
    let (logger, handle) =
        Logger::start(config(dir.path(), Compression::Zstd, capacity), header()).expect("starts");
    let mut tick = 0u64;
    c.bench_function("push one cycle (9 records) while writing zstd", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                // Keep the queue from filling (outside the timed region), as a real loop would.
                while handle.health().written + 4 * 9 * 1024 < tick * 9 {
                    std::thread::yield_now();
                }
                tick += 1;
                let records = cycle(tick);
                let t0 = Instant::now();
                for r in records {
                    let _ = black_box(handle.push(r));
                }
                total += t0.elapsed();
            }
            total
        });
    });
    drop(logger);
}

fn throughput(c: &mut Criterion) {
    let mut group = c.benchmark_group("logger throughput");
    group.sample_size(10);
    let cycles = 4000u64;
    group.throughput(Throughput::Elements(cycles * 9));
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        group.bench_function(format!("{compression:?}"), |b| {
            b.iter_batched(
                || tempfile::tempdir().expect("temp dir"),
                |dir| {
                    let (logger, handle) = Logger::start(
                        config(dir.path(), compression, (cycles * 9) as usize),
                        header(),
                    )
                    .expect("starts");
                    for tick in 1..=cycles {
                        for r in cycle(tick) {
                            handle.push(r).expect("queue holds the whole run");
                        }
                    }
                    logger.finish().expect("finishes")
                },
                BatchSize::PerIteration,
            );
        });
    }
    group.finish();
}

/// The hand-off of a paced control loop: at `rate_hz`, each cycle hands its nine records to
/// the logger and the time from the first push's start to the last push's end is recorded in an
/// HDR histogram, while the logging thread compresses and writes a chunk every 500 ms of log
/// time (the daemon's default `log.chunk_ms`). `HOLDER_HANDOFF_SECONDS` sets the run's length
/// (default 4 s per rate).
fn paced_handoff(rate_hz: u64, seconds: u64) {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), Compression::Zstd, 1 << 15), header()).expect("starts");
    let period = Duration::from_nanos(1_000_000_000 / rate_hz);
    let mut per_cycle = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("bounds");
    let mut per_record = per_cycle.clone();
    let cycles = rate_hz * seconds;
    let start = Instant::now();
    for tick in 1..=cycles {
        let records = cycle_at(tick, period.as_nanos() as u64);
        // Even cycles time the whole hand-off, odd ones each push (so the per-push clock reads
        // do not inflate the per-cycle figure).
        if tick % 2 == 0 {
            let t0 = Instant::now();
            for r in records {
                let _ = black_box(handle.push(r));
            }
            let _ = per_cycle.record((t0.elapsed().as_nanos() as u64).max(1));
        } else {
            for r in records {
                let r0 = Instant::now();
                let _ = black_box(handle.push(r));
                let _ = per_record.record((r0.elapsed().as_nanos() as u64).max(1));
            }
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
            "  {what:<22} p50 {:>6} ns, p99 {:>6} ns, p99.9 {:>6} ns, max {:>8} ns ({} values)",
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            h.len()
        );
    };
    println!(
        "paced hand-off, {rate_hz} Hz x 9 records for {seconds} s, zstd, {chunks} chunks of 500 ms \
         compressed and written meanwhile; dropped {}, refused {}, written {}:",
        health.dropped, health.refused, summary.written
    );
    row("one cycle (9 pushes)", &per_cycle);
    row("one push", &per_record);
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
