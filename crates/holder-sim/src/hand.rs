//! The surgeon's hand: force and moment profiles applied at a grasp point on the holder, and a
//! "hand spring" that drags a grasp point toward a moving target.
//!
//! Grasp points lie on the tool's z axis (the scope shaft and the bracket above it), given as
//! the distance from the tool origin along z, m (negative values are on the bracket, toward the
//! sensor). Everything the hand touches is carried by the load cell, so the hand always acts on
//! the payload body.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;

use crate::error::SimError;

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
    /// A recorded hand wrench played back against time (a logged session's surgeon): a CSV
    /// file with the header `t,fx,fy,fz,mx,my,mz` (s, N, N m; world axes; the moment about the
    /// tool origin), applied at the tool origin and interpolated linearly; zero outside its
    /// time range.
    Recorded {
        /// The CSV file, relative to the scenario file's folder (or absolute).
        file: PathBuf,
        /// The samples, loaded by [`HandAction::load_files`].
        #[serde(skip)]
        samples: Arc<Vec<[f64; 7]>>,
    },
}

impl HandAction {
    /// Loads the samples of a [`HandAction::Recorded`] from its file, relative to `dir`.
    pub fn load_files(&mut self, dir: &Path) -> Result<(), SimError> {
        if let HandAction::Recorded { file, samples } = self {
            let path = if file.is_absolute() {
                file.clone()
            } else {
                dir.join(&*file)
            };
            let text = std::fs::read_to_string(&path).map_err(|source| SimError::Io {
                path: path.display().to_string(),
                source,
            })?;
            *samples = Arc::new(parse_recorded(&text, &path.display().to_string())?);
        }
        Ok(())
    }
}

/// Parses a recorded hand wrench (CSV, header `t,fx,fy,fz,mx,my,mz`, times increasing).
pub fn parse_recorded(text: &str, origin: &str) -> Result<Vec<[f64; 7]>, SimError> {
    let bad = |line: usize, what: &str| SimError::Config(format!("{origin}:{line}: {what}"));
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim().replace(' ', "") == "t,fx,fy,fz,mx,my,mz" => {}
        _ => return Err(bad(1, "the header must be t,fx,fy,fz,mx,my,mz")),
    }
    let mut out: Vec<[f64; 7]> = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let mut row = [0.0; 7];
        let mut n = 0;
        for field in line.split(',') {
            if n == 7 {
                return Err(bad(i + 1, "more than 7 fields"));
            }
            row[n] = field
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    bad(
                        i + 1,
                        &format!("\"{}\" is not a finite number", field.trim()),
                    )
                })?;
            n += 1;
        }
        if n != 7 {
            return Err(bad(i + 1, "fewer than 7 fields"));
        }
        if out.last().is_some_and(|prev| row[0] <= prev[0]) {
            return Err(bad(i + 1, "times must increase"));
        }
        out.push(row);
    }
    if out.is_empty() {
        return Err(bad(2, "no samples"));
    }
    Ok(out)
}

/// The recorded wrench `[fx, fy, fz, mx, my, mz]` at time `t`, linearly interpolated.
pub fn recorded_at(samples: &[[f64; 7]], t: f64) -> Option<[f64; 6]> {
    let first = samples.first()?;
    let last = samples.last()?;
    if t < first[0] || t > last[0] {
        return None;
    }
    let i = samples.partition_point(|s| s[0] <= t);
    if i == 0 || i >= samples.len() {
        let s = if i == 0 { first } else { last };
        return Some([s[1], s[2], s[3], s[4], s[5], s[6]]);
    }
    let (a, b) = (&samples[i - 1], &samples[i]);
    let u = (t - a[0]) / (b[0] - a[0]);
    let mut out = [0.0; 6];
    for (k, o) in out.iter_mut().enumerate() {
        *o = a[k + 1] + (b[k + 1] - a[k + 1]) * u;
    }
    Some(out)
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
            if let HandAction::Recorded { samples, .. } = action {
                if let Some(w) = recorded_at(samples, t) {
                    out.push(HandWrench {
                        force: Vector3::new(w[0], w[1], w[2]),
                        moment: Vector3::new(w[3], w[4], w[5]),
                        point: tool.translation.vector,
                    });
                }
                continue;
            }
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
                HandAction::Recorded { .. } => {}
            }
        }
        out
    }
}
