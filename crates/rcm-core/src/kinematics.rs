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
use nalgebra::{Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6};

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

/// The pose of a joint's child relative to its joint frame for position `q` (rad or m).
#[inline]
pub(crate) fn joint_motion(kind: JointKind, axis: &Vector3<f64>, q: f64) -> Isometry3<f64> {
    match kind {
        JointKind::Revolute => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(*axis), q),
        ),
        JointKind::Prismatic => {
            Isometry3::from_parts(Translation3::from(axis * q), UnitQuaternion::identity())
        }
    }
}

/// Forward kinematics: the world pose of every link at joint positions `q`.
pub fn forward<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> Fk<N> {
    let mut links = [Isometry3::identity(); N];
    let mut axes = [Vector3::zeros(); N];
    let mut origins = [Vector3::zeros(); N];
    let mut kinds = [JointKind::Revolute; N];
    let mut parent = chain.base;
    for i in 0..N {
        let joint = &chain.joints[i];
        let frame = parent * joint.origin;
        let axis = joint.axis.into_inner();
        axes[i] = frame.rotation * axis;
        origins[i] = frame.translation.vector;
        kinds[i] = joint.kind;
        parent = frame * joint_motion(joint.kind, &axis, q[i]);
        links[i] = parent;
    }
    Fk {
        links,
        axes,
        origins,
        kinds,
    }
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
        // passing through the world origin, so any body point x moves at V + w x x.
        let mut v = Vector3::zeros();
        let mut w = Vector3::zeros();
        let mut vdot = Vector3::zeros();
        let mut wdot = Vector3::zeros();
        for i in 0..N {
            let a = self.axes[i];
            let o = self.origins[i];
            let rate = qd[i];
            // The axis and the joint origin are fixed in the parent link.
            let adot = w.cross(&a);
            match self.kinds[i] {
                JointKind::Revolute => {
                    let odot = v + w.cross(&o);
                    vdot += (odot.cross(&a) + o.cross(&adot)) * rate;
                    wdot += adot * rate;
                    v += o.cross(&a) * rate;
                    w += a * rate;
                }
                JointKind::Prismatic => {
                    vdot += adot * rate;
                    v += a * rate;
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
/// derivative at `q_ddot = 0` (m/s, rad/s, m/s^2, rad/s^2).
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
