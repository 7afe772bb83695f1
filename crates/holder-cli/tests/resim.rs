//! Closed-loop what-if, `holder replay LOG --resim --set ...`: a recorded session's hand pushes
//! the whole system again (the three real processes, in lockstep) with changed parameters.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use holder_log::LogReader;
use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn holder(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        .args(args)
        .output()
        .expect("holder runs")
}

fn text(out: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A 5 N lateral push on the shaft with sharp edges (the release is a step, so the holder
/// coasts freely afterwards), 3 s in all.
const SHARP_PUSH: &str = r#"
name = "sharp-push"
description = "5 N along world x on the shaft, 0.8 s to 2.0 s, sharp edges."
duration = 3.0
insertion_depth = 0.08

[[hand]]
kind = "force"
grasp = 0.12
axes = "world"
shape = "pulse"
start = 0.8
duration = 1.2
rise = 0.0
force = [5.0, 0.0, 0.0]
"#;

fn record(dir: &Path) -> PathBuf {
    let scenario = dir.join("sharp-push.toml");
    std::fs::write(&scenario, SHARP_PUSH).unwrap();
    let log = dir.join("recorded.mcap");
    let out = holder(&[
        "up",
        "--mode",
        "lockstep",
        "--scenario",
        scenario.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "holder up failed\n{}", text(&out));
    log
}

/// Runs a closed-loop what-if and returns its JSON report.
fn resim(log: &Path, out: &Path, sets: &[&str]) -> Value {
    let mut args = vec![
        "replay",
        log.to_str().unwrap(),
        "--resim",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    let run = holder(&args);
    assert!(run.status.success(), "resim failed\n{}", text(&run));
    serde_json::from_slice(&run.stdout).unwrap_or_else(|e| panic!("{e}\n{}", text(&run)))
}

fn num(v: &Value, run: &str, key: &str) -> f64 {
    v[run][key]
        .as_f64()
        .unwrap_or_else(|| panic!("{run}.{key} missing in {v:#}"))
}

/// Wider deadbands than the payload's own inertial reaction on the load cell (about 1 N and
/// 0.1 N m when the holder stops), so after the release the holder coasts on its virtual mass
/// alone; at the default deadbands that reaction adds to the virtual mass.
const WIDE_DEADBANDS: [&str; 2] = [
    "admittance.force_deadband=1.5",
    "admittance.moment_deadband=0.2",
];

#[test]
fn half_the_virtual_mass_halves_the_time_constant_in_closed_loop() {
    let dir = tempfile::tempdir().unwrap();
    let log = record(dir.path());

    // The same parameters: the played-back hand is the recorded hand.
    let same = resim(
        &log,
        &dir.path().join("same.mcap"),
        &["admittance.mass=2.0"],
    );
    let (rec, new) = (
        num(&same, "recorded", "travel_mm"),
        num(&same, "resim", "travel_mm"),
    );
    assert!(rec > 20.0, "the push moved the tool: {rec} mm");
    assert!(
        (new - rec).abs() < 0.01 * rec,
        "unchanged parameters move the tool as recorded: {new} mm vs {rec} mm"
    );
    let (rec_e, new_e) = (
        num(&same, "recorded", "rcm_error_max_mm"),
        num(&same, "resim", "rcm_error_max_mm"),
    );
    assert!(
        (new_e - rec_e).abs() < 0.05,
        "and hold the RCM as recorded: {new_e} mm vs {rec_e} mm"
    );

    let base = resim(&log, &dir.path().join("base.mcap"), &WIDE_DEADBANDS);
    let mut sets = WIDE_DEADBANDS.to_vec();
    sets.extend(["admittance.mass=1.0", "admittance.rot_mass=0.025"]);
    let half = resim(&log, &dir.path().join("half.mcap"), &sets);
    let tau_base = num(&base, "resim", "time_constant_s");
    let tau_half = num(&half, "resim", "time_constant_s");
    // The lateral push pivots the scope: the rotational mass-damper (0.05 kg m^2, 2 N m s/rad)
    // sets the time constant, 25 ms.
    assert!(
        (0.020..0.032).contains(&tau_base),
        "time constant {tau_base} s"
    );
    let ratio = tau_half / tau_base;
    assert!(
        (ratio - 0.5).abs() < 0.025,
        "half the virtual mass: time constant {tau_half} s against {tau_base} s, ratio {ratio}"
    );
    for report in [&base, &half] {
        assert!(num(report, "resim", "rcm_error_max_mm") < 1.0, "{report:#}");
        assert!(report["resim"]["faults"].as_array().unwrap().is_empty());
    }

    // The output has both runs; the rerun replays bit-exact from it.
    let merged = dir.path().join("half.mcap");
    let reader = LogReader::open(&merged).unwrap();
    let counts = reader.topic_counts();
    for topic in [
        "/controller/input",
        "/recorded/controller/input",
        "/recorded/sim/truth",
    ] {
        assert!(
            counts.get(topic).copied().unwrap_or(0) > 2000,
            "{topic}: {counts:?}"
        );
    }
    let replay = holder(&["replay", merged.to_str().unwrap(), "--no-progress"]);
    assert!(replay.status.success(), "{}", text(&replay));
    assert!(
        String::from_utf8_lossy(&replay.stdout).contains("bit-exact"),
        "{}",
        text(&replay)
    );
}

#[test]
fn resim_refuses_what_it_cannot_rerun() {
    let dir = tempfile::tempdir().unwrap();
    // The golden log was written by a synthetic session, not by `holder up`: it names no
    // scenario, and has no hand to play.
    let golden = root().join("tests/golden/session.mcap");
    let out = dir.path().join("out.mcap");
    let run = holder(&[
        "replay",
        golden.to_str().unwrap(),
        "--resim",
        "--set",
        "admittance.mass=1.0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("give --scenario"), "{err}");
    assert!(!out.exists(), "nothing written");

    // A key the configuration does not have.
    let run = holder(&[
        "replay",
        golden.to_str().unwrap(),
        "--resim",
        "--scenario",
        "push-x",
        "--set",
        "admittance.masss=1.0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("masss"), "{err}");

    // Options that only the open-loop replay has are refused with it.
    let run = holder(&[
        "replay",
        golden.to_str().unwrap(),
        "--resim",
        "--set",
        "admittance.mass=1.0",
        "--plot",
        "x.png",
    ]);
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("cannot be used with"));

    // --resim without a change is refused by the command line.
    let run = holder(&["replay", golden.to_str().unwrap(), "--resim"]);
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("--set"));
}
