//! The errors of replay and playback: each one a single line that names the file and what is
//! wrong with it.

use std::path::PathBuf;

/// Why a log could not be replayed or played.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The log could not be read: not MCAP, empty, unreadable, or a schema that does not match.
    #[error(transparent)]
    Log(#[from] holder_log::LogError),
    /// Something the replay needs is not in the log.
    #[error("{path}: {what} is missing from the log")]
    Missing {
        /// The log file.
        path: PathBuf,
        /// What is missing (a topic or a metadata record).
        what: String,
    },
    /// The configuration (from the log or from `--config`, with `--set` overrides) is refused.
    #[error("configuration ({origin}): {message}")]
    Config {
        /// Where the configuration came from.
        origin: String,
        /// The configuration checker's message.
        message: String,
    },
    /// The robot model (from the log or from `--urdf`) is refused.
    #[error("robot model ({origin}): {message}")]
    Model {
        /// Where the model came from.
        origin: String,
        /// The loader's message.
        message: String,
    },
    /// The log part cannot be replayed from its start (a rotated part whose controller snapshot
    /// cannot be restored).
    #[error("{path}: {message}")]
    Start {
        /// The log file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A logged record does not fit the model (joint count).
    #[error("{path}: {message}")]
    Record {
        /// The log file.
        path: PathBuf,
        /// The record's problem.
        message: String,
    },
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// An option is out of range.
    #[error("{0}")]
    Option(String),
    /// The IPC services could not be opened or written.
    #[error("shared memory: {0}")]
    Ipc(String),
}

impl ReplayError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ReplayError::Io {
            path: path.into(),
            source,
        }
    }
}
