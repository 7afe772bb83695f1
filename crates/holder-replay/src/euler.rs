//! ZXZ Euler angles of the tool orientation: the paper's A, B, C (its figure 8), for plots and
//! CSV only.
//!
//! `R = Rz(A) Rx(B) Rz(C)` with B in [0, pi]. The angles are singular for a vertical shaft
//! (B = 0 or pi): there only A + C (or A - C) is defined, and this module reports C = 0 and puts
//! the whole turn in A. Never control on them.

use nalgebra::Rotation3;

/// The ZXZ angles `[A, B, C]` (rad) of `r`: `r = Rz(A) Rx(B) Rz(C)`, B in [0, pi], A and C in
/// (-pi, pi]. At the singularity (sin B = 0) C is 0.
pub fn zxz(r: &Rotation3<f64>) -> [f64; 3] {
    let m = r.matrix();
    let cos_b = m[(2, 2)].clamp(-1.0, 1.0);
    let sin_b = (m[(0, 2)] * m[(0, 2)] + m[(1, 2)] * m[(1, 2)]).sqrt();
    let b = sin_b.atan2(cos_b);
    if sin_b < 1e-12 {
        // Vertical shaft: R = Rz(A +- C); report the turn in A.
        let a = m[(1, 0)].atan2(m[(0, 0)]);
        return [a, b, 0.0];
    }
    let a = m[(0, 2)].atan2(-m[(1, 2)]);
    let c = m[(2, 0)].atan2(m[(2, 1)]);
    [a, b, c]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn compose(a: f64, b: f64, c: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), a)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), b)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), c)
    }

    #[test]
    fn angles_come_back_from_the_composed_rotation() {
        for &(a, b, c) in &[
            (0.3, 0.7, -1.2),
            (-2.9, 2.5, 3.0),
            (1.0, 0.01, 0.5),
            (0.0, 1.2, 0.0),
        ] {
            let got = zxz(&compose(a, b, c));
            assert!((got[0] - a).abs() < 1e-9, "A {a} -> {}", got[0]);
            assert!((got[1] - b).abs() < 1e-9, "B {b} -> {}", got[1]);
            assert!((got[2] - c).abs() < 1e-9, "C {c} -> {}", got[2]);
        }
    }

    #[test]
    fn vertical_shaft_puts_the_turn_in_a() {
        let got = zxz(&compose(0.4, 0.0, 0.3));
        assert!((got[0] - 0.7).abs() < 1e-12);
        assert_eq!(got[1], 0.0);
        assert_eq!(got[2], 0.0);
    }

    #[test]
    fn a_shaft_tilted_about_world_x_has_b_equal_to_the_tilt() {
        // The tool z axis tilted by 20 degrees from world z, in the y-z plane.
        let tilt = 20f64.to_radians();
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), tilt);
        let got = zxz(&r);
        assert!((got[1] - tilt).abs() < 1e-12);
        assert!(got[0].abs() < 1e-12 && got[2].abs() < 1e-12);
    }
}
