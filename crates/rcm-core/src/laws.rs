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
//! add that inertial wrench back
//! ([`wrench::external_wrench_inertial`](crate::wrench::external_wrench_inertial), scaled by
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
//! with the reading ([`wrench::wall_force_bounds`](crate::wrench::wall_force_bounds)).
//! [`Status::trocar_force`] is the least of them: the force the wall exerts at least, whatever the
//! hand's height, which is what a port-force guard may fault on without false alarms from a hand
//! off the grasp point. The estimate that assumes the hand at [`Limits::grasp_point`] is reported
//! beside it ([`Status::trocar_force_at_grasp`]), and so is the largest consistent force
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
//!   level's differential IK) is damped on a schedule
//!   ([`linalg::condition_damping`](crate::linalg::condition_damping): the damped system
//!   conditioned about `cond_slow`, bounded at the rank loss itself);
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
//!
//! ## Code map
//! - `params`: [`Params`] and what it holds ([`Limits`], [`Relief`], [`IkParams`],
//!   [`ServoGains`]), their defaults and their validation.
//! - `io`: a step's [`Input`], its [`Output`] and [`Status`], the `FLAG_*` bits.
//! - `bounds`: the joint limits, joint speed limits and the singularity schedule as bounds on a
//!   command or on the reference's motion.
//! - `payload`: the external wrench from the load cell's reading, the payload's weight and the
//!   share of its inertial wrench added back; [`tare`] and the quiet readings.
//! - `port`: what the RCM laws measure at the trocar (the status, the body wall's force bounds)
//!   and trocar force relief.
//! - `reference`: the admittance's reference in RCM coordinates ([`RcmReference`]) and its
//!   step.
//! - `position`: what the two position-command laws share: the closed-loop differential IK and
//!   the bounded joint command.
//! - `translate`, `command`, `servo`: one law each, with its state.

mod bounds;
mod command;
mod io;
mod params;
mod payload;
mod port;
mod position;
mod reference;
mod servo;
mod translate;

pub use bounds::LIMIT_APPROACH_RATE;
pub use command::{CommandState, command_step};
pub use io::{
    CommandMode, FLAG_CONE_LIMITED, FLAG_DEPTH_LIMITED, FLAG_DEVIATION_LIMITED,
    FLAG_JOINT_APPROACH, FLAG_JOINT_LIMITED, FLAG_JOINT_SPEED, FLAG_JOINT_STEP_LIMITED,
    FLAG_NEAR_SINGULAR, FLAG_RELIEVING, FLAG_SPEED_LIMITED, FLAG_TASK_SCALED,
    FLAG_TORQUE_SATURATED, Input, Output, Status,
};
pub use params::{IkParams, Limits, Params, Relief, ServoGains};
pub use payload::{
    PAYLOAD_COMPENSATION_LOOP_GAIN, external_wrench_world, external_wrench_world_moving,
    payload_inertia_about_trocar, quiet_reading, tare, trocar_motion,
};
pub use port::{hand_height_range, trocar_force_bounds, trocar_force_estimate};
pub use reference::RcmReference;
pub use servo::{ServoState, rcm_port_inertia, servo_step};
pub use translate::{TranslateState, translate_step};
