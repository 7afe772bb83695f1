//! Which whole-system runs a comparison makes: the paper's table (both controller levels, the
//! three plants, every scenario), the small-mass model's sweeps (figures 2 and 3) and the studies
//! further than the paper (sensitivity, drift correction, trocar force relief, the servo
//! level's oscillation). Variants of a scenario or a plant (another body-wall stiffness, a push
//! strong enough to reach the paper's 0.5 m/s line, another model error) are written as TOML
//! files next to the logs, so every run is an ordinary `holder up` run.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// The scenarios of the paper's table, in table order.
pub const SCENARIOS: [&str; 7] = [
    "push-x",
    "push-y",
    "pivot",
    "insert",
    "twist",
    "hands-off",
    "bump",
];

/// The controller levels.
pub const LEVELS: [&str; 2] = ["command", "servo"];

/// The plants: as the model says, a real arm's dynamics, and an industrial arm's mechanics and
/// interface on top (config/plants).
pub const PLANTS: [&str; 3] = ["nominal", "realistic", "industrial"];

/// How often each row of the paper's table runs: seed k (0-based) runs the simulator with noise
/// seed k + 1 and the plant's perturbation seed moved on by k (k = 0 is the plant file's own).
pub const SEEDS: u64 = 5;

/// The rotational masses of figure 2, kg m^2 (B = 2 N m s/rad): M/B from 12.5 ms to 2 s, so
/// that the paper's "new position within two seconds" can fail.
pub const FIG2_MASSES: [f64; 8] = [0.025, 0.05, 0.1, 0.2, 0.4, 1.0, 2.0, 4.0];

/// The length of figure 2's runs, s (push-x releases at 4 s).
pub const FIG2_DURATION: f64 = 14.0;

/// The rotational dampings of figure 3, N m s/rad (M = 0.05 kg m^2, so B/M = 5 to 80 1/s).
pub const FIG3_DAMPINGS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];

/// The rotational mass of figure 3, kg m^2.
pub const FIG3_MASS: f64 = 0.05;

/// The hand force of figure 3's push, N: strong enough that a light damping carries the tool
/// origin past 0.5 m/s.
pub const FIG3_FORCE: f64 = 15.0;

/// The start tilt of figures 8 and 9, deg: away from the ZXZ angles' singularity (a vertical
/// shaft), so that A, B and C each mean something.
pub const FIG89_TILT_DEG: f64 = 20.0;

/// The servo level's RCM stiffness at the port in its envelope, N/m (the shipped one is 800).
pub const ENVELOPE_STIFFNESS: [f64; 7] = [250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0, 16000.0];

/// The trocar force relief rate of the runs with relief on, 1/s.
pub const RELIEF_RATE: f64 = 8.0;

/// The port load of the stiffness runs: the wall's rest point moves this far across the shaft,
/// m (2 N at 0.5 N/mm, under the port-force guard).
pub const STIFFNESS_SHIFT: f64 = 0.004;

/// What a run belongs to: where its figures go in the report.
#[derive(Clone, Debug, PartialEq)]
pub enum Group {
    /// The paper's table (each row with [`SEEDS`] seeds).
    Table,
    /// Figure 2: rotational mass M (kg m^2).
    Mass(f64),
    /// Figure 3: rotational damping B (N m s/rad).
    Damping(f64),
    /// Figures 8 and 9: push-x from a start [`FIG89_TILT_DEG`] off the vertical.
    Tilted,
    /// The holder's stiffness at the port: the wall's rest point moved by [`STIFFNESS_SHIFT`].
    Stiffness,
    /// The servo level at the command level's measured port stiffness (N/m) on the same plant.
    Matched(f64),
    /// The servo level's envelope: its RCM stiffness at the port (N/m).
    Envelope(f64),
    /// The breathing wall: relief off or on.
    Breathing(&'static str),
    /// A sensitivity or on/off study: its name and the value's label.
    Study(&'static str, String),
}

/// One whole-system run.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Unique, file-name safe.
    pub id: String,
    /// Where it goes in the report.
    pub group: Group,
    /// The scenario's name in the table (the variant's base).
    pub scenario: String,
    /// The scenario argument of `holder up` (a name or a variant's file).
    pub scenario_arg: String,
    /// Controller level.
    pub level: &'static str,
    /// The plant's name in the table.
    pub plant: String,
    /// The plant argument of `holder up` (a name or a variant's file).
    pub plant_arg: String,
    /// Which seed (0-based, below [`SEEDS`]): `holder up --seed` (the simulator's noise seed)
    /// is one more.
    pub seed: u64,
    /// Robot cycle rate, Hz.
    pub rate: f64,
    /// Daemon settings.
    pub sets: Vec<String>,
    /// Simulator arguments (after `--` on `holder up`'s command line).
    pub sim_args: Vec<String>,
}

/// The daemon's log queue for a comparison's runs, entries: a lockstep run goes as fast as the
/// CPU allows, and on a loaded machine the log writer can fall behind the control loop by more
/// than the default queue (4096 entries, about 4 s of cycles), which faults the run with a
/// logger failure. 16384 entries (one per cycle) hold a whole 10 s run at 1 kHz.
pub const LOG_QUEUE: &str = "log.queue=16384";

/// The daemon's watchdogs widened for lockstep runs on a shared machine: they guard a real
/// robot's and sensor's cycle, which a lockstep simulator does not keep, and with a few
/// processes per core a child can be descheduled for longer. (`holder up --mode lockstep`
/// widens the robot watchdog itself, [`crate::up::LOCKSTEP_ROBOT_WATCHDOG`].)
pub const LOCKSTEP_SETS: [&str; 2] = [
    "procedure.deadman_timeout_ms=2000.0",
    "procedure.pairing_wait_ms=2000.0",
];

/// How big a comparison is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Size {
    /// Everything: the table, figures 2 and 3, and the further studies.
    Full,
    /// The few runs the regression test makes: push-x and hands-off at both levels on the
    /// nominal plant with every seed, and two masses of figure 2.
    Reduced,
}

fn spec(
    group: Group,
    scenario: &str,
    level: &'static str,
    plant: &str,
    sets: Vec<String>,
) -> RunSpec {
    let tag = match &group {
        Group::Table => String::new(),
        Group::Mass(m) => format!("-m{m}"),
        Group::Damping(b) => format!("-b{b}"),
        Group::Tilted => "-tilted".into(),
        Group::Stiffness => "-stiffness".into(),
        Group::Matched(_) => "-matched".into(),
        Group::Envelope(k) => format!("-k{k}"),
        Group::Breathing(relief) => format!("-relief-{relief}"),
        Group::Study(s, v) => format!("-{s}-{v}"),
    };
    let mut all = vec![LOG_QUEUE.to_string()];
    all.extend(LOCKSTEP_SETS.map(String::from));
    all.extend(sets);
    RunSpec {
        id: format!("{scenario}-{level}-{plant}{tag}").replace(
            |c: char| !(c.is_ascii_alphanumeric() || c == '-' || c == '.'),
            "_",
        ),
        group,
        scenario: scenario.to_string(),
        scenario_arg: scenario.to_string(),
        level,
        plant: plant.to_string(),
        plant_arg: plant.to_string(),
        seed: 0,
        rate: 1000.0,
        sets: all,
        sim_args: Vec::new(),
    }
}

/// The same run with seed `k`: the simulator's noise seed and, on a perturbed plant, the
/// perturbation seed (a variant file in `dir`) move on by `k`.
fn seeded(base: &RunSpec, k: u64, root: &Path, dir: &Path) -> Result<RunSpec> {
    let mut s = base.clone();
    s.seed = k;
    if k == 0 {
        return Ok(s);
    }
    s.id = format!("{}-s{k}", base.id);
    let src = root
        .join("config/plants")
        .join(format!("{}.toml", base.plant));
    let text =
        std::fs::read_to_string(&src).with_context(|| format!("reading {}", src.display()))?;
    let mut table: toml::Table = text
        .parse()
        .with_context(|| format!("parsing {}", src.display()))?;
    if table.contains_key("mass_error_percent") {
        let own = table
            .get("perturbation_seed")
            .and_then(toml::Value::as_integer)
            .unwrap_or(0);
        let name = format!("{}-seed{k}", base.plant);
        table.insert("name".into(), toml::Value::String(name.clone()));
        table.insert(
            "perturbation_seed".into(),
            toml::Value::Integer(own + k as i64),
        );
        let path = dir.join(format!("{name}.toml"));
        if !path.exists() {
            std::fs::write(&path, toml::to_string(&table)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        s.plant_arg = path.display().to_string();
    }
    Ok(s)
}

/// Every seed of `base`.
fn all_seeds(base: RunSpec, root: &Path, dir: &Path) -> Result<Vec<RunSpec>> {
    (0..SEEDS).map(|k| seeded(&base, k, root, dir)).collect()
}

/// The scenario variant `name` derived from `base` (in `root`/config/scenarios) by `edit`,
/// written into `dir`; returns its path.
fn scenario_variant(
    root: &Path,
    dir: &Path,
    base: &str,
    name: &str,
    edit: impl FnOnce(&mut toml::Table),
) -> Result<PathBuf> {
    let src = root.join("config/scenarios").join(format!("{base}.toml"));
    let text =
        std::fs::read_to_string(&src).with_context(|| format!("reading {}", src.display()))?;
    let mut table: toml::Table = text
        .parse()
        .with_context(|| format!("parsing {}", src.display()))?;
    table.insert("name".into(), toml::Value::String(name.into()));
    edit(&mut table);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&table)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The realistic plant with every model error scaled to `percent` of its mass error (the
/// inertia error 1.5 times it), written into `dir`.
fn plant_variant(root: &Path, dir: &Path, percent: f64) -> Result<PathBuf> {
    let src = root.join("config/plants/realistic.toml");
    let text =
        std::fs::read_to_string(&src).with_context(|| format!("reading {}", src.display()))?;
    let mut table: toml::Table = text.parse()?;
    let name = format!("realistic-err{percent}");
    table.insert("name".into(), toml::Value::String(name.clone()));
    table.insert("mass_error_percent".into(), toml::Value::Float(percent));
    table.insert(
        "inertia_error_percent".into(),
        toml::Value::Float(1.5 * percent),
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&table)?)?;
    Ok(path)
}

/// The realistic plant with one of its deviations from the model removed (`part`: friction,
/// delay or encoder), written into `dir`.
fn plant_without(root: &Path, dir: &Path, part: &str) -> Result<PathBuf> {
    let src = root.join("config/plants/realistic.toml");
    let text =
        std::fs::read_to_string(&src).with_context(|| format!("reading {}", src.display()))?;
    let mut table: toml::Table = text.parse()?;
    let name = format!("realistic-no-{part}");
    table.insert("name".into(), toml::Value::String(name.clone()));
    let zeros = || toml::Value::Array(vec![toml::Value::Float(0.0); 6]);
    match part {
        "friction" => {
            table.insert("coulomb".into(), zeros());
            table.insert("viscous".into(), zeros());
        }
        "delay" => {
            // Either name of the delay (the former one is read as an alias), not both.
            table.remove("torque_delay_steps");
            table.insert("command_delay_steps".into(), toml::Value::Integer(0));
        }
        _ => {
            table.insert("encoder_counts_per_rev".into(), toml::Value::Float(0.0));
        }
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&table)?)?;
    Ok(path)
}

fn set_force(table: &mut toml::Table, force: [f64; 3], duration: f64) {
    if let Some(toml::Value::Array(hands)) = table.get_mut("hand")
        && let Some(toml::Value::Table(h)) = hands.first_mut()
    {
        h.insert(
            "force".into(),
            toml::Value::Array(force.iter().map(|f| toml::Value::Float(*f)).collect()),
        );
        h.insert("duration".into(), toml::Value::Float(duration));
    }
}

/// The settings of figure 2's and 3's runs: the rotational small-mass model under test.
fn admittance_sets(mass: f64, damping: f64) -> Vec<String> {
    vec![
        format!("admittance.rot_mass={mass:?}"),
        format!("admittance.rot_damping={damping:?}"),
    ]
}

/// The runs of a comparison of `size`; variant files go into `dir`. The servo level's matched
/// runs come after these, from the stiffness they measure ([`matched`]).
pub fn plan(size: Size, root: &Path, dir: &Path) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    if size == Size::Reduced {
        for level in LEVELS {
            for scenario in ["push-x", "hands-off"] {
                let base = spec(Group::Table, scenario, level, "nominal", vec![]);
                runs.extend(all_seeds(base, root, dir)?);
            }
        }
        for m in [0.2, 0.4] {
            runs.push(spec(
                Group::Mass(m),
                "push-x",
                "command",
                "nominal",
                admittance_sets(m, 2.0),
            ));
        }
        runs.extend(tilted_runs(root, dir)?);
        return Ok(runs);
    }
    for plant in PLANTS {
        for level in LEVELS {
            for scenario in SCENARIOS {
                let base = spec(Group::Table, scenario, level, plant, vec![]);
                runs.extend(all_seeds(base, root, dir)?);
            }
        }
    }
    runs.extend(figure_runs(root, dir)?);
    runs.extend(port_runs(root, dir)?);
    runs.extend(studies(root, dir)?);
    Ok(runs)
}

/// Figures 8 and 9: push-x from a tilted start at both levels.
fn tilted_runs(root: &Path, dir: &Path) -> Result<Vec<RunSpec>> {
    let tilted = scenario_variant(root, dir, "push-x", "push-x-tilted", |t| {
        t.insert("start_tilt_deg".into(), toml::Value::Float(FIG89_TILT_DEG));
    })?;
    Ok(LEVELS
        .map(|level| {
            let mut s = spec(Group::Tilted, "push-x", level, "nominal", vec![]);
            s.scenario_arg = tilted.display().to_string();
            s
        })
        .to_vec())
}

/// Figures 2 and 3: the small-mass model's masses and dampings.
fn figure_runs(root: &Path, dir: &Path) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    // Long enough after the release (at 4 s) for the heaviest mass to come to rest: 2 % of its
    // travel is about 3 time constants of 2 s.
    let long = scenario_variant(root, dir, "push-x", "push-x-long", |t| {
        t.insert("duration".into(), toml::Value::Float(FIG2_DURATION));
    })?;
    for level in LEVELS {
        for m in FIG2_MASSES {
            let mut s = spec(
                Group::Mass(m),
                "push-x",
                level,
                "nominal",
                admittance_sets(m, 2.0),
            );
            s.scenario_arg = long.display().to_string();
            s.sets[0] = "log.queue=32768".into();
            runs.push(s);
        }
    }
    runs.extend(tilted_runs(root, dir)?);
    // Figure 3: a strong, short push with the speed clamps opened, so the small-mass model's
    // own speed shows against the 0.5 m/s line.
    let strong = scenario_variant(root, dir, "push-x", "push-x-strong", |t| {
        set_force(t, [FIG3_FORCE, 0.0, 0.0], 0.8);
    })?;
    for level in LEVELS {
        for b in FIG3_DAMPINGS {
            let mut s = spec(
                Group::Damping(b),
                "push-x-strong",
                level,
                "nominal",
                admittance_sets(FIG3_MASS, b),
            );
            s.scenario_arg = strong.display().to_string();
            s.sets.extend(
                [
                    "admittance.max_rate=6.0",
                    "limits.tool_speed=2.0",
                    "limits.grasp_speed=2.0",
                    "limits.tip_speed=2.0",
                ]
                .map(String::from),
            );
            runs.push(s);
        }
    }
    Ok(runs)
}

/// The holder at the port on every plant: its stiffness (both levels), the servo level's
/// envelope of RCM stiffness, relief on in every scenario of the table, and the breathing wall
/// with relief off and on.
fn port_runs(root: &Path, dir: &Path) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    let load = scenario_variant(root, dir, "wall-shift", "port-load", |t| {
        let mut trocar = toml::Table::new();
        trocar.insert(
            "shift".into(),
            toml::Value::Array([STIFFNESS_SHIFT, 0.0, 0.0].map(toml::Value::Float).to_vec()),
        );
        trocar.insert("shift_at".into(), toml::Value::Float(1.0));
        trocar.insert("shift_duration".into(), toml::Value::Float(1.0));
        t.insert("trocar".into(), toml::Value::Table(trocar));
    })?;
    for plant in PLANTS {
        for level in LEVELS {
            let mut s = spec(Group::Stiffness, "port-load", level, plant, vec![]);
            s.scenario_arg = load.display().to_string();
            runs.push(s);
        }
        for k in ENVELOPE_STIFFNESS {
            runs.push(spec(
                Group::Envelope(k),
                "push-x",
                "servo",
                plant,
                vec![format!("controller.rcm_stiffness={k:?}")],
            ));
        }
        // Relief on in every scenario of the table, against the table's seed-0 run.
        for level in LEVELS {
            for scenario in SCENARIOS {
                runs.push(spec(
                    Group::Study("relief-table", "on".into()),
                    scenario,
                    level,
                    plant,
                    vec![format!("relief.rate={RELIEF_RATE:?}")],
                ));
            }
        }
        for level in LEVELS {
            for (label, rate) in [("off", 0.0), ("on", RELIEF_RATE)] {
                runs.push(spec(
                    Group::Breathing(label),
                    "breathing",
                    level,
                    plant,
                    vec![format!("relief.rate={rate:?}")],
                ));
            }
        }
    }
    Ok(runs)
}

/// The servo level at the command level's port stiffness on each plant, every scenario of the
/// table: `stiffness` holds (plant, N/m) as the stiffness runs measured it.
pub fn matched(stiffness: &[(String, f64)]) -> Vec<RunSpec> {
    let mut runs = Vec::new();
    for (plant, k) in stiffness {
        for scenario in SCENARIOS {
            runs.push(spec(
                Group::Matched(*k),
                scenario,
                "servo",
                plant,
                vec![format!("controller.rcm_stiffness={:?}", k.round())],
            ));
        }
    }
    runs
}

/// The studies further than the paper, on push-x and the nominal plant unless said otherwise.
fn studies(root: &Path, dir: &Path) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    for level in LEVELS {
        runs.extend(rate_and_wall(root, dir, level)?);
        runs.extend(plant_studies(root, dir, level)?);
        runs.extend(relief_studies(root, dir, level)?);
        // Hands-off on the realistic plant with a wider deadband.
        runs.push(spec(
            Group::Study("deadband", "0.25 N m / 1 N".into()),
            "hands-off",
            level,
            "realistic",
            vec![
                "admittance.moment_deadband=0.25".into(),
                "admittance.force_deadband=1.0".into(),
            ],
        ));
    }
    // The servo level's oscillation: the measured-wrench feed-forward scaled down.
    for ff in [0.5, 0.0] {
        runs.push(spec(
            Group::Study("feedforward", format!("{ff}")),
            "push-x",
            "servo",
            "nominal",
            vec![format!("controller.external_feedforward={ff:?}")],
        ));
    }
    Ok(runs)
}

/// The loop rate and the body wall's stiffness at one level.
fn rate_and_wall(root: &Path, dir: &Path, level: &'static str) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    // Not 250 Hz: the scenarios' operator enables at 0.3 s, before a tare's 100 still cycles
    // (0.4 s at 250 Hz) are in, and the procedure would never start.
    for rate in [500.0, 2000.0, 4000.0] {
        let mut s = spec(
            Group::Study("rate", format!("{rate}")),
            "push-x",
            level,
            "nominal",
            vec![],
        );
        s.rate = rate;
        if rate > 1000.0 {
            s.sets[0] = format!("log.queue={}", (65536.0 * rate / 1000.0) as usize);
        }
        runs.push(s);
    }
    for k in [100.0, 2000.0, 10000.0] {
        let path = scenario_variant(root, dir, "push-x", &format!("push-x-wall{k}"), |t| {
            let mut trocar = toml::Table::new();
            trocar.insert("stiffness".into(), toml::Value::Float(k));
            t.insert("trocar".into(), toml::Value::Table(trocar));
        })?;
        let mut s = spec(
            Group::Study("wall", format!("{k}")),
            "push-x",
            level,
            "nominal",
            vec![],
        );
        s.scenario_arg = path.display().to_string();
        runs.push(s);
    }
    Ok(runs)
}

/// Sensor noise, the model error, and each of the realistic plant's deviations removed.
fn plant_studies(root: &Path, dir: &Path, level: &'static str) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    for err in [0.0, 5.0, 20.0] {
        let path = plant_variant(root, dir, err)?;
        let mut s = spec(
            Group::Study("model-error", format!("{err}")),
            "push-x",
            level,
            "realistic",
            vec![],
        );
        s.plant = format!("realistic, {err} % mass error");
        s.plant_arg = path.display().to_string();
        runs.push(s);
    }
    // Sensor noise, as a multiple of the load cell's default.
    for (scenario, scale) in [
        ("push-x", 0.0),
        ("push-x", 3.0),
        ("push-x", 10.0),
        ("hands-off", 10.0),
    ] {
        // The tare refuses a reading that spreads more than the sensor's noise (0.3 N,
        // 0.015 N m by default against 0.03 N and 0.0008 N m): a noisier sensor needs the
        // bound scaled with it, as a lab would set it for its sensor.
        let spread = f64::max(scale, 1.0);
        let mut s = spec(
            Group::Study("noise", format!("x{scale}")),
            scenario,
            level,
            "nominal",
            vec![
                format!("procedure.tare_spread_force={:?}", 0.3 * spread),
                format!("procedure.tare_spread_moment={:?}", 0.015 * spread),
            ],
        );
        s.sim_args = vec!["--noise-scale".into(), format!("{scale:?}")];
        runs.push(s);
    }
    // Which of the realistic plant's deviations costs the RCM: each removed in turn.
    for part in ["friction", "delay", "encoder"] {
        let path = plant_without(root, dir, part)?;
        let mut s = spec(
            Group::Study("plant-part", format!("no {part}")),
            "push-x",
            level,
            "realistic",
            vec![],
        );
        s.plant = format!("realistic without {part}");
        s.plant_arg = path.display().to_string();
        runs.push(s);
    }
    Ok(runs)
}

/// Trocar force relief where the wall is loaded: push-x with the RCM registered 18 mm off the
/// wall along the shaft, relief off and on.
fn relief_studies(root: &Path, dir: &Path, level: &'static str) -> Result<Vec<RunSpec>> {
    let mut runs = Vec::new();
    let misregistered = scenario_variant(root, dir, "push-x", "push-x-misregistered", |t| {
        let step = |at: f64, action: &str, depth: f64| {
            let mut o = toml::Table::new();
            o.insert("at".into(), toml::Value::Float(at));
            o.insert("action".into(), toml::Value::String(action.into()));
            o.insert(
                "arg".into(),
                toml::Value::Array([depth, 0.0, 0.0, 0.0].map(toml::Value::Float).to_vec()),
            );
            toml::Value::Table(o)
        };
        t.insert(
            "operator".into(),
            toml::Value::Array(vec![
                step(0.1, "tare", 0.0),
                step(0.2, "register", 0.098),
                step(0.3, "enable", 0.0),
            ]),
        );
    })?;
    for (label, rate) in [("off", 0.0), ("on", RELIEF_RATE)] {
        let mut s = spec(
            Group::Study("misregistered", format!("relief {label}")),
            "push-x-misregistered",
            level,
            "nominal",
            vec![format!("relief.rate={rate:?}")],
        );
        s.scenario_arg = misregistered.display().to_string();
        runs.push(s);
    }
    Ok(runs)
}
