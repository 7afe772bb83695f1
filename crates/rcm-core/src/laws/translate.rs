//! The fixed-attitude translation law: the surgeon's force moves the tool, the attitude is held
//! (used to bring the scope to the port before an RCM is registered).

use super::bounds::{approach_bound, joint_approach_scale, speed_scale};
use super::io::{FLAG_JOINT_APPROACH, FLAG_SPEED_LIMITED, Input, Output, Status, check_input};
use super::params::Params;
use super::payload::external_wrench_world;
use super::position::{Singularity, ik_step, position_output, tool_pose};
use crate::error::CoreError;
use crate::kinematics;
use crate::wrench::Wrench;
use nalgebra::{Isometry3, SVector, Vector3};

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
    // The reference moved at the velocity `v` (m/s) over the step, the IK's joint positions for
    // it and their condition.
    let solve = |v: &Vector3<f64>| {
        let mut reference = state.reference;
        reference.translation.vector += v * dt;
        let target = (&state.reference, &reference);
        ik_step(params, &state.q_cmd, target, Singularity::Refuse)
            .map(|(q, cond)| (reference, q, cond))
    };
    let (mut reference, mut q_ik, mut cond) = solve(&v)?;
    // Slow down at the edge of the joints' reach, as the RCM laws do.
    let approach = joint_approach_scale(params, &state.q_cmd, &((q_ik - state.q_cmd) / dt), 0.0);
    if approach < 1.0 {
        v *= approach;
        (reference, q_ik, cond) = solve(&v)?;
        q_ik = approach_bound(params, &state.q_cmd, &q_ik, dt);
        flags |= FLAG_JOINT_APPROACH;
    }
    let mut status = Status::empty();
    status.external = ext;
    status.tool_speed = v.norm();
    status.tip_speed = v.norm();
    status.flags = flags;
    let out = position_output(params, &state.q_cmd, &q_ik, input, cond, status);
    *state = TranslateState {
        reference,
        velocity: v,
        q_cmd: out.q,
        bias: state.bias,
    };
    Ok(out)
}
