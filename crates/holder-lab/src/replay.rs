//! `holder replay`: the open-loop replay of holder-replay, with the plot of its signals
//! (`--plot`, drawn by [`crate::plot::signals`]), or with `--resim` the closed-loop what-if of
//! [`crate::resim`]. Both are defined and handled here, so each flag is taken by the code that
//! does what it asks.
//!
//! Exit codes: the open-loop replay's (0 all matched, 1 a mismatch or steps that could not be
//! compared, 2 a log or option it cannot use, a plot it cannot draw); `--resim` exits 0 when
//! the rerun completed, 1 on an error.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use holder_replay::{ReplayOptions, ReplayReport};

use crate::resim::ResimOptions;

/// `holder replay LOG.mcap`: the open-loop replay's arguments, its plot, and the closed loop.
// No argument group of its own: the flattened open-loop arguments' group has the same name.
#[derive(clap::Args, Clone, Debug, Default)]
#[group(skip)]
pub struct ReplayArgs {
    /// The open-loop replay.
    #[command(flatten)]
    pub replay: holder_replay::cli::ReplayArgs,
    /// Draw RCM error, wrench, tool position and ZXZ angles against time (.png or .svg).
    // Listed between `--csv` and `--no-progress`: the flattened options take the places 0 to 5
    // in their order, and help lists options of the same place by name (csv, plot).
    #[arg(long, value_name = "FILE", display_order = 4)]
    pub plot: Option<PathBuf>,
    /// Closed-loop what-if: rerun the whole system (simulator, sensor driver, holderd) in
    /// lockstep with the `--set` changes, the log's hand wrench pushing it, and compare the runs.
    #[arg(long, requires = "set", conflicts_with_all = ["config", "urdf", "csv", "plot"])]
    pub resim: bool,
    /// With `--resim`: the MCAP to write, the rerun on the usual topics and the recorded
    /// session under `/recorded` (default: LOG's name with `-resim`).
    #[arg(long, value_name = "FILE", requires = "resim")]
    pub out: Option<PathBuf>,
    /// With `--resim`: the scenario (patient, operator script) when the log does not name one.
    #[arg(long, value_name = "NAME|FILE", requires = "resim")]
    pub scenario: Option<String>,
    /// With `--resim`: the simulator's plant when the log does not name one.
    #[arg(long, value_name = "NAME|FILE", requires = "resim")]
    pub plant: Option<String>,
}

impl ReplayArgs {
    /// The closed-loop what-if these arguments ask for.
    pub fn resim_options(&self) -> ResimOptions {
        let log = &self.replay.log;
        ResimOptions {
            out: self.out.clone().unwrap_or_else(|| {
                let stem = log.file_stem().unwrap_or_default().to_string_lossy();
                log.with_file_name(format!("{stem}-resim.mcap"))
            }),
            log: log.clone(),
            sets: self.replay.set.clone(),
            scenario: self.scenario.clone(),
            plant: self.plant.clone(),
            root: crate::up::find_root(),
            verbose: false,
        }
    }
}

/// Replays the log at `path` as [`holder_replay::replay`] does and, with `plot`, draws its
/// signals there (.png or .svg), after the CSV; the plot is then among the report's outputs,
/// and its drawing in the replay's total time.
pub fn replay(path: &Path, options: &ReplayOptions, plot: Option<&Path>) -> Result<ReplayReport> {
    let Some(plot) = plot else {
        return Ok(holder_replay::replay(path, options)?);
    };
    let started = Instant::now();
    let (mut report, signals) = holder_replay::replay_with_signals(path, options)?;
    crate::plot::signals::draw(&signals, plot)?;
    report.outputs.push(plot.to_path_buf());
    report.set_total_s(started.elapsed().as_secs_f64());
    Ok(report)
}

/// Runs the open-loop `holder replay` with its plot, writing the report to `out` and errors to
/// `err`; returns the exit code (0 all matched, 1 mismatch or not comparable, 2 unusable input).
pub fn replay_command(args: &ReplayArgs, out: &mut dyn Write, err: &mut dyn Write) -> u8 {
    let outcome = replay(
        &args.replay.log,
        &args.replay.options(),
        args.plot.as_deref(),
    );
    holder_replay::cli::write_outcome(args.replay.json, outcome, out, err)
}

/// `holder replay` as the binary runs it: the closed loop with `--resim` (exit 0 when the rerun
/// completed, an error otherwise), else the open-loop replay and its exit code.
pub fn run_cli(args: &ReplayArgs) -> Result<ExitCode> {
    if args.resim {
        crate::resim::run_cli(
            &args.resim_options(),
            args.replay.json,
            &mut std::io::stdout(),
        )?;
        return Ok(ExitCode::SUCCESS);
    }
    let code = replay_command(args, &mut std::io::stdout(), &mut std::io::stderr());
    Ok(ExitCode::from(code))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Args as _;

    #[test]
    fn help_lists_the_plot_after_the_csv_and_the_closed_loop_last() {
        let mut cmd = ReplayArgs::augment_args(clap::Command::new("replay"));
        let help = cmd.render_help().to_string();
        let at = |flag: &str| help.find(flag).unwrap_or_else(|| panic!("{flag}: {help}"));
        let order = [
            "--config",
            "--urdf",
            "--set",
            "--json",
            "--csv",
            "--plot",
            "--no-progress",
            "--resim",
            "--out",
            "--scenario",
            "--plant",
        ];
        for w in order.windows(2) {
            assert!(at(w[0]) < at(w[1]), "{} before {}:\n{help}", w[0], w[1]);
        }
    }
}
