//! A rigid-body plant for closed-loop tests, built from rcm-core's own dynamics (which
//! `tests/dynamics.rs` checks against energy, Lagrange and finite differences): forward dynamics
//! `M(q) q_ddot = tau - h(q, q_dot) - friction + J(p)^T f_hand` by a semi-implicit Euler step at
//! the test's `dt`, an optional delay of the torques by whole cycles, smooth Coulomb friction per
//! joint, a position servo for the command level, and a load cell that reads what the payload
//! really applies to it: the hand's force and the payload's weight less the force and moment
//! that accelerate it, by Newton-Euler on the payload from the plant's own accelerations, written
//! out here rather than taken from `rcm_core::wrench`.

use nalgebra::{Isometry3, SVector, Vector3};
use rcm_core::kinematics::{forward, jdot_qdot};
use rcm_core::wrench::Wrench;
use rcm_core::{Chain, Inertia, dynamics};

/// The plant's true model, state and the load cell it carries.
#[derive(Clone, Debug)]
pub struct Plant<const N: usize> {
    /// The true dynamics, the payload folded into the last link.
    pub chain: Chain<N>,
    /// The payload beyond the load cell, in the sensor frame (part of `chain`'s last link).
    pub payload: Inertia,
    /// The load cell's frame in the last link.
    pub sensor: Isometry3<f64>,
    /// Joint positions, rad.
    pub q: SVector<f64, N>,
    /// Joint velocities, rad/s.
    pub qd: SVector<f64, N>,
    /// The joint accelerations over the last step, rad/s^2 (what the load cell feels now).
    pub qdd: SVector<f64, N>,
    /// Coulomb friction per joint, N m, smoothed as `tanh(q_dot / friction_speed)`.
    pub friction: SVector<f64, N>,
    /// Joint speed over which the friction reaches its level, rad/s.
    pub friction_speed: f64,
    /// Torques in flight: `delay` whole cycles between a command and its application.
    pending: [SVector<f64, N>; 8],
    /// Cycles of torque delay (0 = the torque of a step acts over that step), at most 7.
    pub delay: usize,
    /// Time step, s.
    pub dt: f64,
    /// Steps taken.
    pub steps: usize,
}

impl<const N: usize> Plant<N> {
    /// At rest at `q`, no friction, no delay.
    pub fn new(
        chain: Chain<N>,
        payload: Inertia,
        sensor: Isometry3<f64>,
        q: SVector<f64, N>,
        dt: f64,
    ) -> Self {
        Self {
            chain,
            payload,
            sensor,
            q,
            qd: SVector::zeros(),
            qdd: SVector::zeros(),
            friction: SVector::zeros(),
            friction_speed: 0.01,
            pending: [SVector::zeros(); 8],
            delay: 0,
            dt,
            steps: 0,
        }
    }

    /// Holding torques for a start at rest (gravity), queued for the delayed cycles.
    pub fn prime(&mut self) {
        let g = dynamics::gravity(&self.chain, &self.q);
        self.pending = [g; 8];
    }

    /// The load cell's raw reading (sensor frame, ATI convention: what the tool side applies
    /// to the sensor, moments about its origin) with the hand pushing `force` (world, N) at the
    /// world point `at` on the tool, plus a constant `bias`.
    ///
    /// Newton-Euler on the payload (mass m, centre of mass c, inertia I about it, world axes),
    /// with the sensor's force `-F` and moment `-T` (about the sensor origin s) on it, the hand
    /// and gravity: `F = F_h + m g - m a_c` and
    /// `T = (p_h - s) x F_h + (c - s) x m (g - a_c) - (I alpha + w x I w)`.
    pub fn reading(&self, force: Vector3<f64>, at: Vector3<f64>, bias: Wrench) -> Wrench {
        let fk = forward(&self.chain, &self.q);
        let sensor = fk.frame(&self.sensor);
        let s = sensor.translation.vector;
        let c = sensor * nalgebra::Point3::from(self.payload.com);
        let c = c.coords;
        let jc = fk.jacobian(&c);
        let acc = jc * self.qdd + jdot_qdot(&fk, &self.qd, &c);
        let a_c = Vector3::new(acc[0], acc[1], acc[2]);
        let alpha = Vector3::new(acc[3], acc[4], acc[5]);
        let w = (jc * self.qd).fixed_rows::<3>(3).into_owned();
        let r = sensor.rotation.to_rotation_matrix();
        let i_world = r.matrix() * self.payload.inertia * r.matrix().transpose();
        let m = self.payload.mass;
        let g = self.chain.gravity;
        let f = force + (g - a_c) * m;
        let t = (at - s).cross(&force) + (c - s).cross(&((g - a_c) * m))
            - (i_world * alpha + w.cross(&(i_world * w)));
        Wrench::new(f, t).rotated(&sensor.rotation.inverse()) + bias
    }

    /// One step under the commanded torques `tau` (applied `delay` cycles later) and the hand
    /// pushing `force` (world, N) at the world point `at` on the last link.
    pub fn step_torque(&mut self, tau: &SVector<f64, N>, force: Vector3<f64>, at: Vector3<f64>) {
        let applied = if self.delay == 0 {
            *tau
        } else {
            let d = self.delay.min(7);
            let out = self.pending[self.steps % d];
            self.pending[self.steps % d] = *tau;
            out
        };
        let m = dynamics::mass_matrix_with_armature(&self.chain, &self.q);
        let h = dynamics::bias_forces(&self.chain, &self.q, &self.qd);
        let fk = forward(&self.chain, &self.q);
        let j = fk.jacobian(&at);
        let ext = j.fixed_rows::<3>(0).transpose() * force;
        let mut friction = SVector::<f64, N>::zeros();
        for i in 0..N {
            friction[i] = self.friction[i] * (self.qd[i] / self.friction_speed).tanh();
        }
        self.qdd = m
            .cholesky()
            .expect("the plant's mass matrix is positive definite")
            .solve(&(applied - h - friction + ext));
        self.qd += self.qdd * self.dt;
        self.q += self.qd * self.dt;
        self.steps += 1;
    }

    /// One step of a stiff joint position servo (computed torque on the true model, natural
    /// frequency `wn` rad/s, critically damped) tracking `q_cmd` with the velocity feed-forward
    /// `qd_cmd`, the hand pushing as in [`Plant::step_torque`].
    pub fn step_position(
        &mut self,
        q_cmd: &SVector<f64, N>,
        qd_cmd: &SVector<f64, N>,
        wn: f64,
        force: Vector3<f64>,
        at: Vector3<f64>,
    ) {
        let m = dynamics::mass_matrix_with_armature(&self.chain, &self.q);
        let h = dynamics::bias_forces(&self.chain, &self.q, &self.qd);
        let a = (q_cmd - self.q) * (wn * wn) + (qd_cmd - self.qd) * (2.0 * wn);
        let tau = m * a + h;
        self.step_torque(&tau, force, at);
    }
}
