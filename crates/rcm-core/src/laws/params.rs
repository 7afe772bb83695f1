//! Everything a law needs that does not change while it runs ([`Params`]): the limits, the
//! differential IK's settings, the servo level's gains and trocar force relief, each with the
//! defaults holderd's configuration starts from, and the check made once at construction.

use super::payload::inertia_about;
use crate::chain::{Chain, ToolFrames};
use crate::error::CoreError;
use crate::mass_damper::Admittance;
use nalgebra::Vector3;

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
    /// the hand's assumed height in
    /// [`Status::trocar_force_at_grasp`](super::Status::trocar_force_at_grasp) (the guard's figure,
    /// [`Status::trocar_force`](super::Status::trocar_force), does not assume it).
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
    /// distance from the singularity, falls no faster than
    /// [`LIMIT_APPROACH_RATE`](super::LIMIT_APPROACH_RATE) times the room left above
    /// `1 / cond_stop`, so the holder stops short of it and can always be pushed back out. At
    /// 100, about 4 degrees from the RA605-710's wrist singularity at the servo level and 7 at
    /// the command level (`tests/laws.rs` measures both).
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
/// the rest point is `F / k` away. `F` is the least wall force consistent with the low-passed
/// reading for any hand height ([`trocar_force_bounds`](super::trocar_force_bounds)): relief moves
/// the RCM only as far as the wall is sure to push, so a hand anywhere on the shaft, alone, moves
/// it not at all. The RCM moves toward it at `rate` (1/s) times that offset, at most `speed` (m/s),
/// and never more than `max_offset` (m) from where it was registered.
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
    /// [`ServoState::start`](super::ServoState::start) or
    /// [`ServoState::restart_feedforward`](super::ServoState::restart_feedforward), s (default 0.2;
    /// 0 = no ramp, full at once). Finite and >= 0.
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
    /// `q_ddot - d`. Its state lives in [`ServoState`](super::ServoState); the first step after
    /// [`ServoState::start`](super::ServoState::start) has no measured acceleration yet and leaves
    /// `d` at zero. Below the bandwidth `1/T` the observer holds the RCM against any such load, so
    /// the [`ServoGains::rcm_stiffness`] is the port's stiffness above it. It assumes the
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
    /// [`rcm_port_inertia`](super::rcm_port_inertia) for `lambda`). Non-positive `lambda` gives
    /// infinite gains.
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
    /// [`PAYLOAD_COMPENSATION_LOOP_GAIN`](super::PAYLOAD_COMPENSATION_LOOP_GAIN).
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
    /// [`payload_inertia_about_trocar`](super::payload_inertia_about_trocar)), kg m^2: the trocar
    /// on the tool's axis `depth` short of the tip, at either end of the range (the bound is convex
    /// in the depth).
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

/// The length that puts an RCM law's task rates in one unit, m: insertion (or a translation)
/// divided by it compares with rotation in radians, so that the condition number of a task
/// Jacobian, and the damping of its inverse, weigh like with like instead of metres against
/// radians. The scope's length (the tool's tip offset): a rotation of 1 rad about the port
/// moves the tool about that far. The solution of a well-conditioned task does not depend on
/// it (`A+ b = (S A)+ S b` for a full-rank `A`); its conditioning does.
pub(super) fn task_length<const N: usize>(params: &Params<N>) -> f64 {
    params.tool.tip_offset
}
