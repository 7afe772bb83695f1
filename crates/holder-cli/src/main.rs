//! The `holder` command: CLI definition and glue; the work is in the library crates.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};
use holder_cli::model::{ModelQuery, model_report, render_text};
use holder_model::LoadOptions;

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
    Model {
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
    },
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Model {
            urdf,
            tool,
            base,
            q,
            qd,
            qdd,
            json,
        } => {
            let opts = LoadOptions {
                base_link: base,
                tool_frame: tool,
                ..LoadOptions::default()
            };
            let report = model_report(&urdf, &opts, &ModelQuery { q, qd, qdd })?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", render_text(&report));
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("holder: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
