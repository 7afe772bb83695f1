//! What the fault-injection tests share: running the whole system (through `holder up`, or
//! process by process where a test kills one), reading the daemon's MCAP log, and watching the
//! robot's own services from the test.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use holder_log::{LogReader, Record};
use holder_msgs::{Ipc, IpcConfig, JointCommand, JointState, PeerState, SimTruth};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// The scenarios' trocar (the simulated port), world frame, m.
pub const TROCAR: [f64; 3] = [0.0, 0.45, 0.25];
/// The robot's cycle in the lockstep runs, s.
pub const DT: f64 = 1e-3;

/// When the injected faults start, s of simulated time (mid-push).
pub const FAULT_AT: f64 = 2.0;

/// Create a folder closed to other users (holderd refuses an iceoryx2 root they can reach).
pub fn private_dir(path: &Path) -> PathBuf {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o750)
        .create(path)
        .unwrap();
    path.to_path_buf()
}

/// The workspace folder.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One system at a time: each run is three processes, and the real-time runs need the CPU.
pub fn serial() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// What `holder up` printed.
pub struct UpOutput {
    pub ok: bool,
    pub stdout: String,
    pub stderr: String,
}

/// `holder up` in lockstep on push-x (or `scenario`) with extra `up` and simulator arguments.
pub fn up(log: &Path, scenario: &str, up_args: &[&str], sim_args: &[&str]) -> UpOutput {
    let out = Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        .args(["up", "--mode", "lockstep", "--scenario", scenario, "--log"])
        .arg(log)
        // `holder up --mode lockstep` widens the robot watchdog to 2 s, as a busy machine can
        // stall a lockstep run longer than the real-time 50 ms; 1 s keeps it wide for that and
        // below the 2 s the tests that pause the robot pause it.
        .args(["--set", "procedure.joint_state_timeout_ms=1000"])
        .args(up_args)
        .arg("--")
        .args(sim_args)
        .output()
        .expect("holder up runs");
    UpOutput {
        ok: out.status.success(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// One cycle as the log has it.
#[derive(Clone, Copy, Debug)]
pub struct Cycle {
    pub tick: u64,
    pub time: f64,
    pub mode: u8,
    pub fault: u32,
    pub force: [f64; 3],
    pub raised: u32,
    /// The wrench sample's sequence.
    pub wseq: u64,
}

/// The simulator's ground truth at one tick: tool origin (m) and orientation.
#[derive(Clone, Copy, Debug)]
pub struct Truth {
    pub time: f64,
    pub position: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

impl Truth {
    /// The true RCM error: the port's distance from the shaft axis, m.
    pub fn rcm_error(&self) -> f64 {
        let z = self.rotation * Vector3::z();
        let d = Vector3::from(TROCAR) - self.position;
        (d - z * z.dot(&d)).norm()
    }
}

/// What a log says.
pub struct Log {
    pub cycles: Vec<Cycle>,
    pub truth: Vec<Truth>,
    pub complete: bool,
    pub last_time: f64,
}

pub fn quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// Read a daemon log (recovering a damaged one).
pub fn read(path: &Path) -> Log {
    let reader = LogReader::open(path).expect("log opens");
    let complete = reader.recovery().complete;
    let mut log = Log {
        cycles: vec![],
        truth: vec![],
        complete,
        last_time: 0.0,
    };
    let mut inputs = std::collections::HashMap::new();
    for item in reader.records() {
        let Ok((_, record)) = item else { continue };
        match record {
            Record::ControllerInput(r) => {
                inputs.insert(r.tick, (r.force, r.raised_fault, r.wrench_sequence));
            }
            Record::ControllerState(s) => {
                let t = s.time_ns as f64 * 1e-9;
                log.last_time = log.last_time.max(t);
                let (force, raised, wseq) =
                    inputs.get(&s.tick).copied().unwrap_or(([0.0; 3], 0, 0));
                log.cycles.push(Cycle {
                    tick: s.tick,
                    time: t,
                    mode: s.mode,
                    fault: s.fault_code,
                    force,
                    raised,
                    wseq,
                });
            }
            Record::SimTruth(t) => log.truth.push(Truth {
                time: t.time_ns as f64 * 1e-9,
                position: Vector3::from(t.tool_position),
                rotation: quat(t.tool_orientation),
            }),
            _ => {}
        }
    }
    log
}

impl Log {
    /// The first cycle in the fault state.
    pub fn fault(&self) -> Option<Cycle> {
        self.cycles.iter().copied().find(|c| c.mode == 5)
    }

    /// The first cycle at or after `tick`.
    pub fn cycle_at(&self, tick: u64) -> Option<Cycle> {
        self.cycles.iter().copied().find(|c| c.tick >= tick)
    }

    /// The largest true RCM error over the run while the scope is in the port, m.
    pub fn max_rcm_error(&self) -> f64 {
        self.truth.iter().map(Truth::rcm_error).fold(0.0, f64::max)
    }

    /// The largest distance of the tool origin and of the scope tip from where they were at
    /// `time`, over everything after it, m.
    pub fn moved_after(&self, time: f64, tip_offset: f64) -> (f64, f64) {
        moved_after(&self.truth, time, tip_offset)
    }

    /// Whether the controller was co-working at some point.
    pub fn co_worked(&self) -> bool {
        self.cycles.iter().any(|c| c.mode == 4)
    }
}

/// The tool origin's and the tip's largest displacement after `time`, m.
pub fn moved_after(truth: &[Truth], time: f64, tip_offset: f64) -> (f64, f64) {
    let after: Vec<_> = truth.iter().filter(|t| t.time >= time).collect();
    let Some(first) = after.first() else {
        return (f64::NAN, f64::NAN);
    };
    let tip = |t: &Truth| t.position + (t.rotation * Vector3::z()) * tip_offset;
    let (p0, tip0) = (first.position, tip(first));
    after.iter().fold((0.0, 0.0), |(a, b), t| {
        (
            f64::max(a, (t.position - p0).norm()),
            f64::max(b, (tip(t) - tip0).norm()),
        )
    })
}

/// The scope tip's distance from the tool origin, m.
pub fn tip_offset() -> f64 {
    holder_model::load_file::<6>(
        &root().join("models/ra605_710.urdf"),
        &holder_model::LoadOptions::default(),
    )
    .expect("the model loads")
    .tool
    .tip_offset
}

/// One line of the measured figures, printed so `cargo test -- --nocapture` shows the table's
/// numbers.
pub fn report(fault: &str, detection: &str, moved: (f64, f64), rcm: f64) {
    println!(
        "FAULT | {fault} | {detection} | tool {:.3} mm, tip {:.3} mm | RCM max {:.3} mm",
        moved.0 * 1e3,
        moved.1 * 1e3,
        rcm * 1e3
    );
}

/// The three processes started one by one, so a test can kill and restart any of them.
pub struct System {
    pub dir: PathBuf,
    pub iox: PathBuf,
    pub port: u16,
    /// Holds `port` until the simulator starts, so that the driver's own socket cannot take it.
    reserved: Option<std::net::UdpSocket>,
    pub log: PathBuf,
    pub daemon: Child,
    pub daemon_out: Arc<Mutex<String>>,
    pub ft: Child,
    pub sim: Option<Child>,
}

fn collect(child: &mut Child) -> Arc<Mutex<String>> {
    let text = Arc::new(Mutex::new(String::new()));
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
        let text = text.clone();
        std::thread::spawn(move || {
            use std::io::BufRead;
            for line in std::io::BufReader::new(stream)
                .lines()
                .map_while(Result::ok)
            {
                let mut t = text.lock().unwrap_or_else(|p| p.into_inner());
                t.push_str(&line);
                t.push('\n');
            }
        });
    }
    text
}

impl System {
    /// Start the daemon and the driver (the simulator comes with [`System::start_sim`]).
    pub fn start(dir: &Path, sets: &[&str]) -> System {
        let iox = private_dir(&dir.join("iox"));
        let (reserved, port) = holder_lab::up::reserve_udp_port().unwrap();
        let urdf = root().join("models/ra605_710.urdf");
        let base = holderd::config::Loaded::from_str(
            &format!("[robot]\nurdf = {:?}\n", urdf.display().to_string()),
            &dir.join("holderd.toml"),
        )
        .unwrap();
        let q = |p: &Path| format!("{:?}", p.display().to_string());
        let mut all = vec![
            "ipc.prefix=\"holder\"".to_string(),
            format!("ipc.root={}", q(&iox)),
            format!("log.dir={}", q(dir)),
            "log.name=\"run\"".to_string(),
            "procedure.simulation=true".to_string(),
        ];
        all.extend(sets.iter().map(|s| s.to_string()));
        let loaded = base.with_overrides(&all).unwrap();
        let config = dir.join("holderd.toml");
        std::fs::write(&config, loaded.effective_toml()).unwrap();
        let mut daemon = Command::new(env!("CARGO_BIN_EXE_holder"))
            .args(["daemon", "--config"])
            .arg(&config)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let daemon_out = collect(&mut daemon);
        let ft = Self::spawn_ft(&iox, port);
        let ipc = Ipc::open(IpcConfig::isolated(&iox, "holder", "fault-test-wait")).unwrap();
        let until = Instant::now() + Duration::from_secs(20);
        while !matches!(ipc.peer_state("holderd"), Ok(PeerState::Alive)) {
            assert!(
                Instant::now() < until,
                "holderd did not come up: {}",
                daemon_out.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(300));
        System {
            dir: dir.to_path_buf(),
            iox,
            port,
            reserved: Some(reserved),
            log: dir.join("run.mcap"),
            daemon,
            daemon_out,
            ft,
            sim: None,
        }
    }

    fn spawn_ft(iox: &Path, port: u16) -> Child {
        Command::new(env!("CARGO_BIN_EXE_holder"))
            .args(["ft", "--sensor", &format!("127.0.0.1:{port}")])
            .args(["--prefix", "holder", "--iceoryx-root"])
            .arg(iox)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    }

    /// Start the simulator: `mode` realtime or lockstep, `rate` Hz.
    pub fn start_sim(&mut self, scenario: &Path, mode: &str, rate: f64, extra: &[&str]) {
        self.reserved = None;
        let sim = Command::new(env!("CARGO_BIN_EXE_holder"))
            .current_dir(root())
            .arg("sim")
            .arg("--scenario")
            .arg(scenario)
            .args(["--mode", mode, "--rate", &rate.to_string()])
            .args(["--prefix", "holder", "--iceoryx-root"])
            .arg(&self.iox)
            .args(["--rdt-port", &self.port.to_string()])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        self.sim = Some(sim);
    }

    /// Restart the sensor driver after it was killed.
    pub fn restart_ft(&mut self) {
        let _ = self.ft.wait();
        self.ft = Self::spawn_ft(&self.iox, self.port);
    }

    /// The daemon's output so far.
    pub fn daemon_text(&self) -> String {
        self.daemon_out.lock().unwrap().clone()
    }

    /// Wait until the daemon's output contains `text`.
    pub fn wait_daemon(&self, text: &str, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            if self.daemon_text().contains(text) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    /// An operator request through `holder ctl`'s library function.
    pub fn ctl(&self, action: &str, arg: f64) -> (bool, String) {
        let target = holder_cli::ctl::Target {
            prefix: "holder".into(),
            root: Some(self.iox.clone()),
        };
        let a = holder_cli::ctl::action(action).unwrap();
        holder_cli::ctl::request(&target, a, [arg, 0.0, 0.0, 0.0], Duration::from_secs(5))
            .unwrap_or_else(|e| (false, e.to_string()))
    }

    /// The daemon's status.
    pub fn status(&self) -> holder_msgs::ControllerStatus {
        let target = holder_cli::ctl::Target {
            prefix: "holder".into(),
            root: Some(self.iox.clone()),
        };
        holder_cli::ctl::status(&target, Duration::from_secs(5)).expect("status")
    }

    /// SIGTERM to the daemon; its exit status.
    pub fn stop_daemon(&mut self) -> std::process::ExitStatus {
        // SAFETY: sends a signal to a child process this test started.
        unsafe { libc::kill(self.daemon.id() as i32, libc::SIGTERM) };
        wait(&mut self.daemon, Duration::from_secs(15))
    }
}

/// SIGKILL to a child.
pub fn kill9(child: &mut Child) {
    // SAFETY: sends a signal to a child process this test started.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let _ = child.wait();
}

/// Freeze a child (SIGSTOP): the process stays alive, so its iceoryx2 node does not read as
/// dead, but it sends nothing more.
pub fn freeze(child: &Child) {
    // SAFETY: sends a signal to a child process this test started.
    unsafe { libc::kill(child.id() as i32, libc::SIGSTOP) };
}

/// Wait for a child, killing it after `timeout`.
pub fn wait(child: &mut Child, timeout: Duration) -> std::process::ExitStatus {
    let until = Instant::now() + timeout;
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return s;
        }
        if Instant::now() > until {
            let _ = child.kill();
            return child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl Drop for System {
    fn drop(&mut self) {
        for c in [
            Some(&mut self.daemon),
            Some(&mut self.ft),
            self.sim.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            let _ = c.kill();
            let _ = c.wait();
        }
        // The killed processes' objects in /dev/shm would outlive the folder.
        let _ = holder_msgs::remove_instance_objects(&self.iox);
    }
}

/// The robot's joint states and the simulator's truth as a test sees them on iceoryx2.
#[derive(Default)]
pub struct Seen {
    pub states: Vec<(u64, u32)>,
    /// The mode each joint state reports the robot executing: tick, mode code.
    pub modes: Vec<(u64, u32)>,
    /// The daemon's status: tick, state code, fault code.
    pub status: Vec<(u64, u32, u32)>,
    pub truth: Vec<(u64, Truth, f64)>,
    /// The tick of the newest joint command seen (the daemon's answer to that joint state).
    pub last_command: Option<u64>,
}

/// Watch the robot's services from the test until `stop`.
pub fn watch(iox: &Path, stop: Arc<AtomicBool>) -> (Arc<Mutex<Seen>>, std::thread::JoinHandle<()>) {
    let seen = Arc::new(Mutex::new(Seen::default()));
    let out = seen.clone();
    let iox = iox.to_path_buf();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let ipc = Ipc::open(IpcConfig::isolated(&iox, "holder", "fault-test-watch")).unwrap();
        let names = ipc.names().clone();
        let mut states = ipc.subscriber::<JointState>(&names.joint_state()).unwrap();
        let mut truths = ipc.subscriber::<SimTruth>(&names.sim_truth()).unwrap();
        let mut status = ipc
            .subscriber::<holder_msgs::ControllerStatus>(&names.status())
            .unwrap();
        let mut commands = ipc
            .subscriber::<JointCommand>(&names.joint_command())
            .unwrap();
        let _ = ready_tx.send(());
        while !stop.load(Ordering::Relaxed) {
            let mut any = false;
            while let Ok(Some(s)) = states.recv() {
                let mut seen = out.lock().unwrap();
                seen.states.push((s.tick, s.flags));
                seen.modes.push((s.tick, s.mode));
                any = true;
            }
            while let Ok(Some(t)) = truths.recv() {
                let p = t.tool_pose;
                out.lock().unwrap().truth.push((
                    t.tick,
                    Truth {
                        time: t.sim_time_ns as f64 * 1e-9,
                        position: Vector3::new(p[0], p[1], p[2]),
                        rotation: quat([p[3], p[4], p[5], p[6]]),
                    },
                    t.rcm_error_true_m,
                ));
                any = true;
            }
            while let Ok(Some(s)) = status.recv() {
                out.lock().unwrap().status.push((s.tick, s.state, s.fault));
                any = true;
            }
            while let Ok(Some(c)) = commands.recv() {
                let mut seen = out.lock().unwrap();
                seen.last_command = Some(seen.last_command.map_or(c.tick, |t| t.max(c.tick)));
                any = true;
            }
            if !any {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    });
    let _ = ready_rx.recv_timeout(Duration::from_secs(10));
    (seen, handle)
}

/// A scenario file in `dir`: push-x's push, for `duration` s.
pub fn push_scenario(dir: &Path, duration: f64) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/scenarios/push-x.toml"))
        .unwrap()
        .replace("duration = 6.0", &format!("duration = {duration}"));
    let path = dir.join("push-long.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A run that must fault: the fault named, within `bound` cycles of the first affected cycle
/// (`first`), the tool still afterwards and the RCM held. Returns the detection in cycles.
pub fn faulted(
    name: &str,
    sim_args: &[&str],
    fault: holderd::controller::Fault,
    first: impl Fn(&Log) -> u64,
    bound: u64,
) {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.mcap");
    let out = up(&path, "push-x", &["--duration", "2.5"], sim_args);
    assert!(out.ok, "{}{}", out.stdout, out.stderr);
    assert!(
        out.stdout.contains(fault.text()),
        "{name}: the fault is reported: {}",
        out.stdout
    );
    let log = read(&path);
    assert!(log.complete);
    let at = log.fault().expect("faulted");
    assert_eq!(at.fault, fault.code(), "{name}: {at:?}");
    let start = first(&log);
    // Not before the fault was injected (an out-of-order state is logged one tick early).
    assert!(at.tick + 1 >= start, "{name}: faulted early: {at:?}");
    let detection = at.tick.saturating_sub(start);
    assert!(
        detection <= bound,
        "{name}: detected {detection} cycles after tick {start} (bound {bound})"
    );
    // From the fault on the robot holds: Hold commands only.
    // From the cycle after the fault (and after the first faulty input; an out-of-order joint
    // state is logged at its own, older, tick) on: Hold commands only.
    let from = at.tick.max(start);
    assert!(
        log.cycles
            .iter()
            .filter(|c| c.tick > from)
            .all(|c| c.mode == 5)
    );
    let moved = log.moved_after(at.time, tip_offset());
    let rcm = log.max_rcm_error();
    assert!(
        moved.0 < 5e-4 && moved.1 < 5e-4,
        "{name}: moved {moved:?} m"
    );
    assert!(rcm < 1e-3, "{name}: RCM error {rcm} m");
    report(
        name,
        &format!("{} after {detection} cycles (bound {bound})", fault.text()),
        moved,
        rcm,
    );
}

pub fn tick_at(t: f64) -> u64 {
    (t / DT).round() as u64
}

/// Wait until the robot's joint states reach `tick`; returns the tick seen.
pub fn until_tick(seen: &Arc<Mutex<Seen>>, tick: u64) -> u64 {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(s) = seen.lock().unwrap().states.last()
            && s.0 >= tick
        {
            return s.0;
        }
        assert!(
            Instant::now() < until,
            "the robot never reached tick {tick}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}
