//! Remote-centre-of-motion geometry: where the shaft is relative to the trocar, and how fast
//! that changes.
//!
//! The trocar point `p_r` is fixed in the world. The shaft is the tool frame's z axis (pointing
//! into the patient); `X = [x_t y_t]` are the tool frame's first two axes.
//! - RCM error: `e = X^T (p_r - p_s)` (m), the trocar's offset from the shaft axis, for any
//!   shaft point `p_s`; `|e|` is the accuracy metric.
//! - Constraint Jacobian: `e_dot = -J_c q_dot` with `J_c = X^T J_v(p_b)`, the linear rows of the
//!   last link's Jacobian at the body point `p_b` that currently sits at `p_r`.
//! - Drift term: `e_ddot = -J_c q_ddot - Jdot_c q_dot` with `Jdot_c q_dot = X^T (a_b0 - 2 w x v_b)`,
//!   `v_b` and `a_b0` the velocity and the classical acceleration at `q_ddot = 0` of that body
//!   point and `w` the tool's angular velocity.
//! - Insertion depth: `d = (p_tip - p_r) . z` (m), how far the tip is past the trocar. It obeys
//!   `d_dot = z^T v_b` and `d_ddot = z^T (a_b - 2 w x v_b)`: the same structure as `e` with the
//!   opposite sign, so both come from one "RCM frame" Jacobian.
//! - Pivot angle: the angle between the shaft axis and the axis registered with the trocar (rad).

use crate::chain::ToolFrames;
use crate::kinematics::{Fk, Motion};
use nalgebra::{ComplexField, RealField, SMatrix, SVector, Unit, UnitQuaternion, Vector2, Vector3};

/// The registered trocar: a world point and the shaft axis seen when it was registered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trocar {
    /// Trocar point (the RCM) in the world, m.
    pub point: Vector3<f64>,
    /// Shaft axis (into the patient) at registration, world, unit.
    pub axis: Unit<Vector3<f64>>,
}

/// The shaft's geometry in the world for one configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaft {
    /// Tool frame orientation in the world; its z axis is the shaft.
    pub rotation: UnitQuaternion<f64>,
    /// Tool frame origin (a point on the shaft), world, m.
    pub origin: Vector3<f64>,
    /// Scope tip, world, m.
    pub tip: Vector3<f64>,
    /// Tool x axis, world.
    pub x: Vector3<f64>,
    /// Tool y axis, world.
    pub y: Vector3<f64>,
    /// Tool z axis (the shaft, into the patient), world.
    pub z: Vector3<f64>,
}

impl Shaft {
    /// The shaft at the configuration `fk`.
    pub fn new<const N: usize>(fk: &Fk<N>, tool: &ToolFrames) -> Self {
        let pose = fk.frame(&tool.tool);
        let rotation = pose.rotation;
        let m = rotation.to_rotation_matrix();
        let m = m.matrix();
        let x = m.column(0).into_owned();
        let y = m.column(1).into_owned();
        let z = m.column(2).into_owned();
        let origin = pose.translation.vector;
        Shaft {
            rotation,
            origin,
            tip: origin + z * tool.tip_offset,
            x,
            y,
            z,
        }
    }

    /// RCM error `e = X^T (p_r - p_s)`, m.
    #[inline]
    pub fn rcm_error(&self, trocar: &Vector3<f64>) -> Vector2<f64> {
        let r = trocar - self.origin;
        Vector2::new(self.x.dot(&r), self.y.dot(&r))
    }

    /// Insertion depth `d = (p_tip - p_r) . z`, m (positive when the tip is inside).
    #[inline]
    pub fn depth(&self, trocar: &Vector3<f64>) -> f64 {
        (self.tip - trocar).dot(&self.z)
    }

    /// Pivot angle between the shaft and `axis`, rad, in [0, pi].
    #[inline]
    pub fn pivot_angle(&self, axis: &Unit<Vector3<f64>>) -> f64 {
        let c = self.z.dot(axis);
        let s = self.z.cross(axis).norm();
        RealField::atan2(s, c)
    }
}

/// The RCM quantities and their Jacobians at one configuration and speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RcmKinematics<const N: usize> {
    /// The shaft.
    pub shaft: Shaft,
    /// RCM error, m.
    pub e: Vector2<f64>,
    /// Its rate `-J_c q_dot`, m/s.
    pub e_dot: Vector2<f64>,
    /// Insertion depth, m.
    pub depth: f64,
    /// Insertion rate, m/s.
    pub depth_rate: f64,
    /// The constraint Jacobian `J_c = X^T J_v(p_b)` (2 x N, 1/m... m/rad).
    pub jc: SMatrix<f64, 2, N>,
    /// Drift term `Jdot_c q_dot = X^T (a_b0 - 2 w x v_b)`, m/s^2.
    pub jc_dot_qd: Vector2<f64>,
    /// Task Jacobian of (angular velocity, insertion rate): rows `J_w` then `z^T J_v(p_b)`.
    pub jt: SMatrix<f64, 4, N>,
    /// Its drift term `[wdot(q_ddot=0); z^T (a_b0 - 2 w x v_b)]`.
    pub jt_dot_qd: nalgebra::Vector4<f64>,
    /// Tool angular velocity, rad/s, world.
    pub w: Vector3<f64>,
    /// Velocity of the body point at the trocar, m/s, world.
    pub v_b: Vector3<f64>,
}

/// Everything the RCM laws need about the trocar at (q, q_dot), from one FK and one Jacobian.
pub fn rcm_kinematics<const N: usize>(
    fk: &Fk<N>,
    tool: &ToolFrames,
    trocar: &Vector3<f64>,
    qd: &SVector<f64, N>,
) -> RcmKinematics<N> {
    rcm_kinematics_of(fk, &Shaft::new(fk, tool), trocar, qd)
}

/// [`rcm_kinematics`] for the shaft `shaft = Shaft::new(fk, tool)` already at hand.
pub fn rcm_kinematics_of<const N: usize>(
    fk: &Fk<N>,
    shaft: &Shaft,
    trocar: &Vector3<f64>,
    qd: &SVector<f64, N>,
) -> RcmKinematics<N> {
    let j = fk.jacobian(trocar);
    let motion: Motion = fk.motion(qd);
    let v_b = motion.velocity(trocar);
    let a_b0 = motion.acceleration(trocar);
    let w = motion.w;
    let coriolis = a_b0 - w.cross(&v_b) * 2.0;
    let jv = j.fixed_rows::<3>(0);
    let mut jc = SMatrix::<f64, 2, N>::zeros();
    let mut jt = SMatrix::<f64, 4, N>::zeros();
    for i in 0..N {
        let col = jv.column(i);
        jc[(0, i)] = shaft.x.dot(&col);
        jc[(1, i)] = shaft.y.dot(&col);
        jt[(0, i)] = j[(3, i)];
        jt[(1, i)] = j[(4, i)];
        jt[(2, i)] = j[(5, i)];
        jt[(3, i)] = shaft.z.dot(&col);
    }
    let e = shaft.rcm_error(trocar);
    RcmKinematics {
        shaft: *shaft,
        e,
        e_dot: -Vector2::new(shaft.x.dot(&v_b), shaft.y.dot(&v_b)),
        depth: shaft.depth(trocar),
        depth_rate: shaft.z.dot(&v_b),
        jc,
        jc_dot_qd: Vector2::new(shaft.x.dot(&coriolis), shaft.y.dot(&coriolis)),
        jt,
        jt_dot_qd: nalgebra::Vector4::new(
            motion.wdot.x,
            motion.wdot.y,
            motion.wdot.z,
            shaft.z.dot(&coriolis),
        ),
        w,
        v_b,
    }
}

/// The RCM error magnitude `|e|`, m.
#[inline]
pub fn rcm_error_norm(e: &Vector2<f64>) -> f64 {
    ComplexField::sqrt(e.x * e.x + e.y * e.y)
}
