//! The paper's four claims, each stated reproduced or not with the numbers that decide it, and
//! the figures that show them.
//!
//! - Figure 2: a smaller rotational mass M answers faster, and the holder reaches its new
//!   position within two seconds (swept to M/B = 1 s, so that it can fail).
//! - Figure 3: a damping-to-mass ratio B/M above 20 keeps the tool under 0.5 m/s at the push.
//! - Figure 8: at the command level the RCM stays fixed while the ZXZ angles A, B, C change.
//! - Figure 9: the servo level holds the RCM too, with more oscillation.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::metrics::{Motion, RunLog, fit_mass_damper, touch_window};
use holder_replay::euler::zxz;

use super::RunResult;
use super::plan::{FIG3_FORCE, FIG3_MASS, FIG89_TILT_DEG, Group, LEVELS, PLANTS};
use super::report::{opt, show};
use super::stats::{self, lower};

/// Figure 2's verdict for one level: rows of (M, M/B, fitted time constant, settling).
fn figure2(results: &[RunResult], level: &str, s: &mut String) -> Option<String> {
    let mut rows: Vec<(f64, Option<f64>, Option<f64>)> = results
        .iter()
        .filter(|r| r.spec.level == level)
        .filter_map(|r| match r.spec.group {
            Group::Mass(m) => Some((
                m,
                r.log
                    .as_ref()
                    .and_then(|l| fit_mass_damper(l, Motion::Pivot))
                    .map(|f| f.time_constant()),
                r.metrics.settling_s,
            )),
            _ => None,
        })
        .collect();
    if rows.is_empty() {
        return None;
    }
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (m, tau, settle) in &rows {
        let _ = writeln!(
            s,
            "| {level} | {m} | {:.3} | {} | {} | {} |",
            m / 2.0,
            opt(*tau, 3),
            opt(*settle, 2),
            match settle {
                Some(t) if *t <= 2.0 => "yes",
                Some(_) => "**no**",
                None => "-",
            }
        );
    }
    let slower: Vec<String> = rows
        .windows(2)
        // A time constant that is not positive is no mass-damper at all (the motion rings).
        .filter(|w| !matches!((w[0].1, w[1].1), (Some(a), Some(b)) if a > 0.0 && a < b))
        .map(|w| format!("M = {} to {}", w[0].0, w[1].0))
        .collect();
    let within: Vec<f64> = rows
        .iter()
        .filter(|r| r.2.is_some_and(|t| t <= 2.0))
        .map(|r| r.0 / 2.0)
        .collect();
    let beyond: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| Some((r.0 / 2.0, r.2.filter(|t| *t > 2.0)?)))
        .collect();
    let verdict = match (slower.is_empty() && beyond.is_empty(), within.is_empty()) {
        (true, _) => "**Reproduced.**",
        (false, false) => "**Partly reproduced.**",
        (false, true) => "**Not reproduced.**",
    };
    Some(format!(
        "{level} level: {verdict} The time constant grows with M {}; the new position within 2 s {}.",
        if slower.is_empty() {
            "at every step".to_string()
        } else {
            format!(
                "except from {} (below the tool's own inertia about the port the model's mass \
                 cannot be had, which holderd warns of at start)",
                slower.join(" and ")
            )
        },
        match (within.is_empty(), beyond.is_empty()) {
            (true, _) => "at no M/B swept".to_string(),
            (false, true) => "at every M/B swept".to_string(),
            (false, false) => format!(
                "at M/B = {} s, not at M/B = {} (settling in brackets)",
                within
                    .iter()
                    .map(|w| format!("{w:.3}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                beyond
                    .iter()
                    .map(|(b, t)| format!("{b:.3} s ({t:.2} s)"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }
    ))
}

/// Figure 3's verdict: the peak tool speed against 0.5 m/s on each side of B/M = 20.
fn figure3(results: &[RunResult]) -> Option<String> {
    let runs: Vec<(f64, f64, &str)> = results
        .iter()
        .filter_map(|r| match r.spec.group {
            Group::Damping(b) => Some((b / FIG3_MASS, r.metrics.peak_tool_speed, r.spec.level)),
            _ => None,
        })
        .collect();
    if runs.is_empty() {
        return None;
    }
    let above: Vec<&(f64, f64, &str)> = runs.iter().filter(|r| r.0 > 20.0).collect();
    let below: Vec<&(f64, f64, &str)> = runs.iter().filter(|r| r.0 <= 20.0).collect();
    let held = above.iter().all(|r| r.1 < 0.5);
    let fast = below.iter().filter(|r| r.1 >= 0.5).count();
    let list = |v: &[&(f64, f64, &str)]| {
        v.iter()
            .map(|r| format!("{} B/M {:.0}: {:.3} m/s", r.2, r.0, r.1))
            .collect::<Vec<_>>()
            .join(", ")
    };
    Some(format!(
        "**{}.** Above B/M = 20 ({}) the tool stays under 0.5 m/s: {}; at or below it \
         ({}) {fast} of {} runs pass 0.5 m/s. The push is {FIG3_FORCE} N, M = {FIG3_MASS} kg \
         m^2. B sets the steady speed (F/B), so the ratio's threshold holds for this force \
         and mass only.",
        if held && fast > 0 {
            "Reproduced"
        } else if held {
            "Partly reproduced: the ratio keeps the tool slow, but so does every ratio below it"
        } else {
            "Not reproduced"
        },
        list(&above),
        if held { "yes" } else { "**no**" },
        list(&below),
        below.len()
    ))
}

/// The range of each ZXZ angle over the hand's contact window, deg, unwrapped.
fn angle_ranges(log: &RunLog) -> Option<[f64; 3]> {
    let (touch, release) = touch_window(log)?;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut last: Option<[f64; 3]> = None;
    let mut offset = [0.0f64; 3];
    for t in log.truth.iter().filter(|t| t.t >= touch && t.t <= release) {
        let a = zxz(&t.rotation.to_rotation_matrix());
        for i in 0..3 {
            if let Some(p) = last {
                let d = a[i] + offset[i] - p[i];
                offset[i] -= std::f64::consts::TAU * (d / std::f64::consts::TAU).round();
            }
            let v = a[i] + offset[i];
            lo[i] = lo[i].min(v);
            hi[i] = hi[i].max(v);
        }
        last = Some([0, 1, 2].map(|i| a[i] + offset[i]));
    }
    Some([0, 1, 2].map(|i| (hi[i] - lo[i]).to_degrees()))
}

/// Figures 8 and 9: the RCM held while the angles change, and the servo level's oscillation.
fn figures8_9(results: &[RunResult], s: &mut String) {
    let push = |level, plant| stats::row(results, &Group::Table, level, plant, "push-x");
    let c = push("command", "nominal");
    let tilted = results
        .iter()
        .find(|r| r.spec.group == Group::Tilted && r.spec.level == "command");
    if let Some(r) = tilted {
        let rcm = stats::spread(&c, |m| Some(m.max_rcm_mm));
        let ranges = r.log.as_ref().and_then(angle_ranges);
        let held = r.metrics.max_rcm_mm < 1.0
            && rcm.is_none_or(|x| x.max < 1.0)
            && !r.metrics.faulted
            && !c.iter().any(|r| r.metrics.faulted);
        let moved = ranges.is_some_and(|a| a.iter().any(|d| *d > 5.0));
        let _ = writeln!(
            s,
            "\n- **Figure 8** (command level, push-x, nominal plant): **{}.** From the tilted \
             start the true RCM error stays under {:.3} mm while the angles change by {} \
             degrees (A, B, C over the push); from the vertical start of the table it is {} mm \
             (median [range] over the seeds).",
            if held && moved {
                "Reproduced"
            } else {
                "Not reproduced"
            },
            r.metrics.max_rcm_mm,
            ranges.map_or("-".into(), |a| format!(
                "{:.1}, {:.1}, {:.1}",
                a[0], a[1], a[2]
            )),
            show(rcm, 3)
        );
    }
    for plant in PLANTS {
        let (c, v) = (push("command", plant), push("servo", plant));
        if c.is_empty() || v.is_empty() {
            continue;
        }
        let rcm = stats::spread(&v, |m| Some(m.max_rcm_mm));
        let osc = |runs| stats::spread(runs, |m| Some(m.oscillation_um));
        let (oc, ov) = (osc(&c), osc(&v));
        let holds = rcm.is_some_and(|x| x.max < 1.0) && !v.iter().any(|r| r.metrics.faulted);
        let more = matches!((oc, ov), (Some(a), Some(b)) if lower(&a, &b, 0.5) == Some(true));
        let _ = writeln!(
            s,
            "- **Figure 9** (servo level, push-x, {plant} plant): **{}.** The true RCM error \
             is {} mm; oscillation above 5 Hz {} um RMS against the command level's {} um \
             RMS ({}).",
            match (holds, more) {
                (true, true) => "Reproduced",
                (true, false) => "Partly reproduced: it holds, without more oscillation",
                (false, _) => "Not reproduced: the servo level does not hold the RCM",
            },
            show(rcm, 3),
            show(ov, 1),
            show(oc, 1),
            if more {
                "more, beyond the seed spread"
            } else {
                "not more beyond the seed spread"
            }
        );
    }
}

/// The claims section with the figures.
pub fn claims(results: &[RunResult], figures: &[PathBuf], s: &mut String) {
    let has = |name: &str| figures.iter().any(|f| f.ends_with(name));
    s.push_str("\n## The paper's four claims\n");
    if has("figure2.png") {
        s.push_str(
            "\n![figure 2](figure2.png)\n\n**Figure 2**: the pivot under push-x's 5 N push for \
             rotational masses M from 0.025 to 4 kg m^2 with B = 2 N m s/rad (M/B from 12.5 ms \
             to 2 s). The fitted time constant is the true motion's against the hand's true \
             moment about the port; settling is from the hand's release.\n\n\
             | level | M (kg m^2) | M/B (s) | fitted time constant (s) | settling (s) | within 2 s |\n|---|---|---|---|---|---|\n",
        );
        let verdicts: Vec<String> = LEVELS
            .iter()
            .filter_map(|l| figure2(results, l, s))
            .collect();
        let _ = writeln!(s, "\n- **Figure 2**: {}", verdicts.join(" "));
    }
    if has("figure3.png") {
        s.push_str(
            "\n![figure 3](figure3.png)\n\n**Figure 3**: a short strong push (push-x's grasp \
             point) with the speed clamps opened and several B.\n",
        );
        if let Some(v) = figure3(results) {
            let _ = writeln!(s, "\n- **Figure 3**: {v}");
        }
    }
    for (name, number) in [("figure8.png", 8), ("figure9.png", 9)] {
        if has(name) {
            let _ = write!(s, "\n![figure {number}]({name})\n");
        }
    }
    let _ = writeln!(
        s,
        "\nFigures 8 and 9 draw push-x on the nominal plant from a start with the scope tilted \
         {FIG89_TILT_DEG} degrees from the vertical (B = {} degrees), so that the ZXZ angles \
         read as the paper's do: a vertical shaft is their singularity (B = 180 degrees), \
         where A and C alone mean nothing and C jumps as soon as the shaft leans.",
        180.0 - FIG89_TILT_DEG
    );
    figures8_9(results, s);
}
