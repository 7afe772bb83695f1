//! ROS 2 messages as serde structs, their `ros2msg` schemas and the topics they are logged on.
//!
//! Field order and types follow the `.msg` definitions exactly, because CDR is positional:
//! the structs below serialise to the bytes a ROS 2 node would publish. `float64` fields are
//! `f64` and survive the round trip bit for bit. Schema texts are the full concatenated
//! definitions, dependencies separated by a line of 80 `=` and `MSG: pkg/Type`, as rosbag2
//! writes them and Foxglove and `mcap-ros2-support` parse them.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// Splits a time in nanoseconds; times past 2^31 s saturate.
    pub fn from_ns(ns: u64) -> Self {
        let sec = ns / 1_000_000_000;
        Time {
            sec: i32::try_from(sec).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// The time in nanoseconds; negative times give 0.
    pub fn to_ns(self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time stamp.
    pub stamp: Time,
    /// The frame the data is expressed in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from(v: [f64; 3]) -> Self {
        Vector3 {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

impl From<Vector3> for [f64; 3] {
    fn from(v: Vector3) -> Self {
        [v.x, v.y, v.z]
    }
}

/// `geometry_msgs/msg/Quaternion`, `[x, y, z, w]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w (scalar) component.
    pub w: f64,
}

impl From<[f64; 4]> for Quaternion {
    fn from(q: [f64; 4]) -> Self {
        Quaternion {
            x: q[0],
            y: q[1],
            z: q[2],
            w: q[3],
        }
    }
}

impl From<Quaternion> for [f64; 4] {
    fn from(q: Quaternion) -> Self {
        [q.x, q.y, q.z, q.w]
    }
}

/// `geometry_msgs/msg/Pose` (position in m).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m); a `geometry_msgs/Point`, which has the same layout as a vector.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/Wrench` (N, N m).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Moment (N m).
    pub torque: Vector3,
}

/// `geometry_msgs/msg/Transform` (translation in m).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `sensor_msgs/msg/JointState` (rad, rad/s, N m).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad).
    pub position: Vec<f64>,
    /// Velocities (rad/s).
    pub velocity: Vec<f64>,
    /// Torques (N m).
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Header; `frame_id` names the frame the wrench is expressed in.
    pub header: Header,
    /// The wrench (N, N m).
    pub wrench: Wrench,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// The pose (m).
    pub pose: Pose,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header; `frame_id` is the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The transform (m).
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `std_msgs/msg/String`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

/// `holder_msgs/msg/JointCommand`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointCommand {
    /// Header.
    pub header: Header,
    /// The control step.
    pub tick: u64,
    /// 0: positions (rad), 1: torques (N m).
    pub mode: u8,
    /// Joint names.
    pub name: Vec<String>,
    /// Commanded positions (rad) or torques (N m).
    pub value: Vec<f64>,
}

/// `holder_msgs/msg/ControllerState`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerState {
    /// Header.
    pub header: Header,
    /// The control step.
    pub tick: u64,
    /// The state machine's state.
    pub mode: u8,
    /// 0: command level, 1: servo level.
    pub level: u8,
    /// Active fault code, 0 for none.
    pub fault_code: u32,
    /// Active fault description.
    pub fault_text: String,
    /// RCM error (m).
    pub rcm_error: f64,
    /// Estimated lateral trocar force (N).
    pub trocar_force: f64,
    /// Insertion depth (m).
    pub insertion_depth: f64,
    /// Shaft angle from the registered axis (rad).
    pub pivot_angle: f64,
    /// Admittance velocity, linear (m/s) then angular (rad/s).
    pub admittance_velocity: [f64; 6],
    /// Wake-up latency (ns).
    pub wakeup_latency_ns: u64,
    /// Sample-to-command latency (ns).
    pub sample_to_command_ns: u64,
    /// Compute time (ns).
    pub compute_time_ns: u64,
    /// Overruns so far.
    pub overruns: u64,
    /// Log records dropped so far.
    pub log_drops: u64,
}

/// `holder_msgs/msg/ControllerInput`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerInput {
    /// Header.
    pub header: Header,
    /// The control step.
    pub tick: u64,
    /// Joint state sequence number.
    pub joint_state_sequence: u64,
    /// Joint state time stamp (ns).
    pub joint_state_stamp_ns: u64,
    /// Joint positions (rad).
    pub position: Vec<f64>,
    /// Joint velocities (rad/s).
    pub velocity: Vec<f64>,
    /// Joint torques (N m).
    pub effort: Vec<f64>,
    /// Wrench sample sequence number.
    pub wrench_sequence: u64,
    /// Wrench sample time stamp (ns).
    pub wrench_stamp_ns: u64,
    /// Force in the sensor frame (N).
    pub force: [f64; 3],
    /// Moment in the sensor frame (N m).
    pub torque: [f64; 3],
    /// Wrench sample status flags.
    pub wrench_flags: u32,
    /// Operator requests consumed, one bit per kind.
    pub operator_requests: u32,
    /// Sequence number of the last operator request consumed.
    pub operator_sequence: u64,
    /// Operator request argument.
    pub operator_argument: [f64; 4],
    /// The robot's flags on the joint state.
    pub joint_flags: u32,
    /// A fault the daemon's loop raised for this step (0 for none).
    pub raised_fault: u32,
}

/// `holder_msgs/msg/SimTruth`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimTruth {
    /// Header (world frame).
    pub header: Header,
    /// The hand's wrench on the tool (N, N m about the tool origin).
    pub hand_wrench: Wrench,
    /// The body wall's force on the shaft (N).
    pub body_wall_force: Vector3,
    /// The true tool pose (m).
    pub tool_pose: Pose,
    /// The port's true rest point (m).
    pub port_position: Vector3,
}

/// `holder_msgs/msg/OperatorReply`: the controller's answer to one operator request.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OperatorReply {
    /// Header (stamp: the step that answered; `frame_id` empty).
    pub header: Header,
    /// The control step that answered.
    pub tick: u64,
    /// The sequence number of the request answered.
    pub request_seq: u64,
    /// The id of the client that sent it.
    pub client_id: u64,
    /// holderd's action code.
    pub action: u32,
    /// The action's name.
    pub action_name: String,
    /// Whether the request was carried out (`false`: refused).
    pub ok: bool,
    /// Why it was refused, or what happened.
    pub text: String,
}

/// `holder_msgs/msg/ControllerSnapshot`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControllerSnapshot {
    /// Header.
    pub header: Header,
    /// The last control step the snapshot includes.
    pub tick: u64,
    /// The controller's serialised state.
    pub data: Vec<u8>,
}

/// The topics the logger writes.
pub mod topic {
    /// Joint states, `sensor_msgs/msg/JointState`.
    pub const JOINT_STATES: &str = "/joint_states";
    /// The wrench in the sensor frame, `geometry_msgs/msg/WrenchStamped`.
    pub const WRENCH_SENSOR: &str = "/wrench/sensor";
    /// The wrench in the world frame, `geometry_msgs/msg/WrenchStamped`.
    pub const WRENCH_WORLD: &str = "/wrench/world";
    /// The tool pose, `geometry_msgs/msg/PoseStamped`.
    pub const TOOL_POSE: &str = "/tool_pose";
    /// Transforms, `tf2_msgs/msg/TFMessage`.
    pub const TF: &str = "/tf";
    /// The joint command, `holder_msgs/msg/JointCommand`.
    pub const JOINT_COMMAND: &str = "/joint_command";
    /// Controller state and timing, `holder_msgs/msg/ControllerState`.
    pub const CONTROLLER_STATE: &str = "/controller/state";
    /// Controller inputs, `holder_msgs/msg/ControllerInput`.
    pub const CONTROLLER_INPUT: &str = "/controller/input";
    /// Controller snapshots, `holder_msgs/msg/ControllerSnapshot`.
    pub const CONTROLLER_SNAPSHOT: &str = "/controller/snapshot";
    /// The simulator's ground truth, `holder_msgs/msg/SimTruth`.
    pub const SIM_TRUTH: &str = "/sim/truth";
    /// The controller's answers to operator requests, `holder_msgs/msg/OperatorReply`.
    pub const OPERATOR_REPLY: &str = "/operator/reply";
    /// The URDF, `std_msgs/msg/String`.
    pub const ROBOT_DESCRIPTION: &str = "/robot_description";
}

/// The frame names used in headers.
pub mod frame {
    /// The robot base.
    pub const WORLD: &str = "world";
    /// The load cell.
    pub const SENSOR: &str = "sensor";
}

const SEP: &str =
    "\n================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str =
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE: &str = "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n";
const WRENCH: &str = "MSG: geometry_msgs/Wrench\nVector3 force\nVector3 torque\n";
const TRANSFORM: &str = "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n";
const TRANSFORM_STAMPED: &str = "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform\n";

/// A message type's name and its full `ros2msg` definition.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaDef {
    /// The type name, e.g. `sensor_msgs/msg/JointState`.
    pub name: &'static str,
    /// The full definition with its dependencies.
    pub text: String,
}

fn concat(main: &str, deps: &[&str]) -> String {
    let mut text = String::from(main);
    for dep in deps {
        text.push_str(SEP);
        text.push_str(dep);
    }
    text
}

/// The schema of each topic the logger writes, as `(topic, schema)`, in the order the writer
/// adds them to every file.
pub fn schemas() -> Vec<(&'static str, SchemaDef)> {
    let wrench = wrench_schema();
    vec![
        (topic::JOINT_STATES, joint_state_schema()),
        (topic::WRENCH_SENSOR, wrench.clone()),
        (topic::WRENCH_WORLD, wrench),
        (topic::TOOL_POSE, pose_schema()),
        (topic::TF, tf_schema()),
        (topic::JOINT_COMMAND, joint_command_schema()),
        (topic::CONTROLLER_STATE, controller_state_schema()),
        (topic::CONTROLLER_INPUT, controller_input_schema()),
        (topic::CONTROLLER_SNAPSHOT, controller_snapshot_schema()),
        (topic::SIM_TRUTH, sim_truth_schema()),
        (topic::ROBOT_DESCRIPTION, string_schema()),
        (topic::OPERATOR_REPLY, operator_reply_schema()),
    ]
}

/// The schema of `sensor_msgs/msg/JointState`, on `/joint_states`.
fn joint_state_schema() -> SchemaDef {
    SchemaDef {
        name: "sensor_msgs/msg/JointState",
        text: concat(
            "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
            &[HEADER, TIME],
        ),
    }
}

/// The schema of `geometry_msgs/msg/WrenchStamped`, on `/wrench/sensor` and `/wrench/world`.
fn wrench_schema() -> SchemaDef {
    SchemaDef {
        name: "geometry_msgs/msg/WrenchStamped",
        text: concat(
            "std_msgs/Header header\nWrench wrench\n",
            &[HEADER, TIME, WRENCH, VECTOR3],
        ),
    }
}

/// The schema of `geometry_msgs/msg/PoseStamped`, on `/tool_pose`.
fn pose_schema() -> SchemaDef {
    SchemaDef {
        name: "geometry_msgs/msg/PoseStamped",
        text: concat(
            "std_msgs/Header header\nPose pose\n",
            &[HEADER, TIME, POSE, POINT, QUATERNION],
        ),
    }
}

/// The schema of `tf2_msgs/msg/TFMessage`, on `/tf`.
fn tf_schema() -> SchemaDef {
    SchemaDef {
        name: "tf2_msgs/msg/TFMessage",
        text: concat(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                TRANSFORM_STAMPED,
                HEADER,
                TIME,
                TRANSFORM,
                VECTOR3,
                QUATERNION,
            ],
        ),
    }
}

/// The schema of `holder_msgs/msg/JointCommand`, on `/joint_command`: positions (rad) or
/// torques (N m).
fn joint_command_schema() -> SchemaDef {
    SchemaDef {
        name: "holder_msgs/msg/JointCommand",
        text: concat(
            "# A joint command sent to the robot.\nstd_msgs/Header header\nuint64 tick\n\
             # 0: position (rad), 1: torque (N m).\nuint8 mode\nstring[] name\nfloat64[] value\n",
            &[HEADER, TIME],
        ),
    }
}

/// The schema of `holder_msgs/msg/ControllerState`, on `/controller/state`: the state and
/// timing after one step.
fn controller_state_schema() -> SchemaDef {
    SchemaDef {
        name: "holder_msgs/msg/ControllerState",
        text: concat(
            "# The controller's state and timing after one step.\nstd_msgs/Header header\n\
             uint64 tick\nuint8 mode\n# 0: command level, 1: servo level.\nuint8 level\n\
             uint32 fault_code\nstring fault_text\n# RCM error (m).\nfloat64 rcm_error\n\
             # Estimated lateral trocar force (N).\nfloat64 trocar_force\n\
             # Insertion depth past the trocar (m).\nfloat64 insertion_depth\n\
             # Shaft angle from the registered axis (rad).\nfloat64 pivot_angle\n\
             # Admittance velocity: linear (m/s), then angular (rad/s).\n\
             float64[6] admittance_velocity\nuint64 wakeup_latency_ns\n\
             uint64 sample_to_command_ns\nuint64 compute_time_ns\nuint64 overruns\nuint64 log_drops\n",
            &[HEADER, TIME],
        ),
    }
}

/// The schema of `holder_msgs/msg/ControllerInput`, on `/controller/input`: everything one step
/// consumed.
fn controller_input_schema() -> SchemaDef {
    SchemaDef {
        name: "holder_msgs/msg/ControllerInput",
        text: concat(
            "# Everything the controller consumed in one step.\nstd_msgs/Header header\n\
             uint64 tick\nuint64 joint_state_sequence\nuint64 joint_state_stamp_ns\n\
             # Joint positions (rad), velocities (rad/s), torques (N m).\n\
             float64[] position\nfloat64[] velocity\nfloat64[] effort\n\
             uint64 wrench_sequence\nuint64 wrench_stamp_ns\n\
             # Sensor-frame force (N) and moment (N m).\nfloat64[3] force\nfloat64[3] torque\n\
             uint32 wrench_flags\nuint32 operator_requests\nuint64 operator_sequence\n\
             float64[4] operator_argument\nuint32 joint_flags\nuint32 raised_fault\n",
            &[HEADER, TIME],
        ),
    }
}

/// The schema of `holder_msgs/msg/SimTruth`, on `/sim/truth`: the simulator's ground truth in
/// the world frame.
fn sim_truth_schema() -> SchemaDef {
    SchemaDef {
        name: "holder_msgs/msg/SimTruth",
        text: concat(
            "# The simulator's ground truth, world frame.\nstd_msgs/Header header\n\
             # Hand wrench on the tool (N, N m about the tool origin).\n\
             geometry_msgs/Wrench hand_wrench\n# Body wall force on the shaft (N).\n\
             geometry_msgs/Vector3 body_wall_force\n# True tool pose (m).\n\
             geometry_msgs/Pose tool_pose\n\
             # The port's true rest point (m): the trocar, moved by a shifting or breathing wall.\n\
             geometry_msgs/Point port_position\n",
            &[HEADER, TIME, WRENCH, VECTOR3, POSE, POINT, QUATERNION],
        ),
    }
}

/// The schema of `holder_msgs/msg/ControllerSnapshot`, on `/controller/snapshot`.
fn controller_snapshot_schema() -> SchemaDef {
    SchemaDef {
        name: "holder_msgs/msg/ControllerSnapshot",
        text: concat(
            "# The controller's serialised state, from which a replay can start.\n\
             std_msgs/Header header\nuint64 tick\nuint8[] data\n",
            &[HEADER, TIME],
        ),
    }
}

/// The schema of `holder_msgs/msg/OperatorReply`, on `/operator/reply`: the answer to one
/// operator request.
fn operator_reply_schema() -> SchemaDef {
    SchemaDef {
        name: "holder_msgs/msg/OperatorReply",
        text: concat(
            "# The controller's answer to one operator request.\nstd_msgs/Header header\n\
             # The control step that answered.\nuint64 tick\n\
             # The request answered: its sequence number and its client.\n\
             uint64 request_seq\nuint64 client_id\n\
             # holderd's action code, and the action's name.\nuint32 action\nstring action_name\n\
             # true: carried out; false: refused.\nbool ok\n\
             # Why it was refused, or what happened.\nstring text\n",
            &[HEADER, TIME],
        ),
    }
}

/// The schema of `std_msgs/msg/String`, on `/robot_description` (the URDF).
fn string_schema() -> SchemaDef {
    SchemaDef {
        name: "std_msgs/msg/String",
        text: "string data\n".to_string(),
    }
}

/// A decoded message of any of the logged topics.
#[derive(Clone, Debug, PartialEq)]
pub enum Decoded {
    /// `/joint_states`.
    JointState(JointState),
    /// `/wrench/sensor` or `/wrench/world`.
    Wrench(WrenchStamped),
    /// `/tool_pose`.
    Pose(PoseStamped),
    /// `/tf`.
    Tf(TfMessage),
    /// `/joint_command`.
    JointCommand(JointCommand),
    /// `/controller/state`.
    ControllerState(ControllerState),
    /// `/controller/input`.
    ControllerInput(ControllerInput),
    /// `/controller/snapshot`.
    Snapshot(ControllerSnapshot),
    /// `/sim/truth`.
    SimTruth(SimTruth),
    /// `/robot_description`.
    String(StringMsg),
    /// `/operator/reply`.
    OperatorReply(OperatorReply),
}
