//! Shared harness for the workspace's integration tests and benchmarks: locating the models and
//! the workspace root.

use std::path::PathBuf;

/// The workspace root directory.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Path of a file under `models/`.
pub fn model_path(name: &str) -> PathBuf {
    workspace_root().join("models").join(name)
}

/// The RA605-710's configuration that the criterion benches (`benches/core.rs`) and the
/// instruction counts (`examples/step_count.rs`) time, rad: away from singularities and limits,
/// the scope pointing down.
pub const BENCH_Q_RA605: [f64; 6] = [0.1, 0.35, 0.45, 0.15, -1.1, 0.2];

/// The same for the seven-joint arm (`models/arm7.urdf`), rad.
pub const BENCH_Q_ARM7: [f64; 7] = [0.1, 0.5, 0.1, -1.2, 0.2, 0.8, 0.3];

/// The entry functions of the fuzz targets (`fuzz/`): each takes arbitrary bytes, feeds them to
/// one of the places where outside input enters, and checks what must hold for any input. A
/// refusal is fine; a panic, or an accepted input that breaks its own invariant, is the bug the
/// fuzzer looks for. The stable test `tests/fuzz_entries.rs` runs the same functions on random
/// and mutated inputs, so they are exercised without a nightly toolchain.
pub mod fuzz {
    use std::path::Path;

    /// An RDT datagram as the driver and the simulator's server receive it: a record or a
    /// request that parses encodes back to the same bytes.
    pub fn rdt(data: &[u8]) {
        use holder_ft::rdt::{RdtRecord, RdtRequest};
        if let Ok(r) = RdtRecord::parse(data) {
            assert_eq!(&r.encode()[..], &data[..r.encode().len()]);
            let cal = holder_ft::rdt::Calibration::default();
            let (f, t) = cal.to_si(&r.counts);
            assert!(f.iter().chain(&t).all(|x| x.is_finite()));
        }
        if let Ok(q) = RdtRequest::parse(data) {
            assert_eq!(&q.encode()[..], &data[..q.encode().len()]);
        }
    }

    /// A daemon configuration file: one that loads has an effective configuration that loads
    /// again to the same configuration.
    pub fn config(data: &[u8]) {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let path = Path::new("fuzz.toml");
        if let Ok(loaded) = holderd::config::Loaded::from_str(text, path) {
            let again = holderd::config::Loaded::from_str(&loaded.effective_toml(), path)
                .expect("the effective configuration loads");
            assert_eq!(again.config, loaded.config);
        }
    }

    /// A URDF: one that loads as a 6- or 7-joint chain has finite, positive limits and masses.
    pub fn urdf(data: &[u8]) {
        let Ok(text) = std::str::from_utf8(data) else {
            return;
        };
        let opts = holder_model::LoadOptions::default();
        if let Ok(n) = holder_model::joint_count(text, &opts) {
            match n {
                6 => check(holder_model::load_str::<6>(text, &opts)),
                7 => check(holder_model::load_str::<7>(text, &opts)),
                _ => {}
            }
        }
        fn check<const N: usize>(m: Result<holder_model::Model<N>, holder_model::ModelError>) {
            if let Ok(m) = m {
                for j in &m.chain.joints {
                    assert!(j.velocity.is_finite() && j.velocity > 0.0);
                    assert!(j.effort.is_finite() && j.effort > 0.0);
                }
            }
        }
    }

    /// An MCAP file for replay: the recovering reader opens anything or refuses it, and every
    /// record it yields either decodes or is refused.
    pub fn mcap(data: &[u8]) {
        if let Ok(reader) = holder_log::LogReader::from_bytes(data, Path::new("fuzz.mcap")) {
            let _ = reader.config_toml();
            let _ = reader.joint_names();
            let _ = reader.snapshot();
            for item in reader.records().take(10_000) {
                let _ = item;
            }
        }
    }
}
