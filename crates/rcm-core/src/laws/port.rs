//! What the RCM laws measure at the trocar: the status of a step (RCM error, depth, pivot angle,
//! the external wrench about the trocar), the body wall's force consistent with the reading for
//! any hand height, and trocar force relief, which moves the registered RCM by it.

use super::io::{Input, Status};
use super::params::Params;
use super::payload::external_wrench_world_moving;
use super::reference::RcmReference;
use crate::kinematics::{self, Fk};
use crate::rcm::{Shaft, Trocar};
use crate::wrench::{self, Wrench};
use nalgebra::Vector3;

/// Measurements at the trocar shared by both RCM laws: the status, the external wrench (world,
/// about the trocar; the payload moving with `payload.0`, the share `payload.1` of its inertial
/// wrench added back) and its parts along the shaft (what relief filters).
pub(super) fn rcm_status<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    input: &Input<N>,
    bias: &Wrench,
    trocar: &Trocar,
    payload: &(kinematics::Motion, f64),
) -> (Status, Wrench, wrench::RcmWrench) {
    let (motion, share) = payload;
    let ext = external_wrench_world_moving(
        params,
        fk,
        &input.wrench,
        bias,
        &trocar.point,
        motion,
        *share,
    );
    let z = nalgebra::Unit::new_unchecked(shaft.z);
    let parts = wrench::rcm_decompose(&ext, &z);
    let mut status = Status::empty();
    status.rcm_error = shaft.rcm_error(&trocar.point);
    status.depth = shaft.depth(&trocar.point);
    status.pivot_angle = shaft.pivot_angle(&trocar.axis);
    status.external = ext;
    let wall = trocar_force_bounds(params, fk, shaft, trocar, &parts);
    status.trocar_force = wall.lower;
    status.trocar_force_upper = wall.upper;
    status.trocar_force_at_grasp = trocar_force_estimate(params, shaft, trocar, &parts).norm();
    (status, ext, parts)
}

/// Move the registered RCM toward the body wall's rest point (see [`Relief`](super::Relief)), for
/// the reading `parts` at the reference's trocar. Returns whether it moved.
///
/// The reading is low-passed before the least wall force is taken from it, not after: the
/// tool's vibration and the sensor's noise are zero-mean in the wrench and average out there,
/// while the least force of each reading (the point of a segment nearest zero, not linear in
/// the reading) does not average them out. On the simulated industrial arm at the servo level
/// the payload's vibration behind elastic joints swings each reading's least wall force between
/// 0 and 3.5 N while the wall feels under 1 N; filtered after, those swings drove relief and
/// raised the true standing wall force in push-y from 0.05 to 0.34 N (`tests/sim_relief.rs`).
pub(super) fn relieve<const N: usize>(
    params: &Params<N>,
    (fk, shaft): (&Fk<N>, &Shaft),
    r: &mut RcmReference,
    parts: &wrench::RcmWrench,
    dt: f64,
) -> bool {
    let relief = &params.relief;
    if relief.rate <= 0.0 {
        return false;
    }
    let k = dt / (relief.filter + dt);
    r.wall += (parts.lateral_force - r.wall) * k;
    r.wall_moment += (parts.pivot_moment - r.wall_moment) * k;
    let filtered = wrench::RcmWrench {
        lateral_force: r.wall,
        pivot_moment: r.wall_moment,
        ..*parts
    };
    let wall = trocar_force_bounds(params, fk, shaft, &r.trocar, &filtered).least;
    let force = wall.norm();
    let excess = force - relief.deadband;
    if !(excess > 0.0) {
        return false;
    }
    let mut step = wall * (excess / force * relief.rate * dt / relief.wall_stiffness);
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

/// The range of heights above the trocar, along the shaft, at which the surgeon's hand may push
/// the tool and be measured, m: from [`Limits::hand_min_height`](super::Limits::hand_min_height) to
/// the sensor origin's height (from the pose `fk`; it falls as the scope goes in). The range is
/// empty (`lo >= hi`) when the sensor is that close to the trocar or below it.
pub fn hand_height_range<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    trocar: &Trocar,
) -> (f64, f64) {
    let sensor = fk.frame(&params.tool.sensor).translation.vector;
    (
        params.limits.hand_min_height,
        (trocar.point - sensor).dot(&shaft.z),
    )
}

/// The body wall's lateral forces on the shaft at the trocar consistent with the external
/// wrench `parts` (world, about the trocar, split along the measured shaft) for a hand at any
/// height in [`hand_height_range`]: the least (vector and magnitude) and the largest magnitude,
/// N ([`wrench::wall_force_bounds`]). An empty height range gives the whole lateral force.
pub fn trocar_force_bounds<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    shaft: &Shaft,
    trocar: &Trocar,
    parts: &wrench::RcmWrench,
) -> wrench::WallForce {
    let (lo, hi) = hand_height_range(params, fk, shaft, trocar);
    wrench::wall_force_bounds(parts, &nalgebra::Unit::new_unchecked(shaft.z), lo, hi)
}

/// The body wall's lateral force on the shaft at the trocar, world, N, if the hand is at the
/// grasp point ([`Limits::grasp_point`](super::Limits::grasp_point)).
///
/// The sensor sees the hand and the body wall together. The wall pushes at the trocar, so it
/// has no moment about it; a hand at the grasp point, a distance `l` above the trocar along the
/// shaft, pushing with a lateral force `F` has the moment `M = -l z x F` about it, so
/// `F = (z x M) / l`. What remains of the lateral force is the wall's. With the grasp point at or
/// below the trocar the hand cannot be told apart and the whole lateral force is reported.
/// A hand elsewhere makes this estimate wrong by `F (l_hand - l) / l`; [`trocar_force_bounds`]
/// does not assume where the hand is.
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
