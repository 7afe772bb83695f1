//! The controller's inputs and outputs as log records, both ways: the daemon logs every
//! [`CycleInput`] and command, and `holder replay` turns the logged records back into the same
//! inputs, bit for bit (f64 values travel as float64).

use holder_log::{
    CommandMode as LogMode, ControllerInputRecord, ControllerStateRecord, CycleRecords, FixedText,
    JointArray, JointCommandRecord, JointStateRecord, PoseRecord, WrenchFrame, WrenchRecord,
};
use nalgebra::SVector;

use crate::controller::{CommandMode, CycleInput, CycleOutput, WrenchIn};

/// Command mode codes beyond the two the log's joint-command message names.
pub const MODE_HOLD_CODE: u8 = 3;
/// Brake.
pub const MODE_BRAKE_CODE: u8 = 4;

/// The log record of one cycle's input. `time_ns` is the robot's time.
pub fn input_record<const N: usize>(i: &CycleInput<N>) -> ControllerInputRecord {
    ControllerInputRecord {
        time_ns: i.robot_time_ns,
        tick: i.tick,
        joint_state_sequence: i.tick,
        joint_state_stamp_ns: i.robot_time_ns,
        position: JointArray::from_slice(i.q.as_slice()),
        velocity: JointArray::from_slice(i.qd.as_slice()),
        effort: JointArray::from_slice(i.tau.as_slice()),
        wrench_sequence: i.wrench.seq,
        wrench_stamp_ns: i.wrench.stamp_ns,
        force: i.wrench.force,
        torque: i.wrench.torque,
        wrench_flags: i.wrench.flags,
        operator_requests: i.requests,
        operator_sequence: i.request_seq,
        operator_argument: i.request_arg,
        joint_flags: i.joint_flags,
        raised_fault: i.raised,
    }
}

/// Why a logged input cannot be fed back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordError {
    /// The record's joint arrays do not match the model.
    #[error("tick {tick}: the record has {found} joints, the model {expected}")]
    JointCount {
        /// The record's tick.
        tick: u64,
        /// Joints in the record.
        found: usize,
        /// Joints in the model.
        expected: usize,
    },
}

/// The cycle input a logged record describes.
pub fn cycle_input<const N: usize>(
    r: &ControllerInputRecord,
) -> Result<CycleInput<N>, RecordError> {
    let arr = |a: &JointArray| -> Result<SVector<f64, N>, RecordError> {
        let s = a.as_slice();
        if s.len() != N {
            return Err(RecordError::JointCount {
                tick: r.tick,
                found: s.len(),
                expected: N,
            });
        }
        Ok(SVector::from_column_slice(s))
    };
    Ok(CycleInput {
        tick: r.tick,
        robot_time_ns: r.joint_state_stamp_ns,
        q: arr(&r.position)?,
        qd: arr(&r.velocity)?,
        tau: arr(&r.effort)?,
        joint_flags: r.joint_flags,
        wrench: WrenchIn {
            seq: r.wrench_sequence,
            stamp_ns: r.wrench_stamp_ns,
            force: r.force,
            torque: r.torque,
            flags: r.wrench_flags,
        },
        requests: r.operator_requests,
        request_seq: r.operator_sequence,
        request_arg: r.operator_argument,
        raised: r.raised_fault,
    })
}

/// The log record of one cycle's command.
pub fn command_record<const N: usize>(o: &CycleOutput<N>, time_ns: u64) -> JointCommandRecord {
    let mode = match o.mode {
        CommandMode::Torque => LogMode::Torque,
        _ => LogMode::Position,
    };
    let mut values = JointArray::from_slice(o.values.as_slice());
    // Hold and brake carry no values; mark them so the log says which it was.
    if matches!(o.mode, CommandMode::Hold | CommandMode::Brake) {
        values.count = 0;
    }
    JointCommandRecord {
        time_ns,
        tick: o.tick,
        mode,
        values,
    }
}

/// Whether a logged command equals a recomputed one, bit for bit (mode, tick and values).
pub fn same_command<const N: usize>(logged: &JointCommandRecord, o: &CycleOutput<N>) -> bool {
    let fresh = command_record(o, logged.time_ns);
    fresh.tick == logged.tick
        && fresh.mode == logged.mode
        && fresh.values.count == logged.values.count
        && fresh
            .values
            .as_slice()
            .iter()
            .zip(logged.values.as_slice())
            .all(|(a, b)| a.to_bits() == b.to_bits())
}

/// The log record of the controller's state after a cycle.
pub fn state_record<const N: usize>(
    o: &CycleOutput<N>,
    time_ns: u64,
    level: u8,
    timing: [u64; 3],
    overruns: u64,
    log_drops: u64,
) -> ControllerStateRecord {
    let mode_code = o.state.code() as u8;
    ControllerStateRecord {
        time_ns,
        tick: o.tick,
        mode: mode_code,
        level,
        fault_code: o.fault.code(),
        fault_text: FixedText::new(o.fault.text()),
        rcm_error: o.status.rcm_error_norm(),
        trocar_force: o.status.trocar_force,
        insertion_depth: o.status.depth,
        pivot_angle: o.status.pivot_angle,
        admittance_velocity: o.admittance_velocity,
        wakeup_latency_ns: timing[0],
        sample_to_command_ns: timing[1],
        compute_time_ns: timing[2],
        overruns,
        log_drops,
    }
}

/// Everything one cycle logs, at the robot's time `time_ns`: the controller's input and command
/// (critical: replay needs every one), the joint state, the wrench in the sensor and world
/// frames, the tool pose and the controller state (droppable); no simulator truth (the caller
/// sets `truth` when the cycle has one). `timing` is the wake-up, sample-to-command and compute
/// time, ns. The daemon and every tool that writes logs the daemon's way build them here, and
/// hand them over as one entry ([`holder_log::LoggerHandle::push_cycle`]).
pub fn cycle_records<const N: usize>(
    input: &CycleInput<N>,
    out: &CycleOutput<N>,
    time_ns: u64,
    level: u8,
    timing: [u64; 3],
    overruns: u64,
    log_drops: u64,
) -> CycleRecords {
    let t = time_ns;
    let w_world = out.status.external;
    let q = out.tool_pose.rotation.coords;
    CycleRecords {
        input: input_record(input),
        command: command_record(out, t),
        joint_state: JointStateRecord {
            time_ns: t,
            position: JointArray::from_slice(input.q.as_slice()),
            velocity: JointArray::from_slice(input.qd.as_slice()),
            effort: JointArray::from_slice(input.tau.as_slice()),
        },
        wrench_sensor: WrenchRecord {
            time_ns: t,
            frame: WrenchFrame::Sensor,
            force: input.wrench.force,
            torque: input.wrench.torque,
        },
        wrench_world: WrenchRecord {
            time_ns: t,
            frame: WrenchFrame::World,
            force: w_world.force.into(),
            torque: w_world.torque.into(),
        },
        tool_pose: PoseRecord {
            time_ns: t,
            position: out.tool_pose.translation.vector.into(),
            orientation: [q.x, q.y, q.z, q.w],
        },
        state: state_record(out, t, level, timing, overruns, log_drops),
        truth: None,
    }
}
