//! The records the control thread hands to the logger.
//!
//! A [`Record`] is `Copy` and has a fixed size: joint arrays hold up to [`MAX_JOINTS`] values
//! with a count, texts are fixed buffers, and joint and frame names are not carried at all (the
//! logging thread resolves them from the tables given in [`crate::LogHeader`]). Building and
//! pushing a record therefore never touches the heap.
//!
//! Times are nanoseconds on the clock the controller runs on: simulation time in lockstep (so
//! logs are deterministic), the monotonic clock otherwise. The record's time is its MCAP log time.

/// The largest number of joints a record carries.
pub const MAX_JOINTS: usize = 8;

/// The capacity of a [`FixedText`] in bytes.
pub const TEXT_BYTES: usize = 64;

/// The capacity of a controller snapshot in bytes. holderd's largest snapshot is 1206 bytes, for
/// [`MAX_JOINTS`] joints at the servo level with every optional part present (1150 for its 7-joint
/// arm), and holderd does not build if its worst case does not fit. 1208 is about the most that
/// keeps a [`Record`] no larger than a [`CycleRecords`]: the logger's queue entries hold either,
/// so they do not grow with it.
pub const SNAPSHOT_BYTES: usize = 1208;

/// A short UTF-8 text stored inline, truncated at a character boundary to [`TEXT_BYTES`].
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct FixedText {
    len: u8,
    bytes: [u8; TEXT_BYTES],
}

impl FixedText {
    /// An empty text.
    pub const EMPTY: FixedText = FixedText {
        len: 0,
        bytes: [0; TEXT_BYTES],
    };

    /// Copies `text`, cutting it at the last character boundary that fits.
    pub fn new(text: &str) -> Self {
        let mut end = text.len().min(TEXT_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0; TEXT_BYTES];
        bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
        FixedText {
            len: end as u8,
            bytes,
        }
    }

    /// The stored text.
    pub fn as_str(&self) -> &str {
        // The constructor only stores whole characters, so this cannot fail; an empty text is
        // returned rather than a panic should the invariant ever be broken.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl Default for FixedText {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl core::fmt::Debug for FixedText {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Debug::fmt(self.as_str(), f)
    }
}

/// Up to [`MAX_JOINTS`] values of one kind (rad, rad/s or N m), with the number in use.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointArray {
    /// The number of values in use; values past it are ignored.
    pub count: u8,
    /// The values; only the first `count` are meaningful.
    pub values: [f64; MAX_JOINTS],
}

impl JointArray {
    /// Copies up to [`MAX_JOINTS`] values from `values`.
    pub fn from_slice(values: &[f64]) -> Self {
        let n = values.len().min(MAX_JOINTS);
        let mut out = JointArray {
            count: n as u8,
            values: [0.0; MAX_JOINTS],
        };
        out.values[..n].copy_from_slice(&values[..n]);
        out
    }

    /// The values in use.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..usize::from(self.count).min(MAX_JOINTS)]
    }
}

/// The frame a wrench is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WrenchFrame {
    /// The load cell's own frame (ATI convention), logged on `/wrench/sensor`.
    Sensor,
    /// The world (robot base) frame, logged on `/wrench/world`.
    World,
}

/// A joint state as the robot reported it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointStateRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// Joint positions (rad).
    pub position: JointArray,
    /// Joint velocities (rad/s).
    pub velocity: JointArray,
    /// Joint torques (N m).
    pub effort: JointArray,
}

/// A wrench: force (N) and moment (N m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// The frame the wrench is expressed in.
    pub frame: WrenchFrame,
    /// Force (N).
    pub force: [f64; 3],
    /// Moment (N m).
    pub torque: [f64; 3],
}

/// A pose of the tool in the world frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// Position of the tool frame origin (m).
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `[x, y, z, w]`.
    pub orientation: [f64; 4],
}

/// One transform of the `/tf` tree.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TransformRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// Index of the parent frame in [`crate::LogHeader::frame_names`].
    pub parent: u8,
    /// Index of the child frame in [`crate::LogHeader::frame_names`].
    pub child: u8,
    /// Translation of the child in the parent (m).
    pub translation: [f64; 3],
    /// Rotation of the child in the parent as a unit quaternion `[x, y, z, w]`.
    pub rotation: [f64; 4],
}

/// The command mode of a joint command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandMode {
    /// Joint positions (rad).
    Position,
    /// Joint torques (N m).
    Torque,
}

/// The joint command the controller sent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointCommandRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// The control step this command belongs to.
    pub tick: u64,
    /// Whether `values` are positions or torques.
    pub mode: CommandMode,
    /// Commanded positions (rad) or torques (N m).
    pub values: JointArray,
}

/// The controller's state and timing after one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerStateRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// The control step.
    pub tick: u64,
    /// The state machine's state (idle, holding, co-working, fault, ...), as the daemon numbers it.
    pub mode: u8,
    /// The controller level: 0 command level, 1 servo level.
    pub level: u8,
    /// The active fault code, 0 for none.
    pub fault_code: u32,
    /// A short description of the active fault.
    pub fault_text: FixedText,
    /// The RCM error |e| (m).
    pub rcm_error: f64,
    /// The estimated lateral trocar force (N).
    pub trocar_force: f64,
    /// The insertion depth of the tool past the trocar (m).
    pub insertion_depth: f64,
    /// The angle of the shaft from the registered axis (rad).
    pub pivot_angle: f64,
    /// The admittance velocity: linear (m/s) then angular (rad/s), in the world frame.
    pub admittance_velocity: [f64; 6],
    /// Time from the scheduled wake-up to the thread running (ns).
    pub wakeup_latency_ns: u64,
    /// Time from the sample's arrival to the command leaving (ns).
    pub sample_to_command_ns: u64,
    /// The step's own compute time (ns).
    pub compute_time_ns: u64,
    /// Overruns counted so far.
    pub overruns: u64,
    /// Log records dropped so far.
    pub log_drops: u64,
}

/// Everything the controller consumed in one step, so replay can feed it back bit-exact.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControllerInputRecord {
    /// Time stamp of the step (ns).
    pub time_ns: u64,
    /// The control step.
    pub tick: u64,
    /// The joint state's sequence number.
    pub joint_state_sequence: u64,
    /// The joint state's own time stamp (ns).
    pub joint_state_stamp_ns: u64,
    /// Joint positions (rad).
    pub position: JointArray,
    /// Joint velocities (rad/s).
    pub velocity: JointArray,
    /// Measured joint torques (N m).
    pub effort: JointArray,
    /// The wrench sample's sequence number.
    pub wrench_sequence: u64,
    /// The wrench sample's time stamp (ns).
    pub wrench_stamp_ns: u64,
    /// The wrench sample's force in the sensor frame (N).
    pub force: [f64; 3],
    /// The wrench sample's moment in the sensor frame (N m).
    pub torque: [f64; 3],
    /// The wrench sample's status flags (stale, saturated, ...), as the driver sets them.
    pub wrench_flags: u32,
    /// The operator requests consumed this step, one bit per request kind.
    pub operator_requests: u32,
    /// The sequence number of the last operator request consumed.
    pub operator_sequence: u64,
    /// The argument of the operator request (meaning depends on the request).
    pub operator_argument: [f64; 4],
    /// The robot's flags on the joint state (braked, command timeout, ...).
    pub joint_flags: u32,
    /// A fault the daemon's loop detected since the previous step (silent robot, dead peer,
    /// logger failure), applied by this step; 0 for none.
    pub raised_fault: u32,
}

/// The simulator's ground truth.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimTruthRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// The surgeon's hand force on the tool in the world frame (N).
    pub hand_force: [f64; 3],
    /// The surgeon's hand moment on the tool in the world frame, about the tool origin (N m).
    pub hand_torque: [f64; 3],
    /// The body wall's force on the shaft at the trocar in the world frame (N).
    pub body_wall_force: [f64; 3],
    /// The true tool position in the world frame (m).
    pub tool_position: [f64; 3],
    /// The true tool orientation as a unit quaternion `[x, y, z, w]`.
    pub tool_orientation: [f64; 4],
    /// The port's true rest point in the world frame (m): where the trocar is, which moves
    /// when the body wall shifts or breathes. The true RCM error is its distance from the shaft
    /// line.
    pub port_position: [f64; 3],
}

/// The controller's answer to one operator request (carried out or refused), so the log says
/// what the operator asked for and why it was refused, not only stderr.
///
/// The codes are holderd's: this crate stores them without interpreting them, and carries the
/// action's name alongside so a log reads without holderd's tables.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OperatorReplyRecord {
    /// Time stamp of the step that answered the request (ns).
    pub time_ns: u64,
    /// The control step that answered the request.
    pub tick: u64,
    /// The sequence number of the request answered (the request's IPC `header.seq`).
    pub request_seq: u64,
    /// The id of the client that sent the request (the request's IPC `client_id`).
    pub client_id: u64,
    /// The requested action, as holderd's action code (holderd's `Action`, the same codes as
    /// the IPC `OperatorAction`: 1 status, 2 translate, ..., 8 tare, ...).
    pub action: u32,
    /// The action's name as holderd spells it (e.g. `Tare`).
    pub action_name: FixedText,
    /// Whether the request was carried out (`false`: refused).
    pub ok: bool,
    /// Why it was refused, or what happened (e.g. `tare needs a still arm`); cut to
    /// [`TEXT_BYTES`].
    pub text: FixedText,
}

/// An opaque snapshot of the controller's state, from which a replay can start.
#[derive(Clone, Copy, PartialEq)]
pub struct SnapshotRecord {
    /// Time stamp (ns).
    pub time_ns: u64,
    /// The last control step the snapshot includes.
    pub tick: u64,
    len: u16,
    bytes: [u8; SNAPSHOT_BYTES],
}

impl SnapshotRecord {
    /// Wraps `data`; `None` when it is longer than [`SNAPSHOT_BYTES`].
    pub fn new(time_ns: u64, tick: u64, data: &[u8]) -> Option<Self> {
        if data.len() > SNAPSHOT_BYTES {
            return None;
        }
        let mut bytes = [0; SNAPSHOT_BYTES];
        bytes[..data.len()].copy_from_slice(data);
        Some(SnapshotRecord {
            time_ns,
            tick,
            len: data.len() as u16,
            bytes,
        })
    }

    /// The snapshot's bytes.
    pub fn data(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len).min(SNAPSHOT_BYTES)]
    }
}

impl core::fmt::Debug for SnapshotRecord {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SnapshotRecord")
            .field("time_ns", &self.time_ns)
            .field("tick", &self.tick)
            .field("len", &self.len)
            .finish()
    }
}

/// One record handed to the logger.
// Fixed size on purpose: the hand-off queue is preallocated and a push never allocates, so the
// snapshot is stored inline rather than boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Record {
    /// `/joint_states` (droppable).
    JointState(JointStateRecord),
    /// `/wrench/sensor` or `/wrench/world` (droppable).
    Wrench(WrenchRecord),
    /// `/tool_pose` (droppable).
    ToolPose(PoseRecord),
    /// `/tf` (droppable).
    Transform(TransformRecord),
    /// `/joint_command` (critical: a controller output).
    JointCommand(JointCommandRecord),
    /// `/controller/state` (droppable).
    ControllerState(ControllerStateRecord),
    /// `/controller/input` (critical: replay depends on every input).
    ControllerInput(ControllerInputRecord),
    /// `/sim/truth` (droppable).
    SimTruth(SimTruthRecord),
    /// `/controller/snapshot` (critical); also the point where a due rotation happens.
    Snapshot(SnapshotRecord),
    /// `/operator/reply` (critical: an operator request and its answer are events of the
    /// session, rare and never to be lost silently).
    OperatorReply(OperatorReplyRecord),
}

impl Record {
    /// Whether losing this record is a fault: controller inputs, outputs, snapshots and the
    /// answers to operator requests.
    pub fn is_critical(&self) -> bool {
        matches!(
            self,
            Record::JointCommand(_)
                | Record::ControllerInput(_)
                | Record::Snapshot(_)
                | Record::OperatorReply(_)
        )
    }

    /// The record's time stamp (ns), used as its MCAP log time.
    pub fn time_ns(&self) -> u64 {
        match self {
            Record::JointState(r) => r.time_ns,
            Record::Wrench(r) => r.time_ns,
            Record::ToolPose(r) => r.time_ns,
            Record::Transform(r) => r.time_ns,
            Record::JointCommand(r) => r.time_ns,
            Record::ControllerState(r) => r.time_ns,
            Record::ControllerInput(r) => r.time_ns,
            Record::SimTruth(r) => r.time_ns,
            Record::Snapshot(r) => r.time_ns,
            Record::OperatorReply(r) => r.time_ns,
        }
    }
}

/// Everything one control cycle logs, handed to the logger as one queue entry
/// ([`crate::LoggerHandle::push_cycle`]): one copy of about 1.2 kB and one queue operation,
/// where pushing the same records one by one costs a copy of a whole [`Record`] (as large: the
/// size of its largest variant, the snapshot) and a queue operation each. The logger writes them
/// in the order of the fields.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleRecords {
    /// `/controller/input` (critical).
    pub input: ControllerInputRecord,
    /// `/joint_command` (critical).
    pub command: JointCommandRecord,
    /// `/joint_states` (droppable).
    pub joint_state: JointStateRecord,
    /// The wrench in the load cell's frame (droppable; its topic follows its `frame`).
    pub wrench_sensor: WrenchRecord,
    /// The wrench in the world frame (droppable; its topic follows its `frame`).
    pub wrench_world: WrenchRecord,
    /// `/tool_pose` (droppable).
    pub tool_pose: PoseRecord,
    /// `/controller/state` (droppable).
    pub state: ControllerStateRecord,
    /// `/sim/truth` (droppable), when the cycle has one.
    pub truth: Option<SimTruthRecord>,
}

impl CycleRecords {
    /// The number of critical records in a cycle (the input and the command).
    pub const CRITICAL: u64 = 2;

    /// The number of records the cycle holds.
    pub fn len(&self) -> usize {
        7 + usize::from(self.truth.is_some())
    }

    /// Always false: a cycle holds at least its seven records.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The number of droppable records the cycle holds.
    pub fn droppable(&self) -> u64 {
        self.len() as u64 - Self::CRITICAL
    }

    /// The records, in the order they are written.
    pub fn records(&self) -> impl Iterator<Item = Record> + '_ {
        [
            Record::ControllerInput(self.input),
            Record::JointCommand(self.command),
            Record::JointState(self.joint_state),
            Record::Wrench(self.wrench_sensor),
            Record::Wrench(self.wrench_world),
            Record::ToolPose(self.tool_pose),
            Record::ControllerState(self.state),
        ]
        .into_iter()
        .chain(self.truth.map(Record::SimTruth))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_text_cuts_at_a_character_boundary() {
        // 63 ASCII bytes then a two-byte character: the character does not fit in 64 bytes.
        let text = format!("{}é", "a".repeat(63));
        let fixed = FixedText::new(&text);
        assert_eq!(fixed.as_str().len(), 63);
        assert_eq!(
            FixedText::new("joint 3 near limit").as_str(),
            "joint 3 near limit"
        );
    }

    #[test]
    fn joint_array_keeps_at_most_max_joints() {
        let values: Vec<f64> = (0..10).map(f64::from).collect();
        let array = JointArray::from_slice(&values);
        assert_eq!(array.as_slice(), &values[..MAX_JOINTS]);
    }

    #[test]
    fn snapshot_refuses_oversized_data() {
        assert!(SnapshotRecord::new(0, 0, &[1; SNAPSHOT_BYTES + 1]).is_none());
        let s = SnapshotRecord::new(5, 7, &[1, 2, 3]).expect("fits");
        assert_eq!(s.data(), &[1, 2, 3]);
    }

    #[test]
    fn a_cycle_is_far_smaller_than_its_records_one_by_one() {
        let cycle = core::mem::size_of::<CycleRecords>();
        assert!(cycle <= 1400, "{cycle}");
        assert!(cycle * 4 < 8 * core::mem::size_of::<Record>(), "{cycle}");
    }

    #[test]
    fn operator_replies_are_critical() {
        let reply = Record::OperatorReply(OperatorReplyRecord {
            action: 8,
            action_name: FixedText::new("Tare"),
            text: FixedText::new("tare needs a still arm"),
            ..OperatorReplyRecord::default()
        });
        assert!(reply.is_critical());
    }

    #[test]
    fn record_stays_small_enough_to_copy_cheaply() {
        // The snapshot is the largest variant: its buffer holds holderd's largest snapshot
        // (1206 bytes, MAX_JOINTS joints at the servo level with every optional part), so a
        // record copy moves about 1.2 kB. A queue entry holds a record or a cycle's
        // records, so a record no larger than a cycle costs nothing more per entry.
        let record = core::mem::size_of::<Record>();
        let cycle = core::mem::size_of::<CycleRecords>();
        assert!(record <= 1240, "{record}");
        assert!(
            record <= cycle,
            "record {record} bytes, cycle {cycle} bytes"
        );
    }
}
