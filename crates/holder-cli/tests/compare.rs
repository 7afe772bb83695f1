//! `holder compare --reduced` end to end: six whole-system lockstep runs (push-x and hands-off
//! at both controller levels, and push-x with two rotational masses), their table compared with
//! the committed reduced table, and the physics the runs must show: both levels hold the RCM
//! under 1 mm in push-x while the tool really pivots, halving M halves the time constant, and the
//! pivot rate under the held push approaches F/B.

use std::path::{Path, PathBuf};
use std::process::Command;

use holder_cli::compare::report::{COLUMNS, read_table};
use holder_replay::metrics::{
    Motion, RunLog, RunMetrics, fit_mass_damper, release_time, steady_response, touch_window,
};
use nalgebra::Vector3;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// How far a value may be from the committed one: `relative` of it plus `absolute`, by column.
/// Lockstep runs repeat exactly on one machine; the margin covers another machine's build. The
/// compute times depend on the machine and are not compared.
fn tolerance(column: &str) -> Option<(f64, f64)> {
    Some(match column {
        "max_rcm_mm" | "rms_rcm_mm" => (0.05, 0.01),
        "max_trocar_force_n" => (0.05, 0.02),
        "settling_s" => (0.05, 0.02),
        "overshoot_pct" => (0.05, 0.5),
        "oscillation_um" => (0.1, 0.2),
        "peak_tool_speed_m_s" | "peak_tip_speed_m_s" => (0.05, 0.002),
        "view_mm_per_n" => (0.05, 0.1),
        "drift_mm" => (0.1, 0.01),
        "pivot_time_constant_s" => (0.05, 0.002),
        "faulted" | "co_worked" => (0.0, 0.0),
        _ => return None,
    })
}

fn pivot_angle(run: &RunLog) -> f64 {
    let (touch, _) = touch_window(run).expect("the hand touched");
    let release = release_time(run).expect("the hand let go");
    let z = |t: f64| run.truth_at(t).expect("truth").rotation * Vector3::z();
    z(touch).dot(&z(release)).clamp(-1.0, 1.0).acos()
}

#[test]
fn reduced_comparison_matches_the_committed_table_and_shows_the_physics() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let logs = dir.path().join("logs");
    let run = Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        .args(["compare", "--reduced", "--jobs", "2", "--out"])
        .arg(&out)
        .arg("--logs")
        .arg(&logs)
        .output()
        .expect("holder compare runs");
    assert!(
        run.status.success(),
        "holder compare failed:\n{}\n{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    for f in [
        "report.md",
        "table.csv",
        "figure2.png",
        "figure8.png",
        "figure9.png",
    ] {
        let bytes = std::fs::read(out.join(f)).unwrap_or_else(|_| panic!("{f} written"));
        assert!(bytes.len() > 1000, "{f}: {} bytes", bytes.len());
    }

    // The table against the committed one, column by column.
    let got = read_table(&out.join("table.csv")).expect("table reads");
    let want = read_table(&root().join("docs/comparison/reduced/table.csv")).expect("committed");
    assert_eq!(
        got.iter().map(|r| &r.id).collect::<Vec<_>>(),
        want.iter().map(|r| &r.id).collect::<Vec<_>>(),
        "the same runs"
    );
    let mut off = Vec::new();
    for (g, w) in got.iter().zip(&want) {
        for (i, column) in COLUMNS.iter().enumerate() {
            let Some((rel, abs)) = tolerance(column) else {
                continue;
            };
            match (g.values[i], w.values[i]) {
                (Some(a), Some(b)) if (a - b).abs() <= rel * b.abs() + abs => {}
                (None, None) => {}
                (a, b) => off.push(format!("{} {column}: {a:?}, committed {b:?}", g.id)),
            }
        }
    }
    assert!(off.is_empty(), "outside the tolerance:\n{}", off.join("\n"));

    let read = |id: &str| RunLog::read(&logs.join(format!("{id}.mcap"))).expect("log reads");
    // Both levels hold the RCM under 1 mm in push-x while the tool really pivots, and the
    // pivot rate under the held push is F/B (the measured moment past the deadband over B).
    for level in ["command", "servo"] {
        let r = read(&format!("push-x-{level}-nominal"));
        let m = RunMetrics::of(&r);
        assert!(
            !m.faulted && m.co_worked,
            "{level}: co-worked without a fault"
        );
        assert!(m.max_rcm_mm < 1.0, "{level}: RCM error {} mm", m.max_rcm_mm);
        let angle = pivot_angle(&r).to_degrees();
        assert!(angle > 20.0, "{level}: the shaft pivoted {angle} degrees");
        let tip_moved = m.view_mm_per_n.expect("a push") * 5.0;
        assert!(tip_moved > 20.0, "{level}: the tip moved {tip_moved} mm");
        let (rate, f_over_b) = steady_response(&r, Motion::Pivot).expect("a held push");
        assert!(
            (rate / f_over_b - 1.0).abs() < 0.03,
            "{level}: pivot rate {rate} rad/s, F/B {f_over_b} rad/s"
        );
        let hold = RunMetrics::of(&read(&format!("hands-off-{level}-nominal")));
        let drift = hold.drift_mm.expect("hands-off co-worked");
        assert!(drift < 0.5, "{level}: hands-off drift {drift} mm");
    }
    // Halving the rotational mass halves the time constant (B = 2 N m s/rad).
    let tau = |m: f64| {
        let r = read(&format!("push-x-command-nominal-m{m}"));
        let fit = fit_mass_damper(&r, Motion::Pivot).expect("a fit");
        let t = fit.time_constant();
        assert!(
            (t / (m / 2.0) - 1.0).abs() < 0.1,
            "M = {m}: time constant {t} s, M/B = {} s",
            m / 2.0
        );
        t
    };
    let (full, half) = (tau(0.4), tau(0.2));
    assert!(
        (half / full - 0.5).abs() < 0.03,
        "halving M: {half} s against {full} s"
    );
}

/// The committed reduced table is the one `holder compare --reduced` writes: its runs are the
/// reduced plan's.
#[test]
fn the_committed_reduced_table_names_the_reduced_plan() {
    let rows = read_table(&root().join("docs/comparison/reduced/table.csv")).expect("reads");
    let dir = tempfile::tempdir().unwrap();
    let plan =
        holder_cli::compare::plan::plan(holder_cli::compare::Size::Reduced, &root(), dir.path())
            .unwrap();
    assert_eq!(
        rows.iter().map(|r| r.id.as_str()).collect::<Vec<_>>(),
        plan.iter().map(|s| s.id.as_str()).collect::<Vec<_>>()
    );
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    assert!(
        read_table(&bad).is_err(),
        "a file that is not a table is refused"
    );
}
