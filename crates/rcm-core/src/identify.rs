//! Tool load identification: the payload's mass, its centre of mass and the sensor's force and
//! moment bias, by linear least squares over still samples at several orientations.
//!
//! With `u_k = R_k^T g / |g|` the unit gravity direction in the sensor frame at sample `k`, and
//! the wrench convention of [`crate::wrench`], the readings are
//!
//! ```text
//! F_k = w u_k + b_f                 w = m |g|        (N)
//! T_k = q x u_k + b_t = -[u_k]x q + b_t,   q = m |g| c   (N m)
//! ```
//!
//! Both are linear: in `(w, b_f)` (4 unknowns) and in `(q, b_t)` (6 unknowns). The normal
//! equations are accumulated in fixed-size 4 x 4 and 6 x 6 matrices (no allocation, one pass over
//! the samples) and solved by a symmetric eigendecomposition, which also gives the excitation
//! check: when the smallest eigenvalue of a normal matrix is below [`MIN_EXCITATION`] times its
//! largest, the orientations do not separate the parameters (all samples at one orientation, or
//! gravity directions on one line) and the identification is refused with
//! [`CoreError::Singular`]. Working with the unit direction `u_k` keeps both blocks of each
//! normal matrix of order one, so the ratio measures the geometry, not the units.
//!
//! Separating the force bias from the mass needs at least two gravity directions; separating the
//! moment bias from the centre of mass needs at least three whose tips are not on one line.
//! Six or more orientations spread over the sphere (e.g. sensor z up, down and four tilts) are
//! the practical minimum.

use nalgebra::{ComplexField, Matrix3, Matrix4, Matrix6, SymmetricEigen, UnitQuaternion, Vector3};
use nalgebra::{Vector4, Vector6};

use crate::chain::Inertia;
use crate::error::CoreError;
use crate::wrench::Wrench;

/// Smallest accepted ratio of the smallest to the largest eigenvalue of a normal matrix
/// (the inverse of its condition number, the square of the design matrix's). 1e-4 keeps the
/// noise gain of the solution below about 100.
pub const MIN_EXCITATION: f64 = 1e-4;

/// Below this weight, N, the centre of mass is not observable and is reported as zero
/// (a tenth of the force resolution of a Mini45-class load cell).
pub const MIN_WEIGHT: f64 = 0.0125;

/// The identified tool load and the fit's residuals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolLoad {
    /// Payload mass, kg.
    pub mass: f64,
    /// Payload centre of mass in the sensor frame, m.
    pub com: Vector3<f64>,
    /// Force bias of the sensor, sensor frame, N.
    pub force_bias: Vector3<f64>,
    /// Moment bias of the sensor, sensor frame, N m.
    pub torque_bias: Vector3<f64>,
    /// Root mean square over the samples of the norm of the force residual, N.
    pub force_rms: f64,
    /// Root mean square over the samples of the norm of the moment residual, N m.
    pub torque_rms: f64,
}

impl ToolLoad {
    /// The payload as a rigid body in the sensor frame: the mass and centre of mass, with no
    /// rotational inertia (the identification cannot see it).
    pub fn payload(&self) -> Inertia {
        Inertia {
            mass: self.mass,
            com: self.com,
            inertia: Matrix3::zeros(),
        }
    }

    /// The sensor's bias as a wrench, sensor frame, moments about the sensor origin.
    pub fn bias(&self) -> Wrench {
        Wrench {
            force: self.force_bias,
            torque: self.torque_bias,
        }
    }
}

/// The skew-symmetric cross-product matrix: `skew(a) * b = a x b`.
fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Defines a solver for a symmetric positive semi-definite system of one fixed size that first
/// checks the excitation (the eigenvalue ratio against [`MIN_EXCITATION`]), then solves by the
/// eigendecomposition: `x = V diag(1 / lambda) V^T r`.
macro_rules! solve_checked {
    ($name:ident, $mat:ty, $vec:ty) => {
        fn $name(n: $mat, r: $vec) -> Result<$vec, CoreError> {
            let eig =
                SymmetricEigen::try_new(n, f64::EPSILON, 10_000).ok_or(CoreError::Singular)?;
            if !eig.eigenvalues.iter().all(|l| l.is_finite()) {
                return Err(CoreError::NonFinite("tool load normal equations"));
            }
            let max = eig.eigenvalues.iter().fold(0.0f64, |m, l| m.max(l.abs()));
            let min = eig.eigenvalues.iter().fold(f64::INFINITY, |m, &l| m.min(l));
            if !(max > 0.0 && min >= MIN_EXCITATION * max) {
                return Err(CoreError::Singular);
            }
            let mut y = eig.eigenvectors.transpose() * r;
            for (yi, li) in y.iter_mut().zip(eig.eigenvalues.iter()) {
                *yi /= *li;
            }
            let x = eig.eigenvectors * y;
            if x.iter().all(|c| c.is_finite()) {
                Ok(x)
            } else {
                Err(CoreError::NonFinite("tool load solution"))
            }
        }
    };
}

solve_checked!(solve_checked4, Matrix4<f64>, Vector4<f64>);
solve_checked!(solve_checked6, Matrix6<f64>, Vector6<f64>);

/// Identifies the tool load from still samples `(r_world_sensor, measured)`: the sensor's
/// rotation in the world (maps sensor to world coordinates) and its reading (sensor frame, ATI
/// convention, moments about the sensor origin, N and N m). `gravity_world` in m/s^2.
///
/// # Errors
/// - [`CoreError::NonFinite`] if a sample or gravity holds a NaN or an infinity, or the
///   readings are so large (beyond about 1e150) that the normal equations overflow;
/// - [`CoreError::InvalidParameter`] if gravity is zero, or the identified mass is negative by
///   more than [`MIN_WEIGHT`] (a sign error in gravity or in the sensor convention);
/// - [`CoreError::Singular`] if there are no samples or their orientations do not excite every
///   parameter (see [`MIN_EXCITATION`]).
pub fn identify_tool_load(
    samples: &[(UnitQuaternion<f64>, Wrench)],
    gravity_world: &Vector3<f64>,
) -> Result<ToolLoad, CoreError> {
    if !gravity_world.iter().all(|g| g.is_finite()) {
        return Err(CoreError::NonFinite("gravity_world"));
    }
    let g_norm = gravity_world.norm();
    if !(g_norm > 0.0 && g_norm.is_finite()) {
        return Err(CoreError::InvalidParameter("gravity_world"));
    }
    if samples.is_empty() {
        return Err(CoreError::Singular);
    }
    let g_unit = gravity_world / g_norm;

    let mut n_f = Matrix4::<f64>::zeros();
    let mut r_f = Vector4::<f64>::zeros();
    let mut n_t = Matrix6::<f64>::zeros();
    let mut r_t = Vector6::<f64>::zeros();
    for (r, w) in samples {
        let q_finite = r.coords.iter().all(|c| c.is_finite());
        if !(q_finite && w.is_finite()) {
            return Err(CoreError::NonFinite("tool load sample"));
        }
        let u = r.inverse_transform_vector(&g_unit);
        // Force rows: [u I] (3 x 4) times (w, b_f).
        let mut a_f = nalgebra::SMatrix::<f64, 3, 4>::zeros();
        a_f.fixed_view_mut::<3, 1>(0, 0).copy_from(&u);
        a_f.fixed_view_mut::<3, 3>(0, 1)
            .copy_from(&Matrix3::identity());
        n_f += a_f.transpose() * a_f;
        r_f += a_f.transpose() * w.force;
        // Moment rows: [-skew(u) I] (3 x 6) times (q, b_t).
        let mut a_t = nalgebra::SMatrix::<f64, 3, 6>::zeros();
        a_t.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(&u)));
        a_t.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        n_t += a_t.transpose() * a_t;
        r_t += a_t.transpose() * w.torque;
    }

    let x_f = solve_checked4(n_f, r_f)?;
    let x_t = solve_checked6(n_t, r_t)?;
    let weight = x_f[0];
    let force_bias = Vector3::new(x_f[1], x_f[2], x_f[3]);
    let q = Vector3::new(x_t[0], x_t[1], x_t[2]);
    let torque_bias = Vector3::new(x_t[3], x_t[4], x_t[5]);
    if weight < -MIN_WEIGHT {
        return Err(CoreError::InvalidParameter("identified mass is negative"));
    }
    let com = if weight > MIN_WEIGHT {
        q / weight
    } else {
        Vector3::zeros()
    };

    let mut sum_f = 0.0;
    let mut sum_t = 0.0;
    for (r, w) in samples {
        let u = r.inverse_transform_vector(&g_unit);
        let ef = w.force - (u * weight + force_bias);
        let et = w.torque - (q.cross(&u) + torque_bias);
        sum_f += ef.norm_squared();
        sum_t += et.norm_squared();
    }
    let k = samples.len() as f64;
    Ok(ToolLoad {
        mass: weight / g_norm,
        com,
        force_bias,
        torque_bias,
        force_rms: ComplexField::sqrt(sum_f / k),
        torque_rms: ComplexField::sqrt(sum_t / k),
    })
}
