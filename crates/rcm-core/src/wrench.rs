//! The load cell's wrench: its sign convention, gravity compensation of the tool, the
//! daemon-side tare, re-expression in the world and moments about the trocar.
//!
//! ## Convention (ATI's, pinned by the hand-computed fixtures in `tests/wrench.rs`)
//! The load cell reports the force and the moment that its **tool side applies to the sensor**,
//! in the **sensor frame**, moments taken **about the sensor frame's origin**. Hence:
//! - a mass `m` hanging still on the tool with its centre of mass at `c` (sensor frame) reads
//!   `F = R_ws^T (m g_world)` and `T = c x F`, where `R_ws` (`r_world_sensor`) maps sensor
//!   coordinates to world coordinates and `g_world` is gravity, m/s^2 (about 9.81 m/s^2 down);
//! - a hand pushing the tool with force `F_h` at the point `p` (sensor frame) adds `F_h` and
//!   `p x F_h`: the external wrench on the tool is read with its own sign.
//!
//! ## Tare
//! The bias is taken in software at a still pose: `b = w_measured - w_payload(R_ws)`, and the
//! external wrench at any later pose is `w_measured - b - w_payload(R_ws)`. The sensor's own
//! hardware bias command must not be used together with gravity compensation: it zeroes the
//! tool's weight as seen at one pose, the model then subtracts it a second time, and at every
//! other pose a phantom force `w_payload(R_tare) - w_payload(R)` remains.
//!
//! ## Moments about the trocar
//! The trocar pushes on the shaft at the trocar point, so its force has no moment about that
//! point: taken about the trocar, the moment perpendicular to the shaft is the surgeon's pivoting
//! intent alone ([`rcm_decompose`]).
//!
//! ## The body wall's force, whatever the hand's height
//! The sensor sees the hand and the body wall together. The wall pushes laterally at the trocar
//! (no moment about it); a hand at the height `h` above the trocar along the shaft pushing
//! laterally with `H` has the moment `M_p = -h z x H` about it, so `H = (z x M_p) / h` and the
//! wall's force is `W(h) = F_lat - (z x M_p) / h`. With `h` known only to lie in
//! `[h_lo, h_hi]`, the wall forces consistent with one reading form the segment
//! `W = F_lat - s u`, `u = z x M_p`, `s = 1/h` in `[1/h_hi, 1/h_lo]`; [`wall_force_bounds`]
//! gives its point closest to the origin (the least wall force the reading proves) and its
//! farthest magnitude, in closed form.
//!
//! Units: forces in N, moments in N m, lengths in m, accelerations in m/s^2.

use core::ops::{Add, Neg, Sub};

use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};

use crate::chain::Inertia;

/// A force and a moment, expressed in some frame, the moment taken about some reference point;
/// which frame and point is stated wherever a wrench is passed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wrench {
    /// Force, N.
    pub force: Vector3<f64>,
    /// Moment about the reference point, N m.
    pub torque: Vector3<f64>,
}

impl Wrench {
    /// A wrench from its force (N) and moment (N m).
    pub fn new(force: Vector3<f64>, torque: Vector3<f64>) -> Self {
        Self { force, torque }
    }

    /// No force, no moment.
    pub fn zero() -> Self {
        Self {
            force: Vector3::zeros(),
            torque: Vector3::zeros(),
        }
    }

    /// From `[Fx, Fy, Fz, Tx, Ty, Tz]` (N, N m), the order a load cell reports.
    pub fn from_array(a: [f64; 6]) -> Self {
        Self {
            force: Vector3::new(a[0], a[1], a[2]),
            torque: Vector3::new(a[3], a[4], a[5]),
        }
    }

    /// As `[Fx, Fy, Fz, Tx, Ty, Tz]` (N, N m).
    pub fn to_array(&self) -> [f64; 6] {
        [
            self.force.x,
            self.force.y,
            self.force.z,
            self.torque.x,
            self.torque.y,
            self.torque.z,
        ]
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.force
            .iter()
            .chain(self.torque.iter())
            .all(|c| c.is_finite())
    }

    /// The same wrench re-expressed in another frame whose rotation from the current one is `r`
    /// (`r` maps current coordinates to new ones); the reference point does not change.
    pub fn rotated(&self, r: &UnitQuaternion<f64>) -> Wrench {
        Wrench {
            force: r * self.force,
            torque: r * self.torque,
        }
    }

    /// The same wrench, same frame, with its moment taken about `to` instead of `from` (both in
    /// this wrench's frame, m): `T_to = T_from + (from - to) x F`.
    pub fn moved(&self, from: &Vector3<f64>, to: &Vector3<f64>) -> Wrench {
        Wrench {
            force: self.force,
            torque: self.torque + (from - to).cross(&self.force),
        }
    }
}

impl Add for Wrench {
    type Output = Wrench;
    fn add(self, rhs: Wrench) -> Wrench {
        Wrench {
            force: self.force + rhs.force,
            torque: self.torque + rhs.torque,
        }
    }
}

impl Sub for Wrench {
    type Output = Wrench;
    fn sub(self, rhs: Wrench) -> Wrench {
        Wrench {
            force: self.force - rhs.force,
            torque: self.torque - rhs.torque,
        }
    }
}

impl Neg for Wrench {
    type Output = Wrench;
    fn neg(self) -> Wrench {
        Wrench {
            force: -self.force,
            torque: -self.torque,
        }
    }
}

/// What the sensor reads from the payload's weight when still: sensor frame, moments about the
/// sensor origin. `payload` is given in the sensor frame (mass kg, centre of mass m);
/// `r_world_sensor` maps sensor coordinates to world coordinates; `gravity_world` in m/s^2.
pub fn payload_wrench(
    payload: &Inertia,
    r_world_sensor: &UnitQuaternion<f64>,
    gravity_world: &Vector3<f64>,
) -> Wrench {
    let force = r_world_sensor.inverse_transform_vector(gravity_world) * payload.mass;
    Wrench {
        force,
        torque: payload.com.cross(&force),
    }
}

/// What the sensor reads from the payload when it moves: its weight less the force and moment
/// that accelerate it. Sensor frame, moments about the sensor origin.
///
/// `accel_world` is the classical linear acceleration of the sensor origin, `omega_world` and
/// `alpha_world` the angular velocity (rad/s) and acceleration (rad/s^2) of the sensor, all in
/// world coordinates. With `a_c = a + alpha x c + omega x (omega x c)` the acceleration of the
/// centre of mass and `I_c` the inertia about it (sensor axes), the reading is
/// `F = m (g - a_c)` and `T = c x F - (I_c alpha + omega x I_c omega)`. At rest it equals
/// [`payload_wrench`]; in free fall the force vanishes.
pub fn payload_inertial_wrench(
    payload: &Inertia,
    r_world_sensor: &UnitQuaternion<f64>,
    gravity_world: &Vector3<f64>,
    accel_world: &Vector3<f64>,
    omega_world: &Vector3<f64>,
    alpha_world: &Vector3<f64>,
) -> Wrench {
    let g = r_world_sensor.inverse_transform_vector(gravity_world);
    let a = r_world_sensor.inverse_transform_vector(accel_world);
    let w = r_world_sensor.inverse_transform_vector(omega_world);
    let al = r_world_sensor.inverse_transform_vector(alpha_world);
    let c = payload.com;
    let a_c = a + al.cross(&c) + w.cross(&w.cross(&c));
    let force = (g - a_c) * payload.mass;
    let i_c = payload.inertia;
    let torque = c.cross(&force) - (i_c * al + w.cross(&(i_c * w)));
    Wrench { force, torque }
}

/// The daemon-side bias `b = measured - payload_wrench(...)`, taken at a still pose with no hand
/// on the tool. Sensor frame, moments about the sensor origin; arguments as in
/// [`payload_wrench`].
pub fn tare(
    measured: &Wrench,
    payload: &Inertia,
    r_world_sensor: &UnitQuaternion<f64>,
    gravity_world: &Vector3<f64>,
) -> Wrench {
    *measured - payload_wrench(payload, r_world_sensor, gravity_world)
}

/// The external wrench on the tool (the surgeon's hand, the trocar), as the sensor sees it:
/// `measured - bias - payload_wrench(...)`. Sensor frame, moments about the sensor origin;
/// arguments as in [`payload_wrench`] and [`tare`].
pub fn external_wrench(
    measured: &Wrench,
    bias: &Wrench,
    payload: &Inertia,
    r_world_sensor: &UnitQuaternion<f64>,
    gravity_world: &Vector3<f64>,
) -> Wrench {
    *measured - *bias - payload_wrench(payload, r_world_sensor, gravity_world)
}

/// The external wrench on a moving tool: `measured - bias - payload_inertial_wrench(...)`, so
/// that neither the payload's weight nor the force and moment that accelerate it are read as
/// the surgeon's. Sensor frame, moments about the sensor origin; the motion arguments (world
/// coordinates: m/s^2, rad/s, rad/s^2) are those of [`payload_inertial_wrench`].
pub fn external_wrench_inertial(
    measured: &Wrench,
    bias: &Wrench,
    payload: &Inertia,
    r_world_sensor: &UnitQuaternion<f64>,
    gravity_world: &Vector3<f64>,
    accel_world: &Vector3<f64>,
    omega_world: &Vector3<f64>,
    alpha_world: &Vector3<f64>,
) -> Wrench {
    *measured
        - *bias
        - payload_inertial_wrench(
            payload,
            r_world_sensor,
            gravity_world,
            accel_world,
            omega_world,
            alpha_world,
        )
}

/// A sensor-frame wrench (moments about the sensor origin) re-expressed in world axes with its
/// moment about the world point `point_world` (m), e.g. the trocar. `pose_world_sensor` maps
/// sensor coordinates to world coordinates.
pub fn to_world_about(
    w_sensor: &Wrench,
    pose_world_sensor: &Isometry3<f64>,
    point_world: &Vector3<f64>,
) -> Wrench {
    w_sensor
        .rotated(&pose_world_sensor.rotation)
        .moved(&pose_world_sensor.translation.vector, point_world)
}

/// A wrench about the trocar split along and across the endoscope shaft.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RcmWrench {
    /// Moment about the trocar perpendicular to the shaft, world axes, N m: drives pivoting.
    pub pivot_moment: Vector3<f64>,
    /// Moment about the shaft axis (+z of the tool), N m: drives roll.
    pub roll_moment: f64,
    /// Force along the shaft (+z of the tool, into the patient), N: drives insertion.
    pub axial_force: f64,
    /// Force perpendicular to the shaft, world axes, N: drives nothing (it would move the RCM).
    pub lateral_force: Vector3<f64>,
}

/// Splits a world-axes wrench whose moment is taken about the trocar into its pivot, roll,
/// axial and lateral parts with respect to the shaft direction `shaft_axis_world` (the tool's
/// +z, into the patient).
pub fn rcm_decompose(
    w_world_about_trocar: &Wrench,
    shaft_axis_world: &Unit<Vector3<f64>>,
) -> RcmWrench {
    let z = shaft_axis_world.into_inner();
    let roll_moment = w_world_about_trocar.torque.dot(&z);
    let axial_force = w_world_about_trocar.force.dot(&z);
    RcmWrench {
        pivot_moment: w_world_about_trocar.torque - z * roll_moment,
        roll_moment,
        axial_force,
        lateral_force: w_world_about_trocar.force - z * axial_force,
    }
}

/// The body wall's lateral forces at the trocar that one reading is consistent with, given
/// only that the hand is somewhere in a range of heights above the trocar (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallForce {
    /// The consistent wall force of least magnitude, world axes, N: the wall pushes at least
    /// this hard. Zero when a hand in the range alone explains the reading.
    pub least: Vector3<f64>,
    /// `|least|`, N: the lower bound on the wall's force.
    pub lower: f64,
    /// The largest magnitude of a consistent wall force, N (the farther end of the segment).
    pub upper: f64,
}

/// The wall forces consistent with the reading `parts` (about the trocar, split along the
/// shaft direction `shaft_axis_world`) for a hand pushing laterally at any height in
/// `[h_lo, h_hi]` (m above the trocar along the shaft).
///
/// The candidates are `W(s) = F_lat - s u`, `u = z x M_p`, `s` in `[1/h_hi, 1/h_lo]`; the least
/// is at `s* = (F_lat . u) / |u|^2` clamped into that interval (the segment's closest point to
/// the origin), the largest at one of the ends (the norm is convex in `s`). With no pivot moment
/// every candidate is `F_lat` itself. A degenerate range (not `0 < h_lo < h_hi`, e.g. the trocar
/// above the sensor) cannot tell the hand from the wall: the whole lateral force is returned.
/// Never panics; non-finite inputs give non-finite outputs.
pub fn wall_force_bounds(
    parts: &RcmWrench,
    shaft_axis_world: &Unit<Vector3<f64>>,
    h_lo: f64,
    h_hi: f64,
) -> WallForce {
    let f = parts.lateral_force;
    if !(h_lo > 0.0 && h_lo < h_hi) {
        let n = f.norm();
        return WallForce {
            least: f,
            lower: n,
            upper: n,
        };
    }
    let u = shaft_axis_world.cross(&parts.pivot_moment);
    let (s_lo, s_hi) = (1.0 / h_hi, 1.0 / h_lo);
    let uu = u.norm_squared();
    // `max` then `min` (not `clamp`, which panics on NaN): a NaN `s*` falls back to `s_lo`.
    let s = if uu > 0.0 { f.dot(&u) / uu } else { s_lo };
    let s = s.max(s_lo).min(s_hi);
    let least = f - u * s;
    WallForce {
        least,
        lower: least.norm(),
        upper: (f - u * s_lo).norm().max((f - u * s_hi).norm()),
    }
}
