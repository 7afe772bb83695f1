//! The command lines of the open-loop replay and of `holder play`: clap arguments and runners
//! that map the outcome to an exit code.
//!
//! A replay exits 0 only when every step was compared and matched bit for bit, 1 on a mismatch
//! (or steps that could not be compared after lost inputs), 2 on a log or option it cannot use,
//! with a one-line error on stderr. `holder play` exits 0 after playing and 2 on bad input.
//!
//! The `holder` command's `replay` adds its plot and the closed-loop `--resim` to
//! [`ReplayArgs`] (holder-lab's `replay`), and prints its outcome with [`write_outcome`].

use std::fmt::Display;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use crate::{PlayOptions, ReplayOptions, ReplayReport};

/// `replay LOG.mcap`: the log through the controller, compared bit for bit.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ReplayArgs {
    /// The log file (one file of a session; a rotated part replays on its own).
    pub log: PathBuf,
    /// Use this configuration file instead of the one recorded in the log.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Use this robot model instead of the one recorded in the log.
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Open-loop what-if: change a configuration value (the config file's dotted keys, e.g.
    /// `admittance.mass=0.5`); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the main signals as `signals.csv` into this folder.
    #[arg(long, value_name = "DIR")]
    pub csv: Option<PathBuf>,
    /// Never show a progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

impl ReplayArgs {
    /// The replay these arguments ask for (a progress bar only for a report in text).
    pub fn options(&self) -> ReplayOptions {
        ReplayOptions {
            config: self.config.clone(),
            urdf: self.urdf.clone(),
            sets: self.set.clone(),
            csv_dir: self.csv.clone(),
            progress: !self.no_progress && !self.json,
        }
    }
}

/// `holder play LOG.mcap`: the recorded joint states and wrench samples onto the IPC services.
#[derive(clap::Args, Clone, Debug)]
pub struct PlayArgs {
    /// The log file.
    pub log: PathBuf,
    /// Speed relative to the recording (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Start again at the end, until interrupted.
    #[arg(long = "loop")]
    pub looping: bool,
    /// Start at this log time, s from the first sample.
    #[arg(long, value_name = "S")]
    pub start: Option<f64>,
    /// Stop at this log time, s from the first sample.
    #[arg(long, value_name = "S")]
    pub end: Option<f64>,
    /// Service-name prefix of the holder system to feed.
    #[arg(long, default_value = "holder")]
    pub prefix: String,
    /// An isolated iceoryx2 root folder (as holderd's `[ipc] root`).
    #[arg(long, value_name = "DIR")]
    pub iceoryx_root: Option<PathBuf>,
}

/// Runs the replay `args` ask for, writing the report to `out` and errors to `err`; returns
/// the exit code (0 all matched, 1 mismatch or not comparable, 2 unusable input).
pub fn replay_command(args: &ReplayArgs, out: &mut dyn Write, err: &mut dyn Write) -> u8 {
    let outcome = crate::replay(&args.log, &args.options());
    write_outcome(args.json, outcome, out, err)
}

/// Writes a replay's outcome as `holder replay` does: the report to `out` (text, or JSON with
/// `json`), or the error as one line on `err`; returns the exit code (0 all matched, 1 mismatch
/// or not comparable, 2 unusable input or a report that cannot be written).
pub fn write_outcome(
    json: bool,
    outcome: Result<ReplayReport, impl Display>,
    out: &mut dyn Write,
    err: &mut dyn Write,
) -> u8 {
    match outcome {
        Ok(report) => {
            let text = if json {
                serde_json::to_string_pretty(&report).map(|s| s + "\n")
            } else {
                Ok(report.render())
            };
            match text {
                Ok(t) => {
                    let _ = out.write_all(t.as_bytes());
                }
                Err(e) => {
                    let _ = writeln!(err, "holder replay: cannot write the report: {e}");
                    return 2;
                }
            }
            if report.all_matched() { 0 } else { 1 }
        }
        Err(e) => {
            let _ = writeln!(err, "holder replay: {e}");
            2
        }
    }
}

/// The open-loop replay as a binary runs it: stdout and stderr, and the exit code.
pub fn run_cli(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let code = replay_command(&args, &mut std::io::stdout(), &mut std::io::stderr());
    Ok(ExitCode::from(code))
}

/// Runs `holder play` until the end (or SIGINT/SIGTERM with `--loop`); returns the exit code
/// (0 played, 2 unusable input).
pub fn play_command(
    args: &PlayArgs,
    stop: &AtomicBool,
    out: &mut dyn Write,
    err: &mut dyn Write,
) -> u8 {
    let options = PlayOptions {
        rate: args.rate,
        looping: args.looping,
        start_s: args.start,
        end_s: args.end,
        prefix: args.prefix.clone(),
        iceoryx_root: args.iceoryx_root.clone(),
    };
    match crate::play_until(&args.log, &options, stop) {
        Ok(r) => {
            let _ = writeln!(
                out,
                "holder play: {} joint states, {} wrench samples, {} pass(es) of {:.3} s in {:.3} s",
                r.joint_states, r.wrench_samples, r.passes, r.span_s, r.elapsed_s
            );
            0
        }
        Err(e) => {
            let _ = writeln!(err, "holder play: {e}");
            2
        }
    }
}

/// `holder play` for the `holder` binary: stops cleanly on SIGINT and SIGTERM.
pub fn run_play_cli(args: PlayArgs) -> anyhow::Result<ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())?;
    }
    let code = play_command(&args, &stop, &mut std::io::stdout(), &mut std::io::stderr());
    Ok(ExitCode::from(code))
}
