//! The seed spread: each row of the paper's table runs with [`super::plan::SEEDS`] seeds, and a
//! figure is reported as the median over them with its range. A difference between two designs
//! counts only where the ranges do not overlap; within them it is noise.

use crate::metrics::RunMetrics;

use super::RunResult;
use super::plan::Group;

/// A figure over a row's seeds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    /// The median.
    pub median: f64,
    /// The smallest value.
    pub min: f64,
    /// The largest value.
    pub max: f64,
    /// How many runs had the figure.
    pub n: usize,
}

impl Spread {
    /// The spread of `values`; `None` when there are none.
    pub fn of(mut values: Vec<f64>) -> Option<Spread> {
        values.retain(|v| v.is_finite());
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let n = values.len();
        let median = if n % 2 == 1 {
            values[n / 2]
        } else {
            0.5 * (values[n / 2 - 1] + values[n / 2])
        };
        Some(Spread {
            median,
            min: values[0],
            max: values[n - 1],
            n,
        })
    }

    /// The width of the range.
    pub fn width(&self) -> f64 {
        self.max - self.min
    }

    /// `median [min, max]` with `digits` decimals (only the median for a single run).
    pub fn show(&self, digits: usize) -> String {
        if self.n == 1 || self.width() == 0.0 {
            format!("{:.digits$}", self.median)
        } else {
            format!(
                "{:.digits$} [{:.digits$}, {:.digits$}]",
                self.median, self.min, self.max
            )
        }
    }
}

/// Which of two spreads is lower beyond the seed spread: `Some(true)` when `a` lies wholly
/// below `b`, `Some(false)` when `b` lies wholly below `a`, `None` when the ranges overlap or
/// differ by less than `floor` (a difference too small to matter, in the figure's unit).
pub fn lower(a: &Spread, b: &Spread, floor: f64) -> Option<bool> {
    if a.max < b.min && b.min - a.max > floor {
        Some(true)
    } else if b.max < a.min && a.min - b.max > floor {
        Some(false)
    } else {
        None
    }
}

/// The runs of one row: a group, level, plant and scenario, every seed.
pub fn row<'a>(
    results: &'a [RunResult],
    group: &Group,
    level: &str,
    plant: &str,
    scenario: &str,
) -> Vec<&'a RunResult> {
    results
        .iter()
        .filter(|r| {
            &r.spec.group == group
                && r.spec.level == level
                && r.spec.plant == plant
                && r.spec.scenario == scenario
        })
        .collect()
}

/// The spread of `f` over `runs`.
pub fn spread(runs: &[&RunResult], f: impl Fn(&RunMetrics) -> Option<f64>) -> Option<Spread> {
    Spread::of(runs.iter().filter_map(|r| f(&r.metrics)).collect())
}

/// How many of `runs` faulted, and the first one's reason and time.
pub fn faults(runs: &[&RunResult]) -> (usize, Option<String>) {
    let n = runs.iter().filter(|r| r.metrics.faulted).count();
    let first = runs
        .iter()
        .find_map(|r| r.metrics.first_fault.as_ref())
        .map(|(t, why)| format!("{why} at {t:.2} s"));
    (n, first)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_range() {
        let s = Spread::of(vec![3.0, 1.0, 2.0, f64::NAN, 10.0]).unwrap();
        assert_eq!((s.median, s.min, s.max, s.n), (2.5, 1.0, 10.0, 4));
        assert_eq!(s.show(1), "2.5 [1.0, 10.0]");
        assert!(Spread::of(vec![]).is_none());
    }

    #[test]
    fn a_win_needs_ranges_apart_by_more_than_the_floor() {
        let a = Spread::of(vec![1.0, 1.2]).unwrap();
        let b = Spread::of(vec![1.1, 2.0]).unwrap();
        let c = Spread::of(vec![1.5, 2.0]).unwrap();
        assert_eq!(lower(&a, &b, 0.0), None, "overlapping ranges are even");
        assert_eq!(lower(&a, &c, 0.0), Some(true));
        assert_eq!(lower(&c, &a, 0.0), Some(false));
        assert_eq!(lower(&a, &c, 0.5), None, "apart by less than the floor");
    }
}
