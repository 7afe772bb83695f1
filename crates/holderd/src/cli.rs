//! `holderd --config FILE`: the holder service.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use holderd::config::Loaded;

/// The holder service: keeps the endoscope pivoting about the trocar and compliant to touch.
#[derive(Parser)]
#[command(name = "holderd", version)]
struct Args {
    /// TOML configuration (every field has a default; see docs/config.md).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Check the configuration and the robot model, print the effective configuration, exit.
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let loaded = match &args.config {
        Some(p) => Loaded::from_file(p),
        None => Ok(Loaded::defaults()),
    };
    let loaded = match loaded {
        Ok(l) => l,
        Err(e) => {
            eprintln!("holderd: error: {e}");
            return ExitCode::from(2);
        }
    };
    if args.check {
        return match holderd::daemon::check(&loaded) {
            Ok(()) => {
                print!("{}", loaded.effective_toml());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("holderd: error: {e:#}");
                ExitCode::from(2)
            }
        };
    }
    let shutdown = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&shutdown)) {
            eprintln!("holderd: error: cannot handle signal {sig}: {e}");
            return ExitCode::FAILURE;
        }
    }
    match holderd::daemon::run(&loaded, shutdown) {
        Ok(s) => {
            eprintln!("{}", holderd::daemon::render_summary(&s));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("holderd: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
