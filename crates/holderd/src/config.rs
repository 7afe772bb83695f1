//! The daemon's TOML configuration.
//!
//! Every field has a default, so an empty file (or none) runs the shipped RA605-710 model with
//! the command-level design. Unknown fields are refused (a typo must not silently fall back to a
//! default), and every value is range-checked at start: a bad configuration stops the daemon
//! with an error that names the field and its line, never a half-configured start.
//!
//! Units are SI except where a field's name says otherwise (`_deg`, `_ms`, `_hz`).

use std::path::{Path, PathBuf};

use rcm_core::laws::{IkParams, Limits, Params, ServoGains};
use rcm_core::mass_damper::{Admittance, Deadband, MassDamper};
use serde::{Deserialize, Serialize};

use crate::controller::{Level, Settings};
use crate::still::StillSettings;

/// A configuration error: what is wrong, where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown field or a wrong type.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// A value out of its range.
    #[error("{path}:{line}: `{field}` {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the field (0 when it took its default).
        line: usize,
        /// Dotted field name, e.g. `limits.depth_min`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// The longest robot watchdog a deployment allows, ms (`procedure.joint_state_timeout_ms`;
/// 50 by default).
pub const MAX_JOINT_STATE_TIMEOUT_MS: f64 = 100.0;
/// The longest enabling-signal watchdog a deployment allows, ms (200 by default).
pub const MAX_DEADMAN_TIMEOUT_MS: f64 = 500.0;
/// The longest sensor watchdog a deployment allows, s (10 cycles at 1 kHz by default).
pub const MAX_WRENCH_TIMEOUT_S: f64 = 0.1;

/// The robot model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// URDF file (relative paths are relative to the configuration file).
    pub urdf: PathBuf,
    /// Base link of the chain.
    pub base_link: String,
    /// Tool frame: origin on the shaft, z into the patient.
    pub tool_frame: String,
    /// View angle of the scope, degrees (0 or 30 typically); absent = the URDF's.
    pub view_angle_deg: Option<f64>,
    /// Nominal robot cycle rate, Hz.
    pub rate_hz: f64,
    /// Link-side resolution of the robot's coarsest joint, rad (m) per encoder count: the
    /// still test's unit (see `procedure.still_band_counts`).
    pub encoder_resolution_rad: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            urdf: PathBuf::from("models/ra605_710.urdf"),
            base_link: "base_link".into(),
            tool_frame: "tool".into(),
            view_angle_deg: None,
            rate_hz: 1000.0,
            encoder_resolution_rad: crate::still::RA605_ENCODER_RESOLUTION,
        }
    }
}

/// The dotted key (`section.key`) written on line `line` (1-based) of a TOML text, when that
/// line is a `key = value` line: its section is the last `[table]` header above it.
fn key_at(text: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?.trim();
    let (key, _) = here.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('[') || key.starts_with('#') {
        return None;
    }
    let section = lines[..line - 1]
        .iter()
        .rev()
        .map(|l| l.trim())
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim());
    Some(match section {
        Some(t) if !t.is_empty() => format!("{t}.{key}"),
        _ => key.to_string(),
    })
}

/// How a joint state finds its wrench sample (`procedure.pairing`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pairing {
    /// The newest sample whose sequence is at most the joint state's tick (real time).
    Latest,
    /// The sample whose sequence reaches the tick, waited for up to `pairing_wait_ms`
    /// (simulation only).
    Lockstep,
}

/// How the loop waits for the robot's joint state (`realtime.wake`; `holder bench loop
/// --wake`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Wake {
    /// Block on iceoryx2 events.
    Wait,
    /// Busy-poll.
    Spin,
}

/// The log's chunk compression (`log.compression`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogCompression {
    /// zstd (the default).
    Zstd,
    /// LZ4, faster and larger.
    Lz4,
    /// Uncompressed chunks.
    None,
}

impl From<LogCompression> for holder_log::Compression {
    fn from(c: LogCompression) -> Self {
        match c {
            LogCompression::Zstd => holder_log::Compression::Zstd,
            LogCompression::Lz4 => holder_log::Compression::Lz4,
            LogCompression::None => holder_log::Compression::None,
        }
    }
}

/// The word each closed set's value is written as in the configuration.
macro_rules! words {
    ($($ty:ty { $($variant:ident => $word:literal),+ $(,)? })+) => {$(
        impl $ty {
            /// Its word in the configuration.
            pub fn word(self) -> &'static str {
                match self { $(Self::$variant => $word),+ }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.word())
            }
        }
    )+};
}

words! {
    Pairing { Latest => "latest", Lockstep => "lockstep" }
    Wake { Wait => "wait", Spin => "spin" }
    LogCompression { Zstd => "zstd", Lz4 => "lz4", None => "none" }
}

/// The design that holds the RCM and its gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// "command" (eq. 21, position commands) or "servo" (eq. 22, torque commands).
    pub level: Level,
    /// Closed-loop IK: fraction of the residual corrected per step.
    pub ik_gain: f64,
    /// Closed-loop IK: pseudoinverse damping.
    pub ik_damping: f64,
    /// Servo level: the RCM hold's stiffness at the port, N/m (the law maps it through the
    /// constraint-space inertia at the port).
    pub rcm_stiffness: f64,
    /// Servo level: the RCM hold's damping ratio.
    pub rcm_damping_ratio: f64,
    /// Servo level: orientation stiffness, 1/s^2.
    pub kp_rot: f64,
    /// Servo level: orientation damping, 1/s.
    pub kd_rot: f64,
    /// Servo level: insertion stiffness, 1/s^2.
    pub kp_depth: f64,
    /// Servo level: insertion damping, 1/s.
    pub kd_depth: f64,
    /// Servo level: use the drift term Jdot q_dot.
    pub drift_correction: bool,
    /// Servo level: task-priority form.
    pub task_priority: bool,
    /// Servo level: fraction of the measured external wrench cancelled, [0, 1].
    pub external_feedforward: f64,
    /// Servo level: null-space joint damping (redundant arms), 1/s.
    pub null_damping: f64,
    /// Servo level: largest joint acceleration, rad/s^2.
    pub max_joint_accel: f64,
    /// Servo level: time over which the external-wrench feed-forward ramps in after enabling, s.
    pub feedforward_ramp_s: f64,
    /// Servo level: time constant of the joint-space disturbance observer, s (0 = off).
    pub disturbance_filter_s: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        let g = ServoGains::default();
        let ik = IkParams::default();
        Self {
            level: Level::Command,
            ik_gain: ik.gain,
            ik_damping: ik.damping,
            rcm_stiffness: g.rcm_stiffness,
            rcm_damping_ratio: g.rcm_damping_ratio,
            kp_rot: g.kp_rot,
            kd_rot: g.kd_rot,
            kp_depth: g.kp_depth,
            kd_depth: g.kd_depth,
            drift_correction: g.drift_correction,
            task_priority: g.task_priority,
            external_feedforward: g.external_feedforward,
            null_damping: g.null_damping,
            max_joint_accel: g.max_joint_accel,
            feedforward_ramp_s: g.feedforward_ramp,
            disturbance_filter_s: g.disturbance_filter,
        }
    }
}

/// The small-mass model (eq. 16-20) and its deadbands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdmittanceConfig {
    /// Virtual mass M, kg (0 = pure damper).
    pub mass: f64,
    /// Virtual damping B, N s/m.
    pub damping: f64,
    /// Speed clamp of the translational mass-damper, m/s.
    pub max_speed: f64,
    /// Rotational virtual inertia, kg m^2.
    pub rot_mass: f64,
    /// Rotational damping, N m s/rad.
    pub rot_damping: f64,
    /// Rotational rate clamp, rad/s.
    pub max_rate: f64,
    /// Force deadband, N.
    pub force_deadband: f64,
    /// Force ramp beyond the deadband, N.
    pub force_ramp: f64,
    /// Moment deadband, N m.
    pub moment_deadband: f64,
    /// Moment ramp beyond the deadband, N m.
    pub moment_ramp: f64,
    /// Weak spring to the hold pose, N/m.
    pub hold_stiffness: f64,
    /// Weak rotational spring to the hold pose, N m/rad.
    pub hold_stiffness_rot: f64,
}

impl Default for AdmittanceConfig {
    fn default() -> Self {
        let a = Admittance::default_holder();
        Self {
            mass: a.translation.mass(),
            damping: a.translation.damping(),
            max_speed: a.translation.max_speed(),
            rot_mass: a.rotation.mass(),
            rot_damping: a.rotation.damping(),
            max_rate: a.rotation.max_speed(),
            force_deadband: a.force_deadband.threshold(),
            force_ramp: a.force_deadband.ramp(),
            moment_deadband: a.moment_deadband.threshold(),
            moment_ramp: a.moment_deadband.ramp(),
            hold_stiffness: a.hold_stiffness,
            hold_stiffness_rot: a.hold_stiffness_rot,
        }
    }
}

/// Cartesian, joint, patient-side limits and the guards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsConfig {
    /// Speed limit at the tool origin, m/s.
    pub tool_speed: f64,
    /// Speed limit at the scope tip, m/s.
    pub tip_speed: f64,
    /// Speed limit at the grasp point, m/s.
    pub grasp_speed: f64,
    /// The grasp point in the tool frame, m.
    pub grasp_point: [f64; 3],
    /// The lowest the surgeon's hand can be on the shaft, above the trocar, m (the port-force
    /// estimate's hand range starts here).
    pub hand_min_height: f64,
    /// Minimum insertion depth, m.
    pub depth_min: f64,
    /// Maximum insertion depth, m.
    pub depth_max: f64,
    /// Pivot cone half-angle about the registered axis, degrees.
    pub pivot_cone_deg: f64,
    /// Fraction of each joint's URDF speed limit a command may use.
    pub joint_speed_scale: f64,
    /// Largest |q_cmd - q_meas|, rad.
    pub max_deviation: f64,
    /// Margin kept from joint position limits, rad: every law slows a joint to a stop before it
    /// (at most 5/s times the room left); a joint found inside it is a fault.
    pub joint_margin: f64,
    /// Condition-number guard of the Jacobians no damping stands in for (the servo level's RCM
    /// constraint, the translation law's); above it the step refuses and the arm holds.
    pub cond_max: f64,
    /// Condition number of an RCM law's (length-scaled) task Jacobian from which its inverse is
    /// damped and motion toward the singularity slows.
    pub cond_slow: f64,
    /// Condition number such motion approaches ever more slowly and stops short of.
    pub cond_stop: f64,
    /// RCM error guard, m.
    pub rcm_error_max: f64,
    /// Trocar force guard, N.
    pub trocar_force_max: f64,
    /// Cycles the trocar force must stay above its limit before the guard trips.
    pub trocar_force_cycles: u32,
    /// Enabling refused above this external force, N.
    pub enable_force_max: f64,
    /// Enabling refused above this external moment, N m.
    pub enable_moment_max: f64,
    /// A joint step beyond this multiple of q_dot_max dt is a jump.
    pub jump_factor: f64,
}

impl Default for LimitsConfig {
    fn default() -> Self {
        let l = Limits::default();
        let s = Settings::default();
        Self {
            tool_speed: l.tool_speed,
            tip_speed: l.tip_speed,
            grasp_speed: l.grasp_speed,
            grasp_point: l.grasp_point.into(),
            hand_min_height: l.hand_min_height,
            depth_min: l.depth_min,
            depth_max: l.depth_max,
            pivot_cone_deg: 60.0,
            joint_speed_scale: l.joint_speed_scale,
            max_deviation: l.max_deviation,
            joint_margin: l.joint_margin,
            cond_max: l.cond_max,
            cond_slow: l.cond_slow,
            cond_stop: l.cond_stop,
            rcm_error_max: s.rcm_error_max,
            trocar_force_max: s.trocar_force_max,
            trocar_force_cycles: s.trocar_force_cycles,
            enable_force_max: s.enable_force_max,
            enable_moment_max: s.enable_moment_max,
            jump_factor: s.jump_factor,
        }
    }
}

/// Trocar force relief: the registered RCM yields to the body wall (off by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReliefConfig {
    /// Rate toward the wall's rest point, 1/s (0 = off).
    pub rate: f64,
    /// Largest speed of the RCM, m/s.
    pub speed: f64,
    /// Largest distance from the registered point, m.
    pub max_offset: f64,
    /// Estimated lateral stiffness of the body wall, N/m.
    pub wall_stiffness: f64,
    /// Time constant of the filter on the wall force relief acts on, s.
    pub filter_s: f64,
    /// Filtered wall force below which relief does not act, N.
    pub deadband: f64,
}

impl Default for ReliefConfig {
    fn default() -> Self {
        let r = rcm_core::laws::Relief::default();
        Self {
            rate: r.rate,
            speed: r.speed,
            max_offset: r.max_offset,
            wall_stiffness: r.wall_stiffness,
            filter_s: r.filter,
            deadband: r.deadband,
        }
    }
}

/// Watchdogs and the procedure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcedureConfig {
    /// Sensor watchdog: cycles without a new wrench sample.
    pub wrench_timeout_cycles: u32,
    /// A sample whose force differs from the last accepted one by more than this is a spike, N.
    pub wrench_spike_force: f64,
    /// The same for the moment, N m.
    pub wrench_spike_moment: f64,
    /// Consecutive spike samples replaced by the last accepted one before a change counts as a
    /// real load.
    pub wrench_spike_cycles: u32,
    /// Enabling signal watchdog, ms.
    pub deadman_timeout_ms: f64,
    /// Co-working without a deadman heartbeat (simulation only).
    pub deadman_latched: bool,
    /// Robot watchdog: no joint state for this long is a fault, ms.
    pub joint_state_timeout_ms: f64,
    /// Default registration depth (tip past the trocar), m.
    pub registration_depth: f64,
    /// Pivot calibration: smallest pivot spread accepted, degrees.
    pub pivot_min_spread_deg: f64,
    /// The band of encoder counts (of `robot.encoder_resolution_rad`) a still joint stays
    /// within: the still threshold is `still_band_counts * encoder_resolution_rad /
    /// max(still_filter_s, 1 / rate_hz)` (see holderd's `still` module).
    pub still_band_counts: f64,
    /// A still threshold given outright instead, rad/s (logs written before the threshold was
    /// derived carry theirs, 0.01, and replay with it).
    pub still_speed: Option<f64>,
    /// Time constant of the low-pass filter on the robot's joint speeds for the still test, s.
    pub still_filter_s: f64,
    /// Consecutive still cycles a tare averages (at least 100).
    pub tare_samples: u32,
    /// Largest standard deviation of a force component over the tare's samples, N.
    pub tare_spread_force: f64,
    /// Largest standard deviation of a moment component over the tare's samples, N m.
    pub tare_spread_moment: f64,
    /// How a joint state finds its wrench sample: "latest" (realtime) or "lockstep" (wait, up to
    /// `pairing_wait_ms`, for the sample whose sequence reaches the joint state's tick).
    pub pairing: Pairing,
    /// Bound on the lockstep wait, ms.
    pub pairing_wait_ms: f64,
    /// The robot and the sensor are simulated (`holder up`, tests): lockstep pairing, a latched
    /// deadman and watchdogs beyond the deployment bounds ([`Loaded::check_deployment`]) are
    /// allowed only then.
    pub simulation: bool,
}

impl Default for ProcedureConfig {
    fn default() -> Self {
        let s = Settings::default();
        Self {
            wrench_timeout_cycles: s.wrench_timeout_cycles,
            wrench_spike_force: s.wrench_spike_force,
            wrench_spike_moment: s.wrench_spike_moment,
            wrench_spike_cycles: s.wrench_spike_cycles,
            deadman_timeout_ms: 200.0,
            deadman_latched: false,
            joint_state_timeout_ms: 50.0,
            registration_depth: s.registration_depth,
            pivot_min_spread_deg: 2.0,
            still_band_counts: crate::still::STILL_BAND_COUNTS,
            still_speed: None,
            still_filter_s: s.still.filter,
            tare_samples: s.still.samples,
            tare_spread_force: s.still.spread_force,
            tare_spread_moment: s.still.spread_moment,
            pairing: Pairing::Latest,
            pairing_wait_ms: 200.0,
            simulation: false,
        }
    }
}

/// Shared memory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Service name prefix: two systems (or two tests) with different prefixes never collide.
    pub prefix: String,
    /// iceoryx2 root directory for isolation (absent = iceoryx2's default).
    pub root: Option<PathBuf>,
    /// The group whose members may command the arm besides the daemon's user: it owns the root
    /// directory, and every holder process hands its iceoryx2 resources to it (see
    /// `holderd::access`). Needs `root`.
    pub group: Option<String>,
    /// Node names of the peers watched for death.
    pub robot_node: String,
    /// The sensor driver's node name.
    pub sensor_node: String,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            prefix: "holder".into(),
            root: None,
            group: None,
            robot_node: "holder-sim".into(),
            sensor_node: "holder-ft".into(),
        }
    }
}

/// The MCAP log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// Whether to log at all.
    pub enabled: bool,
    /// Folder of the log files.
    pub dir: PathBuf,
    /// File name stem.
    pub name: String,
    /// "zstd", "lz4" or "none".
    pub compression: LogCompression,
    /// Longest time a chunk stays open, ms (at most 1000).
    pub chunk_ms: f64,
    /// Rotate after this many MB (0 = never).
    pub rotate_mb: f64,
    /// Rotate after this many s (0 = never).
    pub rotate_s: f64,
    /// Entries the control thread can hand over before the logger falls behind: one per control
    /// cycle (its records together), one per snapshot.
    pub queue: usize,
    /// Stop writing past this many bytes per file (0 = no limit); a full disk in tests.
    pub file_size_limit: u64,
    /// Free-form notes on the session (procedure, theatre; `holder up` records the simulator's
    /// scenario, plant and seed here), logged as the metadata record `holder.session` of every
    /// file so the log explains itself.
    pub session: std::collections::BTreeMap<String, String>,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            dir: PathBuf::from("logs"),
            name: "holder".into(),
            compression: LogCompression::Zstd,
            chunk_ms: 500.0,
            rotate_mb: 0.0,
            rotate_s: 0.0,
            queue: 4096,
            file_size_limit: 0,
            session: Default::default(),
        }
    }
}

/// Real-time settings, applied when permitted (a warning otherwise).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// "wait" (block on iceoryx2 events) or "spin" (busy-poll).
    pub wake: Wake,
    /// SCHED_FIFO priority 1-99 (0 = normal scheduling).
    pub priority: i32,
    /// CPU to pin the control thread to (absent = no pinning).
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall).
    pub mlockall: bool,
    /// Allow spin with SCHED_FIFO on a core that is not isolated.
    pub allow_spin_fifo: bool,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            wake: Wake::Wait,
            priority: 0,
            cpu: None,
            mlockall: false,
            allow_spin_fifo: false,
        }
    }
}

/// The whole configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The robot model.
    pub robot: RobotConfig,
    /// The RCM design and its gains.
    pub controller: ControllerConfig,
    /// The small-mass model.
    pub admittance: AdmittanceConfig,
    /// Limits and guards.
    pub limits: LimitsConfig,
    /// Trocar force relief.
    pub relief: ReliefConfig,
    /// Watchdogs and the procedure.
    pub procedure: ProcedureConfig,
    /// Shared memory.
    pub ipc: IpcConfig,
    /// The log.
    pub log: LogConfig,
    /// Real-time settings.
    pub realtime: RealtimeConfig,
}

/// A configuration with where it came from (for error lines and relative paths).
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The values.
    pub config: Config,
    /// The file (`"<defaults>"` when none was given).
    pub path: PathBuf,
    /// Its text.
    pub text: String,
}

/// The 1-based line where `table.key` is set in `text`, 0 if it is not set there.
fn line_of(text: &str, field: &str) -> usize {
    let (table, key) = field.rsplit_once('.').unwrap_or(("", field));
    let mut current = String::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if let Some(name) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            current = name.trim().to_string();
            continue;
        }
        if current == table
            && let Some((k, _)) = t.split_once('=')
            && k.trim() == key
        {
            return i + 1;
        }
    }
    0
}

impl Loaded {
    /// Read and check a configuration file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_str(&text, path)
    }

    /// The defaults, as if from an empty file.
    pub fn defaults() -> Self {
        Self {
            config: Config::default(),
            path: PathBuf::from("<defaults>"),
            text: String::new(),
        }
    }

    /// Parse and check `text` (named `path` in errors).
    pub fn from_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(0);
            // The dotted key the error is at, when it is a key's line: serde's message (an
            // unknown variant, a wrong type) names the value but not the field.
            let message = match key_at(text, line) {
                Some(key) => format!("`{key}`: {}", e.message()),
                None => e.message().to_string(),
            };
            ConfigError::Parse {
                path: path.to_path_buf(),
                line,
                message,
            }
        })?;
        let loaded = Self {
            config,
            path: path.to_path_buf(),
            text: text.to_string(),
        };
        loaded.check()?;
        Ok(loaded)
    }

    fn invalid(&self, field: &str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.clone(),
            line: line_of(&self.text, field),
            field: field.into(),
            message: message.into(),
        }
    }

    /// What a deployment (not a simulation, `procedure.simulation`) must keep: pairing by the
    /// latest sample, an enabling signal, and watchdogs within [`MAX_JOINT_STATE_TIMEOUT_MS`],
    /// [`MAX_DEADMAN_TIMEOUT_MS`] and [`MAX_WRENCH_TIMEOUT_S`]. The daemon checks it at start;
    /// replay does not (a simulated session's log replays as it ran).
    pub fn check_deployment(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        let p = &c.procedure;
        if p.simulation {
            return Ok(());
        }
        let only = "for simulation only (procedure.simulation = true)";
        if p.pairing == Pairing::Lockstep {
            return Err(self.invalid(
                "procedure.pairing",
                format!("lockstep waits for the sensor's sample of each tick: {only}"),
            ));
        }
        if p.deadman_latched {
            return Err(self.invalid(
                "procedure.deadman_latched",
                format!("co-working without an enabling signal: {only}"),
            ));
        }
        let bound = |field: &str, value: f64, max: f64, unit: &str, what: &str| {
            if value > max {
                Err(self.invalid(
                    field,
                    format!("{value} {unit} is above the {max} {unit} a deployment allows: {what}"),
                ))
            } else {
                Ok(())
            }
        };
        bound(
            "procedure.joint_state_timeout_ms",
            p.joint_state_timeout_ms,
            MAX_JOINT_STATE_TIMEOUT_MS,
            "ms",
            "a silent robot must fault the holder that soon",
        )?;
        bound(
            "procedure.deadman_timeout_ms",
            p.deadman_timeout_ms,
            MAX_DEADMAN_TIMEOUT_MS,
            "ms",
            "a released pedal must stop co-working that soon",
        )?;
        bound(
            "procedure.wrench_timeout_cycles",
            f64::from(p.wrench_timeout_cycles) / c.robot.rate_hz,
            MAX_WRENCH_TIMEOUT_S,
            "s",
            "a silent sensor must fault the holder that soon (cycles / robot.rate_hz)",
        )
    }

    /// Every value in its range, section by section in the file's order: the first that is not
    /// is the error.
    fn check(&self) -> Result<(), ConfigError> {
        self.check_robot_and_controller()?;
        self.check_admittance()?;
        self.check_limits()?;
        self.check_relief_and_procedure()?;
        self.check_ipc_log_and_realtime()
    }

    /// `x` must be a finite number above zero.
    fn positive(&self, field: &str, x: f64) -> Result<(), ConfigError> {
        if x.is_finite() && x > 0.0 {
            Ok(())
        } else {
            Err(self.invalid(field, format!("must be a positive number, is {x}")))
        }
    }

    /// `x` must be a finite number, zero or above.
    fn non_negative(&self, field: &str, x: f64) -> Result<(), ConfigError> {
        if x.is_finite() && x >= 0.0 {
            Ok(())
        } else {
            Err(self.invalid(field, format!("must be zero or positive, is {x}")))
        }
    }

    /// `[robot]` and `[controller]`.
    fn check_robot_and_controller(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        self.positive("robot.rate_hz", c.robot.rate_hz)?;
        self.positive(
            "robot.encoder_resolution_rad",
            c.robot.encoder_resolution_rad,
        )?;
        if let Some(a) = c.robot.view_angle_deg
            && !(a.is_finite() && a.abs() <= 90.0)
        {
            return Err(self.invalid("robot.view_angle_deg", "must be between -90 and 90"));
        }
        if !(c.controller.ik_gain > 0.0 && c.controller.ik_gain <= 1.0) {
            return Err(self.invalid("controller.ik_gain", "must be in (0, 1]"));
        }
        self.non_negative("controller.ik_damping", c.controller.ik_damping)?;
        for (f, v) in [
            (
                "controller.rcm_damping_ratio",
                c.controller.rcm_damping_ratio,
            ),
            ("controller.kp_rot", c.controller.kp_rot),
            ("controller.kd_rot", c.controller.kd_rot),
            ("controller.kp_depth", c.controller.kp_depth),
            ("controller.kd_depth", c.controller.kd_depth),
            ("controller.null_damping", c.controller.null_damping),
        ] {
            self.non_negative(f, v)?;
        }
        if !(0.0..=1.0).contains(&c.controller.external_feedforward) {
            return Err(self.invalid("controller.external_feedforward", "must be in [0, 1]"));
        }
        self.positive("controller.max_joint_accel", c.controller.max_joint_accel)?;
        Ok(())
    }

    /// `[admittance]`.
    fn check_admittance(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        let a = &c.admittance;
        self.non_negative("admittance.mass", a.mass)?;
        self.positive("admittance.damping", a.damping)?;
        self.positive("admittance.max_speed", a.max_speed)?;
        self.non_negative("admittance.rot_mass", a.rot_mass)?;
        self.positive("admittance.rot_damping", a.rot_damping)?;
        self.positive("admittance.max_rate", a.max_rate)?;
        for (f, v) in [
            ("admittance.force_deadband", a.force_deadband),
            ("admittance.force_ramp", a.force_ramp),
            ("admittance.moment_deadband", a.moment_deadband),
            ("admittance.moment_ramp", a.moment_ramp),
            ("admittance.hold_stiffness", a.hold_stiffness),
            ("admittance.hold_stiffness_rot", a.hold_stiffness_rot),
        ] {
            self.non_negative(f, v)?;
        }
        Ok(())
    }

    /// `[limits]`, with the servo level's ramp, observer and RCM stiffness.
    fn check_limits(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        let l = &c.limits;
        self.positive("limits.tool_speed", l.tool_speed)?;
        self.positive("limits.tip_speed", l.tip_speed)?;
        self.positive("limits.grasp_speed", l.grasp_speed)?;
        self.positive("limits.hand_min_height", l.hand_min_height)?;
        self.non_negative(
            "controller.feedforward_ramp_s",
            c.controller.feedforward_ramp_s,
        )?;
        self.non_negative(
            "controller.disturbance_filter_s",
            c.controller.disturbance_filter_s,
        )?;
        self.positive("controller.rcm_stiffness", c.controller.rcm_stiffness)?;
        if l.grasp_point.iter().any(|x| !x.is_finite()) {
            return Err(self.invalid("limits.grasp_point", "must be three finite numbers (m)"));
        }
        self.positive("limits.depth_min", l.depth_min)?;
        if !(l.depth_max.is_finite() && l.depth_max > l.depth_min) {
            return Err(self.invalid(
                "limits.depth_max",
                format!("must be larger than depth_min ({})", l.depth_min),
            ));
        }
        if !(l.pivot_cone_deg > 0.0 && l.pivot_cone_deg < 90.0) {
            return Err(self.invalid("limits.pivot_cone_deg", "must be in (0, 90)"));
        }
        if !(l.joint_speed_scale > 0.0 && l.joint_speed_scale <= 1.0) {
            return Err(self.invalid("limits.joint_speed_scale", "must be in (0, 1]"));
        }
        self.positive("limits.max_deviation", l.max_deviation)?;
        self.non_negative("limits.joint_margin", l.joint_margin)?;
        self.positive("limits.cond_max", l.cond_max)?;
        if !(l.cond_slow >= 1.0 && l.cond_slow < l.cond_stop && l.cond_stop.is_finite()) {
            return Err(self.invalid(
                "limits.cond_slow",
                "must be at least 1 and below limits.cond_stop (finite)",
            ));
        }
        self.positive("limits.rcm_error_max", l.rcm_error_max)?;
        self.positive("limits.trocar_force_max", l.trocar_force_max)?;
        self.positive("limits.enable_force_max", l.enable_force_max)?;
        self.positive("limits.enable_moment_max", l.enable_moment_max)?;
        if !(l.jump_factor.is_finite() && l.jump_factor >= 1.0) {
            return Err(self.invalid("limits.jump_factor", "must be at least 1"));
        }
        Ok(())
    }

    /// `[relief]` and `[procedure]`.
    fn check_relief_and_procedure(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        self.non_negative("relief.rate", c.relief.rate)?;
        self.positive("relief.speed", c.relief.speed)?;
        self.positive("relief.max_offset", c.relief.max_offset)?;
        self.positive("relief.wall_stiffness", c.relief.wall_stiffness)?;
        self.positive("relief.filter_s", c.relief.filter_s)?;
        self.non_negative("relief.deadband", c.relief.deadband)?;
        let p = &c.procedure;
        if p.wrench_timeout_cycles == 0 {
            return Err(self.invalid("procedure.wrench_timeout_cycles", "must be at least 1"));
        }
        self.positive("procedure.wrench_spike_force", p.wrench_spike_force)?;
        self.positive("procedure.wrench_spike_moment", p.wrench_spike_moment)?;
        self.positive("procedure.deadman_timeout_ms", p.deadman_timeout_ms)?;
        self.positive("procedure.joint_state_timeout_ms", p.joint_state_timeout_ms)?;
        self.positive("procedure.registration_depth", p.registration_depth)?;
        self.positive("procedure.pivot_min_spread_deg", p.pivot_min_spread_deg)?;
        self.positive("procedure.still_band_counts", p.still_band_counts)?;
        if let Some(v) = p.still_speed {
            self.positive("procedure.still_speed", v)?;
        }
        self.positive("procedure.still_filter_s", p.still_filter_s)?;
        if p.tare_samples < 100 {
            return Err(self.invalid("procedure.tare_samples", "must be at least 100"));
        }
        self.positive("procedure.tare_spread_force", p.tare_spread_force)?;
        self.positive("procedure.tare_spread_moment", p.tare_spread_moment)?;
        self.positive("procedure.pairing_wait_ms", p.pairing_wait_ms)?;
        Ok(())
    }

    /// `[ipc]`, `[log]` and `[realtime]`.
    fn check_ipc_log_and_realtime(&self) -> Result<(), ConfigError> {
        let c = &self.config;
        if holder_msgs::ServiceNames::new(&c.ipc.prefix).is_err() {
            return Err(self.invalid(
                "ipc.prefix",
                format!("\"{}\" is not a valid service prefix", c.ipc.prefix),
            ));
        }
        if c.ipc.group.is_some() && c.ipc.root.is_none() {
            return Err(self.invalid(
                "ipc.group",
                "needs ipc.root: only an isolated iceoryx2 instance can be shared with a group",
            ));
        }
        let g = &c.log;
        if !(g.chunk_ms > 0.0 && g.chunk_ms <= 1000.0) {
            return Err(self.invalid(
                "log.chunk_ms",
                "must be in (0, 1000]: a crash may lose at most about a second",
            ));
        }
        self.non_negative("log.rotate_mb", g.rotate_mb)?;
        self.non_negative("log.rotate_s", g.rotate_s)?;
        if g.queue < 1024 {
            return Err(self.invalid("log.queue", "must be at least 1024 entries"));
        }
        let r = &c.realtime;
        if !(0..=99).contains(&r.priority) {
            return Err(self.invalid(
                "realtime.priority",
                "must be 0 (normal) or a SCHED_FIFO priority 1-99",
            ));
        }
        if r.wake == Wake::Spin && r.priority > 0 && !r.allow_spin_fifo {
            return Err(self.invalid(
                "realtime.wake",
                "spin under SCHED_FIFO starves the kernel's network softirq thread on a shared core (the sensor's UDP) and trips real-time throttling; use \"wait\", or pin to an isolated core and set allow_spin_fifo = true",
            ));
        }
        Ok(())
    }

    /// The URDF path, resolved against the configuration file's folder.
    pub fn urdf_path(&self) -> PathBuf {
        self.resolve(&self.config.robot.urdf)
    }

    /// A path from the file, resolved against its folder (relative to the working directory for
    /// the defaults).
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() || self.text.is_empty() {
            return p.to_path_buf();
        }
        self.path
            .parent()
            .map_or_else(|| p.to_path_buf(), |d| d.join(p))
    }

    /// The effective configuration as TOML (logged as metadata).
    pub fn effective_toml(&self) -> String {
        toml::to_string(&self.config).unwrap_or_default()
    }

    /// rcm-core's law parameters and the controller settings for a loaded model.
    pub fn params<const N: usize>(
        &self,
        chain: rcm_core::Chain<N>,
        tool: rcm_core::ToolFrames,
    ) -> Result<(Params<N>, Settings), ConfigError> {
        let c = &self.config;
        let a = &c.admittance;
        let md = |f: &str, r: Result<MassDamper, rcm_core::CoreError>| {
            r.map_err(|e| self.invalid(f, e.to_string()))
        };
        let db = |f: &str, r: Result<Deadband, rcm_core::CoreError>| {
            r.map_err(|e| self.invalid(f, e.to_string()))
        };
        let admittance = Admittance::new(
            md(
                "admittance.mass",
                MassDamper::new(a.mass, a.damping, a.max_speed),
            )?,
            md(
                "admittance.rot_mass",
                MassDamper::new(a.rot_mass, a.rot_damping, a.max_rate),
            )?,
            db(
                "admittance.force_deadband",
                Deadband::new(a.force_deadband, a.force_ramp),
            )?,
            db(
                "admittance.moment_deadband",
                Deadband::new(a.moment_deadband, a.moment_ramp),
            )?,
            a.hold_stiffness,
            a.hold_stiffness_rot,
        )
        .map_err(|e| self.invalid("admittance.hold_stiffness", e.to_string()))?;
        let l = &c.limits;
        let mut params = Params::new(chain, tool, admittance);
        params.limits = Limits {
            tool_speed: l.tool_speed,
            tip_speed: l.tip_speed,
            grasp_speed: l.grasp_speed,
            grasp_point: l.grasp_point.into(),
            hand_min_height: l.hand_min_height,
            depth_min: l.depth_min,
            depth_max: l.depth_max,
            pivot_cone: l.pivot_cone_deg.to_radians(),
            joint_speed_scale: l.joint_speed_scale,
            max_deviation: l.max_deviation,
            joint_margin: l.joint_margin,
            cond_max: l.cond_max,
            cond_slow: l.cond_slow,
            cond_stop: l.cond_stop,
        };
        let k = &c.controller;
        params.ik = IkParams {
            gain: k.ik_gain,
            damping: k.ik_damping,
        };
        params.servo = ServoGains {
            rcm_stiffness: k.rcm_stiffness,
            rcm_damping_ratio: k.rcm_damping_ratio,
            kp_rot: k.kp_rot,
            kd_rot: k.kd_rot,
            kp_depth: k.kp_depth,
            kd_depth: k.kd_depth,
            drift_correction: k.drift_correction,
            task_priority: k.task_priority,
            external_feedforward: k.external_feedforward,
            null_damping: k.null_damping,
            max_joint_accel: k.max_joint_accel,
            feedforward_ramp: k.feedforward_ramp_s,
            disturbance_filter: k.disturbance_filter_s,
        };
        let r = &c.relief;
        params.relief = rcm_core::laws::Relief {
            rate: r.rate,
            speed: r.speed,
            max_offset: r.max_offset,
            wall_stiffness: r.wall_stiffness,
            filter: r.filter_s,
            deadband: r.deadband,
        };
        params
            .validate()
            .map_err(|e| self.invalid("limits", e.to_string()))?;
        let p = &c.procedure;
        let period = 1.0 / c.robot.rate_hz;
        let settings = Settings {
            level: k.level,
            period,
            rcm_error_max: l.rcm_error_max,
            trocar_force_max: l.trocar_force_max,
            trocar_force_cycles: l.trocar_force_cycles,
            enable_force_max: l.enable_force_max,
            enable_moment_max: l.enable_moment_max,
            wrench_timeout_cycles: p.wrench_timeout_cycles,
            wrench_spike_force: p.wrench_spike_force,
            wrench_spike_moment: p.wrench_spike_moment,
            wrench_spike_cycles: p.wrench_spike_cycles,
            deadman_timeout_cycles: ((p.deadman_timeout_ms * 1e-3) / period).ceil().max(1.0) as u32,
            jump_factor: l.jump_factor,
            registration_depth: p.registration_depth,
            pivot_min_spread: p.pivot_min_spread_deg.to_radians(),
            still: StillSettings {
                speed: p.still_speed.unwrap_or(crate::still::still_speed(
                    p.still_band_counts,
                    c.robot.encoder_resolution_rad,
                    p.still_filter_s,
                    period,
                )),
                filter: p.still_filter_s,
                samples: p.tare_samples,
                spread_force: p.tare_spread_force,
                spread_moment: p.tare_spread_moment,
            },
            deadman_latched: p.deadman_latched,
        };
        Ok((params, settings))
    }

    /// Apply `key=value` overrides (the file's dotted keys), as `holder replay --set` does.
    pub fn with_overrides(&self, sets: &[String]) -> Result<Self, ConfigError> {
        let mut doc: toml::Table =
            toml::from_str(&toml::to_string(&self.config).unwrap_or_default()).map_err(|e| {
                ConfigError::Parse {
                    path: self.path.clone(),
                    line: 0,
                    message: e.to_string(),
                }
            })?;
        for s in sets {
            let (key, value) = s
                .split_once('=')
                .ok_or_else(|| self.invalid(s, "expected key=value"))?;
            let path: Vec<&str> = key.trim().split('.').collect();
            if path.len() < 2 || path.iter().any(|p| p.is_empty()) {
                return Err(self.invalid(key, "expected table.field"));
            }
            let parsed: toml::Value =
                toml::from_str::<toml::Table>(&format!("v = {}", value.trim()))
                    .map(|mut t| t.remove("v").unwrap_or(toml::Value::Boolean(false)))
                    .unwrap_or_else(|_| toml::Value::String(value.trim().to_string()));
            // Walk (and create) the tables down to the field: `log.session.scenario` sets the
            // key `scenario` of the table `[log.session]`.
            let (field, tables) = path.split_last().unwrap_or((&"", &[]));
            let mut table = &mut doc;
            for name in tables {
                let entry = table
                    .entry(name.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()));
                table = match entry.as_table_mut() {
                    Some(t) => t,
                    None => return Err(self.invalid(key, "is not a table")),
                };
            }
            table.insert(field.to_string(), parsed);
        }
        let text = toml::to_string(&doc).unwrap_or_default();
        let mut out = Self::from_str(&text, Path::new("<overrides>"))?;
        // Keep paths relative to the original file.
        out.path = self.path.clone();
        let urdf = self.resolve(&out.config.robot.urdf);
        out.config.robot.urdf = std::path::absolute(&urdf).unwrap_or(urdf);
        Ok(out)
    }
}
