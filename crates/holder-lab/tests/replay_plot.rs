//! `holder replay --plot`: the replay's signals drawn by holder-lab's plot, next to the CSV
//! holder-replay writes (moved here from holder-replay's `tests/replay.rs` with the plot).

use std::path::{Path, PathBuf};

use holder_lab::replay::replay;
use holder_replay::ReplayOptions;
use holder_replay::synthetic::{Session, write_session};

mod support {
    use super::*;

    /// A co-working session of `cycles` cycles on the shipped RA605-710, logged into `dir`.
    pub fn session_log(dir: &Path, name: &str, cycles: u64) -> PathBuf {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/ra605_710.urdf");
        let urdf = std::fs::read_to_string(path).expect("the shipped model is readable");
        write_session(dir, name, &Session::new(&urdf, cycles)).expect("session logged")
    }
}

#[test]
fn csv_and_plots_hold_the_session() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 800);
    let png = dir.path().join("session.png");
    let svg = dir.path().join("session.svg");
    let csv_dir = dir.path().join("csv");
    let options = ReplayOptions {
        csv_dir: Some(csv_dir.clone()),
        ..ReplayOptions::default()
    };
    let r = replay(&log, &options, Some(&png)).expect("replays");
    assert_eq!(r.outputs.len(), 2);
    let text = std::fs::read_to_string(csv_dir.join("signals.csv")).expect("csv");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 801);
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let field = |line: &str, c: usize| -> f64 {
        line.split(',')
            .nth(c)
            .expect("field")
            .parse()
            .expect("number")
    };
    // The tool moved under the hand: its x changed by more than a millimetre.
    let x0 = field(lines[1], col("tool_x"));
    let x1 = field(lines[800], col("tool_x"));
    assert!((x1 - x0).abs() > 1e-3, "{x0} -> {x1}");
    // The ZXZ angle B is the shaft's tilt from world z: cos B = the tool z axis' z component,
    // which must stay within [0, pi].
    let b = field(lines[400], col("zxz_b"));
    assert!((0.0..=std::f64::consts::PI).contains(&b));
    assert_eq!(lines[400].split(',').nth(col("state")), Some("co-working"));

    let bytes = std::fs::read(&png).expect("png");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        bytes.len() > 20_000,
        "a non-trivial image: {} bytes",
        bytes.len()
    );

    let options = ReplayOptions::default();
    replay(&log, &options, Some(&svg)).expect("replays");
    let text = std::fs::read_to_string(&svg).expect("svg");
    assert!(text.contains("<svg") && text.contains("polyline"));
    assert!(text.contains("RCM error"));

    let options = ReplayOptions::default();
    let e = replay(&log, &options, Some(&dir.path().join("session.jpg")))
        .expect_err("refused")
        .to_string();
    assert!(e.contains(".png or .svg"), "{e}");
}
