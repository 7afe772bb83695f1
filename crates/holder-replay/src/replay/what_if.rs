//! The open-loop what-if: a second controller, built from the changed configuration, takes
//! the same recorded inputs as the replayed one; how its commands differ is counted step by
//! step. The recorded arm did not react to those commands.

use holderd::config::Loaded;
use holderd::controller::{CommandMode, Controller, CycleInput, CycleOutput};
use holderd::records::command_record;

use super::diff::{event, field_diffs};
use super::{RcmStats, build};
use crate::error::ReplayError;
use crate::report::{Mismatch, WhatIfReport};
use crate::source::LoadedLog;

/// The open-loop what-if comparison, accumulated step by step.
pub(super) struct WhatIf<const N: usize> {
    controller: Controller<N>,
    report: WhatIfReport,
    stats: RcmStats,
}

impl<const N: usize> WhatIf<N> {
    /// The changed controller (`loaded`, the log's configuration with `sets`), built as the
    /// recorded one and started from the log's start point.
    pub fn start(log: &LoadedLog, loaded: &Loaded, sets: &[String]) -> Result<Self, ReplayError> {
        let origin = format!("{} with --set {}", log.config_origin, sets.join(" "));
        let mut controller = build::<N>(loaded, log, &origin)?;
        log.start.restore(&mut controller, &log.path)?;
        Ok(WhatIf {
            controller,
            report: WhatIfReport {
                sets: sets.to_vec(),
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

    /// Steps the changed controller on the step's `input` and compares its output with the
    /// recorded controller's `base`; returns the changed output.
    pub fn step(
        &mut self,
        step: u64,
        time_s: f64,
        input: &CycleInput<N>,
        base: &CycleOutput<N>,
    ) -> CycleOutput<N> {
        let o = self.controller.step(input);
        self.compare(step, time_s, base, &o);
        o
    }

    /// The comparison, with the changed controller's largest RCM error and trocar force.
    pub fn finish(self) -> WhatIfReport {
        let mut report = self.report;
        report.max_rcm_error_m = self.stats.max;
        report.max_trocar_force_n = self.stats.max_force;
        report
    }

    /// Counts how the changed output `o` differs from the recorded controller's `base`.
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
