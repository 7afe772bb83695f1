//! Tool load identification: recovers a known payload and sensor bias from readings synthesised
//! by hand from the wrench convention (not through `payload_wrench`), with and without noise,
//! and refuses orientation sets that cannot separate the parameters.

use core::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use nalgebra::{UnitQuaternion, Vector3};
use rcm_core::CoreError;
use rcm_core::identify::identify_tool_load;
use rcm_core::wrench::{Wrench, external_wrench};

const G: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// The truth: 0.42 kg (scope, camera and bracket) with its centre of mass slightly off the
/// shaft, and a sensor offset.
const MASS: f64 = 0.42;
const COM: Vector3<f64> = Vector3::new(0.004, -0.003, 0.055);
const FORCE_BIAS: Vector3<f64> = Vector3::new(0.8, -0.4, 1.2);
const TORQUE_BIAS: Vector3<f64> = Vector3::new(0.02, -0.015, 0.01);

/// The still reading at rotation `r` (sensor to world): the weight in sensor coordinates is
/// R^T m g; its moment about the sensor origin is c x (R^T m g); plus the offsets.
fn reading(r: &UnitQuaternion<f64>) -> Wrench {
    let weight = r.to_rotation_matrix().matrix().transpose() * (G * MASS);
    Wrench::new(weight + FORCE_BIAS, COM.cross(&weight) + TORQUE_BIAS)
}

/// Eight orientations: sensor z down, up, and along the four horizontal directions, and two
/// 45 degree tilts.
fn orientations() -> [UnitQuaternion<f64>; 8] {
    let x = Vector3::x_axis();
    let y = Vector3::y_axis();
    [
        UnitQuaternion::from_axis_angle(&x, PI),
        UnitQuaternion::identity(),
        UnitQuaternion::from_axis_angle(&x, FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&x, -FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&y, FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&y, -FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&x, PI - FRAC_PI_4),
        UnitQuaternion::from_axis_angle(&y, PI + FRAC_PI_4),
    ]
}

/// A repeatable, roughly standard-normal noise source (sum of twelve uniforms minus six).
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
    }
    fn vector(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

#[test]
fn recovers_the_exact_load() {
    let samples = orientations().map(|r| (r, reading(&r)));
    let load = identify_tool_load(&samples, &G).unwrap();
    assert!((load.mass - MASS).abs() < 1e-12, "mass {}", load.mass);
    assert!((load.com - COM).norm() < 1e-12, "com {:?}", load.com);
    assert!((load.force_bias - FORCE_BIAS).norm() < 1e-12);
    assert!((load.torque_bias - TORQUE_BIAS).norm() < 1e-12);
    assert!(load.force_rms < 1e-12 && load.torque_rms < 1e-12);
}

#[test]
fn three_orientations_suffice_without_noise() {
    let o = orientations();
    let samples = [o[0], o[2], o[4]].map(|r| (r, reading(&r)));
    let load = identify_tool_load(&samples, &G).unwrap();
    assert!((load.mass - MASS).abs() < 1e-12);
    assert!((load.com - COM).norm() < 1e-12);
}

#[test]
fn recovers_the_load_through_noise() {
    // 0.05 N and 0.002 N m per axis (a few counts of a Mini45-class cell), 24 samples: three at
    // each orientation. Standard errors are about 0.05 / (9.81 * sqrt(24 / 2)) = 1.5 g for the
    // mass, 0.05 / sqrt(24 / 2) = 14 mN for the force bias and
    // 0.002 / (0.42 * 9.81 * sqrt(24 / 3)) = 0.17 mm for the centre of mass; the tolerances
    // below are five standard errors or more.
    let mut noise = Noise(0x5eed);
    let mut samples = [(UnitQuaternion::identity(), Wrench::zero()); 24];
    for (k, s) in samples.iter_mut().enumerate() {
        let r = orientations()[k % 8];
        let w = reading(&r);
        *s = (
            r,
            Wrench::new(w.force + noise.vector(0.05), w.torque + noise.vector(0.002)),
        );
    }
    let load = identify_tool_load(&samples, &G).unwrap();
    eprintln!(
        "noisy fit: mass error {:.2e} kg, com error {:.2e} m, force bias error {:.2e} N, \
         torque bias error {:.2e} N m, rms {:.4} N, {:.5} N m",
        load.mass - MASS,
        (load.com - COM).norm(),
        (load.force_bias - FORCE_BIAS).norm(),
        (load.torque_bias - TORQUE_BIAS).norm(),
        load.force_rms,
        load.torque_rms
    );
    assert!((load.mass - MASS).abs() < 0.01, "mass {}", load.mass);
    assert!((load.com - COM).norm() < 1e-3, "com {:?}", load.com);
    assert!((load.force_bias - FORCE_BIAS).norm() < 0.08);
    assert!((load.torque_bias - TORQUE_BIAS).norm() < 0.004);
    // The residual RMS of a three-component vector is about sqrt(3 (K - p) / K) sigma:
    // 0.05 * sqrt(3 * 20 / 24) = 0.079 N and 0.002 * sqrt(3 * 18 / 24) = 0.003 N m.
    assert!((0.05..0.11).contains(&load.force_rms), "{}", load.force_rms);
    assert!(
        (0.002..0.0045).contains(&load.torque_rms),
        "{}",
        load.torque_rms
    );
}

#[test]
fn identified_load_compensates_a_new_pose() {
    let samples = orientations().map(|r| (r, reading(&r)));
    let load = identify_tool_load(&samples, &G).unwrap();
    // A pose none of the samples used: 1 rad about (1, 2, 3).
    let r = UnitQuaternion::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(1.0, 2.0, 3.0)),
        1.0,
    );
    let ext = external_wrench(&reading(&r), &load.bias(), &load.payload(), &r, &G);
    assert!(
        ext.force.norm() < 1e-12 && ext.torque.norm() < 1e-12,
        "{ext:?}"
    );
}

#[test]
fn refuses_a_single_orientation() {
    let r = orientations()[0];
    let samples = [(r, reading(&r)); 10];
    assert_eq!(identify_tool_load(&samples, &G), Err(CoreError::Singular));
}

#[test]
fn refuses_gravity_directions_on_one_line() {
    // Sensor z down and up: the force part is determined, but the moment bias and the centre
    // of mass along the shaft cannot be separated.
    let o = orientations();
    let samples = [o[0], o[1], o[0], o[1]].map(|r| (r, reading(&r)));
    assert_eq!(identify_tool_load(&samples, &G), Err(CoreError::Singular));
}

#[test]
fn refuses_bad_input() {
    assert_eq!(identify_tool_load(&[], &G), Err(CoreError::Singular));
    let mut samples = orientations().map(|r| (r, reading(&r)));
    assert!(matches!(
        identify_tool_load(&samples, &Vector3::zeros()),
        Err(CoreError::InvalidParameter(_))
    ));
    assert!(matches!(
        identify_tool_load(&samples, &Vector3::new(0.0, f64::NAN, -9.81)),
        Err(CoreError::NonFinite(_))
    ));
    samples[3].1.torque.y = f64::INFINITY;
    assert!(matches!(
        identify_tool_load(&samples, &G),
        Err(CoreError::NonFinite(_))
    ));
    // Gravity given with the wrong sign makes the mass negative: refused, not returned.
    let samples = orientations().map(|r| (r, reading(&r)));
    assert!(matches!(
        identify_tool_load(&samples, &-G),
        Err(CoreError::InvalidParameter(_))
    ));
}

proptest::proptest! {
    #[test]
    fn recovers_random_loads_from_random_orientations(
        axes in proptest::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, 0.0f64..core::f64::consts::TAU), 8),
        mass in 0.05f64..3.0,
        com in (-0.1f64..0.1, -0.1f64..0.1, -0.2f64..0.2),
        bf in (-5.0f64..5.0, -5.0f64..5.0, -5.0f64..5.0),
        bt in (-0.2f64..0.2, -0.2f64..0.2, -0.2f64..0.2),
    ) {
        let com = Vector3::new(com.0, com.1, com.2);
        let bf = Vector3::new(bf.0, bf.1, bf.2);
        let bt = Vector3::new(bt.0, bt.1, bt.2);
        let mut samples = [(UnitQuaternion::identity(), Wrench::zero()); 8];
        for (s, &(x, y, z, angle)) in samples.iter_mut().zip(axes.iter()) {
            let axis = Vector3::new(x, y, z);
            proptest::prop_assume!(axis.norm() > 1e-3);
            let r = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle);
            let weight = r.to_rotation_matrix().matrix().transpose() * (G * mass);
            *s = (r, Wrench::new(weight + bf, com.cross(&weight) + bt));
        }
        match identify_tool_load(&samples, &G) {
            Ok(load) => {
                proptest::prop_assert!((load.mass - mass).abs() < 1e-9 * mass.max(1.0));
                proptest::prop_assert!((load.com - com).norm() < 1e-9);
                proptest::prop_assert!((load.force_bias - bf).norm() < 1e-9);
                proptest::prop_assert!((load.torque_bias - bt).norm() < 1e-9);
            }
            // A refusal is only acceptable for orientations that barely differ.
            Err(e) => {
                proptest::prop_assert_eq!(e, CoreError::Singular);
                let u0 = samples[0].0.inverse_transform_vector(&Vector3::z());
                let spread = samples
                    .iter()
                    .map(|(r, _)| (r.inverse_transform_vector(&Vector3::z()) - u0).norm())
                    .fold(0.0f64, f64::max);
                proptest::prop_assert!(spread < 0.5, "refused a spread of {}", spread);
            }
        }
    }
}

#[test]
fn overflowing_readings_are_refused_not_returned() {
    let samples = orientations().map(|r| (r, Wrench::from_array([1e200; 6])));
    assert!(identify_tool_load(&samples, &G).is_err());
}
