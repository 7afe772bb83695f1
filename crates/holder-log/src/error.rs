//! The errors of the log writer and reader.

use std::path::PathBuf;

/// What went wrong while writing or reading a log.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// A file or folder could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file is empty.
    #[error("{0}: empty file, not an MCAP log")]
    Empty(PathBuf),
    /// The file does not start with the MCAP magic bytes.
    #[error("{0}: not an MCAP file (bad magic bytes)")]
    NotMcap(PathBuf),
    /// The mcap library refused a write or a record.
    #[error("MCAP: {}", describe(.0))]
    Mcap(#[from] mcap::McapError),
    /// A message could not be encoded as CDR.
    #[error("CDR encoding failed: {0}")]
    Encode(String),
    /// A message could not be decoded from CDR.
    #[error("CDR decoding failed: {0}")]
    Decode(String),
    /// A message is on a topic this crate does not know.
    #[error("unknown topic {0}")]
    UnknownTopic(String),
    /// A topic's schema is not the one this crate writes.
    #[error("topic {topic}: expected schema {expected}, found {found} (or a different definition)")]
    SchemaMismatch {
        /// The topic.
        topic: String,
        /// The schema this crate writes.
        expected: String,
        /// What the file has.
        found: String,
    },
    /// The configuration is not usable.
    #[error("bad logger configuration: {0}")]
    Config(String),
    /// The logging thread stopped with a failure.
    #[error("logging failed: {0}")]
    Failed(String),
}

/// The mcap error's text, with the operating system's reason for an I/O error.
fn describe(error: &mcap::McapError) -> String {
    match error {
        mcap::McapError::Io(source) => format!("{error}: {source}"),
        other => other.to_string(),
    }
}
