//! The servo law's joint accelerations before the joint limits: the RCM hold (`J_c+` of the
//! port's spring-damper less the drift term) and the task in the constraint's null space
//! (`(J_t N_c)+` through its Gram matrix, or `J_t+` projected), damped near a singularity, with
//! the self-motion's damping; and the servo law's condition number where it looks ahead.

use super::port_mobility;
use crate::dynamics;
use crate::error::CoreError;
use crate::kinematics;
use crate::laws::io::Input;
use crate::laws::params::{Params, ServoGains, task_length};
use crate::laws::reference::RcmReference;
use crate::linalg::{self, PinvConfig};
use crate::rcm::{self, Shaft};
use nalgebra::{SMatrix, SVector, Vector3};

/// The servo law's task term: the inverse of its Jacobian in the null space of the RCM
/// constraint and that Jacobian's condition (the Gram matrix's solver in the task-priority form,
/// reused for a slowed reference and for the self-motion of a redundant arm; the task
/// Jacobian's pseudoinverse in the plain form).
#[derive(Clone, Copy)]
enum TaskSolution<const N: usize> {
    Priority {
        condition: f64,
        solver: linalg::GramSolver<4>,
    },
    Plain {
        condition: f64,
        /// A bound on the pseudoinverse's gain (see [`TaskSolution::gain`]).
        gain: f64,
        pinv: SMatrix<f64, N, 4>,
    },
}

impl<const N: usize> TaskSolution<N> {
    /// The condition of the Jacobian inverted.
    fn condition(&self) -> f64 {
        match *self {
            TaskSolution::Priority { condition, .. } | TaskSolution::Plain { condition, .. } => {
                condition
            }
        }
    }

    /// A bound on the gain of [`TaskSolution::through`] with `qdd_c = 0`: no joint's entry of
    /// the result exceeds `gain |a_t|` (infinite when the inverse has no solution).
    fn gain(&self) -> f64 {
        match *self {
            TaskSolution::Priority { solver, .. } => solver.gain,
            TaskSolution::Plain { gain, .. } => gain,
        }
    }

    /// The joint accelerations (or velocities) in the null space of the constraint that give
    /// the task `a_t`, on top of the constraint's own `qdd_c`, through the inverse this
    /// solution holds.
    fn through(
        &self,
        jt: &SMatrix<f64, 4, N>,
        c: &Constraint<'_, N>,
        qdd_c: &SVector<f64, N>,
        a_t: &nalgebra::Vector4<f64>,
    ) -> SVector<f64, N> {
        match self {
            TaskSolution::Priority { solver, .. } => {
                let y = solver.solve(&(a_t - jt * qdd_c));
                c.svd.project_null(c.rank, &(jt.transpose() * y))
            }
            TaskSolution::Plain { pinv, .. } => c.svd.project_null(c.rank, &(pinv * a_t)),
        }
    }
}

/// The RCM constraint's SVD and its numerical rank, shared by the task and self-motion terms of
/// the servo law.
struct Constraint<'a, const N: usize> {
    svd: &'a linalg::Svd<2, N>,
    rank: usize,
}

/// The inverse that gives the task's joint accelerations `xi_2` in the null space of the RCM
/// constraint ([`TaskSolution::through`]).
///
/// In the task-priority form `A = J_t N_c` is inverted through its Gram matrix
/// `A A^T = J_t N_c J_t^T = J_t J_t^T - (J_t V_c^T)(J_t V_c^T)^T`, with `V_c` the retained right
/// singular vectors of `J_c` (`N_c = I - V_c^T V_c`): a 4 x 4 Cholesky solve, and the 4 x 4
/// eigenvalues for the condition, in place of the SVD of a 4 x N matrix; neither `N_c` nor `A`
/// is formed. `A+ b = N_c J_t^T (A A^T)^-1 b` already lies in the null space of `J_c`, so
/// `N_c A+ b = A+ b`. Above the condition `cap` the inverse is damped (down to and at a rank
/// loss of `A`, whose condition shows as infinite). In the plain form `J_t` is inverted, damped
/// on the same schedule of its own condition, and the result projected: that form judges `J_t`
/// alone and does not see a rank loss of the stacked `[J_c; J_t]` (the RA605's wrist
/// singularity is one), which only the task-priority form, the default, slows down for.
fn task_term<const N: usize>(
    (task_priority, cap): (bool, f64),
    jt: &SMatrix<f64, 4, N>,
    c: &Constraint<'_, N>,
) -> TaskSolution<N> {
    if task_priority {
        let solver = linalg::GramSolver::damped(&task_gram(jt, c), cap);
        TaskSolution::Priority {
            condition: solver.condition,
            solver,
        }
    } else {
        let (tc, lambda2) = linalg::svd(jt).scheduled_range_inverse(&PinvConfig::default(), cap);
        TaskSolution::Plain {
            condition: tc.condition,
            gain: linalg::damped_gain_bound(tc.s_min * tc.s_min + lambda2),
            pinv: tc.pinv,
        }
    }
}

/// The Gram matrix `A A^T = J_t J_t^T - (J_t V_c^T)(J_t V_c^T)^T` of `A = J_t N_c`.
fn task_gram<const N: usize>(
    jt: &SMatrix<f64, 4, N>,
    c: &Constraint<'_, N>,
) -> nalgebra::Matrix4<f64> {
    let mut gram = jt * jt.transpose();
    for k in 0..c.rank {
        let w = jt * c.svd.vt.row(k).transpose();
        gram -= w * w.transpose();
    }
    gram
}

/// A servo task vector (or the rows of its Jacobian, by [`length_scaled_rows`]) with its
/// insertion entry divided by the task length `length` ([`task_length`]).
fn length_scaled(a: &nalgebra::Vector4<f64>, length: f64) -> nalgebra::Vector4<f64> {
    nalgebra::Vector4::new(a.x, a.y, a.z, a.w / length)
}

/// The servo task Jacobian `S J_t`, `S = diag(1, 1, 1, 1 / length)`: see [`length_scaled`].
fn length_scaled_rows<const N: usize>(jt: &SMatrix<f64, 4, N>, length: f64) -> SMatrix<f64, 4, N> {
    let mut out = *jt;
    let mut row = out.row_mut(3);
    row /= length;
    out
}

/// A redundant arm's self-motion `q_dot` projected into the null space of both tasks. In the
/// task-priority form that projector is `N_c - A^T (A A^T)+ A` (the rows of `A` lie in the
/// range of `N_c`), applied to `q_dot` without being formed.
fn self_motion<const N: usize>(
    task: &TaskSolution<N>,
    (jc, jt): (&SMatrix<f64, 2, N>, &SMatrix<f64, 4, N>),
    c: &Constraint<'_, N>,
    qd: &SVector<f64, N>,
) -> SVector<f64, N> {
    match task {
        TaskSolution::Priority { solver, .. } => {
            let nq = c.svd.project_null(c.rank, qd);
            let back = jt.transpose() * solver.solve(&(jt * nq));
            nq - c.svd.project_null(c.rank, &back)
        }
        TaskSolution::Plain { .. } => {
            let mut stacked = SMatrix::<f64, 6, N>::zeros();
            stacked.fixed_rows_mut::<2>(0).copy_from(jc);
            stacked.fixed_rows_mut::<4>(2).copy_from(jt);
            linalg::pinv(&stacked, &PinvConfig::default()).null * qd
        }
    }
}

/// The servo law's RCM hold: the constraint Jacobian's SVD and pseudoinverse (refused beyond
/// the condition guard, or when the mass matrix is not positive definite) and the joint
/// accelerations `J_c+ (Lambda_c^-1 (K e + D e_dot) - Jdot_c q_dot)` that give
/// `Lambda_c e_ddot + D e_dot + K e = 0`, with `D = 2 zeta sqrt(K) Lambda_c^(1/2)`, so
/// `Lambda_c^-1 D = 2 zeta sqrt(K) (J_c M^-1 J_c^T)^(1/2)`: only `Lambda_c^-1` is formed, and
/// its square root in closed form.
fn rcm_hold<const N: usize>(
    params: &Params<N>,
    links: &dynamics::FkDynamics<N>,
    rk: &rcm::RcmKinematics<N>,
) -> Result<
    (
        linalg::Svd<2, N>,
        linalg::RangeInverse<2, N>,
        SVector<f64, N>,
    ),
    CoreError,
> {
    let g = &params.servo;
    let svd_c = linalg::svd(&rk.jc);
    let pc = svd_c.range_inverse(&PinvConfig::default());
    if !(pc.condition <= params.limits.cond_max) {
        return Err(CoreError::Singular);
    }
    let mobility = port_mobility(&params.chain, links, &rk.jc).ok_or(CoreError::Singular)?;
    let k = g.rcm_stiffness;
    let d = 2.0 * g.rcm_damping_ratio * nalgebra::ComplexField::sqrt(k);
    let drift = if g.drift_correction { 1.0 } else { 0.0 };
    let rhs_c = mobility * (rk.e * k) + linalg::spd_sqrt2(&mobility) * (rk.e_dot * d)
        - rk.jc_dot_qd * drift;
    let qdd_c = pc.pinv * rhs_c;
    Ok((svd_c, pc, qdd_c))
}

/// The task acceleration the servo law asks of orientation (3, rad/s^2) and insertion (1,
/// m/s^2): the reference's own acceleration (`alpha_ref`, `depth_acc_ref`) plus the tracking
/// loops on its rate and position errors, less the task's drift term `Jdot_t q_dot`.
pub(super) fn task_acceleration<const N: usize>(
    g: &ServoGains,
    rk: &rcm::RcmKinematics<N>,
    reference: &RcmReference,
    alpha_ref: &Vector3<f64>,
    depth_acc_ref: f64,
) -> nalgebra::Vector4<f64> {
    let drift = if g.drift_correction { 1.0 } else { 0.0 };
    let rot_err = kinematics::log_rotation(&(reference.rotation * rk.shaft.rotation.inverse()));
    let acc_rot = alpha_ref + (reference.omega - rk.w) * g.kd_rot + rot_err * g.kp_rot;
    let acc_depth = depth_acc_ref
        + (reference.depth_rate - rk.depth_rate) * g.kd_depth
        + (reference.depth - rk.depth) * g.kp_depth;
    nalgebra::Vector4::new(acc_rot.x, acc_rot.y, acc_rot.z, acc_depth) - rk.jt_dot_qd * drift
}

/// The servo law's joint accelerations before the joint limits, in two parts: the RCM hold's
/// ([`rcm_hold`]: `e_ddot = -J_c q_ddot - Jdot_c q_dot` shall equal `-Lambda_c^-1 (K e + D
/// e_dot)`), and the task's, the task acceleration `a_t` through the task's Jacobian in its null
/// space (`J_t N_c` in the task-priority form, `J_t` in the plain one), damped near a
/// singularity; with the damping of a redundant arm's self-motion, and near a singularity of
/// the joint motion the damped task does not see.
pub(super) struct ServoTerms<const N: usize> {
    svd_c: linalg::Svd<2, N>,
    rank_c: usize,
    pub(super) qdd_c: SVector<f64, N>,
    /// The task Jacobian, length-scaled ([`length_scaled_rows`]), and the length.
    jt: SMatrix<f64, 4, N>,
    length: f64,
    task: TaskSolution<N>,
    /// The task's joint accelerations for the step's task acceleration.
    pub(super) xi: SVector<f64, N>,
    pub(super) condition: f64,
    pub(super) self_damping: SVector<f64, N>,
}

impl<const N: usize> ServoTerms<N> {
    pub(super) fn new(
        params: &Params<N>,
        input: &Input<N>,
        rk: &rcm::RcmKinematics<N>,
        links: &dynamics::FkDynamics<N>,
        a_t: &nalgebra::Vector4<f64>,
    ) -> Result<Self, CoreError> {
        let g = &params.servo;
        let (svd_c, pc, qdd_c) = rcm_hold(params, links, rk)?;
        let constraint = Constraint {
            svd: &svd_c,
            rank: pc.rank,
        };
        // The task's inverse is damped near a singularity (from `cond_slow` on), never refused:
        // only the RCM constraint's own rank loss is (in `rcm_hold`).
        let length = task_length(params);
        let jt = length_scaled_rows(&rk.jt, length);
        let task = task_term((g.task_priority, params.limits.cond_slow), &jt, &constraint);
        let xi = task.through(&jt, &constraint, &qdd_c, &length_scaled(a_t, length));
        let condition = pc.condition.max(task.condition());
        // A redundant arm keeps a self-motion: damp it in the null space of both tasks. Near a
        // singularity every arm has one in effect: the damped task neither sees nor damps the
        // share `lambda^2 / (s^2 + lambda^2)` of the joint motion along its weak directions
        // (the damped inverse's null space holds it), which would otherwise coast.
        let damped = task.condition() > params.limits.cond_slow;
        let self_damping = if g.null_damping > 0.0 && (N > 6 || damped) {
            self_motion(&task, (&rk.jc, &jt), &constraint, &input.qd) * g.null_damping
        } else {
            SVector::zeros()
        };
        Ok(Self {
            svd_c,
            rank_c: pc.rank,
            qdd_c,
            jt,
            length,
            task,
            xi,
            condition,
            self_damping,
        })
    }

    fn constraint(&self) -> Constraint<'_, N> {
        Constraint {
            svd: &self.svd_c,
            rank: self.rank_c,
        }
    }

    /// The task's joint accelerations for another task acceleration `a_t`.
    pub(super) fn xi_for(&self, a_t: &nalgebra::Vector4<f64>) -> SVector<f64, N> {
        let a_s = length_scaled(a_t, self.length);
        self.task
            .through(&self.jt, &self.constraint(), &self.qdd_c, &a_s)
    }

    /// A bound on every joint's entry of [`ServoTerms::reference_joint_speeds`], from the task
    /// inverse's gain: what decides whether those speeds need solving for at all.
    pub(super) fn reference_speed_bound(&self, r: &RcmReference) -> f64 {
        length_scaled(&r.task_rates(), self.length).norm() * self.task.gain()
    }

    /// The joint velocities that give the reference's task rates with the port at rest.
    pub(super) fn reference_joint_speeds(&self, r: &RcmReference) -> SVector<f64, N> {
        let v_s = length_scaled(&r.task_rates(), self.length);
        self.task
            .through(&self.jt, &self.constraint(), &SVector::zeros(), &v_s)
    }

    /// The joint positions of the reference's pose, to first order from the measured `q`
    /// (one step of the task's inverse on the pose error, the port where it is): where the arm
    /// is headed, ahead of where it is by its tracking lag.
    pub(super) fn reference_joints(
        &self,
        rk: &rcm::RcmKinematics<N>,
        q: &SVector<f64, N>,
        r: &RcmReference,
    ) -> SVector<f64, N> {
        let rot_err = kinematics::log_rotation(&(r.rotation * rk.shaft.rotation.inverse()));
        let e = nalgebra::Vector4::new(rot_err.x, rot_err.y, rot_err.z, r.depth - rk.depth);
        let e_s = length_scaled(&e, self.length);
        q + self
            .task
            .through(&self.jt, &self.constraint(), &SVector::zeros(), &e_s)
    }
}

/// The servo law's condition number as [`ServoTerms`] judges it (the RCM constraint's and the
/// length-scaled task's, undamped) at the joint positions `q` for the trocar point `trocar`:
/// where the singularity schedule looks ahead.
pub(super) fn servo_condition_at<const N: usize>(
    params: &Params<N>,
    q: &SVector<f64, N>,
    trocar: &Vector3<f64>,
) -> f64 {
    let fk = kinematics::forward(&params.chain, q);
    let shaft = Shaft::new(&fk, &params.tool);
    let rk = rcm::rcm_kinematics_of(&fk, &shaft, trocar, &SVector::zeros());
    let svd_c = linalg::svd(&rk.jc);
    let pc = svd_c.range_inverse(&PinvConfig::default());
    let c = Constraint {
        svd: &svd_c,
        rank: pc.rank,
    };
    let jt = length_scaled_rows(&rk.jt, task_length(params));
    let task = task_term((params.servo.task_priority, f64::INFINITY), &jt, &c);
    pc.condition.max(task.condition())
}
