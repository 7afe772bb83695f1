//! `holder bench loop` end to end: the smoke run CI makes (30 s of the three real processes in
//! real time, then the bare reference loop), checking that the report and the plot are produced
//! and that every figure is sane (finite, positive, percentiles in order). No timing threshold:
//! the machine's load decides the figures.

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The figures of one report row: p50, p99, p99.9, max, mean (us) and the count.
fn row(report: &str, label: &str) -> ([f64; 5], u64) {
    let line = report
        .lines()
        .find(|l| l.trim_start().starts_with(label))
        .unwrap_or_else(|| panic!("no row {label:?} in\n{report}"));
    let fields: Vec<&str> = line.trim_start()[label.len()..]
        .split_whitespace()
        .collect();
    assert_eq!(fields.len(), 6, "row {label:?}: {line}");
    let v: Vec<f64> = fields[..5]
        .iter()
        .map(|f| f.parse().unwrap_or_else(|_| panic!("{f:?} in {line}")))
        .collect();
    let n = fields[5]
        .parse()
        .unwrap_or_else(|_| panic!("count in {line}"));
    ([v[0], v[1], v[2], v[3], v[4]], n)
}

/// The whole numbers in a line, in order.
fn counts(line: &str) -> Vec<u64> {
    line.split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect()
}

/// `holder bench loop` with `args`; its report, once it has succeeded.
fn bench_loop(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        .args(["bench", "loop"])
        .args(args)
        .output()
        .expect("holder bench loop runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "holder bench loop failed\nstdout:\n{stdout}\nstderr:\n{stderr}"
    );
    stdout.into_owned()
}

#[test]
fn a_30_second_run_reports_every_figure_and_draws_the_histograms() {
    let dir = tempfile::tempdir().unwrap();
    let plot = dir.path().join("loop.png");
    let plot_arg = plot.to_str().unwrap();
    let stdout = bench_loop(&[
        "--rate",
        "1000",
        "--seconds",
        "30",
        "--reference-seconds",
        "5",
        "--plot",
        plot_arg,
    ]);
    println!("{stdout}");

    // The rows in report order; a reference row follows each but sample-to-command.
    let labels = [
        "robot cycle-period jitter",
        "bare reference loop",
        "holderd wake-up latency",
        "sample-to-command",
        "compute (thread CPU time)",
    ];
    for label in labels {
        let (v, n) = row(&stdout, label);
        assert!(n > 0, "{label}: no values");
        assert!(
            v.iter().all(|x| x.is_finite() && *x > 0.0),
            "{label}: {v:?}"
        );
        assert!(
            v[0] <= v[1] && v[1] <= v[2] && v[2] <= v[3],
            "{label}: percentiles out of order: {v:?}"
        );
        assert!(v[4] <= v[3], "{label}: mean above max: {v:?}");
    }
    // The simulator paced every tick of the 30 s: 30000 starts, 29999 periods.
    assert_eq!(row(&stdout, "robot cycle-period jitter").1, 29_999);
    // The three reference rows measured the 5 s reference loop.
    let refs: Vec<([f64; 5], u64)> = stdout
        .lines()
        .filter(|l| l.trim_start().starts_with("bare reference loop"))
        .map(|l| row(l, "bare reference loop"))
        .collect();
    assert_eq!(refs.len(), 3, "{stdout}");
    assert_eq!(refs[0].1, 4_999, "the reference pacer's periods");
    assert!(
        refs[1].1 > 4_000 && refs[1].1 <= 5_000,
        "reference wake-ups: {}",
        refs[1].1
    );
    assert_eq!(refs[2].1, refs[1].1, "one compute time per wake-up");
    // Each reference cycle spends at least the daemon's mean compute time (printed to 0.1 us).
    let (compute, _) = row(&stdout, "compute (thread CPU time)");
    assert!(
        refs[2].0[0] >= compute[4] - 0.1,
        "reference compute p50 {} us under the daemon's mean {} us",
        refs[2].0[0],
        compute[4]
    );
    // Every logged cycle is counted, and overruns are whole counts no larger than the cycles.
    let over = stdout
        .lines()
        .find(|l| l.contains("overruns:"))
        .expect("overruns line");
    let nums = counts(over);
    assert_eq!(nums.len(), 3, "{over}");
    assert!(nums[2] > 29_000 && nums[2] <= 30_000, "{over}");
    assert!(nums[0] <= nums[2] && nums[1] <= nums[2], "{over}");
    // The reference's overruns, by the same rule, over its own cycles (one per wake-up).
    let over = stdout
        .lines()
        .find_map(|l| {
            l.trim_start()
                .strip_prefix("overruns of the bare reference loop: ")
        })
        .expect("the reference's overruns line");
    let nums = counts(over);
    assert_eq!(nums.len(), 3, "{over}");
    assert_eq!(nums[2], refs[1].1, "{over}");
    assert!(nums[0] <= nums[2] && nums[1] <= nums[2], "{over}");
    assert!(stdout.contains("against the reference:"), "{stdout}");
    // The waiting reference loop sleeps between samples: well under a whole core.
    let cpu = stdout
        .lines()
        .find_map(|l| l.trim_start().strip_prefix("reference waiter CPU: "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse::<f64>().ok())
        .expect("the waiter's CPU share");
    assert!(cpu > 0.0 && cpu < 90.0, "waiter CPU {cpu} %");
    assert!(stdout.contains("daemon faults: "), "{stdout}");
    // The host's steal time for both parts: whole milliseconds, or said to be missing.
    let steal = stdout
        .lines()
        .find_map(|l| l.trim_start().strip_prefix("host steal (all cores): "))
        .expect("the steal line");
    let parts: Vec<&str> = steal.split(", ").collect();
    assert_eq!(parts.len(), 2, "{steal}");
    for (part, during) in parts.iter().zip(["the system run", "the reference"]) {
        let (amount, rest) = part.split_once(" during ").expect("two parts");
        assert_eq!(rest, during, "{steal}");
        assert!(
            amount == "not reported"
                || amount
                    .strip_suffix(" ms")
                    .is_some_and(|v| v.parse::<u64>().is_ok()),
            "{steal}"
        );
    }

    let png = std::fs::read(&plot).expect("the plot is written");
    assert_eq!(&png[..4], b"\x89PNG");
    assert!(
        png.len() > 10_000,
        "a plot with curves: {} bytes",
        png.len()
    );
}

#[test]
fn the_reference_pacer_stops_on_sigterm_and_keeps_the_ticks_it_paced() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("iox");
    std::fs::create_dir(&root).unwrap();
    let _cleanup = holder_msgs::InstanceCleanup::new(&root);
    let out = dir.path().join("pacing.bin");
    // 100 s worth of ticks at 1 kHz; stopped after about one.
    let mut child = Command::new(env!("CARGO_BIN_EXE_holder"))
        .args(["bench", "pacer", "--iceoryx-root"])
        .arg(&root)
        .args(["--rate", "1000", "--ticks", "100000", "--out"])
        .arg(&out)
        .spawn()
        .expect("holder bench pacer starts");
    std::thread::sleep(std::time::Duration::from_millis(1200));
    // SAFETY: kill(2) on our own running child.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            std::time::Instant::now() < until,
            "the pacer did not stop on SIGTERM"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
    let starts = holder_sim::process::read_pacing_log(&out).expect("a whole pacing log");
    // It paces after a 200 ms start: about 1000 ticks in the second left, far from 100000.
    assert!(
        (100..20_000).contains(&starts.len()),
        "{} ticks",
        starts.len()
    );
    assert!(
        starts.windows(2).all(|w| w[1] > w[0]),
        "tick starts go forward"
    );
    // Over the run the ticks keep to the 1 kHz schedule: never faster, and slower only by the
    // hold-ups of a loaded machine, after which the pacing restarts from now.
    let span = (starts[starts.len() - 1] - starts[0]) as f64 * 1e-9;
    let rate = (starts.len() - 1) as f64 / span;
    assert!((300.0..=1100.0).contains(&rate), "rate {rate} Hz");
}

#[test]
fn rounds_alternate_the_two_loops_and_count_every_part() {
    // 4 s of the system and 2 s of the reference, in two rounds of 2 s and 1 s each.
    let stdout = bench_loop(&[
        "--seconds",
        "4",
        "--reference-seconds",
        "2",
        "--rounds",
        "2",
    ]);
    assert!(
        stdout.contains("system 4.0 s, reference 2.0 s, alternating in 2 rounds"),
        "{stdout}"
    );
    // Each round's pacing gives its own periods: 2 x 1999 for the system, 2 x 999 for the
    // reference (a period never spans two rounds).
    assert_eq!(
        row(&stdout, "robot cycle-period jitter").1,
        3_998,
        "{stdout}"
    );
    let (_, reference_periods) = row(&stdout, "bare reference loop");
    assert_eq!(reference_periods, 1_998, "{stdout}");
    // Both rounds' cycles are in the daemon's figures.
    let (_, wakes) = row(&stdout, "holderd wake-up latency");
    assert!(wakes > 3_800 && wakes <= 4_000, "{stdout}");
    let over = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("overruns:"))
        .expect("overruns line");
    assert_eq!(counts(over)[2], wakes, "{over}");
    // The robot's count of late commands, summed over the rounds, is no more than the cycles.
    let late = stdout
        .lines()
        .find_map(|l| {
            l.trim_start()
                .strip_prefix("commands the robot took as late (past half a period): ")
        })
        .and_then(|n| n.parse::<u64>().ok())
        .unwrap_or_else(|| panic!("the robot's late commands: {stdout}"));
    assert!(late <= wakes, "{late} late of {wakes}");
    // One faults line for both rounds.
    assert_eq!(stdout.matches("daemon faults: ").count(), 1, "{stdout}");
}
