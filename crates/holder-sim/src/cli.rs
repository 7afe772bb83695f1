//! The `holder-sim` command line: the simulated robot, patient and load cell as one process.
//! The `holder-sim` binary and `holder sim` both run [`main_from`].
//!
//! Starts with no arguments: the `hands-off` scenario, nominal plant, real time at 1 kHz, the
//! `holder` iceoryx2 prefix and RDT on 127.0.0.1:49152. Exit codes: 0 after the run or on
//! SIGINT/SIGTERM, 2 on bad arguments or configuration, 1 on a runtime failure.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use crate::plant::PlantConfig;
use crate::process::{ProcessConfig, RdtFaults, RobotFaults, TimeMode, run};
use crate::reference;
use crate::scenario::Scenario;
use crate::sim::{Sim, SimConfig};
use anyhow::{Context, Result, bail};
use clap::Parser;

/// The simulated HIWIN RA605 endoscope holder: arm, servo, patient, hand and load cell.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    /// Scenario name (in config/scenarios) or TOML file.
    #[arg(long, default_value = "hands-off")]
    scenario: String,
    /// Time mode.
    #[arg(long, value_enum, default_value = "realtime")]
    mode: TimeMode,
    /// Plant: nominal, realistic, industrial (config/plants) or a TOML file.
    #[arg(long, default_value = "nominal")]
    plant: String,
    /// The robot's command timeout, cycles: with no command for this long it holds by itself
    /// (docs/robot-interface.md).
    #[arg(long, default_value_t = 10)]
    command_timeout_cycles: u32,
    /// Physics rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// iceoryx2 service prefix.
    #[arg(long, default_value = "holder")]
    prefix: String,
    /// iceoryx2 root directory (an isolated instance).
    #[arg(long)]
    iceoryx_root: Option<PathBuf>,
    /// RDT UDP port on 127.0.0.1 (0 picks a free one).
    #[arg(long, default_value_t = holder_ft::rdt::RDT_PORT)]
    rdt_port: u16,
    /// Noise and fault seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated seconds to run (default: the scenario's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// Robot model URDF (default: the built-in RA605-710, models/ra605_710.urdf as this binary
    /// was built with).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Do not play the scenario's operator requests and deadman pedal (drive the daemon with
    /// `holder ctl` instead).
    #[arg(long)]
    no_operator: bool,
    /// Folder holding scenarios/ and plants/.
    #[arg(long, default_value = "config")]
    config_dir: PathBuf,
    /// RDT fault: percent of records dropped.
    #[arg(long, default_value_t = 0.0)]
    rdt_drop: f64,
    /// RDT fault: percent of records sent twice.
    #[arg(long, default_value_t = 0.0)]
    rdt_duplicate: f64,
    /// RDT fault: percent of records swapped with the next.
    #[arg(long, default_value_t = 0.0)]
    rdt_reorder: f64,
    /// RDT fault: freeze the sensor from this simulated time on, s.
    #[arg(long)]
    rdt_frozen_after: Option<f64>,
    /// RDT fault: saturate the sensor from this simulated time on, s.
    #[arg(long)]
    rdt_saturated_after: Option<f64>,
    /// Write each tick's start time (monotonic ns, little-endian u64) to this file at the end.
    #[arg(long)]
    pacing_log: Option<PathBuf>,
    /// RDT fault: add a force spike along the sensor's x axis to the record at this time, s.
    #[arg(long)]
    rdt_spike_at: Option<f64>,
    /// The spike's force, N.
    #[arg(long, default_value_t = 200.0)]
    rdt_spike_force: f64,
    /// Joint-state fault: send the joint state at this time twice (a repeated tick), s.
    #[arg(long)]
    js_repeat_at: Option<f64>,
    /// Joint-state fault: send the previous joint state again after the one at this time, s.
    #[arg(long)]
    js_reorder_at: Option<f64>,
    /// Joint-state fault: report joint 1 off by --js-jump-rad at this time (the arm does not
    /// move), s.
    #[arg(long)]
    js_jump_at: Option<f64>,
    /// The reported jump, rad.
    #[arg(long, default_value_t = 0.05)]
    js_jump_rad: f64,
    /// Joint-state fault: send nothing for --js-pause-ms of wall time before the joint state at
    /// this time, s.
    #[arg(long)]
    js_pause_at: Option<f64>,
    /// The pause, ms of wall time.
    #[arg(long, default_value_t = 200.0)]
    js_pause_ms: f64,
    /// Operator fault: release the enabling pedal at this time, s.
    #[arg(long)]
    deadman_stop_at: Option<f64>,
    /// Command fault: take the daemon's commands from this time on as late (after the robot's
    /// deadline) for --cmd-late-cycles ticks; the robot keeps its last target meanwhile, s.
    #[arg(long)]
    cmd_late_at: Option<f64>,
    /// The ticks whose commands come late.
    #[arg(long, default_value_t = 1)]
    cmd_late_cycles: u64,
    /// The load cell's noise as a multiple of its default (0.03 N, 0.0008 N m standard
    /// deviation); 0 = a noise-free sensor.
    #[arg(long, default_value_t = 1.0)]
    noise_scale: f64,
}

fn plant(cli: &Cli) -> Result<PlantConfig> {
    let path = Path::new(&cli.plant);
    let path = if path.is_file() {
        path.to_path_buf()
    } else {
        cli.config_dir
            .join("plants")
            .join(format!("{}.toml", cli.plant))
    };
    Ok(PlantConfig::from_file(&path)?)
}

/// The robot model and its name for the start line: the `--urdf` file, else the built-in
/// RA605-710 ([`crate::reference`]).
fn model(cli: &Cli) -> Result<(rcm_core::Chain<6>, rcm_core::ToolFrames, String)> {
    let (model, name) = match &cli.urdf {
        Some(p) => {
            let m = holder_model::load_file::<6>(p, &holder_model::LoadOptions::default())
                .with_context(|| format!("loading {}", p.display()))?;
            (m, p.display().to_string())
        }
        None => (
            reference::ra605_710().context("loading the built-in model")?,
            reference::RA605_710_NAME.to_owned(),
        ),
    };
    Ok((model.chain, model.tool, name))
}

fn setup(cli: &Cli) -> Result<(Sim, ProcessConfig, String)> {
    if !(cli.rate.is_finite() && cli.rate > 0.0 && cli.rate <= 20_000.0) {
        bail!("--rate must be in (0, 20000] Hz");
    }
    let scenario = Scenario::resolve(&cli.scenario, &cli.config_dir.join("scenarios"))?;
    let (chain, tool, model_name) = model(cli)?;
    let mut config = SimConfig {
        rate_hz: cli.rate,
        plant: plant(cli)?,
        ..SimConfig::default()
    };
    config.loadcell.seed = cli.seed;
    if cli.command_timeout_cycles == 0 {
        bail!("--command-timeout-cycles must be at least 1");
    }
    // The timeout is counted in the robot's cycles, whatever its rate.
    config.servo.timeout = f64::from(cli.command_timeout_cycles) / cli.rate;
    if !(cli.noise_scale.is_finite() && cli.noise_scale >= 0.0) {
        bail!("--noise-scale must be a finite number >= 0");
    }
    config.loadcell.force_noise *= cli.noise_scale;
    config.loadcell.torque_noise *= cli.noise_scale;
    let duration = cli.duration.unwrap_or(scenario.duration);
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be positive");
    }
    if !(cli.rdt_spike_force.is_finite()
        && cli.js_jump_rad.is_finite()
        && cli.js_pause_ms.is_finite()
        && cli.js_pause_ms >= 0.0)
    {
        bail!("--rdt-spike-force, --js-jump-rad and --js-pause-ms must be finite (the pause >= 0)");
    }
    let summary = format!(
        "scenario {} ({} s), plant {}, model {model_name}, {} Hz",
        scenario.name, duration, config.plant.name, cli.rate
    );
    let sim = Sim::new(&chain, &tool, &config, scenario)?;
    let process = ProcessConfig {
        mode: cli.mode,
        prefix: cli.prefix.clone(),
        iceoryx_root: cli.iceoryx_root.clone(),
        rdt_bind: format!("127.0.0.1:{}", cli.rdt_port),
        duration,
        lockstep_wait: 1.0,
        faults: RdtFaults {
            drop_percent: cli.rdt_drop,
            duplicate_percent: cli.rdt_duplicate,
            reorder_percent: cli.rdt_reorder,
            frozen_after: cli.rdt_frozen_after,
            saturated_after: cli.rdt_saturated_after,
            spike_at: cli.rdt_spike_at,
            spike_force: cli.rdt_spike_force,
            seed: cli.seed,
        },
        robot: RobotFaults {
            repeat_at: cli.js_repeat_at,
            reorder_at: cli.js_reorder_at,
            jump_at: cli.js_jump_at,
            jump_rad: cli.js_jump_rad,
            pause_at: cli.js_pause_at,
            pause_ms: cli.js_pause_ms,
            deadman_stop_at: cli.deadman_stop_at,
            late_at: cli.cmd_late_at,
            late_cycles: cli.cmd_late_cycles,
        },
        operator: !cli.no_operator,
        pacing_log: cli.pacing_log.clone(),
    };
    Ok((sim, process, summary))
}

/// Run the simulator with command-line arguments `args` (the first is the program name).
pub fn main_from<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = Cli::parse_from(args);
    let (sim, process, summary) = match setup(&cli) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("holder-sim: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            eprintln!("holder-sim: error: cannot install the signal handler: {e}");
            return ExitCode::FAILURE;
        }
    }
    let mode = process.mode;
    let names = match holder_msgs::ServiceNames::new(&process.prefix) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("holder-sim: error: --prefix: {e}");
            return ExitCode::from(2);
        }
    };
    let result = run(sim, &process, stop, |addr| {
        println!("holder-sim: {summary}, {mode:?}");
        println!("holder-sim: RDT (ATI Net F/T) listening on udp://{addr}");
        println!(
            "holder-sim: iceoryx2 services {} (out), {} (in), {} (out)",
            names.joint_state(),
            names.joint_command(),
            names.sim_truth()
        );
    });
    match result {
        Ok(s) => {
            println!(
                "holder-sim: {} steps in {:.2} s wall, {} missed, {} late and {} refused commands, {} RDT records",
                s.steps,
                s.wall_seconds,
                s.missed_commands,
                s.late_commands,
                s.refused_commands,
                s.records_sent
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("holder-sim: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
