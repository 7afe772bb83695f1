//! The open-loop replay's and `holder play`'s command lines on their own, for trying them before
//! the `holder` binary embeds them (its `replay` adds `--plot` and `--resim`):
//!
//! ```text
//! cargo run -p holder-replay --example replay -- replay logs/holder.mcap --csv out
//! cargo run -p holder-replay --example replay -- play logs/holder.mcap --rate 2
//! ```

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use holder_replay::cli::{PlayArgs, ReplayArgs, run_cli, run_play_cli};

#[derive(Parser)]
#[command(about = "Replay or play a holder MCAP log")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Replay the log through the controller and compare every output bit for bit.
    Replay(ReplayArgs),
    /// Publish the logged joint states and wrench samples onto the IPC services.
    Play(PlayArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Replay(args) => run_cli(args),
        Command::Play(args) => run_play_cli(args),
    };
    result.unwrap_or_else(|e| {
        eprintln!("error: {e:#}");
        ExitCode::from(2)
    })
}
