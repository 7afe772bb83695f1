//! The simulator as a process, implementing the robot side of `docs/robot-interface.md`.
//!
//! Per tick k: (1) the load cell's record for tick k goes out over RDT (`rdt_sequence = k`),
//! (2) the joint state with `tick = k` and the ground truth are published over iceoryx2,
//! (3) the command answering tick k is taken, (4) the world steps to tick k + 1. In real time
//! (1) comes after the joint state, once the daemon has had the core (see the loop).
//!
//! Pairing rule: the controller's step for joint state k uses the newest wrench with
//! `rdt_sequence <= k`. In lockstep the record for tick k is sent before the joint state for
//! tick k and the controller waits a bounded time for it, so the pair is always complete; in
//! real time the controller does not wait and mostly pairs the record of tick k - 1.
//!
//! Time modes: in real time each tick starts on a wall-clock period and the command must arrive
//! within half a period; in lockstep the simulator waits up to `lockstep_wait` for the command
//! answering tick k, then treats the cycle as missed. Lockstep runs are deterministic: the
//! physics and the noise depend only on the scenario, the seeds and the commands.
//!
//! RDT fault injection (seeded): dropped, duplicated and reordered records, a frozen sensor
//! (the same record, sequence included, from a time on), a saturated sensor (every axis at
//! its range from a time on) and a one-record force spike.
//!
//! Robot-side fault injection ([`RobotFaults`]): a joint state sent twice (a repeated tick), an
//! older joint state sent after the current one (out of order), one joint state whose reported
//! position jumps (a measurement glitch: the arm itself does not move), a pause in the joint
//! states (the robot falls silent for a while), and the operator's enabling pedal released.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use holder_ft::rdt::RdtRecord;
use holder_ft::server::{RdtServer, ServerEvent};
use holder_msgs::{
    Ipc, IpcConfig, JointCommand, JointCommandMode, JointState as JointStateMsg, OperatorRequest,
    Publisher, SimTruth, Subscriber, joint_state_flags,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::servo::{Command, Mode};
use crate::sim::{DOF, Sim, StepOutput};

/// How simulated time relates to the wall clock (`holder-sim --mode`, `holder up --mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TimeMode {
    /// Paced by the wall clock.
    Realtime,
    /// Each step waits for the command answering the previous joint state.
    Lockstep,
}

/// RDT fault injection.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RdtFaults {
    /// Probability of dropping a record, percent.
    pub drop_percent: f64,
    /// Probability of sending a record twice, percent.
    pub duplicate_percent: f64,
    /// Probability of holding a record back and sending it after the next one, percent.
    pub reorder_percent: f64,
    /// From this simulation time on (s), repeat the last record unchanged.
    pub frozen_after: Option<f64>,
    /// From this simulation time on (s), report every axis at its range.
    pub saturated_after: Option<f64>,
    /// At this simulation time (s), add [`RdtFaults::spike_force`] to one record's force
    /// along the sensor's x axis.
    pub spike_at: Option<f64>,
    /// The spike's force, N.
    pub spike_force: f64,
    /// Seed of the fault draws.
    pub seed: u64,
}

/// Faults of the robot's joint states and of the operator's pedal, each at a simulation time, s.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotFaults {
    /// Send the joint state of this tick twice (a repeated tick).
    pub repeat_at: Option<f64>,
    /// After this tick's joint state, send the previous tick's again (out of order).
    pub reorder_at: Option<f64>,
    /// Report joint 1's position `jump_rad` off for one tick (the arm does not move).
    pub jump_at: Option<f64>,
    /// The reported jump, rad.
    pub jump_rad: f64,
    /// Send no joint state for `pause_ms` of wall time before this tick's.
    pub pause_at: Option<f64>,
    /// The pause, ms of wall time.
    pub pause_ms: f64,
    /// The operator releases the enabling pedal (no more deadman heartbeats).
    pub deadman_stop_at: Option<f64>,
    /// From this tick on, take the daemon's commands as late for `late_cycles` ticks: the robot
    /// keeps its last target, as when a command misses its deadline.
    pub late_at: Option<f64>,
    /// The ticks whose commands come late.
    pub late_cycles: u64,
}

impl RobotFaults {
    /// Whether a fault set at `at` falls on the tick at simulation time `time` (s), `dt` (s).
    fn hits(at: Option<f64>, time: f64, dt: f64) -> bool {
        Self::within(at, 1, time, dt)
    }

    /// Whether the tick at `time` is one of the `cycles` ticks from the fault's time `at`.
    fn within(at: Option<f64>, cycles: u64, time: f64, dt: f64) -> bool {
        at.is_some_and(|t0| time >= t0 - 0.5 * dt && time < t0 + (cycles as f64 - 0.5) * dt)
    }
}

/// Where and how the process talks.
#[derive(Clone, Debug)]
pub struct ProcessConfig {
    /// Time mode.
    pub mode: TimeMode,
    /// iceoryx2 service prefix.
    pub prefix: String,
    /// iceoryx2 root directory (an isolated instance), or the system-wide one.
    pub iceoryx_root: Option<PathBuf>,
    /// RDT UDP address to bind (port 0 picks a free port).
    pub rdt_bind: String,
    /// Simulated time to run, s.
    pub duration: f64,
    /// Longest lockstep wait for a command, s (the contract's bound is 1 s).
    pub lockstep_wait: f64,
    /// RDT fault injection.
    pub faults: RdtFaults,
    /// Joint-state and pedal fault injection.
    pub robot: RobotFaults,
    /// Play the scenario's operator requests and deadman pedal (off when a person drives the
    /// daemon with `holder ctl`).
    pub operator: bool,
    /// Write the monotonic time (ns, the clock of every message stamp) at which each tick
    /// started to this file, as little-endian u64, at the end of the run: the pacing's cycle
    /// periods, for `holder bench loop`. The buffer is allocated before the first tick.
    pub pacing_log: Option<PathBuf>,
}

/// The real-time loop's pacing: advance the deadline `next` by one `period` and sleep until it
/// (on the monotonic clock). Held up for more than two periods (this process has no real-time
/// priority, or a debugger stopped it), the pacing restarts from now rather than catch up with a
/// burst of ticks no robot would send, which the daemon and the sensor path would have to
/// answer faster than their own cycle. `holder bench loop`'s reference pacer runs the same.
pub fn pace(next: &mut Instant, period: Duration) {
    *next += period;
    let now = Instant::now();
    if *next > now {
        std::thread::sleep(*next - now);
    } else if now - *next > period * 2 {
        *next = now;
    }
}

/// Writes a pacing log: the monotonic time (ns) each tick started, as little-endian u64.
pub fn write_pacing_log(path: &std::path::Path, starts: &[u64]) -> Result<()> {
    let bytes: Vec<u8> = starts.iter().flat_map(|t| t.to_le_bytes()).collect();
    std::fs::write(path, bytes)
        .with_context(|| format!("writing the pacing log {}", path.display()))
}

/// Reads a pacing log back (see [`write_pacing_log`]); a file that is not a whole number of
/// time stamps is refused with its size.
pub fn read_pacing_log(path: &std::path::Path) -> Result<Vec<u64>> {
    let bytes =
        std::fs::read(path).with_context(|| format!("the pacing log {}", path.display()))?;
    if bytes.len() % 8 != 0 {
        anyhow::bail!(
            "{}: {} bytes is not a whole number of u64 time stamps",
            path.display(),
            bytes.len()
        );
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
        .collect())
}

/// What a run did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunSummary {
    /// Steps taken.
    pub steps: u64,
    /// Cycles without a command for their tick.
    pub missed_commands: u64,
    /// Commands refused, by the process (malformed) or by the servo (mode rules, non-finite
    /// values): the joint states that reported a refusal.
    pub refused_commands: u64,
    /// Commands that arrived after their deadline (real time only).
    pub late_commands: u64,
    /// RDT records sent.
    pub records_sent: u64,
    /// Wall-clock time, s.
    pub wall_seconds: f64,
}

fn command_of(msg: &JointCommand) -> Option<Command<DOF>> {
    if msg.n as usize != DOF {
        return None;
    }
    let mut values = [0.0; DOF];
    values.copy_from_slice(&msg.values[..DOF]);
    let mut ff = [0.0; DOF];
    ff.copy_from_slice(&msg.velocity_ff[..DOF]);
    match msg.mode().ok()? {
        JointCommandMode::Position => Some(Command::Position { q: values, qd: ff }),
        JointCommandMode::Torque => Some(Command::Torque { tau: values }),
        JointCommandMode::Hold => Some(Command::Hold),
        JointCommandMode::Brake => Some(Command::Brake),
    }
}

fn mode_code(mode: Mode) -> JointCommandMode {
    match mode {
        Mode::Position => JointCommandMode::Position,
        Mode::Torque => JointCommandMode::Torque,
        Mode::Hold => JointCommandMode::Hold,
        Mode::Brake => JointCommandMode::Brake,
    }
}

fn state_message(out: &StepOutput) -> JointStateMsg {
    let s = &out.state;
    let mut msg = JointStateMsg::new(DOF as u32, mode_code(s.mode));
    msg.tick = s.tick;
    msg.sim_time_ns = (s.time * 1e9).round() as u64;
    msg.position[..DOF].copy_from_slice(&s.q);
    msg.velocity[..DOF].copy_from_slice(&s.qd);
    msg.torque[..DOF].copy_from_slice(&s.tau);
    msg.flags = joint_state_flags::SIMULATED;
    if s.braked {
        msg.flags |= joint_state_flags::BRAKED;
    }
    if s.command_timeout {
        msg.flags |= joint_state_flags::COMMAND_TIMEOUT;
    }
    if s.command_refused {
        msg.flags |= joint_state_flags::COMMAND_REFUSED;
    }
    if s.late_command {
        msg.flags |= joint_state_flags::LATE_COMMAND;
    }
    msg
}

fn truth_message(out: &StepOutput) -> SimTruth {
    let t = &out.truth;
    let mut msg = SimTruth::new(out.state.tick);
    msg.hand_force = t.hand_force.into();
    msg.hand_torque = t.hand_moment.into();
    msg.hand_point = t.hand_point.into();
    msg.body_wall_force = t.wall.lateral.into();
    let z = t.tool_pose.rotation * nalgebra::Vector3::z();
    msg.axial_friction = t.wall.axial.dot(&z);
    let p = t.tool_pose.translation.vector;
    let q = t.tool_pose.rotation.quaternion();
    msg.tool_pose = [p.x, p.y, p.z, q.i, q.j, q.k, q.w];
    msg.rcm_error_true_m = if t.wall.engaged {
        t.wall.offset.norm()
    } else {
        f64::NAN
    };
    msg.port_position = (t.wall.point + t.wall.offset).into();
    msg.sim_time_ns = (out.state.time * 1e9).round() as u64;
    msg
}

/// The RDT side: streaming, software bias and fault injection.
struct RdtDevice {
    server: RdtServer,
    faults: RdtFaults,
    rng: ChaCha8Rng,
    held_back: Option<RdtRecord>,
    frozen: Option<RdtRecord>,
    bias: [i32; 6],
    range_counts: [i32; 6],
    counts_per_force: f64,
    dt: f64,
}

impl RdtDevice {
    /// Binds the device on `config.rdt_bind` for `sim`'s load cell (its range in counts is what
    /// the saturated-sensor fault reports), the fault draws seeded by `config.faults.seed`.
    fn bind(sim: &Sim, config: &ProcessConfig) -> Result<Self> {
        let server = RdtServer::bind(config.rdt_bind.as_str())
            .with_context(|| format!("binding RDT on {}", config.rdt_bind))?;
        let cell = sim.loadcell_config();
        let range_counts = core::array::from_fn(|i| {
            let per = if i < 3 {
                cell.counts_per_force
            } else {
                cell.counts_per_torque
            };
            (cell.range[i] * per)
                .round()
                .clamp(i32::MIN as f64, i32::MAX as f64) as i32
        });
        Ok(Self {
            server,
            rng: ChaCha8Rng::seed_from_u64(config.faults.seed),
            faults: config.faults.clone(),
            held_back: None,
            frozen: None,
            bias: [0; 6],
            range_counts,
            counts_per_force: cell.counts_per_force,
            dt: sim.dt(),
        })
    }

    /// Sends the record of `tick` at `time` (s) with the load cell's `counts`, after a bias
    /// request's software bias and the configured faults.
    fn publish(&mut self, time: f64, tick: u64, counts: [i32; 6]) -> Result<()> {
        for event in self.server.poll().context("RDT socket")? {
            if let ServerEvent::Bias { .. } = event {
                // Software bias: the device subtracts the reading at the moment of the request.
                self.bias = counts;
            }
        }
        let mut record = RdtRecord {
            rdt_sequence: tick as u32,
            ft_sequence: tick as u32,
            status: 0,
            counts: core::array::from_fn(|i| counts[i].saturating_sub(self.bias[i])),
        };
        if self.faults.saturated_after.is_some_and(|t0| time >= t0) {
            record.counts = self.range_counts;
        }
        if RobotFaults::hits(self.faults.spike_at, time, self.dt) {
            let extra = (self.faults.spike_force * self.counts_per_force).round();
            let x = f64::from(record.counts[0]) + extra;
            record.counts[0] = x.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
        }
        if self.faults.frozen_after.is_some_and(|t0| time >= t0) {
            record = *self.frozen.get_or_insert(record);
        }
        let roll = |rng: &mut ChaCha8Rng, percent: f64| {
            percent > 0.0 && rng.random::<f64>() * 100.0 < percent
        };
        if roll(&mut self.rng, self.faults.drop_percent) {
            return Ok(());
        }
        if self.held_back.is_none() && roll(&mut self.rng, self.faults.reorder_percent) {
            self.held_back = Some(record);
            return Ok(());
        }
        self.server.send_record(&record).context("RDT send")?;
        if let Some(late) = self.held_back.take() {
            self.server.send_record(&late).context("RDT send")?;
        }
        if roll(&mut self.rng, self.faults.duplicate_percent) {
            self.server.send_record(&record).context("RDT send")?;
        }
        Ok(())
    }
}

/// Runs the world as the robot process until `duration` or until `stop` is raised. `ready` is
/// called once with the bound RDT address, when the services exist.
///
/// The run's lifecycle: start (the iceoryx2 ports and the RDT device open), one cycle per tick
/// (paced by the wall clock in real time), finish (the pacing log written, the summary).
pub fn run(
    sim: Sim,
    config: &ProcessConfig,
    stop: Arc<AtomicBool>,
    ready: impl FnOnce(std::net::SocketAddr),
) -> Result<RunSummary> {
    let mut robot = Robot::start(sim, config)?;
    ready(robot.device.server.local_addr()?);

    let period = Duration::from_secs_f64(robot.sim.dt());
    let steps = (config.duration / robot.sim.dt()).round() as u64;
    let started = Instant::now();
    let mut next = started;
    // Allocated before the first tick: the loop records its start times without allocating.
    let mut tick_starts: Vec<u64> = Vec::with_capacity(if config.pacing_log.is_some() {
        steps as usize
    } else {
        0
    });
    for _ in 0..steps {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if config.pacing_log.is_some() {
            tick_starts.push(holder_msgs::monotonic_ns());
        }
        robot.cycle(steps, &stop)?;
        if config.mode == TimeMode::Realtime {
            pace(&mut next, period);
        }
    }
    robot.finish(started, &tick_starts)
}

/// The process's iceoryx2 side: the joint states and the ground truth out, the commands in,
/// and the scenario operator's requests and enabling pedal out. The fields drop in order, the
/// node (`_ipc`) last.
struct Ports {
    pedal: Publisher<OperatorRequest>,
    requests: Publisher<OperatorRequest>,
    commands: Subscriber<JointCommand>,
    truths: Publisher<SimTruth>,
    states: Publisher<JointStateMsg>,
    /// The node the ports belong to, kept for their lifetime.
    _ipc: Ipc,
}

impl Ports {
    /// Opens the iceoryx2 node named `holder-sim` under `config`'s prefix and root, and its
    /// ports.
    fn open(config: &ProcessConfig) -> Result<Self> {
        let mut ipc_config = IpcConfig::new(&config.prefix, "holder-sim");
        ipc_config.root.clone_from(&config.iceoryx_root);
        let ipc = Ipc::open(ipc_config).context("opening iceoryx2")?;
        let names = ipc.names().clone();
        let states = ipc.publisher::<JointStateMsg>(&names.joint_state())?;
        let truths = ipc.publisher::<SimTruth>(&names.sim_truth())?;
        let commands = ipc.subscriber::<JointCommand>(&names.joint_command())?;
        let requests = ipc.publisher::<OperatorRequest>(&names.request())?;
        let pedal = ipc.publisher::<OperatorRequest>(&names.deadman())?;
        Ok(Self {
            pedal,
            requests,
            commands,
            truths,
            states,
            _ipc: ipc,
        })
    }
}

/// The client identifier on every request the simulated operator sends.
const OPERATOR_CLIENT: u64 = 0x5115;

/// The scenario's operator: its requests, each at its tick, the enabling pedal's heartbeat
/// every 10 ticks while it is held, and the shutdown at the run's last tick.
struct Operator {
    /// The requests and the tick each is due at, in order.
    script: Vec<(u64, OperatorRequest)>,
    /// The next request of `script` to send.
    next: usize,
    /// The operator plays at all (off when a person drives the daemon with `holder ctl`).
    playing: bool,
    /// The operator holds the pedal (the scenario's `deadman`).
    deadman: bool,
    /// The pedal's release by fault injection, s.
    deadman_stop_at: Option<f64>,
}

impl Operator {
    /// The operator of `sim`'s scenario; a `register` request without a depth registers at the
    /// scenario's insertion depth, m.
    fn new(sim: &Sim, config: &ProcessConfig) -> Self {
        let script = if config.operator {
            sim.scenario()
                .operator
                .iter()
                .filter_map(|step| {
                    let mut req = OperatorRequest::new(step.action_code()?, OPERATOR_CLIENT);
                    req.arg = step.arg;
                    if step.action == "register" && req.arg[0] == 0.0 {
                        req.arg[0] = sim.scenario().insertion_depth;
                    }
                    Some(((step.at / sim.dt()).round() as u64, req))
                })
                .collect()
        } else {
            Vec::new()
        };
        Self {
            script,
            next: 0,
            playing: config.operator,
            deadman: config.operator && sim.scenario().deadman,
            deadman_stop_at: config.robot.deadman_stop_at,
        }
    }

    /// Acts before the joint state of `tick` at `time` (s, a step of `dt` s): at most one
    /// request per tick, the shutdown if this is the run's `last` tick, the pedal's heartbeat.
    fn act(&mut self, ports: &mut Ports, tick: u64, time: f64, dt: f64, last: bool) -> Result<()> {
        if let Some((due, request)) = self.script.get(self.next)
            && *due <= tick
        {
            ports.requests.send(request)?;
            self.next += 1;
        }
        // At the scenario's end the operator shuts the daemon down (it holds and closes its log)
        // before the robot stops, so the end of a run is not a silent robot.
        if self.playing && last {
            ports.requests.send(&OperatorRequest::new(
                holder_msgs::OperatorAction::Shutdown,
                OPERATOR_CLIENT,
            ))?;
        }
        let pedal_down = !self.deadman_stop_at.is_some_and(|t0| time >= t0 - 0.5 * dt);
        if self.deadman && pedal_down && tick.is_multiple_of(10) {
            ports.pedal.send(&OperatorRequest::new(
                holder_msgs::OperatorAction::Deadman,
                OPERATOR_CLIENT,
            ))?;
        }
        Ok(())
    }
}

/// One run of the robot process: the world, its ports and what is carried from tick to tick.
/// The fields drop in order: the RDT socket, the iceoryx2 ports, then the world.
struct Robot<'a> {
    device: RdtDevice,
    ports: Ports,
    operator: Operator,
    sim: Sim,
    config: &'a ProcessConfig,
    /// The current tick's joint state, load-cell reading and ground truth.
    out: StepOutput,
    /// The joint state sent before the current tick's (the out-of-order fault sends it again).
    previous_state: Option<JointStateMsg>,
    summary: RunSummary,
}

impl<'a> Robot<'a> {
    /// Opens the iceoryx2 ports, binds the RDT device and takes tick 0's output.
    fn start(mut sim: Sim, config: &'a ProcessConfig) -> Result<Self> {
        let ports = Ports::open(config)?;
        let operator = Operator::new(&sim, config);
        let device = RdtDevice::bind(&sim, config)?;
        let out = sim.step_zero();
        Ok(Self {
            device,
            ports,
            operator,
            sim,
            config,
            out,
            previous_state: None,
            summary: RunSummary::default(),
        })
    }

    /// Tick k of a run of `steps`: the operator acts, the joint state, the load cell's record
    /// and the ground truth of tick k go out, the command answering tick k reaches the world,
    /// and the world steps to tick k + 1.
    fn cycle(&mut self, steps: u64, stop: &AtomicBool) -> Result<()> {
        let state = &self.out.state;
        let last = self.summary.steps + 1 == steps;
        self.operator
            .act(&mut self.ports, state.tick, state.time, self.sim.dt(), last)?;
        let published = self.publish()?;
        let answer = self.answer(published, stop);
        self.deliver(answer);
        self.out = self.sim.step();
        // Counted from the joint state: with a command delay the servo's verdict comes with the
        // step the command reaches it in.
        self.summary.refused_commands += u64::from(self.out.state.command_refused);
        self.summary.steps += 1;
        Ok(())
    }

    /// Sends the current tick's joint state with the robot's faults (a pause before it, a jump
    /// in it, a repeat or an older state after it), the load cell's record (before the joint
    /// state in lockstep, after it in real time) and the ground truth. Returns when the joint
    /// state went out.
    fn publish(&mut self) -> Result<Instant> {
        let out = &self.out;
        let (tick, time, dt) = (out.state.tick, out.state.time, self.sim.dt());
        let realtime = self.config.mode == TimeMode::Realtime;
        // In lockstep the load cell's record goes out first: the daemon waits for the record of
        // its tick before it answers.
        if !realtime {
            self.device.publish(time, tick, out.reading.counts)?;
        }
        let faults = &self.config.robot;
        if RobotFaults::hits(faults.pause_at, time, dt) {
            std::thread::sleep(Duration::from_secs_f64(faults.pause_ms.max(0.0) * 1e-3));
        }
        let mut state = state_message(out);
        if RobotFaults::hits(faults.jump_at, time, dt) {
            state.position[0] += faults.jump_rad;
        }
        self.ports.states.send(&state)?;
        let published = Instant::now();
        if realtime {
            // Give the core up at once, as a robot controller's cycle does once its state is out:
            // the kernel wakes the daemon on this process's core (the socket's wake-up says its
            // sender sleeps soon), where it would otherwise wait for this loop's next sleep.
            std::thread::yield_now();
            // Then the load cell's record. Sent before the joint state, it woke the sensor
            // driver on this core ahead of the daemon, whose wake-up then waited for the
            // driver's work as well (`holder bench loop`, wait mode: wake-up p50 22.5 and 12.9
            // us before, 9.4 and 8.8 us after). In real time the daemon pairs the newest record
            // it holds, so it now mostly takes the previous tick's, 1 ms older, as it would
            // from a load cell streaming on its own clock.
            self.device.publish(time, tick, out.reading.counts)?;
        }
        if RobotFaults::hits(faults.repeat_at, time, dt) {
            self.ports.states.send(&state)?;
        }
        if RobotFaults::hits(faults.reorder_at, time, dt)
            && let Some(previous) = &self.previous_state
        {
            self.ports.states.send(previous)?;
        }
        self.previous_state = Some(state);
        self.ports.truths.send(&truth_message(out))?;
        Ok(published)
    }

    /// The command answering the current tick, if one came in time: in lockstep waited for up
    /// to `lockstep_wait` (s), in real time polled until half a step after the joint state's
    /// publication at `published`. Under the late-command fault an answer counts as late and
    /// is dropped.
    fn answer(&mut self, published: Instant, stop: &AtomicBool) -> Option<JointCommand> {
        let (tick, time, dt) = (self.out.state.tick, self.out.state.time, self.sim.dt());
        let answer = match self.config.mode {
            TimeMode::Lockstep => {
                let wait = Duration::from_secs_f64(self.config.lockstep_wait);
                wait_for_answer(&mut self.ports.commands, tick, wait, stop)
            }
            TimeMode::Realtime => {
                let deadline = published + Duration::from_secs_f64(dt) / 2;
                let (found, late) = poll_for_answer(&mut self.ports.commands, tick, deadline);
                if late > 0 {
                    self.summary.late_commands += late;
                    self.sim.note_late();
                }
                found
            }
        };
        let faults = &self.config.robot;
        if RobotFaults::within(faults.late_at, faults.late_cycles, time, dt) {
            // Came after the deadline: the next joint state says so, and the servo keeps its
            // last target.
            if answer.is_some() {
                self.summary.late_commands += 1;
                self.sim.note_late();
            }
            return None;
        }
        answer
    }

    /// Hands `answer` to the world: a valid command to the drives; a malformed one is noted as
    /// refused, no answer at all counts as a missed command.
    fn deliver(&mut self, answer: Option<JointCommand>) {
        match answer.as_ref().and_then(command_of) {
            Some(cmd) => {
                self.sim.command(cmd);
            }
            None => {
                if answer.is_some() {
                    self.sim.note_refused();
                } else {
                    self.summary.missed_commands += 1;
                }
            }
        }
    }

    /// Ends the run that started at `started`: the records sent, the wall-clock time (s), and
    /// the pacing log of `tick_starts` (monotonic ns) written where the configuration asks.
    fn finish(self, started: Instant, tick_starts: &[u64]) -> Result<RunSummary> {
        let mut summary = self.summary;
        summary.records_sent = self.device.server.records_sent();
        summary.wall_seconds = started.elapsed().as_secs_f64();
        if let Some(path) = &self.config.pacing_log {
            write_pacing_log(path, tick_starts)?;
        }
        Ok(summary)
    }
}

/// Lockstep: waits up to `wait` for the command answering `tick`, or until `stop` is raised.
/// Answers to other ticks are stale and skipped.
fn wait_for_answer(
    commands: &mut Subscriber<JointCommand>,
    tick: u64,
    wait: Duration,
    stop: &AtomicBool,
) -> Option<JointCommand> {
    let deadline = Instant::now() + wait;
    while !stop.load(Ordering::Relaxed) {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        match commands.wait(left.min(Duration::from_millis(50))) {
            Ok(Some(c)) if c.tick == tick => return Some(c),
            // Answers to other ticks are stale; invalid samples are counted by the subscriber.
            Ok(_) | Err(_) => {}
        }
    }
    None
}

/// Real time: polls for the command answering `tick` until `deadline`, as a drive checks for
/// its setpoint in its own cycle. Returns the answer, if any, and how many answers to earlier
/// ticks arrived meanwhile (after their deadline).
///
/// Polling, not blocking on the command service's event: a notify that wakes a blocked process
/// costs the daemon several microseconds inside its send, between its sample and its command.
/// The deadline counts from the joint state's publication, not from the tick's schedule: ticks
/// that catch up with the schedule after this process was held up (it has no real-time
/// priority) each still give the daemon its time to answer.
fn poll_for_answer(
    commands: &mut Subscriber<JointCommand>,
    tick: u64,
    deadline: Instant,
) -> (Option<JointCommand>, u64) {
    let mut late = 0;
    loop {
        match commands.recv() {
            Ok(Some(c)) if c.tick == tick => return (Some(c), late),
            // The answer to an earlier tick came after its deadline.
            Ok(Some(c)) if c.tick < tick => late += 1,
            Ok(Some(_)) | Err(_) => {}
            Ok(None) => {
                if Instant::now() >= deadline {
                    return (None, late);
                }
                std::thread::sleep(Duration::from_micros(50));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pacing_log_reads_back_and_a_torn_one_is_refused_with_its_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pacing.bin");
        write_pacing_log(&p, &[7, 1_000_007, u64::MAX]).unwrap();
        assert_eq!(read_pacing_log(&p).unwrap(), vec![7, 1_000_007, u64::MAX]);
        std::fs::write(&p, [0u8; 12]).unwrap();
        let e = read_pacing_log(&p).unwrap_err().to_string();
        assert!(e.contains("12 bytes"), "{e}");
    }

    #[test]
    fn a_fault_lasting_cycles_covers_that_many_ticks_from_its_time() {
        let dt = 1e-3;
        let ticks: Vec<u64> = (0..20)
            .filter(|&k| RobotFaults::within(Some(0.005), 3, k as f64 * dt, dt))
            .collect();
        assert_eq!(ticks, [5, 6, 7]);
        let once: Vec<u64> = (0..20)
            .filter(|&k| RobotFaults::hits(Some(0.005), k as f64 * dt, dt))
            .collect();
        assert_eq!(once, [5]);
        assert!(!(0..20).any(|k| RobotFaults::within(Some(0.005), 0, k as f64 * dt, dt)));
        assert!(!(0..20).any(|k| RobotFaults::within(None, 3, k as f64 * dt, dt)));
    }

    #[test]
    fn pacing_sleeps_to_each_deadline_and_restarts_after_a_hold_up() {
        let period = Duration::from_millis(5);
        let start = Instant::now();
        let mut next = start;
        pace(&mut next, period);
        assert_eq!(next, start + period);
        assert!(Instant::now() >= start + period, "slept to the deadline");

        // A period and a half behind: no sleep, and the schedule is kept (the next ticks
        // catch up).
        let now = Instant::now();
        let mut next = now - period * 5 / 2;
        pace(&mut next, period);
        assert_eq!(next, now - period * 3 / 2);
        assert!(Instant::now() - now < period, "no sleep while behind");

        // Held up for more than two periods past the new deadline: restart from now.
        let now = Instant::now();
        let mut next = now - period * 4;
        pace(&mut next, period);
        assert!(next >= now && next - now < period, "restarted from now");
    }
}
