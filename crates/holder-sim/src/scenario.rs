//! Scenarios: what the surgeon does and for how long, from the TOML files in
//! `config/scenarios/` (the format is documented in `config/scenarios/README.md`).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::SimError;
use crate::hand::HandAction;
use crate::patient::TrocarConfig;

/// One scenario file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (the file stem by convention).
    pub name: String,
    /// What it exercises, in a sentence.
    #[serde(default)]
    pub description: String,
    /// Length of the run, s.
    pub duration: f64,
    /// Insertion depth of the scope tip past the trocar at the start, m.
    #[serde(default = "default_depth")]
    pub insertion_depth: f64,
    /// The trocar and body wall (defaults: nominal wall, trocar below the arm).
    #[serde(default)]
    pub trocar: TrocarConfig,
    /// The hand's actions, played together.
    #[serde(default)]
    pub hand: Vec<HandAction>,
}

fn default_depth() -> f64 {
    0.08
}

impl Scenario {
    /// Parses a scenario's text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SimError> {
        let s: Self = toml::from_str(text).map_err(|source| SimError::Toml {
            path: origin.to_string(),
            source,
        })?;
        if !(s.duration.is_finite() && s.duration > 0.0) {
            return Err(SimError::Config(format!(
                "{origin}: duration must be positive"
            )));
        }
        if !(s.insertion_depth.is_finite() && s.insertion_depth > 0.0) {
            return Err(SimError::Config(format!(
                "{origin}: insertion_depth must be positive"
            )));
        }
        Ok(s)
    }

    /// Reads a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Finds a scenario by file path, or by name in `dir` (`NAME.toml`).
    pub fn resolve(name_or_file: &str, dir: &Path) -> Result<Self, SimError> {
        let direct = PathBuf::from(name_or_file);
        if direct.is_file() {
            return Self::from_file(&direct);
        }
        Self::from_file(&dir.join(format!("{name_or_file}.toml")))
    }

    /// Nobody touches the holder, with the default trocar.
    pub fn hands_off(duration: f64) -> Self {
        Self {
            name: "hands-off".into(),
            description: "Nobody touches the holder.".into(),
            duration,
            insertion_depth: default_depth(),
            trocar: TrocarConfig::default(),
            hand: Vec::new(),
        }
    }
}
