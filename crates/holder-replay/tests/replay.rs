//! Replay of session logs: bit-exact verification, a one-ulp change found at its step, what-if
//! with a changed virtual mass, exit codes. (The CSV and the plot of a session are tested with
//! the plot, in holder-lab's `tests/replay_plot.rs`.)

mod support;

use holder_log::Record;
use holder_replay::cli::{ReplayArgs, replay_command};
use holder_replay::{ReplayOptions, replay};

fn args(log: &std::path::Path) -> ReplayArgs {
    ReplayArgs {
        log: log.to_path_buf(),
        config: None,
        urdf: None,
        set: Vec::new(),
        json: false,
        csv: None,
        no_progress: true,
    }
}

#[test]
fn a_session_log_replays_bit_exact() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 1000);
    let r = replay(&log, &ReplayOptions::default()).expect("replays");
    assert_eq!(r.steps, 1000);
    assert_eq!(r.matched, 1000, "{}", r.render());
    assert_eq!(r.mismatches, 0);
    assert!(r.all_matched());
    assert!(r.recovery.complete);
    assert_eq!(r.summary.topic_counts["/controller/input"], 1000);
    assert_eq!(r.summary.topic_counts["/joint_command"], 1000);
    // 1000 cycles at 1 kHz: 999 periods between the first and the last input.
    assert!((r.summary.duration_s - 0.999).abs() < 1e-9);
    // The procedure ran: registered at tick 120, co-working from tick 140, no fault.
    let t: Vec<_> = r
        .summary
        .transitions
        .iter()
        .map(|t| (t.tick, t.to.as_str()))
        .collect();
    assert_eq!(t, vec![(120, "holding"), (140, "co-working")]);
    assert!(r.summary.faults.is_empty());
    // The RCM held while the hand pivoted the scope.
    assert!(
        r.summary.max_rcm_error_m < 1e-3,
        "{}",
        r.summary.max_rcm_error_m
    );
    // The push is the hand's, above the port: the smallest wall force the readings allow stays
    // near zero (the estimate that put the hand at the grasp point read more than 0.5 N).
    assert!(
        r.summary.max_trocar_force_n < 0.2,
        "{}",
        r.summary.max_trocar_force_n
    );
    let timing = r.summary.timing.as_ref().expect("controller state logged");
    assert_eq!(timing.samples, 1000);
    let mut out = Vec::new();
    let mut err = Vec::new();
    assert_eq!(replay_command(&args(&log), &mut out, &mut err), 0);
    assert!(String::from_utf8_lossy(&out).contains("bit-exact"));
}

#[test]
fn the_same_session_logs_the_same_records_twice() {
    let dir = tempfile::tempdir().expect("temp dir");
    let a = support::session_log(dir.path(), "a", 400);
    let b = support::session_log(dir.path(), "b", 400);
    let records = |p: &std::path::Path| -> Vec<Record> {
        holder_log::LogReader::open(p)
            .expect("log")
            .records()
            .map(|r| r.expect("record").1)
            .collect()
    };
    let (ra, rb) = (records(&a), records(&b));
    assert_eq!(ra.len(), rb.len());
    assert!(ra == rb, "two runs of one session differ");
}

#[test]
fn one_ulp_in_one_input_is_a_mismatch_at_exactly_that_step() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 700);
    // Tick 400 is mid-push in co-working: the raw force drives the mass-damper.
    let target_tick = 400;
    let mut changed = 0;
    let bad = support::rewrite(&log, dir.path(), "ulp", None, |r| match r {
        Record::ControllerInput(mut i) if i.tick == target_tick => {
            i.force[0] = i.force[0].next_up();
            changed += 1;
            Some(Record::ControllerInput(i))
        }
        other => Some(other),
    });
    assert_eq!(changed, 1);
    // The rewritten log without the change is still bit-exact: the rewriter is faithful.
    let same = support::rewrite(&log, dir.path(), "copy", None, Some);
    assert!(
        replay(&same, &ReplayOptions::default())
            .expect("replays")
            .all_matched()
    );

    let r = replay(&bad, &ReplayOptions::default()).expect("replays");
    let m = r.first_mismatch.as_ref().expect("a mismatch");
    assert_eq!(m.tick, target_tick, "{}", r.render());
    assert_eq!(m.step, target_tick - 1, "steps count from 0, ticks from 1");
    // The first output a one-ulp force change reaches is the external wrench estimate; the
    // joint command follows only once the change survives the mass-damper's rounding.
    assert!(
        m.fields
            .iter()
            .any(|f| f.field.starts_with("wrench/world force")),
        "{:?}",
        m.fields
    );
    assert_eq!(r.matched + r.mismatches, 700);
    assert!(r.mismatches >= 1);
    let mut out = Vec::new();
    let mut err = Vec::new();
    assert_eq!(replay_command(&args(&bad), &mut out, &mut err), 1);
    let text = String::from_utf8_lossy(&out);
    assert!(
        text.contains("first mismatch: step 399 (tick 400"),
        "{text}"
    );
}

#[test]
fn what_if_with_a_changed_virtual_mass_changes_the_commands_once_the_hand_pushes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 700);
    let default_mass = holderd::config::Loaded::defaults()
        .config
        .admittance
        .rot_mass;
    let options = ReplayOptions {
        sets: vec![format!("admittance.rot_mass={}", default_mass * 0.5)],
        ..ReplayOptions::default()
    };
    let r = replay(&log, &options).expect("replays");
    assert!(r.all_matched(), "the recorded controller still matches");
    let w = r.what_if.as_ref().expect("what-if report");
    assert_eq!(w.steps, 700);
    let first = w.first_difference.as_ref().expect("outputs differ");
    // The hand's force starts at tick 200 (zero before, and holding ignores the sensor).
    assert!(first.tick >= 200 && first.tick < 300, "{}", first.tick);
    assert!(w.steps_differing > 100);
    assert!(
        w.max_abs_delta.iter().any(|d| *d > 1e-6),
        "{:?}",
        w.max_abs_delta
    );
    assert!(w.note.contains("did not react"));

    // A guard limit the session never approaches changes nothing.
    let options = ReplayOptions {
        sets: vec!["limits.trocar_force_max=7.5".into()],
        ..ReplayOptions::default()
    };
    let r = replay(&log, &options).expect("replays");
    let w = r.what_if.as_ref().expect("what-if report");
    assert_eq!(w.steps_differing, 0);
    assert!(w.max_abs_delta.iter().all(|d| *d == 0.0));

    // An unknown key is a configuration error naming it.
    let options = ReplayOptions {
        sets: vec!["admittance.mas=1".into()],
        ..ReplayOptions::default()
    };
    let e = replay(&log, &options).expect_err("refused").to_string();
    assert!(e.contains("mas"), "{e}");
}

#[test]
fn json_report_parses_and_carries_the_counts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 300);
    let mut a = args(&log);
    a.json = true;
    let mut out = Vec::new();
    let mut err = Vec::new();
    assert_eq!(replay_command(&a, &mut out, &mut err), 0);
    let v: serde_json::Value = serde_json::from_slice(&out).expect("json");
    assert_eq!(v["steps"], 300);
    assert_eq!(v["matched"], 300);
    assert_eq!(v["summary"]["topic_counts"]["/joint_command"], 300);
}

#[test]
fn a_rotated_part_without_a_restorable_snapshot_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 100);
    let snapshot = holder_log::SnapshotRecord::new(50_000_000, 50, &[7; 40]).expect("fits");
    let part = support::rewrite(&log, dir.path(), "part", Some(snapshot), Some);
    let e = replay(&part, &ReplayOptions::default()).expect_err("refused");
    let text = e.to_string();
    assert!(text.contains("snapshot after tick 50"), "{text}");
    assert!(!text.contains('\n'));
    let mut out = Vec::new();
    let mut err = Vec::new();
    assert_eq!(replay_command(&args(&part), &mut out, &mut err), 2);
}

#[test]
fn config_and_model_overrides_take_the_place_of_the_logs_own() {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = support::session_log(dir.path(), "session", 500);
    // The same model from a file: still bit-exact.
    let urdf = dir.path().join("model.urdf");
    std::fs::write(&urdf, support::urdf()).expect("model written");
    let options = ReplayOptions {
        urdf: Some(urdf),
        ..ReplayOptions::default()
    };
    let r = replay(&log, &options).expect("replays");
    assert!(r.all_matched(), "{}", r.render());
    assert!(r.urdf_origin.ends_with("model.urdf"));

    // The log's configuration with a stiffer rotational damping: the replay no longer matches
    // once the hand pushes.
    let reader = holder_log::LogReader::open(&log).expect("log");
    let text = reader.config_toml().expect("config").to_string();
    let mut doc: toml::Table = toml::from_str(&text).expect("toml");
    doc["admittance"]
        .as_table_mut()
        .expect("table")
        .insert("rot_damping".into(), toml::Value::Float(0.8));
    let config = dir.path().join("holderd.toml");
    std::fs::write(&config, toml::to_string(&doc).expect("toml")).expect("config written");
    let mut a = args(&log);
    a.config = Some(config);
    let (mut out, mut err) = (Vec::new(), Vec::new());
    assert_eq!(replay_command(&a, &mut out, &mut err), 1);
    let text = String::from_utf8_lossy(&out);
    assert!(text.contains("MISMATCH"), "{text}");
    assert!(text.contains("holderd.toml"), "{text}");
}

#[test]
fn a_seven_joint_arm_replays_bit_exact() {
    let dir = tempfile::tempdir().expect("temp dir");
    let urdf = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/arm7.urdf"
    ))
    .expect("arm7 model");
    let mut session = holder_replay::synthetic::Session::new(&urdf, 600);
    // The scope-down start pose of models/README.md.
    session.start = vec![0.0, 0.3, 0.0, -1.7, 0.0, std::f64::consts::PI - 2.0, 0.0];
    let log = holder_replay::synthetic::write_session(dir.path(), "arm7", &session)
        .expect("session logged");
    let r = replay(&log, &ReplayOptions::default()).expect("replays");
    assert_eq!(r.joints, 7);
    assert_eq!(r.steps, 600);
    assert!(r.all_matched(), "{}", r.render());
    let to: Vec<&str> = r
        .summary
        .transitions
        .iter()
        .map(|t| t.to.as_str())
        .collect();
    assert_eq!(to[..2], ["holding", "co-working"], "{}", r.render());
    // A 6-joint start pose for a 7-joint model is refused, not a panic.
    session.start.pop();
    assert!(holder_replay::synthetic::write_session(dir.path(), "bad", &session).is_err());
}
