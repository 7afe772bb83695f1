//! `holder bench loop`: the loop timing of the running system, next to a bare reference loop
//! measured in the same run.
//!
//! The system part runs `holder up` in real time (the three processes, the push-x scenario for
//! the given seconds) and takes its figures from what the processes record themselves:
//!
//! - the simulator's cycle-period jitter, from its pacing log (`holder-sim --pacing-log`: the
//!   monotonic time at which each tick started; jitter is |period - 1/rate|);
//! - holderd's wake-up latency (from the joint state's publish stamp to the loop holding the
//!   sample), sample-to-command latency (from that stamp to the command's send) and compute time
//!   (the cycle's own thread CPU time), from the `/controller/state` records of its MCAP log;
//! - overruns both ways, per cycle, by the daemon's own rule ([`holderd::daemon::overran`]).
//!
//! The reference part then runs the bare loop for the same time: a pacer process with the
//! simulator's pacing (`holder bench pacer`: sleep to an absolute deadline on the monotonic
//! clock, publish a joint state over iceoryx2, give the core up; a process of its own, as the
//! simulator is, so that each wake-up crosses between address spaces as the daemon's does) and a
//! waiter thread with the daemon's wake-up (the
//! same `wait` or `spin` on the same subscriber type, after the same real-time settings,
//! `holderd::rt::apply` with the configuration's `[realtime]` section). On each wake-up the
//! waiter spends the daemon's mean compute time of the system run, spinning on its own thread
//! CPU clock, and does nothing else. Its jitter and wake-up latency are what the machine allows;
//! the system's figures are read against them. Its CPU time per cycle and its overruns, with the
//! same exposure as the daemon's cycle but none of our code, show what the machine itself adds
//! to a cycle's thread CPU time (a host that holds a virtual CPU without reporting it as steal,
//! interrupts charged to the running thread).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use holder_log::{LogReader, Record};
use holder_msgs::{
    InstanceCleanup, Ipc, IpcConfig, JointCommandMode, JointState, joint_state_flags, monotonic_ns,
};
use holderd::config::{Loaded, RealtimeConfig};
use holderd::daemon::thread_cpu_ns;
use holderd::rt;

use crate::up::{UpOptions, UpReport, up};

/// Options of `holder bench loop`.
#[derive(Clone, Debug)]
pub struct LoopOptions {
    /// The robot's cycle rate, Hz.
    pub rate: f64,
    /// Seconds of the system run.
    pub seconds: f64,
    /// Seconds of the reference loop (default: `seconds`).
    pub reference_seconds: Option<f64>,
    /// Parts each run is split into, the system's and the reference's alternating (system,
    /// reference, system, ...), so that a machine whose load drifts during the run weighs on both
    /// alike; the figures are over all parts.
    pub rounds: u32,
    /// The daemon's wake-up mode: "wait" or "spin" (`realtime.wake`).
    pub wake: String,
    /// A daemon configuration to start from (its `[realtime]` section applies to both loops).
    pub config: Option<PathBuf>,
    /// Further daemon settings, `table.key=value`.
    pub set: Vec<String>,
    /// The histogram plot to draw (.png or .svg).
    pub plot: Option<PathBuf>,
    /// The workspace folder holding models/ and config/.
    pub root: PathBuf,
    /// Print the children's output.
    pub verbose: bool,
}

/// Percentiles of one histogram, ns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// Values recorded.
    pub n: u64,
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Largest value.
    pub max: u64,
    /// Mean.
    pub mean: f64,
}

impl Stats {
    /// The percentiles of `h` (all zero when it is empty).
    pub fn of(h: &Histogram<u64>) -> Stats {
        Stats {
            n: h.len(),
            p50: h.value_at_quantile(0.5),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            mean: h.mean(),
        }
    }
}

/// One measured quantity: the system's histogram and, where the bare loop has the same
/// quantity, the reference's.
#[derive(Clone, Debug)]
pub struct Metric {
    /// What it is.
    pub name: &'static str,
    /// The system's values, ns.
    pub system: Histogram<u64>,
    /// The reference loop's values, ns.
    pub reference: Option<Histogram<u64>>,
    /// Whether the system's value over the reference's is a figure of merit (the reference's
    /// compute time is the system's mean by construction: no ratio).
    pub ratio: bool,
}

/// What `holder bench loop` measured.
#[derive(Clone, Debug)]
pub struct LoopReport {
    /// The robot's cycle rate, Hz.
    pub rate: f64,
    /// Seconds of the system run and of the reference loop, in all.
    pub seconds: [f64; 2],
    /// Parts of each, alternating.
    pub rounds: u32,
    /// The wake-up mode.
    pub wake: String,
    /// The real-time settings the reference's waiter got (the daemon applies the same).
    pub applied: rt::Applied,
    /// The reference waiter's own CPU time over its run, as a share of one core (the cost of
    /// the wake-up mode: near 0 waiting, near 1 spinning).
    pub waiter_cpu_share: f64,
    /// Control cycles in the daemon's log.
    pub cycles: u64,
    /// Cycle-period jitter, wake-up latency, sample-to-command latency, compute time.
    pub metrics: [Metric; 4],
    /// Cycles late by the wall clock.
    pub overruns_wall: u64,
    /// Cycles whose own CPU time exceeded the budget.
    pub overruns_cpu: u64,
    /// Commands the robot flagged as late (after its deadline, half a period from the joint
    /// state), from the daemon's logged inputs.
    pub late_at_robot: u64,
    /// The reference loop's cycles and its overruns by the same rule: `[cycles, by the wall
    /// clock, by CPU time]`.
    pub reference_overruns: [u64; 3],
    /// CPU time the host took from this virtual machine (all its cores, the `steal` column of
    /// `/proc/stat`) during the system run and during the reference loop; `None` where the
    /// kernel does not report it.
    pub steal: [Option<Duration>; 2],
    /// The daemon's summary lines, one summary per round.
    pub summary: String,
}

/// The `steal` column (the eighth value) of the aggregate `cpu` line of a `/proc/stat` text, in
/// clock ticks; `None` for a text without one.
fn steal_ticks(stat: &str) -> Option<u64> {
    let line = stat
        .lines()
        .find(|l| l.split_whitespace().next() == Some("cpu"))?;
    line.split_whitespace().nth(8)?.parse().ok()
}

/// The machine's total steal time so far, from `/proc/stat`.
fn host_steal() -> Option<Duration> {
    let ticks = steal_ticks(&std::fs::read_to_string("/proc/stat").ok()?)?;
    // SAFETY: sysconf reads a constant of the system.
    let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (per_second > 0).then(|| Duration::from_secs_f64(ticks as f64 / per_second as f64))
}

/// The steal time between two readings.
fn steal_between(before: Option<Duration>, after: Option<Duration>) -> Option<Duration> {
    Some(after?.saturating_sub(before?))
}

fn histogram() -> Result<Histogram<u64>> {
    Ok(Histogram::new_with_bounds(1, 60_000_000_000, 3)?)
}

/// |period - nominal| of consecutive tick starts, ns, into `h`.
fn record_jitter(starts: &[u64], nominal_ns: u64, h: &mut Histogram<u64>) -> Result<()> {
    for w in starts.windows(2) {
        let period = w[1].saturating_sub(w[0]);
        h.record(period.abs_diff(nominal_ns).max(1))?;
    }
    Ok(())
}

/// What one system run's log says of its cycles.
struct Logged {
    /// Control cycles (`/controller/state` records).
    cycles: u64,
    /// Wake-up latency, sample-to-command latency, compute time, ns.
    histograms: [Histogram<u64>; 3],
    /// Cycles late by the wall clock, and over the CPU budget (`holderd::daemon::overran`).
    overruns: [u64; 2],
    /// Steps whose joint state carried the robot's `LATE_COMMAND` flag (`/controller/input`,
    /// which the logger never drops).
    late_at_robot: u64,
}

/// The daemon's per-cycle timing and the robot's late flags from its log.
fn read_log(path: &Path, period_ns: u64) -> Result<Logged> {
    let reader = LogReader::open(path).with_context(|| format!("the log {}", path.display()))?;
    let mut logged = Logged {
        cycles: 0,
        histograms: [histogram()?, histogram()?, histogram()?],
        overruns: [0; 2],
        late_at_robot: 0,
    };
    for item in reader.records() {
        let (_, record) = item.with_context(|| format!("a record of {}", path.display()))?;
        match record {
            Record::ControllerState(s) => {
                logged.cycles += 1;
                let [w, l, c] = [
                    s.wakeup_latency_ns,
                    s.sample_to_command_ns,
                    s.compute_time_ns,
                ];
                for (h, v) in logged.histograms.iter_mut().zip([w, l, c]) {
                    h.record(v.max(1))?;
                }
                let over = holderd::daemon::overran(l, c, period_ns);
                for (n, o) in logged.overruns.iter_mut().zip(over) {
                    *n += u64::from(o);
                }
            }
            Record::ControllerInput(i) => {
                logged.late_at_robot +=
                    u64::from(i.joint_flags & joint_state_flags::LATE_COMMAND != 0);
            }
            _ => {}
        }
    }
    Ok(logged)
}

/// What the bare reference loop measured: the pacer's jitter and what its waiter measured.
struct Reference {
    jitter: Histogram<u64>,
    waited: Waited,
}

/// What the reference's waiter measured.
struct Waited {
    wake: Histogram<u64>,
    /// The waiter's thread CPU time per cycle.
    compute: Histogram<u64>,
    /// `[cycles, by the wall clock, by CPU time]`.
    overruns: [u64; 3],
    applied: rt::Applied,
    /// Its CPU time over its wall time, as a share of one core.
    share: f64,
}

/// Spin until this thread has used `ns` of CPU time since `start` (its CPU clock's reading);
/// the thread CPU time used, which is more than `ns` when the machine held the thread.
fn spend_cpu(start: u64, ns: u64) -> u64 {
    loop {
        let used = thread_cpu_ns().saturating_sub(start);
        if used >= ns {
            return used;
        }
        std::hint::spin_loop();
    }
}

/// A joint state with this tick ends the reference loop.
const STOP_TICK: u64 = u64::MAX;

/// The bare reference loop: the simulator's pacing in a process of its own, the daemon's
/// wake-up in a thread of this one, over iceoryx2, for `seconds`; the waiter spends `work_ns`
/// of thread CPU time on each wake-up.
fn reference(
    rate: f64,
    seconds: f64,
    work_ns: u64,
    realtime: &RealtimeConfig,
    stop: &Arc<AtomicBool>,
) -> Result<Reference> {
    let dir = tempfile::tempdir().context("a folder for the reference loop's iceoryx2")?;
    let root = dir.path().to_path_buf();
    // After the waiter and the pacer's handles, the instance's objects in /dev/shm go.
    let _cleanup = InstanceCleanup::new(&root);
    let period = Duration::from_secs_f64(1.0 / rate);
    let nominal_ns = period.as_nanos() as u64;
    let ticks = (seconds * rate).round().max(2.0) as u64;
    let spin = realtime.wake == holderd::config::Wake::Spin;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();

    let waiter_root = root.clone();
    let rt_config = realtime.clone();
    let waiter_stop = stop.clone();
    let waiter = std::thread::spawn(move || -> Result<Waited> {
        let ipc = Ipc::open(IpcConfig::isolated(&waiter_root, "reference", "ref-waiter"))?;
        let mut sub = ipc.subscriber::<JointState>(&ipc.names().joint_state())?;
        let applied = rt::apply(&rt_config);
        let _ = ready_tx.send(());
        let mut wake = histogram()?;
        let mut compute = histogram()?;
        let mut overruns = [0u64; 3];
        let mut idle = Instant::now();
        let mut first: Option<(Instant, u64)> = None;
        let mut last = (Instant::now(), thread_cpu_ns());
        while !waiter_stop.load(Ordering::Relaxed) {
            // The daemon's wait for the robot, as in its loop.
            let js = if spin {
                let mut got = None;
                let until = Instant::now() + Duration::from_millis(20);
                while Instant::now() < until {
                    if let Some(s) = sub.recv()? {
                        got = Some(s);
                        break;
                    }
                    std::hint::spin_loop();
                }
                got
            } else {
                sub.wait(Duration::from_millis(20))?
            };
            let Some(js) = js else {
                if idle.elapsed() > Duration::from_secs(5) {
                    break;
                }
                continue;
            };
            let woke = monotonic_ns();
            if js.tick == STOP_TICK {
                break;
            }
            let cpu0 = thread_cpu_ns();
            let used = spend_cpu(cpu0, work_ns);
            let done = monotonic_ns();
            idle = Instant::now();
            wake.record(woke.saturating_sub(js.header.stamp_ns).max(1))?;
            compute.record(used.max(1))?;
            let [late, long] =
                holderd::daemon::overran(done.saturating_sub(js.header.stamp_ns), used, nominal_ns);
            overruns[0] += 1;
            overruns[1] += u64::from(late);
            overruns[2] += u64::from(long);
            last = (idle, cpu0 + used);
            first.get_or_insert(last);
        }
        // CPU time from the first wake-up to the last, over that wall time.
        let share = first.map_or(0.0, |(t0, c0)| {
            let wall = last.0.duration_since(t0).as_nanos() as f64;
            if wall > 0.0 {
                last.1.saturating_sub(c0) as f64 / wall
            } else {
                0.0
            }
        });
        Ok(Waited {
            wake,
            compute,
            overruns,
            applied,
            share,
        })
    });
    ready_rx
        .recv_timeout(Duration::from_secs(20))
        .context("the reference loop's waiter did not start")?;

    let starts = pacer_process(&root, rate, ticks, stop)?;
    let waited = waiter
        .join()
        .map_err(|_| anyhow::anyhow!("the reference loop's waiter panicked"))??;
    let mut jitter = histogram()?;
    record_jitter(&starts, nominal_ns, &mut jitter)?;
    Ok(Reference { jitter, waited })
}

/// The reference's pacer: the simulator's pacing and publish, `ticks` times, then the stop
/// tick; returns the monotonic time each tick started.
fn pace_reference(root: &Path, rate: f64, ticks: u64, stop: &AtomicBool) -> Result<Vec<u64>> {
    let period = Duration::from_secs_f64(1.0 / rate);
    let ipc = Ipc::open(IpcConfig::isolated(root, "reference", "ref-pacer"))?;
    let mut states = ipc.publisher::<JointState>(&ipc.names().joint_state())?;
    // Let the subscriber see the new publisher before the first sample.
    std::thread::sleep(Duration::from_millis(200));
    let mut starts = Vec::with_capacity(ticks as usize);
    let mut msg = JointState::new(6, JointCommandMode::Position);
    let mut next = Instant::now();
    for tick in 0..ticks {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        starts.push(monotonic_ns());
        msg.tick = tick;
        states.send(&msg)?;
        // The simulator gives its core up right after the joint state (its real-time loop):
        // the waiter is woken on this core and otherwise waits for the sleep below.
        std::thread::yield_now();
        // The simulator's own pacing.
        holder_sim::process::pace(&mut next, period);
    }
    msg.tick = STOP_TICK;
    states.send(&msg)?;
    Ok(starts)
}

/// `holder bench pacer`: `pace_reference` in a process of its own, the tick starts written to
/// `out` as a pacing log. SIGINT or SIGTERM ends the pacing early; the ticks so far are written.
pub fn run_pacer(root: &Path, rate: f64, ticks: u64, out: &Path) -> Result<()> {
    if !(rate.is_finite() && rate > 0.0) {
        bail!("--rate must be positive, not {rate}");
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let starts = pace_reference(root, rate, ticks, &stop)?;
    holder_sim::process::write_pacing_log(out, &starts)
}

/// Runs the pacer as a child process (`holder bench pacer`), as the simulator is one, and reads
/// its tick starts back. When `stop` is raised the pacer is told to stop (SIGTERM) and the ticks
/// it paced so far are read, as a stopped system run keeps its cycles.
fn pacer_process(root: &Path, rate: f64, ticks: u64, stop: &AtomicBool) -> Result<Vec<u64>> {
    let out = root.join("pacing.bin");
    let exe = std::env::current_exe().context("cannot find the holder executable")?;
    let mut child = std::process::Command::new(exe)
        .args(["bench", "pacer", "--iceoryx-root"])
        .arg(root)
        .args([
            "--rate",
            &rate.to_string(),
            "--ticks",
            &ticks.to_string(),
            "--out",
        ])
        .arg(&out)
        .stdin(std::process::Stdio::null())
        .spawn()
        .context("cannot start the reference's pacer")?;
    let mut told = false;
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if stop.load(Ordering::Relaxed) && !told {
            crate::up::terminate(&mut child);
            told = true;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    if !status.success() {
        bail!("the reference's pacer failed ({status})");
    }
    holder_sim::process::read_pacing_log(&out)
}

/// Refuses options the bench cannot run, before anything starts; returns the reference loop's
/// seconds.
fn check_options(opts: &LoopOptions) -> Result<f64> {
    if !(opts.rate.is_finite() && opts.rate > 0.0 && opts.rate <= 20_000.0) {
        bail!("--rate must be in (0, 20000] Hz, not {}", opts.rate);
    }
    if !(opts.seconds.is_finite() && opts.seconds >= 1.0) {
        bail!("--seconds must be at least 1, not {}", opts.seconds);
    }
    let ref_seconds = opts.reference_seconds.unwrap_or(opts.seconds);
    if !(ref_seconds.is_finite() && ref_seconds > 0.0) {
        bail!("--reference-seconds must be positive, not {ref_seconds}");
    }
    if !matches!(opts.wake.as_str(), "wait" | "spin") {
        bail!("--wake must be wait or spin, not {}", opts.wake);
    }
    if let Some(p) = &opts.plot {
        crate::loop_plot::check_path(p)?;
    }
    if opts.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    if opts.seconds / f64::from(opts.rounds) < 1.0 {
        bail!(
            "--seconds {} in {} rounds leaves under 1 s of the system in each",
            opts.seconds,
            opts.rounds
        );
    }
    Ok(ref_seconds)
}

/// Adds `part` to a steal total; either unknown leaves it unknown.
fn add_steal(total: &mut Option<Duration>, part: Option<Duration>) {
    *total = total.zip(part).map(|(a, b)| a + b);
}

/// The figures of every round so far, the system's and the reference's.
struct Totals {
    /// The system's cycle-period jitter, wake-up, sample-to-command and compute, ns.
    system: [Histogram<u64>; 4],
    /// The reference's jitter, wake-up and compute, ns.
    reference: [Histogram<u64>; 3],
    cycles: u64,
    overruns_wall: u64,
    overruns_cpu: u64,
    late_at_robot: u64,
    reference_overruns: [u64; 3],
    steal: [Option<Duration>; 2],
    summary: String,
    /// The reference waiter's CPU share of each round.
    shares: Vec<f64>,
    applied: Option<rt::Applied>,
}

impl Totals {
    fn new() -> Result<Totals> {
        Ok(Totals {
            system: [histogram()?, histogram()?, histogram()?, histogram()?],
            reference: [histogram()?, histogram()?, histogram()?],
            cycles: 0,
            overruns_wall: 0,
            overruns_cpu: 0,
            late_at_robot: 0,
            reference_overruns: [0; 3],
            steal: [Some(Duration::ZERO); 2],
            summary: String::new(),
            shares: Vec::new(),
            applied: None,
        })
    }

    /// Adds a system round: its tick starts (monotonic ns, at `period_ns`), what its log says,
    /// and the daemon's summary.
    fn add_system(
        &mut self,
        starts: &[u64],
        period_ns: u64,
        logged: &Logged,
        summary: &str,
    ) -> Result<()> {
        let [jitter, wake, latency, compute] = &mut self.system;
        record_jitter(starts, period_ns, jitter)?;
        if logged.cycles == 0 || starts.len() < 2 {
            bail!("the system run recorded no cycles");
        }
        self.cycles += logged.cycles;
        self.overruns_wall += logged.overruns[0];
        self.overruns_cpu += logged.overruns[1];
        self.late_at_robot += logged.late_at_robot;
        let [w, l, c] = &logged.histograms;
        for (total, part) in [(wake, w), (latency, l), (compute, c)] {
            total.add(part).context("merging the rounds' histograms")?;
        }
        self.summary.push_str(summary);
        Ok(())
    }

    /// Adds a reference round.
    fn add_reference(&mut self, bare: Reference) -> Result<()> {
        if bare.waited.wake.is_empty() {
            bail!("the reference loop recorded no wake-ups");
        }
        let [jitter, wake, compute] = &mut self.reference;
        for (total, part) in [
            (jitter, &bare.jitter),
            (wake, &bare.waited.wake),
            (compute, &bare.waited.compute),
        ] {
            total.add(part).context("merging the rounds' histograms")?;
        }
        for (total, part) in self.reference_overruns.iter_mut().zip(bare.waited.overruns) {
            *total += part;
        }
        self.shares.push(bare.waited.share);
        self.applied.get_or_insert(bare.waited.applied);
        Ok(())
    }

    /// The report of the rounds, the reference having run for `ref_seconds` in all.
    fn into_report(self, opts: &LoopOptions, ref_seconds: f64) -> LoopReport {
        let [jitter, wake, latency, compute] = self.system;
        let [ref_jitter, ref_wake, ref_compute] = self.reference;
        LoopReport {
            rate: opts.rate,
            seconds: [opts.seconds, ref_seconds],
            rounds: opts.rounds,
            wake: opts.wake.clone(),
            applied: self.applied.unwrap_or_default(),
            waiter_cpu_share: self.shares.iter().sum::<f64>() / self.shares.len().max(1) as f64,
            cycles: self.cycles,
            metrics: [
                Metric {
                    name: "robot cycle-period jitter",
                    system: jitter,
                    reference: Some(ref_jitter),
                    ratio: true,
                },
                Metric {
                    name: "holderd wake-up latency",
                    system: wake,
                    reference: Some(ref_wake),
                    ratio: true,
                },
                Metric {
                    name: "sample-to-command",
                    system: latency,
                    reference: None,
                    ratio: false,
                },
                Metric {
                    name: "compute (thread CPU time)",
                    system: compute,
                    reference: Some(ref_compute),
                    ratio: false,
                },
            ],
            overruns_wall: self.overruns_wall,
            overruns_cpu: self.overruns_cpu,
            late_at_robot: self.late_at_robot,
            reference_overruns: self.reference_overruns,
            steal: self.steal,
            summary: self.summary,
        }
    }
}

/// Round `round`'s system run: `holder up` in real time for `seconds` with the simulator's
/// pacing log, logged into `dir`; returns the run, its tick starts (monotonic ns) and the
/// host's steal time over it.
fn system_round(
    opts: &LoopOptions,
    round: u32,
    seconds: f64,
    set: &[String],
    dir: &Path,
    stop: &Arc<AtomicBool>,
) -> Result<(UpReport, Vec<u64>, Option<Duration>)> {
    let log = dir.join(format!("bench-loop-{round}.mcap"));
    let pacing = dir.join(format!("pacing-{round}.bin"));
    let up_opts = UpOptions {
        scenario: "push-x".into(),
        level: "command".into(),
        mode: "realtime".into(),
        log,
        config: opts.config.clone(),
        plant: "nominal".into(),
        seed: 1,
        duration: Some(seconds),
        rate: opts.rate,
        set: set.to_vec(),
        sim_args: vec!["--pacing-log".into(), pacing.display().to_string()],
        root: opts.root.clone(),
        verbose: opts.verbose,
        iceoryx_root: None,
    };
    let steal_start = host_steal();
    let run = up(&up_opts, stop.clone())?;
    let steal = steal_between(steal_start, host_steal());
    if !run.clean {
        bail!("the system run did not end cleanly:\n{}", run.summary);
    }
    let starts = holder_sim::process::read_pacing_log(&pacing)?;
    Ok((run, starts, steal))
}

/// Run the system in real time, then the reference loop, and gather the figures.
pub fn bench_loop(opts: &LoopOptions, stop: Arc<AtomicBool>) -> Result<LoopReport> {
    let ref_seconds = check_options(opts)?;
    let rounds = f64::from(opts.rounds);
    let period_ns = (1e9 / opts.rate).round() as u64;
    let dir = tempfile::tempdir().context("a folder for the run's log")?;
    let mut set = vec![format!("realtime.wake={:?}", opts.wake)];
    set.extend(opts.set.iter().cloned());
    // One file, so every cycle is read back.
    set.extend(["log.rotate_mb=0".to_string(), "log.rotate_s=0".to_string()]);

    // The daemon's effective real-time settings, for the reference's waiter (refused here, as
    // the daemon would refuse them, before anything starts).
    let base = match &opts.config {
        Some(p) => Loaded::from_file(p)?,
        None => Loaded::defaults(),
    };
    let realtime = base.with_overrides(&set)?.config.realtime;

    let mut totals = Totals::new()?;
    for round in 0..opts.rounds {
        if round > 0 && stop.load(Ordering::Relaxed) {
            break;
        }
        let seconds = opts.seconds / rounds;
        let (run, starts, steal) = system_round(opts, round, seconds, &set, dir.path(), &stop)?;
        add_steal(&mut totals.steal[0], steal);
        let logged = read_log(&run.log, period_ns)?;
        totals.add_system(&starts, period_ns, &logged, &run.summary)?;

        let steal_ref = host_steal();
        // The reference's waiter spends this round's mean compute time on each wake-up.
        let bare = reference(
            opts.rate,
            ref_seconds / rounds,
            logged.histograms[2].mean().round() as u64,
            &realtime,
            &stop,
        )?;
        add_steal(&mut totals.steal[1], steal_between(steal_ref, host_steal()));
        totals.add_reference(bare)?;
    }
    Ok(totals.into_report(opts, ref_seconds))
}

/// The report as the lines a person reads.
pub fn render(r: &LoopReport) -> String {
    let us = |ns: u64| ns as f64 * 1e-3;
    let row = |label: &str, s: &Stats| {
        format!(
            "  {label:<30} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>8}\n",
            us(s.p50),
            us(s.p99),
            us(s.p999),
            us(s.max),
            s.mean * 1e-3,
            s.n
        )
    };
    let a = &r.applied;
    let mut out = format!(
        "loop timing: {} Hz, system {:.1} s, reference {:.1} s{}, wake {}, SCHED_FIFO {}, CPU {}, mlockall {}\n",
        r.rate,
        r.seconds[0],
        r.seconds[1],
        if r.rounds > 1 {
            format!(", alternating in {} rounds", r.rounds)
        } else {
            String::new()
        },
        r.wake,
        if a.priority > 0 {
            a.priority.to_string()
        } else {
            "off".into()
        },
        a.cpu.map_or("any".to_string(), |c| c.to_string()),
        if a.mlockall { "on" } else { "off" },
    );
    out.push_str(&format!(
        "  {:<30} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}\n",
        "(us)", "p50", "p99", "p99.9", "max", "mean", "n"
    ));
    let mut ratios = Vec::new();
    for m in &r.metrics {
        let s = Stats::of(&m.system);
        out.push_str(&row(m.name, &s));
        if let Some(h) = &m.reference {
            let rs = Stats::of(h);
            out.push_str(&row("  bare reference loop", &rs));
            if !m.ratio {
                continue;
            }
            let ratio = |a: u64, b: u64| a as f64 / b.max(1) as f64;
            ratios.push(format!(
                "{} p50 x{:.2}, p99 x{:.2}",
                m.name,
                ratio(s.p50, rs.p50),
                ratio(s.p99, rs.p99)
            ));
        }
    }
    out.push_str(&format!(
        "  overruns: {} by the wall clock, {} by CPU time, of {} cycles\n",
        r.overruns_wall, r.overruns_cpu, r.cycles
    ));
    out.push_str(&format!(
        "  commands the robot took as late (past half a period): {}\n",
        r.late_at_robot
    ));
    let [n, late, long] = r.reference_overruns;
    out.push_str(&format!(
        "  overruns of the bare reference loop: {late} by the wall clock, {long} by CPU time, of {n} cycles\n"
    ));
    let ms = |d: Option<Duration>| {
        d.map_or("not reported".to_string(), |d| {
            format!("{:.0} ms", d.as_secs_f64() * 1e3)
        })
    };
    out.push_str(&format!(
        "  host steal (all cores): {} during the system run, {} during the reference\n",
        ms(r.steal[0]),
        ms(r.steal[1])
    ));
    out.push_str(&format!(
        "  reference waiter CPU: {:.1} % of one core ({})\n",
        r.waiter_cpu_share * 100.0,
        r.wake
    ));
    out.push_str(&format!("  against the reference: {}\n", ratios.join("; ")));
    // A late command can make the robot hold (its command timeout): the daemon's faults say
    // whether the loop kept up, in every round.
    let faults: Vec<&str> = r
        .summary
        .lines()
        .filter_map(|l| l.trim_start().strip_prefix("faults: "))
        .collect();
    if !faults.is_empty() {
        let raised: Vec<&str> = faults.into_iter().filter(|f| *f != "none").collect();
        out.push_str(&format!(
            "  daemon faults: {}\n",
            if raised.is_empty() {
                "none".to_string()
            } else {
                raised.join("; ")
            }
        ));
    }
    out
}

/// `holder bench loop` as the binary runs it.
pub fn run_cli(opts: &LoopOptions) -> Result<std::process::ExitCode> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let order = if opts.rounds > 1 {
        format!(
            "alternating with the bare reference loop in {} rounds",
            opts.rounds
        )
    } else {
        "then the bare reference loop".to_string()
    };
    eprintln!(
        "holder bench loop: the system in real time at {} Hz for {} s (wake {}), {order}",
        opts.rate, opts.seconds, opts.wake
    );
    let report = bench_loop(opts, stop)?;
    print!("{}", render(&report));
    if let Some(p) = &opts.plot {
        crate::loop_plot::draw(&report, p)?;
        println!("  plot: {}", p.display());
    }
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steal_is_the_eighth_value_of_the_cpu_line() {
        let stat = "cpu  4705 150 1120 16250 520 0 12 377 0 0\n\
                    cpu0 2000 75 560 8125 260 0 6 190 0 0\n\
                    intr 1234 5\n";
        assert_eq!(steal_ticks(stat), Some(377));
        // An old kernel's line without the column, and a text without the line.
        assert_eq!(steal_ticks("cpu  4705 150 1120 16250 520 0 12\n"), None);
        assert_eq!(steal_ticks("cpu0 1 2 3 4 5 6 7 8 9\n"), None);
        assert_eq!(
            steal_between(
                Some(Duration::from_millis(30)),
                Some(Duration::from_millis(80))
            ),
            Some(Duration::from_millis(50))
        );
        assert_eq!(steal_between(None, Some(Duration::from_millis(80))), None);
    }

    #[test]
    fn the_reference_cycle_spends_the_cpu_time_it_is_given() {
        for ns in [0, 20_000, 300_000] {
            let wall = Instant::now();
            let before = thread_cpu_ns();
            let used = spend_cpu(before, ns);
            let after = thread_cpu_ns();
            assert!(used >= ns, "{used} ns for {ns}");
            // The thread's own clock moved by what was reported, and the wall clock by at
            // least that much.
            assert!(after - before >= used, "{} < {used}", after - before);
            assert!(wall.elapsed().as_nanos() as u64 >= used);
        }
    }

    #[test]
    fn a_logs_cycles_overruns_and_late_flags_are_counted() {
        use holder_log::{
            ControllerInputRecord, ControllerStateRecord, LogHeader, Logger, LoggerConfig,
            SnapshotRecord,
        };
        let dir = tempfile::tempdir().unwrap();
        let header = LogHeader {
            urdf: "<robot name=\"r\"><link name=\"base_link\"/></robot>".into(),
            config_toml: String::new(),
            joint_names: (1..=6).map(|i| format!("joint_{i}")).collect(),
            frame_names: vec!["world".into()],
            metadata: Vec::new(),
            snapshot: SnapshotRecord::new(0, 0, b"").unwrap(),
        };
        let (logger, handle) = Logger::start(LoggerConfig::new(dir.path(), "t"), header).unwrap();
        let period = 1_000_000;
        // 100 steps: every 7th flagged late by the robot (15 of them) beside other flags;
        // sample-to-command over a period on every 10th (10), compute over half a period on
        // ticks 3 and 4 (2).
        for tick in 0..100u64 {
            let mut joint_flags = joint_state_flags::SIMULATED;
            if tick % 7 == 0 {
                joint_flags |= joint_state_flags::LATE_COMMAND;
            }
            if tick == 50 {
                joint_flags |= joint_state_flags::BRAKED;
            }
            let input = ControllerInputRecord {
                tick,
                joint_flags,
                ..Default::default()
            };
            let state = ControllerStateRecord {
                tick,
                wakeup_latency_ns: 5_000 + tick,
                sample_to_command_ns: if tick % 10 == 0 { period + 1 } else { 20_000 },
                compute_time_ns: if tick == 3 || tick == 4 {
                    period / 2 + 1
                } else {
                    8_000
                },
                ..Default::default()
            };
            handle.push(Record::ControllerInput(input)).unwrap();
            handle.push(Record::ControllerState(state)).unwrap();
        }
        let files = logger.finish().unwrap().files;
        let logged = read_log(&files[0], period).unwrap();
        assert_eq!(logged.cycles, 100);
        assert_eq!(logged.late_at_robot, 15);
        assert_eq!(logged.overruns, [10, 2]);
        assert_eq!(logged.histograms[0].len(), 100);
        let [wake, _, compute] = &logged.histograms;
        assert!(wake.equivalent(wake.max(), 5_099), "{}", wake.max());
        assert!(compute.equivalent(compute.value_at_quantile(0.5), 8_000));
    }

    #[test]
    fn jitter_is_the_distance_of_each_period_from_the_nominal_one() {
        let mut h = histogram().unwrap();
        // Periods of 1000, 1200 and 900 us against 1000 us nominal.
        record_jitter(&[0, 1_000_000, 2_200_000, 3_100_000], 1_000_000, &mut h).unwrap();
        assert_eq!(h.len(), 3);
        assert_eq!(h.min(), 1);
        assert_eq!(h.max(), h.highest_equivalent(200_000));
        assert!(h.equivalent(h.value_at_quantile(0.5), 100_000));
    }

    #[test]
    fn bad_options_are_refused_before_anything_starts() {
        let opts = LoopOptions {
            rate: 1000.0,
            seconds: 3.0,
            reference_seconds: None,
            rounds: 1,
            wake: "poll".into(),
            config: None,
            set: vec![],
            plot: None,
            root: crate::up::find_root(),
            verbose: false,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let e = bench_loop(&opts, stop.clone()).unwrap_err().to_string();
        assert!(e.contains("--wake"), "{e}");
        let e = bench_loop(
            &LoopOptions {
                wake: "wait".into(),
                seconds: 0.5,
                ..opts.clone()
            },
            stop.clone(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("--seconds"), "{e}");
        let e = bench_loop(
            &LoopOptions {
                wake: "wait".into(),
                plot: Some("timing.pdf".into()),
                ..opts.clone()
            },
            stop.clone(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(".png or .svg"), "{e}");
        for (rounds, what) in [(0, "--rounds"), (4, "under 1 s")] {
            let e = bench_loop(
                &LoopOptions {
                    wake: "wait".into(),
                    rounds,
                    ..opts.clone()
                },
                stop.clone(),
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains(what), "{rounds} rounds: {e}");
        }
    }

    #[test]
    fn the_pacer_refuses_a_rate_it_cannot_keep_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("pacing.bin");
        for rate in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            let e = run_pacer(dir.path(), rate, 10, &out)
                .unwrap_err()
                .to_string();
            assert!(e.contains("--rate"), "{e}");
        }
        assert!(!out.exists());
    }
}
