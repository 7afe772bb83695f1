//! The daemon's loop: the only place that touches IPC, the log, clocks and signals.
//!
//! The robot drives the loop: each joint state starts one control cycle. The cycle pairs the
//! joint state (tick k) with the newest wrench sample whose sequence is at most k (in lockstep it
//! waits a bounded time for the one with sequence k), takes at most one operator request and any
//! deadman heartbeats, runs [`Controller::step`], publishes the joint command, and hands the
//! cycle's records to the logger. Nothing in the cycle allocates after start-up.
//!
//! A silent robot is caught by the joint-state deadline; dead peers by iceoryx2's node list,
//! checked a few times a second between cycles. SIGTERM and SIGINT finish the cycle, command an
//! explicit position hold, close the log and return.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use holder_log::{
    Compression, CycleRecords, LogHeader, Logger, LoggerConfig, Record, SNAPSHOT_BYTES,
    SimTruthRecord, SnapshotRecord,
};
use holder_model::{LoadOptions, Model, joint_count, load_str};
use holder_msgs::{
    ControlLevel, ControllerState as MsgState, ControllerStatus, Ipc, IpcConfig, JointCommand,
    JointCommandMode, JointState, LatencySummary, OperatorReply, OperatorRequest, SimTruth,
    WrenchSample, joint_state_flags, monotonic_ns, status_flags,
};
use nalgebra::SVector;

use crate::config::Loaded;
use crate::controller::{
    Action, BelowPayloadInertia, CommandMode, Controller, CycleInput, Fault, Level, NoSnapshot,
    State, WrenchIn, snapshot_max_len,
};
use crate::lock;
use crate::records;
use crate::rt;
use crate::service;

/// The name of the log's metadata record with the `[log.session]` notes.
pub const SESSION_METADATA: &str = "holder.session";

// Every controller a log can carry (up to `holder_log::MAX_JOINTS` joints) gets its largest
// snapshot into the log's record: replay and rotation start only at snapshots.
const _: () = assert!(snapshot_max_len(holder_log::MAX_JOINTS) <= SNAPSHOT_BYTES);

/// How often the peers' liveness is listed (iceoryx2's node list, on the watch's thread).
const PEER_CHECK: Duration = Duration::from_millis(250);

/// Figures of a finished run, printed by the binary and the supervisor.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    /// Control cycles run.
    pub cycles: u64,
    /// Robot time covered, s.
    pub duration_s: f64,
    /// Largest RCM error while an RCM was registered, m.
    pub max_rcm_error: f64,
    /// RMS RCM error while an RCM was registered, m.
    pub rms_rcm_error: f64,
    /// Largest trocar force estimated from the load cell, N.
    pub max_trocar_force: f64,
    /// Largest body-wall force the simulator reported as its ground truth, N (`None` without a
    /// simulator). The estimate above also reads the tool's inertia when the arm jerks; this is
    /// what the simulated patient felt.
    pub max_true_trocar_force: Option<f64>,
    /// Joint states in which the robot reported that a command came after its deadline
    /// (`LATE_COMMAND`): commands it did not apply.
    pub late_commands: u64,
    /// Faults raised.
    pub faults: Vec<String>,
    /// Operator requests refused, as "action: reason", each with how often.
    pub refused: Vec<(String, u32)>,
    /// Robot time from the first joint state to the first co-working cycle, s (`None`: the
    /// procedure never reached co-working).
    pub coworking_from_s: Option<f64>,
    /// Sample-to-command latency percentiles p50, p99, p99.9, max, ns.
    pub latency_ns: [u64; 4],
    /// Compute time percentiles p50, p99, p99.9, max, ns.
    pub compute_ns: [u64; 4],
    /// Cycles late by the wall clock.
    pub overruns_wall: u64,
    /// Cycles whose own CPU time exceeded the budget.
    pub overruns_cpu: u64,
    /// Log files written.
    pub log_files: Vec<PathBuf>,
    /// Records the logger dropped (droppable ones only).
    pub log_dropped: u64,
}

impl RunSummary {
    /// Count a refused request under its text.
    fn note_refusal(&mut self, text: String) {
        match self.refused.iter_mut().find(|(t, _)| *t == text) {
            Some((_, n)) => *n += 1,
            None => self.refused.push((text, 1)),
        }
    }
}

/// Loop timing statistics kept in the daemon, as histograms (ns).
struct Timing {
    wake: Histogram<u64>,
    latency: Histogram<u64>,
    compute: Histogram<u64>,
    overruns_wall: u64,
    overruns_cpu: u64,
    budget_ns: u64,
}

impl Timing {
    fn new(period_s: f64) -> Result<Self> {
        let h = || Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3);
        Ok(Self {
            wake: h()?,
            latency: h()?,
            compute: h()?,
            overruns_wall: 0,
            overruns_cpu: 0,
            budget_ns: (period_s * 1e9) as u64,
        })
    }

    fn summary(h: &Histogram<u64>) -> LatencySummary {
        LatencySummary {
            p50_ns: h.value_at_quantile(0.5),
            p99_ns: h.value_at_quantile(0.99),
            max_ns: h.max(),
        }
    }

    fn percentiles(h: &Histogram<u64>) -> [u64; 4] {
        [
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
        ]
    }
}

/// Whether a cycle overran its budget of one robot period (`period_ns`), counted two ways:
/// `[by the wall clock, by its own CPU time]`. By the wall clock: the command left more than a
/// period after the robot stamped the sample (`latency_ns`), whoever is to blame. By CPU time:
/// the cycle's own thread CPU time (`compute_ns`) took more than half the period, the share our
/// code may use.
pub fn overran(latency_ns: u64, compute_ns: u64, period_ns: u64) -> [bool; 2] {
    [latency_ns > period_ns, compute_ns > period_ns / 2]
}

/// Thread CPU time, ns (the part of a cycle our own code is responsible for).
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid, exclusively borrowed `ts`.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The robot model as the configuration names it: its URDF text, the loader's options and the
/// number of moving joints (6 or 7, the arms holderd runs).
fn robot_model(loaded: &Loaded) -> Result<(String, LoadOptions, usize)> {
    let urdf_path = loaded.urdf_path();
    let urdf = std::fs::read_to_string(&urdf_path)
        .with_context(|| format!("cannot read the robot model {}", urdf_path.display()))?;
    let c = &loaded.config;
    let opts = LoadOptions {
        base_link: c.robot.base_link.clone(),
        tool_frame: c.robot.tool_frame.clone(),
        view_angle: c.robot.view_angle_deg.map(f64::to_radians),
        ..LoadOptions::default()
    };
    let n = joint_count(&urdf, &opts).with_context(|| urdf_path.display().to_string())?;
    if !matches!(n, 6 | 7) {
        bail!(
            "{}: {n} moving joints; holderd runs 6- and 7-joint arms",
            urdf_path.display()
        );
    }
    Ok((urdf, opts, n))
}

/// Run the daemon until `shutdown` is set (or a Shutdown request arrives).
pub fn run(loaded: &Loaded, shutdown: Arc<AtomicBool>) -> Result<RunSummary> {
    loaded.check_deployment()?;
    let (urdf, opts, n) = robot_model(loaded)?;
    if n == 6 {
        run_n::<6>(loaded, &urdf, &opts, shutdown)
    } else {
        run_n::<7>(loaded, &urdf, &opts, shutdown)
    }
}

/// Load the model and build the controller: everything that can be refused before any process
/// is touched (holderd never starts half-configured).
pub fn build<const N: usize>(
    loaded: &Loaded,
    urdf: &str,
    opts: &LoadOptions,
) -> Result<(Model<N>, Controller<N>)> {
    let model =
        load_str::<N>(urdf, opts).with_context(|| loaded.urdf_path().display().to_string())?;
    let (params, settings) = loaded.params(model.chain, model.tool)?;
    Ok((model.clone(), Controller::new(params, settings)))
}

fn wrench_in(s: &WrenchSample) -> WrenchIn {
    WrenchIn {
        seq: u64::from(s.rdt_sequence),
        stamp_ns: s.header.stamp_ns,
        force: s.force,
        torque: s.torque,
        flags: s.flags,
    }
}

/// The controller's snapshot as a log record, without allocating. `Ok(None)` while a tool
/// identification holds samples (no snapshot then, see [`Controller::snapshot`]); an error when
/// it does not fit the record, which the loop treats as a log failure.
pub fn snapshot_record<const N: usize>(
    controller: &Controller<N>,
    time_ns: u64,
    tick: u64,
) -> Result<Option<SnapshotRecord>, NoSnapshot> {
    let mut buf = [0u8; SNAPSHOT_BYTES];
    let n = match controller.snapshot(&mut buf) {
        Ok(n) => n,
        Err(NoSnapshot::IdentificationPending) => return Ok(None),
        Err(e) => return Err(e),
    };
    SnapshotRecord::new(time_ns, tick, &buf[..n])
        .map(Some)
        .ok_or(NoSnapshot::TooSmall {
            needed: n,
            capacity: SNAPSHOT_BYTES,
        })
}

/// The warning for a rotational virtual mass below the tool's own inertia about the trocar
/// ([`BelowPayloadInertia`]), or `None`; printed at start. The controller checks again whenever
/// the payload changes, and its reply carries the warning.
pub fn below_payload_inertia<const N: usize>(params: &rcm_core::laws::Params<N>) -> Option<String> {
    BelowPayloadInertia::check(params).map(|w| w.to_string())
}

/// Keeps the largest body-wall force of the simulator's truth in the run's summary.
fn note_truth(summary: &mut RunSummary, truth: Option<&SimTruth>) {
    if let Some(t) = truth {
        let f = nalgebra::Vector3::from(t.body_wall_force).norm();
        let max = summary.max_true_trocar_force.get_or_insert(0.0);
        *max = max.max(f);
    }
}

/// The simulator's truth as logged: the hand's moment about the tool origin.
fn truth_record(truth: &SimTruth) -> SimTruthRecord {
    let p = truth.tool_pose;
    let f = nalgebra::Vector3::from(truth.hand_force);
    let about =
        nalgebra::Vector3::from(truth.hand_point) - nalgebra::Vector3::new(p[0], p[1], p[2]);
    let m = nalgebra::Vector3::from(truth.hand_torque) + about.cross(&f);
    SimTruthRecord {
        time_ns: truth.sim_time_ns,
        hand_force: truth.hand_force,
        hand_torque: m.into(),
        body_wall_force: truth.body_wall_force,
        tool_position: [p[0], p[1], p[2]],
        tool_orientation: [p[3], p[4], p[5], p[6]],
        port_position: truth.port_position,
    }
}

/// The shutdown's hold, answering the robot's next joint state after `last_tick` (a command for
/// a tick already answered is ignored, and the robot would hold only when its own command
/// timeout ran out), waited for up to `wait`; a robot silent that long gets it for the tick
/// after the last. Returns the tick it answers.
fn final_hold<const N: usize>(
    joint_sub: &mut holder_msgs::Subscriber<JointState>,
    command_pub: &mut holder_msgs::Publisher<JointCommand>,
    last_tick: u64,
    wait: Duration,
) -> u64 {
    let until = Instant::now() + wait;
    let mut tick = last_tick + 1;
    while let Some(left) = until.checked_duration_since(Instant::now()) {
        match joint_sub.wait(left) {
            Ok(Some(js)) if js.tick > last_tick => {
                tick = js.tick;
                break;
            }
            Ok(Some(_)) | Err(_) => continue,
            Ok(None) => break,
        }
    }
    let _ = command_pub.send(&JointCommand::hold(tick, N as u32));
    tick
}

/// holderd's iceoryx2 node name, which its peers watch.
pub const NODE_NAME: &str = "holderd";

/// Refuses to run beside another live holderd node in the instance: one that holds no lock
/// this process can see (another user's temporary folder, an older build).
fn refuse_other_controllers(ipc: &Ipc) -> Result<()> {
    let others = ipc
        .other_live_nodes(NODE_NAME)
        .context("cannot list the instance's nodes")?;
    if let Some(&pid) = others.first() {
        bail!(
            "another holderd node is alive in this iceoryx2 instance: {}; stop it first",
            lock::holder_text(&pid.to_string())
        );
    }
    Ok(())
}

fn run_n<const N: usize>(
    loaded: &Loaded,
    urdf: &str,
    opts: &LoadOptions,
    shutdown: Arc<AtomicBool>,
) -> Result<RunSummary> {
    let c = &loaded.config;
    let (model, mut controller) = build::<N>(loaded, urdf, opts)?;
    let level = controller.settings().level;
    let period = 1.0 / c.robot.rate_hz;
    let lockstep = c.procedure.pairing == "lockstep";
    // In lockstep nothing keeps time with the wall clock, so the loop waits for the logger (up
    // to a second per record) rather than outrunning it: a simulated session of any length is
    // logged whole. In real time the control thread never waits on the log.
    let push = |log: &holder_log::LoggerHandle, r: Record| {
        if lockstep {
            log.push_waiting(r, Duration::from_secs(1))
        } else {
            log.push(r)
        }
    };
    let push_cycle = |log: &holder_log::LoggerHandle, cycle: CycleRecords| {
        if lockstep {
            log.push_cycle_waiting(cycle, Duration::from_secs(1))
        } else {
            log.push_cycle(cycle)
        }
    };

    holder_msgs::quiet_ipc_logging();
    let ipc_config = match &c.ipc.root {
        Some(root) => {
            let config = IpcConfig::isolated(root.clone(), &c.ipc.prefix, NODE_NAME);
            match crate::access::check_root(root, c.ipc.group.as_deref())? {
                Some(gid) => config.with_group(gid),
                None => config,
            }
        }
        None => {
            eprintln!(
                "holderd: warning: shared memory in the system-wide iceoryx2 instance; set [ipc] root for access control"
            );
            IpcConfig::new(&c.ipc.prefix, NODE_NAME)
        }
    };
    // One controller per instance (see `lock`), in the root checked above: held until the loop
    // ends.
    let _instance_lock = lock::take(
        &lock::instance_lock_path(c.ipc.root.as_deref(), &c.ipc.prefix),
        &format!("this iceoryx2 instance with prefix {:?}", c.ipc.prefix),
    )?;
    let ipc = Ipc::open(ipc_config).context("cannot open shared memory")?;
    refuse_other_controllers(&ipc)?;
    let cleaned = ipc.startup_cleanup();
    eprintln!(
        "holderd: shared memory under prefix \"{}\" ({cleaned:?})",
        c.ipc.prefix
    );
    let names = ipc.names().clone();
    let mut joint_sub = ipc.subscriber::<JointState>(&names.joint_state())?;
    let mut wrench_sub = ipc.subscriber::<WrenchSample>(&names.wrench())?;
    let mut request_sub = ipc.subscriber::<OperatorRequest>(&names.request())?;
    let mut deadman_sub = ipc.subscriber::<OperatorRequest>(&names.deadman())?;
    let mut command_pub = ipc.publisher::<JointCommand>(&names.joint_command())?;
    let mut status_pub = ipc.publisher::<ControllerStatus>(&names.status())?;
    let mut reply_pub = ipc.publisher::<OperatorReply>(&names.reply())?;
    // The simulator's ground truth, when there is one: logged for analysis, never given to
    // the controller.
    let mut truth_sub = ipc.subscriber::<SimTruth>(&names.sim_truth())?;
    if let (Some(group), Some(_)) = (&c.ipc.group, ipc.group()) {
        // Every port handed its resources over when it was created; this pass only times one.
        // Later passes run on holder-msgs' sharing thread, never in this loop.
        let t0 = Instant::now();
        let report = ipc.share()?;
        eprintln!(
            "holderd: iceoryx2 resources shared with group {group:?} ({} of this process; a pass takes {} us, every {} ms off the control thread)",
            report.seen,
            t0.elapsed().as_micros(),
            holder_msgs::SHARE_INTERVAL.as_millis()
        );
    }

    // The log: its header makes every file self-contained. Its name is locked as the instance
    // is, for as long as the loop runs.
    let (logger, log, _log_lock) = if c.log.enabled {
        let dir = c.log.dir.clone();
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create the log folder {}", dir.display()))?;
        let log_lock = lock::take(
            &lock::log_lock_path(&dir, &c.log.name),
            &format!("the log {:?} in {}", c.log.name, dir.display()),
        )?;
        let mut lc = LoggerConfig::new(&dir, &c.log.name);
        lc.compression = match c.log.compression.as_str() {
            "lz4" => Compression::Lz4,
            "none" => Compression::None,
            _ => Compression::Zstd,
        };
        lc.chunk_max_duration = Duration::from_secs_f64(c.log.chunk_ms * 1e-3);
        lc.rotate_bytes = (c.log.rotate_mb > 0.0).then_some((c.log.rotate_mb * 1e6) as u64);
        lc.rotate_duration =
            (c.log.rotate_s > 0.0).then(|| Duration::from_secs_f64(c.log.rotate_s));
        lc.queue_capacity = c.log.queue;
        lc.file_size_limit = (c.log.file_size_limit > 0).then_some(c.log.file_size_limit);
        let mut meta = std::collections::BTreeMap::new();
        meta.insert("level".to_string(), c.controller.level.clone());
        meta.insert("joints".to_string(), N.to_string());
        meta.insert(
            "urdf_path".to_string(),
            loaded.urdf_path().display().to_string(),
        );
        let header = LogHeader {
            urdf: urdf.to_string(),
            config_toml: loaded.effective_toml(),
            joint_names: model.joint_names.clone(),
            frame_names: vec!["world".into(), "tool".into()],
            metadata: {
                let mut m = vec![("holder.run".to_string(), meta)];
                if !c.log.session.is_empty() {
                    m.push((SESSION_METADATA.to_string(), c.log.session.clone()));
                }
                m
            },
            snapshot: snapshot_record(&controller, 0, 0)
                .context("the controller's start snapshot")?
                .context("the controller's start snapshot: a tool identification holds samples")?,
        };
        let (logger, handle) = Logger::start(lc, header).context("cannot start the logger")?;
        (Some(logger), Some(handle), Some(log_lock))
    } else {
        (None, None, None)
    };

    // The peers' liveness comes from a thread of its own, started before the real-time settings
    // so that it keeps normal scheduling and any CPU: listing the nodes takes a few hundred
    // microseconds, which on this thread made the sample that arrived meanwhile late.
    let peer_names = [c.ipc.robot_node.as_str(), c.ipc.sensor_node.as_str()];
    let peers = ipc
        .watch_peers(&peer_names, PEER_CHECK)
        .context("cannot watch the peers")?;
    let mut deaths_seen = [0u64; 2];

    rt::apply(&c.realtime);
    let spin = c.realtime.wake == "spin";
    let snapshot_every = (c.robot.rate_hz.round() as u64).max(1);
    let mut timing = Timing::new(period)?;
    let mut summary = RunSummary::default();
    let mut rcm_sq = 0.0;
    let mut rcm_n = 0u64;
    let mut wrench = WrenchIn {
        seq: 0,
        stamp_ns: 0,
        force: [0.0; 3],
        torque: [0.0; 3],
        flags: 0,
    };
    let mut pending_wrench: Option<WrenchSample> = None;
    let mut last_tick = 0u64;
    let mut first_time: Option<u64> = None;
    let mut last_time = 0u64;
    let mut last_joint_at = Instant::now();
    let mut robot_seen = false;
    let mut sensor_missing = false;
    // A fault the loop detected, handed to the controller with the next cycle's input.
    let mut pending: Option<Fault> = None;
    // The last tare request: its answer may come cycles later.
    let mut tare_request: Option<OperatorRequest> = None;
    let mut sensor_seen = false;
    let joint_deadline = Duration::from_secs_f64(c.procedure.joint_state_timeout_ms * 1e-3);
    let pairing_wait = Duration::from_secs_f64(c.procedure.pairing_wait_ms * 1e-3);
    let mut status = ControllerStatus::new(
        MsgState::Idle,
        if level == Level::Servo {
            ControlLevel::Servo
        } else {
            ControlLevel::Command
        },
    );
    eprintln!(
        "holderd: {} joints, {} level, {} Hz, pairing {}, wake {}, log {}",
        N,
        c.controller.level,
        c.robot.rate_hz,
        c.procedure.pairing,
        c.realtime.wake,
        if c.log.enabled {
            c.log.dir.display().to_string()
        } else {
            "off".into()
        }
    );
    if c.procedure.deadman_latched {
        eprintln!(
            "holderd: warning: deadman_latched is on: co-working runs without an enabling signal (procedure.simulation)"
        );
    }
    if let Some(text) = below_payload_inertia(controller.params()) {
        eprintln!("holderd: warning: {text}");
    }

    // Ready: systemd (Type=notify) starts what waits on holderd now; its watchdog is fed while
    // this loop goes round.
    let progress = service::Progress::default();
    let service = service::Service::ready(&progress);
    loop {
        progress.beat();
        if shutdown.load(Ordering::Relaxed) {
            break;
        }
        // A peer the watch found dead since the last look: a fault if it was one we had heard.
        for (i, (name, seen)) in peer_names
            .into_iter()
            .zip([robot_seen, sensor_seen])
            .enumerate()
        {
            let deaths = peers.deaths(i);
            if deaths == deaths_seen[i] {
                continue;
            }
            deaths_seen[i] = deaths;
            if seen {
                eprintln!("holderd: peer {name} died");
                if pending.is_none() && controller.state() != State::Fault {
                    // As for a silent robot: the fault enters the controller with the next
                    // joint state (if the robot is the one that died, there is none), and the
                    // status and the summary say so at once.
                    pending = Some(Fault::PeerDead);
                    summary.faults.push(Fault::PeerDead.text().to_string());
                    status.state = State::Fault.code();
                    status.fault = Fault::PeerDead.code();
                    let _ = status_pub.send(&status);
                }
            }
        }
        // Wait for the robot.
        let js = if spin {
            let mut got = None;
            let until = Instant::now() + Duration::from_millis(20);
            while Instant::now() < until {
                if let Some(s) = joint_sub.recv().ok().flatten() {
                    got = Some(s);
                    break;
                }
                std::hint::spin_loop();
            }
            got
        } else {
            match joint_sub.wait(Duration::from_millis(20)) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("holderd: refused joint state: {e}");
                    None
                }
            }
        };
        let Some(js) = js else {
            if robot_seen
                && last_joint_at.elapsed() > joint_deadline
                && controller.state() != State::Fault
                && pending.is_none()
            {
                // No command can reach a silent robot; the fault enters the controller with the
                // next joint state (and so the log). The status says so at once.
                eprintln!("holderd: the robot stopped sending joint states");
                summary.faults.push(Fault::RobotSilent.text().to_string());
                pending = Some(Fault::RobotSilent);
                status.state = State::Fault.code();
                status.fault = Fault::RobotSilent.code();
                let _ = status_pub.send(&status);
            }
            continue;
        };
        let wake_ns = monotonic_ns();
        let cpu0 = thread_cpu_ns();
        last_joint_at = Instant::now();
        robot_seen = true;
        if js.n as usize != N {
            eprintln!(
                "holderd: refused joint state with {} joints (model has {N})",
                js.n
            );
            continue;
        }
        // An out-of-order or repeated tick goes to the controller, which faults on it.
        last_tick = js.tick;

        // Pair the wrench: newest with sequence <= tick (lockstep: wait for sequence == tick).
        let tick_seq = js.tick as u32;
        let mut newest: Option<WrenchSample> = pending_wrench.take();
        let take = |s: WrenchSample,
                    newest: &mut Option<WrenchSample>,
                    pending: &mut Option<WrenchSample>| {
            if lockstep && s.rdt_sequence > tick_seq {
                *pending = Some(s);
            } else {
                *newest = Some(s);
            }
        };
        loop {
            match wrench_sub.recv() {
                Ok(Some(s)) => take(s, &mut newest, &mut pending_wrench),
                Ok(None) => break,
                Err(e) => eprintln!("holderd: refused wrench sample: {e}"),
            }
            if pending_wrench.is_some() {
                break;
            }
        }
        // Wait the full bound only while the sensor keeps up: once a wait has timed out (a
        // silent or frozen sensor, which the controller's watchdog turns into a fault), the
        // loop waits only briefly, to catch the sensor when it returns.
        if lockstep && newest.is_none_or(|s| s.rdt_sequence < tick_seq) && pending_wrench.is_none()
        {
            let bound = if sensor_missing {
                Duration::from_millis(2)
            } else {
                pairing_wait
            };
            let until = Instant::now() + bound;
            while newest.is_none_or(|s| s.rdt_sequence < tick_seq) {
                let left = until.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                match wrench_sub.wait(left) {
                    Ok(Some(s)) => {
                        take(s, &mut newest, &mut pending_wrench);
                        if pending_wrench.is_some() {
                            break;
                        }
                    }
                    Ok(None) => break,
                    Err(e) => eprintln!("holderd: refused wrench sample: {e}"),
                }
            }
        }
        if lockstep {
            sensor_missing = newest.is_none_or(|s| s.rdt_sequence < tick_seq);
        }
        if let Some(s) = newest {
            wrench = wrench_in(&s);
            sensor_seen = true;
        }

        // Operator: deadman heartbeats and at most one request per cycle.
        let mut requests = 0u32;
        let mut request_seq = 0u64;
        let mut request_arg = [0.0; 4];
        let mut request_msg: Option<OperatorRequest> = None;
        while let Ok(Some(_)) = deadman_sub.recv() {
            requests |= Action::Deadman.bit();
        }
        match request_sub.recv() {
            Ok(Some(r)) => {
                if let Some(a) = Action::from_code(r.action) {
                    if a == Action::Shutdown {
                        shutdown.store(true, Ordering::Relaxed);
                    }
                    if a == Action::Deadman {
                        requests |= a.bit();
                    } else {
                        requests |= a.bit();
                        request_seq = r.header.seq;
                        request_arg = r.arg;
                        request_msg = Some(r);
                    }
                }
            }
            Ok(None) => {}
            Err(e) => eprintln!("holderd: refused operator request: {e}"),
        }

        summary.late_commands += u64::from(js.flags & joint_state_flags::LATE_COMMAND != 0);
        let input = CycleInput::<N> {
            tick: js.tick,
            robot_time_ns: js.sim_time_ns,
            q: SVector::from_column_slice(&js.position[..N]),
            qd: SVector::from_column_slice(&js.velocity[..N]),
            tau: SVector::from_column_slice(&js.torque[..N]),
            joint_flags: js.flags,
            wrench,
            requests,
            request_seq,
            request_arg,
            raised: pending.take().map_or(0, Fault::code),
        };
        let out = controller.step(&input);

        // Command out.
        let cmd = match out.mode {
            CommandMode::Position => {
                JointCommand::position(js.tick, out.values.as_slice(), out.velocity.as_slice())
            }
            CommandMode::Torque => JointCommand::torque(js.tick, out.values.as_slice()),
            CommandMode::Hold => Ok(JointCommand::hold(js.tick, N as u32)),
            CommandMode::Brake => Ok(JointCommand::new(
                js.tick,
                JointCommandMode::Brake,
                N as u32,
            )),
        };
        if let Ok(cmd) = cmd {
            let _ = command_pub.send(&cmd);
        }
        let sent_ns = monotonic_ns();
        let cpu1 = thread_cpu_ns();

        // Timing.
        let wake = wake_ns.saturating_sub(js.header.stamp_ns);
        let latency = sent_ns.saturating_sub(js.header.stamp_ns);
        let compute = cpu1.saturating_sub(cpu0);
        let _ = timing.wake.record(wake.max(1));
        let _ = timing.latency.record(latency.max(1));
        let _ = timing.compute.record(compute.max(1));
        let [late, long] = overran(latency, compute, timing.budget_ns);
        timing.overruns_wall += u64::from(late);
        timing.overruns_cpu += u64::from(long);

        // Log: inputs and outputs are critical; losing one is a fault.
        let t = js.sim_time_ns;
        first_time.get_or_insert(t);
        last_time = t;
        if let Some(log) = &log {
            let mut cycle = records::cycle_records(
                &input,
                &out,
                t,
                if level == Level::Servo { 1 } else { 0 },
                [wake, latency, compute],
                timing.overruns_wall,
                log.health().dropped,
            );
            // The simulator's truth goes with the cycle; a second one (after a stall) follows
            // it alone.
            let truth = truth_sub.recv().ok().flatten();
            note_truth(&mut summary, truth.as_ref());
            cycle.truth = truth.map(|t| truth_record(&t));
            // One queue entry for the cycle: only its critical records (the input and the
            // command) make a full queue an error.
            let failed = push_cycle(log, cycle).is_err();
            while let Ok(Some(truth)) = truth_sub.recv() {
                note_truth(&mut summary, Some(&truth));
                let _ = push(log, Record::SimTruth(truth_record(&truth)));
            }
            if (failed || log.health().failed) && controller.state() != State::Fault {
                pending.get_or_insert(Fault::LogFailure);
            }
        } else {
            while let Ok(Some(truth)) = truth_sub.recv() {
                note_truth(&mut summary, Some(&truth));
            }
        }

        // A snapshot every second of robot time: replay can start there, and the log rotates
        // only at snapshots, so every file starts from one. One that cannot be written is a log
        // failure, as a lost push is; none while a tool identification holds samples.
        if let Some(log) = &log
            && js.tick.is_multiple_of(snapshot_every)
        {
            let failed = match snapshot_record(&controller, t, js.tick) {
                Ok(Some(snap)) => push(log, Record::Snapshot(snap)).is_err(),
                Ok(None) => false,
                Err(e) => {
                    eprintln!("holderd: snapshot not logged: {e}");
                    true
                }
            };
            if failed {
                pending.get_or_insert(Fault::LogFailure);
            }
        }

        // In lockstep the robot steps only once it has our command, so its silence counts from
        // the end of our own cycle (which may have waited on the logger), not from the last
        // joint state's arrival.
        if lockstep {
            last_joint_at = Instant::now();
        }

        // Status, reply, transitions.
        status.tick = js.tick;
        status.state = out.state.code();
        status.fault = out.fault.code();
        status.flags = (if out.registered {
            status_flags::RCM_REGISTERED
        } else {
            0
        }) | (if out.deadman_alive {
            status_flags::DEADMAN_ALIVE
        } else {
            0
        }) | (if out.tared { status_flags::TARED } else { 0 })
            | (if log.is_some() {
                status_flags::LOGGING
            } else {
                0
            });
        status.rcm_error_m = out.status.rcm_error_norm();
        status.trocar_force_n = out.status.trocar_force;
        status.insertion_m = out.status.depth;
        status.cycles += 1;
        if status.cycles.is_multiple_of(100) {
            status.wake_latency = Timing::summary(&timing.wake);
            status.sample_to_command = Timing::summary(&timing.latency);
            status.compute = Timing::summary(&timing.compute);
        }
        status.overruns = timing.overruns_wall;
        status.log_dropped = log.as_ref().map_or(0, |l| l.health().dropped);
        if let Some(tr) = controller.trocar() {
            status.rcm_point = tr.point.into();
        }
        let _ = status_pub.send(&status);
        // A tare answers again when its average completes, cycles after its request.
        if let Some(req) = request_msg
            && req.action == Action::Tare as u32
        {
            tare_request = Some(req);
        }
        let answered = match (out.reply, request_msg) {
            (Some(reply), Some(req)) if reply.seq == req.header.seq => Some((reply, req)),
            (Some(reply), _) => tare_request
                .filter(|req| reply.seq == req.header.seq)
                .map(|req| (reply, req)),
            _ => None,
        };
        if let Some((reply, req)) = answered {
            let mut msg = OperatorReply::new(&req, reply.ok, reply.action as u32);
            msg.set_message_truncated(reply.text);
            let _ = reply_pub.send(&msg);
            // Every answer is in the log, a refusal as much as a transition.
            if let Some(log) = &log {
                let record = holder_log::OperatorReplyRecord {
                    time_ns: js.sim_time_ns,
                    tick: js.tick,
                    request_seq: req.header.seq,
                    client_id: req.client_id,
                    action: reply.action as u32,
                    action_name: holder_log::FixedText::new(reply.action.name()),
                    ok: reply.ok,
                    text: holder_log::FixedText::new(reply.text),
                };
                if push(log, Record::OperatorReply(record)).is_err()
                    && controller.state() != State::Fault
                {
                    pending.get_or_insert(Fault::LogFailure);
                }
            }
            eprintln!(
                "holderd: request {}: {} ({})",
                reply.action.name(),
                if reply.ok { "done" } else { "refused" },
                reply.text
            );
            if let Some(warning) = reply.warning {
                eprintln!("holderd: warning: {warning}");
            }
            if !reply.ok {
                let text = format!("{}: {}", reply.action.name(), reply.text);
                status.note_refusal(&text);
                summary.note_refusal(text);
            }
        }
        if out.state == State::CoWorking && summary.coworking_from_s.is_none() {
            summary.coworking_from_s =
                first_time.map(|f| js.sim_time_ns.saturating_sub(f) as f64 * 1e-9);
        }
        if let Some(tr) = out.transition {
            eprintln!(
                "holderd: {} -> {}: {}",
                tr.from.name(),
                tr.to.name(),
                tr.reason
            );
            // A silent robot or a dead peer was already reported when the loop detected it.
            if tr.to == State::Fault && summary.faults.last().is_none_or(|f| f != tr.reason) {
                summary.faults.push(tr.reason.to_string());
            }
        }
        if out.registered && matches!(out.state, State::Holding | State::CoWorking) {
            let e = out.status.rcm_error_norm();
            summary.max_rcm_error = summary.max_rcm_error.max(e);
            rcm_sq += e * e;
            rcm_n += 1;
        }
        summary.max_trocar_force = summary.max_trocar_force.max(out.status.trocar_force);
        summary.cycles += 1;
    }

    // Shutdown: an explicit position hold, so a torque-mode arm is not left to sag.
    service.stopping();
    if robot_seen {
        let tick = final_hold::<N>(&mut joint_sub, &mut command_pub, last_tick, joint_deadline);
        eprintln!("holderd: shutting down: hold commanded (answering tick {tick})");
    }
    summary.duration_s = first_time.map_or(0.0, |f| last_time.saturating_sub(f) as f64 * 1e-9);
    summary.rms_rcm_error = if rcm_n > 0 {
        (rcm_sq / rcm_n as f64).sqrt()
    } else {
        0.0
    };
    summary.latency_ns = Timing::percentiles(&timing.latency);
    summary.compute_ns = Timing::percentiles(&timing.compute);
    summary.overruns_wall = timing.overruns_wall;
    summary.overruns_cpu = timing.overruns_cpu;
    if let Some(logger) = logger {
        drop(log);
        match logger.finish() {
            Ok(s) => {
                summary.log_files = s.files;
                summary.log_dropped = s.dropped;
            }
            Err(e) => eprintln!("holderd: log: {e}"),
        }
    }
    Ok(summary)
}

/// Check a configuration and its robot model without touching any process.
pub fn check(loaded: &Loaded) -> Result<()> {
    loaded.check_deployment()?;
    let (urdf, opts, n) = robot_model(loaded)?;
    if n == 6 {
        build::<6>(loaded, &urdf, &opts).map(|_| ())
    } else {
        build::<7>(loaded, &urdf, &opts).map(|_| ())
    }
}

/// The run summary as the lines a person reads at the end.
pub fn render_summary(s: &RunSummary) -> String {
    let us = |ns: u64| ns as f64 * 1e-3;
    let mut out = format!(
        "summary: {:.2} s, {} cycles\n  RCM error: max {:.3} mm, RMS {:.3} mm\n  trocar force: max {:.2} N estimated from the load cell{}\n  sample-to-command: p50 {:.1} us, p99 {:.1} us, p99.9 {:.1} us, max {:.1} us\n  compute: p50 {:.1} us, p99 {:.1} us, max {:.1} us\n  overruns: {} by the wall clock, {} by CPU time, {} reported late by the robot\n",
        s.duration_s,
        s.cycles,
        s.max_rcm_error * 1e3,
        s.rms_rcm_error * 1e3,
        s.max_trocar_force,
        s.max_true_trocar_force
            .map(|f| format!(", {f:.2} N at the simulated patient"))
            .unwrap_or_default(),
        us(s.latency_ns[0]),
        us(s.latency_ns[1]),
        us(s.latency_ns[2]),
        us(s.latency_ns[3]),
        us(s.compute_ns[0]),
        us(s.compute_ns[1]),
        us(s.compute_ns[3]),
        s.overruns_wall,
        s.overruns_cpu,
        s.late_commands,
    );
    match s.coworking_from_s {
        Some(t) => out.push_str(&format!("  procedure: co-working from {t:.2} s\n")),
        None => out.push_str("  procedure: never reached co-working\n"),
    }
    if s.refused.is_empty() {
        out.push_str("  refused requests: none\n");
    } else {
        let list: Vec<String> = s
            .refused
            .iter()
            .map(|(t, n)| {
                if *n > 1 {
                    format!("{t} (x{n})")
                } else {
                    t.clone()
                }
            })
            .collect();
        out.push_str(&format!("  refused requests: {}\n", list.join("; ")));
    }
    if s.faults.is_empty() {
        out.push_str("  faults: none\n");
    } else {
        out.push_str(&format!("  faults: {}\n", s.faults.join("; ")));
    }
    for f in &s.log_files {
        out.push_str(&format!("  log: {}\n", f.display()));
    }
    out
}
