//! The histogram plot of `holder bench loop`: one panel per quantity (cycle-period jitter,
//! wake-up latency, sample-to-command, compute), the system's distribution in red and the bare
//! reference loop's in blue, each as the share of its own cycles per bin (so runs of different
//! lengths compare) on a logarithmic axis, as PNG or SVG by the file's extension. It says what
//! to draw; [`crate::plot`] draws it (without text where no font is usable: red the system,
//! blue the reference).

use std::path::Path;

use anyhow::{Result, anyhow, bail};
use hdrhistogram::Histogram;
use plotters::prelude::{BLUE, RED};

use crate::bench_loop::LoopReport;
use crate::plot::{Curve, Figure, Layout, Marks, Panel, PlotError, XAxis, YAxis};

/// Bins per panel.
const BINS: usize = 120;

/// Image size, pixels.
const SIZE: (u32, u32) = (1200, 1300);

/// Refuses a plot file name that is neither .png nor .svg.
pub fn check_path(path: &Path) -> Result<()> {
    if crate::plot::check_path(path).is_err() {
        bail!(
            "{}: the plot's file name must end in .png or .svg",
            path.display()
        );
    }
    Ok(())
}

/// Counts of `h` in `BINS` equal bins over [0, top) us; values at or above `top` go into the
/// last bin. Returns the bins' left edges (us) and counts.
fn bins(h: &Histogram<u64>, top_us: f64) -> Vec<(f64, u64)> {
    let width = top_us / BINS as f64;
    let mut counts = vec![0u64; BINS];
    for v in h.iter_recorded() {
        let us = h.median_equivalent(v.value_iterated_to()) as f64 * 1e-3;
        let k = ((us / width) as usize).min(BINS - 1);
        counts[k] += v.count_at_value();
    }
    counts
        .into_iter()
        .enumerate()
        .map(|(k, c)| (k as f64 * width, c))
        .collect()
}

/// The panel of one measured quantity: the system's histogram and the reference's, if any.
fn panel(m: &crate::bench_loop::Metric) -> Panel {
    let hists: Vec<&Histogram<u64>> = std::iter::once(&m.system)
        .chain(m.reference.as_ref())
        .collect();
    // The axis reaches a little past the largest p99.9, so the tail shows and a lone outlier
    // does not squash the body into one bin.
    let top = hists
        .iter()
        .map(|h| h.value_at_quantile(0.999))
        .max()
        .unwrap_or(1) as f64
        * 1.25e-3;
    let top_us = top.max(1.0);
    let counted: Vec<Vec<(f64, u64)>> = hists.iter().map(|h| bins(h, top_us)).collect();
    let total = |bins: &[(f64, u64)]| bins.iter().map(|b| b.1).sum::<u64>().max(1) as f64;
    // The axis starts at half of one cycle's share in the longest run: an empty bin sits on
    // the floor, a single cycle just above it.
    let floor = 0.5 / counted.iter().map(|c| total(c)).fold(1.0, f64::max);
    let width = top_us / BINS as f64;
    let curves = counted
        .iter()
        .zip([RED, BLUE])
        .map(|(bins, color)| {
            let n = total(bins);
            Curve {
                label: None,
                color,
                width: 2,
                marks: Marks::Line,
                // A step outline: each bin's share across its width.
                points: bins
                    .iter()
                    .flat_map(|&(x, c)| {
                        let y = (c as f64 / n).max(floor);
                        [(x, y), (x + width, y)]
                    })
                    .collect(),
            }
        })
        .collect();
    Panel {
        title: format!(
            "{} (us){}",
            m.name,
            if m.reference.is_some() {
                "; red system, blue bare reference"
            } else {
                ""
            }
        ),
        x_desc: "us".into(),
        y_desc: Some("share of cycles".into()),
        x: XAxis::Span(0.0, top_us),
        y: YAxis::Log(floor, 1.5),
        y_labels: Some(share_label),
        line: None,
        curves,
    }
}

/// A tick label of the log-scaled share axis: the power of ten it stands for (`1`, `0.1`,
/// `0.01`, then `1e-3`, `1e-4`, ...), which the axis computes with rounding errors, or another
/// value to two significant digits.
fn share_label(v: f64) -> String {
    let e = v.log10().round();
    let power = 10f64.powf(e);
    if (v / power - 1.0).abs() < 1e-6 {
        if e >= -2.0 {
            format!("{power}")
        } else {
            format!("1e{}", e as i32)
        }
    } else {
        format!("{v:.1e}")
    }
}

/// The report's histograms as a figure, one panel per quantity.
fn figure(r: &LoopReport) -> Figure {
    Figure {
        size: SIZE,
        layout: Layout {
            margin: 8,
            x_label_area: 28,
            y_label_area: 64,
            legend: None,
        },
        panels: r.metrics.iter().map(panel).collect(),
    }
}

/// Draws the report's histograms into `path` (.png or .svg).
pub fn draw(r: &LoopReport, path: &Path) -> Result<()> {
    check_path(path)?;
    crate::plot::draw(path, &figure(r)).map_err(|e| match e {
        PlotError::Draw(e) => anyhow!("{}: cannot draw the plot: {e}", path.display()),
        PlotError::Extension => anyhow!("{}: {e}", path.display()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn share_ticks_read_as_powers_of_ten() {
        // What the log axis hands over for 1e-4 and 1e-5, and exact powers.
        assert_eq!(share_label(9.99999999e-5), "1e-4");
        assert_eq!(share_label(1.0000000001e-5), "1e-5");
        assert_eq!(share_label(1.0), "1");
        assert_eq!(share_label(0.1), "0.1");
        assert_eq!(share_label(0.0099999999), "0.01");
        assert_eq!(share_label(0.001), "1e-3");
        // Anything else keeps two significant digits.
        assert_eq!(share_label(0.25), "2.5e-1");
    }

    #[test]
    fn bins_count_every_value_and_clamp_the_tail_into_the_last_bin() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
        for v in [1_000u64, 1_000, 2_000, 50_000, 900_000] {
            h.record(v).unwrap();
        }
        // 120 bins over [0, 120) us: 1 us bins.
        let b = bins(&h, 120.0);
        assert_eq!(b.len(), BINS);
        assert_eq!(b.iter().map(|x| x.1).sum::<u64>(), 5);
        assert_eq!(b[1].1, 2);
        assert_eq!(b[2].1, 1);
        assert_eq!(b[50].1, 1);
        // 900 us lies past the axis: counted in the last bin.
        assert_eq!(b[BINS - 1].1, 1);
    }
}
