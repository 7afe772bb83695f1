//! Checks on single elements: every number finite, moving joints with a usable axis and limits,
//! inertials with a valid mass and tensor.

use nalgebra::{Matrix3, Vector3};
use urdf_rs::JointType;

use crate::chain::{is_moving, joint_type_name};
use crate::error::ModelError;
use crate::raw::RawDoc;

/// Shortest axis length accepted as non-zero, before normalisation.
const MIN_AXIS_NORM: f64 = 1e-9;

fn pose_is_finite(origin: &urdf_rs::Pose) -> bool {
    origin
        .xyz
        .iter()
        .chain(origin.rpy.iter())
        .all(|v| v.is_finite())
}

/// The inertia tensor of a URDF `<inertia>`, in the inertial frame.
pub(crate) fn tensor(i: &urdf_rs::Inertia) -> Matrix3<f64> {
    Matrix3::new(
        i.ixx, i.ixy, i.ixz, //
        i.ixy, i.iyy, i.iyz, //
        i.ixz, i.iyz, i.izz,
    )
}

/// Sylvester's criterion on a symmetric 3 x 3 matrix: strictly positive leading minors, or, if
/// `semi`, positive semidefinite by its eigenvalues.
fn is_positive_definite(m: &Matrix3<f64>, semi: bool) -> bool {
    if semi {
        let eig = m.symmetric_eigenvalues();
        let scale = m.abs().max().max(f64::MIN_POSITIVE);
        return eig.iter().all(|&e| e >= -1e-12 * scale);
    }
    let m1 = m[(0, 0)];
    let m2 = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    let m3 = m.determinant();
    m1 > 0.0 && m2 > 0.0 && m3 > 0.0
}

pub(crate) fn check_joint(joint: &urdf_rs::Joint, raw: &RawDoc) -> Result<(), ModelError> {
    let line = raw.joint_line(&joint.name);
    let name = || joint.name.clone();
    match joint.joint_type {
        JointType::Floating | JointType::Planar | JointType::Spherical => {
            return Err(ModelError::UnsupportedJointType {
                joint: name(),
                kind: joint_type_name(&joint.joint_type).to_owned(),
                line,
            });
        }
        _ => {}
    }
    let non_finite = |field| ModelError::NonFinite {
        element: format!("joint `{}`", joint.name),
        field,
        line,
    };
    if !pose_is_finite(&joint.origin) {
        return Err(non_finite("origin"));
    }
    if !is_moving(&joint.joint_type) {
        return Ok(());
    }
    if !joint.axis.xyz.iter().all(|v| v.is_finite()) {
        return Err(non_finite("axis"));
    }
    if Vector3::from(joint.axis.xyz.0).norm() < MIN_AXIS_NORM {
        return Err(ModelError::ZeroAxis {
            joint: name(),
            line,
        });
    }
    let has_limit = raw.joints.get(&joint.name).is_some_and(|j| j.has_limit);
    let bad = |problem: &str| ModelError::BadLimit {
        joint: name(),
        problem: problem.to_owned(),
        line,
    };
    if !has_limit {
        return Err(bad(
            "a moving joint needs a <limit> with velocity and effort",
        ));
    }
    let limit = &joint.limit;
    if joint.joint_type != JointType::Continuous {
        if !limit.lower.is_finite() || !limit.upper.is_finite() {
            return Err(non_finite("limit lower/upper"));
        }
        if limit.lower > limit.upper {
            return Err(ModelError::InvertedLimits {
                joint: name(),
                lower: limit.lower,
                upper: limit.upper,
                line,
            });
        }
    }
    if !limit.velocity.is_finite() || !limit.effort.is_finite() {
        return Err(non_finite("limit velocity/effort"));
    }
    if limit.velocity <= 0.0 {
        return Err(bad("the velocity limit must be positive"));
    }
    if limit.effort <= 0.0 {
        return Err(bad("the effort limit must be positive"));
    }
    Ok(())
}

pub(crate) fn check_link(
    link: &urdf_rs::Link,
    moved: bool,
    raw: &RawDoc,
) -> Result<(), ModelError> {
    let line = raw.inertial_line(&link.name);
    let has_inertial = raw
        .links
        .get(&link.name)
        .is_some_and(|l| l.inertial_line.is_some());
    if !has_inertial {
        return if moved {
            Err(ModelError::MissingInertial {
                link: link.name.clone(),
                line,
            })
        } else {
            Ok(())
        };
    }
    let inertial = &link.inertial;
    let non_finite = |field| ModelError::NonFinite {
        element: format!("inertial of link `{}`", link.name),
        field,
        line,
    };
    if !pose_is_finite(&inertial.origin) {
        return Err(non_finite("origin"));
    }
    if !inertial.mass.value.is_finite() {
        return Err(non_finite("mass"));
    }
    let t = tensor(&inertial.inertia);
    if !t.iter().all(|v| v.is_finite()) {
        return Err(non_finite("inertia"));
    }
    let mass = inertial.mass.value;
    if mass < 0.0 || (moved && mass <= 0.0) {
        return Err(ModelError::NonPositiveMass {
            link: link.name.clone(),
            mass,
            line,
        });
    }
    if !is_positive_definite(&t, !moved) {
        return Err(ModelError::NotPositiveDefinite {
            link: link.name.clone(),
            line,
        });
    }
    Ok(())
}
