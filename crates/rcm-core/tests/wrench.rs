//! Hand-computed fixtures that pin the load cell's sign convention (ATI: the wrench the tool side
//! applies to the sensor, sensor frame, moments about the sensor origin), the daemon-side tare,
//! moments about the trocar and their split along the shaft.
//!
//! The scope: 0.35 kg with its centre of mass 0.06 m along the sensor's z axis; gravity
//! 9.81 m/s^2 down the world z axis, so its weight is 0.35 * 9.81 = 3.4335 N.

use core::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};
use rcm_core::Inertia;
use rcm_core::wrench::{
    Wrench, external_wrench, external_wrench_inertial, payload_inertial_wrench, payload_wrench,
    rcm_decompose, tare, to_world_about,
};

const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

fn scope() -> Inertia {
    Inertia {
        mass: 0.35,
        com: Vector3::new(0.0, 0.0, 0.06),
        inertia: Matrix3::zeros(),
    }
}

/// Sensor z pointing down: a half turn about world x (sensor y is world -y, sensor z world -z).
fn z_down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
}

/// Sensor z horizontal: a quarter turn about world x (sensor y is world +z, sensor z world -y).
fn z_horizontal() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2)
}

/// Sensor z tilted 30 degrees from straight down: 210 degrees about world x.
/// Sensor y is world (0, cos 210, sin 210) = (0, -0.8660, -0.5),
/// sensor z is world (0, -sin 210, cos 210) = (0, 0.5, -0.8660).
fn tilted_30() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI + FRAC_PI_6)
}

fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
    (a - b).norm() < tol
}

#[test]
fn hanging_scope_sensor_z_down() {
    // Gravity in sensor coordinates is +9.81 along sensor z (straight down the shaft), so the
    // scope pulls the sensor with F = (0, 0, 3.4335) N; the weight acts on the z axis through
    // the origin, so T = c x F = 0.
    let w = payload_wrench(&scope(), &z_down(), &G);
    assert!(close(&w.force, &Vector3::new(0.0, 0.0, 3.4335), 1e-12));
    assert!(close(&w.torque, &Vector3::zeros(), 1e-12));
}

#[test]
fn hanging_scope_sensor_z_horizontal() {
    // Gravity in sensor coordinates: x 0, y (sensor y = world +z) -9.81, z 0.
    // F = (0, -3.4335, 0) N. T = (0, 0, 0.06) x (0, -3.4335, 0)
    //   = (0.06 * 3.4335, 0, 0) = (0.20601, 0, 0) N m. In the world the scope sticks out along
    // -y and its weight turns it about +x, which is also the sensor x axis: the same sign.
    let w = payload_wrench(&scope(), &z_horizontal(), &G);
    assert!(close(&w.force, &Vector3::new(0.0, -3.4335, 0.0), 1e-12));
    assert!(close(&w.torque, &Vector3::new(0.20601, 0.0, 0.0), 1e-12));
}

#[test]
fn hanging_scope_tilted_30_degrees() {
    // Gravity in sensor coordinates: y = (-0.5)(-9.81) = 4.905, z = (-0.8660254)(-9.81) = 8.495709.
    // F = 0.35 * (0, 4.905, 8.495709) = (0, 1.71675, 2.973498) N.
    // T = (0, 0, 0.06) x F = (-0.06 * 1.71675, 0, 0) = (-0.103005, 0, 0) N m.
    let w = payload_wrench(&scope(), &tilted_30(), &G);
    assert!(close(&w.force, &Vector3::new(0.0, 1.71675, 2.973498), 1e-6));
    assert!(close(&w.torque, &Vector3::new(-0.103005, 0.0, 0.0), 1e-9));
    // The weight's magnitude does not depend on the pose.
    assert!((w.force.norm() - 3.4335).abs() < 1e-12);
}

#[test]
fn hand_force_at_a_known_point() {
    // At the z-down pose a hand pushes the shaft 0.25 m past the sensor with 2 N along sensor x.
    // It adds F_h = (2, 0, 0) N and p x F_h = (0, 0, 0.25) x (2, 0, 0) = (0, 0.5, 0) N m.
    let bias = Wrench::from_array([0.3, -0.2, 0.1, 0.01, 0.02, -0.005]);
    let hand = Wrench::from_array([2.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
    let measured = payload_wrench(&scope(), &z_down(), &G) + bias + hand;
    // The reading is weight + bias + hand: (2.3, -0.2, 3.5335) N, (0.01, 0.52, -0.005) N m.
    assert!(close(
        &measured.force,
        &Vector3::new(2.3, -0.2, 3.5335),
        1e-12
    ));
    assert!(close(
        &measured.torque,
        &Vector3::new(0.01, 0.52, -0.005),
        1e-12
    ));
    let ext = external_wrench(&measured, &bias, &scope(), &z_down(), &G);
    assert!(close(&ext.force, &hand.force, 1e-12));
    assert!(close(&ext.torque, &hand.torque, 1e-12));
}

#[test]
fn tare_then_external_wrench_is_zero_at_another_pose() {
    // A hardware offset of the cell (unknown to the software).
    let offset = Wrench::from_array([0.3, -0.2, 0.1, 0.01, 0.02, -0.005]);
    let reading = |r: &UnitQuaternion<f64>| payload_wrench(&scope(), r, &G) + offset;
    // Daemon-side tare at the z-down pose, then the holder moves to two other poses.
    let bias = tare(&reading(&z_down()), &scope(), &z_down(), &G);
    assert!(close(&bias.force, &offset.force, 1e-12));
    for pose in [z_horizontal(), tilted_30()] {
        let ext = external_wrench(&reading(&pose), &bias, &scope(), &pose, &G);
        assert!(
            ext.force.norm() < 1e-12 && ext.torque.norm() < 1e-12,
            "{ext:?}"
        );
    }
}

#[test]
fn hardware_bias_with_gravity_compensation_leaves_a_phantom_force() {
    let offset = Wrench::from_array([0.3, -0.2, 0.1, 0.01, 0.02, -0.005]);
    let raw = |r: &UnitQuaternion<f64>| payload_wrench(&scope(), r, &G) + offset;
    // The sensor's own bias command at the z-down pose subtracts the whole reading there.
    let hw_zero = raw(&z_down());
    let reading = |r: &UnitQuaternion<f64>| raw(r) - hw_zero;
    // With that reading, gravity compensation subtracts the weight a second time. At the tare
    // pose itself the result is minus the weight: (0, 0, -3.4335) N in the sensor frame.
    let none = Wrench::zero();
    let ext = external_wrench(&reading(&z_down()), &none, &scope(), &z_down(), &G);
    assert!(close(&ext.force, &Vector3::new(0.0, 0.0, -3.4335), 1e-12));
    // At the tilted pose it is the same sensor-frame vector, which now points elsewhere in the
    // world: world = -3.4335 * (sensor z in world) = -3.4335 * (0, 0.5, -0.8660)
    //             = (0, -1.71675, 2.973498) N, against (0, 0, 3.4335) N at the tare pose.
    let ext = external_wrench(&reading(&tilted_30()), &none, &scope(), &tilted_30(), &G);
    let world = tilted_30() * ext.force;
    assert!(close(&world, &Vector3::new(0.0, -1.71675, 2.973498), 1e-6));
    // Without gravity compensation the hardware bias leaves the change of the weight instead:
    // (0, 1.71675, 2.973498 - 3.4335) = (0, 1.71675, -0.460002) N at the tilted pose.
    let uncompensated = reading(&tilted_30());
    assert!(close(
        &uncompensated.force,
        &Vector3::new(0.0, 1.71675, -0.460002),
        1e-6
    ));
}

#[test]
fn moved_matches_r_cross_f_by_hand() {
    // 10 N straight down applied at p = (0.1, 0, 0): about the origin T = p x F = (0, 1, 0) N m.
    let w = Wrench::new(Vector3::new(0.0, 0.0, -10.0), Vector3::new(0.0, 1.0, 0.0));
    let origin = Vector3::zeros();
    // About the point of application the moment vanishes.
    let at_p = w.moved(&origin, &Vector3::new(0.1, 0.0, 0.0));
    assert!(at_p.torque.norm() < 1e-14);
    // About (0, 0.2, 0): (p - to) x F = (0.1, -0.2, 0) x (0, 0, -10) = (2, 1, 0) N m.
    let about = w.moved(&origin, &Vector3::new(0.0, 0.2, 0.0));
    assert!(close(&about.torque, &Vector3::new(2.0, 1.0, 0.0), 1e-14));
    assert_eq!(about.force, w.force);
}

#[test]
fn rotated_and_array_round_trip() {
    let w = Wrench::from_array([1.0, 0.0, 0.0, 0.0, 0.0, 2.0]);
    assert_eq!(w.to_array(), [1.0, 0.0, 0.0, 0.0, 0.0, 2.0]);
    // A quarter turn about z takes x to y and leaves z alone.
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
    let w2 = w.rotated(&r);
    assert!(close(&w2.force, &Vector3::new(0.0, 1.0, 0.0), 1e-14));
    assert!(close(&w2.torque, &Vector3::new(0.0, 0.0, 2.0), 1e-14));
    assert!(w.is_finite());
    assert!(!Wrench::from_array([0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]).is_finite());
    assert_eq!((w - w).to_array(), [0.0; 6]);
}

#[test]
fn hand_force_about_the_trocar() {
    // Sensor at (0.4, 0, 0.5) m with z down; trocar 0.3 m further down the shaft at (0.4, 0, 0.2).
    let pose = Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.5), z_down());
    let trocar = Vector3::new(0.4, 0.0, 0.2);
    // The hand of the previous fixture: 2 N along sensor x at 0.25 m past the sensor, i.e. at
    // world (0.4, 0, 0.25), 0.05 m above the trocar. In world axes F = (2, 0, 0) N, and about the
    // trocar T = (0, 0, 0.05) x (2, 0, 0) = (0, 0.1, 0) N m.
    let hand = Wrench::from_array([2.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
    let w = to_world_about(&hand, &pose, &trocar);
    assert!(close(&w.force, &Vector3::new(2.0, 0.0, 0.0), 1e-12));
    assert!(close(&w.torque, &Vector3::new(0.0, 0.1, 0.0), 1e-12));
    // The shaft points along sensor z, world (0, 0, -1): all of it is pivot and lateral.
    let shaft = Unit::new_normalize(pose.rotation * Vector3::z());
    let s = rcm_decompose(&w, &shaft);
    assert!(close(&s.pivot_moment, &Vector3::new(0.0, 0.1, 0.0), 1e-12));
    assert!(s.roll_moment.abs() < 1e-12 && s.axial_force.abs() < 1e-12);
    assert!(close(&s.lateral_force, &Vector3::new(2.0, 0.0, 0.0), 1e-12));
}

#[test]
fn a_trocar_force_has_no_pivot_moment() {
    // The port pushes the shaft sideways with (0, 3, 0) N (sensor frame) at the trocar, 0.3 m
    // along sensor z. The sensor reads a moment (0, 0, 0.3) x (0, 3, 0) = (-0.9, 0, 0) N m, but
    // about the trocar that force has no moment: it must not pivot the scope.
    let pose = Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.5), tilted_30());
    let trocar = pose * nalgebra::Point3::new(0.0, 0.0, 0.3);
    let port = Wrench::from_array([0.0, 3.0, 0.0, -0.9, 0.0, 0.0]);
    let w = to_world_about(&port, &pose, &trocar.coords);
    let s = rcm_decompose(&w, &Unit::new_normalize(pose.rotation * Vector3::z()));
    assert!(s.pivot_moment.norm() < 1e-12 && s.roll_moment.abs() < 1e-12);
    assert!((s.lateral_force.norm() - 3.0).abs() < 1e-12);
}

#[test]
fn rcm_decompose_splits_along_the_shaft() {
    // Shaft straight down (0, 0, -1). F = (1, 0, -3) N: 3 N into the patient, 1 N sideways.
    // T = (0.2, 0.1, 0.05) N m: roll about the shaft = T . (0, 0, -1) = -0.05 N m.
    let w = Wrench::from_array([1.0, 0.0, -3.0, 0.2, 0.1, 0.05]);
    let s = rcm_decompose(&w, &Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)));
    assert!((s.axial_force - 3.0).abs() < 1e-14);
    assert!(close(&s.lateral_force, &Vector3::new(1.0, 0.0, 0.0), 1e-14));
    assert!((s.roll_moment + 0.05).abs() < 1e-14);
    assert!(close(&s.pivot_moment, &Vector3::new(0.2, 0.1, 0.0), 1e-14));
    // A shaft along (0, 0.6, -0.8): axial = F . z = 2.4 N, lateral = F - 2.4 z = (1, -1.44, -1.08).
    let s = rcm_decompose(&w, &Unit::new_normalize(Vector3::new(0.0, 0.6, -0.8)));
    assert!((s.axial_force - 2.4).abs() < 1e-14);
    assert!(close(
        &s.lateral_force,
        &Vector3::new(1.0, -1.44, -1.08),
        1e-14
    ));
    // roll = 0.1 * 0.6 - 0.05 * 0.8 = 0.02 N m; pivot = T - 0.02 z = (0.2, 0.088, 0.066).
    assert!((s.roll_moment - 0.02).abs() < 1e-14);
    assert!(close(
        &s.pivot_moment,
        &Vector3::new(0.2, 0.088, 0.066),
        1e-14
    ));
}

#[test]
fn inertial_payload_wrench() {
    let still = Vector3::zeros();
    // At rest it is the weight.
    let w = payload_inertial_wrench(&scope(), &tilted_30(), &G, &still, &still, &still);
    let w0 = payload_wrench(&scope(), &tilted_30(), &G);
    assert!(close(&w.force, &w0.force, 1e-15) && close(&w.torque, &w0.torque, 1e-14));
    // In free fall (the sensor accelerating with gravity) the reading vanishes.
    let w = payload_inertial_wrench(&scope(), &tilted_30(), &G, &G, &still, &still);
    assert!(w.force.norm() < 1e-15 && w.torque.norm() < 1e-14);
    // Spinning at 2 rad/s about sensor z, no gravity, mass 0.06 m off the axis along x: the
    // mass pulls the sensor outward with m w^2 r = 0.35 * 4 * 0.06 = 0.084 N along +x.
    let off_axis = Inertia {
        mass: 0.35,
        com: Vector3::new(0.06, 0.0, 0.0),
        inertia: Matrix3::zeros(),
    };
    let id = UnitQuaternion::identity();
    let w = payload_inertial_wrench(
        &off_axis,
        &id,
        &still,
        &still,
        &Vector3::new(0.0, 0.0, 2.0),
        &still,
    );
    assert!(close(&w.force, &Vector3::new(0.084, 0.0, 0.0), 1e-14));
    assert!(w.torque.norm() < 1e-14);
    // Spun up at 10 rad/s^2 from rest: the sensor drives the mass along +y with
    // m alpha r = 0.35 * 10 * 0.06 = 0.21 N, so the mass pushes back along -y, and about the
    // axis it resists with c x F = (0.06, 0, 0) x (0, -0.21, 0) = (0, 0, -0.0126) N m.
    let w = payload_inertial_wrench(
        &off_axis,
        &id,
        &still,
        &still,
        &still,
        &Vector3::new(0.0, 0.0, 10.0),
    );
    assert!(close(&w.force, &Vector3::new(0.0, -0.21, 0.0), 1e-14));
    assert!(close(&w.torque, &Vector3::new(0.0, 0.0, -0.0126), 1e-14));
}

/// Sensor pose along a smooth test trajectory: rotation (sensor to world) and origin (world, m).
fn trajectory(t: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7 * t + 0.4 * t * t)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.5 + 0.9 * (1.3 * t).sin())
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3 * t);
    let p = Vector3::new(0.4 + 0.05 * (2.0 * t).sin(), 0.1 * t * t, 0.5 - 0.03 * t);
    (r, p)
}

/// Angular velocity in the world (rad/s) by a central difference of the rotation.
fn omega_fd(t: f64, h: f64) -> Vector3<f64> {
    let (r1, _) = trajectory(t + h);
    let (r0, _) = trajectory(t - h);
    (r1 * r0.inverse()).scaled_axis() / (2.0 * h)
}

#[test]
fn inertial_payload_wrench_matches_finite_differences_of_momentum() {
    // A payload with a full inertia tensor (kg m^2, about its centre of mass, sensor axes).
    let payload = Inertia {
        mass: 0.42,
        com: Vector3::new(0.01, -0.02, 0.07),
        inertia: Matrix3::new(4e-4, 5e-5, -2e-5, 5e-5, 3e-4, 1e-5, -2e-5, 1e-5, 1.5e-4),
    };
    let h = 1e-4;
    for t in [0.0, 0.37, 1.1] {
        let (r, p) = trajectory(t);
        // Centre of mass in the world and its acceleration by a second central difference.
        let com_world = |s: f64| {
            let (r, p) = trajectory(s);
            p + r * payload.com
        };
        let a_c = (com_world(t + h) - 2.0 * com_world(t) + com_world(t - h)) / (h * h);
        let accel = (trajectory(t + h).1 - 2.0 * p + trajectory(t - h).1) / (h * h);
        let omega = omega_fd(t, h);
        let alpha = (omega_fd(t + h, h) - omega_fd(t - h, h)) / (2.0 * h);
        // Angular momentum about the centre of mass, world: H = R I R^T w; its rate by a
        // central difference.
        let momentum = |s: f64| {
            let (r, _) = trajectory(s);
            let m = r.to_rotation_matrix();
            m.matrix() * payload.inertia * m.matrix().transpose() * omega_fd(s, h)
        };
        let h_dot = (momentum(t + h) - momentum(t - h)) / (2.0 * h);
        // Newton-Euler for the payload alone: the sensor pushes it with m (a_c - g) and turns it
        // with H_dot about the centre of mass; the sensor reads the opposite, about its origin.
        let force = (G - a_c) * payload.mass;
        let torque = (com_world(t) - p).cross(&force) - h_dot;
        let w = payload_inertial_wrench(&payload, &r, &G, &accel, &omega, &alpha).rotated(&r);
        assert!(
            (w.force - force).norm() < 1e-5,
            "t {t}: {:?} vs {force:?}",
            w.force
        );
        assert!(
            (w.torque - torque).norm() < 1e-6,
            "t {t}: {:?} vs {torque:?}",
            w.torque
        );
    }
}

#[test]
fn external_wrench_inertial_removes_the_payload_dynamics() {
    // The off-axis 0.35 kg of the spin fixture, spinning at 2 rad/s about sensor z with the
    // sensor z down (world -z): the payload alone pulls the sensor outward with 0.084 N.
    let off_axis = Inertia {
        mass: 0.35,
        com: Vector3::new(0.06, 0.0, 0.0),
        inertia: Matrix3::zeros(),
    };
    let r = z_down();
    let omega_world = r * Vector3::new(0.0, 0.0, 2.0);
    let still = Vector3::zeros();
    let bias = Wrench::from_array([0.3, -0.2, 0.1, 0.01, 0.02, -0.005]);
    let hand = Wrench::from_array([2.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
    let dynamic = payload_inertial_wrench(&off_axis, &r, &G, &still, &omega_world, &still);
    let measured = dynamic + bias + hand;
    let ext = external_wrench_inertial(
        &measured,
        &bias,
        &off_axis,
        &r,
        &G,
        &still,
        &omega_world,
        &still,
    );
    assert!(close(&ext.force, &hand.force, 1e-14) && close(&ext.torque, &hand.torque, 1e-14));
    // The static compensation leaves the centripetal pull as a phantom 0.084 N along sensor x.
    let ext = external_wrench(&measured, &bias, &off_axis, &r, &G);
    assert!(close(
        &(ext.force - hand.force),
        &Vector3::new(0.084, 0.0, 0.0),
        1e-14
    ));
}
