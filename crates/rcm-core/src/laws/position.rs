//! What the two position-command laws (translation and command level) share: the tool's pose,
//! one closed-loop differential IK step from the previous command and its condition number,
//! and the last stage, which bounds the joint command and makes the output.

use super::bounds::bound_command;
use super::io::{CommandMode, FLAG_NEAR_SINGULAR, Input, Output, Status};
use super::params::{Params, task_length};
use crate::chain::ToolFrames;
use crate::error::CoreError;
use crate::kinematics::{self, Fk};
use crate::linalg::{self, PinvConfig};
use nalgebra::{Isometry3, SMatrix, SVector};

/// The tool frame's world pose at configuration `fk`.
#[inline]
pub(super) fn tool_pose<const N: usize>(fk: &Fk<N>, tool: &ToolFrames) -> Isometry3<f64> {
    fk.frame(&tool.tool)
}

/// How a differential IK step meets a singularity: [`Singularity::Damp`] (the RCM laws) damps
/// its inverse on the schedule of [`Limits::cond_slow`](super::Limits::cond_slow) and never
/// refuses; [`Singularity::Refuse`] (the translation law) refuses above
/// [`Limits::cond_max`](super::Limits::cond_max).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Singularity {
    Damp,
    Refuse,
}

/// One closed-loop differential IK step from the previous command: the reference's motion over
/// this step (from `previous` to `target`, as a pose error), plus the fraction `gain` of the
/// residual between the previous reference and where the previous command put the tool. The
/// Jacobian's translation rows are length-scaled ([`task_length`]) for its condition and
/// damping; the step's condition is returned with it.
pub(super) fn ik_step<const N: usize>(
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
pub(super) fn ik_condition_at<const N: usize>(params: &Params<N>, q: &SVector<f64, N>) -> f64 {
    let fk = kinematics::forward(&params.chain, q);
    let pose = tool_pose(&fk, &params.tool);
    linalg::svd(&ik_jacobian(params, &fk, &pose))
        .range_inverse(&PinvConfig::default())
        .condition
}

/// The last stage of both position-command laws: the IK's joint positions `q_ik` (rad) bounded
/// ([`bound_command`]: the step from the previous command `q_prev`, the joint limits, the
/// distance from the measured `input.q`), [`FLAG_NEAR_SINGULAR`] raised if the step's condition
/// `cond` is above `cond_slow`, and the output: the command, its velocity over the step
/// (rad/s) and `status` (the law's own measurements, speeds and flags) with the condition and
/// the flags raised here. The law's state takes the output's `q` as its last command.
pub(super) fn position_output<const N: usize>(
    params: &Params<N>,
    q_prev: &SVector<f64, N>,
    q_ik: &SVector<f64, N>,
    input: &Input<N>,
    cond: f64,
    mut status: Status,
) -> Output<N> {
    let dt = input.dt;
    let (q_cmd, f) = bound_command(params, q_prev, q_ik, &input.q, dt);
    status.flags |= f;
    if cond > params.limits.cond_slow {
        status.flags |= FLAG_NEAR_SINGULAR;
    }
    status.condition = cond;
    Output {
        mode: CommandMode::Position,
        q: q_cmd,
        qd: (q_cmd - q_prev) / dt,
        tau: SVector::zeros(),
        status,
    }
}
