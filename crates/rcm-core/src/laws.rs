//! The three control laws of the holder, each a step function: a pure function of
//! (parameters, state, input) that either returns the new state and a joint command or an error
//! that leaves the state untouched.
//!
//! - [`translate_step`]: the paper's fixed-attitude experiment (section V): the surgeon's force
//!   moves the tool, the attitude is held. Used to bring the scope to the port before an RCM is
//!   registered. Output: a joint position command.
//! - [`command_step`]: the RCM at the command level (eq. 21) in RCM coordinates. The moment about
//!   the trocar perpendicular to the shaft drives the pivot rate, the moment along the shaft the
//!   roll, the axial force the insertion, each through the small-mass model; the lateral force at
//!   the trocar drives nothing (that is the projector `N_p`). The orientation is integrated on
//!   SO(3) by the exponential map; the pose reference puts the shaft through the trocar by
//!   construction; closed-loop differential IK from the last command gives the joint position
//!   command. Output: a joint position command.
//! - [`servo_step`]: the RCM at the servo level (eq. 22):
//!   `q_ddot = J_c+ (Lambda_c^-1 (K e + D e_dot) - Jdot_c q_dot) + (I - J_c+ J_c) xi_2`, with
//!   `Lambda_c = (J_c M^-1 J_c^T)^-1` the inertia at the port (2 x 2, kg), `K` the RCM stiffness
//!   (N/m) and `D = 2 zeta sqrt(K) Lambda_c^(1/2)` its damping (see [`ServoGains::rcm_stiffness`]),
//!   and `xi_2` the joint acceleration that tracks the same admittance's task reference (pivot,
//!   roll, insertion) through the task Jacobian and its own drift term, optionally in
//!   task-priority form `(J_t N_c)+`. Torques by inverse dynamics (eq. 9/15):
//!   `tau = RNEA(q, q_dot, q_ddot - d) + armature (q_ddot - d) - k_ext J_s^T w_ext`, where `d` is
//!   the joint-space disturbance observer's estimate ([`ServoGains::disturbance_filter`]),
//!   `w_ext` the external wrench on the tool (world axes, about the sensor origin) and `J_s` the
//!   Jacobian at the sensor origin: the robot's dynamics read `M q_ddot + h = tau + J_s^T w_ext`,
//!   so `k_ext = 1` cancels the measured external load and the arm follows the admittance.
//!   `w_ext` is the wrench as the admittance feels it: split along the shaft as the admittance
//!   splits it, the pivot and roll moments and the axial force each through the admittance's
//!   deadband (so a reading the admittance ignores, such as residual sensor bias, feeds no
//!   torque), the lateral force at the trocar in full (no deadband: what is not fed forward
//!   the RCM loop alone must resist), and ramped in
//!   linearly over [`ServoGains::feedforward_ramp`] after [`ServoState::start`] or
//!   [`ServoState::restart_feedforward`] (so enabling co-working after holding on the quiet
//!   reading does not step the torques). Output: a joint torque command.
//!
//! ## The payload's inertia, counted once
//! The load cell sits between the arm and the payload (bracket, scope, camera): it reads the
//! hand and the body wall less the force and moment that accelerate the payload. Both RCM laws
//! add that inertial wrench back ([`wrench::external_wrench_inertial`], scaled by
//! [`Params::payload_inertia_compensation`]) before the reading is used, so the admittance, the
//! feed-forward, the status and the port-force bounds see the external wrench alone.
//! - Servo level: the model's last link already carries the payload, so the inverse dynamics
//!   supplies its inertial force; the reading's inertial part fed forward again would count it
//!   twice, and the admittance, seeing the reading short of it, adds the tool's inertia about
//!   the trocar to the virtual mass (a configured 0.1 kg m^2 fitted 0.132 with a 1 kg tool,
//!   `tests/payload_inertia.rs`). The payload's accelerations are the reference's, as at the
//!   command level below: the arm tracks the reference, and with the external wrench fed
//!   forward it executes the reference's acceleration exactly. The joint accelerations the law
//!   commanded at its previous step would also contain the RCM and task loops' corrections,
//!   which the arm does not execute whenever something else acts on it (the feed-forward off,
//!   friction, a delay, saturation): fed back through the admittance they ran away (the RCM
//!   error reached 6 cm within 0.1 s under a 2 N push at the port with the feed-forward off),
//!   while the reference's acceleration is the admittance's own output. (The measured
//!   acceleration is too noisy on a real arm.) The same limit as at the command level applies.
//! - Command level: the arm follows the pose reference, so the payload's accelerations are the
//!   reference's, from the trocar kinematics: angular acceleration `alpha` (the change of the
//!   reference's `omega` over its last step), insertion acceleration, and with them the
//!   classical acceleration `alpha x r + w x (w x r) + 2 d_dot w x z + d_ddot z` of every point
//!   `r` from the trocar. The previous step's (stored in [`CommandState`]) are used: a position
//!   servo reaches the command issued at one step at the next at best, so that is what the
//!   reading reflects; zero at [`CommandState::start`]. (The previous command's joint
//!   accelerations would say the same plus the IK's corrections; the reference's need no
//!   Jacobian.) Without this the tool's own inertia about the trocar `I_t` (about 0.03 kg m^2
//!   for the 0.35 kg endoscope) adds to the rotational virtual mass `M`.
//!
//!   The floor. The arm reaches the reference late (its servo's lag, the position interface's
//!   latency), and the reading carries `-I_t alpha_arm`: a feedback of the reference's own
//!   acceleration, delayed, with the loop gain `I_t / M`. On a stiff position servo
//!   (computed torque at 250 rad/s, `tests/payload_inertia.rs`' plant, a 1 kg tool of
//!   `I_t` = 0.07 kg m^2) the admittance oscillates for `M` below about `I_t` with 1 to 2
//!   cycles of latency and below about 1.4 `I_t` with 3 to 8, compensated or not: a
//!   position-controlled arm cannot make the tool feel lighter than that. The compensation
//!   adds `+s I_t alpha_ref` one step late, which cancels the reading's term where the arm
//!   follows and doubles the loop where it does not; without a limit it moves the onset of
//!   oscillation up to `M` = 1.4 `I_t` (no latency) and 2 to 3 `I_t` (1 to 5 cycles). So the
//!   share `s` added back is limited per admittance coordinate to keep
//!   `(1 + s) I / M <= 0.8` ([`PAYLOAD_COMPENSATION_LOOP_GAIN`]): in full from `M >= 2.5 I`,
//!   not at all below `M = 1.25 I` (`I`: for the rotation, a bound on the payload's largest
//!   principal inertia about the trocar, [`payload_inertia_about_trocar`]; for the insertion,
//!   its mass); the velocity terms (`w x (w x r)`, `2 d_dot w x z`, `w x I w`) are always added
//!   back. With that limit the compensated holder
//!   was stable wherever the uncompensated one was (latency 0 to 8 cycles, servo at 80 and
//!   250 rad/s, `M` from 0.7 to 4 `I_t`). The hand feels `M + (1 - s) I_t`.
//!   [`payload_inertia_about_trocar`] gives (a bound on) `I_t` for a configuration check.
//! - The translation law ([`translate_step`]) subtracts the static weight only.
//!
//! ## The body wall's force at the trocar
//! The sensor sees the surgeon's hand and the body wall together, and the hand's height on the
//! shaft is unknown. The wall pushes at the trocar (no moment about it); a hand at the height
//! `h` above the trocar pushing laterally with `H` has the moment `-h z x H`, so every height
//! `h` in `[Limits::hand_min_height, h_sensor]` (`h_sensor`: the sensor origin's height above
//! the trocar along the shaft, from the pose at each step: the hand can hold nothing above the
//! sensor and still be measured) gives a wall force `W(h) = F_lat - (z x M_p) / h` consistent
//! with the reading ([`wrench::wall_force_bounds`]). [`Status::trocar_force`] is the least of
//! them: the force the wall exerts at least, whatever the hand's height, which is what a
//! port-force guard may fault on without false alarms from a hand off the grasp point. The
//! estimate that assumes the hand at [`Limits::grasp_point`] is reported beside it
//! ([`Status::trocar_force_at_grasp`]), and so is the largest consistent force
//! ([`Status::trocar_force_upper`]). Trocar force relief ([`Relief`]) moves the RCM only for the
//! least wall force consistent with the low-passed reading, so a misread hand can never drive it.
//!
//! Every law enforces the Cartesian speed limit at each named point (tool origin, scope tip, grasp
//! point), the joint limits and joint speed limits (no joint moves more than `q_dot_max dt` in one
//! step), a bound on `|q_cmd - q_meas|`, and the patient-side limits (insertion depth range,
//! pivot cone). Clamps are applied to the stored state, so they never cause a jump.
//!
//! ## Singularities
//! Condition numbers are taken on unit-consistent Jacobians: insertion and translation rows in
//! units of the scope's length (the tool's tip offset), so that radians compare with radians.
//! Near a singularity the RCM laws neither refuse nor let the arm run into it:
//! - from [`Limits::cond_slow`] the task's inverse (the servo law's `J_t N_c`, the command
//!   level's differential IK) is damped on a schedule ([`linalg::condition_damping`]: the damped
//!   system conditioned about `cond_slow`, bounded at the rank loss itself);
//! - the reference's motion is scaled so that the inverse condition approaches `1 / cond_stop`
//!   no faster than [`LIMIT_APPROACH_RATE`] times the room left (the servo law judges it at the
//!   reference's own joint positions, ahead of the arm by its tracking lag); motion that lowers
//!   the condition is never slowed;
//! - at the servo level, where the damped task no longer sees or damps the joint motion along
//!   its weak directions, that motion is damped as a redundant arm's self-motion is; the
//!   reference may lead the arm by at most `max_deviation` in any joint, and asks no joint for
//!   more than half its speed limit, so that a push held on turns the wrist round the
//!   singularity at bounded speed instead of winding up.
//!
//! Only a rank loss of the RCM constraint `J_c` itself (above [`Limits::cond_max`]), which no
//! task damping can stand in for, is refused (the arm holds), as is a singular Jacobian in the
//! translation law (which only flags [`FLAG_NEAR_SINGULAR`] from `cond_slow`). The servo law's
//! plain (not task-priority) form judges `J_t` alone and does not see the stacked rank loss.

use crate::chain::{Chain, ToolFrames};
use crate::dynamics;
use crate::error::CoreError;
use crate::kinematics::{self, Fk};
use crate::linalg::{self, PinvConfig};
use crate::mass_damper::Admittance;
use crate::rcm::{self, Shaft, Trocar};
use crate::wrench::{self, Wrench};
use nalgebra::{Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector2, Vector3};

/// Status flag: a Cartesian speed limit scaled the commanded motion down.
pub const FLAG_SPEED_LIMITED: u32 = 1 << 0;
/// Status flag: the insertion depth reached its minimum or maximum.
pub const FLAG_DEPTH_LIMITED: u32 = 1 << 1;
/// Status flag: the pivot reached the edge of its cone.
pub const FLAG_CONE_LIMITED: u32 = 1 << 2;
/// Status flag: a joint's step was clamped to `q_dot_max dt`.
pub const FLAG_JOINT_STEP_LIMITED: u32 = 1 << 3;
/// Status flag: `|q_cmd - q_meas|` was clamped.
pub const FLAG_DEVIATION_LIMITED: u32 = 1 << 4;
/// Status flag: a joint command was clamped into its position limits (minus margin).
pub const FLAG_JOINT_LIMITED: u32 = 1 << 5;
/// Status flag: a torque was clamped to the drive's effort limit.
pub const FLAG_TORQUE_SATURATED: u32 = 1 << 6;
/// Status flag: a measured joint speed exceeds its limit.
pub const FLAG_JOINT_SPEED: u32 = 1 << 7;
/// Status flag: trocar force relief moved the registered RCM this step.
pub const FLAG_RELIEVING: u32 = 1 << 9;
/// Status flag: near a singularity: the (length-scaled) condition number of the Jacobian the law
/// inverts is above [`Limits::cond_slow`], so that the RCM laws damp that inverse and slow motion
/// that raises the condition (the translation law only flags it).
pub const FLAG_NEAR_SINGULAR: u32 = 1 << 8;
/// Status flag: a joint approaching its position limit (minus margin) slowed the whole motion.
pub const FLAG_JOINT_APPROACH: u32 = 1 << 10;
/// Status flag: a joint bound slowed the task instead of clamping a joint: at the servo level
/// its acceleration or torque bound scaled the task term down, at the command level the step
/// or deviation bound slowed the reference. The RCM hold stays whole unless
/// [`FLAG_JOINT_STEP_LIMITED`] or [`FLAG_TORQUE_SATURATED`] is raised with it (the hold alone
/// did not fit and was clamped).
pub const FLAG_TASK_SCALED: u32 = 1 << 11;

/// The largest loop gain `(1 + s) I / M` that the payload's inertia compensation may leave the
/// admittance (both RCM laws), `I` the payload's inertia along the admittance's coordinate (a
/// bound on its largest principal inertia about the trocar, or its mass for insertion), `M` the
/// virtual mass there and `s` the share of the inertial wrench added back: so
/// `s = clamp(0.8 M / I - 1, 0, 1)` (see the module docs; full compensation from `M >= 2.5 I`,
/// none below `M = 1.25 I`).
pub const PAYLOAD_COMPENSATION_LOOP_GAIN: f64 = 0.8;

/// Rate (1/s) at which the reference may approach a patient-side limit, per unit of room left:
/// the approach slows exponentially with a 0.2 s time constant.
pub const LIMIT_APPROACH_RATE: f64 = 5.0;

/// Cartesian, joint and patient-side limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Speed limit at the tool origin, m/s (the paper's 0.5 m/s).
    pub tool_speed: f64,
    /// Speed limit at the scope tip, m/s (inside the patient: well below the tool limit).
    pub tip_speed: f64,
    /// Speed limit at the grasp point, m/s.
    pub grasp_speed: f64,
    /// Where the surgeon holds the holder, in the tool frame, m (default: on the shaft 0.12 m
    /// past the tool origin, above the port). It names the point of the grasp speed limit, and
    /// the hand's assumed height in [`Status::trocar_force_at_grasp`] (the guard's figure,
    /// [`Status::trocar_force`], does not assume it).
    pub grasp_point: Vector3<f64>,
    /// The lowest height above the trocar, along the shaft, at which the surgeon's hand may push
    /// the tool, m (default 0.03: the hand is outside the patient, above the port). The highest
    /// is the sensor origin's height, from the pose at each step. Finite and > 0.
    pub hand_min_height: f64,
    /// Minimum insertion depth (tip past the trocar), m: the tip never leaves through the port.
    pub depth_min: f64,
    /// Maximum insertion depth, m.
    pub depth_max: f64,
    /// Largest angle between the shaft and the axis registered with the trocar, rad.
    pub pivot_cone: f64,
    /// Fraction of each joint's velocity limit a command may use, (0, 1].
    pub joint_speed_scale: f64,
    /// Largest `|q_cmd - q_meas|` per joint, rad (or m).
    pub max_deviation: f64,
    /// Distance kept from each joint position limit by the command, rad (or m).
    pub joint_margin: f64,
    /// Condition-number guard of the Jacobians whose rank loss no damping can stand in for:
    /// the servo level's RCM constraint `J_c` and the translation law's Jacobian; above it the
    /// step refuses (the arm holds). The RCM laws' task Jacobians are damped instead (see
    /// [`Limits::cond_slow`]).
    pub cond_max: f64,
    /// Condition number of an RCM law's task Jacobian (length-scaled: insertion and translation
    /// in units of the scope's length, the tool's tip offset) from which its inverse is damped,
    /// so that the damped one is conditioned no worse than this (damped least squares on a
    /// schedule: no damping below, the damping growing as the smallest singular value falls),
    /// and from which motion that raises the condition slows (it approaches
    /// [`Limits::cond_stop`] ever more slowly). On the RA605-710 the wrist singularity (joint 5
    /// at 0) is the nearest: at the servo level 25 lies about 14 degrees from it, at the command
    /// level (the whole tool Jacobian) about 29.
    pub cond_slow: f64,
    /// Condition number that motion raising it approaches ever more slowly: its inverse, the
    /// distance from the singularity, falls no faster than [`LIMIT_APPROACH_RATE`] times the
    /// room left above `1 / cond_stop`, so the holder stops short of it and can always be
    /// pushed back out. At 100, about 4 degrees from the RA605-710's wrist singularity at the
    /// servo level and 7 at the command level (`tests/laws.rs` measures both).
    pub cond_stop: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            tool_speed: 0.5,
            tip_speed: 0.05,
            grasp_speed: 0.25,
            grasp_point: Vector3::new(0.0, 0.0, 0.12),
            hand_min_height: 0.03,
            depth_min: 0.02,
            depth_max: 0.25,
            pivot_cone: core::f64::consts::FRAC_PI_3,
            joint_speed_scale: 1.0,
            max_deviation: 0.05,
            joint_margin: 0.02,
            cond_max: 1.0e4,
            cond_slow: 25.0,
            cond_stop: 100.0,
        }
    }
}

/// Trocar force relief: the registered RCM yields slowly toward where the body wall pushes the
/// shaft, so a misregistered or shifting port does not keep loading the patient's tissue.
///
/// The wall pushes the shaft toward its rest point with a force `F`; with a wall stiffness `k`,
/// the rest point is `F / k` away. `F` is the least wall force consistent with the low-passed reading for
/// any hand height ([`trocar_force_bounds`]): relief moves the RCM only as far as the wall is
/// sure to push, so a hand anywhere on the shaft, alone, moves it not at all. The
/// RCM moves toward it at `rate` (1/s) times that offset, at most `speed` (m/s), and never more
/// than `max_offset` (m) from where it was registered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relief {
    /// First-order rate toward the wall's rest point, 1/s (0 switches relief off).
    pub rate: f64,
    /// Largest speed of the RCM, m/s.
    pub speed: f64,
    /// Largest distance from the registered point, m.
    pub max_offset: f64,
    /// Estimated lateral stiffness of the body wall, N/m.
    pub wall_stiffness: f64,
    /// Time constant of the low-pass filter on the reading relief acts on (the lateral force
    /// and the pivot moment at the trocar, before the least wall force is taken), s (> 0).
    /// Relief moves the RCM, the moving RCM accelerates the tool, and the tool's inertia reads
    /// as force at the sensor: unfiltered, that loop's gain per cycle is
    /// `rate / wall_stiffness * m_tool / dt`, about 10 at 8/s with a 0.6 kg tool, and it
    /// oscillates. 0.05 s takes it under 0.2 while the relief itself (0.125 s at 8/s) is
    /// slower still.
    pub filter: f64,
    /// Filtered wall force (the least consistent with the reading) below which relief does
    /// not act, N (>= 0); above it relief yields by the excess only. Above the estimate's own
    /// error in ordinary use (pushes, bumps and inertia: up to 0.9 N while the true wall force
    /// stays under 0.5 N, measured in `holder compare`), so relief never follows an error.
    pub deadband: f64,
}

impl Default for Relief {
    /// Off (`rate` 0): moving the registered RCM is left to the configuration. Relief acts only
    /// on the least wall force consistent with the reading, so a hand alone never moves the RCM;
    /// a hand pushing while the wall pushes can make it yield to less than the wall's whole
    /// force, never more. Switched on with
    /// `rate` = 8/s, a 9 N port force (18 mm at 0.5 N/mm) falls below 0.2 N in 0.7 s without a
    /// deadband, and to just under the default 1 N deadband with it; 60 mm/s
    /// keeps the RCM slower than a surgeon's hand; 20 mm bounds it (the misalignment above which
    /// port forces become damaging).
    fn default() -> Self {
        Self {
            rate: 0.0,
            speed: 0.06,
            max_offset: 0.02,
            wall_stiffness: 500.0,
            filter: 0.05,
            deadband: 1.0,
        }
    }
}

/// Closed-loop differential IK settings (command level and translate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkParams {
    /// Fraction of the remaining pose error corrected per step, (0, 1].
    pub gain: f64,
    /// Damping of the pseudoinverse's range-space term, in the length-scaled units of the
    /// tool's Jacobian (rad, and m divided by the scope's length); the schedule of
    /// [`Limits::cond_slow`] adds to it near a singularity.
    pub damping: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        Self {
            gain: 0.5,
            damping: 1e-4,
        }
    }
}

/// Gains of the servo-level law (eq. 22): the RCM hold in physical units, the task's tracking
/// loops (each pair a second-order loop `s^2 + kd s + kp`), the feed-forward and the
/// disturbance observer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoGains {
    /// RCM stiffness at the port `K`, N/m (default 500). The law commands
    /// `e_ddot = -Lambda_c^-1 (K e + D e_dot)` with `Lambda_c = (J_c M^-1 J_c^T)^-1` the inertia
    /// at the port (2 x 2; on the shipped RA605-710 model with its endoscope 0.27 to 0.84 kg with
    /// the tip 8 cm past the trocar, down to 0.20 kg at 2 cm; `M` with the
    /// armature) and `D = 2 zeta sqrt(K) Lambda_c^(1/2)`, so a lateral force `f` at the port
    /// that is not fed forward meets `Lambda_c e_ddot + D e_dot + K e = -f`: a spring of `K`
    /// N/m, damped with the ratio `zeta` along both principal directions of `Lambda_c`, and a
    /// static deflection `|f| / K` (below the disturbance observer's bandwidth the observer
    /// takes even that away, see [`ServoGains::disturbance_filter`]). The acceleration gains are
    /// derived, not configured ([`ServoGains::rcm_acceleration_gains`]): along a principal
    /// inertia `lambda`, `K / lambda` (1/s^2) and `2 zeta sqrt(K / lambda)` (1/s).
    ///
    /// The default, 800 N/m with `zeta = 1` (above the body wall's 500 N/m, so the port, not the
    /// patient, takes most of a lateral load): at a port inertia of 0.27 kg, 2960 1/s^2 (`w_n`
    /// = 54 rad/s) and 109 1/s; at 0.19 kg (the lightest seen, on the test model), 4210 1/s^2
    /// (65 rad/s) and 130 1/s; at 0.66 kg, 1210 1/s^2 (35 rad/s) and 70 1/s. The loop
    /// `(D s + K) / (lambda s^2)` with `zeta = 1` crosses over at `sqrt(2 + sqrt 5) w_n`, 134
    /// rad/s at 0.19 kg, with 76 degrees of phase margin; two cycles of torque delay at 1 kHz
    /// plus the zero-order hold's half cycle (2.5 ms) take 19 degrees of it, three cycles 27.
    /// On holder-sim's realistic plant (joint friction, model error, two cycles of delay) it
    /// keeps the true RCM error of the pushes under 0.45 mm, where 500 N/m left 0.61 mm.
    /// Checked on the rigid-body plant with friction and a mass error (`tests/disturbance.rs`):
    /// with the disturbance observer the law holds with up to 3 cycles of torque delay, without
    /// it up to 5. From 900 N/m the observer's estimate starts to ripple there with 2 cycles (a
    /// friction limit cycle of 0.1 rad/s^2), and 2000 N/m (`w_n` = 102 rad/s at 0.19 kg, 46
    /// degrees left after 2.5 ms on paper) oscillated: the observer and the payload's inertia
    /// compensation, which both compare what the arm does with what was commanded a step
    /// earlier, take more phase under a delay than the loop alone. (The former fixed 900 1/s^2
    /// and 60 1/s gave 240 to 600 N/m depending on the pose.) Finite and > 0.
    pub rcm_stiffness: f64,
    /// Damping ratio `zeta` of the RCM hold (default 1, critical), dimensionless; finite and
    /// >= 0.
    pub rcm_damping_ratio: f64,
    /// Orientation tracking stiffness, 1/s^2.
    pub kp_rot: f64,
    /// Orientation tracking damping, 1/s.
    pub kd_rot: f64,
    /// Insertion tracking stiffness, 1/s^2.
    pub kp_depth: f64,
    /// Insertion tracking damping, 1/s.
    pub kd_depth: f64,
    /// Use the drift term `Jdot q_dot` (true is the exact law; false for comparison).
    pub drift_correction: bool,
    /// Task-priority form `(J_t N_c)+` for `xi_2` instead of `J_t+`.
    pub task_priority: bool,
    /// Fraction of the external wrench cancelled by the torques, [0, 1]. The wrench is the one
    /// the admittance feels (the pivot, roll and axial parts through their deadbands, the
    /// lateral force at the trocar in full; see the module docs).
    pub external_feedforward: f64,
    /// Time over which the external-wrench feed-forward ramps in linearly from zero after
    /// [`ServoState::start`] or [`ServoState::restart_feedforward`], s (default 0.2; 0 = no
    /// ramp, full at once). Finite and >= 0.
    pub feedforward_ramp: f64,
    /// Time constant `T` of the joint-space disturbance observer, s (default 0.02; 0 = off).
    ///
    /// Per joint, `d = low-pass(q_ddot_meas - q_ddot_applied)` (rad/s^2), with
    /// `q_ddot_meas = (q_dot - q_dot_prev) / dt` over the last step and
    /// `q_ddot_applied = q_ddot_cmd_prev - d_prev` what the inverse dynamics was fed there; by
    /// backward Euler, `d += dt / (T + dt) (q_ddot_meas - q_ddot_cmd_prev)`: the integral of the
    /// acceleration error, so a constant disturbance (joint friction, a mass error of the model,
    /// an external load not fed forward) leaves no steady RCM or tracking error. `d` is clamped
    /// per joint to `+-max_joint_accel` (anti-windup), and the inverse dynamics is fed
    /// `q_ddot - d`. Its state lives in [`ServoState`]; the first step after
    /// [`ServoState::start`] has no measured acceleration yet and leaves `d` at zero.
    /// Below the bandwidth `1/T` the observer holds the RCM against any such load, so the
    /// [`ServoGains::rcm_stiffness`] is the port's stiffness above it. It assumes the
    /// acceleration measured over a step is the one the inverse dynamics was asked for at the
    /// step before: with a torque delay of `D` cycles it reads the change of the command over
    /// `D` steps as a disturbance too, which costs phase in the RCM loop (on the test plant it
    /// held with up to 3 cycles at the default stiffness and oscillated with 4). Finite and
    /// >= 0.
    pub disturbance_filter: f64,
    /// Joint damping in the null space left by both tasks, 1/s (only a redundant arm has one).
    pub null_damping: f64,
    /// Largest joint acceleration commanded, rad/s^2 (also the disturbance observer's clamp).
    pub max_joint_accel: f64,
}

impl Default for ServoGains {
    fn default() -> Self {
        Self {
            rcm_stiffness: 800.0,
            rcm_damping_ratio: 1.0,
            kp_rot: 400.0,
            kd_rot: 40.0,
            kp_depth: 400.0,
            kd_depth: 40.0,
            drift_correction: true,
            task_priority: true,
            external_feedforward: 1.0,
            feedforward_ramp: 0.2,
            disturbance_filter: 0.02,
            null_damping: 10.0,
            max_joint_accel: 50.0,
        }
    }
}

impl ServoGains {
    /// The RCM loop's acceleration gains along a principal direction of the port inertia
    /// `lambda` (kg): `(K / lambda, 2 zeta sqrt(K / lambda))` in 1/s^2 and 1/s (derived from
    /// [`ServoGains::rcm_stiffness`] and [`ServoGains::rcm_damping_ratio`], for display; see
    /// [`rcm_port_inertia`] for `lambda`). Non-positive `lambda` gives infinite gains.
    pub fn rcm_acceleration_gains(&self, lambda: f64) -> (f64, f64) {
        let kp = if lambda > 0.0 {
            self.rcm_stiffness / lambda
        } else {
            f64::INFINITY
        };
        (
            kp,
            2.0 * self.rcm_damping_ratio * nalgebra::ComplexField::sqrt(kp),
        )
    }
}

/// Everything a law needs that does not change while it runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params<const N: usize> {
    /// The robot model.
    pub chain: Chain<N>,
    /// The tool frames and the payload the sensor carries.
    pub tool: ToolFrames,
    /// The small-mass model and its deadbands.
    pub admittance: Admittance,
    /// Cartesian, joint and patient-side limits.
    pub limits: Limits,
    /// Differential IK settings.
    pub ik: IkParams,
    /// Servo-level gains.
    pub servo: ServoGains,
    /// Trocar force relief.
    pub relief: Relief,
    /// Fraction, [0, 1], of the payload's modelled inertial wrench that the RCM laws add back to
    /// the reading before using it (default 1: the payload's inertia is counted once; 0: only
    /// its static weight is subtracted, the earlier behaviour, for comparison). See the module
    /// docs; at the command level the share is further limited by
    /// [`PAYLOAD_COMPENSATION_LOOP_GAIN`].
    pub payload_inertia_compensation: f64,
}

impl<const N: usize> Params<N> {
    /// Parameters with default limits and gains.
    pub fn new(chain: Chain<N>, tool: ToolFrames, admittance: Admittance) -> Self {
        Self {
            chain,
            tool,
            admittance,
            limits: Limits::default(),
            ik: IkParams::default(),
            servo: ServoGains::default(),
            relief: Relief::default(),
            payload_inertia_compensation: 1.0,
        }
    }

    /// The largest bound on the payload's inertia about the trocar over the insertion depth
    /// range (the bound the laws compare the rotational virtual mass with, see
    /// [`payload_inertia_about_trocar`]), kg m^2: the trocar on the tool's axis `depth` short of
    /// the tip, at either end of the range (the bound is convex in the depth).
    pub fn payload_inertia_floor(&self) -> f64 {
        let t = &self.tool;
        let com = t.sensor * nalgebra::Point3::from(t.payload.com);
        let about = |depth: f64| {
            let trocar = t.tool * nalgebra::Point3::new(0.0, 0.0, t.tip_offset - depth);
            inertia_about(&t.payload, &(com - trocar))
        };
        about(self.limits.depth_min).max(about(self.limits.depth_max))
    }

    /// Check the parameters once, at construction, so that no step has to.
    pub fn validate(&self) -> Result<(), CoreError> {
        let l = &self.limits;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(l.tool_speed) || !positive(l.tip_speed) || !positive(l.grasp_speed) {
            return Err(CoreError::InvalidParameter("speed limit"));
        }
        if !(l.depth_min.is_finite() && l.depth_max.is_finite() && l.depth_min < l.depth_max) {
            return Err(CoreError::InvalidParameter("insertion depth range"));
        }
        if !positive(l.pivot_cone) || !positive(l.max_deviation) || !positive(l.cond_max) {
            return Err(CoreError::InvalidParameter("limits"));
        }
        // The task's length scale (`task_length`): a scope at least as long as its deepest
        // insertion.
        if !(self.tool.tip_offset.is_finite() && self.tool.tip_offset > l.depth_max) {
            return Err(CoreError::InvalidParameter("tool tip offset"));
        }
        if !(l.cond_slow >= 1.0 && l.cond_slow < l.cond_stop && l.cond_stop.is_finite()) {
            return Err(CoreError::InvalidParameter("cond_slow, cond_stop"));
        }
        if !(positive(l.joint_speed_scale) && l.joint_speed_scale <= 1.0) {
            return Err(CoreError::InvalidParameter("joint_speed_scale"));
        }
        if !(l.joint_margin.is_finite() && l.joint_margin >= 0.0) {
            return Err(CoreError::InvalidParameter("joint_margin"));
        }
        if !positive(l.hand_min_height) {
            return Err(CoreError::InvalidParameter("hand_min_height"));
        }
        let r = &self.relief;
        if !(r.rate.is_finite()
            && r.rate >= 0.0
            && positive(r.speed)
            && positive(r.max_offset)
            && positive(r.wall_stiffness)
            && positive(r.filter)
            && r.deadband.is_finite()
            && r.deadband >= 0.0)
        {
            return Err(CoreError::InvalidParameter("relief"));
        }
        if !(positive(self.ik.gain) && self.ik.gain <= 1.0 && self.ik.damping >= 0.0) {
            return Err(CoreError::InvalidParameter("ik"));
        }

        let g = &self.servo;
        let gains = [
            g.rcm_damping_ratio,
            g.kp_rot,
            g.kd_rot,
            g.kp_depth,
            g.kd_depth,
        ];
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if !gains.iter().all(|k| non_negative(*k))
            || !positive(g.rcm_stiffness)
            || !(0.0..=1.0).contains(&g.external_feedforward)
            || !non_negative(g.feedforward_ramp)
            || !non_negative(g.disturbance_filter)
            || !non_negative(g.null_damping)
            || !positive(g.max_joint_accel)
        {
            return Err(CoreError::InvalidParameter("servo gains"));
        }
        if !(0.0..=1.0).contains(&self.payload_inertia_compensation) {
            return Err(CoreError::InvalidParameter("payload_inertia_compensation"));
        }
        for j in &self.chain.joints {
            if !(positive(j.velocity) && j.lower <= j.upper && positive(j.effort)) {
                return Err(CoreError::InvalidParameter("joint limits"));
            }
        }
        Ok(())
    }
}

/// One control cycle's measurements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Input<const N: usize> {
    /// Measured joint positions, rad (m).
    pub q: SVector<f64, N>,
    /// Measured joint velocities, rad/s (m/s).
    pub qd: SVector<f64, N>,
    /// The load cell's raw reading (sensor frame, ATI convention), N and N m.
    pub wrench: Wrench,
    /// Time since the previous step, s.
    pub dt: f64,
}

/// Which joint command a law produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandMode {
    /// Track `q` (with velocity feed-forward `qd`) with the robot's position servo.
    Position,
    /// Apply the torques `tau`.
    Torque,
}

/// A joint command and what the law saw while computing it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Output<const N: usize> {
    /// Position or torque mode.
    pub mode: CommandMode,
    /// Joint position command (position mode; the measured position in torque mode), rad.
    pub q: SVector<f64, N>,
    /// Joint velocity feed-forward, rad/s.
    pub qd: SVector<f64, N>,
    /// Joint torques (torque mode; zero in position mode), N m.
    pub tau: SVector<f64, N>,
    /// Status of the step.
    pub status: Status,
}

/// What a step measured and which limits acted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Status {
    /// RCM error vector `X^T (p_r - p_s)` at the measured pose, m (zero in translate).
    pub rcm_error: Vector2<f64>,
    /// Insertion depth at the measured pose, m.
    pub depth: f64,
    /// Pivot angle from the registered axis at the measured pose, rad.
    pub pivot_angle: f64,
    /// Largest condition number among the Jacobians inverted this step.
    pub condition: f64,
    /// The external wrench on the tool, world axes, moments about the trocar (translate: about
    /// the tool origin), N and N m.
    pub external: Wrench,
    /// The least body-wall force at the trocar consistent with the reading for a hand anywhere
    /// in its height range, N (see the module docs): the wall pushes at least this hard. The
    /// figure a port-force guard faults on. Zero in translate.
    pub trocar_force: f64,
    /// The body-wall force at the trocar if the hand is at [`Limits::grasp_point`], N (the
    /// single estimate of [`trocar_force_estimate`]; wrong when the hand is elsewhere).
    pub trocar_force_at_grasp: f64,
    /// The largest body-wall force consistent with the reading, N (the upper bound matching
    /// `trocar_force`).
    pub trocar_force_upper: f64,
    /// Commanded speed of the tool origin, m/s.
    pub tool_speed: f64,
    /// Commanded speed of the scope tip, m/s.
    pub tip_speed: f64,
    /// `FLAG_*` bits.
    pub flags: u32,
}

impl Status {
    /// The RCM error magnitude, m.
    pub fn rcm_error_norm(&self) -> f64 {
        rcm::rcm_error_norm(&self.rcm_error)
    }

    fn empty() -> Self {
        Self {
            rcm_error: Vector2::zeros(),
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
}

/// The tool frame's world pose at configuration `fk`.
#[inline]
fn tool_pose<const N: usize>(fk: &Fk<N>, tool: &ToolFrames) -> Isometry3<f64> {
    fk.frame(&tool.tool)
}

/// Reject non-finite measurements and joints beyond their limits.
fn check_input<const N: usize>(chain: &Chain<N>, input: &Input<N>) -> Result<(), CoreError> {
    if !input.q.iter().all(|x| x.is_finite()) {
        return Err(CoreError::NonFinite("joint positions"));
    }
    if !input.qd.iter().all(|x| x.is_finite()) {
        return Err(CoreError::NonFinite("joint velocities"));
    }
    if !input.wrench.is_finite() {
        return Err(CoreError::NonFinite("wrench"));
    }
    if !(input.dt.is_finite() && input.dt > 0.0) {
        return Err(CoreError::InvalidParameter("dt"));
    }
    for (i, j) in chain.joints.iter().enumerate() {
        if input.q[i] < j.lower || input.q[i] > j.upper {
            return Err(CoreError::JointLimit(i));
        }
    }
    Ok(())
}

/// The external wrench on the tool in world axes, moments about `point`: the raw reading minus
/// the daemon's bias and the payload's modelled weight, rotated out of the sensor frame.
pub fn external_wrench_world<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    measured: &Wrench,
    bias: &Wrench,
    point: &Vector3<f64>,
) -> Wrench {
    let sensor = fk.frame(&params.tool.sensor);
    let ext = wrench::external_wrench(
        measured,
        bias,
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    );
    wrench::to_world_about(&ext, &sensor, point)
}

/// [`external_wrench_world`] on a moving tool: the fraction `share` of the payload's inertial
/// wrench (the force and moment that accelerate it, which the reading lacks) added back, the
/// payload moving with the last link's `motion` (world; its time derivatives at the joint
/// accelerations the payload has, e.g. [`trocar_motion`]'s). `share = 0` is
/// [`external_wrench_world`]; `share = 1` is [`wrench::external_wrench_inertial`] in the world.
pub fn external_wrench_world_moving<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    measured: &Wrench,
    bias: &Wrench,
    point: &Vector3<f64>,
    motion: &kinematics::Motion,
    share: f64,
) -> Wrench {
    let sensor = fk.frame(&params.tool.sensor);
    let ext = *measured - *bias - payload_reading(params, &sensor, motion, share);
    wrench::to_world_about(&ext, &sensor, point)
}

/// What the payload alone makes the sensor read (sensor frame, about its origin) as the laws
/// model it: its weight less the share `share` of the force and moment that accelerate it in
/// the motion `motion`. The share 1 is [`wrench::payload_inertial_wrench`] itself, the share 0
/// [`wrench::payload_wrench`]. `sensor` is the sensor frame's world pose.
fn payload_reading<const N: usize>(
    params: &Params<N>,
    sensor: &Isometry3<f64>,
    motion: &kinematics::Motion,
    share: f64,
) -> Wrench {
    let (payload, g) = (&params.tool.payload, &params.chain.gravity);
    let still = wrench::payload_wrench(payload, &sensor.rotation, g);
    if share == 0.0 {
        return still;
    }
    let moving = wrench::payload_inertial_wrench(
        payload,
        &sensor.rotation,
        g,
        &motion.acceleration(&sensor.translation.vector),
        &motion.w,
        &motion.wdot,
    );
    if share == 1.0 {
        return moving;
    }
    let inertial = still - moving;
    Wrench::new(
        still.force - inertial.force * share,
        still.torque - inertial.torque * share,
    )
}

/// The raw reading that would mean "no external wrench" at `q` with the payload at rest: the
/// bias plus the payload's weight. Feeding it to a law holds the reference still (the holding
/// state: stiff, RCM locked) through the very code path that co-working uses, so switching
/// between them is bumpless. The RCM laws count the payload's inertia too (see the module
/// docs): for them, [`CommandState::quiet_reading`] and [`ServoState::quiet_reading`] give the
/// reading that means no external wrench while the payload moves (this one would read the
/// payload's inertial wrench as an external one); at rest all three agree.
pub fn quiet_reading<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    bias: &Wrench,
) -> Wrench {
    let fk = kinematics::forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    wrench::payload_wrench(
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    ) + *bias
}

/// The daemon-side tare at a still configuration `q`: the bias to subtract from later readings.
pub fn tare<const N: usize>(params: &Params<N>, q: &SVector<f64, N>, measured: &Wrench) -> Wrench {
    let fk = kinematics::forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    wrench::tare(
        measured,
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    )
}

/// Clamp a joint position command: the step from the previous command, the joint limits and the
/// distance from the measured position. Returns the clamped command and the flags raised.
fn bound_command<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    q_new: &SVector<f64, N>,
    q_meas: &SVector<f64, N>,
    dt: f64,
) -> (SVector<f64, N>, u32) {
    let l = &params.limits;
    let mut flags = 0;
    let mut q = *q_new;
    for i in 0..N {
        let j = &params.chain.joints[i];
        let max_step = j.velocity * l.joint_speed_scale * dt;
        let step = q[i] - q_prev[i];
        if step.abs() > max_step {
            q[i] = q_prev[i] + max_step.copysign(step);
            flags |= FLAG_JOINT_STEP_LIMITED;
        }
        let dev = q[i] - q_meas[i];
        if dev.abs() > l.max_deviation {
            q[i] = q_meas[i] + l.max_deviation.copysign(dev);
            flags |= FLAG_DEVIATION_LIMITED;
        }
        let lo = j.lower + l.joint_margin;
        let hi = j.upper - l.joint_margin;
        if lo <= hi && (q[i] < lo || q[i] > hi) {
            // Never step further than the speed limit allows, even to get back inside.
            let target = q[i].clamp(lo, hi);
            let back = target - q_prev[i];
            q[i] = if back.abs() > max_step {
                q_prev[i] + max_step.copysign(back)
            } else {
                target
            };
            flags |= FLAG_JOINT_LIMITED;
        }
    }
    (q, flags)
}

/// The bounds on a position command's step from `q_prev` that [`bound_command`] enforces: the
/// joint speed limit over one step and the largest distance from the measured `q_meas`.
fn step_bounds<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    q_meas: &SVector<f64, N>,
    dt: f64,
) -> (SVector<f64, N>, SVector<f64, N>) {
    let l = &params.limits;
    let (mut lo, mut hi) = (SVector::zeros(), SVector::zeros());
    for i in 0..N {
        let max_step = params.chain.joints[i].velocity * l.joint_speed_scale * dt;
        let below = q_meas[i] - l.max_deviation - q_prev[i];
        let above = q_meas[i] + l.max_deviation - q_prev[i];
        // Where the two intervals do not meet, `bound_command` ends at the deviation bound
        // (it clamps the deviation last): so does this.
        (lo[i], hi[i]) = if below > max_step {
            (below, below)
        } else if above < -max_step {
            (above, above)
        } else {
            ((-max_step).max(below), max_step.min(above))
        };
    }
    (lo, hi)
}

/// The factor (0 to 1) by which joint velocities `v` (rad/s or m/s) at positions `q` must be
/// scaled so that no joint approaches its stop line (its position limit less the margin and
/// `clearance`) faster than `LIMIT_APPROACH_RATE` times the room it has left. Scaling every
/// joint alike keeps the motion's direction, so an RCM-consistent motion stays RCM-consistent:
/// the holder slows to a stop at the edge of its reach, as at the pivot cone, instead of running
/// into the limit. Joints moving away from their limits never slow anything down.
fn joint_approach_scale<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    v: &SVector<f64, N>,
    clearance: f64,
) -> f64 {
    let l = &params.limits;
    let mut scale: f64 = 1.0;
    for i in 0..N {
        let j = &params.chain.joints[i];
        let inset = l.joint_margin + clearance;
        let room = if v[i] > 0.0 {
            j.upper - inset - q[i]
        } else {
            q[i] - (j.lower + inset)
        };
        let allowed = LIMIT_APPROACH_RATE * room.max(0.0);
        let speed = v[i].abs();
        if speed > allowed {
            scale = scale.min(allowed / speed);
        }
    }
    scale
}

/// Whether the joint speeds the reference asks for, at most `speed` in any joint, could slow
/// the servo law's reference: some joint close enough to its stop line (as in
/// [`joint_approach_scale`]) that the approach could bind, room below
/// `speed / LIMIT_APPROACH_RATE`, or `speed` above [`REFERENCE_SPEED_SHARE`] of some joint's
/// speed limit. The servo law then judges the reference's own joint speeds even while the arm,
/// lagging behind the reference, is still slow; where neither holds, those speeds cannot slow
/// the reference and need not be solved for.
fn reference_speeds_could_bind<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    clearance: f64,
    speed: f64,
) -> bool {
    let l = &params.limits;
    let share = REFERENCE_SPEED_SHARE * l.joint_speed_scale;
    (0..N).any(|i| {
        let j = &params.chain.joints[i];
        let inset = l.joint_margin + clearance;
        let room = (j.upper - inset - q[i]).min(q[i] - (j.lower + inset));
        !(room * LIMIT_APPROACH_RATE >= speed && share * j.velocity >= speed)
    })
}

/// The servo law's stop line lies this fraction of the joint margin inside the margin: the
/// servo level measures its joints instead of commanding them, and an arm that follows its
/// reference to a stop may settle a little past it; past the margin is a fault.
const SERVO_STOP_CLEARANCE: f64 = 0.5;

/// The step from `q_prev` to `q_new` scaled once more if it still approaches a limit too fast:
/// solved again for part of the reference, a redundant arm's least-norm step can move a joint
/// that the first solution did not.
fn approach_bound<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    q_new: &SVector<f64, N>,
    dt: f64,
) -> SVector<f64, N> {
    let s = joint_approach_scale(params, q_prev, &((q_new - q_prev) / dt), 0.0);
    if s < 1.0 {
        q_prev + (q_new - q_prev) * s
    } else {
        *q_new
    }
}

impl RcmReference {
    /// The reference's task rates: angular velocity (rad/s) and insertion rate (m/s).
    fn task_rates(&self) -> nalgebra::Vector4<f64> {
        nalgebra::Vector4::new(self.omega.x, self.omega.y, self.omega.z, self.depth_rate)
    }

    /// The reference `s` (0 to 1) of the way from `self` to `next`: orientation and depth
    /// interpolated, rates scaled by `s`; the rest (trocar, hold pose) is `next`'s.
    fn part_way(&self, next: &RcmReference, s: f64) -> RcmReference {
        RcmReference {
            rotation: self.rotation.slerp(&next.rotation, s),
            depth: self.depth + (next.depth - self.depth) * s,
            omega: next.omega * s,
            depth_rate: next.depth_rate * s,
            ..*next
        }
    }
}

/// How a differential IK step meets a singularity: [`Singularity::Damp`] (the RCM laws) damps
/// its inverse on the schedule of [`Limits::cond_slow`] and never refuses;
/// [`Singularity::Refuse`] (the translation law) refuses above [`Limits::cond_max`].
#[derive(Clone, Copy, Debug, PartialEq)]
enum Singularity {
    Damp,
    Refuse,
}

/// One closed-loop differential IK step from the previous command: the reference's motion over
/// this step (from `previous` to `target`, as a pose error), plus the fraction `gain` of the
/// residual between the previous reference and where the previous command put the tool. The
/// Jacobian's translation rows are length-scaled ([`task_length`]) for its condition and
/// damping; the step's condition is returned with it.
fn ik_step<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    (previous, target): (&Isometry3<f64>, &Isometry3<f64>),
    singularity: Singularity,
) -> Result<(SVector<f64, N>, f64), CoreError> {
    let fk = kinematics::forward(&params.chain, q_prev);
    let pose = tool_pose(&fk, &params.tool);
    let cap = match singularity {
        Singularity::Damp => params.limits.cond_slow,
        Singularity::Refuse => f64::INFINITY,
    };
    let (p, _) = linalg::svd(&ik_jacobian(params, &fk, &pose)).scheduled_range_inverse(
        &PinvConfig {
            rank_tolerance: 1e-12,
            damping: params.ik.damping,
        },
        cap,
    );
    if singularity == Singularity::Refuse && !(p.condition <= params.limits.cond_max) {
        return Err(CoreError::Singular);
    }
    let err = kinematics::pose_error(previous, &pose);
    let delta = kinematics::pose_error(target, previous);
    let mut e = delta + err * params.ik.gain;
    e.fixed_rows_mut::<3>(0).unscale_mut(task_length(params));
    Ok((q_prev + p.pinv * e, p.condition))
}

/// The tool's Jacobian at its origin `pose` with its translation rows divided by
/// [`task_length`].
fn ik_jacobian<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    pose: &Isometry3<f64>,
) -> SMatrix<f64, 6, N> {
    let mut j = fk.jacobian(&pose.translation.vector);
    j.fixed_rows_mut::<3>(0).unscale_mut(task_length(params));
    j
}

/// The differential IK's condition number at `q` (length-scaled, undamped): where the command
/// level's singularity schedule looks ahead.
fn ik_condition_at<const N: usize>(params: &Params<N>, q: &SVector<f64, N>) -> f64 {
    let fk = kinematics::forward(&params.chain, q);
    let pose = tool_pose(&fk, &params.tool);
    linalg::svd(&ik_jacobian(params, &fk, &pose))
        .range_inverse(&PinvConfig::default())
        .condition
}

/// State of the fixed-attitude translation law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TranslateState<const N: usize> {
    /// Tool pose reference (its rotation is the held attitude), world.
    pub reference: Isometry3<f64>,
    /// Tool origin velocity of the mass-damper, m/s, world.
    pub velocity: Vector3<f64>,
    /// The last joint position command, rad.
    pub q_cmd: SVector<f64, N>,
    /// The daemon-side sensor bias (sensor frame).
    pub bias: Wrench,
}

impl<const N: usize> TranslateState<N> {
    /// Bumpless start at the measured configuration: the reference is the current tool pose, the
    /// velocity zero, the command the measured position.
    pub fn start(params: &Params<N>, q: &SVector<f64, N>, bias: Wrench) -> Self {
        let fk = kinematics::forward(&params.chain, q);
        Self {
            reference: tool_pose(&fk, &params.tool),
            velocity: Vector3::zeros(),
            q_cmd: *q,
            bias,
        }
    }
}

/// Scale factor in (0, 1] that keeps every named point under its speed limit, given the speed
/// each would have.
#[inline]
fn speed_scale(speeds: &[(f64, f64)]) -> f64 {
    let mut scale = 1.0f64;
    for &(speed, limit) in speeds {
        if speed > limit {
            scale = scale.min(limit / speed);
        }
    }
    scale
}

/// The fixed-attitude translation law (section V, first experiment).
pub fn translate_step<const N: usize>(
    params: &Params<N>,
    state: &mut TranslateState<N>,
    input: &Input<N>,
) -> Result<Output<N>, CoreError> {
    check_input(&params.chain, input)?;
    let dt = input.dt;
    let fk = kinematics::forward(&params.chain, &input.q);
    let pose = tool_pose(&fk, &params.tool);
    let ext = external_wrench_world(
        params,
        &fk,
        &input.wrench,
        &state.bias,
        &pose.translation.vector,
    );
    let adm = &params.admittance;
    let force = adm.force_deadband.apply_vec(ext.force);
    let mut v = adm.translation.step_vec(state.velocity, force, dt);
    // A pure translation moves every point of the tool at the same speed.
    let speed = v.norm();
    let l = &params.limits;
    let scale = speed_scale(&[
        (speed, l.tool_speed),
        (speed, l.tip_speed),
        (speed, l.grasp_speed),
    ]);
    let mut flags = 0;
    if scale < 1.0 {
        v *= scale;
        flags |= FLAG_SPEED_LIMITED;
    }
    let mut reference = state.reference;
    reference.translation.vector += v * dt;
    let (mut q_ik, mut cond) = ik_step(
        params,
        &state.q_cmd,
        (&state.reference, &reference),
        Singularity::Refuse,
    )?;
    // Slow down at the edge of the joints' reach, as the RCM laws do.
    let approach = joint_approach_scale(params, &state.q_cmd, &((q_ik - state.q_cmd) / dt), 0.0);
    if approach < 1.0 {
        v *= approach;
        reference = state.reference;
        reference.translation.vector += v * dt;
        (q_ik, cond) = ik_step(
            params,
            &state.q_cmd,
            (&state.reference, &reference),
            Singularity::Refuse,
        )?;
        q_ik = approach_bound(params, &state.q_cmd, &q_ik, dt);
        flags |= FLAG_JOINT_APPROACH;
    }
    let (q_cmd, f) = bound_command(params, &state.q_cmd, &q_ik, &input.q, dt);
    flags |= f;
    if cond > l.cond_slow {
        flags |= FLAG_NEAR_SINGULAR;
    }
    let qd = (q_cmd - state.q_cmd) / dt;
    *state = TranslateState {
        reference,
        velocity: v,
        q_cmd,
        bias: state.bias,
    };
    let mut status = Status::empty();
    status.condition = cond;
    status.external = ext;
    status.tool_speed = v.norm();
    status.tip_speed = v.norm();
    status.flags = flags;
    Ok(Output {
        mode: CommandMode::Position,
        q: q_cmd,
        qd,
        tau: SVector::zeros(),
        status,
    })
}

/// The admittance's reference in RCM coordinates, shared by the command and servo levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RcmReference {
    /// The registered trocar.
    pub trocar: Trocar,
    /// Tool orientation reference, world.
    pub rotation: UnitQuaternion<f64>,
    /// Insertion depth reference, m.
    pub depth: f64,
    /// Angular velocity of the reference (pivot and roll), rad/s, world.
    pub omega: Vector3<f64>,
    /// Insertion rate of the reference, m/s.
    pub depth_rate: f64,
    /// Orientation the weak hold spring pulls toward, world.
    pub hold_rotation: UnitQuaternion<f64>,
    /// Depth the weak hold spring pulls toward, m.
    pub hold_depth: f64,
    /// The trocar point as registered, world, m (relief stays within its bound of it).
    pub registered: Vector3<f64>,
    /// Relief's low-passed reading at the trocar ([`Relief::filter`]): the lateral force, world,
    /// N (zero at start and while relief is off) ...
    pub wall: Vector3<f64>,
    /// ... and the pivot moment about the trocar, world, N m.
    pub wall_moment: Vector3<f64>,
}

impl RcmReference {
    /// Bumpless start: the reference is the measured shaft's orientation and depth, at rest.
    pub fn start(trocar: Trocar, shaft: &Shaft) -> Self {
        let depth = shaft.depth(&trocar.point);
        Self {
            trocar,
            rotation: shaft.rotation,
            depth,
            omega: Vector3::zeros(),
            depth_rate: 0.0,
            hold_rotation: shaft.rotation,
            hold_depth: depth,
            registered: trocar.point,
            wall: Vector3::zeros(),
            wall_moment: Vector3::zeros(),
        }
    }

    /// The tool pose the reference describes: rotation `R`, origin on the shaft so that the
    /// shaft passes through the trocar and the tip is `depth` past it.
    pub fn tool_pose(&self, tip_offset: f64) -> Isometry3<f64> {
        let z = self.rotation * Vector3::z();
        let origin = self.trocar.point + z * (self.depth - tip_offset);
        Isometry3::from_parts(Translation3::from(origin), self.rotation)
    }
}

/// The external wrench `ext` (world, about the trocar) as the admittance feels it, split along
/// the shaft direction `z` (the reference's, unit): the pivot moment through the moment deadband
/// as a vector, the roll moment through it as a scalar, the axial force through the force
/// deadband as a scalar. A part inside its deadband is exactly zero. The lateral force at the
/// trocar drives no motion and has no deadband: only the servo law's feed-forward uses it, and
/// what the feed-forward leaves of it the RCM loop alone must resist (a deadband of 0.75 N there
/// cost 1 to 3 mm of RCM error under a push; a residual lateral bias of a tenth of a newton
/// fed forward moves the RCM by a tenth of a newton over the RCM stiffness).
fn felt_wrench(adm: &Admittance, ext: &Wrench, z: &Vector3<f64>) -> wrench::RcmWrench {
    let parts = wrench::rcm_decompose(ext, &nalgebra::Unit::new_unchecked(*z));
    wrench::RcmWrench {
        pivot_moment: adm.moment_deadband.apply_vec(parts.pivot_moment),
        roll_moment: adm.moment_deadband.apply(parts.roll_moment),
        axial_force: adm.force_deadband.apply(parts.axial_force),
        lateral_force: parts.lateral_force,
    }
}

/// Advance an RCM reference under the felt wrench ([`felt_wrench`], split along the reference's
/// shaft): the small-mass model in RCM coordinates, the hold springs, the speed limits per named
/// point, the insertion range and the pivot cone. Returns the flags raised and the commanded
/// tool-origin and tip speeds.
fn advance_reference(
    adm: &Admittance,
    limits: &Limits,
    tip_offset: f64,
    r: &mut RcmReference,
    felt: &wrench::RcmWrench,
    dt: f64,
) -> (u32, f64, f64) {
    let z = r.rotation * Vector3::z();
    // Moments about the trocar drive the pivot and roll, the axial force the insertion; the
    // lateral force at the trocar drives nothing (the projector N_p of eq. 21).
    let (pivot, roll, axial) = (felt.pivot_moment, felt.roll_moment, felt.axial_force);
    let spring_rot = kinematics::log_rotation(&(r.hold_rotation * r.rotation.inverse()));
    let moment = pivot + z * roll + spring_rot * adm.hold_stiffness_rot;
    let force = axial + (r.hold_depth - r.depth) * adm.hold_stiffness;
    let mut omega = adm.rotation.step_vec(r.omega, moment, dt);
    let mut depth_rate = adm.translation.step(r.depth_rate, force, dt);
    let mut flags = 0;

    // Insertion range and pivot cone are approached gently: the rate toward a limit may not
    // exceed `LIMIT_APPROACH_RATE` times the room left, so the reference slows down
    // continuously (exponentially, with a 0.2 s time constant) instead of stopping with a jump
    // in velocity that the servo could not follow without losing the RCM. At the limit the rate
    // toward it is zero: never past the maximum depth, never out through the port.
    let k = LIMIT_APPROACH_RATE;
    let room_in = (limits.depth_max - r.depth).max(0.0);
    let room_out = (r.depth - limits.depth_min).max(0.0);
    if depth_rate > k * room_in {
        depth_rate = k * room_in;
        flags |= FLAG_DEPTH_LIMITED;
    } else if -depth_rate > k * room_out {
        depth_rate = -k * room_out;
        flags |= FLAG_DEPTH_LIMITED;
    }
    let axis = r.trocar.axis.into_inner();
    let away = axis.cross(&z);
    let s = away.norm();
    let angle = nalgebra::RealField::atan2(s, z.dot(&axis));
    if s > 0.0 {
        let u = away / s;
        let opening = omega.dot(&u);
        let allowed = k * (limits.pivot_cone - angle).max(0.0);
        if opening > allowed {
            omega -= u * (opening - allowed);
            flags |= FLAG_CONE_LIMITED;
        }
    }
    // Speeds of the named points: p = p_r + s z moves at w x (s z) + d_dot z.
    let point_speed = |offset: &Vector3<f64>| (omega.cross(offset) + z * depth_rate).norm();
    let tip = z * r.depth;
    let origin = z * (r.depth - tip_offset);
    let grasp = origin + r.rotation * limits.grasp_point;
    let (v_tip, v_origin, v_grasp) = (point_speed(&tip), point_speed(&origin), point_speed(&grasp));
    let scale = speed_scale(&[
        (v_tip, limits.tip_speed),
        (v_origin, limits.tool_speed),
        (v_grasp, limits.grasp_speed),
    ]);
    if scale < 1.0 {
        omega *= scale;
        depth_rate *= scale;
        flags |= FLAG_SPEED_LIMITED;
    }
    r.rotation = UnitQuaternion::from_scaled_axis(omega * dt) * r.rotation;
    r.depth = (r.depth + depth_rate * dt).clamp(limits.depth_min, limits.depth_max);
    r.omega = omega;
    r.depth_rate = depth_rate;
    (flags, v_origin * scale, v_tip * scale)
}

/// State of the command-level RCM law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandState<const N: usize> {
    /// The admittance's reference in RCM coordinates.
    pub reference: RcmReference,
    /// The last joint position command, rad.
    pub q_cmd: SVector<f64, N>,
    /// The daemon-side sensor bias (sensor frame).
    pub bias: Wrench,
    /// The reference's angular acceleration over its last step, rad/s^2, world: the change of
    /// its `omega` divided by that step's `dt` (zero at [`CommandState::start`]). With
    /// `depth_accel` it gives the payload's inertial wrench of the next step (see the module
    /// docs).
    pub alpha: Vector3<f64>,
    /// The reference's insertion acceleration over its last step, m/s^2 (zero at start).
    pub depth_accel: f64,
}

impl<const N: usize> CommandState<N> {
    /// Bumpless start at the measured configuration with a registered trocar: the reference at
    /// rest at the measured pose, no acceleration.
    pub fn start(params: &Params<N>, q: &SVector<f64, N>, trocar: Trocar, bias: Wrench) -> Self {
        let fk = kinematics::forward(&params.chain, q);
        let shaft = Shaft::new(&fk, &params.tool);
        Self {
            reference: RcmReference::start(trocar, &shaft),
            q_cmd: *q,
            bias,
            alpha: Vector3::zeros(),
            depth_accel: 0.0,
        }
    }

    /// The raw reading that [`command_step`] at the joint positions `q` reads as no external
    /// wrench: the bias, the payload's weight, less the share of its inertial wrench that the
    /// law adds back (see the module docs). The holding state's input.
    pub fn quiet_reading(&self, params: &Params<N>, q: &SVector<f64, N>) -> Wrench {
        moving_quiet_reading(params, q, &self.reference, &self.alpha, self.depth_accel) + self.bias
    }
}

/// What the sensor reads from the payload alone at the joint positions `q` while the reference
/// `r` moves with the accelerations `alpha` and `depth_accel`: its weight less the share of its
/// inertial wrench an RCM law adds back ([`payload_parts`]). Both laws' quiet readings, less
/// the bias.
fn moving_quiet_reading<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    r: &RcmReference,
    alpha: &Vector3<f64>,
    depth_accel: f64,
) -> Wrench {
    let fk = kinematics::forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    let (motion, share) = payload_parts(params, &fk, r, alpha, depth_accel);
    payload_reading(params, &sensor, &motion, share)
}

/// The payload's motion an RCM law assumes at its next step and the share of its inertial
/// wrench added back: the reference `r`'s over its last step about the trocar
/// ([`trocar_motion`]; `alpha` and `depth_accel` its accelerations over that step), with the
/// angular and the insertion acceleration each scaled by the share
/// [`PAYLOAD_COMPENSATION_LOOP_GAIN`] allows against the admittance's virtual mass (the
/// velocity terms are kept whole: they feed back no acceleration), all times
/// [`Params::payload_inertia_compensation`]. (The inertial wrench is its velocity terms plus
/// terms linear in the accelerations, so scaling the accelerations scales their share alone.)
fn payload_parts<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    r: &RcmReference,
    alpha: &Vector3<f64>,
    depth_accel: f64,
) -> (kinematics::Motion, f64) {
    let p = &r.trocar.point;
    let adm = &params.admittance;
    let s_rot = compensable_share(payload_inertia_bound(params, fk, p), adm.rotation.mass());
    let s_depth = compensable_share(params.tool.payload.mass, adm.translation.mass());
    let motion = trocar_motion(
        p,
        &(r.rotation * Vector3::z()),
        &r.omega,
        &(alpha * s_rot),
        r.depth_rate,
        depth_accel * s_depth,
    );
    (motion, params.payload_inertia_compensation)
}

/// The motion of a tool that pivots about the trocar `p_r` with the angular velocity `w` and
/// acceleration `alpha` (rad/s, rad/s^2, world) and slides along its shaft direction `z` (unit,
/// world) at the insertion rate `d_dot` and acceleration `d_ddot` (m/s, m/s^2), as the last
/// link's [`kinematics::Motion`]: every body point `p` moves at `w x (p - p_r) + d_dot z` and
/// accelerates at `alpha x r + w x (w x r) + 2 d_dot w x z + d_ddot z`, `r = p - p_r` (`z`
/// turns at `w x z`). The body point at the world origin moves at `p_r x w + d_dot z`, and its
/// velocity changes at `p_r x alpha + d_dot w x z + d_ddot z`.
pub fn trocar_motion(
    trocar: &Vector3<f64>,
    z: &Vector3<f64>,
    w: &Vector3<f64>,
    alpha: &Vector3<f64>,
    d_dot: f64,
    d_ddot: f64,
) -> kinematics::Motion {
    kinematics::Motion {
        v0: trocar.cross(w) + z * d_dot,
        w: *w,
        v0dot: trocar.cross(alpha) + w.cross(z) * d_dot + z * d_ddot,
        wdot: *alpha,
    }
}

/// An upper bound on the payload's largest principal inertia about the world point `trocar` at
/// the pose `fk`, kg m^2: `lambda_max(I_c) + m |c|^2` (`I_c` its inertia about its centre of
/// mass, bounded by its largest Gershgorin row sum, exact for a diagonal tensor; `c` its centre
/// from the trocar), since `m (|c|^2 1 - c c^T) <= m |c|^2`. Exact when the centre of mass lies
/// on a principal axis of `I_c` with the largest inertia perpendicular to it, as for a scope
/// whose centre of mass is on its shaft; otherwise larger, which only lowers the compensated
/// share.
fn payload_inertia_bound<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    trocar: &Vector3<f64>,
) -> f64 {
    let payload = &params.tool.payload;
    let c = fk.frame(&params.tool.sensor) * nalgebra::Point3::from(payload.com)
        - nalgebra::Point3::from(*trocar);
    inertia_about(payload, &c)
}

/// A bound on the largest principal inertia of `payload` about a point `c` from its centre of
/// mass (any axes): the largest absolute row sum of its inertia plus `m |c|^2`.
fn inertia_about(payload: &crate::chain::Inertia, c: &Vector3<f64>) -> f64 {
    let i = &payload.inertia;
    let mut largest: f64 = 0.0;
    for r in 0..3 {
        largest = largest.max(i[(r, 0)].abs() + i[(r, 1)].abs() + i[(r, 2)].abs());
    }
    largest + payload.mass * c.norm_squared()
}

/// The bound on the payload's largest principal inertia about the trocar point `trocar`
/// (world, m) at the joint positions `q` that the RCM laws compare their rotational virtual
/// mass with, kg m^2 (see [`PAYLOAD_COMPENSATION_LOOP_GAIN`] and the module docs' floor: a
/// virtual mass below about 1.4 times the tool's inertia about the trocar is not stable on a
/// stiff position servo with a few cycles of latency, whatever the compensation).
pub fn payload_inertia_about_trocar<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    trocar: &Vector3<f64>,
) -> f64 {
    payload_inertia_bound(params, &kinematics::forward(&params.chain, q), trocar)
}

/// The share `clamp(0.8 M / I - 1, 0, 1)` of an inertia `inertia` that the command level may
/// compensate against the virtual mass `virtual_mass` ([`PAYLOAD_COMPENSATION_LOOP_GAIN`]).
fn compensable_share(inertia: f64, virtual_mass: f64) -> f64 {
    if !(inertia > 0.0) {
        return 1.0;
    }
    let share = PAYLOAD_COMPENSATION_LOOP_GAIN * virtual_mass / inertia - 1.0;
    // Written out so that a NaN (which validated parameters cannot produce) gives 0.
    if share > 0.0 { share.min(1.0) } else { 0.0 }
}

/// Measurements at the trocar shared by both RCM laws: the status, the external wrench (world,
/// about the trocar; the payload moving with `payload.0`, the share `payload.1` of its inertial
/// wrench added back) and its parts along the shaft (what relief filters).
fn rcm_status<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    input: &Input<N>,
    bias: &Wrench,
    trocar: &Trocar,
    payload: &(kinematics::Motion, f64),
) -> (Status, Wrench, wrench::RcmWrench) {
    let (motion, share) = payload;
    let ext = external_wrench_world_moving(
        params,
        fk,
        &input.wrench,
        bias,
        &trocar.point,
        motion,
        *share,
    );
    let z = nalgebra::Unit::new_unchecked(shaft.z);
    let parts = wrench::rcm_decompose(&ext, &z);
    let mut status = Status::empty();
    status.rcm_error = shaft.rcm_error(&trocar.point);
    status.depth = shaft.depth(&trocar.point);
    status.pivot_angle = shaft.pivot_angle(&trocar.axis);
    status.external = ext;
    let wall = trocar_force_bounds(params, fk, shaft, trocar, &parts);
    status.trocar_force = wall.lower;
    status.trocar_force_upper = wall.upper;
    status.trocar_force_at_grasp = trocar_force_estimate(params, shaft, trocar, &parts).norm();
    (status, ext, parts)
}

/// Move the registered RCM toward the body wall's rest point (see [`Relief`]), for the reading
/// `parts` at the reference's trocar. Returns whether it moved.
///
/// The reading is low-passed before the least wall force is taken from it, not after: the
/// tool's vibration and the sensor's noise are zero-mean in the wrench and average out there,
/// while the least force of each reading (the point of a segment nearest zero, not linear in
/// the reading) does not average them out. On the simulated industrial arm at the servo level
/// the payload's vibration behind elastic joints swings each reading's least wall force between
/// 0 and 3.5 N while the wall feels under 1 N; filtered after, those swings drove relief and
/// raised the true standing wall force in push-y from 0.05 to 0.34 N (`tests/sim_relief.rs`).
fn relieve<const N: usize>(
    params: &Params<N>,
    (fk, shaft): (&Fk<N>, &Shaft),
    r: &mut RcmReference,
    parts: &wrench::RcmWrench,
    dt: f64,
) -> bool {
    let relief = &params.relief;
    if relief.rate <= 0.0 {
        return false;
    }
    let k = dt / (relief.filter + dt);
    r.wall += (parts.lateral_force - r.wall) * k;
    r.wall_moment += (parts.pivot_moment - r.wall_moment) * k;
    let filtered = wrench::RcmWrench {
        lateral_force: r.wall,
        pivot_moment: r.wall_moment,
        ..*parts
    };
    let wall = trocar_force_bounds(params, fk, shaft, &r.trocar, &filtered).least;
    let force = wall.norm();
    let excess = force - relief.deadband;
    if !(excess > 0.0) {
        return false;
    }
    let mut step = wall * (excess / force * relief.rate * dt / relief.wall_stiffness);
    let len = step.norm();
    if len > relief.speed * dt {
        step *= relief.speed * dt / len;
    }
    let mut point = r.trocar.point + step;
    let off = point - r.registered;
    let d = off.norm();
    if d > relief.max_offset {
        point = r.registered + off * (relief.max_offset / d);
    }
    let moved = point != r.trocar.point;
    r.trocar.point = point;
    moved
}

/// The range of heights above the trocar, along the shaft, at which the surgeon's hand may push
/// the tool and be measured, m: from [`Limits::hand_min_height`] to the sensor origin's height
/// (from the pose `fk`; it falls as the scope goes in). The range is empty (`lo >= hi`) when the
/// sensor is that close to the trocar or below it.
pub fn hand_height_range<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    trocar: &Trocar,
) -> (f64, f64) {
    let sensor = fk.frame(&params.tool.sensor).translation.vector;
    (
        params.limits.hand_min_height,
        (trocar.point - sensor).dot(&shaft.z),
    )
}

/// The body wall's lateral forces on the shaft at the trocar consistent with the external
/// wrench `parts` (world, about the trocar, split along the measured shaft) for a hand at any
/// height in [`hand_height_range`]: the least (vector and magnitude) and the largest magnitude,
/// N ([`wrench::wall_force_bounds`]). An empty height range gives the whole lateral force.
pub fn trocar_force_bounds<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    trocar: &Trocar,
    parts: &wrench::RcmWrench,
) -> wrench::WallForce {
    let (lo, hi) = hand_height_range(params, fk, shaft, trocar);
    wrench::wall_force_bounds(parts, &nalgebra::Unit::new_unchecked(shaft.z), lo, hi)
}

/// The body wall's lateral force on the shaft at the trocar, world, N, if the hand is at the
/// grasp point ([`Limits::grasp_point`]).
///
/// The sensor sees the hand and the body wall together. The wall pushes at the trocar, so it
/// has no moment about it; a hand at the grasp point, a distance `l` above the trocar along the
/// shaft, pushing with a lateral force `F` has the moment `M = -l z x F` about it, so
/// `F = (z x M) / l`. What remains of the lateral force is the wall's. With the grasp point at or
/// below the trocar the hand cannot be told apart and the whole lateral force is reported.
/// A hand elsewhere makes this estimate wrong by `F (l_hand - l) / l`; [`trocar_force_bounds`]
/// does not assume where the hand is.
pub fn trocar_force_estimate<const N: usize>(
    params: &Params<N>,
    shaft: &Shaft,
    trocar: &Trocar,
    parts: &wrench::RcmWrench,
) -> Vector3<f64> {
    let grasp = shaft.origin + shaft.rotation * params.limits.grasp_point;
    let above = (trocar.point - grasp).dot(&shaft.z);
    if above > 0.01 {
        let hand = shaft.z.cross(&parts.pivot_moment) / above;
        parts.lateral_force - hand
    } else {
        parts.lateral_force
    }
}

/// The command-level RCM law (eq. 21 in RCM coordinates).
pub fn command_step<const N: usize>(
    params: &Params<N>,
    state: &mut CommandState<N>,
    input: &Input<N>,
) -> Result<Output<N>, CoreError> {
    check_input(&params.chain, input)?;
    let dt = input.dt;
    let fk = kinematics::forward(&params.chain, &input.q);
    let shaft = Shaft::new(&fk, &params.tool);
    // The payload moves as the reference did over its last step (see the module docs).
    let payload = payload_parts(
        params,
        &fk,
        &state.reference,
        &state.alpha,
        state.depth_accel,
    );
    let (mut status, ext, parts) = rcm_status(
        params,
        &fk,
        &shaft,
        input,
        &state.bias,
        &state.reference.trocar,
        &payload,
    );
    let mut reference = state.reference;
    let relieved = relieve(params, (&fk, &shaft), &mut reference, &parts, dt);
    let felt = felt_wrench(
        &params.admittance,
        &ext,
        &(reference.rotation * Vector3::z()),
    );
    let (mut flags, v_origin, v_tip) = advance_reference(
        &params.admittance,
        &params.limits,
        params.tool.tip_offset,
        &mut reference,
        &felt,
        dt,
    );
    if relieved {
        flags |= FLAG_RELIEVING;
    }
    let target = reference.tool_pose(params.tool.tip_offset);
    let previous = state.reference.tool_pose(params.tool.tip_offset);
    let ik = |target: &Isometry3<f64>| {
        ik_step(params, &state.q_cmd, (&previous, target), Singularity::Damp)
    };
    let (mut q_ik, mut cond) = ik(&target)?;
    let approach = joint_approach_scale(params, &state.q_cmd, &((q_ik - state.q_cmd) / dt), 0.0);
    // Near a singularity, a step toward it slows too (see `singularity_scale`).
    let singular = if cond > params.limits.cond_slow {
        singularity_scale(&params.limits, cond, ik_condition_at(params, &q_ik), dt)
    } else {
        1.0
    };
    if approach.min(singular) < 1.0 {
        // Only part of the reference's motion, solved again so that the IK still corrects the
        // whole residual (scaling the joint step would scale the RCM's correction too).
        reference = state.reference.part_way(&reference, approach.min(singular));
        let target = reference.tool_pose(params.tool.tip_offset);
        (q_ik, cond) = ik(&target)?;
        q_ik = approach_bound(params, &state.q_cmd, &q_ik, dt);
        if approach < 1.0 {
            flags |= FLAG_JOINT_APPROACH;
        }
    }
    // The step and deviation bounds slow the reference, not the IK's correction of the RCM.
    let (lo, hi) = step_bounds(params, &state.q_cmd, &input.q, dt);
    let step = q_ik - state.q_cmd;
    if (0..N).any(|i| step[i] < lo[i] || step[i] > hi[i]) {
        let (q_hold, _) = ik(&previous)?;
        let base = q_hold - state.q_cmd;
        let s = task_scale(&base, &(q_ik - q_hold), &lo, &hi);
        reference = state.reference.part_way(&reference, s);
        let target = reference.tool_pose(params.tool.tip_offset);
        (q_ik, cond) = ik(&target)?;
        q_ik = approach_bound(params, &state.q_cmd, &q_ik, dt);
        flags |= FLAG_TASK_SCALED;
    }
    let (q_cmd, f) = bound_command(params, &state.q_cmd, &q_ik, &input.q, dt);
    flags |= f;
    if cond > params.limits.cond_slow {
        flags |= FLAG_NEAR_SINGULAR;
    }
    let qd = (q_cmd - state.q_cmd) / dt;
    *state = CommandState {
        alpha: (reference.omega - state.reference.omega) / dt,
        depth_accel: (reference.depth_rate - state.reference.depth_rate) / dt,
        reference,
        q_cmd,
        bias: state.bias,
    };
    status.condition = cond;
    status.tool_speed = v_origin;
    status.tip_speed = v_tip;
    status.flags = flags;
    Ok(Output {
        mode: CommandMode::Position,
        q: q_cmd,
        qd,
        tau: SVector::zeros(),
        status,
    })
}

/// State of the servo-level RCM law (`N` joints).
///
/// Besides the admittance's reference it carries the previous step's commanded joint
/// accelerations, measured joint velocities and the disturbance observer's estimate: a
/// snapshot that restores the law bit-exactly must carry them all.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoState<const N: usize> {
    /// The admittance's reference in RCM coordinates.
    pub reference: RcmReference,
    /// The daemon-side sensor bias (sensor frame).
    pub bias: Wrench,
    /// Fraction of the external-wrench feed-forward applied at the last step, [0, 1]: 0 at
    /// [`ServoState::start`] and after [`ServoState::restart_feedforward`], then
    /// `min(n dt / feedforward_ramp, 1)` at the `n`-th step of a constant `dt` (see
    /// [`ServoGains::feedforward_ramp`]).
    pub feedforward_scale: f64,
    /// The joint accelerations the law commanded at its last step, after its bounds and before
    /// the disturbance observer's correction, rad/s^2 (zero at start): what the observer
    /// compares the measured acceleration with.
    pub qdd_cmd: SVector<f64, N>,
    /// The measured joint velocities of the last step, rad/s (zero at start, and not used
    /// until [`ServoState::observer_primed`]).
    pub qd_prev: SVector<f64, N>,
    /// The disturbance observer's estimate per joint, rad/s^2 (see
    /// [`ServoGains::disturbance_filter`]): the inverse dynamics is fed `q_ddot - disturbance`.
    /// Zero at start; zero while the observer is off.
    pub disturbance: SVector<f64, N>,
    /// Whether `qd_prev` holds a measurement: false at [`ServoState::start`], so the first step
    /// after a start makes no observer update (it has no measured acceleration yet).
    pub observer_primed: bool,
    /// The reference's angular acceleration over its last step, rad/s^2, world (zero at
    /// start): with `depth_accel`, the payload's accelerations in the next step's reading (see
    /// the module docs).
    pub alpha: Vector3<f64>,
    /// The reference's insertion acceleration over its last step, m/s^2 (zero at start).
    pub depth_accel: f64,
}

impl<const N: usize> ServoState<N> {
    /// Bumpless start at the measured configuration with a registered trocar: the reference at
    /// rest at the measured pose, no feed-forward yet, no commanded acceleration, the
    /// disturbance observer empty and unprimed.
    pub fn start(params: &Params<N>, q: &SVector<f64, N>, trocar: Trocar, bias: Wrench) -> Self {
        let fk = kinematics::forward(&params.chain, q);
        let shaft = Shaft::new(&fk, &params.tool);
        Self {
            reference: RcmReference::start(trocar, &shaft),
            bias,
            feedforward_scale: 0.0,
            qdd_cmd: SVector::zeros(),
            qd_prev: SVector::zeros(),
            disturbance: SVector::zeros(),
            observer_primed: false,
            alpha: Vector3::zeros(),
            depth_accel: 0.0,
        }
    }

    /// Ramp the external-wrench feed-forward in again from zero (call it when co-working is
    /// enabled after holding on the quiet reading, so the torques do not step).
    pub fn restart_feedforward(&mut self) {
        self.feedforward_scale = 0.0;
    }

    /// The raw reading that [`servo_step`] at the joint positions `q` reads as no external
    /// wrench: the bias, the payload's weight, less the share of its inertial wrench that the
    /// law adds back for its reference's last motion (see the module docs). The holding state's
    /// input.
    pub fn quiet_reading(&self, params: &Params<N>, q: &SVector<f64, N>) -> Wrench {
        moving_quiet_reading(params, q, &self.reference, &self.alpha, self.depth_accel) + self.bias
    }
}

/// The disturbance observer's next estimate (see [`ServoGains::disturbance_filter`]), rad/s^2
/// per joint: `d + dt / (T + dt) (q_ddot_meas - q_ddot_cmd_prev)`, clamped to
/// `+-max_joint_accel`. Off (`T = 0`) it is zero; unprimed (the first step after a start) it
/// stays where it was.
fn observe<const N: usize>(
    g: &ServoGains,
    state: &ServoState<N>,
    input: &Input<N>,
) -> SVector<f64, N> {
    if !(g.disturbance_filter > 0.0) {
        return SVector::zeros();
    }
    if !state.observer_primed {
        return state.disturbance;
    }
    let dt = input.dt;
    let gain = dt / (g.disturbance_filter + dt);
    let limit = g.max_joint_accel;
    let mut d = state.disturbance;
    for i in 0..N {
        let measured = (input.qd[i] - state.qd_prev[i]) / dt;
        // `max` then `min` (not `clamp`): a NaN, which finite inputs cannot produce, would not
        // panic either.
        d[i] = (d[i] + gain * (measured - state.qdd_cmd[i]))
            .max(-limit)
            .min(limit);
    }
    d
}

/// `J_c M^-1 J_c^T` (1/kg), the inverse of the inertia at the port `Lambda_c`, for the
/// constraint Jacobian `jc` at the configuration of `links`, with `M` the mass matrix with the
/// armature. `None` when `M` is not positive definite.
fn port_mobility<const N: usize>(
    chain: &Chain<N>,
    links: &dynamics::FkDynamics<N>,
    jc: &SMatrix<f64, 2, N>,
) -> Option<nalgebra::Matrix2<f64>> {
    links.mobility(chain, jc)
}

/// The inertia at the port `Lambda_c = (J_c M^-1 J_c^T)^-1` (2 x 2, kg, in the tool's x and y
/// axes), with `M` the mass matrix with the armature, at the joint positions `q` for the
/// trocar point `trocar` (world, m): what a lateral force at the port accelerates, and with
/// [`ServoGains::rcm_acceleration_gains`] along its eigenvalues the servo law's derived RCM
/// gains. `None` when `M` is not positive definite or `J_c` loses rank.
pub fn rcm_port_inertia<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    trocar: &Vector3<f64>,
) -> Option<nalgebra::Matrix2<f64>> {
    let fk = kinematics::forward(&params.chain, q);
    let shaft = Shaft::new(&fk, &params.tool);
    let rk = rcm::rcm_kinematics_of(&fk, &shaft, trocar, &SVector::zeros());
    let links = dynamics::FkDynamics::new(&params.chain, &fk);
    port_mobility(&params.chain, &links, &rk.jc)?.try_inverse()
}

/// The feed-forward ramp's next value from `previous` (sanitised into [0, 1]; non-finite counts
/// as 0): up by `dt / ramp`, at most 1; a ramp of 0 gives 1 at once.
fn next_feedforward_scale(previous: f64, dt: f64, ramp: f64) -> f64 {
    let previous = if previous.is_finite() {
        previous.clamp(0.0, 1.0)
    } else {
        0.0
    };
    if ramp > 0.0 {
        (previous + dt / ramp).min(1.0)
    } else {
        1.0
    }
}

/// The servo law's task term: the inverse of its Jacobian in the null space of the RCM
/// constraint and that Jacobian's condition (the Gram matrix's solver in the task-priority form,
/// reused for a slowed reference and for the self-motion of a redundant arm; the task
/// Jacobian's pseudoinverse in the plain form).
#[derive(Clone, Copy)]
enum TaskSolution<const N: usize> {
    Priority {
        condition: f64,
        solver: linalg::GramSolver<4>,
    },
    Plain {
        condition: f64,
        /// A bound on the pseudoinverse's gain (see [`TaskSolution::gain`]).
        gain: f64,
        pinv: SMatrix<f64, N, 4>,
    },
}

impl<const N: usize> TaskSolution<N> {
    /// The condition of the Jacobian inverted.
    fn condition(&self) -> f64 {
        match *self {
            TaskSolution::Priority { condition, .. } | TaskSolution::Plain { condition, .. } => {
                condition
            }
        }
    }

    /// A bound on the gain of [`TaskSolution::through`] with `qdd_c = 0`: no joint's entry of
    /// the result exceeds `gain |a_t|` (infinite when the inverse has no solution).
    fn gain(&self) -> f64 {
        match *self {
            TaskSolution::Priority { solver, .. } => solver.gain,
            TaskSolution::Plain { gain, .. } => gain,
        }
    }

    /// The joint accelerations (or velocities) in the null space of the constraint that give
    /// the task `a_t`, on top of the constraint's own `qdd_c`, through the inverse this
    /// solution holds.
    fn through(
        &self,
        jt: &SMatrix<f64, 4, N>,
        c: &Constraint<'_, N>,
        qdd_c: &SVector<f64, N>,
        a_t: &nalgebra::Vector4<f64>,
    ) -> SVector<f64, N> {
        match self {
            TaskSolution::Priority { solver, .. } => {
                let y = solver.solve(&(a_t - jt * qdd_c));
                c.svd.project_null(c.rank, &(jt.transpose() * y))
            }
            TaskSolution::Plain { pinv, .. } => c.svd.project_null(c.rank, &(pinv * a_t)),
        }
    }
}

/// The RCM constraint's SVD and its numerical rank, shared by the task and self-motion terms of
/// the servo law.
struct Constraint<'a, const N: usize> {
    svd: &'a linalg::Svd<2, N>,
    rank: usize,
}

/// The inverse that gives the task's joint accelerations `xi_2` in the null space of the RCM
/// constraint ([`TaskSolution::through`]).
///
/// In the task-priority form `A = J_t N_c` is inverted through its Gram matrix
/// `A A^T = J_t N_c J_t^T = J_t J_t^T - (J_t V_c^T)(J_t V_c^T)^T`, with `V_c` the retained right
/// singular vectors of `J_c` (`N_c = I - V_c^T V_c`): a 4 x 4 Cholesky solve, and the 4 x 4
/// eigenvalues for the condition, in place of the SVD of a 4 x N matrix; neither `N_c` nor `A`
/// is formed. `A+ b = N_c J_t^T (A A^T)^-1 b` already lies in the null space of `J_c`, so
/// `N_c A+ b = A+ b`. Above the condition `cap` the inverse is damped (down to and at a rank
/// loss of `A`, whose condition shows as infinite). In the plain form `J_t` is inverted, damped
/// on the same schedule of its own condition, and the result projected: that form judges `J_t`
/// alone and does not see a rank loss of the stacked `[J_c; J_t]` (the RA605's wrist
/// singularity is one), which only the task-priority form, the default, slows down for.
fn task_term<const N: usize>(
    (task_priority, cap): (bool, f64),
    jt: &SMatrix<f64, 4, N>,
    c: &Constraint<'_, N>,
) -> TaskSolution<N> {
    if task_priority {
        let solver = linalg::GramSolver::damped(&task_gram(jt, c), cap);
        TaskSolution::Priority {
            condition: solver.condition,
            solver,
        }
    } else {
        let (tc, lambda2) = linalg::svd(jt).scheduled_range_inverse(&PinvConfig::default(), cap);
        TaskSolution::Plain {
            condition: tc.condition,
            gain: linalg::damped_gain_bound(tc.s_min * tc.s_min + lambda2),
            pinv: tc.pinv,
        }
    }
}

/// The Gram matrix `A A^T = J_t J_t^T - (J_t V_c^T)(J_t V_c^T)^T` of `A = J_t N_c`.
fn task_gram<const N: usize>(
    jt: &SMatrix<f64, 4, N>,
    c: &Constraint<'_, N>,
) -> nalgebra::Matrix4<f64> {
    let mut gram = jt * jt.transpose();
    for k in 0..c.rank {
        let w = jt * c.svd.vt.row(k).transpose();
        gram -= w * w.transpose();
    }
    gram
}

/// The length that puts an RCM law's task rates in one unit, m: insertion (or a translation)
/// divided by it compares with rotation in radians, so that the condition number of a task
/// Jacobian, and the damping of its inverse, weigh like with like instead of metres against
/// radians. The scope's length (the tool's tip offset): a rotation of 1 rad about the port
/// moves the tool about that far. The solution of a well-conditioned task does not depend on
/// it (`A+ b = (S A)+ S b` for a full-rank `A`); its conditioning does.
fn task_length<const N: usize>(params: &Params<N>) -> f64 {
    params.tool.tip_offset
}

/// A servo task vector (or the rows of its Jacobian, by [`length_scaled_rows`]) with its
/// insertion entry divided by the task length `length` ([`task_length`]).
fn length_scaled(a: &nalgebra::Vector4<f64>, length: f64) -> nalgebra::Vector4<f64> {
    nalgebra::Vector4::new(a.x, a.y, a.z, a.w / length)
}

/// The servo task Jacobian `S J_t`, `S = diag(1, 1, 1, 1 / length)`: see [`length_scaled`].
fn length_scaled_rows<const N: usize>(jt: &SMatrix<f64, 4, N>, length: f64) -> SMatrix<f64, 4, N> {
    let mut out = *jt;
    let mut row = out.row_mut(3);
    row /= length;
    out
}

/// A redundant arm's self-motion `q_dot` projected into the null space of both tasks. In the
/// task-priority form that projector is `N_c - A^T (A A^T)+ A` (the rows of `A` lie in the
/// range of `N_c`), applied to `q_dot` without being formed.
fn self_motion<const N: usize>(
    task: &TaskSolution<N>,
    (jc, jt): (&SMatrix<f64, 2, N>, &SMatrix<f64, 4, N>),
    c: &Constraint<'_, N>,
    qd: &SVector<f64, N>,
) -> SVector<f64, N> {
    match task {
        TaskSolution::Priority { solver, .. } => {
            let nq = c.svd.project_null(c.rank, qd);
            let back = jt.transpose() * solver.solve(&(jt * nq));
            nq - c.svd.project_null(c.rank, &back)
        }
        TaskSolution::Plain { .. } => {
            let mut stacked = SMatrix::<f64, 6, N>::zeros();
            stacked.fixed_rows_mut::<2>(0).copy_from(jc);
            stacked.fixed_rows_mut::<4>(2).copy_from(jt);
            linalg::pinv(&stacked, &PinvConfig::default()).null * qd
        }
    }
}

/// The largest `s` in [0, 1] for which `base + s task` stays within `[lo, hi]` in every joint:
/// how much of a task term fits when the constraint's own term `base` must stay whole. Zero when
/// `base` alone is outside in some joint (then the caller clamps, as a last resort).
#[inline(always)]
fn task_scale<const N: usize>(
    base: &SVector<f64, N>,
    task: &SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) -> f64 {
    let mut s: f64 = 1.0;
    for i in 0..N {
        let (b, t) = (base[i], task[i]);
        if !(b >= lo[i] && b <= hi[i]) {
            return 0.0;
        }
        // `b` is inside, so `t` is positive (negative) when `b + t` is above (below).
        if b + t > hi[i] {
            s = s.min((hi[i] - b) / t);
        } else if b + t < lo[i] {
            s = s.min((lo[i] - b) / t);
        }
    }
    s.max(0.0)
}

/// Clamp `v` into `[lo, hi]` joint by joint; whether anything was clamped.
fn clamp_joints<const N: usize>(
    v: &mut SVector<f64, N>,
    lo: &SVector<f64, N>,
    hi: &SVector<f64, N>,
) -> bool {
    let mut clamped = false;
    for i in 0..N {
        if v[i] > hi[i] || v[i] < lo[i] {
            v[i] = v[i].max(lo[i]).min(hi[i]);
            clamped = true;
        }
    }
    clamped
}

/// The servo law's joint acceleration bounds: the largest joint acceleration, and the joint
/// speed limit as an acceleration bound over one step. Returns the bounds and the flags of the
/// measured state (a joint too fast, a joint past its position limit and moving outward).
fn acceleration_bounds<const N: usize>(
    params: &Params<N>,
    input: &Input<N>,
) -> (SVector<f64, N>, SVector<f64, N>, u32) {
    let a_max = params.servo.max_joint_accel;
    let (mut lo, mut hi) = (SVector::zeros(), SVector::zeros());
    let mut flags = 0;
    for i in 0..N {
        let j = &params.chain.joints[i];
        let vmax = j.velocity * params.limits.joint_speed_scale;
        let a_hi = ((vmax - input.qd[i]) / input.dt).min(a_max);
        let a_lo = ((-vmax - input.qd[i]) / input.dt).max(-a_max);
        (lo[i], hi[i]) = (a_lo.min(a_hi), a_hi.max(a_lo));
        if input.qd[i].abs() > vmax {
            flags |= FLAG_JOINT_SPEED;
        }
        let lo_q = j.lower + params.limits.joint_margin;
        let hi_q = j.upper - params.limits.joint_margin;
        if (input.q[i] < lo_q && input.qd[i] < 0.0) || (input.q[i] > hi_q && input.qd[i] > 0.0) {
            flags |= FLAG_JOINT_LIMITED;
        }
    }
    (lo, hi, flags)
}

/// The servo law's external-wrench feed-forward: the felt wrench ([`felt_wrench`], split along
/// the unit `z`, moments about the world point `about`) times `gain` (`k_ext` times the ramp).
struct Feedforward<'a> {
    felt: &'a wrench::RcmWrench,
    z: &'a Vector3<f64>,
    about: &'a Vector3<f64>,
    gain: f64,
}

/// Inverse dynamics (eq. 9/15 with the pseudoinverse in place of J^-1) of the joint
/// accelerations `base + task` less the observed `disturbance`, less `k_ext J_s^T w_ext`. The
/// external wrench, on the tool and so on the last link, enters the RNEA's backward pass with its
/// moment about the world origin, which gives the same torques as the sensor Jacobian's transpose
/// without forming it. When a torque passes its drive's effort limit the task term is scaled down
/// until all fit (the torques are affine in it, so a second pass for `base` alone gives them
/// exactly), and only what `base` alone cannot fit is clamped. Returns the torques, the joint
/// accelerations they were computed for (`base` plus the share of `task` kept, before the
/// disturbance correction; where a torque was clamped the arm realises less) and the flags
/// raised.
fn servo_torques<const N: usize>(
    params: &Params<N>,
    links: &dynamics::FkDynamics<N>,
    qd: &SVector<f64, N>,
    (base, task, disturbance): (&SVector<f64, N>, &SVector<f64, N>, &SVector<f64, N>),
    ff: &Feedforward<'_>,
) -> (SVector<f64, N>, SVector<f64, N>, u32) {
    let k = ff.gain;
    let external = (k > 0.0).then(|| {
        let (felt, z) = (ff.felt, ff.z);
        let about_trocar = Wrench::new(
            z * felt.axial_force + felt.lateral_force,
            felt.pivot_moment + z * felt.roll_moment,
        );
        let w = about_trocar.moved(ff.about, &Vector3::zeros());
        (w.force * k, w.torque * k)
    });
    let qdd = base + task;
    let mut tau = links.inverse_dynamics(&params.chain, qd, &(qdd - disturbance), external);
    let fits = (0..N).all(|i| tau[i].abs() <= params.chain.joints[i].effort);
    if fits {
        return (tau, qdd, 0);
    }
    let effort = SVector::<f64, N>::from_fn(|i, _| params.chain.joints[i].effort);
    let tau_base = links.inverse_dynamics(&params.chain, qd, &(base - disturbance), external);
    let s = task_scale(&tau_base, &(tau - tau_base), &-effort, &effort);
    tau = tau_base + (tau - tau_base) * s;
    let mut flags = FLAG_TASK_SCALED;
    if clamp_joints(&mut tau, &-effort, &effort) {
        flags |= FLAG_TORQUE_SATURATED;
    }
    (tau, base + task * s, flags)
}

/// The servo law's RCM hold: the constraint Jacobian's SVD and pseudoinverse (refused beyond
/// the condition guard, or when the mass matrix is not positive definite) and the joint
/// accelerations `J_c+ (Lambda_c^-1 (K e + D e_dot) - Jdot_c q_dot)` that give
/// `Lambda_c e_ddot + D e_dot + K e = 0`, with `D = 2 zeta sqrt(K) Lambda_c^(1/2)`, so
/// `Lambda_c^-1 D = 2 zeta sqrt(K) (J_c M^-1 J_c^T)^(1/2)`: only `Lambda_c^-1` is formed, and
/// its square root in closed form.
fn rcm_hold<const N: usize>(
    params: &Params<N>,
    links: &dynamics::FkDynamics<N>,
    rk: &rcm::RcmKinematics<N>,
) -> Result<
    (
        linalg::Svd<2, N>,
        linalg::RangeInverse<2, N>,
        SVector<f64, N>,
    ),
    CoreError,
> {
    let g = &params.servo;
    let svd_c = linalg::svd(&rk.jc);
    let pc = svd_c.range_inverse(&PinvConfig::default());
    if !(pc.condition <= params.limits.cond_max) {
        return Err(CoreError::Singular);
    }
    let mobility = port_mobility(&params.chain, links, &rk.jc).ok_or(CoreError::Singular)?;
    let k = g.rcm_stiffness;
    let d = 2.0 * g.rcm_damping_ratio * nalgebra::ComplexField::sqrt(k);
    let drift = if g.drift_correction { 1.0 } else { 0.0 };
    let rhs_c = mobility * (rk.e * k) + linalg::spd_sqrt2(&mobility) * (rk.e_dot * d)
        - rk.jc_dot_qd * drift;
    let qdd_c = pc.pinv * rhs_c;
    Ok((svd_c, pc, qdd_c))
}

/// The task acceleration the servo law asks of orientation (3, rad/s^2) and insertion (1,
/// m/s^2): the reference's own acceleration (`alpha_ref`, `depth_acc_ref`) plus the tracking
/// loops on its rate and position errors, less the task's drift term `Jdot_t q_dot`.
fn task_acceleration<const N: usize>(
    g: &ServoGains,
    rk: &rcm::RcmKinematics<N>,
    reference: &RcmReference,
    alpha_ref: &Vector3<f64>,
    depth_acc_ref: f64,
) -> nalgebra::Vector4<f64> {
    let drift = if g.drift_correction { 1.0 } else { 0.0 };
    let rot_err = kinematics::log_rotation(&(reference.rotation * rk.shaft.rotation.inverse()));
    let acc_rot = alpha_ref + (reference.omega - rk.w) * g.kd_rot + rot_err * g.kp_rot;
    let acc_depth = depth_acc_ref
        + (reference.depth_rate - rk.depth_rate) * g.kd_depth
        + (reference.depth - rk.depth) * g.kp_depth;
    nalgebra::Vector4::new(acc_rot.x, acc_rot.y, acc_rot.z, acc_depth) - rk.jt_dot_qd * drift
}

/// The servo law's joint accelerations before the joint limits, in two parts: the RCM hold's
/// ([`rcm_hold`]: `e_ddot = -J_c q_ddot - Jdot_c q_dot` shall equal `-Lambda_c^-1 (K e + D
/// e_dot)`), and the task's, the task acceleration `a_t` through the task's Jacobian in its null
/// space (`J_t N_c` in the task-priority form, `J_t` in the plain one), damped near a
/// singularity; with the damping of a redundant arm's self-motion, and near a singularity of
/// the joint motion the damped task does not see.
struct ServoTerms<const N: usize> {
    svd_c: linalg::Svd<2, N>,
    rank_c: usize,
    qdd_c: SVector<f64, N>,
    /// The task Jacobian, length-scaled ([`length_scaled_rows`]), and the length.
    jt: SMatrix<f64, 4, N>,
    length: f64,
    task: TaskSolution<N>,
    /// The task's joint accelerations for the step's task acceleration.
    xi: SVector<f64, N>,
    condition: f64,
    self_damping: SVector<f64, N>,
}

impl<const N: usize> ServoTerms<N> {
    fn new(
        params: &Params<N>,
        input: &Input<N>,
        rk: &rcm::RcmKinematics<N>,
        links: &dynamics::FkDynamics<N>,
        a_t: &nalgebra::Vector4<f64>,
    ) -> Result<Self, CoreError> {
        let g = &params.servo;
        let (svd_c, pc, qdd_c) = rcm_hold(params, links, rk)?;
        let constraint = Constraint {
            svd: &svd_c,
            rank: pc.rank,
        };
        // The task's inverse is damped near a singularity (from `cond_slow` on), never refused:
        // only the RCM constraint's own rank loss is (in `rcm_hold`).
        let length = task_length(params);
        let jt = length_scaled_rows(&rk.jt, length);
        let task = task_term((g.task_priority, params.limits.cond_slow), &jt, &constraint);
        let xi = task.through(&jt, &constraint, &qdd_c, &length_scaled(a_t, length));
        let condition = pc.condition.max(task.condition());
        // A redundant arm keeps a self-motion: damp it in the null space of both tasks. Near a
        // singularity every arm has one in effect: the damped task neither sees nor damps the
        // share `lambda^2 / (s^2 + lambda^2)` of the joint motion along its weak directions
        // (the damped inverse's null space holds it), which would otherwise coast.
        let damped = task.condition() > params.limits.cond_slow;
        let self_damping = if g.null_damping > 0.0 && (N > 6 || damped) {
            self_motion(&task, (&rk.jc, &jt), &constraint, &input.qd) * g.null_damping
        } else {
            SVector::zeros()
        };
        Ok(Self {
            svd_c,
            rank_c: pc.rank,
            qdd_c,
            jt,
            length,
            task,
            xi,
            condition,
            self_damping,
        })
    }

    fn constraint(&self) -> Constraint<'_, N> {
        Constraint {
            svd: &self.svd_c,
            rank: self.rank_c,
        }
    }

    /// The task's joint accelerations for another task acceleration `a_t`.
    fn xi_for(&self, a_t: &nalgebra::Vector4<f64>) -> SVector<f64, N> {
        let a_s = length_scaled(a_t, self.length);
        self.task
            .through(&self.jt, &self.constraint(), &self.qdd_c, &a_s)
    }

    /// A bound on every joint's entry of [`ServoTerms::reference_joint_speeds`], from the task
    /// inverse's gain: what decides whether those speeds need solving for at all.
    fn reference_speed_bound(&self, r: &RcmReference) -> f64 {
        length_scaled(&r.task_rates(), self.length).norm() * self.task.gain()
    }

    /// The joint velocities that give the reference's task rates with the port at rest.
    fn reference_joint_speeds(&self, r: &RcmReference) -> SVector<f64, N> {
        let v_s = length_scaled(&r.task_rates(), self.length);
        self.task
            .through(&self.jt, &self.constraint(), &SVector::zeros(), &v_s)
    }

    /// The joint positions of the reference's pose, to first order from the measured `q`
    /// (one step of the task's inverse on the pose error, the port where it is): where the arm
    /// is headed, ahead of where it is by its tracking lag.
    fn reference_joints(
        &self,
        rk: &rcm::RcmKinematics<N>,
        q: &SVector<f64, N>,
        r: &RcmReference,
    ) -> SVector<f64, N> {
        let rot_err = kinematics::log_rotation(&(r.rotation * rk.shaft.rotation.inverse()));
        let e = nalgebra::Vector4::new(rot_err.x, rot_err.y, rot_err.z, r.depth - rk.depth);
        let e_s = length_scaled(&e, self.length);
        q + self
            .task
            .through(&self.jt, &self.constraint(), &SVector::zeros(), &e_s)
    }
}

/// The servo law's condition number as [`ServoTerms`] judges it (the RCM constraint's and the
/// length-scaled task's, undamped) at the joint positions `q` for the trocar point `trocar`:
/// where the singularity schedule looks ahead.
fn servo_condition_at<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    trocar: &Vector3<f64>,
) -> f64 {
    let fk = kinematics::forward(&params.chain, q);
    let shaft = Shaft::new(&fk, &params.tool);
    let rk = rcm::rcm_kinematics_of(&fk, &shaft, trocar, &SVector::zeros());
    let svd_c = linalg::svd(&rk.jc);
    let pc = svd_c.range_inverse(&PinvConfig::default());
    let c = Constraint {
        svd: &svd_c,
        rank: pc.rank,
    };
    let jt = length_scaled_rows(&rk.jt, task_length(params));
    let task = task_term((params.servo.task_priority, f64::INFINITY), &jt, &c);
    pc.condition.max(task.condition())
}

/// The singularity schedule: the share (0 to 1) of the reference's motion that lets the inverse
/// condition `1 / c`, the distance from the singularity (`now`, and `ahead` where the motion
/// leads in `lookahead` s), fall toward `1 / cond_stop` no faster than [`LIMIT_APPROACH_RATE`]
/// times the room left, as a joint approaches its limit: the holder slows smoothly and stops
/// short of the singularity. Motion that lowers the condition is never slowed, so the arm can
/// always be pushed back out; below `cond_slow` nothing is.
fn singularity_scale(limits: &Limits, now: f64, ahead: f64, lookahead: f64) -> f64 {
    if now.is_nan() || ahead.is_nan() {
        return 0.0;
    }
    if !(now > limits.cond_slow) {
        return 1.0;
    }
    let (d_now, d_ahead) = (1.0 / now, 1.0 / ahead);
    let rate = (d_now - d_ahead) / lookahead;
    if !(rate > 0.0) {
        return 1.0;
    }
    let allowed = LIMIT_APPROACH_RATE * (d_now - 1.0 / limits.cond_stop).max(0.0);
    (allowed / rate).min(1.0)
}

/// How far ahead, s, the servo law's singularity schedule looks along the reference's motion.
const SINGULARITY_LOOKAHEAD: f64 = 0.02;

/// The fraction of [`Limits::cond_slow`] from which the servo law watches where its reference
/// leads (the reference may be nearer the singularity than the arm, by the tracking lag).
const SINGULARITY_WATCH: f64 = 0.6;

/// The servo law's reference `next` (from `previous`) bounded, in place, where its motion leads somewhere
/// the arm must not go fast ([`reference_share`]) and, near a singularity, where it leads the
/// arm by more than `max_deviation` in some joint (the command level's bound on
/// `|q_cmd - q_meas|`): where the damped task cannot follow, that lead would wind up and be
/// made good at speed as the arm turns round the singularity, so it is pulled back toward the
/// arm, with the reference's rates ([`FLAG_TASK_SCALED`]). Whether `next` changed, and the
/// flags.
fn bound_reference<const N: usize>(
    params: &Params<N>,
    terms: &ServoTerms<N>,
    rk: &rcm::RcmKinematics<N>,
    input: &Input<N>,
    (previous, next, qd_next): (&RcmReference, &mut RcmReference, &SVector<f64, N>),
) -> (bool, u32) {
    let l = &params.limits;
    let (mut changed, mut flags) = (false, 0);
    if terms.condition > SINGULARITY_WATCH * l.cond_slow {
        let lead = (terms.reference_joints(rk, &input.q, next) - input.q).amax();
        if lead > l.max_deviation {
            let at_arm = RcmReference {
                rotation: rk.shaft.rotation,
                depth: rk.depth,
                ..*next
            };
            *next = at_arm.part_way(next, l.max_deviation / lead);
            changed = true;
            flags |= FLAG_TASK_SCALED;
        }
    }
    let (share, f) = reference_share(params, terms, rk, input, (next, qd_next));
    if share < 1.0 {
        *next = previous.part_way(next, share);
        changed = true;
    }
    (changed, flags | f)
}

/// The share (0 to 1) of its motion this step that the servo law's reference keeps where that
/// motion leads somewhere the arm must not go fast, with the flags that say why: a joint's stop
/// line ([`joint_approach_scale`], [`FLAG_JOINT_APPROACH`]), a singularity ([`singularity_scale`],
/// judged at the reference's own joint positions, ahead of the arm by its tracking lag;
/// [`FLAG_NEAR_SINGULAR`] from `cond_slow`), and the joints' speed limits: the reference's joint
/// speeds at most [`REFERENCE_SPEED_SHARE`] of them ([`FLAG_TASK_SCALED`]), which near a
/// singularity the damped inverse's gain would otherwise let the wrist reach as it turns round
/// the singularity. All are judged on the joint speeds the reference itself asks for, so the arm
/// slows through the task's own tracking loops and the RCM hold stays whole; cheap tests first
/// (`qd_next`: the joint speeds this step would leave).
fn reference_share<const N: usize>(
    params: &Params<N>,
    terms: &ServoTerms<N>,
    rk: &rcm::RcmKinematics<N>,
    input: &Input<N>,
    (reference, qd_next): (&RcmReference, &SVector<f64, N>),
) -> (f64, u32) {
    let l = &params.limits;
    let clearance = SERVO_STOP_CLEARANCE * l.joint_margin;
    let near_singular = terms.condition > l.cond_slow;
    let watch_singular = terms.condition > SINGULARITY_WATCH * l.cond_slow;
    let mut flags = if near_singular { FLAG_NEAR_SINGULAR } else { 0 };
    if !(watch_singular
        || joint_approach_scale(params, &input.q, qd_next, clearance) < 1.0
        || reference_speeds_could_bind(
            params,
            &input.q,
            clearance,
            terms.reference_speed_bound(reference),
        ))
    {
        return (1.0, flags);
    }
    let speed_share = REFERENCE_SPEED_SHARE * l.joint_speed_scale;
    let v_ref = terms.reference_joint_speeds(reference);
    let approach = joint_approach_scale(params, &input.q, &v_ref, clearance);
    if approach < 1.0 {
        flags |= FLAG_JOINT_APPROACH;
    }
    let mut speed: f64 = 1.0;
    for i in 0..N {
        let allowed = speed_share * params.chain.joints[i].velocity;
        if !(v_ref[i].abs() <= allowed) {
            speed = speed.min(allowed / v_ref[i].abs());
        }
    }
    if speed < 1.0 {
        flags |= FLAG_TASK_SCALED;
    }
    let singular = if watch_singular {
        let q_ref = terms.reference_joints(rk, &input.q, reference);
        let trocar = &reference.trocar.point;
        let c_ref = servo_condition_at(params, &q_ref, trocar);
        let c_ahead = servo_condition_at(params, &(q_ref + v_ref * SINGULARITY_LOOKAHEAD), trocar);
        singularity_scale(l, c_ref, c_ahead, SINGULARITY_LOOKAHEAD)
    } else {
        1.0
    };
    (approach.min(speed).min(singular), flags)
}

/// The largest share of each joint's speed limit (times `joint_speed_scale`) that the servo
/// law's reference may ask of it: the arm lags and overshoots its reference a little, so the
/// measured speed stays clear of the limit.
const REFERENCE_SPEED_SHARE: f64 = 0.5;

/// The servo-level RCM law (eq. 22) with inverse dynamics, the payload's inertia counted once
/// and the joint-space disturbance observer (see the module docs and [`ServoGains`]).
pub fn servo_step<const N: usize>(
    params: &Params<N>,
    state: &mut ServoState<N>,
    input: &Input<N>,
) -> Result<Output<N>, CoreError> {
    check_input(&params.chain, input)?;
    let dt = input.dt;
    let g = &params.servo;
    let fk = kinematics::forward(&params.chain, &input.q);
    let trocar = state.reference.trocar;
    let shaft = Shaft::new(&fk, &params.tool);
    let rk = rcm::rcm_kinematics_of(&fk, &shaft, &trocar.point, &input.qd);
    // The payload moves as the reference did over its last step (see the module docs).
    let payload = payload_parts(
        params,
        &fk,
        &state.reference,
        &state.alpha,
        state.depth_accel,
    );
    let (mut status, ext, parts) =
        rcm_status(params, &fk, &shaft, input, &state.bias, &trocar, &payload);

    // The task reference from the same admittance as the command level.
    let mut reference = state.reference;
    let relieved = relieve(params, (&fk, &shaft), &mut reference, &parts, dt);
    let omega_prev = reference.omega;
    let rate_prev = reference.depth_rate;
    let z_ref = reference.rotation * Vector3::z();
    let felt = felt_wrench(&params.admittance, &ext, &z_ref);
    let (mut flags, v_origin, v_tip) = advance_reference(
        &params.admittance,
        &params.limits,
        params.tool.tip_offset,
        &mut reference,
        &felt,
        dt,
    );
    if relieved {
        flags |= FLAG_RELIEVING;
    }
    let alpha_ref = (reference.omega - omega_prev) / dt;
    let depth_acc_ref = (reference.depth_rate - rate_prev) / dt;

    // The RCM hold and the task in its null space; one pass over the links serves the port
    // inertia there and the inverse dynamics below.
    let links = dynamics::FkDynamics::new(&params.chain, &fk);
    let mut a_t = task_acceleration(g, &rk, &reference, &alpha_ref, depth_acc_ref);
    let terms = ServoTerms::new(params, input, &rk, &links, &a_t)?;
    let mut xi = terms.xi;
    let mut condition = terms.condition;

    // Where the reference's motion leads somewhere the arm must not go fast, it slows.
    let qd_next = input.qd + (terms.qdd_c + xi) * dt;
    let (bounded, f) = bound_reference(
        params,
        &terms,
        &rk,
        input,
        (&state.reference, &mut reference, &qd_next),
    );
    flags |= f;
    if bounded {
        let alpha_ref = (reference.omega - omega_prev) / dt;
        let depth_acc_ref = (reference.depth_rate - rate_prev) / dt;
        a_t = task_acceleration(g, &rk, &reference, &alpha_ref, depth_acc_ref);
        xi = terms.xi_for(&a_t);
    }

    // The joints' acceleration bounds scale the task term, not the RCM hold; only what the hold
    // alone cannot fit is clamped.
    let base = terms.qdd_c - terms.self_damping;
    let (lo, hi, f) = acceleration_bounds(params, input);
    flags |= f;
    let s = task_scale(&base, &xi, &lo, &hi);
    if s < 1.0 {
        xi *= s;
        flags |= FLAG_TASK_SCALED;
    }
    let mut base_bounded = base;
    if clamp_joints(&mut base_bounded, &lo, &hi) {
        xi = SVector::zeros();
        flags |= FLAG_JOINT_STEP_LIMITED;
    }

    // Torques: inverse dynamics of the commanded acceleration less the observed disturbance,
    // less the feed-forward of the felt wrench (the admittance's deadbands), ramped in after a
    // (re)start.
    let disturbance = observe(g, state, input);
    let ramp = next_feedforward_scale(state.feedforward_scale, dt, g.feedforward_ramp);
    let feedforward = Feedforward {
        felt: &felt,
        z: &z_ref,
        about: &trocar.point,
        gain: g.external_feedforward * ramp,
    };
    let (tau, qdd, f) = servo_torques(
        params,
        &links,
        &input.qd,
        (&base_bounded, &xi, &disturbance),
        &feedforward,
    );
    flags |= f;
    condition = condition.max(1.0);
    *state = ServoState {
        reference,
        bias: state.bias,
        feedforward_scale: ramp,
        qdd_cmd: qdd,
        qd_prev: input.qd,
        disturbance,
        observer_primed: true,
        alpha: (reference.omega - state.reference.omega) / dt,
        depth_accel: (reference.depth_rate - state.reference.depth_rate) / dt,
    };
    status.condition = condition;
    status.tool_speed = v_origin;
    status.tip_speed = v_tip;
    status.flags = flags;
    Ok(Output {
        mode: CommandMode::Torque,
        q: input.q,
        qd: input.qd,
        tau,
        status,
    })
}
