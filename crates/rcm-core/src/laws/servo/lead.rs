//! Where the servo law's reference leads somewhere the arm must not go fast it slows: toward a
//! joint's stop line, toward a singularity, beyond half a joint's speed limit, and, near a
//! singularity, more than `max_deviation` ahead of the arm in some joint.

use super::terms::{ServoTerms, servo_condition_at};
use crate::laws::bounds::{LIMIT_APPROACH_RATE, joint_approach_scale, singularity_scale};
use crate::laws::io::{FLAG_JOINT_APPROACH, FLAG_NEAR_SINGULAR, FLAG_TASK_SCALED, Input};
use crate::laws::params::Params;
use crate::laws::reference::RcmReference;
use crate::rcm;
use nalgebra::SVector;

/// The servo law's stop line lies this fraction of the joint margin inside the margin: the
/// servo level measures its joints instead of commanding them, and an arm that follows its
/// reference to a stop may settle a little past it; past the margin is a fault.
const SERVO_STOP_CLEARANCE: f64 = 0.5;

/// The largest share of each joint's speed limit (times `joint_speed_scale`) that the servo
/// law's reference may ask of it: the arm lags and overshoots its reference a little, so the
/// measured speed stays clear of the limit.
const REFERENCE_SPEED_SHARE: f64 = 0.5;

/// How far ahead, s, the servo law's singularity schedule looks along the reference's motion.
const SINGULARITY_LOOKAHEAD: f64 = 0.02;

/// The fraction of [`Limits::cond_slow`](crate::laws::Limits::cond_slow) from which the servo law
/// watches where its reference leads (the reference may be nearer the singularity than the arm, by
/// the tracking lag).
const SINGULARITY_WATCH: f64 = 0.6;

/// Whether the joint speeds the reference asks for, at most `speed` in any joint, could slow
/// the servo law's reference: some joint close enough to its stop line (as in
/// [`joint_approach_scale`]) that the approach could bind, room below
/// `speed / LIMIT_APPROACH_RATE`, or `speed` above [`REFERENCE_SPEED_SHARE`] of some joint's
/// speed limit. The servo law then judges the reference's own joint speeds even while the arm,
/// lagging behind the reference, is still slow; where neither holds, those speeds cannot slow
/// the reference and need not be solved for.
fn reference_speeds_could_bind<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    clearance: f64,
    speed: f64,
) -> bool {
    let l = &params.limits;
    let share = REFERENCE_SPEED_SHARE * l.joint_speed_scale;
    (0..N).any(|i| {
        let j = &params.chain.joints[i];
        let inset = l.joint_margin + clearance;
        let room = (j.upper - inset - q[i]).min(q[i] - (j.lower + inset));
        !(room * LIMIT_APPROACH_RATE >= speed && share * j.velocity >= speed)
    })
}

/// The servo law's reference `next` (from `previous`) bounded, in place, where its motion leads
/// somewhere the arm must not go fast ([`reference_share`]) and, near a singularity, where it leads
/// the arm by more than `max_deviation` in some joint (the command level's bound on
/// `|q_cmd - q_meas|`): where the damped task cannot follow, that lead would wind up and be
/// made good at speed as the arm turns round the singularity, so it is pulled back toward the
/// arm, with the reference's rates ([`FLAG_TASK_SCALED`]). Whether `next` changed, and the
/// flags.
pub(super) fn bound_reference<const N: usize>(
    params: &Params<N>,
    terms: &ServoTerms<N>,
    rk: &rcm::RcmKinematics<N>,
    input: &Input<N>,
    (previous, next, qd_next): (&RcmReference, &mut RcmReference, &SVector<f64, N>),
) -> (bool, u32) {
    let l = &params.limits;
    let (mut changed, mut flags) = (false, 0);
    if terms.condition > SINGULARITY_WATCH * l.cond_slow {
        let lead = (terms.reference_joints(rk, &input.q, next) - input.q).amax();
        if lead > l.max_deviation {
            let at_arm = RcmReference {
                rotation: rk.shaft.rotation,
                depth: rk.depth,
                ..*next
            };
            *next = at_arm.part_way(next, l.max_deviation / lead);
            changed = true;
            flags |= FLAG_TASK_SCALED;
        }
    }
    let (share, f) = reference_share(params, terms, rk, input, (next, qd_next));
    if share < 1.0 {
        *next = previous.part_way(next, share);
        changed = true;
    }
    (changed, flags | f)
}

/// The share (0 to 1) of its motion this step that the servo law's reference keeps where that
/// motion leads somewhere the arm must not go fast, with the flags that say why: a joint's stop
/// line ([`joint_approach_scale`], [`FLAG_JOINT_APPROACH`]), a singularity ([`singularity_scale`],
/// judged at the reference's own joint positions, ahead of the arm by its tracking lag;
/// [`FLAG_NEAR_SINGULAR`] from `cond_slow`), and the joints' speed limits: the reference's joint
/// speeds at most [`REFERENCE_SPEED_SHARE`] of them ([`FLAG_TASK_SCALED`]), which near a
/// singularity the damped inverse's gain would otherwise let the wrist reach as it turns round
/// the singularity. All are judged on the joint speeds the reference itself asks for, so the arm
/// slows through the task's own tracking loops and the RCM hold stays whole; cheap tests first
/// (`qd_next`: the joint speeds this step would leave).
fn reference_share<const N: usize>(
    params: &Params<N>,
    terms: &ServoTerms<N>,
    rk: &rcm::RcmKinematics<N>,
    input: &Input<N>,
    (reference, qd_next): (&RcmReference, &SVector<f64, N>),
) -> (f64, u32) {
    let l = &params.limits;
    let clearance = SERVO_STOP_CLEARANCE * l.joint_margin;
    let near_singular = terms.condition > l.cond_slow;
    let watch_singular = terms.condition > SINGULARITY_WATCH * l.cond_slow;
    let mut flags = if near_singular { FLAG_NEAR_SINGULAR } else { 0 };
    if !(watch_singular
        || joint_approach_scale(params, &input.q, qd_next, clearance) < 1.0
        || reference_speeds_could_bind(
            params,
            &input.q,
            clearance,
            terms.reference_speed_bound(reference),
        ))
    {
        return (1.0, flags);
    }
    let speed_share = REFERENCE_SPEED_SHARE * l.joint_speed_scale;
    let v_ref = terms.reference_joint_speeds(reference);
    let approach = joint_approach_scale(params, &input.q, &v_ref, clearance);
    if approach < 1.0 {
        flags |= FLAG_JOINT_APPROACH;
    }
    let mut speed: f64 = 1.0;
    for i in 0..N {
        let allowed = speed_share * params.chain.joints[i].velocity;
        if !(v_ref[i].abs() <= allowed) {
            speed = speed.min(allowed / v_ref[i].abs());
        }
    }
    if speed < 1.0 {
        flags |= FLAG_TASK_SCALED;
    }
    let singular = if watch_singular {
        let q_ref = terms.reference_joints(rk, &input.q, reference);
        let trocar = &reference.trocar.point;
        let c_ref = servo_condition_at(params, &q_ref, trocar);
        let c_ahead = servo_condition_at(params, &(q_ref + v_ref * SINGULARITY_LOOKAHEAD), trocar);
        singularity_scale(l, c_ref, c_ahead, SINGULARITY_LOOKAHEAD)
    } else {
        1.0
    };
    (approach.min(speed).min(singular), flags)
}
