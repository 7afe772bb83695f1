//! What a log brings to its replay: the configuration, the robot model, the start state, and
//! its damage (recovery, skipped chunks).
//!
//! Every log file is self-contained: its header carries the URDF (`/robot_description`), the
//! effective configuration (metadata `holder.config`, key `config.toml`) and the controller
//! snapshot the file starts from (`/controller/snapshot`). The first file of a session starts
//! from the marker snapshot [`START_SNAPSHOT`]: the controller as built, idle at the first
//! logged input. A rotated part starts from a real snapshot, which replay restores through
//! [`StartPoint::restore`].

use std::path::{Path, PathBuf};

use holder_log::LogReader;
use holder_log::msg::topic;
use holderd::config::Loaded;
use holderd::controller::Controller;

use crate::error::ReplayError;

/// The snapshot bytes of a session's first file: "start from a freshly built controller".
pub const START_SNAPSHOT: &[u8] = b"start";

/// Where a replay starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StartPoint {
    /// A freshly built controller, idle at the first logged input.
    Beginning,
    /// A controller snapshot taken by the daemon after `tick`.
    Snapshot {
        /// The last control step the snapshot includes.
        tick: u64,
        /// Its log time, ns.
        time_ns: u64,
        /// The controller's opaque snapshot bytes.
        bytes: Vec<u8>,
    },
}

impl StartPoint {
    /// Brings a freshly built controller to this start point: nothing for the start marker,
    /// [`Controller::restore`] for a snapshot (refused with the reason when it does not fit the
    /// controller, e.g. another joint count or layout version).
    pub fn restore<const N: usize>(
        &self,
        controller: &mut Controller<N>,
        path: &Path,
    ) -> Result<(), ReplayError> {
        match self {
            StartPoint::Beginning => Ok(()),
            StartPoint::Snapshot { tick, bytes, .. } => {
                controller.restore(bytes).map_err(|e| ReplayError::Start {
                    path: path.to_path_buf(),
                    message: format!(
                        "the controller snapshot after tick {tick} cannot be restored: {e}"
                    ),
                })
            }
        }
    }
}

/// A log opened for replay, with everything it needs.
pub struct LoadedLog {
    /// The log file.
    pub path: PathBuf,
    /// The scanned file.
    pub reader: LogReader,
    /// The configuration in force (the log's, or `--config`'s).
    pub loaded: Loaded,
    /// Where it came from, for messages.
    pub config_origin: String,
    /// The robot model's URDF text (the log's, or `--urdf`'s).
    pub urdf: String,
    /// Where it came from, for messages.
    pub urdf_origin: String,
    /// Where the replay starts.
    pub start: StartPoint,
}

/// Opens `path` and gathers the configuration, model and start point; `config` and `urdf`
/// replace the log's own.
///
/// Refuses, with one line naming the file: a file that is not MCAP or is empty, a schema that
/// does not match this build's messages, a log without controller inputs or joint commands,
/// without a configuration, a robot model or a start snapshot.
pub fn load_log(
    path: &Path,
    config: Option<&Path>,
    urdf: Option<&Path>,
) -> Result<LoadedLog, ReplayError> {
    let reader = LogReader::open(path)?;
    reader.verify_schemas()?;
    let missing = |what: &str| ReplayError::Missing {
        path: path.to_path_buf(),
        what: what.to_string(),
    };
    let counts = reader.topic_counts();
    for needed in [topic::CONTROLLER_INPUT, topic::JOINT_COMMAND] {
        if counts.get(needed).copied().unwrap_or(0) == 0 {
            return Err(missing(&format!("topic {needed}")));
        }
    }

    let (config_text, config_origin, config_path) = match config {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|e| ReplayError::io(p, e))?,
            p.display().to_string(),
            p.to_path_buf(),
        ),
        None => (
            reader
                .config_toml()
                .ok_or_else(|| {
                    missing(&format!(
                        "metadata {} (key config.toml)",
                        holder_log::CONFIG_METADATA
                    ))
                })?
                .to_string(),
            format!(
                "{} metadata {}",
                path.display(),
                holder_log::CONFIG_METADATA
            ),
            PathBuf::from(format!("{}#config.toml", path.display())),
        ),
    };
    let loaded = Loaded::from_str(&config_text, &config_path).map_err(|e| ReplayError::Config {
        origin: config_origin.clone(),
        message: e.to_string(),
    })?;

    let (urdf, urdf_origin) = match urdf {
        Some(p) => (
            std::fs::read_to_string(p).map_err(|e| ReplayError::io(p, e))?,
            p.display().to_string(),
        ),
        None => (
            reader.urdf()?.ok_or_else(|| {
                missing(&format!("the robot model ({})", topic::ROBOT_DESCRIPTION))
            })?,
            format!("{} {}", path.display(), topic::ROBOT_DESCRIPTION),
        ),
    };

    let snapshot = reader.snapshot()?.ok_or_else(|| {
        missing(&format!(
            "the start snapshot ({})",
            topic::CONTROLLER_SNAPSHOT
        ))
    })?;
    let start = if snapshot.data() == START_SNAPSHOT {
        StartPoint::Beginning
    } else {
        StartPoint::Snapshot {
            tick: snapshot.tick,
            time_ns: snapshot.time_ns,
            bytes: snapshot.data().to_vec(),
        }
    };
    Ok(LoadedLog {
        path: path.to_path_buf(),
        reader,
        loaded,
        config_origin,
        urdf,
        urdf_origin,
        start,
    })
}
