//! The golden log: a short co-working session committed under `tests/golden/` at the workspace
//! root, which must keep replaying bit-exact as the code changes. A deliberate change of the
//! controller's output regenerates it (see `tests/golden/README.md`):
//!
//! ```text
//! HOLDER_REGENERATE_GOLDEN=1 cargo test -p holder-replay --test golden
//! ```

mod support;

use std::path::PathBuf;

use holder_replay::synthetic::{Session, write_session};
use holder_replay::{ReplayOptions, replay};

fn golden_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/golden"))
}

/// The golden session: tare (at 0.11 s, after the still cycles it averages), register, enable,
/// a 1 N push along world x and its release, in 0.35 s at 1 kHz.
fn golden_session() -> Session {
    let mut s = Session::new(&support::urdf(), 350);
    s.push = (150, 330, [1.0, 0.0, 0.0]);
    // Noise-free readings and large chunks compress well: the file stays small.
    s.noise = 0.0;
    s.chunk_bytes = 1024 * 1024;
    s
}

#[test]
fn the_golden_log_replays_bit_exact() {
    let path = golden_dir().join("session.mcap");
    if std::env::var_os("HOLDER_REGENERATE_GOLDEN").is_some() {
        let dir = tempfile::tempdir().expect("temp dir");
        let fresh = write_session(dir.path(), "session", &golden_session()).expect("logged");
        std::fs::create_dir_all(golden_dir()).expect("golden folder");
        std::fs::copy(&fresh, &path).expect("golden log written");
    }
    let size = std::fs::metadata(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .len();
    assert!(size < 200_000, "keep the golden log small: {size} bytes");
    let r = replay(&path, &ReplayOptions::default()).expect("replays");
    assert_eq!(r.steps, 350);
    assert!(r.all_matched(), "{}", r.render());
    assert_eq!(r.compared_world_wrench, 350);
    assert_eq!(r.compared_state, 350);
    // The session did what it says: registered, co-working, the hand moved the scope.
    let to: Vec<&str> = r
        .summary
        .transitions
        .iter()
        .map(|t| t.to.as_str())
        .collect();
    assert_eq!(to, ["holding", "co-working"]);
    // The 1 N push is the hand's at the tool origin, above the port: the smallest wall force
    // the readings allow stays near zero (the estimate at the grasp point read 0.5 N and more).
    assert!(
        r.summary.max_trocar_force_n < 0.2,
        "{}",
        r.summary.max_trocar_force_n
    );
}
