//! The largest and the smallest eigenvalue of a symmetric matrix without the others:
//! Householder reduction to a tridiagonal matrix, then Laguerre's iteration on its
//! characteristic polynomial from both ends of the spectrum.

use super::eigen::{scale_to_unit, scaled_back, sym_eigenvalues};
use nalgebra::{ComplexField, SMatrix};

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
