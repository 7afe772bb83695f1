//! Rigid-body dynamics of the serial chain: inverse dynamics by the recursive Newton-Euler
//! algorithm (RNEA), the joint-space mass matrix by the composite-rigid-body algorithm (CRBA),
//! gravity torques, the drives' reflected rotor inertia (armature), and the kinetic and potential
//! energy of the links.
//!
//! ## Conventions
//! - Joint positions q in rad (revolute) or m (prismatic), speeds in rad/s or m/s, accelerations
//!   in rad/s^2 or m/s^2; generalised forces in N m (revolute) or N (prismatic).
//! - The chain follows [`crate::chain`]: `T_{i+1} = T_i * origin_i * motion(axis_i, q_i)` with
//!   `T_0 = chain.base`, and each link's inertia is given in its own frame.
//! - Gravity is [`Chain::gravity`] (world axes, m/s^2). Every function works internally in the
//!   base link's frame; the results (torques, energies) do not depend on that choice, and inputs
//!   given in world axes are rotated into it.
//! - The link inertias alone make up [`rnea`] and [`mass_matrix`]. The armature (each drive's
//!   reflected rotor inertia, [`crate::Joint::armature`]) is added by [`inverse_dynamics`] and
//!   [`mass_matrix_with_armature`]: it adds `armature_i * q_ddot_i` to joint i's torque, and
//!   nothing else (the rotor's gyroscopic coupling with the link motion is neglected, as usual).
//!
//! ## Guarantees
//! No allocation (every buffer is a stack array sized by `N`), no panic on any input. A NaN or an
//! infinity in q, q_dot, q_ddot, an external wrench or the chain itself is not detected here: it
//! propagates, and the output then holds NaN or infinite entries (callers that need a refusal
//! check their inputs first, as the control laws do). Sines and cosines go through `libm`, so
//! results are bit-identical in every build.
//!
//! ## Method
//! Link poses, joint axes and velocities are propagated outwards in the base frame. RNEA forms
//! each link's inertial force and moment (about the base origin) in that frame and sums them
//! inwards, so the backward pass needs no coordinate transforms; the joint torque is the summed
//! wrench's moment about the joint axis (revolute) or its force along it (prismatic). CRBA
//! expresses every link's spatial inertia about the base origin, where composite inertias are
//! plain sums, and projects them on the joints' motion subspaces.

use nalgebra::{ComplexField, Matrix3, SMatrix, SVector, Vector3};

use crate::chain::{Chain, Joint, JointKind};
use crate::kinematics::{Fk, quaternion_matrix};
use crate::linalg;

/// Pose of one link and the line of the joint that moves it, in the base link's frame.
#[derive(Clone, Copy)]
struct LinkFrame {
    /// Rotation from the link's axes into base axes.
    rot: Matrix3<f64>,
    /// Origin of the link frame, m. For a revolute joint it lies on the joint axis.
    origin: Vector3<f64>,
    /// Unit joint axis in base axes.
    axis: Vector3<f64>,
}

impl LinkFrame {
    /// The base link itself.
    #[inline(always)]
    fn base() -> Self {
        Self {
            rot: Matrix3::identity(),
            origin: Vector3::zeros(),
            axis: Vector3::zeros(),
        }
    }

    /// The frame of the link that `joint` moves, at joint position `q` (rad or m), given this
    /// frame as its parent.
    #[inline(always)]
    fn child(&self, joint: &Joint, q: f64) -> Self {
        let origin_in_parent = &joint.origin;
        let joint_origin = self.origin + self.rot * origin_in_parent.translation.vector;
        // Most models have joint origins without rotation; skipping the product there is exact.
        let joint_rot = if origin_in_parent.rotation.imag() == Vector3::zeros() {
            self.rot
        } else {
            self.rot * origin_in_parent.rotation.to_rotation_matrix().into_inner()
        };
        let local_axis = joint.axis.into_inner();
        let along = coordinate_axis(&local_axis);
        let axis = match along {
            CoordinateAxis::X(sign) => joint_rot.column(0) * sign,
            CoordinateAxis::Y(sign) => joint_rot.column(1) * sign,
            CoordinateAxis::Z(sign) => joint_rot.column(2) * sign,
            CoordinateAxis::Other => joint_rot * local_axis,
        };
        match joint.kind {
            JointKind::Revolute => {
                let (s, c) = ComplexField::sin_cos(q);
                let rot = match along {
                    CoordinateAxis::X(sign) => turn_columns::<1, 2>(&joint_rot, s * sign, c),
                    CoordinateAxis::Y(sign) => turn_columns::<2, 0>(&joint_rot, s * sign, c),
                    CoordinateAxis::Z(sign) => turn_columns::<0, 1>(&joint_rot, s * sign, c),
                    CoordinateAxis::Other => joint_rot * axis_rotation(&local_axis, s, c),
                };
                Self {
                    rot,
                    origin: joint_origin,
                    axis,
                }
            }
            JointKind::Prismatic => Self {
                rot: joint_rot,
                origin: joint_origin + axis * q,
                axis,
            },
        }
    }
}

/// Where a unit joint axis points: along a coordinate axis of its frame (most joints), with the
/// sign +1 or -1, or anywhere else.
#[derive(Clone, Copy)]
enum CoordinateAxis {
    /// Along `sign * e_x`.
    X(f64),
    /// Along `sign * e_y`.
    Y(f64),
    /// Along `sign * e_z`.
    Z(f64),
    /// Oblique.
    Other,
}

/// Classifies the unit axis `a` by exact comparison, so the fast paths give the same result as
/// the general formula would.
#[inline(always)]
fn coordinate_axis(a: &Vector3<f64>) -> CoordinateAxis {
    if a.y == 0.0 && a.z == 0.0 {
        CoordinateAxis::X(a.x)
    } else if a.z == 0.0 && a.x == 0.0 {
        CoordinateAxis::Y(a.y)
    } else if a.x == 0.0 && a.y == 0.0 {
        CoordinateAxis::Z(a.z)
    } else {
        CoordinateAxis::Other
    }
}

/// `rot * Rot(e_m, angle)` for the coordinate axis `e_m` with `(K, L, m)` cyclic, the angle given
/// by its sine `s` and cosine `c`: columns K and L turn into `c K + s L` and `c L - s K`.
#[inline(always)]
fn turn_columns<const K: usize, const L: usize>(
    rot: &Matrix3<f64>,
    s: f64,
    c: f64,
) -> Matrix3<f64> {
    let mut out = *rot;
    for r in 0..3 {
        let (x, y) = (rot[(r, K)], rot[(r, L)]);
        out[(r, K)] = c * x + s * y;
        out[(r, L)] = c * y - s * x;
    }
    out
}

/// Rotation by an angle with sine `s` and cosine `c` about the unit axis `a` (Rodrigues).
#[inline(always)]
fn axis_rotation(a: &Vector3<f64>, s: f64, c: f64) -> Matrix3<f64> {
    let t = 1.0 - c;
    let (x, y, z) = (a.x, a.y, a.z);
    let (tx, ty, tz) = (t * x, t * y, t * z);
    Matrix3::new(
        tx * x + c,
        tx * y - s * z,
        tx * z + s * y,
        tx * y + s * z,
        ty * y + c,
        ty * z - s * x,
        tx * z - s * y,
        ty * z + s * x,
        tz * z + c,
    )
}

/// A symmetric 3 x 3 matrix (a rotational inertia, kg m^2) stored as its six distinct entries.
#[derive(Clone, Copy, Default)]
struct Symmetric3 {
    xx: f64,
    yy: f64,
    zz: f64,
    xy: f64,
    xz: f64,
    yz: f64,
}

impl Symmetric3 {
    /// The rotational inertia, about the base origin and in base axes, of a body with mass `mass`
    /// (kg) whose centre of mass sits at `c` (m, base frame) and whose inertia about its centre
    /// of mass is `about_com` (kg m^2) in the axes `rot` (link axes into base axes):
    /// `rot I rot^T + m (|c|^2 1 - c c^T)` by the parallel-axis theorem. `about_com` is taken
    /// as symmetric (only the upper triangle of the product is formed).
    #[inline(always)]
    fn about_origin(
        rot: &Matrix3<f64>,
        about_com: &Matrix3<f64>,
        mass: f64,
        c: &Vector3<f64>,
    ) -> Self {
        Self::rotated(rot, about_com).shifted(mass, c)
    }

    /// `rot I rot^T` for the symmetric `about_com` (kg m^2) in the axes `rot`: the same
    /// inertia in the outer axes (only the upper triangle of the product is formed).
    #[inline(always)]
    fn rotated(rot: &Matrix3<f64>, about_com: &Matrix3<f64>) -> Self {
        let a = if is_diagonal(about_com) {
            let mut a = *rot;
            for k in 0..3 {
                for r in 0..3 {
                    a[(r, k)] *= about_com[(k, k)];
                }
            }
            a
        } else {
            rot * about_com
        };
        let entry = |i: usize, j: usize| {
            a[(i, 0)] * rot[(j, 0)] + a[(i, 1)] * rot[(j, 1)] + a[(i, 2)] * rot[(j, 2)]
        };
        Self {
            xx: entry(0, 0),
            yy: entry(1, 1),
            zz: entry(2, 2),
            xy: entry(0, 1),
            xz: entry(0, 2),
            yz: entry(1, 2),
        }
    }

    /// This inertia (about a body's centre of mass) moved to the origin for a body of mass
    /// `mass` (kg) centred at `c` (m): `+ m (|c|^2 1 - c c^T)` (parallel-axis theorem).
    #[inline(always)]
    fn shifted(&self, mass: f64, c: &Vector3<f64>) -> Self {
        let mc = c * mass;
        let (xx, yy, zz) = (mc.x * c.x, mc.y * c.y, mc.z * c.z);
        Self {
            xx: self.xx + yy + zz,
            yy: self.yy + xx + zz,
            zz: self.zz + xx + yy,
            xy: self.xy - mc.x * c.y,
            xz: self.xz - mc.x * c.z,
            yz: self.yz - mc.y * c.z,
        }
    }

    /// Adds `other` entry by entry.
    #[inline(always)]
    fn add(&mut self, other: &Self) {
        self.xx += other.xx;
        self.yy += other.yy;
        self.zz += other.zz;
        self.xy += other.xy;
        self.xz += other.xz;
        self.yz += other.yz;
    }

    /// The product with the vector `v`.
    #[inline(always)]
    fn mul(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.xx * v.x + self.xy * v.y + self.xz * v.z,
            self.xy * v.x + self.yy * v.y + self.yz * v.z,
            self.xz * v.x + self.yz * v.y + self.zz * v.z,
        )
    }
}

/// Whether every off-diagonal entry of `m` is exactly zero, as for an inertia tensor given in
/// its principal axes.
#[inline(always)]
fn is_diagonal(m: &Matrix3<f64>) -> bool {
    m[(0, 1)] == 0.0
        && m[(0, 2)] == 0.0
        && m[(1, 2)] == 0.0
        && m[(1, 0)] == 0.0
        && m[(2, 0)] == 0.0
        && m[(2, 1)] == 0.0
}

/// Gravity acceleration in base axes, m/s^2.
#[inline(always)]
fn base_gravity<const N: usize>(chain: &Chain<N>) -> Vector3<f64> {
    chain.base.rotation.inverse_transform_vector(&chain.gravity)
}

/// RNEA with an optional external wrench on the last link, given in base axes as a force (N)
/// and its moment about the base origin (N m).
#[inline(always)]
fn rnea_base<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
    external: Option<(Vector3<f64>, Vector3<f64>)>,
) -> SVector<f64, N> {
    let mut frames = [LinkFrame::base(); N];
    let mut frame = LinkFrame::base();
    for i in 0..N {
        frame = frame.child(&chain.joints[i], q[i]);
        frames[i] = frame;
    }
    rnea_frames(
        chain,
        &frames,
        &Vector3::zeros(),
        &base_gravity(chain),
        qd,
        qdd,
        external,
    )
}

/// RNEA on given link frames, all in one set of axes (the base's or the world's): `base_origin`
/// is the base link's origin and `gravity` the gravity vector in those axes, and an external
/// wrench's moment is taken about their origin.
#[inline(always)]
fn rnea_frames<const N: usize>(
    chain: &Chain<N>,
    frames: &[LinkFrame; N],
    base_origin: &Vector3<f64>,
    gravity: &Vector3<f64>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
    external: Option<(Vector3<f64>, Vector3<f64>)>,
) -> SVector<f64, N> {
    let mut forces = [Vector3::zeros(); N];
    let mut moments = [Vector3::zeros(); N];

    // Angular velocity and acceleration of the current link (rad/s, rad/s^2) and the classical
    // acceleration of its origin (m/s^2). Accelerating the base upwards by -g puts gravity into
    // every link's inertial force.
    let mut parent_origin = *base_origin;
    let mut w = Vector3::zeros();
    let mut wd = Vector3::zeros();
    let mut acc = -gravity;

    for i in 0..N {
        let joint = &chain.joints[i];
        let child = frames[i];
        let d = child.origin - parent_origin;
        acc += wd.cross(&d) + w.cross(&w.cross(&d));
        match joint.kind {
            JointKind::Revolute => {
                let wz = child.axis * qd[i];
                wd += child.axis * qdd[i] + w.cross(&wz);
                w += wz;
            }
            JointKind::Prismatic => {
                acc += w.cross(&child.axis) * (2.0 * qd[i]) + child.axis * qdd[i];
            }
        }

        let body = &joint.inertia;
        let r = child.rot * body.com;
        let com_acc = acc + wd.cross(&r) + w.cross(&w.cross(&r));
        let force = com_acc * body.mass;
        // Euler's equation in link axes, where the inertia tensor is constant.
        let w_link = child.rot.tr_mul(&w);
        let wd_link = child.rot.tr_mul(&wd);
        let euler = if is_diagonal(&body.inertia) {
            let d = body.inertia.diagonal();
            d.component_mul(&wd_link) + w_link.cross(&d.component_mul(&w_link))
        } else {
            body.inertia * wd_link + w_link.cross(&(body.inertia * w_link))
        };
        moments[i] = child.rot * euler + (child.origin + r).cross(&force);
        forces[i] = force;
        parent_origin = child.origin;
    }
    joint_torques(chain, frames, forces, moments, external)
}

/// The RNEA's backward pass, shared by both of its forms: the external wrench `(f, m)` (on the
/// last link, moment about the world origin) taken off that link, then each joint's torque
/// from the summed forces and moments (about the world origin) of the links outboard of it,
/// along the joint's axis through its link origin (`frames`). The armature is not included.
#[inline(always)]
fn joint_torques<const N: usize>(
    chain: &Chain<N>,
    frames: &[LinkFrame; N],
    mut forces: [Vector3<f64>; N],
    mut moments: [Vector3<f64>; N],
    external: Option<(Vector3<f64>, Vector3<f64>)>,
) -> SVector<f64, N> {
    if let (Some((f_ext, m_ext)), Some(last)) = (external, N.checked_sub(1)) {
        forces[last] -= f_ext;
        moments[last] -= m_ext;
    }
    let mut tau = SVector::<f64, N>::zeros();
    let mut f_sum = Vector3::zeros();
    let mut m_sum = Vector3::zeros();
    for i in (0..N).rev() {
        f_sum += forces[i];
        m_sum += moments[i];
        let frame = &frames[i];
        tau[i] = match chain.joints[i].kind {
            JointKind::Revolute => frame.axis.dot(&(m_sum - frame.origin.cross(&f_sum))),
            JointKind::Prismatic => frame.axis.dot(&f_sum),
        };
    }
    tau
}

/// Rigid-body inverse dynamics by the recursive Newton-Euler algorithm: the joint torques
/// (N m; N for prismatic joints) that give the joint accelerations `qdd` (rad/s^2 or m/s^2) at
/// positions `q` (rad or m) and speeds `qd` (rad/s or m/s), with the chain's gravity and no
/// external load. The armature is NOT included (see [`inverse_dynamics`]).
///
/// Equals `M(q) qdd + C(q, qd) qd + G(q)` with `M` from [`mass_matrix`] and `G` from
/// [`gravity`]. Non-finite input gives non-finite output, never a panic.
pub fn rnea<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
) -> SVector<f64, N> {
    rnea_base(chain, q, qd, qdd, None)
}

/// RNEA with an external wrench applied ON the last link by its surroundings: force `f_ext_world`
/// (N) and moment `m_ext_world` (N m), both in world axes, the moment taken about the world point
/// `point_world` (m).
///
/// Sign: `tau = rnea(q, qd, qdd) - J(point)^T [f; m]`, with `J(point)` the last link's Jacobian at
/// that point (linear rows first, world axes). This is the torque the joints must produce while
/// the surroundings push on the link; in a static pose, `-J^T [f; m]` is the torque that holds
/// the arm against that push. A wrench applied by the link on its surroundings (for instance the
/// force a tool exerts on tissue) enters with the opposite sign. Non-finite input gives
/// non-finite output, never a panic.
pub fn rnea_with_external<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
    f_ext_world: &Vector3<f64>,
    m_ext_world: &Vector3<f64>,
    point_world: &Vector3<f64>,
) -> SVector<f64, N> {
    let f = chain.base.rotation.inverse_transform_vector(f_ext_world);
    let m = chain.base.rotation.inverse_transform_vector(m_ext_world);
    let point = chain
        .base
        .rotation
        .inverse_transform_vector(&(point_world - chain.base.translation.vector));
    // Shift the moment from the application point to the base origin.
    rnea_base(chain, q, qd, qdd, Some((f, m + point.cross(&f))))
}

/// The torque the drives must produce (N m or N): [`rnea`] plus `armature_i * qdd_i` for every
/// joint, the reflected rotor inertia of the drives (kg m^2 or kg).
pub fn inverse_dynamics<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
) -> SVector<f64, N> {
    let mut tau = rnea(chain, q, qd, qdd);
    for i in 0..N {
        tau[i] += chain.joints[i].armature * qdd[i];
    }
    tau
}

/// [`inverse_dynamics`] at the positions `fk` was computed for (`fk = forward(chain, q)`), from
/// its link frames instead of computing them again: the same torques up to rounding.
///
/// `external` is a wrench applied ON the last link by its surroundings, in world axes: a force
/// (N) and its moment about the world origin (N m). It enters as in [`rnea_with_external`]:
/// `tau - J(p)^T [f; m_p]` for the wrench's moment `m_p` about any point `p` of the last link,
/// here in the RNEA's backward pass, without forming the Jacobian.
pub fn inverse_dynamics_fk<const N: usize>(
    chain: &Chain<N>,
    fk: &Fk<N>,
    qd: &SVector<f64, N>,
    qdd: &SVector<f64, N>,
    external: Option<(Vector3<f64>, Vector3<f64>)>,
) -> SVector<f64, N> {
    FkDynamics::new(chain, fk).inverse_dynamics(chain, qd, qdd, external)
}

/// The links of one configuration in world axes, for the inverse dynamics and the mass matrix
/// at once: each link's frame (from a forward kinematics, no sines or cosines), its centre of
/// mass and its inertia about it in world axes, formed once and shared by
/// [`FkDynamics::inverse_dynamics`] and [`FkDynamics::mass_matrix_with_armature`] (the servo law
/// needs both in every step). Valid for the chain it was made from.
#[derive(Clone, Copy)]
pub struct FkDynamics<const N: usize> {
    frames: [LinkFrame; N],
    /// Each link's centre of mass less its frame origin, world axes, m.
    com_offsets: [Vector3<f64>; N],
    /// Each link's inertia about its centre of mass, world axes, kg m^2.
    inertias: [Symmetric3; N],
}

impl<const N: usize> FkDynamics<N> {
    /// The links of `chain` at the configuration `fk = forward(chain, q)`.
    #[inline]
    pub fn new(chain: &Chain<N>, fk: &Fk<N>) -> Self {
        // Filled in place: arrays built apart and moved in would be copied.
        let mut out = Self {
            frames: [LinkFrame::base(); N],
            com_offsets: [Vector3::zeros(); N],
            inertias: [Symmetric3::default(); N],
        };
        for i in 0..N {
            let link = &fk.links[i];
            let rot = quaternion_matrix(link.rotation.quaternion());
            let body = &chain.joints[i].inertia;
            out.com_offsets[i] = rot * body.com;
            out.inertias[i] = Symmetric3::rotated(&rot, &body.inertia);
            out.frames[i] = LinkFrame {
                rot,
                origin: link.translation.vector,
                axis: fk.axes[i],
            };
        }
        out
    }

    /// [`inverse_dynamics_fk`]: the RNEA with Euler's equation in world axes
    /// (`I_w wdot + w x I_w w`, `I_w` the link's inertia about its centre in world axes), plus
    /// the armature.
    pub fn inverse_dynamics(
        &self,
        chain: &Chain<N>,
        qd: &SVector<f64, N>,
        qdd: &SVector<f64, N>,
        external: Option<(Vector3<f64>, Vector3<f64>)>,
    ) -> SVector<f64, N> {
        let mut forces = [Vector3::zeros(); N];
        let mut moments = [Vector3::zeros(); N];
        // As in `rnea_frames`: the base accelerated upwards by -g.
        let mut parent_origin = chain.base.translation.vector;
        let mut w = Vector3::zeros();
        let mut wd = Vector3::zeros();
        let mut acc = -chain.gravity;
        for i in 0..N {
            let joint = &chain.joints[i];
            let child = &self.frames[i];
            let d = child.origin - parent_origin;
            acc += wd.cross(&d) + w.cross(&w.cross(&d));
            match joint.kind {
                JointKind::Revolute => {
                    let wz = child.axis * qd[i];
                    wd += child.axis * qdd[i] + w.cross(&wz);
                    w += wz;
                }
                JointKind::Prismatic => {
                    acc += w.cross(&child.axis) * (2.0 * qd[i]) + child.axis * qdd[i];
                }
            }
            let r = self.com_offsets[i];
            let force = (acc + wd.cross(&r) + w.cross(&w.cross(&r))) * joint.inertia.mass;
            let inertia = &self.inertias[i];
            let euler = inertia.mul(&wd) + w.cross(&inertia.mul(&w));
            moments[i] = euler + (child.origin + r).cross(&force);
            forces[i] = force;
            parent_origin = child.origin;
        }
        let mut tau = joint_torques(chain, &self.frames, forces, moments, external);
        for i in 0..N {
            tau[i] += chain.joints[i].armature * qdd[i];
        }
        tau
    }

    /// [`mass_matrix_fk`]: the CRBA on the shared links.
    pub fn mass_matrix(&self, chain: &Chain<N>) -> SMatrix<f64, N, N> {
        symmetric_from_lower(&self.mass_matrix_lower(chain, false))
    }

    /// [`mass_matrix_with_armature_fk`]: the CRBA on the shared links, plus the armature.
    pub fn mass_matrix_with_armature(&self, chain: &Chain<N>) -> SMatrix<f64, N, N> {
        symmetric_from_lower(&self.mass_matrix_lower(chain, true))
    }

    /// The mobility `B M^-1 B^T` (K x K) of the K x N matrix `b` (the rows of a Jacobian, say),
    /// with `M` the mass matrix with the armature, without forming the symmetric `M`: the
    /// CRBA's lower triangle goes straight into [`linalg::spd_congruence_inverse_lower`]. The
    /// same bits as `spd_congruence_inverse(&self.mass_matrix_with_armature(chain),
    /// &b.transpose())`. `None` when `M` is not positive definite.
    pub fn mobility<const K: usize>(
        &self,
        chain: &Chain<N>,
        b: &SMatrix<f64, K, N>,
    ) -> Option<SMatrix<f64, K, K>> {
        linalg::spd_congruence_inverse_lower(&self.mass_matrix_lower(chain, true), b)
    }

    /// The CRBA on the shared links: the mass matrix's lower triangle, row by row (entries
    /// above the diagonal are zero), with the armature on the diagonal when `armature` is set.
    #[inline(always)]
    fn mass_matrix_lower(&self, chain: &Chain<N>, armature: bool) -> [[f64; N]; N] {
        let mut s_ang = [Vector3::zeros(); N];
        let mut s_lin = [Vector3::zeros(); N];
        for i in 0..N {
            let child = &self.frames[i];
            match chain.joints[i].kind {
                JointKind::Revolute => {
                    s_ang[i] = child.axis;
                    s_lin[i] = child.origin.cross(&child.axis);
                }
                JointKind::Prismatic => {
                    s_lin[i] = child.axis;
                }
            }
        }
        let mut m = [[0.0f64; N]; N];
        let mut mass = 0.0;
        let mut first_moment = Vector3::zeros();
        let mut rot_inertia = Symmetric3::default();
        for i in (0..N).rev() {
            // Composite inertia of links i+1..N, all about the frames' origin: a plain sum.
            let body_mass = chain.joints[i].inertia.mass;
            let c = self.frames[i].origin + self.com_offsets[i];
            mass += body_mass;
            first_moment += c * body_mass;
            rot_inertia.add(&self.inertias[i].shifted(body_mass, &c));
            // Its momentum (moment about the origin, linear) when only joint i moves at unit
            // speed.
            let moment = rot_inertia.mul(&s_ang[i]) + first_moment.cross(&s_lin[i]);
            let linear = s_lin[i] * mass + s_ang[i].cross(&first_moment);
            let row = &mut m[i];
            row[i] = s_ang[i].dot(&moment) + s_lin[i].dot(&linear);
            if armature {
                row[i] += chain.joints[i].armature;
            }
            for j in 0..i {
                row[j] = s_ang[j].dot(&moment) + s_lin[j].dot(&linear);
            }
        }
        m
    }
}

/// The symmetric matrix whose lower triangle `lower` holds, row by row.
#[inline(always)]
fn symmetric_from_lower<const N: usize>(lower: &[[f64; N]; N]) -> SMatrix<f64, N, N> {
    SMatrix::<f64, N, N>::from_fn(|i, j| lower[i.max(j)][i.min(j)])
}

/// Gravity torques `G(q)` (N m or N): the torques that hold the chain still at `q` (rad or m),
/// equal to `rnea(q, 0, 0)` and to `dV/dq` for the [`potential_energy`] V. Computed directly from
/// the links' centres of mass, without the velocity terms of a full RNEA.
pub fn gravity<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> SVector<f64, N> {
    let g = base_gravity(chain);
    let mut axes = [Vector3::zeros(); N];
    let mut points = [Vector3::zeros(); N];
    let mut first_moments = [Vector3::zeros(); N];
    let mut frame = LinkFrame::base();
    for i in 0..N {
        let joint = &chain.joints[i];
        let child = frame.child(joint, q[i]);
        let body = &joint.inertia;
        first_moments[i] = (child.origin + child.rot * body.com) * body.mass;
        axes[i] = child.axis;
        points[i] = child.origin;
        frame = child;
    }

    // dV/dq_i with V = -sum_j m_j g . c_j: the outboard links' weight, seen from joint i.
    let mut tau = SVector::<f64, N>::zeros();
    let mut mass = 0.0;
    let mut first_moment = Vector3::zeros();
    for i in (0..N).rev() {
        let joint = &chain.joints[i];
        mass += joint.inertia.mass;
        first_moment += first_moments[i];
        tau[i] = match joint.kind {
            JointKind::Revolute => -axes[i].dot(&(first_moment - points[i] * mass).cross(&g)),
            JointKind::Prismatic => -mass * axes[i].dot(&g),
        };
    }
    tau
}

/// Coriolis, centrifugal and gravity torques `h(q, qd) = C(q, qd) qd + G(q) = rnea(q, qd, 0)`
/// (N m or N), for positions `q` (rad or m) and speeds `qd` (rad/s or m/s).
pub fn bias_forces<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
) -> SVector<f64, N> {
    rnea(chain, q, qd, &SVector::zeros())
}

/// Joint-space mass matrix `M(q)` (kg m^2 for revolute-revolute entries, kg m for mixed, kg for
/// prismatic-prismatic) by the composite-rigid-body algorithm, from the link inertias only (no
/// armature; see [`mass_matrix_with_armature`]). Symmetric by construction; positive definite
/// when every link carries mass and inertia that the joints can move.
pub fn mass_matrix<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
    // Each joint's motion subspace as a spatial velocity about the base origin (angular part,
    // linear part), and each link's spatial inertia about the base origin: mass (kg), first moment
    // m c (kg m) and rotational inertia (kg m^2).
    let mut s_ang = [Vector3::zeros(); N];
    let mut s_lin = [Vector3::zeros(); N];
    let mut masses = [0.0; N];
    let mut first_moments = [Vector3::zeros(); N];
    let mut rot_inertias = [Symmetric3::default(); N];

    let mut frame = LinkFrame::base();
    for i in 0..N {
        let joint = &chain.joints[i];
        let child = frame.child(joint, q[i]);
        match joint.kind {
            JointKind::Revolute => {
                s_ang[i] = child.axis;
                s_lin[i] = child.origin.cross(&child.axis);
            }
            JointKind::Prismatic => {
                s_lin[i] = child.axis;
            }
        }
        let body = &joint.inertia;
        let c = child.origin + child.rot * body.com;
        rot_inertias[i] = Symmetric3::about_origin(&child.rot, &body.inertia, body.mass, &c);
        masses[i] = body.mass;
        first_moments[i] = c * body.mass;
        frame = child;
    }

    let mut m = SMatrix::<f64, N, N>::zeros();
    let mut mass = 0.0;
    let mut first_moment = Vector3::zeros();
    let mut rot_inertia = Symmetric3::default();
    for i in (0..N).rev() {
        // Composite inertia of links i+1..N, all about the base origin: a plain sum.
        mass += masses[i];
        first_moment += first_moments[i];
        rot_inertia.add(&rot_inertias[i]);
        // Its momentum (moment about the base origin, linear) when only joint i moves at unit
        // speed.
        let moment = rot_inertia.mul(&s_ang[i]) + first_moment.cross(&s_lin[i]);
        let linear = s_lin[i] * mass + s_ang[i].cross(&first_moment);
        m[(i, i)] = s_ang[i].dot(&moment) + s_lin[i].dot(&linear);
        for j in 0..i {
            let mij = s_ang[j].dot(&moment) + s_lin[j].dot(&linear);
            m[(i, j)] = mij;
            m[(j, i)] = mij;
        }
    }
    m
}

/// [`mass_matrix`] at the positions `fk` was computed for (`fk = forward(chain, q)`), from its
/// link frames instead of computing them again (no sines or cosines): the same matrix up to
/// rounding. With [`inverse_dynamics_fk`] on the same `fk`, one forward kinematics serves both.
pub fn mass_matrix_fk<const N: usize>(chain: &Chain<N>, fk: &Fk<N>) -> SMatrix<f64, N, N> {
    FkDynamics::new(chain, fk).mass_matrix(chain)
}

/// [`mass_matrix_fk`] plus `diag(armature)`: the mass matrix the drives see (see
/// [`FkDynamics`] to share the work with the inverse dynamics).
pub fn mass_matrix_with_armature_fk<const N: usize>(
    chain: &Chain<N>,
    fk: &Fk<N>,
) -> SMatrix<f64, N, N> {
    FkDynamics::new(chain, fk).mass_matrix_with_armature(chain)
}

/// [`mass_matrix`] plus `diag(armature)`: the mass matrix the drives see (kg m^2 or kg on the
/// diagonal).
pub fn mass_matrix_with_armature<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
) -> SMatrix<f64, N, N> {
    let mut m = mass_matrix(chain, q);
    for i in 0..N {
        m[(i, i)] += chain.joints[i].armature;
    }
    m
}

/// Kinetic energy of the links, J: `1/2 qd^T M(q) qd`, computed from each link's centre-of-mass
/// velocity (m/s) and angular velocity (rad/s), without forming M. The armature's energy
/// `1/2 sum armature_i qd_i^2` is not included.
pub fn kinetic_energy<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
) -> f64 {
    let mut frame = LinkFrame::base();
    let mut w = Vector3::zeros();
    let mut v = Vector3::zeros();
    let mut energy = 0.0;
    for i in 0..N {
        let joint = &chain.joints[i];
        let child = frame.child(joint, q[i]);
        v += w.cross(&(child.origin - frame.origin));
        match joint.kind {
            JointKind::Revolute => w += child.axis * qd[i],
            JointKind::Prismatic => v += child.axis * qd[i],
        }
        let body = &joint.inertia;
        let v_com = v + w.cross(&(child.rot * body.com));
        let w_link = child.rot.tr_mul(&w);
        energy += 0.5 * (body.mass * v_com.norm_squared() + w_link.dot(&(body.inertia * w_link)));
        frame = child;
    }
    energy
}

/// Potential energy of the links in the chain's gravity, J: `sum_i m_i g . (-c_i)` with `c_i`
/// each link's centre of mass in the world (m) and `g` the gravity vector (m/s^2). Zero at the
/// world origin's height; its gradient in q is [`gravity`].
pub fn potential_energy<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> f64 {
    let g = base_gravity(chain);
    let mut frame = LinkFrame::base();
    let mut mass = 0.0;
    let mut energy = 0.0;
    for i in 0..N {
        let joint = &chain.joints[i];
        let child = frame.child(joint, q[i]);
        let body = &joint.inertia;
        energy -= body.mass * g.dot(&(child.origin + child.rot * body.com));
        mass += body.mass;
        frame = child;
    }
    // The base's offset in the world, which the base-frame positions above leave out.
    energy - mass * chain.gravity.dot(&chain.base.translation.vector)
}
