//! The six-axis load cell between flange and tool (ATI Mini45 class by default).
//!
//! The ideal reading comes from Newton-Euler on the payload body (everything the sensor carries):
//! with the external wrenches on it (the hand, the body wall), its weight, and its motion,
//! `F = sum F_ext + m g - m a_c` and
//! `T = sum (p_k - o) x F_k + sum M_k + (c - o) x (m g - m a_c) - (I alpha + w x I w)`,
//! about the sensor origin `o`, then rotated into the sensor frame. That is ATI's convention:
//! the force and moment the tool side applies to the sensor, in the sensor frame. A scope hanging
//! straight down from the sensor therefore reads `+m g` along the sensor's z axis when z points
//! down.
//!
//! The measured reading adds a constant bias and seeded Gaussian noise, quantises to the sensor's
//! resolution, converts to counts, and saturates each axis at its range.
//!
//! Wrenches are rcm-core's [`Wrench`] (force N, moment N m), the type the controller reads
//! the load cell with.

use nalgebra::{Isometry3, Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rcm_core::wrench::Wrench;
use serde::Deserialize;

/// Sensor characteristics.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LoadCellConfig {
    /// Constant offset added to the reading, `[Fx, Fy, Fz]` N and `[Tx, Ty, Tz]` N m.
    pub bias: [f64; 6],
    /// Standard deviation of the force noise, N.
    pub force_noise: f64,
    /// Standard deviation of the moment noise, N m.
    pub torque_noise: f64,
    /// Force resolution, N (readings are rounded to it); 0 = none.
    pub force_resolution: f64,
    /// Moment resolution, N m; 0 = none.
    pub torque_resolution: f64,
    /// Counts per N in the RDT records.
    pub counts_per_force: f64,
    /// Counts per N m in the RDT records.
    pub counts_per_torque: f64,
    /// Saturation per axis, `[Fx, Fy, Fz]` N and `[Tx, Ty, Tz]` N m.
    pub range: [f64; 6],
    /// Noise seed.
    pub seed: u64,
}

impl Default for LoadCellConfig {
    fn default() -> Self {
        Self {
            bias: [0.0; 6],
            force_noise: 0.03,
            torque_noise: 0.0008,
            force_resolution: 1.0 / 16.0,
            torque_resolution: 1.0 / 752.0,
            counts_per_force: 1.0e6,
            counts_per_torque: 1.0e6,
            range: [290.0, 290.0, 580.0, 10.0, 10.0, 10.0],
            seed: 1,
        }
    }
}

/// A measured sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Counts `[Fx, Fy, Fz, Tx, Ty, Tz]` as the RDT record carries them.
    pub counts: [i32; 6],
    /// The same in SI (N, N m), after bias, noise, quantisation and saturation.
    pub si: [f64; 6],
    /// Some axis is at its range.
    pub saturated: bool,
}

/// The payload's rigid-body data and state for the Newton-Euler reading.
#[derive(Clone, Copy, Debug)]
pub struct PayloadState {
    /// Sensor frame in the world.
    pub sensor: Isometry3<f64>,
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the sensor frame, m.
    pub com: Vector3<f64>,
    /// Inertia about the centre of mass, sensor axes, kg m^2.
    pub inertia: Matrix3<f64>,
    /// Acceleration of the centre of mass, m/s^2, world.
    pub acceleration: Vector3<f64>,
    /// Angular velocity, rad/s, world.
    pub angular_velocity: Vector3<f64>,
    /// Angular acceleration, rad/s^2, world.
    pub angular_acceleration: Vector3<f64>,
}

/// The ideal reading (ATI convention, sensor frame) for the payload state, gravity `g` (m/s^2,
/// world) and external forces `(force N, pure moment N m, point m)` in the world.
pub fn ideal_reading(
    payload: &PayloadState,
    gravity: &Vector3<f64>,
    external: impl IntoIterator<Item = (Vector3<f64>, Vector3<f64>, Vector3<f64>)>,
) -> Wrench {
    let o = payload.sensor.translation.vector;
    let r = payload.sensor.rotation.to_rotation_matrix();
    let c = o + r * payload.com;
    let mut force = Vector3::zeros();
    let mut torque = Vector3::zeros();
    for (f, m, p) in external {
        force += f;
        torque += (p - o).cross(&f) + m;
    }
    let inertial = (gravity - payload.acceleration) * payload.mass;
    force += inertial;
    torque += (c - o).cross(&inertial);
    let i_world = r.matrix() * payload.inertia * r.matrix().transpose();
    let w = payload.angular_velocity;
    torque -= i_world * payload.angular_acceleration + w.cross(&(i_world * w));
    Wrench {
        force: r.inverse() * force,
        torque: r.inverse() * torque,
    }
}

/// The sensor's measuring chain: bias, noise, quantisation, counts, saturation.
#[derive(Clone, Debug)]
pub struct LoadCell {
    config: LoadCellConfig,
    rng: ChaCha8Rng,
    force_noise: Option<Normal<f64>>,
    torque_noise: Option<Normal<f64>>,
}

impl LoadCell {
    /// A sensor with `config`; the noise sequence is fixed by `config.seed`.
    pub fn new(config: LoadCellConfig) -> Self {
        let normal = |s: f64| (s > 0.0).then(|| Normal::new(0.0, s).ok()).flatten();
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            force_noise: normal(config.force_noise),
            torque_noise: normal(config.torque_noise),
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LoadCellConfig {
        &self.config
    }

    /// Measures the ideal wrench.
    pub fn measure(&mut self, ideal: &Wrench) -> Reading {
        let v = ideal.to_array();
        let mut counts = [0i32; 6];
        let mut si = [0.0; 6];
        let mut saturated = false;
        for i in 0..6 {
            let force_axis = i < 3;
            let noise = if force_axis {
                self.force_noise
            } else {
                self.torque_noise
            };
            let n = noise.map(|d| d.sample(&mut self.rng)).unwrap_or(0.0);
            let mut x = v[i] + self.config.bias[i] + n;
            let res = if force_axis {
                self.config.force_resolution
            } else {
                self.config.torque_resolution
            };
            if res > 0.0 {
                x = (x / res).round() * res;
            }
            let range = self.config.range[i].abs();
            if !x.is_finite() || x.abs() >= range {
                saturated = true;
                x = if x.is_nan() {
                    range
                } else {
                    x.clamp(-range, range)
                };
            }
            let per = if force_axis {
                self.config.counts_per_force
            } else {
                self.config.counts_per_torque
            };
            let c = (x * per).round();
            counts[i] = c.clamp(i32::MIN as f64, i32::MAX as f64) as i32;
            si[i] = x;
        }
        Reading {
            counts,
            si,
            saturated,
        }
    }
}
