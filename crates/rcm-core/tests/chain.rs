//! Inertia algebra: combining two bodies and taking one away again.

use nalgebra::{Matrix3, Vector3};
use rcm_core::Inertia;

#[test]
fn without_undoes_combined() {
    let a = Inertia {
        mass: 0.2,
        com: Vector3::new(0.0, -0.008, 0.0),
        inertia: Matrix3::from_diagonal(&Vector3::new(5e-5, 9e-5, 5e-5)),
    };
    let b = Inertia {
        mass: 0.5,
        com: Vector3::new(0.058, 0.07, 0.01),
        inertia: Matrix3::new(3e-3, 1e-4, 0.0, 1e-4, 2e-3, -2e-4, 0.0, -2e-4, 1e-3),
    };
    let both = a.combined(&b);
    // Hand check of the combined centre of mass.
    assert!((both.com - (a.com * 0.2 + b.com * 0.5) / 0.7).norm() < 1e-15);
    let back = both.without(&b);
    assert!((back.mass - a.mass).abs() < 1e-15);
    assert!((back.com - a.com).norm() < 1e-14);
    assert!(
        (back.inertia - a.inertia).norm() < 1e-15,
        "{}",
        back.inertia - a.inertia
    );
}
