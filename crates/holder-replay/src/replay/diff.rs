//! Field by field, where a replayed step's outputs differ from the logged ones: the joint
//! command, the external wrench and the controller state, each float by its bit pattern.

use holder_log::{CommandMode as LogMode, ControllerStateRecord, JointCommandRecord, WrenchRecord};
use holderd::controller::{CommandMode, CycleOutput, State};
use holderd::records::command_record;

use crate::report::{FieldDiff, TransitionEvent};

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

/// Adds `field` to `out` when the recorded and the replayed value differ in any bit.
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
pub(super) fn world_wrench_diffs<const N: usize>(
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
pub(super) fn state_diffs<const N: usize>(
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

/// The name of a replayed command's mode, as the signals and the differences show it.
pub(super) fn mode_name<const N: usize>(o: &CycleOutput<N>) -> &'static str {
    match o.mode {
        CommandMode::Position => "position",
        CommandMode::Torque => "torque",
        CommandMode::Hold => "hold",
        CommandMode::Brake => "brake",
    }
}

/// The name of a logged command's mode (a command without values is a hold or a brake).
fn log_mode_name(r: &JointCommandRecord) -> &'static str {
    match (r.mode, r.values.count) {
        (_, 0) => "hold/brake",
        (LogMode::Position, _) => "position",
        (LogMode::Torque, _) => "torque",
    }
}

/// The fields in which a logged command and a replayed one differ.
pub(super) fn field_diffs<const N: usize>(
    logged: &JointCommandRecord,
    o: &CycleOutput<N>,
) -> Vec<FieldDiff> {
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

/// The replayed controller's state change at this step, if it made one (log time `time_s`, s).
pub(super) fn event<const N: usize>(o: &CycleOutput<N>, time_s: f64) -> Option<TransitionEvent> {
    o.transition.map(|t| TransitionEvent {
        tick: o.tick,
        time_s,
        from: t.from.name().to_string(),
        to: t.to.name().to_string(),
        reason: t.reason.to_string(),
    })
}
