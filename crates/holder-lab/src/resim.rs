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

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use holder_log::merge::{MergePart, merge_logs};
use holder_log::{LogReader, Record, WrenchFrame};
use holderd::config::Loaded;
use holderd::controller::State;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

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

/// One run in figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunFigures {
    /// Control steps logged.
    pub steps: u64,
    /// Largest RCM error while registered, mm.
    pub rcm_error_max_mm: f64,
    /// RMS RCM error over the same steps, mm.
    pub rcm_error_rms_mm: f64,
    /// Largest lateral trocar force, N: the body wall's true force when the log has the
    /// simulator's truth, else the controller's estimate.
    pub trocar_force_max_n: f64,
    /// Largest speed of the tool origin, m/s.
    pub peak_speed_mps: f64,
    /// Farthest the tool origin moved from where it was when the hand first pushed, mm.
    pub travel_mm: f64,
    /// Largest hand force, N.
    pub hand_force_max_n: f64,
    /// `travel_mm / hand_force_max_n`, mm/N.
    pub travel_per_newton_mm: f64,
    /// Time constant of the holder's motion after the hand lets go (an exponential fitted to
    /// the decay of the admittance speed), s; `None` when there is no clean decay.
    pub time_constant_s: Option<f64>,
    /// Faults the controller raised.
    pub faults: Vec<String>,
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

/// Figures of one run, read from its log.
pub fn run_figures(reader: &LogReader) -> Result<RunFigures> {
    let mut fig = RunFigures::default();
    let mut sum_sq = 0.0;
    let mut registered_steps = 0u64;
    let mut estimate_max: f64 = 0.0;
    let mut wall_max: f64 = 0.0;
    let mut has_truth = false;
    // (t, position) of the tool origin: the truth when there is one, else the controller's.
    let mut truth_path: Vec<(f64, Vector3<f64>)> = Vec::new();
    let mut pose_path: Vec<(f64, Vector3<f64>)> = Vec::new();
    let mut hand: Vec<(f64, f64)> = Vec::new();
    // (t, admittance linear speed) while co-working.
    let mut adm: Vec<(f64, f64)> = Vec::new();
    let mut last_fault = 0u32;
    for item in reader.records() {
        let (_, record) = item?;
        match record {
            Record::ControllerState(s) => {
                fig.steps += 1;
                if s.fault_code != 0 && s.fault_code != last_fault {
                    fig.faults.push(s.fault_text.as_str().to_string());
                }
                last_fault = s.fault_code;
                // The RCM error counts while the port is held (holding or co-working).
                let held = [State::Holding.code(), State::CoWorking.code()];
                if held.contains(&u32::from(s.mode)) && s.rcm_error.is_finite() {
                    registered_steps += 1;
                    fig.rcm_error_max_mm = fig.rcm_error_max_mm.max(s.rcm_error * 1e3);
                    sum_sq += (s.rcm_error * 1e3).powi(2);
                }
                if s.trocar_force.is_finite() {
                    estimate_max = estimate_max.max(s.trocar_force);
                }
                let v = Vector3::from_column_slice(&s.admittance_velocity[..3]).norm();
                adm.push((s.time_ns as f64 * 1e-9, v));
            }
            Record::SimTruth(t) => {
                has_truth = true;
                let wall = Vector3::from(t.body_wall_force);
                let q = t.tool_orientation;
                let z = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[3], q[0], q[1], q[2],
                )) * Vector3::z();
                // The lateral part: the wall's force across the shaft.
                wall_max = wall_max.max((wall - z * z.dot(&wall)).norm());
                let time = t.time_ns as f64 * 1e-9;
                truth_path.push((time, Vector3::from(t.tool_position)));
                hand.push((time, Vector3::from(t.hand_force).norm()));
            }
            Record::ToolPose(p) => {
                pose_path.push((p.time_ns as f64 * 1e-9, Vector3::from(p.position)));
            }
            Record::Wrench(w) if w.frame == WrenchFrame::World && !has_truth => {
                hand.push((w.time_ns as f64 * 1e-9, Vector3::from(w.force).norm()));
            }
            _ => {}
        }
    }
    if registered_steps > 0 {
        fig.rcm_error_rms_mm = (sum_sq / registered_steps as f64).sqrt();
    }
    fig.trocar_force_max_n = if has_truth { wall_max } else { estimate_max };
    let path = if has_truth { &truth_path } else { &pose_path };
    fig.hand_force_max_n = hand.iter().map(|h| h.1).fold(0.0, f64::max);
    // Where the tool was when the hand started to push (5 % of its peak).
    let threshold = 0.05 * fig.hand_force_max_n;
    let push_start = hand.iter().find(|h| h.1 > threshold).map(|h| h.0);
    let release = hand.iter().rev().find(|h| h.1 > threshold).map(|h| h.0);
    if let Some(start) = push_start {
        let origin = path
            .iter()
            .rev()
            .find(|p| p.0 <= start)
            .or(path.first())
            .map(|p| p.1);
        if let Some(o) = origin {
            fig.travel_mm = path
                .iter()
                .filter(|p| p.0 >= start)
                .map(|p| (p.1 - o).norm() * 1e3)
                .fold(0.0, f64::max);
        }
    }
    fig.peak_speed_mps = path
        .windows(2)
        .filter(|w| w[1].0 > w[0].0)
        .map(|w| (w[1].1 - w[0].1).norm() / (w[1].0 - w[0].0))
        .fold(0.0, f64::max);
    if fig.hand_force_max_n > 0.0 {
        fig.travel_per_newton_mm = fig.travel_mm / fig.hand_force_max_n;
    }
    fig.time_constant_s = release.and_then(|r| decay_time_constant(&adm, r));
    Ok(fig)
}

/// The time constant of an exponential decay of `speed` (t, m/s) after `release` (s): a
/// least-squares line through `ln(speed)` from where the speed has fallen to 80 % of its value
/// at the release to where it reaches 5 % (the part where the holder coasts under its own
/// virtual mass and damping, the hand's edge and the noise floor left out).
pub fn decay_time_constant(speed: &[(f64, f64)], release: f64) -> Option<f64> {
    let after: Vec<(f64, f64)> = speed.iter().copied().filter(|s| s.0 >= release).collect();
    let v0 = after.first()?.1;
    if !(v0 > 1e-6) {
        return None;
    }
    let window: Vec<(f64, f64)> = after
        .iter()
        .copied()
        .skip_while(|s| s.1 > 0.8 * v0)
        .take_while(|s| s.1 > 0.05 * v0)
        .collect();
    if window.len() < 5 {
        return None;
    }
    let n = window.len() as f64;
    let (mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0);
    for &(t, v) in &window {
        let y = v.ln();
        st += t;
        sy += y;
        stt += t * t;
        sty += t * y;
    }
    let slope = (n * sty - st * sy) / (n * stt - st * st);
    (slope < 0.0).then(|| -1.0 / slope)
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

    // The patient and the operator's script: the session's scenario or the user's.
    let scenario_toml = match (&opts.scenario, session.get("sim_scenario_toml")) {
        (Some(s), _) => crate::up::config_text(&opts.root, s, "scenarios")?,
        (None, Some(text)) => text.clone(),
        (None, None) => bail!(
            "{}: the log does not say which patient and operator script it ran (no sim_scenario \
             in its [log.session] notes); give --scenario NAME",
            opts.log.display()
        ),
    };
    let (rows, hand_source) = hand_of(&reader)?;
    write_hand_csv(&dir.join("hand.csv"), &rows)?;
    let scenario_path = dir.join("scenario.toml");
    std::fs::write(
        &scenario_path,
        resim_scenario(&scenario_toml, &opts.log.display().to_string())?,
    )?;
    holder_sim::scenario::Scenario::from_file(&scenario_path)
        .context("the scenario built from the log")?;
    let plant = match (&opts.plant, session.get("sim_plant_toml")) {
        (Some(p), _) => p.clone(),
        (None, Some(text)) => {
            let p = dir.join("plant.toml");
            std::fs::write(&p, text)?;
            p.display().to_string()
        }
        (None, None) => "nominal".to_string(),
    };
    let seed = session
        .get("sim_seed")
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);

    // The recorded configuration with its robot model, changed by the overrides.
    let urdf = reader
        .urdf()?
        .with_context(|| format!("{}: no robot model in the log", opts.log.display()))?;
    let urdf_path = dir.join("robot.urdf");
    std::fs::write(&urdf_path, urdf)?;
    let config_path = dir.join("recorded.toml");
    std::fs::write(&config_path, &config_toml)?;
    let recorded = Loaded::from_file(&config_path)
        .and_then(|l| {
            l.with_overrides(&[format!("robot.urdf={:?}", urdf_path.display().to_string())])
        })
        .context("the log's configuration")?;
    std::fs::write(&config_path, recorded.effective_toml())?;
    // Refuse bad overrides before anything starts.
    recorded
        .with_overrides(&opts.sets)
        .context("the --set overrides")?;
    let c = &recorded.config;
    let duration = session
        .get("sim_duration_s")
        .and_then(|s| s.parse::<f64>().ok());

    let new_log = dir.join("resim.mcap");
    let run = UpOptions {
        scenario: scenario_path.display().to_string(),
        level: c.controller.level.to_string(),
        mode: "lockstep".into(),
        log: new_log.clone(),
        config: Some(config_path),
        plant,
        seed,
        duration,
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
    let rerun = LogReader::open(&new_log)?;
    let summary = merge_logs(
        &opts.out,
        &[
            MergePart {
                reader: &rerun,
                prefix: "",
            },
            MergePart {
                reader: &reader,
                prefix: "/recorded",
            },
        ],
    )?;
    if summary.messages.contains(&0) {
        bail!("{}: a run wrote no messages", opts.out.display());
    }
    Ok(ResimReport {
        sets: opts.sets.clone(),
        hand_source,
        recorded: run_figures(&reader)?,
        resim: run_figures(&rerun)?,
        out: opts.out.clone(),
        note:
            "Closed loop: the recorded hand wrench pushed the rerun holder, which reacted to the \
               changed controller. The hand is played back against time and does not adapt to \
               how the holder moves."
                .into(),
    })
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
