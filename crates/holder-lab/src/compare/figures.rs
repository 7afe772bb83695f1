//! The paper's figures, drawn from the comparison's logs:
//! - figure 2: the pivot answering the same push for several rotational virtual masses M;
//! - figure 3: the tool origin's speed for several dampings B (and B/M), with the paper's
//!   0.5 m/s line, and the peak speed against B/M next to what F/B predicts;
//! - figures 8 and 9: push-x at the command and at the servo level (RCM error, the hand's
//!   force and moment, the tool's position and its ZXZ angles A, B, C), through
//!   the replay's signals of the log ([`crate::plot::signals`]).
//!
//! PNG files, drawn by [`crate::plot`] (without text where no font is usable); this module
//! says what each figure shows.

use std::path::{Path, PathBuf};

use crate::metrics::{Motion, RunLog, steady_response, touch_window};
use crate::plot::{Curve, Figure, HLine, Layout, Legend, Marks, Panel, XAxis, YAxis};
use anyhow::{Context, Result};
use nalgebra::Vector3;
use plotters::prelude::{RGBColor, SeriesLabelPosition};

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

/// A labelled curve of the comparison's figures, 2 px wide; `dots` draws markers instead of
/// a line.
fn curve(label: String, color: RGBColor, points: Vec<(f64, f64)>, dots: bool) -> Curve {
    Curve {
        label: Some(label),
        color,
        width: 2,
        marks: if dots { Marks::Dots } else { Marks::Line },
        points,
    }
}

/// A panel of the comparison's figures: its title, axis names, curves and an optional
/// horizontal line (its value, label).
fn panel(title: String, x: &str, y: &str, curves: Vec<Curve>, line: Option<(f64, &str)>) -> Panel {
    Panel {
        title,
        x_desc: x.into(),
        y_desc: Some(y.into()),
        x: XAxis::Fit,
        y: YAxis::Fit,
        y_labels: None,
        line: line.map(|(y, label)| HLine {
            y,
            label: label.into(),
        }),
        curves,
    }
}

/// Draws `panels` into the PNG at `path`, 420 px of height each, with their legends at the
/// upper right.
fn draw(path: &Path, panels: Vec<Panel>) -> Result<()> {
    let figure = Figure {
        size: (1100, 420 * panels.len() as u32),
        layout: Layout {
            margin: 10,
            x_label_area: 36,
            y_label_area: 64,
            legend: Some(Legend {
                position: SeriesLabelPosition::UpperRight,
                background_opacity: 0.85,
            }),
        },
        panels,
    };
    crate::plot::draw(path, &figure).map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))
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
            .map(|(i, (m, log, _))| {
                curve(
                    format!("M = {m} kg m^2"),
                    COLORS[i % COLORS.len()],
                    pivot_angle(log),
                    false,
                )
            })
            .collect();
        panels.push(panel(
            format!(
                "figure 2, {level} level: pivot angle under a 5 N push, B = 2 N m s/rad, several M"
            ),
            "time (s)",
            "pivot angle (deg)",
            curves,
            None,
        ));
    }
    if panels.is_empty() {
        return Ok(false);
    }
    draw(path, panels)?;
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
            .map(|(i, (b, log, _))| {
                curve(
                    format!("B = {b} N m s/rad (B/M = {:.0} 1/s)", b / FIG3_MASS),
                    COLORS[i % COLORS.len()],
                    origin_speed(log)
                        .into_iter()
                        .filter(|p| touch_window(log).is_some_and(|w| p.0 <= w.1 + 1.0))
                        .collect(),
                    false,
                )
            })
            .collect();
        panels.push(panel(
            format!(
                "figure 3, {level} level: tool origin speed under a 15 N push, M = {FIG3_MASS} kg m^2, several B"
            ),
            "time (s)",
            "speed (m/s)",
            curves,
            Some((0.5, "0.5 m/s")),
        ));
        let measured: Vec<(f64, f64)> = runs
            .iter()
            .map(|(b, _, r)| (b / FIG3_MASS, r.metrics.peak_tool_speed))
            .collect();
        peaks.push(curve(
            format!("{level} level, measured peak"),
            COLORS[3 * li],
            measured,
            true,
        ));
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
            peaks.push(curve(
                "F/B (model, unclamped)".into(),
                COLORS[5],
                predicted,
                false,
            ));
        }
    }
    if panels.is_empty() {
        return Ok(false);
    }
    panels.push(panel(
        "figure 3: peak tool origin speed against B/M".into(),
        "B/M (1/s)",
        "peak speed (m/s)",
        peaks,
        Some((0.5, "0.5 m/s")),
    ));
    draw(path, panels)?;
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
        let (_, signals) =
            holder_replay::replay_with_signals(&r.path, &holder_replay::ReplayOptions::default())
                .with_context(|| format!("drawing {}", path.display()))?;
        crate::plot::signals::draw(&signals, &path)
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
