//! The external wrench from the load cell's reading: the bias and the payload's weight taken
//! away, and the share of the payload's inertial wrench the RCM laws add back (see the module
//! docs of [`laws`](super)); the tare, the quiet readings and the bounds on the payload's
//! inertia about the trocar.

use super::params::Params;
use super::reference::RcmReference;
use crate::chain::Inertia;
use crate::kinematics::{self, Fk};
use crate::wrench::{self, Wrench};
use nalgebra::{Isometry3, SVector, Vector3};

/// The largest loop gain `(1 + s) I / M` that the payload's inertia compensation may leave the
/// admittance (both RCM laws), `I` the payload's inertia along the admittance's coordinate (a
/// bound on its largest principal inertia about the trocar, or its mass for insertion), `M` the
/// virtual mass there and `s` the share of the inertial wrench added back: so
/// `s = clamp(0.8 M / I - 1, 0, 1)` (see the module docs; full compensation from `M >= 2.5 I`,
/// none below `M = 1.25 I`).
pub const PAYLOAD_COMPENSATION_LOOP_GAIN: f64 = 0.8;

/// The external wrench on the tool in world axes, moments about `point`: the raw reading minus
/// the daemon's bias and the payload's modelled weight, rotated out of the sensor frame.
pub fn external_wrench_world<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    measured: &Wrench,
    bias: &Wrench,
    point: &Vector3<f64>,
) -> Wrench {
    let sensor = fk.frame(&params.tool.sensor);
    let ext = wrench::external_wrench(
        measured,
        bias,
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    );
    wrench::to_world_about(&ext, &sensor, point)
}

/// [`external_wrench_world`] on a moving tool: the fraction `share` of the payload's inertial
/// wrench (the force and moment that accelerate it, which the reading lacks) added back, the
/// payload moving with the last link's `motion` (world; its time derivatives at the joint
/// accelerations the payload has, e.g. [`trocar_motion`]'s). `share = 0` is
/// [`external_wrench_world`]; `share = 1` is [`wrench::external_wrench_inertial`] in the world.
pub fn external_wrench_world_moving<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    measured: &Wrench,
    bias: &Wrench,
    point: &Vector3<f64>,
    motion: &kinematics::Motion,
    share: f64,
) -> Wrench {
    let sensor = fk.frame(&params.tool.sensor);
    let ext = *measured - *bias - payload_reading(params, &sensor, motion, share);
    wrench::to_world_about(&ext, &sensor, point)
}

/// What the payload alone makes the sensor read (sensor frame, about its origin) as the laws
/// model it: its weight less the share `share` of the force and moment that accelerate it in
/// the motion `motion`. The share 1 is [`wrench::payload_inertial_wrench`] itself, the share 0
/// [`wrench::payload_wrench`]. `sensor` is the sensor frame's world pose.
fn payload_reading<const N: usize>(
    params: &Params<N>,
    sensor: &Isometry3<f64>,
    motion: &kinematics::Motion,
    share: f64,
) -> Wrench {
    let (payload, g) = (&params.tool.payload, &params.chain.gravity);
    let still = wrench::payload_wrench(payload, &sensor.rotation, g);
    if share == 0.0 {
        return still;
    }
    let moving = wrench::payload_inertial_wrench(
        payload,
        &sensor.rotation,
        g,
        &motion.acceleration(&sensor.translation.vector),
        &motion.w,
        &motion.wdot,
    );
    if share == 1.0 {
        return moving;
    }
    let inertial = still - moving;
    Wrench::new(
        still.force - inertial.force * share,
        still.torque - inertial.torque * share,
    )
}

/// The raw reading that would mean "no external wrench" at `q` with the payload at rest: the
/// bias plus the payload's weight. Feeding it to a law holds the reference still (the holding
/// state: stiff, RCM locked) through the very code path that co-working uses, so switching
/// between them is bumpless. The RCM laws count the payload's inertia too (see the module
/// docs): for them, [`CommandState::quiet_reading`](super::CommandState::quiet_reading) and
/// [`ServoState::quiet_reading`](super::ServoState::quiet_reading) give the reading that means no
/// external wrench while the payload moves (this one would read the payload's inertial wrench as an
/// external one); at rest all three agree.
pub fn quiet_reading<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    bias: &Wrench,
) -> Wrench {
    let fk = kinematics::forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    wrench::payload_wrench(
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    ) + *bias
}

/// The daemon-side tare at a still configuration `q`: the bias to subtract from later readings.
pub fn tare<const N: usize>(params: &Params<N>, q: &SVector<f64, N>, measured: &Wrench) -> Wrench {
    let fk = kinematics::forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    wrench::tare(
        measured,
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    )
}

/// What the sensor reads from the payload alone at the joint positions `q` while the reference
/// `r` moves with the accelerations `alpha` and `depth_accel`: its weight less the share of its
/// inertial wrench an RCM law adds back ([`payload_parts`]). Both laws' quiet readings, less
/// the bias.
pub(super) fn moving_quiet_reading<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    r: &RcmReference,
    alpha: &Vector3<f64>,
    depth_accel: f64,
) -> Wrench {
    let fk = kinematics::forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    let (motion, share) = payload_parts(params, &fk, r, alpha, depth_accel);
    payload_reading(params, &sensor, &motion, share)
}

/// The payload's motion an RCM law assumes at its next step and the share of its inertial
/// wrench added back: the reference `r`'s over its last step about the trocar
/// ([`trocar_motion`]; `alpha` and `depth_accel` its accelerations over that step), with the
/// angular and the insertion acceleration each scaled by the share
/// [`PAYLOAD_COMPENSATION_LOOP_GAIN`] allows against the admittance's virtual mass (the
/// velocity terms are kept whole: they feed back no acceleration), all times
/// [`Params::payload_inertia_compensation`]. (The inertial wrench is its velocity terms plus
/// terms linear in the accelerations, so scaling the accelerations scales their share alone.)
pub(super) fn payload_parts<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    r: &RcmReference,
    alpha: &Vector3<f64>,
    depth_accel: f64,
) -> (kinematics::Motion, f64) {
    let p = &r.trocar.point;
    let adm = &params.admittance;
    let s_rot = compensable_share(payload_inertia_bound(params, fk, p), adm.rotation.mass());
    let s_depth = compensable_share(params.tool.payload.mass, adm.translation.mass());
    let motion = trocar_motion(
        p,
        &(r.rotation * Vector3::z()),
        &r.omega,
        &(alpha * s_rot),
        r.depth_rate,
        depth_accel * s_depth,
    );
    (motion, params.payload_inertia_compensation)
}

/// The motion of a tool that pivots about the trocar `p_r` with the angular velocity `w` and
/// acceleration `alpha` (rad/s, rad/s^2, world) and slides along its shaft direction `z` (unit,
/// world) at the insertion rate `d_dot` and acceleration `d_ddot` (m/s, m/s^2), as the last
/// link's [`kinematics::Motion`]: every body point `p` moves at `w x (p - p_r) + d_dot z` and
/// accelerates at `alpha x r + w x (w x r) + 2 d_dot w x z + d_ddot z`, `r = p - p_r` (`z`
/// turns at `w x z`). The body point at the world origin moves at `p_r x w + d_dot z`, and its
/// velocity changes at `p_r x alpha + d_dot w x z + d_ddot z`.
pub fn trocar_motion(
    trocar: &Vector3<f64>,
    z: &Vector3<f64>,
    w: &Vector3<f64>,
    alpha: &Vector3<f64>,
    d_dot: f64,
    d_ddot: f64,
) -> kinematics::Motion {
    kinematics::Motion {
        v0: trocar.cross(w) + z * d_dot,
        w: *w,
        v0dot: trocar.cross(alpha) + w.cross(z) * d_dot + z * d_ddot,
        wdot: *alpha,
    }
}

/// An upper bound on the payload's largest principal inertia about the world point `trocar` at
/// the pose `fk`, kg m^2: `lambda_max(I_c) + m |c|^2` (`I_c` its inertia about its centre of
/// mass, bounded by its largest Gershgorin row sum, exact for a diagonal tensor; `c` its centre
/// from the trocar), since `m (|c|^2 1 - c c^T) <= m |c|^2`. Exact when the centre of mass lies
/// on a principal axis of `I_c` with the largest inertia perpendicular to it, as for a scope
/// whose centre of mass is on its shaft; otherwise larger, which only lowers the compensated
/// share.
fn payload_inertia_bound<const N: usize>(
    params: &Params<N>,
    fk: &Fk<N>,
    trocar: &Vector3<f64>,
) -> f64 {
    let payload = &params.tool.payload;
    let c = fk.frame(&params.tool.sensor) * nalgebra::Point3::from(payload.com)
        - nalgebra::Point3::from(*trocar);
    inertia_about(payload, &c)
}

/// A bound on the largest principal inertia of `payload` about a point `c` from its centre of
/// mass (any axes): the largest absolute row sum of its inertia plus `m |c|^2`.
pub(super) fn inertia_about(payload: &Inertia, c: &Vector3<f64>) -> f64 {
    let i = &payload.inertia;
    let mut largest: f64 = 0.0;
    for r in 0..3 {
        largest = largest.max(i[(r, 0)].abs() + i[(r, 1)].abs() + i[(r, 2)].abs());
    }
    largest + payload.mass * c.norm_squared()
}

/// The bound on the payload's largest principal inertia about the trocar point `trocar`
/// (world, m) at the joint positions `q` that the RCM laws compare their rotational virtual
/// mass with, kg m^2 (see [`PAYLOAD_COMPENSATION_LOOP_GAIN`] and the module docs' floor: a
/// virtual mass below about 1.4 times the tool's inertia about the trocar is not stable on a
/// stiff position servo with a few cycles of latency, whatever the compensation).
pub fn payload_inertia_about_trocar<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    trocar: &Vector3<f64>,
) -> f64 {
    payload_inertia_bound(params, &kinematics::forward(&params.chain, q), trocar)
}

/// The share `clamp(0.8 M / I - 1, 0, 1)` of an inertia `inertia` that the command level may
/// compensate against the virtual mass `virtual_mass` ([`PAYLOAD_COMPENSATION_LOOP_GAIN`]).
fn compensable_share(inertia: f64, virtual_mass: f64) -> f64 {
    if !(inertia > 0.0) {
        return 1.0;
    }
    let share = PAYLOAD_COMPENSATION_LOOP_GAIN * virtual_mass / inertia - 1.0;
    // Written out so that a NaN (which validated parameters cannot produce) gives 0.
    if share > 0.0 { share.min(1.0) } else { 0.0 }
}
