#![allow(
    missing_docs,
    reason = "criterion_group! generates an undocumented public function"
)]
//! Replay throughput: steps per second through the controller with bit-exact comparison, and
//! the factor over real time for a 1 kHz log.
//!
//! The log is a synthetic co-working session (see `holder_replay::synthetic`) of 10 s at 1 kHz,
//! logged as the daemon logs it.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use holder_replay::synthetic::{Session, write_session};
use holder_replay::{ReplayOptions, replay};

const CYCLES: u64 = 10_000;

fn bench(c: &mut Criterion) {
    let urdf = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/ra605_710.urdf"
    ))
    .expect("the shipped model");
    let dir = tempfile::tempdir().expect("temp dir");
    let log = write_session(dir.path(), "bench", &Session::new(&urdf, CYCLES)).expect("logged");
    let options = ReplayOptions::default();

    // One timed run for the closing note: real time covered per wall second.
    let report = replay(&log, &options).expect("replays");
    assert!(report.all_matched(), "{}", report.render());
    eprintln!(
        "replay: {} steps ({:.1} s of log) in {:.3} s, reading included: {:.0}x real time; \
         the loop alone {:.0} steps/s",
        report.steps,
        report.summary.duration_s,
        report.total_s,
        report.realtime_factor,
        report.steps_per_s
    );

    let mut group = c.benchmark_group("replay");
    group.throughput(Throughput::Elements(CYCLES));
    group.sample_size(10);
    group.bench_function("10 s at 1 kHz, command level", |b| {
        b.iter(|| replay(&log, &options).expect("replays"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
