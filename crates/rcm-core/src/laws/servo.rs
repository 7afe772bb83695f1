//! The servo-level RCM law (eq. 22): the RCM hold and the task in its null space
//! (`terms`), the reference slowed where it leads somewhere the arm must not go fast (`lead`),
//! the joint acceleration bounds, the disturbance observer, the external wrench's feed-forward
//! and inverse dynamics; a joint torque command.

mod lead;
mod terms;

use super::bounds::{acceleration_bounds, clamp_joints, task_scale};
use super::io::{
    CommandMode, FLAG_JOINT_STEP_LIMITED, FLAG_TASK_SCALED, FLAG_TORQUE_SATURATED, Input, Output,
    check_input,
};
use super::params::{Params, ServoGains};
use super::payload::moving_quiet_reading;
use super::reference::{RcmAdvance, RcmReference, advance_rcm};
use crate::chain::Chain;
use crate::dynamics;
use crate::error::CoreError;
use crate::kinematics;
use crate::rcm::{self, Shaft, Trocar};
use crate::wrench::{self, Wrench};
use lead::bound_reference;
use nalgebra::{SMatrix, SVector, Vector3};
use terms::{ServoTerms, task_acceleration};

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

/// The servo law's external-wrench feed-forward: the felt wrench ([`RcmAdvance::felt`], split along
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

/// The servo law's joint accelerations before the joint limits ([`ServoTerms`]) for the
/// reference's step from `previous` to `next`, with the task's share `xi` (rad/s^2) for the task
/// acceleration that step asks for ([`task_acceleration`]). Where the reference's motion leads
/// somewhere the arm must not go fast, `next` is slowed ([`bound_reference`]) and `xi` solved
/// again for it. Returns the terms, `xi` and the flags raised.
fn hold_and_task<const N: usize>(
    params: &Params<N>,
    input: &Input<N>,
    (rk, links): (&rcm::RcmKinematics<N>, &dynamics::FkDynamics<N>),
    (previous, next): (&RcmReference, &mut RcmReference),
) -> Result<(ServoTerms<N>, SVector<f64, N>, u32), CoreError> {
    let dt = input.dt;
    // The task acceleration of the reference's step from `previous` to `to`: its own
    // acceleration over the step and the tracking loops.
    let a_t = |to: &RcmReference| {
        let alpha_ref = (to.omega - previous.omega) / dt;
        let depth_acc_ref = (to.depth_rate - previous.depth_rate) / dt;
        task_acceleration(&params.servo, rk, to, &alpha_ref, depth_acc_ref)
    };
    let terms = ServoTerms::new(params, input, rk, links, &a_t(next))?;
    let qd_next = input.qd + (terms.qdd_c + terms.xi) * dt;
    let (bounded, flags) =
        bound_reference(params, &terms, rk, input, (previous, &mut *next, &qd_next));
    let xi = if bounded {
        terms.xi_for(&a_t(next))
    } else {
        terms.xi
    };
    Ok((terms, xi, flags))
}

/// The joints' acceleration bounds ([`acceleration_bounds`]) on the RCM hold's term less the
/// self-motion's damping (`base`) and the task's term `xi` (rad/s^2): they scale the task term,
/// not the RCM hold; only what the hold alone cannot fit is clamped, and the task term is then
/// dropped. Returns the bounded `base`, `xi` and the flags raised.
#[inline]
fn fit_acceleration_bounds<const N: usize>(
    params: &Params<N>,
    input: &Input<N>,
    terms: &ServoTerms<N>,
    mut xi: SVector<f64, N>,
) -> (SVector<f64, N>, SVector<f64, N>, u32) {
    let base = terms.qdd_c - terms.self_damping;
    let (lo, hi, mut flags) = acceleration_bounds(params, input);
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
    (base_bounded, xi, flags)
}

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
    // The task reference from the same admittance as the command level.
    let RcmAdvance {
        mut status,
        mut reference,
        felt,
        z,
    } = advance_rcm(
        params,
        (&fk, &shaft),
        input,
        &state.bias,
        &state.reference,
        (&state.alpha, state.depth_accel),
    );

    // The RCM hold and the task in its null space; one pass over the links serves the port
    // inertia there and the inverse dynamics below.
    let links = dynamics::FkDynamics::new(&params.chain, &fk);
    let (terms, xi, f) = hold_and_task(
        params,
        input,
        (&rk, &links),
        (&state.reference, &mut reference),
    )?;
    status.flags |= f;
    let (base, xi, f) = fit_acceleration_bounds(params, input, &terms, xi);
    status.flags |= f;

    // Torques: inverse dynamics of the commanded acceleration less the observed disturbance,
    // less the feed-forward of the felt wrench (the admittance's deadbands), ramped in after a
    // (re)start.
    let disturbance = observe(g, state, input);
    let ramp = next_feedforward_scale(state.feedforward_scale, dt, g.feedforward_ramp);
    let feedforward = Feedforward {
        felt: &felt,
        z: &z,
        about: &trocar.point,
        gain: g.external_feedforward * ramp,
    };
    let (tau, qdd, f) = servo_torques(
        params,
        &links,
        &input.qd,
        (&base, &xi, &disturbance),
        &feedforward,
    );
    status.flags |= f;
    status.condition = terms.condition.max(1.0);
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
    Ok(Output {
        mode: CommandMode::Torque,
        q: input.q,
        qd: input.qd,
        tau,
        status,
    })
}
