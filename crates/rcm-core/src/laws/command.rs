//! The command-level RCM law (eq. 21): the admittance's reference in RCM coordinates, followed
//! by closed-loop differential IK from the last command; a joint position command.

use super::bounds::{
    approach_bound, joint_approach_scale, singularity_scale, step_bounds, task_scale,
};
use super::io::{FLAG_JOINT_APPROACH, FLAG_TASK_SCALED, Input, Output, check_input};
use super::params::Params;
use super::payload::moving_quiet_reading;
use super::position::{Singularity, ik_condition_at, ik_step, position_output};
use super::reference::{RcmAdvance, RcmReference, advance_rcm};
use crate::error::CoreError;
use crate::kinematics;
use crate::rcm::{Shaft, Trocar};
use crate::wrench::Wrench;
use nalgebra::{Isometry3, SVector, Vector3};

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

/// The command level's closed-loop differential IK over one step: from the last command
/// `q_prev` (rad), for the reference's motion from `previous`, whose tool pose is `from`.
struct CommandIk<'a, const N: usize> {
    params: &'a Params<N>,
    q_prev: &'a SVector<f64, N>,
    previous: &'a RcmReference,
    from: Isometry3<f64>,
    dt: f64,
}

impl<'a, const N: usize> CommandIk<'a, N> {
    fn new(params: &'a Params<N>, state: &'a CommandState<N>, dt: f64) -> Self {
        Self {
            params,
            q_prev: &state.q_cmd,
            previous: &state.reference,
            from: state.reference.tool_pose(params.tool.tip_offset),
            dt,
        }
    }

    /// The joint positions (rad) for the tool pose of the reference `next`, and the step's
    /// condition.
    #[inline]
    fn solve(&self, next: &RcmReference) -> Result<(SVector<f64, N>, f64), CoreError> {
        let target = next.tool_pose(self.params.tool.tip_offset);
        self.to(&target)
    }

    /// The joint positions (rad) that keep the reference where it was (correcting the residual
    /// alone), and the step's condition.
    #[inline]
    fn hold(&self) -> Result<(SVector<f64, N>, f64), CoreError> {
        self.to(&self.from)
    }

    #[inline]
    fn to(&self, target: &Isometry3<f64>) -> Result<(SVector<f64, N>, f64), CoreError> {
        let motion = (&self.from, target);
        ik_step(self.params, self.q_prev, motion, Singularity::Damp)
    }

    /// Only the share `s` (0 to 1) of the reference's motion to `next`
    /// ([`RcmReference::part_way`]), solved again so that the IK still corrects the whole
    /// residual (scaling the joint step would scale the RCM's correction too), and scaled once
    /// more if it still approaches a joint limit too fast ([`approach_bound`]): the reference,
    /// its joint positions (rad) and the step's condition.
    fn part_way(
        &self,
        next: &RcmReference,
        s: f64,
    ) -> Result<(RcmReference, SVector<f64, N>, f64), CoreError> {
        let reference = self.previous.part_way(next, s);
        let (q, cond) = self.solve(&reference)?;
        let q = approach_bound(self.params, self.q_prev, &q, self.dt);
        Ok((reference, q, cond))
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
    let RcmAdvance {
        mut status,
        mut reference,
        ..
    } = advance_rcm(
        params,
        (&fk, &shaft),
        input,
        &state.bias,
        &state.reference,
        (&state.alpha, state.depth_accel),
    );
    let ik = CommandIk::new(params, state, dt);
    let (mut q_ik, mut cond) = ik.solve(&reference)?;
    let approach = joint_approach_scale(params, &state.q_cmd, &((q_ik - state.q_cmd) / dt), 0.0);
    // Near a singularity, a step toward it slows too (see `singularity_scale`).
    let singular = if cond > params.limits.cond_slow {
        singularity_scale(&params.limits, cond, ik_condition_at(params, &q_ik), dt)
    } else {
        1.0
    };
    if approach.min(singular) < 1.0 {
        (reference, q_ik, cond) = ik.part_way(&reference, approach.min(singular))?;
        if approach < 1.0 {
            status.flags |= FLAG_JOINT_APPROACH;
        }
    }
    // The step and deviation bounds slow the reference, not the IK's correction of the RCM.
    let (lo, hi) = step_bounds(params, &state.q_cmd, &input.q, dt);
    let step = q_ik - state.q_cmd;
    if (0..N).any(|i| step[i] < lo[i] || step[i] > hi[i]) {
        let (q_hold, _) = ik.hold()?;
        let base = q_hold - state.q_cmd;
        let s = task_scale(&base, &(q_ik - q_hold), &lo, &hi);
        (reference, q_ik, cond) = ik.part_way(&reference, s)?;
        status.flags |= FLAG_TASK_SCALED;
    }
    let out = position_output(params, &state.q_cmd, &q_ik, input, cond, status);
    *state = CommandState {
        alpha: (reference.omega - state.reference.omega) / dt,
        depth_accel: (reference.depth_rate - state.reference.depth_rate) / dt,
        reference,
        q_cmd: out.q,
        bias: state.bias,
    };
    Ok(out)
}
