//! The small-mass model (eq. 16-20): a virtual mass-damper that turns the surgeon's force into a
//! commanded velocity, plus the force deadband and the optional hold spring around it.
//!
//! The paper writes the discrete model as a second-order recurrence in position (eq. 18):
//! `x_n = (F_n dt^2 + (2M + B dt) x_{n-1} - M x_{n-2}) / (M + B dt)`. With `v_n = (x_n - x_{n-1}) / dt`
//! it is, algebraically, the velocity form implemented here, the one canonical implementation:
//!
//! ```text
//! v_n = (M v_{n-1} + F_n dt) / (M + B dt)      x_n = x_{n-1} + v_n dt
//! ```
//!
//! The velocity form takes a different `dt` at every step, and its speed clamp is jump-free: the
//! clamped velocity is what is stored, so when the force drops the velocity decays from the
//! clamp instead of from a hidden, larger unclamped value. This is backward (implicit) Euler on
//! `M v' + B v = F`: unconditionally stable for any `dt > 0` and first-order accurate.
//!
//! `M = 0` is allowed and is a pure damper (`v = F / B` at once), the "mass as small as possible"
//! limit. The steady speed under a constant force is `F / B`: `B`, not the ratio `B / M`, bounds
//! the speed, and a separate speed clamp always applies.
//!
//! Parameters are validated by the constructors; the step functions never validate, never fail
//! and never panic. A step with a non-finite or non-positive `dt`, or a non-finite force, is not
//! taken: the previous velocity is returned (clamped), so the output is always finite and within
//! the speed limit whenever the previous velocity was finite.

use nalgebra::Vector3;

use crate::error::CoreError;

/// A one-dimensional (or isotropic three-dimensional) virtual mass-damper with a speed clamp.
///
/// Translational use: mass in kg, damping in N s/m, speed in m/s, force in N.
/// Rotational use: mass in kg m^2, damping in N m s/rad, speed in rad/s, force in N m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassDamper {
    mass: f64,
    damping: f64,
    max_speed: f64,
}

impl MassDamper {
    /// A mass-damper with virtual mass `mass` >= 0, damping `damping` > 0 and speed clamp
    /// `max_speed` > 0, all finite.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] naming the first parameter out of range.
    pub fn new(mass: f64, damping: f64, max_speed: f64) -> Result<Self, CoreError> {
        if !(mass.is_finite() && mass >= 0.0) {
            return Err(CoreError::InvalidParameter("mass_damper.mass"));
        }
        if !(damping.is_finite() && damping > 0.0) {
            return Err(CoreError::InvalidParameter("mass_damper.damping"));
        }
        if !(max_speed.is_finite() && max_speed > 0.0) {
            return Err(CoreError::InvalidParameter("mass_damper.max_speed"));
        }
        Ok(Self {
            mass,
            damping,
            max_speed,
        })
    }

    /// Virtual mass M, kg (or kg m^2 for rotation).
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// Virtual damping B, N s/m (or N m s/rad for rotation).
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// Speed clamp, m/s (or rad/s for rotation).
    pub fn max_speed(&self) -> f64 {
        self.max_speed
    }

    /// Time constant M / B of the velocity response, s. Zero for a pure damper.
    pub fn time_constant(&self) -> f64 {
        self.mass / self.damping
    }

    /// Steady speed F / B under a constant force `force`, before the clamp, m/s (or rad/s).
    pub fn steady_speed(&self, force: f64) -> f64 {
        force / self.damping
    }

    /// One step of the velocity form: `v_n = (M v_prev + F dt) / (M + B dt)`, clamped to
    /// +-`max_speed`. `v_prev` in m/s, `force` in N, `dt` in s (rotational units likewise).
    ///
    /// A non-finite or non-positive `dt`, or a non-finite `force`, skips the step: `v_prev` is
    /// returned, clamped. A NaN `v_prev` is treated as rest (0), an infinite one as the clamp.
    pub fn step(&self, v_prev: f64, force: f64, dt: f64) -> f64 {
        let v_prev = self.clamp(v_prev);
        if !(dt.is_finite() && dt > 0.0 && force.is_finite()) {
            return v_prev;
        }
        let v = (self.mass * v_prev + force * dt) / (self.mass + self.damping * dt);
        self.clamp(v)
    }

    /// One step of position and velocity: returns `(x_n, v_n)` with `v_n = self.step(...)` and
    /// `x_n = x_prev + v_n dt`. `x_prev` in m (or rad). A skipped step (see [`MassDamper::step`])
    /// leaves the position where it was.
    pub fn step_position(&self, x_prev: f64, v_prev: f64, force: f64, dt: f64) -> (f64, f64) {
        let v = self.step(v_prev, force, dt);
        if dt.is_finite() && dt > 0.0 && force.is_finite() {
            (x_prev + v * dt, v)
        } else {
            (x_prev, v)
        }
    }

    /// The isotropic vector step: each component follows [`MassDamper::step`] without its
    /// clamp, then the velocity's norm is clamped to `max_speed` with its direction kept.
    /// Units as for [`MassDamper::step`]. Non-finite inputs are handled as there: a non-finite
    /// `dt` or force skips the step, a non-finite `v_prev` is treated as rest.
    pub fn step_vec(&self, v_prev: Vector3<f64>, force: Vector3<f64>, dt: f64) -> Vector3<f64> {
        let v_prev = self.clamp_vec(v_prev);
        let force_finite = force.iter().all(|f| f.is_finite());
        if !(dt.is_finite() && dt > 0.0 && force_finite) {
            return v_prev;
        }
        let v = (v_prev * self.mass + force * dt) / (self.mass + self.damping * dt);
        self.clamp_vec(v)
    }

    /// Clamps a scalar speed to +-`max_speed`; NaN becomes 0 and an infinity the clamp.
    fn clamp(&self, v: f64) -> f64 {
        if v.is_nan() {
            0.0
        } else {
            v.clamp(-self.max_speed, self.max_speed)
        }
    }

    /// Clamps a velocity's norm to `max_speed`, direction kept; a vector with a NaN or an
    /// infinite component becomes 0.
    fn clamp_vec(&self, v: Vector3<f64>) -> Vector3<f64> {
        if !v.iter().all(|c| c.is_finite()) {
            return Vector3::zeros();
        }
        let n = v.norm();
        if !n.is_finite() {
            // The norm of finite components overflowed: the speed is certainly above the
            // clamp, so only the direction matters; scale by the largest component first.
            let u = v / v.amax();
            return u * (self.max_speed / u.norm());
        }
        if n > self.max_speed {
            v * (self.max_speed / n)
        } else {
            v
        }
    }
}

/// A force deadband with a smooth quadratic ramp: a soft threshold that is continuous, monotone,
/// C1 when `ramp > 0`, and never amplifies its input (slope between 0 and 1).
///
/// For a magnitude `u = |x|` with threshold `a` and ramp width `r`:
///
/// ```text
/// u <= a           -> 0
/// a < u < a + r    -> (u - a)^2 / (2 r)
/// u >= a + r       -> u - a - r / 2
/// ```
///
/// and the sign (or, for vectors, the direction) of the input is kept. The slope rises linearly
/// from 0 at `u = a` to 1 at `u = a + r` and stays 1 beyond, so above the ramp the output is the
/// input less a constant `a + r/2`. Compared with a pass-through ramp (`x` times a smoothstep
/// weight), this form keeps the loop gain at most 1 everywhere: sensor noise near the threshold
/// is never amplified. Units are those of the input (N or N m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deadband {
    threshold: f64,
    ramp: f64,
}

impl Deadband {
    /// A deadband of half-width `threshold` >= 0 with a ramp of width `ramp` >= 0 beyond it, both
    /// finite, in N (or N m). `ramp = 0` gives a plain soft threshold, continuous but not C1.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] naming the parameter out of range.
    pub fn new(threshold: f64, ramp: f64) -> Result<Self, CoreError> {
        if !(threshold.is_finite() && threshold >= 0.0) {
            return Err(CoreError::InvalidParameter("deadband.threshold"));
        }
        if !(ramp.is_finite() && ramp >= 0.0) {
            return Err(CoreError::InvalidParameter("deadband.ramp"));
        }
        Ok(Self { threshold, ramp })
    }

    /// No deadband: [`Deadband::apply`] is the identity.
    pub fn none() -> Self {
        Self {
            threshold: 0.0,
            ramp: 0.0,
        }
    }

    /// Half-width of the dead zone, N (or N m).
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Width of the smooth ramp beyond the threshold, N (or N m).
    pub fn ramp(&self) -> f64 {
        self.ramp
    }

    /// The deadband applied to a magnitude `u` >= 0.
    fn magnitude(&self, u: f64) -> f64 {
        let a = self.threshold;
        let r = self.ramp;
        if u <= a {
            0.0
        } else if u < a + r {
            let s = u - a;
            s * s / (2.0 * r)
        } else {
            u - a - 0.5 * r
        }
    }

    /// The deadband applied to a scalar, sign kept. A non-finite input gives 0.
    pub fn apply(&self, x: f64) -> f64 {
        if !x.is_finite() {
            return 0.0;
        }
        let m = self.magnitude(x.abs());
        if x < 0.0 { -m } else { m }
    }

    /// The deadband applied to a vector's norm, direction kept. A non-finite input, or one
    /// whose norm overflows (components beyond about 1e154), gives 0.
    pub fn apply_vec(&self, v: Vector3<f64>) -> Vector3<f64> {
        if !v.iter().all(|c| c.is_finite()) {
            return Vector3::zeros();
        }
        let n = v.norm();
        if !(n.is_finite() && n > 0.0) {
            return Vector3::zeros();
        }
        let m = self.magnitude(n);
        v * (m / n)
    }
}

/// The parameters of the admittance that maps the surgeon's wrench to the holder's motion:
/// a translational and a rotational mass-damper, a force and a moment deadband, and an optional
/// weak spring that pulls back to the hold pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Admittance {
    /// Translational mass-damper: kg, N s/m, m/s.
    pub translation: MassDamper,
    /// Rotational mass-damper: kg m^2, N m s/rad, rad/s.
    pub rotation: MassDamper,
    /// Deadband on forces, N.
    pub force_deadband: Deadband,
    /// Deadband on moments, N m.
    pub moment_deadband: Deadband,
    /// Weak spring to the hold pose in translation, N/m (0 = none).
    pub hold_stiffness: f64,
    /// Weak spring to the hold pose in rotation, N m/rad (0 = none).
    pub hold_stiffness_rot: f64,
}

impl Admittance {
    /// An admittance from its parts; the hold stiffnesses must be finite and >= 0.
    ///
    /// # Errors
    /// [`CoreError::InvalidParameter`] naming the stiffness out of range.
    pub fn new(
        translation: MassDamper,
        rotation: MassDamper,
        force_deadband: Deadband,
        moment_deadband: Deadband,
        hold_stiffness: f64,
        hold_stiffness_rot: f64,
    ) -> Result<Self, CoreError> {
        if !(hold_stiffness.is_finite() && hold_stiffness >= 0.0) {
            return Err(CoreError::InvalidParameter("admittance.hold_stiffness"));
        }
        if !(hold_stiffness_rot.is_finite() && hold_stiffness_rot >= 0.0) {
            return Err(CoreError::InvalidParameter("admittance.hold_stiffness_rot"));
        }
        Ok(Self {
            translation,
            rotation,
            force_deadband,
            moment_deadband,
            hold_stiffness,
            hold_stiffness_rot,
        })
    }

    /// Defaults for a hand-guided endoscope holder.
    ///
    /// - Translation M = 2 kg, B = 60 N s/m: a 5 N push gives a steady 0.083 m/s, reached with a
    ///   time constant of 33 ms, so the scope follows the hand without feeling heavy; the clamp
    ///   of 0.1 m/s keeps the tool well below the paper's 0.5 m/s Cartesian limit next to tissue.
    /// - Rotation M = 0.05 kg m^2, B = 2 N m s/rad: a surgeon's 5 N push on the shaft 0.12 m
    ///   above the trocar (0.6 N m) pivots the scope at about 0.26 rad/s (15 degrees/s) after
    ///   the deadband, with a 25 ms time constant: a deliberate view change of 30 degrees takes
    ///   about 2 s, an accidental brush barely moves it. The clamp of 0.5 rad/s keeps a tip
    ///   0.1 m past the trocar under 0.05 m/s.
    /// - Force deadband 0.5 N with a 0.5 N ramp: four times the resolution of a Mini45-class
    ///   cell (about 1/8 N) and above the residual drift of a tared cell, so a hands-off holder
    ///   does not creep; the ramp makes the onset C1.
    /// - Moment deadband 0.05 N m with a 0.05 N m ramp: about 19 times the moment resolution
    ///   (about 1/376 N m), the moment of the force deadband at a 0.1 m lever.
    /// - No hold spring (0 N/m, 0 N m/rad): a spring fights every deliberate repositioning unless
    ///   the hold pose is re-latched on release, which is the daemon's decision, not a default.
    pub fn default_holder() -> Self {
        Self {
            translation: MassDamper {
                mass: 2.0,
                damping: 60.0,
                max_speed: 0.1,
            },
            rotation: MassDamper {
                mass: 0.05,
                damping: 2.0,
                max_speed: 0.5,
            },
            force_deadband: Deadband {
                threshold: 0.5,
                ramp: 0.5,
            },
            moment_deadband: Deadband {
                threshold: 0.05,
                ramp: 0.05,
            },
            hold_stiffness: 0.0,
            hold_stiffness_rot: 0.0,
        }
    }

    /// One translational step: the deadbanded force less the hold spring
    /// (`hold_stiffness * offset`, `offset` = position minus hold position, m) drives the
    /// translational mass-damper. `v_prev` in m/s, `force` in N, `dt` in s; returns m/s.
    pub fn step_translation(
        &self,
        v_prev: Vector3<f64>,
        offset: Vector3<f64>,
        force: Vector3<f64>,
        dt: f64,
    ) -> Vector3<f64> {
        let drive = self.force_deadband.apply_vec(force) - offset * self.hold_stiffness;
        self.translation.step_vec(v_prev, drive, dt)
    }

    /// One rotational step: the deadbanded moment less the hold spring
    /// (`hold_stiffness_rot * offset`, `offset` = rotation vector from the hold attitude, rad)
    /// drives the rotational mass-damper. `w_prev` in rad/s, `moment` in N m, `dt` in s;
    /// returns rad/s.
    pub fn step_rotation(
        &self,
        w_prev: Vector3<f64>,
        offset: Vector3<f64>,
        moment: Vector3<f64>,
        dt: f64,
    ) -> Vector3<f64> {
        let drive = self.moment_deadband.apply_vec(moment) - offset * self.hold_stiffness_rot;
        self.rotation.step_vec(w_prev, drive, dt)
    }
}
