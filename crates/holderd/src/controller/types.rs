//! The controller's vocabulary and its cycle's input and output: the level, the state, the
//! faults, the operator's actions, the settings.

use nalgebra::{Isometry3, SVector};
use rcm_core::laws::{Params, Status};

use holder_msgs::{ControlLevel, ControllerState};

use crate::still::StillSettings;

/// Which of the paper's two designs holds the RCM (`controller.level`; `holder up --level`).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Eq. 21: projected admittance, joint position commands.
    Command,
    /// Eq. 22: null-space acceleration law, joint torque commands.
    Servo,
}

impl Level {
    /// Its word in the configuration and on the command line (`"command"`, `"servo"`).
    pub fn word(self) -> &'static str {
        match self {
            Level::Command => "command",
            Level::Servo => "servo",
        }
    }

    /// Its code in the log's `/controller/state` records (`level`: 0 command, 1 servo).
    pub fn log_code(self) -> u8 {
        match self {
            Level::Command => 0,
            Level::Servo => 1,
        }
    }
}

impl core::fmt::Display for Level {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.word())
    }
}

/// The level as the status message carries it.
impl From<Level> for ControlLevel {
    fn from(level: Level) -> Self {
        match level {
            Level::Command => ControlLevel::Command,
            Level::Servo => ControlLevel::Servo,
        }
    }
}

impl From<ControlLevel> for Level {
    fn from(level: ControlLevel) -> Self {
        match level {
            ControlLevel::Command => Level::Command,
            ControlLevel::Servo => Level::Servo,
        }
    }
}

/// The state as the status message carries it, whose codes the logs carry too.
impl From<State> for ControllerState {
    fn from(state: State) -> Self {
        match state {
            State::Idle => ControllerState::Idle,
            State::Translate => ControllerState::Translate,
            State::Holding => ControllerState::Holding,
            State::CoWorking => ControllerState::CoWorking,
            State::Fault => ControllerState::Fault,
        }
    }
}

impl From<ControllerState> for State {
    fn from(state: ControllerState) -> Self {
        match state {
            ControllerState::Idle => State::Idle,
            ControllerState::Translate => State::Translate,
            ControllerState::Holding => State::Holding,
            ControllerState::CoWorking => State::CoWorking,
            ControllerState::Fault => State::Fault,
        }
    }
}

/// The procedure's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Holding the joint position latched on entry.
    Idle,
    /// Fixed-attitude translation, to bring the scope to the port.
    Translate,
    /// Stiff at the current pose, RCM locked.
    Holding,
    /// Compliant to the surgeon's touch, RCM locked.
    CoWorking,
    /// A guard tripped: the robot holds (or brakes).
    Fault,
}

impl State {
    /// Lower-case name as logged.
    pub fn name(self) -> &'static str {
        match self {
            State::Idle => "idle",
            State::Translate => "translate",
            State::Holding => "holding",
            State::CoWorking => "co-working",
            State::Fault => "fault",
        }
    }

    /// Numeric code shared with the IPC status and the log (1-based).
    pub fn code(self) -> u32 {
        ControllerState::from(self).code()
    }

    /// The state a status or log code stands for (`None` for a code no state has).
    pub fn from_code(code: u32) -> Option<State> {
        ControllerState::try_from(code).ok().map(State::from)
    }
}

/// Why the controller is in its fault state. Codes are stable: they appear in logs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// No fault.
    None,
    /// No new wrench sample within the watchdog.
    SensorStale,
    /// A wrench sample held a NaN or an infinity.
    SensorNonFinite,
    /// The load cell saturated.
    SensorSaturated,
    /// The sensor reported a bad status word.
    SensorStatus,
    /// A joint state arrived out of order or repeated.
    JointStateOrder,
    /// A joint position jumped further than its speed limit allows.
    JointJump,
    /// The robot reported its own fault (braked, command timeout).
    RobotFault,
    /// The RCM error exceeded its limit.
    RcmError,
    /// The estimated trocar force exceeded its limit.
    TrocarForce,
    /// A joint came within its margin of a position limit.
    JointLimit,
    /// The configuration is too close to a singularity.
    Singular,
    /// A law refused its input for another reason.
    LawRefused,
    /// An emergency stop was requested.
    EStop,
    /// The robot stopped sending joint states (detected by the daemon's loop).
    RobotSilent,
    /// A peer process died (detected by the daemon's loop).
    PeerDead,
    /// The logger could not take a controller input or output (detected by the daemon's loop).
    LogFailure,
}

impl Fault {
    /// Stable numeric code (0 = none).
    pub fn code(self) -> u32 {
        self as u32
    }

    /// One-line description.
    pub fn text(self) -> &'static str {
        match self {
            Fault::None => "no fault",
            Fault::SensorStale => "no new wrench sample within the sensor watchdog",
            Fault::SensorNonFinite => "wrench sample holds a non-finite value",
            Fault::SensorSaturated => "load cell saturated",
            Fault::SensorStatus => "load cell reported a bad status word",
            Fault::JointStateOrder => "joint state out of order or repeated",
            Fault::JointJump => "joint position jumped beyond its speed limit",
            Fault::RobotFault => "robot reported a fault (braked or command timeout)",
            Fault::RcmError => "RCM error above its limit",
            Fault::TrocarForce => "estimated trocar force above its limit",
            Fault::JointLimit => "joint within its margin of a position limit",
            Fault::Singular => "configuration too close to a singularity",
            Fault::LawRefused => "control law refused its input",
            Fault::EStop => "emergency stop",
            Fault::RobotSilent => "robot stopped sending joint states",
            Fault::PeerDead => "a peer process died",
            Fault::LogFailure => "logger could not take a controller record",
        }
    }

    /// The fault for a numeric code, if it names one.
    pub fn from_code(code: u32) -> Option<Fault> {
        use Fault::*;
        [
            None,
            SensorStale,
            SensorNonFinite,
            SensorSaturated,
            SensorStatus,
            JointStateOrder,
            JointJump,
            RobotFault,
            RcmError,
            TrocarForce,
            JointLimit,
            Singular,
            LawRefused,
            EStop,
            RobotSilent,
            PeerDead,
            LogFailure,
        ]
        .into_iter()
        .find(|f| f.code() == code)
    }
}

/// Operator actions: holder-msgs' own, whose codes the requests carry (one definition, with
/// their bits in [`CycleInput::requests`], names and command-line words).
pub use holder_msgs::OperatorAction as Action;
pub use holder_msgs::{IdentifyStep, PivotStep};

/// The wrench sample paired with a joint state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchIn {
    /// The driver's sample sequence (RDT sequence), 0 if none was ever received.
    pub seq: u64,
    /// The driver's time stamp, ns.
    pub stamp_ns: u64,
    /// Force in the sensor frame, N.
    pub force: [f64; 3],
    /// Moment in the sensor frame, N m.
    pub torque: [f64; 3],
    /// The driver's flags (`holder_msgs::wrench_flags`).
    pub flags: u32,
}

/// Everything one control cycle consumes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleInput<const N: usize> {
    /// The robot's cycle counter.
    pub tick: u64,
    /// The robot's own time of this joint state, ns.
    pub robot_time_ns: u64,
    /// Measured joint positions, rad.
    pub q: SVector<f64, N>,
    /// Measured joint velocities, rad/s.
    pub qd: SVector<f64, N>,
    /// Measured joint torques, N m.
    pub tau: SVector<f64, N>,
    /// The robot's flags (`holder_msgs::joint_state_flags`).
    pub joint_flags: u32,
    /// The newest wrench sample (repeated when none arrived this cycle).
    pub wrench: WrenchIn,
    /// Operator requests consumed this cycle, one bit per [`Action`] (at most one besides the
    /// deadman heartbeat).
    pub requests: u32,
    /// Sequence number of the non-heartbeat request consumed (0 if none).
    pub request_seq: u64,
    /// Its arguments.
    pub request_arg: [f64; 4],
    /// A fault the daemon's loop detected since the previous step (a silent robot, a dead peer,
    /// a logger failure), as a [`Fault`] code; 0 for none. Carrying it in the input keeps the
    /// step the only place the state changes, so replay reproduces it.
    pub raised: u32,
}

/// The joint command the cycle produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandMode {
    /// Track positions (with velocity feed-forward).
    Position,
    /// Apply torques.
    Torque,
    /// The robot holds where it is, with its own servo.
    Hold,
    /// The robot brakes.
    Brake,
}

/// The answer to an operator request.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reply {
    /// The request's sequence number.
    pub seq: u64,
    /// The action.
    pub action: Action,
    /// Whether it was carried out.
    pub ok: bool,
    /// Why not, or what happened (and, in a few words, a warning that goes with it).
    pub text: &'static str,
    /// A warning about what was done, with its figures: a tool identified whose inertia about
    /// the trocar is above the rotational virtual mass.
    pub warning: Option<BelowPayloadInertia>,
}

/// The reply to a tool identification whose tool is heavier about the trocar than the
/// rotational virtual mass ([`BelowPayloadInertia`]); short enough for the log's reply record.
pub const IDENTIFIED_BELOW_PAYLOAD_INERTIA: &str =
    "tool identified; warning: rot_mass below the tool's inertia";

/// A rotational virtual mass below the tool's own inertia about the trocar
/// ([`Params::payload_inertia_floor`]). There no share of the tool's inertia is compensated: the
/// hand feels the virtual mass plus the tool, and no longer a clean mass-damper (measured on
/// holder-sim with a 1 kg tool: a third of the hand's moment left unexplained by the best fit).
/// Warned about, not refused: the paper's own figure-2 masses go below it with the shipped tool
/// near the shallowest insertion. Checked at start and whenever the payload changes (a tool
/// identification).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BelowPayloadInertia {
    /// The admittance's rotational virtual mass, kg m^2.
    pub rot_mass: f64,
    /// The tool's largest inertia about the trocar over the insertion depth range, kg m^2.
    pub floor: f64,
}

impl BelowPayloadInertia {
    /// The warning for `params`, or `None` when the rotational mass is at or above the floor.
    pub fn check<const N: usize>(params: &Params<N>) -> Option<Self> {
        let floor = params.payload_inertia_floor();
        let rot_mass = params.admittance.rotation.mass();
        (rot_mass < floor).then_some(Self { rot_mass, floor })
    }
}

impl core::fmt::Display for BelowPayloadInertia {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "admittance rot_mass {} kg m^2 is below the tool's own inertia about the trocar \
             ({:.4} kg m^2 over the insertion depth range): none of it is compensated there, \
             and the hand feels the tool's inertia on top",
            self.rot_mass, self.floor
        )
    }
}

/// A state change, for the log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    /// State before.
    pub from: State,
    /// State after.
    pub to: State,
    /// Why.
    pub reason: &'static str,
}

/// Everything one control cycle produces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleOutput<const N: usize> {
    /// The cycle answered (the joint state's tick).
    pub tick: u64,
    /// Command mode.
    pub mode: CommandMode,
    /// Positions (rad) or torques (N m), by mode; zero for hold and brake.
    pub values: SVector<f64, N>,
    /// Velocity feed-forward (rad/s) in position mode.
    pub velocity: SVector<f64, N>,
    /// State after this cycle.
    pub state: State,
    /// Active fault.
    pub fault: Fault,
    /// What the law measured this cycle (zero when no law ran).
    pub status: Status,
    /// Admittance velocity: tool-origin linear (m/s) and angular (rad/s), world.
    pub admittance_velocity: [f64; 6],
    /// The measured tool pose.
    pub tool_pose: Isometry3<f64>,
    /// The answer to this cycle's request.
    pub reply: Option<Reply>,
    /// The state change this cycle, if any.
    pub transition: Option<Transition>,
    /// Whether an RCM is registered.
    pub registered: bool,
    /// Whether the deadman signal is alive.
    pub deadman_alive: bool,
    /// Whether a tare was taken since the last reset.
    pub tared: bool,
}

/// Guard limits and procedure settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Which design holds the RCM.
    pub level: Level,
    /// Nominal robot cycle, s (used when time stamps are unusable).
    pub period: f64,
    /// RCM error guard, m.
    pub rcm_error_max: f64,
    /// Trocar force guard, N.
    pub trocar_force_max: f64,
    /// Cycles the trocar force must stay above its limit before the guard trips.
    pub trocar_force_cycles: u32,
    /// Enabling is refused while the external force exceeds this, N.
    pub enable_force_max: f64,
    /// Enabling is refused while the external moment exceeds this, N m.
    pub enable_moment_max: f64,
    /// Cycles without a new wrench sample before the sensor watchdog trips.
    pub wrench_timeout_cycles: u32,
    /// A finite sample whose force differs from the last accepted sample's by more than this is
    /// a spike (no hand changes its push by 50 N in one cycle), N.
    pub wrench_spike_force: f64,
    /// The same for the moment, N m.
    pub wrench_spike_moment: f64,
    /// Consecutive spike samples replaced by the last accepted one; a change that lasts longer
    /// is a real load and goes through (to the trocar-force and saturation guards).
    pub wrench_spike_cycles: u32,
    /// Cycles without a deadman heartbeat before co-working stops.
    pub deadman_timeout_cycles: u32,
    /// A joint step larger than `factor * q_dot_max * dt` is a jump.
    pub jump_factor: f64,
    /// Default registration depth (tip past the trocar), m.
    pub registration_depth: f64,
    /// Smallest pivot spread a calibration accepts, rad.
    pub pivot_min_spread: f64,
    /// The still-arm test and the tare's averaging (tare, identification).
    pub still: StillSettings,
    /// Run co-working without a deadman heartbeat (simulation only; logged as a warning).
    pub deadman_latched: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            level: Level::Command,
            period: 1e-3,
            rcm_error_max: 0.005,
            trocar_force_max: 8.0,
            trocar_force_cycles: 20,
            enable_force_max: 2.0,
            enable_moment_max: 0.2,
            wrench_timeout_cycles: 10,
            wrench_spike_force: 50.0,
            wrench_spike_moment: 8.0,
            wrench_spike_cycles: 3,
            deadman_timeout_cycles: 200,
            jump_factor: 3.0,
            registration_depth: 0.08,
            pivot_min_spread: 2.0f64.to_radians(),
            still: StillSettings::default(),
            deadman_latched: false,
        }
    }
}

/// Capacity of the tool identification buffer.
pub const IDENTIFY_SAMPLES: usize = 24;
