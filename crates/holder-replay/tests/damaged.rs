//! Bad and damaged logs: a writer killed mid-file, a chunk with a bad CRC, and files replay
//! cannot use at all (not MCAP, empty, a needed topic or metadata missing, a schema that does
//! not match). Each gets its own finding or its one-line error, never a panic.

mod support;

use std::path::Path;

use holder_log::Record;
use holder_replay::cli::{ReplayArgs, replay_command};
use holder_replay::{ReplayError, ReplayOptions, replay};

fn run(log: &Path) -> (u8, String, String) {
    let args = ReplayArgs {
        log: log.to_path_buf(),
        config: None,
        urdf: None,
        set: Vec::new(),
        json: false,
        csv: None,
        no_progress: true,
    };
    let (mut out, mut err) = (Vec::new(), Vec::new());
    let code = replay_command(&args, &mut out, &mut err);
    (
        code,
        String::from_utf8_lossy(&out).into_owned(),
        String::from_utf8_lossy(&err).into_owned(),
    )
}

/// A bad file's outcome: exit 2 and exactly one line on stderr containing `expected`.
fn assert_refused(log: &Path, expected: &str) {
    let (code, out, err) = run(log);
    assert_eq!(code, 2, "{out}{err}");
    assert!(out.is_empty());
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(err.contains(expected), "{err}");
}

#[test]
fn a_log_cut_at_several_offsets_replays_what_was_complete() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 1200);
    let bytes = std::fs::read(&log).expect("log");
    let chunks = support::chunk_offsets(&bytes);
    assert!(chunks.len() >= 4, "{} chunks", chunks.len());
    let full = replay(&log, &ReplayOptions::default()).expect("replays");
    assert!(full.all_matched());

    let k = chunks.len();
    let mut cuts = vec![
        // A few bytes into a chunk a third of the way in, in the middle of one half-way
        // through, right at the start of the last one.
        chunks[k / 3] + 100,
        (chunks[k / 2] + chunks[k / 2 + 1]) / 2,
        chunks[k - 1],
        // Inside the summary section: every chunk whole, the footer gone.
        bytes.len() - 40,
    ];
    cuts.sort_unstable();
    let mut last_steps = 0;
    for cut in cuts {
        let path = dir.path().join(format!("cut_{cut}.mcap"));
        std::fs::write(&path, &bytes[..cut]).expect("cut written");
        let r = replay(&path, &ReplayOptions::default())
            .unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert!(!r.recovery.complete, "cut at {cut}");
        assert!(r.recovery.stopped_at_offset <= cut as u64);
        assert!(r.recovery.messages_recovered > 0);
        // What was complete replays bit-exact, and it is a prefix of the session.
        assert!(
            r.steps > 0 && r.steps <= 1200,
            "cut at {cut}: {} steps",
            r.steps
        );
        assert!(
            r.steps >= last_steps,
            "a longer file replays at least as much"
        );
        last_steps = r.steps;
        assert_eq!(r.mismatches, 0, "cut at {cut}: {}", r.render());
        assert!(r.gaps.is_empty());
        assert_eq!(r.matched + r.without_command, r.steps);
        let (code, out, _) = run(&path);
        assert_eq!(code, 0, "{out}");
        assert!(out.contains("cut-off file"), "{out}");
        assert!(out.contains("messages recovered"), "{out}");
    }
    // The last cut lost only the summary: every step is there.
    assert_eq!(last_steps, 1200);
}

#[test]
fn a_chunk_with_a_bad_crc_is_skipped_with_its_offset_and_the_rest_replays() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 1200);
    let mut bytes = std::fs::read(&log).expect("log");
    let chunks = support::chunk_offsets(&bytes);
    let victim = chunks[2];
    // Flip bits in the middle of the chunk's compressed records (the chunk alone: the message
    // indexes that follow it are not checked by a CRC).
    let len = u64::from_le_bytes(bytes[victim + 1..victim + 9].try_into().expect("8 bytes"));
    let mid = victim + 9 + len as usize / 2;
    for b in &mut bytes[mid..mid + 16] {
        *b ^= 0x5a;
    }
    let path = dir.path().join("bad_crc.mcap");
    std::fs::write(&path, &bytes).expect("written");

    let r = replay(&path, &ReplayOptions::default()).expect("replays");
    assert_eq!(r.recovery.skipped_chunks.len(), 1, "{}", r.render());
    let warning = &r.recovery.skipped_chunks[0];
    assert!(
        warning.contains(&format!("byte offset {victim}")),
        "{warning}"
    );
    assert!(warning.contains("log time"), "{warning}");
    // The inputs before the chunk match; the ones after it replay but cannot be compared.
    assert_eq!(r.gaps.len(), 1);
    let gap = &r.gaps[0];
    assert!(gap.missing_inputs > 0);
    assert_eq!(r.matched, gap.before_step);
    assert_eq!(r.mismatches, 0);
    assert_eq!(r.after_gap, r.steps - gap.before_step);
    assert_eq!(r.steps + gap.missing_inputs, 1200);
    let (code, out, _) = run(&path);
    assert_eq!(code, 1, "not everything was verified");
    assert!(
        out.contains("warning: skipped chunk at byte offset"),
        "{out}"
    );
    assert!(out.contains("NOT VERIFIED"), "{out}");
}

#[test]
fn a_file_that_is_not_mcap_is_refused_in_one_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("notes.mcap");
    std::fs::write(&path, "this is a text file, not a log\n").expect("written");
    assert_refused(&path, "not an MCAP file");
    assert!(matches!(
        replay(&path, &ReplayOptions::default()),
        Err(ReplayError::Log(_))
    ));
}

#[test]
fn an_empty_file_is_refused_in_one_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("empty.mcap");
    std::fs::write(&path, b"").expect("written");
    assert_refused(&path, "empty file");
}

#[test]
fn a_missing_file_is_refused_in_one_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    assert_refused(&dir.path().join("absent.mcap"), "absent.mcap");
}

#[test]
fn a_log_without_controller_inputs_is_refused_naming_the_topic() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 100);
    let stripped = support::rewrite(&log, dir.path(), "no_inputs", None, |r| match r {
        Record::ControllerInput(_) => None,
        other => Some(other),
    });
    assert_refused(&stripped, "topic /controller/input is missing");
}

#[test]
fn a_log_without_its_configuration_metadata_is_refused_naming_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 100);
    let mut bytes = std::fs::read(&log).expect("log");
    // Rename every `holder.config` metadata record (and its index entry) in place.
    let name = b"holder.config";
    let mut renamed = 0;
    while let Some(at) = support::find(&bytes, name) {
        bytes[at + name.len() - 1] = b'X';
        renamed += 1;
    }
    assert!(renamed >= 1);
    let path = dir.path().join("no_config.mcap");
    std::fs::write(&path, &bytes).expect("written");
    assert_refused(&path, "metadata holder.config (key config.toml) is missing");
}

#[test]
fn a_schema_that_does_not_match_is_refused_naming_the_topic() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 100);
    let mut bytes = std::fs::read(&log).expect("log");
    // The summary section repeats each schema uncompressed, after the chunks; the reader takes
    // the last definition it sees. Change the input message's schema name there.
    let name = b"holder_msgs/msg/ControllerInput";
    let at = support::rfind(&bytes, name).expect("schema in the summary");
    bytes[at + name.len() - 1] = b'X';
    let path = dir.path().join("schema.mcap");
    std::fs::write(&path, &bytes).expect("written");
    assert_refused(&path, "/controller/input");
    let (_, _, err) = run(&path);
    assert!(err.contains("expected schema"), "{err}");
}

#[test]
fn a_config_override_that_does_not_exist_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 50);
    let options = ReplayOptions {
        config: Some(dir.path().join("missing.toml")),
        ..ReplayOptions::default()
    };
    let e = replay(&log, &options).expect_err("refused").to_string();
    assert!(e.contains("missing.toml"), "{e}");
}
