//! All eigenvalues of a symmetric matrix by Jacobi rotations without eigenvectors (two
//! disjoint pairs at a time for 4 x 4, cyclically otherwise), and the exact power-of-two
//! scaling that keeps both eigenvalue routines clear of overflow and underflow.

use super::svd::{MAX_SWEEPS, tournament_pair};
use core::any::Any;
use nalgebra::{ComplexField, SMatrix, SVector};

/// Entries of magnitude within `[2^-400, 2^400]` need no scaling in [`sym_eigenvalues`]: their
/// squares and the sums of squares of up to a few dozen of them neither overflow nor, down to
/// `eps` times the largest entry, underflow.
const EIGEN_SAFE_MIN: f64 = f64::from_bits((1023 - 400) << 52);
const EIGEN_SAFE_MAX: f64 = f64::from_bits((1023 + 400) << 52);

/// `2^k` for `-1022 <= k <= 1023` (a normal number, exactly).
#[inline(always)]
fn pow2(k: i32) -> f64 {
    f64::from_bits(((1023 + k) as u64) << 52)
}

/// Whether the off-diagonal entry `apq` of a symmetric matrix still has to be rotated away in
/// [`sym_eigenvalues`], for the absolute tolerance `tol` (`eps` times the Frobenius norm).
///
/// An entry with `apq^2 <= tol (|aqq - app| + tol)` is left: across a gap `|aqq - app|` well above
/// `tol` it moves the eigenvalues by about `apq^2 / |aqq - app| <= 2 tol` (second order), and
/// between nearly equal diagonal entries it is at most `sqrt(2) tol` itself (first order).
#[inline(always)]
fn needs_turn(app: f64, aqq: f64, apq: f64, tol: f64) -> bool {
    apq * apq > tol * ((aqq - app).abs() + tol)
}

/// The two-sided Jacobi rotation that zeroes `apq` in `[[app, apq], [apq, aqq]]`, the smaller
/// of the two angles, as `(c, s, t apq)` with `t = tan(theta) = s / c`; the identity
/// `(1, 0, 0)` when `rotate` is false or the rotation cannot be formed.
///
/// With `d = aqq - app`, `h = |(d, 2 apq)|` and `r = |d| + h`: `t = sign(d) 2 apq / r` and
/// `1 + t^2 = 2 h / r`, so `c = r / sqrt(2 h r)` with `2 h r = 2 (h |d| + h^2)`. Two square
/// roots and one division on the critical path; the division for `t apq` runs beside the
/// second root.
///
/// A small angle, `|y| < 1e-3` with `y = apq / d`, takes one division and the series
/// `t = y - y^3 + 2 y^5` and `c = 1 - t^2 / 2 + 3 t^4 / 8` instead: their next terms, `5 y^7` and
/// `5 t^6 / 16`, are below `5e-18` of `t` and `c`, beneath the rounding of either form.
#[inline(always)]
fn eigen_turn(app: f64, aqq: f64, apq: f64, rotate: bool) -> (f64, f64, f64) {
    let d = aqq - app;
    if rotate && apq.abs() < 1e-3 * d.abs() {
        let y = apq / d;
        let y2 = y * y;
        let t = y * (1.0 - y2 * (1.0 - 2.0 * y2));
        let t2 = t * t;
        let c = 1.0 - t2 * (0.5 - 0.375 * t2);
        return (c, t * c, t * apq);
    }
    let g2 = 2.0 * apq;
    let h2 = d * d + g2 * g2;
    let h = ComplexField::sqrt(h2);
    let r = d.abs() + h;
    let sign = 1.0f64.copysign(d);
    let inv = 1.0 / ComplexField::sqrt(2.0 * (h * d.abs() + h2));
    let shift = sign * (g2 * apq) / r;
    let c = r * inv;
    let s = sign * g2 * inv;
    if rotate && s != 0.0 && inv.is_finite() && shift.is_finite() {
        (c, s, shift)
    } else {
        (1.0, 0.0, 0.0)
    }
}

/// The entry `(I, J)` of a symmetric 4 x 4 matrix kept in its upper triangle.
#[inline(always)]
fn upper<const I: usize, const J: usize>(g: &mut [[f64; 4]; 4]) -> &mut f64 {
    if I < J { &mut g[I][J] } else { &mut g[J][I] }
}

/// Rotates the index pairs `(P, Q)` and `(R, S)` (`P < Q`, `R < S`, all four distinct) of the
/// symmetric 4 x 4 matrix `g`, kept in its upper triangle, at once: each pair if its flag
/// (`turn_pq`, `turn_rs`, from [`needs_turn`]) says it cannot be left.
#[inline(always)]
fn turn_pairs_4<const P: usize, const Q: usize, const R: usize, const S: usize>(
    g: &mut [[f64; 4]; 4],
    turn_pq: bool,
    turn_rs: bool,
) {
    let (c1, s1, t1) = eigen_turn(g[P][P], g[Q][Q], g[P][Q], turn_pq);
    let (c2, s2, t2) = eigen_turn(g[R][R], g[S][S], g[R][S], turn_rs);
    g[P][P] -= t1;
    g[Q][Q] += t1;
    g[R][R] -= t2;
    g[S][S] += t2;
    if s1 != 0.0 {
        g[P][Q] = 0.0;
    }
    if s2 != 0.0 {
        g[R][S] = 0.0;
    }
    // The cross block, rows P, Q and columns R, S: the first rotation mixes its rows, the
    // second its columns.
    let mut x = [
        [*upper::<P, R>(g), *upper::<P, S>(g)],
        [*upper::<Q, R>(g), *upper::<Q, S>(g)],
    ];
    for j in 0..2 {
        let (a, b) = (x[0][j], x[1][j]);
        x[0][j] = c1 * a - s1 * b;
        x[1][j] = s1 * a + c1 * b;
    }
    for row in x.iter_mut() {
        let (a, b) = (row[0], row[1]);
        row[0] = c2 * a - s2 * b;
        row[1] = s2 * a + c2 * b;
    }
    *upper::<P, R>(g) = x[0][0];
    *upper::<P, S>(g) = x[0][1];
    *upper::<Q, R>(g) = x[1][0];
    *upper::<Q, S>(g) = x[1][1];
}

/// Jacobi iteration on a symmetric 4 x 4 matrix, in place and in its upper triangle (the lower
/// one is left as it was), until no off-diagonal entry needs a rotation for `tol` (at most 36
/// rounds).
///
/// The six index pairs fall into three pairings of two disjoint pairs each; every round rotates
/// both pairs of one pairing at once (independent of each other, so their square roots and
/// divisions overlap), choosing the pairing whose entries still to be rotated have the largest
/// sum of squares. The rotations leave the sum of squares of the other off-diagonal entries
/// unchanged, so each round takes from the off-diagonal sum of squares at least a third of the
/// part that still needs rotations; near the end the iteration converges quadratically, as
/// cyclic Jacobi does.
fn jacobi_4(g: &mut [[f64; 4]; 4], tol: f64) {
    for _ in 0..3 * MAX_SWEEPS {
        // Whether each pair needs a rotation, and its weight (zero when it does not).
        let pair = |p: usize, q: usize| {
            let turn = needs_turn(g[p][p], g[q][q], g[p][q], tol);
            (turn, if turn { g[p][q] * g[p][q] } else { 0.0 })
        };
        let (t01, w01) = pair(0, 1);
        let (t23, w23) = pair(2, 3);
        let (t02, w02) = pair(0, 2);
        let (t13, w13) = pair(1, 3);
        let (t03, w03) = pair(0, 3);
        let (t12, w12) = pair(1, 2);
        let w01 = w01 + w23;
        let w02 = w02 + w13;
        let w03 = w03 + w12;
        if !(w01 > 0.0 || w02 > 0.0 || w03 > 0.0) {
            break;
        }
        if w01 >= w02 && w01 >= w03 {
            turn_pairs_4::<0, 1, 2, 3>(g, t01, t23);
        } else if w02 >= w03 {
            turn_pairs_4::<0, 2, 1, 3>(g, t02, t13);
        } else {
            turn_pairs_4::<0, 3, 1, 2>(g, t03, t12);
        }
    }
}

/// Cyclic Jacobi iteration on a symmetric M x M matrix, in place, until no off-diagonal entry
/// needs a rotation for `tol` (at most 12 sweeps). Each sweep visits every index pair once, in
/// the same round-robin order as [`svd`](fn@super::svd): the angles of a round's disjoint pairs
/// first, then their rotations.
fn jacobi_cyclic<const M: usize>(g: &mut [[f64; M]; M], tol: f64) {
    let players = M + (M & 1);
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for r in 0..players.saturating_sub(1) {
            let mut turns = [(1.0, 0.0, 0.0); M];
            for (k, turn) in turns.iter_mut().enumerate().take(players / 2) {
                let (p, q) = tournament_pair(players, r, k);
                if p < M && q < M {
                    let (p, q) = (p.min(q), p.max(q));
                    let (app, aqq, apq) = (g[p][p], g[q][q], g[p][q]);
                    if needs_turn(app, aqq, apq, tol) {
                        *turn = eigen_turn(app, aqq, apq, true);
                    }
                }
            }
            for (k, &(c, s, shift)) in turns.iter().enumerate().take(players / 2) {
                let (p, q) = tournament_pair(players, r, k);
                if s == 0.0 || p >= M || q >= M {
                    continue;
                }
                let (p, q) = (p.min(q), p.max(q));
                rotated = true;
                g[p][p] -= shift;
                g[q][q] += shift;
                g[p][q] = 0.0;
                g[q][p] = 0.0;
                for m in 0..M {
                    if m == p || m == q {
                        continue;
                    }
                    let (gmp, gmq) = (g[m][p], g[m][q]);
                    let np = c * gmp - s * gmq;
                    let nq = s * gmp + c * gmq;
                    g[m][p] = np;
                    g[p][m] = np;
                    g[m][q] = nq;
                    g[q][m] = nq;
                }
            }
        }
        if !rotated {
            break;
        }
    }
}

/// Scales `g`, whose largest entry is `big`, by the power of two `2^k` that brings that entry
/// near 1 when `outside` (its safe range) says so and it is not zero, exactly; returns `k` (a
/// subnormal largest entry counts as 2^-1023 and comes to at least 2^-51).
#[inline(always)]
pub(super) fn scale_to_unit<const M: usize>(
    g: &mut [[f64; M]; M],
    big: f64,
    outside: bool,
) -> Option<i32> {
    if !(big > 0.0 && outside) {
        return None;
    }
    let exponent = ((big.to_bits() >> 52) & 0x7ff) as i32 - 1023;
    let k = (-exponent).clamp(-1022, 1023);
    for x in g.iter_mut().flatten() {
        *x *= pow2(k);
    }
    Some(k)
}

/// A value of a matrix [`scale_to_unit`] scaled by `2^k`, scaled back: times `2^-k` in two
/// exact factors (2^-1023 is not a normal number).
#[inline(always)]
pub(super) fn scaled_back(v: f64, k: i32) -> f64 {
    let (k1, k2) = (k / 2, k - k / 2);
    v * pow2(-k1) * pow2(-k2)
}

/// The eigenvalues of a symmetric M x M matrix (only its upper triangle is read), descending,
/// by Jacobi rotations without eigenvectors: for M = 4 two disjoint pairs at a time, the pairing
/// chosen by size (see `jacobi_4`), for other sizes cyclically (see `jacobi_cyclic`).
///
/// A pair is rotated while `needs_turn` holds for the tolerance `tol = eps * |A|_F`, so that
/// each value ends within a few `tol` of an eigenvalue of `A`, as for Jacobi or QR iterations
/// run to convergence: a small eigenvalue of an ill-conditioned matrix has this absolute error,
/// not a small relative one.
///
/// A matrix whose largest entry lies outside `[2^-400, 2^400]` is scaled by a power of two
/// first (exactly) and its values scaled back, so that no square overflows or underflows; a
/// value beyond the range of `f64` comes back infinite. A matrix with a non-finite entry has no
/// eigenvalues to compute: the result is `+inf` first and `-inf` for the rest, the widest
/// bounds (no NaN), so that a condition number formed from them is not finite and a test for
/// positive definiteness fails.
pub fn sym_eigenvalues<const M: usize>(a: &SMatrix<f64, M, M>) -> SVector<f64, M> {
    let mut g = [[0.0f64; M]; M];
    let mut finite = true;
    // Four partial maxima and sums: short dependency chains ahead of the first rotation.
    let mut big = [0.0f64; 4];
    unroll!(M, i => {
        unroll!(M, k => {
            let x = a[(i.min(k), i.max(k))];
            g[i][k] = x;
            finite &= x.is_finite();
            big[k % 4] = big[k % 4].max(x.abs());
        });
    });
    if !finite {
        return SVector::<f64, M>::from_fn(|k, _| {
            if k == 0 {
                f64::INFINITY
            } else {
                f64::NEG_INFINITY
            }
        });
    }
    let big = big[0].max(big[1]).max(big[2].max(big[3]));
    let scale = scale_to_unit(
        &mut g,
        big,
        !(EIGEN_SAFE_MIN..=EIGEN_SAFE_MAX).contains(&big),
    );
    let mut fro2 = [0.0f64; 4];
    unroll!(M, i => {
        unroll!(M, k => {
            fro2[k % 4] += g[i][k] * g[i][k];
        });
    });
    let tol = f64::EPSILON * ComplexField::sqrt((fro2[0] + fro2[1]) + (fro2[2] + fro2[3]));
    // For M = 4 the same array, as the type `jacobi_4` takes (the test is on types, resolved
    // at compile time).
    if let Some(g4) = (&mut g as &mut dyn Any).downcast_mut::<[[f64; 4]; 4]>() {
        jacobi_4(g4, tol);
    } else {
        jacobi_cyclic(&mut g, tol);
    }
    let mut values = SVector::<f64, M>::from_fn(|k, _| g[k][k]);
    if let Some(k) = scale {
        values = values.map(|v| scaled_back(v, k));
    }
    // Insertion sort, descending: M is tiny.
    for k in 1..M {
        let mut m = k;
        while m > 0 && values[m - 1] < values[m] {
            values.swap_rows(m - 1, m);
            m -= 1;
        }
    }
    values
}
