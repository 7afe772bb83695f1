//! The daemon's loop as a task: [`Task::start`] opens everything and says ready,
//! [`Task::run`] goes round one control cycle per joint state until shutdown, and its end
//! commands the final hold, closes the log and returns the run's summary.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use holder_log::Record;
use holder_model::Model;
use holder_msgs::{
    ControllerState as MsgState, ControllerStatus, JointCommand, JointCommandMode, JointState,
    OperatorReply, OperatorRequest, PeerWatch, WrenchSample, joint_state_flags, monotonic_ns,
    status_flags,
};
use nalgebra::SVector;

use super::ports::{Log, Ports};
use super::{
    PEER_CHECK, RunSummary, Timing, below_payload_inertia, final_hold, note_truth, snapshot_record,
    thread_cpu_ns, truth_record, wrench_in,
};
use crate::config::{self, Loaded, Wake};
use crate::controller::{
    Action, CommandMode, Controller, CycleInput, CycleOutput, Fault, Level, State, WrenchIn,
};
use crate::records;
use crate::rt;
use crate::service;

/// A joint state as it reached the loop, with the monotonic time and the thread's CPU time at
/// its arrival, ns (the cycle's timing starts there).
struct Arrival {
    js: JointState,
    wake_ns: u64,
    cpu_ns: u64,
}

/// The operator's part of one cycle: the request bits (deadman heartbeats and at most one
/// request) and the request itself.
struct Operator {
    requests: u32,
    request: Option<OperatorRequest>,
}

/// What the loop knows of the robot between its joint states.
struct RobotWatch {
    /// Whether a joint state has arrived at all.
    seen: bool,
    /// The tick of the last joint state.
    last_tick: u64,
    /// When the robot's silence counts from (the last joint state; in lockstep the end of our
    /// own cycle).
    heard_at: Instant,
    /// Robot time of the first and the last joint state, ns.
    first_time: Option<u64>,
    last_time: u64,
}

/// The wrench pairing's state: the sample in use, one held back for a later tick (lockstep),
/// and whether the sensor was missing at the last tick or was ever heard.
struct Pairing {
    wrench: WrenchIn,
    held: Option<WrenchSample>,
    missing: bool,
    seen: bool,
}

/// The running daemon: its controller, its ports and log, and the loop's state between cycles.
/// Field order is drop order: the log before the peers' watch before the ports.
pub(super) struct Task<const N: usize> {
    controller: Controller<N>,
    level: Level,
    lockstep: bool,
    spin: bool,
    snapshot_every: u64,
    joint_deadline: Duration,
    pairing_wait: Duration,
    log: Option<Log>,
    peers: PeerWatch,
    peer_names: [String; 2],
    deaths_seen: [u64; 2],
    ports: Ports,
    timing: Timing,
    summary: RunSummary,
    /// Sum of squares and count of the RCM errors while an RCM was held, for the RMS.
    rcm_sq: f64,
    rcm_n: u64,
    status: ControllerStatus,
    robot: RobotWatch,
    pairing: Pairing,
    /// A fault the loop detected, handed to the controller with the next cycle's input.
    pending: Option<Fault>,
    /// The last tare request: its answer may come cycles later.
    tare_request: Option<OperatorRequest>,
}

impl<const N: usize> Task<N> {
    /// Opens the ports and the log, starts the peers' watch, applies the real-time settings and
    /// says what it runs.
    pub fn start(
        loaded: &Loaded,
        urdf: &str,
        model: &Model<N>,
        controller: Controller<N>,
    ) -> Result<Self> {
        let c = &loaded.config;
        let level = controller.settings().level;
        let ports = Ports::open(c)?;
        let log = Log::open(loaded, urdf, model, &controller)?;
        // The peers' liveness comes from a thread of its own, started before the real-time
        // settings so that it keeps normal scheduling and any CPU: listing the nodes takes a
        // few hundred microseconds, which on this thread made the sample that arrived
        // meanwhile late.
        let peer_names = [c.ipc.robot_node.clone(), c.ipc.sensor_node.clone()];
        let peers = ports
            .ipc
            .watch_peers(
                &[peer_names[0].as_str(), peer_names[1].as_str()],
                PEER_CHECK,
            )
            .context("cannot watch the peers")?;
        rt::apply(&c.realtime);
        let task = Self {
            level,
            lockstep: c.procedure.pairing == config::Pairing::Lockstep,
            spin: c.realtime.wake == Wake::Spin,
            snapshot_every: (c.robot.rate_hz.round() as u64).max(1),
            joint_deadline: Duration::from_secs_f64(c.procedure.joint_state_timeout_ms * 1e-3),
            pairing_wait: Duration::from_secs_f64(c.procedure.pairing_wait_ms * 1e-3),
            log,
            peers,
            peer_names,
            deaths_seen: [0; 2],
            ports,
            timing: Timing::new(1.0 / c.robot.rate_hz)?,
            summary: RunSummary::default(),
            rcm_sq: 0.0,
            rcm_n: 0,
            status: ControllerStatus::new(MsgState::Idle, level.into()),
            robot: RobotWatch {
                seen: false,
                last_tick: 0,
                heard_at: Instant::now(),
                first_time: None,
                last_time: 0,
            },
            pairing: Pairing {
                wrench: WrenchIn {
                    seq: 0,
                    stamp_ns: 0,
                    force: [0.0; 3],
                    torque: [0.0; 3],
                    flags: 0,
                },
                held: None,
                missing: false,
                seen: false,
            },
            pending: None,
            tare_request: None,
            controller,
        };
        task.announce(loaded);
        Ok(task)
    }

    /// The start's lines: what runs, and the warnings the configuration deserves.
    fn announce(&self, loaded: &Loaded) {
        let c = &loaded.config;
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
        if let Some(text) = below_payload_inertia(self.controller.params()) {
            eprintln!("holderd: warning: {text}");
        }
    }

    /// Goes round until `shutdown` is set (or a Shutdown request sets it), then stops: the
    /// final hold, the summary, the log closed. systemd (Type=notify) hears that holderd is
    /// ready as the loop starts, and its watchdog is fed while the loop goes round.
    pub fn run(mut self, shutdown: &AtomicBool) -> Result<RunSummary> {
        let progress = service::Progress::default();
        let service = service::Service::ready(&progress);
        loop {
            progress.beat();
            if shutdown.load(Ordering::Relaxed) {
                break;
            }
            self.check_peers();
            if let Some(arrival) = self.next_joint_state() {
                self.cycle(&arrival, shutdown);
            }
        }
        service.stopping();
        self.stop()
    }

    /// A peer the watch found dead since the last look: a fault if it was one we had heard. As
    /// for a silent robot, the fault enters the controller with the next joint state (if the
    /// robot is the one that died, there is none), and the status and the summary say so at
    /// once.
    fn check_peers(&mut self) {
        for i in 0..2 {
            let deaths = self.peers.deaths(i);
            if deaths == self.deaths_seen[i] {
                continue;
            }
            self.deaths_seen[i] = deaths;
            let seen = [self.robot.seen, self.pairing.seen][i];
            if seen {
                eprintln!("holderd: peer {} died", self.peer_names[i]);
                self.raise_now(Fault::PeerDead);
            }
        }
    }

    /// A fault the loop detected between cycles, unless one is already pending or the
    /// controller is in fault: pending for the next cycle, in the summary and in the status at
    /// once.
    fn raise_now(&mut self, fault: Fault) {
        if self.pending.is_none() && self.controller.state() != State::Fault {
            self.pending = Some(fault);
            self.summary.faults.push(fault.text().to_string());
            self.status.state = State::Fault.code();
            self.status.fault = fault.code();
            let _ = self.ports.status.send(&self.status);
        }
    }

    /// Waits up to 20 ms for the robot's next joint state (spinning or sleeping as
    /// `[realtime] wake` says). None when none came, when it was refused, or when it has the
    /// wrong number of joints; a robot silent beyond the deadline raises its fault.
    fn next_joint_state(&mut self) -> Option<Arrival> {
        let js = if self.spin {
            let until = Instant::now() + Duration::from_millis(20);
            let mut got = None;
            while Instant::now() < until {
                if let Some(s) = self.ports.joint.recv().ok().flatten() {
                    got = Some(s);
                    break;
                }
                std::hint::spin_loop();
            }
            got
        } else {
            match self.ports.joint.wait(Duration::from_millis(20)) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("holderd: refused joint state: {e}");
                    None
                }
            }
        };
        let Some(js) = js else {
            if self.robot.seen
                && self.robot.heard_at.elapsed() > self.joint_deadline
                && self.controller.state() != State::Fault
                && self.pending.is_none()
            {
                // No command can reach a silent robot; the fault enters the controller with
                // the next joint state (and so the log). The status says so at once.
                eprintln!("holderd: the robot stopped sending joint states");
                self.raise_now(Fault::RobotSilent);
            }
            return None;
        };
        let wake_ns = monotonic_ns();
        let cpu_ns = thread_cpu_ns();
        let arrival = Arrival {
            js,
            wake_ns,
            cpu_ns,
        };
        self.robot.heard_at = Instant::now();
        self.robot.seen = true;
        if arrival.js.n as usize != N {
            eprintln!(
                "holderd: refused joint state with {} joints (model has {N})",
                arrival.js.n
            );
            return None;
        }
        Some(arrival)
    }

    /// One control cycle for the joint state that arrived: pair the wrench, take the
    /// operator's input, step the controller, send the command, then log, publish the status
    /// and answer the operator.
    fn cycle(&mut self, arrival: &Arrival, shutdown: &AtomicBool) {
        let js = &arrival.js;
        // An out-of-order or repeated tick goes to the controller, which faults on it.
        self.robot.last_tick = js.tick;
        self.pair_wrench(js.tick);
        let operator = self.operator_input(shutdown);
        self.summary.late_commands += u64::from(js.flags & joint_state_flags::LATE_COMMAND != 0);
        let input = CycleInput::<N> {
            tick: js.tick,
            robot_time_ns: js.sim_time_ns,
            q: SVector::from_column_slice(&js.position[..N]),
            qd: SVector::from_column_slice(&js.velocity[..N]),
            tau: SVector::from_column_slice(&js.torque[..N]),
            joint_flags: js.flags,
            wrench: self.pairing.wrench,
            requests: operator.requests,
            request_seq: operator.request.map_or(0, |r| r.header.seq),
            request_arg: operator.request.map_or([0.0; 4], |r| r.arg),
            raised: self.pending.take().map_or(0, Fault::code),
        };
        let out = self.controller.step(&input);
        self.send_command(js.tick, &out);
        let sent = (monotonic_ns(), thread_cpu_ns());
        let times = self
            .timing
            .record(js.header.stamp_ns, (arrival.wake_ns, arrival.cpu_ns), sent);

        let t = js.sim_time_ns;
        self.robot.first_time.get_or_insert(t);
        self.robot.last_time = t;
        self.log_cycle(&input, &out, t, times);
        self.log_snapshot(t, js.tick);
        // In lockstep the robot steps only once it has our command, so its silence counts from
        // the end of our own cycle (which may have waited on the logger), not from the last
        // joint state's arrival.
        if self.lockstep {
            self.robot.heard_at = Instant::now();
        }
        self.publish_status(js.tick, &out);
        self.answer(&out, operator.request, js);
        self.note_cycle(&out, js.sim_time_ns);
    }

    /// Pairs the wrench for tick `tick`: the newest sample with sequence <= tick (lockstep:
    /// waits for sequence == tick, a bounded time).
    fn pair_wrench(&mut self, tick: u64) {
        let lockstep = self.lockstep;
        let tick_seq = tick as u32;
        let p = &mut self.pairing;
        let mut newest: Option<WrenchSample> = p.held.take();
        let take = |s: WrenchSample, newest: &mut Option<WrenchSample>, held: &mut Option<_>| {
            if lockstep && s.rdt_sequence > tick_seq {
                *held = Some(s);
            } else {
                *newest = Some(s);
            }
        };
        loop {
            match self.ports.wrench.recv() {
                Ok(Some(s)) => take(s, &mut newest, &mut p.held),
                Ok(None) => break,
                Err(e) => eprintln!("holderd: refused wrench sample: {e}"),
            }
            if p.held.is_some() {
                break;
            }
        }
        // Wait the full bound only while the sensor keeps up: once a wait has timed out (a
        // silent or frozen sensor, which the controller's watchdog turns into a fault), the
        // loop waits only briefly, to catch the sensor when it returns.
        if lockstep && newest.is_none_or(|s| s.rdt_sequence < tick_seq) && p.held.is_none() {
            let bound = if p.missing {
                Duration::from_millis(2)
            } else {
                self.pairing_wait
            };
            let until = Instant::now() + bound;
            while newest.is_none_or(|s| s.rdt_sequence < tick_seq) {
                let left = until.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                match self.ports.wrench.wait(left) {
                    Ok(Some(s)) => {
                        take(s, &mut newest, &mut p.held);
                        if p.held.is_some() {
                            break;
                        }
                    }
                    Ok(None) => break,
                    Err(e) => eprintln!("holderd: refused wrench sample: {e}"),
                }
            }
        }
        if lockstep {
            p.missing = newest.is_none_or(|s| s.rdt_sequence < tick_seq);
        }
        if let Some(s) = newest {
            p.wrench = wrench_in(&s);
            p.seen = true;
        }
    }

    /// The operator's input for this cycle: every deadman heartbeat and at most one request. A
    /// Shutdown request also sets `shutdown`.
    fn operator_input(&mut self, shutdown: &AtomicBool) -> Operator {
        let mut requests = 0u32;
        let mut request = None;
        while let Ok(Some(_)) = self.ports.deadman.recv() {
            requests |= Action::Deadman.bit();
        }
        match self.ports.request.recv() {
            Ok(Some(r)) => {
                if let Some(a) = Action::from_code(r.action) {
                    if a == Action::Shutdown {
                        shutdown.store(true, Ordering::Relaxed);
                    }
                    requests |= a.bit();
                    if a != Action::Deadman {
                        request = Some(r);
                    }
                }
            }
            Ok(None) => {}
            Err(e) => eprintln!("holderd: refused operator request: {e}"),
        }
        Operator { requests, request }
    }

    /// The cycle's joint command to the robot.
    fn send_command(&mut self, tick: u64, out: &CycleOutput<N>) {
        let cmd = match out.mode {
            CommandMode::Position => {
                JointCommand::position(tick, out.values.as_slice(), out.velocity.as_slice())
            }
            CommandMode::Torque => JointCommand::torque(tick, out.values.as_slice()),
            CommandMode::Hold => Ok(JointCommand::hold(tick, N as u32)),
            CommandMode::Brake => Ok(JointCommand::new(tick, JointCommandMode::Brake, N as u32)),
        };
        if let Ok(cmd) = cmd {
            let _ = self.ports.command.send(&cmd);
        }
    }

    /// The cycle's records to the logger, with the simulator's truth: inputs and outputs are
    /// critical, losing one is a fault. Without a log the truth still feeds the summary.
    fn log_cycle(&mut self, input: &CycleInput<N>, out: &CycleOutput<N>, t: u64, times: [u64; 3]) {
        let Some(log) = &self.log else {
            while let Ok(Some(truth)) = self.ports.truth.recv() {
                note_truth(&mut self.summary, Some(&truth));
            }
            return;
        };
        let mut cycle = records::cycle_records(
            input,
            out,
            t,
            self.level.log_code(),
            times,
            self.timing.overruns_wall,
            log.handle.health().dropped,
        );
        // The simulator's truth goes with the cycle; a second one (after a stall) follows it
        // alone.
        let truth = self.ports.truth.recv().ok().flatten();
        note_truth(&mut self.summary, truth.as_ref());
        cycle.truth = truth.map(|t| truth_record(&t));
        // One queue entry for the cycle: only its critical records (the input and the command)
        // make a full queue an error.
        let failed = log.push_cycle(cycle).is_err();
        while let Ok(Some(truth)) = self.ports.truth.recv() {
            note_truth(&mut self.summary, Some(&truth));
            let _ = log.push(Record::SimTruth(truth_record(&truth)));
        }
        if (failed || log.handle.health().failed) && self.controller.state() != State::Fault {
            self.pending.get_or_insert(Fault::LogFailure);
        }
    }

    /// A snapshot every second of robot time: replay can start there, and the log rotates only
    /// at snapshots, so every file starts from one. One that cannot be written is a log
    /// failure, as a lost push is; none while a tool identification holds samples.
    fn log_snapshot(&mut self, t: u64, tick: u64) {
        let Some(log) = &self.log else { return };
        if !tick.is_multiple_of(self.snapshot_every) {
            return;
        }
        let failed = match snapshot_record(&self.controller, t, tick) {
            Ok(Some(snap)) => log.push(Record::Snapshot(snap)).is_err(),
            Ok(None) => false,
            Err(e) => {
                eprintln!("holderd: snapshot not logged: {e}");
                true
            }
        };
        if failed {
            self.pending.get_or_insert(Fault::LogFailure);
        }
    }

    /// The controller's status after the cycle, with the loop's timing every 100 cycles.
    fn publish_status(&mut self, tick: u64, out: &CycleOutput<N>) {
        let flag = |on: bool, bit: u32| if on { bit } else { 0 };
        let status = &mut self.status;
        status.tick = tick;
        status.state = out.state.code();
        status.fault = out.fault.code();
        status.flags = flag(out.registered, status_flags::RCM_REGISTERED)
            | flag(out.deadman_alive, status_flags::DEADMAN_ALIVE)
            | flag(out.tared, status_flags::TARED)
            | flag(self.log.is_some(), status_flags::LOGGING);
        status.rcm_error_m = out.status.rcm_error_norm();
        status.trocar_force_n = out.status.trocar_force;
        status.insertion_m = out.status.depth;
        status.cycles += 1;
        if status.cycles.is_multiple_of(100) {
            status.wake_latency = Timing::summary(&self.timing.wake);
            status.sample_to_command = Timing::summary(&self.timing.latency);
            status.compute = Timing::summary(&self.timing.compute);
        }
        status.overruns = self.timing.overruns_wall;
        status.log_dropped = self.log.as_ref().map_or(0, |l| l.handle.health().dropped);
        if let Some(tr) = self.controller.trocar() {
            status.rcm_point = tr.point.into();
        }
        let _ = self.ports.status.send(status);
    }

    /// The controller's answer to the operator, when this cycle gave one: to this cycle's
    /// request, or to the last tare, whose average completes cycles after it was asked. Every
    /// answer is logged, a refusal as much as a transition.
    fn answer(&mut self, out: &CycleOutput<N>, request: Option<OperatorRequest>, js: &JointState) {
        if let Some(req) = request
            && req.action == Action::Tare as u32
        {
            self.tare_request = Some(req);
        }
        let answered = match (out.reply, request) {
            (Some(reply), Some(req)) if reply.seq == req.header.seq => Some((reply, req)),
            (Some(reply), _) => self
                .tare_request
                .filter(|req| reply.seq == req.header.seq)
                .map(|req| (reply, req)),
            _ => None,
        };
        let Some((reply, req)) = answered else { return };
        let mut msg = OperatorReply::new(&req, reply.ok, reply.action as u32);
        msg.set_message_truncated(reply.text);
        let _ = self.ports.reply.send(&msg);
        if let Some(log) = &self.log {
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
            if log.push(Record::OperatorReply(record)).is_err()
                && self.controller.state() != State::Fault
            {
                self.pending.get_or_insert(Fault::LogFailure);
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
            self.status.note_refusal(&text);
            self.summary.note_refusal(text);
        }
    }

    /// The cycle's share of the summary: co-working's start, the transition, the RCM error
    /// and the trocar force.
    fn note_cycle(&mut self, out: &CycleOutput<N>, robot_time_ns: u64) {
        let summary = &mut self.summary;
        if out.state == State::CoWorking && summary.coworking_from_s.is_none() {
            summary.coworking_from_s = self
                .robot
                .first_time
                .map(|f| robot_time_ns.saturating_sub(f) as f64 * 1e-9);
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
            self.rcm_sq += e * e;
            self.rcm_n += 1;
        }
        summary.max_trocar_force = summary.max_trocar_force.max(out.status.trocar_force);
        summary.cycles += 1;
    }

    /// Shutdown: an explicit position hold, so a torque-mode arm is not left to sag; the
    /// summary completed; the log closed.
    fn stop(mut self) -> Result<RunSummary> {
        if self.robot.seen {
            let tick = final_hold::<N>(
                &mut self.ports.joint,
                &mut self.ports.command,
                self.robot.last_tick,
                self.joint_deadline,
            );
            eprintln!("holderd: shutting down: hold commanded (answering tick {tick})");
        }
        let mut summary = std::mem::take(&mut self.summary);
        let robot = &self.robot;
        summary.duration_s = robot
            .first_time
            .map_or(0.0, |f| robot.last_time.saturating_sub(f) as f64 * 1e-9);
        summary.rms_rcm_error = if self.rcm_n > 0 {
            (self.rcm_sq / self.rcm_n as f64).sqrt()
        } else {
            0.0
        };
        summary.latency_ns = Timing::percentiles(&self.timing.latency);
        summary.compute_ns = Timing::percentiles(&self.timing.compute);
        summary.overruns_wall = self.timing.overruns_wall;
        summary.overruns_cpu = self.timing.overruns_cpu;
        if let Some(log) = self.log.take() {
            match log.finish() {
                Ok(s) => {
                    summary.log_files = s.files;
                    summary.log_dropped = s.dropped;
                }
                Err(e) => eprintln!("holderd: log: {e}"),
            }
        }
        Ok(summary)
    }
}
