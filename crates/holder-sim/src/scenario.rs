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
    /// The shaft's tilt from the vertical at the start, deg: a turn about world x through the
    /// trocar that brings the tool origin toward the robot (0: the scope straight down).
    #[serde(default)]
    pub start_tilt_deg: f64,
    /// The trocar and body wall (defaults: nominal wall, trocar below the arm).
    #[serde(default)]
    pub trocar: TrocarConfig,
    /// The hand's actions, played together.
    #[serde(default)]
    pub hand: Vec<HandAction>,
    /// The operator's requests to the controller, at simulated times (default: tare at 0.1 s,
    /// register at the insertion depth at 0.2 s, enable co-working at 0.3 s). Sent before the
    /// joint state of the tick they fall on, so a lockstep run repeats them exactly.
    #[serde(default = "default_operator")]
    pub operator: Vec<OperatorStep>,
    /// Whether the surgeon holds the enabling pedal for the whole run (a heartbeat every 10
    /// ticks on the deadman service).
    #[serde(default = "default_deadman")]
    pub deadman: bool,
}

/// One operator request at a simulated time.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OperatorStep {
    /// Simulated time, s.
    pub at: f64,
    /// One of: translate, register, register-pivot, enable, disable, hold, tare, identify-tool,
    /// reset, estop.
    pub action: String,
    /// The request's arguments (register: depth in m, 0 = the scenario's insertion depth).
    #[serde(default)]
    pub arg: [f64; 4],
}

impl OperatorStep {
    /// The IPC action code of `action`, if it names one.
    pub fn action_code(&self) -> Option<holder_msgs::OperatorAction> {
        use holder_msgs::OperatorAction as A;
        // The operator's words (holder-msgs' own); the status, the pedal and a shutdown are no
        // step of a scenario's script.
        match self.action.parse::<A>() {
            Ok(A::Status | A::Deadman | A::Shutdown) | Err(_) => None,
            Ok(a) => Some(a),
        }
    }
}

fn default_operator() -> Vec<OperatorStep> {
    let step = |at: f64, action: &str| OperatorStep {
        at,
        action: action.into(),
        arg: [0.0; 4],
    };
    vec![
        step(0.1, "tare"),
        step(0.2, "register"),
        step(0.3, "enable"),
    ]
}

fn default_deadman() -> bool {
    true
}

fn default_depth() -> f64 {
    0.08
}

impl Scenario {
    /// Parses a scenario's text; `origin` names it in errors. A recorded hand's CSV is read
    /// relative to the working directory.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SimError> {
        Self::from_toml_in(text, origin, Path::new("."))
    }

    /// Parses a scenario's text, reading a recorded hand's CSV relative to `dir`.
    pub fn from_toml_in(text: &str, origin: &str, dir: &Path) -> Result<Self, SimError> {
        let mut s: Self = toml::from_str(text).map_err(|source| SimError::Toml {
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
        if !(s.start_tilt_deg.is_finite() && s.start_tilt_deg.abs() <= 45.0) {
            return Err(SimError::Config(format!(
                "{origin}: start_tilt_deg {} must be within 45 degrees of the vertical",
                s.start_tilt_deg
            )));
        }
        s.trocar
            .validate()
            .map_err(|e| SimError::Config(format!("{origin}: {e}")))?;
        for (i, step) in s.operator.iter().enumerate() {
            if step.action_code().is_none() {
                return Err(SimError::Config(format!(
                    "{origin}: operator[{i}].action \"{}\" is not an operator action",
                    step.action
                )));
            }
            if !(step.at.is_finite() && step.at >= 0.0) || step.arg.iter().any(|a| !a.is_finite()) {
                return Err(SimError::Config(format!(
                    "{origin}: operator[{i}]: at and arg must be finite, at >= 0"
                )));
            }
        }
        for action in &mut s.hand {
            action.load_files(dir)?;
        }
        Ok(s)
    }

    /// Reads a scenario file; a recorded hand's CSV is read relative to the file's folder.
    pub fn from_file(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::from_toml_in(&text, &path.display().to_string(), dir)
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
            start_tilt_deg: 0.0,
            trocar: TrocarConfig::default(),
            hand: Vec::new(),
            operator: default_operator(),
            deadman: true,
        }
    }
}
