//! Tests of `rcm_core::dynamics` that do not trust the code under test.
//!
//! Every expected value comes from somewhere else: energy conservation (the power the joints put
//! in equals the rate of change of kinetic plus potential energy), a forward kinematics written
//! here with nalgebra isometries and differentiated by central differences (link Jacobians,
//! virtual work of an external force, the gradient of the potential energy), Lagrange's equations
//! through Christoffel terms of the mass matrix, and torques worked out by hand for a pendulum and
//! a lifted slider.
//!
//! Test chains: an RA605-710-like arm with the estimated inertias of the robot reference, a
//! seven-joint chain with rotated joint origins, oblique axes, a prismatic joint, rotated
//! non-diagonal link inertias and a rotated, shifted base, and a four-joint chain with two
//! prismatic joints.
//!
//! Note on the sign of the gravity torque: with V = sum m_i g . (-c_i), Lagrange's equations give
//! `tau = M qdd + C qd + dV/dq`, so `gravity(q) = +dV/dq` (the holding torque of a pendulum at
//! angle theta above the horizontal is +m g l cos theta, and V = m g l sin theta).

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Translation3, Unit, UnitQuaternion, Vector3};
use rcm_core::chain::STANDARD_GRAVITY;
use rcm_core::dynamics::{
    bias_forces, gravity, inverse_dynamics, inverse_dynamics_fk, kinetic_energy, mass_matrix,
    mass_matrix_fk, mass_matrix_with_armature, mass_matrix_with_armature_fk, potential_energy,
    rnea, rnea_with_external,
};
use rcm_core::{Chain, Inertia, Joint, JointKind};

// ---------------------------------------------------------------------------------------------
// Test chains.
// ---------------------------------------------------------------------------------------------

fn joint(
    kind: JointKind,
    origin: Isometry3<f64>,
    axis: Vector3<f64>,
    armature: f64,
    inertia: Inertia,
) -> Joint {
    Joint {
        kind,
        origin,
        axis: Unit::new_normalize(axis),
        lower: -3.0,
        upper: 3.0,
        velocity: 5.0,
        effort: 100.0,
        armature,
        inertia,
    }
}

fn diagonal_inertia(mass: f64, com: [f64; 3], diag: [f64; 3]) -> Inertia {
    Inertia {
        mass,
        com: Vector3::from(com),
        inertia: Matrix3::from_diagonal(&Vector3::from(diag)),
    }
}

/// A link inertia whose principal axes are rotated by `rpy` (rad) from the link axes, so the
/// tensor in link axes is full.
fn rotated_inertia(mass: f64, com: [f64; 3], principal: [f64; 3], rpy: [f64; 3]) -> Inertia {
    let r = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]).to_rotation_matrix();
    let d = Matrix3::from_diagonal(&Vector3::from(principal));
    Inertia {
        mass,
        com: Vector3::from(com),
        inertia: r.matrix() * d * r.matrix().transpose(),
    }
}

fn translation(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::translation(x, y, z)
}

fn pose(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// The RA605-710-like arm: kinematics from the HIWIN description, inertias and armature from the
/// estimates in the robot reference.
fn ra605() -> Chain<6> {
    let r = JointKind::Revolute;
    let x = Vector3::x();
    let y = Vector3::y();
    let z = Vector3::z();
    Chain {
        base: Isometry3::identity(),
        joints: [
            joint(
                r,
                translation(0.0, 0.0, 0.375),
                z,
                0.45,
                diagonal_inertia(6.0, [0.0, 0.01, -0.06], [0.032, 0.032, 0.024]),
            ),
            joint(
                r,
                translation(0.0, 0.030, 0.0),
                x,
                0.45,
                diagonal_inertia(5.5, [0.0, 0.0, 0.15], [0.060, 0.060, 0.011]),
            ),
            joint(
                r,
                translation(0.0, 0.0, 0.340),
                x,
                0.09,
                diagonal_inertia(3.5, [0.0, 0.03, 0.03], [0.010, 0.008, 0.010]),
            ),
            joint(
                r,
                translation(0.0, 0.0, 0.040),
                y,
                0.06,
                diagonal_inertia(2.0, [0.0, 0.18, 0.0], [0.016, 0.002, 0.016]),
            ),
            joint(
                r,
                translation(0.0, 0.338, 0.0),
                x,
                0.016,
                diagonal_inertia(0.8, [0.0, 0.03, 0.0], [0.00075, 0.00064, 0.00075]),
            ),
            joint(
                r,
                translation(0.0, 0.0865, 0.0),
                y,
                0.006,
                diagonal_inertia(0.2, [0.0, -0.008, 0.0], [5e-5, 9e-5, 5e-5]),
            ),
        ],
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    }
}

/// The RA605-like arm with the axes of joints 2, 4 and 6 reversed (-x, -y, -y).
fn ra605_reversed() -> Chain<6> {
    let mut chain = ra605();
    for i in [1, 3, 5] {
        chain.joints[i].axis = -chain.joints[i].axis;
    }
    chain
}

/// Seven joints with rotated origins, oblique axes, one prismatic joint, rotated non-diagonal
/// inertias and a rotated, shifted base.
fn seven_joint() -> Chain<7> {
    let r = JointKind::Revolute;
    let p = JointKind::Prismatic;
    Chain {
        base: pose([0.2, -0.1, 0.5], [0.3, -0.2, 0.5]),
        joints: [
            joint(
                r,
                pose([0.0, 0.0, 0.3], [0.0, 0.0, 0.4]),
                Vector3::new(0.1, 0.0, 1.0),
                0.3,
                rotated_inertia(
                    4.0,
                    [0.02, 0.01, -0.05],
                    [0.03, 0.02, 0.025],
                    [0.2, 0.4, -0.1],
                ),
            ),
            joint(
                r,
                pose([0.0, 0.05, 0.02], [0.5, 0.0, 0.0]),
                Vector3::new(1.0, 0.2, 0.0),
                0.3,
                rotated_inertia(
                    3.0,
                    [0.0, 0.02, 0.12],
                    [0.05, 0.045, 0.01],
                    [-0.3, 0.1, 0.6],
                ),
            ),
            joint(
                r,
                pose([0.0, 0.0, 0.3], [0.0, -0.3, 0.2]),
                Vector3::new(0.0, 1.0, 0.3),
                0.1,
                rotated_inertia(2.0, [0.01, 0.0, 0.1], [0.02, 0.02, 0.004], [0.7, 0.0, 0.2]),
            ),
            joint(
                p,
                pose([0.0, 0.0, 0.25], [0.1, 0.2, 0.3]),
                Vector3::new(0.2, -0.1, 1.0),
                0.5,
                rotated_inertia(
                    1.5,
                    [0.0, 0.01, 0.05],
                    [0.01, 0.012, 0.002],
                    [0.0, 0.5, 0.5],
                ),
            ),
            joint(
                r,
                pose([0.03, 0.0, 0.1], [-0.4, 0.0, 0.1]),
                Vector3::new(0.0, 0.0, 1.0),
                0.05,
                rotated_inertia(
                    1.0,
                    [0.0, 0.04, 0.0],
                    [0.004, 0.002, 0.004],
                    [0.3, 0.3, 0.3],
                ),
            ),
            joint(
                r,
                pose([0.0, 0.08, 0.0], [0.0, 0.6, 0.0]),
                Vector3::new(1.0, 1.0, 0.0),
                0.02,
                rotated_inertia(
                    0.6,
                    [0.01, 0.02, 0.0],
                    [0.001, 0.0008, 0.0012],
                    [1.0, -0.2, 0.4],
                ),
            ),
            joint(
                r,
                pose([0.0, 0.0, 0.06], [0.2, 0.2, -0.5]),
                Vector3::new(0.0, 0.3, 1.0),
                0.01,
                rotated_inertia(0.3, [0.0, 0.0, 0.03], [2e-4, 3e-4, 1e-4], [-0.6, 0.2, 0.9]),
            ),
        ],
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    }
}

/// Four joints, two of them prismatic, with a rotated base and a gravity off the world z axis.
fn sliders() -> Chain<4> {
    let r = JointKind::Revolute;
    let p = JointKind::Prismatic;
    Chain {
        base: pose([0.0, 0.3, 0.1], [0.0, 0.4, -0.3]),
        joints: [
            joint(
                p,
                pose([0.0, 0.0, 0.1], [0.0, 0.0, 0.0]),
                Vector3::new(0.0, 0.0, 1.0),
                2.0,
                rotated_inertia(5.0, [0.05, 0.0, 0.0], [0.05, 0.04, 0.03], [0.1, 0.2, 0.3]),
            ),
            joint(
                r,
                pose([0.1, 0.0, 0.0], [0.0, 0.3, 0.0]),
                Vector3::new(0.0, 1.0, 0.0),
                0.2,
                rotated_inertia(2.0, [0.2, 0.0, 0.01], [0.002, 0.03, 0.03], [0.4, 0.0, 0.0]),
            ),
            joint(
                p,
                pose([0.4, 0.0, 0.0], [0.2, 0.0, 0.1]),
                Vector3::new(1.0, 0.0, 0.2),
                1.0,
                rotated_inertia(1.0, [0.1, 0.02, 0.0], [0.001, 0.01, 0.01], [0.0, 0.0, 0.5]),
            ),
            joint(
                r,
                pose([0.2, 0.0, 0.0], [0.0, 0.0, 0.0]),
                Vector3::new(0.3, 0.0, 1.0),
                0.05,
                rotated_inertia(
                    0.5,
                    [0.0, 0.05, 0.02],
                    [0.002, 0.001, 0.002],
                    [0.5, 0.5, 0.0],
                ),
            ),
        ],
        gravity: Vector3::new(0.5, -0.3, -9.7),
    }
}

// ---------------------------------------------------------------------------------------------
// An independent forward kinematics, random numbers and trajectories.
// ---------------------------------------------------------------------------------------------

/// World pose of every moving link, composed with nalgebra isometries (no code shared with the
/// dynamics module).
fn link_poses<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> [Isometry3<f64>; N] {
    let mut poses = [Isometry3::identity(); N];
    let mut t = chain.base;
    for i in 0..N {
        let j = &chain.joints[i];
        let motion = match j.kind {
            JointKind::Revolute => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&j.axis, q[i]),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(j.axis.into_inner() * q[i]),
                UnitQuaternion::identity(),
            ),
        };
        t = t * j.origin * motion;
        poses[i] = t;
    }
    poses
}

/// World centre of mass of every link, m.
fn link_coms<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> [Vector3<f64>; N] {
    let poses = link_poses(chain, q);
    core::array::from_fn(|i| {
        poses[i]
            .transform_point(&chain.joints[i].inertia.com.into())
            .coords
    })
}

/// Potential energy from the independent kinematics, J.
fn potential_here<const N: usize>(chain: &Chain<N>, q: &SVector<f64, N>) -> f64 {
    let coms = link_coms(chain, q);
    (0..N)
        .map(|i| -chain.joints[i].inertia.mass * chain.gravity.dot(&coms[i]))
        .sum()
}

/// A small deterministic generator (xorshift64*), uniform in [-1, 1).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let bits = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
        (bits as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn vector<const N: usize>(&mut self, scale: f64) -> SVector<f64, N> {
        SVector::from_fn(|_, _| self.uniform() * scale)
    }

    fn vector3(&mut self, scale: f64) -> Vector3<f64> {
        self.vector::<3>(scale)
    }
}

/// A smooth joint trajectory: q_i(t) = q0_i + sum_k a_ik sin(w_ik t + phi_ik), with its exact
/// first and second derivatives.
struct Trajectory<const N: usize> {
    q0: SVector<f64, N>,
    terms: [[(f64, f64, f64); 3]; N],
}

impl<const N: usize> Trajectory<N> {
    fn random(rng: &mut Rng) -> Self {
        Self {
            q0: rng.vector(1.0),
            terms: core::array::from_fn(|_| {
                core::array::from_fn(|_| {
                    (
                        0.4 * rng.uniform(),
                        1.0 + 2.0 * rng.uniform().abs(),
                        3.0 * rng.uniform(),
                    )
                })
            }),
        }
    }

    fn at(&self, t: f64) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        let mut q = self.q0;
        let mut qd = SVector::zeros();
        let mut qdd = SVector::zeros();
        for i in 0..N {
            for &(a, w, phi) in &self.terms[i] {
                let x = w * t + phi;
                q[i] += a * x.sin();
                qd[i] += a * w * x.cos();
                qdd[i] -= a * w * w * x.sin();
            }
        }
        (q, qd, qdd)
    }
}

fn armature<const N: usize>(chain: &Chain<N>) -> SVector<f64, N> {
    SVector::from_fn(|i, _| chain.joints[i].armature)
}

fn max_abs<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> f64 {
    m.iter().fold(0.0, |a, x| a.max(x.abs()))
}

// ---------------------------------------------------------------------------------------------
// Energy balance.
// ---------------------------------------------------------------------------------------------

/// Along random trajectories, the central difference of the energy (h = 1e-5 s, truncation error
/// about h^2 times the third derivative) must match the joint power to 1e-7 of the power scale
/// `1 + sum_i |qd_i tau_i|` (observed: below 1e-9).
fn energy_balance<const N: usize>(chain: &Chain<N>, seed: u64, with_armature: bool) {
    let mut rng = Rng(seed);
    let a = armature(chain);
    let energy = |q: &SVector<f64, N>, qd: &SVector<f64, N>| {
        let rotor = if with_armature {
            0.5 * qd.component_mul(qd).dot(&a)
        } else {
            0.0
        };
        kinetic_energy(chain, q, qd) + rotor + potential_energy(chain, q)
    };
    let h = 1e-5;
    let mut worst: f64 = 0.0;
    for _ in 0..4 {
        let traj = Trajectory::<N>::random(&mut rng);
        for k in 0..25 {
            let t = 0.08 * k as f64;
            let (q, qd, qdd) = traj.at(t);
            let tau = if with_armature {
                inverse_dynamics(chain, &q, &qd, &qdd)
            } else {
                rnea(chain, &q, &qd, &qdd)
            };
            let power = qd.dot(&tau);
            let (qp, qdp, _) = traj.at(t + h);
            let (qm, qdm, _) = traj.at(t - h);
            let rate = (energy(&qp, &qdp) - energy(&qm, &qdm)) / (2.0 * h);
            let scale = 1.0 + qd.abs().dot(&tau.abs());
            let err = (rate - power).abs() / scale;
            worst = worst.max(err);
            assert!(
                err < 1e-7,
                "energy balance: dE/dt = {rate}, qd.tau = {power} at t = {t}"
            );
        }
    }
    println!("energy balance, worst relative error: {worst:.1e}");
}

#[test]
fn energy_balance_holds_for_rnea() {
    energy_balance(&ra605(), 1, false);
    energy_balance(&ra605_reversed(), 8, false);
    energy_balance(&seven_joint(), 2, false);
    energy_balance(&sliders(), 3, false);
}

#[test]
fn energy_balance_holds_for_inverse_dynamics_with_armature() {
    energy_balance(&ra605(), 4, true);
    energy_balance(&seven_joint(), 5, true);
    energy_balance(&sliders(), 6, true);
}

#[test]
fn the_energy_test_detects_a_wrong_torque() {
    // The balance test must be able to fail: dropping one joint's gravity term breaks it.
    let chain = ra605();
    let mut rng = Rng(7);
    let traj = Trajectory::<6>::random(&mut rng);
    let (q, qd, qdd) = traj.at(0.3);
    let h = 1e-5;
    let energy = |t: f64| {
        let (q, qd, _) = traj.at(t);
        kinetic_energy(&chain, &q, &qd) + potential_energy(&chain, &q)
    };
    let rate = (energy(0.3 + h) - energy(0.3 - h)) / (2.0 * h);
    let mut tau = rnea(&chain, &q, &qd, &qdd);
    tau[1] -= gravity(&chain, &q)[1];
    assert!((rate - qd.dot(&tau)).abs() > 1e-3);
}

// ---------------------------------------------------------------------------------------------
// Mass matrix.
// ---------------------------------------------------------------------------------------------

/// `sum_i J_v,i^T m_i J_v,i + J_w,i^T I_i J_w,i` with each link's centre-of-mass Jacobian taken
/// by central differences of the independent kinematics.
fn mass_matrix_from_jacobians<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
) -> SMatrix<f64, N, N> {
    let h = 1e-6;
    let poses = link_poses(chain, q);
    let mut m = SMatrix::<f64, N, N>::zeros();
    let mut plus = [[Isometry3::identity(); N]; N];
    let mut minus = [[Isometry3::identity(); N]; N];
    for k in 0..N {
        let mut dq = SVector::<f64, N>::zeros();
        dq[k] = h;
        plus[k] = link_poses(chain, &(q + dq));
        minus[k] = link_poses(chain, &(q - dq));
    }
    for i in 0..N {
        let body = &chain.joints[i].inertia;
        let com = body.com.into();
        let mut jv = SMatrix::<f64, 3, N>::zeros();
        let mut jw = SMatrix::<f64, 3, N>::zeros();
        for k in 0..N {
            let cp = plus[k][i].transform_point(&com);
            let cm = minus[k][i].transform_point(&com);
            jv.set_column(k, &((cp - cm) / (2.0 * h)));
            let turn = plus[k][i].rotation * minus[k][i].rotation.inverse();
            jw.set_column(k, &(turn.scaled_axis() / (2.0 * h)));
        }
        let r = poses[i].rotation.to_rotation_matrix();
        let world_inertia = r.matrix() * body.inertia * r.matrix().transpose();
        m += jv.transpose() * jv * body.mass + jw.transpose() * world_inertia * jw;
    }
    m
}

/// The smallest pivot of a Cholesky factorisation `M = L L^T`: positive if and only if the
/// symmetric matrix is positive definite (the pivot is the squared diagonal of L).
fn smallest_cholesky_pivot<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    let mut l = SMatrix::<f64, N, N>::zeros();
    let mut smallest = f64::INFINITY;
    for j in 0..N {
        let pivot = m[(j, j)] - (0..j).map(|k| l[(j, k)] * l[(j, k)]).sum::<f64>();
        smallest = smallest.min(pivot);
        if pivot <= 0.0 {
            return pivot;
        }
        l[(j, j)] = pivot.sqrt();
        for i in j + 1..N {
            let s = m[(i, j)] - (0..j).map(|k| l[(i, k)] * l[(j, k)]).sum::<f64>();
            l[(i, j)] = s / l[(j, j)];
        }
    }
    smallest
}

fn check_mass_matrix<const N: usize>(chain: &Chain<N>, seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..10 {
        let q = rng.vector::<N>(2.5);
        let m = mass_matrix(chain, &q);
        assert!(
            max_abs(&(m - m.transpose())) < 1e-14 * (1.0 + max_abs(&m)),
            "M not symmetric"
        );
        let pivot = smallest_cholesky_pivot(&m);
        assert!(
            pivot > 1e-6,
            "M not positive definite: smallest pivot {pivot}\n{m}"
        );
        let reference = mass_matrix_from_jacobians(chain, &q);
        let err = max_abs(&(m - reference));
        assert!(
            err < 1e-7 * (1.0 + max_abs(&m)),
            "CRBA vs Jacobian sum: {err}\n{m}\n{reference}"
        );

        // The kinetic energy from link velocities is 1/2 qd^T M qd.
        let qd = rng.vector::<N>(2.0);
        let t = kinetic_energy(chain, &q, &qd);
        let t_m = 0.5 * qd.dot(&(m * qd));
        assert!(
            (t - t_m).abs() < 1e-12 * (1.0 + t.abs()),
            "T = {t}, 1/2 qd^T M qd = {t_m}"
        );

        let ma = mass_matrix_with_armature(chain, &q);
        let diff = ma - m - SMatrix::from_diagonal(&armature(chain));
        assert!(max_abs(&diff) < 1e-14);
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite_and_matches_jacobian_sum() {
    check_mass_matrix(&ra605(), 11);
    check_mass_matrix(&seven_joint(), 12);
    check_mass_matrix(&sliders(), 13);
}

// ---------------------------------------------------------------------------------------------
// RNEA against the mass matrix, gravity and Lagrange's equations.
// ---------------------------------------------------------------------------------------------

fn check_rnea_structure<const N: usize>(chain: &Chain<N>, seed: u64) {
    let mut rng = Rng(seed);
    let zero = SVector::<f64, N>::zeros();
    for _ in 0..10 {
        let q = rng.vector::<N>(2.5);
        let qd = rng.vector::<N>(2.0);
        let qdd = rng.vector::<N>(5.0);
        let m = mass_matrix(chain, &q);
        let g = gravity(chain, &q);
        let scale = 1.0 + max_abs(&m) * qdd.norm() + g.norm();

        // Zero speed: tau = M qdd + G.
        let tau = rnea(chain, &q, &zero, &qdd);
        assert!(max_abs(&(tau - (m * qdd + g))) < 1e-11 * scale);

        // Zero speed and acceleration: tau = G.
        assert!(max_abs(&(rnea(chain, &q, &zero, &zero) - g)) < 1e-12 * scale);

        // The velocity terms are quadratic in qd.
        let c1 = bias_forces(chain, &q, &qd) - g;
        let c2 = bias_forces(chain, &q, &(qd * 2.0)) - g;
        assert!(max_abs(&(c2 - c1 * 4.0)) < 1e-11 * scale);
        assert!(c1.norm() > 1e-3, "velocity terms vanish: test is void");

        // Superposition: rnea = M qdd + h(q, qd).
        let full = rnea(chain, &q, &qd, &qdd);
        assert!(max_abs(&(full - (m * qdd + c1 + g))) < 1e-11 * scale);

        // Lagrange: C qd = Mdot qd - 1/2 d/dq (qd^T M qd), both by central differences of M.
        let eps = 1e-6;
        let mdot = (mass_matrix(chain, &(q + qd * eps)) - mass_matrix(chain, &(q - qd * eps)))
            / (2.0 * eps);
        let grad = SVector::<f64, N>::from_fn(|i, _| {
            let mut dq = zero;
            dq[i] = eps;
            let tp = qd.dot(&(mass_matrix(chain, &(q + dq)) * qd));
            let tm = qd.dot(&(mass_matrix(chain, &(q - dq)) * qd));
            (tp - tm) / (2.0 * eps)
        });
        let lagrange = mdot * qd - grad * 0.5;
        let err = max_abs(&(c1 - lagrange));
        assert!(
            err < 1e-6 * (1.0 + c1.norm()),
            "C qd = {c1}, Lagrange = {lagrange}"
        );
    }
}

#[test]
fn rnea_equals_mass_matrix_gravity_and_lagrange_velocity_terms() {
    check_rnea_structure(&ra605(), 21);
    check_rnea_structure(&seven_joint(), 22);
    check_rnea_structure(&sliders(), 23);
}

fn check_gravity_gradient<const N: usize>(chain: &Chain<N>, seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..10 {
        let q = rng.vector::<N>(2.5);
        let v = potential_energy(chain, &q);
        let v_here = potential_here(chain, &q);
        assert!(
            (v - v_here).abs() < 1e-12 * (1.0 + v.abs()),
            "V = {v}, independent {v_here}"
        );

        let h = 1e-6;
        let dvdq = SVector::<f64, N>::from_fn(|i, _| {
            let mut dq = SVector::<f64, N>::zeros();
            dq[i] = h;
            (potential_here(chain, &(q + dq)) - potential_here(chain, &(q - dq))) / (2.0 * h)
        });
        let g = gravity(chain, &q);
        assert!(
            max_abs(&(g - dvdq)) < 1e-7 * (1.0 + g.norm()),
            "G = {g}, dV/dq = {dvdq}"
        );
    }
}

#[test]
fn gravity_is_the_gradient_of_the_potential_energy() {
    check_gravity_gradient(&ra605(), 31);
    check_gravity_gradient(&seven_joint(), 32);
    check_gravity_gradient(&sliders(), 33);
}

#[test]
fn torques_do_not_depend_on_where_the_base_frame_is() {
    // The same arm with its base turned and shifted, and gravity turned with it, must need the
    // same torques, mass matrix and kinetic energy.
    let mut rng = Rng(41);
    let chain = seven_joint();
    let mut local = chain;
    local.base = Isometry3::identity();
    local.gravity = chain.base.rotation.inverse_transform_vector(&chain.gravity);
    for _ in 0..5 {
        let q = rng.vector::<7>(2.0);
        let qd = rng.vector::<7>(2.0);
        let qdd = rng.vector::<7>(3.0);
        let a = rnea(&chain, &q, &qd, &qdd);
        let b = rnea(&local, &q, &qd, &qdd);
        assert!(max_abs(&(a - b)) < 1e-11 * (1.0 + a.norm()));
        assert!(max_abs(&(mass_matrix(&chain, &q) - mass_matrix(&local, &q))) < 1e-12);
        let ka = kinetic_energy(&chain, &q, &qd);
        let kb = kinetic_energy(&local, &q, &qd);
        assert!((ka - kb).abs() < 1e-12 * (1.0 + ka));
    }
}

fn check_dynamics_from_fk<const N: usize>(chain: &Chain<N>, seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..50 {
        let q = rng.vector::<N>(2.0);
        let qd = rng.vector::<N>(2.0);
        let qdd = rng.vector::<N>(3.0);
        let fk = rcm_core::kinematics::forward(chain, &q);
        let a = inverse_dynamics(chain, &q, &qd, &qdd);
        let b = inverse_dynamics_fk(chain, &fk, &qd, &qdd, None);
        assert!(
            max_abs(&(a - b)) < 1e-11 * (1.0 + a.norm()),
            "{a} against {b}"
        );
        // A wrench on the last link at a point of it (its moment about that point), handed over
        // with its moment about the world origin: the torques less the point's Jacobian
        // transposed times the wrench.
        let (f, m) = (rng.vector3(20.0), rng.vector3(2.0));
        let p = fk.links[N - 1] * nalgebra::Point3::from(rng.vector3(0.3));
        let c = inverse_dynamics_fk(chain, &fk, &qd, &qdd, Some((f, m + p.coords.cross(&f))));
        let w = nalgebra::Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        let expected = a - fk.jacobian(&p.coords).transpose() * w;
        assert!(
            max_abs(&(c - expected)) < 1e-11 * (1.0 + a.norm() + w.norm()),
            "{c} against {expected}"
        );
        assert!(max_abs(&(c - b)) > 1e-3, "the wrench changed the torques");
        // The mass matrix from the same frames (world axes) equals the base-frame CRBA's.
        let m = mass_matrix(chain, &q);
        let m_fk = mass_matrix_fk(chain, &fk);
        assert!(
            max_abs(&(m - m_fk)) < 1e-12 * (1.0 + m.norm()),
            "{m} against {m_fk}"
        );
        let ma = mass_matrix_with_armature_fk(chain, &fk) - m_fk;
        for i in 0..N {
            for j in 0..N {
                let expected = if i == j {
                    chain.joints[i].armature
                } else {
                    0.0
                };
                assert!((ma[(i, j)] - expected).abs() < 1e-12 * (1.0 + m.norm()));
            }
        }
    }
}

#[test]
fn inverse_dynamics_from_the_forward_kinematics_frames_equals_its_own() {
    // In world axes from the FK's link frames (the base turned and shifted in the 7-joint arm
    // and the sliders), in base axes from its own: the same torques.
    check_dynamics_from_fk(&ra605(), 51);
    check_dynamics_from_fk(&seven_joint(), 52);
    check_dynamics_from_fk(&sliders(), 53);
    check_dynamics_from_fk(&ra605_reversed(), 54);
}

#[test]
fn reversing_a_joint_axis_reverses_its_coordinate() {
    // Turning about -x by q is turning about +x by -q: with the reversed joints' positions, speeds
    // and accelerations negated, the arm moves the same way and those joints' torques flip sign.
    let mut rng = Rng(45);
    let (plain, reversed) = (ra605(), ra605_reversed());
    let flip = SVector::<f64, 6>::from_column_slice(&[1.0, -1.0, 1.0, -1.0, 1.0, -1.0]);
    for _ in 0..5 {
        let q = rng.vector::<6>(2.0);
        let qd = rng.vector::<6>(2.0);
        let qdd = rng.vector::<6>(3.0);
        let a = rnea(&plain, &q, &qd, &qdd);
        let b = rnea(
            &reversed,
            &q.component_mul(&flip),
            &qd.component_mul(&flip),
            &qdd.component_mul(&flip),
        );
        assert!(max_abs(&(a - b.component_mul(&flip))) < 1e-11 * (1.0 + a.norm()));
        let ma = mass_matrix(&plain, &q);
        let mb = mass_matrix(&reversed, &q.component_mul(&flip));
        let flipped = SMatrix::<f64, 6, 6>::from_fn(|i, j| mb[(i, j)] * flip[i] * flip[j]);
        assert!(max_abs(&(ma - flipped)) < 1e-12);
    }
}

#[test]
fn armature_adds_exactly_its_rotor_torque() {
    let mut rng = Rng(51);
    let chain = ra605();
    let q = rng.vector::<6>(2.0);
    let qd = rng.vector::<6>(2.0);
    let qdd = rng.vector::<6>(3.0);
    let diff = inverse_dynamics(&chain, &q, &qd, &qdd) - rnea(&chain, &q, &qd, &qdd);
    let expected =
        SVector::<f64, 6>::from_fn(|i, _| [0.45, 0.45, 0.09, 0.06, 0.016, 0.006][i] * qdd[i]);
    assert!(max_abs(&(diff - expected)) < 1e-12);
}

// ---------------------------------------------------------------------------------------------
// External wrench.
// ---------------------------------------------------------------------------------------------

fn check_external<const N: usize>(chain: &Chain<N>, seed: u64) {
    let mut rng = Rng(seed);
    for _ in 0..10 {
        let q = rng.vector::<N>(2.5);
        let qd = rng.vector::<N>(1.0);
        let qdd = rng.vector::<N>(2.0);
        let local_point = rng.vector3(0.2);
        let point = link_poses(chain, &q)[N - 1]
            .transform_point(&local_point.into())
            .coords;
        let f = rng.vector3(20.0);
        let m = rng.vector3(2.0);
        let base = rnea(chain, &q, &qd, &qdd);

        // Virtual work: J^T f at the point is f . dP/dq, J_w^T m is m . (angular rate per joint).
        let h = 1e-6;
        let mut expected = SVector::<f64, N>::zeros();
        for k in 0..N {
            let mut dq = SVector::<f64, N>::zeros();
            dq[k] = h;
            let tp = link_poses(chain, &(q + dq))[N - 1];
            let tm = link_poses(chain, &(q - dq))[N - 1];
            let dp = (tp.transform_point(&local_point.into())
                - tm.transform_point(&local_point.into()))
                / (2.0 * h);
            let dw = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            expected[k] = f.dot(&dp) + m.dot(&dw);
        }
        let tau = rnea_with_external(chain, &q, &qd, &qdd, &f, &m, &point);
        let got = base - tau;
        assert!(
            max_abs(&(got - expected)) < 1e-7 * (1.0 + expected.norm()),
            "J^T w = {got}, virtual work {expected}"
        );

        // The same wrench described about another point: the moment picks up (P - P') x f.
        let other = rng.vector3(1.0);
        let moved = rnea_with_external(
            chain,
            &q,
            &qd,
            &qdd,
            &f,
            &(m + (point - other).cross(&f)),
            &other,
        );
        assert!(max_abs(&(moved - tau)) < 1e-11 * (1.0 + tau.norm()));
    }
}

#[test]
fn external_wrench_enters_through_the_jacobian_transpose() {
    check_external(&ra605(), 61);
    check_external(&seven_joint(), 62);
    check_external(&sliders(), 63);
}

#[test]
fn a_hanging_weight_as_external_force_equals_the_same_mass_in_the_model() {
    // A 0.35 kg point mass 60 mm past the flange along link_6's +y: modelled either as part of
    // link 6 or as its weight pushing on link 6 at that point, the static torques must agree.
    let chain = ra605();
    let payload = Inertia {
        mass: 0.35,
        com: Vector3::new(0.0, 0.06, 0.0),
        inertia: Matrix3::zeros(),
    };
    let mut loaded = chain;
    loaded.joints[5].inertia = chain.joints[5].inertia.combined(&payload);
    let mut rng = Rng(71);
    let zero = SVector::<f64, 6>::zeros();
    for _ in 0..5 {
        let q = rng.vector::<6>(2.0);
        let point = link_poses(&chain, &q)[5]
            .transform_point(&payload.com.into())
            .coords;
        let weight = chain.gravity * payload.mass;
        let pushed =
            rnea_with_external(&chain, &q, &zero, &zero, &weight, &Vector3::zeros(), &point);
        let modelled = gravity(&loaded, &q);
        assert!(
            max_abs(&(pushed - modelled)) < 1e-11,
            "{pushed} vs {modelled}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Hand-computed cases.
// ---------------------------------------------------------------------------------------------

#[test]
fn pendulum_torque_by_hand() {
    // One link turning about the world x axis, 0.5 m above the world origin, with its centre of
    // mass l = 0.3 m along its y axis: at angle theta the centre of mass is l sin(theta) above
    // the pivot, so the holding torque is m g l cos(theta), and about the axis the inertia is
    // I_xx + m l^2.
    let (m, l, ixx) = (2.0, 0.3, 0.01);
    let chain = Chain {
        base: Isometry3::identity(),
        joints: [joint(
            JointKind::Revolute,
            translation(0.0, 0.0, 0.5),
            Vector3::x(),
            0.0,
            diagonal_inertia(m, [0.0, l, 0.0], [ixx, 0.02, 0.03]),
        )],
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    };
    let g0 = STANDARD_GRAVITY;
    for &theta in &[0.0, 0.4, 1.0, -2.0, 3.0] {
        let q = s1(theta);
        let zero = SVector::<f64, 1>::zeros();
        let hold = m * g0 * l * theta.cos();
        assert!((rnea(&chain, &q, &zero, &zero)[0] - hold).abs() < 1e-12);
        assert!((gravity(&chain, &q)[0] - hold).abs() < 1e-12);

        let (w, alpha) = (1.7, -2.3);
        let tau = rnea(&chain, &q, &s1(w), &s1(alpha))[0];
        let by_hand = (ixx + m * l * l) * alpha + hold;
        assert!((tau - by_hand).abs() < 1e-12, "{tau} vs {by_hand}");
        assert!((mass_matrix(&chain, &q)[(0, 0)] - (ixx + m * l * l)).abs() < 1e-14);
        let t = kinetic_energy(&chain, &q, &s1(w));
        assert!((t - 0.5 * (ixx + m * l * l) * w * w).abs() < 1e-12);
        let v = potential_energy(&chain, &q);
        assert!((v - m * g0 * (0.5 + l * theta.sin())).abs() < 1e-12);
    }
}

#[test]
fn lifted_slider_by_hand() {
    // A vertical prismatic joint lifting 3 kg: force = m (qdd + g), independent of position and
    // speed; the drive's 0.5 kg armature adds 0.5 qdd.
    let chain = Chain {
        base: Isometry3::identity(),
        joints: [joint(
            JointKind::Prismatic,
            Isometry3::identity(),
            Vector3::z(),
            0.5,
            diagonal_inertia(3.0, [0.1, 0.0, 0.0], [0.01, 0.01, 0.01]),
        )],
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    };
    let f = inverse_dynamics(&chain, &s1(0.2), &s1(1.5), &s1(0.7))[0];
    let by_hand = 3.0 * (0.7 + STANDARD_GRAVITY) + 0.5 * 0.7;
    assert!((f - by_hand).abs() < 1e-12, "{f} vs {by_hand}");
    assert!((mass_matrix_with_armature(&chain, &s1(0.2))[(0, 0)] - 3.5).abs() < 1e-14);
}

// ---------------------------------------------------------------------------------------------
// Random configurations within the limits.
// ---------------------------------------------------------------------------------------------

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    #[test]
    fn outputs_are_finite_and_mass_matrix_positive_within_limits(
        u in proptest::array::uniform6(0.0f64..1.0),
        v in proptest::array::uniform6(-1.0f64..1.0),
        w in proptest::array::uniform6(-1.0f64..1.0),
    ) {
        let chain = ra605();
        let q = SVector::<f64, 6>::from_fn(|i, _| {
            let j = &chain.joints[i];
            j.lower + (j.upper - j.lower) * u[i]
        });
        let qd = SVector::<f64, 6>::from_fn(|i, _| chain.joints[i].velocity * v[i]);
        let qdd = SVector::<f64, 6>::from_fn(|i, _| 20.0 * w[i]);
        proptest::prop_assert!(inverse_dynamics(&chain, &q, &qd, &qdd).iter().all(|x| x.is_finite()));
        proptest::prop_assert!(gravity(&chain, &q).iter().all(|x| x.is_finite()));
        let m = mass_matrix_with_armature(&chain, &q);
        proptest::prop_assert!(m.iter().all(|x| x.is_finite()));
        proptest::prop_assert!(smallest_cholesky_pivot(&m) > 0.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Non-finite input.
// ---------------------------------------------------------------------------------------------

#[test]
fn non_finite_input_gives_non_finite_output_without_panicking() {
    let chain = ra605();
    let good = SVector::<f64, 6>::repeat(0.3);
    let mut bad = good;
    bad[2] = f64::NAN;
    let mut inf = good;
    inf[0] = f64::INFINITY;
    let v = Vector3::new(1.0, 2.0, 3.0);
    let nan3 = Vector3::new(f64::NAN, 0.0, 0.0);

    assert!(rnea(&chain, &bad, &good, &good).iter().any(|x| x.is_nan()));
    assert!(
        rnea(&chain, &good, &inf, &good)
            .iter()
            .any(|x| !x.is_finite())
    );
    assert!(rnea(&chain, &good, &good, &bad).iter().any(|x| x.is_nan()));
    assert!(
        inverse_dynamics(&chain, &good, &good, &bad)
            .iter()
            .any(|x| x.is_nan())
    );
    assert!(
        rnea_with_external(&chain, &good, &good, &good, &nan3, &v, &v)
            .iter()
            .any(|x| x.is_nan())
    );
    assert!(mass_matrix(&chain, &bad).iter().any(|x| x.is_nan()));
    assert!(
        mass_matrix_with_armature(&chain, &inf)
            .iter()
            .any(|x| !x.is_finite())
    );
    assert!(gravity(&chain, &bad).iter().any(|x| x.is_nan()));
    assert!(bias_forces(&chain, &good, &bad).iter().any(|x| x.is_nan()));
    assert!(kinetic_energy(&chain, &good, &bad).is_nan());
    assert!(potential_energy(&chain, &bad).is_nan());

    // A chain with a NaN in its model does not panic either.
    let mut broken = chain;
    broken.joints[3].inertia.mass = f64::NAN;
    assert!(
        rnea(&broken, &good, &good, &good)
            .iter()
            .any(|x| x.is_nan())
    );
    assert!(mass_matrix(&broken, &good).iter().any(|x| x.is_nan()));
}

#[test]
fn an_empty_chain_has_no_torques_and_no_energy() {
    let chain: Chain<0> = Chain {
        base: Isometry3::identity(),
        joints: [],
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    };
    let z = SVector::<f64, 0>::zeros();
    let v = Vector3::new(1.0, 0.0, 0.0);
    assert_eq!(rnea_with_external(&chain, &z, &z, &z, &v, &v, &v).len(), 0);
    assert_eq!(mass_matrix(&chain, &z).len(), 0);
    assert_eq!(kinetic_energy(&chain, &z, &z), 0.0);
    assert_eq!(potential_energy(&chain, &z), 0.0);
}

/// A one-joint vector.
fn s1(x: f64) -> SVector<f64, 1> {
    SVector::<f64, 1>::new(x)
}
