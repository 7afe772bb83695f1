//! `holder up`: the whole system with the simulated robot, sensor and patient, as three
//! separate processes (holder-sim, the sensor driver holder-ft, and holderd), supervised.
//!
//! The supervisor gives the three their own iceoryx2 instance (a fresh root folder and prefix)
//! and a free loopback UDP port for the sensor, writes the daemon's effective configuration next
//! to them, starts the daemon and the driver, waits until the daemon's node is alive, then starts
//! the simulator. The scenario's operator script (tare, register, enable) and the surgeon's hand
//! run inside the simulator, so a lockstep run repeats exactly. When the scenario ends the
//! supervisor stops the daemon and the driver with SIGTERM (the daemon commands a hold and closes
//! its log) and prints the daemon's summary. Ctrl-C stops all three cleanly. A peer's death is a
//! fault, not a stop (see `supervise`): a dead sensor driver faults holderd, which holds, and is
//! started again while the run goes on; the run ends early only when holderd itself dies.

use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use holder_msgs::{Ipc, IpcConfig, PeerState};
use holderd::config::Loaded;

/// Options of `holder up`.
#[derive(Clone, Debug)]
pub struct UpOptions {
    /// Scenario name (config/scenarios) or file.
    pub scenario: String,
    /// "command" or "servo".
    pub level: String,
    /// "realtime" or "lockstep".
    pub mode: String,
    /// The MCAP log file to write.
    pub log: PathBuf,
    /// A daemon configuration to start from.
    pub config: Option<PathBuf>,
    /// The simulator's plant: nominal, realistic, industrial or a file.
    pub plant: String,
    /// Noise seed of the simulator.
    pub seed: u64,
    /// Simulated seconds (default: the scenario's).
    pub duration: Option<f64>,
    /// The robot's cycle rate, Hz (the simulator's physics and the daemon's nominal rate).
    pub rate: f64,
    /// Further daemon settings, `table.key=value`.
    pub set: Vec<String>,
    /// Extra simulator arguments (fault injection).
    pub sim_args: Vec<String>,
    /// The workspace folder holding models/ and config/.
    pub root: PathBuf,
    /// Print the children's output.
    pub verbose: bool,
    /// The iceoryx2 root to use (default: a fresh folder for this run), so `holder ctl
    /// --iceoryx-root` can reach the daemon.
    pub iceoryx_root: Option<PathBuf>,
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct UpReport {
    /// The daemon's summary lines.
    pub summary: String,
    /// The log files written.
    pub log: PathBuf,
    /// Whether every child ended cleanly.
    pub clean: bool,
    /// The scenario's operator asks for co-working and the procedure never reached it (a
    /// refused tare or enable, a fault before it): the run did not do what it was for.
    pub never_started: bool,
}

/// Whether a scenario's operator script, as the simulator plays it with `sim_args`, enables
/// co-working.
fn wants_coworking(scenario_toml: &str, sim_args: &[String]) -> bool {
    if sim_args.iter().any(|a| a == "--no-operator") {
        return false;
    }
    // Only the operator's script matters here; without one the simulator plays its default
    // (tare, register, enable).
    let Ok(doc) = scenario_toml.parse::<toml::Table>() else {
        return false;
    };
    match doc.get("operator").and_then(|o| o.as_array()) {
        None => true,
        Some(steps) => steps
            .iter()
            .any(|s| s.get("action").and_then(|a| a.as_str()) == Some("enable")),
    }
}

/// Locate the workspace folder (models/ and config/): the working directory or the folder of
/// this crate's source, whichever has them.
pub fn find_root() -> PathBuf {
    let cwd = std::env::current_dir().unwrap_or_default();
    if cwd.join("models").is_dir() && cwd.join("config").is_dir() {
        return cwd;
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The text of a scenario or plant given as a file, or by name in `root/config/FOLDER/`
/// (`NAME.toml`), as the simulator finds it.
pub fn config_text(root: &Path, name: &str, folder: &str) -> Result<String> {
    let direct = PathBuf::from(name);
    let path = if direct.is_file() {
        direct
    } else {
        root.join("config")
            .join(folder)
            .join(format!("{name}.toml"))
    };
    std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))
}

/// The daemon's robot watchdog in a lockstep run, before the user's `--set`s (which may change
/// it). It is a wall-clock bound that guards a real robot's cycle, which a lockstep simulator
/// does not keep: on a shared machine the simulator can be descheduled for longer than the
/// 50 ms default between two ticks, which faulted the run with "robot stopped sending joint
/// states" although no tick was lost and the run no longer repeated. A simulator that dies is
/// still found by the peers' liveness check.
pub const LOCKSTEP_ROBOT_WATCHDOG: &str = "procedure.joint_state_timeout_ms=2000.0";

/// A free loopback UDP port for the simulator's load cell, held by the returned socket. Keep it
/// until just before the simulator binds the port: the sensor driver, started first, binds an
/// ephemeral port of its own, which could otherwise be this one.
pub fn reserve_udp_port() -> Result<(std::net::UdpSocket, u16)> {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").context("no free loopback UDP port")?;
    let port = s.local_addr()?.port();
    Ok((s, port))
}

struct Proc {
    name: &'static str,
    child: Child,
}

fn spawn(
    name: &'static str,
    args: Vec<OsString>,
    verbose: bool,
    collect: Option<Arc<Mutex<String>>>,
) -> Result<Proc> {
    let exe = std::env::current_exe().context("cannot find the holder executable")?;
    let mut child = Command::new(exe)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {name}"))?;
    for stream in [
        child
            .stdout
            .take()
            .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
        child
            .stderr
            .take()
            .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>),
    ]
    .into_iter()
    .flatten()
    {
        let collect = collect.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(Result::ok) {
                if let Some(c) = &collect {
                    let mut c = c.lock().unwrap_or_else(|p| p.into_inner());
                    c.push_str(&line);
                    c.push('\n');
                }
                if verbose || line.contains("error") || line.contains("->") {
                    eprintln!("[{name}] {line}");
                }
            }
        });
    }
    Ok(Proc { name, child })
}

/// Asks a child that still runs to stop (SIGTERM).
pub(crate) fn terminate(child: &mut Child) {
    if let Ok(None) = child.try_wait() {
        // SAFETY: kill sends a signal to a child process we own; no memory is involved.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    }
}

fn wait_for(p: &mut Proc, timeout: Duration) -> Option<std::process::ExitStatus> {
    let until = Instant::now() + timeout;
    loop {
        if let Ok(Some(s)) = p.child.try_wait() {
            return Some(s);
        }
        if Instant::now() > until {
            let _ = p.child.kill();
            return p.child.wait().ok();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn os(args: &[&str]) -> Vec<OsString> {
    args.iter().map(OsString::from).collect()
}

/// Where a run's log goes: the folder and the file name's stem (holderd's `log.dir` and
/// `log.name`).
struct LogPlace {
    dir: PathBuf,
    name: String,
}

impl LogPlace {
    /// The folder and stem of `log` (the working directory for a bare name; "holder" without a
    /// stem), the folder created.
    fn of(log: &Path) -> Result<LogPlace> {
        let dir = log
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        let name = log
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("holder")
            .to_string();
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create the log folder {}", dir.display()))?;
        Ok(LogPlace { dir, name })
    }

    /// The file holderd writes.
    fn file(&self) -> PathBuf {
        self.dir.join(format!("{}.mcap", self.name))
    }
}

/// The service-name prefix of every run's instance.
const PREFIX: &str = "holder";

/// Creates the run's private folder (removed when the returned guard drops) and its iceoryx2
/// root (`--iceoryx-root` or a folder inside it).
fn run_folders(opts: &UpOptions) -> Result<(RemoveOnDrop, PathBuf)> {
    let run_dir = std::env::temp_dir().join(format!(
        "holder-up-{}-{}",
        std::process::id(),
        Instant::now().elapsed().as_nanos()
    ));
    // Private to this user: the daemon refuses an iceoryx2 root that other users can reach.
    std::os::unix::fs::DirBuilderExt::mode(std::fs::DirBuilder::new().recursive(true), 0o700)
        .create(&run_dir)
        .with_context(|| format!("cannot create {}", run_dir.display()))?;
    let cleanup = RemoveOnDrop(run_dir.clone());
    let iox_root = opts
        .iceoryx_root
        .clone()
        .unwrap_or_else(|| run_dir.join("iceoryx2"));
    if !iox_root.exists() {
        std::os::unix::fs::DirBuilderExt::mode(std::fs::DirBuilder::new().recursive(true), 0o750)
            .create(&iox_root)
            .with_context(|| format!("cannot create {}", iox_root.display()))?;
    }
    Ok((cleanup, iox_root))
}

/// The daemon's configuration for the run: the user's file (or the defaults with the shipped
/// robot) with this run's wiring (its instance, log, level and rate, the simulation's
/// settings), the session notes and the user's `--set`s.
fn daemon_config(opts: &UpOptions, iox_root: &Path, log: &LogPlace) -> Result<Loaded> {
    let urdf = opts.root.join("models/ra605_710.urdf");
    let base = match &opts.config {
        Some(p) => Loaded::from_file(p)?,
        None => Loaded::from_str(
            &format!("[robot]\nurdf = {:?}\n", urdf.display().to_string()),
            &opts.root.join("holderd.toml"),
        )?,
    };
    let quote = |p: &Path| format!("{:?}", p.display().to_string());
    let mut sets = vec![
        format!("ipc.prefix={PREFIX:?}"),
        format!("ipc.root={}", quote(iox_root)),
        format!("controller.level={:?}", opts.level),
        format!("log.dir={}", quote(&std::path::absolute(&log.dir)?)),
        format!("log.name={:?}", log.name),
        format!("robot.rate_hz={}", opts.rate),
        // The robot and the sensor are holder-sim's.
        "procedure.simulation=true".into(),
    ];
    if opts.mode == "lockstep" {
        sets.push("procedure.pairing=\"lockstep\"".into());
        sets.push(LOCKSTEP_ROBOT_WATCHDOG.into());
    }
    sets.extend(session_notes(opts)?);
    sets.extend(opts.set.iter().cloned());
    Ok(base.with_overrides(&sets)?)
}

/// The log's session notes as daemon settings: the simulator's scenario, plant and seed, so
/// `holder replay --resim` can rerun the session.
fn session_notes(opts: &UpOptions) -> Result<Vec<String>> {
    let session = [
        ("sim_scenario", opts.scenario.clone()),
        (
            "sim_scenario_toml",
            config_text(&opts.root, &opts.scenario, "scenarios")?,
        ),
        ("sim_plant", opts.plant.clone()),
        (
            "sim_plant_toml",
            config_text(&opts.root, &opts.plant, "plants")?,
        ),
        ("sim_seed", opts.seed.to_string()),
        ("sim_mode", opts.mode.clone()),
        ("sim_args", opts.sim_args.join(" ")),
        (
            "sim_duration_s",
            opts.duration.map(|d| d.to_string()).unwrap_or_default(),
        ),
    ];
    Ok(session
        .into_iter()
        .map(|(key, value)| format!("log.session.{key}={}", toml::Value::String(value)))
        .collect())
}

/// The sensor driver's arguments: the simulator's load cell on loopback `port`, the run's
/// instance.
fn driver_args(port: u16, iox: &str) -> Vec<OsString> {
    os(&[
        "ft",
        "--sensor",
        &format!("127.0.0.1:{port}"),
        "--prefix",
        PREFIX,
        "--iceoryx-root",
        iox,
    ])
}

/// The simulator's arguments: the scenario, mode, plant, seed and rate, the run's instance,
/// the load cell's `port` and the daemon's robot model `urdf`, then the user's.
fn sim_args(opts: &UpOptions, iox: &str, port: u16, urdf: &Path) -> Vec<OsString> {
    let mut args = os(&[
        "sim",
        "--scenario",
        &opts.scenario,
        "--mode",
        &opts.mode,
        "--plant",
        &opts.plant,
        "--prefix",
        PREFIX,
        "--iceoryx-root",
        iox,
        "--rdt-port",
        &port.to_string(),
        "--seed",
        &opts.seed.to_string(),
        "--rate",
        &opts.rate.to_string(),
        "--urdf",
        &urdf.to_string_lossy(),
        "--config-dir",
        &opts.root.join("config").to_string_lossy(),
    ]);
    if let Some(d) = opts.duration {
        args.extend(os(&["--duration", &d.to_string()]));
    }
    args.extend(opts.sim_args.iter().map(OsString::from));
    args
}

/// Waits up to 20 s for the daemon's node on `ipc`, then 300 ms more for its subscribers; a
/// daemon that exits first, or never comes up, is an error (and the children are told to stop).
fn wait_for_daemon(
    ipc: &Ipc,
    daemon: &mut Proc,
    driver: &mut Proc,
    output: &Mutex<String>,
) -> Result<()> {
    let until = Instant::now() + Duration::from_secs(20);
    while !matches!(ipc.peer_state("holderd"), Ok(PeerState::Alive)) {
        if let Ok(Some(s)) = daemon.child.try_wait() {
            std::thread::sleep(Duration::from_millis(100));
            bail!(
                "holderd exited at start ({s}):\n{}",
                output.lock().map(|s| s.clone()).unwrap_or_default()
            );
        }
        if Instant::now() > until {
            terminate(&mut daemon.child);
            terminate(&mut driver.child);
            bail!("holderd did not come up within 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // Give the daemon time to create its subscribers after its node appears.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

/// Stops the simulator, the driver and the daemon (SIGTERM, then a kill after 10 s); whether
/// each ended cleanly. A child's failure is reported unless `died` already ended the run.
fn stop_all(procs: [&mut Proc; 3], died: Option<&str>) -> bool {
    let mut clean = true;
    for p in procs {
        terminate(&mut p.child);
        match wait_for(p, Duration::from_secs(10)) {
            Some(s) if s.success() => {}
            Some(s) => {
                if died.is_none() {
                    eprintln!("holder up: {} ended with {s}", p.name);
                }
                clean = false;
            }
            None => clean = false,
        }
    }
    clean
}

/// The daemon's summary from its `output` (from its `summary:` line, without its `log:` line),
/// with the driver's restarts.
fn summary_lines(output: &str, driver_restarts: u32) -> String {
    let mut lines: String = output
        .lines()
        .skip_while(|l| !l.starts_with("summary:"))
        .filter(|l| !l.trim_start().starts_with("log:"))
        .map(|l| format!("{l}\n"))
        .collect();
    if driver_restarts > 0 {
        lines.push_str(&format!(
            "  sensor driver: died and restarted {driver_restarts} time(s)\n"
        ));
    }
    lines
}

/// Run the whole system once. `stop` (Ctrl-C) ends it early.
pub fn up(opts: &UpOptions, stop: Arc<AtomicBool>) -> Result<UpReport> {
    if !matches!(opts.level.as_str(), "command" | "servo") {
        bail!("--level must be command or servo, not {}", opts.level);
    }
    if !matches!(opts.mode.as_str(), "realtime" | "lockstep") {
        bail!("--mode must be realtime or lockstep, not {}", opts.mode);
    }
    let (run_dir, iox_root) = run_folders(opts)?;
    let (reserved, port) = reserve_udp_port()?;
    let log = LogPlace::of(&opts.log)?;
    let loaded = daemon_config(opts, &iox_root, &log)?;
    // The simulator runs the daemon's own robot model.
    let urdf = loaded.urdf_path();
    let config_path = run_dir.0.join("holderd.toml");
    std::fs::write(&config_path, loaded.effective_toml())?;
    holderd::daemon::check(&loaded).context("the daemon's configuration")?;

    let output = Arc::new(Mutex::new(String::new()));
    let mut daemon = spawn(
        "holderd",
        vec!["daemon".into(), "--config".into(), config_path.into()],
        opts.verbose,
        Some(output.clone()),
    )?;
    let iox = iox_root.to_string_lossy().to_string();
    // The sensor driver, started here and again by the supervision if it dies.
    let spawn_driver = || spawn("holder-ft", driver_args(port, &iox), opts.verbose, None);
    let mut driver = spawn_driver()?;
    // Wait for the daemon's node before the robot starts driving the loop.
    let ipc = Ipc::open(IpcConfig::isolated(&iox_root, PREFIX, "holder-up"))?;
    wait_for_daemon(&ipc, &mut daemon, &mut driver, &output)?;
    drop(reserved);
    let mut sim = spawn(
        "holder-sim",
        sim_args(opts, &iox, port, &urdf),
        opts.verbose,
        None,
    )?;

    let seen = supervise([&mut sim, &mut daemon, &mut driver], spawn_driver, &stop);
    if let Some(d) = &seen.died {
        eprintln!("holder up: {d}; stopping the others");
    }
    let stopped = stop_all([&mut sim, &mut driver, &mut daemon], seen.died.as_deref());
    let clean = seen.died.is_none() && seen.driver_restarts == 0 && stopped;
    // Every process of a run's own instance has ended: its objects in /dev/shm (iceoryx2's node
    // counter, the segments of a process that was killed) would outlive the run folder.
    drop(ipc);
    if opts.iceoryx_root.is_none() {
        let _ = holder_msgs::remove_instance_objects(&iox_root);
    }
    // Let the output threads finish.
    std::thread::sleep(Duration::from_millis(100));
    let text = output.lock().map(|s| s.clone()).unwrap_or_default();
    let summary = summary_lines(&text, seen.driver_restarts);
    let scenario_toml = config_text(&opts.root, &opts.scenario, "scenarios")?;
    let never_started = wants_coworking(&scenario_toml, &opts.sim_args)
        && summary.contains("procedure: never reached co-working");
    Ok(UpReport {
        summary,
        log: log.file(),
        clean,
        never_started,
    })
}

/// How many times `holder up` restarts a sensor driver that died before it ends the run.
pub const DRIVER_RESTARTS: u32 = 3;

/// How long the simulator's death is left to holderd before the run ends: its robot watchdog
/// (50 ms) or its peer watch (a listing every 250 ms) faults it, and the log records it.
const ROBOT_DEATH_GRACE: Duration = Duration::from_millis(600);

/// What the supervision of a run saw.
struct Supervised {
    /// The child whose death ended the run, with its status.
    died: Option<String>,
    /// How many times the sensor driver died and was started again.
    driver_restarts: u32,
}

/// Watches the simulator, the daemon and the sensor driver until the scenario ends, Ctrl-C, or
/// a death that ends the run. As a real cell's supervisor would, it treats a peer's death as
/// holderd does, as a fault rather than a stop: a dead sensor driver faults holderd (which
/// holds) and is started again, up to [`DRIVER_RESTARTS`] times, while the run goes on to the
/// scenario's end; a dead simulator (the robot) is left to holderd to fault on before the run
/// ends; only holderd's own death, or one restart too many, ends it at once.
fn supervise(
    [sim, daemon, driver]: [&mut Proc; 3],
    mut restart_driver: impl FnMut() -> Result<Proc>,
    stop: &AtomicBool,
) -> Supervised {
    let mut seen = Supervised {
        died: None,
        driver_restarts: 0,
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            terminate(&mut sim.child);
            break;
        }
        if let Ok(Some(s)) = sim.child.try_wait() {
            if !s.success() {
                eprintln!("holder up: holder-sim (the robot) exited with {s}");
                std::thread::sleep(ROBOT_DEATH_GRACE);
                seen.died = Some(format!("holder-sim exited with {s}"));
            }
            break;
        }
        if let Ok(Some(s)) = daemon.child.try_wait()
            && !s.success()
        {
            // The daemon ends by itself at the scenario's end (the operator's shutdown).
            seen.died = Some(format!("holderd exited with {s}"));
            terminate(&mut sim.child);
            break;
        }
        if let Ok(Some(s)) = driver.child.try_wait() {
            if seen.driver_restarts == DRIVER_RESTARTS {
                seen.died = Some(format!(
                    "holder-ft exited with {s} after {DRIVER_RESTARTS} restarts"
                ));
                terminate(&mut sim.child);
                break;
            }
            seen.driver_restarts += 1;
            eprintln!(
                "holder up: holder-ft exited with {s}; holderd faults and holds; starting it again ({} of {DRIVER_RESTARTS})",
                seen.driver_restarts
            );
            match restart_driver() {
                Ok(p) => *driver = p,
                Err(e) => {
                    seen.died = Some(format!("holder-ft exited with {s} and cannot start: {e:#}"));
                    terminate(&mut sim.child);
                    break;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    seen
}

struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `holder up` as the binary runs it: prints the summary, exit 0 when every child ended cleanly.
pub fn run_cli(opts: &UpOptions) -> Result<ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    eprintln!(
        "holder up: scenario {}, {} level, {} mode; log {}",
        opts.scenario,
        opts.level,
        opts.mode,
        opts.log.display()
    );
    let report = up(opts, stop)?;
    print!("{}", report.summary);
    println!("  log: {}", report.log.display());
    if report.never_started {
        eprintln!(
            "holder up: the scenario's procedure never reached co-working (see the refused requests above)"
        );
    }
    Ok(if report.clean && !report.never_started {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
