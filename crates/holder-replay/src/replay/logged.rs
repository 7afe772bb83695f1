//! The daemon's logged outputs of each step, found by the step's log time and tick: the joint
//! command, the external wrench on `/wrench/world` and the controller state. Each cycle logs at
//! most one message per topic, at the cycle's time; the command and the state are the step's
//! when their tick is the input's too.

use holder_log::codec::{decode_topic, to_record};
use holder_log::msg::topic;
use holder_log::{
    ControllerInputRecord, ControllerStateRecord, JointCommandRecord, LogMessage, LogReader,
    Record, WrenchFrame, WrenchRecord,
};

/// The logged controller inputs in recorded order (the per-topic sequence numbers the writer
/// gave each file).
pub(super) fn recorded_inputs(reader: &LogReader) -> Vec<LogMessage<'_>> {
    let mut inputs: Vec<LogMessage<'_>> = reader.messages_on(topic::CONTROLLER_INPUT).collect();
    inputs.sort_by_key(|m| m.sequence);
    inputs
}

/// The outputs logged for one step.
pub(super) struct Logged {
    /// The joint command of the step's tick.
    pub command: Option<JointCommandRecord>,
    /// The external wrench in world axes.
    pub world: Option<WrenchRecord>,
    /// The controller state of the step's tick.
    pub state: Option<ControllerStateRecord>,
}

/// The logged outputs, walked step by step in recorded order.
pub(super) struct LoggedOutputs<'a> {
    commands: Cursor<'a>,
    world: Cursor<'a>,
    states: Cursor<'a>,
}

impl<'a> LoggedOutputs<'a> {
    pub fn new(reader: &'a LogReader) -> Self {
        LoggedOutputs {
            commands: Cursor::new(reader, topic::JOINT_COMMAND),
            world: Cursor::new(reader, topic::WRENCH_WORLD),
            states: Cursor::new(reader, topic::CONTROLLER_STATE),
        }
    }

    /// The outputs logged at `log_time` (ns) for `tick`.
    pub fn at(&mut self, log_time: u64, tick: u64) -> Logged {
        Logged {
            command: self
                .commands
                .at(log_time)
                .and_then(|c| decode_command(&c))
                .filter(|c| c.tick == tick),
            world: self
                .world
                .at(log_time)
                .and_then(|w| decode_world_wrench(&w)),
            state: self
                .states
                .at(log_time)
                .and_then(|c| decode_state(&c))
                .filter(|c| c.tick == tick),
        }
    }

    /// Logged commands no replayed input found: passed over, or left after the last input.
    pub fn orphan_commands(&self) -> u64 {
        self.commands.skipped + self.commands.left()
    }
}

pub(super) fn decode_input(m: &LogMessage<'_>) -> Option<ControllerInputRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::ControllerInput(r)) => Some(r),
        _ => None,
    }
}

fn decode_command(m: &LogMessage<'_>) -> Option<JointCommandRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::JointCommand(r)) => Some(r),
        _ => None,
    }
}

fn decode_world_wrench(m: &LogMessage<'_>) -> Option<WrenchRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::Wrench(r)) if r.frame == WrenchFrame::World => Some(r),
        _ => None,
    }
}

fn decode_state(m: &LogMessage<'_>) -> Option<ControllerStateRecord> {
    match to_record(&decode_topic(m.topic, m.data).ok()?, &[]) {
        Some(Record::ControllerState(r)) => Some(r),
        _ => None,
    }
}

/// A topic's messages in recorded order, with a cursor that finds the one logged at a given
/// log time (each cycle logs at most one per topic, at the cycle's time).
struct Cursor<'a> {
    messages: Vec<LogMessage<'a>>,
    next: usize,
    skipped: u64,
}

impl<'a> Cursor<'a> {
    fn new(reader: &'a holder_log::LogReader, topic: &'a str) -> Self {
        let mut messages: Vec<LogMessage<'a>> = reader.messages_on(topic).collect();
        messages.sort_by_key(|m| m.sequence);
        Cursor {
            messages,
            next: 0,
            skipped: 0,
        }
    }

    /// The message logged at `log_time`, if any; messages before it are passed over.
    fn at(&mut self, log_time: u64) -> Option<LogMessage<'a>> {
        while self.next < self.messages.len() && self.messages[self.next].log_time < log_time {
            self.skipped += 1;
            self.next += 1;
        }
        let m = self.messages.get(self.next)?;
        (m.log_time == log_time).then(|| {
            self.next += 1;
            *m
        })
    }

    fn left(&self) -> u64 {
        (self.messages.len() - self.next) as u64
    }
}
