//! The `holderd --config FILE` command line (the binary and `holder daemon` both run
//! [`main_from`]).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use crate::config::Loaded;
use clap::Parser;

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

/// Run the daemon with command-line arguments `args` (the first is the program name).
pub fn main_from<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let args = Args::parse_from(args);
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
        return match crate::daemon::check(&loaded) {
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
    match crate::daemon::run(&loaded, shutdown) {
        Ok(s) => {
            eprintln!("{}", crate::daemon::render_summary(&s));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("holderd: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
