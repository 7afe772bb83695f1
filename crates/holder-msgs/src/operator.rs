//! Operator requests to the daemon and its replies.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::{code_enum, impl_message};
use crate::{Header, MessageKind, MsgError};

/// The capacity of [`OperatorReply::message`], bytes.
pub const OPERATOR_MESSAGE_LEN: usize = 128;

code_enum! {
    /// What the operator asks the daemon to do.
    pub enum OperatorAction: "action" {
        /// Reply with the current state; changes nothing.
        Status = 1,
        /// Enter the fixed-attitude translation mode.
        Translate = 2,
        /// Register the trocar at the current insertion point.
        Register = 3,
        /// Register the trocar by pivot calibration (least-squares point of the seen shaft axes).
        RegisterPivot = 4,
        /// Enter co-working (compliant to touch).
        Enable = 5,
        /// Leave co-working and hold.
        Disable = 6,
        /// Hold stiffly at the current pose.
        Hold = 7,
        /// Tare the wrench bias at the current still pose.
        Tare = 8,
        /// Fit the tool's mass, centre of mass and sensor bias from several orientations.
        IdentifyTool = 9,
        /// Clear a fault (the arm stays holding).
        Reset = 10,
        /// Emergency stop: brake at once.
        EStop = 11,
        /// The enabling-device heartbeat; `arg[0]` is 1.0 while pressed, 0.0 when released.
        Deadman = 12,
        /// Hold, close the log and exit.
        Shutdown = 13,
    }
}

impl OperatorAction {
    /// The action a wire code stands for (`None` for a code no action has).
    pub fn from_code(code: u32) -> Option<Self> {
        Self::try_from(code).ok()
    }

    /// Its bit in a set of requests, `1 << code` (holderd's `CycleInput::requests`).
    pub const fn bit(self) -> u32 {
        1 << (self as u32)
    }

    /// Its name as the logs and the run summary write it (`"Tare"`, `"RegisterPivot"`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Status => "Status",
            Self::Translate => "Translate",
            Self::Register => "Register",
            Self::RegisterPivot => "RegisterPivot",
            Self::Enable => "Enable",
            Self::Disable => "Disable",
            Self::Hold => "Hold",
            Self::Tare => "Tare",
            Self::IdentifyTool => "IdentifyTool",
            Self::Reset => "Reset",
            Self::EStop => "EStop",
            Self::Deadman => "Deadman",
            Self::Shutdown => "Shutdown",
        }
    }

    /// Its word on the command line (`holder ctl`) and in scenarios (`"tare"`,
    /// `"register-pivot"`, `"estop"`): [`Display`](core::fmt::Display) writes it and
    /// [`FromStr`](core::str::FromStr) reads it.
    pub const fn word(self) -> &'static str {
        match self {
            Self::Status => "status",
            Self::Translate => "translate",
            Self::Register => "register",
            Self::RegisterPivot => "register-pivot",
            Self::Enable => "enable",
            Self::Disable => "disable",
            Self::Hold => "hold",
            Self::Tare => "tare",
            Self::IdentifyTool => "identify-tool",
            Self::Reset => "reset",
            Self::EStop => "estop",
            Self::Deadman => "deadman",
            Self::Shutdown => "shutdown",
        }
    }
}

impl core::fmt::Display for OperatorAction {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.word())
    }
}

/// A word that names no operator action (see [`OperatorAction::word`]).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not an operator action (one of: {words})", words = action_words())]
pub struct UnknownAction(pub String);

fn action_words() -> String {
    let words: Vec<&str> = OperatorAction::ALL.iter().map(|a| a.word()).collect();
    words.join(", ")
}

impl core::str::FromStr for OperatorAction {
    type Err = UnknownAction;

    fn from_str(word: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .iter()
            .copied()
            .find(|a| a.word() == word)
            .ok_or_else(|| UnknownAction(word.to_string()))
    }
}

/// The steps of a pivot calibration, in [`OperatorAction::RegisterPivot`]'s `arg[0]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum PivotStep {
    /// Start collecting the shaft's axes (0).
    Start,
    /// Fit the pivot point and register it (any other value).
    Finish,
}

impl PivotStep {
    /// The step `arg` asks for: 0 starts, anything else finishes.
    pub fn from_arg(arg: f64) -> Self {
        if arg == 0.0 {
            Self::Start
        } else {
            Self::Finish
        }
    }

    /// The argument that asks for this step.
    pub const fn arg(self) -> f64 {
        match self {
            Self::Start => 0.0,
            Self::Finish => 1.0,
        }
    }
}

/// The steps of a tool identification, in [`OperatorAction::IdentifyTool`]'s `arg[0]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum IdentifyStep {
    /// Add the current still reading and orientation as a sample (0).
    Add,
    /// Solve for the payload and the bias from the samples (1).
    Solve,
    /// Forget the samples (any other value).
    Clear,
}

impl IdentifyStep {
    /// The step `arg` asks for, by its integer part: 0 adds, 1 solves, anything else clears.
    pub fn from_arg(arg: f64) -> Self {
        match arg as i64 {
            0 => Self::Add,
            1 => Self::Solve,
            _ => Self::Clear,
        }
    }

    /// The argument that asks for this step.
    pub const fn arg(self) -> f64 {
        match self {
            Self::Add => 0.0,
            Self::Solve => 1.0,
            Self::Clear => 2.0,
        }
    }
}

/// A request from an operator client (`holder ctl`, a script, a foot pedal). 72 bytes.
///
/// The deadman service carries the same type with [`OperatorAction::Deadman`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("holder.v1.OperatorRequest")]
#[repr(C)]
pub struct OperatorRequest {
    /// The common header; its `seq` identifies the request in the reply.
    pub header: Header,
    /// The [`OperatorAction`] code.
    pub action: u32,
    /// Explicit padding, always 0.
    pub reserved: u32,
    /// Action arguments (their meaning is defined per action; unused ones are 0).
    pub arg: [f64; 4],
    /// An identifier chosen by the client, repeated in the reply.
    pub client_id: u64,
}

impl OperatorRequest {
    /// A request for `action` from `client_id` with zero arguments.
    pub const fn new(action: OperatorAction, client_id: u64) -> Self {
        Self {
            header: Header::new(MessageKind::OperatorRequest),
            action: action.code(),
            reserved: 0,
            arg: [0.0; 4],
            client_id,
        }
    }

    /// The decoded action.
    pub fn action(&self) -> Result<OperatorAction, MsgError> {
        OperatorAction::try_from(self.action)
    }
}

impl_message!(OperatorRequest, MessageKind::OperatorRequest, |s| {
    OperatorAction::try_from(s.action)?;
    Ok(())
});

/// The daemon's answer to one [`OperatorRequest`]. 176 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("holder.v1.OperatorReply")]
#[repr(C)]
pub struct OperatorReply {
    /// The common header.
    pub header: Header,
    /// The `header.seq` of the request answered.
    pub request_seq: u64,
    /// The `client_id` of the request answered.
    pub client_id: u64,
    /// 1 if the request was carried out, 0 if it was refused.
    pub ok: u32,
    /// A reason code (0 on success; codes are defined by the daemon).
    pub code: u32,
    /// A human-readable explanation, UTF-8, NUL padded.
    pub message: [u8; OPERATOR_MESSAGE_LEN],
}

impl OperatorReply {
    /// A reply to `request` with an empty message.
    pub const fn new(request: &OperatorRequest, ok: bool, code: u32) -> Self {
        Self {
            header: Header::new(MessageKind::OperatorReply),
            request_seq: request.header.seq,
            client_id: request.client_id,
            ok: ok as u32,
            code,
            message: [0; OPERATOR_MESSAGE_LEN],
        }
    }

    /// Whether the request was carried out.
    pub const fn is_ok(&self) -> bool {
        self.ok == 1
    }

    /// Sets the message; fails (leaving the message unchanged) if it exceeds
    /// [`OPERATOR_MESSAGE_LEN`] bytes or contains a NUL.
    pub fn set_message(&mut self, text: &str) -> Result<(), MsgError> {
        let bytes = text.as_bytes();
        if bytes.len() > OPERATOR_MESSAGE_LEN {
            return Err(MsgError::TextTooLong {
                len: bytes.len(),
                capacity: OPERATOR_MESSAGE_LEN,
            });
        }
        if bytes.contains(&0) {
            return Err(MsgError::BadText { field: "message" });
        }
        self.message = [0; OPERATOR_MESSAGE_LEN];
        self.message[..bytes.len()].copy_from_slice(bytes);
        Ok(())
    }

    /// Sets the message, cutting it at a character boundary if it is too long.
    pub fn set_message_truncated(&mut self, text: &str) {
        let mut end = text.len().min(OPERATOR_MESSAGE_LEN);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        let cut = text[..end].split('\0').next().unwrap_or("");
        self.message = [0; OPERATOR_MESSAGE_LEN];
        self.message[..cut.len()].copy_from_slice(cut.as_bytes());
    }

    /// The message text, or an error if the field is not NUL-padded UTF-8.
    pub fn message(&self) -> Result<&str, MsgError> {
        let len = self
            .message
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(OPERATOR_MESSAGE_LEN);
        if self.message[len..].iter().any(|&b| b != 0) {
            return Err(MsgError::BadText { field: "message" });
        }
        core::str::from_utf8(&self.message[..len])
            .map_err(|_| MsgError::BadText { field: "message" })
    }
}

impl_message!(OperatorReply, MessageKind::OperatorReply, |s| {
    if s.ok > 1 {
        return Err(MsgError::UnknownCode {
            field: "ok",
            code: s.ok,
        });
    }
    s.message()?;
    Ok(())
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    #[test]
    fn layouts_have_the_documented_sizes() {
        assert_eq!(core::mem::size_of::<OperatorRequest>(), 24 + 8 + 32 + 8);
        assert_eq!(core::mem::size_of::<OperatorReply>(), 24 + 16 + 8 + 128);
    }

    #[test]
    fn reply_repeats_request_identity() {
        let mut req = OperatorRequest::new(OperatorAction::Tare, 77);
        req.header.seq = 5;
        let reply = OperatorReply::new(&req, true, 0);
        assert_eq!(reply.request_seq, 5);
        assert_eq!(reply.client_id, 77);
        assert!(reply.is_ok());
        assert_eq!(req.action(), Ok(OperatorAction::Tare));
    }

    #[test]
    fn message_round_trips_and_refuses_overflow() {
        let req = OperatorRequest::new(OperatorAction::Enable, 1);
        let mut reply = OperatorReply::new(&req, false, 3);
        reply
            .set_message("refused: sensor reads 4.2 N (limit 2.0 N)")
            .unwrap();
        assert_eq!(
            reply.message(),
            Ok("refused: sensor reads 4.2 N (limit 2.0 N)")
        );
        assert_eq!(reply.validate(), Ok(()));

        let long = "é".repeat(65); // 130 bytes
        assert_eq!(
            reply.set_message(&long),
            Err(MsgError::TextTooLong {
                len: 130,
                capacity: 128
            })
        );
        assert_eq!(
            reply.message(),
            Ok("refused: sensor reads 4.2 N (limit 2.0 N)")
        );
        reply.set_message_truncated(&long);
        assert_eq!(reply.message().unwrap().len(), 128);
        assert_eq!(reply.message().unwrap().chars().count(), 64);
    }

    #[test]
    fn validate_refuses_bad_text_and_ok_codes() {
        let req = OperatorRequest::new(OperatorAction::Status, 1);
        let mut reply = OperatorReply::new(&req, true, 0);
        reply.message[0] = 0xff;
        assert_eq!(
            reply.validate(),
            Err(MsgError::BadText { field: "message" })
        );
        reply.message[0] = b'a';
        reply.message[1] = 0;
        reply.message[2] = b'b';
        assert_eq!(
            reply.validate(),
            Err(MsgError::BadText { field: "message" })
        );
        reply.message[2] = 0;
        reply.ok = 2;
        assert_eq!(
            reply.validate(),
            Err(MsgError::UnknownCode {
                field: "ok",
                code: 2
            })
        );
        let mut bad = OperatorRequest::new(OperatorAction::Shutdown, 1);
        bad.action = 14;
        assert!(bad.validate().is_err());
    }

    #[test]
    fn every_action_reads_back_from_its_word_and_its_code() {
        for &a in OperatorAction::ALL {
            assert_eq!(a.word().parse::<OperatorAction>(), Ok(a));
            assert_eq!(a.to_string(), a.word());
            assert_eq!(OperatorAction::from_code(a.code()), Some(a));
            assert_eq!(a.bit(), 1 << a.code());
        }
        let words: std::collections::HashSet<_> =
            OperatorAction::ALL.iter().map(|a| a.word()).collect();
        assert_eq!(
            words.len(),
            OperatorAction::ALL.len(),
            "one word per action"
        );
        let err = "tar".parse::<OperatorAction>().unwrap_err();
        assert!(err.to_string().contains("tare"), "{err}");
        assert_eq!(OperatorAction::from_code(0), None);
        assert_eq!(OperatorAction::from_code(14), None);
    }

    #[test]
    fn each_step_reads_back_from_its_argument() {
        for step in [PivotStep::Start, PivotStep::Finish] {
            assert_eq!(PivotStep::from_arg(step.arg()), step);
        }
        for step in [IdentifyStep::Add, IdentifyStep::Solve, IdentifyStep::Clear] {
            assert_eq!(IdentifyStep::from_arg(step.arg()), step);
        }
        // What older clients send: any non-zero pivot argument finishes, the identification
        // steps go by the integer part, and a NaN counts as 0 there.
        assert_eq!(PivotStep::from_arg(-3.0), PivotStep::Finish);
        assert_eq!(IdentifyStep::from_arg(1.9), IdentifyStep::Solve);
        assert_eq!(IdentifyStep::from_arg(f64::NAN), IdentifyStep::Add);
        assert_eq!(IdentifyStep::from_arg(7.0), IdentifyStep::Clear);
    }
}
