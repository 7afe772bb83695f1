//! Errors of the simulator library, as typed values.

use thiserror::Error;

/// What can go wrong while building or running a simulation.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    /// The robot model cannot be simulated (a massless link, a refused joint).
    #[error("model: {0}")]
    Model(String),
    /// A configuration value is out of range or inconsistent.
    #[error("configuration: {0}")]
    Config(String),
    /// A configuration or scenario file could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A configuration or scenario file is not valid TOML for its schema.
    #[error("invalid file {path}")]
    Toml {
        /// The file.
        path: String,
        /// The parser's message, with line and column.
        source: toml::de::Error,
    },
    /// The start pose could not be found from the model.
    #[error("start pose: {0}")]
    StartPose(String),
}
