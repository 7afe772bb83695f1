//! The fuzz targets' entry functions (`holder_harness::fuzz`, run by `fuzz/` under cargo-fuzz)
//! on random bytes and on damaged real inputs (the documented configuration, the RA605 URDF,
//! the golden log), so that they are exercised on the stable toolchain as well: each input is
//! refused or accepted, never a panic.

use holder_harness::fuzz;
use holder_harness::workspace_root;
use proptest::prelude::*;

/// Damage `base`: cut it at `cut` (a fraction), then overwrite a few bytes.
fn damage(base: &[u8], cut: f64, edits: &[(f64, u8)]) -> Vec<u8> {
    let mut v = base[..((base.len() as f64 * cut) as usize).min(base.len())].to_vec();
    for (at, byte) in edits {
        if !v.is_empty() {
            let i = ((v.len() - 1) as f64 * at) as usize;
            v[i] = *byte;
        }
    }
    v
}

/// Replace the value of the `line`-th `key = value` line of a TOML text with `value`.
fn replace_value(text: &str, line: usize, value: &str) -> String {
    let assignments: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains(" = ") && !l.trim_start().starts_with('#'))
        .map(|(i, _)| i)
        .collect();
    let target = assignments[line % assignments.len()];
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            if i == target {
                let key = l.split(" = ").next().unwrap();
                format!("{key} = {value}\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect()
}

const VALUES: &[&str] = &[
    "-1", "0", "nan", "inf", "-inf", "1e400", "\"x\"", "[]", "true", "{}", "2.5", "\"\"",
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn rdt_datagrams(bytes in prop::collection::vec(any::<u8>(), 0..80)) {
        fuzz::rdt(&bytes);
    }

    #[test]
    fn rdt_records_with_any_counts(counts in prop::array::uniform6(any::<i32>()), seq in any::<u32>()) {
        let r = holder_ft::rdt::RdtRecord { rdt_sequence: seq, ft_sequence: seq, status: 0, counts };
        fuzz::rdt(&r.encode());
    }

    #[test]
    fn configurations_with_a_bad_value(line in 0usize..200, value in 0usize..VALUES.len()) {
        let text = std::fs::read_to_string(workspace_root().join("config/holderd.toml")).unwrap();
        fuzz::config(replace_value(&text, line, VALUES[value]).as_bytes());
    }

    #[test]
    fn damaged_configurations(cut in 0.0f64..1.0, edits in prop::collection::vec((0.0f64..1.0, any::<u8>()), 0..4)) {
        let text = std::fs::read(workspace_root().join("config/holderd.toml")).unwrap();
        fuzz::config(&damage(&text, cut, &edits));
    }

    #[test]
    fn damaged_urdfs(cut in 0.5f64..1.0, edits in prop::collection::vec((0.0f64..1.0, any::<u8>()), 0..4)) {
        let text = std::fs::read(workspace_root().join("models/ra605_710.urdf")).unwrap();
        fuzz::urdf(&damage(&text, cut, &edits));
    }

    #[test]
    fn damaged_logs(cut in 0.0f64..1.0, edits in prop::collection::vec((0.0f64..1.0, any::<u8>()), 0..8)) {
        let bytes = std::fs::read(workspace_root().join("tests/golden/session.mcap")).unwrap();
        fuzz::mcap(&damage(&bytes, cut, &edits));
    }

    #[test]
    fn random_bytes_everywhere(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        fuzz::config(&bytes);
        fuzz::urdf(&bytes);
        fuzz::mcap(&bytes);
    }
}

/// The undamaged inputs are accepted (so the damaged ones test refusals, not a broken loader).
#[test]
fn the_real_inputs_load() {
    let cfg = std::fs::read_to_string(workspace_root().join("config/holderd.toml")).unwrap();
    assert!(holderd::config::Loaded::from_str(&cfg, std::path::Path::new("holderd.toml")).is_ok());
    let urdf = std::fs::read_to_string(workspace_root().join("models/ra605_710.urdf")).unwrap();
    assert!(holder_model::load_str::<6>(&urdf, &holder_model::LoadOptions::default()).is_ok());
    let log = std::fs::read(workspace_root().join("tests/golden/session.mcap")).unwrap();
    let reader =
        holder_log::LogReader::from_bytes(&log, std::path::Path::new("session.mcap")).unwrap();
    assert!(reader.records().count() > 100);
    fuzz::config(cfg.as_bytes());
    fuzz::urdf(urdf.as_bytes());
    fuzz::mcap(&log);
}
