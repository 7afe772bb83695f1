//! The port mobility `B M^-1 B^T` straight from the CRBA's lower triangle
//! (`FkDynamics::mobility`) gives the same bits as the Cholesky congruence on the full mass
//! matrix with the armature, and the mass matrices built from that triangle are symmetric.

mod common;

use nalgebra::SMatrix;
use rcm_core::dynamics::FkDynamics;
use rcm_core::kinematics::forward;
use rcm_core::linalg::spd_congruence_inverse;

#[test]
fn the_mobility_matches_the_congruence_on_the_full_mass_matrix_bit_for_bit() {
    let chain = common::ra605();
    let mut rng = common::Rng(7);
    for _ in 0..200 {
        let q = common::ra605_pose().map(|x| x + 0.3 * rng.unit());
        let fk = forward(&chain, &q);
        let links = FkDynamics::new(&chain, &fk);
        let b = SMatrix::<f64, 2, 6>::from_fn(|_, _| rng.unit());
        let full = links.mass_matrix_with_armature(&chain);
        assert_eq!(full, full.transpose());
        let expected = spd_congruence_inverse(&full, &b.transpose()).expect("positive definite");
        assert_eq!(links.mobility(&chain, &b), Some(expected));
        let bare = links.mass_matrix(&chain);
        for i in 0..6 {
            assert_eq!(full[(i, i)], bare[(i, i)] + chain.joints[i].armature);
        }
    }
}
