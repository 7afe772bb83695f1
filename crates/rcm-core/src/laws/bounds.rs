//! The limits as bounds on a step: a position command's step, deviation and joint limits, the
//! approach to a joint's stop line, the speed limits of the named points, the servo level's
//! joint acceleration bounds and the share of a task term that fits them, and the singularity
//! schedule that slows the reference short of `cond_stop`.

use super::io::{
    FLAG_DEVIATION_LIMITED, FLAG_JOINT_LIMITED, FLAG_JOINT_SPEED, FLAG_JOINT_STEP_LIMITED, Input,
};
use super::params::{Limits, Params};
use nalgebra::SVector;

/// Rate (1/s) at which the reference may approach a patient-side limit, per unit of room left:
/// the approach slows exponentially with a 0.2 s time constant.
pub const LIMIT_APPROACH_RATE: f64 = 5.0;

/// Scale factor in (0, 1] that keeps every named point under its speed limit, given the speed
/// each would have.
#[inline]
pub(super) fn speed_scale(speeds: &[(f64, f64)]) -> f64 {
    let mut scale = 1.0f64;
    for &(speed, limit) in speeds {
        if speed > limit {
            scale = scale.min(limit / speed);
        }
    }
    scale
}

/// Clamp a joint position command: the step from the previous command, the joint limits and the
/// distance from the measured position. Returns the clamped command and the flags raised.
pub(super) fn bound_command<const N: usize>(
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
pub(super) fn step_bounds<const N: usize>(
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
pub(super) fn joint_approach_scale<const N: usize>(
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

/// The step from `q_prev` to `q_new` scaled once more if it still approaches a limit too fast:
/// solved again for part of the reference, a redundant arm's least-norm step can move a joint
/// that the first solution did not.
pub(super) fn approach_bound<const N: usize>(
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

/// The largest `s` in [0, 1] for which `base + s task` stays within `[lo, hi]` in every joint:
/// how much of a task term fits when the constraint's own term `base` must stay whole. Zero when
/// `base` alone is outside in some joint (then the caller clamps, as a last resort).
#[inline(always)]
pub(super) fn task_scale<const N: usize>(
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
pub(super) fn clamp_joints<const N: usize>(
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
pub(super) fn acceleration_bounds<const N: usize>(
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

/// The singularity schedule: the share (0 to 1) of the reference's motion that lets the inverse
/// condition `1 / c`, the distance from the singularity (`now`, and `ahead` where the motion
/// leads in `lookahead` s), fall toward `1 / cond_stop` no faster than [`LIMIT_APPROACH_RATE`]
/// times the room left, as a joint approaches its limit: the holder slows smoothly and stops
/// short of the singularity. Motion that lowers the condition is never slowed, so the arm can
/// always be pushed back out; below `cond_slow` nothing is.
pub(super) fn singularity_scale(limits: &Limits, now: f64, ahead: f64, lookahead: f64) -> f64 {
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
