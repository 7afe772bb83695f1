//! Every figure of the laboratory, drawn one way: panels stacked top to bottom in one image,
//! each with its title, axes, grid and curves, written as SVG or PNG by the file's extension.
//!
//! Callers say what to draw and this module draws it: the replay's signals ([`signals`],
//! `holder replay --plot` and the comparison's figures 8 and 9), the bench loop's histograms
//! (`crate::loop_plot`, `holder bench loop --plot`) and the comparison's figures 2 and 3
//! (`crate::compare::figures`).
//!
//! Text is drawn with a system TrueType font (plotters' `ttf` feature). A machine without fonts
//! still gets its figure: when drawing the text fails, the figure is drawn again without any
//! text (curves, axes and grid only). Each caller gives its curves fixed colours, so they stay
//! readable without a legend.

pub mod signals;

use std::fmt;
use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// A figure: its size, the look its panels share, and the panels from top to bottom.
#[derive(Clone, Debug)]
pub struct Figure {
    /// Image size, pixels.
    pub size: (u32, u32),
    /// Margins, label areas and legend, the same for every panel.
    pub layout: Layout,
    /// The panels, each an equal share of the image's height.
    pub panels: Vec<Panel>,
}

/// What every panel of a figure shares, in pixels.
#[derive(Clone, Debug)]
pub struct Layout {
    /// Space around each panel's chart.
    pub margin: u32,
    /// Height of the x axis' labels under each chart (drawn with text only).
    pub x_label_area: u32,
    /// Width of the y axis' labels beside each chart (drawn with text only).
    pub y_label_area: u32,
    /// The legend of each panel's labelled curves and line (drawn with text only); `None`
    /// draws none.
    pub legend: Option<Legend>,
}

/// Where a panel's legend goes and how much of the chart it hides.
#[derive(Clone, Debug)]
pub struct Legend {
    /// Its place in the chart.
    pub position: SeriesLabelPosition,
    /// The opacity of its white background, 0 to 1.
    pub background_opacity: f64,
}

/// The x axis of a panel: linear.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum XAxis {
    /// Fitted to the curves' values ([`axis_range`]).
    Fit,
    /// From the first value to the second, in the curves' unit.
    Span(f64, f64),
}

/// The y axis of a panel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum YAxis {
    /// Linear, fitted to the curves' values and the panel's line ([`axis_range`]).
    Fit,
    /// Logarithmic, from the first value to the second (both positive), in the curves' unit.
    Log(f64, f64),
}

/// How a curve's points are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marks {
    /// A line through the points, in order.
    Line,
    /// A filled dot (5 px radius) on each point.
    Dots,
}

/// One curve of a panel.
#[derive(Clone, Debug)]
pub struct Curve {
    /// Its name in the legend; `None` leaves it out of the legend.
    pub label: Option<String>,
    /// Its colour.
    pub color: RGBColor,
    /// Its line width, pixels.
    pub width: u32,
    /// A line or dots.
    pub marks: Marks,
    /// Its points (x, y), in the axes' units.
    pub points: Vec<(f64, f64)>,
}

/// A dashed black horizontal line across a panel, with its name in the legend.
#[derive(Clone, Debug)]
pub struct HLine {
    /// Where it crosses the y axis, in the y axis' unit.
    pub y: f64,
    /// Its name in the legend.
    pub label: String,
}

/// One panel: a chart with its title, axes and curves.
#[derive(Clone, Debug)]
pub struct Panel {
    /// The caption above the chart.
    pub title: String,
    /// The x axis' name.
    pub x_desc: String,
    /// The y axis' name, if it has one.
    pub y_desc: Option<String>,
    /// The x axis' range.
    pub x: XAxis,
    /// The y axis' range and scale.
    pub y: YAxis,
    /// How the y axis' tick values are written (default: plotters' own).
    pub y_labels: Option<fn(f64) -> String>,
    /// A horizontal line drawn under the curves.
    pub line: Option<HLine>,
    /// The curves, drawn in order.
    pub curves: Vec<Curve>,
}

/// Why a figure was not drawn.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PlotError {
    /// The file's name ends in neither `.png` nor `.svg`.
    Extension,
    /// Drawing failed, with text and without (the drawing library's message).
    Draw(String),
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlotError::Extension => f.write_str("the file name must end in .png or .svg"),
            PlotError::Draw(message) => f.write_str(message),
        }
    }
}

impl std::error::Error for PlotError {}

/// Refuses a file name that ends in neither `.png` nor `.svg` (in any case).
pub fn check_path(path: &Path) -> Result<(), PlotError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if matches!(ext.as_deref(), Some("png" | "svg")) {
        Ok(())
    } else {
        Err(PlotError::Extension)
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

/// Draws `figure` into `path`: SVG for a name ending in `.svg`, PNG for `.png`. Without a usable
/// font the text fails to draw, and the figure is drawn again without it.
pub fn draw(path: &Path, figure: &Figure) -> Result<(), PlotError> {
    check_path(path)?;
    draw_file(path, figure, true)
        .or_else(|_| draw_file(path, figure, false))
        .map_err(PlotError::Draw)
}

/// Draws `figure` into `path` once, with or without text.
fn draw_file(path: &Path, figure: &Figure, text: bool) -> Result<(), String> {
    let svg = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    if svg {
        draw_on(
            &SVGBackend::new(path, figure.size).into_drawing_area(),
            figure,
            text,
        )
    } else {
        draw_on(
            &BitMapBackend::new(path, figure.size).into_drawing_area(),
            figure,
            text,
        )
    }
}

/// Draws `figure`'s panels on `root`, one under the other.
fn draw_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &Figure,
    text: bool,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((figure.panels.len(), 1));
    for (panel, area) in figure.panels.iter().zip(areas) {
        draw_panel(&area, &figure.layout, panel, text)?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Draws one panel on `area`: its chart's frame and caption, then its axes and curves.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    layout: &Layout,
    panel: &Panel,
    text: bool,
) -> Result<(), String> {
    let points = || panel.curves.iter().flat_map(|c| c.points.iter());
    let (x0, x1) = match panel.x {
        XAxis::Fit => axis_range(points().map(|p| p.0)),
        XAxis::Span(a, b) => (a, b),
    };
    let mut builder = ChartBuilder::on(area);
    builder.margin(layout.margin);
    if text {
        builder
            .caption(&panel.title, ("sans-serif", 18))
            .x_label_area_size(layout.x_label_area)
            .y_label_area_size(layout.y_label_area);
    }
    match panel.y {
        YAxis::Fit => {
            let ys = points()
                .map(|p| p.1)
                .chain(panel.line.as_ref().map(|l| l.y));
            let (y0, y1) = axis_range(ys);
            let chart = builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| e.to_string())?;
            draw_chart(chart, layout, panel, text)
        }
        YAxis::Log(y0, y1) => {
            let chart = builder
                .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                .map_err(|e| e.to_string())?;
            draw_chart(chart, layout, panel, text)
        }
    }
}

/// Draws a panel's grid and axes, its line, its curves and its legend into `chart`, whose y
/// axis is linear or logarithmic.
fn draw_chart<'a, DB, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    layout: &Layout,
    panel: &Panel,
    text: bool,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let y_labels = panel.y_labels.map(|f| move |v: &f64| f(*v));
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(panel.x_desc.as_str());
        if let Some(y) = &panel.y_desc {
            mesh.y_desc(y.as_str());
        }
        if let Some(f) = &y_labels {
            mesh.y_label_formatter(f);
        }
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    if let Some(line) = &panel.line {
        let x = chart.x_range();
        let series = chart
            .draw_series(DashedLineSeries::new(
                [(x.start, line.y), (x.end, line.y)],
                8,
                6,
                BLACK.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?;
        if text {
            series
                .label(line.label.as_str())
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
        }
    }
    for c in &panel.curves {
        let color = c.color;
        let series = match c.marks {
            Marks::Line => chart.draw_series(LineSeries::new(
                c.points.iter().copied(),
                color.stroke_width(c.width),
            )),
            Marks::Dots => {
                chart.draw_series(c.points.iter().map(|p| Circle::new(*p, 5, color.filled())))
            }
        }
        .map_err(|e| e.to_string())?;
        if let (true, Some(label)) = (text, &c.label) {
            series
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color));
        }
    }
    if let (true, Some(legend)) = (text, &layout.legend) {
        chart
            .configure_series_labels()
            .position(legend.position.clone())
            .background_style(WHITE.mix(legend.background_opacity))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure() -> Figure {
        let rows = (0..500)
            .map(|k| {
                let t = f64::from(k) * 1e-3;
                holder_replay::signals::Row {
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
        signals::figure(&holder_replay::signals::Signals { joints: 6, rows })
    }

    #[test]
    fn the_text_free_fallback_still_draws_the_curves() {
        let dir = tempfile::tempdir().expect("temp dir");
        let figure = figure();
        let with_text = dir.path().join("text.png");
        let without = dir.path().join("plain.png");
        draw_file(&with_text, &figure, true).expect("drawn with text");
        draw_file(&without, &figure, false).expect("drawn without text");
        let a = std::fs::read(&with_text).expect("png");
        let b = std::fs::read(&without).expect("png");
        assert_eq!(&b[..4], b"\x89PNG");
        // Both hold curves; the one with captions and labels has more to encode.
        assert!(b.len() > 5_000, "{}", b.len());
        assert!(a.len() > b.len(), "{} vs {}", a.len(), b.len());
    }

    #[test]
    fn a_name_that_is_neither_png_nor_svg_is_refused() {
        assert_eq!(check_path(Path::new("a.PNG")), Ok(()));
        assert_eq!(check_path(Path::new("a.svg")), Ok(()));
        for name in ["a.jpg", "a.pdf", "png"] {
            assert_eq!(
                check_path(Path::new(name)),
                Err(PlotError::Extension),
                "{name}"
            );
        }
    }
}
