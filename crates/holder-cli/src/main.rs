//! The `holder` command: CLI definition and glue; the work is in the library crates.

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use holder_cli::args::{Wake, positive_number, positive_seconds, word};
use holder_cli::model::{ModelQuery, model_report, render_text};
use holder_model::LoadOptions;
use holder_sim::process::TimeMode;
use holderd::controller::Level;

#[derive(Parser)]
#[command(
    name = "holder",
    version,
    about = "Robotic endoscope holder: tools around the holderd service"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Load a URDF as the controller does and print frames, the tool Jacobian, the mass matrix,
    /// gravity and inverse dynamics at one configuration.
    Model(ModelArgs),
    /// Run the whole system with the simulated robot, sensor and patient: holder-sim, the
    /// sensor driver and holderd as separate processes. Registers the RCM, plays the scenario
    /// (the surgeon's pushes), writes the MCAP log and prints a summary.
    Up(UpArgs),
    /// Talk to a running holderd: the status, an operator request, the enabling pedal. Exit
    /// status 0 when done, 1 when the daemon refused or did not answer, 2 for bad arguments.
    Ctl(CtlArgs),
    /// Loop timing: `holder bench loop` runs the system in real time and reports the
    /// simulator's cycle-period jitter, holderd's wake-up and sample-to-command latency, compute
    /// time and overruns, next to a bare reference loop measured in the same run.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// The paper's comparison: both controller levels, the three plants, every scenario, through
    /// the whole system in lockstep; the small-mass model's sweeps and the studies further than
    /// the paper. Writes report.md, table.csv and figures 2, 3, 8 and 9.
    Compare(holder_lab::compare::CompareArgs),
    /// Replay an MCAP log through the controller and compare every command bit for bit;
    /// what-if with --set; CSV, plots and a summary.
    Replay(holder_lab::replay::ReplayArgs),
    /// Publish a log's recorded sensor and robot samples onto the iceoryx2 services at recorded
    /// pace, as a rosbag play does.
    Play(holder_replay::cli::PlayArgs),
    /// The simulator process (as the `holder-sim` binary).
    #[command(hide = true)]
    Sim {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// The sensor-driver process (as the `holder-ft` binary).
    #[command(hide = true)]
    Ft {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
    /// The daemon (as the `holderd` binary).
    #[command(hide = true)]
    Daemon {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<OsString>,
    },
}

// `holder model`.
#[derive(Args)]
struct ModelArgs {
    /// The robot description.
    urdf: PathBuf,
    /// The tool frame (a link name): origin on the shaft, z into the patient.
    #[arg(long, default_value = "tool")]
    tool: String,
    /// The chain's base link.
    #[arg(long, default_value = "base_link")]
    base: String,
    /// Joint positions, rad, comma-separated in chain order.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    q: Vec<f64>,
    /// Joint velocities, rad/s (zeros if omitted).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    qd: Option<Vec<f64>>,
    /// Joint accelerations, rad/s^2 (zeros if omitted).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    qdd: Option<Vec<f64>>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

// `holder up`.
#[derive(Args)]
struct UpArgs {
    /// Scenario name (config/scenarios) or TOML file.
    #[arg(long, default_value = "push-x")]
    scenario: String,
    /// Which design holds the RCM.
    #[arg(long, value_enum, default_value_t = Level::Command)]
    level: Level,
    /// How the system keeps time.
    #[arg(long, value_enum, default_value_t = TimeMode::Realtime)]
    mode: TimeMode,
    /// The MCAP log file.
    #[arg(long, default_value = "logs/holder.mcap")]
    log: PathBuf,
    /// A holderd configuration to start from.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The simulator's plant: nominal, realistic, industrial or a TOML file.
    #[arg(long, default_value = "nominal")]
    plant: String,
    /// The simulator's noise seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated seconds (default: the scenario's duration).
    #[arg(long, value_parser = positive_seconds)]
    duration: Option<f64>,
    /// The robot's cycle rate, Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = positive_number)]
    rate: f64,
    /// A daemon setting, table.key=value (repeatable).
    #[arg(long = "set")]
    set: Vec<String>,
    /// Print every line the three processes write.
    #[arg(long, short)]
    verbose: bool,
    /// iceoryx2 root for the three processes (default: a fresh folder), to reach them with
    /// `holder ctl --iceoryx-root`.
    #[arg(long)]
    iceoryx_root: Option<PathBuf>,
    /// Further simulator arguments (fault injection, --no-operator), after `--`.
    #[arg(last = true)]
    sim_args: Vec<String>,
}

// `holder ctl`.
#[derive(Args)]
struct CtlArgs {
    #[command(subcommand)]
    command: holder_cli::ctl::Command,
    /// Service prefix of the daemon.
    #[arg(long, global = true, env = "HOLDER_PREFIX", default_value = "holder")]
    prefix: String,
    /// iceoryx2 root of an isolated instance (the daemon's `[ipc] root`).
    #[arg(long, global = true, env = "HOLDER_IPC_ROOT")]
    iceoryx_root: Option<PathBuf>,
    /// Seconds to wait for the daemon's answer.
    #[arg(long, global = true, default_value_t = 2.0,
          value_parser = holder_cli::args::positive_seconds)]
    timeout: f64,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// The running system's loop timing against a bare reference loop.
    Loop(LoopArgs),
    /// The bare reference loop's pacer, in a process of its own (started by `bench loop`).
    #[command(hide = true)]
    Pacer {
        /// The reference's isolated iceoryx2 root.
        #[arg(long)]
        iceoryx_root: PathBuf,
        /// Ticks per second.
        #[arg(long)]
        rate: f64,
        /// Ticks to publish before the stop tick.
        #[arg(long)]
        ticks: u64,
        /// Where to write the tick starts (a pacing log).
        #[arg(long)]
        out: PathBuf,
    },
}

// `holder bench loop`.
#[derive(Args)]
struct LoopArgs {
    /// The robot's cycle rate, Hz.
    #[arg(long, default_value_t = 1000.0, value_parser = positive_number)]
    rate: f64,
    /// Seconds of the system run.
    #[arg(long, default_value_t = 30.0, value_parser = positive_seconds)]
    seconds: f64,
    /// Seconds of the reference loop (default: --seconds).
    #[arg(long, value_parser = positive_seconds)]
    reference_seconds: Option<f64>,
    /// Split both runs into this many parts, alternating system and reference, so that a
    /// machine whose load drifts weighs on both alike.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    rounds: u32,
    /// holderd's wake-up.
    #[arg(long, value_enum, default_value_t = Wake::Wait)]
    wake: Wake,
    /// Draw the histograms into this file (.png or .svg).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// A holderd configuration to start from (its `[realtime]` section applies to both loops).
    #[arg(long)]
    config: Option<PathBuf>,
    /// A daemon setting, table.key=value (repeatable), e.g. realtime.cpu=1.
    #[arg(long = "set")]
    set: Vec<String>,
    /// Print every line the three processes write.
    #[arg(long, short)]
    verbose: bool,
}

fn with_name(name: &str, args: Vec<OsString>) -> Vec<OsString> {
    std::iter::once(OsString::from(name)).chain(args).collect()
}

/// `holder model`: the model's figures at one configuration, as text or JSON.
fn model(args: ModelArgs) -> Result<ExitCode> {
    let opts = LoadOptions {
        base_link: args.base,
        tool_frame: args.tool,
        ..LoadOptions::default()
    };
    let query = ModelQuery {
        q: args.q,
        qd: args.qd,
        qdd: args.qdd,
    };
    let report = model_report(&args.urdf, &opts, &query)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", render_text(&report));
    }
    Ok(ExitCode::SUCCESS)
}

/// `holder up`: holder-lab's supervisor of the three processes.
fn up(args: UpArgs) -> Result<ExitCode> {
    holder_lab::up::run_cli(&holder_lab::up::UpOptions {
        scenario: args.scenario,
        level: word(args.level),
        mode: word(args.mode),
        log: args.log,
        config: args.config,
        plant: args.plant,
        seed: args.seed,
        duration: args.duration,
        rate: args.rate,
        set: args.set,
        sim_args: args.sim_args,
        root: holder_lab::up::find_root(),
        verbose: args.verbose,
        iceoryx_root: args.iceoryx_root,
    })
}

/// `holder ctl`: exit 0 when the request was done, 1 when the daemon refused it.
fn ctl(args: CtlArgs) -> Result<ExitCode> {
    use holder_cli::ctl;
    let target = ctl::Target {
        prefix: args.prefix,
        root: args.iceoryx_root,
    };
    let wait = std::time::Duration::from_secs_f64(args.timeout);
    match args.command {
        ctl::Command::Status => {
            print!("{}", ctl::render_status(&ctl::status(&target, wait)?));
            Ok(ExitCode::SUCCESS)
        }
        ctl::Command::Deadman { seconds } => {
            let sent = ctl::deadman(&target, seconds, 20.0)?;
            println!("deadman released after {sent} heartbeats");
            Ok(ExitCode::SUCCESS)
        }
        other => {
            let Some((action, args)) = other.request() else {
                anyhow::bail!("{other:?} is not an operator request");
            };
            let (ok, text) = ctl::request(&target, action, args, wait)?;
            println!("{}: {text}", if ok { "done" } else { "refused" });
            Ok(if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
    }
}

/// `holder bench loop` and the reference loop's pacer.
fn bench(what: BenchCommand) -> Result<ExitCode> {
    match what {
        BenchCommand::Loop(args) => {
            holder_lab::bench_loop::run_cli(&holder_lab::bench_loop::LoopOptions {
                rate: args.rate,
                seconds: args.seconds,
                reference_seconds: args.reference_seconds,
                rounds: args.rounds,
                wake: word(args.wake),
                config: args.config,
                set: args.set,
                plot: args.plot,
                root: holder_lab::up::find_root(),
                verbose: args.verbose,
            })
        }
        BenchCommand::Pacer {
            iceoryx_root,
            rate,
            ticks,
            out,
        } => holder_lab::bench_loop::run_pacer(&iceoryx_root, rate, ticks, &out)
            .map(|()| ExitCode::SUCCESS),
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Model(args) => model(args),
        Command::Up(args) => up(args),
        Command::Ctl(args) => ctl(args),
        Command::Bench { what } => bench(what),
        Command::Compare(args) => holder_lab::compare::run_cli(&args),
        Command::Replay(args) => holder_lab::replay::run_cli(&args),
        Command::Play(args) => holder_replay::cli::run_play_cli(args),
        Command::Sim { args } => Ok(holder_sim::cli::main_from(with_name("holder-sim", args))),
        Command::Ft { args } => Ok(holder_ft::cli::main_from(with_name("holder-ft", args))),
        Command::Daemon { args } => Ok(holderd::cli::main_from(with_name("holderd", args))),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("holder: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
