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

use holder_log::codec::{decode_topic, to_record};
use holder_log::msg::topic;
use holder_log::{
    CommandMode as LogMode, ControllerInputRecord, ControllerStateRecord, JointCommandRecord,
    LogMessage, Record, WrenchFrame, WrenchRecord,
};
use holder_model::{LoadOptions, joint_count};
use holderd::config::Loaded;
use holderd::controller::{CommandMode, Controller, CycleOutput, State};
use holderd::records::{command_record, cycle_input, same_command};
use nalgebra::Rotation3;

use crate::error::ReplayError;
use crate::report::{
    FieldDiff, Gap, Mismatch, Percentiles, RecoveryInfo, ReplayReport, Summary, TimingSummary,
    TransitionEvent, WhatIfReport,
};
use crate::signals::{Row, Signals};
use crate::source::{LoadedLog, load_log};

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

fn decode_input(m: &LogMessage<'_>) -> Option<ControllerInputRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::ControllerInput(r)) => Some(r),
        _ => None,
    }
}

fn decode_command(m: &LogMessage<'_>) -> Option<JointCommandRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::JointCommand(r)) => Some(r),
        _ => None,
    }
}

fn decode_world_wrench(m: &LogMessage<'_>) -> Option<WrenchRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::Wrench(r)) if r.frame == WrenchFrame::World => Some(r),
        _ => None,
    }
}

fn decode_state(m: &LogMessage<'_>) -> Option<ControllerStateRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::ControllerState(r)) => Some(r),
        _ => None,
    }
}

/// A topic's messages in recorded order, with a cursor that finds the one logged at a given
/// log time (each cycle logs at most one per topic, at the cycle's time).
struct Cursor<'a> {
    messages: Vec<LogMessage<'a>>,
    next: usize,
    skipped: u64,
}

impl<'a> Cursor<'a> {
    fn new(reader: &'a holder_log::LogReader, topic: &'a str) -> Self {
        let mut messages: Vec<LogMessage<'a>> = reader.messages_on(topic).collect();
        messages.sort_by_key(|m| m.sequence);
        Cursor {
            messages,
            next: 0,
            skipped: 0,
        }
    }

    /// The message logged at `log_time`, if any; messages before it are passed over.
    fn at(&mut self, log_time: u64) -> Option<LogMessage<'a>> {
        while self.next < self.messages.len() && self.messages[self.next].log_time < log_time {
            self.skipped += 1;
            self.next += 1;
        }
        let m = self.messages.get(self.next)?;
        (m.log_time == log_time).then(|| {
            self.next += 1;
            *m
        })
    }

    fn left(&self) -> u64 {
        (self.messages.len() - self.next) as u64
    }
}

/// The name of a logged state code.
fn state_name(code: u8) -> String {
    [
        State::Idle,
        State::Translate,
        State::Holding,
        State::CoWorking,
        State::Fault,
    ]
    .into_iter()
    .find(|s| s.code() == u32::from(code))
    .map_or_else(|| format!("code {code}"), |s| s.name().to_string())
}

fn bits_diff(out: &mut Vec<FieldDiff>, field: impl Fn() -> String, recorded: f64, replayed: f64) {
    if recorded.to_bits() != replayed.to_bits() {
        out.push(FieldDiff {
            field: field(),
            recorded: format!("{recorded:?} ({:#018x})", recorded.to_bits()),
            replayed: format!("{replayed:?} ({:#018x})", replayed.to_bits()),
        });
    }
}

/// The fields in which the logged external wrench (`/wrench/world`) differs from the replayed
/// one.
fn world_wrench_diffs<const N: usize>(
    logged: &WrenchRecord,
    o: &CycleOutput<N>,
    out: &mut Vec<FieldDiff>,
) {
    let ext = o.status.external;
    for i in 0..3 {
        bits_diff(
            out,
            || format!("wrench/world force[{i}]"),
            logged.force[i],
            ext.force[i],
        );
        bits_diff(
            out,
            || format!("wrench/world torque[{i}]"),
            logged.torque[i],
            ext.torque[i],
        );
    }
}

/// The fields in which the logged controller state differs from the replayed one (the
/// daemon's timing and log counters are not outputs of the controller and are not compared).
fn state_diffs<const N: usize>(
    logged: &ControllerStateRecord,
    o: &CycleOutput<N>,
    out: &mut Vec<FieldDiff>,
) {
    let mut text = |field: &str, recorded: String, replayed: String| {
        if recorded != replayed {
            out.push(FieldDiff {
                field: field.to_string(),
                recorded,
                replayed,
            });
        }
    };
    text("state", state_name(logged.mode), o.state.name().to_string());
    text(
        "fault",
        logged.fault_code.to_string(),
        o.fault.code().to_string(),
    );
    let s = &o.status;
    bits_diff(
        out,
        || "rcm_error".into(),
        logged.rcm_error,
        s.rcm_error_norm(),
    );
    bits_diff(
        out,
        || "trocar_force".into(),
        logged.trocar_force,
        s.trocar_force,
    );
    bits_diff(
        out,
        || "insertion_depth".into(),
        logged.insertion_depth,
        s.depth,
    );
    bits_diff(
        out,
        || "pivot_angle".into(),
        logged.pivot_angle,
        s.pivot_angle,
    );
    for i in 0..6 {
        bits_diff(
            out,
            || format!("admittance_velocity[{i}]"),
            logged.admittance_velocity[i],
            o.admittance_velocity[i],
        );
    }
}

fn mode_name<const N: usize>(o: &CycleOutput<N>) -> &'static str {
    match o.mode {
        CommandMode::Position => "position",
        CommandMode::Torque => "torque",
        CommandMode::Hold => "hold",
        CommandMode::Brake => "brake",
    }
}

fn log_mode_name(r: &JointCommandRecord) -> &'static str {
    match (r.mode, r.values.count) {
        (_, 0) => "hold/brake",
        (LogMode::Position, _) => "position",
        (LogMode::Torque, _) => "torque",
    }
}

/// The fields in which a logged command and a replayed one differ.
fn field_diffs<const N: usize>(logged: &JointCommandRecord, o: &CycleOutput<N>) -> Vec<FieldDiff> {
    let fresh = command_record(o, logged.time_ns);
    let mut out = Vec::new();
    let mut diff = |field: String, recorded: String, replayed: String| {
        out.push(FieldDiff {
            field,
            recorded,
            replayed,
        });
    };
    if fresh.tick != logged.tick {
        diff(
            "tick".into(),
            logged.tick.to_string(),
            fresh.tick.to_string(),
        );
    }
    if fresh.mode != logged.mode || fresh.values.count != logged.values.count {
        diff(
            "mode".into(),
            log_mode_name(logged).into(),
            mode_name(o).into(),
        );
    }
    let a = logged.values.as_slice();
    let b = fresh.values.as_slice();
    for i in 0..a.len().max(b.len()) {
        let (x, y) = (a.get(i), b.get(i));
        if x.map(|v| v.to_bits()) != y.map(|v| v.to_bits()) {
            let show = |v: Option<&f64>| match v {
                Some(v) => format!("{v:?} ({:#018x})", v.to_bits()),
                None => "-".to_string(),
            };
            diff(format!("values[{i}]"), show(x), show(y));
        }
    }
    out
}

fn event<const N: usize>(o: &CycleOutput<N>, time_s: f64) -> Option<TransitionEvent> {
    o.transition.map(|t| TransitionEvent {
        tick: o.tick,
        time_s,
        from: t.from.name().to_string(),
        to: t.to.name().to_string(),
        reason: t.reason.to_string(),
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

/// The open-loop what-if comparison, accumulated step by step.
struct WhatIf<const N: usize> {
    controller: Controller<N>,
    report: WhatIfReport,
    stats: RcmStats,
}

impl<const N: usize> WhatIf<N> {
    fn compare(&mut self, step: u64, time_s: f64, base: &CycleOutput<N>, o: &CycleOutput<N>) {
        let r = &mut self.report;
        r.steps += 1;
        if let Some(e) = event(o, time_s) {
            r.transitions.push(e);
        }
        self.stats.add(o);
        let same_mode = base.mode == o.mode;
        let bits_differ = !same_mode
            || base
                .values
                .iter()
                .zip(o.values.iter())
                .any(|(a, b)| a.to_bits() != b.to_bits());
        if !same_mode {
            r.mode_differences += 1;
        }
        if bits_differ {
            r.steps_differing += 1;
            if r.first_difference.is_none() {
                let logged = command_record(base, 0);
                r.first_difference = Some(Mismatch {
                    step,
                    tick: o.tick,
                    time_s,
                    fields: field_diffs(&logged, o),
                });
            }
        }
        if same_mode && matches!(o.mode, CommandMode::Position | CommandMode::Torque) {
            for i in 0..N {
                let d = (o.values[i] - base.values[i]).abs();
                if d > r.max_abs_delta[i] {
                    r.max_abs_delta[i] = d;
                    r.max_delta_step[i] = step;
                }
            }
        }
    }
}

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

fn run<const N: usize>(
    log: &LoadedLog,
    changed: Option<&Loaded>,
    options: &ReplayOptions,
    keep_rows: bool,
) -> Result<(ReplayReport, Signals), ReplayError> {
    let mut controller = build::<N>(&log.loaded, log, &log.config_origin)?;
    log.start.restore(&mut controller, &log.path)?;
    let mut what_if = match changed {
        Some(loaded) => {
            let origin = format!(
                "{} with --set {}",
                log.config_origin,
                options.sets.join(" ")
            );
            let mut c = build::<N>(loaded, log, &origin)?;
            log.start.restore(&mut c, &log.path)?;
            Some(WhatIf {
                controller: c,
                report: WhatIfReport {
                    sets: options.sets.clone(),
                    max_abs_delta: vec![0.0; N],
                    max_delta_step: vec![0; N],
                    note: "open loop: the recorded inputs went through the changed controller, \
                           but the recorded arm did not react to its commands; differences \
                           after the first one compound on a history the changed controller \
                           would not have produced"
                        .to_string(),
                    ..WhatIfReport::default()
                },
                stats: RcmStats::default(),
            })
        }
        None => None,
    };
    let reader = &log.reader;

    // Recorded order: the per-topic sequence numbers the writer gave each file.
    let mut inputs: Vec<LogMessage<'_>> = reader.messages_on(topic::CONTROLLER_INPUT).collect();
    inputs.sort_by_key(|m| m.sequence);
    let mut commands = Cursor::new(reader, topic::JOINT_COMMAND);
    let mut world = Cursor::new(reader, topic::WRENCH_WORLD);
    let mut states = Cursor::new(reader, topic::CONTROLLER_STATE);

    // Loop timing as the daemon logged it, gathered from the state messages compared below.
    let mut timing = TimingSummary::default();
    let (mut wake, mut latency, mut compute) = (Vec::new(), Vec::new(), Vec::new());

    let mut report = ReplayReport {
        path: log.path.clone(),
        joints: N,
        level: log.loaded.config.controller.level.to_string(),
        config_origin: log.config_origin.clone(),
        urdf_origin: log.urdf_origin.clone(),
        ..ReplayReport::default()
    };
    let mut summary = Summary {
        topic_counts: reader.topic_counts(),
        ..Summary::default()
    };
    let mut stats = RcmStats::default();
    let mut signals = Signals {
        joints: N,
        rows: Vec::new(),
    };
    let bar = progress_bar(options.progress, inputs.len() as u64);
    let started = Instant::now();
    let mut expected_sequence = 1u32;
    let mut in_gap = false;
    let (mut first_time, mut last_time) = (None::<u64>, 0u64);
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
        if m.sequence != expected_sequence {
            let missing = u64::from(m.sequence.wrapping_sub(expected_sequence));
            report.gaps.push(Gap {
                before_step: step,
                missing_inputs: missing,
                resumes_at_s: time_s,
            });
            in_gap = true;
        }
        expected_sequence = m.sequence.wrapping_add(1);
        first_time.get_or_insert(m.log_time);
        last_time = m.log_time;

        // The outputs logged for this step: same log time, same tick.
        let logged = commands
            .at(m.log_time)
            .and_then(|c| decode_command(&c))
            .filter(|c| c.tick == rec.tick);
        let logged_world = world.at(m.log_time).and_then(|w| decode_world_wrench(&w));
        let logged_state = states
            .at(m.log_time)
            .and_then(|c| decode_state(&c))
            .filter(|c| c.tick == rec.tick);

        let input = cycle_input::<N>(&rec).map_err(|e| ReplayError::Record {
            path: log.path.clone(),
            message: e.to_string(),
        })?;
        let out = controller.step(&input);
        report.steps += 1;
        if let Some(st) = &logged_state {
            wake.push(st.wakeup_latency_ns);
            latency.push(st.sample_to_command_ns);
            compute.push(st.compute_time_ns);
            timing.overruns = timing.overruns.max(st.overruns);
            timing.log_drops = timing.log_drops.max(st.log_drops);
        }
        if in_gap {
            report.after_gap += 1;
        } else if let Some(c) = &logged {
            let mut diffs = if same_command(c, &out) {
                Vec::new()
            } else {
                field_diffs(c, &out)
            };
            if let Some(w) = &logged_world {
                report.compared_world_wrench += 1;
                world_wrench_diffs(w, &out, &mut diffs);
            }
            if let Some(st) = &logged_state {
                report.compared_state += 1;
                state_diffs(st, &out, &mut diffs);
            }
            if diffs.is_empty() {
                report.matched += 1;
            } else {
                report.mismatches += 1;
                if report.first_mismatch.is_none() {
                    report.first_mismatch = Some(Mismatch {
                        step,
                        tick: rec.tick,
                        time_s,
                        fields: diffs,
                    });
                }
            }
        } else {
            report.without_command += 1;
        }
        if let Some(e) = event(&out, time_s) {
            if e.to == State::Fault.name() {
                summary
                    .faults
                    .push(format!("{:.3} s: {}", time_s, e.reason));
            }
            summary.transitions.push(e);
        }
        stats.add(&out);

        let changed_out = what_if.as_mut().map(|w| {
            let o = w.controller.step(&input);
            w.compare(step, time_s, &out, &o);
            o
        });
        if keep_rows {
            let rot: Rotation3<f64> = out.tool_pose.rotation.to_rotation_matrix();
            let values = |o: &CycleOutput<N>| match o.mode {
                CommandMode::Position | CommandMode::Torque => o.values.as_slice().to_vec(),
                CommandMode::Hold | CommandMode::Brake => Vec::new(),
            };
            let ext = out.status.external;
            signals.rows.push(Row {
                time_s,
                state: out.state.name(),
                q: input.q.as_slice().to_vec(),
                cmd_mode: mode_name(&out),
                cmd: values(&out),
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
                what_if: changed_out.as_ref().map(|o| (mode_name(o), values(o))),
            });
        }
    }
    report.orphan_commands = commands.skipped + commands.left();
    bar.finish_and_clear();
    report.elapsed_s = started.elapsed().as_secs_f64();

    timing.samples = wake.len() as u64;
    timing.wakeup = Percentiles::of(&mut wake);
    timing.sample_to_command = Percentiles::of(&mut latency);
    timing.compute = Percentiles::of(&mut compute);
    summary.timing = (timing.samples > 0).then_some(timing);
    summary.duration_s = first_time.map_or(0.0, |f| last_time.saturating_sub(f) as f64 * 1e-9);
    summary.max_rcm_error_m = stats.max;
    summary.rms_rcm_error_m = stats.rms();
    summary.max_trocar_force_n = stats.max_force;
    report.summary = summary;
    if let Some(mut w) = what_if {
        w.report.max_rcm_error_m = w.stats.max;
        w.report.max_trocar_force_n = w.stats.max_force;
        report.what_if = Some(w.report);
    }
    let recovery = reader.recovery();
    report.recovery = RecoveryInfo {
        complete: recovery.complete,
        messages_recovered: recovery.messages_recovered,
        stopped_at_offset: recovery.stopped_at_offset,
        reason: recovery.reason.clone(),
        skipped_chunks: reader.warnings().iter().map(|w| w.to_string()).collect(),
    };
    if report.elapsed_s > 0.0 {
        report.steps_per_s = report.steps as f64 / report.elapsed_s;
    }

    if let Some(dir) = &options.csv_dir {
        report.outputs.push(signals.write_csv(dir)?);
    }
    Ok((report, signals))
}
