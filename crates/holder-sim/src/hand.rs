//! The surgeon's hand: force and moment profiles applied at a grasp point on the holder, and a
//! "hand spring" that drags a grasp point toward a moving target.
//!
//! Grasp points lie on the tool's z axis (the scope shaft and the bracket above it), given as
//! the distance from the tool origin along z, m (negative values are on the bracket, toward the
//! sensor). Everything the hand touches is carried by the load cell, so the hand always acts on
//! the payload body.

use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;

/// Time shape of a force profile, from 0 to 1.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// 0 before `start`, 1 after (edge smoothed over `rise`).
    Step,
    /// 0 before `start`, rising linearly to 1 over `duration`, then 1.
    Ramp,
    /// 1 on `[start, start + duration]`, 0 elsewhere (edges smoothed over `rise`).
    Pulse,
    /// `sin(2 pi frequency (t - start))` on `[start, start + duration]`, 0 elsewhere.
    Sine,
}

/// Axes a force or a target motion is given in.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Axes {
    /// World axes.
    #[default]
    World,
    /// Tool axes (z along the shaft into the patient), taken at each instant.
    Tool,
}

/// One thing the hand does.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum HandAction {
    /// A force and moment with a time profile.
    Force {
        /// Grasp point: distance from the tool origin along the tool z axis, m.
        grasp: f64,
        /// Axes of `force` and `moment`.
        #[serde(default)]
        axes: Axes,
        /// Time shape.
        shape: Shape,
        /// Start time, s.
        start: f64,
        /// Length of a ramp, pulse or sine, s.
        #[serde(default)]
        duration: f64,
        /// Edge smoothing of a step or pulse (half-cosine), s.
        #[serde(default)]
        rise: f64,
        /// Frequency of a sine, Hz.
        #[serde(default)]
        frequency: f64,
        /// Peak force, N.
        #[serde(default)]
        force: [f64; 3],
        /// Peak pure moment, N m.
        #[serde(default)]
        moment: [f64; 3],
    },
    /// A spring-damper from the grasp point to a target that moves at constant velocity.
    Spring {
        /// Grasp point: distance from the tool origin along the tool z axis, m.
        grasp: f64,
        /// Axes of `velocity` (the target's start is the grasp point's position at `start`).
        #[serde(default)]
        axes: Axes,
        /// Time the hand takes hold, s.
        start: f64,
        /// Time the hand lets go, s.
        end: f64,
        /// Target velocity, m/s.
        velocity: [f64; 3],
        /// Spring stiffness, N/m.
        stiffness: f64,
        /// Damping on the grasp point's speed relative to the target, N s/m.
        #[serde(default)]
        damping: f64,
        /// Largest force the hand applies, N.
        #[serde(default = "default_max_force")]
        max_force: f64,
    },
}

fn default_max_force() -> f64 {
    30.0
}

fn smooth_edge(x: f64, rise: f64) -> f64 {
    if rise <= 0.0 {
        return if x >= 0.0 { 1.0 } else { 0.0 };
    }
    let u = (x / rise).clamp(0.0, 1.0);
    0.5 - 0.5 * (core::f64::consts::PI * u).cos()
}

impl Shape {
    /// The profile's value at time `t` (s).
    pub fn value(self, t: f64, start: f64, duration: f64, rise: f64, frequency: f64) -> f64 {
        let x = t - start;
        match self {
            Shape::Step => smooth_edge(x, rise),
            Shape::Ramp => {
                if duration <= 0.0 {
                    smooth_edge(x, 0.0)
                } else {
                    (x / duration).clamp(0.0, 1.0)
                }
            }
            Shape::Pulse => smooth_edge(x, rise) * (1.0 - smooth_edge(x - duration, rise)),
            Shape::Sine => {
                if (0.0..=duration).contains(&x) {
                    (core::f64::consts::TAU * frequency * x).sin()
                } else {
                    0.0
                }
            }
        }
    }
}

/// The hand's wrench at one instant: a force at a point plus a pure moment, world axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandWrench {
    /// Force, N.
    pub force: Vector3<f64>,
    /// Pure moment, N m.
    pub moment: Vector3<f64>,
    /// Point of application, m.
    pub point: Vector3<f64>,
}

/// A hand playing a list of actions; keeps the spring targets' anchors.
#[derive(Clone, Debug)]
pub struct Hand {
    actions: Vec<HandAction>,
    anchors: Vec<Option<Vector3<f64>>>,
}

impl Hand {
    /// A hand that will play `actions`.
    pub fn new(actions: Vec<HandAction>) -> Self {
        let anchors = vec![None; actions.len()];
        Self { actions, anchors }
    }

    /// The wrenches at time `t` (s) for the tool pose `tool` (world), given the velocity of a
    /// payload point (m/s, world) by `velocity_at`.
    pub fn wrenches(
        &mut self,
        t: f64,
        tool: &Isometry3<f64>,
        velocity_at: impl Fn(&Vector3<f64>) -> Vector3<f64>,
    ) -> Vec<HandWrench> {
        let z = tool.rotation * Vector3::z();
        let mut out = Vec::with_capacity(self.actions.len());
        for (action, anchor) in self.actions.iter().zip(self.anchors.iter_mut()) {
            let in_world = |axes: Axes, v: [f64; 3]| match axes {
                Axes::World => Vector3::from(v),
                Axes::Tool => tool.rotation * Vector3::from(v),
            };
            match *action {
                HandAction::Force {
                    grasp,
                    axes,
                    shape,
                    start,
                    duration,
                    rise,
                    frequency,
                    force,
                    moment,
                } => {
                    let s = shape.value(t, start, duration, rise, frequency);
                    if s == 0.0 {
                        continue;
                    }
                    out.push(HandWrench {
                        force: in_world(axes, force) * s,
                        moment: in_world(axes, moment) * s,
                        point: tool.translation.vector + z * grasp,
                    });
                }
                HandAction::Spring {
                    grasp,
                    axes,
                    start,
                    end,
                    velocity,
                    stiffness,
                    damping,
                    max_force,
                } => {
                    let point = tool.translation.vector + z * grasp;
                    if t < start || t > end {
                        continue;
                    }
                    let origin = *anchor.get_or_insert(point);
                    let v_target = in_world(axes, velocity);
                    let target = origin + v_target * (t - start);
                    let mut f =
                        (target - point) * stiffness + (v_target - velocity_at(&point)) * damping;
                    let n = f.norm();
                    if n > max_force && n > 0.0 {
                        f *= max_force / n;
                    }
                    out.push(HandWrench {
                        force: f,
                        moment: Vector3::zeros(),
                        point,
                    });
                }
            }
        }
        out
    }
}
