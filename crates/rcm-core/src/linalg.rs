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
//!
//! Beside them: the eigenvalues of a symmetric matrix (all of them by Jacobi rotations, or the
//! two extreme ones by Householder reduction and Laguerre's iteration), the Gram-matrix solver
//! the servo law inverts `J_t N_c` with (a Cholesky factorisation, damped on a schedule of the
//! condition), `B^T A^-1 B` for a symmetric positive definite `A`, and the square root of a
//! 2 x 2 one.
//!
//! ## Code map
//! - `svd`: [`svd`](fn@svd), [`Svd`] and what it gives: [`Pinv`], [`RangeInverse`], [`pinv`].
//! - `eigen`: [`sym_eigenvalues`] by Jacobi rotations, and the exact power-of-two scaling both
//!   eigenvalue routines share.
//! - `extreme`: [`sym_extreme_eigenvalues`] by Householder reduction and Laguerre's iteration.
//! - `damping`: the damping schedule of damped least squares ([`condition_damping`]) and the
//!   bound on the damped inverse's gain ([`damped_gain_bound`]).
//! - `gram`: the Cholesky solves: [`GramSolver`], [`spd_congruence_inverse`], and
//!   [`spd_sqrt2`].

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

mod damping;
mod eigen;
mod extreme;
mod gram;
mod svd;

pub use damping::{condition_damping, damped_gain_bound};
pub use eigen::sym_eigenvalues;
pub use extreme::sym_extreme_eigenvalues;
pub use gram::{GramSolver, spd_congruence_inverse, spd_congruence_inverse_lower, spd_sqrt2};
pub use svd::{Pinv, PinvConfig, RangeInverse, Svd, pinv, svd};
