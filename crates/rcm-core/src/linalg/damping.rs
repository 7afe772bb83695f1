//! Damped least squares on a schedule: the damping that keeps a damped inverse conditioned no
//! worse than a cap, and the bound on the damped inverse's gain.

use nalgebra::ComplexField;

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
