//! `holder replay LOG --resim --set KEY=VALUE`: closed-loop what-if.
//!
//! The hand of the recorded session becomes a scenario and the whole system (simulator, sensor
//! driver, holderd) reruns in lockstep with the changed parameters; the arm now reacts to the new
//! controller, which the open-loop what-if cannot show. The hand is the simulator's ground truth
//! when the log has one (`/sim/truth`: the hand's force and its moment about the tool origin),
//! otherwise the controller's estimate of the external wrench (`/wrench/world`). It is played
//! back against time as a force and moment at the tool origin, so the same hand pushes the new
//! holder as it pushed the recorded one; a hand does not adapt to how the holder moves, and the
//! comparison says so.
//!
//! The patient, the operator's script, the plant and the noise seed come from the session notes
//! `holder up` logs (`[log.session]`), or from `--scenario` and `--plant` for a log of another
//! origin. The output is one MCAP with the new run on the usual topics (it replays bit-exact
//! with `holder replay`) and the recorded session under `/recorded`, and a comparison of the two.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use holder_log::merge::{MergePart, merge_logs};
use holder_log::{LogReader, Record, WrenchFrame};
use holderd::config::Loaded;
use serde::Serialize;

use crate::metrics::{RunLog, RunMetrics};
use crate::up::{UpOptions, up};

/// Options of a closed-loop what-if.
#[derive(Clone, Debug)]
pub struct ResimOptions {
    /// The recorded log.
    pub log: PathBuf,
    /// The changed parameters, `table.key=value`.
    pub sets: Vec<String>,
    /// The MCAP file to write (recorded and new run).
    pub out: PathBuf,
    /// The scenario (patient, operator script) when the log has no session notes.
    pub scenario: Option<String>,
    /// The simulator's plant when the log has no session notes.
    pub plant: Option<String>,
    /// The workspace folder holding models/ and config/.
    pub root: PathBuf,
    /// Print the children's output.
    pub verbose: bool,
}

/// One run in figures, each of them [`RunMetrics`]'s (the truth's where the log has the
/// simulator's truth).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunFigures {
    /// Control steps logged.
    pub steps: u64,
    /// Largest RCM error the controller measured while it held an RCM, mm.
    pub rcm_error_max_mm: f64,
    /// RMS of the same over the same steps, mm.
    pub rcm_error_rms_mm: f64,
    /// Largest lateral trocar force, N: the body wall's true force when the log has the
    /// simulator's truth, else the controller's estimate while it held an RCM.
    pub trocar_force_max_n: f64,
    /// Largest speed of the tool origin, m/s (0 without truth).
    pub peak_speed_mps: f64,
    /// Farthest the tool origin moved from where it was when the hand first touched it, mm (0
    /// without a touch or without truth).
    pub travel_mm: f64,
    /// Largest hand force, N (0 without truth).
    pub hand_force_max_n: f64,
    /// `travel_mm / hand_force_max_n`, mm/N.
    pub travel_per_newton_mm: f64,
    /// Time constant of the holder's motion after the hand lets go (an exponential fitted to
    /// the decay of the admittance speed, [`crate::metrics::release_time_constant`]), s; `None`
    /// when there is no clean decay (or no truth to say when the hand let go).
    pub time_constant_s: Option<f64>,
    /// Faults the controller raised.
    pub faults: Vec<String>,
}

impl RunFigures {
    /// The figures of `run` from its metrics `m`.
    pub fn of(run: &RunLog, m: &RunMetrics) -> RunFigures {
        let travel_mm = m.tool_travel_mm.unwrap_or(0.0);
        RunFigures {
            steps: m.cycles,
            rcm_error_max_mm: m.est_max_rcm_mm,
            rcm_error_rms_mm: m.est_rms_rcm_mm,
            trocar_force_max_n: if run.truth.is_empty() {
                m.est_max_trocar_force_n
            } else {
                m.max_trocar_force_n
            },
            peak_speed_mps: m.peak_tool_speed,
            travel_mm,
            hand_force_max_n: m.max_hand_force_n,
            travel_per_newton_mm: if m.max_hand_force_n > 0.0 {
                travel_mm / m.max_hand_force_n
            } else {
                0.0
            },
            time_constant_s: m.release_time_constant_s,
            faults: m.faults.clone(),
        }
    }
}

/// A closed-loop what-if's result.
#[derive(Clone, Debug, Serialize)]
pub struct ResimReport {
    /// The overrides.
    pub sets: Vec<String>,
    /// Where the hand came from.
    pub hand_source: String,
    /// The recorded session.
    pub recorded: RunFigures,
    /// The rerun with the changed parameters.
    pub resim: RunFigures,
    /// The merged MCAP.
    pub out: PathBuf,
    /// What the comparison means.
    pub note: String,
}

/// The hand of a log: `(t, force, moment about the tool origin)`, world axes, t in s from the
/// session's start.
fn hand_of(reader: &LogReader) -> Result<(Vec<[f64; 7]>, String)> {
    let mut truth = Vec::new();
    let mut estimate = Vec::new();
    let mut t0_inputs = None;
    for item in reader.records() {
        let (_, record) = item.with_context(|| format!("{}", reader.path().display()))?;
        match record {
            Record::SimTruth(s) => {
                let f = s.hand_force;
                let m = s.hand_torque;
                truth.push([s.time_ns as f64 * 1e-9, f[0], f[1], f[2], m[0], m[1], m[2]]);
            }
            Record::ControllerInput(i) => {
                t0_inputs.get_or_insert(i.joint_state_stamp_ns);
            }
            Record::Wrench(w) if w.frame == WrenchFrame::World => {
                let (f, m) = (w.force, w.torque);
                estimate.push([w.time_ns as f64 * 1e-9, f[0], f[1], f[2], m[0], m[1], m[2]]);
            }
            _ => {}
        }
    }
    let (mut rows, source) = if !truth.is_empty() {
        (
            truth,
            "the simulator's ground truth (/sim/truth)".to_string(),
        )
    } else if !estimate.is_empty() {
        // The estimate is logged at the step's time; the session starts at the first step.
        let t0 = estimate[0][0];
        for r in &mut estimate {
            r[0] -= t0;
        }
        (
            estimate,
            "the controller's estimated external wrench (/wrench/world)".to_string(),
        )
    } else {
        bail!(
            "{}: no hand to replay: the log has neither /sim/truth nor /wrench/world",
            reader.path().display()
        );
    };
    // Times must increase for the scenario; keep the first of equal stamps.
    rows.dedup_by(|b, a| b[0] <= a[0]);
    Ok((rows, source))
}

fn write_hand_csv(path: &Path, rows: &[[f64; 7]]) -> Result<()> {
    let mut text = String::with_capacity(rows.len() * 96);
    text.push_str("t,fx,fy,fz,mx,my,mz\n");
    for r in rows {
        let line: Vec<String> = r.iter().map(|v| format!("{v:e}")).collect();
        text.push_str(&line.join(","));
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The recorded scenario with its hand replaced by the recorded wrench.
fn resim_scenario(scenario_toml: &str, origin: &str) -> Result<String> {
    let mut table: toml::Table = toml::from_str(scenario_toml)
        .with_context(|| format!("{origin}: the scenario is not valid TOML"))?;
    let name = table
        .get("name")
        .and_then(|v| v.as_str())
        .unwrap_or("session")
        .to_string();
    table.insert("name".into(), toml::Value::String(format!("{name}-resim")));
    table.insert(
        "description".into(),
        toml::Value::String(format!(
            "The hand of a recorded {name} session, played back."
        )),
    );
    let mut hand = toml::Table::new();
    hand.insert("kind".into(), toml::Value::String("recorded".into()));
    hand.insert("file".into(), toml::Value::String("hand.csv".into()));
    table.insert(
        "hand".into(),
        toml::Value::Array(vec![toml::Value::Table(hand)]),
    );
    Ok(toml::to_string(&table)?)
}

/// The figures of the run logged at `path` ([`RunLog::read_any`], [`RunMetrics::of`]).
pub fn run_figures(path: &Path) -> Result<RunFigures> {
    let run = RunLog::read_any(path)?;
    Ok(RunFigures::of(&run, &RunMetrics::of(&run)))
}

/// Runs the closed-loop what-if.
pub fn resim(opts: &ResimOptions, stop: Arc<AtomicBool>) -> Result<ResimReport> {
    if opts.sets.is_empty() {
        bail!("--resim needs at least one --set KEY=VALUE to change");
    }
    let reader = LogReader::open(&opts.log)
        .with_context(|| format!("cannot read {}", opts.log.display()))?;
    reader.verify_schemas()?;
    let config_toml = reader
        .config_toml()
        .with_context(|| format!("{}: no configuration in the log", opts.log.display()))?
        .to_string();
    let session = reader
        .metadata(holderd::daemon::SESSION_METADATA)
        .cloned()
        .unwrap_or_default();
    let work = tempfile::Builder::new()
        .prefix("holder-resim-")
        .tempdir()
        .context("cannot create a work folder")?;
    let dir = work.path();
    let (scenario, hand_source) = write_scenario(opts, &reader, &session, dir)?;
    let plant = plant_arg(opts, &session, dir)?;
    let (config, recorded) = write_config(opts, &reader, &config_toml, dir)?;
    let new_log = dir.join("resim.mcap");
    let c = &recorded.config;
    let run = UpOptions {
        scenario: scenario.display().to_string(),
        level: c.controller.level.to_string(),
        mode: "lockstep".into(),
        log: new_log.clone(),
        config: Some(config),
        plant,
        seed: session
            .get("sim_seed")
            .and_then(|s| s.parse().ok())
            .unwrap_or(1),
        duration: session
            .get("sim_duration_s")
            .and_then(|s| s.parse::<f64>().ok()),
        rate: c.robot.rate_hz,
        set: opts.sets.clone(),
        sim_args: Vec::new(),
        root: opts.root.clone(),
        verbose: opts.verbose,
        iceoryx_root: None,
    };
    let report = up(&run, stop)?;
    if !report.clean {
        bail!("the rerun did not end cleanly:\n{}", report.summary);
    }
    merge(&opts.out, &reader, &new_log)?;
    Ok(ResimReport {
        sets: opts.sets.clone(),
        hand_source,
        recorded: run_figures(&opts.log)?,
        resim: run_figures(&new_log)?,
        out: opts.out.clone(),
        note:
            "Closed loop: the recorded hand wrench pushed the rerun holder, which reacted to the \
               changed controller. The hand is played back against time and does not adapt to \
               how the holder moves."
                .into(),
    })
}

/// The rerun's scenario, written into `dir` as `scenario.toml` with its hand `hand.csv`: the
/// patient and the operator's script of the session (or of `--scenario`), the hand the log's
/// (see [`hand_of`]). Returns the scenario's path and where the hand came from.
fn write_scenario(
    opts: &ResimOptions,
    reader: &LogReader,
    session: &BTreeMap<String, String>,
    dir: &Path,
) -> Result<(PathBuf, String)> {
    let scenario_toml = match (&opts.scenario, session.get("sim_scenario_toml")) {
        (Some(s), _) => crate::up::config_text(&opts.root, s, "scenarios")?,
        (None, Some(text)) => text.clone(),
        (None, None) => bail!(
            "{}: the log does not say which patient and operator script it ran (no sim_scenario \
             in its [log.session] notes); give --scenario NAME",
            opts.log.display()
        ),
    };
    let (rows, hand_source) = hand_of(reader)?;
    write_hand_csv(&dir.join("hand.csv"), &rows)?;
    let scenario_path = dir.join("scenario.toml");
    std::fs::write(
        &scenario_path,
        resim_scenario(&scenario_toml, &opts.log.display().to_string())?,
    )?;
    holder_sim::scenario::Scenario::from_file(&scenario_path)
        .context("the scenario built from the log")?;
    Ok((scenario_path, hand_source))
}

/// The simulator's plant for the rerun: `--plant`, else the session's (written into `dir`),
/// else the nominal plant.
fn plant_arg(
    opts: &ResimOptions,
    session: &BTreeMap<String, String>,
    dir: &Path,
) -> Result<String> {
    Ok(match (&opts.plant, session.get("sim_plant_toml")) {
        (Some(p), _) => p.clone(),
        (None, Some(text)) => {
            let p = dir.join("plant.toml");
            std::fs::write(&p, text)?;
            p.display().to_string()
        }
        (None, None) => "nominal".to_string(),
    })
}

/// The recorded configuration with the log's own robot model, written into `dir` for the
/// rerun's daemon; the `--set` overrides are refused here, before anything starts, when they
/// do not apply. Returns the file and the configuration.
fn write_config(
    opts: &ResimOptions,
    reader: &LogReader,
    config_toml: &str,
    dir: &Path,
) -> Result<(PathBuf, Loaded)> {
    let urdf = reader
        .urdf()?
        .with_context(|| format!("{}: no robot model in the log", opts.log.display()))?;
    let urdf_path = dir.join("robot.urdf");
    std::fs::write(&urdf_path, urdf)?;
    let config_path = dir.join("recorded.toml");
    std::fs::write(&config_path, config_toml)?;
    let recorded = Loaded::from_file(&config_path)
        .and_then(|l| {
            l.with_overrides(&[format!("robot.urdf={:?}", urdf_path.display().to_string())])
        })
        .context("the log's configuration")?;
    std::fs::write(&config_path, recorded.effective_toml())?;
    recorded
        .with_overrides(&opts.sets)
        .context("the --set overrides")?;
    Ok((config_path, recorded))
}

/// Writes `out`: the rerun logged at `rerun` on the usual topics and the recorded session of
/// `recorded` under `/recorded`.
fn merge(out: &Path, recorded: &LogReader, rerun: &Path) -> Result<()> {
    let rerun = LogReader::open(rerun)?;
    let summary = merge_logs(
        out,
        &[
            MergePart {
                reader: &rerun,
                prefix: "",
            },
            MergePart {
                reader: recorded,
                prefix: "/recorded",
            },
        ],
    )?;
    if summary.messages.contains(&0) {
        bail!("{}: a run wrote no messages", out.display());
    }
    Ok(())
}

impl ResimReport {
    /// The comparison as text.
    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "closed-loop what-if: {}", self.sets.join(", "));
        let _ = writeln!(s, "  hand: {}", self.hand_source);
        let _ = writeln!(s, "  {:<34} {:>12} {:>12}", "", "recorded", "rerun");
        let row = |s: &mut String, name: &str, a: f64, b: f64, unit: &str, prec: usize| {
            let _ = writeln!(
                s,
                "  {:<34} {:>12} {:>12}",
                format!("{name} ({unit})"),
                format!("{a:.prec$}"),
                format!("{b:.prec$}")
            );
        };
        let (r, n) = (&self.recorded, &self.resim);
        row(
            &mut s,
            "RCM error max",
            r.rcm_error_max_mm,
            n.rcm_error_max_mm,
            "mm",
            3,
        );
        row(
            &mut s,
            "RCM error RMS",
            r.rcm_error_rms_mm,
            n.rcm_error_rms_mm,
            "mm",
            3,
        );
        row(
            &mut s,
            "trocar force max",
            r.trocar_force_max_n,
            n.trocar_force_max_n,
            "N",
            2,
        );
        row(
            &mut s,
            "peak tool speed",
            r.peak_speed_mps * 1e3,
            n.peak_speed_mps * 1e3,
            "mm/s",
            1,
        );
        row(&mut s, "tool travel", r.travel_mm, n.travel_mm, "mm", 2);
        row(
            &mut s,
            "hand force max",
            r.hand_force_max_n,
            n.hand_force_max_n,
            "N",
            2,
        );
        row(
            &mut s,
            "travel per newton",
            r.travel_per_newton_mm,
            n.travel_per_newton_mm,
            "mm/N",
            3,
        );
        let tc = |t: Option<f64>| t.map_or_else(|| "-".to_string(), |t| format!("{:.1}", t * 1e3));
        let _ = writeln!(
            s,
            "  {:<34} {:>12} {:>12}",
            "time constant after release (ms)",
            tc(r.time_constant_s),
            tc(n.time_constant_s)
        );
        let faults = |f: &[String]| {
            if f.is_empty() {
                "none".to_string()
            } else {
                f.join("; ")
            }
        };
        let _ = writeln!(
            s,
            "  faults: recorded {}; rerun {}",
            faults(&r.faults),
            faults(&n.faults)
        );
        let _ = writeln!(
            s,
            "  log: {} (the recorded session under /recorded)",
            self.out.display()
        );
        let _ = writeln!(s, "  {}", self.note);
        s
    }
}

/// `holder replay --resim` as the binary runs it; exit 0 when the rerun completed.
pub fn run_cli(opts: &ResimOptions, json: bool, out: &mut dyn Write) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let report = resim(opts, stop)?;
    if json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        write!(out, "{}", report.render())?;
    }
    Ok(())
}
