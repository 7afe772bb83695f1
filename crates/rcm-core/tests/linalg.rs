//! The rank-truncated SVD, pseudoinverse and null-space projector: `J N = 0`, `N N = N`, the
//! Moore-Penrose conditions, and singular values against nalgebra's own SVD.

mod common;

use common::Rng;
use nalgebra::SMatrix;
use proptest::prelude::*;
use rcm_core::linalg::{PinvConfig, pinv, svd};

fn random<const M: usize, const N: usize>(rng: &mut Rng) -> SMatrix<f64, M, N> {
    SMatrix::<f64, M, N>::from_fn(|_, _| rng.unit())
}

fn check<const M: usize, const N: usize>(j: &SMatrix<f64, M, N>, expect_rank: usize) {
    let p = pinv(j, &PinvConfig::default());
    assert_eq!(p.rank, expect_rank);
    let scale = j.norm().max(1.0);
    assert!(
        (j * p.null).norm() < 1e-12 * scale,
        "J N = 0: {}",
        (j * p.null).norm()
    );
    assert!((p.null * p.null - p.null).norm() < 1e-12, "N N = N");
    assert!((p.null - p.null.transpose()).norm() < 1e-13, "N symmetric");
    // Moore-Penrose: J J+ J = J and J+ J J+ = J+.
    assert!((j * p.pinv * j - j).norm() < 1e-10 * scale);
    assert!((p.pinv * j * p.pinv - p.pinv).norm() < 1e-9 * p.pinv.norm().max(1.0));
    // Singular values against nalgebra's independent implementation.
    // Padded with zeros to a concrete 7 x 7 matrix: the same nonzero singular values.
    let mut padded = SMatrix::<f64, 7, 7>::zeros();
    padded.fixed_view_mut::<M, N>(0, 0).copy_from(j);
    let mut reference: Vec<f64> = padded
        .svd(false, false)
        .singular_values
        .iter()
        .copied()
        .collect();
    reference.sort_by(|a, b| b.partial_cmp(a).unwrap());
    let s = svd(j).s;
    for k in 0..M {
        assert!(
            (s[k] - reference[k]).abs() < 1e-12 * scale,
            "s[{k}] {} vs {}",
            s[k],
            reference[k]
        );
    }
}

#[test]
fn projector_and_pseudoinverse_of_random_matrices() {
    let mut rng = Rng(42);
    for _ in 0..200 {
        check(&random::<2, 6>(&mut rng), 2);
        check(&random::<4, 6>(&mut rng), 4);
        check(&random::<6, 6>(&mut rng), 6);
        check(&random::<6, 7>(&mut rng), 6);
        check(&random::<2, 7>(&mut rng), 2);
    }
}

#[test]
fn rank_deficient_matrices_keep_their_null_space() {
    let mut rng = Rng(7);
    for _ in 0..100 {
        // Rank 3 out of 4 rows: the last row is a combination of the others.
        let mut j = random::<4, 6>(&mut rng);
        let combo = j.row(0) * 0.3 - j.row(1) * 1.7 + j.row(2) * 0.2;
        j.set_row(3, &combo);
        check(&j, 3);
        // Rank 1 of 2.
        let mut k = random::<2, 6>(&mut rng);
        let r = k.row(0) * -2.5;
        k.set_row(1, &r);
        check(&k, 1);
        let p = pinv(&k, &PinvConfig::default());
        assert!(
            p.condition > 1e12,
            "a lost rank shows as a huge condition number"
        );
    }
}

#[test]
fn damping_acts_only_in_the_range_space() {
    let mut rng = Rng(3);
    let j = random::<2, 6>(&mut rng);
    let undamped = pinv(&j, &PinvConfig::default());
    let damped = pinv(
        &j,
        &PinvConfig {
            rank_tolerance: 1e-10,
            damping: 0.5,
        },
    );
    assert_eq!(
        undamped.null, damped.null,
        "the projector is the same bits with or without damping"
    );
    assert!(
        (undamped.pinv - damped.pinv).norm() > 1e-3,
        "the range-space term is damped"
    );
    assert!((j * damped.null).norm() < 1e-12);
}

#[test]
fn zero_matrix_has_full_null_space() {
    let z = SMatrix::<f64, 2, 6>::zeros();
    let p = pinv(&z, &PinvConfig::default());
    assert_eq!(p.rank, 0);
    assert_eq!(p.null, SMatrix::<f64, 6, 6>::identity());
    assert_eq!(p.pinv, SMatrix::<f64, 6, 2>::zeros());
    assert!(p.condition.is_infinite());
}

proptest! {
    #[test]
    fn projector_holds_for_any_finite_matrix(vals in proptest::collection::vec(-1e3f64..1e3, 12)) {
        let j = SMatrix::<f64, 2, 6>::from_row_slice(&vals);
        let p = pinv(&j, &PinvConfig::default());
        let scale = j.norm().max(1.0);
        prop_assert!((j * p.null).norm() <= 1e-11 * scale);
        prop_assert!((p.null * p.null - p.null).norm() <= 1e-11);
        prop_assert!(p.pinv.iter().all(|x| x.is_finite()));
    }
}

#[test]
fn the_task_priority_projector_is_the_projector_of_both_tasks() {
    // N_c (I - (J_t N_c)+ (J_t N_c)) equals the null-space projector of [J_c; J_t]: the servo law
    // uses the product for a redundant arm's self-motion instead of a third decomposition.
    let mut rng = Rng(99);
    for _ in 0..100 {
        let jc = random::<2, 7>(&mut rng);
        let jt = random::<4, 7>(&mut rng);
        let nc = pinv(&jc, &PinvConfig::default()).null;
        let p = pinv(
            &(jt * nc),
            &PinvConfig {
                rank_tolerance: 1e-9,
                damping: 0.0,
            },
        );
        let mut stacked = SMatrix::<f64, 6, 7>::zeros();
        stacked.fixed_rows_mut::<2>(0).copy_from(&jc);
        stacked.fixed_rows_mut::<4>(2).copy_from(&jt);
        let both = pinv(&stacked, &PinvConfig::default()).null;
        assert!(
            (nc * p.null - both).norm() < 1e-10,
            "{}",
            (nc * p.null - both).norm()
        );
    }
}
