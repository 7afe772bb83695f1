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
//!   `q_ddot = J_c+ (K_p e + K_d e_dot - Jdot_c q_dot) + (I - J_c+ J_c) xi_2`, with `xi_2` the joint
//!   acceleration that tracks the same admittance's task reference (pivot, roll, insertion)
//!   through the task Jacobian and its own drift term, optionally in task-priority form
//!   `(J_t N_c)+`. Torques by inverse dynamics (eq. 9/15):
//!   `tau = RNEA(q, q_dot, q_ddot) + armature q_ddot - k_ext J_s^T w_ext`, where `w_ext` is the
//!   external wrench on the tool (world axes, about the sensor origin) and `J_s` the Jacobian at
//!   the sensor origin: the robot's dynamics read `M q_ddot + h = tau + J_s^T w_ext`, so
//!   `k_ext = 1` cancels the measured external load and the arm follows the admittance.
//!   Output: a joint torque command.
//!
//! Every law enforces the Cartesian speed limit at each named point (tool origin, scope tip, grasp
//! point), the joint limits and joint speed limits (no joint moves more than `q_dot_max dt` in one
//! step), a bound on `|q_cmd - q_meas|`, and the patient-side limits (insertion depth range,
//! pivot cone). Clamps are applied to the stored state, so they never cause a jump.

use crate::chain::{Chain, ToolFrames};
use crate::dynamics;
use crate::error::CoreError;
use crate::kinematics::{self, Fk};
use crate::linalg::{self, PinvConfig};
use crate::mass_damper::Admittance;
use crate::rcm::{self, Shaft, Trocar};
use crate::wrench::{self, Wrench};
use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector2, Vector3};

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
/// Status flag: the Jacobian's condition number is above half its guard.
pub const FLAG_NEAR_SINGULAR: u32 = 1 << 8;
/// Status flag: a joint approaching its position limit (minus margin) slowed the whole motion.
pub const FLAG_JOINT_APPROACH: u32 = 1 << 10;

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
    /// past the tool origin, above the port). It also separates the hand's lateral force from
    /// the body wall's in the trocar-force estimate.
    pub grasp_point: Vector3<f64>,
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
    /// Condition-number guard of every Jacobian the laws invert; above it the step refuses.
    pub cond_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            tool_speed: 0.5,
            tip_speed: 0.05,
            grasp_speed: 0.25,
            grasp_point: Vector3::new(0.0, 0.0, 0.12),
            depth_min: 0.02,
            depth_max: 0.25,
            pivot_cone: core::f64::consts::FRAC_PI_3,
            joint_speed_scale: 1.0,
            max_deviation: 0.05,
            joint_margin: 0.02,
            cond_max: 1.0e4,
        }
    }
}

/// Trocar force relief: the registered RCM yields slowly toward where the body wall pushes the
/// shaft, so a misregistered or shifting port does not keep loading the patient's tissue.
///
/// The wall pushes the shaft toward its rest point with a force `F` (the estimate of
/// [`trocar_force_estimate`]); with a wall stiffness `k`, the rest point is `F / k` away. The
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
}

impl Default for Relief {
    /// Off (`rate` 0): the estimate of the wall's force relies on the hand being at the grasp
    /// point, and a hand elsewhere would make the RCM wander (within its bound). Switched on with
    /// `rate` = 8/s, a 9 N port force (18 mm at 0.5 N/mm) falls below 0.2 N in 0.7 s; 60 mm/s
    /// keeps the RCM slower than a surgeon's hand; 20 mm bounds it (the misalignment above which
    /// port forces become damaging).
    fn default() -> Self {
        Self {
            rate: 0.0,
            speed: 0.06,
            max_offset: 0.02,
            wall_stiffness: 500.0,
        }
    }
}

/// Closed-loop differential IK settings (command level and translate).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkParams {
    /// Fraction of the remaining pose error corrected per step, (0, 1].
    pub gain: f64,
    /// Damping of the pseudoinverse's range-space term (m or rad).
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

/// Gains of the servo-level law (eq. 22), each pair a second-order loop `s^2 + kd s + kp`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoGains {
    /// RCM error stiffness `K_p`, 1/s^2.
    pub kp_rcm: f64,
    /// RCM error damping `K_d`, 1/s.
    pub kd_rcm: f64,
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
    /// Fraction of the measured external wrench cancelled by the torques, [0, 1].
    pub external_feedforward: f64,
    /// Joint damping in the null space left by both tasks, 1/s (only a redundant arm has one).
    pub null_damping: f64,
    /// Largest joint acceleration commanded, rad/s^2.
    pub max_joint_accel: f64,
}

impl Default for ServoGains {
    fn default() -> Self {
        Self {
            kp_rcm: 900.0,
            kd_rcm: 60.0,
            kp_rot: 400.0,
            kd_rot: 40.0,
            kp_depth: 400.0,
            kd_depth: 40.0,
            drift_correction: true,
            task_priority: true,
            external_feedforward: 1.0,
            null_damping: 10.0,
            max_joint_accel: 50.0,
        }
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
        }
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
        if !(positive(l.joint_speed_scale) && l.joint_speed_scale <= 1.0) {
            return Err(CoreError::InvalidParameter("joint_speed_scale"));
        }
        if !(l.joint_margin.is_finite() && l.joint_margin >= 0.0) {
            return Err(CoreError::InvalidParameter("joint_margin"));
        }
        let r = &self.relief;
        if !(r.rate.is_finite()
            && r.rate >= 0.0
            && positive(r.speed)
            && positive(r.max_offset)
            && positive(r.wall_stiffness))
        {
            return Err(CoreError::InvalidParameter("relief"));
        }
        if !(positive(self.ik.gain) && self.ik.gain <= 1.0 && self.ik.damping >= 0.0) {
            return Err(CoreError::InvalidParameter("ik"));
        }
        let g = &self.servo;
        let gains = [
            g.kp_rcm, g.kd_rcm, g.kp_rot, g.kd_rot, g.kp_depth, g.kd_depth,
        ];
        let non_negative = |x: f64| x.is_finite() && x >= 0.0;
        if !gains.iter().all(|k| non_negative(*k))
            || !(0.0..=1.0).contains(&g.external_feedforward)
            || !non_negative(g.null_damping)
            || !positive(g.max_joint_accel)
        {
            return Err(CoreError::InvalidParameter("servo gains"));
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
    /// Magnitude of the lateral force at the trocar (the body-wall force estimate), N.
    pub trocar_force: f64,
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

/// The raw reading that would mean "no external wrench" at `q`: the bias plus the payload's
/// weight. Feeding it to a law holds the reference still (the holding state: stiff, RCM locked)
/// through the very code path that co-working uses, so switching between them is bumpless.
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

/// The factor (0 to 1) by which joint velocities `v` (rad/s or m/s) at positions `q` must be
/// scaled so that no joint approaches its position limit (minus the margin) faster than
/// `LIMIT_APPROACH_RATE` times the room it has left. Scaling every joint alike keeps the
/// motion's direction, so an RCM-consistent motion stays RCM-consistent: the holder slows to a
/// stop at the edge of its reach, as at the pivot cone, instead of running into the limit.
/// Joints moving away from their limits never slow anything down.
fn joint_approach_scale<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    v: &SVector<f64, N>,
) -> f64 {
    let l = &params.limits;
    let mut scale: f64 = 1.0;
    for i in 0..N {
        let j = &params.chain.joints[i];
        let room = if v[i] > 0.0 {
            j.upper - l.joint_margin - q[i]
        } else {
            q[i] - (j.lower + l.joint_margin)
        };
        let allowed = LIMIT_APPROACH_RATE * room.max(0.0);
        let speed = v[i].abs();
        if speed > allowed {
            scale = scale.min(allowed / speed);
        }
    }
    scale
}

/// The step from `q_prev` to `q_new` scaled once more if it still approaches a limit too fast:
/// solved again for part of the reference, a redundant arm's least-norm step can move a joint
/// that the first solution did not.
fn approach_bound<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    q_new: &SVector<f64, N>,
    dt: f64,
) -> SVector<f64, N> {
    let s = joint_approach_scale(params, q_prev, &((q_new - q_prev) / dt));
    if s < 1.0 {
        q_prev + (q_new - q_prev) * s
    } else {
        *q_new
    }
}

impl RcmReference {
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

/// One closed-loop differential IK step from the previous command: the reference's motion over
/// this step (from `previous` to `target`, as a pose error), plus the fraction `gain` of the
/// residual between the previous reference and where the previous command put the tool.
fn ik_step<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    previous: &Isometry3<f64>,
    target: &Isometry3<f64>,
) -> Result<(SVector<f64, N>, f64), CoreError> {
    let fk = kinematics::forward(&params.chain, q_prev);
    let pose = tool_pose(&fk, &params.tool);
    let j = fk.jacobian(&pose.translation.vector);
    let err = kinematics::pose_error(previous, &pose);
    let p = linalg::svd(&j).range_inverse(&PinvConfig {
        rank_tolerance: 1e-12,
        damping: params.ik.damping,
    });
    if !(p.condition <= params.limits.cond_max) {
        return Err(CoreError::Singular);
    }
    let delta = kinematics::pose_error(target, previous);
    let dq = p.pinv * (delta + err * params.ik.gain);
    Ok((q_prev + dq, p.condition))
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
    let (mut q_ik, mut cond) = ik_step(params, &state.q_cmd, &state.reference, &reference)?;
    // Slow down at the edge of the joints' reach, as the RCM laws do.
    let approach = joint_approach_scale(params, &state.q_cmd, &((q_ik - state.q_cmd) / dt));
    if approach < 1.0 {
        v *= approach;
        reference = state.reference;
        reference.translation.vector += v * dt;
        (q_ik, cond) = ik_step(params, &state.q_cmd, &state.reference, &reference)?;
        q_ik = approach_bound(params, &state.q_cmd, &q_ik, dt);
        flags |= FLAG_JOINT_APPROACH;
    }
    let (q_cmd, f) = bound_command(params, &state.q_cmd, &q_ik, &input.q, dt);
    flags |= f;
    if cond > 0.5 * l.cond_max {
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

/// Advance an RCM reference under an external wrench (world, about the trocar): the small-mass
/// model in RCM coordinates, the hold springs, the speed limits per named point, the insertion
/// range and the pivot cone. Returns the flags raised and the commanded tool-origin and tip
/// speeds.
fn advance_reference(
    adm: &Admittance,
    limits: &Limits,
    tip_offset: f64,
    r: &mut RcmReference,
    ext: &Wrench,
    dt: f64,
) -> (u32, f64, f64) {
    let z = r.rotation * Vector3::z();
    let unit_z = nalgebra::Unit::new_unchecked(z);
    let parts = wrench::rcm_decompose(ext, &unit_z);
    // Moments about the trocar drive the pivot and roll, the axial force the insertion; the
    // lateral force at the trocar drives nothing (the projector N_p of eq. 21).
    let pivot = adm.moment_deadband.apply_vec(parts.pivot_moment);
    let roll = adm.moment_deadband.apply(parts.roll_moment);
    let axial = adm.force_deadband.apply(parts.axial_force);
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
}

impl<const N: usize> CommandState<N> {
    /// Bumpless start at the measured configuration with a registered trocar.
    pub fn start(params: &Params<N>, q: &SVector<f64, N>, trocar: Trocar, bias: Wrench) -> Self {
        let fk = kinematics::forward(&params.chain, q);
        let shaft = Shaft::new(&fk, &params.tool);
        Self {
            reference: RcmReference::start(trocar, &shaft),
            q_cmd: *q,
            bias,
        }
    }
}

/// Measurements at the trocar shared by both RCM laws.
fn rcm_status<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    input: &Input<N>,
    bias: &Wrench,
    trocar: &Trocar,
) -> (Status, Wrench, Vector3<f64>) {
    let ext = external_wrench_world(params, fk, &input.wrench, bias, &trocar.point);
    let z = nalgebra::Unit::new_unchecked(shaft.z);
    let parts = wrench::rcm_decompose(&ext, &z);
    let mut status = Status::empty();
    status.rcm_error = shaft.rcm_error(&trocar.point);
    status.depth = shaft.depth(&trocar.point);
    status.pivot_angle = shaft.pivot_angle(&trocar.axis);
    status.external = ext;
    let wall = trocar_force_estimate(params, shaft, trocar, &parts);
    status.trocar_force = wall.norm();
    (status, ext, wall)
}

/// Move the registered RCM toward the body wall's rest point (see [`Relief`]). Returns whether
/// it moved.
fn relieve(relief: &Relief, r: &mut RcmReference, wall: &Vector3<f64>, dt: f64) -> bool {
    if relief.rate <= 0.0 {
        return false;
    }
    let mut step = wall * (relief.rate * dt / relief.wall_stiffness);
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

/// The body wall's lateral force on the shaft at the trocar, world, N, estimated from the
/// external wrench.
///
/// The sensor sees the hand and the body wall together. The wall pushes at the trocar, so it
/// has no moment about it; a hand at the grasp point, a distance `l` above the trocar along the
/// shaft, pushing with a lateral force `F` has the moment `M = -l z x F` about it, so
/// `F = (z x M) / l`. What remains of the lateral force is the wall's. With the grasp point at or
/// below the trocar the hand cannot be told apart and the whole lateral force is reported.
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
    let (mut status, ext, wall) = rcm_status(
        params,
        &fk,
        &shaft,
        input,
        &state.bias,
        &state.reference.trocar,
    );
    let mut reference = state.reference;
    let relieved = relieve(&params.relief, &mut reference, &wall, dt);
    let (mut flags, v_origin, v_tip) = advance_reference(
        &params.admittance,
        &params.limits,
        params.tool.tip_offset,
        &mut reference,
        &ext,
        dt,
    );
    if relieved {
        flags |= FLAG_RELIEVING;
    }
    let target = reference.tool_pose(params.tool.tip_offset);
    let previous = state.reference.tool_pose(params.tool.tip_offset);
    let (mut q_ik, mut cond) = ik_step(params, &state.q_cmd, &previous, &target)?;
    let approach = joint_approach_scale(params, &state.q_cmd, &((q_ik - state.q_cmd) / dt));
    if approach < 1.0 {
        // Only part of the reference's motion, solved again so that the IK still corrects the
        // whole residual (scaling the joint step would scale the RCM's correction too).
        reference = state.reference.part_way(&reference, approach);
        let target = reference.tool_pose(params.tool.tip_offset);
        (q_ik, cond) = ik_step(params, &state.q_cmd, &previous, &target)?;
        q_ik = approach_bound(params, &state.q_cmd, &q_ik, dt);
        flags |= FLAG_JOINT_APPROACH;
    }
    let (q_cmd, f) = bound_command(params, &state.q_cmd, &q_ik, &input.q, dt);
    flags |= f;
    if cond > 0.5 * params.limits.cond_max {
        flags |= FLAG_NEAR_SINGULAR;
    }
    let qd = (q_cmd - state.q_cmd) / dt;
    *state = CommandState {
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

/// State of the servo-level RCM law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoState {
    /// The admittance's reference in RCM coordinates.
    pub reference: RcmReference,
    /// The daemon-side sensor bias (sensor frame).
    pub bias: Wrench,
}

impl ServoState {
    /// Bumpless start at the measured configuration with a registered trocar.
    pub fn start<const N: usize>(
        params: &Params<N>,
        q: &SVector<f64, N>,
        trocar: Trocar,
        bias: Wrench,
    ) -> Self {
        let fk = kinematics::forward(&params.chain, q);
        let shaft = Shaft::new(&fk, &params.tool);
        Self {
            reference: RcmReference::start(trocar, &shaft),
            bias,
        }
    }
}

/// The servo law's task term: its joint accelerations in the null space of the RCM constraint,
/// the condition of the inverted Jacobian, and for the task-priority form the solver of its Gram
/// matrix (reused for the self-motion of a redundant arm).
#[derive(Clone, Copy)]
enum TaskSolution<const N: usize> {
    Priority {
        xi: SVector<f64, N>,
        condition: f64,
        solver: linalg::GramSolver<4>,
    },
    Plain {
        xi: SVector<f64, N>,
        condition: f64,
    },
}

/// The servo-level RCM law (eq. 22) with inverse dynamics.
pub fn servo_step<const N: usize>(
    params: &Params<N>,
    state: &mut ServoState,
    input: &Input<N>,
) -> Result<Output<N>, CoreError> {
    check_input(&params.chain, input)?;
    let dt = input.dt;
    let g = &params.servo;
    let fk = kinematics::forward(&params.chain, &input.q);
    let trocar = state.reference.trocar;
    let shaft = Shaft::new(&fk, &params.tool);
    let (mut status, ext, wall) = rcm_status(params, &fk, &shaft, input, &state.bias, &trocar);
    let rk = rcm::rcm_kinematics_of(&fk, &shaft, &trocar.point, &input.qd);

    // The task reference from the same admittance as the command level.
    let mut reference = state.reference;
    let relieved = relieve(&params.relief, &mut reference, &wall, dt);
    let omega_prev = reference.omega;
    let rate_prev = reference.depth_rate;
    let (mut flags, v_origin, v_tip) = advance_reference(
        &params.admittance,
        &params.limits,
        params.tool.tip_offset,
        &mut reference,
        &ext,
        dt,
    );
    if relieved {
        flags |= FLAG_RELIEVING;
    }
    let alpha_ref = (reference.omega - omega_prev) / dt;
    let depth_acc_ref = (reference.depth_rate - rate_prev) / dt;

    // RCM constraint: e_ddot = -J_c q_ddot - Jdot_c q_dot shall equal -K_p e - K_d e_dot.
    let drift = if g.drift_correction { 1.0 } else { 0.0 };
    let svd_c = linalg::svd(&rk.jc);
    let pc = svd_c.range_inverse(&PinvConfig::default());
    if !(pc.condition <= params.limits.cond_max) {
        return Err(CoreError::Singular);
    }
    let rhs_c = rk.e * g.kp_rcm + rk.e_dot * g.kd_rcm - rk.jc_dot_qd * drift;
    let qdd_c = pc.pinv * rhs_c;

    // Task: orientation (3) and insertion (1) tracking the reference.
    let rot_err = kinematics::log_rotation(&(reference.rotation * rk.shaft.rotation.inverse()));
    let acc_rot = alpha_ref + (reference.omega - rk.w) * g.kd_rot + rot_err * g.kp_rot;
    let acc_depth = depth_acc_ref
        + (reference.depth_rate - rk.depth_rate) * g.kd_depth
        + (reference.depth - rk.depth) * g.kp_depth;
    let a_t =
        nalgebra::Vector4::new(acc_rot.x, acc_rot.y, acc_rot.z, acc_depth) - rk.jt_dot_qd * drift;
    // The task's Jacobian that is inverted, guarded by its own conditioning: `J_t N_c` in the
    // task-priority form, `J_t` in the plain one.
    //
    // In the task-priority form `A = J_t N_c` is inverted through its Gram matrix
    // `A A^T = J_t N_c J_t^T = J_t J_t^T - (J_t V_c^T)(J_t V_c^T)^T`, with `V_c` the retained right
    // singular vectors of `J_c` (`N_c = I - V_c^T V_c`): a 4 x 4 Cholesky solve, and the 4 x 4
    // eigenvalues for the condition, in place of the SVD of a 4 x N matrix; neither `N_c` nor `A`
    // is formed. `A+ b = N_c J_t^T (A A^T)^-1 b` already lies in the null space of `J_c`, so
    // `N_c A+ b = A+ b`. A rank-deficient `A` shows as an infinite condition, refused below.
    let task = if g.task_priority {
        let jt = &rk.jt;
        let mut gram = jt * jt.transpose();
        for k in 0..pc.rank {
            let w = jt * svd_c.vt.row(k).transpose();
            gram -= w * w.transpose();
        }
        let solver = linalg::GramSolver::new(&gram);
        let y = solver.solve(&(a_t - jt * qdd_c));
        let xi = svd_c.project_null(pc.rank, &(jt.transpose() * y));
        TaskSolution::Priority {
            xi,
            condition: solver.condition,
            solver,
        }
    } else {
        let tc = linalg::svd(&rk.jt).range_inverse(&PinvConfig::default());
        TaskSolution::Plain {
            xi: svd_c.project_null(pc.rank, &(tc.pinv * a_t)),
            condition: tc.condition,
        }
    };
    let (xi, task_condition) = match task {
        TaskSolution::Priority { xi, condition, .. } | TaskSolution::Plain { xi, condition } => {
            (xi, condition)
        }
    };
    let mut condition = pc.condition.max(task_condition);
    if !(condition <= params.limits.cond_max) {
        return Err(CoreError::Singular);
    }
    let mut qdd = qdd_c + xi;

    // Near a joint's position limit the whole motion slows (see `joint_approach_scale`): the
    // speed after this step is scaled, and so is the reference's motion, so it does not run on
    // ahead of an arm that has stopped.
    let qd_next = input.qd + qdd * dt;
    let approach = joint_approach_scale(params, &input.q, &qd_next);
    if approach < 1.0 {
        qdd = (qd_next * approach - input.qd) / dt;
        reference = state.reference.part_way(&reference, approach);
        flags |= FLAG_JOINT_APPROACH;
    }

    // A redundant arm keeps a self-motion: damp it in the null space of both tasks. In the
    // task-priority form that projector is `N_c - A^T (A A^T)+ A` (the rows of `A` lie in the
    // range of `N_c`), applied to `q_dot` without being formed.
    if g.null_damping > 0.0 && N > 6 {
        let self_motion = match task {
            TaskSolution::Priority { solver, .. } => {
                let nq = svd_c.project_null(pc.rank, &input.qd);
                let back = rk.jt.transpose() * solver.solve(&(rk.jt * nq));
                nq - svd_c.project_null(pc.rank, &back)
            }
            TaskSolution::Plain { .. } => {
                let mut stacked = nalgebra::SMatrix::<f64, 6, N>::zeros();
                stacked.fixed_rows_mut::<2>(0).copy_from(&rk.jc);
                stacked.fixed_rows_mut::<4>(2).copy_from(&rk.jt);
                linalg::pinv(&stacked, &PinvConfig::default()).null * input.qd
            }
        };
        qdd -= self_motion * g.null_damping;
    }

    // Joint acceleration bound, then the joint speed and position limits as acceleration bounds
    // over one step.
    for i in 0..N {
        let j = &params.chain.joints[i];
        let vmax = j.velocity * params.limits.joint_speed_scale;
        let a_hi = ((vmax - input.qd[i]) / dt).min(g.max_joint_accel);
        let a_lo = ((-vmax - input.qd[i]) / dt).max(-g.max_joint_accel);
        if qdd[i] > a_hi || qdd[i] < a_lo {
            qdd[i] = qdd[i].clamp(a_lo.min(a_hi), a_hi.max(a_lo));
            flags |= FLAG_JOINT_STEP_LIMITED;
        }
        if input.qd[i].abs() > vmax {
            flags |= FLAG_JOINT_SPEED;
        }
        let lo = j.lower + params.limits.joint_margin;
        let hi = j.upper - params.limits.joint_margin;
        if (input.q[i] < lo && input.qd[i] < 0.0) || (input.q[i] > hi && input.qd[i] > 0.0) {
            flags |= FLAG_JOINT_LIMITED;
        }
    }

    // Inverse dynamics (eq. 9/15 with the pseudoinverse in place of J^-1), less
    // `k_ext J_s^T w_ext`: the external wrench, on the tool and so on the last link, enters the
    // RNEA's backward pass with its moment about the world origin, which gives the same torques
    // as the sensor Jacobian's transpose without forming it.
    let external = (g.external_feedforward > 0.0).then(|| {
        let w = ext.moved(&trocar.point, &Vector3::zeros());
        (
            w.force * g.external_feedforward,
            w.torque * g.external_feedforward,
        )
    });
    let mut tau = dynamics::inverse_dynamics_fk(&params.chain, &fk, &input.qd, &qdd, external);
    for i in 0..N {
        let e = params.chain.joints[i].effort;
        if tau[i].abs() > e {
            tau[i] = e.copysign(tau[i]);
            flags |= FLAG_TORQUE_SATURATED;
        }
    }
    if condition > 0.5 * params.limits.cond_max {
        flags |= FLAG_NEAR_SINGULAR;
    }
    condition = condition.max(1.0);
    state.reference = reference;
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
