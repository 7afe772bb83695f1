//! The controller: the procedure's state machine around rcm-core's laws, and every guard.
//!
//! `Controller::step` is a pure function of the controller's state and one [`CycleInput`]: no
//! clock, no I/O, no allocation. Everything that depends on time is counted in robot cycles or
//! taken from the robot's own time stamps, which are part of the input. That is what makes a
//! logged session replay bit for bit (`holder replay`) and a lockstep run repeat exactly.
//!
//! States and transitions (each logged with its reason):
//!
//! ```text
//!  idle --translate--> translate --register--> holding <--enable/disable--> co-working
//!   ^                      |                      |                             |
//!   +------hold------------+                      +---------- fault <-----------+
//!   +-------------------------------reset----------------------+ (any guard, e-stop)
//! ```
//!
//! - idle: the arm holds the joint position latched on entry (position mode).
//! - translate: the paper's fixed-attitude mode; forces move the tool, the attitude is held.
//! - holding: stiff at the current pose with the RCM locked: the level's law runs on the quiet
//!   reading, so the reference stays put.
//! - co-working: the same law on the real reading: compliant to touch, RCM locked. Runs only while
//!   the enabling (deadman) signal is alive; losing it falls back to holding.
//! - fault: the robot is told to hold (or brake, on an emergency stop). Only `reset` leaves it,
//!   and co-working needs a fresh tare after a reset.

use nalgebra::{SVector, Vector3};
use rcm_core::CoreError;
use rcm_core::kinematics::forward;
use rcm_core::laws::{
    self, CommandState, FLAG_JOINT_LIMITED, Input, Output, Params, ServoState, Status,
    TranslateState,
};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::registration::PivotCalibration;
use rcm_core::wrench::Wrench;

use crate::still::StillEstimate;

mod request;
mod snapshot;
mod types;

pub use request::Request;
pub use snapshot::{NoSnapshot, SNAPSHOT_VERSION, SnapshotError, snapshot_max_len};
pub use types::*;

/// The state of whichever law is running.
#[derive(Clone, Copy, Debug, PartialEq)]
enum LawState<const N: usize> {
    None,
    Translate(TranslateState<N>),
    Command(CommandState<N>),
    Servo(ServoState<N>),
}

/// The controller. See the module doc.
#[derive(Clone, Debug)]
pub struct Controller<const N: usize> {
    params: Params<N>,
    settings: Settings,
    state: State,
    fault: Fault,
    law: LawState<N>,
    bias: Wrench,
    tared: bool,
    trocar: Option<Trocar>,
    hold_q: SVector<f64, N>,
    last: Option<(u64, u64, SVector<f64, N>)>,
    last_wrench_seq: u64,
    wrench_age: u32,
    deadman_age: u32,
    deadman_seen: bool,
    pivot: Option<PivotCalibration>,
    samples: [(nalgebra::UnitQuaternion<f64>, Wrench); IDENTIFY_SAMPLES],
    sample_count: usize,
    last_command: Option<SVector<f64, N>>,
    last_mode: Option<CommandMode>,
    trocar_over: u32,
    accepted: Option<Wrench>,
    spike_run: u32,
    still: StillEstimate<N>,
    /// A tare asked for while the arm was still but had not been still long enough: the
    /// request's sequence number, answered when the average is complete.
    tare_pending: Option<u64>,
}

impl<const N: usize> Controller<N> {
    /// A controller in the idle state. `params` must have passed `Params::validate`.
    pub fn new(params: Params<N>, settings: Settings) -> Self {
        Self {
            params,
            settings,
            state: State::Idle,
            fault: Fault::None,
            law: LawState::None,
            bias: Wrench::zero(),
            tared: false,
            trocar: None,
            hold_q: SVector::zeros(),
            last: None,
            last_wrench_seq: 0,
            wrench_age: 0,
            deadman_age: u32::MAX,
            deadman_seen: false,
            pivot: None,
            samples: [(nalgebra::UnitQuaternion::identity(), Wrench::zero()); IDENTIFY_SAMPLES],
            sample_count: 0,
            last_command: None,
            last_mode: None,
            trocar_over: 0,
            accepted: None,
            spike_run: 0,
            still: StillEstimate::default(),
            tare_pending: None,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The active fault.
    pub fn fault(&self) -> Fault {
        self.fault
    }

    /// The law parameters in force (the payload changes after a tool identification).
    pub fn params(&self) -> &Params<N> {
        &self.params
    }

    /// The settings in force.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The registered trocar, if any.
    pub fn trocar(&self) -> Option<Trocar> {
        self.trocar
    }

    /// The daemon-side sensor bias.
    pub fn bias(&self) -> Wrench {
        self.bias
    }

    fn enter_fault(&mut self, fault: Fault) -> Option<Transition> {
        if self.state == State::Fault {
            // Keep the first cause; an e-stop always wins so the robot brakes.
            if fault == Fault::EStop {
                self.fault = Fault::EStop;
            }
            return None;
        }
        let from = self.state;
        self.state = State::Fault;
        self.fault = fault;
        self.law = LawState::None;
        self.pivot = None;
        Some(Transition {
            from,
            to: State::Fault,
            reason: fault.text(),
        })
    }

    fn go(&mut self, to: State, reason: &'static str) -> Option<Transition> {
        let from = self.state;
        self.state = to;
        (from != to).then_some(Transition { from, to, reason })
    }

    fn sensor_in_use(&self) -> bool {
        matches!(
            self.state,
            State::Translate | State::Holding | State::CoWorking
        )
    }

    /// Start the level's RCM law at the measured configuration, bumpless from the last command.
    fn start_rcm_law(&mut self, q: &SVector<f64, N>, trocar: Trocar) {
        let start_q = self.bumpless_start(q);
        self.law = match self.settings.level {
            Level::Command => {
                let mut s = CommandState::start(&self.params, q, trocar, self.bias);
                s.q_cmd = start_q;
                LawState::Command(s)
            }
            Level::Servo => LawState::Servo(ServoState::start(&self.params, q, trocar, self.bias)),
        };
    }

    /// Where a new law's position command starts: the last command, so the switch is bumpless,
    /// unless the arm is no longer there (it was moved while idle, e.g. jogged), then the
    /// measured position.
    fn bumpless_start(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        match self.last_command {
            Some(c) if (c - q).amax() <= self.params.limits.max_deviation => c,
            _ => *q,
        }
    }

    fn set_bias(&mut self, bias: Wrench) {
        self.bias = bias;
        match &mut self.law {
            LawState::None => {}
            LawState::Translate(s) => s.bias = bias,
            LawState::Command(s) => s.bias = bias,
            LawState::Servo(s) => s.bias = bias,
        }
    }
}

impl<const N: usize> Controller<N> {
    /// Stop the RCM reference where it is (pivot rate, roll and insertion speed zero).
    fn stop_reference(&mut self) {
        match &mut self.law {
            LawState::Command(CommandState { reference: r, .. })
            | LawState::Servo(ServoState { reference: r, .. }) => {
                r.omega = Vector3::zeros();
                r.depth_rate = 0.0;
            }
            LawState::None | LawState::Translate(_) => {}
        }
    }

    /// A finite sample far from the last accepted one is replaced by it, for at most
    /// `wrench_spike_cycles` cycles in a row: one sample's spike (an electrical glitch, a
    /// knock on the cable) moves nothing, a lasting change goes through. Non-finite samples
    /// pass unchanged so that their guard trips.
    fn despike(&mut self, sample: Wrench) -> Wrench {
        if !sample.is_finite() {
            return sample;
        }
        if let Some(prev) = self.accepted {
            let spike = !((sample.force - prev.force).norm() <= self.settings.wrench_spike_force
                && (sample.torque - prev.torque).norm() <= self.settings.wrench_spike_moment);
            if spike && self.spike_run < self.settings.wrench_spike_cycles {
                self.spike_run += 1;
                return prev;
            }
        }
        self.spike_run = 0;
        self.accepted = Some(sample);
        sample
    }

    fn deadman_alive(&self) -> bool {
        self.deadman_seen && self.deadman_age <= self.settings.deadman_timeout_cycles
    }

    /// One control cycle: the robot's and the sensor's checks, the still test, the enabling
    /// signal, the operator's request, the state's law and the guards on what it measured, and
    /// the command the robot interface allows.
    pub fn step(&mut self, input: &CycleInput<N>) -> CycleOutput<N> {
        let mut transition = None;
        if let Some(fault) = Fault::from_code(input.raised)
            && fault != Fault::None
        {
            note(&mut transition, self.enter_fault(fault));
        }
        let (dt, q_ok) = self.check_robot(input, &mut transition);
        let raw = self.check_wrench(&input.wrench, &mut transition);
        let fk = forward(&self.params.chain, &input.q);
        self.update_still(input, &fk, &raw, q_ok, dt);
        self.update_enabling(input, &fk, q_ok);
        let reply = self.operator(input, &raw, &fk, q_ok, &mut transition);
        if self.state == State::CoWorking
            && !(self.deadman_alive() || self.settings.deadman_latched)
        {
            // The surgeon let go of the pedal: the arm stops now rather than coasting out the
            // mass-damper's velocity.
            self.stop_reference();
            let t = self.go(State::Holding, "enabling signal lost");
            note(&mut transition, t);
        }
        let result = self.run_law(input, raw, dt);
        let (command, status) = self.command_from(result, &mut transition);
        let command = self.through_hold(command);
        CycleOutput {
            tick: input.tick,
            mode: command.mode,
            values: command.values,
            velocity: command.velocity,
            state: self.state,
            fault: self.fault,
            status,
            admittance_velocity: self.admittance_velocity(),
            tool_pose: fk.frame(&self.params.tool.tool),
            reply,
            transition,
            registered: self.trocar.is_some(),
            deadman_alive: self.deadman_alive() || self.settings.deadman_latched,
            tared: self.tared,
        }
    }

    /// The robot's time and order: the step's `dt` (s, from the robot's stamps when they are
    /// plausible) and whether the joint state is finite. Faults on a tick out of order, a
    /// joint's jump beyond its speed limit, a non-finite state, and a braked or timed-out robot
    /// while we command it to move.
    fn check_robot(
        &mut self,
        input: &CycleInput<N>,
        transition: &mut Option<Transition>,
    ) -> (f64, bool) {
        let mut dt = self.settings.period;
        let q_ok = input.q.iter().chain(input.qd.iter()).all(|x| x.is_finite());
        if let Some((tick, time, q_prev)) = self.last {
            if input.tick <= tick {
                note(transition, self.enter_fault(Fault::JointStateOrder));
            } else {
                let elapsed = input.robot_time_ns.saturating_sub(time) as f64 * 1e-9;
                if elapsed > 0.0 && elapsed < 10.0 * self.settings.period {
                    dt = elapsed;
                }
                let cycles = (input.tick - tick) as f64;
                if q_ok {
                    for i in 0..N {
                        let vmax = self.params.chain.joints[i].velocity;
                        let allowed =
                            self.settings.jump_factor * vmax * self.settings.period * cycles + 1e-6;
                        if (input.q[i] - q_prev[i]).abs() > allowed {
                            note(transition, self.enter_fault(Fault::JointJump));
                        }
                    }
                }
            }
        } else {
            self.hold_q = input.q;
        }
        if input.tick > self.last.map_or(0, |l| l.0) || self.last.is_none() {
            self.last = Some((input.tick, input.robot_time_ns, input.q));
        }
        if !q_ok {
            note(transition, self.enter_fault(Fault::JointJump));
        }
        use holder_msgs::joint_state_flags as jf;
        // A braked or timed-out robot is a fault only while we command it to move; after our own
        // hold or brake (and the first command after a reset) it is what we asked for.
        let commanding = matches!(
            self.last_mode,
            Some(CommandMode::Position | CommandMode::Torque)
        );
        if input.joint_flags & (jf::BRAKED | jf::COMMAND_TIMEOUT) != 0
            && self.state != State::Fault
            && commanding
        {
            note(transition, self.enter_fault(Fault::RobotFault));
        }
        (dt, q_ok)
    }

    /// The wrench sample's freshness in cycles and its reading, despiked; while the sensor is
    /// in use, faults on a non-finite, saturated, badly flagged or stale sample.
    fn check_wrench(&mut self, w: &WrenchIn, transition: &mut Option<Transition>) -> Wrench {
        if w.seq > self.last_wrench_seq {
            self.last_wrench_seq = w.seq;
            self.wrench_age = 0;
        } else {
            self.wrench_age = self.wrench_age.saturating_add(1);
        }
        let raw = self.despike(Wrench::new(Vector3::from(w.force), Vector3::from(w.torque)));
        use holder_msgs::wrench_flags as wf;
        if self.sensor_in_use() {
            if !raw.is_finite() {
                note(transition, self.enter_fault(Fault::SensorNonFinite));
            } else if w.flags & wf::SATURATED != 0 {
                note(transition, self.enter_fault(Fault::SensorSaturated));
            } else if w.flags & wf::BAD_STATUS != 0 {
                note(transition, self.enter_fault(Fault::SensorStatus));
            } else if self.wrench_age > self.settings.wrench_timeout_cycles || w.seq == 0 {
                note(transition, self.enter_fault(Fault::SensorStale));
            }
        }
        raw
    }

    /// The still test and the tare's running average, every cycle: the bias the reading `raw`
    /// gives at the pose `fk` when the sample is usable.
    fn update_still(
        &mut self,
        input: &CycleInput<N>,
        fk: &rcm_core::kinematics::Fk<N>,
        raw: &Wrench,
        q_ok: bool,
        dt: f64,
    ) {
        use holder_msgs::wrench_flags as wf;
        let w = &input.wrench;
        let usable = w.seq != 0
            && self.wrench_age <= self.settings.wrench_timeout_cycles
            && w.flags & (wf::SATURATED | wf::BAD_STATUS) == 0;
        let bias_sample = (q_ok && usable && raw.is_finite()).then(|| {
            let sensor = fk.frame(&self.params.tool.sensor);
            rcm_core::wrench::tare(
                raw,
                &self.params.tool.payload,
                &sensor.rotation,
                &self.params.chain.gravity,
            )
        });
        self.still
            .update(&self.settings.still, &input.qd, dt, bias_sample);
    }

    /// The enabling signal's age, and the pivot calibration's axes: it collects the shaft's
    /// axes while the scope is pivoted in the port by any means (jogged while idle, or moved by
    /// hand in translate).
    fn update_enabling(
        &mut self,
        input: &CycleInput<N>,
        fk: &rcm_core::kinematics::Fk<N>,
        q_ok: bool,
    ) {
        if input.requests & Action::Deadman.bit() != 0 {
            self.deadman_age = 0;
            self.deadman_seen = true;
        } else {
            self.deadman_age = self.deadman_age.saturating_add(1);
        }
        if let Some(cal) = &mut self.pivot
            && matches!(self.state, State::Idle | State::Translate)
            && q_ok
        {
            cal.add(&Shaft::new(fk, &self.params.tool));
        }
    }

    /// The operator's request of this cycle, decoded and handled (refused on an unusable joint
    /// state), or a pending tare's late answer.
    fn operator(
        &mut self,
        input: &CycleInput<N>,
        raw: &Wrench,
        fk: &rcm_core::kinematics::Fk<N>,
        q_ok: bool,
        transition: &mut Option<Transition>,
    ) -> Option<Reply> {
        let others = input.requests & !Action::Deadman.bit();
        if others == 0 {
            return self.tare_pending.and_then(|seq| self.complete_tare(seq));
        }
        let action = Action::from_code(others.trailing_zeros())?;
        if !q_ok {
            return Some(Reply {
                seq: input.request_seq,
                action,
                ok: false,
                text: "joint state unusable",
                warning: None,
            });
        }
        let raw_ok = if raw.is_finite() {
            *raw
        } else {
            Wrench::zero()
        };
        let request = Request::decode(action, input.request_arg);
        let (reply, t) = self.request(request, input.request_seq, input, &raw_ok, fk);
        note(transition, t);
        Some(reply)
    }

    /// The state's law for this cycle (`None` in idle and fault). Holding runs the law on the
    /// reading that means "no external wrench" for the law's own payload-inertia model, so a
    /// decelerating reference is no load; co-working on the real reading `raw`.
    fn run_law(
        &mut self,
        input: &CycleInput<N>,
        raw: Wrench,
        dt: f64,
    ) -> Option<Result<Output<N>, CoreError>> {
        let with = |wrench: Wrench| Input {
            q: input.q,
            qd: input.qd,
            wrench,
            dt,
        };
        match (self.state, &mut self.law) {
            (State::Fault, _) | (State::Idle, _) => None,
            (State::Translate, LawState::Translate(s)) => {
                Some(laws::translate_step(&self.params, s, &with(raw)))
            }
            (State::Holding | State::CoWorking, law) => {
                let reading = match (self.state, &*law) {
                    (State::CoWorking, _) => raw,
                    (_, LawState::Command(s)) => s.quiet_reading(&self.params, &input.q),
                    (_, LawState::Servo(s)) => s.quiet_reading(&self.params, &input.q),
                    _ => laws::quiet_reading(&self.params, &input.q, &self.bias),
                };
                match law {
                    LawState::Command(s) => {
                        Some(laws::command_step(&self.params, s, &with(reading)))
                    }
                    LawState::Servo(s) => Some(laws::servo_step(&self.params, s, &with(reading))),
                    _ => None,
                }
            }
            _ => None,
        }
    }

    /// The command from the law's result and the status it measured, after the guards on that
    /// status (the RCM error, a lasting port force, a joint limit) and on a refusal; in fault a
    /// hold, or a brake after an emergency stop.
    fn command_from(
        &mut self,
        result: Option<Result<Output<N>, CoreError>>,
        transition: &mut Option<Transition>,
    ) -> (Command<N>, Status) {
        let mut status = empty_status();
        let mut command = Command {
            mode: CommandMode::Position,
            values: self.hold_q,
            velocity: SVector::zeros(),
        };
        match result {
            Some(Ok(o)) => {
                status = o.status;
                self.guard(&status, transition);
                if self.state != State::Fault {
                    match o.mode {
                        laws::CommandMode::Position => {
                            command = Command {
                                mode: CommandMode::Position,
                                values: o.q,
                                velocity: o.qd,
                            };
                            self.last_command = Some(o.q);
                        }
                        laws::CommandMode::Torque => {
                            command.mode = CommandMode::Torque;
                            command.values = o.tau;
                            self.last_command = None;
                        }
                    }
                }
            }
            Some(Err(e)) => {
                let fault = match e {
                    CoreError::Singular => Fault::Singular,
                    CoreError::JointLimit(_) => Fault::JointLimit,
                    CoreError::NonFinite("wrench") => Fault::SensorNonFinite,
                    _ => Fault::LawRefused,
                };
                note(transition, self.enter_fault(fault));
            }
            None => {
                if self.state == State::Idle {
                    self.last_command = Some(self.hold_q);
                }
            }
        }
        if self.state == State::Fault {
            command = Command {
                mode: if self.fault == Fault::EStop {
                    CommandMode::Brake
                } else {
                    CommandMode::Hold
                },
                values: SVector::zeros(),
                velocity: SVector::zeros(),
            };
            self.last_command = None;
        }
        (command, status)
    }

    /// The guards on what the law measured while an RCM is held: the RCM error at once, the
    /// port force once it has lasted (not one sample's spike: an impact, a late robot cycle;
    /// the wall's load on tissue is what the guard is for); a joint limit in any state.
    fn guard(&mut self, status: &Status, transition: &mut Option<Transition>) {
        if matches!(self.state, State::Holding | State::CoWorking) {
            if status.rcm_error_norm() > self.settings.rcm_error_max {
                note(transition, self.enter_fault(Fault::RcmError));
            } else if status.trocar_force > self.settings.trocar_force_max {
                self.trocar_over = self.trocar_over.saturating_add(1);
                if self.trocar_over >= self.settings.trocar_force_cycles {
                    note(transition, self.enter_fault(Fault::TrocarForce));
                }
            } else {
                self.trocar_over = 0;
            }
        }
        if status.flags & FLAG_JOINT_LIMITED != 0 {
            note(transition, self.enter_fault(Fault::JointLimit));
        }
    }

    /// The robot interface: the first command is Hold, and position and torque mode are
    /// switched only through one cycle of Hold, so every switch starts from rest.
    fn through_hold(&mut self, mut command: Command<N>) -> Command<N> {
        let through_hold = matches!(
            (self.last_mode, command.mode),
            (None, _)
                | (Some(CommandMode::Position), CommandMode::Torque)
                | (Some(CommandMode::Torque), CommandMode::Position)
        );
        if through_hold && matches!(command.mode, CommandMode::Position | CommandMode::Torque) {
            command = Command {
                mode: CommandMode::Hold,
                values: SVector::zeros(),
                velocity: SVector::zeros(),
            };
        }
        self.last_mode = Some(command.mode);
        command
    }

    fn admittance_velocity(&self) -> [f64; 6] {
        match &self.law {
            LawState::Translate(s) => [s.velocity.x, s.velocity.y, s.velocity.z, 0.0, 0.0, 0.0],
            LawState::Command(CommandState { reference: r, .. })
            | LawState::Servo(ServoState { reference: r, .. }) => {
                let z = r.rotation * Vector3::z();
                let origin = r.tool_pose(self.params.tool.tip_offset).translation.vector;
                let v = r.omega.cross(&(origin - r.trocar.point)) + z * r.depth_rate;
                [v.x, v.y, v.z, r.omega.x, r.omega.y, r.omega.z]
            }
            LawState::None => [0.0; 6],
        }
    }
}

/// Keeps the cycle's first transition in `slot`: a later one in the same cycle is not the
/// reason the state changed.
fn note(slot: &mut Option<Transition>, t: Option<Transition>) {
    if slot.is_none() {
        *slot = t;
    }
}

/// A cycle's command: its mode, its values (joint positions, rad, or torques, N m) and the
/// position command's joint velocities, rad/s.
struct Command<const N: usize> {
    mode: CommandMode,
    values: SVector<f64, N>,
    velocity: SVector<f64, N>,
}

fn empty_status() -> Status {
    Status {
        rcm_error: nalgebra::Vector2::zeros(),
        depth: 0.0,
        pivot_angle: 0.0,
        condition: 1.0,
        external: Wrench::zero(),
        trocar_force: 0.0,
        trocar_force_at_grasp: 0.0,
        trocar_force_upper: 0.0,
        tool_speed: 0.0,
        tip_speed: 0.0,
        flags: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    use holder_model::{LoadOptions, load_str};
    use nalgebra::Isometry3;
    use rcm_core::Chain;

    use crate::config::Loaded;

    const SERVO: &str = "[controller]\nlevel = \"servo\"\n";

    #[test]
    fn states_levels_and_requests_convert_to_their_wire_codes_and_back() {
        use holder_msgs::{ControlLevel, ControllerState};
        let states = [
            State::Idle,
            State::Translate,
            State::Holding,
            State::CoWorking,
            State::Fault,
        ];
        for (i, st) in states.into_iter().enumerate() {
            assert_eq!(
                st.code(),
                i as u32 + 1,
                "{st:?}: the status and the log carry 1..5"
            );
            assert_eq!(State::from_code(st.code()), Some(st));
            assert_eq!(State::from(ControllerState::from(st)), st);
        }
        assert_eq!(State::from_code(0), None);
        assert_eq!(State::from_code(6), None);
        for (level, wire, log) in [
            (Level::Command, ControlLevel::Command, 0),
            (Level::Servo, ControlLevel::Servo, 1),
        ] {
            assert_eq!(ControlLevel::from(level), wire);
            assert_eq!(Level::from(wire), level);
            assert_eq!(level.log_code(), log);
        }
        for &a in Action::ALL {
            assert_eq!(Request::decode(a, [0.0; 4]).action(), a);
            assert_eq!(Request::decode(a, [1.0, 0.0, 0.0, 0.0]).action(), a);
        }
    }

    fn urdf(name: &str) -> String {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../models")
            .join(name);
        std::fs::read_to_string(path).unwrap()
    }

    fn build<const N: usize>(chain: Chain<N>, tool: rcm_core::ToolFrames) -> Controller<N> {
        let loaded = Loaded::from_str(SERVO, Path::new("t.toml")).unwrap();
        let (params, settings) = loaded.params(chain, tool).unwrap();
        Controller::new(params, settings)
    }

    /// The RA605-710, the 7-joint arm, and the 7-joint arm with an eighth joint on its flange
    /// (the most a log record carries, `holder_log::MAX_JOINTS`).
    fn arms() -> (Controller<6>, Controller<7>, Controller<8>) {
        let opts = LoadOptions::default();
        let six = load_str::<6>(&urdf("ra605_710.urdf"), &opts).unwrap();
        let seven = load_str::<7>(&urdf("arm7.urdf"), &opts).unwrap();
        let mut joints = [seven.chain.joints[6]; 8];
        joints[..7].copy_from_slice(&seven.chain.joints);
        joints[7].origin = Isometry3::identity();
        let eight = Chain {
            base: seven.chain.base,
            joints,
            gravity: seven.chain.gravity,
        };
        (
            build(six.chain, six.tool),
            build(seven.chain, seven.tool),
            build(eight, seven.tool),
        )
    }

    /// Every optional part of the state present, and the servo law running.
    fn fullest<const N: usize>(mut c: Controller<N>) -> Controller<N> {
        let q = SVector::<f64, N>::from_fn(|i, _| 0.1 * i as f64 - 0.3);
        let trocar = Trocar {
            point: Vector3::new(0.4, 0.1, 0.2),
            axis: nalgebra::Unit::new_normalize(Vector3::new(0.0, 0.1, -1.0)),
        };
        c.state = State::CoWorking;
        c.tared = true;
        c.trocar = Some(trocar);
        c.hold_q = q;
        c.last = Some((41, 41_000_000, q));
        c.last_command = Some(q);
        c.last_mode = Some(CommandMode::Torque);
        c.pivot = Some(PivotCalibration::new());
        c.accepted = Some(Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()));
        c.spike_run = 1;
        c.tare_pending = Some(7);
        c.law = LawState::Servo(ServoState::start(&c.params, &q, trocar, c.bias));
        c
    }

    fn len<const N: usize>(c: &Controller<N>) -> usize {
        c.snapshot(&mut [0; 4096]).unwrap()
    }

    /// The fullest snapshot is `snapshot_max_len` long, restores to the same bytes, and leaving
    /// out any optional part or running any other law makes it shorter.
    fn worst_case<const N: usize>(c: Controller<N>) -> usize {
        let full = fullest(c);
        let mut buf = [0; 4096];
        let n = full.snapshot(&mut buf).unwrap();
        assert_eq!(n, snapshot_max_len(N), "{N} joints");
        let mut copy = Controller::new(full.params, full.settings);
        copy.restore(&buf[..n]).unwrap();
        let mut again = [0; 4096];
        assert_eq!(copy.snapshot(&mut again), Ok(n));
        assert_eq!(buf[..n], again[..n]);

        let q = full.hold_q;
        let trocar = full.trocar.unwrap();
        let bias = full.bias;
        let laws = [
            LawState::None,
            LawState::Translate(TranslateState::start(&full.params, &q, bias)),
            LawState::Command(CommandState::start(&full.params, &q, trocar, bias)),
        ];
        for law in laws {
            let mut other = full.clone();
            other.law = law;
            assert!(len(&other) < n, "{N} joints, {law:?}");
        }
        let leave_out: [fn(&mut Controller<N>); 5] = [
            |c| c.trocar = None,
            |c| c.last = None,
            |c| c.last_command = None,
            |c| c.pivot = None,
            |c| c.accepted = None,
        ];
        for (k, leave) in leave_out.into_iter().enumerate() {
            let mut other = full.clone();
            leave(&mut other);
            assert!(len(&other) < n, "{N} joints, part {k} left out");
        }
        n
    }

    #[test]
    fn the_longest_snapshot_has_every_part_and_the_servo_law_and_fits_a_log_record() {
        let (six, seven, eight) = arms();
        assert_eq!(worst_case(six), 1094);
        assert_eq!(worst_case(seven), 1150);
        assert_eq!(worst_case(eight), 1206);
        assert_eq!(holder_log::MAX_JOINTS, 8);
        assert!(snapshot_max_len(holder_log::MAX_JOINTS) <= holder_log::SNAPSHOT_BYTES);
    }

    #[test]
    fn a_short_buffer_and_a_pending_identification_are_told_apart() {
        let full = fullest(arms().1);
        let n = len(&full);
        assert_eq!(
            full.snapshot(&mut vec![0; n - 1]),
            Err(NoSnapshot::TooSmall {
                needed: n,
                capacity: n - 1
            })
        );
        assert_eq!(
            full.snapshot(&mut [0; 8]),
            Err(NoSnapshot::TooSmall {
                needed: n,
                capacity: 8
            })
        );
        let mut identifying = full.clone();
        identifying.sample_count = 1;
        assert_eq!(
            identifying.snapshot(&mut [0; 4096]),
            Err(NoSnapshot::IdentificationPending)
        );
    }
}
