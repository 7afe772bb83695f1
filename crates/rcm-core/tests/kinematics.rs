//! Finite-difference checks of forward kinematics, frame Jacobians, `Jdot q_dot`, and the RCM
//! error, constraint Jacobian and drift term, along random trajectories of a 6- and a 7-joint arm.

mod common;

use common::{Rng, Trajectory};
use nalgebra::{Point3, SVector, Vector3};
use rcm_core::Chain;
use rcm_core::kinematics::{self, forward};
use rcm_core::rcm::{Shaft, rcm_kinematics};

/// A point fixed to the last link, given in that link's frame.
fn body_point<const N: usize>(
    chain: &Chain<N>,
    q: &SVector<f64, N>,
    local: &Vector3<f64>,
) -> Vector3<f64> {
    (forward(chain, q).last() * Point3::from(*local)).coords
}

fn check_jacobian<const N: usize>(chain: &Chain<N>, q0: SVector<f64, N>) {
    let mut rng = Rng(0x9e3779b97f4a7c15);
    let local = Vector3::new(0.05, 0.3, -0.02);
    for _ in 0..20 {
        let q = q0 + SVector::<f64, N>::from_fn(|_, _| 0.5 * rng.unit());
        let fk = forward(chain, &q);
        let p = body_point(chain, &q, &local);
        let j = fk.jacobian(&p);
        let h = 1e-6;
        for i in 0..N {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let dp = (body_point(chain, &qp, &local) - body_point(chain, &qm, &local)) / (2.0 * h);
            let rp = forward(chain, &qp).last().rotation;
            let rm = forward(chain, &qm).last().rotation;
            let dw = (rp * rm.inverse()).scaled_axis() / (2.0 * h);
            for k in 0..3 {
                assert!(
                    (j[(k, i)] - dp[k]).abs() < 1e-8,
                    "linear J[{k},{i}] {} vs {}",
                    j[(k, i)],
                    dp[k]
                );
                assert!(
                    (j[(k + 3, i)] - dw[k]).abs() < 1e-8,
                    "angular J[{},{i}]",
                    k + 3
                );
            }
        }
    }
}

#[test]
fn jacobian_matches_finite_differences_of_fk() {
    check_jacobian(&common::ra605(), common::ra605_pose());
    check_jacobian(&common::arm7(), common::arm7_pose());
}

fn check_jdot<const N: usize>(chain: &Chain<N>, q0: SVector<f64, N>, seed: u64) {
    let mut rng = Rng(seed);
    let local = Vector3::new(-0.03, 0.12, 0.2);
    for _ in 0..10 {
        let traj = Trajectory::random(q0, 0.4, &mut rng);
        let t = 0.7 * rng.unit().abs();
        let h = 1e-4;
        let (q, qd, qdd) = traj.at(t);
        let pos = |s: f64| body_point(chain, &traj.at(s).0, &local);
        let acc_fd = (pos(t + h) - pos(t) * 2.0 + pos(t - h)) / (h * h);
        let omega = |s: f64| {
            let (q, qd, _) = traj.at(s);
            let fk = forward(chain, &q);
            fk.motion(&qd).w
        };
        let alpha_fd = (omega(t + h) - omega(t - h)) / (2.0 * h);
        let fk = forward(chain, &q);
        let p = body_point(chain, &q, &local);
        let j = fk.jacobian(&p);
        let jdqd = kinematics::jdot_qdot(&fk, &qd, &p);
        let predicted = j * qdd + jdqd;
        for k in 0..3 {
            assert!(
                (predicted[k] - acc_fd[k]).abs() < 2e-5 * (1.0 + acc_fd.norm()),
                "linear acc {k}: {} vs {}",
                predicted[k],
                acc_fd[k]
            );
            assert!(
                (predicted[k + 3] - alpha_fd[k]).abs() < 2e-5 * (1.0 + alpha_fd.norm()),
                "angular acc {k}"
            );
        }
        // And the velocity: J q_dot against the first difference.
        let v_fd = (pos(t + h) - pos(t - h)) / (2.0 * h);
        assert!(((j * qd).fixed_rows::<3>(0) - v_fd).norm() < 1e-6);
    }
}

#[test]
fn jdot_qdot_is_the_classical_acceleration_at_zero_qdd() {
    check_jdot(&common::ra605(), common::ra605_pose(), 7);
    check_jdot(&common::arm7(), common::arm7_pose(), 11);
}

fn check_rcm<const N: usize>(chain: &Chain<N>, q0: SVector<f64, N>, seed: u64) {
    let tool = common::tool();
    let mut rng = Rng(seed);
    // The trocar near the shaft at the start pose, slightly off it so e is not zero.
    let shaft0 = Shaft::new(&forward(chain, &q0), &tool);
    let trocar = shaft0.tip - shaft0.z * 0.08 + shaft0.x * 0.004;
    for _ in 0..10 {
        let traj = Trajectory::random(q0, 0.3, &mut rng);
        let t = rng.unit().abs();
        let h = 1e-4;
        let e_at = |s: f64| Shaft::new(&forward(chain, &traj.at(s).0), &tool).rcm_error(&trocar);
        let d_at = |s: f64| Shaft::new(&forward(chain, &traj.at(s).0), &tool).depth(&trocar);
        let (q, qd, qdd) = traj.at(t);
        let rk = rcm_kinematics(&forward(chain, &q), &tool, &trocar, &qd);
        let e_dot_fd = (e_at(t + h) - e_at(t - h)) / (2.0 * h);
        let e_ddot_fd = (e_at(t + h) - e_at(t) * 2.0 + e_at(t - h)) / (h * h);
        assert!(
            (rk.e_dot - e_dot_fd).norm() < 1e-7,
            "e_dot {:?} vs {:?}",
            rk.e_dot,
            e_dot_fd
        );
        assert!((-rk.jc * qd - e_dot_fd).norm() < 1e-7, "e_dot = -J_c q_dot");
        let e_ddot = -rk.jc * qdd - rk.jc_dot_qd;
        assert!(
            (e_ddot - e_ddot_fd).norm() < 1e-4 * (1.0 + e_ddot_fd.norm()),
            "e_ddot {:?} vs {:?}",
            e_ddot,
            e_ddot_fd
        );
        let d_dot_fd = (d_at(t + h) - d_at(t - h)) / (2.0 * h);
        let d_ddot_fd = (d_at(t + h) - d_at(t) * 2.0 + d_at(t - h)) / (h * h);
        assert!((rk.depth_rate - d_dot_fd).abs() < 1e-7);
        let jt_row = rk.jt.fixed_rows::<1>(3);
        let d_ddot = (jt_row * qdd)[0] + rk.jt_dot_qd[3];
        assert!(
            (d_ddot - d_ddot_fd).abs() < 1e-4 * (1.0 + d_ddot_fd.abs()),
            "d_ddot {d_ddot} vs {d_ddot_fd}"
        );
    }
}

#[test]
fn rcm_error_rate_and_drift_match_finite_differences() {
    check_rcm(&common::ra605(), common::ra605_pose(), 3);
    check_rcm(&common::arm7(), common::arm7_pose(), 5);
}

#[test]
fn the_naive_drift_term_without_coriolis_is_measurably_wrong() {
    // The brief warns that X^T a_b0 alone misses 2 w x v_b: show the difference is real, so the
    // check above would catch an implementation that dropped it.
    let chain = common::ra605();
    let tool = common::tool();
    let q = common::ra605_pose();
    let qd = SVector::<f64, 6>::from([0.3, -0.4, 0.5, 0.6, -0.7, 0.8]);
    let fk = forward(&chain, &q);
    let shaft = Shaft::new(&fk, &tool);
    let trocar = shaft.tip - shaft.z * 0.08;
    let rk = rcm_kinematics(&fk, &tool, &trocar, &qd);
    let motion = fk.motion(&qd);
    let a0 = motion.acceleration(&trocar);
    let naive = nalgebra::Vector2::new(shaft.x.dot(&a0), shaft.y.dot(&a0));
    assert!(
        (naive - rk.jc_dot_qd).norm() > 1e-3,
        "the Coriolis part is significant at this speed"
    );
}

#[test]
fn rcm_error_is_the_trocar_offset_from_the_axis() {
    let chain = common::ra605();
    let tool = common::tool();
    let fk = forward(&chain, &common::ra605_pose());
    let shaft = Shaft::new(&fk, &tool);
    // A trocar 3 mm off the axis along x and 4 mm along y, anywhere along the shaft: |e| = 5 mm.
    for along in [0.0, 0.1, 0.25] {
        let trocar = shaft.origin + shaft.z * along + shaft.x * 0.003 + shaft.y * 0.004;
        let e = shaft.rcm_error(&trocar);
        assert!((e.x - 0.003).abs() < 1e-12 && (e.y - 0.004).abs() < 1e-12);
        assert!((rcm_core::rcm::rcm_error_norm(&e) - 0.005).abs() < 1e-12);
        assert!((shaft.depth(&trocar) - (0.32 - along)).abs() < 1e-12);
    }
    assert!(shaft.pivot_angle(&nalgebra::Unit::new_normalize(shaft.z)) < 1e-7);
}
