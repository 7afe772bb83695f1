//! The logging hand-off: what one control cycle pays to hand its records to the logger while the
//! logging thread compresses and writes chunks, and how many records per second the logging
//! thread sustains.
//!
//! Besides criterion's figures, a paced run (a 5 kHz loop pushing nine records per cycle for
//! 2 s, every push timed) prints push-latency percentiles (p50, p99, p99.9, max).
//! Run with `cargo bench -p holder-log --bench handoff`.

use criterion::{BatchSize, Criterion, Throughput};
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
    let t = tick * 1_000_000;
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

/// Push latency percentiles of a paced loop.
fn paced_percentiles() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (logger, handle) =
        Logger::start(config(dir.path(), Compression::Zstd, 1 << 15), header()).expect("starts");
    let rate_hz = 5000u64;
    let seconds = 2u64;
    let period = Duration::from_nanos(1_000_000_000 / rate_hz);
    let mut samples = Vec::with_capacity((rate_hz * seconds * 9) as usize);
    let start = Instant::now();
    for tick in 1..=rate_hz * seconds {
        for r in cycle(tick) {
            let t0 = Instant::now();
            let _ = black_box(handle.push(r));
            samples.push(t0.elapsed().as_nanos() as u64);
        }
        let next = start + period * tick as u32;
        while Instant::now() < next {
            std::hint::spin_loop();
        }
    }
    let health = handle.health();
    let summary = logger.finish().expect("finishes");
    samples.sort_unstable();
    let pct = |p: f64| samples[((samples.len() - 1) as f64 * p) as usize];
    println!(
        "paced push latency ({rate_hz} Hz x 9 records, {seconds} s, zstd, {} pushes): \
         p50 {} ns, p99 {} ns, p99.9 {} ns, max {} ns; dropped {}, refused {}, written {}",
        samples.len(),
        pct(0.5),
        pct(0.99),
        pct(0.999),
        samples[samples.len() - 1],
        health.dropped,
        health.refused,
        summary.written
    );
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    push_cost(&mut c);
    throughput(&mut c);
    c.final_summary();
    paced_percentiles();
}
