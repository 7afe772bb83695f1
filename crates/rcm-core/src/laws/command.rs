//! The command-level RCM law (eq. 21): the admittance's reference in RCM coordinates, followed
//! by closed-loop differential IK from the last command; a joint position command.

use super::bounds::{
    approach_bound, joint_approach_scale, singularity_scale, step_bounds, task_scale,
};
use super::io::{
    FLAG_JOINT_APPROACH, FLAG_RELIEVING, FLAG_TASK_SCALED, Input, Output, check_input,
};
use super::params::Params;
use super::payload::{moving_quiet_reading, payload_parts};
use super::port::{rcm_status, relieve};
use super::position::{Singularity, ik_condition_at, ik_step, position_output};
use super::reference::{RcmReference, advance_reference, felt_wrench};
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
    status.tool_speed = v_origin;
    status.tip_speed = v_tip;
    status.flags = flags;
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
