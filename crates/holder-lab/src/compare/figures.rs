//! The paper's figures, drawn from the comparison's logs:
//! - figure 2: the pivot answering the same push for several rotational virtual masses M;
//! - figure 3: the tool origin's speed for several dampings B (and B/M), with the paper's
//!   0.5 m/s line, and the peak speed against B/M next to what F/B predicts;
//! - figures 8 and 9: push-x at the command and at the servo level (RCM error, the hand's
//!   force and moment, the tool's position and its ZXZ angles A, B, C), through
//!   `holder_replay`'s replay plot of the log.
//!
//! PNG files; text uses a system font, and without one the curves are drawn alone (as
//! `holder_replay::plot` does).

use std::path::{Path, PathBuf};

use crate::metrics::{Motion, RunLog, steady_response, touch_window};
use anyhow::{Context, Result};
use holder_replay::plot::axis_range;
use nalgebra::Vector3;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::RunResult;
use super::plan::{FIG3_MASS, Group, LEVELS};

const COLORS: [RGBColor; 6] = [
    RGBColor(200, 30, 30),
    RGBColor(230, 140, 0),
    RGBColor(30, 150, 30),
    RGBColor(30, 60, 210),
    RGBColor(140, 30, 170),
    RGBColor(0, 0, 0),
];

/// One curve: label, colour, points; `dots` draws markers instead of a line.
struct Curve {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
    dots: bool,
}

/// One panel: title, axis names, curves and an optional horizontal line (its value, label).
struct Panel {
    title: String,
    x: &'static str,
    y: &'static str,
    curves: Vec<Curve>,
    line: Option<(f64, &'static str)>,
}

fn draw_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Panel],
    text: bool,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((panels.len(), 1));
    for (panel, area) in panels.iter().zip(areas) {
        let xs = panel
            .curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.0));
        let (x0, x1) = axis_range(xs);
        let ys = panel
            .curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.1))
            .chain(panel.line.map(|l| l.0));
        let (y0, y1) = axis_range(ys);
        let mut builder = ChartBuilder::on(&area);
        builder.margin(10);
        if text {
            builder
                .caption(&panel.title, ("sans-serif", 18))
                .x_label_area_size(36)
                .y_label_area_size(64);
        }
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc(panel.x).y_desc(panel.y);
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw().map_err(|e| e.to_string())?;
        if let Some((y, label)) = panel.line {
            let s = chart
                .draw_series(DashedLineSeries::new(
                    [(x0, y), (x1, y)],
                    8,
                    6,
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?;
            if text {
                s.label(label)
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
            }
        }
        for c in &panel.curves {
            let color = c.color;
            let series = if c.dots {
                chart
                    .draw_series(c.points.iter().map(|p| Circle::new(*p, 5, color.filled())))
                    .map_err(|e| e.to_string())?
            } else {
                chart
                    .draw_series(LineSeries::new(
                        c.points.iter().copied(),
                        color.stroke_width(2),
                    ))
                    .map_err(|e| e.to_string())?
            };
            if text {
                series
                    .label(c.label.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color));
            }
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

fn draw(path: &Path, panels: &[Panel]) -> Result<()> {
    let size = (1100, 420 * panels.len() as u32);
    let attempt = |text: bool| {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        draw_on(&root, panels, text)
    };
    attempt(true)
        .or_else(|_| attempt(false))
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))
}

/// The angle of the shaft from its direction at the touch, over the run, (s, deg).
fn pivot_angle(run: &RunLog) -> Vec<(f64, f64)> {
    let Some((touch, _)) = touch_window(run) else {
        return Vec::new();
    };
    let Some(start) = run.truth_at(touch) else {
        return Vec::new();
    };
    let z0 = start.rotation * Vector3::z();
    run.truth
        .iter()
        .step_by(5)
        .map(|s| {
            let z = s.rotation * Vector3::z();
            (s.t, z.dot(&z0).clamp(-1.0, 1.0).acos().to_degrees())
        })
        .collect()
}

/// The tool origin's speed over the run, (s, m/s), central differences over 2 ms.
fn origin_speed(run: &RunLog) -> Vec<(f64, f64)> {
    run.truth
        .windows(3)
        .step_by(2)
        .filter(|w| w[2].t > w[0].t)
        .map(|w| (w[1].t, (w[2].tool - w[0].tool).norm() / (w[2].t - w[0].t)))
        .collect()
}

fn series_of<'a>(
    results: &'a [RunResult],
    level: &str,
    pick: impl Fn(&Group) -> Option<f64>,
) -> Vec<(f64, &'a RunLog, &'a RunResult)> {
    let mut v: Vec<_> = results
        .iter()
        .filter(|r| r.spec.level == level)
        .filter_map(|r| Some((pick(&r.spec.group)?, r.log.as_ref()?, r)))
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

fn figure2(results: &[RunResult], path: &Path) -> Result<bool> {
    let mut panels = Vec::new();
    for level in LEVELS {
        let runs = series_of(results, level, |g| match g {
            Group::Mass(m) => Some(*m),
            _ => None,
        });
        if runs.is_empty() {
            continue;
        }
        let curves = runs
            .iter()
            .enumerate()
            .map(|(i, (m, log, _))| Curve {
                label: format!("M = {m} kg m^2"),
                color: COLORS[i % COLORS.len()],
                points: pivot_angle(log),
                dots: false,
            })
            .collect();
        panels.push(Panel {
            title: format!(
                "figure 2, {level} level: pivot angle under a 5 N push, B = 2 N m s/rad, several M"
            ),
            x: "time (s)",
            y: "pivot angle (deg)",
            curves,
            line: None,
        });
    }
    if panels.is_empty() {
        return Ok(false);
    }
    draw(path, &panels)?;
    Ok(true)
}

fn figure3(results: &[RunResult], path: &Path) -> Result<bool> {
    let mut panels = Vec::new();
    let mut peaks = Vec::new();
    for (li, level) in LEVELS.into_iter().enumerate() {
        let runs = series_of(results, level, |g| match g {
            Group::Damping(b) => Some(*b),
            _ => None,
        });
        if runs.is_empty() {
            continue;
        }
        let curves = runs
            .iter()
            .enumerate()
            .map(|(i, (b, log, _))| Curve {
                label: format!("B = {b} N m s/rad (B/M = {:.0} 1/s)", b / FIG3_MASS),
                color: COLORS[i % COLORS.len()],
                points: origin_speed(log)
                    .into_iter()
                    .filter(|p| touch_window(log).is_some_and(|w| p.0 <= w.1 + 1.0))
                    .collect(),
                dots: false,
            })
            .collect();
        panels.push(Panel {
            title: format!(
                "figure 3, {level} level: tool origin speed under a 15 N push, M = {FIG3_MASS} kg m^2, several B"
            ),
            x: "time (s)",
            y: "speed (m/s)",
            curves,
            line: Some((0.5, "0.5 m/s")),
        });
        let measured: Vec<(f64, f64)> = runs
            .iter()
            .map(|(b, _, r)| (b / FIG3_MASS, r.metrics.peak_tool_speed))
            .collect();
        peaks.push(Curve {
            label: format!("{level} level, measured peak"),
            color: COLORS[3 * li],
            points: measured,
            dots: true,
        });
        if li == 0 {
            // F/B at the tool origin: the steady pivot rate the model predicts for the measured
            // moment, times the origin's distance from the trocar.
            let predicted: Vec<(f64, f64)> = runs
                .iter()
                .filter_map(|(b, log, _)| {
                    let (_, rate) = steady_response(log, Motion::Pivot)?;
                    let s = log.truth_at(log.co_working_start()?)?;
                    let r = (s.tool - log.trocar()?).norm();
                    Some((b / FIG3_MASS, rate * r))
                })
                .collect();
            peaks.push(Curve {
                label: "F/B (model, unclamped)".into(),
                color: COLORS[5],
                points: predicted,
                dots: false,
            });
        }
    }
    if panels.is_empty() {
        return Ok(false);
    }
    panels.push(Panel {
        title: "figure 3: peak tool origin speed against B/M".into(),
        x: "B/M (1/s)",
        y: "peak speed (m/s)",
        curves: peaks,
        line: Some((0.5, "0.5 m/s")),
    });
    draw(path, &panels)?;
    Ok(true)
}

/// Figures 8 and 9: push-x on the nominal plant from a tilted start, drawn by the replay's plot.
fn figure8_9(results: &[RunResult], out: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for (level, name) in [("command", "figure8.png"), ("servo", "figure9.png")] {
        let Some(r) = results
            .iter()
            .find(|r| r.spec.group == Group::Tilted && r.spec.level == level)
        else {
            continue;
        };
        let path = out.join(name);
        let options = holder_replay::ReplayOptions {
            plot: Some(path.clone()),
            ..Default::default()
        };
        holder_replay::replay(&r.path, &options)
            .with_context(|| format!("drawing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

/// Draws every figure the results allow into `out`; returns the files written.
pub fn draw_all(results: &[RunResult], out: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let p2 = out.join("figure2.png");
    if figure2(results, &p2)? {
        written.push(p2);
    }
    let p3 = out.join("figure3.png");
    if figure3(results, &p3)? {
        written.push(p3);
    }
    written.extend(figure8_9(results, out)?);
    Ok(written)
}
