//! The operator's requests: what each does to the procedure, and its answer.

use nalgebra::SVector;
use rcm_core::identify::{ToolLoad, identify_tool_load};
use rcm_core::laws::TranslateState;
use rcm_core::rcm::Shaft;
use rcm_core::registration::{self, PivotCalibration};
use rcm_core::wrench::{Wrench, external_wrench};
use rcm_core::{CoreError, Inertia};

use super::types::*;
use super::{Controller, LawState};
use crate::still::NotStill;

/// An operator request decoded once from its action and arguments.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Request {
    /// Report status (no transition).
    Status,
    /// Idle or holding -> translate.
    Translate,
    /// Register the RCM at the current insertion point, the tip `depth` m past the trocar
    /// (`None`: the configured `procedure.registration_depth`).
    Register {
        /// The tip's depth past the trocar, m.
        depth: Option<f64>,
    },
    /// A pivot calibration's step.
    RegisterPivot(PivotStep),
    /// Holding -> co-working.
    Enable,
    /// Co-working -> holding (translate -> idle).
    Disable,
    /// Anything but fault -> holding (or idle without an RCM).
    Hold,
    /// Take the daemon-side bias at a still pose.
    Tare,
    /// A tool load identification's step.
    IdentifyTool(IdentifyStep),
    /// Fault -> idle.
    Reset,
    /// Brake at once.
    EStop,
    /// The enabling-signal heartbeat.
    Deadman,
    /// A clean shutdown (the daemon's loop acts on it).
    Shutdown,
}

impl Request {
    /// The request `action` with the arguments `arg` asks for: `Register`'s `arg[0]` is the
    /// depth (m; not above zero: the configured one), `RegisterPivot`'s and `IdentifyTool`'s
    /// their step ([`PivotStep::from_arg`], [`IdentifyStep::from_arg`]).
    pub fn decode(action: Action, arg: [f64; 4]) -> Self {
        match action {
            Action::Status => Self::Status,
            Action::Translate => Self::Translate,
            Action::Register => Self::Register {
                depth: (arg[0] > 0.0).then_some(arg[0]),
            },
            Action::RegisterPivot => Self::RegisterPivot(PivotStep::from_arg(arg[0])),
            Action::Enable => Self::Enable,
            Action::Disable => Self::Disable,
            Action::Hold => Self::Hold,
            Action::Tare => Self::Tare,
            Action::IdentifyTool => Self::IdentifyTool(IdentifyStep::from_arg(arg[0])),
            Action::Reset => Self::Reset,
            Action::EStop => Self::EStop,
            Action::Deadman => Self::Deadman,
            Action::Shutdown => Self::Shutdown,
        }
    }

    /// The action this request is one of.
    pub fn action(self) -> Action {
        match self {
            Self::Status => Action::Status,
            Self::Translate => Action::Translate,
            Self::Register { .. } => Action::Register,
            Self::RegisterPivot(_) => Action::RegisterPivot,
            Self::Enable => Action::Enable,
            Self::Disable => Action::Disable,
            Self::Hold => Action::Hold,
            Self::Tare => Action::Tare,
            Self::IdentifyTool(_) => Action::IdentifyTool,
            Self::Reset => Action::Reset,
            Self::EStop => Action::EStop,
            Self::Deadman => Action::Deadman,
            Self::Shutdown => Action::Shutdown,
        }
    }
}

/// What a request did: whether it was done, the answer's text, a warning, and the transition.
struct Answer {
    ok: bool,
    text: &'static str,
    warning: Option<BelowPayloadInertia>,
    transition: Option<Transition>,
}

impl Answer {
    /// Done, with no transition.
    fn done(text: &'static str) -> Self {
        Self::moved(text, None)
    }

    /// Done, with the transition it made (if the state changed).
    fn moved(text: &'static str, transition: Option<Transition>) -> Self {
        Self {
            ok: true,
            text,
            warning: None,
            transition,
        }
    }

    /// Refused: nothing changed.
    fn refused(text: &'static str) -> Self {
        Self {
            ok: false,
            text,
            warning: None,
            transition: None,
        }
    }
}

impl<const N: usize> Controller<N> {
    /// Handles one operator request, decoded: what it does to the procedure, its answer (with
    /// the request's `seq`) and any transition it made.
    pub(super) fn request(
        &mut self,
        request: Request,
        seq: u64,
        input: &CycleInput<N>,
        raw: &Wrench,
        fk: &rcm_core::kinematics::Fk<N>,
    ) -> (Reply, Option<Transition>) {
        let answer = match request {
            Request::Status | Request::Deadman | Request::Shutdown => Answer::done("ok"),
            Request::EStop => Answer::moved("braking", self.enter_fault(Fault::EStop)),
            Request::Reset => self.reset(&input.q),
            _ if self.state == State::Fault => Answer::refused("in fault: reset first"),
            Request::Translate => self.translate(&input.q),
            Request::Register { depth } => self.register(depth, &input.q, fk),
            Request::RegisterPivot(step) => self.register_pivot(step, &input.q, fk),
            Request::Enable => self.enable(raw, fk),
            Request::Disable => self.disable(&input.q),
            Request::Hold => self.hold(&input.q),
            Request::Tare => self.tare(seq),
            Request::IdentifyTool(step) => self.identify_tool(step, fk),
        };
        let reply = Reply {
            seq,
            action: request.action(),
            ok: answer.ok,
            text: answer.text,
            warning: answer.warning,
        };
        (reply, answer.transition)
    }

    /// Fault -> idle: everything a fault may have left is forgotten; co-working needs a new
    /// tare.
    fn reset(&mut self, q: &SVector<f64, N>) -> Answer {
        if self.state != State::Fault {
            return Answer::refused("not in fault");
        }
        self.fault = Fault::None;
        self.tared = false;
        self.tare_pending = None;
        self.trocar = None;
        self.hold_q = *q;
        self.last_command = None;
        // A restarted sensor driver may count its sequence from anywhere.
        self.last_wrench_seq = 0;
        self.accepted = None;
        self.spike_run = 0;
        // Start again from Hold: that is how a braked robot is released.
        self.last_mode = None;
        let t = self.go(State::Idle, "reset by the operator");
        Answer::moved("reset: idle, tare before co-working", t)
    }

    /// Idle or holding -> translate, bumpless from the last command; the RCM is given up.
    fn translate(&mut self, q: &SVector<f64, N>) -> Answer {
        if !matches!(self.state, State::Idle | State::Holding) {
            return Answer::refused("translate only from idle or holding");
        }
        self.law = LawState::Translate(TranslateState::start(&self.params, q, self.bias));
        let start_q = self.bumpless_start(q);
        if let LawState::Translate(s) = &mut self.law {
            s.q_cmd = start_q;
        }
        self.trocar = None;
        let t = self.go(State::Translate, "translate requested");
        Answer::moved("translating", t)
    }

    /// Registers the RCM at the insertion point, the tip `depth` m past the trocar (the
    /// configured depth when `None`), and holds it.
    fn register(
        &mut self,
        depth: Option<f64>,
        q: &SVector<f64, N>,
        fk: &rcm_core::kinematics::Fk<N>,
    ) -> Answer {
        if !matches!(self.state, State::Idle | State::Translate | State::Holding) {
            return Answer::refused("register from idle, translate or holding");
        }
        let depth = depth.unwrap_or(self.settings.registration_depth);
        let shaft = Shaft::new(fk, &self.params.tool);
        match registration::at_insertion(&shaft, depth) {
            Ok(trocar) => {
                self.trocar = Some(trocar);
                self.start_rcm_law(q, trocar);
                let t = self.go(State::Holding, "RCM registered at the insertion point");
                Answer::moved("registered", t)
            }
            Err(_) => Answer::refused("registration depth must be positive"),
        }
    }

    /// Pivot calibration: start collecting the shaft's axes, or fit their pivot point and hold
    /// it as the RCM.
    fn register_pivot(
        &mut self,
        step: PivotStep,
        q: &SVector<f64, N>,
        fk: &rcm_core::kinematics::Fk<N>,
    ) -> Answer {
        if step == PivotStep::Start {
            self.pivot = Some(PivotCalibration::new());
            return Answer::done("pivot calibration: collecting axes");
        }
        let Some(cal) = self.pivot.take() else {
            return Answer::refused("no pivot calibration in progress");
        };
        match cal.solve(self.settings.pivot_min_spread) {
            Ok(mut trocar) => {
                let shaft = Shaft::new(fk, &self.params.tool);
                trocar.axis = nalgebra::Unit::new_normalize(shaft.z);
                self.trocar = Some(trocar);
                self.start_rcm_law(q, trocar);
                let t = self.go(State::Holding, "RCM registered by pivot calibration");
                Answer::moved("registered by pivot calibration", t)
            }
            Err(_) => Answer::refused("pivot calibration: axes do not pivot enough"),
        }
    }

    /// Holding -> co-working: only tared, with the enabling signal, and with no load on the
    /// sensor (`raw`, the reading), so that nothing moves the arm at the switch.
    fn enable(&mut self, raw: &Wrench, fk: &rcm_core::kinematics::Fk<N>) -> Answer {
        if self.state != State::Holding {
            return Answer::refused("enable only from holding");
        }
        if self.tare_pending.is_some() {
            return Answer::refused("tare in progress");
        }
        if !self.tared {
            return Answer::refused("tare first");
        }
        if !(self.deadman_alive() || self.settings.deadman_latched) {
            return Answer::refused("no enabling signal");
        }
        let sensor = fk.frame(&self.params.tool.sensor);
        let ext = external_wrench(
            raw,
            &self.bias,
            &self.params.tool.payload,
            &sensor.rotation,
            &self.params.chain.gravity,
        );
        if !(ext.force.norm() <= self.settings.enable_force_max
            && ext.torque.norm() <= self.settings.enable_moment_max)
        {
            return Answer::refused("the sensor reads a load: release the holder");
        }
        // The servo level's external-wrench feed-forward ramps in from here.
        if let LawState::Servo(s) = &mut self.law {
            s.restart_feedforward();
        }
        let t = self.go(State::CoWorking, "co-working enabled");
        Answer::moved("co-working", t)
    }

    /// Co-working -> holding, or translate -> idle.
    fn disable(&mut self, q: &SVector<f64, N>) -> Answer {
        match self.state {
            State::CoWorking => {
                let t = self.go(State::Holding, "co-working disabled");
                Answer::moved("holding", t)
            }
            State::Translate => {
                self.law = LawState::None;
                self.hold_q = *q;
                let t = self.go(State::Idle, "translate stopped");
                Answer::moved("idle", t)
            }
            _ => Answer::refused("nothing to disable"),
        }
    }

    /// Hold: co-working -> holding with an RCM; without one, idle at the last command.
    fn hold(&mut self, q: &SVector<f64, N>) -> Answer {
        match (self.state, self.trocar) {
            (State::Holding, _) => Answer::done("holding"),
            (State::CoWorking, Some(_)) => {
                let t = self.go(State::Holding, "hold requested");
                Answer::moved("holding", t)
            }
            _ => {
                self.law = LawState::None;
                self.hold_q = self.last_command.unwrap_or(*q);
                let t = self.go(State::Idle, "hold requested");
                Answer::moved("idle", t)
            }
        }
    }

    /// The tare: the bias from the still run's average, now, or once the run is long enough
    /// (the request `seq` is answered again then).
    fn tare(&mut self, seq: u64) -> Answer {
        if self.state == State::CoWorking {
            return Answer::refused("no tare during co-working");
        }
        match self.still.averaged(&self.settings.still) {
            Ok(bias) => {
                self.set_bias(bias);
                self.tared = true;
                Answer::done("tared")
            }
            // Still, but not for long enough yet: the tare completes (and answers again) once
            // it has its samples.
            Err(NotStill::Moving) if self.still.is_still(&self.settings.still) => {
                self.tare_pending = Some(seq);
                Answer::done("taring: averaging the still samples")
            }
            Err(why) => Answer::refused(why.text()),
        }
    }

    /// Tool load identification: add a still sample at this orientation, solve for the
    /// payload and the bias, or clear the samples.
    fn identify_tool(&mut self, step: IdentifyStep, fk: &rcm_core::kinematics::Fk<N>) -> Answer {
        if self.state == State::CoWorking {
            return Answer::refused("not during co-working");
        }
        match step {
            IdentifyStep::Add => {
                if self.sample_count >= IDENTIFY_SAMPLES {
                    return Answer::refused("identification buffer full");
                }
                // The reading averaged over the still run, as the tare takes it.
                let bias = match self.still.averaged(&self.settings.still) {
                    Ok(b) => b,
                    Err(why) => return Answer::refused(why.text()),
                };
                let sensor = fk.frame(&self.params.tool.sensor);
                let weight = rcm_core::wrench::payload_wrench(
                    &self.params.tool.payload,
                    &sensor.rotation,
                    &self.params.chain.gravity,
                );
                self.samples[self.sample_count] = (sensor.rotation, bias + weight);
                self.sample_count += 1;
                Answer::done("sample added")
            }
            IdentifyStep::Solve => match identify_tool_load(
                &self.samples[..self.sample_count],
                &self.params.chain.gravity,
            ) {
                Ok(load) => {
                    let warning = self.apply_tool_load(&load);
                    let text = match warning {
                        Some(_) => IDENTIFIED_BELOW_PAYLOAD_INERTIA,
                        None => "tool identified: payload and bias updated",
                    };
                    Answer {
                        warning,
                        ..Answer::done(text)
                    }
                }
                Err(CoreError::Singular) => {
                    Answer::refused("orientations too similar: add samples")
                }
                Err(_) => Answer::refused("identification failed"),
            },
            IdentifyStep::Clear => {
                self.sample_count = 0;
                Answer::done("samples cleared")
            }
        }
    }

    /// A pending tare's answer once its average is complete or it cannot be had (the arm moved,
    /// the reading spread); `None` while it waits. A fault ends it.
    pub(super) fn complete_tare(&mut self, seq: u64) -> Option<Reply> {
        let reply = |ok: bool, text: &'static str| Reply {
            seq,
            action: Action::Tare,
            ok,
            text,
            warning: None,
        };
        let answer = match self.still.averaged(&self.settings.still) {
            _ if self.state == State::Fault => reply(false, "tare ended by a fault"),
            Ok(bias) => {
                self.set_bias(bias);
                self.tared = true;
                reply(true, "tared")
            }
            Err(NotStill::Moving) if self.still.is_still(&self.settings.still) => return None,
            Err(NotStill::Moving) => reply(false, "the arm moved during the tare"),
            Err(why) => reply(false, why.text()),
        };
        self.tare_pending = None;
        Some(answer)
    }

    /// Take an identified tool load as the payload; returns the warning the new payload calls
    /// for, checked again as at start.
    pub(super) fn apply_tool_load(&mut self, load: &ToolLoad) -> Option<BelowPayloadInertia> {
        let mut payload: Inertia = load.payload();
        // The identification cannot see the rotational inertia: keep the model's.
        payload.inertia = self.params.tool.payload.inertia;
        self.params.tool.payload = payload;
        self.set_bias(load.bias());
        self.tared = true;
        // The running bias estimates were taken with the old payload.
        self.still.restart();
        BelowPayloadInertia::check(&self.params)
    }
}
