//! The operator's requests: what each does to the procedure, and its answer.

use rcm_core::identify::{ToolLoad, identify_tool_load};
use rcm_core::laws::TranslateState;
use rcm_core::rcm::Shaft;
use rcm_core::registration::{self, PivotCalibration};
use rcm_core::wrench::{Wrench, external_wrench};
use rcm_core::{CoreError, Inertia};

use super::types::*;
use super::{Controller, LawState};
use crate::still::NotStill;

impl<const N: usize> Controller<N> {
    /// Handle one operator request. Returns the reply and any transition.
    pub(super) fn request(
        &mut self,
        action: Action,
        seq: u64,
        arg: [f64; 4],
        input: &CycleInput<N>,
        raw: &Wrench,
        fk: &rcm_core::kinematics::Fk<N>,
    ) -> (Reply, Option<Transition>) {
        let reply = |ok: bool, text: &'static str| Reply {
            seq,
            action,
            ok,
            text,
            warning: None,
        };
        let shaft = Shaft::new(fk, &self.params.tool);
        match action {
            Action::Status | Action::Deadman | Action::Shutdown => (reply(true, "ok"), None),
            Action::EStop => (reply(true, "braking"), self.enter_fault(Fault::EStop)),
            Action::Reset => {
                if self.state != State::Fault {
                    return (reply(false, "not in fault"), None);
                }
                self.fault = Fault::None;
                self.tared = false;
                self.tare_pending = None;
                self.trocar = None;
                self.hold_q = input.q;
                self.last_command = None;
                // A restarted sensor driver may count its sequence from anywhere.
                self.last_wrench_seq = 0;
                self.accepted = None;
                self.spike_run = 0;
                // Start again from Hold: that is how a braked robot is released.
                self.last_mode = None;
                let t = self.go(State::Idle, "reset by the operator");
                (reply(true, "reset: idle, tare before co-working"), t)
            }
            _ if self.state == State::Fault => (reply(false, "in fault: reset first"), None),
            Action::Translate => {
                if !matches!(self.state, State::Idle | State::Holding) {
                    return (reply(false, "translate only from idle or holding"), None);
                }
                self.law =
                    LawState::Translate(TranslateState::start(&self.params, &input.q, self.bias));
                let start_q = self.bumpless_start(&input.q);
                if let LawState::Translate(s) = &mut self.law {
                    s.q_cmd = start_q;
                }
                self.trocar = None;
                let t = self.go(State::Translate, "translate requested");
                (reply(true, "translating"), t)
            }
            Action::Register => {
                if !matches!(self.state, State::Idle | State::Translate | State::Holding) {
                    return (
                        reply(false, "register from idle, translate or holding"),
                        None,
                    );
                }
                let depth = if arg[0] > 0.0 {
                    arg[0]
                } else {
                    self.settings.registration_depth
                };
                match registration::at_insertion(&shaft, depth) {
                    Ok(trocar) => {
                        self.trocar = Some(trocar);
                        self.start_rcm_law(&input.q, trocar);
                        let t = self.go(State::Holding, "RCM registered at the insertion point");
                        (reply(true, "registered"), t)
                    }
                    Err(_) => (reply(false, "registration depth must be positive"), None),
                }
            }
            Action::RegisterPivot => {
                if arg[0] == 0.0 {
                    self.pivot = Some(PivotCalibration::new());
                    return (reply(true, "pivot calibration: collecting axes"), None);
                }
                let Some(cal) = self.pivot.take() else {
                    return (reply(false, "no pivot calibration in progress"), None);
                };
                match cal.solve(self.settings.pivot_min_spread) {
                    Ok(mut trocar) => {
                        trocar.axis = nalgebra::Unit::new_normalize(shaft.z);
                        self.trocar = Some(trocar);
                        self.start_rcm_law(&input.q, trocar);
                        let t = self.go(State::Holding, "RCM registered by pivot calibration");
                        (reply(true, "registered by pivot calibration"), t)
                    }
                    Err(_) => (
                        reply(false, "pivot calibration: axes do not pivot enough"),
                        None,
                    ),
                }
            }
            Action::Enable => {
                if self.state != State::Holding {
                    return (reply(false, "enable only from holding"), None);
                }
                if self.tare_pending.is_some() {
                    return (reply(false, "tare in progress"), None);
                }
                if !self.tared {
                    return (reply(false, "tare first"), None);
                }
                if !(self.deadman_alive() || self.settings.deadman_latched) {
                    return (reply(false, "no enabling signal"), None);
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
                    return (
                        reply(false, "the sensor reads a load: release the holder"),
                        None,
                    );
                }
                // The servo level's external-wrench feed-forward ramps in from here.
                if let LawState::Servo(s) = &mut self.law {
                    s.restart_feedforward();
                }
                let t = self.go(State::CoWorking, "co-working enabled");
                (reply(true, "co-working"), t)
            }
            Action::Disable => {
                if self.state == State::CoWorking {
                    let t = self.go(State::Holding, "co-working disabled");
                    (reply(true, "holding"), t)
                } else if self.state == State::Translate {
                    self.law = LawState::None;
                    self.hold_q = input.q;
                    let t = self.go(State::Idle, "translate stopped");
                    (reply(true, "idle"), t)
                } else {
                    (reply(false, "nothing to disable"), None)
                }
            }
            Action::Hold => match (self.state, self.trocar) {
                (State::Holding, _) => (reply(true, "holding"), None),
                (_, Some(_)) if self.state == State::CoWorking => {
                    let t = self.go(State::Holding, "hold requested");
                    (reply(true, "holding"), t)
                }
                _ => {
                    self.law = LawState::None;
                    self.hold_q = self.last_command.unwrap_or(input.q);
                    let t = self.go(State::Idle, "hold requested");
                    (reply(true, "idle"), t)
                }
            },
            Action::Tare => {
                if self.state == State::CoWorking {
                    return (reply(false, "no tare during co-working"), None);
                }
                match self.still.averaged(&self.settings.still) {
                    Ok(bias) => {
                        self.set_bias(bias);
                        self.tared = true;
                        (reply(true, "tared"), None)
                    }
                    // Still, but not for long enough yet: the tare completes (and answers
                    // again) once it has its samples.
                    Err(NotStill::Moving) if self.still.is_still(&self.settings.still) => {
                        self.tare_pending = Some(seq);
                        (reply(true, "taring: averaging the still samples"), None)
                    }
                    Err(why) => (reply(false, why.text()), None),
                }
            }
            Action::IdentifyTool => {
                if self.state == State::CoWorking {
                    return (reply(false, "not during co-working"), None);
                }
                match arg[0] as i64 {
                    0 => {
                        if self.sample_count >= IDENTIFY_SAMPLES {
                            return (reply(false, "identification buffer full"), None);
                        }
                        // The reading averaged over the still run, as the tare takes it.
                        let bias = match self.still.averaged(&self.settings.still) {
                            Ok(b) => b,
                            Err(why) => return (reply(false, why.text()), None),
                        };
                        let sensor = fk.frame(&self.params.tool.sensor);
                        let weight = rcm_core::wrench::payload_wrench(
                            &self.params.tool.payload,
                            &sensor.rotation,
                            &self.params.chain.gravity,
                        );
                        self.samples[self.sample_count] = (sensor.rotation, bias + weight);
                        self.sample_count += 1;
                        (reply(true, "sample added"), None)
                    }
                    1 => match identify_tool_load(
                        &self.samples[..self.sample_count],
                        &self.params.chain.gravity,
                    ) {
                        Ok(load) => {
                            let warning = self.apply_tool_load(&load);
                            let text = match warning {
                                Some(_) => IDENTIFIED_BELOW_PAYLOAD_INERTIA,
                                None => "tool identified: payload and bias updated",
                            };
                            (
                                Reply {
                                    warning,
                                    ..reply(true, text)
                                },
                                None,
                            )
                        }
                        Err(CoreError::Singular) => {
                            (reply(false, "orientations too similar: add samples"), None)
                        }
                        Err(_) => (reply(false, "identification failed"), None),
                    },
                    _ => {
                        self.sample_count = 0;
                        (reply(true, "samples cleared"), None)
                    }
                }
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
