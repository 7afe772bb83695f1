//! The daemon's loop: with its two parts, the only place that touches IPC, the log and the
//! clocks. `ports` opens the iceoryx2 ports (with the instance's lock) and the log (with its
//! name's lock); `task` is the loop's lifecycle: start, one cycle per joint state, stop.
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

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use holder_log::{LogHeader, SNAPSHOT_BYTES, SimTruthRecord, SnapshotRecord};
use holder_model::{LoadOptions, Model, joint_count, load_str};
use holder_msgs::{Ipc, JointCommand, JointState, LatencySummary, SimTruth, WrenchSample};

use crate::config::Loaded;
use crate::controller::{BelowPayloadInertia, Controller, NoSnapshot, WrenchIn, snapshot_max_len};
use crate::lock;

mod ports;
mod task;

use task::Task;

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

    /// Records one cycle's figures, ns: its wake-up (from the sample's stamp `stamp_ns` to its
    /// arrival `wake_ns`), its sample-to-command latency (to `sent_ns`) and its compute time
    /// (the thread's CPU time from `cpu0_ns` to `cpu1_ns`), with its overruns both ways.
    /// Returns `[wake, latency, compute]`.
    fn record(
        &mut self,
        stamp_ns: u64,
        (wake_ns, cpu0_ns): (u64, u64),
        (sent_ns, cpu1_ns): (u64, u64),
    ) -> [u64; 3] {
        let wake = wake_ns.saturating_sub(stamp_ns);
        let latency = sent_ns.saturating_sub(stamp_ns);
        let compute = cpu1_ns.saturating_sub(cpu0_ns);
        let _ = self.wake.record(wake.max(1));
        let _ = self.latency.record(latency.max(1));
        let _ = self.compute.record(compute.max(1));
        let [late, long] = overran(latency, compute, self.budget_ns);
        self.overruns_wall += u64::from(late);
        self.overruns_cpu += u64::from(long);
        [wake, latency, compute]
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

/// The header that makes every log file self-contained, as holderd writes it: the URDF, the
/// effective configuration, the model's joint names, the run's metadata (`holder.run`: level,
/// joints, URDF path; the `[log.session]` notes under [`SESSION_METADATA`] when there are any)
/// and the start snapshot `snapshot`. Every writer of holder logs builds its header here.
pub fn log_header<const N: usize>(
    loaded: &Loaded,
    urdf: &str,
    model: &Model<N>,
    snapshot: SnapshotRecord,
) -> LogHeader {
    let c = &loaded.config;
    let mut meta = BTreeMap::new();
    meta.insert("level".to_string(), c.controller.level.word().to_string());
    meta.insert("joints".to_string(), N.to_string());
    meta.insert(
        "urdf_path".to_string(),
        loaded.urdf_path().display().to_string(),
    );
    let mut metadata = vec![("holder.run".to_string(), meta)];
    if !c.log.session.is_empty() {
        metadata.push((SESSION_METADATA.to_string(), c.log.session.clone()));
    }
    LogHeader {
        urdf: urdf.to_string(),
        config_toml: loaded.effective_toml(),
        joint_names: model.joint_names.clone(),
        frame_names: vec!["world".into(), "tool".into()],
        metadata,
        snapshot,
    }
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
    let (model, controller) = build::<N>(loaded, urdf, opts)?;
    Task::start(loaded, urdf, &model, controller)?.run(&shutdown)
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
