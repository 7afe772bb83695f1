//! The replay's signals as a figure (the paper's figure 8): RCM error, external force and
//! moment, tool position and the ZXZ angles against time, one panel each. `holder replay
//! --plot` draws it, and so do the comparison's figures 8 and 9.
//!
//! Colours are fixed (x red, y green, z blue; A red, B green, C blue), so a figure drawn
//! without text stays readable.

use std::path::Path;

use anyhow::{Result, anyhow};
use holder_replay::signals::{Row, Signals};
use plotters::prelude::{BLACK, BLUE, GREEN, RED, SeriesLabelPosition};

use super::{Curve, Figure, Layout, Legend, Marks, Panel, XAxis, YAxis};

/// Largest number of points drawn per curve; longer logs are decimated by striding.
const MAX_POINTS: usize = 4000;

/// Image size, pixels.
const SIZE: (u32, u32) = (1200, 1400);

/// Draws `signals` into `path` (`.svg`: SVG, `.png`: PNG). The errors are one line naming
/// the file: a name that is neither, no steps to draw, or the drawing library's failure.
pub fn draw(signals: &Signals, path: &Path) -> Result<()> {
    let error = |message: String| anyhow!("plot {}: {message}", path.display());
    super::check_path(path).map_err(|e| error(e.to_string()))?;
    if signals.rows.is_empty() {
        return Err(error("nothing to draw: no steps were replayed".into()));
    }
    super::draw(path, &figure(signals)).map_err(|e| error(e.to_string()))
}

/// The figure of `signals` (at least one row): five panels over the log's time, s.
pub fn figure(signals: &Signals) -> Figure {
    let stride = signals.rows.len().div_ceil(MAX_POINTS).max(1);
    let rows: Vec<&Row> = signals.rows.iter().step_by(stride).collect();
    let curve = |label: &str, color, f: &dyn Fn(&Row) -> f64| Curve {
        label: Some(label.to_string()),
        color,
        width: 1,
        marks: Marks::Line,
        points: rows.iter().map(|r| (r.time_s, f(r))).collect(),
    };
    let xyz = [RED, GREEN, BLUE];
    let three = |names: [&str; 3], f: &dyn Fn(usize, &Row) -> f64| -> Vec<Curve> {
        (0..3)
            .map(|i| curve(names[i], xyz[i], &|r| f(i, r)))
            .collect()
    };
    let start = signals.rows[0].tool_position;
    let mut angles = three(["A", "B", "C"], &|i, r| r.zxz[i]);
    for c in &mut angles {
        unwrap(&mut c.points);
        for p in &mut c.points {
            p.1 = p.1.to_degrees();
        }
    }
    Figure {
        size: SIZE,
        layout: Layout {
            margin: 8,
            x_label_area: 28,
            y_label_area: 64,
            legend: Some(Legend {
                position: SeriesLabelPosition::MiddleRight,
                background_opacity: 0.8,
            }),
        },
        panels: vec![
            panel(
                "RCM error (mm)",
                vec![curve("|e|", BLACK, &|r| r.rcm_error * 1e3)],
            ),
            panel(
                "external force, world (N)",
                three(["Fx", "Fy", "Fz"], &|i, r| r.wrench_world[i]),
            ),
            panel(
                "external moment, world, about the trocar (N m)",
                three(["Tx", "Ty", "Tz"], &|i, r| r.wrench_world[3 + i]),
            ),
            panel(
                "tool position from its start, world (mm)",
                three(["x", "y", "z"], &|i, r| {
                    (r.tool_position[i] - start[i]) * 1e3
                }),
            ),
            panel("tool orientation, ZXZ angles (deg)", angles),
        ],
    }
}

/// A panel of curves against the log's time, s.
fn panel(title: &str, curves: Vec<Curve>) -> Panel {
    Panel {
        title: title.to_string(),
        x_desc: "time (s)".into(),
        y_desc: None,
        x: XAxis::Fit,
        y: YAxis::Fit,
        y_labels: None,
        line: None,
        curves,
    }
}

/// Removes the 2 pi jumps of an angle (rad) so the curve stays continuous.
fn unwrap(points: &mut [(f64, f64)]) {
    let tau = std::f64::consts::TAU;
    let mut offset = 0.0;
    for k in 1..points.len() {
        let raw_prev = points[k - 1].1 - offset;
        let jump = points[k].1 - raw_prev;
        offset += -tau * (jump / tau).round();
        points[k].1 += offset;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwrap_removes_the_jump_through_pi() {
        // An angle turning steadily through +pi, as atan2 reports it.
        let truth: Vec<f64> = (0..40).map(|k| 2.9 + 0.02 * f64::from(k)).collect();
        let mut points: Vec<(f64, f64)> = truth
            .iter()
            .enumerate()
            .map(|(k, a)| (k as f64, (a.sin()).atan2(a.cos())))
            .collect();
        assert!(points.iter().any(|p| p.1 < 0.0), "the raw angle wraps");
        unwrap(&mut points);
        for (p, t) in points.iter().zip(&truth) {
            assert!((p.1 - t).abs() < 1e-12, "{} vs {t}", p.1);
        }
    }
}
