//! # rcm-core
//!
//! The allocation-free mathematics of a robotic endoscope holder that keeps its scope pivoting
//! about the patient's entry point (the remote centre of motion, RCM, at the trocar) by control
//! alone, and yields to the surgeon's touch through a six-axis load cell and a small virtual
//! mass-damper.
//!
//! ## Guarantees
//! - `#![no_std]`, no `alloc`: every buffer has a size fixed at compile time (the number of
//!   joints `N` is a const generic). Tested by a counting global allocator and by building for a
//!   bare-metal target.
//! - No panic on finite input: failures (a non-finite input, a singular configuration beyond the
//!   guard, a joint beyond its limit) come back as [`CoreError`] values or status flags.
//! - Deterministic: every step is a pure function of (state, inputs, parameters) and all
//!   transcendental math goes through `libm` (nalgebra's `libm-force`), so every build of the
//!   workspace gives the same bits. Tested by golden digests.
//! - Units are SI throughout: m, rad, s, kg, N, N m.
//!
//! ## Map
//! - [`chain`]: the robot model (joints, link inertias, tool frames).
//! - [`kinematics`]: forward kinematics, frame Jacobians, `Jdot q_dot`.
//! - [`dynamics`]: RNEA, the mass matrix (CRBA), gravity, armature.
//! - [`linalg`]: the rank-truncated SVD, pseudoinverse and null-space projector.
//! - [`rcm`]: RCM error, constraint Jacobian and its drift term, insertion depth, pivot angle.
//! - [`wrench`]: the load cell's wrench in the world, gravity compensation, tare, moments about
//!   the trocar; [`identify`]: least-squares tool load identification.
//! - [`mass_damper`]: the small-mass model (eq. 16-20) in its velocity form.
//! - [`registration`]: registering the trocar at the insertion point or by pivot calibration.
//! - [`laws`]: the three control laws as step functions.
#![no_std]
#![forbid(unsafe_code)]

pub mod chain;
pub mod dynamics;
pub mod error;
pub mod identify;
pub mod kinematics;
pub mod laws;
pub mod linalg;
pub mod mass_damper;
pub mod rcm;
pub mod registration;
pub mod wrench;

pub use chain::{Chain, Inertia, Joint, JointKind, ToolFrames};
pub use error::CoreError;

/// Short aliases for the fixed-size types used everywhere.
pub mod types {
    pub use nalgebra::{
        Isometry3, Matrix3, Matrix6, Point3, Rotation3, SMatrix, SVector, Translation3, Unit,
        UnitQuaternion, Vector3, Vector6,
    };
}
