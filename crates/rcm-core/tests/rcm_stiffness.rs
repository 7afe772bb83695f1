//! The servo level's RCM hold in physical units: a static lateral force at the port deflects
//! the RCM by `|f| / K` (`K` = `ServoGains::rcm_stiffness`, N/m), whatever the pose, because the
//! law shapes the port's dynamics as `Lambda_c e_ddot + D e_dot + K e = -f` through the port's
//! own inertia `Lambda_c = (J_c M^-1 J_c^T)^-1`.
//!
//! On the exact model (rcm-core's rigid-body plant, `tests/common/plant.rs`) with the
//! external-wrench feed-forward OFF (it would cancel the force) and the disturbance observer
//! OFF (it would take the steady deflection away: that is its job, `tests/disturbance.rs`).

mod common;

use common::plant::Plant;
use nalgebra::{SVector, Unit};
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, Input, Params, ServoState};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::Wrench;

const DT: f64 = 0.001;

/// Three poses of the RA605 with the scope pointing down at different angles and reaches.
fn poses() -> [SVector<f64, 6>; 3] {
    [
        common::ra605_pose(),
        SVector::from([-0.3, 0.2, 0.7, -0.2, -0.9, 0.5]),
        SVector::from([0.4, 0.55, 0.25, 0.35, -1.35, -0.4]),
    ]
}

/// Settles the servo law for 1.5 s under a 2 N lateral force at the port (the shaft's body
/// point at the trocar) and returns the RCM error vector at the end and the force's lateral
/// part, both in the tool's x and y axes at the start.
fn deflection(
    params: &Params<6>,
    q0: SVector<f64, 6>,
    push: f64,
) -> (nalgebra::Vector2<f64>, nalgebra::Vector2<f64>) {
    let shaft0 = Shaft::new(&forward(&params.chain, &q0), &params.tool);
    let trocar = Trocar {
        point: shaft0.tip - shaft0.z * 0.08,
        axis: Unit::new_normalize(shaft0.z),
    };
    let p = params;
    let mut plant = Plant::new(p.chain, p.tool.payload, p.tool.sensor, q0, DT);
    let mut state = ServoState::start(p, &q0, trocar, Wrench::zero());
    // Diagonal in the shaft's cross-section: both principal directions of Lambda_c are loaded.
    let dir = (shaft0.x + shaft0.y * 0.5).normalize();
    let force = dir * push;
    let mut e = nalgebra::Vector2::zeros();
    for _ in 0..1500 {
        let shaft = Shaft::new(&forward(&p.chain, &plant.q), &p.tool);
        let at = shaft.origin + shaft.z * (trocar.point - shaft.origin).dot(&shaft.z);
        let input = Input {
            q: plant.q,
            qd: plant.qd,
            wrench: plant.reading(force, at, Wrench::zero()),
            dt: DT,
        };
        let out = laws::servo_step(p, &mut state, &input).unwrap();
        plant.step_torque(&out.tau, force, at);
        e = Shaft::new(&forward(&p.chain, &plant.q), &p.tool).rcm_error(&trocar.point);
    }
    let lateral = nalgebra::Vector2::new(force.dot(&shaft0.x), force.dot(&shaft0.y));
    (e, lateral)
}

#[test]
fn a_static_lateral_force_at_the_port_deflects_the_rcm_by_force_over_stiffness() {
    let mut params = Params::new(common::ra605(), common::tool(), common::admittance());
    params.servo.external_feedforward = 0.0;
    params.servo.disturbance_filter = 0.0;
    params.validate().unwrap();
    let k = params.servo.rcm_stiffness;
    assert_eq!(k, 800.0);
    // The derived gains at the brief's lightest port inertia, 0.27 kg: 2963 1/s^2 and 109 1/s.
    let (kp, kd) = params.servo.rcm_acceleration_gains(0.27);
    assert!((kp - 800.0 / 0.27).abs() < 1e-9 && (kd - 2.0 * kp.sqrt()).abs() < 1e-9);
    for q0 in poses() {
        let shaft = Shaft::new(&forward(&params.chain, &q0), &params.tool);
        let trocar = shaft.tip - shaft.z * 0.08;
        let lambda = laws::rcm_port_inertia(&params, &q0, &trocar).unwrap();
        let eig = lambda.symmetric_eigenvalues();
        let (kp_lo, kd_lo) = params.servo.rcm_acceleration_gains(eig.min());
        let (kp_hi, kd_hi) = params.servo.rcm_acceleration_gains(eig.max());
        let (e_vec, lateral) = deflection(&params, q0, 2.0);
        let e = e_vec.norm();
        println!(
            "pose {:?}: Lambda_c eigenvalues {:.3} / {:.3} kg, derived gains {:.0}-{:.0} 1/s^2, \
             {:.0}-{:.0} 1/s; |e| = {:.4} mm for 2/K = {:.4} mm",
            q0.as_slice(),
            eig.min(),
            eig.max(),
            kp_hi,
            kp_lo,
            kd_hi,
            kd_lo,
            e * 1e3,
            2.0 / k * 1e3
        );
        assert!(
            (e - 2.0 / k).abs() < 0.1 * 2.0 / k,
            "pose {q0:?}: deflection {e} m against {} m",
            2.0 / k
        );
        // And it gives way along the force: the shaft moves with it, so `e = X^T (p_r - p_s)`
        // is `-f_lateral / K`, the same in both principal directions of `Lambda_c` (a
        // stiffness in N/m, not an acceleration gain, is isotropic at the port).
        let expected = -lateral / k;
        assert!(
            (e_vec - expected).norm() < 0.1 * expected.norm(),
            "pose {q0:?}: e {e_vec:?} against {expected:?}"
        );
    }
}

#[test]
fn the_stiffness_scales_the_deflection() {
    // Half the stiffness, twice the deflection: the figure is the configured N/m, not a gain
    // in 1/s^2 divided by some pose's inertia.
    let mut params = Params::new(common::ra605(), common::tool(), common::admittance());
    params.servo.external_feedforward = 0.0;
    params.servo.disturbance_filter = 0.0;
    params.servo.rcm_stiffness = 500.0;
    let q0 = common::ra605_pose();
    let stiff = deflection(&params, q0, 2.0).0.norm();
    params.servo.rcm_stiffness = 250.0;
    let soft = deflection(&params, q0, 2.0).0.norm();
    assert!(
        (soft / stiff - 2.0).abs() < 0.1,
        "250 N/m: {soft} m, 500 N/m: {stiff} m"
    );
}

#[test]
fn rcm_gains_are_validated() {
    let base = Params::new(common::ra605(), common::tool(), common::admittance());
    for k in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let mut p = base;
        p.servo.rcm_stiffness = k;
        assert!(p.validate().is_err(), "rcm_stiffness {k}");
    }
    for z in [-0.1, f64::NAN] {
        let mut p = base;
        p.servo.rcm_damping_ratio = z;
        assert!(p.validate().is_err(), "rcm_damping_ratio {z}");
    }
}
