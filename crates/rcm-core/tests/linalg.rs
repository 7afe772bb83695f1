//! The rank-truncated SVD, pseudoinverse and null-space projector: `J N = 0`, `N N = N`, the
//! Moore-Penrose conditions, and singular values against nalgebra's own SVD.

mod common;

use common::Rng;
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;
use rcm_core::linalg::{GramSolver, PinvConfig, pinv, svd, sym_eigenvalues};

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
    let reference = padded.svd(false, false).singular_values;
    assert_descending_match(
        "singular value",
        svd(j).s.as_slice(),
        reference.as_slice(),
        scale,
    );
}

/// `got` (descending) against the first values of `reference` sorted descending, each within
/// `1e-12 * scale`.
fn assert_descending_match(what: &str, got: &[f64], reference: &[f64], scale: f64) {
    let mut reference = reference.to_vec();
    reference.sort_by(|a, b| b.partial_cmp(a).unwrap());
    for (k, (g, r)) in got.iter().zip(&reference).enumerate() {
        assert!((g - r).abs() < 1e-12 * scale, "{what} {k}: {g} against {r}");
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
fn the_task_priority_term_through_the_gram_matrix_equals_the_svd_form() {
    // The servo law inverts A = J_t N_c through A A^T = J_t J_t^T - (J_t V_c^T)(J_t V_c^T)^T and
    // damps a redundant arm's self-motion with N_c - A^T (A A^T)^-1 A, without forming N_c or A:
    // both against the SVD pseudoinverse and the projector of the stacked [J_c; J_t].
    let mut rng = Rng(99);
    for _ in 0..100 {
        let jc = random::<2, 7>(&mut rng);
        let jt = random::<4, 7>(&mut rng);
        let b = SVector::<f64, 4>::from_fn(|_, _| rng.unit());
        let v = SVector::<f64, 7>::from_fn(|_, _| rng.unit());
        let svd_c = svd(&jc);
        let rank = svd_c.rank(PinvConfig::default().rank_tolerance);
        assert_eq!(rank, 2);
        let nc = pinv(&jc, &PinvConfig::default()).null;
        let a = jt * nc;
        let p = pinv(
            &a,
            &PinvConfig {
                rank_tolerance: 1e-9,
                damping: 0.0,
            },
        );

        let mut gram = jt * jt.transpose();
        for k in 0..rank {
            let w = jt * svd_c.vt.row(k).transpose();
            gram -= w * w.transpose();
        }
        assert!((gram - a * a.transpose()).norm() < 1e-12);
        let solver = GramSolver::new(&gram);
        let xi = svd_c.project_null(rank, &(jt.transpose() * solver.solve(&b)));
        let reference = nc * (p.pinv * b);
        assert!(
            (xi - reference).norm() < 1e-9 * reference.norm().max(1.0),
            "{} against {}",
            xi,
            reference
        );
        assert!(
            (solver.condition - p.condition).abs() < 1e-8 * p.condition,
            "condition {} against {}",
            solver.condition,
            p.condition
        );

        let mut stacked = SMatrix::<f64, 6, 7>::zeros();
        stacked.fixed_rows_mut::<2>(0).copy_from(&jc);
        stacked.fixed_rows_mut::<4>(2).copy_from(&jt);
        let both = pinv(&stacked, &PinvConfig::default()).null;
        let nv = svd_c.project_null(rank, &v);
        let self_motion =
            nv - svd_c.project_null(rank, &(jt.transpose() * solver.solve(&(jt * nv))));
        assert!(
            (self_motion - both * v).norm() < 1e-9,
            "{}",
            (self_motion - both * v).norm()
        );
        // N_c applied without being formed.
        assert!((nv - nc * v).norm() < 1e-13);
    }
}

#[test]
fn eigenvalues_of_symmetric_matrices_match_nalgebra() {
    let mut rng = Rng(5);
    for _ in 0..200 {
        let b = random::<4, 6>(&mut rng);
        let g4 = b * b.transpose();
        let c = random::<6, 6>(&mut rng);
        let g6 = c + c.transpose();
        check_eigen(&g4, g4.symmetric_eigen().eigenvalues.as_slice());
        check_eigen(&g6, g6.symmetric_eigen().eigenvalues.as_slice());
    }
    // Already diagonal, with repeated values: returned sorted, untouched.
    let d = SMatrix::<f64, 4, 4>::from_diagonal(&SVector::<f64, 4>::new(1.0, 3.0, 3.0, -2.0));
    assert_eq!(
        sym_eigenvalues(&d),
        SVector::<f64, 4>::new(3.0, 3.0, 1.0, -2.0)
    );
}

/// Our eigenvalues of `g` against nalgebra's independent implementation's, `reference`.
fn check_eigen<const M: usize>(g: &SMatrix<f64, M, M>, reference: &[f64]) {
    let got = sym_eigenvalues(g);
    assert_eq!(got.len(), reference.len());
    assert_descending_match("eigenvalue", got.as_slice(), reference, g.norm().max(1.0));
}

#[test]
fn a_rank_deficient_gram_matrix_has_no_solution_and_an_infinite_condition() {
    let mut rng = Rng(11);
    for _ in 0..100 {
        let mut a = random::<4, 6>(&mut rng);
        let combo = a.row(0) * 0.3 - a.row(1) * 1.7 + a.row(2) * 0.2;
        a.set_row(3, &combo);
        let solver = GramSolver::new(&(a * a.transpose()));
        // Rounding leaves the lost direction at about eps of the largest: a condition of at
        // least 1e7, far beyond any guard; or no factor at all.
        assert!(solver.condition > 1e7, "condition {}", solver.condition);
        let x = solver.solve(&SVector::<f64, 4>::from_fn(|_, _| rng.unit()));
        assert!(x.iter().all(|v| v.is_finite()));
    }
    let zero = GramSolver::new(&SMatrix::<f64, 4, 4>::zeros());
    assert!(zero.condition.is_infinite());
    assert_eq!(
        zero.solve(&SVector::<f64, 4>::new(1.0, 2.0, 3.0, 4.0)),
        SVector::<f64, 4>::zeros()
    );
}
