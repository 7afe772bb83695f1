//! What a step takes and gives: one control cycle's measurements ([`Input`]), the joint command
//! ([`Output`], [`CommandMode`]), what the step measured and which limits acted ([`Status`] and
//! its `FLAG_*` bits), and the check every step makes of its input first.

use crate::chain::Chain;
use crate::error::CoreError;
use crate::rcm;
use crate::wrench::Wrench;
use nalgebra::{SVector, Vector2};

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
/// inverts is above [`Limits::cond_slow`](super::Limits::cond_slow), so that the RCM laws damp that
/// inverse and slow motion that raises the condition (the translation law only flags it).
pub const FLAG_NEAR_SINGULAR: u32 = 1 << 8;

/// Status flag: a joint approaching its position limit (minus margin) slowed the whole motion.
pub const FLAG_JOINT_APPROACH: u32 = 1 << 10;

/// Status flag: a joint bound slowed the task instead of clamping a joint: at the servo level
/// its acceleration or torque bound scaled the task term down, at the command level the step
/// or deviation bound slowed the reference. The RCM hold stays whole unless
/// [`FLAG_JOINT_STEP_LIMITED`] or [`FLAG_TORQUE_SATURATED`] is raised with it (the hold alone
/// did not fit and was clamped).
pub const FLAG_TASK_SCALED: u32 = 1 << 11;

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
    /// The body-wall force at the trocar if the hand is at
    /// [`Limits::grasp_point`](super::Limits::grasp_point), N (the single estimate of
    /// [`trocar_force_estimate`](super::trocar_force_estimate); wrong when the hand is elsewhere).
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

    pub(super) fn empty() -> Self {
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

/// Reject non-finite measurements and joints beyond their limits.
pub(super) fn check_input<const N: usize>(
    chain: &Chain<N>,
    input: &Input<N>,
) -> Result<(), CoreError> {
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
