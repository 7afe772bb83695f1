//! The robot model as rcm-core sees it: a serial chain of N one-degree-of-freedom joints with the
//! rigid-body inertia of each moving link, plus the tool frames fixed to the last link.
//!
//! Conventions (every length in m, angle in rad, mass in kg, inertia in kg m^2):
//! - Link 0 is the base link; its pose in the world is [`Chain::base`].
//! - Joint i (0-based) connects link i to link i+1. Its [`Joint::origin`] is the pose of the
//!   joint frame in link i's frame at q_i = 0; the joint moves link i+1 about (revolute) or along
//!   (prismatic) [`Joint::axis`], a unit vector in the joint frame. Link i+1's frame is the joint
//!   frame moved by q_i, so `T_{i+1} = T_i * origin_i * motion(axis_i, q_i)`.
//! - [`Joint::inertia`] is the inertia of link i+1 (with every link fixed to it folded in), in
//!   link i+1's frame: mass, centre of mass, and the inertia tensor about the centre of mass in
//!   link axes.

use nalgebra::{Isometry3, Matrix3, Unit, Vector3};

/// Standard gravity, m/s^2, pointing down the world z axis by default.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// How a joint moves its child link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis; q in rad, torque in N m.
    Revolute,
    /// Translation along the axis; q in m, force in N.
    Prismatic,
}

/// Rigid-body inertia of one link, in that link's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link frame, m.
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in link axes, kg m^2.
    pub inertia: Matrix3<f64>,
}

impl Inertia {
    /// A body with no mass.
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }

    /// The inertia of `self` and `other` as one rigid body, both given in the same frame.
    /// Parallel-axis theorem; the combined centre of mass is the mass-weighted mean.
    pub fn combined(&self, other: &Inertia) -> Inertia {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Inertia::zero();
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |i: &Inertia| {
            let d = i.com - com;
            i.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * i.mass
        };
        Inertia {
            mass,
            com,
            inertia: shift(self) + shift(other),
        }
    }

    /// What remains of `self` when the part `part` (in the same frame) is taken away: the
    /// inverse of [`Inertia::combined`]. Mass and inertia are returned as computed, so a part
    /// heavier than the whole gives a negative mass for the caller to refuse.
    pub fn without(&self, part: &Inertia) -> Inertia {
        let mass = self.mass - part.mass;
        if mass == 0.0 {
            return Inertia::zero();
        }
        let com = (self.com * self.mass - part.com * part.mass) / mass;
        let about_origin = |i: &Matrix3<f64>, c: &Vector3<f64>, m: f64| {
            i + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * m
        };
        // Both about the frame origin, subtract, then back to the remaining centre of mass.
        let whole = about_origin(&self.inertia, &self.com, self.mass);
        let piece = about_origin(&part.inertia, &part.com, part.mass);
        let rest = whole
            - piece
            - (Matrix3::identity() * com.norm_squared() - com * com.transpose()) * mass;
        Inertia {
            mass,
            com,
            inertia: rest,
        }
    }

    /// The same body seen in a frame where the current frame sits at `pose`
    /// (`pose` maps coordinates of the current frame into the new one).
    pub fn transformed(&self, pose: &Isometry3<f64>) -> Inertia {
        let r = pose.rotation.to_rotation_matrix();
        let r = r.matrix();
        Inertia {
            mass: self.mass,
            com: (pose * nalgebra::Point3::from(self.com)).coords,
            inertia: r * self.inertia * r.transpose(),
        }
    }
}

/// One joint of the chain and the link it moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joint {
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Pose of the joint frame in the parent link's frame at q = 0.
    pub origin: Isometry3<f64>,
    /// Unit axis of motion in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Lower position limit, rad or m.
    pub lower: f64,
    /// Upper position limit, rad or m.
    pub upper: f64,
    /// Speed limit, rad/s or m/s.
    pub velocity: f64,
    /// Peak torque (force) the drive can deliver: its saturation, N m or N.
    pub effort: f64,
    /// Reflected rotor inertia of the drive seen at the joint (motor inertia times ratio
    /// squared), kg m^2 (kg for a prismatic joint). Adds `armature * q_ddot` to the torque.
    pub armature: f64,
    /// Inertia of the child link in the child link's frame.
    pub inertia: Inertia,
}

/// A serial chain of N joints from the base link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chain<const N: usize> {
    /// Pose of the base link in the world, m.
    pub base: Isometry3<f64>,
    /// Joints in chain order, base first.
    pub joints: [Joint; N],
    /// Gravity acceleration in world coordinates, m/s^2.
    pub gravity: Vector3<f64>,
}

/// Frames fixed to the last link of the chain, all given as poses in the last link's frame, and
/// the load the force sensor carries.
///
/// The tool frame's origin lies on the endoscope shaft and its z axis points along the shaft into
/// the patient; the scope tip lies on that axis at `tip_offset` past the tool origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolFrames {
    /// The robot flange.
    pub flange: Isometry3<f64>,
    /// The load cell's measuring frame (ATI convention: the wrench the tool side applies).
    pub sensor: Isometry3<f64>,
    /// The tool frame on the shaft.
    pub tool: Isometry3<f64>,
    /// The camera's line of sight at the scope tip (z along the view direction).
    pub view: Isometry3<f64>,
    /// Distance from the tool origin to the scope tip along the tool z axis, m.
    pub tip_offset: f64,
    /// Everything the sensor carries (bracket, scope, camera), in the sensor frame.
    pub payload: Inertia,
}
