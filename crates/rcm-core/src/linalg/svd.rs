//! The rank-truncated SVD of a wide matrix by one-sided Jacobi rotations of its rows, in
//! round-robin order, and the pseudoinverse, the null-space projector and the condition number
//! built from it (see the module docs of [`linalg`](super)).

use super::damping::condition_damping;
use nalgebra::{ComplexField, SMatrix, SVector};

/// Sweeps after which the Jacobi iteration stops even if not converged (it converges in far
/// fewer for the sizes used here; the bound keeps the step time fixed).
pub(super) const MAX_SWEEPS: usize = 12;

/// Relative off-diagonal threshold below which two rows count as orthogonal.
const ORTHO_EPS: f64 = 1e-15;

/// The SVD `A = U diag(s) Vt` of an M x N matrix, M <= N, singular values in descending order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Svd<const M: usize, const N: usize> {
    /// Left singular vectors as columns (M x M, orthogonal).
    pub u: SMatrix<f64, M, M>,
    /// Singular values, descending, >= 0.
    pub s: SVector<f64, M>,
    /// Right singular vectors as rows (M x N, orthonormal rows; a row whose singular value is
    /// exactly zero is zero).
    pub vt: SMatrix<f64, M, N>,
}

/// Settings of the pseudoinverse.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinvConfig {
    /// Singular values `<= rank_tolerance * s_max` are treated as zero (dimensionless).
    pub rank_tolerance: f64,
    /// Damping factor lambda of the range-space term, in the units of the singular values:
    /// each retained direction is inverted as `s / (s^2 + lambda^2)`.
    pub damping: f64,
}

impl Default for PinvConfig {
    fn default() -> Self {
        Self {
            rank_tolerance: 1e-10,
            damping: 0.0,
        }
    }
}

/// Pseudoinverse, projector and conditioning of one matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinv<const M: usize, const N: usize> {
    /// The (range-damped) pseudoinverse, N x M.
    pub pinv: SMatrix<f64, N, M>,
    /// The undamped null-space projector `I - V_r V_r^T`, N x N.
    pub null: SMatrix<f64, N, N>,
    /// Number of retained singular values.
    pub rank: usize,
    /// `s_max / s_min` over all M singular values (infinite when one is zero).
    pub condition: f64,
    /// Smallest singular value.
    pub s_min: f64,
}

/// The pseudoinverse of a matrix without its null-space projector (see
/// [`Svd::range_inverse`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeInverse<const M: usize, const N: usize> {
    /// The (range-damped) pseudoinverse, N x M.
    pub pinv: SMatrix<f64, N, M>,
    /// Number of retained singular values.
    pub rank: usize,
    /// `s_max / s_min` over all M singular values (infinite when one is zero).
    pub condition: f64,
    /// Smallest singular value.
    pub s_min: f64,
}

/// The pair of rows that meet at position `k` of round `r` in a round-robin tournament of
/// `players` rows (`players` even): row `players - 1` stays put while the others turn, so the
/// `players - 1` rounds of `players / 2` disjoint pairs visit every pair exactly once.
#[inline(always)]
pub(super) fn tournament_pair(players: usize, r: usize, k: usize) -> (usize, usize) {
    let m = players - 1;
    if k == 0 {
        (r, m)
    } else {
        ((r + k) % m, (r + m - k) % m)
    }
}

/// Squared Euclidean norm of row `i` of `b`.
#[inline(always)]
fn row_norm2<const M: usize, const N: usize>(b: &[[f64; N]; M], i: usize) -> f64 {
    let mut sum = 0.0;
    for k in 0..N {
        let x = b[i][k];
        sum += x * x;
    }
    sum
}

/// The Jacobi rotation of rows `i` and `j`: `b_i <- c b_i - s b_j`, `b_j <- s b_i + c b_j`,
/// which makes the two rows orthogonal. `gamma` is their inner product before the rotation.
#[derive(Clone, Copy)]
struct Turn {
    i: usize,
    j: usize,
    c: f64,
    s: f64,
    gamma: f64,
}

impl Turn {
    /// No rotation (row indices out of range).
    const NONE: Turn = Turn {
        i: usize::MAX,
        j: usize::MAX,
        c: 1.0,
        s: 0.0,
        gamma: 0.0,
    };

    /// The rotation for rows `i` and `j` of `b` with squared norms `alpha` and `beta`, or
    /// [`Turn::NONE`] when they are already orthogonal to [`ORTHO_EPS`].
    #[inline(always)]
    fn of<const M: usize, const N: usize>(
        b: &[[f64; N]; M],
        i: usize,
        j: usize,
        alpha: f64,
        beta: f64,
    ) -> Turn {
        let mut gamma = 0.0;
        for k in 0..N {
            gamma += b[i][k] * b[j][k];
        }
        if gamma == 0.0 || gamma * gamma <= ORTHO_EPS * ORTHO_EPS * (alpha * beta) {
            return Turn::NONE;
        }
        // The rotation by theta with tan(2 theta) = 2 gamma / (beta - alpha), the smaller of the
        // two solutions: with h = |(beta - alpha, 2 gamma)| and r = |beta - alpha| + h,
        // tan(theta) = sign(beta - alpha) 2 gamma / r and 1 + tan^2 = 2 h / r. Two square roots
        // and one division on the critical path.
        let d = beta - alpha;
        let g2 = 2.0 * gamma;
        let h = ComplexField::sqrt(d * d + g2 * g2);
        let r = d.abs() + h;
        let inv = 1.0 / ComplexField::sqrt(2.0 * h * r);
        let c = r * inv;
        let s = 1.0f64.copysign(d) * g2 * inv;
        if s == 0.0 || !inv.is_finite() {
            // The rotation would be the identity (the pair is orthogonal to the last bit the
            // angle can resolve), or the pair is too small to rotate.
            return Turn::NONE;
        }
        Turn { i, j, c, s, gamma }
    }
}

/// One-sided Jacobi SVD of an M x N matrix with M <= N.
///
/// At most 12 sweeps; each sweep visits every pair of rows once and rotates the pair unless its
/// inner product is below `1e-15` times the product of the two row norms (dimensionless).
pub fn svd<const M: usize, const N: usize>(a: &SMatrix<f64, M, N>) -> Svd<M, N> {
    // Rows as contiguous arrays: the rotations and inner products then run over adjacent memory.
    let mut b = [[0.0f64; N]; M];
    for (i, row) in b.iter_mut().enumerate() {
        for (k, x) in row.iter_mut().enumerate() {
            *x = a[(i, k)];
        }
    }
    let mut g = [[0.0f64; M]; M];
    for (i, row) in g.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    orthogonalise_rows(&mut b, &mut g);
    factors(&b, &g)
}

/// The sweeps of [`svd`]: the rows of `b` (M x N) rotated in pairs, in round-robin order, until
/// every pair is orthogonal to [`ORTHO_EPS`] (at most [`MAX_SWEEPS`] sweeps), each rotation
/// applied to the rows of `g` (M x M) too, so that `b = g a` keeps holding for the matrix `a`
/// they started from (`b = a`, `g = I`).
#[inline(always)]
fn orthogonalise_rows<const M: usize, const N: usize>(
    b: &mut [[f64; N]; M],
    g: &mut [[f64; M]; M],
) {
    // An odd number of rows plays with a bye: pairs with the phantom row M are skipped.
    let players = M + (M & 1);
    let mut norm2 = [0.0; M];
    for _ in 0..MAX_SWEEPS {
        // Squared row norms, fresh each sweep and carried through each rotation below.
        for (i, n) in norm2.iter_mut().enumerate() {
            *n = row_norm2(b, i);
        }
        let mut rotated = false;
        for r in 0..players.saturating_sub(1) {
            // First the angles of the round's disjoint pairs, which are independent of each
            // other (the processor overlaps their square roots and divisions), then the
            // rotations. The result is the same as rotating each pair right after its angle.
            let mut turns = [Turn::NONE; M];
            for (k, turn) in turns.iter_mut().enumerate().take(players / 2) {
                let (p, q) = tournament_pair(players, r, k);
                if p < M && q < M {
                    let (i, j) = (p.min(q), p.max(q));
                    *turn = Turn::of(b, i, j, norm2[i], norm2[j]);
                }
            }
            for turn in turns.iter().take(players / 2) {
                let Turn { i, j, c, s, gamma } = *turn;
                if i >= M || j >= M {
                    continue;
                }
                rotated = true;
                for k in 0..N {
                    let bi = b[i][k];
                    let bj = b[j][k];
                    b[i][k] = c * bi - s * bj;
                    b[j][k] = s * bi + c * bj;
                }
                for k in 0..M {
                    let gi = g[i][k];
                    let gj = g[j][k];
                    g[i][k] = c * gi - s * gj;
                    g[j][k] = s * gi + c * gj;
                }
                // The rotation zeroes gamma and moves t gamma = s gamma / c from row i's squared
                // norm to row j's; the form below, |c b_i - s b_j|^2 - alpha, needs no division.
                let (alpha, beta) = (norm2[i], norm2[j]);
                let moved = (s * s) * (beta - alpha) - 2.0 * (c * s) * gamma;
                norm2[i] = alpha + moved;
                norm2[j] = beta - moved;
            }
        }
        if !rotated {
            break;
        }
    }
}

/// The factors of [`svd`] from `b = g a` with orthogonal rows (see
/// [`orthogonalise_rows`]): `a = g^T b`, row `k` of `b` is `s_k v_k^T`, and the singular values
/// are sorted in descending order with their vectors.
#[inline(always)]
fn factors<const M: usize, const N: usize>(b: &[[f64; N]; M], g: &[[f64; M]; M]) -> Svd<M, N> {
    // Now b = G a has orthogonal rows: row k = s_k v_k^T, and a = G^T b.
    let mut norms = [0.0; M];
    for (i, n) in norms.iter_mut().enumerate() {
        *n = ComplexField::sqrt(row_norm2(b, i));
    }
    // Sort indices by descending singular value (insertion sort: M is tiny).
    let mut order = [0usize; M];
    for (k, o) in order.iter_mut().enumerate() {
        *o = k;
    }
    for k in 1..M {
        let mut m = k;
        while m > 0 && norms[order[m - 1]] < norms[order[m]] {
            order.swap(m - 1, m);
            m -= 1;
        }
    }
    let mut u = SMatrix::<f64, M, M>::zeros();
    let mut s = SVector::<f64, M>::zeros();
    let mut vt = SMatrix::<f64, M, N>::zeros();
    for (dst, &src) in order.iter().enumerate() {
        let sv = norms[src];
        s[dst] = sv;
        for k in 0..M {
            u[(k, dst)] = g[src][k];
        }
        if sv > 0.0 {
            let inv = 1.0 / sv;
            for k in 0..N {
                vt[(dst, k)] = b[src][k] * inv;
            }
        }
    }
    Svd { u, s, vt }
}

impl<const M: usize, const N: usize> Svd<M, N> {
    /// The number of singular values above `rank_tolerance * s_max` (and above zero): the
    /// retained directions, which are the first `rank` rows of [`Svd::vt`].
    pub fn rank(&self, rank_tolerance: f64) -> usize {
        let cut = rank_tolerance * if M > 0 { self.s[0] } else { 0.0 };
        (0..M)
            .take_while(|&k| self.s[k] > cut && self.s[k] > 0.0)
            .count()
    }

    /// The pseudoinverse (damped in the range space only), its rank and the condition number,
    /// without the null-space projector (for callers that only solve).
    pub fn range_inverse(&self, cfg: &PinvConfig) -> RangeInverse<M, N> {
        let s_max = if M > 0 { self.s[0] } else { 0.0 };
        let s_min = if M > 0 { self.s[M - 1] } else { 0.0 };
        let rank = self.rank(cfg.rank_tolerance);
        let lambda2 = cfg.damping * cfg.damping;
        let mut pinv = SMatrix::<f64, N, M>::zeros();
        for k in 0..rank {
            let sv = self.s[k];
            let w = sv / (sv * sv + lambda2);
            for r in 0..N {
                let scaled = self.vt[(k, r)] * w;
                for c in 0..M {
                    pinv[(r, c)] += scaled * self.u[(c, k)];
                }
            }
        }
        RangeInverse {
            pinv,
            rank,
            condition: condition(s_max, s_min),
            s_min,
        }
    }

    /// The range inverse damped by `cfg.damping` and, above the condition `cap`, on the schedule
    /// of [`condition_damping`] on top of it, with the whole damping `lambda^2` it used (the
    /// inverse's gain is at most [`damped_gain_bound`](super::damped_gain_bound) of
    /// `s_min^2 + lambda^2`).
    pub fn scheduled_range_inverse(&self, cfg: &PinvConfig, cap: f64) -> (RangeInverse<M, N>, f64) {
        let (s_max, s_min) = if M > 0 {
            (self.s[0], self.s[M - 1])
        } else {
            (0.0, 0.0)
        };
        let lambda2 =
            cfg.damping * cfg.damping + condition_damping(s_max * s_max, s_min * s_min, cap);
        let inverse = self.range_inverse(&PinvConfig {
            damping: ComplexField::sqrt(lambda2),
            ..*cfg
        });
        (inverse, lambda2)
    }

    /// `v` projected onto the null space of the retained directions, `(I - V_r V_r^T) v`,
    /// without forming the N x N projector.
    pub fn project_null(&self, rank: usize, v: &SVector<f64, N>) -> SVector<f64, N> {
        let mut out = *v;
        for k in 0..rank.min(M) {
            let row = self.vt.row(k);
            let along = row.dot(&v.transpose());
            out -= row.transpose() * along;
        }
        out
    }

    /// The pseudoinverse (damped in the range space only), the undamped rank-truncated
    /// null-space projector and the condition number.
    pub fn pinv(&self, cfg: &PinvConfig) -> Pinv<M, N> {
        let RangeInverse {
            pinv,
            rank,
            condition,
            s_min,
        } = self.range_inverse(cfg);
        let mut null = SMatrix::<f64, N, N>::identity();
        for k in 0..rank {
            for r in 0..N {
                let vr = self.vt[(k, r)];
                // The projector is symmetric: form the upper triangle and mirror it.
                for c in r..N {
                    let x = null[(r, c)] - vr * self.vt[(k, c)];
                    null[(r, c)] = x;
                    null[(c, r)] = x;
                }
            }
        }
        Pinv {
            pinv,
            null,
            rank,
            condition,
            s_min,
        }
    }
}

/// `s_max / s_min`, infinite when `s_min` is zero.
fn condition(s_max: f64, s_min: f64) -> f64 {
    if s_min > 0.0 {
        s_max / s_min
    } else {
        f64::INFINITY
    }
}

/// Convenience: the SVD-based pseudoinverse and projector of `a`.
pub fn pinv<const M: usize, const N: usize>(
    a: &SMatrix<f64, M, N>,
    cfg: &PinvConfig,
) -> Pinv<M, N> {
    svd(a).pinv(cfg)
}
