//! What a replay found, as data (serialisable for `--json`) and as the lines a person reads.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use serde::Serialize;

/// One field that differs between the logged command and the replayed one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FieldDiff {
    /// The field, e.g. `values[2]` or `mode`.
    pub field: String,
    /// The logged value.
    pub recorded: String,
    /// The replayed value.
    pub replayed: String,
}

/// The first step whose replayed command differs from the logged one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mismatch {
    /// The step's index among the replayed inputs, from 0.
    pub step: u64,
    /// The robot's tick of that step.
    pub tick: u64,
    /// Its log time, s.
    pub time_s: f64,
    /// The fields that differ.
    pub fields: Vec<FieldDiff>,
}

/// A stretch of controller inputs lost from the file (a skipped chunk).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gap {
    /// The index of the first replayed input after the gap.
    pub before_step: u64,
    /// How many inputs are missing (by the log's per-topic sequence numbers).
    pub missing_inputs: u64,
    /// The log time of the first input after the gap, s.
    pub resumes_at_s: f64,
}

/// How much of the file could be read.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecoveryInfo {
    /// Whether the file ended with its footer (the writer closed it).
    pub complete: bool,
    /// Messages read from the file.
    pub messages_recovered: u64,
    /// The byte offset where reading stopped.
    pub stopped_at_offset: u64,
    /// Why it stopped early, for a cut-off file.
    pub reason: Option<String>,
    /// The skipped chunks, each with its offset and time range.
    pub skipped_chunks: Vec<String>,
}

/// A state change of the replayed controller.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionEvent {
    /// The robot's tick.
    pub tick: u64,
    /// Log time, s.
    pub time_s: f64,
    /// State before.
    pub from: String,
    /// State after.
    pub to: String,
    /// Why.
    pub reason: String,
}

/// Percentiles of one timing quantity, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// 99.9th percentile, ns.
    pub p999_ns: u64,
    /// Largest, ns.
    pub max_ns: u64,
}

impl Percentiles {
    /// The percentiles of `values` (sorted in place); zero for an empty slice.
    pub fn of(values: &mut [u64]) -> Percentiles {
        if values.is_empty() {
            return Percentiles::default();
        }
        values.sort_unstable();
        let at = |q: f64| {
            let i = ((values.len() as f64 - 1.0) * q).round() as usize;
            values[i.min(values.len() - 1)]
        };
        Percentiles {
            p50_ns: at(0.5),
            p99_ns: at(0.99),
            p999_ns: at(0.999),
            max_ns: values[values.len() - 1],
        }
    }
}

/// The daemon's loop timing as logged on `/controller/state`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TimingSummary {
    /// Samples (controller-state messages).
    pub samples: u64,
    /// Wake-up latency.
    pub wakeup: Percentiles,
    /// Sample-to-command latency.
    pub sample_to_command: Percentiles,
    /// The step's compute time.
    pub compute: Percentiles,
    /// Overruns the daemon counted by the end.
    pub overruns: u64,
    /// Log records the daemon dropped by the end.
    pub log_drops: u64,
}

/// The session in figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Log time from the first to the last replayed input, s.
    pub duration_s: f64,
    /// Messages per topic.
    pub topic_counts: BTreeMap<String, u64>,
    /// State changes of the replayed controller.
    pub transitions: Vec<TransitionEvent>,
    /// Faults raised (their reasons), in order.
    pub faults: Vec<String>,
    /// Largest RCM error while an RCM was registered and held, m.
    pub max_rcm_error_m: f64,
    /// RMS RCM error over the same steps, m.
    pub rms_rcm_error_m: f64,
    /// Largest estimated trocar force, N.
    pub max_trocar_force_n: f64,
    /// Loop timing, when the log has `/controller/state`.
    pub timing: Option<TimingSummary>,
}

/// How the changed controller's commands differ from the original's on the recorded inputs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct WhatIfReport {
    /// The overrides, as given.
    pub sets: Vec<String>,
    /// Steps run through both controllers.
    pub steps: u64,
    /// Steps whose commands differ in any bit.
    pub steps_differing: u64,
    /// The first of them.
    pub first_difference: Option<Mismatch>,
    /// Steps whose command mode differs (one holds or brakes, the other does not).
    pub mode_differences: u64,
    /// Largest |changed - original| per joint over the steps with the same mode, in the
    /// command's unit (rad in position mode, N m in torque mode).
    pub max_abs_delta: Vec<f64>,
    /// The step where each joint's largest difference occurred.
    pub max_delta_step: Vec<u64>,
    /// State changes of the changed controller.
    pub transitions: Vec<TransitionEvent>,
    /// Largest RCM error the changed controller measured (on the recorded arm), m.
    pub max_rcm_error_m: f64,
    /// Largest trocar force it estimated, N.
    pub max_trocar_force_n: f64,
    /// What this comparison means.
    pub note: String,
}

/// Everything a replay found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReplayReport {
    /// The log file.
    pub path: PathBuf,
    /// Moving joints of the model.
    pub joints: usize,
    /// The controller level (`command` or `servo`).
    pub level: String,
    /// Where the configuration came from.
    pub config_origin: String,
    /// Where the robot model came from.
    pub urdf_origin: String,
    /// Controller inputs replayed.
    pub steps: u64,
    /// Steps whose replayed outputs equal the logged ones bit for bit: the joint command, and
    /// where they were logged (they are droppable) the external wrench on `/wrench/world` and
    /// the controller state on `/controller/state`.
    pub matched: u64,
    /// Steps whose `/wrench/world` message was compared as well.
    pub compared_world_wrench: u64,
    /// Steps whose `/controller/state` message was compared as well.
    pub compared_state: u64,
    /// Steps whose replayed outputs differ.
    pub mismatches: u64,
    /// The first of them, field by field.
    pub first_mismatch: Option<Mismatch>,
    /// Inputs at the end of a cut-off file whose command was not logged (not compared).
    pub without_command: u64,
    /// Steps after a gap: replayed, not comparable (the controller missed the lost inputs).
    pub after_gap: u64,
    /// Logged commands without a logged input.
    pub orphan_commands: u64,
    /// Stretches of lost inputs.
    pub gaps: Vec<Gap>,
    /// What could be read from the file.
    pub recovery: RecoveryInfo,
    /// The session in figures.
    pub summary: Summary,
    /// The open-loop what-if, with `--set`.
    pub what_if: Option<WhatIfReport>,
    /// Files written (`--csv`, and `--plot` where the `holder` command draws one).
    pub outputs: Vec<PathBuf>,
    /// Wall time of the replay loop (controller steps, decoding, comparison), s.
    pub elapsed_s: f64,
    /// Wall time of the whole replay, reading the file and writing outputs included, s.
    pub total_s: f64,
    /// Replayed steps per second of loop time.
    pub steps_per_s: f64,
    /// Log time per second of the whole replay's wall time.
    pub realtime_factor: f64,
}

impl ReplayReport {
    /// Whether every replayed step was compared and matched: the exit-0 condition.
    ///
    /// Inputs at the very end of a cut-off file that have no logged command do not count
    /// against it (the file ended before the command was written); steps after a gap do.
    pub fn all_matched(&self) -> bool {
        self.mismatches == 0 && self.after_gap == 0 && self.steps > 0
    }

    /// Sets the wall time of the whole replay, reading the file and writing its outputs
    /// included (s), and the real-time factor it gives.
    pub fn set_total_s(&mut self, total_s: f64) {
        self.total_s = total_s;
        if total_s > 0.0 {
            self.realtime_factor = self.summary.duration_s / total_s;
        }
    }

    /// The report as the lines a person reads.
    pub fn render(&self) -> String {
        let mut s = String::new();
        self.render_file(&mut s);
        self.render_verdict(&mut s);
        self.summary.render(&mut s);
        if let Some(w) = &self.what_if {
            w.render(&mut s);
        }
        for o in &self.outputs {
            let _ = writeln!(s, "wrote {}", o.display());
        }
        let _ = writeln!(
            s,
            "speed: {:.2} s in all ({:.1}x real time), the replay loop {:.0} steps/s",
            self.total_s, self.realtime_factor, self.steps_per_s
        );
        s
    }

    /// The file, its model and configuration, and what could not be read of it.
    fn render_file(&self, s: &mut String) {
        let r = &self.recovery;
        let _ = writeln!(
            s,
            "{}: {} joints, {} level (config: {}; model: {})",
            self.path.display(),
            self.joints,
            self.level,
            self.config_origin,
            self.urdf_origin
        );
        if !r.complete {
            let _ = writeln!(
                s,
                "  cut-off file: {} messages recovered, reading stopped at byte {}{}",
                r.messages_recovered,
                r.stopped_at_offset,
                r.reason
                    .as_ref()
                    .map(|x| format!(" ({x})"))
                    .unwrap_or_default()
            );
        }
        for w in &r.skipped_chunks {
            let _ = writeln!(s, "  warning: {w}");
        }
        for g in &self.gaps {
            let _ = writeln!(
                s,
                "  warning: {} controller inputs lost before step {} (t = {:.3} s); the steps after it are replayed but not compared",
                g.missing_inputs, g.before_step, g.resumes_at_s
            );
        }
    }

    /// The verdict with the counts behind it, and the first mismatch field by field.
    fn render_verdict(&self, s: &mut String) {
        let verdict = if self.all_matched() {
            "bit-exact"
        } else if self.mismatches > 0 {
            "MISMATCH"
        } else {
            "NOT VERIFIED"
        };
        let _ = writeln!(
            s,
            "replay: {verdict}: {} steps, {} matched, {} mismatched, {} after a gap, {} without a logged command",
            self.steps, self.matched, self.mismatches, self.after_gap, self.without_command
        );
        let _ = writeln!(
            s,
            "  compared: joint command every step; external wrench on {} steps, controller state on {} steps",
            self.compared_world_wrench, self.compared_state
        );
        if let Some(m) = &self.first_mismatch {
            let _ = writeln!(
                s,
                "  first mismatch: step {} (tick {}, t = {:.6} s)",
                m.step, m.tick, m.time_s
            );
            for f in &m.fields {
                let _ = writeln!(
                    s,
                    "    {:<12} recorded {:<26} replayed {}",
                    f.field, f.recorded, f.replayed
                );
            }
        }
    }
}

impl Summary {
    /// The session's lines of the report: duration, messages, RCM error and force, transitions,
    /// faults and the loop's timing.
    fn render(&self, s: &mut String) {
        let _ = writeln!(s, "summary: {:.3} s of log", self.duration_s);
        let counts: Vec<String> = self
            .topic_counts
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect();
        let _ = writeln!(s, "  messages: {}", counts.join(", "));
        let _ = writeln!(
            s,
            "  RCM error: max {:.3} mm, RMS {:.3} mm; trocar force: max {:.2} N estimated from the load cell",
            self.max_rcm_error_m * 1e3,
            self.rms_rcm_error_m * 1e3,
            self.max_trocar_force_n
        );
        if self.transitions.is_empty() {
            let _ = writeln!(s, "  transitions: none");
        }
        for t in &self.transitions {
            let _ = writeln!(
                s,
                "  {:>9.3} s  tick {:<8} {} -> {}: {}",
                t.time_s, t.tick, t.from, t.to, t.reason
            );
        }
        let _ = writeln!(
            s,
            "  faults: {}",
            if self.faults.is_empty() {
                "none".to_string()
            } else {
                self.faults.join("; ")
            }
        );
        if let Some(t) = &self.timing {
            t.render(s);
        }
    }
}

impl TimingSummary {
    /// The loop timing's lines of the report, in us.
    fn render(&self, s: &mut String) {
        let us = |p: &Percentiles| {
            format!(
                "p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us",
                p.p50_ns as f64 * 1e-3,
                p.p99_ns as f64 * 1e-3,
                p.p999_ns as f64 * 1e-3,
                p.max_ns as f64 * 1e-3
            )
        };
        let _ = writeln!(s, "  loop timing ({} samples):", self.samples);
        let _ = writeln!(s, "    wake-up:           {}", us(&self.wakeup));
        let _ = writeln!(s, "    sample-to-command: {}", us(&self.sample_to_command));
        let _ = writeln!(s, "    compute:           {}", us(&self.compute));
        let _ = writeln!(
            s,
            "    overruns {}, log records dropped {}",
            self.overruns, self.log_drops
        );
    }
}

impl WhatIfReport {
    /// The open-loop what-if's lines of the report.
    fn render(&self, s: &mut String) {
        let _ = writeln!(s, "what-if (open loop): {}", self.sets.join(" "));
        let _ = writeln!(
            s,
            "  {} of {} steps differ, {} with a different command mode",
            self.steps_differing, self.steps, self.mode_differences
        );
        if let Some(m) = &self.first_difference {
            let _ = writeln!(
                s,
                "  first difference: step {} (tick {}, t = {:.6} s)",
                m.step, m.tick, m.time_s
            );
        }
        for (j, (d, k)) in self
            .max_abs_delta
            .iter()
            .zip(&self.max_delta_step)
            .enumerate()
        {
            let _ = writeln!(s, "  joint {}: max |delta| {:.3e} at step {}", j + 1, d, k);
        }
        for t in &self.transitions {
            let _ = writeln!(
                s,
                "  changed run {:>9.3} s  tick {:<8} {} -> {}: {}",
                t.time_s, t.tick, t.from, t.to, t.reason
            );
        }
        let _ = writeln!(
            s,
            "  changed run: RCM error max {:.3} mm, trocar force max {:.2} N",
            self.max_rcm_error_m * 1e3,
            self.max_trocar_force_n
        );
        let _ = writeln!(s, "  note: {}", self.note);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_one_to_a_thousand() {
        let mut v: Vec<u64> = (1..=1000).rev().collect();
        let p = Percentiles::of(&mut v);
        // Nearest rank on 0-based positions: round(999 * q).
        assert_eq!(p.p50_ns, 501);
        assert_eq!(p.p99_ns, 990);
        assert_eq!(p.p999_ns, 999);
        assert_eq!(p.max_ns, 1000);
        assert_eq!(Percentiles::of(&mut []), Percentiles::default());
    }

    #[test]
    fn a_gap_or_no_steps_is_not_a_match() {
        let mut r = ReplayReport {
            steps: 10,
            matched: 10,
            ..Default::default()
        };
        assert!(r.all_matched());
        r.after_gap = 1;
        assert!(!r.all_matched());
        r.after_gap = 0;
        r.steps = 0;
        assert!(!r.all_matched());
    }
}
