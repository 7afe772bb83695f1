//! The controller: the procedure's state machine around rcm-core's laws, and every guard.
//!
//! `Controller::step` is a pure function of the controller's state and one [`CycleInput`]: no
//! clock, no I/O, no allocation. Everything that depends on time is counted in robot cycles or
//! taken from the robot's own time stamps, which are part of the input. That is what makes a
//! logged session replay bit for bit (`holder replay`) and a lockstep run repeat exactly.
//!
//! States and transitions (each logged with its reason):
//!
//! ```text
//!  idle --translate--> translate --register--> holding <--enable/disable--> co-working
//!   ^                      |                      |                             |
//!   +------hold------------+                      +---------- fault <-----------+
//!   +-------------------------------reset----------------------+ (any guard, e-stop)
//! ```
//!
//! - idle: the arm holds the joint position latched on entry (position mode).
//! - translate: the paper's fixed-attitude mode; forces move the tool, the attitude is held.
//! - holding: stiff at the current pose with the RCM locked: the level's law runs on the quiet
//!   reading, so the reference stays put.
//! - co-working: the same law on the real reading: compliant to touch, RCM locked. Runs only while
//!   the enabling (deadman) signal is alive; losing it falls back to holding.
//! - fault: the robot is told to hold (or brake, on an emergency stop). Only `reset` leaves it,
//!   and co-working needs a fresh tare after a reset.

use nalgebra::{Isometry3, SVector, Vector3};
use rcm_core::identify::{ToolLoad, identify_tool_load};
use rcm_core::kinematics::forward;
use rcm_core::laws::{
    self, CommandState, FLAG_JOINT_LIMITED, Input, Output, Params, ServoState, Status,
    TranslateState,
};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::registration::{self, PivotCalibration};
use rcm_core::wrench::{Wrench, external_wrench};
use rcm_core::{CoreError, Inertia};

use crate::still::{NotStill, StillEstimate, StillSettings};

/// Which of the paper's two designs holds the RCM (`controller.level`; `holder up --level`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Level {
    /// Eq. 21: projected admittance, joint position commands.
    Command,
    /// Eq. 22: null-space acceleration law, joint torque commands.
    Servo,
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
        match self {
            State::Idle => 1,
            State::Translate => 2,
            State::Holding => 3,
            State::CoWorking => 4,
            State::Fault => 5,
        }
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

/// Operator actions, with the same codes as the IPC `OperatorAction`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Report status (no transition).
    Status = 1,
    /// Idle -> translate.
    Translate = 2,
    /// Register the RCM at the current insertion point (`arg[0]`: depth in m, 0 = configured).
    Register = 3,
    /// Pivot calibration: `arg[0]` = 0 start collecting axes, 1 finish and register.
    RegisterPivot = 4,
    /// Holding -> co-working.
    Enable = 5,
    /// Co-working -> holding.
    Disable = 6,
    /// Anything but fault -> holding (or idle without an RCM).
    Hold = 7,
    /// Take the daemon-side bias at a still pose.
    Tare = 8,
    /// Tool load identification: `arg[0]` = 0 add a sample here, 1 solve, 2 clear.
    IdentifyTool = 9,
    /// Fault -> idle.
    Reset = 10,
    /// Brake at once.
    EStop = 11,
    /// Enabling-signal heartbeat.
    Deadman = 12,
    /// Handled by the daemon's loop (clean shutdown).
    Shutdown = 13,
}

impl Action {
    /// The action for an IPC code.
    pub fn from_code(code: u32) -> Option<Action> {
        use Action::*;
        [
            Status,
            Translate,
            Register,
            RegisterPivot,
            Enable,
            Disable,
            Hold,
            Tare,
            IdentifyTool,
            Reset,
            EStop,
            Deadman,
            Shutdown,
        ]
        .into_iter()
        .find(|a| *a as u32 == code)
    }

    /// Its bit in [`CycleInput::requests`].
    pub fn bit(self) -> u32 {
        1 << (self as u32)
    }

    /// Its name, as the logs and the summary write it.
    pub fn name(self) -> &'static str {
        match self {
            Action::Status => "Status",
            Action::Translate => "Translate",
            Action::Register => "Register",
            Action::RegisterPivot => "RegisterPivot",
            Action::Enable => "Enable",
            Action::Disable => "Disable",
            Action::Hold => "Hold",
            Action::Tare => "Tare",
            Action::IdentifyTool => "IdentifyTool",
            Action::Reset => "Reset",
            Action::EStop => "EStop",
            Action::Deadman => "Deadman",
            Action::Shutdown => "Shutdown",
        }
    }
}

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

/// The state of whichever law is running.
#[derive(Clone, Copy, Debug, PartialEq)]
enum LawState<const N: usize> {
    None,
    Translate(TranslateState<N>),
    Command(CommandState<N>),
    Servo(ServoState<N>),
}

/// The controller. See the module doc.
#[derive(Clone, Debug)]
pub struct Controller<const N: usize> {
    params: Params<N>,
    settings: Settings,
    state: State,
    fault: Fault,
    law: LawState<N>,
    bias: Wrench,
    tared: bool,
    trocar: Option<Trocar>,
    hold_q: SVector<f64, N>,
    last: Option<(u64, u64, SVector<f64, N>)>,
    last_wrench_seq: u64,
    wrench_age: u32,
    deadman_age: u32,
    deadman_seen: bool,
    pivot: Option<PivotCalibration>,
    samples: [(nalgebra::UnitQuaternion<f64>, Wrench); IDENTIFY_SAMPLES],
    sample_count: usize,
    last_command: Option<SVector<f64, N>>,
    last_mode: Option<CommandMode>,
    trocar_over: u32,
    accepted: Option<Wrench>,
    spike_run: u32,
    still: StillEstimate<N>,
    /// A tare asked for while the arm was still but had not been still long enough: the
    /// request's sequence number, answered when the average is complete.
    tare_pending: Option<u64>,
}

impl<const N: usize> Controller<N> {
    /// A controller in the idle state. `params` must have passed `Params::validate`.
    pub fn new(params: Params<N>, settings: Settings) -> Self {
        Self {
            params,
            settings,
            state: State::Idle,
            fault: Fault::None,
            law: LawState::None,
            bias: Wrench::zero(),
            tared: false,
            trocar: None,
            hold_q: SVector::zeros(),
            last: None,
            last_wrench_seq: 0,
            wrench_age: 0,
            deadman_age: u32::MAX,
            deadman_seen: false,
            pivot: None,
            samples: [(nalgebra::UnitQuaternion::identity(), Wrench::zero()); IDENTIFY_SAMPLES],
            sample_count: 0,
            last_command: None,
            last_mode: None,
            trocar_over: 0,
            accepted: None,
            spike_run: 0,
            still: StillEstimate::default(),
            tare_pending: None,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The active fault.
    pub fn fault(&self) -> Fault {
        self.fault
    }

    /// The law parameters in force (the payload changes after a tool identification).
    pub fn params(&self) -> &Params<N> {
        &self.params
    }

    /// The settings in force.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The registered trocar, if any.
    pub fn trocar(&self) -> Option<Trocar> {
        self.trocar
    }

    /// The daemon-side sensor bias.
    pub fn bias(&self) -> Wrench {
        self.bias
    }

    fn enter_fault(&mut self, fault: Fault) -> Option<Transition> {
        if self.state == State::Fault {
            // Keep the first cause; an e-stop always wins so the robot brakes.
            if fault == Fault::EStop {
                self.fault = Fault::EStop;
            }
            return None;
        }
        let from = self.state;
        self.state = State::Fault;
        self.fault = fault;
        self.law = LawState::None;
        self.pivot = None;
        Some(Transition {
            from,
            to: State::Fault,
            reason: fault.text(),
        })
    }

    fn go(&mut self, to: State, reason: &'static str) -> Option<Transition> {
        let from = self.state;
        self.state = to;
        (from != to).then_some(Transition { from, to, reason })
    }

    fn sensor_in_use(&self) -> bool {
        matches!(
            self.state,
            State::Translate | State::Holding | State::CoWorking
        )
    }

    /// Start the level's RCM law at the measured configuration, bumpless from the last command.
    fn start_rcm_law(&mut self, q: &SVector<f64, N>, trocar: Trocar) {
        let start_q = self.bumpless_start(q);
        self.law = match self.settings.level {
            Level::Command => {
                let mut s = CommandState::start(&self.params, q, trocar, self.bias);
                s.q_cmd = start_q;
                LawState::Command(s)
            }
            Level::Servo => LawState::Servo(ServoState::start(&self.params, q, trocar, self.bias)),
        };
    }

    /// Where a new law's position command starts: the last command, so the switch is bumpless,
    /// unless the arm is no longer there (it was moved while idle, e.g. jogged), then the
    /// measured position.
    fn bumpless_start(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        match self.last_command {
            Some(c) if (c - q).amax() <= self.params.limits.max_deviation => c,
            _ => *q,
        }
    }

    fn set_bias(&mut self, bias: Wrench) {
        self.bias = bias;
        match &mut self.law {
            LawState::None => {}
            LawState::Translate(s) => s.bias = bias,
            LawState::Command(s) => s.bias = bias,
            LawState::Servo(s) => s.bias = bias,
        }
    }

    /// Handle one operator request. Returns the reply and any transition.
    fn request(
        &mut self,
        action: Action,
        seq: u64,
        arg: [f64; 4],
        input: &CycleInput<N>,
        raw: &Wrench,
        fk: &rcm_core::kinematics::Fk<N>,
    ) -> (Reply, Option<Transition>) {
        let reply = |ok: bool, text: &'static str| Reply {
            seq,
            action,
            ok,
            text,
            warning: None,
        };
        let shaft = Shaft::new(fk, &self.params.tool);
        match action {
            Action::Status | Action::Deadman | Action::Shutdown => (reply(true, "ok"), None),
            Action::EStop => (reply(true, "braking"), self.enter_fault(Fault::EStop)),
            Action::Reset => {
                if self.state != State::Fault {
                    return (reply(false, "not in fault"), None);
                }
                self.fault = Fault::None;
                self.tared = false;
                self.tare_pending = None;
                self.trocar = None;
                self.hold_q = input.q;
                self.last_command = None;
                // A restarted sensor driver may count its sequence from anywhere.
                self.last_wrench_seq = 0;
                self.accepted = None;
                self.spike_run = 0;
                // Start again from Hold: that is how a braked robot is released.
                self.last_mode = None;
                let t = self.go(State::Idle, "reset by the operator");
                (reply(true, "reset: idle, tare before co-working"), t)
            }
            _ if self.state == State::Fault => (reply(false, "in fault: reset first"), None),
            Action::Translate => {
                if !matches!(self.state, State::Idle | State::Holding) {
                    return (reply(false, "translate only from idle or holding"), None);
                }
                self.law =
                    LawState::Translate(TranslateState::start(&self.params, &input.q, self.bias));
                let start_q = self.bumpless_start(&input.q);
                if let LawState::Translate(s) = &mut self.law {
                    s.q_cmd = start_q;
                }
                self.trocar = None;
                let t = self.go(State::Translate, "translate requested");
                (reply(true, "translating"), t)
            }
            Action::Register => {
                if !matches!(self.state, State::Idle | State::Translate | State::Holding) {
                    return (
                        reply(false, "register from idle, translate or holding"),
                        None,
                    );
                }
                let depth = if arg[0] > 0.0 {
                    arg[0]
                } else {
                    self.settings.registration_depth
                };
                match registration::at_insertion(&shaft, depth) {
                    Ok(trocar) => {
                        self.trocar = Some(trocar);
                        self.start_rcm_law(&input.q, trocar);
                        let t = self.go(State::Holding, "RCM registered at the insertion point");
                        (reply(true, "registered"), t)
                    }
                    Err(_) => (reply(false, "registration depth must be positive"), None),
                }
            }
            Action::RegisterPivot => {
                if arg[0] == 0.0 {
                    self.pivot = Some(PivotCalibration::new());
                    return (reply(true, "pivot calibration: collecting axes"), None);
                }
                let Some(cal) = self.pivot.take() else {
                    return (reply(false, "no pivot calibration in progress"), None);
                };
                match cal.solve(self.settings.pivot_min_spread) {
                    Ok(mut trocar) => {
                        trocar.axis = nalgebra::Unit::new_normalize(shaft.z);
                        self.trocar = Some(trocar);
                        self.start_rcm_law(&input.q, trocar);
                        let t = self.go(State::Holding, "RCM registered by pivot calibration");
                        (reply(true, "registered by pivot calibration"), t)
                    }
                    Err(_) => (
                        reply(false, "pivot calibration: axes do not pivot enough"),
                        None,
                    ),
                }
            }
            Action::Enable => {
                if self.state != State::Holding {
                    return (reply(false, "enable only from holding"), None);
                }
                if self.tare_pending.is_some() {
                    return (reply(false, "tare in progress"), None);
                }
                if !self.tared {
                    return (reply(false, "tare first"), None);
                }
                if !(self.deadman_alive() || self.settings.deadman_latched) {
                    return (reply(false, "no enabling signal"), None);
                }
                let sensor = fk.frame(&self.params.tool.sensor);
                let ext = external_wrench(
                    raw,
                    &self.bias,
                    &self.params.tool.payload,
                    &sensor.rotation,
                    &self.params.chain.gravity,
                );
                if !(ext.force.norm() <= self.settings.enable_force_max
                    && ext.torque.norm() <= self.settings.enable_moment_max)
                {
                    return (
                        reply(false, "the sensor reads a load: release the holder"),
                        None,
                    );
                }
                // The servo level's external-wrench feed-forward ramps in from here.
                if let LawState::Servo(s) = &mut self.law {
                    s.restart_feedforward();
                }
                let t = self.go(State::CoWorking, "co-working enabled");
                (reply(true, "co-working"), t)
            }
            Action::Disable => {
                if self.state == State::CoWorking {
                    let t = self.go(State::Holding, "co-working disabled");
                    (reply(true, "holding"), t)
                } else if self.state == State::Translate {
                    self.law = LawState::None;
                    self.hold_q = input.q;
                    let t = self.go(State::Idle, "translate stopped");
                    (reply(true, "idle"), t)
                } else {
                    (reply(false, "nothing to disable"), None)
                }
            }
            Action::Hold => match (self.state, self.trocar) {
                (State::Holding, _) => (reply(true, "holding"), None),
                (_, Some(_)) if self.state == State::CoWorking => {
                    let t = self.go(State::Holding, "hold requested");
                    (reply(true, "holding"), t)
                }
                _ => {
                    self.law = LawState::None;
                    self.hold_q = self.last_command.unwrap_or(input.q);
                    let t = self.go(State::Idle, "hold requested");
                    (reply(true, "idle"), t)
                }
            },
            Action::Tare => {
                if self.state == State::CoWorking {
                    return (reply(false, "no tare during co-working"), None);
                }
                match self.still.averaged(&self.settings.still) {
                    Ok(bias) => {
                        self.set_bias(bias);
                        self.tared = true;
                        (reply(true, "tared"), None)
                    }
                    // Still, but not for long enough yet: the tare completes (and answers
                    // again) once it has its samples.
                    Err(NotStill::Moving) if self.still.is_still(&self.settings.still) => {
                        self.tare_pending = Some(seq);
                        (reply(true, "taring: averaging the still samples"), None)
                    }
                    Err(why) => (reply(false, why.text()), None),
                }
            }
            Action::IdentifyTool => {
                if self.state == State::CoWorking {
                    return (reply(false, "not during co-working"), None);
                }
                match arg[0] as i64 {
                    0 => {
                        if self.sample_count >= IDENTIFY_SAMPLES {
                            return (reply(false, "identification buffer full"), None);
                        }
                        // The reading averaged over the still run, as the tare takes it.
                        let bias = match self.still.averaged(&self.settings.still) {
                            Ok(b) => b,
                            Err(why) => return (reply(false, why.text()), None),
                        };
                        let sensor = fk.frame(&self.params.tool.sensor);
                        let weight = rcm_core::wrench::payload_wrench(
                            &self.params.tool.payload,
                            &sensor.rotation,
                            &self.params.chain.gravity,
                        );
                        self.samples[self.sample_count] = (sensor.rotation, bias + weight);
                        self.sample_count += 1;
                        (reply(true, "sample added"), None)
                    }
                    1 => match identify_tool_load(
                        &self.samples[..self.sample_count],
                        &self.params.chain.gravity,
                    ) {
                        Ok(load) => {
                            let warning = self.apply_tool_load(&load);
                            let text = match warning {
                                Some(_) => IDENTIFIED_BELOW_PAYLOAD_INERTIA,
                                None => "tool identified: payload and bias updated",
                            };
                            (
                                Reply {
                                    warning,
                                    ..reply(true, text)
                                },
                                None,
                            )
                        }
                        Err(CoreError::Singular) => {
                            (reply(false, "orientations too similar: add samples"), None)
                        }
                        Err(_) => (reply(false, "identification failed"), None),
                    },
                    _ => {
                        self.sample_count = 0;
                        (reply(true, "samples cleared"), None)
                    }
                }
            }
        }
    }

    /// A pending tare's answer once its average is complete or it cannot be had (the arm moved,
    /// the reading spread); `None` while it waits. A fault ends it.
    fn complete_tare(&mut self, seq: u64) -> Option<Reply> {
        let reply = |ok: bool, text: &'static str| Reply {
            seq,
            action: Action::Tare,
            ok,
            text,
            warning: None,
        };
        let answer = match self.still.averaged(&self.settings.still) {
            _ if self.state == State::Fault => reply(false, "tare ended by a fault"),
            Ok(bias) => {
                self.set_bias(bias);
                self.tared = true;
                reply(true, "tared")
            }
            Err(NotStill::Moving) if self.still.is_still(&self.settings.still) => return None,
            Err(NotStill::Moving) => reply(false, "the arm moved during the tare"),
            Err(why) => reply(false, why.text()),
        };
        self.tare_pending = None;
        Some(answer)
    }

    /// Take an identified tool load as the payload; returns the warning the new payload calls
    /// for, checked again as at start.
    fn apply_tool_load(&mut self, load: &ToolLoad) -> Option<BelowPayloadInertia> {
        let mut payload: Inertia = load.payload();
        // The identification cannot see the rotational inertia: keep the model's.
        payload.inertia = self.params.tool.payload.inertia;
        self.params.tool.payload = payload;
        self.set_bias(load.bias());
        self.tared = true;
        // The running bias estimates were taken with the old payload.
        self.still.restart();
        BelowPayloadInertia::check(&self.params)
    }

    /// Stop the RCM reference where it is (pivot rate, roll and insertion speed zero).
    fn stop_reference(&mut self) {
        match &mut self.law {
            LawState::Command(CommandState { reference: r, .. })
            | LawState::Servo(ServoState { reference: r, .. }) => {
                r.omega = Vector3::zeros();
                r.depth_rate = 0.0;
            }
            LawState::None | LawState::Translate(_) => {}
        }
    }

    /// A finite sample far from the last accepted one is replaced by it, for at most
    /// `wrench_spike_cycles` cycles in a row: one sample's spike (an electrical glitch, a
    /// knock on the cable) moves nothing, a lasting change goes through. Non-finite samples
    /// pass unchanged so that their guard trips.
    fn despike(&mut self, sample: Wrench) -> Wrench {
        if !sample.is_finite() {
            return sample;
        }
        if let Some(prev) = self.accepted {
            let spike = !((sample.force - prev.force).norm() <= self.settings.wrench_spike_force
                && (sample.torque - prev.torque).norm() <= self.settings.wrench_spike_moment);
            if spike && self.spike_run < self.settings.wrench_spike_cycles {
                self.spike_run += 1;
                return prev;
            }
        }
        self.spike_run = 0;
        self.accepted = Some(sample);
        sample
    }

    fn deadman_alive(&self) -> bool {
        self.deadman_seen && self.deadman_age <= self.settings.deadman_timeout_cycles
    }

    /// One control cycle.
    pub fn step(&mut self, input: &CycleInput<N>) -> CycleOutput<N> {
        let mut transition = None;
        let note = |t: Option<Transition>, slot: &mut Option<Transition>| {
            if slot.is_none() {
                *slot = t;
            }
        };
        if let Some(fault) = Fault::from_code(input.raised)
            && fault != Fault::None
        {
            note(self.enter_fault(fault), &mut transition);
        }

        // The robot's time and order.
        let mut dt = self.settings.period;
        let q_ok = input.q.iter().chain(input.qd.iter()).all(|x| x.is_finite());
        if let Some((tick, time, q_prev)) = self.last {
            if input.tick <= tick {
                note(self.enter_fault(Fault::JointStateOrder), &mut transition);
            } else {
                let elapsed = input.robot_time_ns.saturating_sub(time) as f64 * 1e-9;
                if elapsed > 0.0 && elapsed < 10.0 * self.settings.period {
                    dt = elapsed;
                }
                let cycles = (input.tick - tick) as f64;
                if q_ok {
                    for i in 0..N {
                        let vmax = self.params.chain.joints[i].velocity;
                        let allowed =
                            self.settings.jump_factor * vmax * self.settings.period * cycles + 1e-6;
                        if (input.q[i] - q_prev[i]).abs() > allowed {
                            note(self.enter_fault(Fault::JointJump), &mut transition);
                        }
                    }
                }
            }
        } else {
            self.hold_q = input.q;
        }
        if input.tick > self.last.map_or(0, |l| l.0) || self.last.is_none() {
            self.last = Some((input.tick, input.robot_time_ns, input.q));
        }
        if !q_ok {
            note(self.enter_fault(Fault::JointJump), &mut transition);
        }
        use holder_msgs::joint_state_flags as jf;
        // A braked or timed-out robot is a fault only while we command it to move; after our own
        // hold or brake (and the first command after a reset) it is what we asked for.
        let commanding = matches!(
            self.last_mode,
            Some(CommandMode::Position | CommandMode::Torque)
        );
        if input.joint_flags & (jf::BRAKED | jf::COMMAND_TIMEOUT) != 0
            && self.state != State::Fault
            && commanding
        {
            note(self.enter_fault(Fault::RobotFault), &mut transition);
        }

        // The wrench sample and its freshness in cycles.
        let w = &input.wrench;
        if w.seq > self.last_wrench_seq {
            self.last_wrench_seq = w.seq;
            self.wrench_age = 0;
        } else {
            self.wrench_age = self.wrench_age.saturating_add(1);
        }
        let raw = self.despike(Wrench::new(Vector3::from(w.force), Vector3::from(w.torque)));
        use holder_msgs::wrench_flags as wf;
        if self.sensor_in_use() {
            if !raw.is_finite() {
                note(self.enter_fault(Fault::SensorNonFinite), &mut transition);
            } else if w.flags & wf::SATURATED != 0 {
                note(self.enter_fault(Fault::SensorSaturated), &mut transition);
            } else if w.flags & wf::BAD_STATUS != 0 {
                note(self.enter_fault(Fault::SensorStatus), &mut transition);
            } else if self.wrench_age > self.settings.wrench_timeout_cycles || w.seq == 0 {
                note(self.enter_fault(Fault::SensorStale), &mut transition);
            }
        }

        // The still test and the tare's running average, every cycle.
        let fk = forward(&self.params.chain, &input.q);
        let usable = w.seq != 0
            && self.wrench_age <= self.settings.wrench_timeout_cycles
            && w.flags & (wf::SATURATED | wf::BAD_STATUS) == 0;
        let bias_sample = (q_ok && usable && raw.is_finite()).then(|| {
            let sensor = fk.frame(&self.params.tool.sensor);
            rcm_core::wrench::tare(
                &raw,
                &self.params.tool.payload,
                &sensor.rotation,
                &self.params.chain.gravity,
            )
        });
        self.still
            .update(&self.settings.still, &input.qd, dt, bias_sample);

        // The enabling signal.
        if input.requests & Action::Deadman.bit() != 0 {
            self.deadman_age = 0;
            self.deadman_seen = true;
        } else {
            self.deadman_age = self.deadman_age.saturating_add(1);
        }
        // Pivot calibration collects the shaft axes while the scope is pivoted in the port by
        // any means: jogged while idle, or moved by hand in translate.
        if let Some(cal) = &mut self.pivot
            && matches!(self.state, State::Idle | State::Translate)
            && q_ok
        {
            cal.add(&Shaft::new(
                &forward(&self.params.chain, &input.q),
                &self.params.tool,
            ));
        }

        // The operator's request.
        let mut reply = None;
        let others = input.requests & !Action::Deadman.bit();
        if others != 0 {
            let code = others.trailing_zeros();
            if let Some(action) = Action::from_code(code) {
                let raw_ok = if raw.is_finite() { raw } else { Wrench::zero() };
                if q_ok {
                    let (r, t) = self.request(
                        action,
                        input.request_seq,
                        input.request_arg,
                        input,
                        &raw_ok,
                        &fk,
                    );
                    reply = Some(r);
                    note(t, &mut transition);
                } else {
                    reply = Some(Reply {
                        seq: input.request_seq,
                        action,
                        ok: false,
                        text: "joint state unusable",
                        warning: None,
                    });
                }
            }
        } else if let Some(seq) = self.tare_pending {
            reply = self.complete_tare(seq);
        }
        if self.state == State::CoWorking
            && !(self.deadman_alive() || self.settings.deadman_latched)
        {
            // The surgeon let go of the pedal: the arm stops now rather than coasting out the
            // mass-damper's velocity.
            self.stop_reference();
            let t = self.go(State::Holding, "enabling signal lost");
            note(t, &mut transition);
        }

        // The state's action.
        let result: Option<Result<Output<N>, CoreError>> = match (self.state, &mut self.law) {
            (State::Fault, _) | (State::Idle, _) => None,
            (State::Translate, LawState::Translate(s)) => Some(laws::translate_step(
                &self.params,
                s,
                &Input {
                    q: input.q,
                    qd: input.qd,
                    wrench: raw,
                    dt,
                },
            )),
            (State::Holding | State::CoWorking, law) => {
                // Holding runs the law on the reading that means "no external wrench" for the
                // law's own payload-inertia model, so a decelerating reference is no load.
                let reading = match (self.state, &*law) {
                    (State::CoWorking, _) => raw,
                    (_, LawState::Command(s)) => s.quiet_reading(&self.params, &input.q),
                    (_, LawState::Servo(s)) => s.quiet_reading(&self.params, &input.q),
                    _ => laws::quiet_reading(&self.params, &input.q, &self.bias),
                };
                let i = Input {
                    q: input.q,
                    qd: input.qd,
                    wrench: reading,
                    dt,
                };
                match law {
                    LawState::Command(s) => Some(laws::command_step(&self.params, s, &i)),
                    LawState::Servo(s) => Some(laws::servo_step(&self.params, s, &i)),
                    _ => None,
                }
            }
            _ => None,
        };
        let mut status = empty_status();
        let mut out_mode = CommandMode::Position;
        let mut values = self.hold_q;
        let mut velocity = SVector::<f64, N>::zeros();
        match result {
            Some(Ok(o)) => {
                status = o.status;
                // Guards on what the law measured.
                if matches!(self.state, State::Holding | State::CoWorking) {
                    if status.rcm_error_norm() > self.settings.rcm_error_max {
                        note(self.enter_fault(Fault::RcmError), &mut transition);
                    } else if status.trocar_force > self.settings.trocar_force_max {
                        // A port force that lasts, not one sample's spike (an impact, a late
                        // robot cycle): the wall's load on tissue is what the guard is for.
                        self.trocar_over = self.trocar_over.saturating_add(1);
                        if self.trocar_over >= self.settings.trocar_force_cycles {
                            note(self.enter_fault(Fault::TrocarForce), &mut transition);
                        }
                    } else {
                        self.trocar_over = 0;
                    }
                }
                if status.flags & FLAG_JOINT_LIMITED != 0 {
                    note(self.enter_fault(Fault::JointLimit), &mut transition);
                }
                if self.state != State::Fault {
                    match o.mode {
                        laws::CommandMode::Position => {
                            out_mode = CommandMode::Position;
                            values = o.q;
                            velocity = o.qd;
                            self.last_command = Some(o.q);
                        }
                        laws::CommandMode::Torque => {
                            out_mode = CommandMode::Torque;
                            values = o.tau;
                            self.last_command = None;
                        }
                    }
                }
            }
            Some(Err(e)) => {
                let fault = match e {
                    CoreError::Singular => Fault::Singular,
                    CoreError::JointLimit(_) => Fault::JointLimit,
                    CoreError::NonFinite("wrench") => Fault::SensorNonFinite,
                    _ => Fault::LawRefused,
                };
                note(self.enter_fault(fault), &mut transition);
            }
            None => {
                if self.state == State::Idle {
                    self.last_command = Some(self.hold_q);
                }
            }
        }
        if self.state == State::Fault {
            out_mode = if self.fault == Fault::EStop {
                CommandMode::Brake
            } else {
                CommandMode::Hold
            };
            values = SVector::zeros();
            velocity = SVector::zeros();
            self.last_command = None;
        }
        // The robot interface: the first command is Hold, and position and torque mode are
        // switched only through one cycle of Hold, so every switch starts from rest.
        let through_hold = matches!(
            (self.last_mode, out_mode),
            (None, _)
                | (Some(CommandMode::Position), CommandMode::Torque)
                | (Some(CommandMode::Torque), CommandMode::Position)
        );
        if through_hold && matches!(out_mode, CommandMode::Position | CommandMode::Torque) {
            out_mode = CommandMode::Hold;
            values = SVector::zeros();
            velocity = SVector::zeros();
        }
        self.last_mode = Some(out_mode);

        let tool_pose = fk.frame(&self.params.tool.tool);
        let admittance_velocity = self.admittance_velocity();
        CycleOutput {
            tick: input.tick,
            mode: out_mode,
            values,
            velocity,
            state: self.state,
            fault: self.fault,
            status,
            admittance_velocity,
            tool_pose,
            reply,
            transition,
            registered: self.trocar.is_some(),
            deadman_alive: self.deadman_alive() || self.settings.deadman_latched,
            tared: self.tared,
        }
    }

    fn admittance_velocity(&self) -> [f64; 6] {
        match &self.law {
            LawState::Translate(s) => [s.velocity.x, s.velocity.y, s.velocity.z, 0.0, 0.0, 0.0],
            LawState::Command(CommandState { reference: r, .. })
            | LawState::Servo(ServoState { reference: r, .. }) => {
                let z = r.rotation * Vector3::z();
                let origin = r.tool_pose(self.params.tool.tip_offset).translation.vector;
                let v = r.omega.cross(&(origin - r.trocar.point)) + z * r.depth_rate;
                [v.x, v.y, v.z, r.omega.x, r.omega.y, r.omega.z]
            }
            LawState::None => [0.0; 6],
        }
    }
}

fn empty_status() -> Status {
    Status {
        rcm_error: nalgebra::Vector2::zeros(),
        depth: 0.0,
        pivot_angle: 0.0,
        condition: 1.0,
        external: Wrench::zero(),
        trocar_force: 0.0,
        trocar_force_at_grasp: 0.0,
        trocar_force_upper: 0.0,
        tool_speed: 0.0,
        tip_speed: 0.0,
        flags: 0,
    }
}

/// Version of the snapshot layout.
pub const SNAPSHOT_VERSION: u8 = 5;

/// Why a snapshot cannot be restored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotError {
    /// Too short, a wrong version or a wrong joint count.
    #[error("snapshot is not a version 1 to {SNAPSHOT_VERSION} snapshot of a {0}-joint controller")]
    Layout(usize),
    /// A code inside it names nothing.
    #[error("snapshot holds an unknown {0} code")]
    Code(&'static str),
}

/// Why [`Controller::snapshot`] wrote no snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NoSnapshot {
    /// A tool identification holds samples, which a snapshot does not carry: there is no
    /// snapshot until they are solved or cleared. Legitimate: a replay starts at another one.
    #[error("a tool identification holds samples, which a snapshot does not carry")]
    IdentificationPending,
    /// The buffer is shorter than the snapshot. Never with [`snapshot_max_len`] bytes.
    #[error("the controller's snapshot needs {needed} bytes, the buffer holds {capacity}")]
    TooSmall {
        /// The snapshot's length, bytes.
        needed: usize,
        /// The buffer's length, bytes.
        capacity: usize,
    },
}

/// The longest snapshot [`Controller::snapshot`] writes for a controller of `joints` joints,
/// bytes: every optional part present (the trocar, the last joint state, the last position
/// command, a pivot calibration, an accepted wrench sample) and the servo law, the largest law
/// state (the RCM reference and three joint vectors, where the command law has one). 1094 + 56
/// = 1150 bytes for 7 joints, 1206 for 8 (`holder_log::MAX_JOINTS`). The controller's tests
/// check it against what a snapshot of every part really writes.
pub const fn snapshot_max_len(joints: usize) -> usize {
    // One f64 or u64; a joint vector.
    const F: usize = 8;
    let q = joints * F;
    // Version, joint count, state, fault.
    let head = 4;
    // The bias (6) and whether tared.
    let bias = 6 * F + 1;
    // Flag, point and axis.
    let trocar = 1 + 6 * F;
    let hold_q = q;
    // Flag, tick, time stamp, positions.
    let last = 1 + 2 * F + q;
    // Wrench sequence and age, deadman age and whether seen, trocar-force count.
    let counters = 3 * F + 1 + F;
    let last_command = 1 + q;
    let last_mode = 1;
    // Mass and centre of mass.
    let payload = 4 * F;
    let pivot = 1 + 16 * F;
    // Code, the RCM reference (29 values), the feed-forward's ramp, the commanded
    // accelerations, previous speeds and disturbance, whether primed, the reference's
    // angular and insertion accelerations.
    let servo = 1 + 29 * F + F + 3 * q + 1 + 3 * F + F;
    // The spike filter's accepted sample and run.
    let spike = 1 + 6 * F + F;
    // The still test's filtered speeds, statistics and run.
    let still = q + 12 * F + F;
    let tare_pending = F;
    head + bias
        + trocar
        + hold_q
        + last
        + counters
        + last_command
        + last_mode
        + payload
        + pivot
        + servo
        + spike
        + still
        + tare_pending
}

/// Writes the snapshot's fields in order; past the buffer's end it only counts, so that a short
/// buffer reports the length it needed.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
    ok: bool,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        match self.buf.get_mut(self.pos..self.pos + b.len()) {
            Some(dst) => dst.copy_from_slice(b),
            None => self.ok = false,
        }
        self.pos += b.len();
    }
    fn u8(&mut self, x: u8) {
        self.bytes(&[x]);
    }
    fn u64(&mut self, x: u64) {
        self.bytes(&x.to_le_bytes());
    }
    fn f(&mut self, x: f64) {
        self.u64(x.to_bits());
    }
    fn fs(&mut self, xs: &[f64]) {
        for x in xs {
            self.f(*x);
        }
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take<const K: usize>(&mut self) -> Option<[u8; K]> {
        let s = self.buf.get(self.pos..self.pos + K)?;
        self.pos += K;
        s.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u64(&mut self) -> Option<u64> {
        self.take::<8>().map(u64::from_le_bytes)
    }
    fn f(&mut self) -> Option<f64> {
        self.u64().map(f64::from_bits)
    }
    fn fs<const K: usize>(&mut self) -> Option<[f64; K]> {
        let mut out = [0.0; K];
        for x in out.iter_mut() {
            *x = self.f()?;
        }
        Some(out)
    }
    fn vec<const N: usize>(&mut self) -> Option<SVector<f64, N>> {
        let mut v = SVector::<f64, N>::zeros();
        for i in 0..N {
            v[i] = self.f()?;
        }
        Some(v)
    }
}

fn write_reference(w: &mut Writer<'_>, r: &laws::RcmReference) {
    w.fs(r.trocar.point.as_slice());
    w.fs(r.trocar.axis.as_slice());
    w.fs(r.rotation.coords.as_slice());
    w.f(r.depth);
    w.fs(r.omega.as_slice());
    w.f(r.depth_rate);
    w.fs(r.hold_rotation.coords.as_slice());
    w.f(r.hold_depth);
    w.fs(r.registered.as_slice());
    // Version 4: relief's filtered lateral force; version 5: its filtered pivot moment.
    w.fs(r.wall.as_slice());
    w.fs(r.wall_moment.as_slice());
}

fn read_reference(r: &mut Reader<'_>, version: u8) -> Option<laws::RcmReference> {
    let quat = |c: [f64; 4]| {
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c[3], c[0], c[1], c[2]))
    };
    let point = Vector3::from(r.fs::<3>()?);
    let axis = nalgebra::Unit::new_unchecked(Vector3::from(r.fs::<3>()?));
    let rotation = quat(r.fs::<4>()?);
    let depth = r.f()?;
    let omega = Vector3::from(r.fs::<3>()?);
    let depth_rate = r.f()?;
    let hold_rotation = quat(r.fs::<4>()?);
    let hold_depth = r.f()?;
    let registered = Vector3::from(r.fs::<3>()?);
    let wall = if version >= 4 {
        Vector3::from(r.fs::<3>()?)
    } else {
        Vector3::zeros()
    };
    // Before version 5 relief filtered the least wall force itself: as a lateral force with no
    // pivot moment it is its own least force.
    let wall_moment = if version >= 5 {
        Vector3::from(r.fs::<3>()?)
    } else {
        Vector3::zeros()
    };
    Some(laws::RcmReference {
        trocar: Trocar { point, axis },
        rotation,
        depth,
        omega,
        depth_rate,
        hold_rotation,
        hold_depth,
        registered,
        wall,
        wall_moment,
    })
}

impl<const N: usize> Controller<N> {
    /// Write the controller's state into `out` so a replay can start at this cycle boundary;
    /// returns its length, at most [`snapshot_max_len`]`(N)` bytes (1094 for a 7-joint
    /// servo-level law in co-working with a pivot calibration started). No snapshot while a
    /// tool identification holds samples (they are not carried), or when `out` is too small.
    pub fn snapshot(&self, out: &mut [u8]) -> Result<usize, NoSnapshot> {
        if self.sample_count > 0 {
            return Err(NoSnapshot::IdentificationPending);
        }
        let capacity = out.len();
        let mut w = Writer {
            buf: out,
            pos: 0,
            ok: true,
        };
        w.u8(SNAPSHOT_VERSION);
        w.u8(N as u8);
        w.u8(self.state.code() as u8);
        w.u8(self.fault.code() as u8);
        w.fs(&self.bias.to_array());
        w.u8(self.tared as u8);
        match &self.trocar {
            Some(t) => {
                w.u8(1);
                w.fs(t.point.as_slice());
                w.fs(t.axis.as_slice());
            }
            None => w.u8(0),
        }
        w.fs(self.hold_q.as_slice());
        match &self.last {
            Some((tick, time, q)) => {
                w.u8(1);
                w.u64(*tick);
                w.u64(*time);
                w.fs(q.as_slice());
            }
            None => w.u8(0),
        }
        w.u64(self.last_wrench_seq);
        w.u64(u64::from(self.wrench_age));
        w.u64(u64::from(self.deadman_age));
        w.u8(self.deadman_seen as u8);
        w.u64(u64::from(self.trocar_over));
        match &self.last_command {
            Some(q) => {
                w.u8(1);
                w.fs(q.as_slice());
            }
            None => w.u8(0),
        }
        w.u8(match self.last_mode {
            None => 0,
            Some(CommandMode::Position) => 1,
            Some(CommandMode::Torque) => 2,
            Some(CommandMode::Hold) => 3,
            Some(CommandMode::Brake) => 4,
        });
        let p = &self.params.tool.payload;
        w.f(p.mass);
        w.fs(p.com.as_slice());
        match &self.pivot {
            Some(cal) => {
                w.u8(1);
                w.fs(&cal.to_array());
            }
            None => w.u8(0),
        }
        match &self.law {
            LawState::None => w.u8(0),
            LawState::Translate(s) => {
                w.u8(1);
                w.fs(s.reference.translation.vector.as_slice());
                w.fs(s.reference.rotation.coords.as_slice());
                w.fs(s.velocity.as_slice());
                w.fs(s.q_cmd.as_slice());
            }
            LawState::Command(s) => {
                w.u8(2);
                write_reference(&mut w, &s.reference);
                w.fs(s.q_cmd.as_slice());
                // Version 3: the reference's accelerations (the payload's inertia).
                w.fs(s.alpha.as_slice());
                w.f(s.depth_accel);
            }
            LawState::Servo(s) => {
                w.u8(3);
                write_reference(&mut w, &s.reference);
                // Version 3: the feed-forward's ramp and the disturbance observer.
                w.f(s.feedforward_scale);
                w.fs(s.qdd_cmd.as_slice());
                w.fs(s.qd_prev.as_slice());
                w.fs(s.disturbance.as_slice());
                w.u8(s.observer_primed as u8);
                w.fs(s.alpha.as_slice());
                w.f(s.depth_accel);
            }
        }
        // Version 2: the spike filter's state.
        match &self.accepted {
            Some(a) => {
                w.u8(1);
                w.fs(&a.to_array());
            }
            None => w.u8(0),
        }
        w.u64(u64::from(self.spike_run));
        // Version 3: the still test's filter and the tare's running statistics.
        let (stats, run) = self.still.to_array();
        w.fs(self.still.speed.as_slice());
        w.fs(&stats);
        w.u64(u64::from(run));
        w.u64(self.tare_pending.map_or(0, |s| s + 1));
        if w.ok {
            Ok(w.pos)
        } else {
            Err(NoSnapshot::TooSmall {
                needed: w.pos,
                capacity,
            })
        }
    }

    /// Restore the state written by [`Controller::snapshot`]. The parameters and settings are
    /// the controller's own (from the same configuration); the state is replaced as a whole or
    /// not at all.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let mut copy = self.clone();
        copy.restore_into(bytes)?;
        *self = copy;
        Ok(())
    }

    fn restore_into(&mut self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let layout = SnapshotError::Layout(N);
        let mut r = Reader { buf: bytes, pos: 0 };
        let quat = |c: [f64; 4]| {
            nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
                c[3], c[0], c[1], c[2],
            ))
        };
        (|| -> Option<Result<(), SnapshotError>> {
            let version = r.u8()?;
            if !(1..=SNAPSHOT_VERSION).contains(&version) || r.u8()? as usize != N {
                return Some(Err(layout));
            }
            let state = r.u8()?;
            self.state = match state {
                1 => State::Idle,
                2 => State::Translate,
                3 => State::Holding,
                4 => State::CoWorking,
                5 => State::Fault,
                _ => return Some(Err(SnapshotError::Code("state"))),
            };
            let Some(fault) = Fault::from_code(u32::from(r.u8()?)) else {
                return Some(Err(SnapshotError::Code("fault")));
            };
            self.fault = fault;
            self.bias = Wrench::from_array(r.fs::<6>()?);
            self.tared = r.u8()? != 0;
            self.trocar = if r.u8()? == 1 {
                let point = Vector3::from(r.fs::<3>()?);
                let axis = nalgebra::Unit::new_unchecked(Vector3::from(r.fs::<3>()?));
                Some(Trocar { point, axis })
            } else {
                None
            };
            self.hold_q = r.vec::<N>()?;
            self.last = if r.u8()? == 1 {
                Some((r.u64()?, r.u64()?, r.vec::<N>()?))
            } else {
                None
            };
            self.last_wrench_seq = r.u64()?;
            self.wrench_age = r.u64()? as u32;
            self.deadman_age = r.u64()? as u32;
            self.deadman_seen = r.u8()? != 0;
            self.trocar_over = r.u64()? as u32;
            self.last_command = if r.u8()? == 1 {
                Some(r.vec::<N>()?)
            } else {
                None
            };
            self.last_mode = match r.u8()? {
                0 => None,
                1 => Some(CommandMode::Position),
                2 => Some(CommandMode::Torque),
                3 => Some(CommandMode::Hold),
                4 => Some(CommandMode::Brake),
                _ => return Some(Err(SnapshotError::Code("command mode"))),
            };
            self.params.tool.payload.mass = r.f()?;
            self.params.tool.payload.com = Vector3::from(r.fs::<3>()?);
            self.pivot = if r.u8()? == 1 {
                Some(PivotCalibration::from_array(&r.fs::<16>()?))
            } else {
                None
            };
            self.sample_count = 0;
            self.law = match r.u8()? {
                0 => LawState::None,
                1 => {
                    let t = Vector3::from(r.fs::<3>()?);
                    let rot = quat(r.fs::<4>()?);
                    let velocity = Vector3::from(r.fs::<3>()?);
                    let q_cmd = r.vec::<N>()?;
                    LawState::Translate(TranslateState {
                        reference: Isometry3::from_parts(t.into(), rot),
                        velocity,
                        q_cmd,
                        bias: self.bias,
                    })
                }
                2 => {
                    let reference = read_reference(&mut r, version)?;
                    let q_cmd = r.vec::<N>()?;
                    let (alpha, depth_accel) = if version >= 3 {
                        (Vector3::from(r.fs::<3>()?), r.f()?)
                    } else {
                        (Vector3::zeros(), 0.0)
                    };
                    LawState::Command(CommandState {
                        reference,
                        q_cmd,
                        bias: self.bias,
                        alpha,
                        depth_accel,
                    })
                }
                3 => {
                    let reference = read_reference(&mut r, version)?;
                    // Before version 3 the feed-forward had no ramp (it was in full) and there
                    // was no observer.
                    let mut s = ServoState::<N> {
                        reference,
                        bias: self.bias,
                        feedforward_scale: 1.0,
                        qdd_cmd: SVector::zeros(),
                        qd_prev: SVector::zeros(),
                        disturbance: SVector::zeros(),
                        observer_primed: false,
                        alpha: Vector3::zeros(),
                        depth_accel: 0.0,
                    };
                    if version >= 3 {
                        s.feedforward_scale = r.f()?;
                        s.qdd_cmd = r.vec::<N>()?;
                        s.qd_prev = r.vec::<N>()?;
                        s.disturbance = r.vec::<N>()?;
                        s.observer_primed = r.u8()? != 0;
                        s.alpha = Vector3::from(r.fs::<3>()?);
                        s.depth_accel = r.f()?;
                    }
                    LawState::Servo(s)
                }
                _ => return Some(Err(SnapshotError::Code("law"))),
            };
            // A version 1 snapshot has no spike filter state: the next sample is accepted.
            (self.accepted, self.spike_run) = if version >= 2 {
                let accepted = if r.u8()? == 1 {
                    Some(Wrench::from_array(r.fs::<6>()?))
                } else {
                    None
                };
                (accepted, r.u64()? as u32)
            } else {
                (None, 0)
            };
            // Before version 3 the still test starts afresh.
            self.still = if version >= 3 {
                let speed = r.vec::<N>()?;
                let stats = r.fs::<12>()?;
                StillEstimate::from_parts(speed, &stats, r.u64()? as u32)
            } else {
                StillEstimate::default()
            };
            self.tare_pending = if version >= 3 {
                r.u64()?.checked_sub(1)
            } else {
                None
            };
            Some(Ok(()))
        })()
        .unwrap_or(Err(layout))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    use holder_model::{LoadOptions, load_str};
    use rcm_core::Chain;

    use crate::config::Loaded;

    const SERVO: &str = "[controller]\nlevel = \"servo\"\n";

    fn urdf(name: &str) -> String {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../models")
            .join(name);
        std::fs::read_to_string(path).unwrap()
    }

    fn build<const N: usize>(chain: Chain<N>, tool: rcm_core::ToolFrames) -> Controller<N> {
        let loaded = Loaded::from_str(SERVO, Path::new("t.toml")).unwrap();
        let (params, settings) = loaded.params(chain, tool).unwrap();
        Controller::new(params, settings)
    }

    /// The RA605-710, the 7-joint arm, and the 7-joint arm with an eighth joint on its flange
    /// (the most a log record carries, `holder_log::MAX_JOINTS`).
    fn arms() -> (Controller<6>, Controller<7>, Controller<8>) {
        let opts = LoadOptions::default();
        let six = load_str::<6>(&urdf("ra605_710.urdf"), &opts).unwrap();
        let seven = load_str::<7>(&urdf("arm7.urdf"), &opts).unwrap();
        let mut joints = [seven.chain.joints[6]; 8];
        joints[..7].copy_from_slice(&seven.chain.joints);
        joints[7].origin = Isometry3::identity();
        let eight = Chain {
            base: seven.chain.base,
            joints,
            gravity: seven.chain.gravity,
        };
        (
            build(six.chain, six.tool),
            build(seven.chain, seven.tool),
            build(eight, seven.tool),
        )
    }

    /// Every optional part of the state present, and the servo law running.
    fn fullest<const N: usize>(mut c: Controller<N>) -> Controller<N> {
        let q = SVector::<f64, N>::from_fn(|i, _| 0.1 * i as f64 - 0.3);
        let trocar = Trocar {
            point: Vector3::new(0.4, 0.1, 0.2),
            axis: nalgebra::Unit::new_normalize(Vector3::new(0.0, 0.1, -1.0)),
        };
        c.state = State::CoWorking;
        c.tared = true;
        c.trocar = Some(trocar);
        c.hold_q = q;
        c.last = Some((41, 41_000_000, q));
        c.last_command = Some(q);
        c.last_mode = Some(CommandMode::Torque);
        c.pivot = Some(PivotCalibration::new());
        c.accepted = Some(Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()));
        c.spike_run = 1;
        c.tare_pending = Some(7);
        c.law = LawState::Servo(ServoState::start(&c.params, &q, trocar, c.bias));
        c
    }

    fn len<const N: usize>(c: &Controller<N>) -> usize {
        c.snapshot(&mut [0; 4096]).unwrap()
    }

    /// The fullest snapshot is `snapshot_max_len` long, restores to the same bytes, and leaving
    /// out any optional part or running any other law makes it shorter.
    fn worst_case<const N: usize>(c: Controller<N>) -> usize {
        let full = fullest(c);
        let mut buf = [0; 4096];
        let n = full.snapshot(&mut buf).unwrap();
        assert_eq!(n, snapshot_max_len(N), "{N} joints");
        let mut copy = Controller::new(full.params, full.settings);
        copy.restore(&buf[..n]).unwrap();
        let mut again = [0; 4096];
        assert_eq!(copy.snapshot(&mut again), Ok(n));
        assert_eq!(buf[..n], again[..n]);

        let q = full.hold_q;
        let trocar = full.trocar.unwrap();
        let bias = full.bias;
        let laws = [
            LawState::None,
            LawState::Translate(TranslateState::start(&full.params, &q, bias)),
            LawState::Command(CommandState::start(&full.params, &q, trocar, bias)),
        ];
        for law in laws {
            let mut other = full.clone();
            other.law = law;
            assert!(len(&other) < n, "{N} joints, {law:?}");
        }
        let leave_out: [fn(&mut Controller<N>); 5] = [
            |c| c.trocar = None,
            |c| c.last = None,
            |c| c.last_command = None,
            |c| c.pivot = None,
            |c| c.accepted = None,
        ];
        for (k, leave) in leave_out.into_iter().enumerate() {
            let mut other = full.clone();
            leave(&mut other);
            assert!(len(&other) < n, "{N} joints, part {k} left out");
        }
        n
    }

    #[test]
    fn the_longest_snapshot_has_every_part_and_the_servo_law_and_fits_a_log_record() {
        let (six, seven, eight) = arms();
        assert_eq!(worst_case(six), 1094);
        assert_eq!(worst_case(seven), 1150);
        assert_eq!(worst_case(eight), 1206);
        assert_eq!(holder_log::MAX_JOINTS, 8);
        assert!(snapshot_max_len(holder_log::MAX_JOINTS) <= holder_log::SNAPSHOT_BYTES);
    }

    #[test]
    fn a_short_buffer_and_a_pending_identification_are_told_apart() {
        let full = fullest(arms().1);
        let n = len(&full);
        assert_eq!(
            full.snapshot(&mut vec![0; n - 1]),
            Err(NoSnapshot::TooSmall {
                needed: n,
                capacity: n - 1
            })
        );
        assert_eq!(
            full.snapshot(&mut [0; 8]),
            Err(NoSnapshot::TooSmall {
                needed: n,
                capacity: 8
            })
        );
        let mut identifying = full.clone();
        identifying.sample_count = 1;
        assert_eq!(
            identifying.snapshot(&mut [0; 4096]),
            Err(NoSnapshot::IdentificationPending)
        );
    }
}
