//! The comparison's outputs in words and numbers: `table.csv` (every run, every figure) and
//! `report.md` (the paper's table over its seeds, which design wins on what beyond the seed
//! spread, the designs matched at the port, each design's envelope, the paper's four claims,
//! breathing, the figures and the studies further than the paper). [`read_table`] reads a
//! `table.csv` back, for the regression test.
//!
//! Every RCM and port-force figure is the simulator's ground truth (the true shaft line against
//! the true port, the true wall force); the controller's own estimates stand beside them with
//! their error against the truth. Compute time is not a design figure here: it is the
//! benchmarks' (`holder bench loop`, docs/performance.md).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::metrics::RunMetrics;
use anyhow::{Context, Result, bail};

use super::plan::{Group, LEVELS, PLANTS, SCENARIOS, SEEDS, Size};
use super::stats::{self, Spread};
use super::{CompareOptions, RunResult};

/// The numeric columns of `table.csv`, in order, after `id,group,level,plant,scenario,seed`.
pub const COLUMNS: [&str; 17] = [
    "max_rcm_mm",
    "rms_rcm_mm",
    "est_max_rcm_mm",
    "rcm_estimate_error_mm",
    "max_trocar_force_n",
    "est_max_trocar_force_n",
    "trocar_force_estimate_error_n",
    "settling_s",
    "overshoot_pct",
    "oscillation_um",
    "peak_tool_speed_m_s",
    "peak_tip_speed_m_s",
    "view_mm_per_n",
    "drift_mm",
    "pivot_time_constant_s",
    "faulted",
    "co_worked",
];

fn values(m: &RunMetrics) -> [Option<f64>; 17] {
    let b = |x: bool| Some(if x { 1.0 } else { 0.0 });
    [
        Some(m.max_rcm_mm),
        Some(m.rms_rcm_mm),
        Some(m.est_max_rcm_mm),
        Some(m.rcm_estimate_error_mm),
        Some(m.max_trocar_force_n),
        Some(m.est_max_trocar_force_n),
        Some(m.trocar_force_estimate_error_n),
        m.settling_s,
        m.overshoot_pct,
        Some(m.oscillation_um),
        Some(m.peak_tool_speed),
        Some(m.peak_tip_speed),
        m.view_mm_per_n,
        m.drift_mm,
        m.pivot_time_constant_s,
        b(m.faulted),
        b(m.co_worked),
    ]
}

/// The group's name in `table.csv`.
pub fn group_name(g: &Group) -> String {
    match g {
        Group::Table => "table".into(),
        Group::Mass(m) => format!("fig2 M={m}"),
        Group::Damping(b) => format!("fig3 B={b}"),
        Group::Tilted => "fig8-9 tilted".into(),
        Group::Stiffness => "port stiffness".into(),
        Group::Matched(k) => format!("matched K={k:.0}"),
        Group::Envelope(k) => format!("envelope K={k}"),
        Group::Breathing(relief) => format!("breathing relief={relief}"),
        Group::Study(s, v) => format!("{s}={v}"),
    }
}

const HEADER: &str = "id,group,level,plant,scenario,seed";

/// `table.csv`: one line per run.
fn table_csv(results: &[RunResult]) -> String {
    let mut s = format!("{HEADER},{}\n", COLUMNS.join(","));
    for r in results {
        let _ = write!(
            s,
            "{},{},{},{},{},{}",
            r.spec.id,
            group_name(&r.spec.group),
            r.spec.level,
            r.spec.plant.replace(',', ";"),
            r.spec.scenario,
            r.spec.seed
        );
        for v in values(&r.metrics) {
            match v {
                Some(x) => {
                    let _ = write!(s, ",{x:.6}");
                }
                None => s.push(','),
            }
        }
        s.push('\n');
    }
    s
}

/// One line of a `table.csv` read back.
#[derive(Clone, Debug, PartialEq)]
pub struct TableRow {
    /// The run's id.
    pub id: String,
    /// The group, level, plant and scenario columns.
    pub labels: [String; 4],
    /// The seed.
    pub seed: u64,
    /// The values of [`COLUMNS`], `None` where the figure does not apply.
    pub values: Vec<Option<f64>>,
}

/// Reads a `table.csv`; refuses a file whose header is not this build's, naming the line.
pub fn read_table(path: &Path) -> Result<Vec<TableRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    if header != format!("{HEADER},{}", COLUMNS.join(",")) {
        bail!(
            "{}: line 1: the header is not this build's table ({header:?})",
            path.display()
        );
    }
    let mut rows = Vec::new();
    for (n, line) in lines.enumerate() {
        let at = || format!("{}: line {}", path.display(), n + 2);
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 6 + COLUMNS.len() {
            bail!(
                "{}: {} fields, expected {}",
                at(),
                fields.len(),
                6 + COLUMNS.len()
            );
        }
        let mut values = Vec::new();
        for f in &fields[6..] {
            values.push(if f.is_empty() {
                None
            } else {
                Some(
                    f.parse::<f64>()
                        .with_context(|| format!("{}: {f:?} is not a number", at()))?,
                )
            });
        }
        rows.push(TableRow {
            id: fields[0].to_string(),
            labels: [1, 2, 3, 4].map(|i| fields[i].to_string()),
            seed: fields[5]
                .parse()
                .with_context(|| format!("{}: seed {:?} is not a number", at(), fields[5]))?,
            values,
        });
    }
    Ok(rows)
}

/// A figure with its seed spread, or `-`.
pub fn show(s: Option<Spread>, digits: usize) -> String {
    s.map_or_else(|| "-".into(), |s| s.show(digits))
}

/// An optional value, or `-`.
pub fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

/// The fault column of a row: how many of its runs faulted and why the first did.
pub fn fault_cell(runs: &[&RunResult]) -> String {
    let (n, first) = stats::faults(runs);
    let co = runs.iter().filter(|r| r.metrics.co_worked).count();
    match first {
        Some(why) if runs.len() == 1 => format!("**{why}**"),
        Some(why) => format!("**{n} of {}** ({why})", runs.len()),
        None if co < runs.len() => {
            format!("no co-working in {} of {}", runs.len() - co, runs.len())
        }
        None => "no".into(),
    }
}

const TABLE_HEAD: &str = "| level | plant | scenario | max RCM, true (mm) | RMS RCM, true (mm) | max RCM, estimated (mm) | its error (mm) | max wall force, true (N) | estimated (N) | its error (N) | oscillation >5 Hz, true (um RMS) | settling (s) | view per newton (mm/N) | drift (mm) | faults |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";

fn table_line(s: &mut String, label: [&str; 3], runs: &[&RunResult]) {
    let f = |g: fn(&RunMetrics) -> Option<f64>, d| show(stats::spread(runs, g), d);
    let _ = writeln!(
        s,
        "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        label[0],
        label[1],
        label[2],
        f(|m| Some(m.max_rcm_mm), 3),
        f(|m| Some(m.rms_rcm_mm), 3),
        f(|m| Some(m.est_max_rcm_mm), 3),
        f(|m| Some(m.rcm_estimate_error_mm), 3),
        f(|m| Some(m.max_trocar_force_n), 2),
        f(|m| Some(m.est_max_trocar_force_n), 2),
        f(|m| Some(m.trocar_force_estimate_error_n), 2),
        f(|m| Some(m.oscillation_um), 1),
        f(|m| m.settling_s, 2),
        f(|m| m.view_mm_per_n, 2),
        f(|m| m.drift_mm, 3),
        fault_cell(runs)
    );
}

/// The paper's table: every level, plant and scenario over its seeds.
fn the_table(results: &[RunResult], s: &mut String) {
    let _ = writeln!(
        s,
        "## The table\n\nEach row is {SEEDS} runs (seeds: the load cell's noise and, on the \
         perturbed plants, the plant's perturbation): the median, and in brackets the range. \
         A run is bit-exact for its seed, so the range is the seeds' doing alone.\n"
    );
    s.push_str(TABLE_HEAD);
    for level in LEVELS {
        for plant in PLANTS {
            for scenario in SCENARIOS {
                let runs = stats::row(results, &Group::Table, level, plant, scenario);
                if !runs.is_empty() {
                    table_line(s, [level, plant, scenario], &runs);
                }
            }
        }
    }
}

fn preamble(results: &[RunResult], options: &CompareOptions, wall_s: f64, s: &mut String) {
    let size = match options.size {
        Size::Full => "",
        Size::Reduced => " --reduced",
    };
    let _ = writeln!(
        s,
        "# The paper's comparison: command level (eq. 21) against servo level (eq. 22)\n\n\
         Generated by `holder compare --out DIR{size}` from {} whole-system lockstep runs \
         (holder-sim, the sensor driver and holderd as three processes each, {} at once) in \
         {wall_s:.0} s. Every number below is measured on the logs; `table.csv` holds them all \
         at full precision, one line per run.\n",
        results.len(),
        options.jobs
    );
    s.push_str(
        "**Ground truth is the judge.** The RCM error is the distance of the port's true rest \
         point from the true shaft line (the simulator's `/sim/truth`), while the controller \
         holds an RCM; the wall force is the body wall's true force across the shaft. The \
         controller's own estimates (its RCM error from forward kinematics of the measured \
         joints, its port force from the load cell) stand beside them, with the largest \
         difference from the truth as a column: on the industrial plant the encoders do not \
         see the joints' elastic deflection, the URDF is not the arm and the sensor is \
         mounted turned, so the estimate is wrong by what those cost. Settling is measured \
         from the hand's release until the true scope tip stays within 2 % of its travel (at \
         least 0.1 mm) of where it comes to rest; oscillation is the RMS of the true RCM \
         error above 5 Hz during co-working; the view per newton is the true tip's largest \
         displacement per newton of the largest hand force; drift is the true tip's movement \
         from the start of co-working to the end of a hands-off run. `-`: the figure does not \
         apply.\n\n\
         The plants (config/plants): **nominal** is the model; **realistic** adds 10 % mass \
         and 15 % inertia error, joint friction, a two-cycle command delay and 17-bit motor \
         encoders; **industrial** adds, to the realistic one, what an industrial arm and its \
         controller add: elastic joints with backlash behind motor-side encoders, the \
         external position interface's interpolation and latency, kinematic calibration \
         error and a sensor mounted slightly turned. Every run uses the shipped configuration \
         except where a section says otherwise, and widens the daemon's wall-clock watchdogs \
         (deadman, sensor pairing: 2 s) and its log queue (16384 entries): they guard a real \
         robot's cycle, which a lockstep simulator on a shared machine does not keep.\n\n",
    );
}

/// Writes `table.csv` and `report.md` into the output folder; returns their paths.
pub fn write(
    results: &[RunResult],
    options: &CompareOptions,
    wall_s: f64,
    figures: &[PathBuf],
    arms: &str,
) -> Result<Vec<PathBuf>> {
    let csv = options.out.join("table.csv");
    std::fs::write(&csv, table_csv(results))
        .with_context(|| format!("writing {}", csv.display()))?;
    let mut s = String::new();
    preamble(results, options, wall_s, &mut s);
    the_table(results, &mut s);
    super::report_text::verdicts(results, &mut s);
    super::report_text::industrial_defaults(results, &mut s);
    super::report_text::matched_and_envelopes(results, &mut s);
    super::claims::claims(results, figures, &mut s);
    super::report_text::breathing(results, &mut s);
    super::guard::guard_and_relief(results, &mut s);
    if options.size == Size::Full {
        super::report_text::studies(results, &mut s);
        s.push_str(arms);
    }
    s.push_str(
        "\n## Not covered\n\n\
         - The 7-joint arm runs through the controller with an ideal position servo, not through \
         the whole system: the simulator models 6-joint arms only, so it has no servo-level or \
         realistic-plant runs.\n\
         - The command level's closed-loop IK corrects its commanded joints against the forward \
         kinematics of its own previous command, not of the measured joints, so its gain has \
         nothing to act on in a whole-system run (an earlier ablation of it was flat, as was \
         the servo level's drift correction at these speeds); neither is swept here.\n",
    );
    let md = options.out.join("report.md");
    std::fs::write(&md, s).with_context(|| format!("writing {}", md.display()))?;
    Ok(vec![csv, md])
}
