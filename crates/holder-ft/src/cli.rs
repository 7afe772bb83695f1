//! The `holder-ft` command line (the binary and `holder ft` both run [`main_from`]): the
//! sensor-driver process. Streams an ATI Net F/T over RDT and publishes wrench
//! samples on the iceoryx2 wrench service until SIGINT or SIGTERM.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use crate::driver::{MINI45_FORCE_RANGE_N, MINI45_TORQUE_RANGE_NM, saturation_from_ranges};
use crate::{Calibration, DriverConfig, FtDriver};
use clap::Parser;
use holder_msgs::{IpcConfig, ServiceNames};

/// ATI Net F/T RDT client publishing wrench samples (sensor frame, N and N m) over iceoryx2.
#[derive(Debug, Parser)]
#[command(name = "holder-ft", version)]
struct Cli {
    /// The sensor's address and RDT port.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:49152")]
    sensor: SocketAddr,
    /// The local address to bind (port 0 picks a free port).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:0")]
    bind: SocketAddr,
    /// Counts per N, from the sensor's configuration.
    #[arg(long, value_name = "COUNTS", default_value_t = 1.0e6)]
    counts_per_force: f64,
    /// Counts per N m, from the sensor's configuration.
    #[arg(long, value_name = "COUNTS", default_value_t = 1.0e6)]
    counts_per_torque: f64,
    /// Force ranges Fx,Fy,Fz in N; readings at or beyond them are flagged saturated.
    #[arg(long, value_name = "N,N,N", value_delimiter = ',', num_args = 3,
          default_values_t = MINI45_FORCE_RANGE_N)]
    force_range: Vec<f64>,
    /// Torque ranges Tx,Ty,Tz in N m; readings at or beyond them are flagged saturated.
    #[arg(long, value_name = "NM,NM,NM", value_delimiter = ',', num_args = 3,
          default_values_t = MINI45_TORQUE_RANGE_NM)]
    torque_range: Vec<f64>,
    /// The IPC service-name prefix of the holder system.
    #[arg(long, default_value = "holder")]
    prefix: String,
    /// An isolated iceoryx2 root directory (tests); default: the system-wide instance.
    #[arg(long, value_name = "DIR")]
    iceoryx_root: Option<PathBuf>,
    /// No record for this long means the sensor is silent, ms.
    #[arg(long, value_name = "MS", default_value_t = 50,
          value_parser = clap::value_parser!(u64).range(1..))]
    silence_ms: u64,
}

/// Run the sensor driver with command-line arguments `args` (the first is the program name).
pub fn main_from<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("error: bad arguments");
            eprintln!("holder-ft: {first}");
            return ExitCode::from(2);
        }
    };
    let config = match config_from(&cli) {
        Ok(c) => c,
        Err(msg) => {
            eprintln!("holder-ft: error: {msg}");
            return ExitCode::from(2);
        }
    };
    match run(config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("holder-ft: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn config_from(cli: &Cli) -> Result<DriverConfig, String> {
    let calibration = Calibration::new(cli.counts_per_force, cli.counts_per_torque)
        .map_err(|e| format!("--counts-per-force/--counts-per-torque: {e}"))?;
    let ranges_ok = |r: &[f64]| r.iter().all(|v| v.is_finite() && *v > 0.0);
    if !ranges_ok(&cli.force_range) || !ranges_ok(&cli.torque_range) {
        return Err("--force-range and --torque-range must be finite numbers > 0".into());
    }
    ServiceNames::new(&cli.prefix).map_err(|e| format!("--prefix: {e}"))?;
    let mut ipc = IpcConfig::new(&cli.prefix, "holder-ft");
    ipc.root.clone_from(&cli.iceoryx_root);
    let mut config = DriverConfig::new(cli.sensor, calibration, ipc);
    config.bind_addr = cli.bind;
    config.silence_timeout = Duration::from_millis(cli.silence_ms);
    config.restart_interval = Duration::from_millis(cli.silence_ms.max(20) * 2);
    let f = [cli.force_range[0], cli.force_range[1], cli.force_range[2]];
    let t = [
        cli.torque_range[0],
        cli.torque_range[1],
        cli.torque_range[2],
    ];
    config.saturation_counts = saturation_from_ranges(&calibration, f, t);
    Ok(config)
}

fn run(config: DriverConfig) -> anyhow::Result<()> {
    holder_msgs::quiet_ipc_logging();
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))?;
    }
    let sensor = config.sensor_addr;
    let mut driver = FtDriver::new(config)?;
    println!(
        "holder-ft: listening on udp {} for sensor {sensor}; publishing on {}",
        driver.local_addr()?,
        driver.service()
    );
    let stats = driver.run(&stop)?;
    println!(
        "holder-ft: stopped; published {} samples, lost {}, duplicates {}, reordered {}, \
         foreign {}, malformed {}, silences {}",
        stats.published,
        stats.lost,
        stats.duplicates,
        stats.reordered,
        stats.foreign,
        stats.malformed,
        stats.silences
    );
    Ok(())
}
