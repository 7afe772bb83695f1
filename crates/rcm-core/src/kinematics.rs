//! Forward kinematics, frame Jacobians and the `Jdot q_dot` drift terms.
//!
//! All results are in world coordinates (m, rad, m/s, rad/s). Jacobians are 6 x N, world-aligned,
//! taken at a world point rigidly attached to the last link, linear rows first:
//! `[v_p; w] = J(p) q_dot`.
//!
//! `Jdot q_dot` for a frame point means, here and everywhere in rcm-core, the point's *classical*
//! acceleration (the second time derivative of its world position) and the link's angular
//! acceleration, both evaluated at `q_ddot = 0`; so `a_p = J(p) q_ddot + Jdot q_dot` exactly. The
//! tests check this by finite differences along trajectories.

use crate::chain::{Chain, JointKind};
use nalgebra::{
    ComplexField, Isometry3, Matrix3, Quaternion, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector3, Vector6,
};

/// The world pose of every moving link and the world joint axes, for one configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fk<const N: usize> {
    /// Pose of link i+1 (the link joint i moves) in the world.
    pub links: [Isometry3<f64>; N],
    /// Unit axis of joint i in world coordinates.
    pub axes: [Vector3<f64>; N],
    /// Origin of joint i's frame (a point on its axis) in world coordinates, m.
    pub origins: [Vector3<f64>; N],
    /// The kind of each joint.
    pub kinds: [JointKind; N],
}

/// Where a unit vector points: along a coordinate axis of its frame, with the sign +1 or -1, or
/// anywhere else. Most joint axes and most joint offsets of a URDF are of the first kind, and
/// products with them reduce to picking a matrix column.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Along {
    /// `sign * e_x`.
    X(f64),
    /// `sign * e_y`.
    Y(f64),
    /// `sign * e_z`.
    Z(f64),
    /// Any other direction.
    Other,
}

/// Classifies `a` by exact comparison with zero, so a fast path computes what the general
/// formula would (up to the sign of a zero).
#[inline(always)]
fn along(a: &Vector3<f64>) -> Along {
    if a.y == 0.0 && a.z == 0.0 {
        Along::X(a.x)
    } else if a.z == 0.0 && a.x == 0.0 {
        Along::Y(a.y)
    } else if a.x == 0.0 && a.y == 0.0 {
        Along::Z(a.z)
    } else {
        Along::Other
    }
}

/// `m * v` with `v` classified as `kind` (for a coordinate direction, a scaled column).
#[inline(always)]
fn rotate(m: &Matrix3<f64>, v: &Vector3<f64>, kind: Along) -> Vector3<f64> {
    match kind {
        Along::X(x) => m.column(0) * x,
        Along::Y(y) => m.column(1) * y,
        Along::Z(z) => m.column(2) * z,
        Along::Other => m * v,
    }
}

/// The rotation matrix of a unit quaternion; its columns are the rotated coordinate axes.
#[inline(always)]
pub(crate) fn quaternion_matrix(q: &Quaternion<f64>) -> Matrix3<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let (x2, y2, z2) = (x + x, y + y, z + z);
    let (xx, yy, zz) = (x * x2, y * y2, z * z2);
    let (xy, xz, yz) = (x * y2, x * z2, y * z2);
    let (wx, wy, wz) = (w * x2, w * y2, w * z2);
    Matrix3::new(
        1.0 - yy - zz,
        xy - wz,
        xz + wy,
        xy + wz,
        1.0 - xx - zz,
        yz - wx,
        xz - wy,
        yz + wx,
        1.0 - xx - yy,
    )
}

/// `q * (c + s a)`: the rotation `q` followed, in its own axes, by a turn about the unit axis
/// `a` whose half angle has sine `s` and cosine `c`. For a coordinate axis this is eight
/// products instead of sixteen.
#[inline(always)]
fn turn(q: &Quaternion<f64>, a: &Vector3<f64>, kind: Along, s: f64, c: f64) -> Quaternion<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    match kind {
        Along::X(sign) => {
            let s = s * sign;
            Quaternion::new(w * c - x * s, x * c + w * s, y * c + z * s, z * c - y * s)
        }
        Along::Y(sign) => {
            let s = s * sign;
            Quaternion::new(w * c - y * s, x * c - z * s, y * c + w * s, z * c + x * s)
        }
        Along::Z(sign) => {
            let s = s * sign;
            Quaternion::new(w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s)
        }
        Along::Other => q * Quaternion::from_parts(c, a * s),
    }
}

/// Whether a rotation is exactly the identity (as most URDF joint origins are).
#[inline(always)]
fn is_identity(r: &UnitQuaternion<f64>) -> bool {
    r.i == 0.0 && r.j == 0.0 && r.k == 0.0 && r.w == 1.0
}

/// Forward kinematics: the world pose of every link at joint positions `q` (rad or m).
///
/// Each link's orientation is the parent's quaternion times the joint origin's rotation (skipped
/// when it is the identity) times the joint's turn, formed from one `sin_cos` of the half angle;
/// the joint axis and the next joint's origin come from that quaternion's rotation matrix, which
/// is built once per link.
pub fn forward<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> Fk<N> {
    // Filled in place: separate arrays moved into the result at the end cost a copy of each.
    let mut fk = Fk {
        links: [Isometry3::identity(); N],
        axes: [Vector3::zeros(); N],
        origins: [Vector3::zeros(); N],
        kinds: [JointKind::Revolute; N],
    };
    // The pose of the current parent link: orientation, its matrix, origin.
    let mut rot = *chain.base.rotation.quaternion();
    let mut mat = quaternion_matrix(&rot);
    let mut pos = chain.base.translation.vector;
    for i in 0..N {
        let joint = &chain.joints[i];
        let offset = &joint.origin.translation.vector;
        let origin = pos + rotate(&mat, offset, along(offset));
        if !is_identity(&joint.origin.rotation) {
            rot *= joint.origin.rotation.quaternion();
            mat = quaternion_matrix(&rot);
        }
        let local = joint.axis.into_inner();
        let kind = along(&local);
        let axis = rotate(&mat, &local, kind);
        fk.axes[i] = axis;
        fk.origins[i] = origin;
        fk.kinds[i] = joint.kind;
        match joint.kind {
            JointKind::Revolute => {
                let (s, c) = ComplexField::sin_cos(q[i] * 0.5);
                rot = turn(&rot, &local, kind, s, c);
                mat = quaternion_matrix(&rot);
                pos = origin;
            }
            JointKind::Prismatic => {
                pos = origin + axis * q[i];
            }
        }
        fk.links[i] =
            Isometry3::from_parts(Translation3::from(pos), UnitQuaternion::new_unchecked(rot));
    }
    fk
}

impl<const N: usize> Fk<N> {
    /// Pose of the last link in the world.
    #[inline]
    pub fn last(&self) -> Isometry3<f64> {
        // A chain always has at least one joint where it is used; an empty chain is the base.
        if N == 0 {
            Isometry3::identity()
        } else {
            self.links[N - 1]
        }
    }

    /// World pose of a frame fixed to the last link at `local` (its pose in the last link).
    #[inline]
    pub fn frame(&self, local: &Isometry3<f64>) -> Isometry3<f64> {
        self.last() * local
    }

    /// The geometric Jacobian at world point `p` rigidly attached to the last link:
    /// `[v_p; w] = J q_dot`, linear rows first.
    pub fn jacobian(&self, p: &Vector3<f64>) -> SMatrix<f64, 6, N> {
        let mut j = SMatrix::<f64, 6, N>::zeros();
        for i in 0..N {
            let a = self.axes[i];
            let (lin, ang) = match self.kinds[i] {
                JointKind::Revolute => (a.cross(&(p - self.origins[i])), a),
                JointKind::Prismatic => (a, Vector3::zeros()),
            };
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&ang);
        }
        j
    }

    /// The twist of the last link at the world origin and its time derivative at `q_ddot = 0`.
    /// See [`Motion`].
    pub fn motion(&self, qd: &SVector<f64, N>) -> Motion {
        // Spatial velocity of the current link as (V, w): V is the velocity of the body point
        // passing through the world origin, so any body point x moves at V + w x x. Joint i adds
        // the twist S_i q_dot_i with S_i = (o_i x a_i, a_i) for a revolute joint and (a_i, 0) for
        // a prismatic one; S_i is fixed in the parent link, so at q_ddot = 0 it adds the
        // parent's velocity crossed with it: (w x u + V x a, w x a) for S_i q_dot_i = (u, a).
        let mut v = Vector3::zeros();
        let mut w = Vector3::zeros();
        let mut vdot = Vector3::zeros();
        let mut wdot = Vector3::zeros();
        for i in 0..N {
            let a = self.axes[i] * qd[i];
            match self.kinds[i] {
                JointKind::Revolute => {
                    let u = self.origins[i].cross(&a);
                    vdot += w.cross(&u) + v.cross(&a);
                    wdot += w.cross(&a);
                    v += u;
                    w += a;
                }
                JointKind::Prismatic => {
                    vdot += w.cross(&a);
                    v += a;
                }
            }
        }
        Motion {
            v0: v,
            w,
            v0dot: vdot,
            wdot,
        }
    }
}

/// The last link's motion: its spatial velocity at the world origin and that velocity's time
/// derivative at `q_ddot = 0` (m/s, rad/s, m/s^2, rad/s^2); or any rigid motion so described
/// (its time derivatives then at whatever accelerations it has).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Velocity of the body point passing through the world origin.
    pub v0: Vector3<f64>,
    /// Angular velocity.
    pub w: Vector3<f64>,
    /// Time derivative of `v0` at `q_ddot = 0`.
    pub v0dot: Vector3<f64>,
    /// Angular acceleration at `q_ddot = 0`.
    pub wdot: Vector3<f64>,
}

impl Motion {
    /// Velocity of the body point at world position `p`, m/s.
    #[inline]
    pub fn velocity(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.v0 + self.w.cross(p)
    }

    /// Classical acceleration at `q_ddot = 0` of the body point at world position `p`, m/s^2.
    #[inline]
    pub fn acceleration(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.v0dot + self.wdot.cross(p) + self.w.cross(&self.velocity(p))
    }

    /// `Jdot q_dot` at point `p`: `[a_p(q_ddot = 0); wdot(q_ddot = 0)]`.
    #[inline]
    pub fn jdot_qdot(&self, p: &Vector3<f64>) -> Vector6<f64> {
        let a = self.acceleration(p);
        Vector6::new(a.x, a.y, a.z, self.wdot.x, self.wdot.y, self.wdot.z)
    }
}

/// `Jdot q_dot` at a world point `p` on the last link (see the module doc for its meaning).
pub fn jdot_qdot<const N: usize>(
    fk: &Fk<N>,
    qd: &SVector<f64, N>,
    p: &Vector3<f64>,
) -> Vector6<f64> {
    fk.motion(qd).jdot_qdot(p)
}

/// Rotation vector (axis times angle, rad) of a rotation, through libm.
#[inline]
pub fn log_rotation(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    r.scaled_axis()
}

/// The 6-vector pose error `[p_target - p; log(R_target R^T)]` (m, rad), world axes.
#[inline]
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = log_rotation(&(target.rotation * current.rotation.inverse()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

#[cfg(test)]
mod tests {
    //! The fast paths of [`forward`] against the chain's defining composition
    //! `T_{i+1} = T_i * origin_i * motion(axis_i, q_i)` with nalgebra's isometries, on a chain
    //! that exercises every branch: a moved base, rotated joint origins, offsets off the
    //! coordinate axes, negative and oblique axes and a prismatic joint.

    use super::*;
    use crate::chain::{Inertia, Joint};
    use nalgebra::{Unit, Vector3};

    fn joint(kind: JointKind, origin: Isometry3<f64>, axis: Vector3<f64>) -> Joint {
        Joint {
            kind,
            origin,
            axis: Unit::new_normalize(axis),
            lower: -3.0,
            upper: 3.0,
            velocity: 1.0,
            effort: 1.0,
            armature: 0.0,
            inertia: Inertia::zero(),
        }
    }

    fn mixed_chain() -> Chain<6> {
        let shifted = |x, y, z| Isometry3::translation(x, y, z);
        let turned = |x, y, z, r: Vector3<f64>| {
            Isometry3::from_parts(
                Translation3::new(x, y, z),
                UnitQuaternion::from_scaled_axis(r),
            )
        };
        Chain {
            base: turned(0.1, -0.2, 0.3, Vector3::new(0.2, -0.1, 0.7)),
            joints: [
                joint(JointKind::Revolute, shifted(0.0, 0.0, 0.4), Vector3::z()),
                joint(
                    JointKind::Revolute,
                    turned(0.05, 0.03, 0.0, Vector3::new(0.0, 0.3, 0.0)),
                    -Vector3::x(),
                ),
                joint(
                    JointKind::Prismatic,
                    shifted(0.0, 0.0, 0.3),
                    Vector3::new(0.3, -0.4, 0.5),
                ),
                joint(
                    JointKind::Revolute,
                    shifted(0.01, 0.2, -0.03),
                    Vector3::new(0.6, 0.0, 0.8),
                ),
                joint(
                    JointKind::Revolute,
                    turned(0.0, 0.1, 0.0, Vector3::new(-0.4, 0.2, 0.1)),
                    -Vector3::y(),
                ),
                joint(JointKind::Prismatic, shifted(0.0, 0.0, 0.05), Vector3::z()),
            ],
            gravity: Vector3::new(0.0, 0.0, -9.81),
        }
    }

    /// The chain's definition, composed with nalgebra's general isometry products.
    fn reference(chain: &Chain<6>, q: &SVector<f64, 6>) -> [Isometry3<f64>; 6] {
        let mut out = [Isometry3::identity(); 6];
        let mut t = chain.base;
        for (i, j) in chain.joints.iter().enumerate() {
            let motion = match j.kind {
                JointKind::Revolute => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&j.axis, q[i]),
                ),
                JointKind::Prismatic => {
                    Isometry3::translation(j.axis.x * q[i], j.axis.y * q[i], j.axis.z * q[i])
                }
            };
            t = t * j.origin * motion;
            out[i] = t;
        }
        out
    }

    #[test]
    fn fast_paths_agree_with_the_composed_isometries() {
        let chain = mixed_chain();
        let mut worst: f64 = 0.0;
        for n in 0..200 {
            let x = n as f64 * 0.37;
            let q = SVector::<f64, 6>::from_fn(|i, _| 2.5 * ComplexField::sin(x + 1.3 * i as f64));
            let fk = forward(&chain, &q);
            let want = reference(&chain, &q);
            let mut frame = chain.base;
            for i in 0..6 {
                let got = fk.links[i];
                worst = worst
                    .max((got.translation.vector - want[i].translation.vector).amax())
                    .max(got.rotation.angle_to(&want[i].rotation));
                // Joint i's frame is the parent link's pose times the joint origin.
                frame *= chain.joints[i].origin;
                let axis = frame.rotation * chain.joints[i].axis.into_inner();
                worst = worst
                    .max((fk.origins[i] - frame.translation.vector).amax())
                    .max((fk.axes[i] - axis).amax());
                frame = want[i];
            }
        }
        assert!(worst < 1e-14, "largest difference {worst:e} (m or rad)");
    }

    #[test]
    fn acceleration_at_zero_qdd_matches_second_differences_on_the_mixed_chain() {
        let chain = mixed_chain();
        let q0 = SVector::<f64, 6>::from([0.3, -0.7, 0.1, 1.1, -0.4, 0.05]);
        let qd = SVector::<f64, 6>::from([0.8, -0.5, 0.3, 1.2, -0.9, 0.2]);
        // A body point off every axis, in the last link's frame.
        let local = Vector3::new(0.03, -0.05, 0.12);
        let point = |t: f64| {
            let fk = forward(&chain, &(q0 + qd * t));
            fk.last().transform_point(&local.into()).coords
        };
        let h = 1e-4;
        let fd = (point(h) - point(0.0) * 2.0 + point(-h)) / (h * h);
        let fk = forward(&chain, &q0);
        let p = point(0.0);
        let got = jdot_qdot(&fk, &qd, &p);
        let err = (got.fixed_rows::<3>(0) - fd).amax();
        assert!(err < 1e-5, "acceleration differs by {err:e} m/s^2");
        // The velocity from the same motion agrees with the Jacobian.
        let v = fk.motion(&qd).velocity(&p);
        let jv = fk.jacobian(&p).fixed_rows::<3>(0) * qd;
        assert!((v - jv).amax() < 1e-14);
    }
}
