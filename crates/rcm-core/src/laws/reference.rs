//! The admittance's reference in RCM coordinates ([`RcmReference`]), shared by the command and
//! servo levels, and its step under the wrench the admittance feels: the small-mass model, the
//! hold springs, the speed limits of the named points, the insertion range and the pivot cone;
//! and the first stage of both RCM laws, which measures at the trocar and advances the reference.

use super::bounds::{LIMIT_APPROACH_RATE, speed_scale};
use super::io::{
    FLAG_CONE_LIMITED, FLAG_DEPTH_LIMITED, FLAG_RELIEVING, FLAG_SPEED_LIMITED, Input, Status,
};
use super::params::{Limits, Params};
use super::payload::payload_parts;
use super::port::{rcm_status, relieve};
use crate::kinematics::{self, Fk};
use crate::mass_damper::Admittance;
use crate::rcm::{Shaft, Trocar};
use crate::wrench::{self, Wrench};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The admittance's reference in RCM coordinates, shared by the command and servo levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RcmReference {
    /// The registered trocar.
    pub trocar: Trocar,
    /// Tool orientation reference, world.
    pub rotation: UnitQuaternion<f64>,
    /// Insertion depth reference, m.
    pub depth: f64,
    /// Angular velocity of the reference (pivot and roll), rad/s, world.
    pub omega: Vector3<f64>,
    /// Insertion rate of the reference, m/s.
    pub depth_rate: f64,
    /// Orientation the weak hold spring pulls toward, world.
    pub hold_rotation: UnitQuaternion<f64>,
    /// Depth the weak hold spring pulls toward, m.
    pub hold_depth: f64,
    /// The trocar point as registered, world, m (relief stays within its bound of it).
    pub registered: Vector3<f64>,
    /// Relief's low-passed reading at the trocar ([`Relief::filter`](super::Relief::filter)): the
    /// lateral force, world, N (zero at start and while relief is off) ...
    pub wall: Vector3<f64>,
    /// ... and the pivot moment about the trocar, world, N m.
    pub wall_moment: Vector3<f64>,
}

impl RcmReference {
    /// Bumpless start: the reference is the measured shaft's orientation and depth, at rest.
    pub fn start(trocar: Trocar, shaft: &Shaft) -> Self {
        let depth = shaft.depth(&trocar.point);
        Self {
            trocar,
            rotation: shaft.rotation,
            depth,
            omega: Vector3::zeros(),
            depth_rate: 0.0,
            hold_rotation: shaft.rotation,
            hold_depth: depth,
            registered: trocar.point,
            wall: Vector3::zeros(),
            wall_moment: Vector3::zeros(),
        }
    }

    /// The tool pose the reference describes: rotation `R`, origin on the shaft so that the
    /// shaft passes through the trocar and the tip is `depth` past it.
    pub fn tool_pose(&self, tip_offset: f64) -> Isometry3<f64> {
        let z = self.rotation * Vector3::z();
        let origin = self.trocar.point + z * (self.depth - tip_offset);
        Isometry3::from_parts(Translation3::from(origin), self.rotation)
    }
}

impl RcmReference {
    /// The reference's task rates: angular velocity (rad/s) and insertion rate (m/s).
    pub(super) fn task_rates(&self) -> nalgebra::Vector4<f64> {
        nalgebra::Vector4::new(self.omega.x, self.omega.y, self.omega.z, self.depth_rate)
    }

    /// The reference `s` (0 to 1) of the way from `self` to `next`: orientation and depth
    /// interpolated, rates scaled by `s`; the rest (trocar, hold pose) is `next`'s.
    pub(super) fn part_way(&self, next: &RcmReference, s: f64) -> RcmReference {
        RcmReference {
            rotation: self.rotation.slerp(&next.rotation, s),
            depth: self.depth + (next.depth - self.depth) * s,
            omega: next.omega * s,
            depth_rate: next.depth_rate * s,
            ..*next
        }
    }
}

/// The external wrench `ext` (world, about the trocar) as the admittance feels it, split along
/// the shaft direction `z` (the reference's, unit): the pivot moment through the moment deadband
/// as a vector, the roll moment through it as a scalar, the axial force through the force
/// deadband as a scalar. A part inside its deadband is exactly zero. The lateral force at the
/// trocar drives no motion and has no deadband: only the servo law's feed-forward uses it, and
/// what the feed-forward leaves of it the RCM loop alone must resist (a deadband of 0.75 N there
/// cost 1 to 3 mm of RCM error under a push; a residual lateral bias of a tenth of a newton
/// fed forward moves the RCM by a tenth of a newton over the RCM stiffness).
fn felt_wrench(adm: &Admittance, ext: &Wrench, z: &Vector3<f64>) -> wrench::RcmWrench {
    let parts = wrench::rcm_decompose(ext, &nalgebra::Unit::new_unchecked(*z));
    wrench::RcmWrench {
        pivot_moment: adm.moment_deadband.apply_vec(parts.pivot_moment),
        roll_moment: adm.moment_deadband.apply(parts.roll_moment),
        axial_force: adm.force_deadband.apply(parts.axial_force),
        lateral_force: parts.lateral_force,
    }
}

/// Advance an RCM reference under the felt wrench ([`felt_wrench`], split along the reference's
/// shaft): the small-mass model in RCM coordinates, the hold springs, the speed limits per named
/// point, the insertion range and the pivot cone. Returns the flags raised and the commanded
/// tool-origin and tip speeds.
fn advance_reference(
    adm: &Admittance,
    limits: &Limits,
    tip_offset: f64,
    r: &mut RcmReference,
    felt: &wrench::RcmWrench,
    dt: f64,
) -> (u32, f64, f64) {
    let z = r.rotation * Vector3::z();
    // Moments about the trocar drive the pivot and roll, the axial force the insertion; the
    // lateral force at the trocar drives nothing (the projector N_p of eq. 21).
    let (pivot, roll, axial) = (felt.pivot_moment, felt.roll_moment, felt.axial_force);
    let spring_rot = kinematics::log_rotation(&(r.hold_rotation * r.rotation.inverse()));
    let moment = pivot + z * roll + spring_rot * adm.hold_stiffness_rot;
    let force = axial + (r.hold_depth - r.depth) * adm.hold_stiffness;
    let mut omega = adm.rotation.step_vec(r.omega, moment, dt);
    let mut depth_rate = adm.translation.step(r.depth_rate, force, dt);
    let mut flags = 0;

    // Insertion range and pivot cone are approached gently: the rate toward a limit may not
    // exceed `LIMIT_APPROACH_RATE` times the room left, so the reference slows down
    // continuously (exponentially, with a 0.2 s time constant) instead of stopping with a jump
    // in velocity that the servo could not follow without losing the RCM. At the limit the rate
    // toward it is zero: never past the maximum depth, never out through the port.
    let k = LIMIT_APPROACH_RATE;
    let room_in = (limits.depth_max - r.depth).max(0.0);
    let room_out = (r.depth - limits.depth_min).max(0.0);
    if depth_rate > k * room_in {
        depth_rate = k * room_in;
        flags |= FLAG_DEPTH_LIMITED;
    } else if -depth_rate > k * room_out {
        depth_rate = -k * room_out;
        flags |= FLAG_DEPTH_LIMITED;
    }
    let axis = r.trocar.axis.into_inner();
    let away = axis.cross(&z);
    let s = away.norm();
    let angle = nalgebra::RealField::atan2(s, z.dot(&axis));
    if s > 0.0 {
        let u = away / s;
        let opening = omega.dot(&u);
        let allowed = k * (limits.pivot_cone - angle).max(0.0);
        if opening > allowed {
            omega -= u * (opening - allowed);
            flags |= FLAG_CONE_LIMITED;
        }
    }
    // Speeds of the named points: p = p_r + s z moves at w x (s z) + d_dot z.
    let point_speed = |offset: &Vector3<f64>| (omega.cross(offset) + z * depth_rate).norm();
    let tip = z * r.depth;
    let origin = z * (r.depth - tip_offset);
    let grasp = origin + r.rotation * limits.grasp_point;
    let (v_tip, v_origin, v_grasp) = (point_speed(&tip), point_speed(&origin), point_speed(&grasp));
    let scale = speed_scale(&[
        (v_tip, limits.tip_speed),
        (v_origin, limits.tool_speed),
        (v_grasp, limits.grasp_speed),
    ]);
    if scale < 1.0 {
        omega *= scale;
        depth_rate *= scale;
        flags |= FLAG_SPEED_LIMITED;
    }
    r.rotation = UnitQuaternion::from_scaled_axis(omega * dt) * r.rotation;
    r.depth = (r.depth + depth_rate * dt).clamp(limits.depth_min, limits.depth_max);
    r.omega = omega;
    r.depth_rate = depth_rate;
    (flags, v_origin * scale, v_tip * scale)
}

/// What the first stage of an RCM law ([`advance_rcm`]) leaves for the rest of its step.
pub(super) struct RcmAdvance {
    /// The step's status: the measurements at the trocar ([`rcm_status`]), the commanded speeds
    /// of the tool origin and the scope tip (m/s), and the flags raised by the reference's
    /// limits and by relief; the law adds the condition and its own flags.
    pub(super) status: Status,
    /// The reference advanced over the step (with relief's move of the trocar).
    pub(super) reference: RcmReference,
    /// The wrench the admittance felt ([`felt_wrench`]: world, about the trocar, N and N m).
    pub(super) felt: wrench::RcmWrench,
    /// The shaft direction `felt` was split along: the reference's before its step (unit, world).
    pub(super) z: Vector3<f64>,
}

/// The first stage of both RCM laws at the measured pose (`fk`, `shaft`): the payload moving as
/// the reference `previous` did over its last step (its accelerations `alpha`, rad/s^2, world,
/// and `depth_accel`, m/s^2; see the module docs of [`laws`](super)), the measurements at its
/// trocar with the reading less the sensor `bias`, trocar force relief, and the reference
/// advanced under the felt wrench ([`advance_reference`]).
pub(super) fn advance_rcm<const N: usize>(
    params: &Params<N>,
    (fk, shaft): (&Fk<N>, &Shaft),
    input: &Input<N>,
    bias: &Wrench,
    previous: &RcmReference,
    (alpha, depth_accel): (&Vector3<f64>, f64),
) -> RcmAdvance {
    let dt = input.dt;
    let payload = payload_parts(params, fk, previous, alpha, depth_accel);
    let (mut status, ext, parts) =
        rcm_status(params, fk, shaft, input, bias, &previous.trocar, &payload);
    let mut reference = *previous;
    let relieved = relieve(params, (fk, shaft), &mut reference, &parts, dt);
    let z = reference.rotation * Vector3::z();
    let felt = felt_wrench(&params.admittance, &ext, &z);
    let (flags, v_origin, v_tip) = advance_reference(
        &params.admittance,
        &params.limits,
        params.tool.tip_offset,
        &mut reference,
        &felt,
        dt,
    );
    status.tool_speed = v_origin;
    status.tip_speed = v_tip;
    status.flags = if relieved {
        flags | FLAG_RELIEVING
    } else {
        flags
    };
    RcmAdvance {
        status,
        reference,
        felt,
        z,
    }
}
