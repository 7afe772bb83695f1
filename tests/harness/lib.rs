//! Shared harness for the workspace's integration tests and benchmarks: locating the models and
//! the workspace root.

use std::path::PathBuf;

/// The workspace root directory.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Path of a file under `models/`.
pub fn model_path(name: &str) -> PathBuf {
    workspace_root().join("models").join(name)
}
