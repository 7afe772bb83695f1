//! The replay loop: logged inputs through the controller, outputs compared bit for bit.
//!
//! Inputs are taken in recorded order (the log's per-topic sequence numbers, which also reveal
//! inputs lost with a skipped chunk). Each input is paired with the joint command logged for the
//! same tick at the same log time. A step is
//! - *matched* when the replayed command equals the logged one in every bit (tick, mode, count,
//!   values), see `holderd::records::same_command`;
//! - a *mismatch* otherwise (the first one is kept field by field);
//! - *after a gap* once inputs were lost: the controller missed them, so its state no longer is
//!   the logged one; the steps are replayed (for the summary, the signals and their CSV) but
//!   not compared;
//! - *without a command* when the file was cut off between an input and its command.
//!
//! With overrides (`--set`), a second controller built from the changed configuration takes the
//! same inputs: open loop, the recorded arm did not react to its commands.

use std::path::{Path, PathBuf};
use std::time::Instant;

use holder_log::{ControllerInputRecord, ControllerStateRecord, LogMessage, LogReader};
use holder_model::{LoadOptions, joint_count};
use holderd::config::Loaded;
use holderd::controller::{CommandMode, Controller, CycleInput, CycleOutput, State};
use holderd::records::{cycle_input, same_command};
use nalgebra::Rotation3;

use crate::error::ReplayError;
use crate::report::{
    Gap, Mismatch, Percentiles, RecoveryInfo, ReplayReport, Summary, TimingSummary,
};
use crate::signals::{Row, Signals};
use crate::source::{LoadedLog, load_log};

mod diff;
mod logged;
mod what_if;

use diff::{event, field_diffs, mode_name, state_diffs, world_wrench_diffs};
use logged::{Logged, LoggedOutputs, decode_input, recorded_inputs};
use what_if::WhatIf;

/// How to replay.
#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// A configuration file to use instead of the log's own.
    pub config: Option<PathBuf>,
    /// A URDF to use instead of the log's own.
    pub urdf: Option<PathBuf>,
    /// Open-loop what-if overrides, `table.key=value` with the configuration file's keys.
    pub sets: Vec<String>,
    /// Write `signals.csv` into this folder.
    pub csv_dir: Option<PathBuf>,
    /// Show a progress bar (only drawn on a terminal).
    pub progress: bool,
}

/// Replays the log at `path`; see the module doc for what is compared and counted.
///
/// Errors are for logs that cannot be replayed at all (not MCAP, empty, missing topic or
/// metadata, schema mismatch, refused configuration or model, a start snapshot that cannot be
/// restored) and for files that cannot be written; a mismatch is a finding in the report.
pub fn replay(path: &Path, options: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    replay_keeping(path, options, false).map(|(report, _)| report)
}

/// Replays the log at `path` as [`replay()`] does, and returns its signals too, one row per
/// replayed step (for a plot of them).
pub fn replay_with_signals(
    path: &Path,
    options: &ReplayOptions,
) -> Result<(ReplayReport, Signals), ReplayError> {
    replay_keeping(path, options, true)
}

/// The replay, timed; its signals are kept when `keep_signals` or the CSV needs them.
fn replay_keeping(
    path: &Path,
    options: &ReplayOptions,
    keep_signals: bool,
) -> Result<(ReplayReport, Signals), ReplayError> {
    let started = Instant::now();
    let (mut report, signals) = replay_inner(path, options, keep_signals)?;
    report.set_total_s(started.elapsed().as_secs_f64());
    Ok((report, signals))
}

fn replay_inner(
    path: &Path,
    options: &ReplayOptions,
    keep_signals: bool,
) -> Result<(ReplayReport, Signals), ReplayError> {
    let log = load_log(path, options.config.as_deref(), options.urdf.as_deref())?;
    let changed = if options.sets.is_empty() {
        None
    } else {
        Some(
            log.loaded
                .with_overrides(&options.sets)
                .map_err(|e| ReplayError::Config {
                    origin: format!("--set {}", options.sets.join(" ")),
                    message: e.to_string(),
                })?,
        )
    };
    let load_options = model_options(&log.loaded);
    let n = joint_count(&log.urdf, &load_options).map_err(|e| ReplayError::Model {
        origin: log.urdf_origin.clone(),
        message: e.to_string(),
    })?;
    let keep_rows = keep_signals || options.csv_dir.is_some();
    match n {
        6 => run::<6>(&log, changed.as_ref(), options, keep_rows),
        7 => run::<7>(&log, changed.as_ref(), options, keep_rows),
        _ => Err(ReplayError::Model {
            origin: log.urdf_origin.clone(),
            message: format!("{n} moving joints; the controller runs 6- and 7-joint arms"),
        }),
    }
}

/// The model loading options a configuration implies (as the daemon builds them).
fn model_options(loaded: &Loaded) -> LoadOptions {
    let c = &loaded.config;
    LoadOptions {
        base_link: c.robot.base_link.clone(),
        tool_frame: c.robot.tool_frame.clone(),
        view_angle: c.robot.view_angle_deg.map(f64::to_radians),
        ..LoadOptions::default()
    }
}

/// The controller `loaded` configures, built with holderd's own code; `origin` names the
/// configuration in an error.
fn build<const N: usize>(
    loaded: &Loaded,
    log: &LoadedLog,
    origin: &str,
) -> Result<Controller<N>, ReplayError> {
    holderd::daemon::build::<N>(loaded, &log.urdf, &model_options(loaded))
        .map(|(_, c)| c)
        .map_err(|e| ReplayError::Config {
            origin: origin.to_string(),
            message: format!("{e:#}"),
        })
}

/// RCM-error statistics over the steps that hold an RCM, as the daemon keeps them.
#[derive(Default)]
struct RcmStats {
    max: f64,
    sum_sq: f64,
    n: u64,
    max_force: f64,
}

impl RcmStats {
    fn add<const N: usize>(&mut self, o: &CycleOutput<N>) {
        if o.registered && matches!(o.state, State::Holding | State::CoWorking) {
            let e = o.status.rcm_error_norm();
            self.max = self.max.max(e);
            self.sum_sq += e * e;
            self.n += 1;
        }
        self.max_force = self.max_force.max(o.status.trocar_force);
    }

    fn rms(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }
}

/// The replay's progress bar over `len` steps: hidden unless `enabled`, on a terminal, for a
/// long log.
fn progress_bar(enabled: bool, len: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    // A short log finishes before a bar is worth drawing; a pipe never gets one.
    if !enabled || len < 20_000 || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "replay {bar:40} {pos}/{len} steps ({per_sec}, {eta} left)",
    ) {
        bar.set_style(style);
    }
    bar
}

/// The daemon's loop timing, gathered from the logged controller states of the compared steps.
#[derive(Default)]
struct TimingLog {
    summary: TimingSummary,
    wake: Vec<u64>,
    latency: Vec<u64>,
    compute: Vec<u64>,
}

impl TimingLog {
    fn add(&mut self, st: &ControllerStateRecord) {
        self.wake.push(st.wakeup_latency_ns);
        self.latency.push(st.sample_to_command_ns);
        self.compute.push(st.compute_time_ns);
        self.summary.overruns = self.summary.overruns.max(st.overruns);
        self.summary.log_drops = self.summary.log_drops.max(st.log_drops);
    }

    /// The percentiles; `None` when the log has no controller state.
    fn finish(mut self) -> Option<TimingSummary> {
        let mut t = self.summary;
        t.samples = self.wake.len() as u64;
        t.wakeup = Percentiles::of(&mut self.wake);
        t.sample_to_command = Percentiles::of(&mut self.latency);
        t.compute = Percentiles::of(&mut self.compute);
        (t.samples > 0).then_some(t)
    }
}

/// What a replay gathers step by step: the report's counts and first mismatch, the lost
/// inputs, the session's summary and the daemon's timing.
struct Tally {
    report: ReplayReport,
    summary: Summary,
    stats: RcmStats,
    timing: TimingLog,
    /// The sequence number the next input has when none was lost.
    expected_sequence: u32,
    /// Whether inputs were lost before this step (the steps are no longer comparable).
    in_gap: bool,
    /// The first and the last input's log time, ns.
    first_time: Option<u64>,
    last_time: u64,
}

impl Tally {
    fn new(log: &LoadedLog, joints: usize) -> Self {
        Tally {
            report: ReplayReport {
                path: log.path.clone(),
                joints,
                level: log.loaded.config.controller.level.to_string(),
                config_origin: log.config_origin.clone(),
                urdf_origin: log.urdf_origin.clone(),
                ..ReplayReport::default()
            },
            summary: Summary {
                topic_counts: log.reader.topic_counts(),
                ..Summary::default()
            },
            stats: RcmStats::default(),
            timing: TimingLog::default(),
            expected_sequence: 1,
            in_gap: false,
            first_time: None,
            last_time: 0,
        }
    }

    /// Notes input `m` of `step` (log time `time_s`, s): a gap when its sequence number says
    /// inputs before it were lost.
    fn input(&mut self, step: u64, m: &LogMessage<'_>, time_s: f64) {
        if m.sequence != self.expected_sequence {
            let missing = u64::from(m.sequence.wrapping_sub(self.expected_sequence));
            self.report.gaps.push(Gap {
                before_step: step,
                missing_inputs: missing,
                resumes_at_s: time_s,
            });
            self.in_gap = true;
        }
        self.expected_sequence = m.sequence.wrapping_add(1);
        self.first_time.get_or_insert(m.log_time);
        self.last_time = m.log_time;
    }

    /// Counts the replayed output `out` of `step` (the robot's `tick`, log time `time_s`, s)
    /// against what was `logged` for it, and adds it to the summary.
    fn output<const N: usize>(
        &mut self,
        step: u64,
        tick: u64,
        time_s: f64,
        logged: &Logged,
        out: &CycleOutput<N>,
    ) {
        self.report.steps += 1;
        if let Some(st) = &logged.state {
            self.timing.add(st);
        }
        if self.in_gap {
            self.report.after_gap += 1;
        } else if logged.command.is_some() {
            self.compare(step, tick, time_s, logged, out);
        } else {
            self.report.without_command += 1;
        }
        if let Some(e) = event(out, time_s) {
            if e.to == State::Fault.name() {
                self.summary
                    .faults
                    .push(format!("{:.3} s: {}", time_s, e.reason));
            }
            self.summary.transitions.push(e);
        }
        self.stats.add(out);
    }

    /// Compares a step whose command was logged, bit for bit: the command, and the external
    /// wrench and the controller state where they were logged.
    fn compare<const N: usize>(
        &mut self,
        step: u64,
        tick: u64,
        time_s: f64,
        logged: &Logged,
        out: &CycleOutput<N>,
    ) {
        let report = &mut self.report;
        let mut diffs = match &logged.command {
            Some(c) if !same_command(c, out) => field_diffs(c, out),
            _ => Vec::new(),
        };
        if let Some(w) = &logged.world {
            report.compared_world_wrench += 1;
            world_wrench_diffs(w, out, &mut diffs);
        }
        if let Some(st) = &logged.state {
            report.compared_state += 1;
            state_diffs(st, out, &mut diffs);
        }
        if diffs.is_empty() {
            report.matched += 1;
        } else {
            report.mismatches += 1;
            if report.first_mismatch.is_none() {
                report.first_mismatch = Some(Mismatch {
                    step,
                    tick,
                    time_s,
                    fields: diffs,
                });
            }
        }
    }

    /// The report: the loop's figures (`elapsed_s` of wall time, s), the summary, the
    /// what-if's comparison and how much of the file could be read.
    fn finish<const N: usize>(
        self,
        reader: &LogReader,
        orphan_commands: u64,
        elapsed_s: f64,
        what_if: Option<WhatIf<N>>,
    ) -> ReplayReport {
        let mut report = self.report;
        report.orphan_commands = orphan_commands;
        report.elapsed_s = elapsed_s;
        let mut summary = self.summary;
        summary.timing = self.timing.finish();
        summary.duration_s = self
            .first_time
            .map_or(0.0, |f| self.last_time.saturating_sub(f) as f64 * 1e-9);
        summary.max_rcm_error_m = self.stats.max;
        summary.rms_rcm_error_m = self.stats.rms();
        summary.max_trocar_force_n = self.stats.max_force;
        report.summary = summary;
        report.what_if = what_if.map(WhatIf::finish);
        report.recovery = recovery_info(reader);
        if report.elapsed_s > 0.0 {
            report.steps_per_s = report.steps as f64 / report.elapsed_s;
        }
        report
    }
}

/// How much of the file could be read, and the chunks skipped on the way.
fn recovery_info(reader: &LogReader) -> RecoveryInfo {
    let recovery = reader.recovery();
    RecoveryInfo {
        complete: recovery.complete,
        messages_recovered: recovery.messages_recovered,
        stopped_at_offset: recovery.stopped_at_offset,
        reason: recovery.reason.clone(),
        skipped_chunks: reader.warnings().iter().map(|w| w.to_string()).collect(),
    }
}

/// One step's signals: the logged input `rec` (as the controller's `input`), the replayed
/// output `out` and, with a what-if, the changed controller's output.
fn row<const N: usize>(
    time_s: f64,
    rec: &ControllerInputRecord,
    input: &CycleInput<N>,
    out: &CycleOutput<N>,
    changed: Option<&CycleOutput<N>>,
) -> Row {
    let rot: Rotation3<f64> = out.tool_pose.rotation.to_rotation_matrix();
    let values = |o: &CycleOutput<N>| match o.mode {
        CommandMode::Position | CommandMode::Torque => o.values.as_slice().to_vec(),
        CommandMode::Hold | CommandMode::Brake => Vec::new(),
    };
    let ext = out.status.external;
    Row {
        time_s,
        state: out.state.name(),
        q: input.q.as_slice().to_vec(),
        cmd_mode: mode_name(out),
        cmd: values(out),
        wrench_sensor: [
            rec.force[0],
            rec.force[1],
            rec.force[2],
            rec.torque[0],
            rec.torque[1],
            rec.torque[2],
        ],
        wrench_world: [
            ext.force.x,
            ext.force.y,
            ext.force.z,
            ext.torque.x,
            ext.torque.y,
            ext.torque.z,
        ],
        tool_position: out.tool_pose.translation.vector.into(),
        zxz: crate::euler::zxz(&rot),
        rcm_error: out.status.rcm_error_norm(),
        trocar_force: out.status.trocar_force,
        what_if: changed.map(|o| (mode_name(o), values(o))),
    }
}

/// Replays every logged input of `log` through the controller (and, with `changed`, through
/// the changed one), compares and counts; keeps the signals when `keep_rows`, and writes the
/// CSV when asked for.
fn run<const N: usize>(
    log: &LoadedLog,
    changed: Option<&Loaded>,
    options: &ReplayOptions,
    keep_rows: bool,
) -> Result<(ReplayReport, Signals), ReplayError> {
    let mut controller = build::<N>(&log.loaded, log, &log.config_origin)?;
    log.start.restore(&mut controller, &log.path)?;
    let mut what_if = changed
        .map(|loaded| WhatIf::<N>::start(log, loaded, &options.sets))
        .transpose()?;
    let reader = &log.reader;
    let inputs = recorded_inputs(reader);
    let mut outputs = LoggedOutputs::new(reader);
    let mut tally = Tally::new(log, N);
    let mut signals = Signals {
        joints: N,
        rows: Vec::new(),
    };
    let bar = progress_bar(options.progress, inputs.len() as u64);
    let started = Instant::now();
    for (step, m) in inputs.iter().enumerate() {
        let step = step as u64;
        if step.is_multiple_of(4096) {
            bar.set_position(step);
        }
        let Some(rec) = decode_input(m) else {
            return Err(ReplayError::Record {
                path: log.path.clone(),
                message: format!(
                    "controller input at log time {} ns does not decode",
                    m.log_time
                ),
            });
        };
        let time_s = m.log_time as f64 * 1e-9;
        tally.input(step, m, time_s);
        let logged = outputs.at(m.log_time, rec.tick);
        let input = cycle_input::<N>(&rec).map_err(|e| ReplayError::Record {
            path: log.path.clone(),
            message: e.to_string(),
        })?;
        let out = controller.step(&input);
        tally.output(step, rec.tick, time_s, &logged, &out);
        let changed_out = what_if.as_mut().map(|w| w.step(step, time_s, &input, &out));
        if keep_rows {
            signals
                .rows
                .push(row(time_s, &rec, &input, &out, changed_out.as_ref()));
        }
    }
    let orphan_commands = outputs.orphan_commands();
    bar.finish_and_clear();
    let elapsed_s = started.elapsed().as_secs_f64();
    let mut report = tally.finish(reader, orphan_commands, elapsed_s, what_if);
    if let Some(dir) = &options.csv_dir {
        report.outputs.push(signals.write_csv(dir)?);
    }
    Ok((report, signals))
}
