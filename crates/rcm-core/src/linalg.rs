//! The rank-truncated singular value decomposition of a wide matrix, the pseudoinverse and the
//! null-space projector built from it.
//!
//! The control laws need `J+` and `N = I - J+ J` for 2 x N, 4 x N and 6 x N Jacobians. We compute
//! the SVD by one-sided Jacobi rotations on the rows of the matrix: for an M x N matrix with
//! M <= N this converges in a few sweeps, needs no allocation, has a fixed iteration bound and
//! gives orthonormal right singular vectors to machine precision, which is what makes `J N = 0`
//! and `N N = N` hold.
//!
//! The row pairs of a sweep are visited in round-robin (tournament) order: each round rotates
//! about M/2 disjoint pairs, which do not depend on each other. The round's angles are computed
//! first and applied after, so the processor overlaps their square roots and divisions instead
//! of waiting for one rotation after the other; each angle costs two square roots and one
//! division. For M = 2 a sweep is the single rotation that diagonalises the 2 x 2 Gram matrix;
//! the next sweep only confirms it.
//!
//! - The projector is undamped and rank-truncated: singular values at or below
//!   `rank_tolerance * s_max` count as zero and their directions belong to the null space.
//! - Damping (a damped least-squares factor) is applied only in the range-space term `J+`.
//! - The condition number `s_max / s_min` (over all M singular values, infinite when rank is
//!   lost) is reported so callers can guard it.

use core::any::Any;

use nalgebra::{ComplexField, SMatrix, SVector};

/// `unroll!(N, i => { ... })` runs the block for `i` = 0, 1, ..., N - 1 in order, as a plain
/// `for` loop would, but as up to eight copies with a literal `i` each (a loop beyond eight):
/// for a small N the copies the compiler keeps are straight-line code, and tests on `i` inside
/// them fold away, which a loop over a triangle (`for k in 0..j`) does not get unrolled to.
/// `return` inside the block returns from the enclosing function.
macro_rules! unroll {
    ($n:expr, $i:ident => $body:block) => {{
        unroll!(@copies $n, $i, $body, 0 1 2 3 4 5 6 7);
        for $i in 8..$n $body
    }};
    (@copies $n:expr, $i:ident, $body:block, $($k:literal)*) => {
        $(if $k < $n {
            let $i: usize = $k;
            $body
        })*
    };
}

/// Sweeps after which the Jacobi iteration stops even if not converged (it converges in far
/// fewer for the sizes used here; the bound keeps the step time fixed).
const MAX_SWEEPS: usize = 12;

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

/// The pair of rows that meet at position `k` of round `r` in a round-robin tournament of
/// `players` rows (`players` even): row `players - 1` stays put while the others turn, so the
/// `players - 1` rounds of `players / 2` disjoint pairs visit every pair exactly once.
#[inline(always)]
fn tournament_pair(players: usize, r: usize, k: usize) -> (usize, usize) {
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
    // An odd number of rows plays with a bye: pairs with the phantom row M are skipped.
    let players = M + (M & 1);
    let mut norm2 = [0.0; M];
    for _ in 0..MAX_SWEEPS {
        // Squared row norms, fresh each sweep and carried through each rotation below.
        for (i, n) in norm2.iter_mut().enumerate() {
            *n = row_norm2(&b, i);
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
                    *turn = Turn::of(&b, i, j, norm2[i], norm2[j]);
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
    // Now b = G a has orthogonal rows: row k = s_k v_k^T, and a = G^T b.
    let mut norms = [0.0; M];
    for (i, n) in norms.iter_mut().enumerate() {
        *n = ComplexField::sqrt(row_norm2(&b, i));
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
    /// inverse's gain is at most [`damped_gain_bound`] of `s_min^2 + lambda^2`).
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
/// the same round-robin order as [`svd`]: the angles of a round's disjoint pairs first, then
/// their rotations.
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
fn scale_to_unit<const M: usize>(g: &mut [[f64; M]; M], big: f64, outside: bool) -> Option<i32> {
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
fn scaled_back(v: f64, k: i32) -> f64 {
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

/// Entries of magnitude within `[2^-100, 2^100]` need no scaling in
/// [`sym_extreme_eigenvalues`] for M up to 8: the characteristic polynomial of the tridiagonal
/// form and its first two derivatives, products of up to M factors of about the matrix's norm,
/// neither overflow nor, down to `eps` times the norm, underflow.
const EXTREME_SAFE_MIN: f64 = f64::from_bits((1023 - 100) << 52);
const EXTREME_SAFE_MAX: f64 = f64::from_bits((1023 + 100) << 52);

/// Laguerre iterations after which [`sym_extreme_eigenvalues`] stops even if not converged (it
/// stops after 3 on the servo law's Gram matrices; the bound keeps the step time fixed).
const MAX_LAGUERRE: usize = 8;

/// The characteristic polynomial `p(x) = det(T - x I)` of the symmetric tridiagonal matrix `T`
/// with diagonal `d` and squared off-diagonal `e2` (`e2[k]` between rows `k` and `k + 1`), and
/// its first two derivatives, by the three-term recurrence of its leading minors, at two points
/// at once (the same operations on both, which the compiler may pair in vector registers).
#[inline(always)]
fn tridiagonal_poly<const M: usize>(d: &[f64; M], e2: &[f64; M], x: [f64; 2]) -> [[f64; 2]; 3] {
    let mut p0 = [1.0; 2];
    let mut p1 = [d[0] - x[0], d[0] - x[1]];
    let mut dp0 = [0.0; 2];
    let mut dp1 = [-1.0; 2];
    let mut ddp0 = [0.0; 2];
    let mut ddp1 = [0.0; 2];
    unroll!(M, k => {
        if k > 0 {
            let e = e2[k - 1];
            for j in 0..2 {
                let t = d[k] - x[j];
                let p = t * p1[j] - e * p0[j];
                let dp = t * dp1[j] - p1[j] - e * dp0[j];
                let ddp = t * ddp1[j] - 2.0 * dp1[j] - e * ddp0[j];
                (p0[j], p1[j]) = (p1[j], p);
                (dp0[j], dp1[j]) = (dp1[j], dp);
                (ddp0[j], ddp1[j]) = (ddp1[j], ddp);
            }
        }
    });
    [p1, dp1, ddp1]
}

/// Whether `sign[j] (T - x[j] I)` is positive definite (every leading minor positive), for the
/// tridiagonal `T` of [`tridiagonal_poly`] and each `sign[j]` 1 or -1: whether `x[j]` lies below
/// (above) every eigenvalue of `T`, up to rounding of the order of `eps |T|`.
#[inline(always)]
fn tridiagonal_definite<const M: usize>(
    d: &[f64; M],
    e2: &[f64; M],
    x: [f64; 2],
    sign: [f64; 2],
) -> [bool; 2] {
    let mut p0 = [1.0; 2];
    let mut p1 = [sign[0] * (d[0] - x[0]), sign[1] * (d[0] - x[1])];
    let mut definite = [p1[0] > 0.0, p1[1] > 0.0];
    unroll!(M, k => {
        if k > 0 {
            for j in 0..2 {
                let p = sign[j] * (d[k] - x[j]) * p1[j] - e2[k - 1] * p0[j];
                (p0[j], p1[j]) = (p1[j], p);
                definite[j] &= p > 0.0;
            }
        }
    });
    definite
}

/// Laguerre's step `n p / (p' + sign(p') sqrt((n - 1)((n - 1) p'^2 - n p p'')))` toward the
/// root of a degree-`n` polynomial with only real roots nearest to `x`, from `p(x)` and its
/// derivatives: from outside the roots' span it moves toward the extreme root and never past it
/// (in exact arithmetic), converging cubically. Not finite where `p` and `p'` both vanish.
#[inline(always)]
fn laguerre_step(n: f64, p: f64, dp: f64, ddp: f64) -> f64 {
    let disc = (n - 1.0) * ((n - 1.0) * dp * dp - n * p * ddp);
    let root = ComplexField::sqrt(disc.max(0.0));
    n * p / (dp + root.copysign(dp))
}

/// Householder reduction of the symmetric `g` (both triangles filled) to tridiagonal form, in
/// place: the diagonal `d`, the squared off-diagonal `e2` and its magnitudes `off` (`[k]`
/// between rows `k` and `k + 1`).
#[inline(always)]
fn tridiagonalize<const M: usize>(g: &mut [[f64; M]; M]) -> ([f64; M], [f64; M], [f64; M]) {
    // Householder reduction: the reflection `I - beta v v^T` of column `k` below its
    // subdiagonal entry onto that entry, applied to the trailing block from both sides as the
    // rank-two update `B - v w^T - w v^T`, `w = p - (beta v^T p / 2) v`, `p = beta B v`. The
    // subdiagonal becomes `-sign(x_0) |x|`; only its square and its size are kept.
    let mut e2 = [0.0f64; M];
    let mut off = [0.0f64; M];
    unroll!(M, k => {
        if k + 1 < M {
            let x0 = g[k + 1][k];
            let mut rest = 0.0;
            unroll!(M, i => {
                if i > k + 1 {
                    rest += g[i][k] * g[i][k];
                }
            });
            let norm2 = x0 * x0 + rest;
            if rest > 0.0 {
                let norm = ComplexField::sqrt(norm2);
                let mut v = [0.0f64; M];
                unroll!(M, i => {
                    if i > k + 1 {
                        v[i] = g[i][k];
                    }
                });
                v[k + 1] = x0 + norm.copysign(x0);
                let beta = 1.0 / (norm * (norm + x0.abs()));
                let mut p = [0.0f64; M];
                let mut vp = 0.0;
                unroll!(M, i => {
                    if i > k {
                        let mut sum = 0.0;
                        unroll!(M, j => {
                            if j > k {
                                sum += g[i][j] * v[j];
                            }
                        });
                        p[i] = beta * sum;
                        vp += v[i] * p[i];
                    }
                });
                let half = 0.5 * beta * vp;
                let mut w = [0.0f64; M];
                unroll!(M, i => {
                    if i > k {
                        w[i] = p[i] - half * v[i];
                    }
                });
                unroll!(M, i => {
                    if i > k {
                        unroll!(M, j => {
                            if j > k && j <= i {
                                g[i][j] -= v[i] * w[j] + w[i] * v[j];
                                g[j][i] = g[i][j];
                            }
                        });
                    }
                });
                off[k] = norm;
            } else {
                off[k] = x0.abs();
            }
            e2[k] = norm2;
        }
    });
    (core::array::from_fn(|k| g[k][k]), e2, off)
}

/// The smallest and the largest eigenvalue of the tridiagonal `T` (diagonal `d`, squared
/// off-diagonal `e2`, its magnitudes `off`) of `A - mu I`, by Laguerre's iteration from both
/// ends of the spectrum (see [`sym_extreme_eigenvalues`]); `None` when either has not stopped
/// after [`MAX_LAGUERRE`] steps.
#[inline(always)]
fn laguerre_extremes<const M: usize>(
    d: &[f64; M],
    e2: &[f64; M],
    off: &[f64; M],
    mu: f64,
) -> Option<(f64, f64)> {
    // Gershgorin's bounds on the spectrum of `T`.
    let (mut floor, mut ceiling) = (f64::INFINITY, f64::NEG_INFINITY);
    unroll!(M, k => {
        let radius = off[k] + if k > 0 { off[k - 1] } else { 0.0 };
        floor = floor.min(d[k] - radius);
        ceiling = ceiling.max(d[k] + radius);
    });
    let tol = f64::EPSILON * floor.abs().max(ceiling.abs());
    // A positive definite `A` (every leading minor of `T + mu I` positive) starts its
    // smallest value at 0 (`-mu` for `T`), a bound much nearer than Gershgorin's.
    let mut start = floor;
    if floor < -mu && tridiagonal_definite(d, e2, [-mu, ceiling], [1.0, -1.0])[0] {
        start = -mu;
    }
    // Converging cubically, an iterate whose step was shorter than `near` is within rounding
    // of its eigenvalue: a cheaper test than another step certifies it (an eigenvalue within
    // `tol` beyond it, where `T - x I` is no longer definite).
    let near = 1e-4 * floor.abs().max(ceiling.abs());
    let n = M as f64;
    // Lane 0 moves up from below the spectrum to its smallest value, lane 1 down from above;
    // each iterate stays within Gershgorin's bounds, so that a step that is not finite, or
    // rounding where `p` and `p'` nearly vanish together, cannot take it out of the span.
    let dir = [1.0, -1.0];
    let mut x = [start, ceiling];
    let mut done = [false; 2];
    for _ in 0..MAX_LAGUERRE {
        let [p, dp, ddp] = tridiagonal_poly(d, e2, x);
        let mut step = [0.0; 2];
        let mut certify = false;
        for j in 0..2 {
            let next = x[j] - laguerre_step(n, p[j], dp[j], ddp[j]);
            step[j] = dir[j] * (next - x[j]);
            if !done[j] {
                done[j] = !(step[j] > tol);
                if step[j] > 0.0 && next >= floor && next <= ceiling {
                    x[j] = next;
                }
                certify |= !done[j] && step[j] < near;
            }
        }
        if certify {
            let probe = [x[0] + tol, x[1] - tol];
            let definite = tridiagonal_definite(d, e2, probe, dir);
            for j in 0..2 {
                if !done[j] && step[j] < near {
                    done[j] = !definite[j];
                }
            }
        }
        if done[0] && done[1] {
            break;
        }
    }
    (done[0] && done[1]).then_some((x[0], x[1]))
}

/// The largest and the smallest eigenvalue of a symmetric M x M matrix (only its upper triangle
/// is read), `(l_max, l_min)`, without the others: Householder reduction of `A - mu I` (`mu` the
/// mean of the diagonal) to a tridiagonal `T`, then Laguerre's iteration on `det(T - x I)` from a
/// bound below the spectrum (Gershgorin's, or `-mu` when `A` is positive definite) and one above
/// it (Gershgorin's), each moving monotonically toward its extreme eigenvalue; the two run side
/// by side, two or three steps each on the servo law's Gram matrices.
///
/// The reduction is backward stable and the recurrence for `det(T - x I)` too, so each value is
/// within a few `eps |A|` of an eigenvalue of `A`, as from [`sym_eigenvalues`] (the two differ by
/// rounding): a small eigenvalue of an ill-conditioned matrix has this absolute error, not a
/// small relative one. An iteration stops when its step is no longer than `eps |T|` (Gershgorin's
/// larger bound), would not move toward its eigenvalue (rounding at the root), or, once a step
/// was shorter than `1e-4 |T|`, when `T - (x +- eps |T|) I` is no longer definite (an eigenvalue
/// within `eps |T|`). Where an extreme eigenvalue is multiple, or clustered to within about
/// `1e-3 |T|`, Laguerre's iteration converges only linearly; if either has not stopped after
/// 8 steps the values are [`sym_eigenvalues`]' instead.
///
/// A matrix whose largest entry lies outside `[2^-100, 2^100]` (any, for M above 8) is scaled by
/// a power of two first (exactly) and its values scaled back, so that no product overflows or
/// underflows; a value beyond the range of `f64` comes back infinite. A matrix with a non-finite
/// entry has no eigenvalues to compute: the result is `(+inf, -inf)`, the widest bounds (no
/// NaN), as from [`sym_eigenvalues`]. An empty matrix gives `(0, 0)`.
pub fn sym_extreme_eigenvalues<const M: usize>(a: &SMatrix<f64, M, M>) -> (f64, f64) {
    if M == 0 {
        return (0.0, 0.0);
    }
    let mut g = [[0.0f64; M]; M];
    let mut finite = true;
    let mut big = [0.0f64; 4];
    unroll!(M, i => {
        unroll!(M, k => {
            if k >= i {
                let x = a[(i, k)];
                g[i][k] = x;
                g[k][i] = x;
                finite &= x.is_finite();
                big[k % 4] = big[k % 4].max(x.abs());
            }
        });
    });
    if !finite {
        return (f64::INFINITY, f64::NEG_INFINITY);
    }
    let big = big[0].max(big[1]).max(big[2].max(big[3]));
    let scale = scale_to_unit(
        &mut g,
        big,
        M > 8 || !(EXTREME_SAFE_MIN..=EXTREME_SAFE_MAX).contains(&big),
    );
    // The reduction works on `A - mu I`, `mu` the mean of the diagonal: its rounding is of
    // the order of `eps |A - mu I|` rather than `eps |A|`, which for a tight cluster of
    // eigenvalues (a multiple of the identity, nearly) is much less.
    let mut mu = 0.0;
    unroll!(M, k => {
        mu += g[k][k];
    });
    mu *= 1.0 / M as f64;
    unroll!(M, k => {
        g[k][k] -= mu;
    });
    let (d, e2, off) = tridiagonalize(&mut g);
    let Some((mut lo, mut hi)) = laguerre_extremes(&d, &e2, &off, mu) else {
        // Linear convergence at a multiple or tightly clustered extreme eigenvalue: all of them
        // by Jacobi instead.
        let values = sym_eigenvalues(a);
        return (values[0], values[M - 1]);
    };
    lo += mu;
    hi += mu;
    if let Some(k) = scale {
        lo = scaled_back(lo, k);
        hi = scaled_back(hi, k);
    }
    (hi, lo)
}

/// The damping `lambda^2` of damped least squares on a schedule that keeps the damped inverse
/// of a matrix `A` conditioned no worse than `cap`, from the largest and smallest eigenvalues of
/// its Gram matrix (the squares of `A`'s extreme singular values): zero while
/// `s_max / s_min <= cap`, then `s_max^2 / cap^2 - s_min^2`, so that the damped system's smallest
/// eigenvalue `s_min^2 + lambda^2` stays at `s_max^2 / cap^2` (a computed `l_min` below zero,
/// rounding at a rank loss, is damped up to it too) and its condition at
/// `sqrt((s_max^2 + lambda^2) / (s_min^2 + lambda^2)) <= sqrt(cap^2 + 1)`. Continuous in
/// `s_min`, it grows smoothly from zero as `A` nears a rank loss and is largest at the rank loss
/// itself. Zero for an infinite `cap`, or a non-finite `l_max`.
pub fn condition_damping(l_max: f64, l_min: f64, cap: f64) -> f64 {
    let floor = l_max / (cap * cap);
    if floor.is_finite() && l_min < floor {
        floor - l_min
    } else {
        0.0
    }
}

/// The bound `GAIN_MARGIN / sqrt(smallest)` on the gain `s / (s^2 + lambda^2)` of a damped
/// inverse over every singular value `s`, from the damped system's smallest eigenvalue
/// `smallest = s_min^2 + lambda^2` (`s / (s^2 + lambda^2) <= 1 / sqrt(s^2 + lambda^2)`);
/// infinite where that is not a positive number.
pub fn damped_gain_bound(smallest: f64) -> f64 {
    let gain = GAIN_MARGIN / ComplexField::sqrt(smallest);
    if gain.is_finite() {
        gain
    } else {
        f64::INFINITY
    }
}

/// The margin of [`damped_gain_bound`] for the rounding of the smallest eigenvalue.
const GAIN_MARGIN: f64 = 1.01;

/// Solves through the Gram matrix `G = A A^T` of a wide matrix `A` (M x N, M <= N) of full row
/// rank: `A+ b = A^T G^-1 b`, with `G^-1` applied by its Cholesky factor, and the condition
/// number `s_max / s_min` of `A` from the eigenvalues of `G` (the squares of the singular values
/// of `A`).
///
/// Forming `G` squares the condition number, so the solution's relative error grows as
/// `eps * condition^2` (about 1e-8 at a condition of 1e4) against `eps * condition` for
/// [`svd`], and a rank-deficient `A` has no solution from [`GramSolver::new`]: its condition is
/// infinite (or beyond `1 / sqrt(eps)`). It serves where `G` is much cheaper to form than `A` is
/// to decompose, and either the condition is guarded well below `1 / sqrt(eps)` or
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

/// Convenience: the SVD-based pseudoinverse and projector of `a`.
pub fn pinv<const M: usize, const N: usize>(
    a: &SMatrix<f64, M, N>,
    cfg: &PinvConfig,
) -> Pinv<M, N> {
    svd(a).pinv(cfg)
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
