//! CDR encoding and decoding, and the mapping between [`Record`]s and ROS 2 messages.
//!
//! CDR comes from the `cdr` crate (serde based): `cdr::CdrLe` writes the 4-byte encapsulation
//! header `00 01 00 00` (plain CDR, little endian) and aligns every primitive to its size counted
//! from the end of that header, which is exactly what ROS 2's Fast-CDR produces for these types;
//! strings carry their length including the terminating NUL. It was chosen over `cdr-encoding`
//! (no encapsulation header, to be added by hand) and `serde_cdr` (little used) because it is the
//! long-standing serde CDR implementation, already used by ROS 2 client crates.

use crate::error::LogError;
use crate::msg::{self, Decoded, Header, Time, topic};
use crate::record::{
    CommandMode, ControllerInputRecord, ControllerStateRecord, FixedText, JointArray,
    JointCommandRecord, JointStateRecord, OperatorReplyRecord, PoseRecord, Record, SimTruthRecord,
    SnapshotRecord, TransformRecord, WrenchFrame, WrenchRecord,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Encodes `value` as CDR little endian with its encapsulation header, appending to `out`.
pub fn encode_into<T: Serialize>(value: &T, out: &mut Vec<u8>) -> Result<(), LogError> {
    cdr::serialize_into::<_, _, _, cdr::CdrLe>(out, value, cdr::Infinite)
        .map_err(|e| LogError::Encode(e.to_string()))
}

/// Decodes a CDR message (either byte order, with its encapsulation header).
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, LogError> {
    cdr::deserialize::<T>(bytes).map_err(|e| LogError::Decode(e.to_string()))
}

fn header(time_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_ns(time_ns),
        frame_id: frame.to_string(),
    }
}

fn names(table: &[String], count: usize) -> Vec<String> {
    (0..count)
        .map(|i| {
            table
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("joint_{}", i + 1))
        })
        .collect()
}

fn frame_name(table: &[String], index: u8) -> String {
    table
        .get(usize::from(index))
        .cloned()
        .unwrap_or_else(|| format!("frame_{index}"))
}

/// The topic a record is logged on.
pub fn topic_of(record: &Record) -> &'static str {
    match record {
        Record::JointState(_) => topic::JOINT_STATES,
        Record::Wrench(w) => match w.frame {
            WrenchFrame::Sensor => topic::WRENCH_SENSOR,
            WrenchFrame::World => topic::WRENCH_WORLD,
        },
        Record::ToolPose(_) => topic::TOOL_POSE,
        Record::Transform(_) => topic::TF,
        Record::JointCommand(_) => topic::JOINT_COMMAND,
        Record::ControllerState(_) => topic::CONTROLLER_STATE,
        Record::ControllerInput(_) => topic::CONTROLLER_INPUT,
        Record::SimTruth(_) => topic::SIM_TRUTH,
        Record::Snapshot(_) => topic::CONTROLLER_SNAPSHOT,
        Record::OperatorReply(_) => topic::OPERATOR_REPLY,
    }
}

/// Encodes a record as the CDR bytes of its ROS 2 message, appending to `out`.
///
/// `joint_names` and `frame_names` resolve the indices the record carries.
pub fn encode_record(
    record: &Record,
    joint_names: &[String],
    frame_names: &[String],
    out: &mut Vec<u8>,
) -> Result<(), LogError> {
    match record {
        Record::JointState(r) => encode_into(&joint_state_msg(r, joint_names), out),
        Record::Wrench(r) => encode_into(&wrench_msg(r), out),
        Record::ToolPose(r) => encode_into(&pose_msg(r), out),
        Record::Transform(r) => encode_into(&tf_msg(r, frame_names), out),
        Record::JointCommand(r) => encode_into(&joint_command_msg(r, joint_names), out),
        Record::ControllerState(r) => encode_into(&controller_state_msg(r), out),
        Record::ControllerInput(r) => encode_into(&controller_input_msg(r), out),
        Record::SimTruth(r) => encode_into(&sim_truth_msg(r), out),
        Record::Snapshot(r) => encode_into(&snapshot_msg(r), out),
        Record::OperatorReply(r) => encode_into(&operator_reply_msg(r), out),
    }
}

/// The `sensor_msgs/JointState` of a joint state: positions (rad), velocities (rad/s) and
/// torques (N m), the joints named from `joint_names`.
fn joint_state_msg(r: &JointStateRecord, joint_names: &[String]) -> msg::JointState {
    msg::JointState {
        header: header(r.time_ns, ""),
        name: names(joint_names, usize::from(r.position.count)),
        position: r.position.as_slice().to_vec(),
        velocity: r.velocity.as_slice().to_vec(),
        effort: r.effort.as_slice().to_vec(),
    }
}

/// The `geometry_msgs/WrenchStamped` of a wrench: force (N) and moment (N m), in the frame
/// named `sensor` or `world`.
fn wrench_msg(r: &WrenchRecord) -> msg::WrenchStamped {
    msg::WrenchStamped {
        header: header(
            r.time_ns,
            match r.frame {
                WrenchFrame::Sensor => msg::frame::SENSOR,
                WrenchFrame::World => msg::frame::WORLD,
            },
        ),
        wrench: msg::Wrench {
            force: r.force.into(),
            torque: r.torque.into(),
        },
    }
}

/// The `geometry_msgs/PoseStamped` of the tool's pose in the world frame: position (m) and
/// unit quaternion.
fn pose_msg(r: &PoseRecord) -> msg::PoseStamped {
    msg::PoseStamped {
        header: header(r.time_ns, msg::frame::WORLD),
        pose: msg::Pose {
            position: r.position.into(),
            orientation: r.orientation.into(),
        },
    }
}

/// The `tf2_msgs/TFMessage` of one transform: translation (m) and rotation of the child in
/// the parent, both frames named from `frame_names`.
fn tf_msg(r: &TransformRecord, frame_names: &[String]) -> msg::TfMessage {
    msg::TfMessage {
        transforms: vec![msg::TransformStamped {
            header: Header {
                stamp: Time::from_ns(r.time_ns),
                frame_id: frame_name(frame_names, r.parent),
            },
            child_frame_id: frame_name(frame_names, r.child),
            transform: msg::Transform {
                translation: r.translation.into(),
                rotation: r.rotation.into(),
            },
        }],
    }
}

/// The `holder_msgs/JointCommand` of a joint command: mode 0 with positions (rad) or mode 1
/// with torques (N m), the joints named from `joint_names`.
fn joint_command_msg(r: &JointCommandRecord, joint_names: &[String]) -> msg::JointCommand {
    msg::JointCommand {
        header: header(r.time_ns, ""),
        tick: r.tick,
        mode: match r.mode {
            CommandMode::Position => 0,
            CommandMode::Torque => 1,
        },
        name: names(joint_names, usize::from(r.values.count)),
        value: r.values.as_slice().to_vec(),
    }
}

/// The `holder_msgs/ControllerState` of the controller's state and timing after one step,
/// field for field (lengths in m, force in N, angle in rad, times in ns).
fn controller_state_msg(r: &ControllerStateRecord) -> msg::ControllerState {
    msg::ControllerState {
        header: header(r.time_ns, ""),
        tick: r.tick,
        mode: r.mode,
        level: r.level,
        fault_code: r.fault_code,
        fault_text: r.fault_text.as_str().to_string(),
        rcm_error: r.rcm_error,
        trocar_force: r.trocar_force,
        insertion_depth: r.insertion_depth,
        pivot_angle: r.pivot_angle,
        admittance_velocity: r.admittance_velocity,
        wakeup_latency_ns: r.wakeup_latency_ns,
        sample_to_command_ns: r.sample_to_command_ns,
        compute_time_ns: r.compute_time_ns,
        overruns: r.overruns,
        log_drops: r.log_drops,
    }
}

/// The `holder_msgs/ControllerInput` of everything one step consumed, field for field (joint
/// positions in rad, velocities in rad/s, torques in N m, the sensor-frame force in N and moment
/// in N m, stamps in ns).
fn controller_input_msg(r: &ControllerInputRecord) -> msg::ControllerInput {
    msg::ControllerInput {
        header: header(r.time_ns, ""),
        tick: r.tick,
        joint_state_sequence: r.joint_state_sequence,
        joint_state_stamp_ns: r.joint_state_stamp_ns,
        position: r.position.as_slice().to_vec(),
        velocity: r.velocity.as_slice().to_vec(),
        effort: r.effort.as_slice().to_vec(),
        wrench_sequence: r.wrench_sequence,
        wrench_stamp_ns: r.wrench_stamp_ns,
        force: r.force,
        torque: r.torque,
        wrench_flags: r.wrench_flags,
        operator_requests: r.operator_requests,
        operator_sequence: r.operator_sequence,
        operator_argument: r.operator_argument,
        joint_flags: r.joint_flags,
        raised_fault: r.raised_fault,
    }
}

/// The `holder_msgs/SimTruth` of the simulator's ground truth in the world frame: the hand's
/// wrench (N, N m), the body wall's force (N), the tool's pose (m) and the port's rest point (m).
fn sim_truth_msg(r: &SimTruthRecord) -> msg::SimTruth {
    msg::SimTruth {
        header: header(r.time_ns, msg::frame::WORLD),
        hand_wrench: msg::Wrench {
            force: r.hand_force.into(),
            torque: r.hand_torque.into(),
        },
        body_wall_force: r.body_wall_force.into(),
        tool_pose: msg::Pose {
            position: r.tool_position.into(),
            orientation: r.tool_orientation.into(),
        },
        port_position: r.port_position.into(),
    }
}

/// The `holder_msgs/ControllerSnapshot` of a snapshot: its tick and its opaque bytes.
fn snapshot_msg(r: &SnapshotRecord) -> msg::ControllerSnapshot {
    msg::ControllerSnapshot {
        header: header(r.time_ns, ""),
        tick: r.tick,
        data: r.data().to_vec(),
    }
}

/// The `holder_msgs/OperatorReply` of the controller's answer to one operator request.
fn operator_reply_msg(r: &OperatorReplyRecord) -> msg::OperatorReply {
    msg::OperatorReply {
        header: header(r.time_ns, ""),
        tick: r.tick,
        request_seq: r.request_seq,
        client_id: r.client_id,
        action: r.action,
        action_name: r.action_name.as_str().to_string(),
        ok: r.ok,
        text: r.text.as_str().to_string(),
    }
}

/// Decodes the CDR bytes of a message on `topic`.
pub fn decode_topic(topic: &str, bytes: &[u8]) -> Result<Decoded, LogError> {
    Ok(match topic {
        topic::JOINT_STATES => Decoded::JointState(decode(bytes)?),
        topic::WRENCH_SENSOR | topic::WRENCH_WORLD => Decoded::Wrench(decode(bytes)?),
        topic::TOOL_POSE => Decoded::Pose(decode(bytes)?),
        topic::TF => Decoded::Tf(decode(bytes)?),
        topic::JOINT_COMMAND => Decoded::JointCommand(decode(bytes)?),
        topic::CONTROLLER_STATE => Decoded::ControllerState(decode(bytes)?),
        topic::CONTROLLER_INPUT => Decoded::ControllerInput(decode(bytes)?),
        topic::CONTROLLER_SNAPSHOT => Decoded::Snapshot(decode(bytes)?),
        topic::SIM_TRUTH => Decoded::SimTruth(decode(bytes)?),
        topic::ROBOT_DESCRIPTION => Decoded::String(decode(bytes)?),
        topic::OPERATOR_REPLY => Decoded::OperatorReply(decode(bytes)?),
        other => return Err(LogError::UnknownTopic(other.to_string())),
    })
}

/// Turns a decoded message back into the record it was written from.
///
/// `frame_names` maps `/tf` frame names back to indices. Returns `None` for the URDF topic,
/// which has no record, and for a `/tf` message that is not a single transform between known
/// frames.
pub fn to_record(decoded: &Decoded, frame_names: &[String]) -> Option<Record> {
    let ns = |h: &Header| h.stamp.to_ns();
    Some(match decoded {
        Decoded::JointState(m) => Record::JointState(JointStateRecord {
            time_ns: ns(&m.header),
            position: JointArray::from_slice(&m.position),
            velocity: JointArray::from_slice(&m.velocity),
            effort: JointArray::from_slice(&m.effort),
        }),
        Decoded::Wrench(m) => Record::Wrench(WrenchRecord {
            time_ns: ns(&m.header),
            frame: if m.header.frame_id == msg::frame::SENSOR {
                WrenchFrame::Sensor
            } else {
                WrenchFrame::World
            },
            force: m.wrench.force.into(),
            torque: m.wrench.torque.into(),
        }),
        Decoded::Pose(m) => Record::ToolPose(PoseRecord {
            time_ns: ns(&m.header),
            position: m.pose.position.into(),
            orientation: m.pose.orientation.into(),
        }),
        Decoded::Tf(m) => {
            let [t] = m.transforms.as_slice() else {
                return None;
            };
            let index = |name: &str| {
                frame_names
                    .iter()
                    .position(|n| n == name)
                    .and_then(|i| u8::try_from(i).ok())
            };
            Record::Transform(TransformRecord {
                time_ns: ns(&t.header),
                parent: index(&t.header.frame_id)?,
                child: index(&t.child_frame_id)?,
                translation: t.transform.translation.into(),
                rotation: t.transform.rotation.into(),
            })
        }
        Decoded::JointCommand(m) => Record::JointCommand(JointCommandRecord {
            time_ns: ns(&m.header),
            tick: m.tick,
            mode: if m.mode == 1 {
                CommandMode::Torque
            } else {
                CommandMode::Position
            },
            values: JointArray::from_slice(&m.value),
        }),
        Decoded::ControllerState(m) => Record::ControllerState(ControllerStateRecord {
            time_ns: ns(&m.header),
            tick: m.tick,
            mode: m.mode,
            level: m.level,
            fault_code: m.fault_code,
            fault_text: FixedText::new(&m.fault_text),
            rcm_error: m.rcm_error,
            trocar_force: m.trocar_force,
            insertion_depth: m.insertion_depth,
            pivot_angle: m.pivot_angle,
            admittance_velocity: m.admittance_velocity,
            wakeup_latency_ns: m.wakeup_latency_ns,
            sample_to_command_ns: m.sample_to_command_ns,
            compute_time_ns: m.compute_time_ns,
            overruns: m.overruns,
            log_drops: m.log_drops,
        }),
        Decoded::ControllerInput(m) => Record::ControllerInput(ControllerInputRecord {
            time_ns: ns(&m.header),
            tick: m.tick,
            joint_state_sequence: m.joint_state_sequence,
            joint_state_stamp_ns: m.joint_state_stamp_ns,
            position: JointArray::from_slice(&m.position),
            velocity: JointArray::from_slice(&m.velocity),
            effort: JointArray::from_slice(&m.effort),
            wrench_sequence: m.wrench_sequence,
            wrench_stamp_ns: m.wrench_stamp_ns,
            force: m.force,
            torque: m.torque,
            wrench_flags: m.wrench_flags,
            operator_requests: m.operator_requests,
            operator_sequence: m.operator_sequence,
            operator_argument: m.operator_argument,
            joint_flags: m.joint_flags,
            raised_fault: m.raised_fault,
        }),
        Decoded::SimTruth(m) => Record::SimTruth(SimTruthRecord {
            time_ns: ns(&m.header),
            hand_force: m.hand_wrench.force.into(),
            hand_torque: m.hand_wrench.torque.into(),
            body_wall_force: m.body_wall_force.into(),
            tool_position: m.tool_pose.position.into(),
            tool_orientation: m.tool_pose.orientation.into(),
            port_position: m.port_position.into(),
        }),
        Decoded::Snapshot(m) => {
            Record::Snapshot(SnapshotRecord::new(ns(&m.header), m.tick, &m.data)?)
        }
        Decoded::OperatorReply(m) => Record::OperatorReply(OperatorReplyRecord {
            time_ns: ns(&m.header),
            tick: m.tick,
            request_seq: m.request_seq,
            client_id: m.client_id,
            action: m.action,
            action_name: FixedText::new(&m.action_name),
            ok: m.ok,
            text: FixedText::new(&m.text),
        }),
        Decoded::String(_) => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_message_matches_hand_written_ros2_cdr() {
        // std_msgs/String "hi": header 00 01 00 00, length 3 (with NUL), 'h' 'i' NUL.
        let mut out = Vec::new();
        encode_into(
            &msg::StringMsg {
                data: "hi".to_string(),
            },
            &mut out,
        )
        .expect("encodes");
        assert_eq!(out, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
    }

    #[test]
    fn float64_after_a_string_is_aligned_to_eight_from_the_payload_start() {
        // Header: sec (4) + nanosec (4) + frame_id "" (length 1 + NUL = 5 bytes) = 13 bytes,
        // so the first float64 of the wrench starts at payload offset 16 (3 bytes of padding).
        let mut out = Vec::new();
        encode_into(
            &msg::WrenchStamped {
                header: Header {
                    stamp: Time { sec: 1, nanosec: 2 },
                    frame_id: String::new(),
                },
                wrench: msg::Wrench {
                    force: [1.5, 0.0, 0.0].into(),
                    torque: [0.0; 3].into(),
                },
            },
            &mut out,
        )
        .expect("encodes");
        let payload = &out[4..];
        assert_eq!(&payload[0..4], &1i32.to_le_bytes());
        assert_eq!(&payload[4..8], &2u32.to_le_bytes());
        assert_eq!(&payload[8..12], &1u32.to_le_bytes());
        assert_eq!(payload[12], 0);
        assert_eq!(&payload[13..16], &[0, 0, 0]);
        assert_eq!(&payload[16..24], &1.5f64.to_le_bytes());
        assert_eq!(payload.len(), 16 + 6 * 8);
    }

    #[test]
    fn operator_reply_matches_hand_written_ros2_cdr() {
        // Header 13 bytes, padded to 16 for the uint64s; `bool ok` is one byte right after the
        // action name's NUL, and the text's length is aligned to four after it.
        let record = Record::OperatorReply(OperatorReplyRecord {
            time_ns: 1_000_000_002,
            tick: 3,
            request_seq: 4,
            client_id: 5,
            action: 8,
            action_name: FixedText::new("Tare"),
            ok: true,
            text: FixedText::new("ok"),
        });
        let mut out = Vec::new();
        encode_record(&record, &[], &[], &mut out).expect("encodes");
        let mut want = vec![0, 1, 0, 0];
        want.extend(1i32.to_le_bytes());
        want.extend(2u32.to_le_bytes());
        want.extend([1, 0, 0, 0, 0, 0, 0, 0]);
        want.extend(3u64.to_le_bytes());
        want.extend(4u64.to_le_bytes());
        want.extend(5u64.to_le_bytes());
        want.extend(8u32.to_le_bytes());
        want.extend(5u32.to_le_bytes());
        want.extend(b"Tare\0");
        want.push(1);
        want.extend([0, 0]);
        want.extend(3u32.to_le_bytes());
        want.extend(b"ok\0");
        assert_eq!(out, want);
        let decoded = decode_topic(topic_of(&record), &out).expect("decodes");
        assert_eq!(to_record(&decoded, &[]), Some(record));
    }

    #[test]
    fn time_splits_nanoseconds() {
        let t = Time::from_ns(3_000_000_007);
        assert_eq!((t.sec, t.nanosec), (3, 7));
        assert_eq!(t.to_ns(), 3_000_000_007);
    }
}
