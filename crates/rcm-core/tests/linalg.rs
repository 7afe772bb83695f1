//! The rank-truncated SVD, pseudoinverse and null-space projector: `J N = 0`, `N N = N`, the
//! Moore-Penrose conditions, and singular values against nalgebra's own SVD.

mod common;

use common::Rng;
use nalgebra::{Matrix4, SMatrix, SVector, Vector4};
use proptest::prelude::*;
use rcm_core::linalg::{
    GramSolver, PinvConfig, condition_damping, pinv, spd_congruence_inverse, spd_sqrt2, svd,
    sym_eigenvalues, sym_extreme_eigenvalues,
};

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

#[test]
fn the_damped_solver_caps_the_condition_and_bounds_its_gain_down_to_a_rank_loss() {
    // Wide 4 x 6 matrices with their smallest singular value swept from well conditioned to a
    // rank loss, damped from a condition of 25: below it the solution is `new`'s bit for bit;
    // above it the damped system is conditioned at most sqrt(25^2 + 1), the solution is damped
    // least squares `A^T (A A^T + lambda^2 I)^-1 b` (against nalgebra's SVD), and no entry of
    // `A^T x` exceeds `gain |b|`.
    let mut rng = Rng(23);
    let cap = 25.0;
    let mut worst_gain = 0.0f64;
    for k in 0..400 {
        let s_min = [1.0, 0.2, 0.05, 0.03, 1e-3, 1e-9, 0.0][k % 7];
        let u = random_orthogonal(&mut rng);
        let v = random::<6, 6>(&mut rng).qr().q();
        let sigma = SMatrix::<f64, 4, 6>::from_fn(|i, j| {
            if i == j {
                [1.0, 0.7, 0.4, s_min][i]
            } else {
                0.0
            }
        });
        let a = u * sigma * v.transpose();
        let g = a * a.transpose();
        let b = SVector::<f64, 4>::from_fn(|_, _| rng.unit());
        let damped = GramSolver::damped(&g, cap);
        let plain = GramSolver::new(&g);
        let l = sym_eigenvalues(&g);
        let lambda2 = condition_damping(l[0], l[3], cap);
        if s_min >= 1.0 / cap + 1e-9 {
            assert_eq!(lambda2, 0.0);
            assert_eq!(damped, plain, "undamped below the cap");
            continue;
        }
        assert!(lambda2 > 0.0, "damped above the cap: s_min {s_min}");
        let shifted = g + Matrix4::identity() * lambda2;
        let e = sym_eigenvalues(&shifted);
        assert!(
            (e[0] / e[3]).sqrt() <= (cap * cap + 1.0).sqrt() * (1.0 + 1e-9),
            "damped condition {}",
            (e[0] / e[3]).sqrt()
        );
        let x = a.transpose() * damped.solve(&b);
        let svd = a.svd(true, true);
        let (uu, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
        let mut expected = SVector::<f64, 6>::zeros();
        for i in 0..4 {
            let s = svd.singular_values[i];
            expected += vt.row(i).transpose() * (s / (s * s + lambda2) * uu.column(i).dot(&b));
        }
        // Forming the Gram matrix costs digits (see `GramSolver`): 1e-8 of the solution.
        assert!(
            (x - expected).amax() < 1e-7 * expected.amax().max(1.0),
            "step {k}: s_min {s_min}: {x} against {expected}"
        );
        assert!(damped.gain.is_finite());
        let ratio = x.amax() / (damped.gain * b.norm());
        assert!(ratio <= 1.0, "gain bound exceeded: {ratio}");
        worst_gain = worst_gain.max(ratio);
        if s_min == 0.0 {
            assert!(damped.condition > 1e7, "the undamped condition is reported");
        }
    }
    println!("largest |A^T x| / (gain |b|): {worst_gain:.3}");
    assert!(
        worst_gain > 0.5,
        "the bound is not slack by orders of magnitude"
    );
}

/// A random orthogonal 4 x 4 matrix: the Q factor of a random matrix.
fn random_orthogonal(rng: &mut Rng) -> Matrix4<f64> {
    random::<4, 4>(rng).qr().q()
}

/// The symmetric matrix `Q diag(values) Q^T` for a random orthogonal `Q`.
fn with_spectrum(values: [f64; 4], rng: &mut Rng) -> Matrix4<f64> {
    let q = random_orthogonal(rng);
    let g = q * Matrix4::from_diagonal(&Vector4::from(values)) * q.transpose();
    (g + g.transpose()) * 0.5
}

/// `a + b` as the rounded sum and its rounding error.
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// The Rayleigh quotient `v^T G v / v^T v` with the sums and products carried in two parts
/// (error about `eps |v^T G v|` rather than `eps |G|`). For a vector `v` within `delta` of an
/// eigenvector it is within `delta^2 |G|` of the eigenvalue: with nalgebra's eigenvector it is
/// a reference to about `eps |lambda|`.
fn rayleigh(g: &Matrix4<f64>, v: &Vector4<f64>) -> f64 {
    let (mut hi, mut lo) = (0.0, 0.0);
    for i in 0..4 {
        for j in 0..4 {
            let p = v[i] * g[(i, j)];
            let pe = v[i].mul_add(g[(i, j)], -p);
            let q = p * v[j];
            let qe = p.mul_add(v[j], -q);
            let (s, se) = two_sum(hi, q);
            hi = s;
            lo += se + qe + pe * v[j];
        }
    }
    let (mut nh, mut nl) = (0.0, 0.0);
    for i in 0..4 {
        let p = v[i] * v[i];
        let pe = v[i].mul_add(v[i], -p);
        let (s, se) = two_sum(nh, p);
        nh = s;
        nl += se + pe;
    }
    (hi + lo) / (nh + nl)
}

/// Our eigenvalues of `g` against nalgebra's `SymmetricEigen`, in units of `eps |G|_2`: every
/// value within 16 of nalgebra's (each of the two errs by a few), and the largest and the
/// smallest within 6 of the Rayleigh quotients of nalgebra's eigenvectors. For the largest
/// that is a relative error of a few eps, for the smallest one of a few `eps cond` with
/// `cond = |G|_2 / |l_min|`. Returns the largest error against the Rayleigh quotients.
fn check_against_nalgebra(what: &str, g: &Matrix4<f64>) -> f64 {
    let got = sym_eigenvalues(g);
    let eigen = g.symmetric_eigen();
    let mut order = [0usize, 1, 2, 3];
    order.sort_by(|&a, &b| {
        eigen.eigenvalues[b]
            .partial_cmp(&eigen.eigenvalues[a])
            .unwrap()
    });
    let reference = order.map(|k| eigen.eigenvalues[k]);
    let norm = reference[0].abs().max(reference[3].abs());
    let unit = f64::EPSILON * norm;
    for k in 0..4 {
        let error = (got[k] - reference[k]).abs();
        assert!(
            error <= 16.0 * unit,
            "{what}: value {k} {} against nalgebra's {} ({} eps |G|)\n{g}",
            got[k],
            reference[k],
            error / unit
        );
    }
    let (l_max, l_min) = sym_extreme_eigenvalues(g);
    let mut worst = 0.0f64;
    for (k, extreme) in [(0, l_max), (3, l_min)] {
        let quotient = rayleigh(g, &eigen.eigenvectors.column(order[k]).into_owned());
        // Jacobi within 6 eps |G|; the reduction and the recurrence of the extreme values
        // within 8 (a graded matrix drawn at random reached 6.1).
        for (how, value, bound) in [("Jacobi", got[k], 6.0), ("extreme", extreme, 8.0)] {
            let error = (value - quotient).abs();
            assert!(
                error <= bound * unit,
                "{what}: {how} value {k} {value} against the Rayleigh quotient {quotient} \
                 ({} eps |G|)\n{g}",
                error / unit
            );
            if unit > 0.0 {
                worst = worst.max(error / unit);
            }
        }
    }
    worst
}

#[test]
fn eigenvalues_of_4x4_matrices_are_exact_to_round_off() {
    let mut rng = Rng(2024);
    let mut worst = 0.0f64;
    for _ in 0..300 {
        // Gram matrices, positive definite and (4 x 3) of rank 3.
        let b = random::<4, 6>(&mut rng);
        worst = worst.max(check_against_nalgebra("SPD", &(b * b.transpose())));
        let b = random::<4, 4>(&mut rng);
        worst = worst.max(check_against_nalgebra("SPD 4 x 4", &(b * b.transpose())));
        let b = random::<4, 3>(&mut rng);
        worst = worst.max(check_against_nalgebra("rank 3", &(b * b.transpose())));
        // Indefinite.
        let c = random::<4, 4>(&mut rng);
        worst = worst.max(check_against_nalgebra("indefinite", &(c + c.transpose())));
        // Repeated and nearly repeated eigenvalues.
        let (a, b, c) = (rng.unit(), rng.unit(), rng.unit());
        for values in [
            [a, a, b, c],
            [a, a, a, b],
            [a, a, b, b],
            [a, a, a, a],
            [a, a * (1.0 + 1e-9), b, c],
            [1.0, 1.0 + 1e-12, 1.0 - 1e-12, a],
        ] {
            worst = worst.max(check_against_nalgebra(
                "repeated",
                &with_spectrum(values, &mut rng),
            ));
        }
        // Graded: eigenvalues from 1 down to 1e-12, and a positive definite matrix with rows
        // and columns scaled from 1 down to 1e-6 (eigenvalues down to about 1e-12).
        worst = worst.max(check_against_nalgebra(
            "graded spectrum",
            &with_spectrum([1.0, 1e-4, 1e-8, 1e-12], &mut rng),
        ));
        let b = random::<4, 6>(&mut rng);
        let d = Matrix4::from_diagonal(&Vector4::new(1.0, 1e-2, 1e-4, 1e-6));
        worst = worst.max(check_against_nalgebra(
            "graded rows",
            &(d * b * b.transpose() * d),
        ));
    }
    println!("largest error: {worst:.2} eps |G|");
}

#[test]
fn eigenvalues_of_diagonal_matrices_are_the_diagonal_sorted() {
    let mut rng = Rng(8);
    for _ in 0..100 {
        let v = Vector4::from_fn(|_, _| rng.unit() * 10f64.powi((rng.unit() * 8.0) as i32));
        let got = sym_eigenvalues(&Matrix4::from_diagonal(&v));
        let mut sorted: Vec<f64> = v.iter().copied().collect();
        sorted.sort_by(|a, b| b.partial_cmp(a).unwrap());
        assert_eq!(got.as_slice(), sorted.as_slice());
    }
}

#[test]
fn eigenvalues_scale_exactly_with_powers_of_two_down_to_subnormal_and_up_to_huge() {
    let mut rng = Rng(77);
    for _ in 0..100 {
        let b = random::<4, 6>(&mut rng);
        let g = b * b.transpose();
        let base = sym_eigenvalues(&g);
        for k in [-1000, -600, -401, -400, 400, 401, 600, 1000] {
            let f = 2f64.powi(k);
            assert_eq!(sym_eigenvalues(&(g * f)), base * f, "scaled by 2^{k}");
        }
        // Entries near the largest f64: the values are finite (at most 4 times the largest
        // entry) or infinite when they exceed the range, never NaN.
        let huge = sym_eigenvalues(&(g * (f64::MAX / 8.0)));
        assert!(huge.iter().all(|v| !v.is_nan()));
        assert!((huge[0] / (base[0] * (f64::MAX / 8.0)) - 1.0).abs() < 1e-14);
        // Subnormal entries: the matrix itself has lost most bits, but its values are sane.
        let tiny = sym_eigenvalues(&(g * 2f64.powi(-1060)));
        assert!(tiny.iter().all(|v| v.is_finite()));
        assert!((tiny[0] / (base[0] * 2f64.powi(-1060)) - 1.0).abs() < 1e-3);
    }
    assert_eq!(sym_eigenvalues(&Matrix4::zeros()), Vector4::zeros());
}

#[test]
fn extreme_eigenvalues_scale_exactly_with_powers_of_two_and_match_jacobi_at_other_sizes() {
    let mut rng = Rng(79);
    for _ in 0..100 {
        let b = random::<4, 6>(&mut rng);
        let g = b * b.transpose();
        let (hi, lo) = sym_extreme_eigenvalues(&g);
        for k in [-1000, -600, -101, -100, 100, 101, 600, 1000] {
            let f = 2f64.powi(k);
            assert_eq!(
                sym_extreme_eigenvalues(&(g * f)),
                (hi * f, lo * f),
                "scaled by 2^{k}"
            );
        }
        let huge = sym_extreme_eigenvalues(&(g * (f64::MAX / 8.0)));
        assert!(!huge.0.is_nan() && !huge.1.is_nan());
        assert!((huge.0 / (hi * (f64::MAX / 8.0)) - 1.0).abs() < 1e-14);
        let tiny = sym_extreme_eigenvalues(&(g * 2f64.powi(-1060)));
        assert!(tiny.0.is_finite() && tiny.1.is_finite());
        assert!((tiny.0 / (hi * 2f64.powi(-1060)) - 1.0).abs() < 1e-3);
        // Other sizes, against the Jacobi values.
        let b2 = random::<2, 3>(&mut rng);
        let b3 = random::<3, 5>(&mut rng);
        let a6 = random::<6, 6>(&mut rng);
        let b9 = random::<9, 9>(&mut rng);
        check_extremes(&(b2 * b2.transpose()));
        check_extremes(&(b3 * b3.transpose()));
        check_extremes(&(a6 + a6.transpose()));
        check_extremes(&(b9 * b9.transpose()));
    }
    assert_eq!(sym_extreme_eigenvalues(&Matrix4::zeros()), (0.0, 0.0));
    assert_eq!(
        sym_extreme_eigenvalues(&SMatrix::<f64, 1, 1>::new(-2.5)),
        (-2.5, -2.5)
    );
    // Diagonal, with the extremes repeated: exact.
    let d = Matrix4::from_diagonal(&Vector4::new(1.0, 3.0, 3.0, -2.0));
    assert_eq!(sym_extreme_eigenvalues(&d), (3.0, -2.0));
}

/// The extreme eigenvalues of `g` against the first and last of [`sym_eigenvalues`], within
/// 16 `eps |G|`.
fn check_extremes<const M: usize>(g: &SMatrix<f64, M, M>) {
    let all = sym_eigenvalues(g);
    let (hi, lo) = sym_extreme_eigenvalues(g);
    let unit = f64::EPSILON * all[0].abs().max(all[M - 1].abs());
    assert!(
        (hi - all[0]).abs() <= 16.0 * unit && (lo - all[M - 1]).abs() <= 16.0 * unit,
        "({hi}, {lo}) against {all}"
    );
}

#[test]
fn non_finite_matrices_give_infinite_bounds_and_an_infinite_condition() {
    let mut rng = Rng(13);
    let b = random::<4, 6>(&mut rng);
    let g = b * b.transpose();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for (i, j) in [(0, 0), (1, 2), (3, 3), (0, 3)] {
            let mut m = g;
            m[(i, j)] = bad;
            m[(j, i)] = bad;
            let values = sym_eigenvalues(&m);
            assert_eq!(
                values,
                Vector4::new(
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY
                )
            );
            assert_eq!(
                sym_extreme_eigenvalues(&m),
                (f64::INFINITY, f64::NEG_INFINITY)
            );
            let solver = GramSolver::new(&m);
            assert_eq!(solver.condition, f64::INFINITY);
            let x = solver.solve(&Vector4::new(1.0, 2.0, 3.0, 4.0));
            assert_eq!(x, Vector4::zeros());
        }
    }
}

#[test]
fn an_indefinite_gram_matrix_has_an_infinite_condition() {
    let mut rng = Rng(21);
    for _ in 0..100 {
        let g = with_spectrum([2.0, 1.0, 0.5, -1e-3 * rng.unit().abs() - 1e-9], &mut rng);
        let solver = GramSolver::new(&g);
        assert_eq!(solver.condition, f64::INFINITY);
        assert!(
            solver
                .solve(&Vector4::new(1.0, 2.0, 3.0, 4.0))
                .iter()
                .all(|v| v.is_finite())
        );
    }
}

#[test]
fn eigenvalues_of_other_sizes_match_nalgebra() {
    let mut rng = Rng(31);
    for _ in 0..100 {
        let a2 = random::<2, 2>(&mut rng);
        let g2 = a2 + a2.transpose();
        check_eigen(&g2, g2.symmetric_eigen().eigenvalues.as_slice());
        let a3 = random::<3, 3>(&mut rng);
        let g3 = a3 + a3.transpose();
        check_eigen(&g3, g3.symmetric_eigen().eigenvalues.as_slice());
        let b5 = random::<5, 7>(&mut rng);
        let g5 = b5 * b5.transpose();
        check_eigen(&g5, g5.symmetric_eigen().eigenvalues.as_slice());
    }
    let one = SMatrix::<f64, 1, 1>::new(-2.5);
    assert_eq!(sym_eigenvalues(&one)[0], -2.5);
}

/// The symmetric 4 x 4 matrix whose upper triangle, row by row, is `vals` (10 values).
fn symmetric_from_upper(vals: &[f64]) -> Matrix4<f64> {
    let mut g = Matrix4::zeros();
    let mut n = 0;
    for i in 0..4 {
        for j in i..4 {
            g[(i, j)] = vals[n];
            g[(j, i)] = vals[n];
            n += 1;
        }
    }
    g
}

proptest! {
    #[test]
    fn eigenvalues_of_graded_symmetric_matrices_match_nalgebra(
        vals in proptest::collection::vec(-1.0f64..1.0, 10),
        grades in proptest::collection::vec(-6i32..=0, 4),
    ) {
        let s = symmetric_from_upper(&vals);
        let d = Matrix4::from_diagonal(&Vector4::from_fn(|i, _| 10f64.powi(grades[i])));
        check_against_nalgebra("graded symmetric", &(d * s * d));
        // And positive semi-definite: s s^T graded.
        check_against_nalgebra("graded Gram", &(d * s * s.transpose() * d));
    }

    #[test]
    fn any_bits_give_no_panic_and_no_nan(vals in proptest::collection::vec(any::<f64>(), 10)) {
        let g = symmetric_from_upper(&vals);
        let values = sym_eigenvalues(&g);
        prop_assert!(values.iter().all(|v| !v.is_nan()));
        prop_assert!((0..3).all(|k| values[k] >= values[k + 1]));
        let (hi, lo) = sym_extreme_eigenvalues(&g);
        prop_assert!(!hi.is_nan() && !lo.is_nan() && hi >= lo);
        let solver = GramSolver::new(&g);
        prop_assert!(!solver.condition.is_nan());
        prop_assert!(solver.condition >= 1.0 || solver.condition.is_infinite());
        prop_assert!(solver.solve(&Vector4::new(1.0, 2.0, 3.0, 4.0)).iter().all(|v| !v.is_nan()));
    }
}

#[test]
fn the_square_root_of_a_2x2_spd_matrix_squares_back() {
    let mut rng = Rng(77);
    for k in 0..200 {
        let b = random::<2, 2>(&mut rng);
        // Positive definite, then semi-definite (rank one) and badly scaled ones.
        let a = match k % 3 {
            0 => b * b.transpose() + nalgebra::Matrix2::identity() * 1e-3,
            1 => {
                let v = b.column(0).into_owned();
                v * v.transpose()
            }
            _ => b * b.transpose() * 1e-6,
        };
        let s = spd_sqrt2(&a);
        assert_eq!(s[(0, 1)], s[(1, 0)], "symmetric");
        let scale = a.norm().max(1e-300);
        assert!(
            (s * s - a).norm() < 1e-12 * scale,
            "{s} squared against {a}"
        );
        let e = s.symmetric_eigenvalues();
        assert!(e.min() >= -1e-9 * scale.sqrt(), "semi-definite: {e}");
    }
    assert_eq!(
        spd_sqrt2(&nalgebra::Matrix2::zeros()),
        nalgebra::Matrix2::zeros()
    );
    assert_eq!(
        spd_sqrt2(&nalgebra::Matrix2::new(4.0, 0.0, 0.0, 9.0)),
        nalgebra::Matrix2::new(2.0, 0.0, 0.0, 3.0)
    );
    assert!(spd_sqrt2(&nalgebra::Matrix2::repeat(f64::NAN))[(0, 0)].is_nan());
}

#[test]
fn the_congruence_with_the_inverse_matches_nalgebra() {
    let mut rng = Rng(78);
    for _ in 0..100 {
        let r = random::<6, 6>(&mut rng);
        let a = r * r.transpose() + SMatrix::<f64, 6, 6>::identity() * 0.05;
        let b = random::<6, 2>(&mut rng);
        let got = spd_congruence_inverse(&a, &b).unwrap();
        let expected = b.transpose() * a.try_inverse().unwrap() * b;
        assert!(
            (got - expected).norm() < 1e-9 * expected.norm(),
            "{got} against {expected}"
        );
        assert_eq!(got[(0, 1)], got[(1, 0)]);
    }
    // Not positive definite, or not finite: refused.
    let mut a = SMatrix::<f64, 3, 3>::identity();
    a[(2, 2)] = -1.0;
    assert!(spd_congruence_inverse(&a, &SMatrix::<f64, 3, 1>::repeat(1.0)).is_none());
    a[(2, 2)] = f64::NAN;
    assert!(spd_congruence_inverse(&a, &SMatrix::<f64, 3, 1>::repeat(1.0)).is_none());
}
