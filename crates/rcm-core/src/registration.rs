//! Registering the trocar (the RCM) at run time.
//!
//! - At the current insertion point: the surgeon has put the scope through the port; the trocar
//!   is the shaft point `depth` before the tip, and the registered axis is the current shaft.
//! - By pivot calibration: while the scope is pivoted in the port, the shaft axes all pass near
//!   the trocar. The registered point is the one closest, in least squares, to every axis seen:
//!   it minimises `sum_k |(I - z_k z_k^T)(p - o_k)|^2`, whose normal equations are
//!   `sum_k (I - z_k z_k^T) p = sum_k (I - z_k z_k^T) o_k`. Axes that are all parallel do not
//!   fix the point along them: the accumulated matrix is then singular and the fit is refused.

use crate::error::CoreError;
use crate::rcm::{Shaft, Trocar};
use nalgebra::{Matrix3, SymmetricEigen, Unit, Vector3};

/// The trocar at the current insertion point: `depth` (m) before the tip along the shaft.
pub fn at_insertion(shaft: &Shaft, depth: f64) -> Result<Trocar, CoreError> {
    if !(depth.is_finite() && depth > 0.0) {
        return Err(CoreError::InvalidParameter("registration depth"));
    }
    Ok(Trocar {
        point: shaft.tip - shaft.z * depth,
        axis: Unit::new_normalize(shaft.z),
    })
}

/// Accumulates shaft axes for a pivot calibration, in fixed space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PivotCalibration {
    a: Matrix3<f64>,
    b: Vector3<f64>,
    axis_sum: Vector3<f64>,
    count: usize,
}

impl Default for PivotCalibration {
    fn default() -> Self {
        Self::new()
    }
}

impl PivotCalibration {
    /// An empty calibration.
    pub fn new() -> Self {
        Self {
            a: Matrix3::zeros(),
            b: Vector3::zeros(),
            axis_sum: Vector3::zeros(),
            count: 0,
        }
    }

    /// The accumulated sums as 16 numbers (normal matrix row-major, right-hand side, axis sum,
    /// count), for snapshots.
    pub fn to_array(&self) -> [f64; 16] {
        let mut out = [0.0; 16];
        out[..9].copy_from_slice(self.a.transpose().as_slice());
        out[9..12].copy_from_slice(self.b.as_slice());
        out[12..15].copy_from_slice(self.axis_sum.as_slice());
        out[15] = self.count as f64;
        out
    }

    /// The inverse of [`PivotCalibration::to_array`].
    pub fn from_array(v: &[f64; 16]) -> Self {
        Self {
            a: Matrix3::from_row_slice(&v[..9]),
            b: Vector3::new(v[9], v[10], v[11]),
            axis_sum: Vector3::new(v[12], v[13], v[14]),
            count: v[15] as usize,
        }
    }

    /// Number of axes added.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Add the shaft axis of one configuration (ignored if non-finite).
    pub fn add(&mut self, shaft: &Shaft) {
        if !(shaft.origin.iter().all(|x| x.is_finite()) && shaft.z.iter().all(|x| x.is_finite())) {
            return;
        }
        let p = Matrix3::identity() - shaft.z * shaft.z.transpose();
        self.a += p;
        self.b += p * shaft.origin;
        self.axis_sum += shaft.z;
        self.count += 1;
    }

    /// The least-squares trocar point and the mean axis, refused (`Singular`) when the axes seen
    /// span less than `min_spread` rad of pivoting (the smallest eigenvalue of the normal matrix
    /// per axis is about the mean squared pivot angle).
    pub fn solve(&self, min_spread: f64) -> Result<Trocar, CoreError> {
        if self.count < 3 {
            return Err(CoreError::InvalidParameter(
                "pivot calibration needs at least 3 axes",
            ));
        }
        let eig = SymmetricEigen::new(self.a);
        let min = eig.eigenvalues.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        if !(min / self.count as f64 >= min_spread * min_spread) {
            return Err(CoreError::Singular);
        }
        let inv = self.a.try_inverse().ok_or(CoreError::Singular)?;
        let point = inv * self.b;
        let axis = Unit::try_new(self.axis_sum, 1e-9).ok_or(CoreError::Singular)?;
        Ok(Trocar { point, axis })
    }
}
