//! `holder compare`: the paper's comparison of the two places the RCM is held (the command
//! level, eq. 21, and the servo level, eq. 22), reproduced from whole-system lockstep runs and
//! taken further.
//!
//! [`plan`] lists the runs; each is an ordinary `holder up --mode lockstep` (the simulator, the
//! sensor driver and holderd as three processes, [`crate::up`]), started as a child process of
//! this binary so its output stays out of the progress bar, and `jobs` of them run at once.
//! Every log is measured with `crate::metrics`; [`report`] writes the markdown report
//! and the table as CSV, [`figures`] the paper's figures 2, 3, 8 and 9.

pub mod arms;
mod claims;
pub mod figures;
mod guard;
pub mod plan;
pub mod report;
mod report_text;
pub mod stats;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crate::metrics::{RunLog, RunMetrics};
use anyhow::{Context, Result, bail};

pub use plan::{Group, RunSpec, Size};

/// Options of `holder compare`.
#[derive(Clone, Debug)]
pub struct CompareOptions {
    /// Where the report, the table and the figures go.
    pub out: PathBuf,
    /// The full comparison or the reduced one.
    pub size: Size,
    /// Runs at once (each is three processes that take turns, about one core).
    pub jobs: usize,
    /// The workspace folder holding models/ and config/.
    pub root: PathBuf,
    /// Keep the MCAP logs in this folder (default: a temporary folder, removed afterwards).
    pub logs: Option<PathBuf>,
    /// Show a progress bar (drawn only on a terminal).
    pub progress: bool,
}

/// One finished run: its plan, its figures, and its series where a figure needs them.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// What was run.
    pub spec: RunSpec,
    /// What it measured.
    pub metrics: RunMetrics,
    /// The series (kept for the runs figures draw).
    pub log: Option<RunLog>,
    /// The log file.
    pub path: PathBuf,
    /// Wall time of the run, s.
    pub wall_s: f64,
}

/// What a comparison produced.
#[derive(Clone, Debug)]
pub struct CompareReport {
    /// Every run, in plan order.
    pub runs: Vec<RunResult>,
    /// Files written.
    pub outputs: Vec<PathBuf>,
    /// Wall time of all runs, s.
    pub wall_s: f64,
}

/// Whether a run's series stay in memory after it is measured: the figures' runs, the
/// stiffness runs and the first seed of the nominal push-x rows.
fn keeps_series(spec: &RunSpec) -> bool {
    match spec.group {
        Group::Mass(_) | Group::Damping(_) | Group::Tilted | Group::Stiffness => true,
        Group::Table => spec.scenario == "push-x" && spec.seed == 0,
        _ => false,
    }
}

/// Runs one spec through `holder up` (this executable) and measures its log.
fn run_one(spec: &RunSpec, root: &Path, log_dir: &Path) -> Result<RunResult> {
    let started = Instant::now();
    let log = log_dir.join(format!("{}.mcap", spec.id));
    let exe = std::env::current_exe().context("cannot find the holder executable")?;
    let mut cmd = Command::new(exe);
    cmd.current_dir(root)
        .args(["up", "--mode", "lockstep", "--scenario", &spec.scenario_arg])
        .args(["--level", spec.level, "--plant", &spec.plant_arg])
        .args(["--rate", &spec.rate.to_string()])
        .args(["--seed", &(spec.seed + 1).to_string(), "--log"])
        .arg(&log);
    for s in &spec.sets {
        cmd.args(["--set", s]);
    }
    if !spec.sim_args.is_empty() {
        cmd.arg("--").args(&spec.sim_args);
    }
    let out = cmd
        .output()
        .with_context(|| format!("{}: cannot start holder up", spec.id))?;
    // A procedure that never reached co-working is a result (`holder up` says so on stdout and
    // exits non-zero); anything else that fails the run is an error.
    let never_started =
        String::from_utf8_lossy(&out.stdout).contains("procedure: never reached co-working");
    if !out.status.success() && !never_started {
        bail!(
            "{}: holder up failed ({}):\n{}{}",
            spec.id,
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let series = RunLog::read(&log).with_context(|| format!("{}: reading its log", spec.id))?;
    let metrics = RunMetrics::of(&series);
    Ok(RunResult {
        spec: spec.clone(),
        metrics,
        log: keeps_series(spec).then_some(series),
        path: log,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

fn progress_bar(enabled: bool, len: u64) -> indicatif::ProgressBar {
    if !enabled {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "compare {bar:40} {pos}/{len} runs, {elapsed} ({eta} left) {msg}",
    ) {
        bar.set_style(style);
    }
    bar
}

/// Runs `runs` with `jobs` workers; `stop` (Ctrl-C) lets the running ones finish and starts
/// no more. A failed run is an error naming it, after the others have finished.
pub fn run_all(
    runs: &[RunSpec],
    root: &Path,
    log_dir: &Path,
    jobs: usize,
    progress: bool,
    stop: &AtomicBool,
) -> Result<Vec<RunResult>> {
    let next = Mutex::new(0usize);
    let results: Mutex<Vec<Option<Result<RunResult>>>> =
        Mutex::new((0..runs.len()).map(|_| None).collect());
    let bar = progress_bar(progress, runs.len() as u64);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, runs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let i = {
                        let mut n = next.lock().unwrap_or_else(|p| p.into_inner());
                        let i = *n;
                        *n += 1;
                        i
                    };
                    let Some(spec) = runs.get(i) else {
                        return;
                    };
                    bar.set_message(spec.id.clone());
                    let r = run_one(spec, root, log_dir);
                    results.lock().unwrap_or_else(|p| p.into_inner())[i] = Some(r);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    if stop.load(Ordering::Relaxed) {
        bail!("stopped");
    }
    let mut out = Vec::with_capacity(runs.len());
    for r in results.into_inner().unwrap_or_else(|p| p.into_inner()) {
        out.push(r.context("a run did not finish")??);
    }
    Ok(out)
}

/// The whole comparison: plan, runs, report and figures into `options.out`.
pub fn compare(options: &CompareOptions, stop: Arc<AtomicBool>) -> Result<CompareReport> {
    std::fs::create_dir_all(&options.out)
        .with_context(|| format!("cannot create {}", options.out.display()))?;
    let temp = tempfile::tempdir().context("cannot create a temporary folder")?;
    let log_dir = match &options.logs {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
            std::path::absolute(d)?
        }
        None => temp.path().to_path_buf(),
    };
    let runs = plan::plan(options.size, &options.root, &log_dir)?;
    let started = Instant::now();
    let run = |runs: &[RunSpec]| {
        run_all(
            runs,
            &options.root,
            &log_dir,
            options.jobs,
            options.progress,
            &stop,
        )
    };
    let mut results = run(&runs)?;
    // The servo level matched to the command level's port stiffness, as just measured.
    let stiffness: Vec<(String, f64)> = plan::PLANTS
        .iter()
        .filter_map(|p| {
            Some((
                p.to_string(),
                report_text::port_stiffness(&results, "command", p)?,
            ))
        })
        .collect();
    results.extend(run(&plan::matched(&stiffness))?);
    let wall_s = started.elapsed().as_secs_f64();
    let arms = match options.size {
        Size::Full => arms::render(&arms::run_arms(&options.root, &log_dir)?),
        Size::Reduced => String::new(),
    };
    let mut outputs = figures::draw_all(&results, &options.out)?;
    outputs.extend(report::write(&results, options, wall_s, &outputs, &arms)?);
    Ok(CompareReport {
        runs: results,
        outputs,
        wall_s,
    })
}

/// The `holder compare` command line.
#[derive(Clone, Debug, clap::Args)]
pub struct CompareArgs {
    /// Folder for report.md, table.csv and the figures (created; a folder that already holds
    /// a report is refused unless --force).
    #[arg(long, default_value = "comparison")]
    pub out: PathBuf,
    /// Overwrite a report already in --out (as when regenerating docs/comparison).
    #[arg(long)]
    pub force: bool,
    /// The few runs of the regression test instead of the whole comparison.
    #[arg(long)]
    pub reduced: bool,
    /// Runs at once (each takes about one core).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Keep the MCAP logs in this folder.
    #[arg(long)]
    pub logs: Option<PathBuf>,
}

/// `holder compare` as the binary runs it: the comparison, then the files it wrote.
pub fn run_cli(args: &CompareArgs) -> Result<std::process::ExitCode> {
    if args.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let existing = args.out.join("report.md");
    if existing.exists() && !args.force {
        bail!(
            "{} already holds a report; refusing to overwrite it (choose another --out, or \
             pass --force to replace it)",
            args.out.display()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let options = CompareOptions {
        out: args.out.clone(),
        size: if args.reduced {
            Size::Reduced
        } else {
            Size::Full
        },
        jobs: args.jobs,
        root: crate::up::find_root(),
        logs: args.logs.clone(),
        progress: true,
    };
    let report = compare(&options, stop)?;
    println!(
        "holder compare: {} runs in {:.1} s",
        report.runs.len(),
        report.wall_s
    );
    for o in &report.outputs {
        println!("wrote {}", o.display());
    }
    Ok(std::process::ExitCode::SUCCESS)
}
