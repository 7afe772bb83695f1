//! `holder compare --reduced` end to end: 24 whole-system lockstep runs (push-x and hands-off
//! at both controller levels with five seeds each, push-x with two rotational masses and from
//! the tilted start of figures 8 and 9), their table compared with the committed reduced table
//! within its seed spread, and the
//! physics the runs must show, judged by the simulator's ground truth: both levels hold the
//! true RCM under 1 mm in push-x while the tool really pivots, halving M halves the time
//! constant, and the pivot rate under the held push approaches F/B.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use holder_lab::compare::report::{COLUMNS, TableRow, read_table};
use holder_lab::compare::stats::Spread;
use holder_lab::metrics::{
    Motion, RunLog, RunMetrics, fit_mass_damper, release_time, steady_response, touch_window,
};
use nalgebra::Vector3;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The margin beyond the committed seed spread, by column (absolute, in the column's unit):
/// lockstep runs repeat exactly on one machine, and the margin covers another machine's build.
fn margin(column: &str) -> f64 {
    match column {
        "max_rcm_mm" | "rms_rcm_mm" | "est_max_rcm_mm" | "rcm_estimate_error_mm" => 0.005,
        "max_trocar_force_n" | "est_max_trocar_force_n" | "trocar_force_estimate_error_n" => 0.02,
        "settling_s" | "pivot_time_constant_s" => 0.01,
        "overshoot_pct" => 0.5,
        "oscillation_um" => 0.2,
        "peak_tool_speed_m_s" | "peak_tip_speed_m_s" => 0.002,
        "view_mm_per_n" => 0.05,
        "drift_mm" => 0.01,
        _ => 0.0,
    }
}

/// The rows of a table by (group, level, plant, scenario), each with its seeds' values.
fn rows(table: &[TableRow]) -> BTreeMap<[String; 4], Vec<&TableRow>> {
    let mut out: BTreeMap<[String; 4], Vec<&TableRow>> = BTreeMap::new();
    for r in table {
        out.entry(r.labels.clone()).or_default().push(r);
    }
    out
}

/// Where a fresh table leaves its committed copy: a row's median outside the committed
/// range (widened by the column's margin), or a fault or co-working that differs.
fn outside(got: &[TableRow], want: &[TableRow]) -> Vec<String> {
    let (got, want) = (rows(got), rows(want));
    let mut off = Vec::new();
    if got.keys().collect::<Vec<_>>() != want.keys().collect::<Vec<_>>() {
        off.push("the tables have different rows".to_string());
        return off;
    }
    for (key, g) in &got {
        let w = &want[key];
        for (i, column) in COLUMNS.iter().enumerate() {
            let spread =
                |rows: &[&TableRow]| Spread::of(rows.iter().filter_map(|r| r.values[i]).collect());
            match (spread(g), spread(w)) {
                (Some(a), Some(b)) => {
                    let m = margin(column);
                    let exact = matches!(*column, "faulted" | "co_worked");
                    let inside = if exact {
                        a.min == b.min && a.max == b.max
                    } else {
                        a.median >= b.min - m && a.median <= b.max + m
                    };
                    if !inside {
                        off.push(format!(
                            "{key:?} {column}: median {}, committed [{}, {}]",
                            a.median, b.min, b.max
                        ));
                    }
                }
                (None, None) => {}
                (a, b) => off.push(format!("{key:?} {column}: {a:?}, committed {b:?}")),
            }
        }
    }
    off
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

    // The table against the committed one, within its seed spread; the seeds must spread
    // (a lockstep run is bit-exact, so a zero spread means a seed did not take).
    let got = read_table(&out.join("table.csv")).expect("table reads");
    let want = read_table(&root().join("docs/comparison/reduced/table.csv")).expect("committed");
    let off = outside(&got, &want);
    assert!(
        off.is_empty(),
        "outside the seed spread:\n{}",
        off.join("\n")
    );
    // The estimated port force reads the sensor's noise in every run, whatever the arm does.
    let noisy = COLUMNS
        .iter()
        .position(|c| *c == "est_max_trocar_force_n")
        .unwrap();
    for (key, seeds) in rows(&got).iter().filter(|(k, _)| k[0] == "table") {
        let s = Spread::of(seeds.iter().filter_map(|r| r.values[noisy]).collect()).unwrap();
        assert_eq!(s.n, 5, "{key:?}: five seeds");
        assert!(s.width() > 0.0, "{key:?}: the seeds spread the estimate");
    }
    let i = COLUMNS.iter().position(|c| *c == "max_rcm_mm").unwrap();
    // A table off its committed copy is caught.
    let mut moved = want.clone();
    let first = moved[0].labels.clone();
    for r in moved.iter_mut().filter(|r| r.labels == first) {
        r.values[i] = r.values[i].map(|v| v + 0.5);
    }
    assert!(
        !outside(&got, &moved).is_empty(),
        "a moved median is caught"
    );

    let read = |id: &str| RunLog::read(&logs.join(format!("{id}.mcap"))).expect("log reads");
    // Both levels hold the RCM under 1 mm in push-x while the tool really pivots, and the
    // pivot rate under the held push is F/B (the hand's true moment past the deadband over B).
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
        holder_lab::compare::plan::plan(holder_lab::compare::Size::Reduced, &root(), dir.path())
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

/// `holder compare` never overwrites a report unless told to: a folder that holds one is
/// refused before any run, and the report is left as it was.
#[test]
fn an_existing_report_is_not_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("report.md"), "the committed report").unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        .args(["compare", "--reduced", "--out"])
        .arg(dir.path())
        .output()
        .expect("holder compare runs");
    assert!(!run.status.success(), "refused");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("refusing to overwrite") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("report.md")).unwrap(),
        "the committed report"
    );
}
