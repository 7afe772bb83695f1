//! MCAP logging for the holder control stack: the only crate that knows MCAP and CDR.
//!
//! - [`Logger`] and [`LoggerHandle`]: the control thread pushes fixed-size [`Record`]s into a
//!   preallocated lock-free queue (no allocation, no lock, no system call); a logging thread
//!   encodes them as ROS 2 CDR and writes chunked, compressed MCAP with indexes and a summary,
//!   closing a chunk at least every `chunk_max_duration` (at most 1 s), rotating by size or log
//!   time, and reporting I/O failures instead of crashing. See [`writer`] for the guarantees.
//! - [`LogReader`]: reads a log back, recovering every complete chunk of a damaged or cut-off
//!   file and skipping chunks with a bad CRC, with messages decoded into the structs of [`msg`].
//! - [`msg`]: the ROS 2 messages (`sensor_msgs/msg/JointState`, `geometry_msgs/msg/WrenchStamped`,
//!   `geometry_msgs/msg/PoseStamped`, `tf2_msgs/msg/TFMessage`, `std_msgs/msg/String` and our
//!   `holder_msgs/msg/*`) with their `ros2msg` schemas, so Foxglove, PlotJuggler and ROS tools
//!   read the logs.
//!
//! Architecture invariant: nothing here knows the controller; records are plain numbers, and the
//! controller snapshot is opaque bytes.
//!
//! CDR: the `cdr` crate (serde), see [`codec`] for why.

pub mod codec;
mod error;
pub mod merge;
pub mod msg;
pub mod reader;
pub mod record;
pub mod writer;

pub use error::LogError;
pub use reader::{ChannelInfo, ChunkWarning, LogMessage, LogReader, MAX_CHUNK_BYTES, Recovery};
pub use record::{
    CommandMode, ControllerInputRecord, ControllerStateRecord, CycleRecords, FixedText, JointArray,
    JointCommandRecord, JointStateRecord, MAX_JOINTS, OperatorReplyRecord, PoseRecord, Record,
    SNAPSHOT_BYTES, SimTruthRecord, SnapshotRecord, TEXT_BYTES, TransformRecord, WrenchFrame,
    WrenchRecord,
};
pub use writer::{
    Compression, LogHeader, LogSink, LogSummary, Logger, LoggerConfig, LoggerHandle, LoggerHealth,
    LoggerStatus, PushError, SinkFactory,
};

/// The name of the metadata record holding the effective configuration (key `config.toml`).
pub const CONFIG_METADATA: &str = "holder.config";

/// The name of the metadata record holding the log's own tables (`joint_names`, `frame_names`,
/// newline separated) and its `format_version`.
pub const LOG_METADATA: &str = "holder.log";
