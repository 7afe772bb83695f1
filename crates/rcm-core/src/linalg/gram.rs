//! Cholesky solves: the Gram-matrix solver `A+ b = A^T (A A^T)^-1 b` (damped on the schedule of
//! its condition), `B^T A^-1 B` for a symmetric positive definite `A`, and the closed-form
//! square root of a symmetric positive semi-definite 2 x 2 matrix.

use super::damping::{condition_damping, damped_gain_bound};
use super::extreme::sym_extreme_eigenvalues;
use nalgebra::{ComplexField, SMatrix, SVector};

/// Solves through the Gram matrix `G = A A^T` of a wide matrix `A` (M x N, M <= N) of full row
/// rank: `A+ b = A^T G^-1 b`, with `G^-1` applied by its Cholesky factor, and the condition
/// number `s_max / s_min` of `A` from the eigenvalues of `G` (the squares of the singular values
/// of `A`).
///
/// Forming `G` squares the condition number, so the solution's relative error grows as
/// `eps * condition^2` (about 1e-8 at a condition of 1e4) against `eps * condition` for
/// [`svd`](fn@super::svd), and a rank-deficient `A` has no solution from [`GramSolver::new`]: its
/// condition is infinite (or beyond `1 / sqrt(eps)`). It serves where `G` is much cheaper to form
/// than `A` is to decompose, and either the condition is guarded well below `1 / sqrt(eps)` or
/// [`GramSolver::damped`] solves `(G + lambda^2 I)` instead near a rank loss (damped least
/// squares), which stays well conditioned at the rank loss itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GramSolver<const M: usize> {
    /// The lower Cholesky factor `L` of `G = L L^T`, row by row (zero when `G` is not positive
    /// definite).
    l: [[f64; M]; M],
    /// Reciprocals of the diagonal of `L`.
    inv_diag: [f64; M],
    /// `s_max / s_min` of `A` (infinite when `G` is singular or not positive definite).
    pub condition: f64,
    /// A bound on the gain of the solution `A^T (G + lambda^2 I)^-1 b` of [`GramSolver::solve`]
    /// times `A^T`: `|A^T x| <= gain |b|`, from the damped system's smallest eigenvalue,
    /// `1 / sqrt(l_min + lambda^2)` (each singular value `s` of `A` gives
    /// `s / (s^2 + lambda^2) <= 1 / sqrt(s^2 + lambda^2)`), with a margin of 1 % for the
    /// eigenvalue's rounding; infinite where the solver has no solution, and undamped above a
    /// condition of 1e6 (where the rounding of `l_min`, about `eps * condition^2` of it, could
    /// exceed the margin).
    pub gain: f64,
}

impl<const M: usize> GramSolver<M> {
    /// The solver for `g = A A^T` (symmetric; only its lower triangle is read by the
    /// factorisation, its upper one by the eigenvalues).
    pub fn new(g: &SMatrix<f64, M, M>) -> Self {
        Self::damped(g, f64::INFINITY)
    }

    /// The solver for `g = A A^T` damped on the schedule of [`condition_damping`]: while `A`'s
    /// condition is at most `cap` it is [`GramSolver::new`]'s, bit for bit; above, it factors
    /// `G + lambda^2 I`, so the damped system's condition stays at `cap` and the solution's gain
    /// along the weakest direction bounded, down to and at a rank loss of `A`. `condition` is
    /// `A`'s own, undamped (infinite at a rank loss).
    pub fn damped(g: &SMatrix<f64, M, M>, cap: f64) -> Self {
        let (l_max, l_min) = sym_extreme_eigenvalues(g);
        let lambda2 = condition_damping(l_max, l_min, cap);
        let mut l = [[0.0f64; M]; M];
        let mut inv_diag = [0.0f64; M];
        // A non-finite largest value (non-finite input, or beyond the range of f64) leaves no
        // finite condition either. The factorisation stops at the first pivot not above zero
        // (what it left is discarded below); unrolled, the triangles as tests on the indices.
        let mut positive = (l_min > 0.0 || lambda2 > 0.0) && l_max <= f64::MAX;
        unroll!(M, i => {
            unroll!(M, j => {
                if j <= i && positive {
                    let mut sum = g[(i, j)];
                    if i == j {
                        sum += lambda2;
                    }
                    unroll!(M, k => {
                        if k < j {
                            sum -= l[i][k] * l[j][k];
                        }
                    });
                    if i == j {
                        if sum > 0.0 {
                            let d = ComplexField::sqrt(sum);
                            l[i][i] = d;
                            inv_diag[i] = 1.0 / d;
                        } else {
                            positive = false;
                        }
                    } else {
                        l[i][j] = sum * inv_diag[j];
                    }
                }
            });
        });
        let condition = if positive && l_min > 0.0 {
            ComplexField::sqrt(l_max / l_min)
        } else {
            f64::INFINITY
        };
        // Undamped, a spread of eigenvalues beyond the range of f64 is as singular as a zero one.
        positive &= lambda2 > 0.0 || condition.is_finite();
        let gain = if positive && (lambda2 > 0.0 || condition <= 1e6) {
            damped_gain_bound(l_min + lambda2)
        } else {
            f64::INFINITY
        };
        if !positive {
            l = [[0.0; M]; M];
            inv_diag = [0.0; M];
        }
        Self {
            l,
            inv_diag,
            condition,
            gain,
        }
    }

    /// `G^-1 b` (zero when `G` is not positive definite, or the solution overflows).
    pub fn solve(&self, b: &SVector<f64, M>) -> SVector<f64, M> {
        let mut y = [0.0f64; M];
        unroll!(M, i => {
            let mut sum = b[i];
            unroll!(M, k => {
                if k < i {
                    sum -= self.l[i][k] * y[k];
                }
            });
            y[i] = sum * self.inv_diag[i];
        });
        let mut x = SVector::<f64, M>::zeros();
        // Back substitution, i from M - 1 down to 0.
        unroll!(M, up => {
            let i = M - 1 - up;
            let mut sum = y[i];
            unroll!(M, k => {
                if k > i {
                    sum -= self.l[k][i] * x[k];
                }
            });
            x[i] = sum * self.inv_diag[i];
        });
        // A nearly singular `G` with a tiny smallest eigenvalue can overflow the solution (and
        // `0 * inf` then gives NaN): that is no solution either.
        if x.iter().all(|v| v.is_finite()) {
            x
        } else {
            SVector::zeros()
        }
    }
}

/// `B^T A^-1 B` for a symmetric positive definite N x N matrix `a` and an N x K matrix `b`
/// (`a` read in its lower triangle), through the Cholesky factor `A = L L^T`: with
/// `Y = L^-1 B` by forward substitution, `B^T A^-1 B = Y^T Y`, symmetric by construction. No
/// back substitution, no inverse formed. `None` when `a` is not positive definite (a pivot not
/// above zero, or not finite). Never panics.
pub fn spd_congruence_inverse<const N: usize, const K: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, K>,
) -> Option<SMatrix<f64, K, K>> {
    let lower = core::array::from_fn(|i| core::array::from_fn(|j| a[(i, j)]));
    spd_congruence_inverse_lower(&lower, &b.transpose())
}

/// [`spd_congruence_inverse`] for `a` given as its lower triangle row by row (`a[i][j]`,
/// `j <= i`; the entries above the diagonal are not read) and `B` given transposed (`bt`,
/// K x N, one row per column of `B`): `bt A^-1 bt^T`, the same bits.
pub fn spd_congruence_inverse_lower<const N: usize, const K: usize>(
    a: &[[f64; N]; N],
    bt: &SMatrix<f64, K, N>,
) -> Option<SMatrix<f64, K, K>> {
    // Row by row: row i of L needs only rows 0..i, and so does row i of Y = L^-1 B, so both are
    // formed in one pass. The loops are unrolled (`unroll!`) with the triangles as tests on the
    // literal indices, which fold away; the operations and their order are those of the plain
    // triangular loops.
    let mut l = [[0.0f64; N]; N];
    let mut y = [[0.0f64; K]; N];
    let mut out = [[0.0f64; K]; K];
    unroll!(N, i => {
        unroll!(N, j => {
            if j < i {
                let mut sum = a[i][j];
                unroll!(N, k => {
                    if k < j {
                        sum -= l[i][k] * l[j][k];
                    }
                });
                l[i][j] = sum / l[j][j];
            }
        });
        let mut d2 = a[i][i];
        unroll!(N, k => {
            if k < i {
                d2 -= l[i][k] * l[i][k];
            }
        });
        // Also refuses NaN and infinity.
        if !(d2 > 0.0 && d2 <= f64::MAX) {
            return None;
        }
        let d = ComplexField::sqrt(d2);
        l[i][i] = d;
        let inv = 1.0 / d;
        let mut yi = [0.0f64; K];
        for (c, v) in yi.iter_mut().enumerate() {
            let mut sum = bt[(c, i)];
            unroll!(N, k => {
                if k < i {
                    sum -= l[i][k] * y[k][c];
                }
            });
            *v = sum * inv;
        }
        y[i] = yi;
        for r in 0..K {
            for c in r..K {
                out[r][c] += yi[r] * yi[c];
            }
        }
    });
    Some(SMatrix::<f64, K, K>::from_fn(|r, c| {
        out[r.min(c)][r.max(c)]
    }))
}

/// The square root of a symmetric positive semi-definite 2 x 2 matrix `a` (its two
/// off-diagonal entries are averaged): the symmetric positive
/// semi-definite `S` with `S S = a`, in closed form. With `s = sqrt(det a)` and
/// `t = sqrt(tr a + 2 s)`, `S = (a + s I) / t` (Cayley-Hamilton: `S^2 - tr(S) S + det(S) I = 0`
/// with `det S = s` and `tr S = t`). A slightly negative determinant from rounding counts as
/// zero; the zero matrix (or one with `t` not positive) gives zero. Never panics; non-finite
/// input gives non-finite output.
pub fn spd_sqrt2(a: &nalgebra::Matrix2<f64>) -> nalgebra::Matrix2<f64> {
    let off = 0.5 * (a[(0, 1)] + a[(1, 0)]);
    let det = a[(0, 0)] * a[(1, 1)] - off * off;
    let s = ComplexField::sqrt(det.max(0.0));
    let t2 = a[(0, 0)] + a[(1, 1)] + 2.0 * s;
    if !(t2 > 0.0) {
        return if t2.is_nan() {
            nalgebra::Matrix2::repeat(f64::NAN)
        } else {
            nalgebra::Matrix2::zeros()
        };
    }
    let inv_t = 1.0 / ComplexField::sqrt(t2);
    nalgebra::Matrix2::new(
        (a[(0, 0)] + s) * inv_t,
        off * inv_t,
        off * inv_t,
        (a[(1, 1)] + s) * inv_t,
    )
}
