//! The report's sections after the table, each written from the numbers it states, so the text
//! cannot say what the runs did not show.

use std::fmt::Write as _;

use crate::metrics::RunMetrics;

use super::RunResult;
use super::plan::{ENVELOPE_STIFFNESS, Group, LEVELS, PLANTS, SCENARIOS, SEEDS};
use super::report::{fault_cell, opt, show};
use super::stats::{self, Spread, lower};

type Figure = (
    &'static str,
    &'static str,
    fn(&RunMetrics) -> Option<f64>,
    f64,
);

/// The figures the designs are judged on: name, unit, the figure, and the smallest difference
/// that counts.
const JUDGED: [Figure; 3] = [
    ("max RCM error", "mm", |m| Some(m.max_rcm_mm), 0.005),
    ("max wall force", "N", |m| Some(m.max_trocar_force_n), 0.02),
    (
        "oscillation >5 Hz",
        "um RMS",
        |m| Some(m.oscillation_um),
        0.5,
    ),
];

fn better(c: Option<Spread>, v: Option<Spread>, floor: f64) -> &'static str {
    match (c, v) {
        (Some(c), Some(v)) => match lower(&c, &v, floor) {
            Some(true) => "command",
            Some(false) => "servo",
            None => "even",
        },
        _ => "-",
    }
}

/// Which design wins on what, plant by plant and scenario by scenario, beyond the seed spread.
pub fn verdicts(results: &[RunResult], s: &mut String) {
    s.push_str(
        "\n## Which design wins on what\n\nScenario by scenario, the median over the seeds \
         with its range; a design is better only where its range lies wholly below the \
         other's (and by more than 5 um, 0.02 N or 0.5 um RMS); otherwise the two are even. \
         Per plant, the count of scenarios each design wins and the median over the \
         scenarios.\n",
    );
    for plant in PLANTS {
        let rows: Vec<(&str, Vec<&RunResult>, Vec<&RunResult>)> = SCENARIOS
            .iter()
            .map(|sc| {
                (
                    *sc,
                    stats::row(results, &Group::Table, "command", plant, sc),
                    stats::row(results, &Group::Table, "servo", plant, sc),
                )
            })
            .filter(|(_, c, v)| !c.is_empty() && !v.is_empty())
            .collect();
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(
            s,
            "\n**{plant} plant.**\n\n| scenario | {} |\n|---|{}",
            JUDGED
                .map(|(n, u, _, _)| format!("{n} ({u}): command | servo | better"))
                .join(" | "),
            "---|".repeat(3 * JUDGED.len())
        );
        let mut tally = [[0usize; 3]; 3];
        for (scenario, c, v) in &rows {
            let mut line = format!("| {scenario} |");
            for (i, (_, _, f, floor)) in JUDGED.iter().enumerate() {
                let (cs, vs) = (stats::spread(c, f), stats::spread(v, f));
                let b = better(cs, vs, *floor);
                tally[i][match b {
                    "command" => 0,
                    "servo" => 1,
                    _ => 2,
                }] += 1;
                let _ = write!(line, " {} | {} | {b} |", show(cs, 3), show(vs, 3));
            }
            let _ = writeln!(s, "{line}");
        }
        s.push('\n');
        for (i, (name, unit, f, _)) in JUDGED.iter().enumerate() {
            let med = |level: &str| {
                Spread::of(
                    rows.iter()
                        .filter_map(|(_, c, v)| {
                            stats::spread(if level == "command" { c } else { v }, f)
                        })
                        .map(|x| x.median)
                        .collect(),
                )
                .map_or(f64::NAN, |x| x.median)
            };
            let _ = writeln!(
                s,
                "- {name}: command better in {}, servo in {}, even in {} of {} scenarios; \
                 median over the scenarios {:.3} {unit} (command) and {:.3} {unit} (servo).",
                tally[i][0],
                tally[i][1],
                tally[i][2],
                rows.len(),
                med("command"),
                med("servo")
            );
        }
        let cf: usize = rows.iter().map(|(_, c, _)| stats::faults(c).0).sum();
        let vf: usize = rows.iter().map(|(_, _, v)| stats::faults(v).0).sum();
        let _ = writeln!(
            s,
            "- faults: {cf} of {n} command-level runs, {vf} of {n} servo-level runs.",
            n = rows.len() * SEEDS as usize
        );
    }
}

/// The shipped defaults on the industrial plant: co-working and false faults per level.
pub fn industrial_defaults(results: &[RunResult], s: &mut String) {
    let mut lines = Vec::new();
    for level in LEVELS {
        let runs: Vec<&RunResult> = SCENARIOS
            .iter()
            .flat_map(|sc| stats::row(results, &Group::Table, level, "industrial", sc))
            .collect();
        if runs.is_empty() {
            continue;
        }
        let co = runs.iter().filter(|r| r.metrics.co_worked).count();
        let faulted: Vec<String> = runs
            .iter()
            .filter_map(|r| {
                let (t, why) = r.metrics.first_fault.as_ref()?;
                Some(format!(
                    "{} seed {}: {why} at {t:.2} s",
                    r.spec.scenario, r.spec.seed
                ))
            })
            .collect();
        lines.push(format!(
            "- {level} level: co-working in {co} of {} runs; {}",
            runs.len(),
            if faulted.is_empty() {
                "no fault.".to_string()
            } else {
                format!(
                    "**{} faulted** (none of these scenarios loads the wall past the \
                     guard, so each is a false fault): {}.",
                    faulted.len(),
                    faulted.join("; ")
                )
            }
        ));
    }
    if lines.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n## The shipped defaults on the industrial plant\n\nEvery scenario of the table with \
         every seed, the shipped configuration unchanged:\n\n{}",
        lines.join("\n")
    );
}

/// The table's seed-0 run of a level, plant and scenario.
pub(super) fn table_run<'a>(
    results: &'a [RunResult],
    level: &str,
    plant: &str,
    scenario: &str,
) -> Option<&'a RunResult> {
    results.iter().find(|r| {
        r.spec.group == Group::Table
            && r.spec.seed == 0
            && r.spec.level == level
            && r.spec.plant == plant
            && r.spec.scenario == scenario
    })
}

/// The run of `group` at a level and plant.
pub(super) fn one<'a>(
    results: &'a [RunResult],
    group: &Group,
    level: &str,
    plant: &str,
) -> Option<&'a RunResult> {
    results
        .iter()
        .find(|r| &r.spec.group == group && r.spec.level == level && r.spec.plant == plant)
}

/// The port stiffness each level has on each plant, measured by the stiffness runs.
pub fn port_stiffness(results: &[RunResult], level: &str, plant: &str) -> Option<f64> {
    let r = one(results, &Group::Stiffness, level, plant)?;
    crate::metrics::port_stiffness(r.log.as_ref()?, 1.0)
}

/// The designs matched at the port, and each design's envelope.
pub fn matched_and_envelopes(results: &[RunResult], s: &mut String) {
    if !results.iter().any(|r| r.spec.group == Group::Stiffness) {
        return;
    }
    let _ = writeln!(
        s,
        "\n## Matched designs and envelopes\n\nThe holder's static stiffness at the port, \
         measured: the wall's rest point moves {:.0} mm across the shaft and the true wall \
         force is divided by the shaft's true displacement at the port. At the command level \
         it is the robot's own position servo (and, on the industrial plant, its elastic \
         joints); at the servo level it is the RCM hold's stiffness plus its disturbance \
         observer's integral action, which leaves no static error.\n\n\
         | plant | command level (N/m) | servo level, shipped 800 N/m (N/m) |\n|---|---|---|",
        1e3 * super::plan::STIFFNESS_SHIFT
    );
    for plant in PLANTS {
        let k = |level| opt(port_stiffness(results, level, plant), 0);
        let _ = writeln!(s, "| {plant} | {} | {} |", k("command"), k("servo"));
    }
    matched(results, s);
    envelopes(results, s);
}

fn matched(results: &[RunResult], s: &mut String) {
    let runs: Vec<&RunResult> = results
        .iter()
        .filter(|r| matches!(r.spec.group, Group::Matched(_)))
        .collect();
    if runs.is_empty() {
        return;
    }
    matched_table(results, &runs, s);
    for plant in PLANTS {
        let mine: Vec<&&RunResult> = runs.iter().filter(|r| r.spec.plant == plant).collect();
        let bad: Vec<String> = mine
            .iter()
            .filter_map(|r| Some(format!("{} ({})", r.spec.scenario, unstable(r)?)))
            .collect();
        if !mine.is_empty() {
            let _ = writeln!(
                s,
                "- {plant}: matched, the servo level {}.",
                if bad.is_empty() {
                    "holds in every scenario".to_string()
                } else {
                    format!(
                        "is unstable in {} of {} scenarios: {}",
                        bad.len(),
                        mine.len(),
                        bad.join("; ")
                    )
                }
            );
        }
    }
}

fn matched_table(results: &[RunResult], runs: &[&RunResult], s: &mut String) {
    s.push_str(
        "\n**Matched.** The servo level with its RCM stiffness set to the command level's \
         measured stiffness on the same plant (the admittance is the same shipped one at both \
         levels), every scenario, against the command level's table rows:\n\n\
         | plant | K (N/m) | scenario | max RCM, true (mm): command | servo matched | max wall force (N): command | servo matched | oscillation (um RMS): command | servo matched | servo fault |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in runs {
        let Group::Matched(k) = r.spec.group else {
            continue;
        };
        let c = stats::row(
            results,
            &Group::Table,
            "command",
            &r.spec.plant,
            &r.spec.scenario,
        );
        let m = &r.metrics;
        let f = |g: fn(&RunMetrics) -> Option<f64>, d| show(stats::spread(&c, g), d);
        let _ = writeln!(
            s,
            "| {} | {k:.0} | {} | {} | {:.3} | {} | {:.2} | {} | {:.1} | {} |",
            r.spec.plant,
            r.spec.scenario,
            f(|m| Some(m.max_rcm_mm), 3),
            m.max_rcm_mm,
            f(|m| Some(m.max_trocar_force_n), 2),
            m.max_trocar_force_n,
            f(|m| Some(m.oscillation_um), 1),
            m.oscillation_um,
            fault_cell(&[r])
        );
    }
    s.push('\n');
}

/// A run whose true RCM error passes this has lost the RCM, mm.
const LOST_RCM_MM: f64 = 2.0;
/// A run whose RCM error shakes by more than this above 5 Hz is unstable, um RMS.
const SHAKING_UM: f64 = 100.0;

/// Why a servo-level envelope run counts as unstable: it faults, never reaches co-working,
/// loses the RCM past [`LOST_RCM_MM`] or shakes it by more than [`SHAKING_UM`] above 5 Hz.
fn unstable(r: &RunResult) -> Option<String> {
    let m = &r.metrics;
    if let Some((t, why)) = &m.first_fault {
        Some(format!("{why} at {t:.2} s"))
    } else if !m.co_worked {
        Some("it never reaches co-working".into())
    } else if m.max_rcm_mm > LOST_RCM_MM {
        Some(format!("it loses the RCM, {:.2} mm", m.max_rcm_mm))
    } else if m.oscillation_um > SHAKING_UM {
        Some(format!(
            "it shakes, {:.0} um RMS above 5 Hz",
            m.oscillation_um
        ))
    } else {
        None
    }
}

fn envelopes(results: &[RunResult], s: &mut String) {
    let _ = writeln!(
        s,
        "\n**Envelopes.** push-x at the servo level with its RCM stiffness swept from {} to \
         {} N/m on each plant (a setting is unstable where it faults, never co-works, loses \
         the RCM past {LOST_RCM_MM} mm or shakes it by more than {SHAKING_UM} um RMS above 5 \
         Hz); the command level has no RCM gain of its own to sweep (its stiffness is the \
         robot's), so its envelope is its table row.\n\n\
         | plant | K (N/m) | max RCM, true (mm) | max wall force (N) | oscillation (um RMS) | fault |\n|---|---|---|---|---|---|",
        ENVELOPE_STIFFNESS[0],
        ENVELOPE_STIFFNESS[ENVELOPE_STIFFNESS.len() - 1]
    );
    let mut conclusions = Vec::new();
    for plant in PLANTS {
        let sweep: Vec<&RunResult> = ENVELOPE_STIFFNESS
            .iter()
            .filter_map(|k| one(results, &Group::Envelope(*k), "servo", plant))
            .collect();
        for r in &sweep {
            let Group::Envelope(k) = r.spec.group else {
                continue;
            };
            let m = &r.metrics;
            let _ = writeln!(
                s,
                "| {plant} | {k} | {:.3} | {:.2} | {:.1} | {} |",
                m.max_rcm_mm,
                m.max_trocar_force_n,
                m.oscillation_um,
                fault_cell(&[r])
            );
        }
        let best = sweep
            .iter()
            .filter(|r| unstable(r).is_none())
            .min_by(|a, b| a.metrics.max_rcm_mm.total_cmp(&b.metrics.max_rcm_mm));
        let first_bad = sweep.iter().find_map(|r| Some((r, unstable(r)?)));
        let cmd = stats::spread(
            &stats::row(results, &Group::Table, "command", plant, "push-x"),
            |m| Some(m.max_rcm_mm),
        );
        if let (Some(best), Some(cmd)) = (best, cmd) {
            let Group::Envelope(k) = best.spec.group else {
                continue;
            };
            let b = best.metrics.max_rcm_mm;
            conclusions.push(format!(
                "- {plant}: the servo level's best is {b:.3} mm at {k} N/m{}; the command \
                 level's push-x is {} mm: {}.",
                first_bad.map_or(" and no setting swept is unstable".into(), |(r, why)| {
                    let Group::Envelope(k) = r.spec.group else {
                        return String::new();
                    };
                    format!(", and it is unstable from {k} N/m ({why})")
                }),
                cmd.show(3),
                if b < cmd.min {
                    "the servo level's envelope reaches below the command level"
                } else if b > cmd.max {
                    "the command level holds the RCM better than any servo-level setting"
                } else {
                    "the two are even within the seed spread"
                }
            ));
        }
    }
    if !conclusions.is_empty() {
        let _ = writeln!(s, "\n{}", conclusions.join("\n"));
    }
}

/// The breathing wall: the true wall force with the RCM locked and with relief.
pub fn breathing(results: &[RunResult], s: &mut String) {
    let runs: Vec<&RunResult> = results
        .iter()
        .filter(|r| matches!(r.spec.group, Group::Breathing(_)))
        .collect();
    if runs.is_empty() {
        return;
    }
    s.push_str(
        "\n## Breathing\n\nFurther than the paper: the patient breathes (config/scenarios/\
         breathing.toml: the port rises and falls 8 mm at 0.2 Hz, 30 degrees off the shaft, \
         so 4 mm across it; nobody touches the holder). A holder that locks its RCM where it \
         was registered loads the wall at every breath; trocar force relief (relief.rate = 8 \
         1/s) lets the RCM yield toward the wall's rest point. The true RCM error is the port's \
         distance from the shaft: with the RCM locked it is the breath itself.\n\n\
         | plant | level | relief | max wall force, true (N) | estimated (N) | max RCM error, true (mm) | fault |\n|---|---|---|---|---|---|---|\n",
    );
    let mut pairs = Vec::new();
    for plant in PLANTS {
        for level in LEVELS {
            let get = |relief| one(results, &Group::Breathing(relief), level, plant);
            for r in [get("off"), get("on")].into_iter().flatten() {
                let m = &r.metrics;
                let Group::Breathing(relief) = r.spec.group else {
                    continue;
                };
                let _ = writeln!(
                    s,
                    "| {plant} | {level} | {relief} | {:.2} | {:.2} | {:.2} | {} |",
                    m.max_trocar_force_n,
                    m.est_max_trocar_force_n,
                    m.max_rcm_mm,
                    fault_cell(&[r])
                );
            }
            if let (Some(off), Some(on)) = (get("off"), get("on")) {
                pairs.push(format!(
                    "{plant}/{level} {:.2} to {:.2} N",
                    off.metrics.max_trocar_force_n, on.metrics.max_trocar_force_n
                ));
            }
        }
    }
    let _ = writeln!(
        s,
        "\nRelief against the locked RCM, the largest true wall force: {}.",
        pairs.join("; ")
    );
}

/// A small table of one study: the baseline (the table's seed-0 run of the same level, plant
/// and scenario) and the study's runs.
fn study(results: &[RunResult], s: &mut String, name: &str, title: &str, what: &str) {
    let runs: Vec<&RunResult> = results
        .iter()
        .filter(|r| matches!(&r.spec.group, Group::Study(n, _) if *n == name))
        .collect();
    if runs.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\n### {title}\n\n{what}\n\n| level | scenario | setting | max RCM, true (mm) | RMS RCM (mm) | max wall force (N) | standing wall force (N) | oscillation >5 Hz (um RMS) | peak tip speed (m/s) | pivot time constant (s) | drift (mm) | fault |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let line = |s: &mut String, level: &str, scenario: &str, v: &str, r: &RunResult| {
        let m = &r.metrics;
        let _ = writeln!(
            s,
            "| {level} | {scenario} | {v} | {:.3} | {:.3} | {:.2} | {:.2} | {:.1} | {:.3} | {} | {} | {} |",
            m.max_rcm_mm,
            m.rms_rcm_mm,
            m.max_trocar_force_n,
            m.standing_trocar_force_n,
            m.oscillation_um,
            m.peak_tip_speed,
            opt(m.pivot_time_constant_s, 3),
            opt(m.drift_mm, 3),
            fault_cell(&[r])
        );
    };
    for level in LEVELS {
        let mut scenarios: Vec<&str> = runs
            .iter()
            .filter(|r| r.spec.level == level)
            .map(|r| r.spec.scenario.as_str())
            .collect();
        scenarios.dedup();
        for scenario in scenarios {
            let base_scenario = scenario.split("-wall").next().unwrap_or(scenario);
            let base_plant = if runs.iter().any(|r| r.spec.plant.starts_with("realistic")) {
                "realistic"
            } else {
                "nominal"
            };
            if let Some(b) = table_run(results, level, base_plant, base_scenario) {
                line(
                    s,
                    level,
                    base_scenario,
                    &format!("baseline ({base_plant})"),
                    b,
                );
            }
            for r in runs
                .iter()
                .filter(|r| r.spec.level == level && r.spec.scenario == scenario)
            {
                if let Group::Study(_, v) = &r.spec.group {
                    line(s, level, scenario, v, r);
                }
            }
        }
    }
}

/// The studies further than the paper.
pub fn studies(results: &[RunResult], s: &mut String) {
    s.push_str("\n## Further than the paper\n");
    for (name, title, what) in [
        (
            "rate",
            "Loop rate",
            "push-x on the nominal plant at 500 Hz to 4 kHz (the baseline is 1 kHz); the \
             simulator's physics and its joint servo step at the same rate.",
        ),
        (
            "wall",
            "Body-wall stiffness",
            "push-x with a lateral body-wall stiffness of 100 N/m to 10 kN/m (the baseline is \
             500 N/m).",
        ),
        (
            "noise",
            "Sensor noise",
            "The load cell's noise at 0, 3 and 10 times its default (0.03 N and 0.0008 N m \
             standard deviation), push-x and, at ten times, hands-off.",
        ),
        (
            "model-error",
            "The plant's model error",
            "push-x on the realistic plant with 0 % to 20 % mass error (inertia error 1.5 \
             times it); the table's realistic plant has 10 %.",
        ),
        (
            "plant-part",
            "Which deviation of the realistic plant costs the RCM",
            "push-x on the realistic plant with its joint friction, its two-cycle command delay \
             or its encoder quantisation removed.",
        ),
        (
            "deadband",
            "Hands-off on the realistic plant: a wider deadband",
            "The moment deadband at 0.25 N m and the force deadband at 1 N (the baseline: \
             0.05 N m and 0.5 N).",
        ),
        (
            "misregistered",
            "Trocar force relief with a misregistered RCM",
            "push-x with the RCM registered 18 mm off the wall along the shaft (0.098 m from \
             the tip instead of the true 0.08 m), relief off and on. The true RCM error is the \
             port's distance from the shaft, so the misregistration itself shows in it.",
        ),
        (
            "feedforward",
            "Servo-level oscillation: the measured-wrench feed-forward",
            "The servo level cancels the measured external wrench in its torques \
             (external_feedforward = 1 in the baseline), so the sensor's noise enters the \
             torques directly; scaled to 0.5 and 0.",
        ),
    ] {
        study(results, s, name, title, what);
    }
}
