//! Plots of a replay: RCM error, external force and moment, tool position and the ZXZ angles
//! (the paper's figure 8) against time, one panel each, as PNG or SVG (by the file's extension).
//!
//! Text is drawn with a system TrueType font (plotters' `ttf` feature). A machine without
//! fonts still gets its plot: when drawing the text fails, the plot is drawn again without any
//! text (curves, axes and grid only), and the legend order is fixed (x red, y green, z blue;
//! A red, B green, C blue) so the curves stay readable.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::ReplayError;
use crate::signals::Signals;

/// Largest number of points drawn per curve; longer logs are decimated by striding.
const MAX_POINTS: usize = 4000;

/// Image size, pixels.
const SIZE: (u32, u32) = (1200, 1400);

/// One curve: its label, colour and points (s, value).
struct Curve {
    label: &'static str,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

/// One panel: its title, unit and curves.
struct Panel {
    title: &'static str,
    curves: Vec<Curve>,
}

fn panels(signals: &Signals) -> Vec<Panel> {
    let stride = signals.rows.len().div_ceil(MAX_POINTS).max(1);
    let rows: Vec<_> = signals.rows.iter().step_by(stride).collect();
    let curve = |label, color, f: &dyn Fn(&crate::signals::Row) -> f64| Curve {
        label,
        color,
        points: rows.iter().map(|r| (r.time_s, f(r))).collect(),
    };
    let xyz = [RED, GREEN, BLUE];
    vec![
        Panel {
            title: "RCM error (mm)",
            curves: vec![curve("|e|", BLACK, &|r| r.rcm_error * 1e3)],
        },
        Panel {
            title: "external force, world (N)",
            curves: (0..3)
                .map(|i| curve(["Fx", "Fy", "Fz"][i], xyz[i], &move |r| r.wrench_world[i]))
                .collect(),
        },
        Panel {
            title: "external moment, world, about the trocar (N m)",
            curves: (0..3)
                .map(|i| {
                    curve(["Tx", "Ty", "Tz"][i], xyz[i], &move |r| {
                        r.wrench_world[3 + i]
                    })
                })
                .collect(),
        },
        Panel {
            title: "tool position from its start, world (mm)",
            curves: (0..3)
                .map(|i| {
                    let start = signals.rows[0].tool_position[i];
                    curve(["x", "y", "z"][i], xyz[i], &move |r| {
                        (r.tool_position[i] - start) * 1e3
                    })
                })
                .collect(),
        },
        Panel {
            title: "tool orientation, ZXZ angles (deg)",
            curves: (0..3)
                .map(|i| {
                    let mut c = curve(["A", "B", "C"][i], xyz[i], &move |r| r.zxz[i]);
                    unwrap(&mut c.points);
                    for p in &mut c.points {
                        p.1 = p.1.to_degrees();
                    }
                    c
                })
                .collect(),
        },
    ]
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

/// The axis range of `values`: their finite minimum and maximum, padded by 5 % (at least
/// 1e-9) on each side; (0, 1) when none is finite.
pub fn axis_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

fn draw_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Panel],
    text: bool,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((panels.len(), 1));
    for (panel, area) in panels.iter().zip(areas) {
        let (t0, t1) = axis_range(
            panel
                .curves
                .iter()
                .flat_map(|c| c.points.iter().map(|p| p.0)),
        );
        let (y0, y1) = axis_range(
            panel
                .curves
                .iter()
                .flat_map(|c| c.points.iter().map(|p| p.1)),
        );
        let mut builder = ChartBuilder::on(&area);
        builder.margin(8);
        if text {
            builder
                .caption(panel.title, ("sans-serif", 18))
                .x_label_area_size(28)
                .y_label_area_size(64);
        }
        let mut chart = builder
            .build_cartesian_2d(t0..t1, y0..y1)
            .map_err(|e| e.to_string())?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("time (s)");
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| e.to_string())?;
        for c in &panel.curves {
            let series = chart
                .draw_series(LineSeries::new(c.points.iter().copied(), c.color))
                .map_err(|e| e.to_string())?;
            if text {
                let color = c.color;
                series
                    .label(c.label)
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

fn draw_file(path: &Path, panels: &[Panel], text: bool) -> Result<(), String> {
    let svg = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    if svg {
        let root = SVGBackend::new(path, SIZE).into_drawing_area();
        draw_on(&root, panels, text)
    } else {
        let root = BitMapBackend::new(path, SIZE).into_drawing_area();
        draw_on(&root, panels, text)
    }
}

/// Draws `signals` into `path` (`.svg`: SVG, `.png`: PNG).
pub fn draw(signals: &Signals, path: &Path) -> Result<(), ReplayError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("png" | "svg")) {
        return Err(ReplayError::Plot {
            path: path.to_path_buf(),
            message: "the file name must end in .png or .svg".into(),
        });
    }
    if signals.rows.is_empty() {
        return Err(ReplayError::Plot {
            path: path.to_path_buf(),
            message: "nothing to draw: no steps were replayed".into(),
        });
    }
    let panels = panels(signals);
    // Without a usable font the text fails to draw; the curves alone are still worth having.
    draw_file(path, &panels, true)
        .or_else(|_| draw_file(path, &panels, false))
        .map_err(|message| ReplayError::Plot {
            path: path.to_path_buf(),
            message,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signals::Row;

    fn signals() -> Signals {
        let rows = (0..500)
            .map(|k| {
                let t = f64::from(k) * 1e-3;
                Row {
                    time_s: t,
                    state: "co-working",
                    q: vec![0.0; 6],
                    cmd_mode: "position",
                    cmd: vec![0.0; 6],
                    wrench_sensor: [0.0; 6],
                    wrench_world: [t.sin(), 0.0, 0.0, 0.0, 0.1 * t, 0.0],
                    tool_position: [0.1 * t, 0.2, 0.3],
                    zxz: [0.0, 3.0, 0.0],
                    rcm_error: 1e-4 * t,
                    trocar_force: 0.0,
                    what_if: None,
                }
            })
            .collect();
        Signals { joints: 6, rows }
    }

    #[test]
    fn the_text_free_fallback_still_draws_the_curves() {
        let dir = tempfile::tempdir().expect("temp dir");
        let panels = panels(&signals());
        let with_text = dir.path().join("text.png");
        let without = dir.path().join("plain.png");
        draw_file(&with_text, &panels, true).expect("drawn with text");
        draw_file(&without, &panels, false).expect("drawn without text");
        let a = std::fs::read(&with_text).expect("png");
        let b = std::fs::read(&without).expect("png");
        assert_eq!(&b[..4], b"\x89PNG");
        // Both hold curves; the one with captions and labels has more to encode.
        assert!(b.len() > 5_000, "{}", b.len());
        assert!(a.len() > b.len(), "{} vs {}", a.len(), b.len());
    }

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
