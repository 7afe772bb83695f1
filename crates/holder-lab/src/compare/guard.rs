//! The report's section on the port-force guard and trocar force relief, judged by the true
//! wall force: false port-force alarms over every run, and relief against no relief wherever
//! the comparison runs both.

use std::fmt::Write as _;

use crate::metrics::STANDING_WINDOW_S;
use holderd::controller::Fault;

use super::RunResult;
use super::plan::{Group, LEVELS, PLANTS};
use super::report_text::{one, table_run};

/// Relief may not raise the true wall force by more than this, N (the noise of a peak).
const RAISE_TOLERANCE_N: f64 = 0.01;

/// One comparison of relief off against relief on.
struct Pair<'a> {
    what: String,
    /// The load is periodic (the breathing wall): it has a peak but no standing force.
    periodic: bool,
    off: &'a RunResult,
    on: &'a RunResult,
}

/// Every relief-off / relief-on pair of the comparison: every scenario of the table (its seed-0
/// run against the same with relief on), the misregistered push-x and the breathing wall.
fn pairs(results: &[RunResult]) -> Vec<Pair<'_>> {
    let mut out = Vec::new();
    for level in LEVELS {
        let misregistered = |relief: &str| {
            let group = Group::Study("misregistered", format!("relief {relief}"));
            one(results, &group, level, "nominal")
        };
        for plant in PLANTS {
            for on in results.iter().filter(|r| {
                r.spec.level == level
                    && r.spec.plant == plant
                    && matches!(&r.spec.group, Group::Study(n, _) if *n == "relief-table")
            }) {
                if let Some(off) = table_run(results, level, plant, &on.spec.scenario) {
                    let what = format!("{}, {plant}, {level}", on.spec.scenario);
                    out.push(Pair {
                        what,
                        periodic: false,
                        off,
                        on,
                    });
                }
            }
        }
        if let (Some(off), Some(on)) = (misregistered("off"), misregistered("on")) {
            let what = format!("push-x misregistered 18 mm, nominal, {level}");
            out.push(Pair {
                what,
                periodic: false,
                off,
                on,
            });
        }
        for plant in PLANTS {
            let breathing = |relief| one(results, &Group::Breathing(relief), level, plant);
            if let (Some(off), Some(on)) = (breathing("off"), breathing("on")) {
                let what = format!("breathing, {plant}, {level}");
                out.push(Pair {
                    what,
                    periodic: true,
                    off,
                    on,
                });
            }
        }
    }
    out
}

/// The false port-force alarms over every run: a fault of the guard while the true wall force
/// stayed under its limit.
fn false_alarms(results: &[RunResult], s: &mut String) {
    let guard = results
        .iter()
        .filter(|r| {
            r.metrics
                .first_fault
                .as_ref()
                .is_some_and(|(_, why)| why == Fault::TrocarForce.text())
        })
        .count();
    let false_ones: Vec<String> = results
        .iter()
        .filter(|r| r.metrics.false_trocar_fault)
        .map(|r| {
            format!(
                "{} ({} level, {} plant, seed {}, true wall force at most {:.2} N)",
                r.spec.id, r.spec.level, r.spec.plant, r.spec.seed, r.metrics.max_trocar_force_n
            )
        })
        .collect();
    let _ = writeln!(
        s,
        "\nOver all {} runs, the port-force guard faulted {guard} times; {}",
        results.len(),
        if false_ones.is_empty() {
            "in none of them did the true wall force stay under the guard's limit (no false \
             alarm)."
                .to_string()
        } else {
            format!(
                "**{} of them with the true wall force under the limit (false alarms)**: {}.",
                false_ones.len(),
                false_ones.join("; ")
            )
        }
    );
}

/// The section: false alarms, then relief against no relief, by the true wall force at its
/// peak and standing (the mean over the run's last half second).
pub fn guard_and_relief(results: &[RunResult], s: &mut String) {
    let pairs = pairs(results);
    if results.is_empty() {
        return;
    }
    s.push_str(
        "\n## The port-force guard and trocar force relief, by the true wall force\n\n\
         The guard faults on the smallest wall force any hand height between \
         limits.hand_min_height and the sensor explains, so a hand away from the grasp point \
         cannot fool it.\n",
    );
    false_alarms(results, s);
    if pairs.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\nRelief off against on wherever the comparison runs both. The standing force is the \
         mean over the run's last {STANDING_WINDOW_S} s; a breathing wall has none (its force at \
         the end is the breath's phase), so there the peak alone is compared.\n\n\
         | runs | peak wall force, off to on (N) | standing wall force, off to on (N) | relief \
         raised it |\n|---|---|---|---|"
    );
    let mut raised = Vec::new();
    for p in &pairs {
        let (off, on) = (&p.off.metrics, &p.on.metrics);
        let up = on.max_trocar_force_n > off.max_trocar_force_n + RAISE_TOLERANCE_N
            || (!p.periodic
                && on.standing_trocar_force_n > off.standing_trocar_force_n + RAISE_TOLERANCE_N);
        if up {
            raised.push(p.what.clone());
        }
        let standing = if p.periodic {
            "- (periodic)".to_string()
        } else {
            format!(
                "{:.2} to {:.2}",
                off.standing_trocar_force_n, on.standing_trocar_force_n
            )
        };
        let _ = writeln!(
            s,
            "| {} | {:.2} to {:.2} | {standing} | {} |",
            p.what,
            off.max_trocar_force_n,
            on.max_trocar_force_n,
            if up { "**yes**" } else { "no" }
        );
    }
    let _ = writeln!(
        s,
        "\n{}",
        if raised.is_empty() {
            format!(
                "Relief never raised the true wall force (within {RAISE_TOLERANCE_N} N) in any \
                 of the {} pairs.",
                pairs.len()
            )
        } else {
            format!(
                "**Relief raised the true wall force in: {}.**",
                raised.join("; ")
            )
        }
    );
    let halved: Vec<String> = pairs
        .iter()
        .filter(|p| p.what.starts_with("push-x misregistered"))
        .map(|p| {
            let (off, on) = (
                p.off.metrics.standing_trocar_force_n,
                p.on.metrics.standing_trocar_force_n,
            );
            let verdict = if on <= 0.5 * off {
                "at least halved"
            } else {
                "**not halved**"
            };
            format!("{}: {off:.2} to {on:.2} N, {verdict}", p.off.spec.level)
        })
        .collect();
    if !halved.is_empty() {
        let _ = writeln!(
            s,
            "\nWith the port registered 18 mm off, the standing true wall force with relief \
             against without (the peak comes at the push, before relief has moved the RCM): {}.",
            halved.join("; ")
        );
    }
}
